"""Memory and file handles over long runs and repeated instantiation, in a fresh process.

    python -m tests.memory_probe long STOP_TIME RECORD_EVERY   -> peak RSS [MiB] after one belt-sigmoid run
    python -m tests.memory_probe reinstantiate N               -> RSS [MiB] and open fds after N/10 and N runs
"""

from __future__ import annotations

import json
import os
import sys

from cosim.build import ensure_built
from cosim.experiments import get_experiment
from cosim.master import Master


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


def master(**kw) -> Master:
    exp = get_experiment("belt-sigmoid")
    paths = ensure_built(sorted(set(exp.fmus.values())))
    return Master({c: paths[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
                  order=exp.order, **kw)


if __name__ == "__main__":
    if sys.argv[1] == "long":
        r = master(record_every=int(sys.argv[3])).run(float(sys.argv[2]))
        peak = rss_mib("VmHWM")
        print(json.dumps({"peak_rss_mib": peak, "rows": len(r), "status": r.status}))
    else:
        n = int(sys.argv[2])
        marks = {}
        for i in range(1, n + 1):
            master(record=["BeltDrive.y"]).run(0.001)
            if i in (n // 10, n):
                marks[i] = {"rss_mib": rss_mib(), "fds": len(os.listdir("/proc/self/fd"))}
        print(json.dumps(marks))
