"""``cosim tune`` (cosim.studies.gain_search): a seeded search over a controller's gains.

On the C plant (tests/c_plant, the carriage of docs/tutorials/your-own-plant.md) with the law's gains from
its GB, a short sigmoid (0.1 m, mid-point 0.25 s, 0.5 s): the search finds gains with a lower
e_rms than those, within a limit on u's total variation; the same seed and budget give the same
trial table serially and on two Dask workers; failed and over-the-limit trials are infeasible;
bad input is refused in one line before anything runs.
"""

from __future__ import annotations

import csv
import math
from dataclasses import replace

import pytest

from cosim.cli import main
from cosim.systems.experiments import load_experiment
from cosim.studies.gain_search import Range, experiment_file_text, gain_search, parse_limit
from cosim.analysis.metrics import metric_names
from cosim.runs.runner import run_experiment
from tests.fmu_helpers import build_c_plant
from tests.test_own_plant import belt_loop_for, carriage_experiment

#: cosim identify of the carriage (docs/tutorials/your-own-plant.md, section 2) [m/(A s^2)]
GB_IDENTIFIED = 9.92246

#: the short sigmoid the carriage tracks here [m, 1/s, s]
SHORT_SIGMOID = {"Trajectory.A": 0.1, "Trajectory.a": 20.0, "Trajectory.t0": 0.25}


@pytest.fixture(scope="module")
def carriage_file(tmp_path_factory):
    """The carriage experiment with the law's gains from the identified GB (docs/tutorials/your-own-plant.md,
    section 3) as an experiment file, its FMU compiled beside it."""
    folder = tmp_path_factory.mktemp("tune")
    fmu = build_c_plant(folder)
    exp = replace(carriage_experiment(belt_loop_for(GB_IDENTIFIED), fmu), name="carriage-short", stop_time=0.5)
    path = folder / "carriage.toml"
    path.write_text(experiment_file_text(exp.with_parameters(SHORT_SIGMOID)))
    return path


@pytest.fixture(scope="module")
def start_metrics(carriage_file):
    """The metrics of the gains from GB (the experiment's own)."""
    run = run_experiment(load_experiment(carriage_file))
    assert run.error is None
    return run.metrics


def _table(path):
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(f)]


