"""The first run and the contributor's loop (issue 24):
``python benchmarks/contributor.py`` (or ``benchmarks/run.py
--contributor-only``), each figure beside its target:

* ``quadload paper`` on a fresh clone with an empty cache (a new machine's
  first run, README command 1: the FMUs and archives the paper needs built,
  unpacked, the compiled helpers and every monolithic reference computed,
  matplotlib's font cache made), warm (the cache that run left), and after
  adding a controller (a copy of the tree with one more controller in the
  four files of README "Add a controller", built by ``quadload build``, the
  warm cache copied) — and that the three give the same results.json (but the
  added controller's entries), figures and GIF bytes;
* editing one law (``control/pd.py``) in a copy of the tree: what
  ``quadload build`` rebuilds and how long it takes;
* the fast subset, ``pytest -m "not slow and not interop" -n 2``: wall and
  CPU time;
* start-up: a warm 10-step run of ``smc_step_native`` and of ``smc_step``
  (``benchmarks/whole.py``'s rows, minimum of ``--repeat``).

Children run as users run them (``PYTHONDONTWRITEBYTECODE`` removed). The
machine is shared: each row records the load average at its start, and the
CPU time of its children beside the wall time.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Optional

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from whole import child_env, timed  # noqa: E402

#: (row, target [s]) of the table
TARGETS = {"paper_cold": 45.0, "paper_warm": 20.0, "paper_after_adding": 30.0,
           "edit_one_law_build": 15.0, "fast_subset": 60.0,
           "start_native": 0.4, "start_python": 0.5}
#: the controller the "after adding" row adds: the LQR's law under another
#: name (a declaration and a scenario, as README "Add a controller" says)
ADDED_DECLARATION = '''"""A second LQR, added by benchmarks/contributor.py."""
from .lqr import HorizontalLQR


class HorizontalLQRBench(HorizontalLQR):
    description = "LQR added by the benchmark"
'''
ADDED_SCENARIO = '''
lqr_bench = closed_loop("HorizontalLQRBench")
lqr_bench_step = scenario("lqr_bench_step", "the benchmark's added controller", lqr_bench,
                          {**lqr_bench.matched(1.0, 0.4), **STEP}, stop_time=25.0,
                          compared=True)
'''


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _run(argv: List[str], env: Dict[str, str], cwd: Path = ROOT) -> Dict[str, float]:
    """Wall and CPU seconds of one child (a failing child raises)."""
    load = os.getloadavg()[0]
    cpu, started = _children_cpu(), time.perf_counter()
    done = subprocess.run(argv, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({done.returncode}):\n"
                           f"{(done.stdout + done.stderr)[-3000:]}")
    return {"wall": wall, "cpu": _children_cpu() - cpu, "load": load}


def _copy_tree(target: Path, built: bool = True) -> Path:
    """The package, scenario sources and (``built``) the built FMUs and
    archives: a project. Without them it is what a clone holds."""
    shutil.copytree(ROOT / "src", target / "src", ignore=shutil.ignore_patterns("__pycache__"))
    products = () if built else ("*.fmu", "*.ssp")
    shutil.copytree(ROOT / "ssp", target / "ssp", ignore=shutil.ignore_patterns(*products))
    shutil.copytree(ROOT / "fmus", target / "fmus", ignore=shutil.ignore_patterns(*products))
    return target


def _env_of(project: Path, cache: Path) -> Dict[str, str]:
    return child_env(PYTHONPATH=str(project / "src"), QUADLOAD_HOME=str(project),
                     QUADLOAD_CACHE_DIR=str(cache))


def _outputs(out: Path) -> Dict[str, bytes]:
    return {p.name: p.read_bytes() for p in out.iterdir()
            if p.name not in ("report.md", "timings.json")}


def _same_but_added(base: Dict[str, bytes], added: Dict[str, bytes]) -> bool:
    """The figures and GIF the same bytes; every number of results.json the
    same once the added controller's run and rows are left out (and the
    extremes over all runs, which the added run may tie)."""
    if set(base) != set(added) or any(base[n] != added[n] for n in base if n != "results.json"):
        return False
    ours, theirs = (json.loads(d["results.json"]) for d in (base, added))
    run = "controllers/lqr_bench_step"
    theirs["runs"].pop(run, None)
    for results in (ours, theirs):
        beyond = results["beyond"]
        beyond["controllers"] = [r for r in beyond["controllers"] if r["run"] != run]
        beyond["limits"]["rows"] = [r for r in beyond["limits"]["rows"] if r["run"] != run]
        beyond["limits"].pop("paper_runs")
    return ours == theirs


def paper(work: Path) -> Dict[str, object]:
    """The three paper rows (see the module docstring)."""
    project = _copy_tree(work / "project", built=False)
    cache = work / "cache"
    env = dict(_env_of(project, cache), MPLCONFIGDIR=str(work / "matplotlib"))
    command = [sys.executable, "-m", "quadload.cli", "paper", "--no-progress", "--out"]
    rows = {"paper_cold": _run(command + [str(work / "cold")], env)}
    rows["paper_warm"] = _run(command + [str(work / "warm")], env)
    # the rest of the tree built, as a contributor's checkout is before an edit
    _run([sys.executable, "-m", "quadload.cli", "build"], env)
    added = project / "src" / "quadload"
    (added / "components" / "models" / "lqr_bench.py").write_text(ADDED_DECLARATION)
    catalog = added / "scenarios" / "catalog.py"
    text = catalog.read_text()
    marker = "#: every shipped scenario, by name"
    catalog.write_text(text.replace(marker, ADDED_SCENARIO.lstrip() + "\n" + marker))
    rows["build_after_adding"] = _run([sys.executable, "-m", "quadload.cli", "build"], env)
    rows["paper_after_adding"] = _run(command + [str(work / "added")], env)
    cold, warm, after = (_outputs(work / d) for d in ("cold", "warm", "added"))
    rows["same_bytes"] = cold == warm and _same_but_added(cold, after)
    return rows


def edit_one_law(work: Path) -> Dict[str, object]:
    """Edit ``control/pd.py`` in a copy of the tree; what ``quadload build`` rebuilds."""
    project = _copy_tree(work / "law")
    env = _env_of(project, work / "law-cache")
    build = [sys.executable, "-m", "quadload.cli", "build"]
    _run(build, env)

    def snapshot():
        files = [*(project / "fmus").glob("*.fmu"), *(project / "ssp").glob("*.ssp")]
        return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in files}
    before = snapshot()
    law = project / "src" / "quadload" / "control" / "pd.py"
    law.write_text(law.read_text() + "\n# edited by benchmarks/contributor.py\n")
    row = _run(build, env)
    after = snapshot()
    rebuilt = sorted(n for n in after if after[n] != before.get(n))
    row["rebuilt_fmus"] = [n for n in rebuilt if n.endswith(".fmu")]
    row["rebuilt_archives"] = [n for n in rebuilt if n.endswith(".ssp")]
    return {"edit_one_law_build": row}


def fast_subset() -> Dict[str, object]:
    env = child_env(PYTHONPATH=str(ROOT / "src"))
    command = [sys.executable, "-m", "pytest", "-m", "not slow and not interop", "-n", "2",
               "-q", "-p", "no:cacheprovider"]
    _run(command + ["--co"], env)              # byte code written, as on a second run
    return {"fast_subset": _run(command, env)}


def start_up(repeat: int) -> Dict[str, object]:
    """Minimum of ``repeat`` warm 10-step runs of each edition."""
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = child_env(QUADLOAD_CACHE_DIR=str(Path(tmp) / "cache"),
                        PYTHONPATH=str(ROOT / "src"))
        for key, scenario in (("start_native", "smc_step_native"), ("start_python", "smc_step")):
            argv = [sys.executable, "-m", "quadload.cli", "run", scenario, "--stop-time", "0.01",
                    "--no-progress", "-o", str(Path(tmp) / "r.csv")]
            timed(argv, env)                    # the cache filled: warm from here on
            load = os.getloadavg()[0]
            walls = [timed(argv, env)[0] for _ in range(repeat)]
            rows[key] = {"wall": min(walls), "median": sorted(walls)[len(walls) // 2],
                         "load": load}
    return rows


def measure(repeat: int = 5, skip=()) -> Dict[str, object]:
    rows: Dict[str, object] = {}
    with tempfile.TemporaryDirectory(prefix="quadload-contributor-") as tmp:
        work = Path(tmp)
        if "start" not in skip:
            rows.update(start_up(repeat))
        if "law" not in skip:
            rows.update(edit_one_law(work))
        if "tests" not in skip:
            rows.update(fast_subset())
        if "paper" not in skip:
            rows.update(paper(work))
    for key, target in TARGETS.items():
        if key in rows:
            rows[key]["target"] = target
            rows[key]["met"] = rows[key]["wall"] <= target
    return rows


def markdown(rows: Dict[str, object]) -> str:
    lines = ["| what | wall [s] | CPU [s] | load at start | target [s] | |", "|---|---:|---:|---:|---:|---|"]
    for key, row in rows.items():
        if not isinstance(row, dict) or "wall" not in row:
            continue
        cpu = f"{row['cpu']:.1f}" if "cpu" in row else ""
        target = f"{row['target']:g}" if "target" in row else ""
        met = "" if "met" not in row else ("met" if row["met"] else "NOT MET")
        lines.append(f"| {key} | {row['wall']:.2f} | {cpu} | {row['load']:.1f} | {target} | {met} |")
    law = rows.get("edit_one_law_build")
    if isinstance(law, dict):
        lines.append(f"\nEditing control/pd.py rebuilt {', '.join(law['rebuilt_fmus']) or 'no FMU'}"
                     f" and {', '.join(law['rebuilt_archives']) or 'no archive'}.")
    if "same_bytes" in rows:
        lines.append(f"Cold, warm and after adding: same results.json (but the added "
                     f"controller), figures and GIF bytes: {rows['same_bytes']}.")
    return "\n".join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--skip", default="", help="comma-separated: start, law, tests, paper")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    rows = measure(args.repeat, {s.strip() for s in args.skip.split(",") if s.strip()})
    print(markdown(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
