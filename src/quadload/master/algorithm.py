"""Who steps when: fixed-step Gauss–Seidel and Jacobi.

Both work on one flat float64 buffer ``values`` that holds every FMU's Real
outputs (each FMU's outputs contiguous, written in place by ``fmi2GetReal``)
followed by the unconnected inputs the master records. Everything the step
loop needs — value references, ctypes buffers, source indices into
``values`` — is prepared once in ``Wiring``; per step each FMU costs exactly
one ``fmi2SetReal`` (skipped when it has no Real inputs), one ``fmi2DoStep``
and one ``fmi2GetReal``.

Gauss–Seidel, at communication point ``t_k``:

1. *evaluate* the components with connected feedthrough outputs, in
   dependency order: set their inputs from the newest values, get their
   outputs (a delayed connection delivers its start's value of step k-1);
2. the observers see a consistent sample of every output at ``t_k``;
3. *step*: every component does ``fmi2DoStep(t_k, h)``; those not evaluated
   in 1 (states, sources) first receive their inputs, and their outputs are
   read after the step (they are the values at ``t_{k+1}``).

Phase 1 at ``t_0`` happens in initialisation mode (``Execution``).

Jacobi (libcosim's fixed-step algorithm): every component receives the values
all outputs had at the end of the previous step, steps, and its outputs are
read; every connection is thereby delayed by one step, delayed or not, and no
algebraic loop needs breaking. The sample for ``t_{k+1}`` is taken after the
step.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
from operator import itemgetter
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..ssp.model import Connection
from .graph import Schedule
from .instance import FMUCallError, FMUInstance

GAUSS_SEIDEL = "gauss-seidel"
JACOBI = "jacobi"
ALGORITHMS = (GAUSS_SEIDEL, JACOBI)


class NonFiniteOutput(Exception):
    """An FMU returned NaN or an infinity."""

    def __init__(self, instance: FMUInstance, variable: str, value: float):
        self.instance = instance
        self.variable = variable
        super().__init__(f"{variable} = {value!r}")


@dataclass
class Slot:
    """One FMU prepared for the step loop."""

    instance: FMUInstance
    # inputs (Real, connected)
    in_names: Tuple[str, ...]
    in_vrs: object
    in_buf: object
    in_view: np.ndarray
    sources: np.ndarray                          # indices into values
    scale: Optional[Tuple[np.ndarray, np.ndarray]] = None   # (factor, offset), None: identity
    delayed: Optional[Tuple[np.ndarray, np.ndarray]] = None  # (input positions, indices)
    #: what the delayed inputs receive before a previous step exists: their start values
    delayed_start: Optional[np.ndarray] = None
    # outputs (Real)
    out_names: Tuple[str, ...] = ()
    out_vrs: object = None
    out_ptr: object = None
    out_start: int = 0

    @property
    def name(self) -> str:
        return self.instance.name


@dataclass
class Wiring:
    """The flat value buffer and each FMU's slot in it."""

    values: np.ndarray
    names: List[str]                             # "component.variable" of every value
    slots: Dict[str, Slot]
    free_inputs: Dict[str, int] = field(default_factory=dict)  # "comp.var" -> index in values

    @classmethod
    def build(cls, instances: Dict[str, FMUInstance], order: Sequence[str],
              connections: Sequence[Connection], use_delays: bool,
              start_values: Optional[Dict[str, Dict[str, object]]] = None) -> "Wiring":
        """``start_values``: per component, the values set before initialisation
        (an unconnected input keeps its value; a delayed input receives its
        start value until a previous step exists)."""
        start_values = start_values or {}
        names: List[str] = []
        out_ranges: Dict[str, Tuple[int, int, Tuple[str, ...]]] = {}
        for comp in order:
            md = instances[comp].model_description
            outs = tuple(v.name for v in md.modelVariables
                         if v.causality == "output" and v.type == "Real")
            out_ranges[comp] = (len(names), len(names) + len(outs), outs)
            names.extend(f"{comp}.{o}" for o in outs)
        index = {n: i for i, n in enumerate(names)}
        driven = {c.end: c for c in connections}
        free_inputs: Dict[str, int] = {}
        for comp in order:
            for v in instances[comp].model_description.modelVariables:
                key = f"{comp}.{v.name}"
                if v.causality == "input" and v.type == "Real" and key not in driven:
                    free_inputs[key] = len(names)
                    names.append(key)
        values = np.zeros(len(names))
        for key, i in free_inputs.items():       # what they hold until a manipulator acts
            comp, var = key.rsplit(".", 1)
            start = instances[comp].variables[var].start
            values[i] = float(start_values.get(comp, {}).get(var, start if start is not None else 0.0))
        base = values.ctypes.data
        slots: Dict[str, Slot] = {}
        for comp in order:
            inst = instances[comp]
            md = inst.model_description
            ins = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"
                   and f"{comp}.{v.name}" in driven]
            conns = [driven[f"{comp}.{v.name}"] for v in ins]
            n_in = len(ins)
            in_buf = (ctypes.c_double * max(n_in, 1))()
            sources = np.array([index[c.start] for c in conns], dtype=np.intp)
            factor = np.array([c.factor for c in conns])
            offset = np.array([c.offset for c in conns])
            scale = None
            if np.any(factor != 1.0) or np.any(offset != 0.0):
                scale = (factor, offset)
            delayed = delayed_start = None
            if use_delays:
                pos = [i for i, c in enumerate(conns) if c.delayed]
                if pos:
                    delayed = (np.array(pos, dtype=np.intp), sources[pos].copy())
                    given = start_values.get(comp, {})
                    delayed_start = np.array([float(given.get(ins[i].name, ins[i].start or 0.0))
                                              for i in pos])
            start, stop, outs = out_ranges[comp]
            out_vars = {v.name: v for v in md.modelVariables}
            out_vrs = (ctypes.c_uint * max(len(outs), 1))(*[out_vars[o].valueReference for o in outs])
            slots[comp] = Slot(
                instance=inst, in_names=tuple(v.name for v in ins),
                in_vrs=(ctypes.c_uint * max(n_in, 1))(*[v.valueReference for v in ins]),
                in_buf=in_buf, in_view=np.ctypeslib.as_array(in_buf)[:n_in], sources=sources,
                scale=scale, delayed=delayed, delayed_start=delayed_start,
                out_names=outs, out_vrs=out_vrs,
                out_ptr=ctypes.cast(base + 8 * start, ctypes.POINTER(ctypes.c_double)),
                out_start=start)
        return cls(values, names, slots, free_inputs)

    def locate_non_finite(self) -> Optional[Tuple[Slot, str, float]]:
        """The first output that is NaN or infinite, if any."""
        bad = np.flatnonzero(~np.isfinite(self.values))
        if bad.size == 0:
            return None
        i = int(bad[0])
        comp, var = self.names[i].rsplit(".", 1)
        return self.slots.get(comp), var, float(self.values[i])


