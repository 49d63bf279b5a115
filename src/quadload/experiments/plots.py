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
    from ..atomic import write_with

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
    fig.tight_layout()

    def save(tmp: Path) -> None:
        fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None})

    try:
        return write_with(path, save)
    finally:
        plt.close(fig)
