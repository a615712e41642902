"""Bad input, round 3: names are never paths, every refusal is one readable line, quiet broken pipes.

* An experiment's name (TOML ``name``, an SSP annotation's ``name``, an :class:`Experiment` made in
  Python) is a plain file name: ``../../escaped`` is refused before anything is written, so no
  output folder or figure lands outside ``--out``. A component name holding ``/``, ``.``, a NUL or
  starting with a dot is refused: it names columns and SSV files.
* Hostile input to ``run``, ``list``, ``info``, ``export-ssp``, ``sweep`` and ``identify`` (TOML
  and SSP: huge numbers, inf, nesting, null, bad JSON, XML that is not well-formed, a NUL byte, a
  folder where a file belongs, unknown options) gives exit 2 and one line naming the file (line or
  key) and the value, never a raw exception text or an argparse usage dump. A UTF-8 BOM is read.
  A negative number after an option is its value. A full disk names the folder and what was kept.
* ``cosim info X | head``: the reader going away ends the command quietly, exit 141.
"""

from __future__ import annotations

import errno
import json
import os
import re
import subprocess
import sys
import uuid
import zipfile
from dataclasses import replace
from pathlib import Path

import pytest

from cosim.fmus.sources import ROOT
from cosim.systems.experiments import ExperimentFileError, experiment_from_dict, get_experiment

BIG = "9" * 400


