"""What a sweep writes beside its table: figures (--plot) and each run's folder (--keep-results)."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math

import pytest

from cosim.cli import main
from cosim.systems.experiments import get_experiment
from cosim.analysis.figures_sweep import figure_name, geometric, sweep_figure

PNG = b"\x89PNG\r\n\x1a\n"
LOADS = ["1", "2", "4"]


def table(folder):
    with open(folder / "sweep.csv", newline="") as f:
        return list(csv.DictReader(f))


def number(text):
    return float(text) if text not in ("", "nan") else math.nan


@pytest.fixture(scope="module")
def swept(fmus, tmp_path_factory):
    """A 3-point grid sweep of belt-sigmoid on one Dask worker, with --plot --keep-results."""
    out = tmp_path_factory.mktemp("sweep")
    args = ["sweep", "belt-sigmoid", "--grid", f"BeltDrive.m_load={','.join(LOADS)}", "--stop-time", "0.1",
            "--workers", "1", "--plot", "--keep-results", "--out", str(out)]
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(args)
    return out, code, stdout.getvalue(), stderr.getvalue()


def test_the_sweep_lists_its_figure_and_run_folders(swept):
    out, code, stdout, stderr = swept
    assert code == 0, stderr
    assert f"figures in {out}/ (sweep-BeltDrive.m_load.png)" in stdout
    assert f"run folders in {out / 'runs'}/ (3 of 3, 0000/ to 0002/" in stdout
    assert "warning" not in stderr
    assert (out / "sweep-BeltDrive.m_load.png").read_bytes()[:8] == PNG
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["0000", "0001", "0002"]
    for folder in (out / "runs").iterdir():
        assert sorted(p.name for p in folder.iterdir()) == [".cosim-run.json", "metrics.json", "result.csv",
                                                            "result.csv-metadata.json"]


def test_each_run_folder_is_its_table_row(swept):
    out, *_ = swept
    rows = table(out)
    assert [r["run"] for r in rows] == ["0", "1", "2"]
    for row in rows:
        meta = json.loads((out / "runs" / f"{int(row['run']):04d}" / "metrics.json").read_text())
        assert meta["status"] == row["status"] == "ok"
        assert meta["parameters"]["BeltDrive.m_load"] == float(row["BeltDrive.m_load"])
        assert meta["stop_time"] == 0.1
        metrics = {k: v for k, v in meta["metrics"].items() if not k.endswith("_reason")}
        assert metrics and set(metrics) <= set(row)
        for key, value in metrics.items():                  # the CSV's full precision: the same doubles
            assert (math.nan if value is None else value) == pytest.approx(number(row[key]), rel=0, abs=0,
                                                                           nan_ok=True), key


def test_a_run_folder_holds_the_result_cosim_run_writes_for_that_point(swept, tmp_path, capsys):
    out, *_ = swept
    assert main(["run", "belt-sigmoid", "--set", "BeltDrive.m_load=2", "--stop-time", "0.1",
                 "--out", str(tmp_path / "run")]) == 0
    capsys.readouterr()
    assert (out / "runs" / "0001" / "result.csv").read_bytes() == (tmp_path / "run" / "result.csv").read_bytes()
    assert (out / "runs" / "0001" / "result.csv-metadata.json").read_bytes() == \
        (tmp_path / "run" / "result.csv-metadata.json").read_bytes()


def test_failed_points_get_their_folders_with_their_status_and_no_figure_is_a_warning(fmus, tmp_path, capsys):
    """Run 0 is refused before its first step (m_load out of range), run 1 leaves the stroke at 1.36 s."""
    code = main(["sweep", "belt-sigmoid", "--grid", "BeltDrive.m_load=-1,2", "--grid", "Trajectory.A=2.0",
                 "--workers", "0", "--plot", "--keep-results", "--out", str(tmp_path)])
    assert code == 1                                         # every run failed
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == "cosim: warning: no sweep figures drawn: none of the 2 runs ended ok: nothing to draw"
    assert [r["status"] for r in table(tmp_path)] == ["failed", "failed"]      # the table is kept
    refused = json.loads((tmp_path / "runs" / "0000" / "metrics.json").read_text())
    assert refused["status"].startswith("failed: ") and "BeltDrive.m_load = -1 kg is below its minimum" in refused["status"]
    assert (tmp_path / "runs" / "0000" / "result.csv").read_text().count("\n") <= 1       # no rows
    stopped = json.loads((tmp_path / "runs" / "0001" / "metrics.json").read_text())
    assert stopped["status"].startswith("failed at t = 1.3558 s") and "has left its stroke" in stopped["status"]
    rows = (tmp_path / "runs" / "0001" / "result.csv").read_text().splitlines()
    assert len(rows) == 13560 and float(rows[-1].split(",")[0]) == pytest.approx(1.3558)   # up to the failure
    assert stopped["metrics"]["e_rms"] == float(table(tmp_path)[1]["e_rms"])
    assert not list(tmp_path.glob("*.png"))


def test_a_second_sweep_into_the_folder_replaces_the_first_ones_runs_and_figures(fmus, tmp_path, capsys):
    first = ["sweep", "belt-sigmoid", "--grid", "BeltDrive.m_load=-1,-2,-3", "--workers", "0", "--keep-results",
             "--out", str(tmp_path)]
    assert main(first) == 1
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["0000", "0001", "0002"]
    (tmp_path / "sweep-BeltDrive.m_load.png").write_bytes(PNG)          # as a first sweep with --plot left it
    (tmp_path / ".cosim-sweep.json").write_text('{"figures": ["sweep-BeltDrive.m_load.png"]}')
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["sweep", "belt-sigmoid", "--grid", "BeltDrive.m_load=-5", "--workers", "0", "--out",
                 str(tmp_path)]) == 1
    capsys.readouterr()
    assert not (tmp_path / "runs").exists() and not (tmp_path / "sweep-BeltDrive.m_load.png").exists()
    assert (tmp_path / "notes.txt").read_text() == "mine"                # what no sweep wrote stays


def test_a_runs_folder_holding_other_files_is_refused_before_anything_runs(fmus, tmp_path, capsys):
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "notes.txt").write_text("mine")
    assert main(["sweep", "belt-sigmoid", "--grid", "BeltDrive.m_load=1", "--workers", "0", "--keep-results",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds notes.txt, which no sweep wrote" in err[0], err
    assert not (tmp_path / "sweep.csv").exists() and (tmp_path / "runs" / "notes.txt").exists()


# --- the figure itself (no runs: rows as a sweep's table has them) ---------------------------------
EXP = get_experiment("belt-sigmoid")
UNITS = {"BeltDrive.m_load": "kg", "BeltDrive.y": "m", "AdalineSmc.u": "A", "BeltDrive.encoder_cpr": ""}


def rows_of(points, failed=()):
    out = []
    for i, p in enumerate(points):
        m = p["BeltDrive.m_load"]
        row = {"run": i, **p, "status": "failed" if i in failed else "ok", "error": "", "wall_s": 1.0}
        if i not in failed:
            row.update(e_rms=2e-6 * m, e_max=5e-6 * m, u_rms=0.02 * m, u_tv=2.0 + m)
        out.append(row)
    return out


def test_a_geometric_grid_is_drawn_on_a_log_axis_in_readable_units():
    rows = rows_of([{"BeltDrive.m_load": m} for m in (1.0, 2.0, 4.0, 8.0)], failed=(3,))
    fig = sweep_figure(rows, EXP, {"BeltDrive.m_load": "grid"}, "BeltDrive.m_load", units=UNITS)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_ylabel() for ax in axes] == ["rms of e [µm]", "max |e| [µm]", "rms of u [mA]",
                                                "total variation of u [A]"]
    assert {ax.get_xlabel() for ax in axes} == {"BeltDrive.m_load [kg]"}
    assert {ax.get_xscale() for ax in axes} == {"log"}
    x, y = axes[0].lines[0].get_data()
    assert list(x) == [1.0, 2.0, 4.0] and list(y) == pytest.approx([2.0, 4.0, 8.0])   # µm; the failed run left out
    assert "1 of 4 runs failed or timed out: not drawn" in fig._suptitle.get_text()


def test_an_evenly_spaced_grid_is_linear_and_each_other_grid_value_is_a_line():
    points = [{"BeltDrive.m_load": m, "BeltDrive.encoder_cpr": c} for c in (1000, 4000) for m in (1.0, 2.0, 3.0)]
    fig = sweep_figure(rows_of(points), EXP, {"BeltDrive.encoder_cpr": "grid", "BeltDrive.m_load": "grid"},
                       "BeltDrive.m_load", units=UNITS)
    ax = fig.axes[0]
    assert ax.get_xscale() == "linear" and len(ax.lines) == 2
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["encoder_cpr = 1000", "encoder_cpr = 4000"]


def test_a_random_sample_is_a_scatter_on_the_axis_of_its_distribution():
    points = [{"BeltDrive.m_load": m} for m in (1.3, 7.9, 2.2, 40.0)]
    fig = sweep_figure(rows_of(points), EXP, {"BeltDrive.m_load": "sample"}, "BeltDrive.m_load", units=UNITS,
                       log_axes=["BeltDrive.m_load"])
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.lines[0].get_linestyle() == "None"
    assert sorted(ax.lines[0].get_xdata()) == [1.3, 2.2, 7.9, 40.0]


@pytest.mark.parametrize("values, expected", [([1, 2, 4, 8], True), ([1e-6, 1e-5, 1e-4], True),
                                              ([1, 2, 3], False), ([1, 2], False), ([0, 1, 2], False),
                                              ([True, False, True], False), (["a", "b", "c"], False)])
def test_geometric(values, expected):
    assert geometric(values) is expected


def test_figure_name_is_a_plain_file_name():
    assert figure_name("BeltDrive.m_load") == "sweep-BeltDrive.m_load.png"
    assert figure_name("A.x/y") == "sweep-A.x_y.png"


@pytest.mark.parametrize("fmu", ["/home/me/plants/plant.py:VoiceCoil", "plant.py:VoiceCoil",
                                 "/home/me/plants/Stage.fmu", "plants/Stage.fmu"])
def test_a_worker_names_an_fmu_given_by_path_or_source_inside_its_own_folder(fmu, tmp_path):
    """An FMU given by path or by its Python source is written into the worker's folder under a plain
    file name (a source spec with a path used to become a path of its own, beside the user's source)."""
    from cosim.sweeps.shipping import shipped_name

    name = shipped_name(fmu)
    assert "/" not in name and ":" not in name and name.endswith(".fmu"), name
    assert (tmp_path / name).parent == tmp_path
    assert shipped_name("BeltDrive") == "BeltDrive.fmu"
