"""The initialisation exchange's order: which outputs depend on which inputs in initialisation
mode, and the algebraic loops among the components (solved by sweeping until the values settle)."""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence


#: the initialisation exchange's algebraic loops: relative and absolute tolerance, most sweeps
INIT_RTOL, INIT_ATOL, INIT_SWEEPS = 1e-10, 1e-12, 100


def _settled(old, new) -> bool:
    """Whether an output in an algebraic loop has stopped changing: Reals within the tolerances."""
    if isinstance(new, float) and isinstance(old, float):
        return abs(new - old) <= INIT_ATOL + INIT_RTOL * abs(new)
    return new == old


def _change(old, new) -> float:
    if isinstance(new, float) and isinstance(old, float):
        return abs(new - old) if math.isfinite(new - old) else math.inf
    return 0.0 if new == old else math.inf


def initial_dependencies(md) -> dict[str, set[str]]:
    """Per output of a model description: the inputs its value depends on in initialisation mode.

    From the output's ModelStructure ``InitialUnknowns`` entry, else its ``Outputs`` entry: no
    ``dependencies`` attribute (or no entry) means every input, an empty one none.
    """
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    listed = {u.variable.name: u.dependencies for u in md.outputs}
    listed.update({u.variable.name: u.dependencies for u in md.initialUnknowns if u.variable.causality == "output"})
    return {v.name: set(inputs) if listed.get(v.name) is None else {d.name for d in listed[v.name]} & inputs
            for v in md.modelVariables if v.causality == "output"}


def _strongly_connected(edges: Mapping[Any, Sequence[Any]]) -> list[list]:
    """The strongly connected components of a directed graph, in topological order (Kosaraju's
    algorithm, without recursion); nodes within one in the order ``edges`` lists them."""
    finished, seen = [], set()
    for root in edges:
        if root in seen:
            continue
        seen.add(root)
        stack = [(root, iter(edges[root]))]
        while stack:
            node, rest = stack[-1]
            for nxt in rest:
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, iter(edges[nxt])))
                    break
            else:
                stack.pop()
                finished.append(node)
    reverse = {node: [] for node in edges}
    for node, targets in edges.items():
        for nxt in targets:
            reverse[nxt].append(node)
    rank = {node: i for i, node in enumerate(edges)}
    groups, done = [], set()
    for root in reversed(finished):
        if root in done:
            continue
        done.add(root)
        group, todo = [], [root]
        while todo:
            node = todo.pop()
            group.append(node)
            for prev in reverse[node]:
                if prev not in done:
                    done.add(prev)
                    todo.append(prev)
        groups.append(sorted(group, key=rank.__getitem__))
    return groups
