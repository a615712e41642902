"""Bounded memory of long runs, many instance keys, FMUs that blame themselves, sweeps that end.

Rows of the reliability issue: a long run's recording (``--output-interval``, a refusal
before the run when it cannot fit), the shim's instance reuse with 50 keys, an FMU whose
own output is not finite, and sweeps with a per-run ``--timeout``, rows written as they
finish, and a ``--scheduler`` that is silent or no Dask scheduler. Memory is measured in a
fresh process (tests/memory_probe.py); the servers are threads of this process on
127.0.0.1, each stopped by its test.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from cosim.sweeps import cluster as sweep_cluster
from cosim.sweeps.cluster import SchedulerError
from cosim.sweeps import sweep as sw
from cosim.sweeps.outputs import RowWriter
from cosim.fmus.sources import ROOT
from cosim.cli import main
from cosim.systems.experiments import get_experiment
from cosim.master.loop import ConfigurationError, Master
from cosim.master.budget import record_every_for


def probe(*args, timeout=600):
    proc = subprocess.run([sys.executable, "-m", "tests.memory_probe", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc


# --- row 3: the recording of a long run ----------------------------------------------------
def test_a_120_s_belt_run_recorded_every_10_ms_needs_only_the_judged_columns_more_than_a_12_s_one(fmus, tmp_path):
    """1.2 million steps, a row every 100th: 12,001 rows, and the 6 columns the metrics judge at every
    step, with their times: 1,200,001 x 7 x 8 bytes = 64.1 MiB, and the metrics' temporaries over them.
    Measured: 238 MiB peak against 119 MiB for a run of 1 s that loads polars too (about 47 MiB of it,
    to write result.csv), where a 60 s run recorded at every step (the only way before
    ``--output-interval``) peaked at 668 MB. The run it is compared with records 1,201 rows, so that
    polars writes both (a run of at most 1000 rows is written without it, 60 MiB less)."""
    judged = 1_200_001 * 7 * 8 / 2**20
    short, _ = probe("cli", "run", "belt-sigmoid", "--stop-time", "12", "--output-interval", "0.01",
                     "--out", str(tmp_path / "short"))
    out, _ = probe("cli", "run", "belt-sigmoid", "--stop-time", "120", "--output-interval", "0.01",
                   "--out", str(tmp_path / "run"))
    assert short["rc"] == 0 and out["rc"] == 0
    assert out["peak_rss_mib"] - short["peak_rss_mib"] < 25 + 2 * judged, (short, out)
    assert out["peak_rss_mib"] < 200 + 2 * judged, out
    with open(tmp_path / "run" / "result.csv") as f:
        times = [float(row[0]) for row in list(csv.reader(f))[1:]]
    assert len(times) == 12001 and times[-1] == 120.0
    assert np.allclose(np.diff(times), 0.01)


def test_a_recording_that_cannot_fit_is_refused_before_the_run(fmus, tmp_path):
    """``--stop-time 1e9`` at every step: 10^13 rows. It was a bare ``MemoryError:``; now one line, exit 2, at once."""
    out, proc = probe("cli", "run", "belt-sigmoid", "--stop-time", "1e9", "--out", str(tmp_path / "run"),
                      timeout=600)
    assert out["rc"] == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1, proc.stderr
    assert err[0].startswith("cosim: error: recording 10,000,000,000,001 rows of 20 columns"), err[0]
    assert " PiB, more than " in err[0] and err[0].endswith("use --output-interval or a shorter --stop-time")
    assert "MemoryError" not in proc.stderr
    assert out["peak_rss_mib"] < 120, out                  # refused before anything was allocated
    assert not (tmp_path / "run").exists()


def test_the_recording_budget_is_checked_before_anything_is_instantiated(fmus, monkeypatch):
    exp = get_experiment("belt-sigmoid")
    m = Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
               order=exp.order, record_every=10)
    monkeypatch.setattr("cosim.master.budget.RECORDING_BUDGET", 100_000)
    with pytest.raises(ConfigurationError, match=r"recording 1,001 rows of 20 columns \(every 10 steps of 0.0001 s "
                                                 r"up to t = 1 s\) needs 172 KiB, more than the recording budget "
                                                 r"\(97.7 KiB\): use --output-interval"):
        m.run(1.0)
    assert all(c.slave is None for c in m.components.values()) and m.messages("BeltDrive") == []
    assert len(m.run(0.5)) == 501                       # 501 rows x 22 x 8 bytes fit


def test_output_interval_is_a_whole_multiple_of_the_step(fmus, tmp_path, capsys):
    assert record_every_for(0.01, 1e-4) == 100 and record_every_for(1e-4, 1e-4) == 1
    for bad in (0.00015, 5e-5, 0.0, -1.0, float("nan")):
        with pytest.raises(ConfigurationError, match="output interval"):
            record_every_for(bad, 1e-4)
    assert main(["run", "belt-sigmoid", "--stop-time", "0.05", "--output-interval", "0.00015",
                 "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["cosim: error: --output-interval 0.00015 s is not a whole multiple of the step 0.0001 s: "
                   "give e.g. 0.0001 or 0.0002 s"]
    assert main(["run", "belt-sigmoid", "--stop-time", "0.05", "--output-interval", "0.01",
                 "--out", str(tmp_path / "ok")]) == 0
    with open(tmp_path / "ok" / "result.csv") as f:
        assert [float(r[0]) for r in list(csv.reader(f))[1:]] == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04, 0.05])


# --- row 8: an FMU whose own output is not finite ------------------------------------------
def test_an_fmu_whose_output_is_not_finite_discards_the_step_naming_itself(fmus, tmp_path, capsys):
    """Trajectory.A = 1e308: the controller's u is NaN. The plant used to be blamed ("input i_ref = nan")."""
    assert main(["run", "belt-sigmoid", "--set", "Trajectory.A=1e308", "--stop-time", "0.01",
                 "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert ("AdalineSmc: fmi2DoStep at t = 0 s returned discard: [discard] AdalineSmc: output u = nan at "
            "t = 0.0001 s is not finite (inputs y_ref = 0.0, dy_ref = 3.6318294961947513e+304, y = 0.0)") in err, err
    assert "i_ref" not in err


# --- row 11: more instance keys than the shim used to remember ------------------------------
def test_fifty_instance_names_re_made_in_a_loop_keep_memory_flat(fmus):
    """50 names of BeltDrive freed and re-made 20 times. Rounds 3 to 20 (850 instantiations),
    measured: -16 heap blocks, +0.06 MiB RSS. With 16 keys remembered and 16 instances parked
    it was +13,188 blocks (15.5 per instantiation) and +1.14 MiB."""
    marks, _ = probe("keys", "BeltDrive", "50", "20")
    first, last = marks["3"], marks["20"]
    assert (last["blocks"] - first["blocks"]) / 850 < 1, marks
    assert last["rss_mib"] - first["rss_mib"] < 0.5, marks


# --- row 5: sweeps ------------------------------------------------------------------------
def test_a_run_past_its_timeout_is_a_timeout_row_and_the_sweep_goes_on(fmus, tmp_path, capsys):
    """50,000 RK4 substeps per step: the point would take about a minute; it stops at 10 s between two
    steps. The other points take well under a second, and under 10 s on a busy machine too."""
    assert main(["sweep", "belt-sigmoid", "--grid", "BeltDrive.substeps=1,50000,2", "--stop-time", "0.1",
                 "--workers", "0", "--timeout", "10", "--out", str(tmp_path)]) == 0
    assert "3 runs, 1 failed (1 timed out)" in capsys.readouterr().out
    with open(tmp_path / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["status"] for r in rows] == ["ok", "timeout", "ok"]
    assert rows[1]["error"].startswith("timed out: still at t = ") and "after 10 s of wall time" in rows[1]["error"]
    assert float(rows[1]["wall_s"]) >= 10.0
    assert float(re.match(r"timed out: still at t = (\S+) s of 0.1 s", rows[1]["error"]).group(1)) < 0.1


def test_a_run_stuck_in_one_fmu_call_is_given_up_and_its_worker_restarted(fmus):
    """10^9 substeps in one doStep never returns between steps: the client gives up on it after
    hard_timeout(10) = 16 s and restarts the (only) worker; the next points run on the new one. The
    other points take well under a second, and under 10 s on a busy machine too."""
    rows = sw.sweep(get_experiment("belt-sigmoid"), [{"BeltDrive.m_load": 1.0}, {"BeltDrive.substeps": 10**9},
                                                     {"BeltDrive.m_load": 3.0}],
                    stop_time=0.1, workers=1, timeout=10.0, progress=False)
    assert [r["status"] for r in rows] == ["ok", "timeout", "ok"]
    assert rows[1]["error"].startswith("timed out: no result 16 s after the run started (--timeout 10 s)")
    assert rows[1]["error"].endswith("its worker was restarted")
    assert rows[2]["e_rms"] > 0


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_rows_are_on_disk_as_they_finish_and_an_interrupted_sweep_keeps_them(fmus, tmp_path, sig, code):
    """Ctrl-C or SIGTERM: the finished rows stay, the cluster and every temporary folder go."""
    out, tmpdir = tmp_path / "sweep", tmp_path / "tmp"
    tmpdir.mkdir()

    def default_signals():
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)

    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "sweep", "belt-sigmoid", "--grid",
                             "BeltDrive.m_load=1,2,3,4,5,6,7,8", "--stop-time", "1.5", "--workers", "1",
                             "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "TMPDIR": str(tmpdir)}, preexec_fn=default_signals)
    try:
        deadline = time.monotonic() + 600                 # generous: a busy machine; two rows, not a time
        while True:
            assert proc.poll() is None, "the sweep ended before two rows were written"
            assert time.monotonic() < deadline, "no two rows in sweep.csv within 600 s"
            time.sleep(0.2)
            with contextlib.suppress(OSError):
                if len((out / "sweep.csv").read_text().splitlines()) >= 3:     # the header and two rows
                    break
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err[-2000:]
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert 2 <= len(rows) < 8 and all(r["status"] == "ok" and float(r["e_rms"]) > 0 for r in rows)
    assert f"the {len(rows)} of 8 runs that finished are in {out / 'sweep.csv'}" in err
    assert not (out / "sweep.md").exists()
    assert sorted(tmpdir.iterdir()) == [], "temporary folders left behind"


