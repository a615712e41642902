"""Shared values: the status shim serves fmi2GetReal/fmi2SetReal of Real inputs and outputs itself.

fmu_runtime/status_shim.c (section 9) keeps an array of doubles per instance, one slot per Real
input and output, that the FMU's Python slave (fmu_runtime/fmu_base.py, FmuShell) shares: the
host's get and set of those variables never enter Python; Python pulls the inputs at the start of
doStep, exitInitializationMode and the FMU state calls, and pushes inputs and outputs at their end.
These tests drive the FMUs through fmpy in this process (so that the Python slave behind an
instance can be looked at), through tests/fmu_probe.py in a fresh one, and from a C host
(tests/c_host/host.c): what the host reads and what the model sees is what it was when every call
entered Python, and a call that names anything else (a parameter, a bad value reference) still
goes to Python with its messages. The shim's statuses and call order are tests/test_shim.py's.
"""

from __future__ import annotations

import gc
import json
import math
import os
import shutil
import subprocess
import sys
import zipfile
from _thread import get_ident
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from pythonfmu.enums import Fmi2Status

from cosim.fmus.binaries import export_library
from cosim.fmus.sources import ROOT
from cosim.hosts.c_host import host_env
from fmu_runtime.fmu_base import NEW_SLAVES, FmuShell, input_, output
from plant_models.belt_drive_fmu import BeltDrive
from tests.fmu_probe import host_callbacks

HERE = Path(__file__).resolve().parent
H = 1e-4
BELT_OUTPUTS = ["y", "y_true", "x_load", "v_load", "omega", "dy_true", "current", "belt_force"]


#: the messages of every instance made here: fmpy's logger proxy calls the host callbacks made last
LOG: list = []
CALLBACKS: list = []


class Fmu:
    """One FMU file unzipped once; makes instances through fmpy with a logger that keeps the messages."""

    def __init__(self, path, folder):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path), unzipdir=str(folder))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = LOG
        if not CALLBACKS:
            CALLBACKS.append(host_callbacks(LOG))      # kept alive as long as the instances
        self.callbacks = CALLBACKS[0]

    def instance(self, name, parameters=None, initialize=True):
        s = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                      modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        s.instantiate(callbacks=self.callbacks)
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        for key, value in (parameters or {}).items():
            s.setReal([self.vr[key]], [value])
        if initialize:
            s.exitInitializationMode()
        return s

    def get(self, s, *names):
        return s.getReal([self.vr[n] for n in names])

    def set(self, s, **values):
        s.setReal([self.vr[n] for n in values], list(values.values()))

    def errors(self):
        return [m for status, m in self.log if status == "error"]

    def discards(self):
        """The messages logged with status discard: why a step was refused."""
        return [m for status, m in self.log if status == "discard"]


def close(s):
    s.terminate()
    s.fmi2FreeInstance(s.component)   # the library stays loaded (see tests/fmu_helpers.py)


def slaves(name):
    """The live Python slaves (FmuShell) whose instance name is ``name``."""
    gc.collect()
    return [o for o in gc.get_objects()
            if hasattr(type(o), "_share_values") and o.__dict__.get("instance_name") == name]


def slave(name):
    found = slaves(name)
    assert len(found) == 1, found
    return found[0]


@pytest.fixture(scope="module")
def belt(fmus, tmp_path_factory):
    return Fmu(fmus["BeltDrive"], tmp_path_factory.mktemp("belt"))


@pytest.fixture(scope="module")
def adaline(fmus, tmp_path_factory):
    return Fmu(fmus["AdalineSmc"], tmp_path_factory.mktemp("adaline"))


def drive(fmu, s, k0, k1, inputs):
    """Steps k0..k1-1 (t = k H) with ``inputs(k)`` set before each; the outputs after each, (k1 - k0, n)."""
    rows = []
    for k in range(k0, k1):
        fmu.set(s, **inputs(k))
        s.doStep(k * H, H)
        rows.append(fmu.get(s, *BELT_OUTPUTS))
    return np.array(rows)