def _gather(values: np.ndarray, slot: Slot, previous: Optional[np.ndarray]) -> None:
    """Fill ``slot``'s input buffer from ``values`` (slow path: delays, scaling).
    Delayed inputs read ``previous`` (the values of the previous step), or
    their start values when there is none yet (``previous`` is None)."""
    np.take(values, slot.sources, out=slot.in_view)
    if slot.delayed is not None:
        pos, idx = slot.delayed
        slot.in_view[pos] = previous[idx] if previous is not None else slot.delayed_start
    if slot.scale is not None:
        factor, offset = slot.scale
        slot.in_view *= factor
        slot.in_view += offset


class _Loop:
    """Per-slot call tuples bound for the step loop (the hot path).

    The calls go to the FMI functions without ctypes ``argtypes``
    (``FMUInstance.*_bare``) with prepared ctypes arguments. An input buffer
    is filled by ``in_buf[:] = gather(view)``: an ``operator.itemgetter`` of
    the source positions over a ctypes view of the value buffer, the cheapest
    gather for a few values (``None``: the slot needs ``_gather``, for scaled
    connections or delays that read a copy of the previous values).
    """

    @staticmethod
    def gather(slot: Slot, fast: bool):
        if not fast or not len(slot.in_names):
            return None
        sources = [int(i) for i in slot.sources]
        first = sources[0]
        if sources == list(range(first, first + len(sources))):
            return itemgetter(slice(first, first + len(sources)))   # a contiguous run: a list
        return itemgetter(*sources) if len(sources) > 1 else itemgetter(slice(first, first + 1))

    @staticmethod
    def entry(slot: Slot, fast: bool):
        inst = slot.instance
        n_in = len(slot.in_names)
        n_out = len(slot.out_names)
        return (inst.handle, inst.set_real_bare, slot.in_vrs, ctypes.c_size_t(n_in), slot.in_buf,
                _Loop.gather(slot, fast), inst.get_real_bare, slot.out_vrs, ctypes.c_size_t(n_out),
                slot.out_ptr, inst.do_step_bare, n_in, n_out, slot)


