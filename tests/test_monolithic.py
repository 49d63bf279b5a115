"""The monolithic reference simulations against MODEL.md §8, against each
other, against the continuous-time limit, and against a Gauss–Seidel run of
the FMUs through FMPy.

Run times here (2 cores): simulate_fixed_step 20 s at 1 ms ≈ 0.6 s,
simulate_zoh ≈ 0.4–0.7 ms per step (solve_ivp's per-call overhead), so the
ZOH runs are kept to 6 s at 1 ms (the transient and the settling at 4.9 s are
inside) and compared with the fixed-step run over the same 6 s; agreement to
~1e-12 there carries the 20 s fixed-step metrics over to the ZOH reference.
The convergence study uses simulate_fixed_step with ``h / 1 ms`` RK4
substeps for the same reason (its integration error is ~1e-12, far below the
hold error being measured).
"""
from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest

from quadload.analysis import cases, monolithic
from quadload.analysis.cases import ReferenceSpec
from quadload.analysis.metrics import metrics_from_result
from quadload.analysis.monolithic import (ControlError, SlackCableError, simulate_continuous,
                                          simulate_fixed_step, simulate_zoh)
from quadload.errors import ParameterError, SimulationError
from quadload.physics.plant import STATE_NAMES


@pytest.fixture(scope="module")
def smc_fixed():
    """Table 3, l = 1 m, m = 0.4 kg, k_lambda = 1: 20 s at 1 ms."""
    return simulate_fixed_step(cases.smc_step(l=1.0, m=0.4, k_lambda=1.0))


@pytest.fixture(scope="module")
def smc_zoh():
    return simulate_zoh(cases.smc_step(stop_time=6.0))


def test_result_format(smc_fixed):
    case = cases.smc_step()
    names = smc_fixed.dtype.names
    assert names[0] == "time"
    assert names == monolithic.columns(case)
    for n in STATE_NAMES:
        assert "plant." + n in names
    for n in ("plant.cable_tension", "altitude.fz", "horizontal.fx", "horizontal.sigma",
              "attitude.f", "attitude.tau", "attitude.theta_ref", "reference.x_ref"):
        assert n in names
    assert "shaper.y" not in names
    assert smc_fixed.size == 20001
    assert np.allclose(smc_fixed["time"], np.arange(20001) * 1e-3, rtol=0, atol=1e-12)
    for n in names:
        assert np.all(np.isfinite(smc_fixed[n])), n
    # row k holds the state at t_k and the controls computed from it
    assert smc_fixed["plant.x"][0] == 0.0
    assert smc_fixed["attitude.f"][0] == pytest.approx(np.hypot(smc_fixed["horizontal.fx"][0],
                                                               smc_fixed["altitude.fz"][0]))


def test_smc_step_table3_l1(smc_fixed):
    """MODEL.md §8: 4.9 s, 0.066 rad (the paper: 5.0 s, 0.061)."""
    m = metrics_from_result(smc_fixed)
    assert m["settling_time_x"] == pytest.approx(4.9, abs=0.05)
    assert m["max_abs_alpha"] == pytest.approx(0.066, abs=0.0007)
    assert m["overshoot_x_percent"] < 0.5
    assert m["settling_time_z"] < 3.0 and m["overshoot_z_percent"] < 0.5
    assert m["min_cable_tension"] > 0.0


def test_zoh_matches_fixed_step_rk4(smc_fixed, smc_zoh):
    """RK4 at 1 ms agrees with the tight-tolerance solve_ivp to well below 1e-6."""
    n = smc_zoh.size
    for name in ("plant.x", "plant.alpha", "plant.z", "plant.theta", "horizontal.fx"):
        assert np.max(np.abs(smc_zoh[name] - smc_fixed[name][:n])) < 1e-9, name
    m = metrics_from_result(smc_zoh)
    assert m["settling_time_x"] == pytest.approx(4.9, abs=0.05)
    assert m["max_abs_alpha"] == pytest.approx(0.066, abs=0.0007)


def test_zoh_converges_to_the_continuous_loop_at_first_order():
    case = cases.smc_step(stop_time=4.0)
    continuous = simulate_continuous(case.with_step(10e-3))
    steps = (10e-3, 5e-3, 2e-3, 1e-3)
    errors = []
    for h in steps:
        r = simulate_fixed_step(case.with_step(h), substeps=int(round(h / 1e-3)))
        stride = int(round(10e-3 / h))
        assert np.allclose(r["time"][::stride], continuous["time"], atol=1e-12)
        errors.append(max(np.max(np.abs(r[n][::stride] - continuous[n]))
                          for n in ("plant.x", "plant.alpha")))
    errors = np.array(errors)
    assert np.all(np.diff(errors) < 0)
    order = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 0.9 < order < 1.1
    assert errors[-1] < 5e-4        # at 1 ms: ~2e-4 m in x


