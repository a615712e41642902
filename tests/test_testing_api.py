"""The API users test their systems with: cosim.run_experiment, RunFailed, cosim.testing, cosim compare,
the pytest plugin (cosim.testing.plugin)."""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import cosim
from cosim.fmus.sources import ROOT
from cosim.master.result import Result
from cosim.testing import assert_metric, assert_results_close, compare_results, decimate


@pytest.fixture
def fmu_dir(fmus):
    """The folder of the built FMUs."""
    return next(iter(fmus.values())).parent


def grid(n=11, h=1e-4):
    return np.arange(n) * h


def result(**cols) -> Result:
    t = grid(len(next(iter(cols.values()))))
    return Result(t, list(cols), np.column_stack(list(cols.values())))


# --- cosim.testing ------------------------------------------------------------------------------
def test_equal_results_agree_and_a_changed_value_is_named_by_column_and_time():
    a = result(**{"P.x": np.linspace(0, 1, 11), "P.v": np.ones(11)})
    assert compare_results(a, a).ok
    b = result(**{"P.x": np.linspace(0, 1, 11), "P.v": np.ones(11)})
    b.data[7, 0] += 1e-3
    with pytest.raises(AssertionError) as info:
        assert_results_close(b, a, rtol=1e-6)
    text = str(info.value)
    assert "P.x: first out of tolerance at t = 0.0007 s" in text
    assert "largest difference 0.001" in text and "P.v" not in text
    assert_results_close(b, a, atol=2e-3)                      # within an absolute tolerance


def test_a_reference_recorded_less_often_is_compared_on_its_own_time_points():
    fine = result(x=np.sin(np.arange(101) * 0.1))
    coarse = decimate(fine, 1e-3)
    assert len(coarse) == 11 and np.array_equal(coarse.time, fine.time[::10])
    assert compare_results(fine, coarse).ok
    off = Result(coarse.time + 5e-5, coarse.names, coarse.data)
    cmp = compare_results(fine, off)
    assert not cmp.ok and "is not among the result's" in cmp.problem


def test_a_missing_column_and_nan_against_a_number_fail_nan_against_nan_agrees():
    a = result(x=np.array([0.0, np.nan, 2.0]))
    assert compare_results(a, a).ok
    b = result(x=np.array([0.0, 1.0, 2.0]))
    cmp = compare_results(a, b)
    assert not cmp.ok and cmp.failed[0].first_time == pytest.approx(1e-4)
    cmp = compare_results(result(y=np.zeros(3)), b)
    assert cmp.failed[0].note == "not in the result"


def test_assert_metric_checks_bounds_and_never_passes_a_failed_run():
    class R:
        metrics, reasons, error = {"e_rms": 2.0e-5, "t_s": float("nan")}, {"t_s": "not settled"}, None
    assert assert_metric(R, "e_rms", lt=3e-5, gt=1e-5) == 2e-5
    with pytest.raises(AssertionError, match=r"e_rms = 2e-05 is not < 1e-05"):
        assert_metric(R, "e_rms", lt=1e-5)
    with pytest.raises(AssertionError, match="has no value .*not settled"):
        assert_metric(R, "t_s", lt=1.0)
    with pytest.raises(AssertionError, match="has no metric 'u_rms'"):
        assert_metric(R, "u_rms", lt=1.0)

    class Failed(R):
        error = "BeltDrive: fmi2DoStep at t = 0.1 s returned discard: carriage left its stroke"
    with pytest.raises(AssertionError, match="the run failed: BeltDrive"):
        assert_metric(Failed, "e_rms", lt=1.0)


# --- a run that failed cannot pass silently -------------------------------------------------------
def test_a_run_an_fmu_stops_raises_with_the_fmu_message_and_the_partial_result(fmu_dir):
    """A 2 m pulse drives the carriage out of its stroke at t = 0.31 s: RunFailed, never a quiet Run."""
    with pytest.raises(cosim.RunFailed) as info:
        cosim.run_experiment("belt-pulse", {"Trajectory.A": 2.0}, stop_time=0.5, fmu_dir=fmu_dir)
    exc = info.value
    assert exc.component == "BeltDrive" and exc.call == "fmi2DoStep" and 0.3 < exc.time < 0.32
    assert any("has left its stroke" in m for m in exc.messages) and "has left its stroke" in str(exc)
    assert 3000 < len(exc.run.result) < 3200 and exc.run.metrics["e_rms"] > 0      # judged on the partial result
    run = cosim.run_experiment("belt-pulse", {"Trajectory.A": 2.0}, stop_time=0.5, fmu_dir=fmu_dir, check=False)
    assert not run.ok and run.error == exc.run.error
    with pytest.raises(cosim.RunFailed):
        run.raise_for_status()


