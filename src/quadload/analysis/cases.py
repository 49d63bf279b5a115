"""One closed-loop case, described for the monolithic simulations.

A ``Case`` holds what an SSP scenario with a parameter set fixes: the plant,
its initial state, the controllers (the horizontal one by kind, each with the
model parameters *it* believes, which may differ from the plant's), an
optional input shaper and where it sits, the reference, the communication
step and the stop time. Defaults are MODEL.md §6; the factories below build
the MODEL.md §8 cases.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from math import sqrt
from typing import Optional, Tuple

from ..control import reference as reference_law
from ..control import shaper as shaper_law
from ..physics.plant import PlantParameters, State

HORIZONTAL_KINDS = ("smc", "pflc", "pd")
SHAPER_POSITIONS = ("x_ref", "fx")


@dataclass(frozen=True)
class ModelParameters:
    """What the controllers believe the plant is (MODEL.md §2: may differ from it)."""

    M: float = 1.0
    m: float = 0.4
    l: float = 1.0
    g: float = 9.81
    J: float = 0.01


@dataclass(frozen=True)
class SMCGains:
    k_lambda: float = 1.0
    eta1: float = 1.0
    eta2: float = 0.01
    phi: float = 0.0


@dataclass(frozen=True)
class PFLCGains:
    kp: float = 1.0
    kd: float = 2.65
    kalpha: float = 10.0


@dataclass(frozen=True)
class PDGains:
    kpx: float = 1.0
    kdx: float = 2.0


@dataclass(frozen=True)
class AltitudeGains:
    kpz: float = 4.0
    kdz: float = 4.0
    kiz: float = 0.0


@dataclass(frozen=True)
class AttitudeGains:
    kptheta: float = 400.0
    kdtheta: float = 40.0


@dataclass(frozen=True)
class ShaperSpec:
    """An ``InputShaper`` on the horizontal reference (``position = 'x_ref'``:
    reference.x_ref -> shaper -> horizontal.x_ref) or on the horizontal force
    (``'fx'``: horizontal.fx -> shaper -> attitude.fx).

    With the shaper on ``fx``, ``altitude_fx`` says which ``fx`` the altitude
    controller receives (delayed by one step): ``'shaper'`` (the force the
    attitude loop applies, default) or ``'horizontal'`` (the unshaped one).
    """

    position: str = "x_ref"
    omega: float = sqrt(9.81 / 1.0)
    zeta: float = 0.273
    order: int = 3
    u_initial: float = 0.0
    interpolation: int = shaper_law.HOLD
    altitude_fx: str = "shaper"


@dataclass(frozen=True)
class ReferenceSpec:
    """The ``Reference`` component's parameters (``quadload.control.reference``)."""

    mode: int = reference_law.STEP
    t_start: float = 0.0
    x_start: float = 0.0
    z_start: float = 0.0
    x_amplitude: float = 1.0
    z_amplitude: float = 1.0
    period: float = 10.0

    def evaluate(self, t: float) -> reference_law.Reference:
        return reference_law.evaluate(self.mode, t, self.t_start, self.x_start, self.z_start,
                                      self.x_amplitude, self.z_amplitude, self.period)