def cosim(*args, timeout=300, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def one_line_error(proc, *needles):
    """Exit code 2, one line on stderr (no traceback, no usage dump) holding every needle."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: error: "), proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and "usage:" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def toml(folder: Path, name: str, text: str | bytes) -> str:
    path = folder / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return str(path)


TRAJ = '[components]\nT = "Trajectory"\n'


@pytest.fixture(scope="module")
def hostile(tmp_path_factory, fmus):
    """A folder of hostile experiment files and SSP archives (one valid SSP exported, then each broken)."""
    d = tmp_path_factory.mktemp("hostile")
    files = {
        "escaped": toml(d, "escaped.toml", f'name = "../../escaped-{uuid.uuid4().hex}"\nstop_time = 0.01\n{TRAJ}'),
        "dotname": toml(d, "dotname.toml", f'name = ".hidden"\nstop_time = 0.01\n{TRAJ}'),
        "empty": toml(d, "empty.toml", f'name = ""\nstop_time = 0.01\n{TRAJ}'),
        "long": toml(d, "long.toml", f'name = "{"a" * 5000}"\nstop_time = 0.01\n{TRAJ}'),
        "nulname": toml(d, "nulname.toml", f'name = "a\\u0000b"\nstop_time = 0.01\n{TRAJ}'),
        "comp": toml(d, "comp.toml", 'stop_time = 1\n[components]\n"a/b" = "Trajectory"\n'),
        "compdot": toml(d, "compdot.toml", 'stop_time = 1\n[components]\n".T" = "Trajectory"\n'),
        "nulfmu": toml(d, "nulfmu.toml", 'stop_time = 1\n[components]\nT = "x\\u0000.fmu"\n'),
        "big": toml(d, "big.toml", f"stop_time = {BIG}\n{TRAJ}"),
        "inf": toml(d, "inf.toml", f"stop_time = inf\n{TRAJ}"),
        "nanstep": toml(d, "nanstep.toml", f"stop_time = 1\nstep = nan\n{TRAJ}"),
        "bigpar": toml(d, "bigpar.toml", f'stop_time = 1\n{TRAJ}[parameters]\n"T.A" = {BIG}\n'),
        "deep": toml(d, "deep.toml", f"stop_time = 1\ndescription = {'[' * 5000}{']' * 5000}\n{TRAJ}"),
        "channel": toml(d, "channel.toml", f'stop_time = 1\n[[channels]]\nlabel = 3\nreference = "T.y"\n'
                                           f'output = "T.y"\n{TRAJ}'),
        "order": toml(d, "order.toml", f"stop_time = 1\norder = [1]\n{TRAJ}"),
        "latin1": toml(d, "latin1.toml", b"description = '\xe9'\nstop_time = 1\n" + TRAJ.encode()),
    }
    (d / "folder.toml").mkdir()
    files["folder"] = str(d / "folder.toml")
    (d / "folder.fmu").mkdir()
    (d / "junk.fmu").write_bytes(b"not a zip file, " * 64)
    files.update(junkfmu=str(d / "junk.fmu"),
                 folderfmu=toml(d, "folderfmu.toml", f'stop_time = 1\n[components]\nT = "{d / "folder.fmu"}"\n'))
    base = d / "base.ssp"
    assert cosim("export-ssp", "belt-pulse", str(base)).returncode == 0
    with zipfile.ZipFile(base) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    ssd = entries["SystemStructure.ssd"].decode()
    found = re.search(r"(<cosim:Experiment[^>]*>)(.*?)(</cosim:Experiment>)", ssd, re.S)
    annotation = json.loads(found.group(2).replace("&quot;", '"'))

    def ssp(name: str, text: str) -> str:
        path = d / f"{name}.ssp"
        with zipfile.ZipFile(path, "w") as z:
            for entry, data in entries.items():
                z.writestr(entry, text.encode() if entry == "SystemStructure.ssd" else data)
        return str(path)

    def with_annotation(text: str) -> str:
        text = text.replace("&", "&amp;").replace("<", "&lt;")
        return ssd[:found.start(2)] + text + ssd[found.end(2):]

    files.update({
        "ssp-escaped": ssp("escaped", with_annotation(json.dumps({**annotation, "name": "../../escaped"}))),
        "ssp-notwf": ssp("notwf", ssd.replace("</ssd:System>", "</ssd:Sys>")),
        "ssp-badjson": ssp("badjson", with_annotation("{not json")),
        "ssp-deepjson": ssp("deepjson", with_annotation("[" * 100000 + "]" * 100000)),
        "ssp-listjson": ssp("listjson", with_annotation("[1]")),
        "ssp-null": ssp("null", with_annotation(json.dumps({**annotation, "t_metrics": None}))),
        "ssp-stopkey": ssp("stopkey", with_annotation(json.dumps({**annotation, "stop_time": 100}))),
        "ssp-stop": ssp("stop", ssd.replace('stopTime="2.0"', 'stopTime="abc"')),
        "ssp-stopinf": ssp("stopinf", ssd.replace('stopTime="2.0"', 'stopTime="1e999"')),
        "ssp-step0": ssp("step0", ssd.replace('baseStepSize="0.0001"', 'baseStepSize="0"')),
        "ssp-comp": ssp("comp", ssd.replace('name="BeltDrive"', 'name="../Belt"')),
        "ssp-noname": ssp("noname", ssd.replace('name="BeltDrive"', "", 1)),
    })
    assert 'stopTime="2.0"' in ssd and 'baseStepSize="0.0001"' in ssd and 'name="BeltDrive"' in ssd
    return SimpleFiles(d, files)


class SimpleFiles:
    def __init__(self, folder: Path, files: dict[str, str]):
        self.folder, self.files = folder, files

    def args(self, args: tuple[str, ...]) -> list[str]:
        """``{key}`` in an argument is the path of that hostile file, ``{out}`` a fresh output folder."""
        out = str(self.folder / f"out-{uuid.uuid4().hex}")
        return [a.format(out=out, **self.files) for a in args]


# (args, fragments the one line holds); every case: exit 2, one line, no traceback
CASES = [
    # row 4: a name is never a path (TOML, SSP annotation), a component name never holds one
    (("run", "{escaped}", "--out", "{out}", "--plot"), ["escaped.toml: name = '../../escaped-", "not a plain file name",
                                                        "letters, digits"]),
    (("run", "{escaped}"), ["not a plain file name"]),
    (("sweep", "{escaped}", "--grid", "T.A=1,2", "--workers", "0", "--out", "{out}"), ["not a plain file name"]),
    (("export-ssp", "{escaped}", "{out}.ssp"), ["not a plain file name"]),
    (("list", "{escaped}"), ["escaped.toml: name = "]),
    (("run", "{dotname}", "--out", "{out}"), ["name = '.hidden' is not a plain file name", "not starting with '.'"]),
    (("run", "{empty}", "--out", "{out}"), ["name = '' is not a plain file name"]),
    (("run", "{long}", "--out", "{out}"), ["(5002 characters) is not a plain file name", "1 to 100"]),
    (("run", "{nulname}", "--out", "{out}"), [r"name = 'a\x00b' is not a plain file name"]),
    (("run", "{comp}", "--out", "{out}"), ["comp.toml: components: 'a/b' is no component name", "without '/'"]),
    (("run", "{compdot}", "--out", "{out}"), ["components: '.T' is no component name"]),
    (("run", "{ssp-escaped}", "--out", "{out}", "--plot"), ["escaped.ssp: name = '../../escaped' is not a plain"]),
    (("run", "{ssp-comp}", "--out", "{out}"), ["comp.ssp: components: '../Belt' is no component name"]),
    # row 14: the file, the key or line, the value and what is accepted; never a raw exception
    (("run", "{nulfmu}", "--out", "{out}"), [r"components.T = 'x\x00.fmu' is no file name", "project FMU"]),
    (("run", "{big}", "--out", "{out}"), ["big.toml: stop_time = 999", "(400 characters) must be a finite number"]),
    (("info", "{big}"), ["big.toml: stop_time = 999", "must be a finite number"]),
    (("run", "{inf}", "--out", "{out}"), ["inf.toml: stop_time = inf must be a finite number"]),
    (("run", "{nanstep}", "--out", "{out}"), ["nanstep.toml: step = nan must be a finite number"]),
    (("run", "{bigpar}", "--out", "{out}"), ["T.A = 999", "(400 characters): T.A is Real, give a finite number"]),
    (("run", "belt-pulse", "--set", f"BeltDrive.substeps={BIG}", "--out", "{out}"),
     ["BeltDrive.substeps = '999", "give a whole number from -2147483648 to 2147483647"]),
    (("run", "{deep}", "--out", "{out}"), ["deep.toml': arrays or tables nested too deeply"]),
    (("run", "{channel}", "--out", "{out}"), ["channel.toml: channels[0].label = 3 must be a string"]),
    (("run", "{order}", "--out", "{out}"), ["order.toml: order[0] = 1 must be a string"]),
    (("run", "{latin1}", "--out", "{out}"), ["latin1.toml': not a UTF-8 text file"]),
    (("run", "{folder}", "--out", "{out}"), ["folder.toml' is a folder: give a .toml file or an .ssp archive"]),
    (("run", "belt-pulse", "--fmus", "{big}"), ["--fmus ", "big.toml' is a file: give a folder"]),
    (("run", "{folderfmu}", "--out", "{out}"), ["folder.fmu' (a folder, not a file): give a project FMU"]),
    (("info", "{junkfmu}"), ["junk.fmu': not an FMU (File is not a zip file)"]),
    (("export-ssp", "belt-pulse", "/proc/no-such-folder/x.ssp"),
     ["'/proc/no-such-folder/x.ssp': cannot write the archive there (No such file or directory)"]),
    (("run", "belt-pulse", "--step-size", "5e-324", "--out", "{out}"),
     ["step 5e-324 s: the run from 0.0 s to 2.0 s would take more steps than a number can hold"]),
    (("run", "belt-pulse", "--stop-time", "1e308", "--out", "{out}"), ["to 1e+308 s would take more steps"]),
    (("run", "belt-pulse", "--output-interval", "1e308", "--out", "{out}"),
     ["--output-interval 1e+308 s is more steps of 0.0001 s than a number can hold"]),
    (("run", "belt-pulse", "--stop-time", "-1e-3", "--out", "{out}"), ["--stop-time -0.001: must be > 0"]),
    (("run", "belt-pulse", "--stop-time", "inf", "--out", "{out}"), ["--stop-time inf: must be > 0 and finite"]),
    (("sweep", "belt-pulse", "--grid", "BeltDrive.m_load=1,2", "--stop-time", "nan", "--out", "{out}"),
     ["--stop-time nan: must be > 0 and finite"]),
    (("run", "belt-pulse", "--bogus"), ["unrecognized arguments: --bogus (see cosim --help)"]),
    (("run",), ["the following arguments are required: experiment (see cosim run --help)"]),
    (("identify", "BeltDrive", "--input", "i_ref", "--output", "y", "--amplitude", "nan"), ["amplitude = nan"]),
    (("run", "{ssp-notwf}", "--out", "{out}"),
     ["notwf.ssp: SystemStructure.ssd: not well-formed XML (line ", "Opening and ending tag mismatch"]),
    (("run", "{ssp-badjson}", "--out", "{out}"), ["badjson.ssp: the org.sliding-mode-neuro-fmi.experiment "
                                                  "annotation: not JSON (line 1, column 2"]),
    (("run", "{ssp-deepjson}", "--out", "{out}"), ["deepjson.ssp: the org.sliding-mode-neuro-fmi.experiment "
                                                   "annotation: nested too deeply"]),
    (("run", "{ssp-listjson}", "--out", "{out}"), ["annotation: list where a JSON object belongs"]),
    (("run", "{ssp-null}", "--out", "{out}"), ["null.ssp: t_metrics = None must be a number"]),
    (("run", "{ssp-stopkey}", "--out", "{out}"), ["annotation gives 'stop_time', which is the SSD's to say: the annotation may give name,"]),
    (("run", "{ssp-stop}", "--out", "{out}"), ["stop.ssp: DefaultExperiment stopTime = 'abc': give a finite number"]),
    (("run", "{ssp-stopinf}", "--out", "{out}"), ["DefaultExperiment stopTime = '1e999': give a finite number"]),
    (("run", "{ssp-step0}", "--out", "{out}"), ["step0.ssp: FixedStepAlgorithm baseStepSize = '0': give a step"]),
    (("run", "{ssp-noname}", "--out", "{out}"), ["noname.ssp: SystemStructure.ssd line ", "an ssd:Component "
                                                 "without a name"]),
]


@pytest.mark.parametrize("args, fragments", CASES, ids=[" ".join(a)[:60] for a, _ in CASES])
def test_every_refusal_is_one_line_naming_the_file_the_value_and_what_is_accepted(hostile, args, fragments):
    proc = cosim(*hostile.args(args))
    one_line_error(proc, *fragments)
    assert not list(hostile.folder.glob("out-*")), "an output folder was made for refused input"


def test_a_name_that_is_a_path_writes_nothing_outside_the_output_folder(hostile, tmp_path):
    """It used to run, then put the folder and NAME-tracking.png two levels up, anywhere on disk."""
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    name = "escaped-" + uuid.uuid4().hex
    exp = toml(work, "exp.toml", f'name = "../../{name}"\nstop_time = 0.01\n{TRAJ}'
                                 '[[channels]]\nlabel = "y"\nreference = "T.y"\noutput = "T.y"\n')   # a figure to draw
    for extra in (["--out", str(work / "out"), "--plot"], []):
        one_line_error(cosim("run", exp, *extra, cwd=work), "not a plain file name")
    assert sorted(p.name for p in work.iterdir()) == ["exp.toml"]
    assert not list(tmp_path.rglob(f"{name}*")) and not (ROOT / name).exists()


def test_every_way_of_making_an_experiment_refuses_a_name_that_is_a_path():
    exp = get_experiment("belt-pulse")
    for bad in ("../../escaped", "a/b", "..", ".", "", "x" * 101, "a\0b", "-rf"):
        with pytest.raises(ValueError, match="not a plain file name"):
            replace(exp, name=bad)
    with pytest.raises(ValueError, match="'Belt/Drive' is no component name"):
        replace(exp, fmus={**exp.fmus, "Belt/Drive": "BeltDrive"})
    with pytest.raises(ExperimentFileError, match="exp.toml: name = '../x' is not a plain file name"):
        experiment_from_dict({"name": "../x", "stop_time": 1, "components": {"T": "Trajectory"}}, where="exp.toml")
    with pytest.raises(ExperimentFileError, match="the file's name is not one, give name ="):
        experiment_from_dict({"stop_time": 1, "components": {"T": "Trajectory"}}, default_name="my run")
    assert replace(exp, name="belt-pulse+pid_2.v1").name == "belt-pulse+pid_2.v1"      # a controller swap's name


def test_a_utf8_file_with_a_byte_order_mark_is_read(tmp_path):
    path = toml(tmp_path, "bom.toml", b"\xef\xbb\xbfname = 'bom'\nstop_time = 0.5\n" + TRAJ.encode())
    proc = cosim("list", path)
    assert proc.returncode == 0, proc.stderr
    assert "bom: " in proc.stdout and "0.5 s" in proc.stdout


def test_a_negative_number_after_an_option_is_its_value(fmus, tmp_path):
    """argparse took ``-1e-3`` for an option ("expected one argument", a usage dump)."""
    out = tmp_path / "out"
    proc = cosim("run", "belt-pulse", "--start-time", "-1e-3", "--stop-time", "0.002", "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    first = (out / "result.csv").read_text().splitlines()[1]
    assert float(first.split(",")[0]) == -1e-3


def test_a_full_disk_names_the_folder_and_says_what_was_kept(fmus, tmp_path):
    """A 64 KiB tmpfs: polars said "No space left on device (os error 28)", naming nothing."""
    full = tmp_path / "full"
    full.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(full)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({mounted.stderr.decode().strip()}): the ENOSPC test "
                    "below simulates it")
    try:
        out = full / "out"
        proc = cosim("run", "belt-pulse", "--stop-time", "0.3", "--out", str(out))
        assert proc.returncode == 2, proc.stderr[-2000:]
        lines = [ln for ln in proc.stderr.strip().splitlines() if not ln.startswith("[")]   # the progress bar
        assert lines == [f"cosim: error: no space left on the device for {str(out)!r}: nothing of this run was "
                         "written (the folder is as it was before the run); free some space and run it again"]
        assert list(full.iterdir()) == []
    finally:
        subprocess.run(["umount", str(full)], check=True)


def test_a_full_disk_while_an_ssp_archive_is_written_leaves_no_partial_file(fmus, tmp_path, monkeypatch, capsys):
    from cosim.cli import main

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(zipfile.ZipFile, "write", full)
    target = tmp_path / "x.ssp"
    assert main(["export-ssp", "belt-pulse", str(target)]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"cosim: error: no space left on the device for {str(target)!r}: nothing was written; free some space "
        "and run it again"]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args", [("info", "belt-sigmoid"), ("info", "BeltDrive"), ("list",), ("host-env",)])
def test_a_reader_that_goes_away_ends_the_command_quietly(fmus, args):
    """``cosim info X | head``: "cosim: error: [Errno 32] Broken pipe", exit 2; now quiet, 128 + SIGPIPE."""
    read, write = os.pipe()
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", *args], cwd=ROOT, stdout=write,
                            stderr=subprocess.PIPE, text=True)
    os.close(write)
    os.close(read)                                       # the reader is gone before the command writes
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 141, err
    assert err == ""
