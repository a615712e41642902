"""A C host calling from several threads: tests/c_host/timing_host.c over the belt loop.

The shim keeps one Python thread state per host thread (fmu_runtime/status_shim.c, section 8), so
pythonfmu does not make and destroy one at every call. What a host relies on, tested here in a
C process with only ``cosim host-env``'s environment: the same numbers whether the loop runs on the
main thread, on a new thread per repetition (each thread's state made and, at its exit,
released), or on four threads at once with their own instances. A host whose stepping threads exit
while the FMU stays loaded (tests/c_host/thread_exit_host.c; libcosim freeing an execution) ends
normally, however Python and the shim were loaded, and keeps no thread state of a thread that
ended. Speed is in benchmarks/bench.py.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from fmpy import extract, read_model_description

from cosim.runs.runner import run_experiment
from cosim.systems.experiments import get_experiment
from tests.test_c_host_loop import _bare_env, write_system

HERE = Path(__file__).resolve().parent
LAST = re.compile(r"last (\S+)")


def _compile(source: str, work: Path) -> Path:
    gcc = shutil.which("gcc") or shutil.which("cc")
    assert gcc, "these tests need a C compiler (gcc) on PATH"
    exe = work / Path(source).stem
    done = subprocess.run([gcc, "-O2", "-Wall", "-Werror", "-o", str(exe), str(HERE / "c_host" / source),
                           "-ldl", "-lpthread"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return exe


@pytest.fixture(scope="module")
def host_and_system(fmus, tmp_path_factory):
    work = tmp_path_factory.mktemp("timing_host")
    exe = _compile("timing_host.c", work)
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


@pytest.fixture(scope="module")
def thread_exit_host(fmus, tmp_path_factory):
    """The host, Trajectory unzipped twice (two copies of its library) and its arguments after the folder."""
    work = tmp_path_factory.mktemp("thread_exit_host")
    exe = _compile("thread_exit_host.c", work)
    for folder in ("first", "stepped"):
        extract(str(fmus["Trajectory"]), unzipdir=str(work / folder))
    md = read_model_description(str(fmus["Trajectory"]))
    y = next(v.valueReference for v in md.modelVariables if v.name == "y")
    return exe, work, [md.coSimulation.modelIdentifier, md.guid, str(y)]


def _run_thread_exit(thread_exit_host, order: str, mode: str) -> str:
    exe, work, args = thread_exit_host
    done = subprocess.run([str(exe), order, mode, str(work / "stepped"), *args, str(work / "first")],
                          env=_bare_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, (done.returncode, done.stdout, done.stderr[-2000:])
    assert done.stdout.endswith("end\n"), done.stdout
    return done.stdout


# embed: Python started by the host before it loaded the FMU (a Python program hosting a C library);
# second: a second copy of the FMU's library loaded after the first one started Python. Either way
# Python's thread-specific key comes before the shim's, which glibc empties first at a thread's exit.
@pytest.mark.parametrize("order", ["embed", "second"])
@pytest.mark.parametrize("mode", ["after", "before", "get"])
def test_a_thread_that_called_the_fmu_exits_and_the_host_ends_normally(thread_exit_host, order, mode):
    """after / before: the instance is freed on the main thread after / before the stepping thread
    exits; get: the thread only calls fmi2GetReal. The thread's 20 steps are the FMU's."""
    last = LAST.search(_run_thread_exit(thread_exit_host, order, mode)).group(1)
    assert last == LAST.search(_run_thread_exit(thread_exit_host, "embed", "after")).group(1)
    assert float(last) > 0.0                                   # Trajectory's sigmoid has left 0


@pytest.mark.parametrize("order", ["embed", "second"])
def test_200_threads_that_step_and_exit_leave_no_python_thread_state_behind(thread_exit_host, order):
    """Python's count of thread states after the 200th thread ended is the count before the first."""
    out = _run_thread_exit(thread_exit_host, order, "many")
    before, after = re.search(r"thread states (\d+) (\d+)", out).groups()
    assert after == before, out


_LIBCOSIM_FREES_A_CONTAINER = """
import gc, sys
from cosim.hosts.libcosim import libcosim_classes, record_libcosim, step_ns
Execution, LocalSlave, _, _ = libcosim_classes()
h = step_ns(float(sys.argv[2]))
execution = Execution.from_step_size(h)
slave = LocalSlave(fmu_path=sys.argv[1], instance_name="Loop")
index = execution.add_local_slave(slave)
res = record_libcosim(execution, {"Loop": index}, ["Loop.AdalineSmc.u"], int(sys.argv[3]), h)
print("last", repr(float(res.data[-1][0])), flush=True)
del execution, slave
gc.collect()
print("freed", flush=True)
"""


def test_libcosim_frees_an_execution_of_a_container_of_our_fmus_and_the_process_exits_normally(fmus, tmp_path):
    """libcosim's worker threads exit when the execution is freed, the FMUs' libraries still loaded."""
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the 'interop' extra")
    pytest.importorskip("fmu_manipulation_toolbox", reason="fmu-manipulation-toolbox is in the 'interop' extra")
    from cosim.hosts.container import build_container

    exp = replace(get_experiment("belt-sigmoid"), algorithm="gauss-seidel", stop_time=0.05)
    path = build_container(exp, tmp_path / "Loop.fmu", fmi_version=2)
    done = subprocess.run([sys.executable, "-c", _LIBCOSIM_FREES_A_CONTAINER, str(path), repr(exp.step), "500"],
                          capture_output=True, text=True, timeout=300, cwd=str(HERE.parent))
    assert done.returncode == 0, (done.returncode, done.stdout, done.stderr[-2000:])
    assert re.search(r"^freed$", done.stdout, re.M), done.stdout        # libcosim logs to stdout too
    ours = run_experiment(exp).result
    assert float(LAST.search(done.stdout).group(1)) == ours.column("AdalineSmc.u")[-1]   # the loop, as ours runs it
