"""What a run writes: result.csv bit-exact, its units (CSVW sidecar), metrics.json's provenance,
and the run options named as fmpy names them (--output-interval, --output-variables, --start-time,
--step-size, --fmi-logging, --debug after the command)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace

import numpy as np
import pytest
from fmpy import read_model_description

from cosim import __version__
from cosim.cli import main
from cosim.master.result import Result


def _bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def test_csv_round_trip_is_bit_exact_for_every_kind_of_double(tmp_path):
    rng = np.random.default_rng(7)
    data = rng.standard_normal((5000, 6)) * 10.0 ** rng.integers(-320, 300, (5000, 6))
    data[:12, 0] = [np.nan, np.inf, -np.inf, -0.0, 0.0, 5e-324, -5e-324, 1.7976931348623157e308,
                    2.2250738585072014e-308, 0.1 + 0.2, 1 / 3, 1e16]
    data[:, 1] = rng.integers(-10**6, 10**6, 5000)              # whole numbers
    data[:, 2] = np.nextafter(data[:, 3], np.inf)               # neighbours differing in the last bit
    r = Result(np.arange(5000) * 1e-4 + 0.05, [f"C.v{i}" for i in range(6)], data)
    path = r.to_csv(tmp_path / "r.csv")
    back = Result.from_csv(path)
    assert back.names == r.names
    np.testing.assert_array_equal(_bits(back.data), _bits(data))     # NaN, -0.0 and every last bit
    np.testing.assert_array_equal(_bits(back.time), _bits(r.time))
    lines = path.read_text().splitlines()
    assert lines[0] == "time," + ",".join(r.names) and len(lines) == 5001
    assert lines[1].split(",")[1:5] == ["NaN", repr(float(data[0, 1])), repr(float(data[0, 2])),
                                        repr(float(data[0, 3]))]
    assert float(lines[2].split(",")[0]) == r.time[1]


def test_csv_is_written_in_blocks_with_one_header(tmp_path, monkeypatch):
    """A result longer than one block of rows is the same file as one written at once."""
    r = Result(np.arange(1001) * 1e-3, ["A.x", "B.y"], np.random.default_rng(1).standard_normal((1001, 2)))
    whole = r.to_csv(tmp_path / "whole.csv").read_bytes()
    monkeypatch.setattr("cosim.master.result._BLOCK_DOUBLES", 7 * 3)          # 7 rows of 3 columns per block
    assert r.to_csv(tmp_path / "blocks.csv").read_bytes() == whole
    assert whole.count(b"time,") == 1


def test_empty_result_and_foreign_files(tmp_path):
    empty = Result([], ["A.x"], np.zeros((0, 1)))
    path = empty.to_csv(tmp_path / "e.csv")
    assert path.read_text() == "time,A.x\n"
    assert Result.from_csv(path).data.shape == (0, 1)
    (tmp_path / "f.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match=r"is not a result file: its first column must be 'time'"):
        Result.from_csv(tmp_path / "f.csv")
    with pytest.raises(KeyError, match=r"no column 'A.y': columns are time, A.x"):
        empty.select(["A.y"])


def _run(tmp_path, *args, name="out"):
    out = tmp_path / name
    assert main(["run", "belt-sigmoid", "--stop-time", "0.05", "--out", str(out), *args]) == 0
    return out, json.loads((out / "metrics.json").read_text())


def test_the_versions_recorded_are_importlib_metadatas(tmp_path, monkeypatch):
    """metrics.json's versions, read from the dist-info folders on sys.path, are what
    importlib.metadata.version says: the first folder of the name on sys.path, its METADATA's Version."""
    import sys
    from importlib import metadata

    from cosim.runs.provenance import installed_version

    for folder, version in (("first", "1.0.post1+local"), ("second", "2.0")):
        info = tmp_path / folder / "Demo_Pkg-1.0.dist-info"
        info.mkdir(parents=True)
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: demo-pkg\nVersion: {version}\n\nText.\n")
    monkeypatch.setattr(sys, "path", [str(tmp_path / "first"), str(tmp_path / "second"), *sys.path])
    for name in ("demo-pkg", "demo_pkg", "Demo.Pkg", "fmpy", "numpy", "pythonfmu", "polars", "not-installed-here"):
        try:
            expected = metadata.version(name)
        except metadata.PackageNotFoundError:
            expected = None
        assert installed_version(name) == expected, name
    assert installed_version("demo-pkg") == "1.0.post1+local"


