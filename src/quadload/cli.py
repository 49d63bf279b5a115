"""``quadload`` command line: thin — parse, call, report.

    quadload build [--force] [--ssp-version 1.0|2.0]
    quadload info SSP
    quadload run SSP [--stop-time T] [--step H] [--algorithm gauss-seidel|jacobi]
                     [--parameter-set NAME] [--set comp.var=value ...]
                     [--change T:comp.var=value ...] [--delay START=END ...]
                     [--loops delay|solve] [--loop-tolerance TOL] [--loop-iterations N]
                     [--step-control doubling] [--min-step H] [--max-step H]
                     [--loop auto|python|compiled] [--real-time [FACTOR]] [-v]
                     [--integrator [COMP=]rk4[:N]|cvode[:TOL] ...] [--tolerance TOL]
                     [--output results.csv|.parquet|.npz|-] [--output-interval DT]
                     [--plot figure.png] [--metrics-json metrics.json|-]
    quadload paper [--out DIR]
    quadload sweep SPEC [--scheduler tcp://host:port] [--report]
    quadload animate RESULT.csv [--compare B.csv ...] [--labels ...] [--out flight.gif]
                     [--length L ...] [--scenario SSP[:SET] ...] [--speed S] [--fps F]
                     [--start T] [--stop T]
    quadload export SSP OUT.fmu [--parameter-set NAME] [--step H] [--stop-time T]
                     [--delay START=END ...]
    quadload export SSP OUT.ssp [--parameter-set NAME] [--set comp.var=value ...]
                     [--ssp-version 1.0|2.0]
    quadload check CANDIDATE.fmu (--as MODEL | --against OTHER.fmu | --vectors DIR)
                     [--map CAND=OURS ...] [--in SCENARIO:COMPONENT] [--tolerance RTOL[:ATOL]]
                     [--thorough] [--seed N] [--json FILE]
    quadload vectors [MODEL ...] -o DIR

``SSP`` is an ``.ssp`` archive, a directory holding ``SystemStructure.ssd``,
or the name of a shipped scenario (``smc_step``; its archive is built when
missing or stale). stdout is for data (``quadload.streams``): ``-`` as an
output is stdout, status lines ("wrote ...") go to stderr. Errors are one
line on stderr with a non-zero exit code; ``--debug`` shows the traceback.
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import List, Optional, Sequence

from . import __version__
from .errors import ParameterError, QuadloadError, printable
from .ssp.model import ALGORITHMS

EXIT_INTERRUPTED = 130
#: 128 + SIGPIPE, what a shell reports for a writer whose reader went away
EXIT_BROKEN_PIPE = 141


def _silence_stdout() -> None:
    """Point file descriptor 1 at /dev/null, so that the interpreter's last
    flush of a broken stdout does not print an error of its own."""
    import os
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _assignment(text: str, component: Optional[str] = None):
    """``component.variable=value`` as ``(key, value)``; with ``component`` (a
    system of one FMU) a bare ``variable=value`` is that component's."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if component is not None and key and "." not in key:
        key = f"{component}.{key}"
    if not sep or not key or "." not in key or not value.strip():
        raise ParameterError(f"malformed assignment {text!r}: expected component.variable=value", "--set")
    return key, value.strip()


def _delay(text: str):
    start, sep, end = text.partition("=")
    if not sep or "." not in start or "." not in end:
        raise ParameterError(f"malformed delay {text!r}: expected START=END, e.g. "
                             "horizontal.fx=altitude.fx", "--delay")
    return start.strip(), end.strip()


def _output_path(name: str) -> Path:
    """An output the user named, made absolute before any work (a command may
    change directory or start processes before it writes)."""
    return Path(name).absolute()


def _result_file(name: str, extension: str) -> Path:
    """``metrics.json`` for ``--metrics-json metrics`` (the suffix added when
    missing, but not to a device or FIFO: ``/dev/stdout``), absolute; the
    partial name is ``ResultFile``'s."""
    from .filekinds import is_special
    path = Path(name)
    if is_special(path):
        return path
    return _output_path(str(path.with_name(path.stem + (path.suffix or extension))))


