"""Long runs, many instances, repeated instantiation, reproducibility."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from cosim.fmus.sources import FMU_SOURCES, ROOT
from cosim.systems.experiments import EXPERIMENTS, get_experiment
from cosim.master.loop import Master
from cosim.runs.runner import run_experiment
from tests.fmu_helpers import drive, loop_copies, renamed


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


def test_re_instantiating_400_times_keeps_file_handles_and_memory_flat(fmus):
    """Runs 200..400 (600 freed and re-made instances): fds constant, no Python heap growth, RSS flat.

    Measured: -40..-140 heap blocks, +0.02 MiB RSS or, when the interpreter resizes a large dict
    in the window, +0.4 MiB once (pythonfmu 0.7 alone: +84,000 blocks, +9 MiB). The heap blocks
    are the exact measure; RSS is bounded loosely.
    """
    marks = probe("reinstantiate", "400")
    first, last = marks["200"], marks["400"]
    assert last["fds"] == first["fds"]
    assert last["blocks"] - first["blocks"] < 300, marks              # < 0.5 block per instance
    assert (last["rss_mib"] - first["rss_mib"]) * 1024 < 1200, marks   # < 2 KiB per instance


def test_instances_that_cannot_be_reused_keep_at_most_what_the_export_library_keeps(fmus):
    """New instance names every run: each is a real fmi2Instantiate; about 14 blocks, 2 KiB each.

    Without the entry module (fmu_runtime/pythonfmu_entry.py) it was about 140 blocks, 15 KiB.
    """
    marks = probe("reinstantiate", "400", "renamed")
    first, last = marks["200"], marks["400"]
    assert last["fds"] == first["fds"]
    assert (last["blocks"] - first["blocks"]) / 600 < 20, marks
    assert (last["rss_mib"] - first["rss_mib"]) * 1024 / 600 < 4, marks


def test_a_host_that_unzips_the_fmu_for_every_run_loads_the_export_library_once(fmus):
    """fmpy.simulate_fmu 100 times: one export library in the process, RSS about flat.

    Measured: +0.03 MiB over runs 50..100; each run used to load a copy (about 290 KB) that stayed.
    """
    marks = probe("unzip-anew", "100")
    first, last = marks["50"], marks["100"]
    assert first["export_libraries"] == last["export_libraries"] == 1, marks
    assert (last["rss_mib"] - first["rss_mib"]) * 1024 / 50 < 32, marks


def reuse_probe(fmu, specs):
    proc = subprocess.run([sys.executable, "-m", "tests.reuse_probe", str(fmu)],
                          input=json.dumps(specs), cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"the FMU crashed its host (exit {proc.returncode}): {proc.stderr[-2000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_freed_instance_comes_back_as_a_fresh_one(fmus):
    """Same name and folder: from the third instance on the FMU hands back the parked one, reset.

    Its parameters and state start from the defaults again, a refused parameter is reported to
    the new host only, and an instance under another name is a new one.
    """
    heavy = {"m_load": 10.0}
    runs = reuse_probe(fmus["BeltDrive"], [
        {"name": "belt"}, {"name": "belt", "parameters": heavy}, {"name": "belt"},
        {"name": "belt", "parameters": heavy}, {"name": "belt", "parameters": {"m_load": -1.0}},
        {"name": "belt"}, {"name": "other"}])
    default, loaded = runs[0]["outputs"], runs[1]["outputs"]
    assert default != loaded
    assert len({r["record"] for r in runs[1:6]}) == 1 and runs[1]["record"]     # reused from the second on
    assert runs[6]["record"] != runs[1]["record"]
    assert len({r["component"] for r in runs}) == 7               # under a new handle each time
    assert runs[2]["outputs"] == default and runs[5]["outputs"] == default and runs[6]["outputs"] == default
    assert runs[3]["outputs"] == loaded
    assert runs[4]["init"] == "error"
    assert any("m_load = -1.0 kg is out of range" in m for _, m in runs[4]["log"]), runs[4]["log"]
    assert all(not r["log"] for k, r in enumerate(runs) if k != 4)


@pytest.mark.parametrize("name", sorted(FMU_SOURCES))
def test_every_fmu_reused_gives_what_a_new_one_gives(fmus, name):
    runs = reuse_probe(fmus[name], [{"name": "x"}] * 4)
    assert runs[2]["record"] == runs[1]["record"] == runs[3]["record"] and runs[1]["record"]
    assert all(r["init"] == "ok" and r["outputs"] == runs[0]["outputs"] for r in runs), runs


FIFTY = [
    # experiment, the parameter that differs between loops, its two values, compared outputs
    ("belt-sigmoid", "BeltDrive.m_load", (2.0, 10.0), ("BeltDrive.y_true", "AdalineSmc.u")),
    ("piezo-sine", "PiezoPair.k_L", (3e7, 4.5e7), ("PiezoPair.x1_true", "PiezoPair.F_true", "MadalineSmc.V1",
                                                  "MadalineSmc.V2")),
]


@pytest.mark.parametrize("name, varied, values, outputs", FIFTY)
def test_fifty_instances_of_each_fmu_in_one_process_stay_independent(fmus, name, varied, values, outputs):
    """50 copies of an experiment's loop in one master, every other one with another parameter value:
    each gives exactly what the experiment alone gives with its value, so nothing crosses over."""
    exp = get_experiment(name)
    values_of = [values[k % 2] for k in range(50)]
    loops = loop_copies(exp, fmus, [str(k) for k in range(50)], lambda s: {varied: values_of[int(s)]})
    record = [renamed(o, str(k)) for k in range(50) for o in outputs]
    r = Master(**loops, record=record).run(0.1)
    single = {v: run_experiment(exp, {varied: v}, stop_time=0.1).result for v in values}
    for k, value in enumerate(values_of):
        for o in outputs:
            np.testing.assert_array_equal(r[renamed(o, str(k))], single[value][o])
    assert not np.array_equal(r[renamed(outputs[0], "0")], r[renamed(outputs[0], "1")])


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

    cosim.master.loop ends the process with _exit after Python's finalisation, so the
    libraries' exit-time finalisers (which corrupt the heap when several copies are
    loaded: the full test suite aborted with 134 before) never run. This checks that
    the exit status and the flushed output come through that path, three times.
    """
    script = f"""
import sys
sys.path.insert(0, {str(ROOT)!r})
import cosim.master.loop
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
