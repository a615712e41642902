"""Bad input is refused in one line, before anything is extracted, written or run.

* Archives (FMUs, SSP archives, and the FMUs inside an SSP archive) with an entry that
  would land outside the folder they are extracted to (``..``, an absolute path, a
  symbolic link) are refused by our master, the libcosim runs, the SSP import, the
  container builder and fmpy's runner, naming the archive and the entry; nothing is
  written outside (libcosim used to write ``../../x`` entries out and report success).
* An Integer value outside int32 is refused (it used to wrap, or hang).
* A pythonfmu FMU whose ``resources/slavemodule.txt`` is missing or names no module is
  refused by our master (it used to crash the process, rc 139).
* ``cosim host-env`` lines survive ``eval`` with quotes and spaces in the values.
* The CLI: no empty ``--out`` folder on bad input, ``--out ''`` refused, a repeated
  ``--set`` refused, a file holding another model said so, no unit "1" in range
  messages, ``cosim study`` exits 1 when a run failed, ``--workers`` means one thing.
"""

from __future__ import annotations

import os
import re
import shlex
import stat
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from types import SimpleNamespace

import pytest

from cosim.archives import check_archive
from cosim.fmus.sources import ROOT
from cosim.master.loop import ConfigurationError, Master
from cosim.master.variables import _convert, no_such_variable

BELT = ("AdalineSmc", "BeltDrive", "Trajectory")


def cosim(*args, timeout=300, env=None):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


