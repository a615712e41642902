"""Assertions on co-simulation results, for pytest (also ``cosim compare``).

:func:`compare_results` compares two results column by column on the reference's time points;
:func:`assert_results_close` fails with the column, the first time it is out of tolerance and the
largest absolute and relative difference; :func:`assert_metric` checks a run's metric against
bounds. A value passes where ``|actual - reference| <= atol + rtol * |reference|`` (numpy's
``isclose`` rule); NaN matches NaN; non-numeric columns (Strings, Booleans) must be equal.

The reference's time points must be among the actual result's (a reference recorded every 1 ms
against a run recorded every 0.1 ms): each is matched to the actual time within ``1e-9`` of the
step, never interpolated. The pytest plugin (:mod:`cosim.testing.plugin`) registers this module
for pytest's assertion rewriting.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["ColumnDifference", "Comparison", "compare_results", "assert_results_close", "assert_metric",
           "load_result", "decimate"]


def load_result(source):
    """A :class:`cosim.master.result.Result` from a Result, a finished :class:`cosim.runs.run.Run`, or a CSV path."""
    from cosim.master.result import Result
    if isinstance(source, Result):
        return source
    if hasattr(source, "result") and isinstance(source.result, Result):
        return source.result
    if isinstance(source, (str, Path)):
        return Result.from_csv(source)
    raise TypeError(f"cannot compare {type(source).__name__}: give a Result, a Run or the path of a result CSV")


def decimate(result, every: float):
    """The rows of ``result`` at whole multiples of ``every`` [s] from its first time (a reference kept small)."""
    from cosim.master.result import Result
    r = load_result(result)
    if not (every > 0 and math.isfinite(every)):
        raise ValueError(f"every = {every!r} s: give a time > 0")
    if len(r) == 0:
        return r
    k = (r.time - r.time[0]) / every
    keep = np.abs(k - np.round(k)) <= 1e-6
    out = r.select(r.names)
    return Result(r.time[keep], r.names, out.data[keep], status=r.status, wall_time=r.wall_time)


@dataclass(frozen=True)
class ColumnDifference:
    """How one column of a result differs from its reference (differences in the column's unit)."""

    column: str
    ok: bool
    max_abs: float                      # largest |actual - reference|
    max_rel: float                      # largest |actual - reference| / |reference| (inf where reference is 0)
    first_time: float | None            # first time [s] out of tolerance, or None
    at_max: float | None                # time [s] of the largest absolute difference
    points: int                         # reference points compared
    note: str = ""                      # why the column could not be compared (missing, ...)
    mismatches: int = 0                 # points out of tolerance (for Strings and Booleans: unequal)

    def describe(self) -> str:
        if self.note:
            return f"{self.column}: {self.note}"
        if self.ok:
            return f"{self.column}: within tolerance at {self.points} points (max abs {self.max_abs:.3g})"
        if math.isnan(self.max_abs):
            return (f"{self.column}: first differs at t = {self.first_time:.9g} s; {self.mismatches} of "
                    f"{self.points} values differ")
        return (f"{self.column}: first out of tolerance at t = {self.first_time:.9g} s; largest difference "
                f"{self.max_abs:.6g} (at t = {self.at_max:.9g} s), largest relative {self.max_rel:.3g}")


@dataclass(frozen=True)
class Comparison:
    """The result of :func:`compare_results`: one :class:`ColumnDifference` per compared column."""

    columns: tuple[ColumnDifference, ...]
    rtol: float
    atol: float
    problem: str = ""                   # a mismatch of the whole results (time points), or ""

    @property
    def ok(self) -> bool:
        return not self.problem and all(c.ok for c in self.columns)

    @property
    def failed(self) -> list[ColumnDifference]:
        return [c for c in self.columns if not c.ok]

    def table(self) -> str:
        """A plain-text table: column, status, largest abs and rel difference, first time out of tolerance."""
        rows = [("column", "", "max abs diff", "max rel diff", "first out at [s]")]
        for c in self.columns:
            if c.note:
                rows.append((c.column, "FAIL", "", "", c.note))
                continue
            rows.append((c.column, "ok" if c.ok else "FAIL",
                         f"{c.mismatches} differ" if math.isnan(c.max_abs) else f"{c.max_abs:.4g}",
                         "" if math.isnan(c.max_rel) else f"{c.max_rel:.4g}",
                         "" if c.first_time is None else f"{c.first_time:.9g}"))
        widths = [max(len(r[i]) for r in rows) for i in range(5)]
        lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
        if self.problem:
            lines.append(self.problem)
        return "\n".join(lines)

    def message(self) -> str:
        """What a failing assertion says: each failing column, its first failing time and largest differences."""
        if self.ok:
            return "the results agree"
        head = f"results differ (rtol={self.rtol:g}, atol={self.atol:g})"
        parts = [self.problem] if self.problem else []
        parts += [c.describe() for c in self.failed]
        return head + ":\n  " + "\n  ".join(parts)


def compare_results(actual, reference, columns: Sequence[str] | None = None, *, rtol: float = 1e-9,
                    atol: float = 0.0, time_tol: float = 1e-9) -> Comparison:
    """Compare ``actual`` with ``reference`` (Results, Runs or CSV paths) column by column.

    ``columns``: those to compare (default every column of the reference). Each reference time
    point is matched to the actual time within ``time_tol`` [s] plus 1e-12 of its magnitude.
    """
    if not (rtol >= 0 and atol >= 0):
        raise ValueError(f"rtol = {rtol!r} and atol = {atol!r} must be numbers >= 0")
    a, r = load_result(actual), load_result(reference)
    names = list(r.names) if columns is None else [c for c in columns if c != "time"]
    rows, problem = _match_times(a.time, r.time, time_tol)
    diffs = []
    for name in names:
        if name not in r:
            diffs.append(ColumnDifference(name, False, math.nan, math.nan, None, None, 0,
                                          "not in the reference"))
            continue
        if name not in a:
            diffs.append(ColumnDifference(name, False, math.nan, math.nan, None, None, 0,
                                          "not in the result"))
            continue
        if rows is None:
            diffs.append(ColumnDifference(name, False, math.nan, math.nan, None, None, 0,
                                          "not compared: the time points differ"))
            continue
        diffs.append(_column(name, np.asarray(a[name])[rows], np.asarray(r[name]), r.time, rtol, atol))
    return Comparison(tuple(diffs), rtol, atol, problem)


def _match_times(actual: np.ndarray, reference: np.ndarray, tol: float) -> tuple[np.ndarray | None, str]:
    """Indices into ``actual`` of the reference's time points, or None and what does not match."""
    if len(reference) == 0:
        return np.zeros(0, dtype=int), ""
    if len(actual) == 0:
        return None, f"the result has no rows; the reference has {len(reference)}"
    idx = np.clip(np.searchsorted(actual, reference), 1, len(actual) - 1) if len(actual) > 1 else \
        np.zeros(len(reference), dtype=int)
    if len(actual) > 1:
        left = actual[idx - 1]
        idx = np.where(np.abs(reference - left) <= np.abs(actual[idx] - reference), idx - 1, idx)
    off = np.abs(actual[idx] - reference) > tol + 1e-12 * np.abs(reference)
    if off.any():
        t = float(reference[np.argmax(off)])
        return None, (f"the reference's time point t = {t:.9g} s is not among the result's "
                      f"(result from {actual[0]:.9g} to {actual[-1]:.9g} s, {len(actual)} rows; reference "
                      f"{len(reference)} rows)")
    return idx, ""


def _column(name: str, a: np.ndarray, r: np.ndarray, t: np.ndarray, rtol: float, atol: float) -> ColumnDifference:
    numeric = a.dtype.kind in "fiu" and r.dtype.kind in "fiu"
    if not numeric:
        bad = np.asarray(a != r, dtype=bool)
        first = float(t[np.argmax(bad)]) if bad.any() else None
        return ColumnDifference(name, not bad.any(), math.nan, math.nan, first, first, len(r),
                                mismatches=int(bad.sum()))
    a, r = a.astype(float), r.astype(float)
    both_nan = np.isnan(a) & np.isnan(r)
    with np.errstate(invalid="ignore", divide="ignore"):
        diff = np.where(both_nan, 0.0, np.abs(a - r))
        diff = np.where(np.isnan(diff), np.inf, diff)              # NaN against a number
        rel = np.where(diff == 0, 0.0, diff / np.abs(r))
    bad = diff > atol + rtol * np.abs(np.where(np.isnan(r), 0.0, r))
    i_max = int(np.argmax(diff)) if len(diff) else 0
    return ColumnDifference(
        name, not bad.any(), float(diff.max()) if len(diff) else 0.0,
        float(np.nanmax(rel)) if len(rel) else 0.0,
        float(t[np.argmax(bad)]) if bad.any() else None,
        float(t[i_max]) if len(diff) else None, len(r), mismatches=int(bad.sum()))


def assert_results_close(actual, reference, columns: Sequence[str] | None = None, *, rtol: float = 1e-9,
                         atol: float = 0.0) -> Comparison:
    """AssertionError naming each column out of tolerance, the first time it is, and its largest
    absolute and relative difference; returns the :class:`Comparison` when all agree."""
    comparison = compare_results(actual, reference, columns, rtol=rtol, atol=atol)
    if not comparison.ok:
        raise AssertionError(comparison.message())
    return comparison


_BOUNDS = {"lt": (operator.lt, "<"), "le": (operator.le, "<="), "gt": (operator.gt, ">"),
           "ge": (operator.ge, ">=")}


def assert_metric(run, name: str, *, lt: float | None = None, le: float | None = None, gt: float | None = None,
                  ge: float | None = None, approx: float | None = None, rel: float = 1e-6,
                  abs: float = 0.0) -> float:  # noqa: A002 - pytest.approx's names
    """Check one metric of a finished run (a :class:`cosim.runs.run.Run` or its metrics dict); returns it.

    ``lt``/``le``/``gt``/``ge`` are bounds, ``approx`` a value within ``rel`` (relative) or ``abs``.
    A run that failed is an AssertionError with its status, never a passing check.
    """
    metrics = getattr(run, "metrics", run)
    error = getattr(run, "error", None)
    if error:
        raise AssertionError(f"metric {name!r}: the run failed: {error}")
    if name not in metrics:
        raise AssertionError(f"the run has no metric {name!r}: it has {', '.join(sorted(metrics)) or 'none'}")
    value = metrics[name]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or math.isnan(value):
        reason = getattr(run, "reasons", {}).get(name, "")
        raise AssertionError(f"metric {name!r} has no value ({value!r}){': ' + reason if reason else ''}")
    given = {k: v for k, v in dict(lt=lt, le=le, gt=gt, ge=ge).items() if v is not None}
    if not given and approx is None:
        raise ValueError("assert_metric: give a bound (lt, le, gt, ge) or approx")
    for key, bound in given.items():
        test, sign = _BOUNDS[key]
        if not test(value, bound):
            raise AssertionError(f"metric {name} = {value:.6g} is not {sign} {bound:.6g}")
    if approx is not None and not math.isclose(value, approx, rel_tol=rel, abs_tol=abs):
        raise AssertionError(f"metric {name} = {value:.9g} is not {approx:.9g} within rel {rel:g} / abs {abs:g} "
                             f"(off by {value - approx:.3g})")
    return value


def _names(text: str | None) -> list[str] | None:
    return None if text is None else [n.strip() for n in text.split(",") if n.strip()]


def compare_command(actual: str, reference: str, columns: str | None, rtol: float, atol: float,
                    stream=None) -> int:
    """``cosim compare``: print the per-column table; 0 when every column agrees, 1 otherwise."""
    import sys
    stream = sys.stdout if stream is None else stream
    comparison = compare_results(actual, reference, _names(columns), rtol=rtol, atol=atol)
    print(comparison.table(), file=stream)
    bad = comparison.failed
    if comparison.ok:
        print(f"{len(comparison.columns)} columns agree (rtol={rtol:g}, atol={atol:g})", file=stream)
        return 0
    print(f"{len(bad)} of {len(comparison.columns)} columns differ: {', '.join(c.column for c in bad)}"
          if bad else comparison.problem, file=stream)
    return 1

