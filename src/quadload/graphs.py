"""Directed graphs as the package needs them, with nothing of the package:
``strongly_connected`` (Tarjan) finds the algebraic loops of a system
(``quadload.master.tearing``) and the import circles of the package
(``quadload.imports``)."""
from __future__ import annotations

from typing import Dict, List, Sequence, Set, Tuple


def strongly_connected(nodes: Sequence[str], edges: Sequence[Tuple[str, str]]) -> List[List[str]]:
    """Tarjan's strongly connected components with more than one node (or a
    self loop), each in the order of ``nodes``, the components in the order
    of their first nodes."""
    successors: Dict[str, List[str]] = {n: [] for n in nodes}
    for a, b in edges:
        successors[a].append(b)
    index: Dict[str, int] = {}
    low: Dict[str, int] = {}
    stack: List[str] = []
    on_stack: Set[str] = set()
    found: List[List[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in successors[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            members = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                members.add(w)
                if w == v:
                    break
            if len(members) > 1 or (v, v) in edges:
                found.append([n for n in nodes if n in members])

    for n in nodes:
        if n not in index:
            visit(n)
    return sorted(found, key=lambda members: nodes.index(members[0]))