def _view(values: np.ndarray):
    """A ctypes array sharing ``values``' memory (indexing it gives Python floats)."""
    return (ctypes.c_double * len(values)).from_buffer(values) if len(values) else None


def _finite_sum(values: np.ndarray):
    """A function returning the sum of ``values`` (NaN or infinite when one is):
    ``sum(values.tolist())``, cheaper than ``values.sum()`` for a few dozen."""
    tolist = memoryview(values).tolist
    return lambda: sum(tolist())


def _fail(slot: Slot, function: str, status: int):
    inst = slot.instance
    if status >= 4:
        inst.failed_fatally = True
    raise FMUCallError(inst, function, status)


class Algorithm:
    """Base: holds the wiring and the schedule; subclasses implement ``step``."""

    name = ""

    def __init__(self, wiring: Wiring, schedule: Schedule):
        self.wiring = wiring
        self.schedule = schedule
        self.values = wiring.values

    def set_inputs(self, slot: Slot, source: np.ndarray, previous: Optional[np.ndarray]) -> None:
        n = len(slot.in_names)
        if n:
            _gather(source, slot, previous)
            status = slot.instance.set_real_fn(slot.instance.component, slot.in_vrs, n, slot.in_buf)
            if status > 1:
                _fail(slot, "fmi2SetReal", status)

    def get_outputs(self, slot: Slot) -> None:
        n = len(slot.out_names)
        if n:
            status = slot.instance.get_real_fn(slot.instance.component, slot.out_vrs, n, slot.out_ptr)
            if status > 1:
                _fail(slot, "fmi2GetReal", status)

    def initialize(self, exit_initialization_mode) -> None:
        """Propagate values at t_0 in initialisation mode, then call
        ``exit_initialization_mode()`` (which leaves it for every FMU)."""
        self.propagate_initial_values()
        exit_initialization_mode()

    def propagate_initial_values(self) -> None:
        """Gauss–Seidel: one pass in dependency order (phase 1 at t_0)."""
        slots = self.wiring.slots
        evaluated = set(self.schedule.evaluation_order)
        rest = [n for n in self.schedule.step_order if n not in evaluated]
        for name in rest:
            self.get_outputs(slots[name])
        for name in self.schedule.evaluation_order:
            self.set_inputs(slots[name], self.values, None)
            self.get_outputs(slots[name])
        for name in rest:
            self.set_inputs(slots[name], self.values, None)
            # again, so that outputs depending on the inputs (the plant's cable
            # tension) answer to the inputs of t_0 in the first sample
            self.get_outputs(slots[name])
        self.check_finite()

    def check_finite(self) -> None:
        found = self.wiring.locate_non_finite()
        if found is not None:
            slot, var, value = found
            raise NonFiniteOutput(slot.instance, var, value)

    #: the communication point being worked on (for error reports)
    k = 0

    def run(self, t0: float, h: float, k_start: int, k_stop: int, observe, stride: int,
            manipulate, last: bool = True) -> None:
        """Advance from step ``k_start`` to ``k_stop``; ``observe(k, t)`` every
        ``stride`` steps; ``manipulate(k)`` at the steps it announces; ``last``:
        ``k_stop`` is the end of the run (take its final sample)."""
        raise NotImplementedError


