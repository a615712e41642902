"""The master: names checked before the run, errors with the FMU's message, partial results kept."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from cosim.fmus.build import build_fmu
from cosim.fmus.sources import FmuSource
from cosim.systems.experiments import get_experiment
from cosim.master.loop import CoSimulationError, ConfigurationError, Master
from cosim.master.result import Result
from tests.fmu_helpers import fake_master


@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    return build_fmu(FmuSource("Faulty", "tests/faulty_fmu.py"),
                     tmp_path_factory.mktemp("faulty"))


def belt(fmus, **kw):
    exp = get_experiment("belt-sigmoid")
    return Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
                  order=exp.order, **kw)


def test_unknown_variable_fails_before_the_run_naming_the_valid_ones(fmus):
    exp = get_experiment("belt-sigmoid")
    with pytest.raises(ConfigurationError) as err:
        Master({c: fmus[f] for c, f in exp.fmus.items()}, [("Trajectory.yy", "AdalineSmc.y_ref")])
    msg = str(err.value)
    assert "'yy'" in msg and "dy" in msg and "ddy" in msg
    with pytest.raises(ConfigurationError, match="i_ref"):
        Master({"BeltDrive": fmus["BeltDrive"]}, parameters={"BeltDrive.i_reff": 1.0})
    with pytest.raises(ConfigurationError, match="unknown component 'Belt'.*BeltDrive"):
        Master({"BeltDrive": fmus["BeltDrive"]}, record=["Belt.y"])


def test_parameter_of_the_wrong_type_is_refused(fmus):
    with pytest.raises(ConfigurationError, match=r"BeltDrive.m_load = 'heavy'.*Real, give a finite number"):
        Master({"BeltDrive": fmus["BeltDrive"]}, parameters={"BeltDrive.m_load": "heavy"})
    with pytest.raises(ConfigurationError, match=r"substeps = 1.5.*whole number"):
        Master({"BeltDrive": fmus["BeltDrive"]}, parameters={"BeltDrive.substeps": 1.5})


def test_bad_time_grid_is_refused(fmus):
    m = Master({"Trajectory": fmus["Trajectory"]}, step=1e-4)
    with pytest.raises(ConfigurationError, match="does not divide"):
        m.run(0.00015)
    with pytest.raises(ConfigurationError, match="stop time"):
        m.run(0.0)


def test_missing_fmu_file_is_named(tmp_path):
    with pytest.raises(ConfigurationError, match="does not exist"):
        Master({"X": tmp_path / "nothing.fmu"})
    corrupt = tmp_path / "corrupt.fmu"
    corrupt.write_bytes(b"not a zip")
    with pytest.raises(ConfigurationError, match="not a readable FMU"):
        Master({"X": corrupt})


def test_fmu_error_mid_run_names_fmu_call_time_and_message_and_keeps_the_result(fmus, faulty):
    m = Master({"Trajectory": fmus["Trajectory"], "Faulty": faulty}, [("Trajectory.y", "Faulty.u")],
               parameters={"Trajectory.shape": "sine", "Trajectory.A": 1.0, "Trajectory.f": 5.0,
                           "Faulty.t_fail": 0.05})
    with pytest.raises(CoSimulationError) as err:
        m.run(0.1)
    exc = err.value
    assert exc.component == "Faulty" and exc.call == "fmi2DoStep"
    assert exc.time == pytest.approx(0.05)
    assert "simulated sensor fault at t = 0.0500 s" in str(exc)
    r = exc.result
    assert r is not None and not r.ok and "failed at t = 0.05" in r.status
    assert len(r) == 501 and r.time[-1] == pytest.approx(0.05)       # t0 and the 500 steps done
    np.testing.assert_allclose(r["Faulty.y"][1:], 2 * r["Trajectory.y"][1:])   # GS: sees y(t + h)


def test_initialisation_error_is_reported_with_the_parameter(fmus):
    m = Master({"BeltDrive": fmus["BeltDrive"]}, parameters={"BeltDrive.c_spec": 0.0})   # declared min 0 holds
    with pytest.raises(CoSimulationError, match=r"c_spec = 0.0 N is out of range: must be > 0"):
        m.run(0.01)


def test_time_is_taken_from_integer_ticks_and_recording_decimates(fmus):
    m = Master({"Trajectory": fmus["Trajectory"]}, parameters={"Trajectory.shape": "sine", "Trajectory.t_ramp": 0.0},
               record_every=10)
    r = m.run(1.0)
    assert len(r) == 1001
    np.testing.assert_array_equal(r.time, np.arange(0, 10001, 10) * 1e-4)      # t = k h, k the step count
    np.testing.assert_allclose(r["Trajectory.y"], 0.2 * np.sin(2 * np.pi * r.time), atol=1e-12)


def test_result_writes_and_reads_csv(fmus, tmp_path):
    r = belt(fmus, record=["BeltDrive.y_true", "AdalineSmc.u"]).run(0.01)
    path = r.to_csv(tmp_path / "r.csv")
    back = Result.from_csv(path)
    assert back.names == ["BeltDrive.y_true", "AdalineSmc.u"]
    np.testing.assert_array_equal(back.data, r.data)
    np.testing.assert_array_equal(back.time, r.time)


def test_jacobi_and_gauss_seidel_both_track(fmus):
    for algorithm in ("gauss-seidel", "jacobi"):
        r = belt(fmus, algorithm=algorithm).run(1.0)
        e = r["Trajectory.y"] - r["BeltDrive.y_true"]
        assert np.sqrt(np.mean(e ** 2)) < 5e-5, algorithm


def _current_after(i_before, u, tau_i=0.25e-3, h=1e-4):
    """The belt's exact current loop: i relaxes towards the held command u over one step."""
    return u + (i_before - u) * math.exp(-h / tau_i)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_each_algorithm_has_its_own_one_step_delay(fmus, algorithm):
    """Row k holds the outputs at t_k. In the experiment's order (controller, plant, reference):

    - the controller steps first in both: its e at row k is y_ref - y of row k - 1;
    - Gauss-Seidel hands the plant the u the controller has just computed: the current at row k
      relaxes towards AdalineSmc.u of row k; Jacobi hands it last step's u, that of row k - 1.

    With the controller last, Gauss-Seidel gives it the plant's and the reference's new outputs
    (e at row k from row k), Jacobi those of row k - 1. Every relation is exact (bit for bit,
    measured); the other algorithm's relation misses by up to 0.1 A and 4 um."""
    gs = algorithm == "gauss-seidel"
    r = belt(fmus, algorithm=algorithm).run(0.3)
    e, y_ref, y = r["AdalineSmc.e"], r["Trajectory.y"], r["BeltDrive.y"]
    u, i = r["AdalineSmc.u"], r["BeltDrive.current"]
    assert np.max(np.abs(u)) > 0.05 and np.max(np.abs(e)) > 10e-6        # something to tell apart
    np.testing.assert_allclose(e[1:], (y_ref - y)[:-1], rtol=0, atol=1e-15)
    applied = u[1:] if gs else u[:-1]
    np.testing.assert_allclose(i[1:], _current_after(i[:-1], applied), rtol=1e-12, atol=1e-15)
    other = u[:-1] if gs else u[1:]
    assert np.max(np.abs(i[1:] - _current_after(i[:-1], other))) > 0.01

    exp = get_experiment("belt-sigmoid")
    r = Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
               order=("BeltDrive", "Trajectory", "AdalineSmc"), algorithm=algorithm).run(0.3)
    e, y_ref, y = r["AdalineSmc.e"], r["Trajectory.y"], r["BeltDrive.y"]
    if gs:
        np.testing.assert_allclose(e[1:], (y_ref - y)[1:], rtol=0, atol=1e-15)
        assert np.max(np.abs(e[1:] - (y_ref - y)[:-1])) > 1e-6
    else:
        np.testing.assert_allclose(e[1:], (y_ref - y)[:-1], rtol=0, atol=1e-15)
        assert np.max(np.abs(e[1:] - (y_ref - y)[1:])) > 1e-6