def test_metrics_json_carries_provenance_and_typed_parameters(fmus, tmp_path, capsys):
    out, summary = _run(tmp_path, "--set", "BeltDrive.m_load=10", "--set", "AdalineSmc.anti_windup=false",
                        "--set", "BeltDrive.substeps=4")
    prov = summary["provenance"]
    assert prov["software"]["version"] == __version__ and prov["software"]["package"] == "sliding-mode-neuro-fmi"
    assert prov["software"]["fmpy"] and prov["software"]["polars"]
    from importlib import metadata
    assert {lib: prov["software"][lib] for lib in ("fmpy", "pythonfmu", "numpy", "polars")} == \
        {lib: metadata.version(lib) for lib in ("fmpy", "pythonfmu", "numpy", "polars")}
    assert prov["experiment_source"] == "built-in"
    assert set(prov["fmus"]) == {"AdalineSmc", "BeltDrive", "Trajectory"}
    for comp, record in prov["fmus"].items():
        md = read_model_description(fmus[comp])
        assert record["guid"] == md.guid
        assert record["sha256"] == hashlib.sha256(fmus[comp].read_bytes()).hexdigest()
    # --set values with their FMI type, not strings; a value given by name keeps its name
    params = summary["parameters"]
    assert params["BeltDrive.m_load"] == 10.0 and isinstance(params["BeltDrive.m_load"], float)
    assert params["AdalineSmc.anti_windup"] is False
    assert params["BeltDrive.substeps"] == 4 and isinstance(params["BeltDrive.substeps"], int)
    assert params["Trajectory.shape"] == "sigmoid"
    # every parameter of every FMU, the defaults it leaves included
    effect = prov["parameters_in_effect"]
    md = read_model_description(fmus["BeltDrive"])
    defaults = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    assert set(effect["BeltDrive"]) == set(defaults)
    assert effect["BeltDrive"]["m_load"] == 10.0
    assert effect["BeltDrive"]["Kt"] == float(defaults["Kt"])
    assert effect["AdalineSmc"]["f_velocity"] == 500.0            # the experiment's value
    assert effect["Trajectory"]["shape"] == 0                     # the FMU's integer for sigmoid


def test_units_of_every_column_are_in_the_csvw_sidecar(fmus, tmp_path, capsys):
    out, _ = _run(tmp_path)
    header = (out / "result.csv").read_text().splitlines()[0].split(",")
    meta = json.loads((out / "result.csv-metadata.json").read_text())
    assert meta["url"] == "result.csv" and "http://www.w3.org/ns/csvw" in meta["@context"]
    cols = meta["tableSchema"]["columns"]
    assert [c["name"] for c in cols] == header
    units = {c["name"]: c["schema:unitText"] for c in cols}
    assert units["time"] == "s" and units["BeltDrive.y"] == "m" and units["AdalineSmc.u"] == "A"
    md = read_model_description(fmus["BeltDrive"])
    for v in md.modelVariables:
        if f"BeltDrive.{v.name}" in units:
            assert units[f"BeltDrive.{v.name}"] == (v.unit or ""), v.name
    # each column's description is its variable's, from that component's FMU (never its unit, never empty)
    descriptions = {c["name"]: c["dc:description"] for c in cols}
    assert descriptions["time"] == "simulation time"
    for comp in ("AdalineSmc", "BeltDrive", "Trajectory"):
        for v in read_model_description(fmus[comp]).modelVariables:
            name = f"{comp}.{v.name}"
            if name in descriptions:
                assert descriptions[name] == v.description and v.description, name
                assert descriptions[name] != units[name], name
    assert sum(n.startswith("AdalineSmc.") for n in descriptions) >= 5


def test_output_interval_gives_a_row_per_ms_with_the_full_runs_values(fmus, tmp_path, capsys):
    full, _ = _run(tmp_path, name="full")
    dec, _ = _run(tmp_path, "--output-interval", "1e-3", name="dec")
    a, b = Result.from_csv(full / "result.csv"), Result.from_csv(dec / "result.csv")
    assert len(b) == 51 and b.names == a.names
    np.testing.assert_allclose(np.diff(b.time), 1e-3, rtol=1e-9)
    np.testing.assert_array_equal(_bits(b.data), _bits(a.data[::10]))
    np.testing.assert_array_equal(_bits(b.time), _bits(a.time[::10]))


def test_output_variables_choose_the_columns_and_leave_the_metrics(fmus, tmp_path, capsys):
    full, s_full = _run(tmp_path, name="full")
    few, s_few = _run(tmp_path, "--output-variables", "BeltDrive.y,AdalineSmc.sigma", name="few")
    assert (few / "result.csv").read_text().splitlines()[0] == "time,BeltDrive.y,AdalineSmc.sigma"
    assert s_few["metrics"] == s_full["metrics"]
    a, b = Result.from_csv(full / "result.csv"), Result.from_csv(few / "result.csv")
    np.testing.assert_array_equal(_bits(b["BeltDrive.y"]), _bits(a["BeltDrive.y"]))
    meta = json.loads((few / "result.csv-metadata.json").read_text())
    assert [c["name"] for c in meta["tableSchema"]["columns"]] == ["time", "BeltDrive.y", "AdalineSmc.sigma"]


def test_start_time_and_step_size(fmus, tmp_path, capsys):
    out, summary = _run(tmp_path, "--start-time", "0.02", "--step-size", "2e-4")
    r = Result.from_csv(out / "result.csv")
    assert r.time[0] == 0.02 and len(r) == 151
    np.testing.assert_allclose(np.diff(r.time), 2e-4, rtol=1e-9)
    assert summary["start_time"] == 0.02 and summary["step"] == 2e-4