def test_a_finished_sweep_leaves_no_temporary_folder(fmus, tmp_path):
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    done = subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", "belt-sigmoid", "--grid",
                           "BeltDrive.m_load=1,2", "--stop-time", "0.05", "--workers", "2", "--out",
                           str(tmp_path / "sweep")], cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "TMPDIR": str(tmpdir)})
    assert done.returncode == 0, done.stderr[-2000:]
    assert sorted(tmpdir.iterdir()) == []       # workers' FMU copies, Dask's scratch space: all removed


def test_the_row_file_grows_a_column_when_a_row_brings_one(tmp_path):
    w = RowWriter(tmp_path / "rows.csv", ["run", "status"])
    w.add({"run": 1, "status": "failed"})
    w.add({"run": 0, "status": "ok", "e_rms": 0.25})
    w.add({"run": 2, "status": "ok", "e_rms": 1e-5})
    with open(tmp_path / "rows.csv") as f:
        assert list(csv.reader(f)) == [["run", "status", "e_rms"], ["1", "failed", ""], ["0", "ok", "0.25"],
                                       ["2", "ok", "1e-05"]]
    assert sorted(os.listdir(tmp_path)) == ["rows.csv"]


@contextlib.contextmanager
def server(answer: bytes | None, lifetime: float = 300.0):
    """A TCP server on 127.0.0.1 that accepts every connection and then never answers (``answer``
    None) or, after the client's first bytes, answers ``answer``; stopped on exit, or after ``lifetime``."""
    listener = socket.create_server(("127.0.0.1", 0))
    listener.settimeout(0.2)
    stop = threading.Event()
    held = []

    def serve():
        end = time.monotonic() + lifetime
        while not stop.is_set() and time.monotonic() < end:
            try:
                conn, _ = listener.accept()
            except socket.timeout:
                continue
            held.append(conn)
            if answer is not None:
                conn.settimeout(2.0)
                with contextlib.suppress(OSError):
                    conn.recv(65536)
                    conn.sendall(answer)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    finally:
        stop.set()
        thread.join(5)
        for conn in held:
            conn.close()
        listener.close()


