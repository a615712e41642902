"""The project's FMUs as FMI 3.0 co-simulation FMUs (cosim build --fmi 3, cosim/fmus/fmi3.py).

Each validates with fmpy; the belt loop of FMI 3.0 builds runs in our master bit for bit as the FMI 2.0
builds, in both loops; a model exception is fmi3Error with its message, never fmi3Fatal; calls out of
order, NULL and unknown instances and functions the FMU does not have are fmi3Error with a message;
FMU states round trip and serialise; a C host written against the FMI 3.0 headers runs an FMU with
the numbers of a Python host.
"""

from __future__ import annotations

import ctypes
import io
import json
import subprocess
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

import cosim
from cosim.cli import main
from cosim.fmus.build import FMU_SOURCES, ROOT, FmuSource
from cosim.fmus.fmi3 import build_fmu3, ensure_built3, fmi_versions, is_stale3
from cosim.systems.experiments import get_experiment
from tests.test_c_host_fmi3 import fmi3_host  # noqa: F401  (the module fixture that builds the C host)
from tests.test_c_host_loop import _bare_env
from tests.test_portability import LOOPS, _loop_spec, _master, _plain_fmpy, assert_plain_equals_ours
from tests.test_portability import fmpy_python  # noqa: F401  (the venv with only fmpy)

FAULTY = FmuSource("Faulty", "tests/faulty_fmu.py")


@pytest.fixture(scope="module")
def fmus3():
    """Every project FMU as FMI 3.0, in fmus/fmi3/ (rebuilt when stale)."""
    return ensure_built3([n for n, s in FMU_SOURCES.items() if (ROOT / s.script).is_file()])


@pytest.fixture(scope="module")
def faulty3(tmp_path_factory):
    return build_fmu3(FAULTY, tmp_path_factory.mktemp("faulty3"))


class Slave:
    """An FMI 3.0 FMU in fmpy's FMU3Slave, its messages collected as (status, category, text)."""

    def __init__(self, path, token=None, unzipdir=None):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages = []
        self.unzipdir = unzipdir or extract(str(path))
        self.fmu = FMU3Slave(guid=token or self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="x")

    def log(self, env, status, category, message):
        self.messages.append((status, category.decode(), message.decode()))

    def instantiate(self, **kw):
        self.fmu.instantiate(logMessage=self.log, **kw)
        return self

    def raw(self, name, *args):
        """The status of a raw fmi3 call on this instance."""
        return getattr(self.fmu.dll, name)(self.fmu.component, *args)

    def last(self):
        return self.messages[-1][2] if self.messages else None


def test_fmi_versions_reads_the_option_and_refuses_others():
    assert fmi_versions("2") == (2,) and fmi_versions("3") == (3,) and fmi_versions("3,2") == (2, 3)
    for bad in ("4", "2,2", "", "fmi3"):
        with pytest.raises(ValueError, match="give 2, 3 or 2,3"):
            fmi_versions(bad)


def test_every_fmi3_fmu_validates_with_fmpy_and_declares_fmi3_types(fmus3):
    assert set(fmus3) == set(FMU_SOURCES)
    for name, path in fmus3.items():
        assert path == ROOT / "fmus" / "fmi3" / f"{name}.fmu"
        assert validate_fmu(str(path)) == [], name
        md = read_model_description(str(path))
        assert md.fmiVersion == "3.0" and md.coSimulation is not None and md.modelExchange is None
        assert [v.name for v in md.modelVariables if v.causality == "independent"] == ["time"]
        assert {v.type for v in md.modelVariables} <= {"Float64", "Int32", "Boolean", "String"}
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
        assert f"binaries/x86_64-linux/{name}.so" in names
        assert f"resources/fmi2/binaries/linux64/{name}.so" in names and "resources/fmi2/modelDescription.xml" in names
    md = read_model_description(str(fmus3["BeltDrive"]))
    i_ref = next(v for v in md.modelVariables if v.name == "i_ref")
    assert i_ref.type == "Float64" and i_ref.unit == "A" and i_ref.causality == "input"
    y = next(v for v in md.modelVariables if v.name == "y")
    assert y.unit == "m" and next(u for u in md.outputs if u.variable is y).dependencies == []


def test_the_same_sources_give_the_same_fmi3_fmu_and_it_is_not_stale(faulty3, tmp_path):
    again = build_fmu3(FAULTY, tmp_path)
    assert again.read_bytes() == faulty3.read_bytes()
    assert not is_stale3(FAULTY, tmp_path)
    (tmp_path / "Faulty.fmu").write_bytes(b"not a zip")
    assert is_stale3(FAULTY, tmp_path)


