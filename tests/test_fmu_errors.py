"""Bad parameters, bad inputs, bad steps and calls out of order: a status and a message, never a crash.

Each scenario runs in a fresh process (tests/fmu_probe.py): a crash fails its test, not the suite.
pythonfmu 0.7 ignores the status Python returns from initialisation; the status shim that
cosim/fmus/build.py puts in front of its export library (fmu_runtime/status_shim.c) turns an initialisation
that logged an error into fmi2Error, and the instance into FMI state error: every doStep after it
is refused with fmi2Error and a message that repeats why. A doStep that returns fmi2Discard leaves
the instance in state stepFailed: the host sets an FMU state saved before (fmi2SetFMUstate) to go on.
The call-order cases of the shim itself are in tests/test_shim.py.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from fmpy import read_model_description

from cosim.fmus.sources import FMU_SOURCES, ROOT


def probe(path, scenario):
    proc = subprocess.run([sys.executable, "-m", "tests.fmu_probe", str(path)], input=json.dumps(scenario),
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"the FMU crashed its host (exit {proc.returncode}): {proc.stderr[-2000:]}"
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["stderr"] = proc.stderr
    return out


STEP = [{"h": 1e-4}]

BAD_PARAMETERS = [
    ("AdalineSmc", "eta", 0.0, "eta = 0.0 A2.s4/m2 is out of range: must be > 0"),
    ("AdalineSmc", "D", -1.0, "D = -1.0 1/s is out of range: must be > 0"),
    ("AdalineSmc", "C", 0.0, "C = 0.0 1/s is out of range: must be > 0"),
    ("AdalineSmc", "GB", 0.0, "GB = 0.0 m/(A.s2) is out of range: must be > 0"),
    ("AdalineSmc", "Ts", -1e-4, "Ts = -0.0001 s is out of range: must be > 0"),
    ("MadalineSmc", "eta_F", 0.0, "eta_F = 0.0"),
    ("MadalineSmc", "V_max", -40.0, "V_min = -30.0 V must be < V_max = -40.0 V"),
    ("BeltDrive", "m_load", -2.0, "m_load = -2.0 kg is out of range: must be >= 0"),
    ("BeltDrive", "c_spec", 0.0, "c_spec = 0.0 N is out of range: must be > 0"),
    ("BeltDrive", "substeps", 0, "substeps = 0 is out of range: must be >= 1"),
    ("BeltDrive", "encoder_cpr", 0, "encoder_cpr = 0 is out of range: must be >= 1"),
    ("PiezoPair", "m_e", -0.01, "m_e = -0.01 kg is out of range: must be > 0"),
    ("PiezoPair", "k_L", 0.0, "k_L = 0.0 N/m is out of range: must be > 0"),
    ("PiezoPair", "substeps", 0, "substeps = 0 is out of range: must be >= 1"),
    ("Trajectory", "shape", 7, "shape = 7 is not a known shape: must be 0 (sigmoid), 1 (pulse) or 2 (sine)"),
]


@pytest.mark.parametrize("fmu, name, value, message", BAD_PARAMETERS)
def test_out_of_range_parameter_is_refused_with_its_name_value_and_range(fmus, fmu, name, value, message):
    out = probe(fmus[fmu], {"parameters": {name: value}, "steps": STEP})
    assert out["init"] == "error"
    errors = [m for s, m in out["log"] if s == "error"]
    assert any(message in m for m in errors), out["log"]
    assert out["steps"] == ["error"]                # state error: doStep is not allowed
    assert out["log"][-1][1].startswith("fmi2DoStep is not allowed in state error (allowed after "
                                        "fmi2ExitInitializationMode); fmi2ExitInitializationMode returned fmi2Error: ")
    assert message in out["log"][-1][1]            # doStep repeats why


NAN_INPUTS = [("AdalineSmc", "y"), ("MadalineSmc", "F"), ("BeltDrive", "i_ref"), ("PiezoPair", "V2_cmd")]


@pytest.mark.parametrize("fmu, name", NAN_INPUTS)
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_input_is_discarded_with_its_name(fmus, fmu, name, value):
    out = probe(fmus[fmu], {"steps": [{"h": 1e-4}, {"h": 1e-4, "inputs": {name: value}}]})
    assert out["steps"] == ["ok", "discard"]
    assert f"input {name} = {value!r}" in out["log"][-1][1]


@pytest.mark.parametrize("fmu", ["AdalineSmc", "BeltDrive", "PiezoPair", "Trajectory"])
@pytest.mark.parametrize("h", [0.0, -1e-4, math.nan])
def test_bad_communication_step_is_discarded(fmus, fmu, h):
    out = probe(fmus[fmu], {"steps": [{"h": h}]})
    assert out["steps"] == ["discard"]
    assert "communication step" in out["log"][-1][1] and "must be finite and > 0" in out["log"][-1][1]


@pytest.mark.parametrize("fmu", ["AdalineSmc", "MadalineSmc"])
def test_step_neither_multiple_nor_divisor_of_ts_is_discarded(fmus, fmu):
    out = probe(fmus[fmu], {"steps": [{"h": 1.5e-4}]})
    assert out["steps"] == ["discard"]
    assert "neither a multiple nor a divisor of the sampling time Ts = 0.0001 s" in out["log"][-1][1]


@pytest.mark.parametrize("fmu", ["AdalineSmc", "MadalineSmc", "BeltDrive", "PiezoPair", "Trajectory"])
def test_do_step_before_initialisation_is_refused(fmus, fmu):
    out = probe(fmus[fmu], {"init": False, "steps": STEP})
    assert out["steps"] == ["error"]
    assert out["log"][-1][1] == "fmi2DoStep is not allowed in state instantiated (allowed after " \
                                "fmi2ExitInitializationMode)"


def test_carriage_past_its_stroke_is_reported_not_integrated(fmus):
    out = probe(fmus["BeltDrive"], {"steps": [{"h": 1e-4, "inputs": {"i_ref": 6.6}, "repeat": 20000}]})
    assert out["steps"][-1] == "discard" and set(out["steps"][:-1]) == {"ok"}
    assert "has left its stroke" in out["log"][-1][1]
    assert out["outputs"]["x_load"] == pytest.approx(1.4, abs=0.01)   # stopped at the stroke end


@pytest.mark.parametrize("fmu", sorted(FMU_SOURCES))
def test_calls_a_host_gets_wrong_give_an_error_status_and_a_message_never_a_crash(fmus, fmu):
    """Unknown or wrongly typed value references, a parameter set after initialisation, NULL
    pointers, bytes that are no FMU state, doStep after fmi2Terminate, a second fmi2FreeInstance.

    Each error puts the instance into state error; the FMU state saved after initialisation
    (fmi2SetFMUstate) brings it back to stepComplete for the next case."""
    md = read_model_description(str(fmus[fmu]))
    real_parameter = next(v for v in md.modelVariables if v.causality == "parameter" and v.type == "Real")
    wrong = [["getInteger", [999]], ["setBoolean", [999], [True]], ["getString", [real_parameter.valueReference]],
             ["setReal", [real_parameter.valueReference], [1.0]], ["getRealStatusNULL"], ["setFMUstateNULL"]]
    calls = [["getFMUstate"]] + [c for call in wrong for c in (call, ["setFMUstate", 0])] + [
        ["deSerializeFMUstate", "{not json"], ["doStep"], ["setFMUstate", 0], ["doStep"], ["terminate"], ["doStep"],
        ["freeInstance"]]
    out = probe(fmus[fmu], {"calls": calls})       # the probe frees the instance once more at the end
    assert out["init"] == "ok"
    assert out["calls"] == ["ok"] + ["error", "ok"] * 6 + ["error", "error", "ok", "ok", "ok", "error", "ok"]
    messages = [m for _, m in out["log"]]
    expected = ["getInteger: value references [999] are not Integer variables",
                "setBoolean: value references [999] are not Boolean variables",
                f"getString: value references [{real_parameter.valueReference}] are not String variables",
                f"fmi2SetReal: parameters {real_parameter.name} are fixed after initialisation",
                "fmi2GetRealStatus: a required pointer argument is NULL",
                "fmi2SetFMUstate: a required pointer argument is NULL",
                f"fmi2DeSerializeFMUstate: the bytes are not a serialised FMU state of {fmu} (Expecting property "
                "name enclosed in double quotes",
                "fmi2DoStep is not allowed in state error (allowed after fmi2ExitInitializationMode); "
                "fmi2DeSerializeFMUstate returned fmi2Error: the bytes are not a serialised FMU state",
                "fmi2DoStep is not allowed in state terminated (allowed after fmi2ExitInitializationMode)"]
    assert len(messages) == len(expected), messages
    for message, part in zip(messages, expected):
        assert part in message
    assert "fmi2FreeInstance: the fmi2Component" in out["stderr"]    # the second fmi2FreeInstance


@pytest.mark.parametrize("logging_on", [False, True])
def test_a_refused_parameter_is_an_error_with_its_message_whatever_the_debug_logging(fmus, logging_on):
    out = probe(fmus["BeltDrive"], {"logging_on": logging_on, "parameters": {"m_load": -1.0}, "steps": STEP})
    assert out["init"] == "error" and out["steps"] == ["error"]
    assert "m_load = -1.0 kg is out of range" in out["log"][0][1]


def test_parameters_of_every_type_are_fixed_after_initialisation_and_settable_before(fmus):
    md = read_model_description(str(fmus["AdalineSmc"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    out = probe(fmus["AdalineSmc"], {"parameters": {"eta": 2e-5, "activation": 1, "adapt_e_weights": False},
                                     "calls": [["getFMUstate"], ["setInteger", [vr["activation"]], [0]],
                                               ["setFMUstate", 0], ["setBoolean", [vr["adapt_e_weights"]], [True]],
                                               ["setFMUstate", 0], ["getInteger", [vr["activation"]]],
                                               ["getBoolean", [vr["adapt_e_weights"]]]]})
    assert out["init"] == "ok" and out["calls"] == ["ok", "error", "ok", "error", "ok", "ok", "ok"]
    assert out["values"] == [[1], [False]]
    assert out["log"][0][1] == "fmi2SetInteger: parameters activation are fixed after initialisation: " \
                               "set them before fmi2ExitInitializationMode"
    assert out["log"][1][1] == "fmi2SetBoolean: parameters adapt_e_weights are fixed after initialisation: " \
                               "set them before fmi2ExitInitializationMode"


_INSTANTIATE = """
import ctypes, json, pathlib, sys, tempfile
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from tests.fmu_probe import host_callbacks
md = read_model_description(sys.argv[1])
log = []
cb = host_callbacks(log)
unzip = extract(sys.argv[1], tempfile.mkdtemp())
fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="x")
guid, resources = md.guid.encode(), (pathlib.Path(unzip) / "resources").as_uri().encode()
out = []
for name, kind, g, r in [(b"x", 0, guid, resources), (None, 1, guid, resources), (b"x", 1, None, resources),
                         (b"x", 1, guid, None), (b"x", 1, b"{not-this-one}", resources)]:
    c = fmu.fmi2Instantiate(name, kind, g, r, ctypes.byref(cb), 0, 0)
    out.append([c is None, log[-1][1] if log else ""])