def test_decimated_recording_still_runs_to_the_stop_time(fmus):
    m = Master({"Trajectory": fmus["Trajectory"]}, parameters={"Trajectory.shape": "sine", "Trajectory.t_ramp": 0.0},
               record_every=3)
    r = m.run(0.001)                                   # 10 steps: rows after 0, 3, 6, 9 and 10 steps
    np.testing.assert_allclose(r.time, [0.0, 3e-4, 6e-4, 9e-4, 1e-3])
    assert r["Trajectory.y"][-1] == pytest.approx(0.2 * np.sin(2 * np.pi * 1e-3), rel=1e-12)


# ---------------------------------------------------------------- the right values (issue 16: mutation testing)
def _sine(fmus, **kw):
    return Master({"Trajectory": fmus["Trajectory"]},
                  parameters={"Trajectory.shape": "sine", "Trajectory.t_ramp": 0.0}, **kw)


def test_a_run_from_a_later_start_time_keeps_the_grid_t0_plus_k_h(fmus):
    """Row 0 holds the outputs after initialisation at the start time, row k those at t0 + k h."""
    t0 = time.perf_counter()
    r = _sine(fmus).run(0.56, start_time=0.55)
    elapsed = time.perf_counter() - t0
    assert len(r) == 101
    np.testing.assert_array_equal(r.time, 0.55 + np.arange(101) * 1e-4)
    np.testing.assert_allclose(r["Trajectory.y"], 0.2 * np.sin(2 * np.pi * r.time), atol=1e-12)
    assert r["Trajectory.y"][0] == pytest.approx(0.2 * math.sin(1.1 * math.pi), rel=1e-12)   # -0.0618
    assert 0.0 < r.wall_time <= elapsed


