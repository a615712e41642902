"""Long runs, many instances, repeated instantiation, reproducibility."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from cosim.build import ROOT
from cosim.experiments import EXPERIMENTS, get_experiment
from cosim.master import Master
from cosim.runner import run_experiment
from tests.fmu_helpers import drive


def probe(*args):
    proc = subprocess.run([sys.executable, "-m", "tests.memory_probe", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_60_s_run_with_decimated_recording_keeps_memory_flat(fmus):
    """600,000 steps recorded every 100th: peak RSS no higher than a 3 s run recorded every step."""
    short = probe("long", "3", "1")
    long = probe("long", "60", "100")
    assert long["status"] == "ok" and long["rows"] == 6001
    assert long["peak_rss_mib"] <= short["peak_rss_mib"] + 2.0, (short, long)


def test_re_instantiating_200_times_keeps_file_handles_and_memory_bounded(fmus):
    """fds are constant; RSS grows by what pythonfmu 0.7 keeps per freed instance (measured ~15 KB)."""
    marks = probe("reinstantiate", "200")
    first, last = marks["20"], marks["200"]
    assert last["fds"] == first["fds"]
    per_instance_kib = (last["rss_mib"] - first["rss_mib"]) * 1024 / (180 * 3)
    assert per_instance_kib < 64, marks


def test_fifty_instances_of_each_fmu_in_one_process_stay_independent(fmus):
    """50 belt loops in one master: equal parameters give equal results, different ones differ."""
    exp = get_experiment("belt-sigmoid")
    components, connections, parameters = {}, [], {}
    loads = [2.0 if k % 2 == 0 else 10.0 for k in range(50)]
    for k, load in enumerate(loads):
        for comp, fmu in exp.fmus.items():
            components[f"{comp}{k}"] = fmus[fmu]
        for src, dst in exp.connections:
            (sc, sv), (dc, dv) = src.split("."), dst.split(".")
            connections.append((f"{sc}{k}.{sv}", f"{dc}{k}.{dv}"))
        for name, value in exp.parameters.items():
            comp, var = name.split(".")
            parameters[f"{comp}{k}.{var}"] = value
        parameters[f"BeltDrive{k}.m_load"] = load
    order = [f"{c}{k}" for k in range(50) for c in exp.order]
    record = [f"BeltDrive{k}.y_true" for k in range(50)] + [f"AdalineSmc{k}.u" for k in range(50)]
    r = Master(components, connections, parameters=parameters, order=order, record=record).run(0.1)
    single = {load: run_experiment(exp, {"BeltDrive.m_load": load}, stop_time=0.1).result for load in (2.0, 10.0)}
    for k, load in enumerate(loads):
        np.testing.assert_array_equal(r[f"BeltDrive{k}.y_true"], single[load]["BeltDrive.y_true"])
        np.testing.assert_array_equal(r[f"AdalineSmc{k}.u"], single[load]["AdalineSmc.u"])
    assert not np.array_equal(r["BeltDrive0.y_true"], r["BeltDrive1.y_true"])


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_two_runs_give_bit_identical_result_files(fmus, tmp_path, name):
    files = []
    for k in range(2):
        run = run_experiment(name, stop_time=0.5)
        files.append(run.result.to_csv(tmp_path / f"{k}.csv").read_bytes())
    assert files[0] == files[1]


def test_a_seed_changes_the_noise_and_nothing_else(fmus):
    n = 3000
    t = np.arange(n) * 1e-4
    inputs = {"V1_cmd": 100 * np.minimum(t / 0.1, 1.0), "V2_cmd": 100 * np.minimum(t / 0.1, 1.0)}
    outs = ["x1", "F", "x1_true", "x2_true", "F_true", "V1", "V2"]
    a = drive(fmus["PiezoPair"], inputs, outs, {"seed": 1})
    b = drive(fmus["PiezoPair"], inputs, outs, {"seed": 2})
    c = drive(fmus["PiezoPair"], inputs, outs, {"seed": 1})
    for k in ("x1_true", "x2_true", "F_true", "V1", "V2"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert a["F_true"].max() > 10.0                   # the stacks met: the force channel was exercised
    for k in ("x1", "F"):
        assert not np.array_equal(a[k], b[k]), k
        np.testing.assert_array_equal(a[k], c[k], err_msg=k)


def test_a_process_that_loaded_many_fmu_libraries_exits_with_its_own_status(fmus):
    """Separately extracted copies of pythonfmu's export library, then exit code 7.

    cosim.master ends the process with _exit after Python's finalisation, so the
    libraries' exit-time finalisers (which corrupt the heap when several copies are
    loaded: the full test suite aborted with 134 before) never run. This checks that
    the exit status and the flushed output come through that path, three times.
    """
    script = f"""
import sys
sys.path.insert(0, {str(ROOT)!r})
import cosim.master
from tests.fmu_helpers import Slave
paths = {[str(p) for p in fmus.values()]!r}
slaves = [Slave(p, name=f"s{{k}}") for k, p in enumerate(paths)]
for s in slaves:
    s.fmu.doStep(0.0, 1e-4)
    s.close()
print("done", flush=True)
sys.exit(7)
"""
    for _ in range(3):
        proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
        assert proc.stdout.strip() == "done", proc.stderr[-2000:]
        assert proc.returncode == 7, proc.stderr[-2000:]
