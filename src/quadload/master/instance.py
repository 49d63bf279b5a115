"""One FMU instance as the master drives it.

Loads the FMU with FMPy (``fmpy.fmi2.FMU2Slave``) for the life-cycle calls
and keeps FMPy's underlying ctypes functions (``fmi2SetReal``, ``fmi2DoStep``,
``fmi2GetReal``) for the step loop, where FMPy's list-based wrappers would
cost more than the FMUs themselves. Every call's status is checked; the
FMU's log messages are collected so a failure can be reported with its
reason.
"""
from __future__ import annotations

import ctypes
import re
import sys
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

from fmpy import calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

try:
    from fmpy.logging import addLoggerProxy
except Exception:  # pragma: no cover - FMPy without its native logging proxy
    addLoggerProxy = None

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
OK, WARNING, DISCARD, ERROR, FATAL = range(5)


@dataclass(frozen=True)
class LogRecord:
    instance: str
    status: int
    category: str
    message: str

    def __str__(self) -> str:
        return f"{self.instance}: {STATUS[self.status].lower()}: {self.message}"


#: FMPy's native logging proxy keeps one Python logger for the whole process
#: (the last one registered), so every instance uses the same function, which
#: hands each message to the instance named in it.
_BY_NAME: "weakref.WeakValueDictionary[str, FMUInstance]" = weakref.WeakValueDictionary()


def _dispatch(env, instance_name, status, category, message):
    name = (instance_name or b"").decode("utf-8", "replace")
    instance = _BY_NAME.get(name)
    if instance is not None:
        instance._on_log(status, category, message)


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch)

#: "ValueError: l must be > 0" -> "l must be > 0" (the guard logs exceptions so)
_EXCEPTION_NAME = re.compile(r"^[A-Z][A-Za-z]*: ")


class FMUCallError(Exception):
    """An FMI call returned Discard, Error or Fatal."""

    def __init__(self, instance: "FMUInstance", function: str, status: int):
        self.instance = instance
        self.function = function
        self.status = status
        reason = instance.last_problem()
        super().__init__(f"{function} returned {STATUS[status]}" + (f": {reason}" if reason else ""))


def _restore_import_path(before: List[str]) -> None:
    """Undo what an FMU added to ``sys.path``.

    A pythonfmu FMU puts its ``resources`` folder first on the host's
    ``sys.path`` to import its entry script, and leaves it there. Our FMUs
    each carry a partial ``quadload`` package in that folder, so a process
    started later from this one (multiprocessing, Dask workers inherit
    ``sys.path``) would import that instead of the real package. The entry
    script is imported during instantiation; the folder is not needed after.
    """
    if sys.path != before:
        kept = set(before)
        sys.path[:] = [p for p in sys.path if p in kept]


def is_pythonfmu(unzip_dir: Path) -> bool:
    """Whether the extracted FMU is a pythonfmu FMU (Python in this process)."""
    return (Path(unzip_dir) / "resources" / "slavemodule.txt").is_file()