@pytest.mark.parametrize("every, n_steps, rows", [(1, 7, 8), (7, 7, 2), (2, 7, 5), (5, 12, 4), (20, 12, 2)])
def test_rows_are_at_the_start_every_k_steps_and_at_the_end(fmus, every, n_steps, rows):
    r = _sine(fmus, record_every=every).run(n_steps * 1e-4)
    steps = sorted(set(list(range(0, n_steps + 1, every)) + [n_steps]))
    assert len(steps) == rows == len(r)
    np.testing.assert_allclose(r.time, np.array(steps) * 1e-4, rtol=1e-15, atol=0)
    np.testing.assert_allclose(r["Trajectory.y"], 0.2 * np.sin(2 * np.pi * r.time), atol=1e-12)


def test_a_recorded_subset_keeps_the_order_asked_and_the_values(fmus):
    full = _sine(fmus).run(0.002)
    part = _sine(fmus, record=["Trajectory.ddy", "Trajectory.y"]).run(0.002)
    assert full.names == ["Trajectory.y", "Trajectory.dy", "Trajectory.ddy"]
    assert part.names == ["Trajectory.ddy", "Trajectory.y"]
    np.testing.assert_array_equal(part.data, full.data[:, [2, 0]])
    w = 2 * np.pi
    np.testing.assert_allclose(full["Trajectory.dy"], 0.2 * w * np.cos(w * full.time), atol=1e-12)
    np.testing.assert_allclose(full["Trajectory.ddy"], -0.2 * w * w * np.sin(w * full.time), atol=1e-11)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_profiling_changes_nothing_but_times_every_call(fmus, algorithm):
    plain = belt(fmus, algorithm=algorithm).run(0.02)
    timed = belt(fmus, algorithm=algorithm).run(0.02, profile=True)
    np.testing.assert_array_equal(timed.data, plain.data)
    np.testing.assert_array_equal(timed.time, plain.time)
    assert plain.profile is None and timed.profile["steps"] == 200
    for comp in ("AdalineSmc", "BeltDrive", "Trajectory"):
        for call in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal"):
            assert timed.profile[f"{comp}.{call}"] >= 0.0
    assert timed.profile["BeltDrive.fmi2DoStep"] > 0.0 and timed.profile["loop"] > 0.0
    calls = sum(v for k, v in timed.profile.items() if k.startswith(("AdalineSmc.", "BeltDrive.", "Trajectory.")))
    assert 0.0 < calls + timed.profile["recording"] < timed.profile["loop"]   # parts of the loop's time


