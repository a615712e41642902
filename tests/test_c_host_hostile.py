"""A hostile C host (tests/c_host/hostile_host.c) against the status shim: a status and a message, never a crash.

Each case runs the host in its own process with only ``cosim host-env``'s environment, so a crash
fails its test (the host's exit code), and reads what it printed: the statuses of its calls and
the messages its logger got. The cases: resource locations of every form (the export library
crashed the host on all but ``file:///``), wrong GUIDs and setters of outputs whatever the
location, stale handles whose address could come back, fmi2FreeInstance from inside the logger and
from another thread during a doStep, fmi2SetString with bytes that are not UTF-8, deserialised
states whose values have other types than the FMU's, and the state rules of the fmi2Get*Status
calls.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path
from urllib.parse import quote

import pytest
from fmpy import extract, read_model_description

from cosim.fmus.build import build_fmu
from cosim.fmus.sources import FmuSource, ROOT
from plant_models.belt_drive_fmu import BeltDrive
from tests.test_c_host_loop import _bare_env
from tests.test_c_host_pervar import compile_host

#: a test FMU with an output of every type and a String parameter (none of the project's FMUs has them)
TYPED_FMU = '''"""An FMU with outputs of every FMI type (test of the status shim)."""
from fmu_runtime.fmu_base import FmuShell, input_, output, parameter


class Typed(FmuShell):
    variables = (parameter("label", "none", "", "a text"), input_("u", 0.0, "", "input"),
                 output("y", 0.0, "", "the input"), output("count", 0, "", "steps made"),
                 output("positive", False, "", "the input is > 0"), output("name", "", "", "the label"))

    def step(self, t, h):
        self.y = self.u
        self.count += 1
        self.positive = self.u > 0
        self.name = self.label
'''


@pytest.fixture(scope="module")
def hostile_host(tmp_path_factory):
    return compile_host("hostile_host.c", tmp_path_factory.mktemp("hostile_host") / "hostile_host")


@pytest.fixture(scope="module")
def folders(fmus, tmp_path_factory):
    """Unzipped FMU folders: BeltDrive, Typed, and BeltDrive again in a folder with a space in its path."""
    out = tmp_path_factory.mktemp("hostile_fmus")
    root = tmp_path_factory.mktemp("typed_root")
    (root / "fmu_runtime").symlink_to(ROOT / "fmu_runtime", target_is_directory=True)
    (root / "shimtest").mkdir()
    (root / "shimtest" / "__init__.py").write_text("")
    (root / "shimtest" / "typed_fmu.py").write_text(TYPED_FMU)
    typed = build_fmu(FmuSource("Typed", "shimtest/typed_fmu.py", root=root), out)
    folders = {}
    for name, path, where in [("BeltDrive", fmus["BeltDrive"], "BeltDrive"), ("Typed", typed, "Typed"),
                              ("spaced", fmus["BeltDrive"], "with space/BeltDrive")]:
        folder = out / where
        extract(str(path), unzipdir=str(folder))
        folders[name] = folder
    return folders


def run(host, folder: Path, scenario: str, *args, guid: str | None = None, env=None) -> list[str]:
    """The lines the host printed; its exit code must be 0 (a crash fails the test)."""
    md = read_model_description(str(folder / "modelDescription.xml"))
    done = subprocess.run([str(host), str(folder), md.coSimulation.modelIdentifier, guid or md.guid, scenario,
                           *map(str, args)], env={**_bare_env(), **(env or {})}, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, f"the host ended with {done.returncode}: {done.stdout[-3000:]} {done.stderr[-2000:]}"
    return done.stdout.splitlines()


def vr(folder: Path, name: str) -> int:
    md = read_model_description(str(folder / "modelDescription.xml"))
    return next(v.valueReference for v in md.modelVariables if v.name == name)


def results(lines, tag=" -> "):
    """The result lines (not the logger's), as {what: result}."""
    return dict(line.split(tag, 1) for line in lines if tag in line and not line.startswith("log "))


# --- row 6: resource locations ----------------------------------------------------------------
def test_every_form_of_a_correct_resource_location_works(hostile_host, folders):
    """Plain path, file:/, file:///, file://localhost/, any case of scheme and host, percent-encoded."""
    res = folders["BeltDrive"] / "resources"
    spaced = folders["spaced"] / "resources"
    forms = [str(res), f"{res}/", f"file:{res}", f"file://{res}", f"file://localhost{res}", f"FILE://{res}",
             f"File://LocalHost{res}", "file://" + str(res).replace("resources", "%72esour%63es"),
             f"file://{quote(str(spaced))}", str(spaced),
             "file:///" + "".join(f"%{b:02X}" for b in str(spaced)[1:].encode())]     # every byte encoded
    got = results(run(hostile_host, folders["BeltDrive"], "instantiate", *forms))
    assert got == {form: "ok 0 0 0 0" for form in forms}


def test_a_location_that_is_no_resources_folder_is_refused_naming_it(hostile_host, folders, tmp_path):
    """Each used to be a SIGSEGV inside pythonfmu's export library."""
    res = folders["BeltDrive"] / "resources"
    bare = tmp_path / "bare" / "resources"                       # beside its modelDescription.xml, no module
    bare.mkdir(parents=True)
    shutil.copy(folders["BeltDrive"] / "modelDescription.xml", bare.parent)
    cases = {
        str(tmp_path / "missing"): f"the folder {tmp_path / 'missing'} does not exist",
        f"file://{tmp_path}/missing": f"the folder {tmp_path / 'missing'} does not exist",
        str(bare): f"fmi2Instantiate: {bare}/slavemodule.txt does not exist: it names the FMU's Python module",
        str(tmp_path): f"fmi2Instantiate: {tmp_path}/slavemodule.txt does not exist",
        "http://example.com/resources": "is not a file URI: give file:///path/to/resources or the folder's path",
        f"file://hostonly{res}": "names the host 'hostonly': only a folder on this machine can be read",
        "file://hostonly": "names the host 'hostonly'",
        "": "fmuResourceLocation is empty",
        f"FILE:///{tmp_path}/missing": "does not exist",
        "file:resources": "is not an absolute file URI",
        f"file://{res}%zz": "has '%zz', which is no percent-encoded character",
        f"file://{res}%00": "has '%00', which is no percent-encoded character",
        f"file://{res}/slavemodule.txt": "is not a folder",
    }
    lines = run(hostile_host, folders["BeltDrive"], "instantiate", *cases)
    assert results(lines) == {location: "null" for location in cases}
    logged = [line for line in lines if line.startswith("log ")]
    assert len(logged) == len(cases), lines
    for (location, reason), line in zip(cases.items(), logged):
        assert line.startswith("log 3 fmi2Instantiate: "), line
        assert reason in line, (reason, line)
        if location and "slavemodule.txt does not exist" not in reason:     # that one names the file
            assert f"fmuResourceLocation '{location}'" in line, line


# --- row 7: wrong GUIDs and outputs, on every path ---------------------------------------------
def test_a_wrong_guid_is_refused_whatever_the_form_of_the_location(hostile_host, folders):
    res = folders["BeltDrive"] / "resources"
    forms = [str(res), f"file:{res}", f"file://{res}", f"file://localhost{res}"]
    lines = run(hostile_host, folders["BeltDrive"], "instantiate", *forms, guid="{not-this-one}")
    assert results(lines) == {form: "null" for form in forms}
    guid = read_model_description(str(folders["BeltDrive"] / "modelDescription.xml")).guid
    assert [line for line in lines if line.startswith("log ")] == \
        [f"log 3 fmi2Instantiate: fmuGUID {{not-this-one}} is not the GUID of this FMU, {guid}"] * len(forms)


def _setters(host, folder, form, names):
    """The status of setting each variable (by name) in state instantiated and stepComplete; the messages."""
    md = read_model_description(str(folder / "modelDescription.xml"))
    kinds = {v.name: f"{v.type[0]}:{v.valueReference}" for v in md.modelVariables}
    location = str(folder / "resources") if form == "plain path" else f"file://{folder}/resources"
    lines = run(host, folder, "setters", location, *(kinds[n] for n in names))
    got = results(lines)
    return ({(n, state): got[f"{kinds[n]} {state}"] for n in names for state in ("instantiated", "stepComplete")},
            [line for line in lines if line.startswith("log ")])


def test_every_setter_refuses_outputs_and_takes_inputs_whatever_the_location(hostile_host, folders):
    """fmi2SetReal of y_true through a plain-path location used to return fmi2OK.

    Inputs are taken in both states: BeltDrive's i_ref through the shared values, the Typed FMU's u too."""
    calls = {"y": "fmi2SetReal", "count": "fmi2SetInteger", "positive": "fmi2SetBoolean", "name": "fmi2SetString",
             "y_true": "fmi2SetReal"}
    for form in ("plain path", "file URI"):
        for fmu, names in [("Typed", ["y", "count", "positive", "name"]), ("BeltDrive", ["y_true"])]:
            statuses, logged = _setters(hostile_host, folders[fmu], form, names)
            assert set(statuses.values()) == {"3"}, (form, statuses)
            assert logged == [f"log 3 {calls[n]}: outputs {n} are computed by the FMU: the host cannot set them"
                              for n in names for _ in range(2)]
        for fmu, name in [("BeltDrive", "i_ref"), ("Typed", "u")]:
            statuses, logged = _setters(hostile_host, folders[fmu], form, [name])
            assert set(statuses.values()) == {"0"} and logged == [], (form, statuses, logged)


# --- row 8: stale handles ---------------------------------------------------------------------
def test_a_freed_handle_stays_stale_when_its_instance_and_address_come_back(hostile_host, folders):
    """200 cycles of one instance name: the shim reuses the parked instance, never its handle.

    Before, 199 new instances had a freed instance's address, and a call on a stale handle acted on
    the live instance with fmi2OK (its input became 9)."""
    belt = folders["BeltDrive"]
    lines = run(hostile_host, belt, "stale", 200, f"file://{belt}/resources", vr(belt, "i_ref"), vr(belt, "y_true"))
    assert lines == ["distinct 200 of 200; the live handle among the freed 0; calls on freed handles answered 0 of 600",
                     "live input 0.5 (status 0); live doStep 0"]


# --- row 9: fmi2FreeInstance during a call ------------------------------------------------------
def test_free_instance_from_inside_the_logger_is_done_at_the_end_of_the_call(hostile_host, folders):
    """During a doStep that fails (the FMU's message) and a call the shim refuses (its own): a SIGSEGV before."""
    belt = folders["BeltDrive"]
    lines = run(hostile_host, belt, "free-in-logger", f"file://{belt}/resources", env={"PYTHONMALLOC": "debug"})
    assert lines == [
        "log 2 freed_in_logger: communication step -1.0 s must be finite and > 0", "freed in the logger",
        "failing doStep -> 2", "doStep on the freed handle -> 3", "instantiated again -> 0 0 0 0",
        "log 3 fmi2DoStep is not allowed in state instantiated (allowed after fmi2ExitInitializationMode)",
        "freed in the logger", "doStep before initialisation -> 3", "setup on the freed handle -> 3"]


def test_free_instance_while_another_thread_steps_waits_for_the_step(hostile_host, folders):
    """The second thread's doStep is held in the logger while the main thread frees: before, glibc aborted
    ("malloc_consolidate(): unaligned fastbin chunk detected") in 4 of 5 runs with Python's debug allocator."""
    belt = folders["BeltDrive"]
    lines = run(hostile_host, belt, "free-while-stepping", f"file://{belt}/resources", 5,
                env={"PYTHONMALLOC": "debug"})
    assert sorted(lines) == sorted(["log 2 stepping: communication step -1.0 s must be finite and > 0",
                                    "doStep on the second thread returned 2",
                                    "freed; the doStep in progress had left the logger: yes",
                                    "a call on the freed handle -> 3"] * 5)


# --- row 10: strings and deserialised states -----------------------------------------------------
def test_set_string_of_bytes_that_are_not_utf8_is_an_error_naming_the_variable(hostile_host, folders):
    """It was fmi2Fatal with "'Typed' object has no attribute 'set_string'"-like messages."""
    typed = folders["Typed"]
    lines = run(hostile_host, typed, "setstring", f"file://{typed}/resources", vr(typed, "label"))
    assert lines == ["log 3 fmi2SetString: the value of label is not UTF-8 text (byte 0xe9 at offset 3): give UTF-8",
                     "not UTF-8 -> 3",
                     "log 3 fmi2SetString: the value of label is NULL: give a string", "NULL -> 3",
                     "UTF-8 -> 0"]


def _state(folder, **changes) -> dict:
    """A serialised BeltDrive state before initialisation, as fmu_base writes one (every variable at its
    row's start value), with ``changes``."""
    md = read_model_description(str(folder / "modelDescription.xml"))
    start = {row.name: row.start for row in BeltDrive.variables}
    state = {v.name: start[v.name] for v in md.modelVariables}
    state.update({"_initialized": False, "_t0": 0.0, "_t": 0.0, "_internal": None}, **changes)
    return state


BAD_STATES = {
    "_initialized yes": ({"_initialized": "yes"}, "'_initialized' is \"yes\", not true or false"),
    "quantize null": ({"quantize": None}, "'quantize' is null, not true or false"),
    "m_load NaN": ({"m_load": float("nan")}, "'m_load' is NaN, not a finite number"),
    "substeps 2.5": ({"substeps": 2.5}, "'substeps' is 2.5, not a whole number from -2147483648 to 2147483647"),
    "substeps 2**40": ({"substeps": 2**40}, "'substeps' is 1099511627776, not a whole number"),
    "_t a string": ({"_t": "0"}, "'_t' is \"0\", not a finite number"),
    "m_load true": ({"m_load": True}, "'m_load' is true, not a finite number"),
    "_internal while not initialised": ({"_internal": [1.0]},
                                        "'_internal' is not null in a state that is not initialised"),
}


def test_a_deserialised_state_whose_values_are_not_the_fmus_types_is_refused_at_deserialise(hostile_host, folders,
                                                                                              tmp_path):
    """Such states were accepted, and later calls failed (or the model ran on a null)."""
    belt = folders["BeltDrive"]
    files = []
    for i, (changes, _) in enumerate(BAD_STATES.values()):
        files.append(tmp_path / f"bad{i}.json")
        files[-1].write_text(json.dumps(_state(belt, **changes)))
    good = tmp_path / "good.json"
    good.write_text(json.dumps(_state(belt)))
    lines = run(hostile_host, belt, "deserialize", f"file://{belt}/resources", *files, good)
    got = results(lines)
    assert [got[str(f)] for f in files] == ["3 -1 3"] * len(files)       # refused; no state; doStep in state error
    assert got[str(good)] == "0 0 3"                                        # a state before initialisation
    logged = [line for line in lines if line.startswith("log ")]
    refusals = [line for line in logged if "fmi2DeSerializeFMUstate: " in line]
    assert len(refusals) == len(files), logged
    for (_, reason), line in zip(BAD_STATES.values(), refusals):
        assert line.startswith("log 3 fmi2DeSerializeFMUstate: the bytes are not a serialised FMU state of BeltDrive "
                               f"({reason}"), (reason, line)
    assert logged[-1] == "log 3 fmi2DoStep is not allowed in state instantiated (allowed after " \
                         "fmi2ExitInitializationMode)"


# --- the state rules of fmi2Get*Status ----------------------------------------------------------------
def test_the_status_calls_are_answered_after_initialisation_and_refused_before_and_in_state_error(hostile_host,
                                                                                                 folders):
    """FMI 2.0, section 4.2.4: fmi2Get*Status in stepComplete, stepFailed and terminated only.

    The export library answered each with fmi2Error ("FMI function not supported"), which put the
    instance into state error; the shim answers them: fmi2LastSuccessfulTime and fmi2Terminated
    (false), fmi2Discard with a message for the kinds this FMU has no value of."""
    belt = folders["BeltDrive"]
    lines = run(hostile_host, belt, "status", f"file://{belt}/resources", 999)
    got = results(lines, ": ")
    refused, answered = "3 3 3 3 3 time -1 terminated -1", "2 0 2 0 2 time {} terminated 0"
    assert {k: v for k, v in got.items() if not k.startswith("log")} == {
        "instantiated": refused, "initializationMode": refused, "stepComplete": answered.format(0),
        "stepComplete after a step": answered.format(0.0001), "stepFailed": answered.format(0.0001),
        "terminated": answered.format(0.0001), "error": refused}
    calls = ["fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus",
             "fmi2GetStringStatus"]
    logged = [line for line in lines if line.startswith("log ")]
    for state in ("instantiated", "initializationMode", "error"):
        for call in calls:
            refusal = f"log 3 {call} is not allowed in state {state} (allowed after fmi2ExitInitializationMode, not " \
                      "in state error or fatal)"
            assert any(line.startswith(refusal) for line in logged), (call, state, logged)
    assert logged.count("log 2 fmi2GetStatus: fmi2DoStepStatus is defined only while fmi2DoStep is pending, which it "
                        "never is in this FMU") == 4
    assert logged.count("log 2 fmi2GetStringStatus: fmi2PendingStatus is defined only while fmi2DoStep is pending, "
                        "which it never is in this FMU") == 4
    assert logged.count("log 2 fmi2GetIntegerStatus: fmi2DoStepStatus is not available from this function (FMI 2.0, "
                        "section 4.2.3)") == 4
    assert "doStep -> 0" in lines and "terminate -> 0" in lines         # the answers left the state as it was
