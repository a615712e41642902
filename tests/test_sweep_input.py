"""`cosim sweep` input that used to run something else than asked, and two sweeps into one folder.

* A name on both ``--grid`` and ``--sample`` (the sample replaced the grid's values), ``--set``
  of a name that is also an axis (silently overridden), ``--samples 0`` (10 points ran) and a
  point count whose table would not fit in memory (3.8 GB, then a bare ``MemoryError:``) are
  refused in one line, exit 2, before anything runs.
* A sweep (and a study) holds its output folder's lock (``.DIR.lock``, as ``cosim run``): a
  second one into the folder is refused in one line naming the first one's pid, exit 2.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.fmus.sources import ROOT
from cosim.cli import main
from cosim.sweeps.points import SweepError


def one_line(capsys, *needles) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: error: "), lines
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


# --- row 12 ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, needles", [
    (["--grid", "BeltDrive.m_load=1,100", "--sample", "BeltDrive.m_load=uniform:1:10"],
     ["BeltDrive.m_load is given to both --grid and --sample", "every sampled point runs at every grid point"]),
    (["--set", "BeltDrive.m_load=5", "--grid", "BeltDrive.m_load=1,100"],
     ["--set BeltDrive.m_load is also a --grid or --sample axis"]),
    (["--set", "BeltDrive.m_load=5", "--sample", "BeltDrive.m_load=uniform:1:10"],
     ["--set BeltDrive.m_load is also a --grid or --sample axis"]),
    (["--sample", "BeltDrive.m_load=uniform:1:10", "--samples", "0"], ["--samples 0: must be a whole number >= 1"]),
    (["--sample", "BeltDrive.m_load=uniform:1:10", "--samples", "30000000"],
     ["the sweep has 30,000,000 points (30000000 samples)", "a point), more than"]),
])
def test_sweep_input_that_ran_something_else_is_refused(fmus, tmp_path, capsys, args, needles):
    out = tmp_path / "sweep"
    assert main(["sweep", "belt-pulse", "--workers", "0", "--stop-time", "0.01", "--out", str(out)] + args) == 2
    one_line(capsys, *needles)
    assert not out.exists()


def test_the_point_count_is_checked_before_any_point_is_made():
    from cosim.sweeps.points import POINT_BYTES, check_point_count

    grid = [f"BeltDrive.p{i}=" + ",".join(str(v) for v in range(1000)) for i in range(4)]   # 10^12 points
    with pytest.raises(SweepError, match=r"the sweep has 1,000,000,000,000 points \(1000 values of BeltDrive.p0 x "):
        check_point_count(grid, None)
    assert check_point_count(grid[:1], 3) == 3000
    assert 3000 * POINT_BYTES < 2**30


# --- row 13 ---------------------------------------------------------------------------------------
def _default_signals():
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def test_a_second_sweep_or_study_into_a_folder_in_use_is_refused_naming_the_pid(fmus, tmp_path, capsys):
    out, tmpdir = tmp_path / "shared", tmp_path / "tmp"
    tmpdir.mkdir()
    first = subprocess.Popen([sys.executable, "-m", "cosim.cli", "sweep", "belt-sigmoid", "--workers", "0",
                              "--grid", "BeltDrive.m_load=" + ",".join(str(v) for v in range(1, 21)),
                              "--stop-time", "30", "--out", str(out)], cwd=ROOT, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env={**os.environ, "TMPDIR": str(tmpdir)},
                             preexec_fn=_default_signals)
    try:
        deadline = time.monotonic() + 300
        while not (out / "sweep.csv").is_file():              # the first sweep has started its runs
            assert first.poll() is None, f"the first sweep ended (exit {first.returncode})"
            assert time.monotonic() < deadline, "the first sweep did not start"
            time.sleep(0.05)
        second = subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", "belt-pulse", "--workers", "0",
                                 "--grid", "BeltDrive.m_load=1,2", "--stop-time", "0.01", "--out", str(out)],
                                cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert second.returncode == 2, second.stderr
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and f"is in use by another run (pid {first.pid})" in lines[0], lines
        assert main(["study", "controllers", "--experiment", "belt-pulse", "--workers", "0", "--stop-time",
                     "0.01", "--out", str(out)]) == 2
        one_line(capsys, f"is in use by another run (pid {first.pid})")
        assert first.poll() is None                            # the first sweep goes on
    finally:
        first.kill()
        first.wait()


def test_a_sweep_whose_workers_are_all_gone_gives_its_runs_up(monkeypatch):
    """Runs left waiting in a cluster without workers (all died, none came back) become failed rows
    after NO_WORKERS_GRACE, instead of a sweep that waits for ever."""
    import distributed

    from cosim.sweeps import cluster
    from cosim.sweeps.tasks import Task

    class Future:
        def result(self):                                  # pragma: no cover - never completes
            raise AssertionError("not done")

    class Client:
        def submit(self, *args, **kwargs):
            return Future()

        def scheduler_info(self):
            return {"workers": {}}

        def cancel(self, futures):
            self.cancelled = list(futures)

    monkeypatch.setattr(distributed, "wait", lambda futures, timeout, return_when: ((), set(futures)))
    monkeypatch.setattr(cluster, "NO_WORKERS_GRACE", 0.0)
    tasks = [Task(key=f"p{i}", experiment=None) for i in range(3)]
    client, got = Client(), {}
    cluster._gather(client, tasks, "shipped", "token", lambda i, res: got.setdefault(i, res))
    assert sorted(got) == [0, 1, 2]
    assert all(r.status == "failed" and "no worker" in r.error for r in got.values())
    assert len(client.cancelled) == 3
