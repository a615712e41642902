"""The points of a sweep: a grid, a seeded random sample, or both, checked before any is made.

A sweep is a list of points (``--set``-style overrides ``{"BeltDrive.m_load": 4.0}``). Points
come from a grid (:func:`grid_points`, the Cartesian product of value lists) or a seeded random
sample (:func:`sample_points`), or both (every sampled point at every grid point: the product,
:func:`combine_points`; a name is on one of them only). A ``--set`` name is not an axis too
(:func:`check_fixed`), every name is a parameter or input of the experiment's FMUs
(:func:`check_names`), and a sweep whose points would not fit in memory is refused before any
is made (:func:`check_point_count`). :class:`SweepError` is every bad sweep specification.
"""

from __future__ import annotations

import itertools
import math
from typing import Any, Iterable, Sequence

from cosim.systems.experiments import Experiment

__all__ = ["SweepError", "DISTRIBUTIONS", "parse_grid", "parse_sample", "grid_points", "sample_points",
           "combine_points", "check_fixed", "POINT_BYTES", "check_point_count", "check_names"]

#: distributions of ``--sample NAME=DIST:ARGS``
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "int", "choice")


class SweepError(ValueError):
    """Bad sweep specification (raised before anything runs)."""


def _value(text: str):
    """A grid value: int, float, true/false, or the string itself."""
    t = text.strip()
    low = t.lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            pass
    return t


def _split_spec(spec: str, option: str) -> tuple[str, str]:
    name, eq, rest = spec.partition("=")
    name = name.strip()
    if not eq or "." not in name or not rest.strip():
        raise SweepError(f"{option} {spec!r}: expected COMPONENT.NAME=..., e.g. BeltDrive.m_load=1,2,4")
    return name, rest.strip()


def parse_grid(spec: str) -> tuple[str, list]:
    """``"BeltDrive.m_load=1,2,4"`` -> ``("BeltDrive.m_load", [1, 2, 4])``."""
    name, rest = _split_spec(spec, "--grid")
    values = [_value(v) for v in rest.split(",") if v.strip()]
    if not values:
        raise SweepError(f"--grid {spec!r}: no values")
    return name, values


def parse_sample(spec: str) -> tuple[str, str, list]:
    """``"BeltDrive.m_load=uniform:1:10"`` -> ``(name, "uniform", [1.0, 10.0])``.

    Distributions: ``uniform:LO:HI``, ``loguniform:LO:HI`` (LO > 0), ``normal:MEAN:SD``,
    ``int:LO:HI`` (both included), ``choice:A|B|C``.
    """
    name, rest = _split_spec(spec, "--sample")
    dist, _, args = rest.partition(":")
    dist = dist.strip().lower()
    if dist not in DISTRIBUTIONS:
        raise SweepError(f"--sample {spec!r}: unknown distribution {dist!r}: use one of {', '.join(DISTRIBUTIONS)}")
    if dist == "choice":
        values = [_value(v) for v in args.split("|") if v.strip()]
        if not values:
            raise SweepError(f"--sample {spec!r}: choice needs values, e.g. choice:1|2|4")
        return name, dist, values
    parts = args.split(":")
    try:
        a, b = (float(p) for p in parts)
    except ValueError:
        raise SweepError(f"--sample {spec!r}: expected {dist}:A:B with two numbers") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise SweepError(f"--sample {spec!r}: bounds must be finite")
    if dist in ("uniform", "loguniform", "int") and not a <= b:
        raise SweepError(f"--sample {spec!r}: need LO <= HI")
    if dist == "loguniform" and a <= 0:
        raise SweepError(f"--sample {spec!r}: loguniform needs LO > 0")
    if dist == "normal" and b < 0:
        raise SweepError(f"--sample {spec!r}: the standard deviation must be >= 0")
    if dist == "int" and not (a.is_integer() and b.is_integer()):
        raise SweepError(f"--sample {spec!r}: int needs whole bounds")
    return name, dist, [a, b]


def grid_points(specs: Sequence[str]) -> list[dict[str, Any]]:
    """The Cartesian product of the ``--grid`` specs, last spec varying fastest."""
    axes = [parse_grid(s) for s in specs]
    names = [n for n, _ in axes]
    if len(set(names)) != len(names):
        raise SweepError(f"--grid names a variable twice: {', '.join(names)}")
    return [dict(zip(names, combo)) for combo in itertools.product(*(v for _, v in axes))]


