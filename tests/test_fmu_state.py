"""FMU state through fmpy: get/set, serialise/deserialise into a fresh instance, bit-identical outputs.

Every FMU declares canGetAndSetFMUstate and canSerializeFMUstate; pythonfmu's
export library keeps the Python dict returned by ``_get_fmu_state`` as the
fmi2FMUstate and JSON-encodes it to serialise. These tests run each FMU to t1,
save, run to t2, restore and run to t2 again, and compare every Real output
bit for bit; likewise after a serialise / deserialise into a fresh instance.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from cosim.fmus.build import ensure_built
from cosim.fmus.sources import FMU_SOURCES, ROOT
from fmu_runtime.fmu_base import _plain

H = 1e-4
K1, K2 = 60, 140
#: non-default parameters, so that a fresh instance must take them from the state
PARAMETERS = {
    "AdalineSmc": {"C": 12.0, "eta": 2e-5},
    "MadalineSmc": {"C": 150.0, "eta_F": 2e-6},
    "BeltDrive": {"m_load": 5.0},
    "Trajectory": {"shape": 1, "A": 1e-3, "t_on": 0.002, "t_off": 0.01},        # shape 1: pulse
    "PiezoPair": {},
}
#: input amplitude by unit
AMPLITUDE = {"m": 1e-4, "m/s": 1e-2, "A": 0.5, "N": 1.0, "V": 20.0}


def _fmu(name):
    script = ROOT / FMU_SOURCES[name].script
    if not script.is_file():
        pytest.skip(f"{FMU_SOURCES[name].script} does not exist yet (the FMU is being written)")
    return ensure_built([name])[name]


class Run:
    """One FMU file, unzipped once; makes instances and drives them with deterministic inputs."""

    def __init__(self, path):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="fmu_state_"))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.outputs = [v.valueReference for v in self.md.modelVariables
                        if v.causality == "output" and v.type == "Real"]
        self.inputs = [v for v in self.md.modelVariables if v.causality == "input" and v.type == "Real"]
        self.instances = []

    def instance(self, name, parameters=None, initialize=True):
        s = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                      modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        s.instantiate()
        self.instances.append(s)
        if initialize:
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            for key, value in (parameters or {}).items():
                v = self.vars[key]
                {"Real": s.setReal, "Integer": s.setInteger, "Boolean": s.setBoolean,
                 "String": s.setString}[v.type]([v.valueReference], [value])
            s.exitInitializationMode()
        return s

    def drive(self, s, k0, k1):
        """Steps k0..k1-1 with t = k h; returns the outputs after each step, (k1 - k0, n)."""
        rows = []
        for k in range(k0, k1):
            if self.inputs:
                s.setReal([v.valueReference for v in self.inputs],
                          [AMPLITUDE.get(v.unit or "", 0.1) * math.sin(2 * math.pi * (40 + 17 * j) * k * H + j)
                           for j, v in enumerate(self.inputs)])
            s.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
            rows.append(s.getReal(self.outputs))
        return np.array(rows)

    def close(self):
        for s in self.instances:
            try:
                s.terminate()
            except FMICallException:       # not allowed in the instance's state (a test failed before)
                pass
            s.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


NAMES = ["AdalineSmc", "MadalineSmc", "BeltDrive", "Trajectory", "PiezoPair"]


@pytest.fixture(params=NAMES)
def run(request):
    r = Run(_fmu(request.param))
    r.name = request.param
    yield r
    r.close()


def test_restore_repeats_the_run_bit_for_bit(run):
    s = run.instance("a", PARAMETERS[run.name])
    run.drive(s, 0, K1)
    at_t1 = s.getReal(run.outputs)
    state = s.getFMUstate()
    first = run.drive(s, K1, K2)
    assert not np.all(first == first[0]), "the outputs do not move between t1 and t2: nothing is tested"
    for _ in range(2):                         # twice: running after a restore must not change the saved state
        s.setFMUstate(state)
        assert s.getReal(run.outputs) == at_t1, "outputs right after the restore differ from those saved"
        again = run.drive(s, K1, K2)
        np.testing.assert_array_equal(again, first)
    s.freeFMUstate(state)


@pytest.mark.parametrize("fresh", ["initialised", "instantiated"])
def test_serialised_state_continues_in_a_fresh_instance(run, fresh):
    s = run.instance("a", PARAMETERS[run.name])
    run.drive(s, 0, K1)
    at_t1 = s.getReal(run.outputs)
    state = s.getFMUstate()
    blob = s.serializeFMUstate(state)
    assert bytes(s.serializeFMUstate(state)) == bytes(blob), "serialising one state twice gives other bytes"
    first = run.drive(s, K1, K2)

    # a fresh instance with default parameters (or not even initialised) takes everything from the state
    b = run.instance("b", initialize=(fresh == "initialised"))
    restored = b.deSerializeFMUstate(blob)
    b.setFMUstate(restored)
    assert b.getReal(run.outputs) == at_t1
    np.testing.assert_array_equal(run.drive(b, K1, K2), first)
    b.freeFMUstate(restored)
    s.freeFMUstate(state)


def test_serialised_state_is_json_with_the_internal_state(run):
    s = run.instance("a", PARAMETERS[run.name])
    run.drive(s, 0, K1)
    state = s.getFMUstate()
    decoded = json.loads(bytes(s.serializeFMUstate(state)).decode("utf-8"))
    assert decoded["_initialized"] is True and decoded["_t0"] == 0.0
    assert "_internal" in decoded
    for key, value in PARAMETERS[run.name].items():
        assert decoded[key] == value
    s.freeFMUstate(state)


def test_plain_copies_and_converts():
    inner = [1.0, 2.0]
    state = [inner, (3, 4.5), {"a": np.array([1.0, 2.0]), "b": np.float64(0.5)}, "text", None, True]
    plain = _plain(state)
    assert plain == [[1.0, 2.0], [3, 4.5], {"a": [1.0, 2.0], "b": 0.5}, "text", None, True]
    assert plain[0] is not inner
    json.dumps(plain)
    with pytest.raises(TypeError, match="FMU state holds a object"):
        _plain([object()])


_CORRUPT = """
import json, sys
sys.path.insert(0, {tests!r})
from test_fmu_state import H, Run
from fmpy.fmi1 import FMICallException
r = Run({path!r})
s = r.instance("a")
r.drive(s, 0, 5)
state = s.getFMUstate()
decoded = json.loads(bytes(s.serializeFMUstate(state)).decode("utf-8"))
decoded["_internal"] = decoded["_internal"][:2]           # a model state of the wrong length
bad = s.deSerializeFMUstate(json.dumps(decoded).encode("utf-8"))
try:
    s.setFMUstate(bad)                                     # logged, not raised into pythonfmu
    print("set")