def current(k):
    return {"i_ref": 0.8 * math.sin(2 * math.pi * 150 * k * H)}


# --- the handshake ---------------------------------------------------------------------------
def test_the_shim_hands_its_values_to_the_new_slave_and_takes_its_entry(belt, adaline):
    for fmu, name in ((belt, "shared_belt"), (adaline, "shared_adaline")):
        s = fmu.instance(name, initialize=False)
        py = slave(name)
        assert py._values is not None, "the shim did not share its values with the slave"
        assert len(py._values) == len([v for v in py.variables if not isinstance(v.start, str)]), \
            "a slot for every Real, Integer and Boolean variable"
        assert py._n_stepped == len(py._inputs) + len([v for v in py.variables if v.causality == "output"])
        assert get_ident() not in getattr(sys, NEW_SLAVES, {}), "the shim leaves no entry behind"
        s.exitInitializationMode()
        close(s)


# --- inputs ----------------------------------------------------------------------------------
def test_an_input_set_is_read_back_at_once_and_reaches_the_model_at_the_next_doStep(belt):
    s = belt.instance("inputs", initialize=False)
    py = slave("inputs")
    belt.set(s, i_ref=0.25)
    assert belt.get(s, "i_ref") == [0.25]
    assert py.i_ref == 0.0, "the set entered Python: the shim should have served it"
    s.exitInitializationMode()
    assert py.i_ref == 0.25, "exitInitializationMode pulls the inputs"
    belt.set(s, i_ref=0.5)
    assert belt.get(s, "i_ref") == [0.5] and py.i_ref == 0.25
    s.doStep(0.0, H)
    assert py.i_ref == 0.5, "doStep pulls the inputs before the model steps"
    assert belt.get(s, "i_ref") == [0.5]
    belt.set(s, i_ref=-0.125)
    assert belt.get(s, "i_ref") == [-0.125]
    close(s)


def test_inputs_set_in_c_and_through_python_reach_the_model_alike(belt):
    """The first input set alone (the shim's path) or together with a parameter (Python's path,
    in initialisation: the parameters are fixed after it), then the same run."""
    runs = []
    for name, with_parameter in (("path_c", False), ("path_py", True)):
        s = belt.instance(name, initialize=False)
        if with_parameter:
            s.setReal([belt.vr["i_ref"], belt.vr["m_load"]], [0.3, 2.0])
        else:
            belt.set(s, i_ref=0.3)
        s.exitInitializationMode()
        runs.append(drive(belt, s, 0, 30, lambda k: {"i_ref": 0.3} if k < 10 else current(k)))
        close(s)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_a_non_finite_input_is_refused_at_doStep_with_todays_message(belt):
    for value, text in ((math.nan, "nan"), (math.inf, "inf"), (-math.inf, "-inf")):
        s = belt.instance("non_finite")
        belt.log.clear()
        belt.set(s, i_ref=value)
        assert repr(belt.get(s, "i_ref")[0]) == text
        with pytest.raises(FMICallException) as refused:
            s.doStep(0.0, H)
        assert refused.value.status == 2                          # fmi2Discard
        assert belt.discards() == [f"non_finite: input i_ref = {text} at t = 0.0 s is not finite"]
        s.fmi2FreeInstance(s.component)                            # stepFailed: fmi2Terminate is allowed, not needed


def test_a_non_finite_input_among_finite_ones_is_named(adaline):
    s = adaline.instance("non_finite_among")
    adaline.log.clear()
    adaline.set(s, y_ref=1e-3, dy_ref=math.inf, y=math.nan)
    with pytest.raises(FMICallException):
        s.doStep(0.0, H)
    assert adaline.discards() == ["non_finite_among: input dy_ref = inf at t = 0.0 s is not finite"]
    s.fmi2FreeInstance(s.component)


