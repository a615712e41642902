"""A co-simulation loop a user writes with fmpy alone: no project package, nothing but fmpy.

Run as ``python plain_fmpy_loop.py < spec.json``; prints a JSON object
``{"names": [...], "rows": [[t, v1, ...], ...], "modules": [...]}`` on stdout.

The spec: ``fmus`` {component: FMU path}, ``parameters`` [[component, name, type, value]],
``connections`` [["A.y", "B.u"]] (FMI 2.0 and FMI 3.0 FMUs alike: Real values through
getReal/setReal or getFloat64/setFloat64), ``order`` [component, ...] (Gauss–Seidel: each component's
inputs come from the latest outputs), ``step`` [s], ``steps`` (count), ``outputs`` ["A.y", ...].
Time is t = k·step. ``modules`` lists the top-level modules that came into this process while it
ran, ``fmu_modules`` those of them loaded from the FMUs' folders.
"""

import json
import sys

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave


def main() -> int:
    spec = json.load(sys.stdin)
    before = set(sys.modules)
    slaves, md, folders = {}, {}, []
    for comp, path in spec["fmus"].items():
        md[comp] = read_model_description(path)
        folders.append(str(extract(path)))
        slave = FMU3Slave if md[comp].fmiVersion == "3.0" else FMU2Slave
        slaves[comp] = slave(guid=md[comp].guid, unzipDirectory=folders[-1],
                             modelIdentifier=md[comp].coSimulation.modelIdentifier, instanceName=comp)
    vr = {(c, v.name): v.valueReference for c, m in md.items() for v in m.modelVariables}
    fmi3 = {c for c, m in md.items() if m.fmiVersion == "3.0"}
    for comp, s in slaves.items():
        s.instantiate(loggingOn=True)
        if comp in fmi3:
            s.enterInitializationMode(startTime=0.0)
        else:
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
    for comp, name, kind, value in spec["parameters"]:
        setter = {"Real": "setReal", "Integer": "setInteger", "Boolean": "setBoolean", "String": "setString",
                  "Float64": "setFloat64", "Int32": "setInt32"}[kind]
        getattr(slaves[comp], setter)([vr[comp, name]], [value])
    for s in slaves.values():
        s.exitInitializationMode()
    latest = {}
    wanted = {q for pair in spec["connections"] for q in pair[:1]} | set(spec["outputs"])

    def read(comp):
        names = sorted(q for q in wanted if q.split(".", 1)[0] == comp)
        get = slaves[comp].getFloat64 if comp in fmi3 else slaves[comp].getReal
        for q, value in zip(names, get([vr[comp, q.split(".", 1)[1]] for q in names])):
            latest[q] = value

    for comp in slaves:
        read(comp)
    h = spec["step"]
    rows = [[0.0] + [latest[q] for q in spec["outputs"]]]
    for k in range(spec["steps"]):
        t = k * h
        for comp in spec["order"]:
            inputs = [(dst.split(".", 1)[1], latest[src]) for src, dst in spec["connections"]
                      if dst.split(".", 1)[0] == comp]
            if inputs:
                put = slaves[comp].setFloat64 if comp in fmi3 else slaves[comp].setReal
                put([vr[comp, n] for n, _ in inputs], [v for _, v in inputs])
            slaves[comp].doStep(currentCommunicationPoint=t, communicationStepSize=h)
            read(comp)
        rows.append([(k + 1) * h] + [latest[q] for q in spec["outputs"]])
    for s in slaves.values():
        s.terminate()
        s.freeInstance()
    new = set(sys.modules) - before
    modules = sorted({m.split(".")[0] for m in new})
    fmu_modules = sorted({m.split(".")[0] for m in new
                          if any(str(getattr(sys.modules.get(m), "__file__", None) or "").startswith(f) for f in folders)})
    json.dump({"names": spec["outputs"], "rows": rows, "modules": modules, "fmu_modules": fmu_modules}, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
