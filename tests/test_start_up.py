"""What ``cosim run`` does at its start: the modules it imports and the FMU cache.

* A short ``cosim run`` imports neither matplotlib (only ``--plot``), nor Dask (sweeps and
  studies), nor polars (a short run's result.csv is formatted in Python: the same bytes),
  nor scipy or pandas, nor importlib.metadata (the versions metrics.json records are read from
  the dist-info folders: the same as importlib.metadata's), nor the modules of the other commands.
* A ``cosim`` process starts numpy's OpenBLAS with one thread (unless OPENBLAS_NUM_THREADS is set).
* Each FMU file's archive is tested once per version of the file (path, inode, size, times),
  not at every start.
* FMUs are extracted once into ``$XDG_CACHE_HOME/sliding-mode-neuro-fmi/fmus/SHA256`` and the
  folder is reused by the next process; a changed FMU file gets a folder of its own, an
  extracted copy whose files were changed is extracted again; processes extracting one FMU at
  once all run from one whole folder; the cache is bounded (``$COSIM_FMU_CACHE_MB``) and
  ``cosim cache clear`` empties it.
"""

from __future__ import annotations

import hashlib
import io
import os
import pickle
import random
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.caches import JsonMemo
from cosim.fmus.sources import ROOT

PROBE = """
import sys, time
from pathlib import Path
from cosim.master.loop import Master
from cosim.master.opening import _open_fmu
go = Path(sys.argv[2]) if len(sys.argv) > 2 else None
while go is not None and not go.exists():
    time.sleep(0.005)
print(_open_fmu("T", Path(sys.argv[1]))[0])
print(Master({"T": sys.argv[1]}).run(0.001).status)
"""