def test_progress_reports_the_time_reached_and_can_stop_the_run(fmus):
    seen = []
    r = _sine(fmus).run(0.01, progress=lambda t, stop: seen.append((t, stop)))
    assert r.ok and seen and seen[-1] == (pytest.approx(0.01, rel=1e-12), 0.01)
    assert all(0 < t <= 0.01 + 1e-15 and stop == 0.01 for t, stop in seen)

    def stop_at_the_end(t, stop):
        if t >= stop - 1e-12:
            raise CoSimulationError("progress", "interrupt", t, "interrupted", ["stopped"])

    with pytest.raises(CoSimulationError) as err:
        _sine(fmus).run(0.01, progress=stop_at_the_end)
    assert len(err.value.result) == 101 and not err.value.result.ok


def test_record_every_for_an_output_interval():
    from cosim.master.budget import record_every_for
    assert record_every_for(1e-3, 1e-4) == 10
    assert record_every_for(1e-4, 1e-4) == 1
    assert record_every_for(0.3, 1e-4) == 3000
    with pytest.raises(ConfigurationError, match=r"not a whole multiple of the step 0.0001 s: give e.g. "
                                                 r"0.0002 or 0.0003 s"):
        record_every_for(2.5e-4, 1e-4)
    with pytest.raises(ConfigurationError, match="give e.g. 0.0001 or 0.0002 s"):
        record_every_for(0.4e-4, 1e-4)
    for bad in (0.0, -1e-3, math.inf, math.nan, True, "1e-3"):
        with pytest.raises(ConfigurationError, match="must be a finite number > 0"):
            record_every_for(bad, 1e-4)


def _var(t, name="v"):
    """A model variable as fmpy makes it: its type a str read from the XML (not an interned literal)."""
    from types import SimpleNamespace
    return SimpleNamespace(type="".join(list(t)), name=name)


@pytest.mark.parametrize("t, value, expected", [
    ("Real", "1.5", 1.5), ("Real", 2, 2.0), ("Real", -0.25, -0.25),
    ("Integer", "7", 7), ("Integer", 3.0, 3), ("Integer", -2**31, -2**31), ("Integer", 2**31 - 1, 2**31 - 1),
    ("Boolean", "Yes", True), ("Boolean", " on ", True), ("Boolean", "1", True), ("Boolean", "true", True),
    ("Boolean", "off", False), ("Boolean", "No", False), ("Boolean", "0", False), ("Boolean", "FALSE", False),
    ("Boolean", 1, True), ("Boolean", 0, False), ("Boolean", False, False), ("String", 5, "5")])
def test_parameter_values_are_converted_to_the_fmi_type(t, value, expected):
    from cosim.master.variables import _convert
    got = _convert("C.v", _var(t), value)
    assert got == expected and type(got) is type(expected)


@pytest.mark.parametrize("t, value", [("Real", True), ("Real", math.inf), ("Real", math.nan), ("Real", "x"),
                                      ("Integer", 1.5), ("Integer", True), ("Integer", 2**31),
                                      ("Integer", -2**31 - 1), ("Integer", "0x10"), ("Boolean", 2),
                                      ("Boolean", "maybe"), ("Boolean", 0.5), ("Boolean", -1)])
def test_values_that_are_not_of_the_fmi_type_are_refused(t, value):
    from cosim.master.variables import _convert
    accepted = {"Real": "a finite number", "Integer": "a whole number from -2147483648 to 2147483647",
                "Boolean": "true or false"}[t]
    with pytest.raises(ConfigurationError, match=rf"C.v = .*: C.v is {t}, give {accepted}$"):
        _convert("C.v", _var(t), value)


