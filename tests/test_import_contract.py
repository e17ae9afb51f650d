"""The packages form layers: every import (module level, inside functions, under TYPE_CHECKING) goes
down an allowed edge, and the package graph has no cycle (docs/architecture.md)."""

from __future__ import annotations

import ast
import functools
from collections.abc import Iterator, Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# package -> the packages it may import (besides itself); docs/architecture.md draws the same table
ALLOWED: dict[str, frozenset[str]] = {
    "common": frozenset(),
    "mesh": frozenset({"common"}),
    "mavlink_io": frozenset({"common"}),
    "gcs": frozenset({"common", "mesh", "mavlink_io"}),
    "companion": frozenset({"common", "mesh", "mavlink_io"}),
    "sitl_mock": frozenset({"common", "mesh", "mavlink_io", "companion"}),
    "experiments": frozenset({"common", "mesh", "mavlink_io", "gcs", "companion", "sitl_mock"}),
    "deploy": frozenset({"common", "mesh", "mavlink_io", "gcs", "companion", "sitl_mock", "experiments"}),
    "bench": frozenset({"common", "mesh", "mavlink_io", "gcs", "companion", "sitl_mock", "experiments"}),
    "tests": frozenset({"common", "mesh", "mavlink_io", "gcs", "companion", "sitl_mock", "experiments",
                        "deploy", "bench"}),
}
PACKAGES = tuple(ALLOWED)
# tests/ is a folder of modules, not a package: ``import lossy_proxy`` there is tests importing tests
TEST_MODULES = frozenset(p.stem for p in (ROOT / "tests").glob("*.py"))


def imported_packages(source: str, own: str) -> Iterator[tuple[int, str, str]]:
    """``(line, imported module, its top-level package)`` for every import of one of :data:`PACKAGES`
    anywhere in ``source`` (module level, functions, classes, ``if TYPE_CHECKING``); relative imports
    belong to ``own``."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            names = [own if node.level else (node.module or "")]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        else:
            continue
        for name in names:
            top = name.split(".")[0]
            if own == "tests" and top in TEST_MODULES:
                top = "tests"
            if top in ALLOWED:
                yield node.lineno, name, top


def package_sources(pkg: str) -> list[Path]:
    return sorted(p for p in (ROOT / pkg).rglob("*.py") if ".venv" not in p.parts)


@functools.cache
def observed_edges() -> dict[tuple[str, str], list[str]]:
    """``(importer, imported) -> ["file:line module", ...]`` over every package's sources."""
    edges: dict[tuple[str, str], list[str]] = {}
    for pkg in PACKAGES:
        for path in package_sources(pkg):
            for line, name, top in imported_packages(path.read_text(encoding="utf-8"), pkg):
                if top != pkg:
                    where = f"{path.relative_to(ROOT)}:{line} imports {name}"
                    edges.setdefault((pkg, top), []).append(where)
    return edges


def find_cycle(graph: Mapping[str, frozenset[str] | set[str]]) -> list[str] | None:
    """A cycle of ``graph`` as ``[a, b, ..., a]``, or ``None`` (depth-first search)."""
    state: dict[str, int] = {}  # 1 on the current path, 2 finished
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt):], nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_every_package_has_sources() -> None:
    missing = [pkg for pkg in PACKAGES if not package_sources(pkg)]
    assert not missing, f"packages without Python sources: {missing}"


def test_the_allowed_edges_form_layers() -> None:
    assert find_cycle(ALLOWED) is None


@pytest.mark.parametrize("pkg", PACKAGES)
def test_imports_follow_the_allowed_edges(pkg: str) -> None:
    bad = [where for (src, dst), sites in sorted(observed_edges().items()) if src == pkg
           and dst not in ALLOWED[pkg] for where in sites]
    assert not bad, (f"{pkg} may import only {sorted(ALLOWED[pkg]) or 'nothing of the project'}; "
                     "not allowed:\n  " + "\n  ".join(bad))


def test_the_package_graph_has_no_cycle() -> None:
    edges = observed_edges()
    graph: dict[str, set[str]] = {}
    for src, dst in edges:
        graph.setdefault(src, set()).add(dst)
    cycle = find_cycle(graph)
    if cycle:
        sites = [edges[(a, b)][0] for a, b in zip(cycle, cycle[1:], strict=False)]
        pytest.fail("import cycle " + " -> ".join(cycle) + ":\n  " + "\n  ".join(sites))


def test_the_scanner_sees_imports_inside_functions_and_type_checking() -> None:
    src = (
        "from typing import TYPE_CHECKING\n"
        "import numpy\n"
        "from . import bus\n"
        "if TYPE_CHECKING:\n"
        "    from sitl_mock.server import MockFleet\n"
        "def f():\n"
        "    import gcs.preplan\n"
        "    class C:\n"
        "        def g(self):\n"
        "            from companion.agent import Agent\n"
    )
    found = sorted((top, line) for line, _, top in imported_packages(src, "mesh"))
    assert found == [("companion", 10), ("gcs", 7), ("mesh", 3), ("sitl_mock", 5)]


def test_the_cycle_finder_names_the_cycle() -> None:
    graph = {"gcs": {"common", "companion"}, "companion": {"common", "gcs"}, "common": set()}
    assert find_cycle(graph) == ["companion", "gcs", "companion"]
    assert find_cycle({"gcs": {"common"}, "common": set()}) is None


def runtime_imports_of(source: str, module: str) -> list[int]:
    """Lines of ``source`` that import ``module`` when run (not under ``if TYPE_CHECKING``)."""
    tree = ast.parse(source)
    guarded: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            guarded.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    return [node.lineno for node in ast.walk(tree) if id(node) not in guarded
            and ((isinstance(node, ast.ImportFrom) and node.module == module)
                 or (isinstance(node, ast.Import) and any(a.name == module for a in node.names)))]


def test_the_agents_mechanism_modules_import_the_agent_only_for_annotations() -> None:
    # companion/agent.py binds the functions of its mechanism modules as its methods, so it imports
    # them first: one of them importing companion.agent when run would be a cycle that fails at import
    agent_src = (ROOT / "companion" / "agent.py").read_text(encoding="utf-8")
    bound = {name for line, name, _ in imported_packages(agent_src, "companion")} | {
        f"companion.{alias.name}" for node in ast.walk(ast.parse(agent_src))
        if isinstance(node, ast.ImportFrom) and node.module == "companion" for alias in node.names}
    mechanisms = sorted(m for m in bound if (ROOT / (m.replace(".", "/") + ".py")).is_file())
    assert "companion.ledger" in mechanisms and "companion.members" in mechanisms
    bad = [f"{m.replace('.', '/')}.py:{line}" for m in mechanisms
           for line in runtime_imports_of((ROOT / (m.replace(".", "/") + ".py")).read_text(encoding="utf-8"),
                                          "companion.agent")]
    assert not bad, "import companion.agent only under TYPE_CHECKING there:\n  " + "\n  ".join(bad)


def test_the_runtime_import_finder_skips_type_checking_blocks() -> None:
    src = ("from typing import TYPE_CHECKING\n"
           "if TYPE_CHECKING:\n"
           "    from companion.agent import Agent\n"
           "def f():\n"
           "    from companion.agent import Agent\n")
    assert runtime_imports_of(src, "companion.agent") == [5]
