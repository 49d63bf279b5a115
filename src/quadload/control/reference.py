"""Reference trajectories for the horizontal and vertical loops.

Each function returns ``(x_ref, dx_ref, ddx_ref, z_ref, dz_ref, ddz_ref)`` at
time ``t``; before ``t_start`` the reference sits at ``(x_start, z_start)``.

* ``STEP``: jump by ``(x_amplitude, z_amplitude)`` at ``t_start``.
* ``SMOOTH``: rest-to-rest minimum-jerk transfer (quintic) by the amplitudes
  over ``period`` seconds.
* ``PERIODIC``: the X–Z loop ``x = A_x (1 - cos w t)/2``,
  ``z = A_z (1 - cos 2 w t)/2`` with ``w = 2 pi / period``: it starts and
  returns at rest, and sweeps a figure in the X–Z plane.
"""
from __future__ import annotations

from math import cos, pi, sin
from typing import Tuple

STEP = 1
SMOOTH = 2
PERIODIC = 3
MODES = {STEP: "step", SMOOTH: "smooth", PERIODIC: "periodic"}

Reference = Tuple[float, float, float, float, float, float]


def _quintic(tau: float) -> Tuple[float, float, float]:
    """Minimum-jerk profile and its first two derivatives for ``tau`` in [0, 1]."""
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    t3 = t2 * tau
    return (10.0 * t3 - 15.0 * t3 * tau + 6.0 * t3 * t2,
            30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2,
            60.0 * tau - 180.0 * t2 + 120.0 * t3)


def evaluate(mode: int, t: float, t_start: float, x_start: float, z_start: float,
             x_amplitude: float, z_amplitude: float, period: float) -> Reference:
    """The reference of ``mode`` at time ``t``."""
    tau = t - t_start
    if tau < 0.0:
        return (x_start, 0.0, 0.0, z_start, 0.0, 0.0)
    if mode == STEP:
        return (x_start + x_amplitude, 0.0, 0.0, z_start + z_amplitude, 0.0, 0.0)
    if mode == SMOOTH:
        p, dp, ddp = _quintic(tau / period)
        dp /= period
        ddp /= period * period
        return (x_start + x_amplitude * p, x_amplitude * dp, x_amplitude * ddp,
                z_start + z_amplitude * p, z_amplitude * dp, z_amplitude * ddp)
    if mode == PERIODIC:
        w = 2.0 * pi / period

        return (x_start + 0.5 * x_amplitude * (1.0 - cos(w * tau)),
                0.5 * x_amplitude * w * sin(w * tau),
                0.5 * x_amplitude * w * w * cos(w * tau),
                z_start + 0.5 * z_amplitude * (1.0 - cos(2.0 * w * tau)),
                z_amplitude * w * sin(2.0 * w * tau),
                2.0 * z_amplitude * w * w * cos(2.0 * w * tau))
    raise ValueError(f"mode must be one of {sorted(MODES)} (got {mode!r})")


def check_parameters(mode: int, period: float) -> None:
    """Raise ``ValueError`` naming the first invalid reference parameter."""
    if mode not in MODES:
        raise ValueError(f"mode must be 1 (step), 2 (smooth) or 3 (periodic) (got {mode!r})")
    if mode != STEP and not period > 0.0:
        raise ValueError(f"period must be > 0 s (got {period!r})")