except FMICallException as exc:
    print("refused", exc.status)
try:
    s.doStep(currentCommunicationPoint=5 * H, communicationStepSize=H)
    print("stepped")
except FMICallException as exc:
    print("refused", exc.status)
s.setFMUstate(state)                                       # a good state makes it usable again
r.drive(s, 5, 10)
print("recovered")
"""


def test_a_corrupt_state_makes_the_instance_refuse_to_step(tmp_path):
    """fmi2SetFMUstate returns fmi2Error: the instance is in state error, doStep is refused with
    fmi2Error (status shim, fmu_runtime/status_shim.c), until a good state is set.

    In a subprocess: an exception raised into the export library crashes the interpreter."""
    import subprocess
    import sys
    from pathlib import Path

    path = _fmu("BeltDrive")
    code = _CORRUPT.format(tests=str(Path(__file__).parent), path=str(path))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    assert [line for line in lines if not line.startswith("[")] == ["refused 3", "refused 3", "recovered"], lines
    # the host's logger got the reason, though the instance was made with loggingOn = false, and the
    # refused doStep repeats it
    assert "[ERROR] a: fmi2SetFMUstate failed: not enough values to unpack" in lines[0], lines
    assert "fmi2DoStep is not allowed in state error (allowed after fmi2ExitInitializationMode); fmi2SetFMUstate " \
           "returned fmi2Error: a: fmi2SetFMUstate failed: not enough values to unpack" in lines[2], lines
