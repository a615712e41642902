"""A hostile C host (tests/c_host/fmi3_hostile_host.c) against an FMI 3.0 build: fmi3Error and a message, never a crash.

The cases of tests/test_c_host_hostile.py that apply to FMI 3.0, on BeltDrive's FMI 3.0 build: a
freed instance used again and freed twice, a NULL instance to every function class, two instances
stepped at once on two threads, FMU states freed and then used, a state of another instance, a
short serialisation buffer and truncated bytes, and a host that unloads and loads the library
again. Each case runs the host in its own process with only ``cosim host-env``'s environment, so a
crash fails its test (the exit code).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from fmpy import extract, read_model_description

from cosim.fmus.fmi3 import ensure_built3
from tests.test_c_host_fmi3 import compile_fmi3_host
from tests.test_c_host_loop import _bare_env

NOT_IN_USE = "the instance is not one of this FMU's instances in use (freed, or never instantiated)"
NOT_LIVE = ("is not a live FMU state of this instance (freed by fmi3FreeFMUState, or not made by its fmi3GetFMUState "
            "or fmi3DeserializeFMUState)")


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    return compile_fmi3_host("fmi3_hostile_host.c", tmp_path_factory.mktemp("fmi3_hostile_host") / "fmi3_hostile_host")


@pytest.fixture(scope="module")
def belt(tmp_path_factory):
    """BeltDrive's FMI 3.0 build, unzipped; its token and the value references of i_ref and y_true."""
    path = ensure_built3(["BeltDrive"])["BeltDrive"]
    folder = Path(extract(str(path), unzipdir=str(tmp_path_factory.mktemp("belt3") / "BeltDrive")))
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return folder, md.guid, vr["i_ref"], vr["y_true"]


def run(host, belt, scenario: str, *args) -> tuple[list[str], list[str]]:
    """The host's stdout and stderr lines; its exit code must be 0 (a crash fails the test)."""
    folder, token, _, _ = belt
    done = subprocess.run([str(host), str(folder), "BeltDrive", token, scenario, *map(str, args)], env=_bare_env(),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"the host ended with {done.returncode}: {done.stdout[-3000:]} {done.stderr[-2000:]}"
    return done.stdout.splitlines(), done.stderr.splitlines()


def test_a_freed_instance_used_again_and_freed_twice_is_refused_and_a_new_one_runs(host, belt):
    _, _, i_ref, y_true = belt
    out, err = run(host, belt, "freed", i_ref, y_true)
    assert out == ["initialise -> 0", "set -> 3", "get -> 3", "doStep -> 3", "getFMUState -> 3", "terminate -> 3",
                   "freed twice", "new instance -> a new handle, 0 0", "the freed handle -> 3", "the new one -> 0"]
    calls = ["fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep", "fmi3GetFMUState", "fmi3Terminate", "fmi3FreeInstance",
             "fmi3DoStep"]
    assert err == [f"{call}: {NOT_IN_USE}" for call in calls]


NULL_CALLS = ["fmi3SetDebugLogging", "fmi3EnterInitializationMode", "fmi3ExitInitializationMode", "fmi3Terminate",
              "fmi3Reset", "fmi3GetFloat64", "fmi3SetFloat64", "fmi3GetInt32", "fmi3SetInt32", "fmi3GetBoolean",
              "fmi3SetBoolean", "fmi3GetString", "fmi3SetString", "fmi3GetFloat32", "fmi3GetBinary", "fmi3GetClock",
              "fmi3DoStep", "fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState", "fmi3SerializedFMUStateSize",
              "fmi3SerializeFMUState", "fmi3DeserializeFMUState", "fmi3EnterEventMode",
              "fmi3GetDirectionalDerivative", "fmi3EnterConfigurationMode", "fmi3GetIntervalDecimal",
              "fmi3GetContinuousStates", "fmi3GetOutputDerivatives"]


def test_a_null_instance_to_every_function_class_is_fmi3_error_with_a_line_on_stderr(host, belt):
    """Lifecycle, get and set of each type the FMU has and lacks, doStep, FMU states, and what it rules out."""
    out, err = run(host, belt, "null")
    assert out == [f"{call} -> 3" for call in NULL_CALLS] + ["fmi3FreeInstance done"]    # FreeInstance(NULL): nothing
    assert err == [f"{call}: the instance is NULL" for call in NULL_CALLS]


def test_two_instances_stepped_at_once_on_two_threads_give_what_each_gives_alone(host, belt):
    _, _, i_ref, y_true = belt
    out, err = run(host, belt, "threads", i_ref, y_true, 300)
    got = dict(line.split(": ", 1) for line in out)
    assert set(got) == {"A", "B", "A alone", "B alone"} and err == []
    assert got["A"] == got["A alone"] and got["B"] == got["B alone"]
    assert all(v.startswith("0 ") for v in got.values())
    a, b = float(got["A"].split()[1]), float(got["B"].split()[1])
    assert 0 < a < b                                    # inputs 1 A and 2 A: each instance its own


def test_freed_and_foreign_fmu_states_and_short_buffers_are_refused_and_the_instance_recovers(host, belt):
    _, _, i_ref, y_true = belt
    out, err = run(host, belt, "state", i_ref, y_true)
    got = {line.split(" -> ")[0]: line.split(" -> ", 1)[1] for line in out if not line.startswith("log ")}
    assert got.pop("free") == "0 the pointer set to NULL"
    size = next(k for k in got if k.startswith("serialise into ") and " of " not in k).split()[2]
    short = f"{int(size) - 1} bytes of {size}"
    assert got == {
        "get": "0", "set a freed state": "3", "size of a freed state": "3", "serialise a freed state": "3",
        "free a freed state": "3", "get of b": "0", "set a state of another instance": "3",
        "free a state of another instance": "3", "size": "0", f"serialise into {short}": "3",
        f"serialise into {size} bytes": "0", f"deserialise {short}": "3 no state",
        f"deserialise {size} bytes": "0 a state",
        "set": "0 0; doStep -> 0 0 0; the outputs of the undisturbed instance -> yes"}
    logged = [line for line in out if line.startswith("log ")]
    refused = ["fmi3SetFMUState", "fmi3SerializedFMUStateSize", "fmi3SerializeFMUState", "fmi3FreeFMUState",
               "fmi3SetFMUState", "fmi3FreeFMUState"]
    assert len(logged) == len(refused) + 2, logged
    for call, line in zip(refused, logged):
        assert line.startswith(f"log 3 {call}: the FMU state 0x") and line.endswith(NOT_LIVE), line
    assert logged[-2] == (f"log 3 fmi3SerializeFMUState: the buffer holds {int(size) - 1} bytes, the serialised FMU "
                          f"state needs {size} (fmi3SerializedFMUStateSize)")
    assert logged[-1].startswith("log 3 fmi3DeserializeFMUState: the bytes are not a serialised FMU state of BeltDrive")
    assert err == []


def test_a_host_that_unloads_and_loads_the_library_again_gets_new_handles_and_the_old_one_is_refused(host, belt):
    out, err = run(host, belt, "reload", 4)
    assert out == [f"round {k} -> a handle 0 0 0" for k in range(4)] + [
        "loaded again -> a handle 0", "the first round's handle -> 3",
        "the first round's handle freed again; the live one -> 0"]
    assert err == [f"fmi3DoStep: {NOT_IN_USE}", f"fmi3FreeInstance: {NOT_IN_USE}"]
