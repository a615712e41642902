"""The import graph of the project's packages: no circle, and imports that point down cosim's rooms.

Every import counts, function-local ones too (read from the source with :mod:`ast`, so a lazy
import inside a function is a dependency like any other).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("cosim", "fmu_runtime", "controller_fmu", "plant_models")
#: cosim's rooms, lowest first: a module may import its own room and the rooms below it, never one
#: above (the shared small modules at the top of the package are the floor; ``cosim`` itself, the
#: public API, imports its names lazily by name and is above everything)
LAYERS = (
    ("cosim.errors", "cosim.files", "cosim.caches", "cosim.leftovers", "cosim.archives"),
    ("cosim.fmus",),
    ("cosim.master",),
    ("cosim.systems",),
    ("cosim.hosts",),
    ("cosim.analysis",),
    ("cosim.runs",),
    ("cosim.sweeps",),
    ("cosim.studies",),
    ("cosim.testing",),
    ("cosim.cli",),
)
#: what goes into an FMU: never the host side
FMU_SIDE = ("fmu_runtime", "controller_fmu", "plant_models")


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


def layer(module: str) -> int | None:
    """The index in :data:`LAYERS` of the room ``module`` is in (None: not a room of cosim's)."""
    for i, rooms in enumerate(LAYERS):
        if any(module == r or module.startswith(r + ".") for r in rooms):
            return i
    return None


def downward_violations(graph: dict[str, set[str]]) -> list[str]:
    """``a -> b`` for every import of a room above ``a``'s own, or of the host side by the FMU side."""
    found = []
    for mod, targets in sorted(graph.items()):
        here = layer(mod)
        for t in sorted(targets):
            there = layer(t)
            if here is not None and there is not None and there > here:
                found.append(f"{mod} -> {t}")
            if mod.split(".")[0] in FMU_SIDE and t.split(".")[0] == "cosim":
                found.append(f"{mod} -> {t}")
    return found


def test_every_module_of_cosim_is_in_a_room():
    outside = sorted(m for m in import_graph() if m.startswith("cosim.") and layer(m) is None)
    assert not outside, f"modules in no room of LAYERS: {', '.join(outside)}"


def test_imports_point_down_the_rooms():
    wrong = downward_violations(import_graph())
    assert not wrong, "imports of a room above: " + "; ".join(wrong)


def test_an_import_from_a_room_above_is_found():
    graph = {"cosim.master.loop": {"cosim.systems.experiments"}, "cosim.systems.experiments": {"cosim.master.loop"},
             "plant_models.x": {"cosim.errors"}, "cosim.cli.entry": {"cosim.master.loop"}}
    assert downward_violations(graph) == ["cosim.master.loop -> cosim.systems.experiments",
                                          "plant_models.x -> cosim.errors"]


def test_a_circle_through_a_function_local_import_is_found(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.b import g\n")
    (pkg / "b.py").write_text("def g():\n    from . import a\n    return a\n")
    assert find_cycle(import_graph(tmp_path, ("pkg",))) == ["pkg.a", "pkg.b", "pkg.a"]
