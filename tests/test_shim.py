"""The status shim (fmu_runtime/status_shim.c): handles, call order, FMU states, log messages.

Every case drives one FMU through tests/fmu_probe.py in a fresh process, so a crash fails
its test, not the suite, and checks the statuses and what the host's logger got (and, for
a handle that is no instance, what went to stderr instead). The call order is the state
machine of FMI 2.0 co-simulation, section 4.2.4 of the standard: states instantiated,
initializationMode, stepComplete, stepFailed, terminated, error and fatal.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import read_model_description

from cosim.fmus.build import build_fmu, ensure_built
from cosim.fmus.sources import FmuSource, ROOT
from plant_models.belt_drive_fmu import BeltDrive

#: a test FMU whose doStep raises into pythonfmu: fmi2Fatal, and a message with category NULL
FATAL_FMU = '''"""An FMU whose doStep raises into pythonfmu's export library (test of the status shim)."""
from fmu_runtime.fmu_base import FmuShell, input_, output


class Fatal(FmuShell):
    variables = (input_("u", 0.0, "", "input"), output("y", 0.0, "", "the input"))

    def do_step(self, current_time, step_size):
        raise RuntimeError("raised into pythonfmu on purpose")
'''

#: a test FMU on FmuShell's own do_step whose model lets an exception escape it (no Exception: FmuShell
#: turns those into fmi2Error), so that it reaches the shim, which steps such an FMU itself
ESCAPING_FMU = '''"""An FMU whose model raises a KeyboardInterrupt out of FmuShell.do_step (test of the status shim)."""
from fmu_runtime.fmu_base import FmuShell, input_, output


class Escaping(FmuShell):
    variables = (input_("u", 0.0, "", "input"), output("y", 0.0, "", "the input"))

    def step(self, t, h):
        if t > 0.0:
            raise KeyboardInterrupt("pressed in the model on purpose")
        self.y = self.u
