"""A C host calling from several threads: tests/c_host/timing_host.c over the belt loop.

The shim keeps one Python thread state per host thread (fmu_runtime/status_shim.c, section 8), so
pythonfmu does not make and destroy one at every call. What a host relies on, tested here in a
C process with only ``cosim host-env``'s environment: the same numbers whether the loop runs on the
main thread, on a new thread per repetition (each thread's state made and, at its exit,
released), or on four threads at once with their own instances. Speed is in benchmarks/bench.py.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import pytest

from cosim.systems.experiments import get_experiment
from tests.test_c_host_loop import _bare_env, write_system

HERE = Path(__file__).resolve().parent
LAST = re.compile(r"last (\S+)")


@pytest.fixture(scope="module")
def host_and_system(fmus, tmp_path_factory):
    gcc = shutil.which("gcc") or shutil.which("cc")
    assert gcc, "these tests need a C compiler (gcc) on PATH"
    work = tmp_path_factory.mktemp("timing_host")
    exe = work / "timing_host"
    done = subprocess.run([gcc, "-O2", "-Wall", "-Werror", "-o", str(exe), str(HERE / "c_host" / "timing_host.c"),
                           "-ldl", "-lpthread"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    system = work / "belt.txt"
    write_system(replace(get_experiment("belt-sigmoid"), stop_time=0.01), fmus, work / "fmus", system,
                 ["BeltDrive.y_true"])
    return exe, system


def _run(host_and_system, *args) -> subprocess.CompletedProcess:
    exe, system = host_and_system
    done = subprocess.run([str(exe), str(system), *args], env=_bare_env(), capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, (done.stdout, done.stderr[-2000:])
    return done


def test_the_loop_gives_the_same_numbers_on_the_main_thread_and_on_a_new_thread_per_run(host_and_system):
    main = _run(host_and_system, "3", "400", "main").stdout
    fresh = _run(host_and_system, "3", "400", "fresh").stdout
    lasts = [LAST.search(out).group(1) for out in (main, fresh)]
    assert lasts[0] == lasts[1], (main, fresh)
    assert float(lasts[0]) != 0.0                              # the loop moved: a value, not a zero
    for out in (main, fresh):                                  # and it reports its per-call costs
        assert re.search(r"get +[0-9.]+ +set +[0-9.]+ +doStep +[0-9.]+ us/call", out), out


def test_four_threads_at_once_each_with_its_own_instances_match_one_thread(host_and_system):
    out = _run(host_and_system, "2", "500", "conc").stdout
    assert "-> SAME" in out, out