@dataclass(frozen=True)
class Case:
    """A closed loop to simulate (see the module doc)."""

    name: str = "smc_step"
    plant: PlantParameters = PlantParameters()
    initial_state: State = (0.0,) * 8
    horizontal: str = "smc"
    model: ModelParameters = ModelParameters()
    smc: SMCGains = SMCGains()
    pflc: PFLCGains = PFLCGains()
    pd: PDGains = PDGains()
    altitude: AltitudeGains = AltitudeGains()
    attitude: AttitudeGains = AttitudeGains()
    shaper: Optional[ShaperSpec] = None
    reference: ReferenceSpec = ReferenceSpec()
    step: float = 1e-3
    stop_time: float = 20.0
    start_time: float = 0.0
    #: The altitude controller's delayed ``fx`` input before the first step.
    fx_initial: float = 0.0

    def __post_init__(self):
        if self.horizontal not in HORIZONTAL_KINDS:
            raise ValueError(f"horizontal must be one of {HORIZONTAL_KINDS} (got {self.horizontal!r})")
        if self.shaper is not None:
            if self.shaper.position not in SHAPER_POSITIONS:
                raise ValueError(f"shaper position must be one of {SHAPER_POSITIONS} "
                                 f"(got {self.shaper.position!r})")
            if self.shaper.altitude_fx not in ("shaper", "horizontal"):
                raise ValueError(f"shaper altitude_fx must be 'shaper' or 'horizontal' "
                                 f"(got {self.shaper.altitude_fx!r})")
        if not self.step > 0.0:
            raise ValueError(f"step must be > 0 s (got {self.step!r})")
        if not self.stop_time > self.start_time:
            raise ValueError(f"stop_time {self.stop_time!r} must be after start_time {self.start_time!r}")
        if len(self.initial_state) != 8:
            raise ValueError(f"initial_state needs 8 values (got {len(self.initial_state)})")

    @property
    def steps(self) -> int:
        """Number of communication steps (the stop time rounded to whole steps)."""
        return max(1, int(round((self.stop_time - self.start_time) / self.step)))

    def times(self) -> Tuple[float, ...]:
        """The communication points ``t_k = start + k h``, ``k = 0 … steps``."""
        t0, h = self.start_time, self.step
        return tuple(t0 + k * h for k in range(self.steps + 1))

    def with_step(self, step: float, stop_time: Optional[float] = None) -> "Case":
        return replace(self, step=step, stop_time=self.stop_time if stop_time is None else stop_time)


def _nominal(M: float, m: float, l: float, J: float = 0.01, g: float = 9.81):
    return PlantParameters(M=M, m=m, l=l, J=J, g=g), ModelParameters(M=M, m=m, l=l, g=g, J=J)


def smc_step(l: float = 1.0, m: float = 0.4, k_lambda: float = 1.0, M: float = 1.0,
             **changes) -> Case:
    """SMC step to ``x_r = z_r = 1 m`` (MODEL.md §8, Table 3 / 4, Fig. 9)."""
    p, model = _nominal(M, m, l)
    return replace(Case(name="smc_step", plant=p, model=model, horizontal="smc",
                        smc=SMCGains(k_lambda=k_lambda)), **changes)


def pflc_step(l: float = 0.5, m: float = 0.5, M: float = 1.0, **changes) -> Case:
    """PFLC step (MODEL.md §5b, Table 4 / Fig. 9)."""
    p, model = _nominal(M, m, l)
    return replace(Case(name="pflc_step", plant=p, model=model, horizontal="pflc"), **changes)


def zvdd_step(l: float = 0.5, m: float = 0.5, M: float = 1.0, position: str = "x_ref",
              zeta: float = 0.273, omega: Optional[float] = None, **changes) -> Case:
    """PD with a ZVDD shaper designed for ``omega = sqrt(g/l)`` (MODEL.md §5c)."""
    p, model = _nominal(M, m, l)
    spec = ShaperSpec(position=position, omega=sqrt(p.g / l) if omega is None else omega,
                      zeta=zeta, order=3)
    return replace(Case(name=f"zvdd_{'step' if position == 'x_ref' else 'fx'}", plant=p,
                        model=model, horizontal="pd", shaper=spec), **changes)


def smc_uncertainty(scale: float, l: float = 0.5, m: float = 0.5, k_lambda: float = 1.0,
                    kiz: float = 0.0, **changes) -> Case:
    """§4.3: the plant's ``l`` and ``m`` times ``scale``, the controllers nominal."""
    case = smc_step(l=l, m=m, k_lambda=k_lambda)
    plant = case.plant._replace(l=l * scale, m=m * scale)
    return replace(case, name="smc_uncertainty", plant=plant,
                   altitude=AltitudeGains(kiz=kiz), **changes)
