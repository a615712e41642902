"""Experiments as TOML files (docs/reference/experiment-files.md): the built-in ones, a user's own around a
plant FMU given by path, and every refusal naming the file, the key and what is accepted."""

from __future__ import annotations

import csv
import json
import textwrap

import numpy as np
import pytest

from cosim.fmus.sources import FMU_SOURCES
from cosim.cli import main
from cosim.systems.experiments import BUILT_IN_DIR, EXPERIMENTS, ExperimentFileError, get_experiment, load_experiment
from cosim.master.result import Result
from cosim.runs.runner import run_experiment
from cosim.sweeps.sweep import sweep
from tests.fmu_helpers import build_linear_stage

#: a user's experiment: the controller in front of "LinearStage", a plant FMU of the tests' own
#: (tests/linear_stage_fmu.py, GB = 10) in a folder of its own, the belt's loop moved to its GB
#: (eta = 1e-5 (63/GB)^2), with a 20 mm sigmoid
STAGE = """
name = "my-stage"
description = "AdalineSmc on a linear stage of my own"
stop_time = 0.3
order = ["AdalineSmc", "Stage", "Reference"]
connections = [
    ["Reference.y", "AdalineSmc.y_ref"],
    ["Reference.dy", "AdalineSmc.dy_ref"],
    ["Stage.y", "AdalineSmc.y"],
    ["AdalineSmc.u", "Stage.u"],
]

[components]
AdalineSmc = "AdalineSmc"
Stage = "plants/LinearStage.fmu"
Reference = "Trajectory"

[parameters.AdalineSmc]
C = 10.0
D = 200.0
eta = 3.969e-4
GB = 10.0
u_max = 6.6
f_velocity = 500.0

[parameters]
"Reference.shape" = "sigmoid"
"Reference.A" = 0.02
"Reference.a" = 40.0
"Reference.t0" = 0.15

[[channels]]
label = "e"
reference = "Reference.y"
output = "Stage.y"
unit = "m"

[controls]
u = "AdalineSmc.u"

[weights]
w_0 = "AdalineSmc.w_0"
"""


@pytest.fixture
def stage(fmus, tmp_path):
    """The experiment file, with its plant FMU beside it under plants/."""
    build_linear_stage(tmp_path / "plants")
    path = tmp_path / "my-stage.toml"
    path.write_text(STAGE)
    return path


def test_the_built_in_experiments_are_the_files_shipped_in_the_package():
    files = sorted(p.stem for p in BUILT_IN_DIR.glob("*.toml"))
    assert files == sorted(EXPERIMENTS) == ["belt-pulse", "belt-sigmoid", "piezo-sigmoid", "piezo-sine"]
    for name, exp in EXPERIMENTS.items():
        again = load_experiment(BUILT_IN_DIR / f"{name}.toml", source="built-in")
        assert again == exp
        assert set(exp.fmus.values()) <= set(FMU_SOURCES)
        assert exp.source == "built-in"
    belt = EXPERIMENTS["belt-pulse"]
    assert belt.parameters["AdalineSmc.f_velocity"] == 500.0 and belt.parameters["AdalineSmc.anti_windup"] is True
    assert belt.step_response.C_parameter == "AdalineSmc.C" and belt.step_response.t_on == 0.1
    assert EXPERIMENTS["piezo-sine"].parameters["MadalineSmc.m"] == 2      # an Integer stays one


def test_a_users_file_runs_a_plant_fmu_given_by_path(stage, tmp_path):
    exp = get_experiment(stage)
    assert exp.fmus["Stage"] == str(tmp_path / "plants" / "LinearStage.fmu")
    assert exp.figures == "generic" and exp.step == 1e-4
    run = run_experiment(stage)
    assert run.error is None
    # the 20 mm sigmoid tracked to 23 um rms, 56 um at most (measured): bounds at about 2x
    assert 0 < run.metrics["e_rms"] < 5e-5 and run.metrics["e_max"] < 1.2e-4
    assert 0.0199 < run.result["Stage.y"][-1] < 0.0201
    assert run.provenance["experiment_source"] == str(stage.resolve())
    assert run.provenance["fmus"]["Stage"]["path"] == str(tmp_path / "plants" / "LinearStage.fmu")


def test_cosim_run_list_info_and_figures_take_the_file(stage, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(stage), "--out", str(out), "--plot", "--stop-time", "0.1"]) == 0
    files = sorted(p.name for p in out.iterdir())
    assert files == [".cosim-run.json", "metrics.json", "my-stage-signals.png", "my-stage-tracking.png", "result.csv",
                     "result.csv-metadata.json"]
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["experiment"] == "my-stage" and summary["parameters"]["Reference.shape"] == "sigmoid"
    assert (out / "my-stage-tracking.png").stat().st_size > 10_000
    capsys.readouterr()
    assert main(["list", str(stage)]) == 0
    listed = capsys.readouterr().out
    assert "experiment files:" in listed and "my-stage: AdalineSmc on a linear stage of my own" in listed
    assert main(["info", str(stage)]) == 0
    info = capsys.readouterr().out
    assert "Stage (" in info and "LinearStage.fmu" in info and "(set)" in info


