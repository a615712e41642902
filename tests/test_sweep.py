"""Sweeps on Dask: points, a small sweep on a LocalCluster, failures, reproducibility, the CLI."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from cosim.cli import main
from cosim.systems.experiments import get_experiment
from cosim.analysis.metrics import compute_metrics
from cosim.runs.runner import run_experiment
from cosim.sweeps.cluster import local_cluster_options
from cosim.sweeps.outputs import write_table
from cosim.sweeps.points import SweepError, combine_points, grid_points, parse_sample, sample_points
from cosim.sweeps.sweep import sweep


def test_grid_is_the_cartesian_product_in_order():
    pts = grid_points(["BeltDrive.m_load=1,2", "AdalineSmc.adapt_e_weights=true,false"])
    assert pts == [{"BeltDrive.m_load": 1, "AdalineSmc.adapt_e_weights": True},
                   {"BeltDrive.m_load": 1, "AdalineSmc.adapt_e_weights": False},
                   {"BeltDrive.m_load": 2, "AdalineSmc.adapt_e_weights": True},
                   {"BeltDrive.m_load": 2, "AdalineSmc.adapt_e_weights": False}]
    with pytest.raises(SweepError, match="expected COMPONENT.NAME"):
        grid_points(["m_load=1"])


def test_seeded_sample_is_reproducible_and_within_its_bounds():
    specs = ["BeltDrive.m_load=uniform:1:10", "AdalineSmc.eta=loguniform:1e-6:1e-4",
             "BeltDrive.encoder_cpr=choice:4096|16384", "BeltDrive.substeps=int:1:3"]
    a, b, c = sample_points(specs, 20, 1), sample_points(specs, 20, 1), sample_points(specs, 20, 2)
    assert a == b and a != c and len(a) == 20
    assert all(1 <= p["BeltDrive.m_load"] <= 10 and 1e-6 <= p["AdalineSmc.eta"] <= 1e-4 for p in a)
    assert {p["BeltDrive.encoder_cpr"] for p in a} == {4096, 16384}
    assert {p["BeltDrive.substeps"] for p in a} <= {1, 2, 3}
    assert len(combine_points(grid_points(["Trajectory.A=0.1,0.2"]), a)) == 40
    for bad in ("X.y=gauss:1:2", "X.y=uniform:2:1", "X.y=loguniform:0:1", "X.y=uniform:1"):
        with pytest.raises(SweepError):
            parse_sample(bad)


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(**local_cluster_options(2)) as c:       # processes=True, 2 workers
        yield c


POINTS = [{"BeltDrive.m_load": 1.0}, {"BeltDrive.m_load": -1.0}, {"BeltDrive.m_load": 4.0},
          {"BeltDrive.m_load": 10.0}]


def _strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def test_sweep_on_a_local_cluster_records_failures_and_reproduces(fmus, cluster, tmp_path):
    exp = get_experiment("belt-sigmoid")
    first = sweep(exp, POINTS, stop_time=0.3, scheduler=cluster.scheduler_address, progress=False)
    again = sweep(exp, [dict(p) for p in POINTS], stop_time=0.3, scheduler=cluster.scheduler_address,
                  progress=False)
    assert [r["run"] for r in first] == [0, 1, 2, 3]
    assert [r["status"] for r in first] == ["ok", "failed", "ok", "ok"]
    assert "BeltDrive.m_load = -1 kg is below its minimum 0 kg" in first[1]["error"]   # its declared range
    # each ok row holds the metrics of that run: the same point run here, its metrics recomputed
    # from its own result, and e_rms written out from the recorded columns
    for row, point in zip(first, POINTS):
        if row["status"] != "ok":
            continue
        run = run_experiment(exp, point, stop_time=0.3)
        want = compute_metrics(run.result, run.experiment)
        assert {k: row[k] for k in want} == pytest.approx(want, rel=0, abs=0, nan_ok=True)
        ch = run.experiment.channels[0]
        e = run.result[ch.reference] - run.result[ch.output]
        assert row["e_rms"] == pytest.approx(math.sqrt(math.fsum(e ** 2) / len(e)), rel=1e-12)
        assert row["e_max"] == np.abs(e).max()
    assert first[0]["e_rms"] != first[3]["e_rms"]
    assert _strip(first) == _strip(again)                                  # same points, same table
    files = write_table(first, tmp_path)
    with open(files["csv"]) as f:
        table = list(csv.DictReader(f))
    assert [t["status"] for t in table] == ["ok", "failed", "ok", "ok"]
    assert float(table[2]["e_rms"]) == first[2]["e_rms"]                   # full precision in the CSV
    assert "| 1 | -1 | failed |" in files["md"].read_text()


def test_a_local_cluster_of_two_processes_is_started_and_stopped(fmus):
    rows = sweep(get_experiment("belt-sigmoid"), POINTS[:2], stop_time=0.1, workers=2, progress=False)
    assert [r["status"] for r in rows] == ["ok", "failed"]


def test_cli_sweep_writes_the_table(fmus, cluster, tmp_path, capsys):
    args = ["sweep", "belt-sigmoid", "--sample", "BeltDrive.m_load=uniform:1:10", "--samples", "3", "--seed", "7",
            "--grid", "AdalineSmc.adapt_e_weights=true,false", "--stop-time", "0.2",
            "--scheduler", cluster.scheduler_address, "--out", str(tmp_path)]
    assert main(args) == 0
    out = capsys.readouterr()
    assert "6 runs, 0 failed" in out.out
    with open(tmp_path / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["AdalineSmc.adapt_e_weights"] for r in rows] == ["true"] * 3 + ["false"] * 3
    loads = [float(r["BeltDrive.m_load"]) for r in rows]
    assert loads[:3] == loads[3:] and loads == [p["BeltDrive.m_load"] for p in
                                                sample_points(["BeltDrive.m_load=uniform:1:10"], 3, 7)] * 2


@pytest.mark.parametrize("args, message", [
    (["--grid", "BeltDrive.nothing=1"], "BeltDrive has no parameter or input 'nothing'"),
    (["--sample", "BeltDrive.m_load=wild:1:2"], "unknown distribution 'wild'"),
    (["--samples", "3"], "--samples and --seed need at least one --sample"),
    (["--controller", "lqr"], "unknown controller 'lqr'"),
])
def test_cli_sweep_bad_input_is_one_line_and_exit_2(fmus, tmp_path, capsys, args, message):
    assert main(["sweep", "belt-sigmoid", "--out", str(tmp_path)] + args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
