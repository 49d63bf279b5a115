"""The runs the benchmark times, one function per engine. Each returns a dict
with ``wall`` (seconds, end to end: loading the FMUs, initialising, stepping,
collecting the recording), ``loop`` where the engine lets it be separated
(the step loop alone) and ``series``: ``{"time", "plant.x", "plant.z",
"plant.alpha"}`` NumPy arrays for the accuracy check.
"""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, Optional

import numpy as np

from quadload.master import RunOptions, run_system
from quadload.master.observers import Observer

SERIES = ("plant.x", "plant.z", "plant.alpha")


class LoopTimer(Observer):
    """Times the master's step loop: ``start`` is called right before the
    first step, ``finish`` right after the last (it samples nothing, so it
    costs nothing per step)."""

    def start(self, names, values):
        self.started = time.perf_counter()

    def finish(self, complete):
        self.seconds = time.perf_counter() - self.started


def _series_of(result: np.ndarray) -> Dict[str, np.ndarray]:
    return {"time": np.asarray(result["time"]), **{n: np.asarray(result[n]) for n in SERIES}}


# -- quadload ----------------------------------------------------------------------

def master(system, step: float, stop: float, algorithm: str, keep_series: bool = False,
           **options) -> Dict[str, object]:
    """``run_system`` recording every output (the default), timed."""
    timer = LoopTimer()
    started = time.perf_counter()
    run = run_system(system, RunOptions(step_size=step, stop_time=stop, algorithm=algorithm,
                                        observers=[timer], **options))
    wall = time.perf_counter() - started
    if not run.complete:
        raise RuntimeError(f"quadload {algorithm} failed: {run.error}")
    out = {"wall": wall, "loop": timer.seconds, "steps": run.steps_done}
    if keep_series and run.result is not None:
        out["series"] = _series_of(run.result)
    return out


def monolithic(case, keep_series: bool = False) -> Dict[str, object]:
    from quadload.analysis import monolithic as mono
    started = time.perf_counter()
    result = mono.simulate_fixed_step(case)
    wall = time.perf_counter() - started
    out = {"wall": wall, "loop": wall}
    if keep_series:
        out["series"] = _series_of(result)
    return out


# -- libcosim ----------------------------------------------------------------------

def libcosim_available() -> Optional[str]:
    try:
        import libcosimpy  # noqa: F401
    except ImportError as exc:
        return f"libcosimpy not installed ({exc}): pip install libcosimpy"
    return None


def libcosim(archive: Path, step: float, stop: float, keep_series: bool = False) -> Dict[str, object]:
    """``CosimExecution.from_ssp_file`` on the archive, a time-series observer
    on every Real output (what the master records), ``simulate_until``."""
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    h_ns = int(round(step * 1e9))
    n = int(round(stop / step))
    started = time.perf_counter()
    ex = CosimExecution.from_ssp_file(str(archive), step_size=h_ns)
    index = {s.name.decode(): s.index for s in ex.slave_infos()}
    observer = CosimObserver.create_time_series(buffer_size=n + 10)
    ex.add_observer(observer)
    refs = {}
    for name, i in index.items():
        for v in ex.slave_variables(i):
            if (v.causality == CosimVariableCausality.OUTPUT.value
                    and v.type == CosimVariableType.REAL.value):
                observer.start_time_series(i, v.reference, CosimVariableType.REAL)
                refs[f"{name}.{v.name.decode()}"] = (i, v.reference)
    loop_started = time.perf_counter()
    if not ex.simulate_until(target_time=int(round(stop * 1e9))):
        raise RuntimeError("libcosim: simulate_until failed")
    loop = time.perf_counter() - loop_started
    series = {}
    for name in SERIES if keep_series else SERIES[:1]:
        i, vr = refs[name]
        steps, times, values = _real_samples(observer, i, vr, n + 5)
        series[name] = np.array(values)
        series["time"] = np.array(times) * 1e-9
    wall = time.perf_counter() - started
    del ex
    out = {"wall": wall, "loop": loop, "steps": len(series["time"]) - 1}
    if keep_series:
        out["series"] = series
    return out


def _real_samples(observer, slave: int, vr: int, n: int):
    """Every sample from step 0 (``time_series_real_samples`` drops the last one)."""
    from libcosimpy._internal import libcosimc, wrap_function
    from libcosimpy.CosimObserver import CosimObserver
    f = wrap_function(lib=libcosimc(), funcname="cosim_observer_slave_get_real_samples",
                      argtypes=[ctypes.POINTER(CosimObserver), ctypes.c_int, ctypes.c_uint32,
                                ctypes.c_int64, ctypes.c_size_t, ctypes.POINTER(ctypes.c_double),
                                ctypes.POINTER(ctypes.c_int64), ctypes.POINTER(ctypes.c_int64)],
                      restype=ctypes.c_int64)
    values, steps, times = (ctypes.c_double * n)(), (ctypes.c_int64 * n)(), (ctypes.c_int64 * n)()
    got = f(observer.ptr(), slave, vr, 0, n, values, steps, times)
    if got < 0:
        raise RuntimeError("libcosim: no samples")
    return list(steps[:got]), list(times[:got]), list(values[:got])


