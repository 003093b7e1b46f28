"""The layers of architecture.md, enforced on the source: what each package may import.

The import statements are read from the source (AST), so the imports made inside functions count
as much as those at the top of a module (importing the modules, as this test once did, sees only
what module-level code pulls in). Two checks:

- the layer rules below (FORBIDDEN): a violation names the file and line of the import;
- no import cycle among the modules of fesapp, drivers and protocols: the graph of every import
  statement (function-level ones included, `if TYPE_CHECKING:` ones too) has no strongly
  connected component of more than one module.
"""

from __future__ import annotations

import ast
import itertools
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("fesapp", "drivers", "protocols")

DEVICE_IO = ("serial", "can", "canopen")

FORBIDDEN = {
    # package: modules it must never import (itself excepted)
    "protocols": (*DEVICE_IO, "fesapp", "drivers", "textual", "sqlalchemy"),
    "drivers": ("fesapp", "textual", "sqlalchemy"),
    # the control core: numpy/scipy only, no IO of any kind
    "fesapp.control": (
        *DEVICE_IO,
        "sqlalchemy",
        "textual",
        "matplotlib",
        "drivers",
        "protocols",
        "fesapp.store",
        "fesapp.session",
        "fesapp.tui",
        "fesapp.cli",
        "fesapp.bench",
        "fesapp.report",
    ),
    # the session runs trials for every front end; none of them is below it
    "fesapp.session": ("textual", "fesapp.tui", "fesapp.cli", "fesapp.bench"),
    # the benchmarks measure the library; the command line wraps them
    "fesapp.bench": ("textual", "fesapp.tui", "fesapp.cli"),
    # the screens call session/store/report: no device IO, no control math, no command line
    "fesapp.tui": (*DEVICE_IO, "drivers", "protocols", "fesapp.cli", "fesapp.bench"),
    # exports from stored data only (matplotlib's figure API, never pyplot's global state)
    "fesapp.report": (
        *DEVICE_IO,
        "textual",
        "drivers",
        "protocols",
        "fesapp.control",
        "fesapp.session",
        "fesapp.tui",
        "fesapp.cli",
        "fesapp.bench",
        "matplotlib.pyplot",
    ),
    # the database knows no devices, controller, screens or front ends
    "fesapp.store": (
        *DEVICE_IO,
        "textual",
        "matplotlib",
        "drivers",
        "protocols",
        "fesapp.control",
        "fesapp.session",
        "fesapp.tui",
        "fesapp.cli",
        "fesapp.bench",
        "fesapp.report",
    ),
}

# All the screens may take from fesapp.control: the value types the session hands them to show
# (a trial's update, the candidate bank), never a function that computes.
TUI_MAY_IMPORT_FROM_CONTROL: dict[str, tuple[str, ...]] = {
    "fesapp.control.engine": ("TrialUpdate",),
    "fesapp.control.bank": ("CandidateBank",),
}