def one_line_error(proc, *needles):
    """Exit code 2 and one line on stderr holding every needle."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: error: "), proc.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def rewrite(src: Path, dst: Path, *, add=(), drop=(), replace=None) -> Path:
    """A copy of the zip ``src`` with entries added (name or ZipInfo, data), dropped or replaced."""
    replace = replace or {}
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename in drop:
                continue
            zout.writestr(item, replace.get(item.filename, zin.read(item.filename)))
        for info, data in add:
            zout.writestr(info, data)
    return dst


def symlink_entry(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name)
    info.create_system = 3                           # Unix: the mode is in the high 16 bits
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    return info


def escape_name() -> str:
    return f"cosim-evil-{uuid.uuid4().hex}.txt"


def nowhere(name: str, *folders: Path) -> None:
    """No file ``name`` where a '../' entry could have put it from an extraction folder."""
    tmp = Path(tempfile.gettempdir())
    places = [tmp / name, Path("/") / name, ROOT / name, ROOT.parent / name, *(f / name for f in folders),
              *tmp.glob(f"*/{name}")]
    assert not [p for p in places if p.exists()], places


def belt_folder(fmus, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name in BELT:
        (folder / f"{name}.fmu").write_bytes(fmus[name].read_bytes())
    return folder


# --- Row 1: archives with entries outside their folder -----------------------------------------
UNSAFE = [
    ("../evil.txt", "has a '..' component"),
    ("resources/../../evil.txt", "has a '..' component"),
    ("..\\evil.txt", "has a '..' component"),
    ("/tmp/evil", "is an absolute path"),
    ("C:/evil.txt", "is an absolute path"),
]


@pytest.mark.parametrize("entry, reason", UNSAFE)
def test_an_archive_with_an_entry_outside_is_refused_naming_archive_and_entry(tmp_path, entry, reason):
    path = tmp_path / "made.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        z.writestr(entry, "evil")
    with pytest.raises(ConfigurationError) as info:
        check_archive(path, kind="FMU")
    message = str(info.value)
    assert str(path) in message and repr(entry) in message and reason in message and "\n" not in message


def test_a_symlink_entry_is_refused(tmp_path):
    path = tmp_path / "made.ssp"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", "<x/>")
        z.writestr(symlink_entry("resources/link"), "/etc")
    with pytest.raises(ConfigurationError, match=r"'resources/link', which is a symbolic link"):
        check_archive(path, kind="SSP archive")


def test_a_safe_archive_passes_and_a_broken_one_is_named(fmus, tmp_path):
    for path in fmus.values():
        check_archive(path, kind="FMU")
    broken = tmp_path / "broken.fmu"
    broken.write_bytes(b"not a zip")
    with pytest.raises(ConfigurationError, match="'.*broken.fmu' is not a readable FMU"):
        check_archive(broken, kind="FMU")


@pytest.mark.parametrize("kind", ["dotdot", "absolute", "symlink"])
def test_our_master_refuses_the_fmu_before_extracting_it(fmus, tmp_path, kind):
    name = escape_name()
    entry = {"dotdot": ("../../" + name, "x"), "absolute": (f"/tmp/{name}", "x"),
             "symlink": (symlink_entry("resources/" + name), str(tmp_path / "target"))}[kind]
    bad = rewrite(fmus["Trajectory"], tmp_path / "Trajectory.fmu", add=[entry])
    with pytest.raises(ConfigurationError) as info:
        Master({"Trajectory": bad})
    assert str(info.value).startswith(f"Trajectory: {str(bad)!r} has the entry ") and name in str(info.value)
    nowhere(name, tmp_path, tmp_path.parent)


def test_libcosim_is_never_handed_an_fmu_with_an_entry_outside(fmus, tmp_path):
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the 'interop' extra")
    from cosim.hosts.libcosim import run_libcosim

    folder = belt_folder(fmus, tmp_path / "fmus")
    name = escape_name()
    rewrite(fmus["Trajectory"], folder / "Trajectory.fmu", add=[("../../" + name, "evil")])
    with pytest.raises(ConfigurationError, match=re.escape(f"'../../{name}', which has a '..' component")):
        run_libcosim("belt-sigmoid", stop_time=0.001, fmu_dir=folder)
    nowhere(name, tmp_path)


def test_libcosim_is_never_handed_an_ssp_archive_with_an_entry_outside(fmus, tmp_path):
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the 'interop' extra")
    from cosim.hosts.ssp import export_ssp, run_ssp_libcosim

    good = export_ssp("belt-sigmoid", tmp_path / "good.ssp", stop_time=0.001)
    name = escape_name()
    top = rewrite(good, tmp_path / "top.ssp", add=[("../../" + name, "evil")])
    with pytest.raises(ConfigurationError, match=re.escape(f"{str(top)!r} has the entry '../../{name}'")):
        run_ssp_libcosim(top)
    bad_fmu = rewrite(fmus["Trajectory"], tmp_path / "bad.fmu", add=[("../../" + name, "evil")])
    nested = rewrite(good, tmp_path / "nested.ssp",
                     replace={"resources/Trajectory.fmu": bad_fmu.read_bytes()})
    with pytest.raises(ConfigurationError) as info:
        run_ssp_libcosim(nested)
    assert f"(in its entry 'resources/Trajectory.fmu') has the entry '../../{name}'" in str(info.value)
    nowhere(name, tmp_path)


def test_the_container_builder_and_fmpys_runner_refuse_it_too(fmus, tmp_path):
    from cosim.hosts.container import run_container

    folder = belt_folder(fmus, tmp_path / "fmus")
    name = escape_name()
    bad = rewrite(fmus["BeltDrive"], folder / "BeltDrive.fmu", add=[(symlink_entry("resources/" + name), "/")])
    with pytest.raises(ConfigurationError, match="which is a symbolic link"):
        run_container(bad, 0.001, 1e-4)
    pytest.importorskip("fmu_manipulation_toolbox", reason="fmu-manipulation-toolbox is in the 'interop' extra")
    from cosim.hosts.container import build_container

    with pytest.raises(ConfigurationError, match=re.escape(f"BeltDrive: {str(bad)!r} has the entry")):
        build_container("belt-sigmoid", tmp_path / "Belt.fmu", fmu_dir=folder)
    assert not (tmp_path / "Belt.fmu").exists()


def test_cli_run_and_export_ssp_refuse_it_in_one_line(fmus, tmp_path):
    folder = belt_folder(fmus, tmp_path / "fmus")
    name = escape_name()
    rewrite(fmus["Trajectory"], folder / "Trajectory.fmu", add=[("../../" + name, "evil")])
    out = tmp_path / "out"
    one_line_error(cosim("run", "belt-sigmoid", "--stop-time", "0.01", "--fmus", str(folder), "--out", str(out)),
                   "Trajectory.fmu", f"'../../{name}'", "without '..'")
    assert not out.exists()
    one_line_error(cosim("export-ssp", "belt-sigmoid", str(tmp_path / "x.ssp"), "--fmus", str(folder)),
                   f"'../../{name}'")
    assert not (tmp_path / "x.ssp").exists()
    nowhere(name, tmp_path)


# --- Row 6: Integer values outside int32 ------------------------------------------------------
INTEGER = SimpleNamespace(type="Integer", name="substeps")


@pytest.mark.parametrize("value", ["4294967298", "2147483648", "-2147483649", "99999999999999999999",
                                   2 ** 31, 1e20, -2 ** 40])
def test_an_integer_outside_int32_is_refused(value):
    with pytest.raises(ConfigurationError, match=r"BeltDrive.substeps is Integer, give a whole number from "
                                                 r"-2147483648 to 2147483647"):
        _convert("BeltDrive.substeps", INTEGER, value)


@pytest.mark.parametrize("value, expected", [("2147483647", 2147483647), ("-2147483648", -2147483648),
                                             (4.0, 4), ("7", 7)])
def test_an_integer_inside_int32_is_taken(value, expected):
    assert _convert("BeltDrive.substeps", INTEGER, value) == expected


@pytest.mark.parametrize("t, value, expected", [("Boolean", "yes", True), ("Boolean", "0", False),
                                                ("Boolean", True, True), ("Real", "1e3", 1000.0)])
def test_booleans_and_reals_as_before(t, value, expected):
    assert _convert("X.v", SimpleNamespace(type=t, name="v"), value) == expected


@pytest.mark.parametrize("t, value", [("Integer", True), ("Integer", 2.5), ("Integer", "0x10"), ("Boolean", "maybe"),
                                      ("Boolean", 2), ("Real", "nan"), ("Real", "1e400"), ("Real", False)])
def test_bad_values_of_every_type_as_before(t, value):
    with pytest.raises(ConfigurationError, match=f"X.v is {t}, give"):
        _convert("X.v", SimpleNamespace(type=t, name="v"), value)


@pytest.mark.parametrize("value", ["4294967298", "99999999999999999999"])
def test_cli_refuses_an_integer_that_would_wrap_or_hang(fmus, tmp_path, value):
    out = tmp_path / "out"
    proc = cosim("run", "belt-sigmoid", "--set", f"BeltDrive.substeps={value}", "--out", str(out), timeout=120)
    one_line_error(proc, f"BeltDrive.substeps = '{value}'", "from -2147483648 to 2147483647")
    assert not out.exists()


# --- Row 9: a pythonfmu FMU whose slavemodule.txt names no module -------------------------------
SLAVEMODULE = "resources/slavemodule.txt"
BROKEN_ENTRY = [
    ("missing", "without resources/slavemodule.txt"),
    ("no_such_module", "naming the module 'no_such_module', but no resources/no_such_module.py"),
    ("", "naming '', which is no Python module name"),
    ("not a module", "naming 'not a module', which is no Python module name"),
]


def broken_entry(src: Path, dst: Path, text: str) -> Path:
    if text == "missing":
        return rewrite(src, dst, drop={SLAVEMODULE})
    return rewrite(src, dst, replace={SLAVEMODULE: text.encode()})


@pytest.mark.parametrize("text, message", BROKEN_ENTRY)
def test_master_refuses_a_pythonfmu_fmu_whose_module_is_not_there(fmus, tmp_path, text, message):
    import cosim.master.loop as master
    import cosim.master.opening as opening

    bad = broken_entry(fmus["Trajectory"], tmp_path / "Trajectory.fmu", text)
    before = set(Path(opening._EXTRACT_ROOT[0]).iterdir()) if opening._EXTRACT_ROOT else set()
    with pytest.raises(ConfigurationError) as info:
        Master({"Trajectory": bad})
    assert str(info.value).startswith(f"Trajectory: {str(bad)!r} ") and message in str(info.value)
    assert "resources/NAME.py" in str(info.value)
    after = set(Path(opening._EXTRACT_ROOT[0]).iterdir()) if opening._EXTRACT_ROOT else set()
    assert after == before                        # its extraction folder is removed at once


def test_master_still_runs_our_fmus(fmus):
    result = Master({"Trajectory": fmus["Trajectory"]}).run(0.001)
    assert result.status == "ok" and len(result) == 11


def test_cli_refuses_a_copy_of_our_fmu_with_a_broken_slavemodule(fmus, tmp_path):
    """Its GUID is still ours and current, so `cosim run` does not rebuild it: our master must refuse it."""
    folder = belt_folder(fmus, tmp_path / "fmus")
    bad = broken_entry(fmus["BeltDrive"], folder / "BeltDrive.fmu", "no_such_module")
    data = bad.read_bytes()
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    proc = cosim("run", "belt-sigmoid", "--stop-time", "0.01", "--fmus", str(folder), "--out", str(out),
                 env={**os.environ, "TMPDIR": str(tmp)})
    one_line_error(proc, "BeltDrive: ", "BeltDrive.fmu", "resources/slavemodule.txt naming the module "
                                                         "'no_such_module'")
    assert bad.read_bytes() == data and not out.exists()          # not rebuilt, nothing written
    assert list(tmp.iterdir()) == []                               # no extraction folder left


def test_cli_refuses_a_foreign_fmu_without_slavemodule(fmus, tmp_path):
    """An FMU whose generationTool is not ours is used as it is: refused, never rebuilt."""
    folder = belt_folder(fmus, tmp_path / "fmus")
    with zipfile.ZipFile(fmus["Trajectory"]) as z:
        md = z.read("modelDescription.xml").decode()
    md = re.sub(r'generationTool="[^"]*"', 'generationTool="someone else 1.0"', md, count=1)
    bad = rewrite(fmus["Trajectory"], folder / "Trajectory.fmu", drop={SLAVEMODULE},
                  replace={"modelDescription.xml": md.encode()})
    data = bad.read_bytes()
    proc = cosim("run", "belt-sigmoid", "--stop-time", "0.01", "--fmus", str(folder), "--out", str(tmp_path / "o"))
    one_line_error(proc, "Trajectory: ", "is a pythonfmu FMU without resources/slavemodule.txt")
    assert bad.read_bytes() == data


# --- Row 12: host-env lines survive eval --------------------------------------------------------
def test_host_env_lines_survive_eval_with_quotes_and_spaces(monkeypatch):
    import cosim.hosts.c_host as hosts

    values = {"LD_PRELOAD": "/opt/it's here/lib python.so", "PYTHONHOME": "/a 'b' \"c\" $HOME `id` \\ ;x"}
    monkeypatch.setattr(hosts, "host_env", lambda: dict(values))
    lines = "\n".join(hosts.host_env_lines())
    for key, value in values.items():
        done = subprocess.run(["bash", "-c", f'eval "$1"; printf %s "${key}"', "bash", lines],
                              capture_output=True, text=True, timeout=30)
        assert done.returncode == 0, done.stderr
        assert done.stdout == value


def test_cli_host_env_lines_are_shell_words():
    proc = cosim("host-env")
    if proc.returncode != 0:
        pytest.skip(f"this Python has no shared libpython: {proc.stderr.strip()}")
    from cosim.hosts.c_host import host_env
    env = dict(shlex.split(line)[1].split("=", 1) for line in proc.stdout.splitlines())
    assert env == host_env()


# --- Row 13: the CLI's small things -------------------------------------------------------------
@pytest.mark.parametrize("args", [
    ["run", "belt-sigmoid", "--set", "BeltDrive.m_lod=3"],
    ["run", "belt-sigmoid", "--set", "BeltDrive.m_load=heavy"],
    ["run", "belt-sigmoid", "--stop-time", "0.00015"],
    ["sweep", "belt-sigmoid", "--grid", "BeltDrive.nothing=1,2"],
])
def test_bad_input_leaves_no_empty_out_folder(fmus, tmp_path, args):
    out = tmp_path / "new" / "out"
    one_line_error(cosim(*args, "--out", str(out)))
    assert not (tmp_path / "new").exists()


def test_out_must_be_a_folder_that_can_be_written(tmp_path):
    afile = tmp_path / "file"
    afile.write_text("")
    one_line_error(cosim("run", "belt-sigmoid", "--out", str(afile / "sub")), "cannot write there", "not a folder")


@pytest.mark.parametrize("command, option", [(c, o) for c in (["run", "belt-sigmoid"], ["sweep", "belt-sigmoid"],
                                                               ["study", "belt"]) for o in ("--out", "--fmus")]
                         + [(["build"], "--out"), (["export-ssp", "belt-sigmoid", "x.ssp"], "--fmus")])
def test_an_empty_folder_name_is_refused(command, option):
    one_line_error(cosim(*command, option, ""), f"{option} '': give a folder")


@pytest.mark.parametrize("command", [["run", "belt-sigmoid"], ["sweep", "belt-sigmoid"],
                                     ["export-ssp", "belt-sigmoid", "x.ssp"]])
def test_a_repeated_set_is_refused_naming_it(command):
    proc = cosim(*command, "--set", "BeltDrive.m_load=3", "--set", "BeltDrive.m_load = 4")
    one_line_error(proc, "--set BeltDrive.m_load is given twice ('3' and '4'): give each name once")


def foreign_copy(src: Path, dst: Path) -> Path:
    """``src`` under another file name, with a generationTool that is not ours (used as it is)."""
    with zipfile.ZipFile(src) as z:
        md = z.read("modelDescription.xml").decode()
    md = re.sub(r'generationTool="[^"]*"', 'generationTool="someone else 1.0"', md, count=1)
    return rewrite(src, dst, replace={"modelDescription.xml": md.encode()})


def test_a_file_holding_another_model_is_said_so(fmus, tmp_path):
    folder = belt_folder(fmus, tmp_path / "fmus")
    foreign_copy(fmus["Trajectory"], folder / "BeltDrive.fmu")
    for args in (["run", "belt-sigmoid", "--stop-time", "0.01", "--out", str(tmp_path / "o")],
                 ["export-ssp", "belt-sigmoid", str(tmp_path / "x.ssp")]):
        line = one_line_error(cosim(*args, "--fmus", str(folder)), "BeltDrive has no ",
                              f"its FMU file {str(folder / 'BeltDrive.fmu')!r} holds the model 'Trajectory', "
                              "not 'BeltDrive', and 'Trajectory' has no such variable")
        assert "valid names are" not in line


def test_no_such_variable_messages():
    assert no_such_variable("B", "input", "i", ["a", "b"], "B", "f/B.fmu") == "B has no input 'i': valid names are a, b"
    assert no_such_variable("B", "input", "i", [], "B", "f/B.fmu") == \
        "B has no input 'i': the model 'B' has no input at all"
    assert "holds the model 'T', not 'BeltDrive'" in no_such_variable("B", "input", "i", ["a"], "T", "f/BeltDrive.fmu")


def test_range_messages_leave_out_a_unit_of_one():
    from fmu_runtime.fmu_base import parameter

    assert parameter("substeps", 1, "1", min=1).check(0) == "substeps = 0 is out of range: must be >= 1"
    assert parameter("n", 1, "", min=1).check(0) == "n = 0 is out of range: must be >= 1"
    assert parameter("m", 1.0, "kg", min=0).check(-1.0) == "m = -1.0 kg is out of range: must be >= 0"


def test_cli_range_message_has_no_unit_of_one(fmus, tmp_path):
    proc = cosim("run", "belt-sigmoid", "--set", "BeltDrive.substeps=0", "--out", str(tmp_path / "o"))
    one_line_error(proc, "BeltDrive.substeps = 0 is below its minimum 1")   # the declared range, checked first


def _fake_study(statuses):
    return lambda out, **kw: [{"status": s} for s in statuses]


@pytest.mark.parametrize("statuses, code, message", [
    (["ok", "ok"], 0, None),
    (["ok", "failed"], 1, "error: 1 of 2 study runs failed"),
    (["failed", "failed"], 1, "error: 2 of 2 study runs failed"),
])
def test_study_exits_1_when_any_run_failed(monkeypatch, tmp_path, capsys, statuses, code, message):
    import cosim.studies.swaps as studies
    from cosim.cli import main

    monkeypatch.setattr(studies, "belt_study", _fake_study(statuses))
    assert main(["study", "belt", "--out", str(tmp_path)]) == code
    err = capsys.readouterr().err
    assert (message in err) if message else err == ""


@pytest.mark.parametrize("command", [["sweep", "belt-sigmoid", "--grid", "BeltDrive.m_load=1,2"], ["study", "belt"]])
def test_workers_has_one_meaning_in_sweep_and_study(command, tmp_path):
    one_line_error(cosim(*command, "--workers", "-1", "--out", str(tmp_path / "o")),
                   "--workers -1: give a whole number >= 1, or 0 to run serially in this process (no Dask)")
    helps = " ".join(cosim(command[0], "--help").stdout.split())
    assert "worker processes of the local Dask cluster (default 2; 0 = serial, in this process, no Dask)" in helps


def test_sweep_with_workers_0_runs_serially(fmus, tmp_path):
    proc = cosim("sweep", "belt-sigmoid", "--grid", "BeltDrive.m_load=1,2", "--stop-time", "0.01",
                 "--workers", "0", "--out", str(tmp_path / "o"))
    assert proc.returncode == 0, proc.stderr
    assert "2 runs, 0 failed" in proc.stdout and (tmp_path / "o" / "sweep.csv").is_file()
