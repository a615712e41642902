"""FMI 3.0 FMUs with a periodic input clock in our master: ticks, event mode and refusals, in both loops.

The clocked FMUs are the tests' own C FMUs Sampler3 (intervalVariability constant) and Sampler3Fixed
(fixed, interval and shift from its parameters), strict about FMI 3.0's rules for clocks (a clocked
variable is set and got only while its clock is active, a tick is not stepped over), with Lag3 as
the plant they sample: none of them built by the project.
"""

from __future__ import annotations

import csv
import math
import re
import shutil
import tempfile
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

import cosim.master.stepper as stepping
from cosim.cli import main
from cosim.errors import ConfigurationError
from cosim.master.loop import CoSimulationError, Master
from tests.c_fmus3 import build_c_fmu3

LOOPS = ("python", "native")
K, TAU, Y0 = -2.0, 0.5, 1.0                      # the controller's gain, the lag's time constant and start


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    if stepping.native_stepper()[0] is None:
        pytest.skip(f"the FMI 3.0 adapter cannot be built here: {stepping.native_stepper()[1]}")
    folder = tmp_path_factory.mktemp("clocked")
    return {name: build_c_fmu3(name, folder) for name in ("Lag3", "Sampler3", "Sampler3Fixed")}


def loop_system(fmus, loop, step, algorithm="jacobi", sampler="Sampler3", **parameters):
    """Lag3 (the plant) sampled by Sampler3 (the controller) in a closed loop: Ctrl.x = Plant.y, Plant.u = Ctrl.u."""
    return Master({"Ctrl": fmus[sampler], "Plant": fmus["Lag3"]}, [("Plant.y", "Ctrl.x"), ("Ctrl.u", "Plant.u")],
                  parameters={"Ctrl.K": K, "Plant.tau": TAU, "Plant.y0": Y0, **parameters}, step=step,
                  algorithm=algorithm, loop=loop)


def reference(step, n_steps, algorithm, interval=0.1, shift=0.0):
    """Plant.y, Ctrl.u and Ctrl.count of :func:`loop_system` at each communication point, in plain Python.

    The loop as the master documents it: a tick at t (tick 0 at the start time too, made at the first
    step in the event mode held since initialisation) samples the x the loop gives the controller for
    its step from t (Jacobi and Gauss-Seidel with the controller first: y(t)), so the first row holds
    u and count as initialisation left them (0); a step
    of several intervals has a tick at the start of each; u and count hold between ticks. The lag
    holds u over each step: y(t + h) = y - (u - y) expm1(-h / tau) (Lag3's k is 1).
    """
    if interval >= step:
        m, p, q = 1, round(interval / step), round(shift / step)
    else:
        m, p, q = round(step / interval), 1, round(shift / interval)
    y, u, count, done = Y0, 0.0, 0, 0
    rows = [(y, u, count)]
    for _ in range(n_steps):
        x, u_held = y, u
        for _ in range(m):
            if done >= q and (done - q) % p == 0:
                u, count = K * x, count + 1
            done += 1
        y -= ((u_held if algorithm == "jacobi" else u) - y) * math.expm1(-step / TAU)
        rows.append((y, u, count))
    return np.array(rows)


def same_as_reference(r, want):
    assert np.max(np.abs(r["Plant.y"] - want[:, 0])) < 1e-12
    assert np.max(np.abs(r["Ctrl.u"] - want[:, 1])) < 1e-12
    assert np.array_equal(r["Ctrl.count"], want[:, 2])


def identical(a, b):
    assert a.names == b.names and a.status == b.status
    assert np.array_equal(a.time, b.time) and np.array_equal(a.data, b.data)


