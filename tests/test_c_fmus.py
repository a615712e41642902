"""The C test FMUs of tests/c_fmus: valid FMI 2.0 co-simulation FMUs that give the expected numbers.

Each is built with the C compiler, validated by fmpy, run to its DefaultExperiment's stop time by
``fmpy.simulate_fmu`` (output interval = its step) and compared with its equations; a few calls
through fmpy's FMU2Slave check what ``simulate_fmu`` does not reach (String values, initialisation
mode, which variables a host may set when, the messages of refused calls).
"""

from __future__ import annotations

import ctypes
import math
import re
import shutil
import subprocess
import tempfile
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2Discard, fmi2Error, fmi2LastSuccessfulTime, fmi2Terminated
from fmpy.validation import validate_fmu

from tests.c_fmus import C_FMUS, build_c_fmu
from tests.fmu_probe import host_callbacks

#: every function of the FMI 2.0 common and co-simulation API
FMI2_CS_FUNCTIONS = {
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
    "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
    "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
    "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus"}

_CALLBACKS = []          # host callbacks stay alive as long as the process: fmpy's logger proxy points at them


@pytest.fixture(scope="module")
def c_fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("c_fmus")
    return {name: build_c_fmu(name, out) for name in C_FMUS}


class Instance:
    """One instance of an FMU through fmpy's FMU2Slave, its log messages in ``log`` ([status, text])."""

    def __init__(self, path, logging_on=True):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="c_fmu_test_"))
        self.var = {v.name: v for v in self.md.modelVariables}
        self.log: list = []
        _CALLBACKS.append(host_callbacks(self.log))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="test")
        self.fmu.instantiate(callbacks=_CALLBACKS[-1], loggingOn=logging_on)

    def _type(self, name):
        t = self.var[name].type
        return "Integer" if t == "Enumeration" else t

    def set(self, name, value):
        getattr(self.fmu, "set" + self._type(name))([self.var[name].valueReference], [value])

    def get(self, name):
        value = getattr(self.fmu, "get" + self._type(name))([self.var[name].valueReference])[0]
        return value.decode() if isinstance(value, bytes) else value

    def initialise(self, phase=2):
        """Phase 0: leave it instantiated, 1: into initialisation mode, 2: out of it (start time 0)."""
        if phase >= 1:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        if phase >= 2:
            self.fmu.exitInitializationMode()

    def status_of(self, call, *args) -> int:
        """The status of ``call`` (0 = fmi2OK): fmpy raises for a status above fmi2Warning."""
        try:
            call(*args)
            return 0
        except FMICallException as exc:
            return exc.status

    def close(self):
        self.fmu.fmi2FreeInstance(self.fmu.component)   # the library stays loaded for later instances
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _simulate(path, **kwargs):
    """fmpy.simulate_fmu to the DefaultExperiment's stop time, sampled at its step."""
    step = float(read_model_description(str(path)).defaultExperiment.stepSize)
    return simulate_fmu(str(path), output_interval=step, **kwargs), step


# --- every model: a valid FMU with the whole API ---------------------------------------------
@pytest.mark.parametrize("name", C_FMUS)
def test_each_c_fmu_is_a_valid_fmi2_cosimulation_fmu_with_the_whole_api(c_fmus, name, tmp_path):
    path = c_fmus[name]
    assert path.name == f"{name}.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == "2.0" and md.coSimulation.modelIdentifier == name and md.modelExchange is None
    assert md.defaultExperiment.stopTime is not None and md.defaultExperiment.stepSize is not None
    for v in md.modelVariables:
        if v.type == "Real":
            assert v.unit is not None, v.name                   # units on every Real
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        assert {"modelDescription.xml", f"binaries/linux64/{name}.so", "sources/slave.c", "sources/slave.h"} <= names
        library = z.extract(f"binaries/linux64/{name}.so", tmp_path)
    exported = subprocess.run(["nm", "-D", "--defined-only", library], capture_output=True, text=True, check=True)
    symbols = {line.split()[-1] for line in exported.stdout.splitlines() if " T " in line}
    assert symbols == FMI2_CS_FUNCTIONS                         # all of them, and nothing else
    lib = ctypes.CDLL(library)
    lib.fmi2GetVersion.restype = lib.fmi2GetTypesPlatform.restype = ctypes.c_char_p
    assert (lib.fmi2GetVersion(), lib.fmi2GetTypesPlatform()) == (b"2.0", b"default")


