"""The FMI 3.0 C test FMUs of tests/c_fmus3: valid FMI 3.0 co-simulation FMUs that give the expected numbers.

Each is built with the C compiler, validated by fmpy, run by ``fmpy.simulate_fmu`` (output interval =
its step) and compared with its equations; calls through fmpy's FMU3Slave check what
``simulate_fmu`` does not reach: String values, initialisation mode, tunable and fixed parameters,
early return, FMU states, and the fmi3Error and message of every call out of order.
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
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave, fmi3Error, fmi3FMUState
from fmpy.validation import validate_fmu

from tests.c_fmus import fmi2_headers
from tests.c_fmus3 import C_FMUS3, build_c_fmu3
from tests.test_c_fmus import Instance as FmiInstance
from tests.test_c_fmus import _simulate

NAMES = ("ok", "warning", "discard", "error", "fatal")


def fmi3_functions() -> set[str]:
    """Every function fmpy's fmi3Functions.h declares (fmpy's FMU3Slave loads all of them)."""
    header = (fmi2_headers() / "fmi3Functions.h").read_text()
    return set(re.findall(r"^#define (fmi3\w+)\s+fmi3FullName", header, re.M))


@pytest.fixture(scope="module")
def fmus3(tmp_path_factory):
    out = tmp_path_factory.mktemp("c_fmus3")
    return {name: build_c_fmu3(name, out) for name in C_FMUS3}


class Instance(FmiInstance):
    """One instance of an FMI 3.0 FMU through fmpy's FMU3Slave, its log messages in ``log`` ([status, text])."""

    def __init__(self, path, logging_on=True, early_return=False):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="c_fmu3_test_"))
        self.var = {v.name: v for v in self.md.modelVariables}
        self.log: list = []
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="test")
        self.fmu.instantiate(loggingOn=logging_on, earlyReturnAllowed=early_return, logMessage=self._logger)

    def _logger(self, env, status, category, message):
        self.log.append([NAMES[status], message.decode()])

    def _type(self, name):
        t = self.var[name].type
        return "Int64" if t == "Enumeration" else t

    def initialise(self, phase=2, start_time=0.0):
        """Phase 0: leave it instantiated, 1: into initialisation mode, 2: out of it."""
        if phase >= 1:
            self.fmu.enterInitializationMode(startTime=start_time)
        if phase >= 2:
            self.fmu.exitInitializationMode()

    def close(self):
        self.fmu.fmi3FreeInstance(self.fmu.component)   # the library stays loaded for later instances
        shutil.rmtree(self.dir, ignore_errors=True)


# --- every model: a valid FMI 3.0 FMU with the whole API ---------------------------------------
@pytest.mark.parametrize("name", C_FMUS3)
def test_each_c_fmu3_is_a_valid_fmi3_cosimulation_fmu_with_the_whole_api(fmus3, name, tmp_path):
    path = fmus3[name]
    assert path.name == f"{name}.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == "3.0" and md.coSimulation.modelIdentifier == name and md.modelExchange is None
    assert re.fullmatch(r"\{[0-9a-f-]{36}\}", md.guid)                  # fmpy reads the instantiationToken as guid
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    for v in md.modelVariables:
        if v.type == "Float64":
            assert v.unit is not None, v.name                            # units on every Float64
    with zipfile.ZipFile(path) as z:
        assert set(z.namelist()) == {"modelDescription.xml", f"binaries/x86_64-linux/{name}.so"}
        library = z.extract(f"binaries/x86_64-linux/{name}.so", tmp_path)
    exported = subprocess.run(["nm", "-D", "--defined-only", library], capture_output=True, text=True, check=True)
    symbols = {line.split()[-1] for line in exported.stdout.splitlines() if " T " in line}
    assert len(fmi3_functions()) == 75 and symbols == fmi3_functions()  # all of them, and nothing else
    with Instance(path) as s:
        assert s.fmu.getVersion() == "3.0"


