"""Algebraic loops for ``--loops solve``: which components form each loop and
which connections tear it (graph only; ``loops`` solves them).

The master evaluates whole components at a communication point, so a loop
is a strongly connected set of components joined by *feedthrough*
connections (the start output depends directly on its component's inputs,
as ``graph`` defines them), delayed or not. A loop is torn by connections
whose ends then receive a guess (the tear variables): with them removed
the components can be evaluated in order, and the solver iterates the
guess until the torn outputs equal it.

Which connections: the loop's delayed connections when they break it (the
system's author marked them for this: ``<ql:Connection delayed="true"/>``
or ``--delay``), else a smallest set of the loop's Real connections that
breaks it (delayed ones first among equals), found by trying sets of
increasing size; loops are a handful of connections.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from typing import Callable, List, Mapping, Sequence, Tuple

from ..errors import AlgebraicLoopError
from ..graphs import strongly_connected
from ..ssp.model import Connection
from .graph import Dependencies

#: loops larger than this many candidate connections are torn greedily
EXHAUSTIVE_LIMIT = 14


@dataclass(frozen=True)
class AlgebraicLoop:
    """The components of one loop (system order) and the connections torn."""

    components: Tuple[str, ...]
    tears: Tuple[Connection, ...]

    def __str__(self) -> str:
        return (f"algebraic loop through {', '.join(self.components)} (torn at "
                f"{', '.join(f'{c.start} -> {c.end}' for c in self.tears)})")


def _feedthrough(connections: Sequence[Connection],
                 dependencies: Mapping[str, Dependencies]) -> List[Connection]:
    return [c for c in connections
            if dependencies[c.start_component].feedthrough(c.start_connector)]


def _acyclic(nodes: Sequence[str], edges: Sequence[Tuple[str, str]]) -> bool:
    return not strongly_connected(nodes, edges)


def _smallest_tear(members: List[str], inside: List[Connection],
                   tearable: Callable[[Connection], bool]) -> Tuple[Connection, ...]:
    """A smallest set of tearable connections whose removal leaves ``members`` acyclic."""
    candidates = sorted((c for c in inside if tearable(c)), key=lambda c: not c.delayed)

    def breaks(torn) -> bool:
        torn = set(map(id, torn))
        return _acyclic(members, [(c.start_component, c.end_component)
                                  for c in inside if id(c) not in torn])

    if len(candidates) <= EXHAUSTIVE_LIMIT:
        for size in range(1, len(candidates) + 1):
            for torn in itertools.combinations(candidates, size):
                if breaks(torn):
                    return tuple(torn)
    else:                                       # greedy: tear until it breaks
        torn: List[Connection] = []
        for c in candidates:
            torn.append(c)
            if breaks(torn):
                return tuple(torn)
    raise AlgebraicLoopError(
        f"algebraic loop through {', '.join(members)} cannot be torn: only connections "
        f"between Real (Float64) ports can carry an iterated guess")


def find_loops(components: Sequence[str], connections: Sequence[Connection],
               dependencies: Mapping[str, Dependencies],
               tearable: Callable[[Connection], bool]) -> List[AlgebraicLoop]:
    """Every algebraic loop of the system with its tear connections."""
    live = _feedthrough(connections, dependencies)
    edges = [(c.start_component, c.end_component) for c in live]
    loops = []
    for members in strongly_connected(list(components), edges):
        inside = [c for c in live if c.start_component in members and c.end_component in members]
        delayed = [c for c in inside if c.delayed and tearable(c)]
        if delayed and _acyclic(members, [(c.start_component, c.end_component)
                                          for c in inside if not c.delayed]):
            tears = tuple(delayed)
        else:
            tears = _smallest_tear(members, inside, tearable)
        loops.append(AlgebraicLoop(tuple(members), tears))
    return loops


def torn_connections(connections: Sequence[Connection],
                     loops: Sequence[AlgebraicLoop]) -> List[Connection]:
    """The connections as the solver runs them: each tear marked ``delayed``
    (its end reads the guess, as a delayed end reads the previous value),
    every other connection live (a delay outside the tears breaks no loop
    that is not solved)."""
    tears = {(c.start, c.end) for loop in loops for c in loop.tears}
    return [replace(c, delayed=(c.start, c.end) in tears) for c in connections]