@pytest.mark.parametrize("value, code", [("sigmoid", 0), (" pulse ", 1), ("sine", 2), (0, 0), (2, 2), ("1", 1),
                                         (2.0, 2)])
def test_a_named_integer_takes_its_name_or_its_code(value, code):
    from cosim.master.variables import _convert
    assert _convert("Trajectory.shape", _var("Integer", "shape"), value, "Trajectory") == code


@pytest.mark.parametrize("value", ["cosine", 3, -1, True, 1.5, "3"])
def test_a_named_integer_refuses_anything_else_listing_the_names(value):
    from cosim.master.variables import _convert
    with pytest.raises(ConfigurationError, match=r"not a known value: give one of sigmoid \(0\), pulse \(1\), "
                                                 r"sine \(2\)"):
        _convert("Trajectory.shape", _var("Integer", "shape"), value, "Trajectory")


def test_warning_passes_discard_and_error_stop_the_run_and_error_forbids_terminate(fmus):
    from types import SimpleNamespace
    m = _sine(fmus)
    comp = SimpleNamespace(name="Trajectory", terminable=True)
    m._check(comp, "fmi2DoStep", 0.1, 0)
    m._check(comp, "fmi2DoStep", 0.1, 1)                     # fmi2Warning: go on
    assert comp.terminable
    with pytest.raises(CoSimulationError, match="returned discard") as err:
        m._check(comp, "fmi2DoStep", 0.1, 2)
    assert comp.terminable and err.value.status == "discard" and err.value.time == 0.1
    for status, name in ((3, "error"), (4, "fatal"), (5, "pending"), (7, "7")):
        comp.terminable = True
        with pytest.raises(CoSimulationError) as err:
            m._check(comp, "fmi2GetReal", 0.2, status)
        assert err.value.status == name and not comp.terminable


def test_the_logger_labels_and_keeps_the_last_messages(capsys):
    from cosim.master.messages import _Logger
    log = _Logger(echo=True)
    for status in range(7):
        log(None, b"C", status, b"cat", f"m{status}".encode())
    log(None, None, 0, b"cat", None)
    assert log.messages("C") == ["[ok] m0", "[warning] m1", "[discard] m2", "[error] m3", "[fatal] m4",
                                 "[pending] m5", "[6] m6"]
    assert log.messages("?") == ["[ok] "]
    assert log.last("C") == log.messages("C")[-5:] and log.last("C", 2) == ["[pending] m5", "[6] m6"]
    assert log.last("nobody") == [] and log.messages("nobody") == [] and log.since("C", 5) == ["[pending] m5", "[6] m6"]
    err = capsys.readouterr().err
    assert "[ok]" not in err and "[warning] C: m1" in err and "[6] C: m6" in err


def test_the_logger_keeps_the_first_and_the_last_messages_of_a_chatty_fmu():
    from cosim.master.messages import _Logger
    log = _Logger(echo=False)
    n = _Logger.KEEP_FIRST + _Logger.KEEP_LAST + 5000
    for i in range(n):
        log(None, b"C", 0, b"cat", f"m{i}".encode())
    kept = log.messages("C")
    assert len(kept) == _Logger.KEEP_FIRST + 1 + _Logger.KEEP_LAST and log.count("C") == n
    assert kept[0] == "[ok] m0" and kept[_Logger.KEEP_FIRST] == "[...] 5000 messages not kept"
    assert kept[-1] == f"[ok] m{n - 1}" and log.last("C", 2) == [f"[ok] m{n - 2}", f"[ok] m{n - 1}"]
    log(None, b"C", 3, b"cat", b"the end")
    assert log.since("C", n) == ["[error] the end"] and log.last("C", 1) == ["[error] the end"]