def _log_to_stderr(record) -> None:
    """FMU warnings as they come (errors end the run and are reported once)."""
    if record.status == 1:
        print(f"quadload: {printable(str(record))}", file=sys.stderr)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as one line on stderr (not Python's file, line and source)."""
    print(f"quadload: warning: {printable(str(message))}", file=sys.stderr)


def _status(line: str) -> None:
    """A status line: on stderr (stdout is for data, ``quadload.streams``)."""
    print(printable(line), file=sys.stderr)


def _wrote(path: Path) -> None:
    _status(f"wrote {path}")


# -- commands ------------------------------------------------------------------

def cmd_build(args) -> int:
    from .scenarios import build_all
    from .master.float_text import build_library
    for kind, name, path in build_all(force=args.force, ssp_version=args.ssp_version):
        _status(f"{kind} {name}: {path}")
    library = build_library()        # the CSV formatter, in the user's cache (None: repr)
    if library is not None:
        _status(f"formatter float_text: {library}")
    from .build import BuildError
    from .compiled.library import build as build_loop
    try:                            # else built on first use, or the Python loop runs
        _status(f"loop native_loop: {build_loop()}")
    except (BuildError, OSError) as exc:
        _status(f"loop native_loop: not built ({str(exc).splitlines()[0]}); runs use the Python "
                "loop")
    return 0


def cmd_info(args) -> int:
    from .scenarios import open_system
    from .master.execution import describe
    with open_system(args.ssp) as system:
        print(describe(system))
    return 0


#: ``quadload run``'s result options: ``(option, args attribute, extension)``
_RESULTS = (("-o", "output", ".csv"), ("--metrics-json", "metrics_json", ".json"),
            ("--plot", "plot", ".png"))


def _stdout_option(args) -> Optional[str]:
    """The result option that writes to stdout (``-o -``, ``--metrics-json
    /dev/stdout``), if any; found before fd 1 is redirected."""
    from .streams import is_stdout
    found = [o for o, attribute, _ in _RESULTS
             if getattr(args, attribute) and is_stdout(getattr(args, attribute))]
    if len(found) > 1:
        raise ParameterError(f"{found[1]} writes to stdout, which {found[0]} already writes to; "
                             "choose a file for one of them", found[1])
    return found[0] if found else None


def _stdout_name(args, option: str) -> str:
    """The stdout as the user named it in ``option`` (``-`` is "stdout")."""
    from .streams import STDOUT
    name = getattr(args, next(a for o, a, _ in _RESULTS if o == option))
    return "stdout" if name == STDOUT else name


def _run_outputs(args, to_stdout: Optional[str], channel: Path) -> list:
    """``[(option, path, extension)]`` of the results ``quadload run`` writes,
    absolute, the one ``to_stdout`` into ``channel`` (each checked before the
    run, not after it)."""
    from .atomic import check_writable
    outputs = []
    for option, attribute, extension in _RESULTS:
        name = getattr(args, attribute)
        if not name:
            continue
        if option == to_stdout:
            path = channel
        else:
            path = _output_path(name) if option == "-o" else _result_file(name, extension)
        outputs.append((option, check_writable(path), extension))
    return outputs


def _run_options(args, csv: Optional[Path], single: Optional[str] = None):
    """The run's options; ``single``: the component of a system of one FMU."""
    from .master.configuration import parse_integrator_option
    from .master.execution import RunOptions
    from .master.inputs import read_input_file
    from .master.manipulators import parse_change
    return RunOptions(
        start_time=args.start_time, stop_time=args.stop_time, step_size=args.step,
        algorithm=args.algorithm,
        assignments=[_assignment(a, single) for a in args.set],
        changes=[parse_change(c) for c in args.change],
        delays=[_delay(d) for d in args.delay],
        loops=args.loops, loop_tolerance=args.loop_tolerance,
        loop_iterations=args.loop_iterations,
        step_control=args.step_control, min_step=args.min_step, max_step=args.max_step,
        integrators=[parse_integrator_option(i) for i in args.integrator],
        tolerance=args.tolerance,
        output_interval=args.output_interval,
        csv=csv, keep_in_memory=bool(args.plot or args.metrics_json or not args.output),
        progress=None if not args.no_progress else False,
        log=_log_to_stderr, allow_long_run=args.allow_long_run, loop=args.loop,
        inputs=read_input_file(args.input) if args.input else None,
        step_timeout=args.step_timeout,
    )


def _metrics(run) -> dict:
    """docs/model.md section 7 of ``run``, with how its loops were solved
    (``--loops solve``) and the steps it took (``--step-control``)."""
    from .analysis.metrics import metrics_from_result
    metrics = metrics_from_result(run.result)
    if run.loops:
        metrics["loops"] = run.loops
    if run.steps is not None:
        metrics["steps"] = run.steps
    return metrics


def run_title(system) -> str:
    """What ran: the system and its parameter set (plot titles, the summary)."""
    chosen = f"parameter set {system.parameter_set}" if system.parameter_set \
        else "default parameters"
    return f"{system.name}, {chosen}"


def _write_results(run, targets) -> List[str]:
    """The metrics JSON and the plot of ``run`` (complete or partial) through
    their ``ResultFile`` s; returns what was written and moved. A run that
    failed before it had two samples has no metrics and no plot."""
    if run.result is None or len(run.result) < 2:
        return []
    from .atomic import json_text
    lines = []
    for option, target in targets.items():
        if option == "--metrics-json":
            written = target.write_text(json_text(_metrics(run)), run.complete)
        else:
            from .experiments.plots import plot_responses
            written = target.write(lambda tmp: plot_responses(
                {run.system.name: run.result}, tmp, title=run_title(run.system)), run.complete)
        lines += [f"wrote {written}", *target.notes]
    return lines


#: the metrics of the table a run without -o prints: (key, label, unit)
SUMMARY = (("settling_time_x", "settling time x", "s"), ("overshoot_x_percent", "overshoot x", "%"),
           ("max_abs_alpha", "max |alpha|", "rad"), ("residual_alpha", "residual |alpha|", "rad"),
           ("settling_time_z", "settling time z", "s"), ("overshoot_z_percent", "overshoot z", "%"),
           ("steady_state_error_z", "steady-state error z", "m"),
           ("min_cable_tension", "min cable tension", "N"))


def metrics_table(metrics: dict) -> str:
    """``SUMMARY`` of ``metrics`` as aligned lines (4 significant digits; "-"
    where undefined: not settled, nothing commanded)."""
    width = max(len(label) for _, label, _ in SUMMARY)
    return "\n".join(f"{label:<{width}}  " + (f"{metrics[key]:.4g} {unit}" if metrics.get(key)
                                              is not None else "-")
                     for key, label, unit in SUMMARY)


def _print_summary(run, to_stdout: Optional[str]) -> None:
    """A run without -o: its metrics table, on stdout -- it is then the run's
    data, what the user reads or pipes (``| grep settling``) -- unless a
    result already went there (``--metrics-json -``): then on stderr."""
    try:
        table = metrics_table(_metrics(run))
    except (QuadloadError, ValueError) as exc:      # not a quadrotor, too short
        _status(f"quadload: no metrics table: {exc}")
        return
    print(table, file=sys.stderr if to_stdout else sys.stdout)


def _run_line(run) -> str:
    """The run's status line."""
    head = f"{run_title(run.system)}: {run.algorithm}"
    if run.steps is None:
        return (f"{head}, {run.steps_done} steps of {run.step_size:g} s to t = "
                f"{run.time_reached:g} s in {run.wall_time:.2f} s")
    steps = run.steps
    return (f"{head}, step control: {steps['accepted']} steps accepted, {steps['rejected']} "
            f"rejected and rolled back, {steps['forced']} at the minimum step above tolerance; "
            f"steps from {steps['smallest_step']:.3g} to {steps['largest_step']:.3g} s; to t = "
            f"{run.time_reached:g} s in {run.wall_time:.2f} s")


def cmd_run(args) -> int:
    from .streams import data_channel
    to_stdout = _stdout_option(args)
    with data_channel() as channel:
        run, lines, pacer = _run_to(args, to_stdout, channel)
    for line in lines:
        _status(line.replace(str(channel), _stdout_name(args, to_stdout)) if to_stdout else line)
    if run.error is not None:
        raise run.error
    _status(_run_line(run))
    for loop in run.loops:
        _status(_loop_line(loop))
    if pacer is not None:
        _status(pacer.summary())
    if not args.output:
        _print_summary(run, to_stdout)
    return 0


def _run_to(args, to_stdout: Optional[str], channel: Path):
    """Run with the results going where ``_run_outputs`` says; the run and
    its status lines (what was written and moved)."""
    from .atomic import ResultFile, refuse_aliases, result_output
    from .master.result_writers import companions
    from .master.result_writers import check_result_format
    from .master.supervised import run_isolated
    from .scenarios import inputs_of, open_system

    from .ssp.single import is_fmu
    results = _run_outputs(args, to_stdout, channel)
    outputs = [result_output(option, path, extension,
                             companions(path) if option == "-o" else ())
               for option, path, extension in results]
    read = [(Path(args.input), "the input file")] if args.input else []
    refuse_aliases(outputs, read)
    csv = next((path for option, path, _ in results if option == "-o"), None)
    pacer = _pacer(args)
    with open_system(args.ssp, parameter_set=args.parameter_set) as system:
        refuse_aliases(outputs, system.inputs + inputs_of(args.ssp) + read)
        options = _run_options(args, csv,
                               next(iter(system.components)) if is_fmu(args.ssp) else None)
        if pacer is not None:
            options.observers = [pacer]
        if csv is not None:
            check_result_format(csv)      # before the run, not after it
        targets = {option: ResultFile(path, extension) for option, path, extension in results
                   if option != "-o"}          # before the run: what is there is an earlier run's
        run = run_isolated(system, options)     # the FMUs in a worker process
    if args.verbose:
        _status(f"quadload: step loop: {run.loop}" + (f" ({run.loop_note})" if run.loop_note
                                                       else ""))
        for line in run.unchecked_units:
            _status(f"quadload: {line}")
    lines = [f"wrote {run.csv_path}"] if run.csv_path else []
    return run, lines + run.notes + _write_results(run, targets), pacer


def _pacer(args):
    """The ``--real-time`` observer (None without the option)."""
    if args.real_time is None:
        return None
    from .master.realtime import RealTime
    return RealTime(args.real_time)


def _loop_line(loop) -> str:
    """A solved loop in the run summary (``master.loops.LoopStatistics``)."""
    return (f"  loop {', '.join(loop['loop'])} (torn at {', '.join(loop['tears'])}): "
            f"{loop['points']} points, {loop['mean_iterations']:.2f} evaluations a point "
            f"(at most {loop['most_iterations']}), residual <= {loop['largest_residual']:.2g}")


def cmd_paper(args) -> int:
    from .experiments.paper import main as paper_main
    return paper_main(out=_output_path(args.out), step=args.step, progress=not args.no_progress,
                      edition="native" if args.native else args.edition)


def cmd_export(args) -> int:
    from .export import export
    from .scenarios import resolve
    out = export(resolve(args.ssp), _output_path(args.out), parameter_set=args.parameter_set,
                 step_size=args.step, stop_time=args.stop_time,
                 delays=[_delay(d) for d in args.delay],
                 assignments=[_assignment(a) for a in args.set], ssp_version=args.ssp_version)
    _wrote(out)
    return 0


def _per_run(values, n: int, option: str) -> list:
    """One value for every result, or one per result."""
    if not values:
        return [None] * n
    if len(values) == 1:
        return list(values) * n
    if len(values) != n:
        raise ParameterError(f"{len(values)} values for {n} results (give one, or one per "
                             "result)", option)
    return list(values)


def _scenario_geometry(text: str, plant: str):
    """``(l, r)`` the plant of ``SSP[:PARAMETER_SET]`` starts with."""
    from .api import parameters
    ssp, sep, parameter_set = text.rpartition(":")
    if not sep or not parameter_set or "/" in parameter_set or Path(text).exists():
        ssp, parameter_set = text, None
    values = parameters(ssp, parameter_set=parameter_set)
    if f"{plant}.l" not in values:
        raise ParameterError(f"the scenario has no {plant}.l", text)
    return float(values[f"{plant}.l"]), float(values.get(f"{plant}.r", 0.2))


def cmd_animate(args) -> int:
    import matplotlib
    matplotlib.use("Agg")
    from .experiments import flight as F
    from .experiments.animation import FlightAnimation, check_output
    from .result_files import read_result
    files = [args.result, *args.compare]
    for option in ("fps", "speed", "dpi", "swing_scale"):   # refused before reading anything
        F.positive(getattr(args, option), f"--{option.replace('_', '-')}")
    out = check_output(_output_path(args.out) if args.out
                       else _output_path(files[0]).with_suffix(".gif"))
    labels = args.labels or [Path(f).stem for f in files]
    if len(labels) != len(files):
        raise ParameterError(f"{len(labels)} labels for {len(files)} results", "--labels")
    lengths, arms, scenarios = (_per_run(v, len(files), o) for v, o in (
        (args.length, "--length"), (args.arm, "--arm"), (args.scenario, "--scenario")))
    flights = []
    for file, label, length, arm, scenario in zip(files, labels, lengths, arms, scenarios):
        result = read_result(file)
        if scenario is not None and (length is None or arm is None):
            l, r = _scenario_geometry(scenario, F.plant_prefix(result, file))
            length, arm = length if length is not None else l, arm if arm is not None else r
        flights.append(F.flight_from_result(result, label, length, arm, source=file))
    animation = FlightAnimation(flights, fps=args.fps, speed=args.speed, start=args.start,
                                stop=args.stop, dpi=args.dpi, swing_scale=args.swing_scale,
                                where=str(out))
    animation.write(out, progress=False if args.no_progress else None)
    times = animation.times
    _status(f"wrote {out} ({len(times)} frames at {args.fps:g} fps: t = {times[0]:g} .. "
            f"{times[-1]:g} s, {args.speed:g} simulated s per s)")
    return 0


def _tolerance(text: Optional[str]):
    if text is None:
        return None
    rtol, _, atol = text.partition(":")
    try:
        values = (float(rtol), float(atol) if atol else 0.0)
    except ValueError:
        raise ParameterError(f"malformed tolerance {text!r}: expected RTOL[:ATOL]", "--tolerance") from None
    if not all(v >= 0.0 for v in values) or values == (0.0, 0.0):
        raise ParameterError(f"tolerance {text!r}: RTOL and ATOL must be >= 0, not both 0",
                             "--tolerance")
    return values


def _scenario_component(text: Optional[str]):
    if text is None:
        return None
    scenario, sep, component = text.rpartition(":")
    if not sep or not scenario or not component:
        raise ParameterError(f"malformed {text!r}: expected SCENARIO:COMPONENT", "--in")
    return scenario, component


def cmd_check(args) -> int:
    from .atomic import check_writable, write_text
    from .check import check_fmu
    from .check.interface import parse_mapping
    try:
        mapping = parse_mapping(args.map)
    except ValueError as exc:
        raise ParameterError(str(exc), "--map") from None
    out = check_writable(_output_path(args.json)) if args.json else None
    if out is not None:
        refuse_inputs = [(Path(args.candidate), "the candidate FMU")]
        from .atomic import refuse_aliases, result_output
        refuse_aliases([result_output("--json", out, ".json")], refuse_inputs)
    report = check_fmu(args.candidate, as_=args.as_, against=args.against, mapping=mapping,
                       in_=_scenario_component(args.in_), tolerance=_tolerance(args.tolerance),
                       thorough=args.thorough, vectors=args.vectors, seed=args.seed)
    print(report.text())
    if out is not None:
        write_text(out, report.json())
        _wrote(out)
    return report.exit_code


def cmd_vectors(args) -> int:
    from .check.vectors import write_vectors
    from .components import registry
    models = args.models or list(registry.names())
    for model in models:
        try:
            registry.get(model)
        except KeyError as exc:
            raise ParameterError(str(exc.args[0]), model) from None
    out = _output_path(args.out)
    for model in models:
        _wrote(write_vectors(registry.get(model).name, out))
    return 0


def cmd_sweep(args) -> int:
    from .sweeps import main as sweep_main
    return sweep_main(args)


# -- parser ----------------------------------------------------------------------

def _add_animate(sub) -> None:
    p = sub.add_parser(
        "animate", help="animate a run (or several side by side) as GIF, MP4 or HTML",
        description="Draw the quadrotor (body at its pitch, rotors at ±r), the cable and the "
                    "payload at α, the payload's trace, the reference and x, z, α and the cable "
                    "tension, frame by frame, from a result of `quadload run -o` (CSV, Parquet "
                    "or NPZ). The cable length l is the one the run used (recorded in the "
                    "result: a CSV's sidecar RESULT.json) unless --length gives it or "
                    "--scenario names a scenario to take it from; a result from elsewhere needs "
                    "one of them or a plant.l column. The rotor arm r likewise (--arm, "
                    "--scenario, plant.r), else 0.2 m.",
        epilog="example (the result first, then the options): quadload animate smc.csv "
               "--compare pflc.csv zvdd.csv --labels SMC PFLC ZVDD --length 0.5 --stop 12 "
               "-o table4.gif")
    p.add_argument("result", metavar="RESULT", help="result file (.csv, .parquet or .npz)")
    p.add_argument("--compare", nargs="+", default=[], metavar="RESULT",
                   help="more results, drawn side by side with shared axes and time base")
    p.add_argument("--labels", nargs="+", metavar="LABEL",
                   help="panel titles, one per result (default: the file names)")
    p.add_argument("--out", "-o", metavar="FILE",
                   help=".gif, .mp4 (needs ffmpeg on PATH) or .html (default: RESULT as .gif)")
    p.add_argument("--length", nargs="+", type=float, metavar="METRES",
                   help="the plant's cable length l, one for all results or one per result")
    p.add_argument("--arm", nargs="+", type=float, metavar="METRES",
                   help="the rotor arm r (only the drawn size), one or one per result")
    p.add_argument("--scenario", nargs="+", metavar="SSP[:SET]",
                   help="the scenario (and parameter set) each result was run from, e.g. "
                        "smc_step:l05_m05_k05, to read l and r from; one or one per result")
    p.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per real second (default 1)")
    p.add_argument("--fps", type=float, default=20.0,
                   help="frames per second (default 20; GIF stores 1/100 s, so 10, 20, 25 or 50 "
                        "are exact)")
    p.add_argument("--start", type=float, help="first simulated time [s] (default: the results')")
    p.add_argument("--stop", type=float, help="last simulated time [s] (default: the results')")
    p.add_argument("--dpi", type=float, default=80.0, help="pixels per inch (default 80)")
    p.add_argument("--swing-scale", type=float, default=1.0, metavar="K",
                   help="draw the payload at K·α to make a small swing visible (default 1: "
                        "true scale; every frame says 'drawn ×K', the readout keeps α)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_animate)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="quadload", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"quadload {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("build", help="build the FMUs (fmus/) and SSP archives (ssp/*.ssp)")
    p.add_argument("--force", action="store_true", help="rebuild even when up to date")
    _add_ssp_version(p, "1.0")
    p.set_defaults(func=cmd_build)

    p = sub.add_parser("info", help="components, connections, parameter sets, step order and loops")
    p.add_argument("ssp", help=".ssp archive, directory with SystemStructure.ssd, or scenario name")
    p.set_defaults(func=cmd_info)

    p = _add_run(sub)
    _add_run_coupling(p)
    _add_run_outputs(p)
    _add_paper(sub)
    _add_export(sub)
    _add_animate(sub)
    _add_sweep(sub)
    _add_check(sub)
    _add_vectors(sub)
    return parser


def _add_check(sub) -> None:
    p = sub.add_parser("check", help="check an FMU as a replacement for one of our components",
                       description="Check CANDIDATE.fmu against a registry component (--as), "
                                   "another FMU (--against) or a test-vector folder (--vectors): "
                                   "interface, law on drawn points, FMI robustness, closed loop. "
                                   "Exit 0 all passed, 1 a check failed, 2 a bad input.")
    p.add_argument("candidate", metavar="CANDIDATE.fmu")
    p.add_argument("--as", dest="as_", metavar="MODEL", help="the registry component it replaces")
    p.add_argument("--against", metavar="OTHER.fmu", help="the FMU it replaces")
    p.add_argument("--vectors", metavar="DIR",
                   help="a folder of `quadload vectors` (FMI Cross-Check layout) to run it on")
    p.add_argument("--map", action="append", default=[], metavar="CAND=OURS",
                   help="the candidate's variable CAND plays our OURS (repeatable)")
    p.add_argument("--in", dest="in_", metavar="SCENARIO:COMPONENT",
                   help="check the swap as that scenario wires the component (needed variables, "
                        "names from its connections, its loops; the closed loop runs there)")
    p.add_argument("--tolerance", metavar="RTOL[:ATOL]",
                   help="the law's tolerance (default: the component's)")
    p.add_argument("--thorough", action="store_true",
                   help="10 000 points, longer call sequences, every scenario of the component")
    p.add_argument("--seed", type=int, default=21, help="seed of the drawn points (default 21)")
    p.add_argument("--json", metavar="FILE", help="write the full report as JSON")
    p.set_defaults(func=cmd_check)


def _add_vectors(sub) -> None:
    p = sub.add_parser("vectors", help="write FMI Cross-Check test vectors from our reference law")
    p.add_argument("models", nargs="*", metavar="MODEL", help="components (default: every one)")
    p.add_argument("-o", "--out", required=True, metavar="DIR",
                   help="DIR/<Model>/: <Model>_in.csv, <Model>_ref.csv, <Model>_ref.opt, ReadMe.md")
    p.set_defaults(func=cmd_vectors)


def _add_run(sub) -> argparse.ArgumentParser:
    """``quadload run``: the system, its times and values."""
    p = sub.add_parser("run", help="run a system structure, or one FMU as fmpy simulate does")
    p.add_argument("ssp", help=".ssp archive, directory with SystemStructure.ssd, scenario name, "
                              "or an .fmu (start, stop and step from its DefaultExperiment; "
                              "--set NAME=VALUE for its variables)")
    p.add_argument("--start-time", type=float, help="start time [s] (default: the SSD's)")
    p.add_argument("--stop-time", type=float, help="stop time [s] (default: the SSD's)")
    p.add_argument("--step", type=float, help="communication step [s] (default: the SSD's)")
    p.add_argument("--algorithm", choices=ALGORITHMS,
                   help="co-simulation algorithm (default: the SSD's, else gauss-seidel)")
    p.add_argument("--parameter-set", metavar="NAME", help="apply resources/NAME.ssv of the archive")
    p.add_argument("--set", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="set a start value (repeatable)")
    p.add_argument("--change", action="append", default=[], metavar="T:COMP.VAR=VALUE",
                   help="change an input or tunable parameter at time T (repeatable)")
    p.add_argument("--delay", action="append", default=[], metavar="START=END",
                   help="delay the connection START -> END by one step (breaks a loop)")
    p.add_argument("--input", metavar="FILE.csv",
                   help="drive free inputs from a CSV in FMPy's input format: time, then one "
                        "column per input (component.variable; a bare name for one FMU), "
                        "linear between rows for continuous inputs, held for discrete ones")
    p.set_defaults(func=cmd_run)
    return p


def _add_run_coupling(p) -> None:
    """``quadload run``: loops, step control, the step loop, integrators."""
    p.add_argument("--loops", metavar="delay|solve", default=None,
                   help="algebraic loops: delay (default: broken by the SSD's delayed "
                        "connections) or solve (iterated to --loop-tolerance at every point)")
    p.add_argument("--loop-tolerance", type=float, metavar="TOL",
                   help="--loops solve: residual of the tear variables, relative above 1 "
                        "(default 1e-10)")
    p.add_argument("--loop-iterations", type=int, metavar="N",
                   help="--loops solve: evaluations of a loop per point before the run stops "
                        "(default 50)")
    p.add_argument("--step-control", metavar="doubling", default=None,
                   help="choose the communication step by step doubling (rejected steps rolled "
                        "back with the FMU states) within --tolerance, --min-step, --max-step; "
                        "--step is the first step tried")
    p.add_argument("--min-step", type=float, metavar="H",
                   help="--step-control: shortest step [s] (default --step / 100)")
    p.add_argument("--max-step", type=float, metavar="H",
                   help="--step-control: longest step [s] (default 100 --step)")
    p.add_argument("--real-time", nargs="?", const="1", default=None, metavar="FACTOR",
                   help="pace the run to the wall clock, FACTOR times as fast (default 1); "
                        "points that could not keep up are counted and reported")
    p.add_argument("--loop", metavar="auto|python|compiled", default=None,
                   help="the step loop: compiled (in C, for native FMI 2.0 co-simulation FMUs; "
                        "refused with the reason when the system needs Python between steps), "
                        "python, or auto (default: compiled where it can run)")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="say which step loop ran and why, and which connections had no unit "
                        "conversion checked (on stderr)")
    p.add_argument("--integrator", action="append", default=[], metavar="[COMP=]METHOD[:ARG]",
                   help="how a model-exchange component is integrated: rk4[:SUBSTEPS] or "
                        "cvode[:TOLERANCE]; without COMP= every one (repeatable; default: the "
                        "SSD's ql:Integrator, else rk4 with 1 substep)")
    p.add_argument("--tolerance", type=float, metavar="TOL",
                   help="the run's relative tolerance: --step-control's (default 1e-4) and "
                        "CVODE's where --integrator gives none "
                        "(default: the SSD's, else 1e-6)")


def _add_run_outputs(p) -> None:
    """``quadload run``: what it writes."""
    p.add_argument("--output", "-o", metavar="FILE",
                   help="write the time series (time, comp.var, ...): .csv (with the run's "
                        "metadata in FILE.json), .parquet (pyarrow) or .npz "
                        "(numpy.load(FILE)['result']); - for a CSV on stdout. Without it the "
                        "run prints its metrics table")
    p.add_argument("--output-interval", type=float, metavar="DT",
                   help="record every DT seconds (a multiple of the step)")
    p.add_argument("--plot", metavar="PNG", help="plot x, z, alpha, theta and fx")
    p.add_argument("--metrics-json", metavar="JSON",
                   help="write the docs/model.md §7 metrics (- for stdout)")
    p.add_argument("--allow-long-run", action="store_true",
                   help="allow more than 10 million steps (the cap on a run)")
    p.add_argument("--step-timeout", type=float, metavar="SECONDS",
                   help="stop the run (exit 3, the partial result kept) when an FMU call has "
                        "not returned after SECONDS")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_paper(sub) -> None:
    p = sub.add_parser("paper", help="reproduce the paper's tables and figures")
    p.add_argument("--out", default="out/paper", help="output directory (default out/paper)")
    p.add_argument("--step", type=float, default=None, help="communication step [s] (default 1 ms)")
    p.add_argument("--edition", choices=("python", "native", "fmi3"), default="native",
                   help="the FMUs every scenario is made of (default native: C FMI 2.0, in the "
                        "compiled loop; python: the pythonfmu FMUs; fmi3: C FMI 3.0) - the same "
                        "bytes")
    p.add_argument("--native", action="store_true", help="the same as --edition native")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_paper)


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="export the closed loop as one FMU (an FMPy container FMU) "
                                      "or as an archive with a parameter set baked in")
    p.add_argument("ssp", help=".ssp archive, directory with SystemStructure.ssd, or scenario name")
    p.add_argument("out", metavar="OUT.fmu|OUT.ssp",
                   help="OUT.fmu: the loop as one FMU; OUT.ssp: a self-contained archive whose "
                        "component bindings hold the parameter set and --set values")
    p.add_argument("--parameter-set", metavar="NAME", help="apply resources/NAME.ssv first")
    p.add_argument("--set", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="a start value to bake in (.ssp only; repeatable)")
    p.add_argument("--step", type=float, help="the container's fixed step [s] (default: the SSD's)")
    p.add_argument("--stop-time", type=float, help="DefaultExperiment stop time (default: the SSD's)")
    p.add_argument("--delay", action="append", default=[], metavar="START=END",
                   help="delay the connection START -> END by one step (breaks a loop)")
    _add_ssp_version(p, None)
    p.set_defaults(func=cmd_export)


