"""Values the status shim serves without Python: parameters, locals, Integers and Booleans, never stale.

tests/c_host/values_host.c runs a script of FMI calls in a C process (``cosim host-env``'s
environment) and prints every value it gets. Each script goes through every call that changes a
value: a set in initialisation mode, exitInitializationMode, a set of a tunable parameter (Real,
Integer, Boolean), a doStep (outputs and locals), fmi2SetFMUstate of a state taken earlier and of a
deserialised one, fmi2Reset. The values printed must be those the FMU's Python object holds: the same
script with ``COSIM_SHIM_VALUES=io`` (the shim serves only Real inputs and outputs, every other get
enters Python) prints the same lines, and so does fmpy running it in this process. The FMUs: BeltDrive
and a plant of the tests' own (tests/tunable_stage_fmu.py) with tunable parameters and locals.

Also here: an exception in the model's code is fmi2Error with its type, text and time (not fmi2Discard,
not fmi2Fatal), after which fmi2Reset works; a log call with a number for its status is no fmi2Fatal.
"""

from __future__ import annotations

import gc
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from cosim.fmus.build import build_fmu
from cosim.fmus.sources import FmuSource
from cosim.master.loop import CoSimulationError, Master
from tests.fmu_probe import NAMES, host_callbacks
from tests.test_c_host_loop import _bare_env
from tests.test_c_host_pervar import compile_host

H = 1e-3


@pytest.fixture(scope="module")
def values_host(tmp_path_factory):
    return compile_host("values_host.c", tmp_path_factory.mktemp("values_host") / "values_host")


@pytest.fixture(scope="module")
def stage(tmp_path_factory):
    return build_fmu(FmuSource("TunableStage", "tests/tunable_stage_fmu.py"), tmp_path_factory.mktemp("stage"))


class Fmu:
    """An FMU unzipped once, its variables by name (value reference, type letter, causality)."""

    def __init__(self, path, folder):
        self.path = path
        self.md = read_model_description(str(path))
        self.dir = extract(str(path), str(folder))
        self.vars = {v.name: (v.valueReference, v.type[0], v.causality) for v in self.md.modelVariables}

    def names(self, kind, *causalities):
        return [n for n, (_, t, c) in self.vars.items() if t == kind and (not causalities or c in causalities)]

    def get(self, kind, names, one=False):
        """A script line that gets ``names`` (of type ``kind``), in one call or one call each."""
        return f"get{'1' if one else ''} {kind} " + " ".join(str(self.vars[n][0]) for n in names)

    def gets(self):
        """Script lines that get every Real, Integer and Boolean variable, in one call and one call each."""
        return [self.get(kind, names, one) for kind in "RIB" if (names := self.names(kind)) for one in (False, True)]

    def set(self, **values):
        kind = self.vars[next(iter(values))][1]
        return f"set {kind} " + " ".join(f"{self.vars[n][0]}={float(v)!r}" for n, v in values.items())