@pytest.mark.parametrize("loop", ["python", "native"])
def test_the_belt_loop_of_fmi3_builds_equals_the_fmi2_builds_bit_for_bit(fmus, fmus3, loop, monkeypatch):
    monkeypatch.setenv("COSIM_LOOP", loop)
    exp = get_experiment("belt-sigmoid")
    fmi2 = cosim.run_experiment(exp, stop_time=0.02).result
    fmi3 = cosim.run_experiment(replace(exp, fmus={c: str(fmus3[f]) for c, f in exp.fmus.items()}),
                                stop_time=0.02).result
    assert fmi3.names == fmi2.names and len(fmi3.time) == 201
    assert np.array_equal(fmi3.time, fmi2.time) and np.array_equal(fmi3.data, fmi2.data)
    assert np.max(np.abs(fmi3["AdalineSmc.u"])) > 0                         # the controller acted


@pytest.mark.parametrize("experiment, stop", [("belt-sigmoid", "0.02"), ("piezo-sine", "0.01")])
def test_cosim_run_fmi3_writes_the_result_csv_of_fmi2(fmus, fmus3, experiment, stop, tmp_path, capsys):
    runs = {}
    for version in ("2", "3"):
        assert main(["run", experiment, "--stop-time", stop, "--fmi", version, "--out", str(tmp_path / version)]) == 0
        runs[version] = json.loads((tmp_path / version / "metrics.json").read_text())
    capsys.readouterr()
    assert (tmp_path / "3" / "result.csv").read_bytes() == (tmp_path / "2" / "result.csv").read_bytes()
    assert {r["fmi_version"] for r in runs["3"]["provenance"]["fmus"].values()} == {"3.0"}
    assert all(Path(r["path"]).parent == ROOT / "fmus" / "fmi3" for r in runs["3"]["provenance"]["fmus"].values())
    # the parameters in effect, start values included, with their types (Float64 as float, Int32 as int)
    assert runs["3"]["provenance"]["parameters_in_effect"] == runs["2"]["provenance"]["parameters_in_effect"]
    assert runs["3"]["metrics"] == runs["2"]["metrics"]


@pytest.mark.parametrize("experiment", sorted(LOOPS))
def test_a_plain_fmpy_process_runs_the_fmi3_builds_exactly_as_our_master_runs_the_fmi2_builds(
        fmus, fmus3, fmpy_python, tmp_path, experiment):  # noqa: F811
    """A venv with only fmpy, its FMI 3.0 API, the loop a user writes (tests/hosts/plain_fmpy_loop.py)."""
    _, outputs = LOOPS[experiment]
    steps = 300
    master = _master(experiment, fmus, outputs)
    spec = _loop_spec(master, steps, outputs)
    spec["fmus"] = {c: str(fmus3[Path(p).stem]) for c, p in spec["fmus"].items()}
    spec["parameters"] = [[c, n, {"Real": "Float64", "Integer": "Int32"}.get(t, t), v]
                          for c, n, t, v in spec["parameters"]]
    assert_plain_equals_ours(_plain_fmpy(fmpy_python, spec, tmp_path), master.run(steps * master.step), steps,
                             outputs)


def test_a_model_exception_is_fmi3_error_with_its_message_and_the_instance_can_be_reset(faulty3):
    s = Slave(faulty3).instantiate()
    s.fmu.setFloat64([s.vr["t_fail"]], [0.02])
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    assert s.fmu.doStep(0.0, 0.01)[3] == 0.01
    assert s.fmu.doStep(0.01, 0.01)[3] == 0.02
    assert s.raw("fmi3DoStep", 0.02, 0.01, True, *step_out()) == 3   # not 4 (fatal)
    assert s.messages[-1] == (3, "logStatusError", "x: doStep at t = 0.02 s failed: RuntimeError: simulated sensor "
                              "fault at t = 0.0200 s (in step, faulty_fmu.py line 19)")
    assert s.raw("fmi3DoStep", 0.02, 0.01, True, *step_out()) == 3
    assert s.last().startswith("fmi3DoStep is not allowed in state error (allowed after fmi3ExitInitializationMode)")
    assert s.fmu.getFloat64([s.vr["y"]]) == [0.0]                          # getters stay allowed
    s.fmu.reset()                                                           # and the instance runs again
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    assert s.fmu.doStep(0.0, 0.01)[3] == 0.01
    s.fmu.terminate()
    s.fmu.freeInstance()