def test_a_scheduler_address_that_accepts_and_never_answers_fails_within_the_connect_timeout(fmus, tmp_path):
    """It hung past 100 s despite distributed's 10 s timeout; now 10 s and a few more, one line, exit 2."""
    with server(None) as address:
        t0 = time.monotonic()
        # a bound below the 100 s it hung, far above the 10 s it waits: a busy machine passes
        proc = subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", "belt-sigmoid", "--grid",
                               "BeltDrive.m_load=1,2", "--stop-time", "0.1", "--scheduler", address,
                               "--out", str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=90)
        elapsed = time.monotonic() - t0
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"cosim: error: no Dask scheduler answered at {address} within 10 s "
        "(it accepts connections but does not answer)"]
    assert elapsed >= 10, elapsed                      # it waited the connect timeout


def test_a_server_that_is_no_dask_scheduler_is_named_as_such(fmus, tmp_path, capsys, monkeypatch):
    """An HTTP server: distributed read "HTTP/1.1" as a frame length ("Unable to allocate 3.01 EiB")."""
    monkeypatch.setattr(sweep_cluster, "CONNECT_TIMEOUT", 3.0)
    with server(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n") as address:
        assert main(["sweep", "belt-sigmoid", "--grid", "BeltDrive.m_load=1,2", "--stop-time", "0.1",
                     "--scheduler", address, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"cosim: error: not a Dask scheduler at {address}: it does not answer in Dask's protocol"]
    with server(None) as address:
        t0 = time.monotonic()
        with pytest.raises(SchedulerError, match=f"no Dask scheduler answered at {address} within 3 s"):
            sweep_cluster.check_scheduler(address)
        assert time.monotonic() - t0 >= 3                  # it waited the connect timeout
    closed = socket.create_server(("127.0.0.1", 0))
    port = closed.getsockname()[1]
    closed.close()
    with pytest.raises(SchedulerError, match=r"within 1 s \(connection refused: nothing listens there\)"):
        sweep_cluster.check_scheduler(f"tcp://127.0.0.1:{port}", 1.0)


def test_a_dask_worker_or_a_scheduler_without_workers_is_refused(fmus):
    from distributed import LocalCluster

    exp = get_experiment("belt-sigmoid")
    with LocalCluster(**sweep_cluster.local_cluster_options(1)) as cluster:
        worker = next(iter(cluster.scheduler_info["workers"]))
        with pytest.raises(SchedulerError, match=f"not a Dask scheduler at {worker}: it is a Dask Worker; its "
                                                 f"scheduler is {cluster.scheduler_address}"):
            sw.sweep(exp, [{}], stop_time=0.01, scheduler=worker, progress=False)
    with LocalCluster(**sweep_cluster.local_cluster_options(0)) as empty:
        t0 = time.monotonic()
        with pytest.raises(SchedulerError, match=f"the Dask scheduler at {empty.scheduler_address} has no "
                                                 "workers \\(none within 2 s\\)"):
            sw.sweep(exp, [{}], stop_time=0.01, scheduler=empty.scheduler_address, progress=False,
                     connect_timeout=2.0)
        assert time.monotonic() - t0 >= 2
