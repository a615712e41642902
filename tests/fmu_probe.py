"""Drive one FMU through a scenario in a fresh process and print what happened, as JSON.

    echo '{"parameters": {...}, "init": true, "logging_on": true,
           "steps": [{"h": 1e-4, "inputs": {...}, "repeat": 1}],
           "calls": [["getInteger", [999]], ["setReal", [0], [1.0]], ["terminate"], ...]}' \
        | python -m tests.fmu_probe FMU.fmu

Steps run back to back from t = 0 (t advances by h); ``repeat`` repeats a step. Then
``calls`` run in order: any method of fmpy's FMU2Slave with its arguments (get/set of any
type with value references and values, ``terminate``, ``reset``, ``setupExperiment``,
``enterInitializationMode``, ``exitInitializationMode``), ``set`` (a variable by name, value),
``doStep`` (at the current t), ``doStepAt`` (t, h), ``setFMUstateNULL``, ``getRealStatusNULL``,
``deSerializeFMUstate`` (bytes given as text, then set as the state), ``freeInstance`` and
``instantiate`` (again, same name and folder). FMU states: ``getFMUstate`` and ``deSerialize``
(text) add one to a list, ``copyFMUstate`` (index) a copy of a pointer, ``bogusFMUstate`` a
pointer that no call made; ``getFMUstateInto`` (fmi2GetFMUstate given a state to reuse),
``setFMUstate``, ``freeFMUstate``, ``serializedSize`` and
``serialize`` take its index, ``serializeInto`` an index and a buffer size; ``serialize`` keeps
the bytes in a list, and ``deSerializeBlob`` (their index) adds the state they give back.
``bogusComponent`` makes the named call (doStep, getReal, setFMUstate, freeInstance) with a
pointer that fmi2Instantiate never returned.

Prints ``{"instantiate": "failed: ..."; "log": ...}`` if the first fmi2Instantiate returns NULL, else
``{"init": STATUS, "steps": [STATUS, ...], "calls": [STATUS, ...],
"log": [[STATUS, MESSAGE], ...], "detail": [[STATUS, INSTANCE, CATEGORY], ...],
"components": [ADDRESS, ...], "states": [ADDRESS or null, ...], "sizes": [N, ...],
"blobs": [TEXT, ...], "values": [[VALUE, ...], ...]}`` with
STATUS one of ok, warning, discard, error, fatal or "exception: ...": ``detail`` is the instance
name and category the logger got with each message of ``log``, ``components`` the address of
each instance made, ``states`` the FMU state pointers as the host holds them at the end (null
after fmi2FreeFMUstate), ``sizes`` what ``serializedSize`` returned, ``blobs`` the serialised
states, ``values`` what each successful get call returned. Run in a subprocess, a crash
of the FMU fails the calling test instead of the test suite. The process ends as cosim.master.loop
makes it end: pythonfmu 0.7's exit-time finaliser reads memory the C++ runtime freed before it
and, depending on the heap's layout, aborts a process whose work is done.
"""

from __future__ import annotations

import ctypes
import json
import sys
import tempfile

import cosim.master.loop  # noqa: F401  (ends the process with _exit after Python's finalisation: see below)
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

NAMES = ("ok", "warning", "discard", "error", "fatal", "pending")


def host_callbacks(log: list, detail: list | None = None) -> fmi2CallbackFunctions:
    """Host callbacks that append ``[STATUS, MESSAGE]`` to ``log``; keep the result alive while in use.

    ``detail`` gets ``[STATUS, INSTANCE, CATEGORY]`` of each message (None for a NULL pointer).
    fmpy's logger proxy (which formats the variadic message) points at the last one made.
    """
    from fmpy.logging import addLoggerProxy

    def text(b):
        return None if b is None else b.decode("utf-8", "replace")

    def logger(env, instance, status, category, message):
        log.append([NAMES[status], message.decode("utf-8", "replace")])
        if detail is not None:
            detail.append([NAMES[status], text(instance), text(category)])

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(cb))
    return cb


