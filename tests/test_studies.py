"""Controller swaps and the robustness studies (tiny versions, run serially without Dask)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from cosim.cli import main
from cosim.systems.experiments import get_experiment
from cosim.runs.runner import run_experiment
from cosim.studies.swaps import (BELT_VARIANTS, PIEZO_VARIANTS, Variant, apply_controller, belt_study, hold_study,
                           piezo_study, with_controller)


def test_with_controller_renames_the_component_and_its_columns():
    exp = with_controller(get_experiment("belt-pulse"), "Pid")
    assert exp.fmus == {"Pid": "Pid", "BeltDrive": "BeltDrive", "Trajectory": "Trajectory"}
    assert ("Pid.u", "BeltDrive.i_ref") in exp.connections and ("Trajectory.y", "Pid.y_ref") in exp.connections
    assert exp.order == ("Pid", "BeltDrive", "Trajectory")
    assert exp.controls == (("u", "Pid.u"),) and exp.weights == ()
    assert exp.step_response.sigma == "Pid.sigma"
    # only the shared interface parameters survive: C, D, eta would mean something else or nothing
    assert {k for k in exp.parameters if k.startswith("Pid.")} == {"Pid.Ts", "Pid.u_max", "Pid.f_velocity"}
    assert exp.parameters["Pid.f_velocity"] == 500.0          # the same measurement chain as the paper's law
    assert not any(k.startswith("AdalineSmc.") for k in exp.parameters)


def test_with_controller_keeps_the_family_and_refuses_the_other():
    piezo = with_controller(get_experiment("piezo-sine"), "BoundaryLayerSmcMimo")
    assert piezo.parameters["BoundaryLayerSmcMimo.GB_F"] == 1.8
    assert ("BoundaryLayerSmcMimo.V2", "PiezoPair.V2_cmd") in piezo.connections
    with pytest.raises(ValueError, match="SISO"):
        with_controller(get_experiment("belt-sigmoid"), "MadalineSmc")


def test_named_choices():
    frozen = apply_controller("belt-sigmoid", "frozen")
    assert frozen.name == "belt-sigmoid+frozen" and frozen.fmus["AdalineSmc"] == "AdalineSmc"
    assert frozen.parameters["AdalineSmc.adapt_e_weights"] is False
    assert apply_controller("piezo-sigmoid", "paper").parameters["MadalineSmc.adapt_e_weights"] is True
    leak = apply_controller("belt-sigmoid", "paper-leak").parameters
    assert leak["AdalineSmc.leak"] == 10.0 and leak["AdalineSmc.f_velocity"] == 0.0
    raw = apply_controller("piezo-sine", "paper-raw").parameters
    assert {k: raw[f"MadalineSmc.{k}"] for k in ("N_x", "N_dx", "N_F", "leak", "f_velocity", "anti_windup",
                                                  "adapt_e_weights")} == \
        {"N_x": 1.0, "N_dx": 1.0, "N_F": 1.0, "leak": 0.0, "f_velocity": 0.0, "anti_windup": False,
         "adapt_e_weights": True}
    paper = apply_controller("belt-sigmoid", "paper").parameters
    assert (paper["AdalineSmc.f_velocity"], paper["AdalineSmc.leak"], paper["AdalineSmc.anti_windup"]) == \
        (500.0, 1.0, True)
    with pytest.raises(KeyError, match="choices"):
        apply_controller("belt-sigmoid", "lqr")


def test_frozen_is_the_fixed_pid_with_zero_e_weights(fmus):
    run = run_experiment(apply_controller("belt-sigmoid", "frozen"), stop_time=0.5)
    r = run.result
    assert run.status == "ok"
    assert np.all(r["AdalineSmc.w_e"] == 0) and np.all(r["AdalineSmc.w_de"] == 0)
    np.testing.assert_array_equal(r["AdalineSmc.u"], np.clip(r["AdalineSmc.w_0"], -6.6, 6.6))


def test_tiny_belt_study_writes_tables_and_figures(fmus, tmp_path):
    variants = (BELT_VARIANTS[0], BELT_VARIANTS[3], BELT_VARIANTS[7])      # nominal, m_load x5, eta x0.1
    rows = belt_study(tmp_path, variants=variants, controllers=("paper", "pid"), stop_time=0.2, workers=0,
                      progress=False)
    assert [(r["variant"], r["controller"]) for r in rows] == [
        ("nominal", "paper"), ("nominal", "pid"), ("m_load x5", "paper"), ("m_load x5", "pid"), ("eta x0.1", "paper")]
    assert all(r["status"] == "ok" for r in rows)
    with open(tmp_path / "belt.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 5 and float(table[0]["e_rms"]) == rows[0]["e_rms"]
    md = (tmp_path / "belt.md").read_text()
    assert "| eta x0.1 |" in md and "—" in md                 # the PID has no eta
    assert (tmp_path / "belt-e_rms.png").stat().st_size > 1000


def test_tiny_hold_shows_leakage_bounding_w_de(fmus, tmp_path):
    rows = hold_study(tmp_path, stop_time=1.5, t_hold=1.0, controllers=("paper", "paper-raw", "pid"),
                      encoders=(4096,), rigs=("belt",), workers=0, progress=False)
    by = {r["controller"]: r for r in rows}
    assert all(r["status"] == "ok" and r["rig"] == "belt" for r in rows)
    # coarse encoder: the printed law's w_de runs away (about 1e3 A s/m by 1.5 s), the default
    # (speed filter, leakage) holds it near 0
    assert by["paper-raw"]["w_de_final"] > 100.0
    assert abs(by["paper"]["w_de_final"]) < 0.03 * by["paper-raw"]["w_de_final"]     # 8.5 against 559
    assert "w_de_final" not in by["pid"] and "e_rms_hold" in by["pid"]
    assert (tmp_path / "hold-weights.png").is_file() and "| encoder 4096 |" in (tmp_path / "hold.md").read_text()
    with pytest.raises(ValueError, match="unknown rig 'boat'"):
        hold_study(tmp_path, rigs=("boat",), workers=0)


def test_twenty_seconds_the_weights_settle_and_the_tracking_holds(fmus, tmp_path):
    """The default law over 20 s: each e-weight's 1 s mean changes by <= 10 % from 10 s to 20 s
    (measured: belt <= 0.1 %, piezo <= 3 %), the piezo's x_rms stays <= 0.5 um (measured
    0.35 um); the load cell's drift (0.1 N/s) moves the true force off by 2 N at 20 s."""
    rows = hold_study(tmp_path, stop_time=20.0, controllers=("paper",), encoders=(16384,), workers=0,
                      progress=False)
    by = {r["rig"]: r for r in rows}
    assert set(by) == {"belt", "piezo"} and all(r["status"] == "ok" for r in rows), rows
    for rig, weights in (("belt", ("w_e", "w_de")),
                         ("piezo", ("w_x_e", "w_x_de", "w_x_eF", "w_F_e", "w_F_de", "w_F_eF"))):
        for w in weights:
            assert abs(by[rig][f"{w}_change"]) <= 0.10, (rig, w, by[rig][f"{w}_change"])
            assert by[rig][f"{w}_final"] != 0.0, (rig, w)          # adapting, not frozen
    assert by["piezo"]["x_rms_hold"] <= 0.5e-6
    assert 0.8 * 0.35e-6 < by["piezo"]["x_rms_hold"] < 1.2 * 0.35e-6
    assert by["belt"]["e_ss"] < 2 * 2 * 3.14159 * 0.0105 / 16384     # within two encoder counts
    assert (tmp_path / "hold-piezo-weights.png").is_file()


