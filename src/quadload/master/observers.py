"""Who records: observers sample the master's value buffer at communication
points (libcosim's observer role).

* ``TimeSeriesRecorder`` keeps chosen columns in memory and returns a NumPy
  structured array (``time`` plus ``component.variable`` fields) that
  ``fmpy.util.plot_result`` accepts.
* ``CSVWriter`` streams the same columns to a CSV file in blocks (memory stays
  bounded on long runs). It writes to a temporary file that is renamed to the
  requested name when the run completes, or to ``<stem>.partial.csv`` when it
  does not — a truncated file never looks complete.
* ``LastValues`` is a live view of the latest sample.
* ``Progress`` is a progress bar (tqdm) over simulated time.

Numbers are written with ``repr`` (shortest round-trip form): the same run
gives the same bytes.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

BLOCK_ROWS = 8192


class Observer:
    """Base class. ``start`` gets the names of the value buffer; ``sample`` is
    called at every recorded communication point; ``finish(complete)`` once."""

    def start(self, names: Sequence[str], values: np.ndarray) -> None:
        pass

    def sample(self, time: float) -> None:
        pass

    def finish(self, complete: bool) -> None:
        pass


class _Columns(Observer):
    """Shared selection of columns and block-wise buffering."""

    def __init__(self, variables: Optional[Sequence[str]] = None):
        self.variables = list(variables) if variables is not None else None
        self.columns: List[str] = []
        self._index: Optional[np.ndarray] = None
        self._values: Optional[np.ndarray] = None
        self._block: Optional[np.ndarray] = None
        self._row = 0

    def start(self, names, values):
        position = {n: i for i, n in enumerate(names)}
        wanted = self.variables if self.variables is not None else list(names)
        missing = [v for v in wanted if v not in position]
        if missing:
            raise KeyError(f"no such variable to record: {', '.join(missing)}")
        self.columns = wanted
        self._index = np.array([position[v] for v in wanted], dtype=np.intp)
        self._values = values
        self._block = np.empty((BLOCK_ROWS, len(wanted) + 1))
        self._row = 0
        # per sample: one row assignment (views prepared here, a fancy-index
        # copy only for a selection of columns)
        self._times = self._block[:, 0]
        self._rows = self._block[:, 1:]
        everything = np.array_equal(self._index, np.arange(len(values)))
        self._source = values if everything else None

    def sample(self, time):
        r = self._row
        self._times[r] = time
        if self._source is not None:
            self._rows[r] = self._source
        else:
            self._values.take(self._index, out=self._rows[r])
        self._row = r = r + 1
        if r == BLOCK_ROWS:
            self._flush(self._block)
            self._row = 0

    def _flush(self, rows: np.ndarray) -> None:
        raise NotImplementedError


class TimeSeriesRecorder(_Columns):
    """In-memory time series of the chosen variables (all by default)."""

    def __init__(self, variables=None):
        super().__init__(variables)
        self._blocks: List[np.ndarray] = []

    def _flush(self, rows):
        self._blocks.append(rows.copy())

    def finish(self, complete):
        if self._block is not None and self._row:
            self._blocks.append(self._block[:self._row].copy())
            self._row = 0

    def result(self) -> np.ndarray:
        """Structured array with a ``time`` field and one field per column."""
        data = np.concatenate(self._blocks) if self._blocks else np.empty((0, len(self.columns) + 1))
        dtype = [("time", np.float64)] + [(c, np.float64) for c in self.columns]
        out = np.empty(len(data), dtype=dtype)
        for i, (name, _) in enumerate(dtype):
            out[name] = data[:, i]
        return out


def partial_path(path: Path) -> Path:
    """``results.csv`` -> ``results.partial.csv``."""
    return path.with_name(f"{path.stem}.partial{path.suffix or '.csv'}")


class CSVWriter(_Columns):
    """Streams ``time,component.variable,…`` rows to ``path``."""

    def __init__(self, path, variables=None):
        super().__init__(variables)
        self.path = Path(path)
        self.written: Optional[Path] = None
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self._file = None

    def start(self, names, values):
        super().start(names, values)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self._tmp, "w", encoding="utf-8", newline="\n")
        self._file.write(",".join(["time", *self.columns]) + "\n")

    def _flush(self, rows):
        self._file.write("".join(",".join(map(repr, r)) + "\n" for r in rows.tolist()))

    def finish(self, complete):
        if self._file is None:
            return
        try:
            if self._row:
                self._flush(self._block[:self._row])
                self._row = 0
        finally:
            self._file.close()
            self._file = None
        target = self.path if complete else partial_path(self.path)
        stale = partial_path(self.path) if complete else self.path
        os.replace(self._tmp, target)
        if stale.exists():
            stale.unlink()          # do not leave an older run's file that contradicts this one
        self.written = target

    def abort(self) -> None:
        """Remove the temporary file (the run never started)."""
        if self._file is not None:
            self._file.close()
            self._file = None
        self._tmp.unlink(missing_ok=True)


class LastValues(Observer):
    """The latest sample of every value: ``observer["plant.x"]``."""

    def start(self, names, values):
        self._position = {n: i for i, n in enumerate(names)}
        self._values = values
        self.time = float("nan")

    def sample(self, time):
        self.time = time

    def __getitem__(self, name: str) -> float:
        return float(self._values[self._position[name]])

    def as_dict(self) -> Dict[str, float]:
        return {n: float(self._values[i]) for n, i in self._position.items()}


class Progress(Observer):
    """A tqdm progress bar over simulated time (to stderr)."""

    def __init__(self, start_time: float, stop_time: float, description: str = "simulating"):
        self.start_time = start_time
        self.stop_time = stop_time
        self.description = description
        self._bar = None

    def start(self, names, values):
        from tqdm import tqdm
        self._bar = tqdm(total=round(self.stop_time - self.start_time, 9), unit="s",
                         desc=self.description, leave=False, dynamic_ncols=True,
                         bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.3g}/{total:.3g} s "
                                    "[{elapsed}<{remaining}]")
        self._done = 0.0

    def advance(self, time: float) -> None:
        if self._bar is not None:
            now = time - self.start_time
            self._bar.update(now - self._done)
            self._done = now

    def finish(self, complete):
        if self._bar is not None:
            self._bar.close()
            self._bar = None