# --- the clocked FMUs: valid, and strict about clocks ------------------------------------------
class Strict:
    """Sampler3 through fmpy's FMU3Slave, its log in ``log``."""

    def __init__(self, path, event_mode=True):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="sampler3_"))
        self.log = []
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="s")
        self.fmu.instantiate(loggingOn=True, eventModeUsed=event_mode,
                             logMessage=lambda env, status, category, message: self.log.append(message.decode()))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def in_step_mode(self, tick):
        """Initialised from t = 0 s, out of the event mode after initialisation (with tick 0 if ``tick``)."""
        self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()
        if tick:
            self.fmu.setClock([1], [True])
        self.fmu.updateDiscreteStates()
        self.fmu.enterStepMode()
        return self

    def refused(self, call):
        with pytest.raises(FMICallException):
            call()
        return self.log[-1]

    def close(self):
        if self.fmu.component:
            self.fmu.fmi3FreeInstance(self.fmu.component)
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.mark.parametrize("name", ["Sampler3", "Sampler3Fixed"])
def test_the_clocked_c_fmus_validate_and_declare_one_periodic_input_clock(fmus, name):
    assert validate_fmu(str(fmus[name])) == []
    md = read_model_description(str(fmus[name]))
    assert md.coSimulation.hasEventMode
    (clock,) = [v for v in md.modelVariables if v.type == "Clock"]
    assert (clock.name, clock.causality, clock.intervalVariability) == (
        "tick", "input", "constant" if name == "Sampler3" else "fixed")
    assert {v.name for v in md.modelVariables if v.clocks == [clock]} == {"x", "u", "count"}


def test_sampler3_ticks_in_event_mode_and_refuses_what_fmi3_forbids_for_clocks(fmus):
    with Strict(fmus["Sampler3"]) as s:
        f = s.fmu
        f.setFloat64([5], [3.0])                                         # K
        f.enterInitializationMode(startTime=0.0)
        f.setFloat64([2], [1.0])                                         # x: settable in initialisation mode
        f.exitInitializationMode()                                       # -> event mode at the start time
        f.setClock([1], [True])
        f.setFloat64([2], [2.0])
        assert f.getFloat64([3]) == [6.0] and f.getInt32([4]) == [1]     # tick 0: u = K x, count 1
        assert f.updateDiscreteStates()[0] is False
        assert s.refused(lambda: f.getFloat64([3])) == (
            "fmi3GetFloat64: u is clocked by tick, which is not active in state event mode: a clocked variable is "
            "set and got only in event mode while its clock is active (after fmi3SetClock, before "
            "fmi3UpdateDiscreteStates), or in initialisation mode")
    with Strict(fmus["Sampler3"]).in_step_mode(tick=True) as s:
        assert s.refused(lambda: s.fmu.setFloat64([2], [1.0])).startswith(
            "fmi3SetFloat64: x is clocked by tick, which is not active in state step mode")
    with Strict(fmus["Sampler3"]).in_step_mode(tick=False) as s:          # no tick at the start time
        assert s.refused(lambda: s.fmu.doStep(0.0, 0.1)) == (
            "fmi3DoStep from t = 0 s to 0.10000000000000001 s passes tick 0 of tick at t = 0 s, which was not set "
            "active in event mode")
    with pytest.raises(Exception, match="Failed to instantiate"):
        Strict(fmus["Sampler3"], event_mode=False)


# --- the master: ticks in both loops, as the reference ------------------------------------------
@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("step", [0.05, 0.1, 0.2], ids=["interval/2", "interval", "2 intervals"])
def test_a_sampled_loop_follows_its_reference_in_both_loops_bit_for_bit(fmus, step, algorithm):
    runs = {loop: loop_system(fmus, loop, step, algorithm).run(1.2) for loop in LOOPS}
    identical(runs["python"], runs["native"])
    r = runs["native"]
    assert r.status == "ok" and r.names == ["Ctrl.u", "Ctrl.count", "Ctrl.events", "Plant.y"]
    same_as_reference(r, reference(step, round(1.2 / step), algorithm))
    assert r["Ctrl.count"][-1] == 12                                    # ticks at 0, 0.1, ..., 1.1 s
    assert np.array_equal(r["Ctrl.events"], r["Ctrl.count"])           # an event mode at each tick, no other
    if step == 0.05:                                                     # held between ticks
        assert np.array_equal(r["Ctrl.u"][1::2], r["Ctrl.u"][2::2])


