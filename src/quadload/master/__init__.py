"""The co-simulation master: an *algorithm* decides who steps when
(``algorithm``), *observers* record (``observers``), *manipulators* change
values mid-run (``manipulators``); an *execution* owns the FMU instances and
runs the three (``execution``). ``graph`` orders the FMUs and finds loops."""

from .execution import RunOptions, RunResult, run_system, simulate  # noqa: F401