def test_continuous_metrics_agree_with_the_1ms_loop(smc_zoh):
    continuous = simulate_continuous(cases.smc_step(stop_time=6.0))
    a = metrics_from_result(continuous)
    b = metrics_from_result(smc_zoh)
    assert a["settling_time_x"] == pytest.approx(b["settling_time_x"], rel=1e-3)
    assert a["max_abs_alpha"] == pytest.approx(b["max_abs_alpha"], rel=1e-3)


@pytest.mark.parametrize("case, settling, swing", [
    (cases.pflc_step(l=0.5, m=0.5), 8.0, 0.033),
    (cases.pflc_step(l=2.0, m=0.5), 12.4, 0.033),
    (cases.zvdd_step(l=0.5, m=0.5), 6.8, 0.038),
], ids=["pflc-l0.5", "pflc-l2", "zvdd-x_ref-l0.5"])
def test_model_table_cases(case, settling, swing):
    """MODEL.md §8 (reconstruction column, 1 ms, defaults)."""
    m = metrics_from_result(simulate_fixed_step(case))
    assert m["settling_time_x"] == pytest.approx(settling, abs=0.05)
    assert m["max_abs_alpha"] == pytest.approx(swing, abs=0.0007)


def test_zvdd_on_x_ref_continuous_is_the_limit_of_the_loop():
    """The shaped reference as a known staircase in continuous time."""
    case = cases.zvdd_step(l=0.5, m=0.5, stop_time=3.0)
    continuous = simulate_continuous(case)
    loop = simulate_fixed_step(case)
    assert "shaper.y" in continuous.dtype.names
    assert np.max(np.abs(continuous["shaper.y"] - loop["shaper.y"])) < 1e-12
    assert np.max(np.abs(continuous["plant.x"] - loop["plant.x"])) < 1e-3


def test_shaper_on_fx_is_refused_in_continuous_time():
    with pytest.raises(ParameterError, match="delay differential equation"):
        simulate_continuous(cases.zvdd_step(position="fx", stop_time=1.0))


def test_altitude_integral_removes_the_steady_state_error():
    """§4.3 at +40 %: ~0.33 m error with kpz = 4, none with the integral on."""
    plain = metrics_from_result(simulate_fixed_step(cases.smc_uncertainty(1.4)))
    integral = metrics_from_result(simulate_fixed_step(cases.smc_uncertainty(1.4, kiz=2.0)))
    assert plain["steady_state_error_z"] == pytest.approx(-0.33, abs=0.01)
    assert abs(integral["steady_state_error_z"]) < 1e-3


def test_smc_singularity_raises_not_nan():
    """A large downward step drives fz below zero: the SMC refuses."""
    case = cases.smc_step(reference=ReferenceSpec(x_amplitude=1.0, z_amplitude=-100.0))
    for simulate in (simulate_fixed_step, simulate_continuous):
        with pytest.raises(ControlError, match="fz = .* <= 0"):
            simulate(case.with_step(1e-3, 1.0))


def test_slack_cable_raises_not_nan():
    """The PFLC has no such guard: the attitude loop flips the thrust down
    and the cable goes slack, which the plant refuses as its FMU does."""
    case = cases.pflc_step(reference=ReferenceSpec(x_amplitude=1.0, z_amplitude=-10.0),
                           stop_time=2.0)
    with pytest.raises(SlackCableError, match="cable tension .* <= 0") as info:
        simulate_fixed_step(case)
    assert isinstance(info.value, SimulationError)
    assert "plant" in str(info.value)


def test_invalid_parameters_name_the_component():
    with pytest.raises(ParameterError, match="horizontal.*k_lambda"):
        simulate_fixed_step(replace(cases.smc_step(), smc=cases.SMCGains(k_lambda=-1.0)))
    with pytest.raises(ParameterError, match="plant.*l must be > 0"):
        simulate_fixed_step(replace(cases.smc_step(), plant=cases.PlantParameters(l=0.0)))


# -- against a Gauss–Seidel co-simulation of the FMUs ---------------------------

_STATE = list(STATE_NAMES)