def test_a_start_value_of_a_clocked_input_is_set_in_initialisation_mode_and_at_every_tick(fmus):
    """FMI 3.0 sets clocked variables in initialisation mode, not before: the master keeps the value."""
    runs = {loop: Master({"C": fmus["Sampler3"]}, parameters={"C.x": 1.5, "C.K": 2.0}, step=0.1, loop=loop).run(0.3)
            for loop in LOOPS}
    identical(runs["python"], runs["native"])
    assert list(runs["native"]["C.u"]) == [0.0] + [3.0] * 3 and list(runs["native"]["C.count"]) == [0, 1, 2, 3]


def test_a_fixed_clock_takes_its_interval_and_shift_from_the_fmu_after_its_parameters(fmus):
    runs = {loop: loop_system(fmus, loop, 0.1, sampler="Sampler3Fixed", **{"Ctrl.period": 0.2, "Ctrl.delay": 0.3})
            .run(1.0) for loop in LOOPS}
    identical(runs["python"], runs["native"])
    r = runs["native"]
    same_as_reference(r, reference(0.1, 10, "jacobi", interval=0.2, shift=0.3))
    assert list(r["Ctrl.count"]) == [0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4]   # ticks at 0.3, 0.5, 0.7, 0.9 s
    assert np.array_equal(r["Ctrl.events"], 1 + r["Ctrl.count"])       # and the one after initialisation


@pytest.mark.parametrize("asked, step, events", [
    ({"Ctrl.iterations": 3}, 0.1, lambda count, n: count),
    ({"Ctrl.event_after": 0.05}, 0.05, lambda count, n: np.arange(n + 1)),   # one per step
    ({"Ctrl.event_after": 0.1}, 0.1, lambda count, n: count),
    ({"Ctrl.step_events": True}, 0.05, lambda count, n: np.arange(n + 1)),
], ids=["event iterations", "time event at a communication point", "time event at the next tick",
        "eventHandlingNeeded"])
def test_the_master_gives_an_fmu_the_event_modes_it_asks_for(fmus, asked, step, events):
    runs = {loop: loop_system(fmus, loop, step, **asked).run(1.2) for loop in LOOPS}
    identical(runs["python"], runs["native"])
    r = runs["native"]
    same_as_reference(r, reference(step, round(1.2 / step), "jacobi"))
    n = round(1.2 / step)
    assert np.array_equal(r["Ctrl.events"], events(r["Ctrl.count"], n))


def test_a_tick_that_ends_the_simulation_ends_the_run_at_its_time_in_both_loops(fmus):
    runs = {loop: loop_system(fmus, loop, 0.05, **{"Ctrl.last_tick": 5}).run(1.0) for loop in LOOPS}
    identical(runs["python"], runs["native"])
    r = runs["native"]
    assert r.status == "terminated by Ctrl at t = 0.5 s: the simulation ends at tick 5 (t = 0.5 s)"
    assert r.time[-1] == 0.5 and list(r["Ctrl.count"]) == list(reference(0.05, 10, "jacobi")[:, 2])


@pytest.mark.parametrize("asked, message", [
    ({"Ctrl.iterations": 101}, "fmi3UpdateDiscreteStates at t = 0 s still asked for another event iteration "
                               "(discreteStatesNeedUpdate) after 100 calls: an event iteration must end"),
    ({"Ctrl.event_after": 0.05}, "fmi3UpdateDiscreteStates gave nextEventTime = 0.050000000000000003 s, inside the "
                                 "step from 0 s to 0.10000000000000001 s: the master enters event mode at the ticks "
                                 "of the FMU's clock and at communication points"),
], ids=["an event iteration that does not end", "a time event inside a step"])
@pytest.mark.parametrize("loop", LOOPS)
def test_event_handling_the_master_cannot_give_is_an_error_naming_the_fmu(fmus, loop, asked, message):
    with pytest.raises(CoSimulationError) as error:
        loop_system(fmus, loop, 0.1, **asked).run(1.0)
    assert error.value.component == "Ctrl" and message in str(error.value)


