"""Memory and file handles over long runs and repeated instantiation, in a fresh process.

    python -m tests.memory_probe long STOP_TIME RECORD_EVERY   -> peak RSS [MiB] after one belt-sigmoid run
    python -m tests.memory_probe reinstantiate N [renamed]     -> RSS [MiB], open fds and Python heap blocks
                                                                  after N/2 and N runs

    python -m tests.memory_probe unzip-anew N                  -> RSS [MiB], heap blocks and loaded export
                                                                  libraries after N/2 and N fmpy.simulate_fmu runs

    python -m tests.memory_probe cli ARGS ...                  -> exit code and peak RSS [MiB] of ``cosim ARGS``

    python -m tests.memory_probe keys FMU K ROUNDS             -> RSS [MiB] and Python heap blocks after rounds
                                                                  3 and ROUNDS, each round making, stepping and
                                                                  freeing K instances of FMU named k0 .. k(K-1)

Each reinstantiation run makes, runs and frees a new 3-FMU belt loop. ``renamed`` gives
the components new instance names every run, so the FMUs cannot hand back a parked
instance (fmu_runtime/status_shim.c) and every run is a real fmi2Instantiate.
"""

from __future__ import annotations

import gc
import json
import os
import sys

from cosim.fmus.build import ensure_built
from cosim.systems.experiments import get_experiment
from cosim.master.loop import Master
from tests.fmu_helpers import loop_copies


def rss_mib(field: str = "VmRSS") -> float:
    """Resident set size (or its peak, ``VmHWM``) of this process [MiB].

    ``getrusage``'s ru_maxrss is not used: Linux carries it over exec from the parent
    that forked this process, so a small child of a large parent reports the parent's peak.
    """
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    return float("nan")


def export_libraries() -> int:
    """How many distinct pythonfmu export library files this process has mapped."""
    with open("/proc/self/maps") as f:
        return len({line.split(None, 5)[5].strip() for line in f if "pythonfmu-export" in line})


def master(suffix: str = "", **kw) -> Master:
    """The belt-sigmoid loop, its components named ``<component><suffix>``."""
    exp = get_experiment("belt-sigmoid")
    paths = ensure_built(sorted(set(exp.fmus.values())))
    return Master(**loop_copies(exp, paths, [suffix]), **kw)


if __name__ == "__main__":
    if sys.argv[1] == "long":
        r = master(record_every=int(sys.argv[3])).run(float(sys.argv[2]))
        peak = rss_mib("VmHWM")
        print(json.dumps({"peak_rss_mib": peak, "rows": len(r), "status": r.status}))
    elif sys.argv[1] == "unzip-anew":
        # fmpy's simulate_fmu unzips the FMU into a new folder, loads its library and unloads it, every run
        from fmpy import simulate_fmu

        n = int(sys.argv[2])
        path = ensure_built(["BeltDrive"])["BeltDrive"]
        marks = {}
        for i in range(1, n + 1):
            simulate_fmu(str(path), stop_time=1e-3, step_size=1e-4, output=["y"])
            if i in (n // 2, n):
                gc.collect()
                marks[i] = {"rss_mib": rss_mib(), "blocks": sys.getallocatedblocks(),
                            "export_libraries": export_libraries()}
        print(json.dumps(marks))
    elif sys.argv[1] == "cli":
        from cosim.cli import main

        rc = main(sys.argv[2:])
        print(json.dumps({"rc": rc, "peak_rss_mib": rss_mib("VmHWM")}))
    elif sys.argv[1] == "keys":
        # K distinct instance keys of one FMU (one unzip folder), freed and re-made round after round:
        # from the third round on every instantiation can take back the instance parked under its key
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        path = ensure_built([sys.argv[2]])[sys.argv[2]]
        k, rounds = int(sys.argv[3]), int(sys.argv[4])
        md = read_model_description(str(path))
        unzip = extract(str(path))
        marks = {}
        for r in range(1, rounds + 1):
            for i in range(k):
                fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                                instanceName=f"k{i}")
                fmu.instantiate()
                fmu.setupExperiment(startTime=0.0)
                fmu.enterInitializationMode()
                fmu.exitInitializationMode()
                for s in range(5):
                    fmu.doStep(s * 1e-4, 1e-4)
                fmu.terminate()
                fmu.fmi2FreeInstance(fmu.component)      # the library stays loaded
            gc.collect()            # every round: FMU2Slave objects are cycles; RSS is then steady too
            if r in (3, rounds):
                marks[r] = {"rss_mib": rss_mib(), "blocks": sys.getallocatedblocks()}
        print(json.dumps(marks))
    else:
        n = int(sys.argv[2])
        renamed = sys.argv[3:] == ["renamed"]
        marks = {}
        for i in range(1, n + 1):
            suffix = f"_{i}" if renamed else ""
            master(suffix, record=[f"BeltDrive{suffix}.y"]).run(0.001)
            if i in (n // 2, n):
                gc.collect()
                marks[i] = {"rss_mib": rss_mib(), "fds": len(os.listdir("/proc/self/fd")),
                            "blocks": sys.getallocatedblocks()}
        print(json.dumps(marks))
