"""The architecture as a test: imports point down the layers of STYLE.md, never up or sideways.

Three rules over the module graph of ``src/respgrid`` (every import statement, at module level
or inside a function or an ``if``):

- no import cycle between modules, not even through a function-level or a type-only import;
- no relative import (``from . import x``): every import names its module in full;
- an import from one component to another (two subpackages or modules of the same package,
  at the top level and inside every package) is an edge of :data:`ALLOWED`. A package's
  ``__init__`` may import its own contents. Imports under ``if TYPE_CHECKING:`` are exempt
  from this rule only: they name types for annotations and run nothing.

The functions build the graph from the files alone, so they hold whatever the package layout;
:data:`ALLOWED` is the one place that says what may import what.
"""

from __future__ import annotations

import ast
import itertools
import subprocess
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "respgrid"
INIT = "__init__"  # a package's own __init__ module, as a component of that package

# What each component may import, per package: the keys are the package's modules and
# subpackages, the values the other components of the same package they may import (directly;
# nothing is implied). The table itself must be acyclic.
ALLOWED: dict[str, dict[str, set[str]]] = {
    "respgrid": {
        "_version": set(),
        "_moved": set(),
        "_interrupt": set(),  # the command's Ctrl-C while it imports
        "errors": set(),
        "core": {"errors"},
        "fusion": {"core", "errors"},
        "store": {"_version", "core", "errors", "fusion"},
        "mapping": {"_version", "core", "errors", "fusion", "store"},
        # the forward-model map (issue 14): a batch map beside mapping, not a fusion method
        "forward": {"_version", "core", "errors", "mapping", "store"},
        "pipeline": {
            "_version",
            "core",
            "errors",
            "forward",
            "fusion",
            "io",
            "mapping",
            "store",
            "viz",
        },
        "io": {"core", "errors", "forward", "fusion", "mapping", "store"},
        "evaluate": {"core", "errors", "fusion", "mapping"},
        "logquality": {"core", "errors"},  # a real log's map against its own echoes
        "viz": {"core", "errors", "fusion", "io", "mapping"},
        # sim.output draws truth.png with viz.worlds; viz.worlds names sim's types only for
        # annotations (under TYPE_CHECKING), so viz stays below sim.
        "sim": {"core", "errors", "io", "viz"},
        "experiments": {
            "_version",
            "core",
            "errors",
            "evaluate",
            "forward",
            "io",
            "logquality",
            "mapping",
            "sim",
            "viz",
        },
        "live": {"core", "errors", "io", "mapping", "pipeline"},
        # compiles ahead of time what the commands use (the wheel's build hook runs it)
        "_warmup": {"cli", "core", "experiments", "io", "mapping", "sim"},
        "cli": {
            "_interrupt",
            "_version",
            "core",
            "errors",
            "experiments",
            "forward",
            "fusion",
            "io",
            "live",
            "mapping",
            "pipeline",
            "sim",
            "store",
            "viz",
        },
    },
    "respgrid.core": {
        "params": set(),  # the reading-parameter row and the cone scratch, named once
        "arrays": set(),  # reading arrays checked at the API's edge
        "memory": set(),  # allocations checked before they are made
        "text": set(),  # names made printable (control characters escaped)
        "outputs": set(),  # the output set that atomic writers stage into
        "atomic": {"outputs"},
        "cone": set(),
        "grid": set(),
        "progress": set(),
        "sonar": set(),
    },
    "respgrid.fusion": {
        "rule": set(),  # the Method enum and the FusionRule interface
        "bits": set(),  # a float32's bits, for winner-take-all's full-width stores
        "kernels": {"bits"},
        "bayes": {"kernels", "rule"},
        "dempster_shafer": {"kernels", "rule"},
        "winner_take_all": {"kernels", "rule"},
        "registry": {"bayes", "dempster_shafer", "winner_take_all", "rule"},
        "prefetch": set(),  # a software prefetch of a line, for forgetting's walk
        "exp2": set(),  # glibc's exp2, written out so that forgetting's row loops vectorise
        "decay_rows": {"exp2", "kernels", "prefetch"},  # forgetting's cell updates, by time scales
        "forgetting": {"decay_rows", "kernels"},
        "numpy_path": {"kernels"},  # the kernels' numpy twin, for cold starts
        "dispatch": {"kernels", "numpy_path"},  # compiled kernel or numpy twin, per call
        "reference": set(),
    },
    "respgrid.store": {
        "state": set(),
        "persistence": {"state"},
        "tiled": {"persistence", "state"},
    },
    "respgrid.mapping": {
        "batching": set(),
        "mapper": {"batching"},
        "freespace": set(),
        "merge": {"mapper"},
        "diagnostics": {"freespace", "mapper"},
        "tiles": {"batching", "mapper"},
    },
    "respgrid.mapping.tiles": {
        "persistence": set(),
        "grid": {"persistence"},
        "recipe": {"grid"},
    },
    "respgrid.forward": {
        "model": set(),
        "store": {"model"},
        "map": {"model", "store"},
        "kernels": {"model"},
        "rcd": set(),
        "poses": {"rcd"},
        "fuse": set(),
        "inference": {"fuse", "kernels", "map", "model", "poses", "rcd"},
    },
    "respgrid.pipeline": {
        "checkpoint": set(),
        "fleet": {"checkpoint"},
        "config": {"checkpoint", "fleet"},
        "sources": {"checkpoint", "config", "fleet"},
        "remote": {"checkpoint", "config", "fleet", "sources"},
        "build": {"checkpoint", "config", "fleet", "remote"},
    },
    "respgrid.io": {
        "readings": set(),
        "bagcheck": set(),
        "mapserver": set(),
        "rigs": {"readings"},
        "logspec": {"rigs"},
        "robotlog": {"readings", "rigs"},
        "textlog": {"logspec", "rigs", "robotlog"},
        "tfchain": {"robotlog"},
        "sonarmsgs": {"readings", "rigs", "robotlog", "tfchain"},
        "rosbag": {"bagcheck", "rigs", "robotlog", "sonarmsgs", "tfchain"},
        "mapbag": {"rosbag"},
        "bagwindow": {"rigs", "robotlog", "rosbag", "tfchain"},
        "logs": {"bagwindow", "logspec", "rigs", "robotlog", "rosbag", "textlog"},
        "export": {"mapbag", "mapserver"},
        "sanity": {"readings"},
    },
    "respgrid.viz": {
        INIT: set(),
        "maps": {INIT},
        "figures": {INIT, "maps"},
        "diagnostics": {INIT, "maps"},
        "rigs": set(),
        "worlds": set(),
    },
    "respgrid.sim": {
        "world": set(),  # the bottom: World, its file format, check_crossings
        "worlds": set(),  # the bundled world files (data)
        "physics": set(),
        "geometry": {"world"},
        "mapworld": {"world"},
        "generate": {"world"},
        "motion": {"world"},
        "rays": {"geometry", "physics"},
        "kernel": {"geometry", "rays"},
        "truth": {"geometry", "physics", "rays", "world"},
        "simulate": {"kernel", "motion", "physics", "truth", "world"},
        "output": {"kernel", "simulate", "truth"},
    },
    "respgrid.live": {
        "feed": set(),
        "mapping": set(),
        "node": {"feed", "mapping"},
    },
    "respgrid.experiments": {
        "study": set(),
        "claims": {"study"},
        "beyond": {"study"},
        "demo": {"claims", "study"},
    },
    "respgrid.cli": {
        "options": set(),
        "forward": set(),
        "build": {"forward", "options"},
        "live": {"build", "options"},
        "commands": {"options"},
        "__main__": {INIT},
    },
}