def test_a_sweep_over_the_users_plant(stage, tmp_path):
    rows = sweep(stage, [{"Stage.m": 1.0}, {"Stage.m": 8.0}], workers=0, stop_time=0.1,
                 progress=False)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert rows[0]["e_rms"] != rows[1]["e_rms"]                 # the plant's parameter took effect
    single = run_experiment(stage, {"Stage.m": 8.0}, stop_time=0.1)
    assert rows[1]["e_rms"] == single.metrics["e_rms"]


def test_a_dask_sweep_ships_an_fmu_given_by_path_to_its_workers(stage):
    rows = sweep(stage, [{"Stage.m": 1.0}, {"Stage.m": 8.0}], workers=1, stop_time=0.1, progress=False)
    assert [r["status"] for r in rows] == ["ok", "ok"], rows
    single = run_experiment(stage, {"Stage.m": 8.0}, stop_time=0.1)
    assert rows[1]["e_rms"] == single.metrics["e_rms"]


def test_the_file_route_gives_the_built_in_results(fmus, tmp_path):
    """A built-in experiment copied to a file of the user's is the same run, bit for bit."""
    path = tmp_path / "copy.toml"
    path.write_text((BUILT_IN_DIR / "belt-pulse.toml").read_text())
    a = run_experiment("belt-pulse", stop_time=0.2).result
    b = run_experiment(path, stop_time=0.2).result
    assert a.names == b.names
    np.testing.assert_array_equal(a.data, b.data)


@pytest.mark.parametrize("text, message", [
    ("stop_time = 1\n", "'components' is missing (required: stop_time, components)"),
    ("stop_time = 1\nstopt = 2\n[components]\nP = 'BeltDrive'\n", "unknown key 'stopt': the keys are name,"),
    ("stop_time = 'long'\n[components]\nP = 'BeltDrive'\n", "stop_time = 'long' must be a number"),
    ("stop_time = 1\n[components]\nP = 'Motor'\n",
     "components.P = 'Motor' is neither a project FMU (AdalineSmc"),
    ("stop_time = 1\n[components]\n", "[components] is empty"),
    ("stop_time = 1\nconnections = [['A.y']]\n[components]\nP = 'BeltDrive'\n",
     "connections[0] = ['A.y'] must be a pair"),
    ("stop_time = 1\nfigures = 'nice'\n[components]\nP = 'BeltDrive'\n", "figures = 'nice' is not a figure kind"),
    ("stop_time = 1\n[components]\nP = 'BeltDrive'\n[parameters]\nm_load = 3\n",
     "parameters.m_load must be a value, given as 'COMPONENT.NAME = value'"),
    ("stop_time = 1\n[components]\nP = 'BeltDrive'\n[[channels]]\nlabel = 'e'\n",
     "channels[0] must be a table with label, reference, output"),
    ("stop_time = 1\n[components]\nP = 'BeltDrive'\n[step_response]\nt_on = 0.1\n", "step_response.t_off is missing"),
    ("stop_time = 1\n[components\n", "not valid TOML"),
])
def test_a_bad_file_is_refused_naming_the_key(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(textwrap.dedent(text))
    with pytest.raises(ExperimentFileError) as info:
        load_experiment(path)
    assert message in str(info.value) and str(path) in str(info.value)
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_a_missing_plant_file_or_experiment_file_is_named(tmp_path, capsys):
    path = tmp_path / "e.toml"
    path.write_text("stop_time = 0.1\n[components]\nP = 'gone.fmu'\n")
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"unknown FMU '{tmp_path / 'gone.fmu'}' (no such file)" in err
    assert main(["run", str(tmp_path / "none.toml")]) == 2
    assert "experiment file" in capsys.readouterr().err


def test_the_controllers_study_runs_every_controller_on_a_users_file(stage, tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["study", "controllers", "--experiment", str(stage), "--workers", "0", "--stop-time", "0.2",
                 "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "controllers.csv").open()))
    assert [r["controller"] for r in rows] == ["paper", "paper-raw", "frozen", "pid", "bl-smc"]
    assert all(r["status"] == "ok" for r in rows)
    assert len({r["e_rms"] for r in rows}) >= 4                  # different controllers, different runs
    table = (out / "controllers.md").read_text()
    assert "| controller | status | e_rms [m] |" in table and "| pid | ok |" in table
    assert main(["study", "controllers", "--out", str(out)]) == 2
    assert "needs --experiment" in capsys.readouterr().err