def test_tune_beats_the_gains_from_gb_within_the_limit(carriage_file, start_metrics, tmp_path, capsys):
    limit = 1.5 * start_metrics["u_tv"]
    out = tmp_path / "tuned"
    code = main(["tune", str(carriage_file), "--objective", "e_rms", "--limit", f"u_tv<={limit!r}",
                 "--budget", "12", "--workers", "1", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0
    rows = list(csv.DictReader(open(out / "trials.csv", newline="")))
    assert len(rows) == 12
    start = next(r for r in rows if r["trial"] == "0")       # trial 0: the experiment's own gains
    own = load_experiment(carriage_file).parameters
    assert [float(start[n]) for n in ("eta", "C", "D")] == [own[f"AdalineSmc.{n}"] for n in ("eta", "C", "D")]
    assert float(start["e_rms"]) == start_metrics["e_rms"]
    best = rows[0]                                            # best first
    assert best["status"] == "ok" and float(best["u_tv"]) <= limit
    assert float(best["e_rms"]) < 0.8 * start_metrics["e_rms"]
    # a trial is feasible exactly when it is within the limit; feasible ones first, by e_rms
    assert all((r["status"] == "ok") == (float(r["u_tv"]) <= limit) for r in rows if r["status"] in ("ok", "limit"))
    statuses = [r["status"] for r in rows]
    assert statuses == sorted(statuses, key=lambda s: s != "ok")
    ok = [float(r["e_rms"]) for r in rows if r["status"] == "ok"]
    assert ok == sorted(ok)
    # the best gains as an experiment file: cosim run gives the trial's numbers
    tuned = load_experiment(out / "best.toml")
    assert tuned.parameters["AdalineSmc.eta"] == float(best["eta"])
    assert {k: v for k, v in tuned.parameters.items() if k.split(".")[1] not in ("eta", "C", "D")} == \
        {k: v for k, v in own.items() if k.split(".")[1] not in ("eta", "C", "D")}     # the others kept
    rerun = run_experiment(tuned)
    assert rerun.metrics["e_rms"] == float(best["e_rms"])
    assert f"best e_rms {float(best['e_rms']):.4g} (trial {best['trial']})" in printed
    assert (out / "trials.md").read_text().count("\n| ") == 1 + 12      # the heading row and 12 trials


def test_same_seed_same_table_serial_and_on_dask(carriage_file):
    exp = load_experiment(carriage_file)
    # trial 0 and 1 at random, then 2 batches of 2 from the sampler's model of the trials told before
    kw = dict(objective="e_rms", limits=[parse_limit("u_max<=6", metric_names(exp))], batch=2, stop_time=0.3)
    serial = gain_search(exp, seed=3, workers=0, budget=6, **kw).rows
    on_dask = gain_search(exp, seed=3, workers=2, budget=6, **kw).rows
    other_seed = gain_search(exp, seed=4, workers=0, budget=3, **kw).rows

    def strip(rows):
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(serial) == strip(on_dask)
    assert sorted(r["trial"] for r in serial) == list(range(6))
    # trial 0 is the experiment's own gains with any seed; the sampled ones follow the seed
    assert {r["eta"] for r in serial if r["trial"]}.isdisjoint({r["eta"] for r in other_seed if r["trial"]})


def test_failed_and_over_the_limit_trials_are_infeasible(carriage_file, tmp_path, capsys):
    exp = load_experiment(carriage_file)
    # a sampling time that neither divides nor is a multiple of the 0.1 ms step: every run is refused
    failed = gain_search(exp, objective="e_rms", ranges=[Range("Ts", 1.3e-4, 1.7e-4)], budget=2, workers=0)
    assert [r["status"] for r in failed.rows] == ["failed", "failed"]
    assert all(r["error"] and math.isnan(r["e_rms"]) for r in failed.rows)
    assert failed.best is None and failed.tuned is None
    out = tmp_path / "none"
    code = main(["tune", str(carriage_file), "--objective", "e_rms", "--limit", "e_rms<=1e-12", "--budget", "2",
                 "--workers", "0", "--out", str(out)])
    assert code == 1
    assert "no feasible trial: 2 trials, 0 failed, 2 over a limit" in capsys.readouterr().out
    assert [r["status"] for r in _table(out / "trials.csv")] == ["limit", "limit"]
    assert not (out / "best.toml").exists()


@pytest.mark.parametrize("args, message", [
    (["--objective", "e_mean"], "--objective 'e_mean' is not a metric of belt-sigmoid+paper: its metrics are e_rms, "),
    (["--objective", "e_rms", "--limit", "u_width<=3"], "--limit 'u_width<=3': 'u_width' is not a metric"),
    (["--objective", "e_rms", "--limit", "u_tv<500"], "--limit 'u_tv<500': expected METRIC<=VALUE or METRIC>=VALUE"),
    (["--objective", "e_rms", "--limit", "u_tv<=lots"], "--limit 'u_tv<=lots': 'lots' is not a finite number"),
    (["--objective", "e_rms", "--budget", "0"], "--budget 0: give a whole number >= 1"),
    (["--objective", "e_rms", "--params", "Kp=1:10"], "--params 'Kp=1:10': AdalineSmc has no Real parameter 'Kp'"),
    (["--objective", "e_rms", "--params", "eta=1e-4:1e-5"], "--params 'eta=1e-4:1e-5': need 0 < LO < HI"),
    (["--objective", "e_rms", "--params", "eta=0:1e-5"], "need 0 < LO < HI (the range is log-uniform)"),
    (["--objective", "e_rms", "--batch", "0"], "--batch 0: give a whole number >= 1"),
    (["--objective", "x_rms", "--stop-time", "0.2"], "--stop-time 0.2: the metrics of piezo-sine+paper count from "
                                                     "t = 0.3 s on: give a stop time after it"),
])
def test_bad_input_is_refused_before_running(args, message, tmp_path, capsys):
    out = tmp_path / "never"
    experiment = "piezo-sine" if "x_rms" in args else "belt-sigmoid"
    code = main(["tune", experiment, "--controller", "paper", *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_default_space_per_controller():
    from cosim.systems.experiments import get_experiment
    from cosim.studies.gain_search import search_space
    from cosim.studies.swaps import apply_controller
    from cosim.systems.tuning import baseline_gains

    law, start = search_space(get_experiment("belt-sigmoid"), "AdalineSmc", "AdalineSmc")
    expected = [("eta", 1e-6, 1e-4), ("C", 2.5, 40.0), ("D", 50.0, 800.0)]
    assert [r.name for r in law] == [n for n, _, _ in expected]
    assert all(math.isclose(r.low, lo) and math.isclose(r.high, hi) for r, (_, lo, hi) in zip(law, expected))
    assert start == {"eta": 1e-5, "C": 10.0, "D": 200.0}
    pid, start = search_space(apply_controller("belt-sigmoid", "pid"), "Pid", "Pid")
    gains = baseline_gains("Pid", {"GB": 63.0, "C": 10.0})
    assert [r.name for r in pid] == ["Kp", "Ki", "Kd"]
    assert all(math.isclose(start[n], gains[n]) for n in start)
    bl, _ = search_space(apply_controller("belt-sigmoid", "bl-smc"), "BoundaryLayerSmc", "BoundaryLayerSmc")
    assert [r.name for r in bl] == ["k", "phi"]