def sample_points(specs: Sequence[str], n: int, seed: int) -> list[dict[str, Any]]:
    """``n`` points drawn with ``numpy.random.default_rng(seed)``, one spec after the other."""
    import numpy as np

    _check_samples(n)
    parsed = [parse_sample(s) for s in specs]
    names = [p[0] for p in parsed]
    if len(set(names)) != len(names):
        raise SweepError(f"--sample names a variable twice: {', '.join(names)}")
    rng = np.random.default_rng(seed)
    columns = []
    for _, dist, args in parsed:
        if dist == "uniform":
            col = rng.uniform(args[0], args[1], n).tolist()
        elif dist == "loguniform":
            col = np.exp(rng.uniform(math.log(args[0]), math.log(args[1]), n)).tolist()
        elif dist == "normal":
            col = rng.normal(args[0], args[1], n).tolist()
        elif dist == "int":
            col = [int(x) for x in rng.integers(int(args[0]), int(args[1]) + 1, n)]
        else:
            col = [args[int(i)] for i in rng.integers(0, len(args), n)]
        columns.append(col)
    return [dict(zip(names, values)) for values in zip(*columns)]


def _check_samples(n) -> None:
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise SweepError(f"--samples {n!r}: must be a whole number >= 1")


def combine_points(grid: list[dict] | None, sample: list[dict] | None) -> list[dict]:
    """Every sampled point at every grid point (either may be missing): the product, grid points
    outer. SweepError if a name is on both (the sample would replace the grid's values)."""
    grid = grid or [{}]
    sample = sample or [{}]
    both = sorted(set(grid[0]) & set(sample[0]))
    if both:
        raise SweepError(f"{both[0]} is given to both --grid and --sample: give each name to one of them "
                         "(with both options every sampled point runs at every grid point)")
    return [{**g, **s} for g in grid for s in sample]


def check_fixed(fixed: dict, points: Sequence[dict]) -> None:
    """SweepError if a ``--set`` name is also an axis of the points (it would be overridden there)."""
    both = sorted(set(fixed) & {k for p in points[:1] for k in p})
    if both:
        raise SweepError(f"--set {both[0]} is also a --grid or --sample axis: give the name once "
                         "(--set holds a value at every point, an axis varies it)")


#: memory one point takes while its sweep runs (its overrides, task, Dask future, result, table row) [bytes]
POINT_BYTES = 4096


def check_point_count(grid_specs: Sequence[str], samples: int | None) -> int:
    """The number of points ``--grid`` specs and ``--samples`` make (grid values x samples); SweepError
    before any point is made if that is not a whole number >= 1 or their table would not fit in memory
    (:data:`POINT_BYTES` a point, against :func:`cosim.master.budget.recording_budget`)."""
    from cosim.master.budget import _bytes, recording_budget

    if samples is not None:
        _check_samples(samples)
    axes = [parse_grid(s) for s in grid_specs]
    count = math.prod(len(values) for _, values in axes) * (samples or 1)
    budget, what = recording_budget()
    if count * POINT_BYTES > budget:
        made = " x ".join([*(f"{len(values)} values of {name}" for name, values in axes),
                           *([f"{samples} samples"] if samples else [])])
        raise SweepError(f"the sweep has {count:,} points ({made}): they need about {_bytes(count * POINT_BYTES)} "
                         f"({_bytes(POINT_BYTES)} a point), more than {what} ({_bytes(budget)}): give fewer "
                         "points, or split the sweep")
    return count


def check_names(experiment: Experiment, names: Iterable[str], fmu_dir=None) -> None:
    """Raise SweepError if a name is not a parameter (or input) of the experiment's components."""
    from fmpy import read_model_description

    from cosim.fmus.build import resolve_fmus
    from cosim.fmus.sources import DEFAULT_OUT

    names = list(names)
    if not names:
        return
    try:
        paths = resolve_fmus(sorted(set(experiment.fmus.values())), fmu_dir or DEFAULT_OUT)
    except KeyError as exc:
        raise SweepError(exc.args[0]) from None
    cache: dict[str, dict] = {}
    for qname in names:
        comp, _, var = qname.partition(".")
        if comp not in experiment.fmus:
            raise SweepError(f"unknown component {comp!r} in {qname!r}: components are "
                             f"{', '.join(experiment.fmus)}")
        fmu = experiment.fmus[comp]
        if fmu not in cache:
            md = read_model_description(str(paths[fmu]))
            cache[fmu] = {v.name: v.causality for v in md.modelVariables}
        if cache[fmu].get(var) not in ("parameter", "input"):
            valid = sorted(v for v, c in cache[fmu].items() if c in ("parameter", "input"))
            raise SweepError(f"{comp} has no parameter or input {var!r}: valid names are {', '.join(valid)}")