class Sum(FmuShell):
    """Two inputs and their sum (an FmuShell used in this process, without FMI)."""

    variables = (input_("a", 0.0), input_("b", 0.0), output("y", 0.0), output("z", 0.0))

    def step(self, t, h):
        self.y = self.a + self.b


def test_the_finiteness_checks_in_one_sum_look_at_each_value_when_the_sum_is_not_finite():
    s = Sum(instance_name="sum")
    s.exit_initialization_mode()
    s.a = s.b = 1.5e308                            # each finite, their sum overflows: the step runs
    assert s.do_step(0.0, H) is False             # ... and its output is not finite: named
    assert s.log_queue[-1].msg == "sum: output y = inf at t = 0.0001 s is not finite (inputs a = 1.5e+308, " \
                                  "b = 1.5e+308)"
    s = Sum(instance_name="sum")
    s.exit_initialization_mode()
    s.a, s.b = math.inf, -math.inf                 # their sum is nan: the first is named
    assert s.do_step(0.0, H) is False
    assert s.log_queue[-1].msg == "sum: input a = inf at t = 0.0 s is not finite"
    s.a, s.b = 1.0, math.nan
    assert s.do_step(0.0, H) is False
    assert s.log_queue[-1].msg == "sum: input b = nan at t = 0.0 s is not finite"
    s.a, s.b, s.z = 1.0, 2.0, None                 # an output that is no number: math.isfinite's message
    assert s.do_step(0.0, H) is False
    assert s.log_queue[-1].msg == "sum: doStep at t = 0.0 s failed: TypeError: must be real number, not NoneType"
    assert s.log_queue[-1].status == Fmi2Status.error              # the model's own error, not a refusal
    s.z = 0.0
    assert s.do_step(0.0, H) is True and s.y == 3.0


# --- outputs ---------------------------------------------------------------------------------
def python_path_outputs(fmu, s, names):
    """The outputs read together with a parameter: a call that goes to Python."""
    return s.getReal([fmu.vr["m_load"]] + [fmu.vr[n] for n in names])[1:]


def test_outputs_after_exit_initialization_and_doStep_are_the_models(belt):
    s = belt.instance("outputs", parameters={"m_load": 3.0})
    py = slave("outputs")
    assert belt.get(s, *BELT_OUTPUTS) == [getattr(py, n) for n in BELT_OUTPUTS]
    assert belt.get(s, *BELT_OUTPUTS) == python_path_outputs(belt, s, BELT_OUTPUTS)
    for k in range(20):
        belt.set(s, **current(k))
        s.doStep(k * H, H)
        got = belt.get(s, *BELT_OUTPUTS)
        assert got == [getattr(py, n) for n in BELT_OUTPUTS]
        assert got == python_path_outputs(belt, s, BELT_OUTPUTS)
    assert got[1] != 0.0, "the drive moved"
    close(s)


def test_set_fmu_state_restores_outputs_and_inputs(belt):
    s = belt.instance("state")
    drive(belt, s, 0, 20, current)
    belt.set(s, i_ref=0.375)
    saved_outputs = belt.get(s, *BELT_OUTPUTS)
    state = s.getFMUstate()                       # saves the input set in C just before
    after = drive(belt, s, 20, 40, current)
    belt.set(s, i_ref=-0.5)
    s.setFMUstate(state)
    assert belt.get(s, *BELT_OUTPUTS) == saved_outputs
    assert belt.get(s, "i_ref") == [0.375]
    assert slave("state").i_ref == 0.375
    again = drive(belt, s, 20, 40, current)
    np.testing.assert_array_equal(after, again)
    s.freeFMUstate(state)
    close(s)