def main(path: str, scenario: dict) -> dict:
    log, detail = [], []
    cb = host_callbacks(log, detail)

    md = read_model_description(path)
    types = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, tempfile.mkdtemp()),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="probe")
    components = []

    def instantiate():
        fmu.instantiate(callbacks=cb, loggingOn=scenario.get("logging_on", True))
        components.append(ctypes.cast(fmu.component, ctypes.c_void_p).value)

    try:
        instantiate()
    except Exception as exc:                           # fmi2Instantiate returned NULL
        return {"instantiate": f"failed: {exc}", "log": log, "detail": detail, "components": components}

    values = []

    def attempt(fn):
        try:
            status = fn()
            if isinstance(status, list):               # a get call's values
                values.append(status)
            return NAMES[status] if isinstance(status, int) else "ok"
        except FMICallException as exc:
            return NAMES[exc.status]
        except Exception as exc:                       # a host-side error, not the FMU's
            return f"exception: {exc}"

    def set_values(named):
        for name, value in named.items():
            vr, t = types[name]
            {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
             "String": fmu.setString}[t]([vr], [value])

    out = {"init": "skipped", "steps": [], "log": log, "detail": detail, "components": components}
    if scenario.get("init", True):
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        set_values(scenario.get("parameters", {}))
        out["init"] = attempt(fmu.exitInitializationMode)
    t = 0.0
    for step in scenario.get("steps", []):
        for _ in range(step.get("repeat", 1)):
            set_values(step.get("inputs", {}))
            out["steps"].append(attempt(lambda: fmu.doStep(t, step["h"])))
            if out["steps"][-1] != "ok":
                break
            t += step["h"]
    try:
        out["outputs"] = {v.name: fmu.getReal([v.valueReference])[0] for v in md.modelVariables
                          if v.causality == "output" and v.type == "Real"} if out["init"] == "ok" else {}
    except FMICallException:                           # not allowed in the instance's state (fatal)
        out["outputs"] = {}
    states, sizes, blobs = [], [], []
    never_made = ctypes.create_string_buffer(64)       # what a pointer fmi2Instantiate never returned points at
    bogus = ctypes.cast(never_made, ctypes.c_void_p)

    def keep(state):
        states.append(state)

    def serialize_into(k, size):
        buffer = ctypes.create_string_buffer(max(size, 1))
        return fmu.fmi2SerializeFMUstate(fmu.component, states[k], buffer, size)

    def serialized_size(k):
        size = ctypes.c_size_t()
        status = fmu.fmi2SerializedFMUstateSize(fmu.component, states[k], ctypes.byref(size))
        sizes.append(size.value)
        return status

    def on_bogus_component(call):
        return {"doStep": lambda: fmu.fmi2DoStep(bogus, 0.0, 1e-4, 1),
                "getReal": lambda: fmu.fmi2GetReal(bogus, (ctypes.c_uint * 1)(0), 1, (ctypes.c_double * 1)()),
                "setFMUstate": lambda: fmu.fmi2SetFMUstate(bogus, bogus),
                "freeInstance": lambda: fmu.fmi2FreeInstance(bogus)}[call]()

    calls = {
        "terminate": fmu.terminate,
        "doStep": lambda: fmu.doStep(t, 1e-4),
        "doStepAt": lambda at, h: fmu.doStep(at, h),
        "set": lambda name, value: set_values({name: value}),
        "setFMUstateNULL": lambda: fmu.fmi2SetFMUstate(fmu.component, None),
        "getRealStatusNULL": lambda: fmu.fmi2GetRealStatus(fmu.component, 2, None),
        "deSerializeFMUstate": lambda text: fmu.setFMUstate(fmu.deSerializeFMUstate(text.encode())),
        "freeInstance": lambda: fmu.fmi2FreeInstance(fmu.component),
        "instantiate": instantiate,
        "getFMUstate": lambda: keep(fmu.getFMUstate()),
        "getFMUstateInto": lambda k: fmu.fmi2GetFMUstate(fmu.component, ctypes.byref(states[k])),
        "deSerialize": lambda text: keep(fmu.deSerializeFMUstate(text.encode())),
        "bogusFMUstate": lambda: keep(ctypes.c_void_p(bogus.value)),
        "setFMUstate": lambda k: fmu.setFMUstate(states[k]),
        "freeFMUstate": lambda k: fmu.freeFMUstate(states[k]),
        "serializedSize": serialized_size,
        "serialize": lambda k: blobs.append(bytes(fmu.serializeFMUstate(states[k]))),
        "deSerializeBlob": lambda j: keep(fmu.deSerializeFMUstate(blobs[j])),
        "copyFMUstate": lambda k: keep(ctypes.c_void_p(states[k].value)),
        "serializeInto": serialize_into,
        "bogusComponent": on_bogus_component,
    }
    out["calls"] = []
    for name, *args in scenario.get("calls", []):
        call = calls.get(name) or getattr(fmu, name)
        out["calls"].append(attempt(lambda: call(*args)))
    out["states"] = [s.value for s in states]
    out["sizes"] = sizes
    out["blobs"] = [b.decode("utf-8", "replace") for b in blobs]
    out["values"] = values
    fmu.fmi2FreeInstance(fmu.component)
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], json.loads(sys.stdin.read()))))