def _a_value(v):
    return {"Real": 0.25, "Integer": 2, "Enumeration": 2, "Boolean": True, "String": "s"}[v.type]


def test_build_c_fmu_skips_without_a_c_compiler_and_names_the_models_it_has(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    with pytest.raises(pytest.skip.Exception, match=r"no C compiler \(\$CC, gcc or cc\) on PATH"):
        build_c_fmu("Counter", tmp_path)
    with pytest.raises(ValueError, match="unknown C FMU 'Count': the C FMUs are Counter, TypesPassThrough, "
                                         "IntegerSource, Feedthrough, BouncingBall"):
        build_c_fmu("Count", tmp_path)


#: FMI 2.0, section 4.2.4: what a host may set in each state (how far to go, the rule, the FMU's words)
SETTABLE = [
    (0, lambda v: v.causality in ("parameter", "input") or v.initial in ("exact", "approx"),
     "before initialisation a host may set variables with initial exact or approx"),
    (1, lambda v: v.causality in ("parameter", "input") or v.initial == "exact",
     "in initialisation mode a host may set inputs and variables with initial exact"),
    (2, lambda v: v.causality == "input" or (v.causality == "parameter" and v.variability == "tunable"),
     "between steps a host may set inputs and tunable parameters"),
]


@pytest.mark.parametrize("name", C_FMUS)
@pytest.mark.parametrize("phase, settable, rule", SETTABLE, ids=["instantiated", "initialisation", "step"])
def test_each_c_fmu_lets_a_host_set_what_fmi2_allows_and_refuses_the_rest_by_name(c_fmus, name, phase, settable,
                                                                                   rule):
    """A refused set is fmi2Error with the variable's name, causality and variability (so the C tables
    and the modelDescription.xml agree); fmi2Reset makes the instance usable again."""
    with Instance(c_fmus[name]) as s:
        for v in s.md.modelVariables:
            s.fmu.reset()
            s.initialise(phase)
            if phase:
                s.get(v.name)                                    # every variable can be read once initialising
            s.log.clear()
            status = s.status_of(s.set, v.name, _a_value(v))
            if settable(v):
                assert status == 0, (v.name, s.log)
            else:
                assert status == fmi2Error, v.name
                assert f"{v.name} (causality {v.causality}, variability {v.variability})" in s.log[-1][1]
                assert rule in s.log[-1][1]


# --- Counter ---------------------------------------------------------------------------------
def test_counter_in_fmpy_counts_seconds_and_ends_the_simulation_at_t_end(c_fmus):
    r, h = _simulate(c_fmus["Counter"])
    # fmpy 0.3.32 stops at the fmi2Discard with fmi2Terminated and records the last successful time
    assert len(r) == 91 and r["time"][-1] == pytest.approx(9.0, abs=1e-12)
    np.testing.assert_allclose(r["time"], np.arange(91) * h, atol=1e-12)
    assert r["count"].dtype.kind == "i"
    np.testing.assert_array_equal(r["count"], np.floor(np.arange(91) / 10 + 1e-9).astype(int))
    assert r["count"][-1] == 9
    again, _ = _simulate(c_fmus["Counter"], start_values={"start_count": 5, "period": 0.5, "t_end": 3.0})
    assert again["time"][-1] == pytest.approx(3.0, abs=1e-12) and len(again) == 31
    np.testing.assert_array_equal(again["count"], 5 + np.floor(np.arange(31) / 5 + 1e-9).astype(int))


def test_counter_stops_at_t_end_inside_a_step_with_discard_terminated_and_a_message(c_fmus):
    with Instance(c_fmus["Counter"]) as s:
        s.initialise()
        assert s.get("count") == 0
        for k in range(89):
            s.fmu.doStep(k * 0.1, 0.1)
        assert s.fmu.getBooleanStatus(fmi2Terminated) is False
        s.fmu.doStep(8.9, 0.05)
        assert s.get("count") == 8
        assert s.status_of(s.fmu.doStep, 8.95, 0.1) == fmi2Discard      # the step goes past t_end = 9 s
        assert s.fmu.getBooleanStatus(fmi2Terminated) is True
        assert s.fmu.getRealStatus(fmi2LastSuccessfulTime) == 9.0
        assert s.get("count") == 9                                        # its value at t_end
        assert s.log[-1] == ["discard", "terminated at t = 9 s: the simulation ends here (fmi2Terminated)"]
        assert s.status_of(s.fmu.doStep, 9.0, 0.1) == fmi2Error
        assert "ended the simulation at t = 9 s" in s.log[-1][1]
        assert s.fmu.terminate() == 0


def test_counter_refuses_a_period_that_is_not_positive(c_fmus):
    with Instance(c_fmus["Counter"]) as s:
        s.initialise(1)
        s.set("period", 0.0)
        assert s.status_of(s.fmu.exitInitializationMode) == fmi2Error
        assert s.log[-1] == ["error", "period = 0 s is out of range: must be > 0"]


# --- TypesPassThrough ------------------------------------------------------------------------
PASS_START = {"gain": 3.0, "offset": 1.0, "int_offset": 10, "invert": True, "prefix": "p-", "x_exact": 5.0,
              "e": 0.5}


def test_types_pass_through_in_fmpy_passes_every_type_with_its_parameters(c_fmus):
    t = np.arange(11) * 0.1
    signals = np.zeros(11, dtype=[("time", float), ("real_in", float), ("int_in", np.int32),
                                  ("enum_in", np.int32), ("bool_in", np.bool_)])
    signals["time"], signals["real_in"] = t, 4.0 * t - 2.0
    signals["int_in"], signals["enum_in"], signals["bool_in"] = np.arange(11) - 5, 1 + np.arange(11) % 3, \
        np.arange(11) % 2 == 0
    r, h = _simulate(c_fmus["TypesPassThrough"], start_values=PASS_START, input=signals)
    assert len(r) == 11
    assert set(r.dtype.names) == {"time", "real_out", "x_exact", "int_out", "enum_out", "bool_out"}  # fmpy records no String
    # the row at t_k holds the outputs from the inputs held over the step before it; at t = 0 from those set then
    held = np.concatenate([[0], np.arange(10)])
    np.testing.assert_allclose(r["real_out"], 3.0 * signals["real_in"][held] + 1.0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(r["int_out"], signals["int_in"][held] + 10)
    np.testing.assert_array_equal(r["enum_out"], signals["enum_in"][held])
    np.testing.assert_array_equal(r["bool_out"], ~signals["bool_in"][held])
    # x_exact starts at the start value the host set (initial exact) and integrates e real_in
    x = 5.0 + 0.5 * h * np.concatenate([[0.0], np.cumsum(signals["real_in"][:-1])])
    np.testing.assert_allclose(r["x_exact"], x, rtol=0, atol=1e-12)


def test_types_pass_through_leaves_declared_ranges_to_the_host(c_fmus):
    """e = 0.3 (declared min 0.5) and real_in = 20 V (declared max 10 V) run: the range check is the host's."""
    md = read_model_description(str(c_fmus["TypesPassThrough"]))
    declared = {v.name: (v.min, v.max) for v in md.modelVariables if v.name in ("e", "real_in")}
    assert declared == {"e": ("0.5", "2.0"), "real_in": ("-10.0", "10.0")}
    r, h = _simulate(c_fmus["TypesPassThrough"], start_values={"e": 0.3, "real_in": 20.0})
    np.testing.assert_allclose(r["x_exact"], 0.3 * 20.0 * r["time"], rtol=1e-12, atol=1e-12)


def test_types_pass_through_strings_tunable_gain_and_initialisation_mode(c_fmus):
    with Instance(c_fmus["TypesPassThrough"]) as s:
        s.fmu.setupExperiment(startTime=0.0)
        for k, v in PASS_START.items():
            s.set(k, v)
        s.fmu.enterInitializationMode()
        s.set("string_in", "abc")
        s.set("real_in", 2.0)
        s.set("enum_in", 3)
        # in initialisation mode the outputs follow the inputs set so far
        assert (s.get("string_out"), s.get("real_out"), s.get("enum_out"), s.get("int_out")) == ("p-abc", 7.0, 3, 10)
        s.set("int_in", 1)
        assert s.get("int_out") == 11
        s.fmu.exitInitializationMode()
        assert (s.get("string_out"), s.get("real_out"), s.get("x_exact"), s.get("bool_out")) == ("p-abc", 7.0, 5.0, True)
        s.set("string_in", "xyz")
        s.set("gain", -1.0)                                      # tunable: between steps
        assert s.get("string_out") == "p-abc"                    # outputs change in doStep only
        s.fmu.doStep(0.0, 0.1)
        assert (s.get("string_out"), s.get("real_out")) == ("p-xyz", -1.0)
        assert s.get("x_exact") == pytest.approx(5.0 + 0.5 * 2.0 * 0.1, abs=1e-15)
        s.set("enum_in", 4)
        assert s.status_of(s.fmu.doStep, 0.1, 0.1) == fmi2Error
        assert s.log[-1] == ["error", "enum_in = 4 is not an item of Mode (off = 1, slow = 2, fast = 3)"]


# --- IntegerSource ---------------------------------------------------------------------------
def test_integer_source_has_only_integer_outputs_floor_of_half_seconds(c_fmus):
    md = read_model_description(str(c_fmus["IntegerSource"]))
    assert {(v.name, v.type, v.causality) for v in md.modelVariables} == {("i1", "Integer", "output"),
                                                                          ("i2", "Integer", "output")}
    r, h = _simulate(c_fmus["IntegerSource"])
    assert len(r) == 31 and r["time"][-1] == pytest.approx(3.0, abs=1e-12)
    i1 = np.floor(np.arange(31) / 5 + 1e-9).astype(int)
    np.testing.assert_array_equal(r["i1"], i1)
    np.testing.assert_array_equal(r["i2"], 2 * i1)
    assert (r["i1"][-1], r["i2"][-1]) == (6, 12)


# --- Feedthrough -----------------------------------------------------------------------------
def test_feedthrough_in_fmpy_is_k_u_plus_b_of_the_input_held_over_each_step(c_fmus):
    t = np.arange(11) * 0.1
    signals = np.array(list(zip(t, np.sin(3 * t) + 1.0)), dtype=[("time", float), ("u", float)])
    r, h = _simulate(c_fmus["Feedthrough"], start_values={"k": 2.0, "b": -0.5}, input=signals)
    held = np.concatenate([[0], np.arange(10)])
    assert r["y"][0] == 2.0 * 1.0 - 0.5                          # t = 0: from the input set in initialisation mode
    np.testing.assert_allclose(r["y"], 2.0 * signals["u"][held] - 0.5, rtol=0, atol=1e-12)


def test_two_feedthroughs_in_a_loop_reach_the_fixed_point_in_initialisation_mode(c_fmus):
    """u1 = y2, u2 = y1 with k = 0.5, b = 1: y1 = 0.5 y2 + 1, y2 = 0.5 y1 + 1, so y1 = y2 = 2."""
    with Instance(c_fmus["Feedthrough"]) as a, Instance(c_fmus["Feedthrough"]) as b:
        for s in (a, b):
            s.fmu.setupExperiment(startTime=0.0)
            s.set("k", 0.5)
            s.set("b", 1.0)
            s.fmu.enterInitializationMode()
        for _ in range(60):                                       # Gauss-Seidel: the error halves per pass
            a.set("u", b.get("y"))
            b.set("u", a.get("y"))
        assert a.get("y") == pytest.approx(2.0, abs=1e-12) and b.get("y") == pytest.approx(2.0, abs=1e-12)
        a.fmu.exitInitializationMode()
        b.fmu.exitInitializationMode()
        assert a.get("y") == pytest.approx(2.0, abs=1e-12)
        a.set("u", 10.0)
        assert a.get("y") == pytest.approx(2.0, abs=1e-12)          # after initialisation: changes in doStep only
        a.fmu.doStep(0.0, 0.1)
        assert a.get("y") == 6.0


def test_feedthrough_refuses_calls_out_of_order_and_bad_values_with_messages(c_fmus):
    with Instance(c_fmus["Feedthrough"]) as s:
        assert s.status_of(s.fmu.getReal, [1]) == fmi2Error
        assert s.log[-1] == ["error", "fmi2GetReal is not allowed in state instantiated (FMI 2.0, section 4.2.4)"]
        s.fmu.reset()
        assert s.status_of(s.fmu.doStep, 0.0, 0.1) == fmi2Error
        assert s.log[-1] == ["error", "fmi2DoStep is not allowed in state instantiated (FMI 2.0, section 4.2.4)"]
        s.fmu.reset()
        assert s.status_of(s.fmu.setReal, [7], [1.0]) == fmi2Error
        assert s.log[-1] == ["error", "fmi2SetReal: Feedthrough has no Real variable with value reference 7"]
        s.fmu.reset()
        assert s.status_of(s.fmu.setReal, [0], [math.nan]) == fmi2Error
        assert s.log[-1] == ["error", "fmi2SetReal: u = nan is not a finite number"]
        s.fmu.reset()
        s.initialise()
        assert s.status_of(s.fmu.doStep, 0.5, 0.1) == fmi2Error
        assert s.log[-1] == ["error", "fmi2DoStep at t = 0.5 s, but the FMU is at t = 0 s (the end of its last step)"]
        assert s.status_of(s.fmu.getFMUstate) == fmi2Error
        assert s.log[-1] == ["error", 'fmi2GetFMUstate is not supported by Feedthrough (its modelDescription.xml: '
                                      'canGetAndSetFMUstate="false")']
        assert s.get("y") == 0.0                                   # after fmi2Error the getters still answer


# --- BouncingBall ----------------------------------------------------------------------------
def ball(t: float, h0=1.0, e=0.7, g=9.81, v_min=1e-3):
    """Height [m], speed [m/s] and bounces of the ball at time t [s], from its bounce times."""
    t_k, w, k = math.sqrt(2 * h0 / g), e * math.sqrt(2 * g * h0), 0
    if t < t_k:
        return h0 - g * t * t / 2, -g * t, 0
    while True:                                    # bounce k + 1 at t_k, rebound speed w
        k += 1
        if w < v_min:
            return 0.0, 0.0, k
        if t < t_k + 2 * w / g:
            tau = t - t_k
            return w * tau - g * tau * tau / 2, w - g * tau, k
        t_k, w = t_k + 2 * w / g, w * e


def test_bouncing_ball_in_fmpy_follows_its_bounces_and_loses_energy_e_squared_per_bounce(c_fmus):
    r, h = _simulate(c_fmus["BouncingBall"])
    assert len(r) == 301 and r["time"][-1] == pytest.approx(3.0, abs=1e-12)
    ref = np.array([ball(t) for t in r["time"]])
    # the flight between bounces is integrated in closed form: exact to rounding
    np.testing.assert_allclose(r["h"], ref[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r["v"], ref[:, 1], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(r["bounces"], ref[:, 2].astype(int))
    assert r["bounces"][-1] == 24 and r["h"][-1] == 0.0 and r["v"][-1] == 0.0   # at rest before 3 s
    # energy per unit mass: g h0 e^(2k) after k bounces
    moving = r["v"] != 0.0
    energy = 9.81 * r["h"] + r["v"] ** 2 / 2
    np.testing.assert_allclose(energy[moving], 9.81 * 0.7 ** (2 * r["bounces"][moving]), rtol=1e-9)
    assert np.all(r["h"] >= 0.0)
    again, _ = _simulate(c_fmus["BouncingBall"], start_values={"h0": 2.0, "e": 0.5})
    ref = np.array([ball(t, h0=2.0, e=0.5) for t in again["time"]])
    np.testing.assert_allclose(again["h"], ref[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(again["bounces"], ref[:, 2].astype(int))


def test_bouncing_ball_logs_each_bounce_and_refuses_a_restitution_above_one(c_fmus):
    with Instance(c_fmus["BouncingBall"]) as s:
        s.initialise()
        s.fmu.doStep(0.0, 0.5)                                    # the first bounce is at sqrt(2 / 9.81) s
        assert len(s.log) == 1 and s.log[0][0] == "ok"
        when, speed = re.fullmatch(r"bounce 1 at t = (\S+) s, rebound speed (\S+) m/s", s.log[0][1]).groups()
        assert float(when) == pytest.approx(math.sqrt(2 / 9.81), rel=1e-14)
        assert float(speed) == pytest.approx(0.7 * math.sqrt(2 * 9.81), rel=1e-5)
    with Instance(c_fmus["BouncingBall"]) as s:
        s.initialise(1)
        s.set("e", 1.5)
        assert s.status_of(s.fmu.exitInitializationMode) == fmi2Error
        assert s.log[-1] == ["error", "e = 1.5 is out of range: must be in [0, 1]"]
