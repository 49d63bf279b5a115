"""Swapping a component through the SSD alone (issue 4).

``ssp/smc_step_native/`` is ``ssp/smc_step/`` with one attribute changed: the
horizontal controller's ``source`` is ``resources/HorizontalSMC_C.fmu``, the
SMC compiled from C with gcc against FMPy's FMI 2 headers (no Python inside).
No code knows about the swap: the archive packer takes the FMU the SSD names
from ``fmus/``, the master runs what the archive holds. The closed-loop
metrics are the same to 1e-9 relative (measured: identical; the C law is
written to round exactly like the Python one).
"""
from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import pytest

from quadload import cli, paths, scenarios
from quadload.ssp.reader import read_system_structure

STOP = "8"          # long enough for x and z to settle (t_s,x = 4.9 s)


def test_the_ssds_differ_only_in_the_horizontal_source():
    a = read_system_structure(paths.ssp_source_dir() / "smc_step", require_sources=False)
    b = read_system_structure(paths.ssp_source_dir() / "smc_step_native", require_sources=False)
    assert a.connections == b.connections
    assert a.parameter_sets == b.parameter_sets
    assert a.experiment == b.experiment
    assert list(a.components) == list(b.components)
    sources = {}
    for name in a.components:
        ca, cb = a.components[name], b.components[name]
        assert ca.connectors == cb.connectors and ca.parameters == cb.parameters
        if Path(ca.source).name != Path(cb.source).name:
            sources[name] = (Path(ca.source).name, Path(cb.source).name)
    assert sources == {"horizontal": ("HorizontalSMC.fmu", "HorizontalSMC_C.fmu")}


def test_the_archive_carries_the_c_fmu():
    archive = scenarios.resolve("smc_step_native")
    with zipfile.ZipFile(archive) as zf:
        names = set(zf.namelist())
        assert "resources/HorizontalSMC_C.fmu" in names
        assert "resources/HorizontalSMC.fmu" not in names
        inner = zf.read("resources/HorizontalSMC_C.fmu")
    fmu = Path(archive).parent / ".swap-check.fmu"
    try:
        fmu.write_bytes(inner)
        with zipfile.ZipFile(fmu) as zf:
            contents = zf.namelist()
    finally:
        fmu.unlink(missing_ok=True)
    # a native FMU: a compiled binary and C sources, no Python anywhere
    assert "binaries/linux64/HorizontalSMC_C.so" in contents
    assert not [n for n in contents if n.endswith(".py")]


def _metrics(name, tmp_path) -> dict:
    out = tmp_path / f"{name}.json"
    assert cli.main(["run", name, "--stop-time", STOP, "--metrics-json", str(out),
                     "--no-progress"]) == 0
    return json.loads(out.read_text())


def test_swapped_controller_gives_the_same_metrics(tmp_path):
    python = _metrics("smc_step", tmp_path)
    native = _metrics("smc_step_native", tmp_path)
    assert set(python) == set(native) and len(python) >= 8
    for key, value in python.items():
        other = native[key]
        if value is None or other is None:
            assert value is other, key
            continue
        assert math.isclose(other, value, rel_tol=1e-9, abs_tol=1e-300), (key, value, other)
    # the runs settled, so the metrics are meaningful
    assert python["settling_time_x"] is not None and python["settling_time_x"] < float(STOP)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_swapped_controller_gives_the_same_trajectory(algorithm):
    from quadload.master import simulate
    runs = [simulate(scenarios.resolve(n), algorithm=algorithm, stop_time=2.0)
            for n in ("smc_step", "smc_step_native")]
    assert all(r.complete for r in runs)
    a, b = (r.result for r in runs)
    for v in ("plant.x", "plant.z", "plant.alpha", "horizontal.fx"):
        assert abs(a[v] - b[v]).max() <= 1e-9 * max(1.0, abs(a[v]).max()), v