@pytest.mark.parametrize("args, message", [
    (["--step-size", "0"], "--step-size 0.0: give a communication step in seconds > 0"),
    (["--start-time", "5"], "--start-time 5: must be before the stop time 3 s (or give --stop-time)"),
    (["--output-variables", ","], "--output-variables ',': give COMPONENT.VARIABLE names separated by commas"),
    (["--output-variables", "y"], "--output-variables: 'y' is not of the form COMPONENT.VARIABLE"),
    (["--output-variables", "BeltDrive.nope", "--stop-time", "0.01"], "BeltDrive has no variable 'nope'"),
])
def test_bad_run_options_are_refused_by_name(fmus, tmp_path, capsys, args, message):
    assert main(["run", "belt-sigmoid", "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_debug_after_the_command_shows_the_traceback(fmus, capsys):
    assert main(["run", "belt-sigmoid", "--stop-time", "-1", "--debug"]) == 2
    assert "Traceback" in capsys.readouterr().err
    assert main(["run", "belt-sigmoid", "--stop-time", "-1"]) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_fmi_logging_prints_the_fmus_messages(fmus, tmp_path, capsys):
    assert main(["run", "belt-sigmoid", "--stop-time", "0.01", "--out", str(tmp_path / "o"), "--fmi-logging",
                 "--set", "BeltDrive.c_spec=0"]) == 2                    # inside the declared range (>= 0)
    err = capsys.readouterr().err
    assert "[error] BeltDrive: BeltDrive: initialisation failed: c_spec = 0.0 N" in err


# --- result.csv written while the run goes on (cosim run's way) ----------------------------------
@pytest.mark.parametrize("loop", ["native", "python"])
@pytest.mark.parametrize("options", [{}, {"record_every": 10}, {"output_variables": ["BeltDrive.y", "AdalineSmc.u"]}],
                         ids=["every-step", "every-10th", "two-columns"])
def test_the_csv_streamed_during_the_run_is_the_file_to_csv_writes(fmus, tmp_path, monkeypatch, loop, options):
    """Told of every row as soon as it is recorded (_TELL_EVERY = 0: the native loop a row per call)."""
    from cosim.systems.experiments import get_experiment
    from cosim.runs.outputs import write_outputs
    from cosim.runs.runner import run_on

    monkeypatch.setenv("COSIM_LOOP", loop)
    monkeypatch.setattr("cosim.master.loop._TELL_EVERY", 0.0)
    stream = tmp_path / "stream.csv"
    run = run_on(replace(get_experiment("belt-sigmoid"), stop_time=0.05), fmus, stream_to=stream, **options)
    assert run.error is None and run.csv_file == stream
    written = run.result if "output_variables" not in options else run.result.select(options["output_variables"])
    expected = written.to_csv(tmp_path / "expected.csv").read_bytes()
    assert stream.read_bytes() == expected
    files = write_outputs(run, tmp_path / "out")                       # moved into place, not written again
    assert files["result"].read_bytes() == expected and not stream.exists()


def test_a_run_failing_part_way_streams_exactly_its_partial_result(fmus, tmp_path):
    from cosim.systems.experiments import get_experiment
    from cosim.runs.runner import run_on

    exp = get_experiment("belt-sigmoid").with_parameters({"Trajectory.A": 2.0})    # leaves the stroke
    run = run_on(exp, fmus, stream_to=tmp_path / "stream.csv")
    assert run.error and "has left its stroke" in run.error and 1000 < len(run.result) < 30001
    assert run.csv_file.read_bytes() == run.result.to_csv(tmp_path / "expected.csv").read_bytes()


def test_a_stream_that_cannot_be_written_leaves_the_csv_to_the_result(fmus, tmp_path):
    from cosim.systems.experiments import get_experiment
    from cosim.runs.outputs import write_outputs
    from cosim.runs.runner import run_on

    run = run_on(replace(get_experiment("belt-sigmoid"), stop_time=0.01), fmus,
                 stream_to=tmp_path / "no-such-folder" / "stream.csv")
    assert run.error is None and run.csv_file is None
    files = write_outputs(run, tmp_path / "out")
    assert files["result"].read_bytes() == run.result.to_csv(tmp_path / "expected.csv").read_bytes()


def test_csv_stream_rows_in_order_only_and_the_header_alone_without_rows(tmp_path):
    from cosim.master.result import CsvStream

    empty = CsvStream(tmp_path / "e.csv", ["time", "A.x"])
    assert empty.close() == 0
    assert (tmp_path / "e.csv").read_text() == "time,A.x\n"
    t, data = np.arange(4) * 0.1, np.ones((4, 1))
    stream = CsvStream(tmp_path / "s.csv", ["time", "A.x"])
    stream.rows(t, data, 0, 2)
    stream.rows(t, data, 3, 4)                                        # row 2 skipped
    with pytest.raises(ValueError, match=r"rows 3\.\.4 handed in after 2 rows"):
        stream.close()
    with pytest.raises(ValueError, match="a result file's columns are time and unique names"):
        CsvStream(tmp_path / "d.csv", ["time", "A.x", "A.x"])