def run_c(exe, fmu, script, values=None):
    """Lines values_host printed for ``script``; ``values="io"`` serves only Real inputs and outputs."""
    env = {**_bare_env(), **({"COSIM_SHIM_VALUES": values} if values else {})}
    done = subprocess.run([str(exe), fmu.dir, fmu.md.coSimulation.modelIdentifier, fmu.md.guid],
                          input="\n".join(script) + "\n", env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, (done.stdout[-3000:], done.stderr[-3000:])
    return done.stdout.splitlines()


def run_fmpy(fmu, script):
    """The lines values_host would print for ``script``, made by fmpy in this process."""
    log, lines, states = [], [], {}
    cb = host_callbacks(log)
    s = None
    for line in script:
        word, *args = line.split()
        status = 0
        values = ""
        try:
            if word == "instantiate":
                s = FMU2Slave(guid=fmu.md.guid, unzipDirectory=fmu.dir,
                              modelIdentifier=fmu.md.coSimulation.modelIdentifier, instanceName=args[0])
                s.instantiate(callbacks=cb, loggingOn=False)
            elif word == "setup":
                s.setupExperiment(startTime=float(args[0]))
            elif word in ("enter", "exit", "terminate", "reset"):
                {"enter": s.enterInitializationMode, "exit": s.exitInitializationMode, "terminate": s.terminate,
                 "reset": s.reset}[word]()
            elif word == "free":
                s.fmi2FreeInstance(s.component)
            elif word == "step":
                s.doStep(float(args[0]), float(args[1]))
            elif word in ("get", "get1"):
                kind, vrs = args[0], [int(a) for a in args[1:]]
                get = {"R": s.getReal, "I": s.getInteger, "B": s.getBoolean}[kind]
                got = get(vrs) if word == "get" else [get([vr])[0] for vr in vrs]
                values = "".join(f" {v:.17g}" if kind == "R" else f" {int(v)}" for v in got)
            elif word == "set":
                kind, pairs = args[0], [a.split("=") for a in args[1:]]
                vrs, vals = [int(vr) for vr, _ in pairs], [float(v) for _, v in pairs]
                {"R": s.setReal, "I": s.setInteger, "B": s.setBoolean}[kind](
                    vrs, vals if kind == "R" else [int(v) for v in vals])
            elif word == "getstate":
                states[args[0]] = s.getFMUstate()
            elif word == "setstate":
                s.setFMUstate(states[args[0]])
            elif word == "serialize":
                states[args[1]] = s.deSerializeFMUstate(s.serializeFMUstate(states[args[0]]))
        except FMICallException as exc:
            status = exc.status
        lines += [f"log {status_} {message}" for status_, message in log]
        log.clear()
        lines.append(f"{line} -> {'ok' if word == 'instantiate' else NAMES[status]}{values}")
    return lines


def values_of(lines, line):
    """The values printed for the (first) script line ``line``."""
    printed = next(p for p in lines if p.startswith(line + " -> "))
    return printed.split(" -> ", 1)[1].split()[1:]


def stage_script(f: Fmu):
    """Every path that changes a value of TunableStage, with every variable read after each."""
    every = f.gets()
    return ["instantiate stage", "setup 0", "enter", *every,
            f.set(Kf=20.0, b=4.0), f.set(direction=-1), f.set(frozen=1), *every,       # sets in initialisation mode
            "exit", *every,
            f.set(u=0.5), f"step 0 {H!r}", *every,                                    # a step: outputs, locals
            f.set(Kf=5.0), f.set(direction=1), f.set(frozen=0), *every,               # tunable sets mid-run
            f"step {H!r} {H!r}", *every,
            "getstate 0", "serialize 0 1", f"step {2 * H!r} {H!r}", f.set(Kf=7.0), f.set(frozen=1), *every,
            "setstate 0", *every,                                                      # back one step
            f"step {2 * H!r} {H!r}", f"step {3 * H!r} {H!r}", "setstate 1", *every,    # a deserialised state
            f.set(b=-1.0), f.set(direction=3), *every,                                 # refused tunable sets
            "reset", "setup 0", "enter", *every, "exit", *every,                       # fmi2Reset: start values
            f"step 0 {H!r}", *every, "terminate", *every, "free"]


def test_every_value_served_after_every_change_is_the_models_own_in_a_c_host(values_host, stage, tmp_path):
    f = Fmu(stage, tmp_path / "unzipped")
    script = stage_script(f)
    served = run_c(values_host, f, script)
    assert served == run_c(values_host, f, script, values="io"), "a value the shim served is not the model's"
    assert not [line for line in served if line.startswith("log ") and "refused" not in line
                and "out of range" not in line], served
    R, I, B = (f.get(kind, f.names(kind)) for kind in "RIB")
    real = f.names("R")

    states = [p.split(" -> ")[1].split()[0] for p in served if not p.startswith("log ")]
    assert set(states) - {"ok", "error"} == set() and states.count("error") == 2, served   # the two refused sets
    rows = {}
    for p in served:
        if p.startswith(R + " -> ") or p.startswith(I + " -> ") or p.startswith(B + " -> "):
            rows.setdefault(p.split(" -> ")[0], []).append(p.split(" -> ")[1].split()[1:])
    reals = [dict(zip(real, map(float, r))) for r in rows[R]]
    ints = [dict(zip(f.names("I"), map(int, r))) for r in rows[I]]
    bools = [dict(zip(f.names("B"), map(int, r))) for r in rows[B]]
    # 0 start, 1 set in initialisation mode, 2 exit, 3 step, 4 tunable sets, 5 step, 6 sets after getstate,
    # 7 setstate, 8 setstate of the deserialised state, 9 refused sets, 10 reset, 11 exit, 12 step, 13 terminate
    assert (reals[0]["Kf"], reals[0]["b"], ints[0]["direction"], bools[0]["frozen"]) == (10.0, 5.0, 1, 0)
    assert (reals[1]["Kf"], reals[1]["b"], ints[1]["direction"], bools[1]["frozen"]) == (20.0, 4.0, -1, 1)
    assert reals[3]["u"] == 0.5 and ints[3]["steps"] == 1 and reals[3]["v"] == 0.0 and bools[3]["moving"] == 0
    assert (reals[4]["Kf"], ints[4]["direction"], bools[4]["frozen"]) == (5.0, 1, 0)
    assert ints[5]["steps"] == 2 and reals[5]["a"] == pytest.approx(5.0 * 0.5) and bools[5]["moving"] == 1
    assert reals[5]["v"] > 0.0
    assert ints[6]["steps"] == 3 and (reals[6]["Kf"], bools[6]["frozen"]) == (7.0, 1)
    assert reals[7] == reals[5] and ints[7] == ints[5] and bools[7] == bools[5], "setstate: back to the state"
    assert reals[8] == reals[5] and ints[8] == ints[5] and bools[8] == bools[5], "the deserialised state"
    assert reals[9] == reals[8] and ints[9] == ints[8], "a refused set changes nothing"
    assert reals[10] == reals[0] and ints[10] == ints[0] and bools[10] == bools[0], "fmi2Reset: the start values"
    assert ints[12]["steps"] == 1 and reals[12]["u"] == 0.0


def test_fmpy_gets_the_same_values_as_the_c_host(values_host, stage, tmp_path):
    f = Fmu(stage, tmp_path / "unzipped")
    script = stage_script(f)
    assert run_fmpy(f, script) == run_c(values_host, f, script)


def test_the_project_fmus_values_are_never_stale_in_a_c_host(values_host, fmus, tmp_path):
    f = Fmu(fmus["BeltDrive"], tmp_path / "belt")
    every = f.gets()
    line = f.get("R", ["m_load", "i_max", "y_true"])
    script = ["instantiate belt", "setup 0", "enter", *every, f.set(m_load=3.0, i_max=4.0),
              f.set(encoder_cpr=4096, substeps=2), f.set(quantize=0), *every, line, "exit", *every,
              f.set(i_ref=0.4), *[f"step {k * H!r} {H!r}" for k in range(3)], *every, "getstate 0",
              f"step {3 * H!r} {H!r}", *every, "setstate 0", *every, "reset", "setup 0", "enter", *every, "free"]
    served = run_c(values_host, f, script)
    assert served == run_c(values_host, f, script, values="io")
    assert values_of(served, line) == ["3", "4", "0"]
    ints = [p.split(" -> ")[1].split()[1:] for p in served if p.startswith(f.get("I", f.names("I")) + " -> ")]
    assert ints[0] == ["16384", "1"] and ints[1] == ["4096", "2"] and ints[-1] == ["16384", "1"]


def _slave(name):
    gc.collect()
    found = [o for o in gc.get_objects()
             if hasattr(type(o), "_share_values") and o.__dict__.get("instance_name") == name]
    assert len(found) == 1, found
    return found[0]


def _instance(f: Fmu, name: str, log: list | None = None):
    """An fmpy instance of ``f`` in initialisation mode (start time 0), its logger appending to ``log``;
    (the instance, value references by name, the callbacks to keep alive)."""
    cb = host_callbacks(log) if log is not None else None
    s = FMU2Slave(guid=f.md.guid, unzipDirectory=f.dir, modelIdentifier=f.md.coSimulation.modelIdentifier,
                  instanceName=name)
    s.instantiate(callbacks=cb)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    return s, {n: v[0] for n, v in f.vars.items()}, cb


def _not_entered(f: Fmu, name: str, sets: dict, after_step: dict):
    """Gets of every Real, Integer and Boolean variable of ``f`` by fmpy in initialisation mode (after
    ``sets``, twice) and after a doStep: the values of ``sets`` and ``after_step`` (by name), the names
    of the slave's get methods that the first gets entered (the first get of outputs and locals after
    a set, which computes their values at the start time) and those the others entered (none: the
    shim served every get)."""
    s, vr, _ = _instance(f, name)
    py = _slave(name)
    entered = []
    for method in ("get_real", "get_integer", "get_boolean"):
        setattr(py, method, lambda vrs, m=method, own=getattr(py, method): entered.append(m) or own(vrs))
    get = {"R": s.getReal, "I": s.getInteger, "B": s.getBoolean}
    set_ = {"R": s.setReal, "I": s.setInteger, "B": s.setBoolean}
    for n, v in sets.items():
        set_[f.vars[n][1]]([vr[n]], [v])

    def read():
        return {n: value for kind in "RIB"
                for n, value in zip(f.names(kind), get[kind]([vr[n] for n in f.names(kind)]))}

    before = read()
    computing = entered[:]
    del entered[:]
    assert read() == before
    s.exitInitializationMode()
    s.doStep(0.0, H)
    after = read()
    s.getString([])                                  # a call the shim does not serve still enters Python
    s.terminate()
    s.fmi2FreeInstance(s.component)
    return {n: before[n] for n in sets}, {n: after[n] for n in after_step}, computing, entered


def test_gets_of_parameters_locals_integers_and_booleans_do_not_enter_python(stage, fmus, tmp_path):
    f = Fmu(stage, tmp_path / "stage")
    sets = {"Kf": 20.0, "direction": -1, "frozen": True, "u": 0.5}
    got, stepped, computing, entered = _not_entered(f, "not_entered", sets, {"steps": 1, "moving": False, "a": 0.0})
    assert got == sets and stepped == {"steps": 1, "moving": False, "a": 0.0}
    assert computing == ["get_real"] and entered == []
    f = Fmu(fmus["BeltDrive"], tmp_path / "belt")
    sets = {"m_load": 3.0, "encoder_cpr": 4096, "quantize": False}
    got, stepped, computing, entered = _not_entered(f, "belt_not_entered", sets, {"m_load": 3.0, "substeps": 1})
    assert got == sets and stepped == {"m_load": 3.0, "substeps": 1}
    assert computing == ["get_real"] and entered == []


def _stepped(f: Fmu, name: str):
    """One doStep of ``f`` (u = 0.5) by fmpy, profiled: the (file, function) of each Python call it made,
    the Real and Integer values served after it, and those the slave holds."""
    s, vr, _ = _instance(f, name)
    py = _slave(name)
    s.exitInitializationMode()
    s.setReal([vr["u"]], [0.5])
    calls = []
    sys.setprofile(lambda frame, event, arg: event == "call" and calls.append(
        (Path(frame.f_code.co_filename).name, frame.f_code.co_name)))
    try:
        s.doStep(0.0, H)
    finally:
        sys.setprofile(None)
    served = s.getReal([vr[n] for n in ("u", "y", "v", "a")]) + s.getInteger([vr["steps"]])
    held = [py.u, py.y, py.v, py.a, py.steps]
    s.terminate()
    s.fmi2FreeInstance(s.component)
    return calls, served, held


def test_the_shim_makes_the_dostep_and_python_runs_only_the_fmus_do_step(stage, tmp_path, monkeypatch):
    """The shim steps an FmuShell itself (status_shim.c, 12.): fmi2DoStep calls its do_step once, and
    neither FmuShell's push nor its pull of the shared values runs; the input set before the step is
    the one the model stepped with, and what is served after it is what the model holds. With
    COSIM_SHIM_STEP=pythonfmu pythonfmu's export library steps it and FmuShell pushes the values
    itself: the same values."""
    f = Fmu(stage, tmp_path / "stage")
    calls, served, held = _stepped(f, "stepped_by_shim")
    shell = [function for file, function in calls if file == "fmu_base.py"]
    assert shell.count("do_step") == 1 and not {"_push", "_pull"} & set(shell), calls
    assert ("tunable_stage_fmu.py", "step") in calls
    assert served == held and held[0] == 0.5 and held[4] == 1 and held[1] != 0.0
    monkeypatch.setenv("COSIM_SHIM_STEP", "pythonfmu")
    calls, served_by_pythonfmu, _ = _stepped(f, "stepped_by_pythonfmu")
    assert ("fmu_base.py", "_push") in calls
    assert served_by_pythonfmu == served


# --- an exception in the model's code is fmi2Error ------------------------------------------
def test_an_exception_in_the_models_step_is_fmi2error_with_its_type_text_and_time_then_reset_works(stage, tmp_path):
    f = Fmu(stage, tmp_path / "unzipped")
    log = []
    s, vr, _cb = _instance(f, "user_error", log)
    s.exitInitializationMode()
    s.setReal([vr["u"]], [0.5])
    s.doStep(0.0, H)
    s.setReal([vr["b"]], [0.0])                      # tunable: accepted; the model then divides by it
    with pytest.raises(FMICallException) as err:
        s.doStep(H, H)
    assert err.value.status == 3, "fmi2Error: neither fmi2Discard nor fmi2Fatal"
    assert log[-1][0] == "error"
    assert log[-1][1].startswith("user_error: doStep at t = 0.001 s failed: ZeroDivisionError: float division by "
                                 "zero (in step, tunable_stage_fmu.py line "), log
    with pytest.raises(FMICallException):             # state error: no more steps
        s.doStep(H, H)
    assert log[-1][1].startswith("fmi2DoStep is not allowed in state error"), log[-1]
    assert s.getReal([vr["b"], vr["y"]])[0] == 0.0    # gets are allowed for diagnosis
    s.reset()                                         # ... and fmi2Reset starts afresh
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.setReal([vr["u"]], [0.5])
    s.doStep(0.0, H)
    assert s.getReal([vr["b"]]) == [5.0] and s.getInteger([vr["steps"]]) == [1]
    s.terminate()
    s.fmi2FreeInstance(s.component)


def test_our_master_names_the_component_call_time_and_the_exception(stage):
    m = Master({"Stage": stage}, parameters={"Stage.b": 0.0, "Stage.u": 1.0}, step=H)
    with pytest.raises(CoSimulationError) as err:
        m.run(10 * H)
    exc = err.value
    assert (exc.component, exc.call, exc.time, exc.status) == ("Stage", "fmi2DoStep", 0.0, "error")
    assert "ZeroDivisionError: float division by zero (in step, tunable_stage_fmu.py line" in str(exc)


def test_a_log_call_with_a_number_for_its_status_is_no_fmi2fatal(stage, tmp_path):
    f = Fmu(stage, tmp_path / "unzipped")
    log = []
    s, vr, _cb = _instance(f, "numeric_status", log)
    s.setReal([vr["warn_above"]], [1.0])
    s.exitInitializationMode()
    s.setReal([vr["u"]], [2.0])
    s.doStep(0.0, H)                                  # status=3 is fmi2Error's number: logged so, the step made
    assert log == [["error", "u = 2.0 A is above 1.0 A"]]
    assert s.getInteger([vr["steps"]]) == [1]
    s.terminate()
    s.fmi2FreeInstance(s.component)


def test_a_log_status_that_is_no_fmi_status_is_logged_as_an_error_saying_so():
    from fmu_runtime.fmu_base import FmuShell, output
    from pythonfmu.enums import Fmi2Status

    class Logs(FmuShell):
        variables = (output("y", 0.0, "", "nothing"),)

    s = Logs(instance_name="logs")
    s.log("fine", 1)
    s.log("odd", status=7)
    s.log("odder", status="warning")
    assert [(m.status, m.msg) for m in s.log_queue] == [
        (Fmi2Status.warning, "fine"),
        (Fmi2Status.error, "odd (logged with status 7, which is no FMI status: give 0 to 4 or an Fmi2Status)"),
        (Fmi2Status.error, "odder (logged with status 'warning', which is no FMI status: give 0 to 4 or an "
                           "Fmi2Status)")]


def test_a_plant_with_tunable_parameters_and_locals_is_a_valid_fmu(stage):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(stage)) == []
    md = read_model_description(str(stage))
    kinds = {v.name: (v.causality, v.variability) for v in md.modelVariables}
    assert kinds["Kf"] == ("parameter", "tunable") and kinds["m"] == ("parameter", "fixed")
    assert kinds["steps"] == ("local", "discrete") and kinds["a"] == ("local", "continuous")