'''


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """The FMUs these tests drive, built from the current sources into a folder of their own."""
    out = tmp_path_factory.mktemp("shim_fmus")
    paths = ensure_built(["AdalineSmc", "BeltDrive", "Trajectory"], out)
    root = tmp_path_factory.mktemp("fatal_root")
    (root / "fmu_runtime").symlink_to(ROOT / "fmu_runtime", target_is_directory=True)
    (root / "shimtest").mkdir()
    (root / "shimtest" / "__init__.py").write_text("")
    (root / "shimtest" / "fatal_fmu.py").write_text(FATAL_FMU)
    (root / "shimtest" / "escaping_fmu.py").write_text(ESCAPING_FMU)
    paths["Fatal"] = build_fmu(FmuSource("Fatal", "shimtest/fatal_fmu.py", root=root), out)
    paths["Escaping"] = build_fmu(FmuSource("Escaping", "shimtest/escaping_fmu.py", root=root), out)
    return paths


def probe(path, scenario, env=None):
    """Run a scenario of tests/fmu_probe.py; its output, with the process's stderr under "stderr"."""
    proc = subprocess.run([sys.executable, "-m", "tests.fmu_probe", str(path)], input=json.dumps(scenario),
                          cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env={**os.environ, **(env or {})})
    assert proc.returncode == 0, f"the FMU crashed its host (exit {proc.returncode}): {proc.stderr[-2000:]}"
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["stderr"] = proc.stderr
    return out


def vr(path, *names):
    table = {v.name: v.valueReference for v in read_model_description(str(path)).modelVariables}
    return [table[n] for n in names]


def messages(out):
    return [m for _, m in out["log"]]


# --- 1. no NULL reaches the host's logger ---------------------------------------------------
def test_a_fatal_message_gets_the_standard_category_and_only_fmi2FreeInstance_is_allowed_after_it(fmus):
    """pythonfmu logs the exception with category NULL: the host gets logStatusFatal, the instance name.

    After fmi2Fatal every call but fmi2FreeInstance is refused, and fmi2FreeInstance does not
    give the instance to the export library (whose free would release its Python objects a
    second time: with Python's debug allocator that crashed the host)."""
    out = probe(fmus["Fatal"], {"calls": [["doStep"], ["terminate"], ["getReal", [1]], ["reset"], ["getFMUstate"],
                                          ["setReal", [0], [1.0]], ["freeInstance"]]},
                env={"PYTHONMALLOC": "debug"})
    assert out["init"] == "ok"
    assert out["calls"] == ["fatal", "error", "error", "error", "error", "error", "ok"]
    assert out["detail"][0] == ["fatal", "probe", "logStatusFatal"]
    assert "Fatal py exception encountered: [doStep]" in out["log"][0][1]
    assert "raised into pythonfmu on purpose" in out["log"][0][1]
    refused = messages(out)[1:]
    for call, message in zip(["fmi2Terminate", "fmi2GetReal", "fmi2Reset", "fmi2GetFMUstate", "fmi2SetReal"], refused):
        assert message.startswith(f"{call} is not allowed in state fatal ("), message
        assert "; fmi2DoStep returned fmi2Fatal: Fatal py exception encountered" in message
    assert len(refused) == 5
    assert all(d[1:] == ["probe", "logStatusError"] for d in out["detail"][1:])


def test_an_exception_escaping_the_do_step_the_shim_calls_is_fmi2fatal_naming_it_and_the_time(fmus):
    """The shim calls FmuShell's do_step itself: an exception out of it (a KeyboardInterrupt in the model)
    is fmi2Fatal with the exception's repr and the step's time, and only fmi2FreeInstance is allowed
    after it."""
    out = probe(fmus["Escaping"], {"steps": [{"h": 1e-3, "inputs": {"u": 2.5}, "repeat": 2}],
                                   "calls": [["getReal", [1]], ["doStep"], ["freeInstance"]]},
                env={"PYTHONMALLOC": "debug"})
    assert out["steps"] == ["ok", "fatal"]
    assert out["detail"][0] == ["fatal", "probe", "logStatusFatal"]
    assert out["log"][0][1] == ("fmi2DoStep at t = 0.001 s: the FMU's do_step raised "
                                "KeyboardInterrupt('pressed in the model on purpose')")
    assert out["calls"] == ["error", "error", "ok"] and out["values"] == []
    assert messages(out)[1].startswith("fmi2GetReal is not allowed in state fatal (")


def test_every_message_has_an_instance_name_and_a_category(fmus):
    out = probe(fmus["BeltDrive"], {"parameters": {"m_load": -1.0}, "steps": [{"h": 1e-4}]})
    assert out["init"] == "error" and out["log"]
    assert all(name == "probe" and category for _, name, category in out["detail"]), out["detail"]


# --- 1. fmi2Instantiate of an FMU folder without its Python module ---------------------------
def _altered_copy(fmu, tmp_path, alter):
    """An FMU file made from an unzipped copy of ``fmu`` after ``alter(resources)``."""
    import shutil
    import zipfile

    folder = tmp_path / "unzipped"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    alter(folder / "resources")
    path = tmp_path / Path(fmu).name
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for file in sorted(folder.rglob("*")):
            if file.is_file():
                z.write(file, file.relative_to(folder).as_posix())
    shutil.rmtree(folder)
    return path


def _rename_module(resources):
    (resources / "slavemodule.txt").write_text("no_such_module")


def _empty_list(resources):
    (resources / "slavemodule.txt").write_text("")


def _delete_entry(resources):
    entry = (resources / "slavemodule.txt").read_text().split("\n")[0]
    (resources / f"{entry}.py").unlink()


@pytest.mark.parametrize("alter, message", [
    (lambda r: (r / "slavemodule.txt").unlink(),
     r"fmi2Instantiate: /\S+/resources/slavemodule.txt does not exist: it names the FMU's Python module"),
    (_rename_module, r"fmi2Instantiate: /\S+/resources/no_such_module.py does not exist: "
                     r"resources/slavemodule.txt names the module no_such_module$"),
    (_delete_entry, r"fmi2Instantiate: /\S+/resources/smnfmi_Trajectory_\w+_entry.py does not exist: "
                    r"resources/slavemodule.txt names the module smnfmi_Trajectory_\w+_entry$"),
    (_empty_list, r"fmi2Instantiate: /\S+/resources/slavemodule.txt is empty: its first line must name"),
], ids=["slavemodule.txt deleted", "names a module that is not there", "its module deleted", "empty"])
def test_an_fmu_folder_without_its_python_module_is_refused_at_instantiate(fmus, tmp_path, alter, message):
    """pythonfmu's export library reads both files unchecked: it segfaulted the host in fmi2Instantiate."""
    import re

    out = probe(_altered_copy(fmus["Trajectory"], tmp_path, alter), {"init": False})
    assert out["instantiate"].startswith("failed"), out
    assert [status for status, _ in out["log"]] == ["error"]
    assert re.match(message, out["log"][0][1]), out["log"]


# --- 2. handles that are no instance --------------------------------------------------------
def test_calls_on_a_freed_instance_are_refused_on_stderr_never_a_crash(fmus):
    """doStep after fmi2FreeInstance used to segfault; now fmi2Error, and the freed host's logger is not called."""
    out = probe(fmus["BeltDrive"], {"steps": [{"h": 1e-4}],
                                    "calls": [["freeInstance"], ["doStep"], ["getReal", [27]], ["setReal", [26], [1.0]],
                                              ["getFMUstate"], ["terminate"], ["freeInstance"]]})
    assert out["calls"] == ["ok", "error", "error", "error", "error", "error", "ok"]
    assert out["log"] == []
    stale = f"the fmi2Component {hex(out['components'][0])} is not an instance of this FMU in use (freed by " \
            "fmi2FreeInstance, or never returned by fmi2Instantiate)"
    lines = out["stderr"].splitlines()
    for call in ["fmi2DoStep", "fmi2GetReal", "fmi2SetReal", "fmi2GetFMUstate", "fmi2Terminate"]:
        assert f"{call}: {stale}: refused with fmi2Error" in lines, out["stderr"]
    assert lines.count(f"fmi2FreeInstance: {stale}: refused") == 2     # the probe frees it once more


def test_a_pointer_fmi2Instantiate_never_returned_is_refused_and_the_instance_goes_on(fmus):
    out = probe(fmus["BeltDrive"], {"calls": [["bogusComponent", "doStep"], ["bogusComponent", "getReal"],
                                              ["bogusComponent", "setFMUstate"], ["bogusComponent", "freeInstance"],
                                              ["doStep"]]})
    assert out["calls"] == ["error", "error", "error", "ok", "ok"]
    assert out["log"] == []
    for call in ["fmi2DoStep", "fmi2GetReal", "fmi2SetFMUstate", "fmi2FreeInstance"]:
        assert f"{call}: the fmi2Component 0x" in out["stderr"]
    assert out["stderr"].count("is not an instance of this FMU in use") == 4


# --- 3. call order ------------------------------------------------------------------------
ORDER = [
    # name, scenario, statuses of the calls, the message of each refused call
    ("second exitInitializationMode mid-run: refused, the run goes on where it was",
     {"steps": [{"h": 1e-4, "repeat": 3}], "calls": [["exitInitializationMode"], ["doStep"]]},
     ["error", "ok"],
     ["fmi2ExitInitializationMode is not allowed in state stepComplete (allowed after fmi2EnterInitializationMode)"]),
    ("enterInitializationMode mid-run",
     {"steps": [{"h": 1e-4}], "calls": [["enterInitializationMode"], ["doStep"]]},
     ["error", "ok"],
     ["fmi2EnterInitializationMode is not allowed in state stepComplete (allowed after fmi2Instantiate or "
      "fmi2Reset, before fmi2EnterInitializationMode)"]),
    ("setupExperiment after initialisation",
     {"calls": [["setupExperiment"], ["doStep"]]},
     ["error", "ok"],
     ["fmi2SetupExperiment is not allowed in state stepComplete"]),
    ("doStep after terminate, terminate twice",
     {"steps": [{"h": 1e-4}], "calls": [["terminate"], ["doStep"], ["terminate"], ["getReal", [27]]]},
     ["ok", "error", "error", "ok"],
     ["fmi2DoStep is not allowed in state terminated (allowed after fmi2ExitInitializationMode)",
      "fmi2Terminate is not allowed in state terminated (allowed after fmi2ExitInitializationMode, in state "
      "stepComplete or stepFailed)"]),
    ("doStep and getReal before initialisation, doStep in initialization mode; the state stays",
     {"init": False, "calls": [["doStep"], ["getReal", [27]], ["setupExperiment"], ["enterInitializationMode"],
                               ["doStep"], ["exitInitializationMode"], ["doStepAt", 0.0, 1e-4]]},
     ["error", "error", "ok", "ok", "error", "ok", "ok"],
     ["fmi2DoStep is not allowed in state instantiated (allowed after fmi2ExitInitializationMode)",
      "fmi2GetReal is not allowed in state instantiated (allowed from fmi2EnterInitializationMode on",
      "fmi2DoStep is not allowed in state initializationMode (allowed after fmi2ExitInitializationMode)"]),
    ("a call that returns fmi2Error puts the instance into state error; fmi2Reset brings it back",
     {"steps": [{"h": 1e-4}], "calls": [["getInteger", [999]], ["doStep"], ["setReal", [26], [1.0]], ["getReal", [27]],
                                        ["reset"], ["setupExperiment"], ["enterInitializationMode"],
                                        ["exitInitializationMode"], ["doStepAt", 0.0, 1e-4]]},
     ["error", "error", "error", "ok", "ok", "ok", "ok", "ok", "ok"],
     ["getInteger: value references [999] are not Integer variables",
      "fmi2DoStep is not allowed in state error (allowed after fmi2ExitInitializationMode); fmi2GetInteger returned "
      "fmi2Error: probe: getInteger: value references [999] are not Integer variables",
      "fmi2SetReal is not allowed in state error (allowed in state instantiated, initializationMode or stepComplete)"]),
    ("a refused initialisation is state error: doStep says why",
     {"parameters": {"m_load": -2.0}, "calls": [["doStep"], ["terminate"]]},
     ["error", "error"],
     ["fmi2DoStep is not allowed in state error (allowed after fmi2ExitInitializationMode); "
      "fmi2ExitInitializationMode returned fmi2Error: probe: initialisation failed: m_load = -2.0 kg is out of range",
      "fmi2Terminate is not allowed in state error"]),
    ("fmi2Discard of doStep is state stepFailed: no doStep until a state is set; terminate allowed",
     {"steps": [{"h": 1e-4}], "calls": [["doStepAt", 1e-4, -1.0], ["doStep"], ["getReal", [27]], ["terminate"]]},
     ["discard", "error", "ok", "ok"],
     ["communication step -1.0 s must be finite and > 0",
      "fmi2DoStep is not allowed in state stepFailed (allowed after fmi2ExitInitializationMode); fmi2DoStep returned "
      "fmi2Discard: probe: communication step -1.0 s must be finite and > 0"]),
    ("after fmi2Discard, fmi2SetFMUstate to a state saved before the step lets the run go on",
     {"steps": [{"h": 1e-4}], "calls": [["getFMUstate"], ["doStepAt", 1e-4, -1.0], ["setFMUstate", 0], ["doStep"]]},
     ["ok", "discard", "ok", "ok"],
     ["communication step -1.0 s must be finite and > 0"]),
]


@pytest.mark.parametrize("name, scenario, statuses, refusals", ORDER, ids=[c[0] for c in ORDER])
def test_calls_out_of_order_are_refused_and_leave_the_state(fmus, name, scenario, statuses, refusals):
    out = probe(fmus["BeltDrive"], scenario)
    assert out["calls"] == statuses
    got = messages(out)[-len(refusals):] if refusals else []
    assert len(messages(out)) >= len(refusals), out["log"]
    for message, expected in zip(got, refusals):
        assert expected in message, (expected, out["log"])


# --- 3. which variables the host may set, in which state -----------------------------------
def test_outputs_are_never_set_parameters_only_before_initialisation_inputs_whenever_set_is_allowed(fmus):
    path = fmus["AdalineSmc"]
    C, activation, adapt, y, u = vr(path, "C", "activation", "adapt_e_weights", "y", "u")
    out = probe(path, {"init": False, "calls": [
        ["setReal", [C, y], [12.0, 1e-3]], ["setInteger", [activation], [1]],             # instantiated
        ["setupExperiment"], ["enterInitializationMode"],
        ["setReal", [C, y], [13.0, 2e-3]], ["setBoolean", [adapt], [False]],             # initializationMode
        ["exitInitializationMode"], ["getFMUstate"],
        ["setReal", [y], [3e-3]], ["doStep"], ["getReal", [C, u, y]],                    # stepComplete
        ["setReal", [C, u, y], [99.0, 5.0, 4e-3]], ["getReal", [C, u, y]],               # refused: state error
        ["setFMUstate", 0], ["setInteger", [activation], [0]],
        ["setFMUstate", 0], ["setReal", [999], [1.0]],                                   # left to the FMU
        ["setFMUstate", 0], ["terminate"], ["setReal", [y], [1.0]]]})
    assert out["calls"] == ["ok"] * 11 + ["error", "ok", "ok", "error", "ok", "error", "ok", "ok", "error"]
    assert out["values"][0] == out["values"][1] and out["values"][0][::2] == [13.0, 3e-3]   # nothing was set
    assert messages(out) == [
        "fmi2SetReal: outputs u are computed by the FMU: the host cannot set them; parameters C are fixed after "
        "initialisation: set them before fmi2ExitInitializationMode",
        "fmi2SetInteger: parameters activation are fixed after initialisation: set them before "
        "fmi2ExitInitializationMode",
        "probe: setReal: value references [999] are not Real variables",
        "fmi2SetReal is not allowed in state terminated (allowed in state instantiated, initializationMode or "
        "stepComplete)"]


def test_an_output_is_not_set_before_initialisation_either(fmus):
    path = fmus["Trajectory"]
    y, shape = vr(path, "y", "shape")
    out = probe(path, {"init": False, "calls": [["setInteger", [shape], [1]], ["setReal", [y], [1.0]]]})
    assert out["calls"] == ["ok", "error"]
    assert messages(out) == ["fmi2SetReal: outputs y are computed by the FMU: the host cannot set them"]


def test_a_parked_instance_comes_back_in_state_instantiated(fmus):
    """The third instance of one name and folder is the second, parked and reset: it starts anew.

    Its handle is new: a handle is never given out twice (a stale one stays stale)."""
    out = probe(fmus["BeltDrive"], {"steps": [{"h": 1e-4}], "calls": [
        ["terminate"], ["freeInstance"],
        ["instantiate"], ["setupExperiment"], ["enterInitializationMode"], ["exitInitializationMode"], ["terminate"],
        ["freeInstance"],
        ["instantiate"], ["doStep"], ["setupExperiment"], ["enterInitializationMode"], ["exitInitializationMode"],
        ["doStepAt", 0.0, 1e-4]]})
    assert len(set(out["components"])) == 3           # a new handle each time, though the instance is reused
    assert out["calls"] == ["ok"] * 9 + ["error"] + ["ok"] * 4
    assert messages(out) == ["fmi2DoStep is not allowed in state instantiated (allowed after "
                             "fmi2ExitInitializationMode)"]


# --- 4. FMU states ----------------------------------------------------------------------------
NOT_LIVE = "is not a live FMU state of this instance (freed by fmi2FreeFMUstate, or not made by its " \
           "fmi2GetFMUstate or fmi2DeSerializeFMUstate)"


def test_free_fmu_state_sets_the_pointer_to_null_and_a_freed_state_is_refused(fmus):
    """fmi2SetFMUstate with a freed state used to abort the host; each refusal is state error, left by a live state."""
    out = probe(fmus["BeltDrive"], {"steps": [{"h": 1e-4}], "calls": [
        ["getFMUstate"], ["copyFMUstate", 0], ["getFMUstate"], ["freeFMUstate", 0],
        ["setFMUstate", 1], ["setFMUstate", 2], ["serializedSize", 1], ["setFMUstate", 2], ["serializeInto", 1, 4096],
        ["setFMUstate", 2], ["freeFMUstate", 1], ["setFMUstate", 2], ["freeFMUstate", 0], ["doStep"]]})
    assert out["states"][0] is None and out["states"][1] and out["states"][2]
    assert out["calls"] == ["ok", "ok", "ok", "ok", "error", "ok", "error", "ok", "error", "ok", "error", "ok", "ok",
                            "ok"]
    freed = hex(out["states"][1])
    assert messages(out) == [f"{call}: the FMU state {freed} {NOT_LIVE}" for call in
                             ["fmi2SetFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
                              "fmi2FreeFMUstate"]]


def test_get_fmu_state_into_a_live_state_replaces_it(fmus):
    """FMI 2.0: fmi2GetFMUstate with *state a live state reuses it; the old one is no longer live."""
    out = probe(fmus["BeltDrive"], {"steps": [{"h": 1e-4}], "calls": [
        ["getFMUstate"], ["copyFMUstate", 0], ["doStepAt", 1e-4, 1e-4], ["getFMUstateInto", 0],
        ["doStepAt", 2e-4, 1e-4], ["setFMUstate", 0], ["doStepAt", 2e-4, 1e-4], ["setFMUstate", 1]]})
    assert out["calls"] == ["ok", "ok", "ok", "ok", "ok", "ok", "ok", "error"]
    assert out["states"][0] != out["states"][1]    # the new state is made before the old one is freed
    assert messages(out) == [f"fmi2SetFMUstate: the FMU state {hex(out['states'][1])} {NOT_LIVE}"]


def test_a_state_never_made_or_of_a_freed_instance_is_refused(fmus):
    out = probe(fmus["BeltDrive"], {"calls": [
        ["bogusFMUstate"], ["setFMUstate", 0], ["getFMUstate"], ["copyFMUstate", 1], ["freeInstance"],
        ["instantiate"], ["setFMUstate", 2], ["serializedSize", 2]]})
    assert out["calls"] == ["ok", "error", "ok", "ok", "ok", "ok", "error", "error"]
    assert messages(out) == [f"fmi2SetFMUstate: the FMU state {hex(out['states'][0])} {NOT_LIVE}",
                             f"fmi2SetFMUstate: the FMU state {hex(out['states'][2])} {NOT_LIVE}",
                             f"fmi2SerializedFMUstateSize: the FMU state {hex(out['states'][2])} {NOT_LIVE}"]


def test_set_fmu_state_restores_the_call_order_state_it_was_taken_in(fmus):
    out = probe(fmus["BeltDrive"], {"init": False, "calls": [
        ["getFMUstate"],                                                  # 0: instantiated
        ["setupExperiment"], ["enterInitializationMode"], ["exitInitializationMode"],
        ["doStepAt", 0.0, 1e-4], ["getFMUstate"],                         # 1: stepComplete at t = 0.1 ms
        ["terminate"], ["doStepAt", 1e-4, 1e-4],
        ["setFMUstate", 1], ["doStepAt", 1e-4, 1e-4],                     # stepComplete again
        ["setFMUstate", 0], ["doStepAt", 0.0, 1e-4], ["setupExperiment"]]})   # instantiated again
    assert out["calls"] == ["ok", "ok", "ok", "ok", "ok", "ok", "ok", "error", "ok", "ok", "ok", "error", "ok"]
    assert messages(out) == [
        "fmi2DoStep is not allowed in state terminated (allowed after fmi2ExitInitializationMode)",
        "fmi2DoStep is not allowed in state instantiated (allowed after fmi2ExitInitializationMode)"]


def test_a_deserialised_state_is_step_complete_if_it_was_initialised_instantiated_if_not(fmus):
    out = probe(fmus["BeltDrive"], {"init": False, "calls": [
        ["getFMUstate"], ["serialize", 0],                                 # blob 0: instantiated
        ["setupExperiment"], ["enterInitializationMode"], ["exitInitializationMode"], ["doStepAt", 0.0, 1e-4],
        ["getFMUstate"], ["serialize", 1],                                 # blob 1: stepComplete at t = 0.1 ms
        ["reset"], ["deSerializeBlob", 1], ["setFMUstate", 2], ["doStepAt", 1e-4, 1e-4],
        ["deSerializeBlob", 0], ["setFMUstate", 3], ["doStepAt", 2e-4, 1e-4]]})
    assert out["calls"] == ["ok"] * 14 + ["error"]
    assert '"_initialized": false' in out["blobs"][0] and '"_initialized": true' in out["blobs"][1]
    assert messages(out) == ["fmi2DoStep is not allowed in state instantiated (allowed after "
                             "fmi2ExitInitializationMode)"]


# --- 5. serialising into a buffer too small ----------------------------------------------------
def test_serialise_into_a_buffer_smaller_than_the_state_is_an_error_with_both_sizes(fmus):
    out = probe(fmus["BeltDrive"], {"steps": [{"h": 1e-4}], "calls": [
        ["getFMUstate"], ["serializedSize", 0], ["serializeInto", 0, 10], ["setFMUstate", 0], ["serialize", 0]]})
    assert out["calls"] == ["ok", "ok", "error", "ok", "ok"]
    size = out["sizes"][0]
    assert size == len(out["blobs"][0].encode()) > 10
    assert messages(out) == [f"fmi2SerializeFMUstate: the buffer holds 10 bytes, the serialised FMU state needs "
                             f"{size} (fmi2SerializedFMUstateSize)"]


def test_serialise_into_a_larger_buffer_copies_the_state_only(fmus):
    out = probe(fmus["BeltDrive"], {"calls": [["getFMUstate"], ["serializedSize", 0], ["serializeInto", 0, 100000],
                                              ["serializeInto", 0, 0]]})
    assert out["calls"] == ["ok", "ok", "ok", "error"]
    assert f"the buffer holds 0 bytes, the serialised FMU state needs {out['sizes'][0]}" in messages(out)[0]


# --- 6. deserialised bytes that are no state of this FMU -----------------------------------------
def _state_json(path, drop=(), extra=None):
    """A serialised BeltDrive state before initialisation, as fmu_base writes one (every variable at its
    row's start value), edited."""
    md = read_model_description(str(path))
    start = {row.name: row.start for row in BeltDrive.variables}
    state = {v.name: start[v.name] for v in md.modelVariables}
    state.update({"_initialized": False, "_t0": 0.0, "_t": 0.0, "_internal": None})
    for k in drop:
        del state[k]
    state.update(extra or {})
    return json.dumps(state)


@pytest.mark.parametrize("case", ["foreign key", "format key", "unknown key", "missing key", "complete"])
def test_deserialised_bytes_must_have_exactly_the_keys_of_a_state(fmus, case):
    """{"do_step": 0} used to become an attribute that hid the method: the host crashed at doStep.

    Refused at fmi2DeSerializeFMUstate (it was at fmi2SetFMUstate): the instance is in state error,
    and a live state lets it go on."""
    path = fmus["BeltDrive"]
    text = {"foreign key": '{"do_step": 0}', "format key": '{"%s%n 50%": 0}',
            "unknown key": _state_json(path, extra={"do_step": 0}),
            "missing key": _state_json(path, drop=["m_load", "_t"]), "complete": _state_json(path)}[case]
    if case == "complete":                           # a state before initialisation: state instantiated
        out = probe(path, {"steps": [{"h": 1e-4}], "calls": [
            ["getFMUstate"], ["deSerialize", text], ["setFMUstate", 1], ["doStep"], ["setFMUstate", 0], ["doStep"]]})
        assert out["calls"] == ["ok", "ok", "ok", "error", "ok", "ok"]
        assert messages(out) == ["fmi2DoStep is not allowed in state instantiated (allowed after "
                                 "fmi2ExitInitializationMode)"]
        return
    out = probe(path, {"steps": [{"h": 1e-4}], "calls": [
        ["getFMUstate"], ["deSerialize", text], ["doStep"], ["setFMUstate", 0], ["doStep"]]})
    assert out["calls"] == ["ok", "error", "error", "ok", "ok"]
    refused = messages(out)[0]
    assert refused.startswith("fmi2DeSerializeFMUstate: the bytes are not a serialised FMU state of BeltDrive "
                              "(not the keys of a state of BeltDrive: "), refused
    if case == "foreign key":
        assert "unknown keys 'do_step'; missing keys 'Kt', 'J_m'," in refused and "'_internal')" in refused
    elif case == "format key":                       # the message is text, never a printf format
        assert "unknown keys '%s%n 50%'; missing keys 'Kt'," in refused
    elif case == "unknown key":
        assert refused.endswith("unknown keys 'do_step')")
    else:
        assert refused.endswith("missing keys 'm_load', '_t')")
    assert messages(out)[1].startswith("fmi2DoStep is not allowed in state error")


def test_without_the_shim_a_state_of_other_types_is_refused_at_set_fmu_state(fmus, tmp_path):
    """pythonfmu's export library alone: fmi2DeSerializeFMUstate cannot refuse, fmi2SetFMUstate logs why
    and the next doStep is refused with it (it used to accept "_initialized": "yes")."""
    from tests.test_value_buffer import _without_shim

    plain = _without_shim(fmus["BeltDrive"], tmp_path / "BeltDrive.fmu")
    text = _state_json(plain, extra={"_initialized": "yes"})
    out = probe(plain, {"steps": [{"h": 1e-4}], "calls": [["deSerialize", text], ["setFMUstate", 0], ["doStep"]]})
    assert out["calls"] == ["ok", "ok", "discard"]
    assert messages(out) == [
        "probe: fmi2SetFMUstate failed: the bytes given to fmi2DeSerializeFMUstate are not a serialised FMU state of "
        "BeltDrive ('_initialized' is \"yes\", not true or false)",
        "probe: doStep refused: fmi2SetFMUstate failed: the bytes given to fmi2DeSerializeFMUstate are not a "
        "serialised FMU state of BeltDrive ('_initialized' is \"yes\", not true or false)"]


def test_without_the_shim_the_fmu_refuses_to_set_an_output(fmus, tmp_path):
    """The FMU shell itself refuses outputs (the shim does before it): pythonfmu alone used to set y_true."""
    from tests.test_value_buffer import _without_shim

    plain = _without_shim(fmus["BeltDrive"], tmp_path / "BeltDrive.fmu")
    y_true, = vr(plain, "y_true")
    out = probe(plain, {"steps": [{"h": 1e-4}], "calls": [["getReal", [y_true]], ["setReal", [y_true], [5.0]],
                                                            ["getReal", [y_true]]]})
    assert out["calls"] == ["ok", "ok", "ok"]                        # pythonfmu alone cannot return an error
    assert out["values"][1] == out["values"][0] != [5.0]
    assert messages(out) == ["probe: setReal: outputs y_true are computed by the FMU: the host cannot set them"]
