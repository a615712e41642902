"""A finished run is never lost to its figures or its folder (`cosim run`, cosim.runs.outputs.write_outputs).

A figure that cannot be drawn is one warning and a reason in metrics.json, never a lost run; a
folder that cannot be renamed (a mount point) gets its files replaced one by one; only a folder a
run wrote (its marker lists the files) is ever replaced; the CLI lists exactly what it wrote.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.fmus.sources import ROOT
from cosim.systems.experiments import BUILT_IN_DIR, get_experiment
from cosim.master.result import Result
from cosim.runs.folders import RUN_MARKER, OutputError, check_replaceable, run_folder_files
from cosim.runs.outputs import write_outputs
from cosim.runs.run import Run

COSIM = [sys.executable, "-m", "cosim.cli"]


def cosim(*args, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(COSIM + [str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=600)


def listed(stdout: str) -> list[str]:
    """The file names of the CLI's 'results in DIR/ (a, b, c)' line."""
    line = next(ln for ln in stdout.splitlines() if ln.startswith("results in "))
    return sorted(line.split(" (", 1)[1].rstrip(")").split(", "))


def in_folder(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir() if p.name != RUN_MARKER)


def belt_file(tmp_path: Path, **changes) -> Path:
    """belt-sigmoid as a file of one's own, with some top-level keys and component names changed."""
    text = (BUILT_IN_DIR / "belt-sigmoid.toml").read_text()
    for old, new in changes.pop("replace", []):
        assert old in text, old
        text = text.replace(old, new)
    lines = [f'{k} = {json.dumps(v)}' for k, v in changes.items()]
    body = "\n".join(ln for ln in text.splitlines() if ln.split("=")[0].strip() not in changes)
    path = tmp_path / "mine.toml"
    path.write_text("\n".join(lines) + "\n" + body + "\n")
    return path