def env(tmp_path: Path, **more) -> dict:
    (tmp_path / "tmp").mkdir(exist_ok=True)
    return {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache"), "TMPDIR": str(tmp_path / "tmp"), **more}


def probe(fmu: Path, environ: dict) -> Path:
    """The extraction folder a new process opens ``fmu`` from (it runs the FMU for 1 ms)."""
    done = subprocess.run([sys.executable, "-c", PROBE, str(fmu)], cwd=ROOT, capture_output=True, text=True,
                          env=environ, timeout=300)
    assert done.returncode == 0, done.stderr
    folder, status = done.stdout.split()
    assert status == "ok"
    return Path(folder)


def variant(src: Path, dst: Path, text: str) -> Path:
    """A copy of an FMU with one more file (other content, so another cache folder)."""
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as b:
        for info in a.infolist():
            b.writestr(info, a.read(info))
        b.writestr("documentation/variant.txt", text)
    return dst


def fmu_cache(tmp_path: Path) -> Path:
    return tmp_path / "cache" / "sliding-mode-neuro-fmi" / "fmus"


def entries(tmp_path: Path) -> list[str]:
    root = fmu_cache(tmp_path)
    return sorted(p.name for p in root.iterdir() if not p.name.startswith(".")) if root.is_dir() else []


def test_a_short_run_imports_neither_plotting_nor_dask_nor_polars(fmus, tmp_path):
    done = subprocess.run([sys.executable, "-X", "importtime", "-m", "cosim.cli", "run", "belt-sigmoid",
                           "--stop-time", "0.001", "--out", str(tmp_path / "out")], cwd=ROOT, capture_output=True,
                          text=True, env=env(tmp_path), timeout=300)
    assert done.returncode == 0, done.stderr
    imported = {line.rsplit("|", 1)[1].strip() for line in done.stderr.splitlines()
                if line.startswith("import time:") and "|" in line}
    assert {"numpy", "fmpy", "cosim.master.loop"} <= imported            # the probe sees the imports
    heavy = {m for m in imported if m.split(".")[0] in ("matplotlib", "dask", "distributed", "polars", "scipy",
                                                           "pandas", "email")}
    assert heavy == set()
    lazy = {"importlib.metadata", "cosim.cli.sweep_commands", "cosim.cli.other_commands", "cosim.runs.info",
            "cosim.studies.swaps", "cosim.sweeps.sweep"}
    assert imported & lazy == set()
    assert (tmp_path / "out" / "result.csv").read_text().startswith("time,")


def test_result_csv_formatted_in_python_has_the_bytes_polars_writes():
    import polars as pl

    from cosim.master.result import _python_rows, _series

    rng = random.Random(7)
    reals = [struct.unpack("d", struct.pack("Q", rng.getrandbits(64)))[0] for _ in range(5000)]
    reals += [0.0, -0.0, 1e-5, -1.5e-5, 1e-4, 1e-7, 1e15, 1e16, 123.25, float("nan"), float("inf"),
              -float("inf"), 5e-324, 1.7976931348623157e308]
    n = len(reals)
    strings = ["", "a", "a,b", 'say "x"', "two\nlines", "cr\r", " padded ", "é"]
    data = np.column_stack([reals, np.arange(n) % 9 - 4, np.arange(n) % 2, np.arange(n) % len(strings)])
    types, names = ["Real", "Integer", "Boolean", "String"], ["time", "A.x", "A.n", "A.on", "A.label, text"]
    time = np.arange(n) * 1e-4
    ours = _python_rows(names, time, data, [0, 1, 2, 3], 0, n, True, types, strings)
    theirs = io.BytesIO()
    pl.DataFrame([pl.Series("time", time)] + [_series(c, data[:, j], types[j], strings)
                                              for c, j in zip(names[1:], range(4))]
                 ).write_csv(theirs, include_header=True, line_terminator="\n")
    assert ours == theirs.getvalue()


def test_a_second_process_reuses_the_extracted_fmu_and_a_changed_one_is_extracted_again(fmus, tmp_path):
    fmu = tmp_path / "T.fmu"
    fmu.write_bytes(Path(fmus["Trajectory"]).read_bytes())
    environ = env(tmp_path)
    first = probe(fmu, environ)
    assert first.parent == fmu_cache(tmp_path) and first.name == hashlib.sha256(fmu.read_bytes()).hexdigest()
    description = first / "modelDescription.xml"
    inode = description.stat().st_ino
    assert probe(fmu, environ) == first and description.stat().st_ino == inode      # not extracted again
    assert not list((tmp_path / "tmp").iterdir())                   # nothing extracted per process
    # a user edits the extracted copy: the next process extracts the FMU again
    description.write_bytes(description.read_bytes() + b"\n")
    assert probe(fmu, environ) == first
    assert description.stat().st_ino != inode and description.read_bytes() == \
        zipfile.ZipFile(fmu).read("modelDescription.xml")
    # a rebuilt FMU file (other content) is extracted into a folder of its own
    variant(Path(fmus["Trajectory"]), fmu, "rebuilt")
    assert probe(fmu, environ).name == hashlib.sha256(fmu.read_bytes()).hexdigest() != first.name


def test_a_reused_fmu_folder_keeps_fmpys_model_description_and_a_bad_copy_is_read_again(fmus, tmp_path):
    from fmpy import read_model_description

    from cosim.master.opening import _kept_model_description

    def same(a, b):        # fmpy's classes compare by identity: the same object graph pickles to the same bytes
        return pickle.dumps(a) == pickle.dumps(b)

    fmu = tmp_path / "T.fmu"
    fmu.write_bytes(Path(fmus["Trajectory"]).read_bytes())
    environ = env(tmp_path)
    first = probe(fmu, environ)                                     # extracted, validated
    assert not list(first.glob(".cosim-model-description-*"))
    inode = (first / "modelDescription.xml").stat().st_ino
    assert probe(fmu, environ) == first                             # reused: its description kept
    kept = list(first.glob(".cosim-model-description-*.pickle"))
    assert len(kept) == 1
    assert probe(fmu, environ) == first and (first / "modelDescription.xml").stat().st_ino == inode   # no change
    assert same(_kept_model_description("T", fmu, first), read_model_description(str(fmu), validate=False))
    kept[0].write_bytes(b"not a pickle")                            # broken: read from the FMU again, kept again
    assert probe(fmu, environ) == first and (first / "modelDescription.xml").stat().st_ino == inode
    assert kept[0].read_bytes() != b"not a pickle"
    assert same(_kept_model_description("T", fmu, first), read_model_description(str(fmu), validate=False))


def test_processes_extracting_one_fmu_at_once_all_run_from_one_folder(fmus, tmp_path):
    fmu = tmp_path / "T.fmu"
    fmu.write_bytes(Path(fmus["Trajectory"]).read_bytes())
    go = tmp_path / "go"
    procs = [subprocess.Popen([sys.executable, "-c", PROBE, str(fmu), str(go)], cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env(tmp_path)) for _ in range(3)]
    go.write_text("")                                               # all of them start extracting now
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], [e for _, e in outs]
    folders = {out.split()[0] for out, _ in outs}
    assert len(folders) == 1 and all(out.split()[1] == "ok" for out, _ in outs)
    assert sorted(p.name for p in fmu_cache(tmp_path).iterdir()) == [".libraries", Path(folders.pop()).name]