class GaussSeidel(Algorithm):
    name = GAUSS_SEIDEL

    def __init__(self, wiring: Wiring, schedule: Schedule):
        super().__init__(wiring, schedule)
        slots = wiring.slots
        # A delayed connection needs a copy of the previous values when its
        # start is evaluated in phase 1 before its end reads it: an end
        # evaluated later in phase 1, or an end fed in phase 2. (The output of a
        # component that is not evaluated in phase 1 is from the previous step
        # anyway; in the paper's loop the end, the altitude law, is evaluated
        # before its start, the SMC, and reads the value buffer directly.)
        position = {n: i for i, n in enumerate(schedule.evaluation_order)}
        self.needs_previous = any(
            c.start_component in position
            and (c.end_component not in position
                 or position[c.start_component] < position[c.end_component])
            for c in schedule.delayed)
        self.previous = wiring.values.copy()

        def fast(slot: Slot) -> bool:
            # without a copy of the previous values a delayed input reads the
            # value buffer like any other
            return slot.scale is None and (slot.delayed is None or not self.needs_previous)

        self.view = _view(wiring.values)
        self.phase1 = [_Loop.entry(slots[n], fast(slots[n])) for n in schedule.evaluation_order]
        evaluated = set(schedule.evaluation_order)
        self.phase2 = [(_Loop.entry(slots[n], fast(slots[n])), n in evaluated)
                       for n in schedule.step_order]
        # what ``run`` needs, prepared once (it is called once per chunk):
        # in phase 2 an evaluated slot only steps (its inputs and outputs are
        # phase 1's); the others are fed, step and are read
        self.phase2_lean = [(entry[0], entry[10], entry[13], None if evaluated else entry)
                            for entry, evaluated in self.phase2]
        self.finite_sum = _finite_sum(wiring.values)
        self.call_args = (ctypes.c_double(0.0), ctypes.c_double(0.0), ctypes.c_int(1))

    def evaluate(self, previous) -> None:
        """Phase 1 at the current communication point."""
        values = self.values
        view = self.view
        for (c, set_real, ivr, n_in_c, ibuf, gather, get_real, ovr, n_out_c, optr,
             _, n_in, _, slot) in self.phase1:
            if n_in:
                if gather is not None:
                    ibuf[:] = gather(view)
                else:
                    _gather(values, slot, previous)
                status = set_real(c, ivr, n_in_c, ibuf)
                if status > 1:
                    _fail(slot, "fmi2SetReal", status)
            status = get_real(c, ovr, n_out_c, optr)
            if status > 1:
                _fail(slot, "fmi2GetReal", status)

    def run(self, t0, h, k_start, k_stop, observe, stride, manipulate, last=True):
        values = self.values
        view = self.view
        finite_sum = self.finite_sum
        phase1 = self.phase1
        phase2 = self.phase2_lean
        needs_previous = self.needs_previous
        previous = self.previous if needs_previous else values
        copyto = np.copyto
        t_c, h_c, true = self.call_args
        h_c.value = h
        next_manipulation = manipulate(None)
        for k in range(k_start, k_stop):
            self.k = k
            t = t0 + k * h
            if k == next_manipulation:
                next_manipulation = manipulate(k)
            if k:
                if needs_previous:
                    copyto(previous, values)
                # phase 1 (as ``evaluate``, inlined: this loop and Jacobi's
                # repeat the set/get/status lines on purpose, a call per FMU
                # and step would cost more than the master's whole share)
                for (c, set_real, ivr, n_in_c, ibuf, gather, get_real, ovr, n_out_c, optr,
                     _, n_in, _, slot) in phase1:
                    if n_in:
                        if gather is not None:
                            ibuf[:] = gather(view)
                        else:
                            _gather(values, slot, previous)
                        status = set_real(c, ivr, n_in_c, ibuf)
                        if status > 1:
                            _fail(slot, "fmi2SetReal", status)
                    status = get_real(c, ovr, n_out_c, optr)
                    if status > 1:
                        _fail(slot, "fmi2GetReal", status)
            total = finite_sum()
            if total - total != 0.0:
                self.check_finite()
            if k % stride == 0:
                observe(k, t)
            t_c.value = t
            for c, do_step, slot, feed in phase2:
                if feed is not None:
                    (_, set_real, ivr, n_in_c, ibuf, gather, get_real, ovr, n_out_c, optr,
                     _, n_in, n_out, _) = feed
                    if n_in:
                        if gather is not None:
                            ibuf[:] = gather(view)
                        else:
                            _gather(values, slot, previous if k else None)
                        status = set_real(c, ivr, n_in_c, ibuf)
                        if status > 1:
                            _fail(slot, "fmi2SetReal", status)
                    status = do_step(c, t_c, h_c, true)
                    if status > 1:
                        _fail(slot, "fmi2DoStep", status)
                    if n_out:
                        status = get_real(c, ovr, n_out_c, optr)
                        if status > 1:
                            _fail(slot, "fmi2GetReal", status)
                else:
                    status = do_step(c, t_c, h_c, true)
                    if status > 1:
                        _fail(slot, "fmi2DoStep", status)
        if not last:
            return
        # the final communication point
        self.k = k = k_stop
        if k == next_manipulation:
            manipulate(k)
        if needs_previous:
            copyto(previous, values)
        self.evaluate(previous)
        self.check_finite()
        if k % stride == 0:
            observe(k, t0 + k * h)