def test_tiny_piezo_study(fmus, tmp_path):
    rows = piezo_study(tmp_path, experiments=("piezo-sigmoid",), variants=tuple(v for v in PIEZO_VARIANTS if v.label == "k_L x3"),
                       controllers=("frozen", "bl-smc"), stop_time=0.4, workers=0, progress=False)
    assert [r["controller"] for r in rows] == ["frozen", "bl-smc"]
    assert all(r["status"] == "ok" and r["x_rms"] < 1e-6 for r in rows)
    assert '"PiezoPair.substeps": 8' in rows[0]["overrides"]
    assert piezo_study(tmp_path, experiments=("piezo-nothing",), workers=0) is None


def test_a_failed_study_run_is_a_row(fmus, tmp_path):
    rows = belt_study(tmp_path, variants=(Variant("bad", {"BeltDrive.m_load": -1.0}),), controllers=("pid",),
                      stop_time=0.1, workers=0, progress=False)
    assert rows[0]["status"] == "failed" and "m_load" in rows[0]["error"]
    assert "failed" in (tmp_path / "belt.md").read_text()


def test_cli_run_swaps_the_controller(fmus, tmp_path, capsys):
    assert main(["run", "belt-pulse", "--controller", "bl-smc", "--stop-time", "0.3", "--plot",
                 "--out", str(tmp_path)]) == 0
    assert (tmp_path / "belt-pulse+bl-smc-tracking.png").is_file()
    assert "BoundaryLayerSmc" in capsys.readouterr().out
    assert main(["run", "belt-pulse", "--controller", "pid", "--set", "AdalineSmc.eta=1", "--stop-time", "0.1",
                 "--out", str(tmp_path)]) == 2
    assert "unknown component 'AdalineSmc'" in capsys.readouterr().err