print(json.dumps(out))
"""


def test_instantiate_refuses_model_exchange_null_arguments_and_a_wrong_guid_with_a_message(fmus):
    proc = subprocess.run([sys.executable, "-c", _INSTANTIATE, str(fmus["Trajectory"])], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    guid = read_model_description(str(fmus["Trajectory"])).guid
    assert [refused for refused, _ in out] == [True] * 5
    assert [m for _, m in out] == ["fmi2Instantiate: this FMU has only the co-simulation interface (fmuType 1)",
                                   "fmi2Instantiate: instanceName is NULL", "fmi2Instantiate: fmuGUID is NULL",
                                   "fmi2Instantiate: fmuResourceLocation is NULL",
                                   f"fmi2Instantiate: fmuGUID {{not-this-one}} is not the GUID of this FMU, {guid}"]


@pytest.mark.parametrize("fmu", ["AdalineSmc", "BeltDrive", "PiezoPair", "Trajectory"])
def test_a_step_that_does_not_start_where_the_last_one_ended_is_discarded(fmus, fmu):
    """fmi2Discard leaves the instance in state stepFailed: the host goes on from a state saved before."""
    out = probe(fmus[fmu], {"steps": [{"h": 1e-4, "repeat": 3}],
                            "calls": [["getFMUstate"], ["doStepAt", 5e-4, 1e-4], ["doStepAt", 3e-4, 1e-4],
                                      ["setFMUstate", 0], ["doStepAt", 2e-4, 1e-4], ["setFMUstate", 0],
                                      ["doStepAt", 3e-4, 1e-4]]})
    assert out["steps"] == ["ok"] * 3
    assert out["calls"] == ["ok", "discard", "error", "ok", "discard", "ok", "ok"]
    assert "doStep at t = 0.0005 s, but the instance is at t = 0.0003" in out["log"][0][1]
    assert out["log"][1][1].startswith("fmi2DoStep is not allowed in state stepFailed (allowed after "
                                       "fmi2ExitInitializationMode); fmi2DoStep returned fmi2Discard: ")
    assert "doStep at t = 0.0002 s, but the instance is at t = 0.0003" in out["log"][2][1]
