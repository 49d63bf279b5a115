"""What every quadload FMU slave shares: its variable table, fast value
access, and a model description with units and output dependencies.

pythonfmu finds the slave class by the literal line ``class Name(Fmi2Slave):``
in the entry script, so the classes cannot inherit from a common base; the
class decorator ``component(VARIABLES)`` gives them what they share (the
variables, value access, the model description, default life-cycle methods).

Each slave keeps its variables as plain attributes and follows one protocol:

* ``_configure()`` validates the parameters (raising ``ValueError`` naming the
  variable) and precomputes what depends on them only. It runs at
  ``exit_initialization_mode`` and before the first evaluation after a
  parameter changed.
* ``_evaluate()`` recomputes the outputs from the current inputs and state. It
  runs lazily in ``get_real`` after an input changed or a step was taken, so
  outputs of a direct-feedthrough slave always answer to the inputs last set
  (FMI 2 co-simulation semantics) at the cost of one evaluation per step.
  An output that comes out NaN or infinite is an error, never returned.
* ``_setup()`` (optional) initialises the slave's own state at creation.
"""
from __future__ import annotations

import abc
import keyword
import os
import uuid
import weakref
from typing import Dict, Iterable, NamedTuple, Optional, Sequence, Tuple
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real

from .. import __version__
# Every FMU embeds this package, and Python keeps the first copy it imports
# for the whole process, while a host may delete that FMU's unpacked folder
# once the FMU is freed (libcosim does). Importing every law here, with the
# first FMU loaded, means a later FMU never has to find a module on disk in
# a folder that is gone.
from ..control import altitude, attitude, model, pd, pflc, reference, shaper, smc  # noqa: F401
from ..physics import plant  # noqa: F401

#: SI units used by quadload FMUs, as FMI 2 ``BaseUnit`` exponents.
UNITS: Dict[str, Dict[str, int]] = {
    "1": {},
    "m": {"m": 1},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "kg.m2": {"kg": 1, "m": 2},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "1/s3": {"s": -3},
}

#: Environment variable through which ``quadload.build`` passes the source
#: digest; the model description's GUID is derived from it, so an FMU built
#: from the same sources always has the same GUID.
DIGEST_ENV = "QUADLOAD_BUILD_DIGEST"
GUID_NAMESPACE = uuid.UUID("8f1d7a52-4b4e-4c1b-9d0c-51c0ad10ad00")


class Variable(NamedTuple):
    """One FMU variable. ``depends`` (outputs only) names the inputs the output
    depends on directly at the same communication point (empty: none)."""

    name: str
    causality: str                      # "parameter" | "input" | "output"
    unit: str
    description: str
    start: object = None
    variability: Optional[str] = None   # parameters: "fixed" (default) or "tunable"
    type: str = "Real"                  # "Real" | "Integer" | "Boolean"
    depends: Tuple[str, ...] = ()


def parameter(name, start, unit, description, tunable=False, type="Real") -> Variable:
    return Variable(name, "parameter", unit, description, start,
                    "tunable" if tunable else "fixed", type)


def input_(name, start, unit, description) -> Variable:
    return Variable(name, "input", unit, description, start)


def output(name, unit, description, depends: Iterable[str] = ()) -> Variable:
    return Variable(name, "output", unit, description, depends=tuple(depends))


_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input,
              "output": Fmi2Causality.output}
_VARIABILITY = {"fixed": Fmi2Variability.fixed, "tunable": Fmi2Variability.tunable,
                "continuous": Fmi2Variability.continuous, "discrete": Fmi2Variability.discrete}
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


#: The slave created last under each instance name, for the FMU's binary
#: (fmi2_guard.c), which takes it out right after pythonfmu created it and
#: then calls get_real/set_real/do_step directly instead of through
#: pythonfmu's slower glue. Weak: a slave nobody takes (pythonfmu's builder
#: makes one) is not kept alive by it.
_BY_INSTANCE_NAME: "weakref.WeakValueDictionary[str, Fmi2Slave]" = weakref.WeakValueDictionary()