def test_reset_gives_a_new_slave_with_the_start_values_and_the_same_run(belt):
    s = belt.instance("reset")
    first = drive(belt, s, 0, 30, current)
    belt.set(s, i_ref=0.7)
    old = slave("reset")
    s.reset()
    new = [o for o in slaves("reset") if o is not old]
    assert len(new) == 1 and new[0]._values is not None, "the slave made by fmi2Reset shares the values"
    del old
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    # i_ref's start value; the outputs at the start time (the belt at rest: its rows' start values, 0)
    start = {v.name: v.start for v in BeltDrive.variables if v.name in BELT_OUTPUTS + ["i_ref"]}
    assert belt.get(s, "i_ref", *BELT_OUTPUTS) == [start[n] for n in ["i_ref"] + BELT_OUTPUTS]
    s.exitInitializationMode()
    np.testing.assert_array_equal(drive(belt, s, 0, 30, current), first)
    close(s)


def test_a_reused_instance_shares_its_values_again(belt):
    """The same instance key three times: the third fmi2Instantiate takes the parked instance back."""
    runs = []
    for _ in range(3):
        s = belt.instance("reused")
        assert slave("reused")._values is not None
        runs.append(drive(belt, s, 0, 20, current))
        close(s)
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])


# --- what still goes to Python ---------------------------------------------------------------
def test_parameters_and_bad_value_references_go_to_python_with_their_messages(belt):
    s = belt.instance("python_path", parameters={"m_load": 4.5})
    assert belt.get(s, "m_load") == [4.5]
    belt.set(s, i_ref=0.2)
    assert s.getReal([belt.vr["i_ref"], belt.vr["m_load"]]) == [0.2, 4.5]   # the input set in C, read by Python
    belt.log.clear()
    with pytest.raises(FMICallException):
        s.getReal([belt.vr["i_ref"], 9999])
    assert belt.errors() == ["python_path: getReal: value references [9999] are not Real variables"]
    s.fmi2FreeInstance(s.component)                                # state error: fmi2Terminate is refused
    s = belt.instance("set_output")
    belt.log.clear()
    with pytest.raises(FMICallException):
        belt.set(s, i_ref=0.1, y=1.0)
    assert belt.errors() == ["fmi2SetReal: outputs y are computed by the FMU: the host cannot set them"]
    s.fmi2FreeInstance(s.component)
    s = belt.instance("set_fixed")
    belt.log.clear()
    with pytest.raises(FMICallException):
        belt.set(s, i_ref=0.1, m_load=1.0)
    assert belt.errors() == ["fmi2SetReal: parameters m_load are fixed after initialisation: "
                             "set them before fmi2ExitInitializationMode"]
    s.fmi2FreeInstance(s.component)


def test_two_instances_of_one_fmu_keep_their_own_values(belt):
    a, b = belt.instance("twin_a"), belt.instance("twin_b", parameters={"m_load": 6.0})
    rows_a, rows_b = [], []
    for k in range(40):                           # interleaved, as a master does
        belt.set(a, i_ref=0.6)
        belt.set(b, i_ref=-0.3)
        a.doStep(k * H, H)
        b.doStep(k * H, H)
        rows_a.append(belt.get(a, "i_ref", *BELT_OUTPUTS))
        rows_b.append(belt.get(b, "i_ref", *BELT_OUTPUTS))
    close(a)
    close(b)
    for name, parameters, value, rows in (("alone_a", {}, 0.6, rows_a), ("alone_b", {"m_load": 6.0}, -0.3, rows_b)):
        s = belt.instance(name, parameters=parameters)
        alone = []
        for k in range(40):
            belt.set(s, i_ref=value)
            s.doStep(k * H, H)
            alone.append(belt.get(s, "i_ref", *BELT_OUTPUTS))
        close(s)
        np.testing.assert_array_equal(np.array(rows), np.array(alone))
    assert rows_a[-1][2] > 0 > rows_b[-1][2]


# --- other hosts -----------------------------------------------------------------------------
def _bare_env() -> dict[str, str]:
    bare = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}
    return {**bare, **host_env()}


