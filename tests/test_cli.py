"""The `cosim` command: bad input gives one line on stderr and exit code 2, no traceback."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys

import pytest

from cosim.fmus.build import ensure_built, is_stale
from cosim.fmus.sources import FmuSource, ROOT
from cosim.cli import main
from cosim.systems.experiments import EXPERIMENTS, get_experiment
from cosim.analysis.metrics import compute_metrics
from cosim.master.result import Result


def cosim(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("args, message", [
    (["run", "belt-sigmoidd"], "unknown experiment 'belt-sigmoidd': known are belt-sigmoid"),
    (["run", "belt-sigmoid", "--set", "BeltDrive.m_lod=3"], "BeltDrive has no parameter or input 'm_lod'"),
    (["run", "belt-sigmoid", "--set", "BeltDrive.m_load=heavy"], "BeltDrive.m_load is Real, give a finite number"),
    (["run", "belt-sigmoid", "--set", "m_load"], "expected COMPONENT.NAME=VALUE"),
    (["run", "belt-sigmoid", "--set", "Motor.m_load=3"], "unknown component 'Motor'"),
    (["run", "belt-sigmoid", "--stop-time", "0"], "--stop-time 0.0: must be > 0"),
    (["run", "belt-sigmoid", "--stop-time", "0.00015"], "does not divide the run"),
    (["run", "belt-sigmoid", "--out", "/proc/no-such-folder"], "cannot write there"),
    (["run", "belt-sigmoid", "--set", "BeltDrive.m_load=-1"], "BeltDrive.m_load = -1 kg is below its minimum 0 kg"),
    (["run", "belt-sigmoid", "--set", "Trajectory.shape=square"],
     "Trajectory.shape = 'square' is not a known value: give one of sigmoid (0), pulse (1), sine (2)"),
    (["run", "belt-sigmoid", "--set", "Trajectory.shape=3"], "give one of sigmoid (0), pulse (1), sine (2)"),
])
def test_bad_input_gives_one_line_and_exit_code_2(fmus, args, message):
    proc = cosim(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: error: "), proc.stderr
    assert message in lines[0]
    assert "Traceback" not in proc.stderr


def test_debug_shows_the_traceback(fmus):
    proc = cosim("--debug", "run", "belt-sigmoid", "--stop-time", "-1")
    assert proc.returncode == 2 and "Traceback" in proc.stderr


def test_a_truncated_fmu_in_the_folder_is_rebuilt_before_the_run(fmus, tmp_path):
    """A killed build or a broken copy: an unreadable FMU is stale, and `cosim run` rebuilds it."""
    folder = tmp_path / "fmus"
    folder.mkdir()
    for name in ("AdalineSmc", "BeltDrive", "Trajectory"):
        (folder / f"{name}.fmu").write_bytes(fmus[name].read_bytes())
    (folder / "BeltDrive.fmu").write_bytes(fmus["BeltDrive"].read_bytes()[:1000])
    proc = cosim("run", "belt-sigmoid", "--stop-time", "0.05", "--fmus", str(folder), "--out", str(tmp_path / "out"))
    assert proc.returncode == 0, proc.stderr
    assert (folder / "BeltDrive.fmu").read_bytes() == fmus["BeltDrive"].read_bytes()   # same sources, same FMU


def test_run_writes_results_metrics_and_figures(fmus, tmp_path):
    proc = cosim("run", "belt-pulse", "--stop-time", "0.3", "--out", str(tmp_path), "--plot")
    assert proc.returncode == 0, proc.stderr
    assert "real-time factor" in proc.stdout and str(tmp_path) in proc.stdout
    summary = json.loads((tmp_path / "metrics.json").read_text())
    assert summary["status"] == "ok"
    assert (tmp_path / "result.csv").read_text().startswith("time,")
    # the metrics written are cosim.analysis.metrics' of the written result, every one of them
    result = Result.from_csv(tmp_path / "result.csv")
    assert len(result) == 3001 and result.time[-1] == pytest.approx(0.3)
    expected = compute_metrics(result, get_experiment("belt-pulse"))
    reasons = {k for k in summary["metrics"] if k.endswith("_reason")}
    assert set(summary["metrics"]) - reasons == set(expected)
    for key, value in expected.items():
        if isinstance(value, float) and not math.isfinite(value):
            assert summary["metrics"][key] is None, key         # JSON has no NaN: null and a reason
            assert f"{key}_reason" in reasons, key
        else:
            assert summary["metrics"][key] == pytest.approx(value, rel=1e-12, abs=0), key
    assert summary["metrics"]["e_max"] == pytest.approx(1e-3, rel=1e-9)   # the 1 mm step, at t_on
    assert 0 < summary["metrics"]["e_rms"] < 1e-3
    assert (tmp_path / "belt-pulse-step.png").stat().st_size > 10_000


def test_a_run_that_fails_part_way_writes_what_it_computed(fmus, tmp_path):
    """A 2 m sigmoid drives the carriage past its 1.5 m stroke: the plant stops the run."""
    proc = cosim("run", "belt-sigmoid", "--set", "Trajectory.A=2.0", "--out", str(tmp_path))
    assert proc.returncode == 1
    assert "run failed part way" in proc.stderr and "has left its stroke" in proc.stderr
    summary = json.loads((tmp_path / "metrics.json").read_text())
    assert summary["status"].startswith("failed at t = ") and "BeltDrive" in summary["status"]
    rows = (tmp_path / "result.csv").read_text().strip().splitlines()
    assert 1000 < len(rows) < 30001


def test_a_run_that_ends_inside_the_hold_reports_no_metrics_window(fmus, tmp_path):
    proc = cosim("run", "piezo-sigmoid", "--stop-time", "0.2", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert "no samples after t_metrics = 0.3 s" in proc.stdout


def test_list_names_every_experiment_with_its_stop_time_and_description():
    proc = cosim("list")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == len(EXPERIMENTS) + 1
    for line, (name, exp) in zip(lines, EXPERIMENTS.items()):
        assert line.split()[0] == name
        assert f"  {exp.stop_time:g} s  {exp.description}" in line
    assert lines[-1].startswith("(built-in experiment files: ") and "cosim run FILE.toml" in lines[-1]


def test_run_profile_prints_the_breakdown(fmus, tmp_path):
    proc = cosim("run", "belt-sigmoid", "--stop-time", "0.05", "--profile", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "profile, us per step" in out
    for comp in ("AdalineSmc", "BeltDrive", "Trajectory"):
        line = next(l for l in out.splitlines() if l.strip().startswith(comp + " "))
        assert "setReal" in line and "doStep" in line and "getReal" in line
        do_step = float(line.split("doStep")[1].split()[0])
        assert do_step > 0, line
    assert "FMI calls" in out and "master overhead" in out


def test_run_without_profile_prints_no_breakdown(fmus, tmp_path):
    proc = cosim("run", "belt-sigmoid", "--stop-time", "0.01", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert "us per step" not in proc.stdout and "FMI calls" not in proc.stdout


def test_a_stale_fmu_is_rebuilt_after_a_source_edit(tmp_path):
    """Copies of the FMU packages in a temporary root, as test_portability does: built, then a
    constant edited in the plant: the FMU is stale, and ensure_built gives one with a new GUID."""
    from cosim.fmus.sources import PROJECT_PACKAGES
    for package in PROJECT_PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    source = FmuSource("Trajectory", "plant_models/trajectory_fmu.py", root=tmp_path)
    out = tmp_path / "fmus"
    first = ensure_built([source], out)["Trajectory"]
    from fmpy import read_model_description
    guid = read_model_description(str(first)).guid
    assert not is_stale(source, out)
    model = tmp_path / "plant_models" / "trajectory.py"
    text = model.read_text()
    assert "A: float = 0.2 " in text
    model.write_text(text.replace("A: float = 0.2 ", "A: float = 0.3 "))
    assert is_stale(source, out)
    second = ensure_built([source], out)["Trajectory"]
    assert second == first and not is_stale(source, out)
    md = read_model_description(str(second))
    new_guid = md.guid
    assert new_guid != guid
    assert {v.name: v.start for v in md.modelVariables}["A"] in ("0.3", 0.3)   # the edited default
    assert ensure_built([source], out)["Trajectory"] == second          # fresh: not rebuilt again
    assert read_model_description(str(second)).guid == new_guid


def test_cosim_info_lists_every_parameter_of_an_fmu_and_of_an_experiment(fmus, capsys):
    from fmpy import read_model_description

    assert main(["info", "AdalineSmc"]) == 0
    out = capsys.readouterr().out
    md = read_model_description(str(fmus["AdalineSmc"]))
    params = [v for v in md.modelVariables if v.causality == "parameter"]
    assert len(params) == 19                          # C ... w_0_init
    for v in params:                                   # every parameter, with its default and unit
        line = next(l for l in out.splitlines() if l.split()[:1] == [v.name])
        assert str(v.start) in line.split() and (not v.unit or v.unit in line.split()), line
    assert re.search(r"^  eta +Real +1e-05 +A2\.s4/m2 +\[0\.0, \] +learning rate$", out, re.M), out
    assert "inputs:" in out and "outputs:" in out
    # an experiment: the values it sets, marked, beside the defaults it leaves
    assert main(["info", "belt-sigmoid"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^  f_velocity +Real +500\.0 \(set\) +Hz", out, re.M), out
    assert re.search(r"^  mu +Real +0 +m/s2", out, re.M), out
    assert "BeltDrive (BeltDrive.fmu): set with --set BeltDrive.NAME=VALUE" in out
    # a path to an .fmu file works too; anything else is refused by name
    assert main(["info", str(fmus["Trajectory"])]) == 0
    assert "t_hold" in capsys.readouterr().out
    assert main(["info", "belt-sigmoidd"]) == 2
    err = capsys.readouterr().err
    assert "not an experiment (belt-sigmoid, belt-pulse" in err and "a project FMU (AdalineSmc" in err
