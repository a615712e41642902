"""``cosim study pareto``: each controller's knob scaled, error against effort, the front (short runs)."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.systems.experiments import get_experiment
from cosim.studies.pareto import ParetoError, condition_overrides, knob_point, non_dominated, pareto_study, pareto_tasks

ROOT = Path(__file__).resolve().parent.parent
OWN_SYSTEM = ROOT / "examples" / "own-system" / "own-system.toml"
STOP = 0.2     # s: the sigmoid has barely started, enough to give every metric a value


def test_non_dominated_on_a_known_table():
    #        effort x, error y
    points = [(1.0, 10.0),    # front: least effort
              (2.0, 5.0),     # front
              (2.0, 6.0),     # beaten by (2, 5): same effort, more error
              (3.0, 5.0),     # beaten by (2, 5): more effort, same error
              (4.0, 1.0),     # front: least error
              (5.0, 0.5),     # front
              (6.0, 0.5),     # beaten by (5, 0.5)
              (math.nan, 0.1),  # a failed run: never on the front, beats nothing
              (0.5, 20.0)]    # front
    x, y = zip(*points)
    assert non_dominated(x, y) == [True, True, False, False, True, True, False, False, True]
    assert non_dominated([1.0, 1.0], [2.0, 2.0]) == [True, True]        # equal points do not beat each other


def test_each_knob_scales_what_it_says():
    belt = get_experiment("belt-sigmoid")
    eta0, GB, Ts = belt.parameters["AdalineSmc.eta"], belt.parameters["AdalineSmc.GB"], 1e-4
    for choice in ("paper", "frozen"):
        exp, info = knob_point(belt, choice, 3.0)
        assert exp.parameters["AdalineSmc.eta"] == pytest.approx(3.0 * eta0)
        assert info["knob_value"] == pytest.approx(3.0 * eta0 * GB ** 2 / Ts)
        assert info["Kd"] == pytest.approx(3.0 * eta0 * GB / Ts)             # K = eta GB / Ts
        assert exp.parameters["AdalineSmc.adapt_e_weights"] is (choice == "paper")
    pid, info = knob_point(belt, "pid", 2.0)
    w = 500.0                                                                # 2 x the 250 rad/s triple pole
    assert info["knob_value"] == w
    assert {k: pid.parameters[f"Pid.{k}"] for k in ("Kp", "Ki", "Kd", "Tt")} == pytest.approx(
        {"Kp": 3 * w ** 2 / GB, "Ki": w ** 3 / GB, "Kd": 3 * w / GB, "Tt": math.sqrt(3) / w})
    bl, info = knob_point(belt, "bl-smc", 0.5)
    assert {k: bl.parameters[f"BoundaryLayerSmc.{k}"] for k in ("C", "k", "phi")} == pytest.approx(
        {"C": 125.0, "k": 30.0, "phi": 30.0 / 125.0})                       # phi = k / lambda: the balance
    assert info["Kd"] == pytest.approx(2 * 125.0 / GB)


def test_belt_conditions_and_refusals(fmus):
    belt = get_experiment("belt-sigmoid")
    assert condition_overrides(belt, ("nominal", "load5", "coarse")) == \
        {"nominal": {}, "load5": {"BeltDrive.m_load": 10.0}, "coarse": {"BeltDrive.encoder_cpr": 1638}}
    with pytest.raises(ParetoError, match="BeltDrive has no parameter or input 'mass'"):
        condition_overrides(belt, ("load5",), load=("BeltDrive.mass", 5.0))
    # a parameter at 0 stays 0 under any factor: refused, not run as a copy of the nominal condition
    empty = replace(belt, parameters={**belt.parameters, "BeltDrive.m_load": 0.0})
    with pytest.raises(ParetoError, match="BeltDrive.m_load is 0 in experiment 'belt-sigmoid'"):
        condition_overrides(empty, ("load5",))
    with pytest.raises(ParetoError, match="unknown condition 'wet'"):
        condition_overrides(belt, ("wet",))
    with pytest.raises(ParetoError, match="MIMO"):
        pareto_tasks("piezo-sine", conditions=("nominal",))


def test_a_condition_the_experiment_cannot_express_is_refused_before_a_run(capsys, tmp_path):
    code = main(["study", "pareto", "--experiment", str(OWN_SYSTEM), "--conditions", "nominal,load5",
                 "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip() == ("cosim: error: condition load5: experiment 'own-system' names no load (mass) "
                           "parameter: give --load COMPONENT.NAME=FACTOR")
    assert not (tmp_path / "out" / "pareto.csv").exists()
    assert main(["study", "belt", "--points", "3"]) == 2
    assert "--points is for the pareto study" in capsys.readouterr().err


def _table(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_small_pareto_on_dask_rows_figure_and_the_same_table_serially(fmus, tmp_path, capsys):
    out = tmp_path / "dask"
    code = main(["study", "pareto", "--experiment", "belt-sigmoid", "--points", "2", "--conditions", "nominal",
                 "--workers", "1", "--stop-time", str(STOP), "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    rows = _table(out / "pareto.csv")
    assert [(r["controller"], r["scale"]) for r in rows] == [
        (c, s) for c in ("paper", "frozen", "pid", "bl-smc") for s in (("0.1", "10.0") if c in ("paper", "frozen")
                                                                       else ("0.25", "4.0"))]
    assert {r["condition"] for r in rows} == {"nominal"} and {r["status"] for r in rows} == {"ok"}
    eta0 = get_experiment("belt-sigmoid").parameters["AdalineSmc.eta"]
    paper = [r for r in rows if r["controller"] == "paper"]
    assert [json.loads(r["parameters"])["AdalineSmc.eta"] for r in paper] == pytest.approx([0.1 * eta0, 10 * eta0])
    for r in rows:
        assert float(r["e_rms"]) > 0 and float(r["u_rms"]) > 0 and float(r["u_tv"]) > 0
        assert 0.0 <= float(r["saturated"]) <= 1.0
    # a higher gain tracks better and costs more activity: both ends of each line differ
    assert float(paper[1]["e_rms"]) < float(paper[0]["e_rms"])
    assert any(r["front_u_rms"] == "true" for r in rows) and any(r["front_u_tv"] == "true" for r in rows)
    assert (out / "pareto-nominal.png").stat().st_size > 10_000
    assert "## nominal" in (out / "pareto.md").read_text()
    # reproducible: the same study in this process, without Dask, writes the same table
    pareto_study("belt-sigmoid", tmp_path / "serial", points=2, conditions=("nominal",), stop_time=STOP,
                 workers=0, progress=False)
    assert (tmp_path / "serial" / "pareto.csv").read_text() == (out / "pareto.csv").read_text()
