"""The import graph of the project's packages: no circle, and the master below what runs it.

Every import counts, function-local ones too (read from the source with :mod:`ast`, so a lazy
import inside a function is a dependency like any other).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("cosim", "fmu_runtime", "controller_fmu", "plant_models")
#: the master and what it stands on; none of these may reach the layers that use the master
MASTER = "cosim.master"
ABOVE_MASTER = ("cosim.experiments", "cosim.ssp", "cosim.hosts", "cosim.runner", "cosim.figures", "cosim.studies",
                "cosim.sweep", "cosim.cli", "cosim.metrics", "cosim.tuning")


def _module(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path = ROOT, packages=PACKAGES) -> dict[str, set[str]]:
    """Module -> the project's modules it imports (anywhere in its source)."""
    files = {_module(f, root): f for p in packages for f in sorted((root / p).rglob("*.py"))}
    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        package = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = ".".join(package[:len(package) - node.level + 1] + [node.module or ""]).strip(".") \
                    if node.level else node.module
                targets.add(base)
                targets.update(f"{base}.{a.name}" for a in node.names)
        found = set()
        for t in targets:
            while t not in files and "." in t:
                t = t.rsplit(".", 1)[0]
            if t in files and t != mod:
                found.add(t)
        graph[mod] = found
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A circle ``[a, b, ..., a]`` in ``graph``, or None."""
    state: dict[str, int] = {}             # 1: on the path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (found := visit(start)):
            return found
    return None


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for nxt in graph.get(todo.pop(), ()):
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def test_the_packages_have_no_import_circle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_the_master_imports_nothing_of_the_layers_above_it():
    graph = import_graph()
    above = sorted(m for m in reachable(graph, MASTER)
                   if any(m == a or m.startswith(a + "_") or m.startswith(a + ".") for a in ABOVE_MASTER))
    assert not above, f"{MASTER} imports (directly or through others) {', '.join(above)}"


def test_a_circle_through_a_function_local_import_is_found(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.b import g\n")
    (pkg / "b.py").write_text("def g():\n    from . import a\n    return a\n")
    assert find_cycle(import_graph(tmp_path, ("pkg",))) == ["pkg.a", "pkg.b", "pkg.a"]
