"""Figures (matplotlib, Agg backend): the paper's quantities against time."""
from __future__ import annotations

from pathlib import Path
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

#: (field suffix, axis label) of the panels of a response figure
PANELS: Tuple[Tuple[str, str], ...] = (
    ("plant.x", "x [m]"),
    ("plant.z", "z [m]"),
    ("plant.alpha", "α [rad]"),
    ("plant.theta", "θ [rad]"),
    ("fx", "fx [N]"),
)


def _column(result: np.ndarray, name: str) -> Optional[np.ndarray]:
    """The field ``name``; ``fx`` is the horizontal controller's force."""
    if name == "fx":
        name = "horizontal.fx"
    return result[name] if name in result.dtype.names else None


def plot_responses(runs: Dict[str, np.ndarray], path: Path, title: str = "",
                   panels: Sequence[Tuple[str, str]] = PANELS) -> Path:
    """One panel per quantity, every run overlaid; written atomically as PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(panels), 1, figsize=(7.0, 1.8 * len(panels)), sharex=True)
    for ax, (name, label) in zip(np.atleast_1d(axes), panels):
        for run_label, result in runs.items():
            y = _column(result, name)
            if y is not None:
                ax.plot(result["time"], y, label=run_label, linewidth=1.0)
        ax.set_ylabel(label)
        ax.grid(True, linewidth=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    if title:
        fig.suptitle(title)
    return _save(plt, fig, path)


# -- figures of the paper report beyond the time responses ----------------------------

def _figure(nrows: int, height: float = 3.2, width: float = 7.0):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(nrows, 1, figsize=(width, height * nrows), squeeze=False)
    return plt, fig, axes[:, 0]


def _save(plt, fig, path: Path) -> Path:
    from ..atomic import write_with
    fig.tight_layout()

    def save(tmp: Path) -> None:
        fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None})

    try:
        return write_with(path, save)
    finally:
        plt.close(fig)


def plot_path(paths: Dict[str, Tuple[Sequence[float], Sequence[float]]], path: Path,
              title: str = "") -> Path:
    """Trajectories in the X–Z plane: label -> (x, z)."""
    plt, fig, (ax,) = _figure(1, height=4.5, width=6.0)
    for label, (x, z) in paths.items():
        ax.plot(x, z, label=label, linewidth=1.0)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, linewidth=0.3)
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return _save(plt, fig, path)


def plot_tradeoff(curves: Dict[str, Sequence[Tuple[float, Optional[float], Optional[float]]]],
                  path: Path, title: str = "") -> Path:
    """Settling time against max swing, one curve per label of (parameter,
    settling time, max swing) points, each point annotated with its parameter."""
    plt, fig, (ax,) = _figure(1, height=4.5)
    for label, points in curves.items():
        pts = [(k, ts, a) for k, ts, a in points if ts is not None and a is not None]
        if not pts:
            continue
        line, = ax.plot([p[1] for p in pts], [p[2] for p in pts], marker="o", label=label,
                        linewidth=1.0)
        for k, ts, a in pts:
            ax.annotate(f"{k:g}", (ts, a), textcoords="offset points", xytext=(4, 3),
                        fontsize="x-small", color=line.get_color())
    ax.set_xlabel("x settling time (2 %) [s]")
    ax.set_ylabel("max |α| [rad]")
    ax.grid(True, linewidth=0.3)
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title, fontsize="medium")
    return _save(plt, fig, path)


def plot_xy(panels: Sequence[Tuple[str, Dict[str, Tuple[Sequence[float], Sequence[Optional[float]]]], bool]],
            xlabel: str, path: Path, logx: bool = False, title: str = "") -> Path:
    """Panels of ``(ylabel, {label: (x, y)}, logy)``; ``None`` values are skipped."""
    plt, fig, axes = _figure(len(panels), height=2.4)
    for ax, (ylabel, series, logy) in zip(axes, panels):
        for label, (x, y) in series.items():
            pts = [(a, b) for a, b in zip(x, y) if b is not None and (not logy or b > 0)]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=label, linewidth=1.0)
        ax.set_ylabel(ylabel, fontsize="small")
        if logx:
            ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
        ax.grid(True, linewidth=0.3, which="both")
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel(xlabel)
    if title:
        fig.suptitle(title, fontsize="medium")
    return _save(plt, fig, path)