class _FMU:
    def __init__(self, path, name, parameters):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        types = {v.name: v.type for v in md.modelVariables}
        self.directory = extract(str(path))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.directory,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for k, v in parameters.items():
            if types[k] == "Integer":
                self.fmu.setInteger([self.vr[k]], [int(v)])
            else:
                self.fmu.setReal([self.vr[k]], [float(v)])
        self.fmu.exitInitializationMode()

    def set(self, **values):
        self.fmu.setReal([self.vr[k] for k in values], list(values.values()))

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.directory, ignore_errors=True)


def _cosimulate(fmu_paths, case, shaper=False):
    """The paper's Gauss–Seidel scheme over the FMUs, step by step by hand."""
    p, mp = case.plant, case.model
    model = dict(M=mp.M, m=mp.m, l=mp.l)
    parts = {
        "plant": _FMU(fmu_paths["QuadrotorPendulum"], "plant", p._asdict()),
        "reference": _FMU(fmu_paths["Reference"], "reference", {}),
        "altitude": _FMU(fmu_paths["AltitudeFL"], "altitude", model),
        "attitude": _FMU(fmu_paths["AttitudeFL"], "attitude", {"J": mp.J}),
    }
    if case.horizontal == "smc":
        parts["horizontal"] = _FMU(fmu_paths["HorizontalSMC"], "horizontal",
                                   dict(model, k_lambda=case.smc.k_lambda))
    else:
        parts["horizontal"] = _FMU(fmu_paths["HorizontalPD"], "horizontal", model)
    if shaper:
        s = case.shaper
        parts["shaper"] = _FMU(fmu_paths["InputShaper"], "shaper",
                               dict(omega=s.omega, zeta=s.zeta, order=s.order))
    h, n = case.step, case.steps
    rows = []
    fx_delayed = 0.0
    try:
        for k in range(n + 1):
            t = k * h
            x, z, th, a, dx, dz, dth, da = parts["plant"].get(*_STATE)
            xr, dxr, ddxr, zr, dzr, ddzr = parts["reference"].get(
                "x_ref", "dx_ref", "ddx_ref", "z_ref", "dz_ref", "ddz_ref")
            if shaper:
                parts["shaper"].set(u=xr)
                xr = parts["shaper"].get("y")[0]
            parts["altitude"].set(z=z, dz=dz, alpha=a, dalpha=da, fx=fx_delayed, z_ref=zr,
                                  dz_ref=dzr, ddz_ref=ddzr)
            fz = parts["altitude"].get("fz")[0]
            parts["horizontal"].set(x=x, dx=dx, alpha=a, dalpha=da, fz=fz, x_ref=xr,
                                    dx_ref=dxr, ddx_ref=ddxr)
            fx = parts["horizontal"].get("fx")[0]
            parts["attitude"].set(fx=fx, fz=fz, theta=th, dtheta=dth)
            f, tau = parts["attitude"].get("f", "tau")
            parts["plant"].set(f=f, tau=tau)
            tension = parts["plant"].get("cable_tension")[0]
            rows.append((t, x, a, z, fz, fx, tension))
            if k == n:
                break
            for part in parts.values():
                part.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)  # raises on error
            fx_delayed = fx
    finally:
        for part in parts.values():
            part.close()
    return np.array(rows)


@pytest.mark.parametrize("case, shaper", [
    (cases.smc_step(stop_time=1.5), False),
    (cases.zvdd_step(l=0.5, m=0.5, stop_time=1.5), True),
], ids=["smc", "zvdd-x_ref"])
def test_fixed_step_is_the_gauss_seidel_cosimulation(fmu_paths, case, shaper):
    """The same functions, the same order: the FMUs' run and the monolithic
    fixed-step loop agree to rounding (the ZOH reference to the RK4 error)."""
    cosim = _cosimulate(fmu_paths, case, shaper)
    mono = simulate_fixed_step(case)
    for j, name in enumerate(("time", "plant.x", "plant.alpha", "plant.z", "altitude.fz",
                              "horizontal.fx", "plant.cable_tension")):
        assert np.max(np.abs(cosim[:, j] - mono[name])) < 1e-12, name


def test_zvdd_on_fx_overshoots_as_model_md_says():
    """MODEL.md §5c: shaping fx inside the loop gives ~27 % overshoot."""
    result = simulate_fixed_step(cases.zvdd_step(l=0.5, m=0.5, position="fx"))
    assert "shaper.y" in result.dtype.names
    m = metrics_from_result(result)
    assert m["overshoot_x_percent"] == pytest.approx(27.0, abs=1.0)