def test_cosim_run_runs_a_system_with_a_clocked_fmu_from_a_folder_outside_the_checkout_and_from_its_ssp(
        fmus, tmp_path, monkeypatch):
    for name in ("Lag3", "Sampler3"):
        shutil.copy(fmus[name], tmp_path / f"{name}.fmu")
    (tmp_path / "sampled.toml").write_text(
        'name = "sampled"\nstop_time = 0.6\nstep = 0.05\nalgorithm = "jacobi"\n'
        'connections = [["Plant.y", "Ctrl.x"], ["Ctrl.u", "Plant.u"]]\n'
        '[components]\nCtrl = "Sampler3.fmu"\nPlant = "Lag3.fmu"\n'
        f'[parameters.Ctrl]\nK = {K}\n[parameters.Plant]\ntau = {TAU}\ny0 = {Y0}\n')
    monkeypatch.chdir(tmp_path)
    assert main(["run", "sampled.toml", "--out", "out"]) == 0
    with open(tmp_path / "out" / "result.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    want = reference(0.05, 12, "jacobi")
    assert [float(r["Ctrl.count"]) for r in rows] == list(want[:, 2])
    assert np.allclose([float(r["Plant.y"]) for r in rows], want[:, 0], rtol=0, atol=1e-12)
    assert main(["export-ssp", "sampled.toml", "sampled.ssp"]) == 0
    assert main(["run", "sampled.ssp", "--algorithm", "jacobi", "--out", "from-ssp"]) == 0
    assert (tmp_path / "from-ssp" / "result.csv").read_text() == (tmp_path / "out" / "result.csv").read_text()


# --- what the master refuses, by name, before the first step -------------------------------------
def _edited(src, dst, edit):
    """A copy of the FMU ``src`` whose modelDescription.xml is ``edit(text)``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.namelist():
            data = zin.read(item)
            zout.writestr(item, edit(data.decode()).encode() if item == "modelDescription.xml" else data)
    return dst


CONSTANT = 'intervalVariability="constant"\n        intervalDecimal="0.1"'
ACCEPTED = ("the master runs an FMI 3.0 FMU with one time-based periodic input clock (causality input, "
            "intervalVariability constant, fixed or tunable)")


@pytest.mark.parametrize("edit, message", [
    (lambda md: md.replace(CONSTANT, 'intervalVariability="triggered"'),
     f"C: its clock tick is an input clock with intervalVariability triggered: {ACCEPTED}"),
    (lambda md: md.replace(CONSTANT, 'intervalVariability="changing"'),
     f"C: its clock tick is an input clock with intervalVariability changing: {ACCEPTED}"),
    (lambda md: md.replace(CONSTANT, 'intervalVariability="countdown"'),
     f"C: its clock tick is an input clock with intervalVariability countdown: {ACCEPTED}"),
    (lambda md: md.replace('causality="input" variability="discrete" ' + CONSTANT,
                           'causality="output" variability="discrete" intervalVariability="triggered"'),
     f"C: its clock tick is an output clock (intervalVariability triggered): {ACCEPTED}"),
    (lambda md: md.replace("  </ModelVariables>", '    <Clock name="tock" valueReference="19" causality="input" '
                           'variability="discrete" intervalVariability="constant" intervalDecimal="0.2"/>\n'
                           "  </ModelVariables>"),
     f"C: it has 2 clocks (tick, tock): {ACCEPTED}"),
    (lambda md: md.replace('hasEventMode="true"', 'hasEventMode="false"'),
     "C: it has the clock tick but hasEventMode is false: FMI 3.0 runs an FMU with clocks in event mode "
     "(eventModeUsed true)"),
], ids=["triggered", "changing", "countdown", "output clock", "two clocks", "no event mode"])
def test_a_clock_the_master_does_not_run_is_refused_by_name(fmus, tmp_path, edit, message):
    fmu = _edited(fmus["Sampler3"], tmp_path / "Sampler3.fmu", edit)
    with pytest.raises(ConfigurationError, match=f"^{re.escape(message)}$"):
        Master({"C": fmu}, step=0.1, record=["C.u"])


@pytest.mark.parametrize("variability", ["tunable", "fixed"])
def test_a_tunable_or_fixed_clock_with_an_interval_in_its_model_description_runs_as_a_constant_one(
        fmus, tmp_path, variability):
    """The master sets no parameter after initialisation, so a tunable clock's interval stays that of its
    modelDescription.xml (FMI 3.0 asks a host to read it again only after such a change)."""
    edited = dict(fmus, Sampler3=_edited(fmus["Sampler3"], tmp_path / "Sampler3.fmu", lambda md: md.replace(
        'intervalVariability="constant"', f'intervalVariability="{variability}"')))
    runs = {loop: loop_system(edited, loop, 0.05).run(0.6) for loop in LOOPS}
    identical(runs["python"], runs["native"])
    identical(runs["native"], loop_system(fmus, "native", 0.05).run(0.6))


def test_a_clocked_string_and_the_clock_itself_are_refused_where_the_system_uses_them(fmus, tmp_path):
    fmu = _edited(fmus["Sampler3"], tmp_path / "Sampler3.fmu", lambda md: md.replace(
        "  </ModelVariables>", '    <String name="label" valueReference="18" causality="output" '
        'variability="discrete" clocks="1" initial="exact"><Start value=""/></String>\n  </ModelVariables>'))
    with pytest.raises(ConfigurationError, match=r"^C\.label is a clocked String: the master exchanges clocked "
                                                 r"Float64, Float32, Int8, UInt8, Int16, UInt16, Int32, Enumeration "
                                                 r"and Boolean variables"):
        Master({"C": fmu}, step=0.1, record=["C.label"])
    with pytest.raises(ConfigurationError, match=r"^C\.tick is an FMI 3.0 Clock: a clock is not exchanged; the "
                                                 r"master ticks an FMU's periodic input clock itself"):
        Master({"C": fmus["Sampler3"]}, step=0.1, record=["C.tick"])


FIT = ("the tick instants start + shift + k * interval must be communication points (the interval and the shift "
       "whole multiples of the step), or the step a whole multiple of the interval (and the shift a whole multiple "
       "of the interval)")


def test_a_constant_clock_that_does_not_fit_the_step_is_refused_before_the_run(fmus, tmp_path, capsys):
    message = f"Ctrl: its clock tick ticks every 0.1 s from a shift of 0.0 s, which does not fit the " \
              f"communication step 0.03 s: {FIT}"
    with pytest.raises(ConfigurationError, match=f"^{re.escape(message)}$"):
        loop_system(fmus, "native", 0.03)
    with pytest.raises(ConfigurationError, match=re.escape("does not fit the communication step 0.15 s")):
        loop_system(fmus, "native", 0.15)                               # 1.5 intervals
    assert main(["run", str(fmus["Sampler3"]), "--step-size", "0.03", "--stop-time", "0.3",
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Sampler3: its clock tick ticks every 0.1 s" in err[0] and FIT in err[0]


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("period, delay, shown", [(0.25, 0.0, "ticks every 0.25 s from a shift of 0.0 s"),
                                                  (0.1, 0.05, "ticks every 0.1 s from a shift of 0.05 s")])
def test_a_fixed_clock_that_does_not_fit_the_step_is_refused_after_initialisation(fmus, loop, period, delay, shown):
    m = loop_system(fmus, loop, 0.1, sampler="Sampler3Fixed", **{"Ctrl.period": period, "Ctrl.delay": delay})
    with pytest.raises(ConfigurationError, match=re.escape(f"Ctrl: its clock tick {shown}, which does not fit the "
                                                           f"communication step 0.1 s: {FIT}")):
        m.run(1.0)