def test_the_fmu_cache_is_bounded_and_cache_clear_empties_it(fmus, tmp_path):
    copies = [variant(Path(fmus["Trajectory"]), tmp_path / f"T{i}.fmu", f"variant {i}") for i in range(3)]
    digest = [hashlib.sha256(c.read_bytes()).hexdigest() for c in copies]
    probe(copies[0], env(tmp_path))
    size = sum(f.stat().st_size for f in (fmu_cache(tmp_path) / digest[0]).rglob("*") if f.is_file())
    cut_short = fmu_cache(tmp_path) / ".extract-999999999-x"       # a killed process's half-extracted folder
    (cut_short / "resources").mkdir(parents=True)
    limit = env(tmp_path, COSIM_FMU_CACHE_MB=str(2.5 * size / 2**20))
    for i in (1, 0, 2):                                             # copy 1 is then the least recently used
        probe(copies[i], limit)
    assert entries(tmp_path) == sorted([digest[0], digest[2]]) and not cut_short.exists()
    cosim = [sys.executable, "-m", "cosim.cli", "cache"]
    info = subprocess.run(cosim + ["info"], cwd=ROOT, capture_output=True, text=True, env=limit)
    assert info.returncode == 0 and f"{fmu_cache(tmp_path)}: 2 extracted FMUs" in info.stdout, info.stdout
    assert "$COSIM_FMU_CACHE_MB" in info.stdout
    clear = subprocess.run(cosim + ["clear"], cwd=ROOT, capture_output=True, text=True, env=limit)
    assert clear.returncode == 0 and f"{fmu_cache(tmp_path)}: removed 2 extracted FMUs" in clear.stdout
    assert entries(tmp_path) == [] and not list((fmu_cache(tmp_path) / ".libraries").iterdir())


@pytest.mark.parametrize("value", ["lots", "-1"])
def test_a_bad_fmu_cache_bound_is_one_line(fmus, tmp_path, value):
    done = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "belt-pulse", "--stop-time", "0.001",
                           "--out", str(tmp_path / "out")], cwd=ROOT, capture_output=True, text=True,
                          env=env(tmp_path, COSIM_FMU_CACHE_MB=value), timeout=300)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"COSIM_FMU_CACHE_MB={value!r}: give the FMU cache's size in MiB" in lines[0], lines


def test_the_staleness_check_reads_a_modules_imports_once_per_content(tmp_path, monkeypatch):
    import cosim.fmus.bundle as bundle
    from cosim.fmus.sources import source_from_spec

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    source = (ROOT / "examples" / "own-system" / "stage_fmu.py").read_text()
    (tmp_path / "user").mkdir()
    module = tmp_path / "user" / "stage_fmu.py"
    module.write_text(source)
    spec = source_from_spec(f"{module}:Stage")
    monkeypatch.setattr(bundle, "_REACHED", {})
    monkeypatch.setattr(bundle, "_IMPORTS_MEMO", [])
    first = bundle.closure(spec)
    assert (tmp_path / "cache" / "sliding-mode-neuro-fmi" / "imports.json").is_file()

    def parse_not_allowed(*args, **kwargs):
        raise AssertionError("a module was parsed again")

    # a new process: nothing memoised in memory, the file says what each module imports
    monkeypatch.setattr(bundle, "_REACHED", {})
    monkeypatch.setattr(bundle, "_IMPORTS_MEMO", [])
    with monkeypatch.context() as m:
        m.setattr(bundle, "_imports", parse_not_allowed)
        assert bundle.closure(spec) == first
    # the module's content changes (one more bundled import): it is read again
    (tmp_path / "user" / "helper.py").write_text("GAIN = 2.0\n")
    module.write_text("from helper import GAIN  # noqa: F401\n" + source)
    monkeypatch.setattr(bundle, "_REACHED", {})
    monkeypatch.setattr(bundle, "_IMPORTS_MEMO", [])
    assert set(bundle.closure(source_from_spec(f"{module}:Stage"))) == set(first) | {"helper"}