@dataclass(frozen=True, slots=True)
class Import:
    """One import of a module of the package: where it stands and what it names."""

    source: str  # the importing module, dotted
    target: str  # the imported module, dotted (a package's name for its __init__)
    path: Path
    where: str  # file:line, the file from the package's folder
    type_only: bool  # under ``if TYPE_CHECKING:``
    relative: bool


def module_name(path: Path, root: Path) -> str:
    """``a/b/c.py`` -> ``a.b.c``, ``a/b/__init__.py`` -> ``a.b`` (``root`` is the package ``a``)."""
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == INIT else parts)


def modules(root: Path) -> dict[str, Path]:
    """Every module of the package at ``root``, by dotted name."""
    return {module_name(p, root): p for p in sorted(root.rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports_of(name: str, path: Path, known: Iterable[str], root: Path) -> list[Import]:
    """The imports in one file of modules of the package at ``root``: absolute and relative,
    at any depth; ``from m import x`` names the module ``m.x`` when there is one."""
    known = set(known)
    prefix = root.name
    shown = path.relative_to(root.parent)
    is_package = path.name == f"{INIT}.py"
    package = name if is_package else name.rpartition(".")[0]
    out: list[Import] = []

    def visit(node: ast.AST, type_only: bool) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.body:
                visit(child, True)
            for child in node.orelse:
                visit(child, type_only)
            return
        targets: list[str] = []
        relative = False
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            relative = node.level > 0
            base = node.module or ""
            if relative:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, *([node.module] if node.module else [])])
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                targets.append(sub if sub in known else base)
        for target in targets:
            if target == prefix or target.startswith(prefix + "."):
                where = f"{shown}:{node.lineno}"
                out.append(Import(name, target, path, where, type_only, relative))
        for child in ast.iter_child_nodes(node):
            visit(child, type_only)

    visit(ast.parse(path.read_text(encoding="utf-8")), False)
    return out


