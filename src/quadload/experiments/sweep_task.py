"""One sweep point = one co-simulation, run where the task lands (a Dask
worker process, a process pool, or this process).

The task is plain data (a dict) and the archive is either its bytes (sent
once per worker by the scheduler, so a remote worker needs no shared file
system) or a local path. A worker process reads each archive once and keeps
the ``SystemStructure`` for the following tasks; the FMUs are instantiated
afresh for every run (one FMU set at a time per process: pythonfmu FMUs are
not thread-safe, so workers run one thread each).

Whatever happens, ``run_point`` returns a row: ``status`` is ``ok`` (metrics
filled in), ``failed`` (the configuration or the run failed — a singular
SMC, a slack cable — with the error message; deterministic, so a resumed
sweep does not retry it) or ``error`` (an unexpected exception; retried).
"""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, Optional, Tuple, Union

#: Row statuses. ``DONE`` ones are skipped when a sweep resumes.
OK, FAILED, ERROR, CRASHED = "ok", "failed", "error", "crashed"
DONE = (OK, FAILED)

_SYSTEMS: Dict[Tuple[str, Optional[str]], Any] = {}


def _system(digest: str, archive: Union[bytes, str, os.PathLike], parameter_set: Optional[str]):
    """The system of ``archive`` (cached per process by its digest)."""
    key = (digest, parameter_set)
    system = _SYSTEMS.get(key)
    if system is not None:
        return system
    from ..ssp.reader import read_system_structure
    if isinstance(archive, (bytes, bytearray, memoryview)):
        fd, name = tempfile.mkstemp(prefix=f"quadload-sweep-{digest[:12]}-", suffix=".ssp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(archive)
            # the reader unpacks into a private directory: the copy can go at once
            system = read_system_structure(name, parameter_set)
        finally:
            os.unlink(name)
    else:
        system = read_system_structure(Path(archive), parameter_set)
    _SYSTEMS[key] = system
    return system


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def run_point(task: Dict[str, Any], archive: Union[bytes, str, os.PathLike]) -> Dict[str, Any]:
    """Run one point; never raises for a failure of the point (see the module doc).

    ``task``: ``id``, ``digest`` (of the archive), ``parameter_set``,
    ``assignments`` (``[(component.variable, value), ...]``), ``stop_time``,
    ``step``, ``algorithm`` (``None``: the scenario's) and ``metrics`` (keys).
    """
    started = time.perf_counter()
    row: Dict[str, Any] = {"id": task["id"], "status": OK, "error": None, "time_reached": None}
    metrics: Dict[str, Optional[float]] = dict.fromkeys(task["metrics"])
    try:
        from ..analysis.metrics import metrics_from_result
        from ..errors import QuadloadError
        from ..master.execution import RunOptions, run_system
        try:
            system = _system(task["digest"], archive, task["parameter_set"])
            run = run_system(system, RunOptions(
                stop_time=task["stop_time"], step_size=task["step"], algorithm=task["algorithm"],
                assignments=[tuple(a) for a in task["assignments"]], progress=False))
            row["time_reached"] = run.time_reached
            if run.error is not None:
                row.update(status=FAILED, error=_one_line(run.error))
            else:
                computed = metrics_from_result(run.result)
                metrics = {k: computed[k] for k in task["metrics"]}
        except (QuadloadError, ValueError) as exc:
            row.update(status=FAILED, error=_one_line(exc))
    except Exception as exc:            # a bug or a broken worker: recorded, retried on resume
        row.update(status=ERROR, error=f"{type(exc).__name__}: {_one_line(exc)}")
    row.update(metrics)
    row["wall_time"] = time.perf_counter() - started
    return row


def worker_info() -> Dict[str, Any]:
    """What a worker runs (checked before a sweep is sent to a cluster)."""
    import platform
    import quadload
    return {"quadload": quadload.__version__, "python": platform.python_version(), "pid": os.getpid()}


def noop(task: Dict[str, Any], archive: Any = None) -> Dict[str, Any]:
    """A task that does nothing (the benchmark's per-task overhead)."""
    return {"id": task["id"]}