def test_cosim_study_from_the_command_line_with_a_stop_time(fmus, tmp_path):
    """`cosim study belt --stop-time 0.3`: every variant and controller, values equal to single runs."""
    import subprocess
    import sys

    from cosim.fmus.sources import ROOT

    out = tmp_path / "studies"
    done = subprocess.run([sys.executable, "-m", "cosim.cli", "study", "belt", "--stop-time", "0.3", "--workers", "0",
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"belt: {out / 'belt.md'} (41 runs, 0 failed)" in done.stdout
    with open(out / "belt.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 41 and {r["status"] for r in rows} == {"ok"}
    nominal = next(r for r in rows if r["variant"] == "nominal" and r["controller"] == "paper")
    single = run_experiment("belt-sigmoid", stop_time=0.3)
    assert float(nominal["e_rms"]) == single.metrics["e_rms"]     # the study's run is the plain run
    assert {p.name for p in out.iterdir()} >= {"belt.csv", "belt.md", "belt-e_rms.png", "belt-u_tv.png"}
    refused = subprocess.run([sys.executable, "-m", "cosim.cli", "study", "hold", "--stop-time", "2", "--out",
                              str(tmp_path / "hold")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2
    assert "the hold study measures from t = 3 s on: give a stop time > 3 s" in refused.stderr
    assert not (tmp_path / "hold").exists()


def test_eta_for_gain_inverts_the_per_sample_gain_of_the_bias_path():
    from cosim.studies.swaps import eta_for_gain

    Ts, C, GB_x, GB_F = 1e-4, 1e4, 0.35e-6, 1.8
    # the experiments' learning rates have gains 1.225 (position) and 1.458 (force)
    assert 5e4 * GB_x ** 2 * (C + 1 / Ts) / Ts == pytest.approx(1.225, rel=1e-12)
    assert eta_for_gain(1.225, GB_x, Ts, C=C) == pytest.approx(5e4, rel=1e-12)
    assert eta_for_gain(1.458, GB_F, Ts) == pytest.approx(4.5e-5, rel=1e-12)
    hat = next(v for v in PIEZO_VARIANTS if v.label == "eta-hat 1.5").overrides
    assert hat["MadalineSmc.eta_F"] * GB_F ** 2 / Ts == pytest.approx(1.5, rel=1e-12)


def test_hold_metrics_against_closed_forms():
    from cosim.studies.swaps import hold_metrics

    exp = apply_controller("piezo-sine", "paper")
    t = np.arange(0, 200001) * 1e-4                     # 20 s
    w = 2.0 + 0.5 * np.sin(2 * np.pi * t)               # a weight oscillating at 1 Hz around a level ...
    w_ramp = 1.0 + 0.01 * t                              # ... and one drifting by 1 % of its level per s
    series = {"time": t, "PositionRef.y": np.sin(t), "PiezoPair.x1_true": np.sin(t) - 3e-7,
              "ForceRef.y": 0 * t, "PiezoPair.F_true": 0 * t,
              "MadalineSmc.V1": t, "MadalineSmc.V2": 0 * t,
              **{col: w for _, col in exp.weights}, "MadalineSmc.w_F_eF": w_ramp}
    m = hold_metrics(series, exp, 3.0)
    assert m["x_rms_hold"] == pytest.approx(3e-7, rel=1e-9) and m["F_rms_hold"] == 0.0
    assert m["V1_tv_per_s"] == pytest.approx(1.0, rel=1e-9)                 # V1 = t rises 1 V per s
    # whole periods: the oscillating weight's 1 s means are both 2.0
    assert abs(m["w_x_e_change"]) < 1e-4
    # the ramp's means over (9, 10] and (19, 20] s: 1.095 and 1.195 (to half a sample)
    assert m["w_F_eF_change"] == pytest.approx(0.1 / 1.095, rel=1e-3)
    assert m["w_F_eF_slope"] == pytest.approx(0.01, rel=1e-9)
    assert m["w_F_eF_at_hold"] == pytest.approx(1.03, rel=1e-12) and m["w_F_eF_final"] == pytest.approx(1.2)
