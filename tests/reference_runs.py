"""The built-in experiments' reference results (tests/reference/*.csv) for the closed-loop tests:
the runs test_references.py makes (shared through the plugin's ``cosim_run`` cache), parts of a
reference by time, and the comparison at a tolerance scaled to each column."""

from __future__ import annotations

from pathlib import Path

from cosim.master.result import Result
from cosim.testing import assert_results_close

REFERENCE = Path(__file__).with_name("reference")

#: the largest difference allowed, as a share of the column's largest |value| in the reference
#: (and, relative, of a metric): see the closed-loop test modules' docstrings for why
SCALED_TOL = 1e-9


def reference_run(cosim_run, fmus, experiment: str, overrides=None, **options):
    """The run of ``experiment`` on the session's FMUs, the one test_references.py compares (cached)."""
    return cosim_run(experiment, overrides, fmu_dir=next(iter(fmus.values())).parent, **options)


def reference(experiment: str, start: float = -float("inf"), stop: float = float("inf")) -> Result:
    """The reference result of ``experiment``, its rows from ``start`` to ``stop`` [s]."""
    ref = Result.from_csv(REFERENCE / f"{experiment}.csv")
    keep = (ref.time >= start - 1e-12) & (ref.time <= stop + 1e-12)
    return Result(ref.time[keep], ref.names, ref.data[keep], types=ref.types)


def assert_reproduces(run, ref: Result, columns=None, tol: float = SCALED_TOL, atol: float | None = None) -> None:
    """Every column of ``ref`` (or ``columns``) within ``tol`` times its largest |value| of the run's
    values at the reference's times (or within ``atol``, in the column's unit)."""
    for name in ref.names if columns is None else columns:
        scale = float(abs(ref[name]).max()) if len(ref) else 0.0
        assert_results_close(run, ref, [name], rtol=0.0, atol=tol * scale if atol is None else atol)