class FMUInstance:
    """An instantiated FMU, from instantiation to ``free``."""

    def __init__(self, name: str, model_description, unzip_dir: Path, log=None):
        self.name = name
        self.model_description = model_description
        self.records: List[LogRecord] = []
        self._log = log
        self._terminated = False
        self._freed = False
        self.failed_fatally = False
        self.variables = {v.name: v for v in model_description.modelVariables}
        self.fmu = FMU2Slave(guid=model_description.guid, unzipDirectory=str(unzip_dir),
                             modelIdentifier=model_description.coSimulation.modelIdentifier,
                             instanceName=name)
        _BY_NAME[name] = self
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _LOGGER
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        if addLoggerProxy is not None:
            addLoggerProxy(ctypes.byref(callbacks))
        self._callbacks = callbacks          # keep the C callbacks alive
        path_before = list(sys.path)
        try:
            self.fmu.instantiate(callbacks=callbacks, loggingOn=True)
        except Exception as exc:
            self.fmu.freeLibrary()
            self._freed = True
            raise FMUCallError(self, "fmi2Instantiate", FATAL) from exc
        finally:
            _restore_import_path(path_before)
        dll = self.fmu.dll
        self.component = self.fmu.component
        self.set_real_fn = dll.fmi2SetReal
        self.get_real_fn = dll.fmi2GetReal
        self.do_step_fn = dll.fmi2DoStep
        # The same three functions without ctypes ``argtypes``, for the step
        # loop: called with prepared ctypes objects (``handle``, value
        # reference and value arrays, ``c_size_t`` counts, ``c_double`` times)
        # they skip ctypes' per-argument conversion, about 1 µs per call.
        # A pythonfmu FMU runs in this interpreter and takes the GIL at once:
        # its functions are called holding it (``PyDLL``), which saves the
        # release and re-acquisition (about 0.2 µs per call); any other FMU is
        # called with the GIL released, as FMPy does.
        loader = ctypes.PyDLL if is_pythonfmu(unzip_dir) else ctypes.CDLL
        bare = loader(dll._name, handle=dll._handle)
        self.handle = ctypes.c_void_p(self.component)
        self.set_real_bare = bare.fmi2SetReal
        self.get_real_bare = bare.fmi2GetReal
        self.do_step_bare = bare.fmi2DoStep
        for function in (self.set_real_bare, self.get_real_bare, self.do_step_bare):
            function.restype = ctypes.c_int

    # -- logging ---------------------------------------------------------------
    def _on_log(self, status, category, message):
        record = LogRecord(self.name, status, (category or b"").decode("utf-8", "replace"),
                           (message or b"").decode("utf-8", "replace"))
        self.records.append(record)
        if self._log is not None:
            self._log(record)

    def last_problem(self) -> Optional[str]:
        """The last Warning-or-worse message the FMU logged, if any."""
        for record in reversed(self.records):
            if record.status >= WARNING:
                return _EXCEPTION_NAME.sub("", record.message.strip().splitlines()[-1])
        return None

    # -- life cycle ------------------------------------------------------------
    def _check(self, function: str, status: int) -> None:
        if status > WARNING:
            if status >= FATAL:
                self.failed_fatally = True
            raise FMUCallError(self, function, status)

    def _call(self, function: str, *args) -> None:
        status = getattr(self.fmu.dll, function)(self.component, *args)
        self._check(function, status)

    def setup_experiment(self, start_time: float, stop_time: Optional[float]) -> None:
        self._call("fmi2SetupExperiment", 0, 0.0, start_time,
                   int(stop_time is not None), stop_time or 0.0)

    def enter_initialization_mode(self) -> None:
        self._call("fmi2EnterInitializationMode")

    def exit_initialization_mode(self) -> None:
        self._call("fmi2ExitInitializationMode")

    def set_values(self, values: Sequence[Tuple[str, object]]) -> None:
        """Set variables by name, each with the FMI type of its declaration."""
        for name, value in values:
            v = self.variables[name]
            vr = (ctypes.c_uint * 1)(v.valueReference)
            if v.type == "Real":
                self._call("fmi2SetReal", vr, 1, (ctypes.c_double * 1)(float(value)))
            elif v.type in ("Integer", "Enumeration"):
                self._call("fmi2SetInteger", vr, 1, (ctypes.c_int * 1)(int(value)))
            elif v.type == "Boolean":
                self._call("fmi2SetBoolean", vr, 1, (ctypes.c_int * 1)(int(bool(value))))
            else:
                self._call("fmi2SetString", vr, 1,
                           (ctypes.c_char_p * 1)(str(value).encode("utf-8")))

    def terminate(self) -> None:
        if not self._terminated and not self.failed_fatally and not self._freed:
            self._terminated = True
            try:
                self._call("fmi2Terminate")
            except FMUCallError:
                pass

    def free(self) -> None:
        """Terminate (unless it failed fatally) and free; safe to call twice."""
        if self._freed:
            return
        self.terminate()
        self._freed = True
        try:
            self.fmu.freeInstance()
        except Exception:  # pragma: no cover - freeing a broken FMU
            pass