def test_build_c_fmu3_names_the_models_it_has(tmp_path):
    with pytest.raises(ValueError, match="unknown FMI 3.0 C FMU 'Lag': the FMI 3.0 C FMUs are Lag3, Types3, "
                                         "Counter3"):
        build_c_fmu3("Lag", tmp_path)


#: FMI 3.0: what a host may set in each state (how far to go, the rule, the FMU's words)
SETTABLE = [
    (0, lambda v: v.causality in ("parameter", "input") or v.initial in ("exact", "approx"),
     "before initialisation a host may set variables with initial exact or approx"),
    (1, lambda v: v.causality in ("parameter", "input") or v.initial == "exact",
     "in initialisation mode a host may set inputs and variables with initial exact"),
    (2, lambda v: v.causality == "input" or (v.causality == "parameter" and v.variability == "tunable"),
     "in step mode a host may set inputs and tunable parameters"),
]
A_VALUE = {"Float64": 0.25, "Int32": 2, "Enumeration": 2, "Boolean": True, "String": "s"}


@pytest.mark.parametrize("name", C_FMUS3)
@pytest.mark.parametrize("phase, settable, rule", SETTABLE, ids=["instantiated", "initialisation", "step"])
def test_each_c_fmu3_lets_a_host_set_what_fmi3_allows_and_refuses_the_rest_by_name(fmus3, name, phase, settable,
                                                                                    rule):
    """A refused set is fmi3Error with the variable's name, causality and variability (so the C table and
    the modelDescription.xml agree); fmi3Reset makes the instance usable again."""
    with Instance(fmus3[name]) as s:
        for v in s.md.modelVariables:
            s.fmu.reset()
            s.initialise(phase)
            if phase:
                s.get(v.name)                                    # every variable can be read once initialising
            s.log.clear()
            status = s.status_of(s.set, v.name, A_VALUE[v.type])
            if v.causality != "independent" and settable(v):
                assert status == 0, (v.name, s.log)
            else:
                assert status == fmi3Error, v.name
                assert s.log[-1][1] == (f"fmi3Set{s._type(v.name)}: {v.name} (causality {v.causality}, variability "
                                        f"{v.variability}) cannot be set in state "
                                        f"{['instantiated', 'initialization mode', 'step mode'][phase]}: {rule}")


# --- Lag3 ------------------------------------------------------------------------------------
def test_lag3_in_fmpy_follows_its_closed_form(fmus3):
    """Constant u: y(t) = k u + (y0 - k u) exp(-t / tau), exact per step, so to rounding."""
    r, h = _simulate(fmus3["Lag3"], start_values={"u": 2.0, "k": 0.5, "tau": 0.2, "y0": 3.0})
    assert len(r) == 101 and r.dtype.names == ("time", "y")
    np.testing.assert_allclose(r["time"], np.arange(101) * h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["y"], 1.0 + 2.0 * np.exp(-r["time"] / 0.2), rtol=0, atol=1e-12)


def test_lag3_takes_a_new_gain_between_steps_and_refuses_a_new_time_constant(fmus3):
    with Instance(fmus3["Lag3"]) as s:
        s.set("y0", 1.0)
        s.initialise(1)
        assert s.get("y") == 1.0                                  # in initialisation mode y follows y0
        s.set("tau", 0.5)
        s.fmu.exitInitializationMode()
        s.set("u", 2.0)
        for k in range(10):                                       # k = 1 m/V for 0.5 s: y goes to 2 m ...
            s.fmu.doStep(k * 0.05, 0.05)
        y_half = 2.0 + (1.0 - 2.0) * math.exp(-1.0)
        assert s.get("y") == pytest.approx(y_half, abs=1e-15)
        s.set("k", 3.0)                                           # ... then 3 m/V: to 6 m
        for k in range(10, 20):
            s.fmu.doStep(k * 0.05, 0.05)
        assert s.get("y") == pytest.approx(6.0 + (y_half - 6.0) * math.exp(-1.0), abs=1e-14)
        assert s.get("time") == pytest.approx(1.0, abs=1e-15)
        assert s.status_of(s.set, "tau", 1.0) == fmi3Error
        assert s.log[-1] == ["error", "fmi3SetFloat64: tau (causality parameter, variability fixed) cannot be set in "
                                      "state step mode: in step mode a host may set inputs and tunable parameters"]
    with Instance(fmus3["Lag3"]) as s:
        s.initialise(1)
        s.set("tau", 0.0)
        assert s.status_of(s.fmu.exitInitializationMode) == fmi3Error
        assert s.log[-1] == ["error", "tau = 0 s is out of range: must be > 0"]


