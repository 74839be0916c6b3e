"""The import graph of ``solver``, ``worker`` and ``service``: no cycle, no upward arrow.

Every ``import`` statement in a module counts, wherever it sits (inside a function, under
``if TYPE_CHECKING:``, in a ``try``): a deferred import hides a cycle from Python's loader
but not from a reader, who still cannot understand one module without the other. Arrows may
only run service → worker → solver.

The graph is read from the source with :mod:`ast`, never by importing it, so that a module
the tests do not happen to import is checked too.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LAYERS = ("solver", "worker", "service")
"""The packages from the bottom up: a module may import its own layer's or a lower one's."""

Graph = dict[str, set[str]]


def module_files(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    """Every module of ``packages`` under ``root`` by dotted name (a package by its name)."""
    modules: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join(parts)] = path
    return modules


def imported_names(source: str, module: str, is_package: bool) -> set[str]:
    """The dotted names ``module``'s source imports, relative imports resolved.

    ``from a import b`` yields ``a.b``, which :func:`resolve` maps to the submodule ``a.b``
    when there is one, else to ``a`` (``b`` is then a name defined in ``a``).
    """
    # The package a relative import of level 1 starts from.
    package = module.split(".") if is_package else module.split(".")[:-1]
    names: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package[: len(package) - node.level + 1]
                base = ".".join([*base_parts, *([node.module] if node.module else [])])
            else:
                base = node.module or ""
            names.update(base if alias.name == "*" else f"{base}.{alias.name}" for alias in node.names)
    return names


def resolve(name: str, modules: Iterable[str]) -> str | None:
    """The module of ours ``name`` names: itself, else its nearest enclosing one; None if
    it is not ours."""
    known = set(modules)
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        candidate = ".".join(parts[:end])
        if candidate in known:
            return candidate
    return None


def import_graph(root: Path, packages: Iterable[str]) -> Graph:
    """Each module of ``packages`` and the modules of ours it imports (no self-arrows).

    Importing ``a.b`` runs ``a/__init__.py`` first, but that is no arrow to ``a``: with one,
    every package whose ``__init__`` imports its own submodules would look cyclic.
    """
    files = module_files(root, packages)
    graph: Graph = {}
    for module, path in files.items():
        names = imported_names(path.read_text(encoding="utf-8"), module, path.name == "__init__.py")
        targets = {resolve(name, files) for name in names}
        graph[module] = {t for t in targets if t is not None and t != module}
    return graph


def strongly_connected(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """The import cycles: each strongly connected set of more than one module, sorted.

    Tarjan's algorithm, iterative so that a deep graph cannot hit the recursion limit.
    """
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph.get(start, ()))))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph.get(child, ())))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return sorted(found)


def upward_arrows(graph: Mapping[str, Iterable[str]], layers: tuple[str, ...]) -> list[str]:
    """Every ``importer -> imported`` whose target sits in a higher layer than its source."""
    rank = {package: k for k, package in enumerate(layers)}
    arrows = []
    for module, targets in sorted(graph.items()):
        for target in sorted(targets):
            if rank[target.split(".")[0]] > rank[module.split(".")[0]]:
                arrows.append(f"{module} -> {target}")
    return arrows


def _graph() -> Graph:
    return import_graph(ROOT, LAYERS)


# -- the checks ------------------------------------------------------------------------------


def test_no_import_cycle() -> None:
    cycles = strongly_connected(_graph())
    assert not cycles, "import cycles (each: modules that import one another):\n" + "\n".join(
        "  " + ", ".join(cycle) for cycle in cycles
    )


def test_arrows_only_run_service_worker_solver() -> None:
    arrows = upward_arrows(_graph(), LAYERS)
    assert not arrows, "upward imports:\n" + "\n".join("  " + a for a in arrows)


# -- the checks can fail -------------------------------------------------------------------


def test_the_graph_holds_every_package_and_arrows_down() -> None:
    graph = _graph()
    for package in LAYERS:
        assert sum(m.split(".")[0] == package for m in graph) >= 5, package
    edges = {(m, t) for m, targets in graph.items() for t in targets}
    assert len(edges) >= 50
    layer_pairs = {(m.split(".")[0], t.split(".")[0]) for m, t in edges}
    assert {("service", "worker"), ("worker", "solver"), ("service", "solver")} <= layer_pairs
    assert "service.demo_client" in graph["service.cli"]  # imported inside a function


def test_every_kind_of_import_statement_is_collected() -> None:
    source = '''
from __future__ import annotations
import os, a.top
from typing import TYPE_CHECKING
if TYPE_CHECKING:
    from a import typed
try:
    from .sibling import name
except ImportError:
    pass
def late():
    import a.deferred
    from ..up import thing
class K:
    def method(self):
        from . import neighbour
'''
    assert imported_names(source, "a.pkg.mod", is_package=False) == {
        "__future__.annotations", "os", "a.top", "typing.TYPE_CHECKING", "a.typed",
        "a.pkg.sibling.name", "a.deferred", "a.up.thing", "a.pkg.neighbour",
    }
    in_package = imported_names("from . import child\nfrom .. import x", "a.pkg", is_package=True)
    assert in_package == {"a.pkg.child", "a.x"}


def test_submodules_and_names_resolve_to_their_modules(tmp_path: Path) -> None:
    for file, text in {
        "a/__init__.py": "from a.sub import f\n",
        "a/sub.py": "def f(): pass\n",
        "a/user.py": "from a import sub\nfrom a import f\n",
        "a/deep/__init__.py": "",
        "a/deep/leaf.py": "def late():\n    from ..sub import f\n",
    }.items():
        (tmp_path / file).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / file).write_text(text)
    graph = import_graph(tmp_path, ["a"])
    assert graph["a.user"] == {"a.sub", "a"}  # a submodule, and a name defined in a
    assert graph["a.deep.leaf"] == {"a.sub"}
    assert graph["a"] == {"a.sub"}
    assert strongly_connected(graph) == []  # a imports a.sub, and a.sub imports nothing


def test_the_cycle_finder_finds_cycles_and_only_cycles() -> None:
    graph = {
        "p.a": {"p.b"}, "p.b": {"p.c"}, "p.c": {"p.a", "p.d"},  # a three-module cycle
        "p.d": {"p.e"}, "p.e": {"p.d"},  # a two-module one
        "p.f": {"p.a"}, "p.g": set(),  # no cycle through these
    }
    assert strongly_connected(graph) == [["p.a", "p.b", "p.c"], ["p.d", "p.e"]]
    assert strongly_connected({"p.a": {"p.b"}, "p.b": set()}) == []


def test_an_upward_arrow_is_reported() -> None:
    graph = {"solver.x": {"worker.y"}, "worker.y": {"solver.x"}, "service.z": {"worker.y"}}
    assert upward_arrows(graph, LAYERS) == ["solver.x -> worker.y"]
