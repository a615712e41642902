"""``cosim run FILE.fmu``: one FMU alone, as ``fmpy simulate`` runs it, with the same numbers."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from cosim.cli import main
from cosim.systems.experiments import ExperimentFileError, experiment_from_fmu, get_experiment
from cosim.master.result import Result


def _edited(src: Path, dst: Path, edit) -> Path:
    """A copy of the FMU ``src`` at ``dst`` whose modelDescription.xml is ``edit(text)``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode("utf-8")).encode("utf-8")
            zout.writestr(item, data)
    return dst


def _default_experiment(src: Path, dst: Path, attributes: str) -> Path:
    """A copy of ``src`` whose DefaultExperiment has these attributes (``""``: an empty one)."""
    return _edited(src, dst, lambda text: re.sub(r"<DefaultExperiment[^>]*/>", f"<DefaultExperiment {attributes}/>",
                                                 text))


def _run(capsys, *args) -> tuple[int, str, str]:
    code = main(["run", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def _close(ours, theirs, name: str) -> None:
    """Equal to 1e-12 of the value or of the signal's largest value (fmpy's step sizes are
    differences of grid times, not h to the last bit; the master steps by h)."""
    scale = float(np.max(np.abs(theirs))) if len(theirs) else 0.0
    np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12 * scale + 1e-300, err_msg=name)


def _outputs(path: Path) -> list[str]:
    return [v.name for v in read_model_description(str(path)).modelVariables if v.causality == "output"]


# --- the Experiment of a lone FMU: fmpy simulate's times ------------------------------------------
@pytest.mark.parametrize("attributes, given, expected", [
    # (DefaultExperiment attributes, (start, stop, step) given, (start, stop, step) that run)
    ('startTime="0.0" stepSize="0.0001"', (None, None, None), (0.0, 1.0, 1e-4)),       # BeltDrive's own
    ('startTime="0.5" stopTime="2.5" stepSize="0.01"', (None, None, None), (0.5, 2.5, 0.01)),
    ('startTime="0.5" stopTime="2.5" stepSize="0.01"', (1.0, 3.0, 0.02), (1.0, 3.0, 0.02)),
    ('stopTime="3"', (None, None, None), (0.0, 3.0, 0.005)),       # 10^(0-3), 3000 steps: times 5
    ("", (None, None, None), (0.0, 1.0, 0.002)),                  # stop = start + 1; 1000 steps: times 2
    ("", (0.5, None, None), (0.5, 1.5, 0.002)),
    ("", (None, 30.0, None), (0.0, 30.0, 0.05)),                   # 10^(1-3), 3000 steps: times 5
    ('stopTime="0.37"', (None, None, None), (0.0, 0.37, 0.0005)),  # 10^(0-3), 370 steps: halved
])
def test_times_follow_the_default_experiment_then_fmpys_rule(fmus, tmp_path, attributes, given, expected):
    path = _default_experiment(fmus["BeltDrive"], tmp_path / "belt.fmu", attributes)
    start, stop, step = given
    exp = experiment_from_fmu(path, start_time=start, stop_time=stop, step=step)
    assert (exp.start_time, exp.stop_time) == expected[:2]
    assert exp.step == pytest.approx(expected[2], rel=1e-12)


def test_the_step_without_a_step_size_is_the_one_fmpy_simulates_with(fmus, tmp_path, capsys):
    """An FMU whose DefaultExperiment gives no stepSize: the same time grid as fmpy.simulate_fmu's."""
    path = _default_experiment(fmus["BeltDrive"], tmp_path / "belt.fmu", 'stopTime="0.37"')
    code, out, err = _run(capsys, path, "--out", tmp_path / "out")
    assert code == 0, err
    ours = Result.from_csv(tmp_path / "out" / "result.csv")
    theirs = simulate_fmu(str(path), output=["y"])
    assert ours.time.tobytes() == theirs["time"].tobytes()
    assert len(ours) == 741


def test_component_named_after_the_model_identifier_experiment_after_the_file(fmus, tmp_path):
    path = tmp_path / "my belt.fmu"
    path.write_bytes(fmus["BeltDrive"].read_bytes())
    exp = get_experiment(str(path))
    assert exp.fmus == {"BeltDrive": str(path.resolve())}
    assert exp.name == "my_belt" and exp.order == ("BeltDrive",)
    assert exp.connections == () and exp.channels == () and exp.parameters == {}
    odd = _edited(fmus["BeltDrive"], tmp_path / "rig-2.fmu",
                  lambda text: text.replace('modelIdentifier="BeltDrive"', 'modelIdentifier="Belt Drive"'))
    assert list(experiment_from_fmu(odd).fmus) == ["rig_2"]


# --- a run: every output, no channels, the numbers fmpy gives -------------------------------------
def test_a_lone_fmu_runs_like_fmpy_simulate(fmus, tmp_path, capsys):
    """``cosim run BeltDrive.fmu --set BeltDrive.i_ref=1``: every output recorded, as Component.variable,
    the values of fmpy.simulate_fmu with the same start value; no channels, exit 0.

    The times are fmpy's bit for bit; the values to 1e-12 relative: fmpy steps by the difference of
    two grid times (``(n + 2) h - (n + 1) h``, not always h to the last bit), the master by h."""
    path = fmus["BeltDrive"]
    code, out, err = _run(capsys, path, "--set", "BeltDrive.i_ref=1", "--stop-time", "0.05", "--plot",
                          "--out", tmp_path / "o")
    assert code == 0, err
    assert "no channels, so no metrics: result.csv holds every output; --plot draws no figures" in out
    ours = Result.from_csv(tmp_path / "o" / "result.csv")
    names = _outputs(path)
    assert ours.names == [f"BeltDrive.{n}" for n in names]
    theirs = simulate_fmu(str(path), stop_time=0.05, output_interval=1e-4, start_values={"i_ref": 1.0},
                          output=names)
    assert ours.time.tobytes() == theirs["time"].tobytes()
    for n in names:
        _close(ours[f"BeltDrive.{n}"], theirs[n], n)
    assert np.abs(ours["BeltDrive.x_load"]).max() > 0                  # it moved

def test_a_lone_fmus_input_from_a_file_as_fmpys_input(fmus, tmp_path, capsys):
    """``cosim run BeltDrive.fmu --input ramp.csv``: i_ref ramps (between grid points too), holds and
    jumps as fmpy's ``input=`` of the same file makes it; the outputs agree to 1e-12."""
    path = fmus["BeltDrive"]
    csv = tmp_path / "ramp.csv"
    csv.write_text("time,i_ref\n0,0\n0.01005,2\n0.02,2\n0.02,-1\n0.05,0.5\n")
    code, out, err = _run(capsys, path, "--input", csv, "--stop-time", "0.06", "--out", tmp_path / "o")
    assert code == 0, err
    ours = Result.from_csv(tmp_path / "o" / "result.csv")
    names = _outputs(path)
    from fmpy.util import read_csv
    theirs = simulate_fmu(str(path), stop_time=0.06, output_interval=1e-4, input=read_csv(csv), output=names)
    assert ours.time.tobytes() == theirs["time"].tobytes()
    for n in names:
        _close(ours[f"BeltDrive.{n}"], theirs[n], n)
    current = ours["BeltDrive.current"]
    assert current.max() > 1.9 and current.min() < -0.9            # the ramp and the jump reached it



# --- refusals -----------------------------------------------------------------------------------
def _model_exchange_only(text: str) -> str:
    return re.sub(r"<CoSimulation[^>]*/>", '<ModelExchange modelIdentifier="BeltDrive"/>', text)


@pytest.mark.parametrize("make, message", [
    (lambda tmp, fmus: tmp / "none.fmu", r"FMU file '.*none.fmu' does not exist"),
    (lambda tmp, fmus: (tmp / "text.fmu").write_text("not a zip") and tmp / "text.fmu",
     r"text.fmu: not a readable FMU \("),
    (lambda tmp, fmus: _edited(fmus["BeltDrive"], tmp / "me.fmu", _model_exchange_only),
     r"me.fmu: the FMU has no co-simulation interface \(model exchange only\): cosim runs FMI 2.0 and FMI 3.0 co-simulation"),
    (lambda tmp, fmus: _default_experiment(fmus["BeltDrive"], tmp / "late.fmu", 'startTime="2" stopTime="1"'),
     r"late.fmu: start time 2 s and stop time 1 s: the run needs a finite stop time after the start time"),
])
def test_what_is_no_runnable_fmu_is_refused_in_one_line(fmus, tmp_path, capsys, make, message):
    path = make(tmp_path, fmus)
    with pytest.raises(ExperimentFileError, match=message):
        experiment_from_fmu(path)
    code, out, err = _run(capsys, path, "--out", tmp_path / "out")
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and re.search(message, err), err
    assert not (tmp_path / "out").exists()


# --- the C test FMUs: every type, alone and fed from an input file, against fmpy.simulate_fmu -----
from fmpy.util import read_csv  # noqa: E402  (fmpy's own reader of its input format)

from tests.c_fmus import C_FMUS, build_c_fmu  # noqa: E402

#: input files for the C FMUs with inputs: ramps off the grid, jumps (repeated times) and discrete
#: changes on the 0.1 s grid (fmpy steps to a jump off its grid; cosim takes it at the next point)
INPUT_FILES = {
    "TypesPassThrough": "time,real_in,int_in,bool_in,enum_in\n0,0,0,0,1\n0.25,5,0,0,1\n0.3,4,3,1,2\n"
                        "0.6,-4,3,1,2\n0.6,2,3,1,2\n0.8,1,7,0,3\n",
    "Feedthrough": "time,u\n0,1\n0.45,3\n0.5,3\n0.5,-2\n1,0\n",
}


def _compare(ours: Result, theirs, component: str, outputs) -> None:
    """Every output fmpy records (Real, Integer, Enumeration, Boolean) equal: discrete ones exactly,
    Reals to 1e-12 relative (fmpy steps by differences of grid times, see above)."""
    assert ours.time.tobytes() == theirs["time"].tobytes()
    for v in outputs:
        mine = ours[f"{component}.{v.name}"]
        if v.type == "Real":
            _close(np.asarray(mine, dtype=float), theirs[v.name], v.name)
        else:
            assert np.asarray(mine).tolist() == theirs[v.name].tolist(), v.name


@pytest.mark.parametrize("model", C_FMUS)
def test_each_c_fmu_alone_gives_fmpys_values_of_every_type(model, tmp_path, capsys):
    """``cosim run X.fmu``: every output of every type recorded (Strings too), on the DefaultExperiment's
    grid, with the numbers of ``fmpy.simulate_fmu(X.fmu, output_interval=stepSize)``; Counter ends the run
    itself at 9 s, as in fmpy, exit 0."""
    path = build_c_fmu(model, tmp_path)
    md = read_model_description(str(path))
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    code, out, err = _run(capsys, path, "--out", tmp_path / "out")
    assert code == 0, err
    ours = Result.from_csv(tmp_path / "out" / "result.csv")
    assert ours.names == [f"{model}.{v.name}" for v in outputs]
    theirs = simulate_fmu(str(path), output_interval=float(md.defaultExperiment.stepSize),
                          output=[v.name for v in outputs if v.type != "String"])
    _compare(ours, theirs, model, [v for v in outputs if v.type != "String"])
    if model == "Counter":
        assert ours.time[-1] == pytest.approx(9.0) and ours["Counter.count"][-1] == 9


@pytest.mark.parametrize("model", sorted(INPUT_FILES))
def test_each_c_fmu_fed_from_an_input_file_gives_fmpys_values(model, tmp_path, capsys):
    """``cosim run X.fmu --input FILE.csv``: the inputs of every numeric type follow the file as fmpy's
    ``input=`` of the same file (read by fmpy's own reader) makes them, and so do the outputs."""
    path = build_c_fmu(model, tmp_path)
    csv = tmp_path / "in.csv"
    csv.write_text(INPUT_FILES[model])
    md = read_model_description(str(path))
    outputs = [v for v in md.modelVariables if v.causality == "output" and v.type != "String"]
    code, out, err = _run(capsys, path, "--input", csv, "--out", tmp_path / "out")
    assert code == 0, err
    ours = Result.from_csv(tmp_path / "out" / "result.csv")
    theirs = simulate_fmu(str(path), output_interval=0.1, input=read_csv(csv), output=[v.name for v in outputs])
    _compare(ours, theirs, model, outputs)
    assert len(set(np.asarray(ours[f"{model}.{outputs[0].name}"]).tolist())) > 3       # the input moved it


def test_a_string_input_from_the_file_reaches_the_string_output(tmp_path, capsys):
    """A String column (RFC 4180 quoting) is held from row to row: string_out = prefix + string_in."""
    path = build_c_fmu("TypesPassThrough", tmp_path)
    csv = tmp_path / "in.csv"
    csv.write_text('time,string_in\n0,"a, ""b"""\n0.45,c\n')
    code, out, err = _run(capsys, path, "--input", csv, "--set", "TypesPassThrough.prefix=>", "--out", tmp_path / "o")
    assert code == 0, err
    got = Result.from_csv(tmp_path / "o" / "result.csv")["TypesPassThrough.string_out"]
    # row k is after the step from t_(k-1), which had the value at t_(k-1); row 0 the value at the start
    assert list(got) == ['>a, "b"'] * 6 + [">c"] * 5


def test_an_input_file_feeds_an_unconnected_input_of_a_system(tmp_path, capsys):
    """In a TOML experiment of two Feedthroughs, A.u comes from the file and B.u from A.y; the same
    system exported as an SSP archive, fed from the same file, gives the same values."""
    path = build_c_fmu("Feedthrough", tmp_path)
    toml = tmp_path / "pair.toml"
    toml.write_text(f'stop_time = 1.0\nstep = 0.1\nconnections = [["A.y", "B.u"]]\n'
                    f'[components]\nA = "{path}"\nB = "{path}"\n[parameters]\n"A.k" = 2.0\n"B.k" = 3.0\n')
    csv = tmp_path / "in.csv"
    csv.write_text("time,A.u\n0,0\n1,1\n")
    code, out, err = _run(capsys, toml, "--input", csv, "--out", tmp_path / "o")
    assert code == 0, err
    result = Result.from_csv(tmp_path / "o" / "result.csv")
    np.testing.assert_allclose(result["A.y"][1:], 2 * result.time[:-1], rtol=1e-12, atol=1e-15)
    from cosim.hosts.ssp import export_ssp
    ssp = export_ssp(toml, tmp_path / "pair.ssp")
    code, out, err = _run(capsys, ssp, "--input", csv, "--out", tmp_path / "s")
    assert code == 0, err
    from_ssp = Result.from_csv(tmp_path / "s" / "result.csv")
    for name in result.names:                                         # the same system from its SSP archive
        assert from_ssp[name].tobytes() == result[name].tobytes(), name
    (tmp_path / "bad.csv").write_text("time,B.u\n0,0\n")
    code, out, err = _run(capsys, toml, "--input", tmp_path / "bad.csv", "--out", tmp_path / "o2")
    assert code == 2 and "B.u is fed by a connection" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o2").exists()