def declare(slave: Fmi2Slave, variables: Sequence[Variable]) -> None:
    """Create the attributes and register the FMI variables of ``slave``."""
    _BY_INSTANCE_NAME[slave.instance_name] = slave
    slave._variables = tuple(variables)
    reals: Dict[int, str] = {}
    names = []
    for var in variables:
        if var.causality == "output":
            setattr(slave, var.name, 0.0)
            variability = "discrete" if var.type != "Real" else "continuous"
        else:
            setattr(slave, var.name, var.start)
            variability = var.variability or "continuous"
            if var.type != "Real" and variability == "continuous":
                variability = "discrete"
        scalar = _TYPES[var.type](var.name, causality=_CAUSALITY[var.causality],
                                  variability=_VARIABILITY[variability],
                                  description=var.description)
        slave.register_variable(scalar)
        if var.type == "Real":
            reals[scalar.value_reference] = var.name
        names.append(var.name)
    slave._names = tuple(names)
    slave._real_names = reals
    slave._parameter_refs = frozenset(
        vr for vr, v in enumerate(variables) if v.causality == "parameter")
    # Before initialisation everything but outputs may be set; after it only
    # inputs and tunable parameters (FMI 2.0, section 4.2.4).
    slave._settable = {vr: n for vr, n in reals.items()
                       if variables[vr].causality != "output"}
    slave._settable_in_step = {vr: n for vr, n in slave._settable.items()
                               if variables[vr].variability != "fixed"}
    # The same rule for the Integer and Boolean parameters (set_integer/set_boolean).
    slave._settable_other = {vr: v.name for vr, v in enumerate(variables)
                             if v.type != "Real" and v.causality != "output"}
    slave._settable_other_in_step = {vr: n for vr, n in slave._settable_other.items()
                                     if variables[vr].variability != "fixed"}
    slave._output_names = tuple(v.name for v in variables
                                if v.causality == "output" and v.type == "Real")
    slave._stale = True
    slave._configured = False
    # the last get_real/set_real request (see there)
    slave._get_vrs = slave._set_vrs = None
    slave._get = slave._put = None
    slave._set_touches_parameters = False


def get_real(self, vrs):
    """``fmi2GetReal``: outputs are brought up to date first.

    A host asks for the same value references at every step: the reader of
    the last request (see ``accessors``) is kept and reused when ``vrs``
    equals it — a list comparison instead of a dictionary lookup per value.
    """
    if self._stale:
        if not self._configured:
            self._configure()
            self._configured = True
        self._evaluate()
        d = self.__dict__
        for name in self._output_names:
            value = d[name]
            if value - value != 0.0:
                raise ArithmeticError(f"{name} = {value!r} is not finite")
        self._stale = False
    if vrs == self._get_vrs:
        return self._get(self)
    names = self._real_names
    values = [getattr(self, names[vr]) for vr in vrs]
    self._get = accessors(tuple(names[vr] for vr in vrs))[0]
    self._get_vrs = vrs
    return values


def set_real(self, vrs, values):
    """``fmi2SetReal`` for inputs and (tunable) parameters.

    The writer of the last accepted ``vrs`` (see ``accessors``) is kept: the
    same request again (a host sets the same inputs at every step) is one
    unpacking assignment.
    """
    if vrs == self._set_vrs:
        self._put(self, values)
        if self._set_touches_parameters:
            self._configured = False
        self._stale = True
        return
    d = self.__dict__
    names = self._settable
    try:
        for vr, value in zip(vrs, values):
            d[names[vr]] = value
    except KeyError as missing:
        vr = missing.args[0]
        what = self._names[vr] if 0 <= vr < len(self._names) else f"value reference {vr}"
        raise ValueError(f"{what} cannot be set now (an output, a fixed parameter after "
                         f"initialisation, or not a Real)") from None
    touches_parameters = not self._parameter_refs.isdisjoint(vrs)
    if touches_parameters:
        self._configured = False
    self._stale = True
    if len(vrs) == len(values):
        self._put = accessors(tuple(names[vr] for vr in vrs))[1]
        self._set_vrs = vrs
        self._set_touches_parameters = touches_parameters


_ACCESSORS: Dict[Tuple[str, ...], Tuple] = {}


def accessors(names: Tuple[str, ...]):
    """``(get, put)`` for the attributes ``names``: ``get(self)`` returns their
    values as a list, ``put(self, values)`` assigns them in order.

    Generated once per tuple of names (like ``collections.namedtuple``): one
    attribute access per name and no per-call dictionary, zip or tuple work —
    for a handful of values several times cheaper than a loop.
    """
    found = _ACCESSORS.get(names)
    if found is not None:
        return found
    for n in names:
        if not n.isidentifier() or keyword.iskeyword(n):
            raise ValueError(f"not an attribute name: {n!r}")
    targets = ", ".join(f"self.{n}" for n in names)
    source = (f"def get(self):\n    return [{targets}]\n"
              f"def put(self, values):\n    {targets + ', = values' if names else 'pass'}\n")
    namespace: Dict[str, object] = {}
    exec(source, namespace)
    found = _ACCESSORS[names] = (namespace["get"], namespace["put"])
    return found


