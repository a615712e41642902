"""`cosim run` stopped by a signal, results written atomically, strict JSON, no temp folders left.

Each test runs `cosim run` as a child process, as a user does (the FMUs run Python inside
it, so a signal's Python exception inside FMU code would become fmi2Fatal).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.fmus.sources import ROOT
from cosim.systems.experiments import get_experiment
from cosim.master.result import Result
from cosim.runs.outputs import write_outputs
from cosim.runs.run import Run

COSIM = [sys.executable, "-m", "cosim.cli"]


def _default_signals():                     # as a shell starts a command: SIGINT not ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _env(tmpdir: Path | None = None) -> dict:
    env = dict(os.environ)
    if tmpdir is not None:
        tmpdir.mkdir(parents=True, exist_ok=True)
        env["TMPDIR"] = str(tmpdir)
    return env


def cosim(*args, tmpdir: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(COSIM + list(args), cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env=_env(tmpdir), preexec_fn=_default_signals)


def start(*args, stderr: Path, tmpdir: Path | None = None) -> subprocess.Popen:
    stderr.parent.mkdir(parents=True, exist_ok=True)
    with stderr.open("w") as f:                 # the child has its own copy of the descriptor
        return subprocess.Popen(COSIM + list(args), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=f,
                                env=_env(tmpdir), preexec_fn=_default_signals)


def wait_for(predicate, proc: subprocess.Popen, what: str, timeout: float = 600) -> None:
    """Poll until ``predicate()``; the bound is generous (a busy machine), the run ending first fails."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before {what}"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def strict_json(text: str):
    """json.loads that refuses NaN, Infinity and -Infinity."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def last_time(csv: Path) -> float:
    lines = csv.read_text().strip().splitlines()
    assert lines[0].startswith("time,") and len(lines) > 2
    return float(lines[-1].split(",", 1)[0])


def progress_time(text: str) -> float:
    """The latest simulated time [s] the progress bar has shown (-inf before it shows)."""
    return max((float(t) for t in re.findall(r"%  t = (\S+) / ", text)), default=-math.inf)


def interrupt_mid_run(tmp_path: Path, sig: int, name: str) -> tuple[subprocess.Popen, str, Path, Path, float]:
    """Start a 30 s belt-sigmoid run, wait until its progress bar shows t >= 1 s, send ``sig``;
    (proc, stderr, out, TMPDIR, the t shown). Waiting on the run's own progress, not on the clock,
    holds on a busy machine too."""
    out, err, tmpdir = tmp_path / f"out-{name}", tmp_path / f"{name}.err", tmp_path / f"tmp-{name}"
    proc = start("run", "belt-sigmoid", "--stop-time", "30", "--out", str(out), stderr=err, tmpdir=tmpdir)
    try:
        wait_for(lambda: progress_time(err.read_text()) >= 1.0, proc, "the progress bar at t >= 1 s")
        shown = progress_time(err.read_text())
        proc.send_signal(sig)
        proc.wait(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc, err.read_text(), out, tmpdir, shown


def check_interrupted(proc, stderr: str, out: Path, tmpdir: Path, shown: float, code: int, name: str) -> None:
    """Exit ``code``, the partial result up to where the signal stopped it (at or after the t shown)."""
    assert proc.returncode == code, stderr[-3000:]              # never negative: no crash, no core dump
    assert "Fatal" not in stderr and "fatal" not in stderr and "Traceback" not in stderr, stderr[-3000:]
    summary = strict_json((out / "metrics.json").read_text())
    status = summary["status"]
    assert status.startswith("interrupted at t = ") and status.endswith(f" s by {name}"), status
    t = float(re.match(r"interrupted at t = (\S+) s", status).group(1))
    assert 1.0 <= shown and shown - 5e-4 <= t < 30.0           # the bar shows t to 3 decimals, rounded
    assert math.isclose(last_time(out / "result.csv"), t, abs_tol=1e-6)
    assert summary["metrics"]["e_rms"] > 0                      # judged on the partial result
    assert f"cosim: {status}; results written" in stderr
    assert sorted(p.name for p in out.iterdir()) == [".cosim-run.json", "metrics.json", "result.csv",
                                                    "result.csv-metadata.json"]
    assert sorted(p.name for p in out.parent.iterdir() if p.name.startswith(".")) == []   # no lock, no partial
    assert list(tmpdir.iterdir()) == [], "temp folders left behind"


# --- row 2 (and 10): SIGINT and SIGTERM stop the run between steps -------------------------------
def test_sigint_stops_the_run_between_steps_and_writes_the_partial_result(fmus, tmp_path):
    for attempt in range(3):                                   # a crash at exit used to come now and then
        proc, stderr, out, tmpdir, shown = interrupt_mid_run(tmp_path / str(attempt), signal.SIGINT, "SIGINT")
        check_interrupted(proc, stderr, out, tmpdir, shown, 130, "SIGINT")


def test_sigterm_stops_the_run_writes_the_partial_result_and_leaves_no_temp_folder(fmus, tmp_path):
    proc, stderr, out, tmpdir, shown = interrupt_mid_run(tmp_path, signal.SIGTERM, "SIGTERM")
    check_interrupted(proc, stderr, out, tmpdir, shown, 143, "SIGTERM")


def sigterm_during_the_build(tmp_path: Path, *args: str) -> tuple[subprocess.Popen, str, Path, Path]:
    """Start ``cosim ARGS`` with an empty FMU folder, SIGTERM it while it builds; (proc, stderr, fmus, tmp)."""
    folder, tmpdir, err = tmp_path / "fmus", tmp_path / "tmp", tmp_path / "build.err"
    folder.mkdir()
    proc = start(*args, "--fmus" if args[0] == "run" else "--out", str(folder), stderr=err, tmpdir=tmpdir)
    try:
        wait_for(lambda: any(tmpdir.iterdir()), proc, "the build's temporary files")
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stderr = err.read_text()
    assert proc.returncode == 143, stderr
    assert "stopping once the FMU being built is written" in stderr and "cosim: interrupted by SIGTERM" in stderr
    assert list(tmpdir.iterdir()) == [], "temp files left behind"
    assert all(p.suffix == ".fmu" for p in folder.iterdir())   # whole FMUs only, no partial file
    return proc, stderr, folder, tmpdir


def test_a_signal_during_the_build_stops_once_the_fmu_is_written_and_leaves_no_temp_file(fmus, tmp_path):
    """Raising at once would kill the C compiler part way (its temporary files stay) or a half-written FMU."""
    sigterm_during_the_build(tmp_path, "run", "belt-pulse", "--stop-time", "0.3", "--out", str(tmp_path / "out"))
    assert not (tmp_path / "out").exists() and not (tmp_path / ".out.lock").exists()


def test_cosim_build_stops_once_the_fmu_being_built_is_written_and_leaves_no_temp_folder(tmp_path):
    _, _, folder, _ = sigterm_during_the_build(tmp_path, "build")
    from cosim.fmus.build import is_stale
    built = sorted(folder.iterdir())
    assert 0 < len(built) < 9 and not any(is_stale(p.stem, folder) for p in built)   # stopped early, whole


def test_a_signal_while_the_results_are_written_waits_for_them(fmus, tmp_path, monkeypatch, capsys):
    import cosim.runs.outputs
    from cosim.cli import main

    write = cosim.runs.outputs.write_outputs

    def signalled_write(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)                   # handled at once: only marked
        return write(*args, **kwargs)

    monkeypatch.setattr(cosim.runs.outputs, "write_outputs", signalled_write)
    previous = signal.signal(signal.SIGTERM, signal.SIG_DFL)     # as a shell starts a command, not as inherited
    try:
        before = signal.getsignal(signal.SIGTERM)
        assert main(["run", "belt-pulse", "--stop-time", "0.2", "--out", str(tmp_path / "out")]) == 143
        assert "SIGTERM received after the last step; results written" in capsys.readouterr().err
        assert strict_json((tmp_path / "out" / "metrics.json").read_text())["status"] == "ok"
        assert math.isclose(last_time(tmp_path / "out" / "result.csv"), 0.2)
        assert signal.getsignal(signal.SIGTERM) is before          # restored after the run
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_stop_signals_restore_the_previous_handlers_and_keep_an_ignored_signal_ignored():
    from cosim.runs.signals import Interrupted, StopSignals

    # SIGINT as Python sets it up in a shell's foreground; a job started with `&` inherits it ignored
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    before = signal.getsignal(signal.SIGINT)
    previous_term = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        with StopSignals() as signals:
            assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGINT) == signals._handle
            with signals.deferred():
                os.kill(os.getpid(), signal.SIGINT)             # marked, never raised
                time.sleep(0.05)
                assert signals.pending() == "SIGINT" and signals.exit_code == 130
            with pytest.raises(Interrupted):                   # outside deferred(): raised at once
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
        assert signal.getsignal(signal.SIGINT) is before
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, previous_term)
        signal.signal(signal.SIGINT, previous_int)


# --- row 10: every way `cosim run` ends leaves the temp folder as it found it --------------------
def test_complete_failed_and_refused_runs_leave_no_temp_folder(fmus, tmp_path):
    for name, args, code in (("ok", ["belt-pulse", "--stop-time", "0.3"], 0),
                             ("bad-parameter", ["belt-pulse", "--set", "BeltDrive.m_load=-1"], 2),
                             ("failed-mid-run", ["belt-sigmoid", "--set", "Trajectory.A=2.0"], 1)):
        tmpdir = tmp_path / f"tmp-{name}"
        proc = cosim("run", *args, "--out", str(tmp_path / name), tmpdir=tmpdir)
        assert proc.returncode == code, proc.stderr[-3000:]
        assert list(tmpdir.iterdir()) == [], f"{name}: temp folders left behind"
        # no lock, no partial folder, no result.csv streamed beside the output folder
        assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == [], name
    assert not (tmp_path / "bad-parameter").exists()            # refused before the run: nothing written


# --- row 4: results replace the folder at once; one run per folder --------------------------------
def test_a_run_failing_part_way_replaces_an_older_result_and_its_figures(fmus, tmp_path):
    out = tmp_path / "belt"
    old = cosim("run", "belt-pulse", "--stop-time", "0.3", "--plot", "--out", str(out))
    assert old.returncode == 0, old.stderr
    assert {p.suffix for p in out.iterdir()} == {".csv", ".json", ".png"}
    tmpdir = tmp_path / "tmp"
    proc = cosim("run", "belt-sigmoid", "--set", "Trajectory.A=2.0", "--out", str(out), tmpdir=tmpdir)
    assert proc.returncode == 1 and "has left its stroke" in proc.stderr, proc.stderr[-3000:]
    # no old figure
    assert sorted(p.name for p in out.iterdir()) == [".cosim-run.json", "metrics.json", "result.csv",
                                                    "result.csv-metadata.json"]
    summary = strict_json((out / "metrics.json").read_text())
    assert summary["experiment"] == "belt-sigmoid" and summary["status"].startswith("failed at t = ")
    rows = (out / "result.csv").read_text().strip().splitlines()
    assert 1000 < len(rows) < 30001 and rows[0].startswith("time,")
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []        # no lock, no partial
    assert list(tmpdir.iterdir()) == []


def test_a_second_run_into_a_folder_in_use_is_refused(fmus, tmp_path):
    out, err = tmp_path / "shared", tmp_path / "first.err"
    first = start("run", "belt-sigmoid", "--stop-time", "12", "--out", str(out), stderr=err)
    try:
        wait_for(lambda: (tmp_path / ".shared.lock").exists(), first, "the first run's lock")
        second = cosim("run", "belt-pulse", "--stop-time", "0.1", "--out", str(out))
        assert first.poll() is None, "the first run ended too soon for this test"
        first.wait(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert second.returncode == 2, second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: error: --out ")
    assert f"is in use by another run (pid {first.pid})" in lines[0]
    assert first.returncode == 0, err.read_text()[-3000:]
    summary = strict_json((out / "metrics.json").read_text())
    assert summary["experiment"] == "belt-sigmoid" and summary["status"] == "ok"
    assert math.isclose(last_time(out / "result.csv"), 12.0)    # one run's rows, not two mixed
    assert not (tmp_path / ".shared.lock").exists()


def test_a_killed_run_leaves_the_older_result_as_it_was(fmus, tmp_path):
    out, err = tmp_path / "belt", tmp_path / "killed.err"
    assert cosim("run", "belt-pulse", "--stop-time", "0.3", "--out", str(out)).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    proc = start("run", "belt-sigmoid", "--stop-time", "30", "--out", str(out), stderr=err)
    try:
        wait_for(lambda: "%  t = " in err.read_text(), proc, "the progress output")
    finally:
        proc.kill()                                            # SIGKILL: no handler, nothing written
        proc.wait()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert len(list(tmp_path.glob(".belt.result-*.csv"))) == 1          # what it had streamed, left beside
    again = cosim("run", "belt-pulse", "--stop-time", "0.2", "--out", str(out))   # the stale lock file is no lock
    assert again.returncode == 0, again.stderr
    assert math.isclose(last_time(out / "result.csv"), 0.2)
    # the killed run's result.csv, streamed beside the folder, went with the next run into it
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".csv")] == []


def test_a_folder_holding_other_files_is_never_replaced(fmus, tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    proc = cosim("run", "belt-pulse", "--stop-time", "0.1", "--out", str(tmp_path))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "holds files that are not a run's results (notes.txt)" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_a_write_failing_part_way_leaves_the_folder_as_it_was(tmp_path):
    exp = get_experiment("belt-pulse")
    result = Result([0.0, 1e-4], ["BeltDrive.y"], [[0.0], [1.0]])
    out = tmp_path / "out"
    write_outputs(Run(exp, result, {"e_rms": 1.0}), out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(TypeError):                              # result.csv is written, metrics.json fails
        write_outputs(Run(exp, Result([0.0], ["BeltDrive.y"], [[5.0]]), {"e_rms": object()}), out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]                # no partial folder left


# --- row 7: strict JSON, a metric without a value is null with its reason -------------------------
def test_metrics_json_is_strict_json_with_null_and_a_reason(fmus, tmp_path):
    proc = cosim("run", "belt-pulse", "--stop-time", "0.5", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "metrics.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    metrics = strict_json(text)["metrics"]
    assert metrics["settling_time_2pct"] is None
    assert metrics["settling_time_2pct_reason"].startswith("the response has not settled within 2 %")
    assert metrics["overshoot"] >= 0 and metrics["e_rms"] > 0
    assert all(v is not None for k, v in metrics.items() if k != "settling_time_2pct")
    assert re.search(r"^  settling_time_2pct +nan +\(the response has not settled", proc.stdout, re.M), proc.stdout


def test_a_run_ending_before_the_step_has_null_step_metrics_with_the_reason(fmus, tmp_path):
    """It used to stop with 'zero-size array to reduction operation maximum', exit 2, nothing written."""
    proc = cosim("run", "belt-pulse", "--stop-time", "0.05", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    metrics = strict_json((tmp_path / "metrics.json").read_text())["metrics"]
    for key in ("overshoot", "settling_time_2pct", "t_reach_sigma", "sliding_share"):
        assert metrics[key] is None
        assert metrics[f"{key}_reason"] == "the run ended (t = 0.05 s) before the step at t_on = 0.1 s"


def test_every_non_finite_number_in_metrics_json_is_null_with_a_reason(tmp_path):
    exp = get_experiment("belt-pulse")
    run = Run(exp, Result([0.0], ["BeltDrive.y"], [[0.0]]), {"a": math.inf, "b": 1.5, "c": -math.inf},
              reasons={"a": "why a"})
    write_outputs(run, tmp_path / "out")
    summary = strict_json((tmp_path / "out" / "metrics.json").read_text())
    assert summary["metrics"] == {"a": None, "a_reason": "why a", "b": 1.5, "c": None,
                                  "c_reason": "not a finite number"}
    assert summary["wall_time_s"] is None and summary["wall_time_s_reason"]          # never measured here
    assert summary["real_time_factor"] is None and summary["real_time_factor_reason"]