def step_out():
    """The four out-arguments of a raw fmi3DoStep call."""
    return [ctypes.byref(ctypes.c_bool()) for _ in range(3)] + [ctypes.byref(ctypes.c_double())]


def test_calls_out_of_order_unknown_instances_and_missing_functions_are_fmi3_errors(faulty3, capfd):
    s = Slave(faulty3).instantiate()
    vr1 = (ctypes.c_uint32 * 1)(s.vr["y"])
    value = (ctypes.c_double * 1)()
    assert s.raw("fmi3DoStep", 0.0, 0.01, True, *step_out()) == 3
    assert s.last() == "fmi3DoStep is not allowed in state instantiated (allowed after fmi3ExitInitializationMode)"
    assert s.raw("fmi3SetFloat64", vr1, 1, value, 1) == 3
    assert s.last() == "fmi3SetFloat64: outputs y are computed by the FMU: the host cannot set them"
    assert s.raw("fmi3GetFloat32", vr1, 1, (ctypes.c_float * 1)(), 1) == 3
    assert s.last().startswith("fmi3GetFloat32: this FMU has no variable of that type (value reference 2")
    assert s.raw("fmi3GetFloat32", vr1, 0, (ctypes.c_float * 1)(), 0) == 0   # nothing asked, nothing refused
    assert s.raw("fmi3EnterEventMode") == 3
    assert s.last() == "fmi3EnterEventMode: this FMU has no event mode (modelDescription.xml: hasEventMode is false)"
    assert s.raw("fmi3GetFloat64", vr1, 1, (ctypes.c_double * 2)(), 2) == 3
    assert "2 values for 1 value references" in s.last()
    assert s.raw("fmi3GetFloat64", (ctypes.c_uint32 * 1)(s.vr["time"]), 1, value, 1) == 3
    assert s.last() == (f"fmi3GetFloat64: value reference {s.vr['time']} is time, the independent variable, which "
                        "the FMU does not serve: the host knows it (the end of the last step)")
    assert s.fmu.dll.fmi3Terminate(None) == 3
    assert s.fmu.dll.fmi3DoStep(ctypes.c_void_p(12345), 0.0, 0.01, True, *step_out()) == 3
    err = capfd.readouterr().err
    assert "fmi3Terminate: the instance is NULL" in err
    assert "fmi3DoStep: the instance is not one of this FMU's instances in use" in err
    freed = s.fmu.component
    s.fmu.freeInstance()
    again = Slave(faulty3, unzipdir=s.unzipdir).instantiate()              # the same library, in use again
    assert again.fmu.component != freed
    assert s.fmu.dll.fmi3EnterInitializationMode(freed, False, 0.0, 0.0, False, 0.0) == 3
    assert "fmi3EnterInitializationMode: the instance is not one of this FMU's instances in use" in \
        capfd.readouterr().err
    again.fmu.enterInitializationMode()                                     # the new one is untouched
    again.fmu.freeInstance()


def test_instantiation_refuses_another_token_and_event_mode(faulty3):
    s = Slave(faulty3, token="{not-the-token}")
    with pytest.raises(Exception, match="Failed to instantiate"):
        s.instantiate()
    assert s.last().startswith("fmi3InstantiateCoSimulation: instantiationToken {not-the-token} is not the token "
                               "of this FMU, {")
    s = Slave(faulty3)
    with pytest.raises(Exception, match="Failed to instantiate"):
        s.instantiate(eventModeUsed=True)
    assert s.last() == ("fmi3InstantiateCoSimulation: eventModeUsed is true, but this FMU has no event mode "
                        "(modelDescription.xml: hasEventMode is false)")