def test_the_recording_budget_is_the_bytes_of_every_row(fmus, monkeypatch):
    """10 steps of 3 columns: 11 rows x (3 columns + time + grid) x 8 bytes = 440 bytes."""
    import cosim.master.loop as master
    import cosim.master.budget as budget
    monkeypatch.setattr(budget, "RECORDING_BUDGET", 440)
    assert budget.recording_budget() == (440, "the recording budget")
    assert len(_sine(fmus).run(0.001)) == 11
    monkeypatch.setattr(budget, "RECORDING_BUDGET", 439)
    with pytest.raises(ConfigurationError, match=r"recording 11 rows of 3 columns \(every step of 0.0001 s up to "
                                                 r"t = 0.001 s\) needs 440 bytes, more than the recording budget "
                                                 r"\(439 bytes\)"):
        _sine(fmus).run(0.001)
    monkeypatch.setattr(budget, "RECORDING_BUDGET", 239)          # every 2 steps: 6 rows, 240 bytes
    with pytest.raises(ConfigurationError, match=r"recording 6 rows of 3 columns \(every 2 steps of .* needs 240 bytes"):
        _sine(fmus, record_every=2).run(0.001)


@pytest.mark.parametrize("meminfo, expected", [
    ("MemTotal:       16000000 kB\nMemFree:  100 kB\nMemAvailable:    1000 kB\n", (512000, "half of the available memory")),
    ("MemAvailable:    1001 kB\n", (512512, "half of the available memory")),
    ("MemTotal:       16000000 kB\n", (4 << 30, "the recording budget")),
    ("MemAvailable:    lots kB\n", (4 << 30, "the recording budget")),
    ("MemAvailable:\n", (4 << 30, "the recording budget")),
    (None, (4 << 30, "the recording budget")),
])
def test_the_default_budget_is_half_of_memavailable_else_4_gib(monkeypatch, meminfo, expected):
    import io
    import cosim.master.loop as master
    import cosim.master.budget as budget

    def fake_open(path, *args, **kw):
        assert path == "/proc/meminfo"
        if meminfo is None:
            raise FileNotFoundError(path)
        return io.StringIO(meminfo)

    monkeypatch.setattr(budget, "RECORDING_BUDGET", None)
    monkeypatch.setattr(budget, "open", fake_open, raising=False)
    assert budget.recording_budget() == expected


def test_byte_counts_are_written_in_binary_units():
    from cosim.master.budget import _bytes
    assert [_bytes(n) for n in (0, 1023, 1024, 1536, 10 << 20, 5 << 30, 3 << 40, 2 << 50, 2 << 60)] == [
        "0 bytes", "1023 bytes", "1 KiB", "1.5 KiB", "10 MiB", "5 GiB", "3 TiB", "2 PiB", "2.05e+03 PiB"]


def test_progress_comes_after_each_row_once_the_interval_has_passed(fmus, monkeypatch):
    """With an interval of 0 s every recorded row reports (then the end once more); with an interval
    longer than the run only the end does."""
    import cosim.master.loop as master
    import cosim.master.budget as budget
    for interval, expected in ((0.0, [k * 1e-3 for k in range(1, 11)] + [0.01]), (1e9, [0.01])):
        monkeypatch.setattr(master, "_PROGRESS_EVERY", interval)
        seen = []
        _sine(fmus, record_every=10).run(0.01, progress=lambda t, stop: seen.append((t, stop)))
        assert [t for t, _ in seen] == pytest.approx(expected, rel=1e-12)
        assert {stop for _, stop in seen} == {0.01}


def test_integer_and_boolean_parameters_of_a_real_fmu_are_converted(fmus):
    m = Master({"BeltDrive": fmus["BeltDrive"]},
               parameters={"BeltDrive.substeps": "3", "BeltDrive.quantize": "off", "BeltDrive.m_load": 4})
    assert [(c, v.name, value) for c, v, value in m.parameters] == [
        ("BeltDrive", "substeps", 3), ("BeltDrive", "quantize", False), ("BeltDrive", "m_load", 4.0)]
    assert type(m.parameters[0][2]) is int and type(m.parameters[2][2]) is float
    r = m.run(0.001)
    assert r.ok and len(r) == 11