def import_graph(root: Path) -> list[Import]:
    """Every import between the modules of the package at ``root``."""
    found = modules(root)
    return [i for n, p in found.items() for i in imports_of(n, p, found, root)]


def knots(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components that hold a cycle, each sorted (Tarjan's algorithm,
    iterative; nodes in sorted order, so the answer is reproducible)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []
    nodes = sorted(set(edges) | {t for ts in edges.values() for t in ts})
    for start in nodes:
        if start in index:
            continue
        work = [(start, iter(sorted(edges.get(start, ()))))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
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
                if len(component) > 1 or node in edges.get(node, ()):
                    components.append(sorted(component))
    return sorted(components)


def find_cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """One cycle ``[a, b, ..., a]`` through each of the :func:`knots`."""
    return [cycle_through(knot, edges) for knot in knots(edges)]


def cycle_through(component: list[str], edges: dict[str, set[str]]) -> list[str]:
    """A shortest cycle from the component's first node back to it (breadth first)."""
    inside = set(component)
    first = component[0]
    parent = {first: first}
    frontier = [first]
    while frontier:
        following = []
        for node in frontier:
            for child in sorted(edges.get(node, set()) & inside):
                if child == first:
                    path = [node]
                    while path[-1] != first:
                        path.append(parent[path[-1]])
                    return [*reversed(path), first]
                if child not in parent:
                    parent[child] = node
                    following.append(child)
        frontier = following
    raise AssertionError(f"no cycle through {component}")  # a component always has one


def _location(module: str, is_package: bool) -> list[str]:
    parts = module.split(".")
    return [*parts, INIT] if is_package else parts


def components(imp: Import, packages: set[str]) -> tuple[str, str, str]:
    """``(package, source component, target component)``: the innermost package holding both
    modules, and the child of it that holds each (``__init__`` for the package itself)."""
    a = _location(imp.source, imp.source in packages)
    b = _location(imp.target, imp.target in packages)
    common = 0
    while common < min(len(a), len(b)) and a[common] == b[common]:
        common += 1
    return ".".join(a[:common]), a[common], b[common]


# ---- the checker's own tests, on a small package written in tmp_path


def _write(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root / "pkg"


def test_find_cycles_reports_each_cycle_once() -> None:
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e"}, "f": {"a"}}
    assert find_cycles(edges) == [["a", "b", "c", "a"], ["e", "e"]]
    assert find_cycles({"a": {"b"}, "b": {"c"}}) == []


def test_graph_sees_function_level_relative_and_type_only_imports(tmp_path: Path) -> None:
    root = _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/sub/__init__.py": "from pkg.sub import low\n",
            "pkg/sub/low.py": "def f():\n    from pkg.sub.high import g\n",
            "pkg/sub/high.py": "from . import low\nfrom ..top import x\n",
            "pkg/top.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pkg\n",
        },
    )
    graph = import_graph(root)
    seen = {(i.source, i.target, i.where, i.type_only, i.relative) for i in graph}
    assert seen == {
        ("pkg.sub", "pkg.sub.low", "pkg/sub/__init__.py:1", False, False),
        ("pkg.sub.low", "pkg.sub.high", "pkg/sub/low.py:2", False, False),
        ("pkg.sub.high", "pkg.sub.low", "pkg/sub/high.py:1", False, True),
        ("pkg.sub.high", "pkg.top", "pkg/sub/high.py:2", False, True),
        ("pkg.top", "pkg", "pkg/top.py:3", True, False),
    }
    edges: dict[str, set[str]] = {}
    for i in graph:
        edges.setdefault(i.source, set()).add(i.target)
    assert find_cycles(edges) == [["pkg.sub.high", "pkg.sub.low", "pkg.sub.high"]]
    packages = {"pkg", "pkg.sub"}
    low_to_high, high_to_top = (
        next(i for i in graph if (i.source, i.target) == pair)
        for pair in (("pkg.sub.low", "pkg.sub.high"), ("pkg.sub.high", "pkg.top"))
    )
    assert components(low_to_high, packages) == ("pkg.sub", "low", "high")
    assert components(high_to_top, packages) == ("pkg", "sub", "top")
    top_to_root = next(i for i in graph if i.source == "pkg.top")
    assert components(top_to_root, packages) == ("pkg", "top", INIT)


# ---- respgrid itself

GRAPH = import_graph(SRC)
PACKAGES = {module_name(p, SRC) for p in SRC.rglob(f"{INIT}.py")}


def test_no_import_cycle() -> None:
    edges: dict[str, set[str]] = {}
    lines: dict[tuple[str, str], str] = {}
    for i in GRAPH:
        edges.setdefault(i.source, set()).add(i.target)
        lines.setdefault((i.source, i.target), i.where)
    found = knots(edges)
    shown = []
    for knot in found:
        cycle = cycle_through(knot, edges)
        shown.append(
            " -> ".join(cycle)
            + f"\n    at {', '.join(lines[edge] for edge in itertools.pairwise(cycle))}"
            + f"\n    (modules tied in this knot: {', '.join(knot)})"
        )
    assert not found, "import cycles:\n  " + "\n  ".join(shown)


def test_no_relative_import() -> None:
    relative = [f"{i.where}: {i.source} imports {i.target} relatively" for i in GRAPH if i.relative]
    assert not relative, "import modules by their full name:\n  " + "\n  ".join(relative)


def test_allowed_edges_are_acyclic() -> None:
    for package, table in ALLOWED.items():
        assert find_cycles(table) == [], f"ALLOWED[{package!r}] allows a cycle"


def test_allowed_names_existing_components() -> None:
    found: dict[str, set[str]] = {}
    for name in modules(SRC):
        parts = name.split(".")
        for depth in range(1, len(parts)):
            found.setdefault(".".join(parts[:depth]), set()).add(parts[depth])
    for package in PACKAGES:
        found.setdefault(package, set()).add(INIT)
    for package, table in ALLOWED.items():
        names = set(table) | {t for ts in table.values() for t in ts}
        stale = sorted(names - found.get(package, set()))
        assert not stale, f"ALLOWED[{package!r}] names {stale}, which are not in {package}"
    for package, children in found.items():
        missing = sorted(children - {INIT} - set(ALLOWED.get(package, {})))
        assert not missing, f"{package}: {missing} have no entry in ALLOWED[{package!r}]"


@pytest.mark.parametrize(
    "path", sorted(modules(SRC).values()), ids=lambda p: str(p.relative_to(SRC))
)
def test_imports_follow_the_allowed_edges(path: Path) -> None:
    known = modules(SRC)
    wrong: list[str] = []
    for i in (i for i in GRAPH if i.path == path and not i.type_only):
        if i.target not in known:
            wrong.append(f"{i.where}: imports {i.target}, which is not a module of respgrid")
            continue
        package, own, target = components(i, PACKAGES)
        if own == INIT:
            continue  # a package's __init__ gathers its own contents
        if package == "respgrid" and target == INIT:
            wrong.append(f"{i.where}: imports the package root; import the module instead")
            continue
        table = ALLOWED.get(package)
        if table is None:
            wrong.append(f"{i.where}: package {package} has no table in ALLOWED")
        elif own not in table:
            wrong.append(f"{i.where}: {package}.{own} has no entry in ALLOWED[{package!r}]")
        elif target not in table[own]:
            wrong.append(
                f"{i.where}: {package}: {own} imports {target} ({i.target}); "
                f"allowed: {sorted(table[own])}"
            )
    assert not wrong, "\n".join(wrong)


def test_import_respgrid_stays_light() -> None:
    code = (
        "import sys, respgrid; heavy = [m for m in ('matplotlib', 'PIL', 'rosbags', 'dask', "
        "'rospy') if m in sys.modules]; print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
