"""Check a system structure against its FMUs' model descriptions.

``check_wiring(system, model_descriptions)`` raises the first problem as a
one-line ``file:line: element: reason`` error; ``wiring_errors`` lists them
all (for ``quadload info``). What is checked:

* each FMU is FMI 2.0 with a co-simulation interface and a binary for this
  platform (``binaries/<platform>/<modelIdentifier><ext>``);
* each SSD connector is a variable of the FMU with the matching causality,
  type and (when the SSD gives one) unit; an SSD input that is neither
  connected nor given a start value is dangling;
* connections run from an output to an input of known variables, the types
  agree, a transformation is only applied to Reals, units agree unless the
  connection converts (``ssc:LinearTransformation``, or the SSD's units);
  each input is driven at most once;
* parameter values (the SSD's bindings and every selectable parameter set)
  name variables that may be given a start value, with the FMU's type.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Dict, List, Mapping, Optional

from ..errors import ParameterError, QuadloadError, SSPError, WiringError
from .model import Connection, SystemStructure
from .reader import resolve_parameter_name

#: SSD connector kind -> FMI 2.0 causality it must have
_CAUSALITY = {"input": "input", "output": "output", "parameter": "parameter",
              "calculatedParameter": "calculatedParameter"}


def _platform_binary(md) -> str:
    from fmpy import platform, sharedLibraryExtension
    return f"binaries/{platform}/{md.coSimulation.modelIdentifier}{sharedLibraryExtension}"


def _has_file(source: Path, member: str) -> bool:
    if source.is_dir():                 # an unpacked FMU
        return (source / member).is_file()
    try:
        with zipfile.ZipFile(source) as zf:
            return member in zf.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def load_model_descriptions(system: SystemStructure) -> Dict[str, object]:
    """``{component: fmpy ModelDescription}``, each FMU read once."""
    from fmpy import read_model_description
    cache: Dict[Path, object] = {}
    result: Dict[str, object] = {}
    for name, comp in system.components.items():
        source = Path(comp.source)
        if source not in cache:
            where = comp.location or str(system.source)
            if not source.exists():
                raise SSPError(f"FMU {source.name} is missing", where)
            try:
                cache[source] = read_model_description(str(source))
            except Exception as exc:     # fmpy raises assorted errors for a broken FMU
                text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise SSPError(f"{source.name} is not a readable FMU: {text}", where) from None
        result[name] = cache[source]
    return result


def _unit_hint(md_a, unit_a: str, md_b, unit_b: str) -> str:
    """A suggested LinearTransformation when the FMUs' unit definitions make
    the units convertible."""
    def base(md, name):
        for unit in getattr(md, "unitDefinitions", ()) or ():
            if unit.name == name and unit.baseUnit is not None:
                b = unit.baseUnit
                dims = tuple(getattr(b, k, 0) or 0 for k in ("kg", "m", "s", "A", "K", "mol",
                                                            "cd", "rad"))
                return dims, float(b.factor or 1.0), float(b.offset or 0.0)
        return None
    a, b = base(md_a, unit_a), base(md_b, unit_b)
    if a is None or b is None:
        return ""
    if a[0] != b[0]:
        return " (different base units)"
    factor = a[1] / b[1]
    offset = (a[2] - b[2]) / b[1]
    return (f"; add <ssc:LinearTransformation factor=\"{factor:.12g}\" "
            f"offset=\"{offset:.12g}\"/> to convert")


def _a(word: str) -> str:
    return f"an {word}" if word[:1].lower() in "aeiou" else f"a {word}"


def _value_fits(fmu_type: str, given_type: str, value) -> bool:
    if fmu_type == given_type:
        return True
    return fmu_type == "Enumeration" and given_type == "Integer"


def wiring_errors(system: SystemStructure, model_descriptions: Mapping[str, object]
                  ) -> List[QuadloadError]:
    """Every problem found (see the module docstring), in a stable order."""
    errors: List[QuadloadError] = []
    variables: Dict[str, Dict[str, object]] = {}
    usable = set()

    for name, comp in system.components.items():
        where = comp.location or str(system.source)
        md = model_descriptions.get(name)
        if md is None:
            errors.append(SSPError(f"no model description for component {name!r}", where))
            continue
        fmu = Path(comp.source).name
        variables[name] = {v.name: v for v in md.modelVariables}
        if md.fmiVersion != "2.0":
            errors.append(WiringError(f"{fmu} is FMI {md.fmiVersion}; quadload runs FMI 2.0 "
                                      f"co-simulation FMUs", where))
            continue
        if md.coSimulation is None:
            errors.append(WiringError(f"{fmu} has no co-simulation interface (model exchange "
                                      f"only); quadload runs FMI 2.0 co-simulation FMUs", where))
            continue
        binary = _platform_binary(md)
        if not _has_file(Path(comp.source), binary):
            errors.append(WiringError(f"{fmu} has no binary for this platform ({binary})", where))
        usable.add(name)
        for conn in comp.connectors.values():
            cwhere = conn.location or where
            var = variables[name].get(conn.name)
            if var is None:
                errors.append(WiringError(f"connector {conn.name!r} is not a variable of {fmu}",
                                          cwhere))
                continue
            expected = _CAUSALITY.get(conn.kind)
            if expected is None:
                errors.append(WiringError(f"connector kind {conn.kind!r} has no FMI 2.0 "
                                          f"counterpart", cwhere))
            elif var.causality != expected:
                errors.append(WiringError(f"connector {conn.name!r} is declared {conn.kind} but "
                                          f"is {_a(var.causality)} of {fmu}", cwhere))
            if conn.type is not None and conn.type != var.type:
                errors.append(WiringError(f"connector {conn.name!r} is declared {conn.type} but "
                                          f"is {var.type} in {fmu}", cwhere))
            if conn.unit is not None and var.type == "Real" and conn.unit != (var.unit or None) \
                    and not (conn.unit == "1" and var.unit is None):
                errors.append(WiringError(f"connector {conn.name!r} is declared in unit "
                                          f"{conn.unit!r} but {fmu} gives {var.unit or 'none'!r}",
                                          cwhere))

    driven: Dict[str, Connection] = {}
    for c in system.connections:
        where = c.location or str(system.source)
        ends = []
        for comp_name, var_name, side in ((c.start_component, c.start_connector, "start"),
                                          (c.end_component, c.end_connector, "end")):
            if comp_name not in system.components:
                errors.append(WiringError(f"no component {comp_name!r}", where))
                ends.append(None)
                continue
            if comp_name not in usable:
                ends.append(None)
                continue
            var = variables[comp_name].get(var_name)
            if var is None:
                fmu = Path(system.components[comp_name].source).name
                errors.append(WiringError(f"{side} {comp_name}.{var_name}: {fmu} has no variable "
                                          f"{var_name!r}", where))
            ends.append(var)
        a, b = ends
        if a is None or b is None:
            continue
        if (a.causality, b.causality) != ("output", "input"):
            if a.causality == b.causality == "output":
                reason = "output-to-output connection"
            elif a.causality == b.causality == "input":
                reason = "input-to-input connection"
            elif (a.causality, b.causality) == ("input", "output"):
                reason = ("runs from an input to an output (swap startConnector and "
                          "endConnector)")
            else:
                reason = f"connects {_a(a.causality)} to {_a(b.causality)}"
            errors.append(WiringError(f"{reason}: connections run from an output to an input",
                                      where))
            continue
        if a.type != b.type:
            errors.append(WiringError(f"type mismatch: {c.start} is {a.type}, {c.end} is {b.type}",
                                      where))
        elif c.transformation is not None and a.type != "Real":
            errors.append(WiringError(f"a linear transformation on a {a.type} connection "
                                      f"(only Real values can be scaled)", where))
        elif a.type == "Real" and (a.unit or "1") != (b.unit or "1") and c.transformation is None:
            hint = _unit_hint(model_descriptions[c.start_component], a.unit,
                              model_descriptions[c.end_component], b.unit)
            errors.append(WiringError(f"unit mismatch: {c.start} is in {a.unit or '1'!r}, "
                                      f"{c.end} in {b.unit or '1'!r}, and the connection does not "
                                      f"say how to convert{hint}", where))
        first = driven.get(c.end)
        if first is not None:
            errors.append(WiringError(f"input {c.end} is driven twice: by {first.start} "
                                      f"({first.location or '?'}) and by {c.start}", where))
        else:
            driven[c.end] = c

    # dangling SSD inputs: declared, not connected, no start value given
    for name, comp in system.components.items():
        for conn in comp.connectors.values():
            if conn.kind == "input" and f"{name}.{conn.name}" not in driven \
                    and conn.name not in comp.parameters:
                errors.append(WiringError(f"input {name}.{conn.name} is dangling: neither "
                                          f"connected nor given a start value",
                                          conn.location or comp.location or str(system.source)))

    def check_value(comp_name: str, var_name: str, type_: str, value, where) -> None:
        if comp_name not in usable:
            return
        fmu = Path(system.components[comp_name].source).name
        var = variables[comp_name].get(var_name)
        if var is None:
            errors.append(ParameterError(f"{fmu} (component {comp_name!r}) has no variable "
                                         f"{var_name!r}", where))
            return
        # FMI 2.0: a start value may be set for inputs and parameters, and for
        # any non-constant variable with initial = exact or approx
        settable = var.variability != "constant" and (
            var.causality in ("parameter", "input") or var.initial in ("exact", "approx"))
        if not settable:
            errors.append(ParameterError(f"{comp_name}.{var_name} is {_a(var.variability)} "
                                         f"{var.causality} of {fmu} and cannot be given a value",
                                         where))
            return
        if not _value_fits(var.type, type_, value):
            errors.append(ParameterError(f"{comp_name}.{var_name} is {var.type} in {fmu} but is "
                                         f"given {_a(type_)} value", where))

    for name, comp in system.components.items():
        for var_name, (type_, value) in comp.parameters.items():
            where = comp.parameter_locations.get(var_name) or comp.location or str(system.source)
            check_value(name, var_name, type_, value, where)
    for pset in system.parameter_sets.values():
        if pset.name == system.parameter_set:
            continue                         # already applied, checked above
        for full, (type_, value) in pset.values.items():
            where = pset.locations.get(full) or str(pset.source or pset.name)
            try:
                comp_name, var_name = resolve_parameter_name(full, system.components, where)
            except ParameterError as exc:
                errors.append(exc)
                continue
            check_value(comp_name, var_name, type_, value, where)
    return errors


def check_wiring(system: SystemStructure, model_descriptions: Optional[Mapping[str, object]] = None
                 ) -> None:
    """Raise the first wiring problem of ``system`` (``WiringError``,
    ``ParameterError`` or ``SSPError``, one line naming file, line, element).
    ``model_descriptions`` defaults to reading each component's FMU."""
    if model_descriptions is None:
        model_descriptions = load_model_descriptions(system)
    errors = wiring_errors(system, model_descriptions)
    if errors:
        raise errors[0]