def test_a_content_stamp_is_kept_by_the_versions_of_its_files_and_an_edit_is_seen(tmp_path, monkeypatch):
    import hashlib as _hashlib

    import cosim.fmus.stamp as stamp
    from cosim.fmus.sources import source_from_spec

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    memo_file = tmp_path / "cache" / "sliding-mode-neuro-fmi" / "fmu_stamps.json"
    (tmp_path / "user").mkdir()
    module = tmp_path / "user" / "stage_fmu.py"
    module.write_text((ROOT / "examples" / "own-system" / "stage_fmu.py").read_text())
    spec = source_from_spec(f"{module}:Stage")
    computed = []
    real_inputs = stamp._inputs

    def counted(*args, **kwargs):
        computed.append(1)
        return real_inputs(*args, **kwargs)

    def from_scratch():
        h = _hashlib.sha256()
        for label, data in real_inputs(spec, True, stamp.closure(spec)):
            h.update(f"{label}\0{len(data)}\0".encode())
            h.update(data)
        return h.hexdigest()

    def new_process():
        monkeypatch.setattr(stamp, "_STAMPS", JsonMemo("fmu_stamps.json", 256))

    monkeypatch.setattr(stamp, "_inputs", counted)
    new_process()
    first = stamp.content_stamp(spec, shim=True)
    assert first == from_scratch() and len(computed) == 1
    assert not memo_file.exists()                         # its module changed < 2 s ago: not kept
    monkeypatch.setattr(stamp, "_SETTLED_S", 0)           # (as if it had settled)
    assert stamp.content_stamp(spec, shim=True) == first and len(computed) == 2
    assert memo_file.is_file()
    new_process()
    assert stamp.content_stamp(spec, shim=True) == first and len(computed) == 2     # the memo answers
    text = module.read_text()
    module.write_text(text.replace("Stage", "Stagf", 1))  # an edit of the same size
    new_process()
    edited = stamp.content_stamp(spec, shim=True)
    assert edited != first and edited == from_scratch() and len(computed) == 3
    (tmp_path / "user" / "helper.py").write_text("GAIN = 2.0\n")   # a new module where imports are searched
    new_process()
    assert stamp.content_stamp(spec, shim=True) == from_scratch() and len(computed) == 4
    assert stamp.content_stamp(spec, shim=False) != stamp.content_stamp(spec, shim=True)   # the options are its key


THREADS = """
import os, sys
from cosim.cli import main
main(["list"])
import numpy
print(os.environ.get("OPENBLAS_NUM_THREADS"), len(os.listdir("/proc/self/task")))
"""


@pytest.mark.parametrize("given, expected", [(None, "1"), ("2", "2")])
def test_a_cosim_process_starts_openblas_on_one_thread_unless_told(tmp_path, given, expected):
    environ = {k: v for k, v in env(tmp_path).items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        environ["OPENBLAS_NUM_THREADS"] = given
    done = subprocess.run([sys.executable, "-c", THREADS], cwd=ROOT, capture_output=True, text=True, env=environ,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    value, threads = done.stdout.split()[-2:]
    assert value == expected
    if given is None:
        assert int(threads) == 1                        # the main thread only: no OpenBLAS pool


def test_an_fmu_archive_is_tested_once_per_version_of_its_file(fmus, tmp_path, monkeypatch):
    import cosim.fmus.build as build

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    folder = tmp_path / "fmus"
    folder.mkdir()
    fmu = folder / "Trajectory.fmu"
    fmu.write_bytes(Path(fmus["Trajectory"]).read_bytes())
    real_zip = build.zipfile.ZipFile
    opened = []

    def counted(*args, **kwargs):
        opened.append(args[0])
        return real_zip(*args, **kwargs)
    monkeypatch.setattr(build.zipfile, "ZipFile", counted)
    monkeypatch.setattr(build, "_IDENTITIES", JsonMemo("fmu_identities.json", 256))
    assert not build.is_stale("Trajectory", folder) and len(opened) == 1
    assert not build.is_stale("Trajectory", folder) and len(opened) == 2    # changed < 2 s ago: read again
    monkeypatch.setattr(build, "_SETTLED_S", 0.0)                           # (as if it had settled)
    assert not build.is_stale("Trajectory", folder) and len(opened) == 3
    monkeypatch.setattr(build, "_IDENTITIES", JsonMemo("fmu_identities.json", 256))    # a new process
    assert not build.is_stale("Trajectory", folder) and len(opened) == 3    # the memo file answers
    assert (tmp_path / "cache" / "sliding-mode-neuro-fmi" / "fmu_identities.json").is_file()
    fmu.write_bytes(Path(fmus["Trajectory"]).read_bytes()[:1000])           # broken in place: read again
    assert build.is_stale("Trajectory", folder) and len(opened) == 4