@dataclass(frozen=True)
class Import:
    source: str  # the importing module
    target: str  # the module imported (a submodule when `from pkg import submodule`)
    path: Path
    line: int
    type_only: bool = False  # under `if TYPE_CHECKING:`: never executed
    names: tuple[str, ...] = ()  # `from target import names`

    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def modules() -> dict[str, Path]:
    """Every module of the packages, by dotted name."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            found[module_name(path)] = path
    return found


def _resolve(source: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = source.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports_of(name: str, path: Path) -> list[Import]:
    """Every import statement of one module, wherever in the module it stands."""
    known = modules()
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text(), filename=str(path))
    type_only = {
        id(inner)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and _is_type_checking(node.test)
        for stmt in node.body
        for inner in ast.walk(stmt)
    }
    found = []
    for node in ast.walk(tree):
        targets: dict[str, tuple[str, ...]] = {}  # module imported: the names taken from it
        if isinstance(node, ast.Import):
            targets = {a.name: () for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(name, is_package, node)
            for a in node.names:  # `from pkg import sub` imports the module pkg.sub if any
                sub = f"{base}.{a.name}"
                if sub in known:
                    targets.setdefault(sub, ())
                else:
                    targets[base] = (*targets.get(base, ()), a.name)
        found += [
            Import(name, t, path, node.lineno, id(node) in type_only, names)
            for t, names in targets.items()
        ]
    return found


@cache
def all_imports() -> tuple[Import, ...]:
    return tuple(i for name, path in modules().items() for i in imports_of(name, path))


def within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def violations(package: str) -> list[str]:
    bad = []
    for imp in all_imports():
        if not within(imp.source, package) or within(imp.target, package):
            continue
        hit = [f for f in FORBIDDEN[package] if within(imp.target, f)]
        if package == "fesapp.tui" and within(imp.target, "fesapp.control"):
            allowed = TUI_MAY_IMPORT_FROM_CONTROL.get(imp.target, ())
            if not imp.names or set(imp.names) - set(allowed):
                hit.append("fesapp.control")
        if hit:
            bad.append((imp.path, imp.line, f"{imp.where()}: {imp.source} imports {imp.target}"))
    return [text for *_, text in sorted(bad)]


def test_the_source_is_read():
    """A sanity check of the reader: it sees function-level and relative imports."""
    found = all_imports()
    assert len(modules()) > 150
    assert any(i.target.startswith("fesapp.") for i in found)
    assert len(found) > 1000


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_stay_in_their_layer(package):
    bad = violations(package)
    assert not bad, f"{package} breaks its layer:\n" + "\n".join(bad)


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm, iterative: the strongly connected components of the graph."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    components.append(sorted(component))
    return components


def import_graph(*, type_only: bool = False) -> dict[str, set[str]]:
    """Module -> the modules it imports when it runs (`type_only`: the annotations' too)."""
    known = modules()
    graph: dict[str, set[str]] = {name: set() for name in known}
    for imp in all_imports():
        if imp.type_only and not type_only:
            continue
        if imp.target in known and imp.target != imp.source:
            graph[imp.source].add(imp.target)
    return graph


def describe_cycle(component: list[str]) -> str:
    """One cycle through the component, each step with the file and line of its import."""
    members = set(component)
    edges = {}
    for imp in all_imports():
        if imp.type_only:
            continue
        if imp.source in members and imp.target in members and imp.source != imp.target:
            edges.setdefault((imp.source, imp.target), imp)
    # a shortest way back to the start, breadth first
    start = component[0]
    parents: dict[str, str] = {start: start}
    frontier = [start]
    last = None
    while last is None:
        nxt = []
        for node in frontier:
            for source, target in edges:
                if source != node:
                    continue
                if target == start:
                    last = node
                    break
                if target not in parents:
                    parents[target] = node
                    nxt.append(target)
            if last is not None:
                break
        frontier = nxt
    path = [last]
    while path[-1] != start:
        path.append(parents[path[-1]])
    path.reverse()  # start ... last, where last imports start
    steps = [*path, start]
    lines = [f"  {a} -> {b}  ({edges[(a, b)].where()})" for a, b in itertools.pairwise(steps)]
    return f"cycle among {component}:\n" + "\n".join(lines)


# Cycles being removed elsewhere, each with who removes it. The list only shrinks: a cycle gone
# must leave it (test_the_known_cycles_are_still_there), and any other cycle fails at once.
KNOWN_CYCLES: dict[frozenset[str], str] = {}  # none: a cycle found is fixed, not listed


def cycles() -> list[list[str]]:
    return [c for c in strongly_connected(import_graph()) if len(c) > 1]


def test_no_import_cycle():
    new = [c for c in cycles() if frozenset(c) not in KNOWN_CYCLES]
    assert len(new) == 0, f"{len(new)} import cycle(s):\n" + "\n".join(map(describe_cycle, new))


def test_the_known_cycles_are_still_there():
    found = {frozenset(c) for c in cycles()}
    gone = [sorted(c) for c in KNOWN_CYCLES if c not in found]
    assert not gone, f"no longer a cycle, remove from KNOWN_CYCLES: {gone}"


def test_the_cycle_check_finds_a_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert [c for c in strongly_connected(graph) if len(c) > 1] == [["a", "b", "c"]]


def test_protocols_are_pure_codecs():
    """No IO, threads or clocks in protocols/: checked on the import statements themselves."""
    banned = {"threading", "time", "socket", "asyncio", "os", "select", "serial", "can"}
    hits = [
        f"{i.where()}: {i.target}"
        for i in all_imports()
        if within(i.source, "protocols") and i.target.split(".")[0] in banned
    ]
    assert not hits, "protocols/ does IO:\n" + "\n".join(hits)


if __name__ == "__main__":  # python tests/test_layers.py: every finding at once
    for package in sorted(FORBIDDEN):
        print("\n".join(violations(package)))
    for c in cycles():
        print(describe_cycle(c), "(known)" if frozenset(c) in KNOWN_CYCLES else "")
    sys.exit(0)
