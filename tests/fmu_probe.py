"""Drive one FMU through a scenario in a fresh process and print what happened, as JSON.

    echo '{"parameters": {...}, "init": true, "logging_on": true,
           "steps": [{"h": 1e-4, "inputs": {...}, "repeat": 1}],
           "calls": [["getInteger", [999]], ["setReal", [0], [1.0]], ["terminate"], ...]}' \
        | python -m tests.fmu_probe FMU.fmu

Steps run back to back from t = 0 (t advances by h); ``repeat`` repeats a step. Then
``calls`` run in order: get/set of any type with value references (and values),
``terminate``, ``doStep`` (at the current t), ``doStepAt`` (t, h), ``setFMUstateNULL``, ``getRealStatusNULL``,
``deSerializeFMUstate`` (bytes given as text, then set as the state) and ``freeInstance``.

Prints ``{"init": STATUS, "steps": [STATUS, ...], "calls": [STATUS, ...],
"log": [[STATUS, MESSAGE], ...]}`` with
STATUS one of ok, warning, discard, error, fatal or "exception: ...". Run in a
subprocess, a crash of the FMU fails the calling test instead of the test suite.
"""

from __future__ import annotations

import ctypes
import json
import sys
import tempfile

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

NAMES = ("ok", "warning", "discard", "error", "fatal", "pending")


def host_callbacks(log: list) -> fmi2CallbackFunctions:
    """Host callbacks that append ``[STATUS, MESSAGE]`` to ``log``; keep the result alive while in use.

    fmpy's logger proxy (which formats the variadic message) points at the last one made.
    """
    from fmpy.logging import addLoggerProxy

    def logger(env, instance, status, category, message):
        log.append([NAMES[status], message.decode("utf-8", "replace")])

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(cb))
    return cb


def main(path: str, scenario: dict) -> dict:
    log = []
    cb = host_callbacks(log)

    md = read_model_description(path)
    types = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, tempfile.mkdtemp()),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="probe")
    fmu.instantiate(callbacks=cb, loggingOn=scenario.get("logging_on", True))

    def attempt(fn):
        try:
            status = fn()
            return NAMES[status] if isinstance(status, int) else "ok"
        except FMICallException as exc:
            return NAMES[exc.status]
        except Exception as exc:                       # a host-side error, not the FMU's
            return f"exception: {exc}"

    def set_values(values):
        for name, value in values.items():
            vr, t = types[name]
            {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
             "String": fmu.setString}[t]([vr], [value])

    out = {"init": "skipped", "steps": [], "log": log}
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
    out["outputs"] = {v.name: fmu.getReal([v.valueReference])[0] for v in md.modelVariables
                      if v.causality == "output" and v.type == "Real"} if out["init"] == "ok" else {}
    calls = {
        "terminate": fmu.terminate,
        "doStep": lambda: fmu.doStep(t, 1e-4),
        "doStepAt": lambda at, h: fmu.doStep(at, h),
        "setFMUstateNULL": lambda: fmu.fmi2SetFMUstate(fmu.component, None),
        "getRealStatusNULL": lambda: fmu.fmi2GetRealStatus(fmu.component, 2, None),
        "deSerializeFMUstate": lambda text: fmu.setFMUstate(fmu.deSerializeFMUstate(text.encode())),
        "freeInstance": lambda: fmu.fmi2FreeInstance(fmu.component),
    }
    out["calls"] = []
    for name, *args in scenario.get("calls", []):
        call = calls.get(name) or getattr(fmu, name)
        out["calls"].append(attempt(lambda: call(*args)))
    fmu.fmi2FreeInstance(fmu.component)
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], json.loads(sys.stdin.read()))))