def test_a_c_host_reads_what_python_gives(fmus, belt, tmp_path):
    """tests/c_host/host.c prints the input it set and the outputs (the shim's path); fmpy reads
    them together with a parameter (Python's path): the same numbers."""
    gcc = shutil.which("gcc") or shutil.which("cc")
    assert gcc, "this test needs a C compiler (gcc) on PATH"
    exe = tmp_path / "host"
    subprocess.run([gcc, "-O2", "-Wall", "-Werror", "-o", str(exe), str(HERE / "c_host" / "host.c"), "-ldl"],
                   check=True, capture_output=True, text=True)
    unzipped = tmp_path / "BeltDrive"
    with zipfile.ZipFile(fmus["BeltDrive"]) as z:
        z.extractall(unzipped)
    names = ["i_ref"] + BELT_OUTPUTS
    vr = belt.vr
    done = subprocess.run([str(exe), str(unzipped), "BeltDrive", belt.md.guid, repr(H), "300", f"p:{vr['m_load']}=5",
                           f"u:{vr['i_ref']}=0.5"] + [f"y:{vr[n]}" for n in names],
                          env=_bare_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    printed = np.array([[float(x) for x in line.split("\t")[1:]] for line in done.stdout.splitlines()])
    s = belt.instance("c_host_reference", parameters={"m_load": 5.0})
    rows = [python_path_outputs(belt, s, names)]
    for k in range(300):
        belt.set(s, i_ref=0.5)
        s.doStep(k * H, H)
        rows.append(python_path_outputs(belt, s, names))
    close(s)
    np.testing.assert_array_equal(printed, np.array(rows))
    assert printed[-1, 2] > 1e-4, "the drive moved"


def _without_shim(path: Path, out: Path) -> Path:
    """A copy of the FMU whose binary is pythonfmu's export library itself: no status shim."""
    ident = read_model_description(str(path)).coSimulation.modelIdentifier
    binary = f"binaries/linux64/{ident}.so"
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename == "binaries/linux64/pythonfmu-export.so":
                continue
            data = export_library().read_bytes() if item.filename == binary else zin.read(item.filename)
            zout.writestr(item, data)
    return out


def _probe(path, scenario):
    proc = subprocess.run([sys.executable, "-m", "tests.fmu_probe", str(path)], input=json.dumps(scenario),
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"the FMU crashed its host (exit {proc.returncode}): {proc.stderr[-2000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_without_the_shim_the_fmu_runs_as_before_to_the_same_numbers(fmus, tmp_path):
    plain = _without_shim(fmus["BeltDrive"], tmp_path / "BeltDrive.fmu")
    with zipfile.ZipFile(plain) as z:
        assert "binaries/linux64/pythonfmu-export.so" not in z.namelist()
    vr = {v.name: v.valueReference for v in read_model_description(str(plain)).modelVariables}
    scenario = {"parameters": {"m_load": 3.0}, "steps": [{"h": H, "inputs": {"i_ref": 0.4}, "repeat": 150},
                                                          {"h": H, "inputs": {"i_ref": -0.2}, "repeat": 50}],
                "calls": [["getReal", [vr["i_ref"], vr["y_true"]]], ["set", "i_ref", math.nan], ["doStep"]]}
    outs = [_probe(p, scenario) for p in (fmus["BeltDrive"], plain)]
    for out in outs:
        assert out["steps"] == ["ok"] * 200, out["log"]
        assert out["calls"] == ["ok", "ok", "discard"]
        status, message = out["log"][-1]
        assert status == "discard" and message.startswith("probe: input i_ref = nan at t = 0.0") and \
            message.endswith(" s is not finite"), out["log"]
    assert outs[0]["log"][-1] == outs[1]["log"][-1]
    assert outs[0]["outputs"] == outs[1]["outputs"]
    assert outs[0]["values"] == outs[1]["values"] and outs[0]["values"][0][0] == -0.2
