"""System structures for the benchmark built in Python (like tests/systems.py):
the smc_step loop with a chain of ``k`` InputShaper FMUs on the horizontal
reference (``1 m -> shaper_1 -> ... -> shaper_k -> horizontal.x_ref``), to
see how the cost grows with the number of FMUs."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from quadload import paths
from quadload.ssp.model import Component, Connection, Experiment, SystemStructure


def with_shaper_chain(system: SystemStructure, k: int, stop_time: float, step: float) -> SystemStructure:
    """``system`` (smc_step) with ``k`` shapers feeding ``horizontal.x_ref``
    (k = 0: the system as it is, same FMUs and bindings)."""
    components = {n: replace(c, parameters=dict(c.parameters)) for n, c in system.components.items()}
    connections = list(system.connections)
    if k:
        x_ref = components["horizontal"].parameters.pop("x_ref", ("Real", 1.0))
        shaper_fmu = Path(paths.fmu_dir()) / "InputShaper.fmu"
        previous = None
        for i in range(1, k + 1):
            name = f"shaper{i}"
            components[name] = Component(name, shaper_fmu)
            if previous is None:
                components[name].parameters["u"] = x_ref
                components[name].parameters["u_initial"] = x_ref
            else:
                connections.append(Connection(previous, "y", name, "u"))
            previous = name
        # the shaper's signal is dimensionless, x_ref in m: a unit linear
        # transformation says how to convert
        connections.append(Connection(previous, "y", "horizontal", "x_ref",
                                      transformation="linear"))
    return SystemStructure(f"{system.name}_shapers{k}", system.source, components, connections,
                           experiment=Experiment(0.0, stop_time, step))
