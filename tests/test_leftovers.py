"""What a killed process leaves is removed by the next one; the SSP cache is bounded and can be cleared.

* ``cosim run`` killed with SIGKILL, where the FMU cache cannot be written, leaves its
  ``cosim_fmus_PID_*`` extraction folder in the temporary folder; the next run removes it (the process is gone, its lock on the folder free),
  and never the folder of a process that lives.
* ``.DIR.partial-PID-*``, ``.DIR.old-PID-*`` and ``.DIR.result-PID.csv`` beside an output folder,
  left by a killed process, are removed by the next run into the folder.
* The SSP cache (``$XDG_CACHE_HOME/sliding-mode-neuro-fmi/ssp``) keeps at most
  ``$COSIM_SSP_CACHE_MB`` (default 256 MiB), removing the archives used least recently;
  ``cosim cache info`` tells its size and ``cosim cache clear`` empties it.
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

COSIM = [sys.executable, "-m", "cosim.cli"]


def _default_signals():
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def env(tmpdir: Path, **more) -> dict:
    tmpdir.mkdir(parents=True, exist_ok=True)
    return {**os.environ, "TMPDIR": str(tmpdir), **more}


def cosim(*args, environ: dict) -> subprocess.CompletedProcess:
    return subprocess.run(COSIM + list(args), cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env=environ, preexec_fn=_default_signals)


def wait_for(predicate, proc: subprocess.Popen, what: str) -> None:
    deadline = time.monotonic() + 300
    while not predicate():
        assert proc.poll() is None, f"the process ended (exit {proc.returncode}) before {what}"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def killed(proc: subprocess.Popen) -> None:
    proc.kill()                                                  # SIGKILL: no cleanup runs
    proc.wait()
    assert proc.returncode == -signal.SIGKILL


def test_the_next_run_removes_the_extraction_folder_of_a_killed_run(fmus, tmp_path):
    tmpdir, err = tmp_path / "tmp", tmp_path / "killed.err"
    (tmp_path / "cache" / "sliding-mode-neuro-fmi").mkdir(parents=True)
    (tmp_path / "cache" / "sliding-mode-neuro-fmi" / "fmus").write_text("")   # no FMU cache: extracted per run
    environ = env(tmpdir, XDG_CACHE_HOME=str(tmp_path / "cache"))
    with err.open("w") as f:
        proc = subprocess.Popen(COSIM + ["run", "belt-sigmoid", "--stop-time", "30", "--out", str(tmp_path / "a")],
                                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=f, env=environ,
                                preexec_fn=_default_signals)
    try:
        wait_for(lambda: "%  t = " in err.read_text(), proc, "the progress output")
    finally:
        killed(proc)
    left = list(tmpdir.glob("cosim_fmus_*"))
    assert len(left) == 1 and any(left[0].iterdir())            # the FMUs it had extracted
    # a live process's folder (this one's child, alive while the next run starts) is kept
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from cosim.leftovers import owned_tempdir; "
                               "print(owned_tempdir('cosim_fmus_'), flush=True); time.sleep(600)"],
                              cwd=ROOT, stdout=subprocess.PIPE, text=True, env=environ)
    try:
        alive = Path(holder.stdout.readline().strip())
        assert alive.is_dir()
        again = cosim("run", "belt-pulse", "--stop-time", "0.05", "--out", str(tmp_path / "b"), environ=environ)
        assert again.returncode == 0, again.stderr
        assert sorted(tmpdir.iterdir()) == [alive]
    finally:
        killed(holder)


def test_the_next_run_into_a_folder_removes_what_a_killed_process_left_beside_it(fmus, tmp_path):
    out = tmp_path / "out"
    # a real process that made what a run killed in its write phase leaves, killed with SIGKILL
    maker = subprocess.Popen([sys.executable, "-c", f"""
import os, sys, time
from pathlib import Path
parent, pid = Path({str(tmp_path)!r}), os.getpid()
(parent / f".out.partial-{{pid}}-x1y2").mkdir()
(parent / f".out.partial-{{pid}}-x1y2" / "result.csv").write_text("time\\n0\\n")
(parent / f".out.old-{{pid}}-z3" / "old").mkdir(parents=True)
(parent / f".out.result-{{pid}}.csv").write_text("time\\n0\\n")
print("made", flush=True)
time.sleep(600)
"""], stdout=subprocess.PIPE, text=True)
    try:
        assert maker.stdout.readline().strip() == "made"
    finally:
        killed(maker)
    mine = tmp_path / f".out.partial-{os.getpid()}-live"        # a live process's: kept
    mine.mkdir()
    other = tmp_path / f".other.partial-{maker.pid}-x"           # beside another folder: not this run's
    other.mkdir()
    proc = cosim("run", "belt-pulse", "--stop-time", "0.05", "--out", str(out), environ=env(tmp_path / "tmp"))
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == sorted([mine.name, other.name])


# --- the SSP cache --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def archives(fmus, tmp_path_factory):
    """Three SSP archives of different content (so three cache folders)."""
    from cosim.hosts.ssp import export_ssp

    folder = tmp_path_factory.mktemp("ssp")
    fmu_dir = Path(fmus["BeltDrive"]).parent
    return [export_ssp("belt-pulse", folder / f"rig{i}.ssp", {"BeltDrive.m_load": str(i + 1)}, fmu_dir=fmu_dir)
            for i in range(3)]


def cache_folders(cache: Path) -> list[str]:
    root = cache / "sliding-mode-neuro-fmi" / "ssp"
    return sorted(p.name for p in root.iterdir() if not p.name.startswith(".")) if root.is_dir() else []


def test_the_ssp_cache_is_bounded_least_recently_used_first_and_can_be_cleared(archives, tmp_path):
    import hashlib

    cache = tmp_path / "cache"
    digest = [hashlib.sha256(a.read_bytes()).hexdigest()[:16] for a in archives]
    one = cosim("run", str(archives[0]), "--stop-time", "0.01", "--out", str(tmp_path / "r0"),
                environ=env(tmp_path / "tmp", XDG_CACHE_HOME=str(cache)))
    assert one.returncode == 0, one.stderr
    size = sum(f.stat().st_size for f in (cache / "sliding-mode-neuro-fmi" / "ssp").rglob("*") if f.is_file())
    limit = env(tmp_path / "tmp", XDG_CACHE_HOME=str(cache), COSIM_SSP_CACHE_MB=str(2.5 * size / 2**20))
    for i in (1, 0, 2):                                           # archive 1 is then the least recently used
        proc = cosim("run", str(archives[i]), "--stop-time", "0.01", "--out", str(tmp_path / f"r{i}"),
                     environ=limit)
        assert proc.returncode == 0, proc.stderr
    assert cache_folders(cache) == sorted([digest[0], digest[2]])
    info = cosim("cache", "info", environ=limit)
    assert info.returncode == 0 and "2 archives' FMUs" in info.stdout and "COSIM_SSP_CACHE_MB" in info.stdout
    clear = cosim("cache", "clear", environ=limit)
    assert clear.returncode == 0 and "removed 2 archives' FMUs" in clear.stdout, clear.stdout
    assert cache_folders(cache) == []


def test_a_bad_cache_bound_is_one_line(archives, tmp_path):
    proc = cosim("run", str(archives[0]), "--stop-time", "0.01", "--out", str(tmp_path / "r"),
                 environ=env(tmp_path / "tmp", XDG_CACHE_HOME=str(tmp_path / "cache"), COSIM_SSP_CACHE_MB="lots"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "COSIM_SSP_CACHE_MB='lots': give the SSP cache's size in MiB" in lines[0], lines
