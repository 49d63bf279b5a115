"""Which of quadload's modules a module imports, read from its source (``ast``).

Every ``import`` and ``from ... import`` statement counts, at module level
and inside functions alike (a function's import runs when it is called, so
it is as much a dependency). ``from package import name`` is an import of the
submodule ``package.name`` when that is a module, else of ``package``.
Importing a module also runs the ``__init__.py`` of the packages that hold
it: ``closure`` counts them, the import graph does not (a package that
imports its own submodules is no circle). Imports made by name at run time
(``importlib.import_module``) are not seen.

Two users: ``quadload.build`` embeds in a component's FMU exactly the
modules its declaration imports (``closure``), and ``tests/test_imports.py``
keeps the package free of import circles (``graph``, ``cycles``).
"""
from __future__ import annotations

import ast
from functools import lru_cache
from pathlib import Path
from typing import Dict, FrozenSet, Iterable, List, Mapping, Optional

from .graphs import strongly_connected
from .paths import PACKAGE_DIR

ROOT = "quadload"


@lru_cache(maxsize=1)
def modules() -> Dict[str, Path]:
    """Every module of the package: dotted name -> source file."""
    found = {}
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        parts = (ROOT,) + path.relative_to(PACKAGE_DIR).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


def _is_package(name: str) -> bool:
    return modules()[name].name == "__init__.py"


def _parents(name: str) -> List[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def imports_of(name: str, source: Optional[str] = None, package: Optional[str] = None
               ) -> FrozenSet[str]:
    """The quadload modules the module ``name`` imports (``source``: its text,
    default: its file; ``package``: the package its relative imports start
    from, for a file that is not a module of quadload)."""
    known = modules()
    if source is None:
        source = known[name].read_text(encoding="utf-8")
    if package is None:
        package = name if _is_package(name) else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                found.add(sub if sub in known else module)
    found = {m for m in found if m in known}
    found.discard(name)
    return frozenset(found)


@lru_cache(maxsize=1)
def graph() -> Dict[str, FrozenSet[str]]:
    """Every module of the package -> the modules it imports."""
    return {name: imports_of(name) for name in modules()}


def within(name: str, packages: Iterable[str]) -> bool:
    """Whether the module ``name`` is one of ``packages`` or inside one."""
    return any(name == p or name.startswith(p + ".") for p in packages)


def closure(roots: Iterable[str], leave_out: Iterable[str] = ()) -> FrozenSet[str]:
    """``roots`` and every module they import, directly or not (with the
    packages that hold them), but the modules ``within`` ``leave_out``, which
    are neither counted nor followed."""
    edges = graph()
    leave_out = tuple(leave_out)
    seen = set()
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name not in seen and not within(name, leave_out):
            seen.add(name)
            todo.extend(edges[name])
            todo.extend(_parents(name))
    return frozenset(seen)


def cycles(edges: Optional[Mapping[str, Iterable[str]]] = None) -> List[List[str]]:
    """The import circles of ``edges`` (default: the package's ``graph``):
    each strongly connected set of two or more modules, sorted."""
    edges = graph() if edges is None else edges
    nodes = sorted(edges)
    found = strongly_connected(nodes, [(a, b) for a in nodes for b in sorted(edges[a])])
    return sorted(members for members in found if len(members) > 1)