def _stepper(m, profiled):
    from collections import defaultdict
    return (lambda plan, t, h: m._step_profiled(plan, t, h, defaultdict(float))) if profiled else m._step


@pytest.mark.parametrize("profiled", [False, True])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_step_hands_outputs_on_in_the_algorithms_order(algorithm, profiled):
    """Gauss-Seidel: B gets A's output of this step (z = 2 (t + h)); Jacobi: of the step before (z = 2 t).
    Per step and component one SetReal (inputs only), one DoStep, one GetReal; Jacobi sets all, steps
    all, then gets all."""
    m, plan, buf, calls = fake_master(algorithm)
    step, h = _stepper(m, profiled), 0.25
    for k in range(3):
        calls.clear()
        step(plan, k * h, h)
        assert buf[0] == (k + 1) * h
        assert buf[1] == 2 * ((k + 1) * h if algorithm == "gauss-seidel" else k * h)
        assert calls == ([("A", "step"), ("A", "get"), ("B", "set"), ("B", "step"), ("B", "get")]
                         if algorithm == "gauss-seidel" else
                         [("B", "set"), ("A", "step"), ("B", "step"), ("A", "get"), ("B", "get")])


@pytest.mark.parametrize("profiled", [False, True])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("where, status, name", [(("B", "set"), 3, "error"), (("A", "step"), 2, "discard"),
                                                 (("B", "step"), 4, "fatal"), (("A", "get"), 2, "discard"),
                                                 (("B", "get"), 3, "error")])
def test_a_failing_call_stops_the_step_naming_component_call_and_time(algorithm, profiled, where, status, name):
    """Discard, error and fatal stop the step (a warning does not); the time is the step's start for
    SetReal and DoStep, its end for GetReal; after an error or fatal the instance may not be terminated."""
    warned, plan_w, buf_w, _ = fake_master(algorithm, {where: 1})
    _stepper(warned, profiled)(plan_w, 0.5, 0.25)
    assert buf_w[0] == 0.75
    m, plan, _, _ = fake_master(algorithm, {where: status})
    with pytest.raises(CoSimulationError) as err:
        _stepper(m, profiled)(plan, 0.5, 0.25)
    call = {"set": "fmi2SetReal", "step": "fmi2DoStep", "get": "fmi2GetReal"}[where[1]]
    assert (err.value.component, err.value.call, err.value.status) == (where[0], call, name)
    assert err.value.time == (0.75 if where[1] == "get" else 0.5)
    assert {c.name: c for c in plan}[where[0]].terminable == (status == 2)


def test_free_terminates_only_what_may_be_terminated_and_frees_every_instance():
    from types import SimpleNamespace
    log = []

    class Slave:
        def __init__(self, name, component):
            self.name, self.component = name, component

        def terminate(self):
            log.append(("terminate", self.name))

        def fmi2FreeInstance(self, component):
            log.append(("free", self.name))

    m = Master.__new__(Master)
    m.components = {"A": SimpleNamespace(slave=Slave("A", 1), terminable=True),
                     "B": SimpleNamespace(slave=Slave("B", 2), terminable=False),
                     "C": SimpleNamespace(slave=None, terminable=False),
                     "D": SimpleNamespace(slave=Slave("D", None), terminable=True)}
    m.close()
    assert log == [("terminate", "A"), ("free", "A"), ("free", "B")]
    assert all(c.slave is None for c in m.components.values())
    assert not m.components["A"].terminable