# --- Types3 ----------------------------------------------------------------------------------
def test_types3_in_fmpy_passes_every_type_but_string(fmus3):
    t = np.arange(11) * 0.1
    signals = np.zeros(11, dtype=[("time", float), ("float_in", float), ("int_in", np.int32),
                                  ("enum_in", np.int64), ("bool_in", np.bool_)])
    signals["time"], signals["float_in"] = t, 4.0 * t - 2.0
    signals["int_in"], signals["enum_in"] = np.arange(11) - 5, 1 + np.arange(11) % 3
    signals["bool_in"] = np.arange(11) % 2 == 0
    r, h = _simulate(fmus3["Types3"], start_values={"gain": 3.0, "int_offset": 10}, input=signals)
    assert len(r) == 11
    assert set(r.dtype.names) == {"time", "float_out", "int_out", "enum_out", "bool_out"}   # fmpy records no String
    assert (r["int_out"].dtype, r["enum_out"].dtype, r["bool_out"].dtype) == (np.int32, np.int64, np.bool_)
    # the row at t_k holds the outputs from the inputs held over the step before it; at t = 0 from those set then
    held = np.concatenate([[0], np.arange(10)])
    np.testing.assert_allclose(r["float_out"], 3.0 * signals["float_in"][held], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(r["int_out"], signals["int_in"][held] + 10)
    np.testing.assert_array_equal(r["enum_out"], signals["enum_in"][held])
    np.testing.assert_array_equal(r["bool_out"], ~signals["bool_in"][held])


def test_types3_strings_and_initialisation_mode_through_fmu3slave(fmus3):
    with Instance(fmus3["Types3"]) as s:
        s.set("prefix", "p-")
        s.set("int_offset", 10)
        s.initialise(1)
        s.set("string_in", "abc")
        s.set("float_in", 2.0)
        s.set("enum_in", 3)
        s.set("bool_in", True)
        # in initialisation mode the outputs follow the inputs set so far
        assert (s.get("string_out"), s.get("float_out"), s.get("enum_out"), s.get("int_out"), s.get("bool_out")) == \
            ("p-abc", 2.0, 3, 10, False)
        s.fmu.exitInitializationMode()
        s.set("string_in", "xyz")
        s.set("gain", -1.0)                                       # tunable: between steps
        assert s.get("string_out") == "p-abc"                     # outputs change in fmi3DoStep only
        s.fmu.doStep(0.0, 0.1)
        assert (s.get("string_out"), s.get("float_out")) == ("p-xyz", -2.0)
        s.set("enum_in", 4)
        assert s.status_of(s.fmu.doStep, 0.1, 0.1) == fmi3Error
        assert s.log[-1] == ["error", "enum_in = 4 is not an item of Mode (off = 1, slow = 2, fast = 3)"]


# --- Counter3 --------------------------------------------------------------------------------
def test_counter3_in_fmpy_counts_seconds_and_ends_the_simulation_at_t_end(fmus3):
    r, h = _simulate(fmus3["Counter3"])
    # fmpy 0.3.32 stops at the step that returns terminateSimulation = true: t_end = 9 s, not stopTime 10 s
    assert len(r) == 91 and r["time"][-1] == pytest.approx(9.0, abs=1e-12)
    assert r["count"].dtype == np.int32
    np.testing.assert_array_equal(r["count"], np.floor(np.arange(91) / 10 + 1e-9).astype(int))
    again, _ = _simulate(fmus3["Counter3"], start_values={"start_count": 5, "period": 0.5, "t_end": 3.0})
    assert len(again) == 31 and again["time"][-1] == pytest.approx(3.0, abs=1e-12)
    np.testing.assert_array_equal(again["count"], 5 + np.floor(np.arange(31) / 5 + 1e-9).astype(int))


@pytest.mark.parametrize("early_return", [False, True])
def test_counter3_ends_inside_a_step_with_terminate_simulation_and_last_successful_time(fmus3, early_return):
    with Instance(fmus3["Counter3"], early_return=early_return) as s:
        s.initialise(start_time=1.0)
        for k in range(79):
            assert s.fmu.doStep(1.0 + k * 0.1, 0.1) == (False, False, False, pytest.approx(1.1 + k * 0.1, abs=1e-12))
        assert s.get("count") == 7
        # (eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime): t_end = 9 s inside the step
        assert s.fmu.doStep(8.9, 0.3) == (False, True, early_return, 9.0)
        assert s.get("count") == 8 and s.get("time") == 9.0           # its values at t_end
        assert s.log == [["ok", "terminated at t = 9 s: the simulation ends here (terminateSimulation)"]]
        assert s.status_of(s.fmu.doStep, 9.0, 0.1) == fmi3Error
        assert s.log[-1] == ["error", "fmi3DoStep at t = 9 s: Counter3 ended the simulation at t = 9 s "
                                      "(terminateSimulation); call fmi3Terminate"]


# --- calls out of order and bad arguments ------------------------------------------------------
ALLOWED = {
    "instantiated": "the setters, fmi3EnterInitializationMode, fmi3Reset and the FMU state functions",
    "step mode": "the getters and setters, fmi3DoStep, fmi3Terminate, fmi3Reset and the FMU state functions",
    "terminated": "the getters, fmi3Reset, fmi3FreeInstance and the FMU state functions",
    "terminated after an fmi3Error": "the getters, fmi3SetFMUState, fmi3Reset and fmi3FreeInstance"}


def _out_of_order(function, state):
    return ["error", f"{function} is not allowed in state {state} (FMI 3.0 co-simulation; allowed there: "
                     f"{ALLOWED[state]})"]


def test_calls_out_of_order_get_fmi3_error_and_a_message_and_leave_the_instance_terminated(fmus3):
    with Instance(fmus3["Lag3"]) as s:
        for call, args, function in [(s.fmu.getFloat64, ([2],), "fmi3GetFloat64"),
                                     (s.fmu.doStep, (0.0, 0.1), "fmi3DoStep"),
                                     (s.fmu.exitInitializationMode, (), "fmi3ExitInitializationMode"),
                                     (s.fmu.terminate, (), "fmi3Terminate")]:
            s.fmu.reset()
            assert s.status_of(call, *args) == fmi3Error
            assert s.log[-1] == _out_of_order(function, "instantiated")
        s.fmu.reset()
        s.initialise()
        assert s.status_of(s.fmu.enterInitializationMode) == fmi3Error
        assert s.log[-1] == _out_of_order("fmi3EnterInitializationMode", "step mode")
        # after an fmi3Error the instance is terminated: the getters answer, a step does not
        assert s.get("y") == 0.0
        assert s.status_of(s.fmu.doStep, 0.0, 0.1) == fmi3Error
        assert s.log[-1] == _out_of_order("fmi3DoStep", "terminated after an fmi3Error")
        assert s.status_of(s.fmu.terminate) == fmi3Error
        s.fmu.reset()
        s.initialise()
        s.fmu.doStep(0.0, 0.1)
        assert s.fmu.terminate() == 0
        assert s.status_of(s.fmu.doStep, 0.1, 0.1) == fmi3Error
        assert s.log[-1] == _out_of_order("fmi3DoStep", "terminated")


@pytest.mark.parametrize("call, message", [
    (lambda f: f.setFloat64([2], [1.0]), "fmi3SetFloat64: y (causality output, variability continuous) cannot be set "
                                         "in state step mode: in step mode a host may set inputs and tunable parameters"),
    (lambda f: f.setFloat64([9], [1.0]), "fmi3SetFloat64: Lag3 has no variable with value reference 9"),
    (lambda f: f.getInt32([2]), "fmi3GetInt32: value reference 2 is y, a Float64 variable (use fmi3GetFloat64 or "
                                "fmi3SetFloat64), not Int32"),
    (lambda f: f.getFloat32([2]), "fmi3GetFloat32: value reference 2 is y, a Float64 variable (use fmi3GetFloat64 "
                                  "or fmi3SetFloat64), not Float32"),
    (lambda f: f.getFloat64([2], nValues=2), "fmi3GetFloat64 with 1 value references and nValues = 2: Lag3 has "
                                             "scalar variables only, one value each"),
    (lambda f: f.setFloat64([1], [math.inf]), "fmi3SetFloat64: u = inf is not a finite number"),
    (lambda f: f.doStep(0.5, 0.1), "fmi3DoStep at t = 0.5 s, but the FMU is at t = 0 s (the end of its last step)"),
    (lambda f: f.doStep(0.0, 0.0), "fmi3DoStep: communication step 0 s: must be finite and > 0"),
    (lambda f: f.enterEventMode(), 'fmi3EnterEventMode is not supported by Lag3 (its modelDescription.xml: '
                                   'hasEventMode="false")'),
    (lambda f: f.getOutputDerivatives([2], [1]), 'fmi3GetOutputDerivatives is not supported by Lag3 (its '
                                                 'modelDescription.xml: maxOutputDerivativeOrder="0")'),
], ids=["output", "unknown-vr", "other-type", "type-none-has", "n-values", "infinite", "wrong-time", "zero-step",
        "event-mode", "output-derivatives"])
def test_bad_calls_in_step_mode_get_fmi3_error_and_a_message(fmus3, call, message):
    with Instance(fmus3["Lag3"]) as s:
        s.initialise()
        try:
            call(s.fmu)
            status = 0
        except FMICallException as exc:
            status = exc.status
        assert status == fmi3Error and s.log[-1] == ["error", message]


def test_with_logging_off_only_a_failed_instantiation_is_logged(fmus3):
    with Instance(fmus3["Lag3"], logging_on=False) as s:
        s.initialise()
        assert s.status_of(s.fmu.doStep, 0.5, 0.1) == fmi3Error       # the status says it ...
        assert s.log == []                                           # ... the logger is not called (FMI 3.0)
        s.fmu.reset()
        s.fmu.setDebugLogging(True, ["logStatusError"])
        assert s.status_of(s.fmu.exitInitializationMode) == fmi3Error
        assert s.log == [_out_of_order("fmi3ExitInitializationMode", "instantiated")]
    md = read_model_description(str(fmus3["Lag3"]))
    unzipped = extract(str(fmus3["Lag3"]), unzipdir=tempfile.mkdtemp(prefix="c_fmu3_test_"))
    log = []
    fmu = FMU3Slave(guid="{not-the-token}", unzipDirectory=unzipped, modelIdentifier="Lag3", instanceName="test")
    with pytest.raises(Exception, match="Failed to instantiate FMU"):
        fmu.instantiate(loggingOn=False, logMessage=lambda env, status, cat, msg: log.append([NAMES[status], msg.decode()]))
    assert log == [["error", f"fmi3InstantiateCoSimulation: instantiation token {{not-the-token}} does not match "
                             f"this binary's {md.guid}"]]
    shutil.rmtree(unzipped, ignore_errors=True)


# --- FMU states ------------------------------------------------------------------------------
def _steps(s, first, n, h=0.05):
    ys = []
    for k in range(first, first + n):
        s.set("u", math.sin(k))
        s.fmu.doStep(k * h, h)
        ys.append(s.get("y"))
    return ys


def test_lag3_fmu_states_roll_back_and_serialise_exactly(fmus3):
    with Instance(fmus3["Lag3"]) as s, Instance(fmus3["Lag3"]) as other:
        s.set("tau", 0.3)
        s.initialise()
        _steps(s, 0, 10)
        state = s.fmu.getFMUState()
        blob = s.fmu.serializeFMUState(state)
        ahead = _steps(s, 10, 10)
        s.fmu.setFMUState(state)                                    # back to t = 0.5 s
        assert s.get("time") == pytest.approx(0.5, abs=1e-15)
        assert _steps(s, 10, 10) == ahead                           # the same numbers, bit for bit
        # the bytes into another instance (never initialised): it takes the state, time and tau with them
        copy = other.fmu.deserializeFMUState(blob)
        other.fmu.setFMUState(copy)
        assert _steps(other, 10, 10) == ahead
        s.fmu.freeFMUState(state)
        assert state.value is None                                  # fmi3FreeFMUState sets the pointer to NULL
        assert s.status_of(s.fmu.setFMUState, copy) == fmi3Error    # a state of the other instance
        assert re.fullmatch(r"fmi3SetFMUState: FMU state 0x[0-9a-f]+ was not made by this instance's "
                            r"fmi3GetFMUState or fmi3DeserializeFMUState, or it was freed", s.log[-1][1])


def test_types3_fmu_state_keeps_strings_and_refuses_the_bytes_of_another_model(fmus3):
    with Instance(fmus3["Types3"]) as s, Instance(fmus3["Lag3"]) as lag:
        s.set("prefix", "p-")
        s.initialise()
        s.set("string_in", "abc")
        s.fmu.doStep(0.0, 0.1)
        blob = s.fmu.serializeFMUState(s.fmu.getFMUState())
        s.set("string_in", "later")
        s.fmu.doStep(0.1, 0.1)
        assert s.get("string_out") == "p-later"
        s.fmu.setFMUState(s.fmu.deserializeFMUState(blob))
        assert (s.get("string_out"), s.get("string_in"), s.get("time")) == ("p-abc", "abc", 0.1)
        assert s.status_of(s.fmu.deserializeFMUState, blob[:-1]) == fmi3Error
        assert s.log[-1][1].startswith(f"fmi3DeserializeFMUState: the {len(blob) - 1} bytes are refused: the value of "
                                       "enum_out (Enumeration) at byte")
        lag.initialise()
        assert lag.status_of(lag.fmu.deserializeFMUState, blob) == fmi3Error
        token = read_model_description(str(fmus3["Lag3"])).guid
        assert lag.log[-1] == ["error", f"fmi3DeserializeFMUState: the {len(blob)} bytes are refused: they are a state "
                                        f"of another FMU (not instantiation token {token})"]


def test_fmu_state_reuse_a_short_buffer_and_a_null_state(fmus3):
    """fmi3GetFMUState into a state it made overwrites it; serialising into a short buffer names both sizes;
    fmi3FreeFMUState of NULL does nothing (FMI 3.0)."""
    with Instance(fmus3["Lag3"]) as s:
        s.initialise()
        state = s.fmu.getFMUState()
        s.set("u", 1.0)
        s.fmu.doStep(0.0, 0.1)
        y = s.get("y")
        s.fmu.fmi3GetFMUState(s.fmu.component, ctypes.byref(state))     # the same state, now at t = 0.1 s
        s.fmu.doStep(0.1, 0.1)
        s.fmu.setFMUState(state)
        assert (s.get("time"), s.get("y")) == (pytest.approx(0.1, abs=1e-15), y)
        size = len(s.fmu.serializeFMUState(state))
        short = ctypes.create_string_buffer(size - 1)
        assert s.status_of(s.fmu.fmi3SerializeFMUState, s.fmu.component, state,
                           ctypes.cast(short, ctypes.POINTER(ctypes.c_uint8)), size - 1) == fmi3Error
        assert s.log[-1] == ["error", f"fmi3SerializeFMUState: a buffer of {size - 1} bytes, the state needs {size} "
                                      "(fmi3SerializedFMUStateSize)"]
        s.fmu.reset()
        assert s.fmu.fmi3FreeFMUState(s.fmu.component, ctypes.byref(fmi3FMUState())) == 0