def _add_ssp_version(p, default) -> None:
    from .ssp.schema import SSP_VERSIONS
    p.add_argument("--ssp-version", choices=SSP_VERSIONS, default=default,
                   help="the SSP version of the archives' SSD and SSVs (default 1.0; 2.0 "
                        "also says FMI 3.0 types and arrays)")


def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="run a design study on Dask")
    p.add_argument("spec", nargs="?", help="sweep specification (YAML or TOML)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler (tcp://host:port)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: one per core; 0: serially in this process)")
    p.add_argument("--out", default=None, help="results file, .parquet or .csv (default from the spec)")
    p.add_argument("--report", action="store_true", help="write the plots of the results")
    p.add_argument("--max-points", type=int, default=None, metavar="N",
                   help="allow up to N points (default 10000: the cap on a sweep)")
    p.add_argument("--allow-long-run", action="store_true",
                   help="allow runs of more than 10 million steps (the cap on a run)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``quadload ARGV``: the exit code (0; 2 a bad input; 3 a failed run;
    128 + the signal's number when interrupted: 130 Ctrl-C, 143 SIGTERM,
    129 SIGHUP; 1 a bug)."""
    from .master.failures import stop_reason, terminating_signals
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with terminating_signals(), warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return args.func(args)
    except QuadloadError as exc:
        if args.debug:
            raise
        print(f"quadload: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt as exc:
        if args.debug:
            raise
        signum = getattr(exc, "signum", None)
        print(f"quadload: {stop_reason(signum)}", file=sys.stderr)
        return 128 + signum if signum else EXIT_INTERRUPTED
    except BrokenPipeError:         # the reader of stdout (-o /dev/stdout | head) stopped
        if args.debug:
            raise
        _silence_stdout()
        print("quadload: error: broken pipe: the reader of an output stopped reading",
              file=sys.stderr)
        return EXIT_BROKEN_PIPE
    except Exception as exc:  # a bug: still one line unless --debug
        if args.debug:
            raise
        first = str(exc).splitlines()[0] if str(exc) else ""
        print(f"quadload: internal error: {type(exc).__name__}: {printable(first)} (run with "
              "--debug for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