def test_a_failing_fmpy_call_is_a_cosimulation_error_with_the_log():
    from types import SimpleNamespace
    from fmpy.fmi1 import FMICallException
    from cosim.master.messages import _Logger
    m = Master.__new__(Master)
    m._logger = _Logger(False)
    m._logger(None, b"C", 3, b"", b"it broke")
    comp = SimpleNamespace(name="C", terminable=True)
    assert m._call(comp, "fmi2Reset", 0.0, lambda: 42) == 42
    for status, name, terminable in ((2, "discard", True), (3, "error", False), (4, "fatal", False),
                                     (6, "6", False), (9, "9", False), (-1, "-1", True)):
        comp.terminable = True

        def fail(status=status):
            raise FMICallException("fmi2Reset", status)

        with pytest.raises(CoSimulationError) as err:
            m._call(comp, "fmi2Reset", 0.5, fail)
        assert (err.value.status, err.value.call, err.value.time) == (name, "fmi2Reset", 0.5)
        assert err.value.messages == ["[error] it broke"] and comp.terminable == terminable

    def boom():
        raise RuntimeError("boom")

    with pytest.raises(CoSimulationError) as err:
        m._call(comp, "fmi2Instantiate", 0.0, boom)
    assert err.value.status == "failure" and err.value.messages == ["[error] it broke", "boom"]


@pytest.mark.parametrize("files, problem", [
    ({}, None),                                                          # not a pythonfmu FMU
    ({"binaries/linux64/pythonfmu-export.so": b""}, "without resources/slavemodule.txt"),
    ({"resources/slavemodule.txt": b"pkg.model\nanything"}, "naming the module 'pkg.model', but no "
                                                             "resources/pkg/model.py"),
    ({"resources/slavemodule.txt": b"pkg.model", "resources/pkg/model.py": b""}, None),
    ({"binaries/linux64/pythonfmu-export.so": b"", "resources/slavemodule.txt": b"model",
      "resources/model.py": b""}, None),
    ({"resources/slavemodule.txt": b"9lives"}, "naming '9lives', which is no Python module name"),
    ({"resources/slavemodule.txt": b""}, "naming '', which is no Python module name"),
    ({"resources/slavemodule.txt": b"\xff\xfe"}, "not UTF-8 text"),
    ({"resources/slavemodule.txt/x": b""}, "without resources/slavemodule.txt"),     # a folder of that name
])
def test_what_keeps_a_pythonfmu_fmu_from_loading_is_named(tmp_path, files, problem):
    from cosim.master.opening import _pythonfmu_problem
    for name, data in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(data)
    got = _pythonfmu_problem(tmp_path)
    assert got is None if problem is None else problem in got


def test_an_unknown_name_says_what_kind_of_variable_was_wanted(fmus):
    with pytest.raises(ConfigurationError, match=r"BeltDrive has no parameter or input 'i_reff': valid names "
                                                 r"are .*i_ref"):
        Master({"BeltDrive": fmus["BeltDrive"]}, parameters={"BeltDrive.i_reff": 1.0})
    with pytest.raises(ConfigurationError, match=r"BeltDrive has no output 'yy': valid names are .*y_true"):
        Master({"BeltDrive": fmus["BeltDrive"]}, [("BeltDrive.yy", "BeltDrive.i_ref")])
    with pytest.raises(ConfigurationError, match=r"BeltDrive has no variable 'nothing'"):
        Master({"BeltDrive": fmus["BeltDrive"]}, record=["BeltDrive.nothing"])


def test_the_masters_fmus_have_their_fmi_functions_typed_as_fmpy_types_them(fmus, tmp_path):
    """The master's FMU2TypedSlave types each FMU's FMI functions from a table made once per process,
    not from fmpy's signatures at every instantiation: the same names, argument names and types and
    result types as fmpy's own FMU2Slave gives, for a first FMU and for every one after it."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from cosim.master.opening import FMU2TypedSlave

    def typed(cls, name):
        md = read_model_description(str(fmus[name]))
        slave = cls(guid=md.guid, unzipDirectory=extract(str(fmus[name]), str(tmp_path / f"{cls.__name__}{name}")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        return {n: (f.argnames, f.argtypes, f.restype) for n, f in slave._functions.items()}

    for name in ("Trajectory", "BeltDrive"):
        fmpys = typed(FMU2Slave, name)
        assert typed(FMU2TypedSlave, name) == fmpys and len(fmpys) >= 30
