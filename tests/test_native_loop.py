"""The native (C) stepping loop of the master against its Python loop: the same results bit for bit,
the same errors and partial results, progress between calls, and the Python loop without a compiler."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

import cosim.master.loop as master
import cosim.master.stepper as stepping
from cosim.fmus.build import build_fmu
from cosim.fmus.sources import FmuSource
from cosim.systems.experiments import get_experiment
from cosim.master.loop import CoSimulationError, ConfigurationError, Master
from tests.fmu_helpers import fake_master


@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    return build_fmu(FmuSource("Faulty", "tests/faulty_fmu.py"), tmp_path_factory.mktemp("faulty"))


@pytest.fixture(scope="module")
def native():
    stepper, why = stepping.native_stepper()
    if stepper is None:
        pytest.skip(f"the native loop cannot be built here: {why}")
    return stepper


def experiment(fmus, name, loop, **kw):
    exp = get_experiment(name)
    kw.setdefault("algorithm", exp.algorithm)
    return Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
                  step=exp.step, order=exp.order, loop=loop, **kw)


def both(make, *args, **kw):
    """The results of the Python and the native loop (the masters made by ``make(loop)``)."""
    out = []
    for loop in ("python", "native"):
        m = make(loop)
        out.append(m.run(*args, **kw))
        assert m.used_loop == loop
    return out


def assert_identical(a, b):
    assert a.names == b.names and a.data.shape == b.data.shape
    assert a.time.tobytes() == b.time.tobytes()                 # bit for bit, NaN and signed zeros too
    assert a.data.tobytes() == b.data.tobytes()


@pytest.mark.parametrize("name", ["belt-sigmoid", "piezo-sine"])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("every, start, stop", [(1, 0.0, 0.1), (7, 0.03, 0.2)])   # 1700 steps: 7 does not divide
def test_the_native_loop_gives_the_python_loops_result_bit_for_bit(fmus, native, name, algorithm, every, start,
                                                                   stop):
    py, c = both(lambda loop: experiment(fmus, name, loop, algorithm=algorithm, record_every=every), stop, start)
    assert_identical(py, c)
    assert len(c) == round((stop - start) / 1e-4) // every + 1 + (every > 1)
    assert np.ptp(c.data, axis=0).max() > 0                       # it moved


def test_one_row_per_call_changes_nothing(fmus, native, monkeypatch):
    """With progress due at every row, the native loop is called once per row (1, 2, ... 60 rows)."""
    monkeypatch.setattr(master, "_PROGRESS_EVERY", 0.0)
    seen = []
    py, c = both(lambda loop: experiment(fmus, "belt-sigmoid", loop, record_every=3), 0.018,
                 progress=lambda t, stop: seen.append(t))
    assert_identical(py, c)
    assert seen[:61] == seen[61:] and seen[:61] == list(c.time[1:]) + [c.time[-1]]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("every", [1, 3])
def test_an_fmu_failing_part_way_gives_the_same_error_and_partial_result(fmus, faulty, native, algorithm, every):
    def make(loop):
        return Master({"Trajectory": fmus["Trajectory"], "Faulty": faulty}, [("Trajectory.y", "Faulty.u")],
                      parameters={"Trajectory.shape": "sine", "Trajectory.A": 1.0, "Trajectory.f": 5.0,
                                  "Faulty.t_fail": 0.05}, algorithm=algorithm, record_every=every, loop=loop,
                      judged=["Faulty.y", "Trajectory.y"])

    errors = []
    for loop in ("python", "native"):
        m = make(loop)
        with pytest.raises(CoSimulationError) as err:
            m.run(0.1)
        errors.append(err.value)
        assert m.used_loop == loop
    py, c = errors
    assert str(c) == str(py) and "Faulty: fmi2DoStep at t = 0.05 s returned error" in str(c)
    assert "simulated sensor fault at t = 0.0500 s" in str(c)
    assert (c.component, c.call, c.time, c.status, c.messages) == (py.component, py.call, py.time, py.status,
                                                                   py.messages)
    assert c.result.status == py.result.status and not c.result.ok
    assert_identical(py.result, c.result)
    assert len(c.result) == 500 // every + 1                       # the rows before the failing step
    if every == 1:                                                 # the result itself has every step
        assert py.result.full_rate is None and c.result.full_rate is None
    else:                                                          # the judged columns up to step 500
        assert_identical(py.result.full_rate, c.result.full_rate)
        full = c.result.full_rate
        assert len(full) == 501 and full.time[-1] == pytest.approx(0.05) and full.status == c.result.status
        columns = [c.result.names.index(n) for n in full.names]
        assert full.data[::every].tobytes() == c.result.data[:, columns].tobytes()


def test_progress_is_called_and_can_stop_the_native_loop_with_the_rows_so_far(fmus, native, monkeypatch):
    seen = []
    m = experiment(fmus, "belt-sigmoid", "native")
    r = m.run(0.05, progress=lambda t, stop: seen.append((t, stop)))
    assert m.used_loop == "native" and r.ok and seen[-1] == (pytest.approx(0.05, rel=1e-12), 0.05)

    monkeypatch.setattr(master, "_PROGRESS_EVERY", 0.0)           # progress after every call of the C loop
    calls = []

    def stop_later(t, stop):
        calls.append(t)
        if len(calls) == 4:
            raise CoSimulationError("progress", "interrupt", t, "interrupted", ["stopped"])

    m = experiment(fmus, "belt-sigmoid", "native", record_every=2)
    with pytest.raises(CoSimulationError, match="progress: interrupt") as err:
        m.run(0.05, progress=stop_later)
    partial = err.value.result
    assert not partial.ok and len(partial) == 5 and partial.time[-1] == calls[-1] == pytest.approx(8e-4)
    full = experiment(fmus, "belt-sigmoid", "python", record_every=2).run(0.05)
    assert partial.data.tobytes() == full.data[:5].tobytes()


def test_without_a_compiler_the_master_steps_in_python(fmus, monkeypatch, tmp_path):
    reference = experiment(fmus, "belt-sigmoid", "python").run(0.01)
    monkeypatch.setattr(stepping, "_NATIVE", [])                     # not yet tried in this process
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))           # nothing compiled before
    monkeypatch.setenv("CC", "no-such-compiler")
    monkeypatch.delenv("COSIM_LOOP", raising=False)
    assert stepping.native_stepper() == (None, "$CC = 'no-such-compiler' is not found")
    m = experiment(fmus, "belt-sigmoid", None)                     # auto
    assert_identical(m.run(0.01), reference)
    assert m.used_loop == "python"
    with pytest.raises(ConfigurationError, match="the native stepping loop is not available: .*no-such-compiler"):
        experiment(fmus, "belt-sigmoid", "native").run(0.01)
    assert not list(tmp_path.rglob("*.so"))


def test_a_compiler_that_fails_leaves_no_file_and_the_master_steps_in_python(fmus, monkeypatch, tmp_path):
    broken = tmp_path / "cc"
    broken.write_text("#!/bin/sh\necho 'cc: internal error' >&2\nexit 4\n")
    broken.chmod(0o755)
    monkeypatch.setattr(stepping, "_NATIVE", [])
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(broken))
    monkeypatch.delenv("COSIM_LOOP", raising=False)
    stepper, why = stepping.native_stepper()
    assert stepper is None and why == f"compiling stepper.c with {broken} failed: cc: internal error"
    assert list((tmp_path / "cache").rglob("*")) == [tmp_path / "cache" / "sliding-mode-neuro-fmi"]  # no temp file
    m = experiment(fmus, "belt-sigmoid", "auto")
    assert m.run(0.002).ok and m.used_loop == "python"


def test_the_library_is_compiled_once_into_the_cache_and_reused(native, monkeypatch, tmp_path):
    monkeypatch.setattr(stepping, "_NATIVE", [])
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    stepper, why = stepping.native_stepper()
    assert why is None and stepping.native_stepper()[0] is stepper
    built = list((tmp_path / "sliding-mode-neuro-fmi").iterdir())
    assert len(built) == 1 and built[0].name.startswith("stepper-") and built[0].suffix == ".so"
    stamp = built[0].stat().st_mtime_ns
    assert stepping._compile_stepper(stepping._compiler(), built[0].parent) == built[0]
    assert built[0].stat().st_mtime_ns == stamp


def test_two_processes_compiling_at_once_each_put_a_whole_library_in_place(native, tmp_path):
    import subprocess
    import sys
    code = ("import sys, ctypes, cosim.master.stepper as m; p = m._compile_stepper(m._compiler(), m.Path(sys.argv[1])); "
            "ctypes.CDLL(str(p)).cosim_run_rows; print(p)")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True,
                              cwd=stepping.STEPPER_SOURCE.parent.parent) for _ in range(2)]
    paths = {p.communicate(timeout=120)[0].strip() for p in procs}
    assert all(p.returncode == 0 for p in procs) and len(paths) == 1
    assert [f.name for f in tmp_path.iterdir()] == [master.Path(paths.pop()).name]   # no temporary file left


def test_the_loop_is_chosen_by_argument_or_environment(fmus, monkeypatch):
    monkeypatch.setenv("COSIM_LOOP", "python")
    assert experiment(fmus, "belt-sigmoid", None).loop == "python"
    assert experiment(fmus, "belt-sigmoid", "native").loop == "native"
    monkeypatch.setenv("COSIM_LOOP", "fast")
    with pytest.raises(ConfigurationError, match="COSIM_LOOP = 'fast' is unknown: use one of auto, native, python"):
        experiment(fmus, "belt-sigmoid", None)
    monkeypatch.delenv("COSIM_LOOP")
    assert experiment(fmus, "belt-sigmoid", None).loop == "auto"
    with pytest.raises(ConfigurationError, match="loop 'c' is unknown"):
        experiment(fmus, "belt-sigmoid", "c")


def test_a_profiled_run_steps_in_python(fmus, native):
    m = experiment(fmus, "belt-sigmoid", "native")
    r = m.run(0.002, profile=True)
    assert m.used_loop == "python" and r.profile["steps"] == 20


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_c_loop_makes_the_python_loops_calls_in_its_order(native, algorithm):
    """Three steps from t0 = 0.5, h = 0.25, a row after each: the same calls, times and buffers."""
    m, plan, buf, calls = fake_master(algorithm, step_times=True)
    for k in range(3):
        m._step(plan, 0.5 + k * 0.25, 0.25)
    python_calls, python_buf = list(calls), list(buf)
    m, plan, buf, calls = fake_master(algorithm, step_times=True)
    data = np.zeros((4, 2))
    got, k, failed = m._native_rows(native, m._native_plan(plan, buf, np.array([1, 0]), data), plan, 0.5, 0.25,
                                    0, 3, 1, 1, 4)
    assert (got, k, failed) == (3, 3, None)
    assert calls == python_calls and list(buf) == python_buf
    assert data[1:, 1].tolist() == [0.75, 1.0, 1.25] and data[3].tolist() == python_buf[::-1]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("where, status, name", [(("B", "set"), 3, "error"), (("A", "step"), 2, "discard"),
                                                 (("B", "step"), 4, "fatal"), (("A", "get"), 2, "discard"),
                                                 (("B", "get"), 7, "7")])
def test_a_failing_call_stops_the_c_loop_as_it_stops_the_python_loop(native, algorithm, where, status, name):
    """The same component, call, time (the step's start, its end for GetReal), status and instance state;
    a warning goes on. The rows before the failing step are recorded."""
    warned, plan_w, buf_w, _ = fake_master(algorithm, {where: 1}, step_times=True)
    data = np.zeros((3, 1))
    assert warned._native_rows(native, warned._native_plan(plan_w, buf_w, np.array([0]), data), plan_w, 0.5, 0.25,
                               0, 2, 1, 1, 3) == (2, 2, None)
    m, plan, _, python_calls = fake_master(algorithm, {where: status}, step_times=True)
    with pytest.raises(CoSimulationError) as expected:
        m._step(plan, 0.5, 0.25)
    m, plan, buf, calls = fake_master(algorithm, {where: status}, step_times=True)
    data = np.zeros((3, 1))
    got, k, failed = m._native_rows(native, m._native_plan(plan, buf, np.array([0]), data), plan, 0.5, 0.25,
                                    0, 2, 1, 1, 3)
    assert (got, k) == (0, 0) and calls == python_calls and not data.any()
    with pytest.raises(CoSimulationError) as err:
        m._check(*failed)
    call = {"set": "fmi2SetReal", "step": "fmi2DoStep", "get": "fmi2GetReal"}[where[1]]
    assert (err.value.component, err.value.call, err.value.status, err.value.time) == \
        (where[0], call, name, 0.75 if where[1] == "get" else 0.5) == \
        (expected.value.component, expected.value.call, expected.value.status, expected.value.time)
    assert {c.name: c for c in plan}[where[0]].terminable == (status == 2)