# --- row 1: --plot with --output-variables -----------------------------------------------------
def test_plot_with_output_variables_draws_the_figures_and_writes_only_the_asked_columns(fmus, tmp_path):
    out = tmp_path / "out"
    proc = cosim("run", "belt-sigmoid", "--stop-time", "0.05", "--output-variables", "AdalineSmc.u,BeltDrive.y",
                 "--plot", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert (out / "result.csv").read_text().splitlines()[0] == "time,AdalineSmc.u,BeltDrive.y"
    assert in_folder(out) == ["belt-sigmoid-tracking.png", "belt-sigmoid-weights.png", "metrics.json",
                              "result.csv", "result.csv-metadata.json"]
    assert listed(proc.stdout) == in_folder(out)
    figures = json.loads((out / "metrics.json").read_text())["figures"]
    assert figures == {"files": ["belt-sigmoid-tracking.png", "belt-sigmoid-weights.png"], "error": None}
    assert "warning" not in proc.stderr


# --- row 2: a figure that cannot be drawn costs nothing else -------------------------------------
@pytest.mark.parametrize("case", ["piezo figures of a belt system", "the plant renamed"])
def test_a_figure_that_cannot_be_drawn_is_a_warning_and_the_run_is_written(fmus, tmp_path, case):
    if case == "piezo figures of a belt system":
        path = belt_file(tmp_path, figures="piezo")
        missing = "PositionRef.y"
    else:                                  # the belt figures read BeltDrive.* by name
        path = belt_file(tmp_path, replace=[('BeltDrive = "BeltDrive"', 'Plant = "BeltDrive"'),
                                            ('"AdalineSmc", "BeltDrive",', '"AdalineSmc", "Plant",'),
                                            ("BeltDrive.", "Plant.")])
        missing = "BeltDrive.y_true"
    out = tmp_path / "out"
    proc = cosim("run", path, "--stop-time", "0.05", "--plot", "--out", out)
    assert proc.returncode == 0, proc.stderr
    warnings = [ln for ln in proc.stderr.splitlines() if ln.startswith("cosim: warning:")]
    assert len(warnings) == 1 and "no figures drawn" in warnings[0] and repr(missing) in warnings[0], proc.stderr
    assert in_folder(out) == ["metrics.json", "result.csv", "result.csv-metadata.json"]
    assert listed(proc.stdout) == in_folder(out)
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["status"] == "ok" and summary["metrics"]["e_rms"] > 0
    assert summary["figures"]["files"] == [] and repr(missing) in summary["figures"]["error"]
    assert len((out / "result.csv").read_text().splitlines()) == 1 + 501


def test_plot_of_a_system_with_nothing_to_draw_says_so(fmus, tmp_path):
    path = tmp_path / "bare.toml"
    path.write_text('stop_time = 0.01\n[components]\nPlant = "BeltDrive"\n')
    out = tmp_path / "out"
    proc = cosim("run", path, "--plot", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "cosim: warning: no figures drawn: the experiment has nothing to draw" in proc.stderr
    assert in_folder(out) == ["metrics.json", "result.csv", "result.csv-metadata.json"]


def test_a_drawing_that_fails_part_way_leaves_no_half_set_of_figures(tmp_path):
    exp = get_experiment("belt-pulse")
    run = Run(exp, Result([0.0, 1e-4], ["BeltDrive.y"], [[0.0], [1.0]]), {"e_rms": 1.0})

    def draw(run, folder):
        (folder / "belt-pulse-tracking.png").write_bytes(b"\x89PNG half")
        raise RuntimeError("the second figure failed")

    files = write_outputs(run, tmp_path / "out", plot=True, draw=draw)
    assert sorted(p.name for p in files.values()) == in_folder(tmp_path / "out") == \
        ["metrics.json", "result.csv", "result.csv-metadata.json"]
    assert run.figures == {"files": [], "error": "RuntimeError: the second figure failed"}


def test_a_figure_outside_the_output_folder_is_refused(tmp_path):
    exp = get_experiment("belt-pulse")
    run = Run(exp, Result([0.0, 1e-4], ["BeltDrive.y"], [[0.0], [1.0]]), {})
    outside = tmp_path / "elsewhere.png"
    files = write_outputs(run, tmp_path / "out", plot=True, draw=lambda run, folder: {"x": outside})
    assert "outside the output folder" in run.figures["error"]
    assert "x" not in files


# --- row 3: an output folder that is a mount point ---------------------------------------------
@pytest.fixture
def mount_point(tmp_path):
    """A folder that is a bind mount of itself: renaming it fails with EBUSY, as a container volume does."""
    folder = tmp_path / "volume"
    folder.mkdir()
    if os.geteuid() != 0:
        pytest.skip("needs root to bind-mount a folder")
    made = subprocess.run(["mount", "--bind", str(folder), str(folder)], capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"mount --bind is not permitted here: {made.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


def test_results_land_in_a_mount_point_and_a_second_run_replaces_the_first(fmus, mount_point, tmp_path):
    first = cosim("run", "belt-pulse", "--stop-time", "0.05", "--plot", "--out", mount_point)
    assert first.returncode == 0, first.stderr
    assert in_folder(mount_point) == ["belt-pulse-step.png", "belt-pulse-tracking.png", "belt-pulse-weights.png",
                                      "metrics.json", "result.csv", "result.csv-metadata.json"]
    second = cosim("run", "belt-pulse", "--stop-time", "0.02", "--out", mount_point)     # no figures this time
    assert second.returncode == 0, second.stderr
    assert in_folder(mount_point) == ["metrics.json", "result.csv", "result.csv-metadata.json"]
    assert listed(second.stdout) == in_folder(mount_point)
    assert len((mount_point / "result.csv").read_text().splitlines()) == 1 + 201
    assert run_folder_files(mount_point) == set(in_folder(mount_point))
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []   # nothing left beside


def test_files_replaced_one_by_one_killed_part_way_are_recognised_by_the_next_run(tmp_path):
    """The marker written first lists old, new and temporary names: a folder left half-replaced
    is still a run's folder."""
    from cosim.runs.folders import _replace_files
    out, new = tmp_path / "out", tmp_path / "new"
    exp = get_experiment("belt-pulse")
    write_outputs(Run(exp, Result([0.0, 1e-4], ["BeltDrive.y"], [[0.0], [1.0]]), {}), out)
    new.mkdir()
    (new / "result.csv").write_text("time\n0.0\n")
    (new / RUN_MARKER).write_text(json.dumps({"files": ["result.csv"]}))

    def killed(*a, **k):
        raise KeyboardInterrupt                 # as if the process died after the marker was written
    real = os.replace
    calls = []

    def replace(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            killed()
        return real(src, dst)
    import cosim.runs.folders
    try:
        cosim.runs.folders.os.replace = replace
        with pytest.raises(KeyboardInterrupt):
            _replace_files(new, out)
    finally:
        cosim.runs.folders.os.replace = real
    assert run_folder_files(out) >= set(in_folder(out))
    check_replaceable(out)                       # no OutputError: the next run may replace it


# --- row 5: only a folder a run wrote is replaced ----------------------------------------------
def test_a_folder_of_ones_own_pictures_is_never_replaced(fmus, tmp_path):
    out = tmp_path / "pictures"
    out.mkdir()
    for name in ("holiday.png", "cat.png"):
        (out / name).write_bytes(b"\x89PNG mine")
    proc = cosim("run", "belt-pulse", "--stop-time", "0.02", "--out", out)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "holds files that are not a run's results (cat.png, holiday.png)" in lines[0]
    assert sorted(p.name for p in out.iterdir()) == ["cat.png", "holiday.png"]
    assert (out / "cat.png").read_bytes() == b"\x89PNG mine"


def test_a_picture_added_to_a_run_folder_is_kept_and_the_run_refused(tmp_path):
    exp = get_experiment("belt-pulse")
    out = tmp_path / "out"
    write_outputs(Run(exp, Result([0.0, 1e-4], ["BeltDrive.y"], [[0.0], [1.0]]), {}), out)
    (out / "annotated.png").write_bytes(b"mine")
    with pytest.raises(OutputError, match=r"not a run's results \(annotated.png\)"):
        write_outputs(Run(exp, Result([0.0], ["BeltDrive.y"], [[0.0]]), {}), out)
    assert (out / "annotated.png").read_bytes() == b"mine"


def test_a_folder_written_before_the_marker_existed_is_still_replaced(tmp_path):
    """A run's folder of an earlier version: result.csv, metrics.json (experiment, status, provenance), figures."""
    out = tmp_path / "old"
    out.mkdir()
    (out / "result.csv").write_text("time\n0.0\n")
    (out / "metrics.json").write_text(json.dumps({"experiment": "belt-pulse", "status": "ok", "provenance": {}}))
    (out / "belt-pulse-step.png").write_bytes(b"old figure")
    exp = get_experiment("belt-pulse")
    write_outputs(Run(exp, Result([0.0, 1e-4], ["BeltDrive.y"], [[0.0], [1.0]]), {}), out)
    assert in_folder(out) == ["metrics.json", "result.csv", "result.csv-metadata.json"]
    # the same files with a metrics.json that is not a run's: refused
    other = tmp_path / "other"
    other.mkdir()
    (other / "metrics.json").write_text('{"accuracy": 0.9}')
    with pytest.raises(OutputError, match=r"not a run's results \(metrics.json\)"):
        check_replaceable(other)


def test_a_channel_of_a_string_or_boolean_column_is_refused_before_the_run(tmp_path):
    """The metrics judge numbers: a Boolean or String channel is one line, exit 2 (it was a TypeError
    after the run)."""
    from tests.c_fmus import build_c_fmu
    fmu = build_c_fmu("TypesPassThrough", tmp_path)
    for column in ("T.bool_out", "T.string_out"):
        path = tmp_path / "typed.toml"
        path.write_text(f'stop_time = 0.2\nstep = 0.1\n[components]\nT = "{fmu}"\n'
                        f'[[channels]]\nlabel = "e"\nreference = "T.real_out"\noutput = "{column}"\n')
        proc = cosim("run", path, "--out", tmp_path / "out")
        assert proc.returncode == 2, proc.stderr
        kind = "Boolean" if "bool" in column else "String"
        assert proc.stderr.strip() == (f"cosim: error: typed: the metrics judge {column}, which is {kind}: channels, "
                                       "controls, weights and the step response take Real, Integer or "
                                       "Enumeration columns"), proc.stderr
        assert not (tmp_path / "out").exists()