def test_fmu_state_get_set_and_serialisation_round_trip(fmus3):
    s = Slave(fmus3["BeltDrive"]).instantiate()
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    i_ref, y = s.vr["i_ref"], s.vr["y"]
    h = 1e-4
    s.fmu.setFloat64([i_ref], [1.0])
    for k in range(5):
        s.fmu.doStep(k * h, h)
    state = s.fmu.getFMUState()
    ys = []
    for k in range(5, 10):
        s.fmu.doStep(k * h, h)
        ys.append(s.fmu.getFloat64([y])[0])
    assert ys[-1] > 0
    data = s.fmu.serializeFMUState(state)
    s.fmu.setFMUState(state)
    again = []
    for k in range(5, 10):
        s.fmu.doStep(k * h, h)
        again.append(s.fmu.getFloat64([y])[0])
    assert again == ys
    s.fmu.freeFMUState(state)
    restored = s.fmu.deserializeFMUState(data)
    s.fmu.setFMUState(restored)
    s.fmu.doStep(5 * h, h)
    assert s.fmu.getFloat64([y])[0] == ys[0]
    freed = ctypes.c_void_p(restored.value)
    s.fmu.freeFMUState(restored)
    assert restored.value is None                                           # the host's pointer is set to NULL
    assert s.raw("fmi3SetFMUState", freed) == 3                             # a freed state: refused, not used
    assert s.last().startswith("fmi3SetFMUState: the FMU state 0x") and s.last().endswith(
        "is not a live FMU state of this instance (freed by fmi3FreeFMUState, or not made by its fmi3GetFMUState or "
        "fmi3DeserializeFMUState)")
    s.fmu.freeInstance()


def test_int32_and_boolean_parameters_pass_through_the_front(fmus3):
    s = Slave(fmus3["AdalineSmc"]).instantiate()
    types = {v.name: v.type for v in s.md.modelVariables}
    assert types["activation"] == "Int32" and types["adapt_e_weights"] == "Boolean"
    s.fmu.setInt32([s.vr["activation"]], [1])
    s.fmu.setBoolean([s.vr["adapt_e_weights"]], [False])
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    assert s.fmu.getInt32([s.vr["activation"]]) == [1]
    assert s.fmu.getBoolean([s.vr["adapt_e_weights"], s.vr["anti_windup"]]) == [False, False]
    assert s.raw("fmi3SetInt32", (ctypes.c_uint32 * 1)(s.vr["activation"]), 1, (ctypes.c_int32 * 1)(0), 1) == 3
    assert s.last() == ("fmi3SetInt32: parameters activation are fixed after initialisation: set them before "
                        "fmi3ExitInitializationMode")
    s.fmu.freeInstance()


def test_cli_build_fmu_writes_both_versions_and_refuses_another(tmp_path, capsys):
    assert main(["build-fmu", str(ROOT / "tests" / "faulty_fmu.py") + ":Faulty", "--fmi", "2,3",
                 "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / "Faulty.fmu"), str(tmp_path / "fmi3" / "Faulty.fmu")]
    assert read_model_description(str(tmp_path / "fmi3" / "Faulty.fmu")).fmiVersion == "3.0"
    assert main(["build", "--fmi", "4", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == "cosim: error: --fmi '4': give 2, 3 or 2,3 (the FMI versions to build)"


def test_a_c_host_runs_the_fmi3_belt_drive_as_a_python_host_runs_its_fmi2_build(fmi3_host, fmus, fmus3,  # noqa: F811
                                                                                 tmp_path):
    """The C process has PATH, HOME and what ``cosim host-env`` prints, nothing else."""
    folder = extract(str(fmus3["BeltDrive"]), unzipdir=str(tmp_path / "BeltDrive"))
    md = read_model_description(str(fmus3["BeltDrive"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    h, n = 1e-4, 20
    done = subprocess.run([str(fmi3_host), folder, str(h), str(n), f"u:{vr['i_ref']}=1.5", f"y:{vr['y_true']}",
                           f"y:{vr['omega']}"], capture_output=True, text=True, env=_bare_env(), timeout=120)
    assert done.returncode == 0, done.stderr
    rows = np.loadtxt(io.StringIO(done.stdout), delimiter=",", skiprows=1)
    md2 = read_model_description(str(fmus["BeltDrive"]))
    vr2 = {v.name: v.valueReference for v in md2.modelVariables}
    fmu = FMU2Slave(guid=md2.guid, unzipDirectory=extract(str(fmus["BeltDrive"])), modelIdentifier="BeltDrive",
                    instanceName="x")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    ref = [[0.0, *fmu.getReal([vr2["y_true"], vr2["omega"]])]]
    for k in range(n):
        fmu.setReal([vr2["i_ref"]], [1.5])
        fmu.doStep(k * h, h)
        ref.append([(k + 1) * h, *fmu.getReal([vr2["y_true"], vr2["omega"]])])
    fmu.terminate()
    fmu.freeInstance()
    assert rows.shape == (n + 1, 3) and np.array_equal(rows, np.array(ref))
    assert rows[-1, 1] > 0
