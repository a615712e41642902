"""Instantiate, run and free one FMU several times from one unzip folder, in a fresh process.

    echo '[{"name": "belt", "parameters": {...}}, ...]' | python -m tests.reuse_probe FMU.fmu

Each entry is one instance: a new host logger, fmi2Instantiate with that instance name,
the parameters, initialisation, 50 steps of 0.1 ms with every Real input at 1.0, the
Real outputs, fmi2Terminate (after a successful initialisation only, as FMI 2.0 allows) and
fmi2FreeInstance. Prints, as JSON, a list with each instance's component address, the
address of the shim's record of it (``record``: of the values it shares with the Python slave),
initialisation status, outputs and log. Run in a subprocess, a crash fails the calling
test instead of the test suite.
"""

from __future__ import annotations

import ctypes
import gc
import json
import sys
import tempfile

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from tests.fmu_probe import NAMES, host_callbacks


def shared_values(name: str) -> int | None:
    """The address of the values the shim shares with the live Python slave named ``name``: the shim's
    record of the instance keeps them, so a parked instance taken back has the same (None: none)."""
    gc.collect()
    views = [o._values for o in gc.get_objects() if hasattr(type(o), "_share_values")
             and o.__dict__.get("instance_name") == name and o.__dict__.get("_values") is not None]
    return ctypes.addressof(ctypes.c_double.from_buffer(views[-1])) if len(views) == 1 else None


def one_instance(md, unzip: str, spec: dict, keep: list) -> dict:
    log: list = []
    cb = host_callbacks(log)
    keep.append(cb)
    vr = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=spec["name"])
    fmu.instantiate(callbacks=cb, loggingOn=True)
    out = {"component": ctypes.cast(fmu.component, ctypes.c_void_p).value, "record": shared_values(spec["name"]),
           "log": log, "outputs": {}}
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    for name, value in spec.get("parameters", {}).items():
        ref, t = vr[name]
        {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean}[t]([ref], [value])
    try:
        fmu.exitInitializationMode()
        out["init"] = "ok"
    except FMICallException as exc:
        out["init"] = NAMES[exc.status]
    if out["init"] == "ok":
        for k in range(50):
            if inputs:
                fmu.setReal(inputs, [1.0] * len(inputs))
            fmu.doStep(k * 1e-4, 1e-4)
        out["outputs"] = {v.name: fmu.getReal([v.valueReference])[0] for v in md.modelVariables
                          if v.causality == "output" and v.type == "Real"}
        fmu.terminate()             # FMI 2.0 allows it after initialisation only (not in state error)
    fmu.fmi2FreeInstance(fmu.component)     # the library stays loaded
    return out


def main(path: str, specs: list) -> list:
    md = read_model_description(path)
    unzip = extract(path, tempfile.mkdtemp(prefix="reuse_probe_"))
    keep: list = []
    return [one_instance(md, unzip, spec, keep) for spec in specs]


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], json.loads(sys.stdin.read()))))