def test_a_parameter_outside_its_declared_range_raises_before_the_run(fmu_dir):
    with pytest.raises(cosim.ConfigurationError, match=r"AdalineSmc.eta = -1 .* is below its minimum 0"):
        cosim.run_experiment("belt-pulse", {"AdalineSmc.eta": -1.0}, stop_time=0.01, fmu_dir=fmu_dir)


def test_a_run_has_a_short_repr(fmu_dir):
    run = cosim.run_experiment("belt-pulse", stop_time=0.01, fmu_dir=fmu_dir)
    text = repr(run)
    assert text.startswith("<Run 'belt-pulse' 'ok': 101 rows, t = 0 to 0.01 s,") and len(text) < 300
    assert run.raise_for_status() is run


# --- cosim compare --------------------------------------------------------------------------------
def cosim_cli(*args):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


def test_cosim_compare_of_a_result_with_itself_is_0_and_of_two_runs_is_1_naming_the_columns(fmu_dir, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert cosim_cli("run", "belt-pulse", "--stop-time", "0.2", "--out", a, "--fmus", fmu_dir).returncode == 0
    assert cosim_cli("run", "belt-pulse", "--stop-time", "0.2", "--set", "BeltDrive.m_load=4", "--out", b,
                     "--fmus", fmu_dir).returncode == 0
    same = cosim_cli("compare", a / "result.csv", a / "result.csv")
    assert same.returncode == 0 and "columns agree" in same.stdout, same.stdout + same.stderr
    diff = cosim_cli("compare", b / "result.csv", a / "result.csv", "--columns", "BeltDrive.y,AdalineSmc.u",
                     "--rtol", "1e-6")
    assert diff.returncode == 1, diff.stdout + diff.stderr
    assert "2 of 2 columns differ: BeltDrive.y, AdalineSmc.u" in diff.stdout
    assert any(ln.startswith("BeltDrive.y") and "FAIL" in ln for ln in diff.stdout.splitlines())
    bad = cosim_cli("compare", a / "result.csv", tmp_path / "none.csv")
    assert bad.returncode == 2 and bad.stderr.strip().endswith("no such result file")


# --- the pytest plugin ----------------------------------------------------------------------------
def _plugin_args() -> list[str]:
    installed = any(ep.value == "cosim.testing.plugin" for ep in importlib.metadata.entry_points(group="pytest11"))
    return [] if installed else ["-p", "cosim.testing.plugin"]


def test_the_plugin_runs_an_experiment_and_compares_with_a_reference(fmu_dir, tmp_path):
    (tmp_path / "test_mine.py").write_text(textwrap.dedent('''
        import pytest
        import cosim
        from cosim.testing import assert_metric

        def test_reference(cosim_run, cosim_reference):
            run = cosim_run("belt-pulse", {"BeltDrive.m_load": 3.0}, stop_time=0.05)
            assert cosim_run("belt-pulse", {"BeltDrive.m_load": 3.0}, stop_time=0.05) is run   # cached
            cosim_reference(run, "reference/belt.csv", columns=["BeltDrive.y", "AdalineSmc.u"], every=1e-3)
            assert_metric(run, "e_rms", lt=1e-3)

        def test_failed(cosim_run):
            with pytest.raises(cosim.RunFailed, match="has left its stroke"):
                cosim_run("belt-pulse", {"Trajectory.A": 2.0}, stop_time=0.5)
    '''))
    args = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *_plugin_args(), "--cosim-fmus", str(fmu_dir)]
    first = subprocess.run(args + ["--cosim-update-references"], cwd=tmp_path, capture_output=True, text=True,
                           timeout=600)
    assert "1 passed, 1 skipped" in first.stdout, first.stdout + first.stderr
    reference = tmp_path / "reference" / "belt.csv"
    assert reference.read_text().splitlines()[0] == "time,BeltDrive.y,AdalineSmc.u"
    assert len(reference.read_text().splitlines()) == 1 + 51
    again = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "2 passed" in again.stdout, again.stdout + again.stderr
    lines = reference.read_text().splitlines()
    t, y, u = lines[20].split(",")
    lines[20] = f"{t},{float(y) + 1e-6!r},{u}"
    reference.write_text("\n".join(lines) + "\n")
    broken = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert broken.returncode == 1, broken.stdout
    assert f"BeltDrive.y: first out of tolerance at t = {float(t):.9g} s" in broken.stdout, broken.stdout
