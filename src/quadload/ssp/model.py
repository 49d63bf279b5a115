"""A typed, flat description of an SSP system structure.

``quadload.ssp.reader`` turns an ``.ssp`` archive or a directory with a
``SystemStructure.ssd`` into a ``SystemStructure``; ``quadload.ssp.writer``
writes one back; the master (``quadload.master``) runs one. Nested systems
are flattened: a component inside sub-system ``sub`` is named ``sub.comp``
and connections through system connectors are resolved to the FMU ports
they join.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

#: Namespace of quadload's SSP annotations (``ssc:Annotation type=ANNOTATION_TYPE``).
ANNOTATION_NAMESPACE = "urn:quadload:ssp:1"
#: ``ssc:Annotation/@type`` of quadload's annotations.
ANNOTATION_TYPE = "org.quadload"

Value = Union[float, int, bool, str]


@dataclass(frozen=True)
class Location:
    """Where an element came from, for error messages: ``file:line: element``."""

    file: str
    line: Optional[int] = None
    element: str = ""

    def __str__(self) -> str:
        where = self.file if self.line is None else f"{self.file}:{self.line}"
        return f"{where}: {self.element}" if self.element else where


@dataclass(frozen=True)
class Connector:
    """An SSD connector of a component (``kind`` is the SSP kind: input, output,
    parameter, calculatedParameter, inout)."""

    name: str
    kind: str
    type: str = "Real"                 # Real | Integer | Boolean | String | Enumeration
    unit: Optional[str] = None
    location: Optional[Location] = None


@dataclass
class Component:
    """An FMU instance of the system."""

    name: str                          # flattened, dotted for nested systems
    source: Path                       # the .fmu file (inside the unpacked archive)
    connectors: Dict[str, Connector] = field(default_factory=dict)
    #: start values from the SSD's parameter bindings, in binding order
    parameters: Dict[str, Tuple[str, Value]] = field(default_factory=dict)  # name -> (type, value)
    location: Optional[Location] = None


@dataclass(frozen=True)
class Connection:
    """``start_component.start_connector -> end_component.end_connector``.

    ``factor``/``offset`` come from an ``ssc:LinearTransformation`` (or from a
    unit conversion the connection declares); ``delayed`` from quadload's
    annotation ``<ql:Connection delayed="true"/>``: the end receives the start's
    value of the previous communication step, which is how an algebraic loop
    is broken on purpose (MODEL.md §3)."""

    start_component: str
    start_connector: str
    end_component: str
    end_connector: str
    factor: float = 1.0
    offset: float = 0.0
    delayed: bool = False
    location: Optional[Location] = None

    @property
    def start(self) -> str:
        return f"{self.start_component}.{self.start_connector}"

    @property
    def end(self) -> str:
        return f"{self.end_component}.{self.end_connector}"

    def __str__(self) -> str:
        return f"{self.start} -> {self.end}" + (" (delayed)" if self.delayed else "")


@dataclass
class ParameterSet:
    """Values of an ``.ssv`` file, keyed ``component.variable``."""

    name: str
    values: Dict[str, Tuple[str, Value]] = field(default_factory=dict)
    source: Optional[Path] = None


@dataclass
class Experiment:
    """``ssd:DefaultExperiment`` plus quadload's step-size annotation."""

    start_time: float = 0.0
    stop_time: Optional[float] = None
    step_size: Optional[float] = None
    algorithm: Optional[str] = None    # "gauss-seidel" | "jacobi"


@dataclass
class SystemStructure:
    """What the master needs to run a system."""

    name: str
    source: Path                                   # the .ssp or the .ssd it was read from
    components: Dict[str, Component] = field(default_factory=dict)
    connections: List[Connection] = field(default_factory=list)
    #: selectable parameter sets (``.ssv`` files in ``resources/`` not bound by the SSD)
    parameter_sets: Dict[str, ParameterSet] = field(default_factory=dict)
    experiment: Experiment = field(default_factory=Experiment)
    #: the unpacked directory (for an archive: a private temporary directory)
    root: Optional[Path] = None