def _set_other(self, vrs, values, type_name, convert):
    names = self._settable_other
    for vr in vrs:
        if vr not in names or self._variables[vr].type != type_name:
            what = self._names[vr] if 0 <= vr < len(self._names) else f"value reference {vr}"
            raise ValueError(f"{what} cannot be set now (a fixed parameter after "
                             f"initialisation, or not of type {type_name})")
    d = self.__dict__
    for vr, value in zip(vrs, values):
        d[names[vr]] = convert(value)
    self._configured = False
    self._stale = True


def set_integer(self, vrs, values):
    """``fmi2SetInteger`` with the same rules as ``set_real``."""
    _set_other(self, vrs, values, "Integer", int)


def set_boolean(self, vrs, values):
    """``fmi2SetBoolean`` with the same rules as ``set_real``."""
    _set_other(self, vrs, values, "Boolean", bool)


def enter_step_mode(self) -> None:
    """Call at the end of ``exit_initialization_mode``: validate and restrict setters."""
    if not self._configured:
        self._configure()
        self._configured = True
    self._settable = self._settable_in_step
    self._settable_other = self._settable_other_in_step
    self._set_vrs = None            # validated against the old rules
    self._stale = True


def _stateless_step(self, current_time, step_size) -> bool:
    """``do_step`` of a slave without state: nothing to advance."""
    return True


def component(variables: Sequence[Variable]):
    """Class decorator for a quadload slave with the FMI variables ``variables``.

    Creates the variables in ``__init__`` (then calls the class's optional
    ``_setup``), and adds what a class does not define itself: ``get_real``,
    ``set_real``, ``set_integer``, ``set_boolean``, ``to_xml``,
    ``exit_initialization_mode`` (``enter_step_mode``) and a ``do_step``
    that has nothing to advance.
    """
    variables = tuple(variables)

    def decorate(cls):
        defaults = {"get_real": get_real, "set_real": set_real, "set_integer": set_integer,
                    "set_boolean": set_boolean, "to_xml": to_xml,
                    "exit_initialization_mode": enter_step_mode, "do_step": _stateless_step,
                    "author": "quadload"}
        for name, value in defaults.items():
            if name not in cls.__dict__:
                setattr(cls, name, value)
        if "__init__" in cls.__dict__:
            raise TypeError(f"{cls.__name__}: define _setup(), not __init__ (component does it)")

        def __init__(self, **kwargs):
            Fmi2Slave.__init__(self, **kwargs)
            declare(self, variables)
            setup = getattr(self, "_setup", None)
            if setup is not None:
                setup()

        cls.__init__ = __init__
        cls.VARIABLES = variables
        abc.update_abstractmethods(cls)
        return cls

    return decorate


def to_xml(self, model_options=None) -> Element:
    """pythonfmu's model description plus units, output dependencies and
    initial unknowns, which pythonfmu does not write."""
    root = Fmi2Slave.to_xml(self, model_options or {})
    digest = os.environ.get(DIGEST_ENV)
    if digest:  # built by quadload.build: reproducible description
        root.set("guid", "{%s}" % uuid.uuid5(GUID_NAMESPACE, digest))
        root.attrib.pop("generationDateAndTime", None)
    root.set("version", __version__)
    variables = self._variables

    used_units = sorted({v.unit for v in variables if v.type == "Real"})
    units = Element("UnitDefinitions")
    for name in used_units:
        unit = SubElement(units, "Unit", name=name)
        SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNITS[name].items()})
    position = list(root).index(root.find("CoSimulation")) + 1
    root.insert(position, units)

    for element, var in zip(root.find("ModelVariables"), variables):
        if var.type == "Real":
            element.find("Real").set("unit", var.unit)

    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    write_model_structure(structure, variables)
    return root


def write_model_structure(structure: Element, variables: Sequence[Variable]) -> None:
    """``Outputs`` with each output's direct dependencies, and every output as
    an initial unknown (they are ``initial="calculated"``), into ``structure``."""
    index = {v.name: i + 1 for i, v in enumerate(variables)}
    outputs = [v for v in variables if v.causality == "output"]
    if outputs:
        node = SubElement(structure, "Outputs")
        for v in outputs:
            SubElement(node, "Unknown", index=str(index[v.name]),
                       dependencies=" ".join(str(index[d]) for d in v.depends))
        node = SubElement(structure, "InitialUnknowns")
        for v in outputs:
            SubElement(node, "Unknown", index=str(index[v.name]))


def parameters_of(self, names: Iterable[str]) -> Tuple:
    """Current values of the named attributes, for passing to pure functions."""
    d = self.__dict__
    return tuple(d[n] for n in names)