class Jacobi(Algorithm):
    name = JACOBI

    def __init__(self, wiring: Wiring, schedule: Schedule, transformations: int = 0):
        super().__init__(wiring, schedule)
        slots = wiring.slots
        self.entries = [_Loop.entry(slots[n], slots[n].scale is None) for n in schedule.step_order]
        self.snapshot = wiring.values.copy()
        self.snapshot_view = _view(self.snapshot)
        self.finite_sum = _finite_sum(wiring.values)
        self.call_args = (ctypes.c_double(0.0), ctypes.c_double(0.0), ctypes.c_int(1))
        #: initialisation rounds, as libcosim counts them: one per FMU and
        #: one per connection with a linear transformation
        self.rounds = len(slots) + transformations

    def _exchange(self) -> None:
        """Every FMU receives the outputs of the previous round."""
        np.copyto(self.snapshot, self.values)
        for slot in self.wiring.slots.values():
            self.set_inputs(slot, self.snapshot, None)

    def initialize(self, exit_initialization_mode) -> None:
        """libcosim's initialisation: ``rounds`` Jacobi iterations at t_0 in
        initialisation mode (the first with the inputs' start values), one more
        exchange, leave initialisation mode, read the outputs."""
        slots = list(self.wiring.slots.values())
        for r in range(self.rounds):
            if r:
                self._exchange()
            for slot in slots:
                self.get_outputs(slot)
        self._exchange()
        exit_initialization_mode()
        for slot in slots:
            self.get_outputs(slot)
        self.check_finite()

    def run(self, t0, h, k_start, k_stop, observe, stride, manipulate, last=True):
        values = self.values
        snapshot = self.snapshot
        view = self.snapshot_view
        finite_sum = self.finite_sum
        copyto = np.copyto
        entries = self.entries
        t_c, h_c, true = self.call_args
        h_c.value = h
        next_manipulation = manipulate(None)
        if k_start == 0:
            observe(0, t0)
        for k in range(k_start, k_stop):
            self.k = k
            t = t0 + k * h
            if k == next_manipulation:
                next_manipulation = manipulate(k)
            copyto(snapshot, values)
            t_c.value = t
            for (c, set_real, ivr, n_in_c, ibuf, gather, get_real, ovr, n_out_c, optr,
                 do_step, n_in, n_out, slot) in entries:
                if n_in:
                    if gather is not None:
                        ibuf[:] = gather(view)
                    else:
                        _gather(snapshot, slot, None)
                    status = set_real(c, ivr, n_in_c, ibuf)
                    if status > 1:
                        _fail(slot, "fmi2SetReal", status)
                status = do_step(c, t_c, h_c, true)
                if status > 1:
                    _fail(slot, "fmi2DoStep", status)
                if n_out:
                    status = get_real(c, ovr, n_out_c, optr)
                    if status > 1:
                        _fail(slot, "fmi2GetReal", status)
            total = finite_sum()
            if total - total != 0.0:
                self.check_finite()
            if (k + 1) % stride == 0:
                observe(k + 1, t0 + (k + 1) * h)
        self.k = k_stop


def make_algorithm(name: str, wiring: Wiring, schedule: Schedule,
                   connections: Sequence[Connection] = ()) -> Algorithm:
    if name == GAUSS_SEIDEL:
        return GaussSeidel(wiring, schedule)
    if name == JACOBI:
        return Jacobi(wiring, schedule,
                      sum(1 for c in connections if c.transformation == "linear"))
    raise ValueError(f"unknown algorithm {name!r}; choose one of {', '.join(ALGORITHMS)}")
