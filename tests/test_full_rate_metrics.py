"""Metrics at the simulation's own rate whatever the recording rate (``record_every``,
``--output-interval``): the master keeps the columns the metrics judge at every step, in both
loops, and the metrics of a run recorded every 10 or 7 steps are those of a run recorded at every
step, bit for bit; that keeping counts against the recording budget; a partial run is judged up
to its last completed step (a failed one: tests/test_native_loop.py, the FMU failing part way)."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

import cosim.master.loop as master
import cosim.master.budget as budget
import cosim.master.stepper as stepper
from cosim.cli import main
from cosim.systems.experiments import get_experiment
from cosim.master.loop import ConfigurationError, Master
from cosim.analysis.metrics import columns_needed, compute_metrics
from cosim.runs.runner import run_on
from tests.test_native_loop import assert_identical

LOOPS = ("python", "native")


def bits(metrics: dict) -> dict:
    """Metrics as exact bit patterns (NaN equals NaN, -0.0 differs from 0.0)."""
    return {k: float(v).hex() if isinstance(v, float) else v for k, v in metrics.items()}


@pytest.fixture(scope="module")
def runs(fmus):
    """(experiment, loop, record_every) -> Run: belt-pulse to 0.2 s (the step at 0.1 s: step metrics
    too), piezo-sine to 0.32 s (metrics from 0.3 s)."""
    if stepper.native_stepper()[0] is None:
        pytest.skip(f"the native loop cannot be built here: {stepper.native_stepper()[1]}")
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        for name, stop in (("belt-pulse", 0.2), ("piezo-sine", 0.32)):
            exp = replace(get_experiment(name), stop_time=stop)
            for loop in LOOPS:
                mp.setenv("COSIM_LOOP", loop)          # "native" is refused where the C loop cannot run
                for every in (1, 10, 7):
                    out[name, loop, every] = run_on(exp, fmus, record_every=every)
    return out


@pytest.mark.parametrize("name", ["belt-pulse", "piezo-sine"])
@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("every", [10, 7])
def test_metrics_do_not_depend_on_the_recording_rate(runs, name, loop, every):
    full, sparse = runs[name, loop, 1], runs[name, loop, every]
    assert full.ok and sparse.ok
    steps = len(full.result)
    assert len(sparse.result) == (steps - 1) // every + 1 + ((steps - 1) % every != 0)   # the recording decimated
    assert bits(sparse.metrics) == bits(full.metrics)
    assert bits(full.metrics) == bits(runs[name, "python", 1].metrics)                  # either loop
    # the rows the result holds would have given other numbers (u_tv 10 times smaller, peaks missed)
    exp = full.experiment
    assert bits(compute_metrics(sparse.result, exp)) != bits(full.metrics)


@pytest.mark.parametrize("every", [10, 7])
def test_run_judged_holds_the_metrics_columns_at_every_step(runs, every):
    full, sparse = runs["belt-pulse", "native", every], runs["belt-pulse", "python", 1]
    judged = full.judged
    assert judged.names == columns_needed(full.experiment)
    assert_identical(judged, sparse.result.select(judged.names))
    assert_identical(runs["belt-pulse", "python", every].judged, judged)               # the two loops
    assert_identical(sparse.judged, judged)                                           # every step: the result's
    assert full.result.time[-1] == judged.time[-1] == pytest.approx(0.2)


def test_streams_and_result_csv_keep_the_recorded_rows(fmus, tmp_path):
    exp = replace(get_experiment("belt-sigmoid"), stop_time=0.05)
    run = run_on(exp, fmus, record_every=10, stream_to=tmp_path / "stream.csv")
    assert len(run.result) == 51 and len(run.judged) == 501
    assert run.csv_file is not None
    assert len((tmp_path / "stream.csv").read_text().splitlines()) == 1 + 51


def test_metrics_json_says_the_metrics_are_judged_at_every_step(fmus, tmp_path):
    out = tmp_path / "run"
    assert main(["run", "belt-sigmoid", "--stop-time", "0.05", "--output-interval", "0.001", "--out", str(out)]) == 0
    written = json.loads((out / "metrics.json").read_text())
    assert written["metrics_rate"] == {"step": 1e-4, "every": 1}
    assert len((out / "result.csv").read_text().splitlines()) == 1 + 51
    exp = replace(get_experiment("belt-sigmoid"), stop_time=0.05)
    every_step = run_on(exp, fmus).metrics
    assert written["metrics"] == pytest.approx(every_step, rel=1e-15)   # as written to JSON (repr digits)


def test_the_kept_columns_count_against_the_recording_budget(fmus, monkeypatch, capsys):
    """belt-sigmoid to 0.01 s every 10 steps: 11 rows x (20 columns + time + grid) x 8 = 1936 bytes,
    and the 6 judged columns at 101 steps, with their times: 101 x 7 x 8 = 5656 bytes."""
    exp = replace(get_experiment("belt-sigmoid"), stop_time=0.01)
    assert len(columns_needed(exp)) == 6
    monkeypatch.setattr(budget, "RECORDING_BUDGET", 1936 + 5656)
    assert len(run_on(exp, fmus, record_every=10).judged) == 101
    monkeypatch.setattr(budget, "RECORDING_BUDGET", 1936 + 5655)
    with pytest.raises(ConfigurationError, match=r"^recording 11 rows of 20 columns \(every 10 steps of 0.0001 s up "
                                                 r"to t = 0.01 s\) and the 6 columns the metrics judge at every step "
                                                 r"\(101 rows\) needs 7.41 KiB, more than the recording budget "
                                                 r"\(7.41 KiB\): use --output-interval or a shorter --stop-time$"):
        run_on(exp, fmus, record_every=10)
    monkeypatch.setattr(budget, "RECORDING_BUDGET", 5000)          # the judged columns alone do not fit
    assert main(["run", "belt-sigmoid", "--stop-time", "0.01", "--output-interval", "0.001"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["cosim: error: recording 11 rows of 20 columns (every 10 steps of 0.0001 s up to t = 0.01 s) and "
                   "the 6 columns the metrics judge at every step (101 rows) needs 7.41 KiB, more than the recording "
                   "budget (4.88 KiB): use a shorter --stop-time (the metrics' columns are kept at every step "
                   "whatever --output-interval)"]
    monkeypatch.setattr(budget, "RECORDING_BUDGET", 101 * 22 * 8)  # every step: the result itself is judged
    assert len(run_on(exp, fmus).result) == 101


@pytest.mark.parametrize("loop", LOOPS)
def test_an_interrupted_run_is_judged_at_every_step_up_to_where_it_stopped(fmus, monkeypatch, loop, runs):
    """Progress (and so the interrupt) after every row: stopped at the 5th, 5 x 7 = 35 steps in; the
    metrics are those of a run recorded at every step stopped there too."""
    monkeypatch.setattr(master, "_PROGRESS_EVERY", 0.0)
    monkeypatch.setenv("COSIM_LOOP", loop)
    exp = replace(get_experiment("belt-pulse"), stop_time=0.2)

    def interrupted(every, calls):
        asked = []
        return run_on(exp, fmus, record_every=every,
                      interrupt=lambda: asked.append(1) or ("SIGINT" if len(asked) == calls else None))

    sparse, dense = interrupted(7, 5), interrupted(1, 35)
    assert sparse.interrupted == dense.interrupted == "SIGINT"
    assert sparse.status == dense.status == "interrupted at t = 0.0035 s by SIGINT"
    assert len(sparse.result) == 6 and len(sparse.judged) == len(dense.result) == 36
    assert_identical(sparse.judged, _first(runs["belt-pulse", "python", 1].judged, 36))
    assert bits(sparse.metrics) == bits(dense.metrics) and sparse.metrics


def _first(result, n):
    """The first ``n`` rows of a Result."""
    from cosim.master.result import Result
    return Result(result.time[:n], result.names, result.data[:n], types=result.types)


def test_judged_columns_must_be_recorded(fmus):
    with pytest.raises(ConfigurationError, match=r"judged column 'Trajectory.dy' is not recorded"):
        Master({"Trajectory": fmus["Trajectory"]}, record=["Trajectory.y"], judged=["Trajectory.dy"])