# -- Ecos --------------------------------------------------------------------------

def ecos_binary() -> Optional[Path]:
    try:
        import ecospy
    except ImportError:
        return None
    path = Path(ecospy.__file__).parent / "binaries" / "ecos"
    return path if path.exists() else None


def ecos_available() -> Optional[str]:
    if ecos_binary() is None:
        return "ecospy not installed: pip install ecospy"
    if not any(Path(d, "libtbb.so.12").exists() for d in
               ("/usr/lib/x86_64-linux-gnu", "/lib/x86_64-linux-gnu", "/usr/lib", "/usr/local/lib")):
        return "libtbb.so.12 missing: apt-get install -y libtbb12"
    return None


def ecos(archive: Path, step: float, stop: float, parallel: bool = True,
         keep_series: bool = False, parameter_set: str = "default") -> Dict[str, object]:
    """``ecos simulate`` on the archive (its default CSV of every variable, in a
    private working and temporary directory). The wheel ships the binary
    without the exec bit: it runs through the dynamic loader."""
    work = Path(tempfile.mkdtemp(prefix="quadload-ecos-"))
    try:
        command = ["/lib64/ld-linux-x86-64.so.2", str(ecos_binary()), "simulate",
                   "--path", str(Path(archive).resolve()), "--stepSize", repr(step),
                   # the stop test uses the accumulated time: half a step more
                   # gives round(stop / step) steps
                   "--stopTime", repr(stop + step / 2), "--parameterSet", parameter_set,
                   "--logLevel", "warn"]
        if not parallel:
            command.append("--noParallel")
        started = time.perf_counter()
        done = subprocess.run(command, cwd=work, env=dict(os.environ, TMPDIR=str(work)),
                              capture_output=True, text=True)
        wall = time.perf_counter() - started
        if done.returncode != 0:
            raise RuntimeError(f"ecos failed (rc {done.returncode}): {done.stderr[-500:]}")
        csv = work / (Path(archive).stem + ".csv")
        out: Dict[str, object] = {"wall": wall, "loop": None}
        if keep_series:
            with open(csv) as f:
                header = [c.strip().replace("::", ".").split("[")[0] for c in f.readline().split(",")]
            wanted = ["iterations"] + list(SERIES)
            columns = [header.index(c) for c in wanted]
            data = np.loadtxt(csv, delimiter=",", skiprows=1, usecols=columns, ndmin=2)
            series = {"time": data[:, 0] * step}
            for j, name in enumerate(SERIES, start=1):
                series[name] = data[:, j]
            out["series"] = series
            out["steps"] = len(data) - 1
        return out
    finally:
        shutil.rmtree(work, ignore_errors=True)


# -- memory / long runs (in a child process) ---------------------------------------

def child_run(archive: str, step: float, stop: float, algorithm: str, keep_in_memory: bool,
              output_interval: Optional[float], csv: Optional[str]) -> Dict[str, object]:
    """One master run in a fresh interpreter: wall time and peak memory (the
    child's peak resident set, ``VmHWM``: the whole process, interpreter,
    FMUs and recording included)."""
    code = (
        "import json, sys, time\n"
        "def hwm():\n"
        "    # VmHWM: peak RSS of this process image (ru_maxrss would include the\n"
        "    # parent's RSS at fork: Linux keeps it across execve)\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('VmHWM:'):\n"
        "            return int(line.split()[1]) / 1024\n"
        "import quadload.scenarios as s\n"
        "from quadload.master import RunOptions, run_system\n"
        "a = json.loads(sys.argv[1])\n"
        "with s.open_system(a['archive']) as system:\n"
        "    before = hwm()\n"
        "    t = time.perf_counter()\n"
        "    r = run_system(system, RunOptions(step_size=a['step'], stop_time=a['stop'],\n"
        "        algorithm=a['algorithm'], keep_in_memory=a['keep'],\n"
        "        output_interval=a['interval'], csv=a['csv']))\n"
        "    wall = time.perf_counter() - t\n"
        "    rows = len(r.result) if r.result is not None else None\n"
        "print(json.dumps({'wall': wall, 'complete': r.complete, 'rows': rows,\n"
        "                  'peak_rss_mb': hwm(), 'rss_before_run_mb': before}))\n"
    )
    import json
    args = {"archive": archive, "step": step, "stop": stop, "algorithm": algorithm,
            "keep": keep_in_memory, "interval": output_interval, "csv": csv}
    done = subprocess.run([sys.executable, "-c", code, json.dumps(args)], capture_output=True,
                          text=True)
    if done.returncode != 0:
        raise RuntimeError(f"child run failed (rc {done.returncode}): {done.stderr[-800:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if csv and Path(csv).exists():
        result["csv_mb"] = Path(csv).stat().st_size / 2 ** 20
    return result
