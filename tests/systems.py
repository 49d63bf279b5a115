"""System structures built in Python from the component FMUs, for testing the
master independently of the SSP reader."""
from __future__ import annotations

from pathlib import Path
from typing import Dict

from quadload.ssp.model import Component, Connection, Experiment, SystemStructure


def smc_loop(fmus: Dict[str, Path], stop_time: float = 2.0, step: float = 1e-3,
             delayed: bool = True, **parameters) -> SystemStructure:
    """The paper's SMC scheme (MODEL.md §2-4) with x_ref = z_ref = 1."""
    models = {"plant": "QuadrotorPendulum", "altitude": "AltitudeFL", "attitude": "AttitudeFL",
              "horizontal": "HorizontalSMC"}
    comps = {n: Component(n, Path(fmus[m])) for n, m in models.items()}
    comps["horizontal"].parameters["x_ref"] = ("Real", 1.0)
    comps["altitude"].parameters["z_ref"] = ("Real", 1.0)
    for key, value in parameters.items():
        comp, var = key.split("__")
        comps[comp].parameters[var] = ("Real", value)

    def c(a, b, d, e, delay=False):
        return Connection(a, b, d, e, delayed=delay)

    conns = [c("plant", v, "altitude", v) for v in ("z", "dz", "alpha", "dalpha")]
    conns.append(c("horizontal", "fx", "altitude", "fx", delayed))
    conns += [c("plant", v, "horizontal", v) for v in ("x", "dx", "alpha", "dalpha")]
    conns += [c("altitude", "fz", "horizontal", "fz"), c("altitude", "fz", "attitude", "fz"),
              c("horizontal", "fx", "attitude", "fx"), c("plant", "theta", "attitude", "theta"),
              c("plant", "dtheta", "attitude", "dtheta"), c("attitude", "f", "plant", "f"),
              c("attitude", "tau", "plant", "tau")]
    return SystemStructure("smc_loop", Path("smc_loop.ssd"), comps, conns,
                           experiment=Experiment(0.0, stop_time, step))
