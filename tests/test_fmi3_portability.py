"""The FMI 3.0 builds where users run them: processes without the project, several FMUs in one process.

As tests/test_portability.py does for the FMI 2.0 builds, in the same cached clean venvs
(tests/clean_venvs.py): the nine FMI 3.0 FMUs, copied out of the checkout, in one process of a venv
with only fmpy (its FMI 3.0 API), beside an FMI 3.0 build of BeltDrive with other code; and a
non-editable install of the project, used outside the checkout, whose `cosim run --fmi 3` writes
the result.csv of `--fmi 2`.
"""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import pytest

from cosim.fmus.fmi3 import build_fmu3, ensure_built3
from cosim.fmus.sources import FMU_SOURCES, FmuSource, ROOT
from tests.clean_venvs import run
from tests.test_portability import _variant_tree
from tests.test_portability import fmpy_python  # noqa: F401  (the venv with only fmpy)
from tests.test_portability import installed  # noqa: F401  (the non-editable install, its venv cached)


@pytest.fixture(scope="module")
def outside(tmp_path_factory):
    """The nine FMI 3.0 FMUs and an FMI 3.0 BeltDrive of other code (Kt = 0.1), in a folder outside the checkout."""
    folder = tmp_path_factory.mktemp("fmi3_outside")
    for name, path in ensure_built3(list(FMU_SOURCES)).items():
        shutil.copy(path, folder / f"{name}.fmu")
    variant = FmuSource("BeltDrive", "plant_models/belt_drive_fmu.py",
                        root=_variant_tree(tmp_path_factory.mktemp("variant_src"), 0.1))
    other = build_fmu3(variant, folder / "variant")
    assert ROOT not in folder.parents
    return folder, other


SCRIPT = """
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave
paths = json.loads(sys.argv[1])
out = {}
for key, path in paths.items():
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU3Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=key)
    s.instantiate(); s.enterInitializationMode(); s.exitInitializationMode()
    if "i_ref" in vr:
        s.setFloat64([vr["i_ref"]], [1.0])
    for k in range(200):
        s.doStep(currentCommunicationPoint=k * 1e-4, communicationStepSize=1e-4)
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Float64"]
    out[key] = s.getFloat64(outputs)
    if "y_true" in vr:
        out[key + ".y_true"] = s.getFloat64([vr["y_true"]])[0]
    s.terminate(); s.freeInstance()
top = sorted({m.split(".")[0] for m in sys.modules if m.startswith("smnfmi_") and not m.endswith("_entry")})
print(json.dumps({"values": out, "packages": top, "project": sorted(set(sys.modules) & set(json.loads(sys.argv[2])))}))
"""


def test_all_nine_fmi3_fmus_and_a_build_of_other_code_in_one_plain_fmpy_process(outside, fmpy_python,  # noqa: F811
                                                                              tmp_path):
    """Each instantiates, steps 200 times and frees beside the others, from its own package; the other
    BeltDrive runs its own code (a smaller torque constant) in the same process."""
    folder, other = outside
    paths = {n: str(folder / f"{n}.fmu") for n in FMU_SOURCES}
    paths.update({"variant": str(other), "BeltDrive again": paths["BeltDrive"]})
    project = ["cosim", "controller_fmu", "plant_models", "fmu_runtime", "pythonfmu", "tests"]
    proc = run(fmpy_python, ["-c", SCRIPT, json.dumps(paths), json.dumps(project)], cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["project"] == []                                 # nothing under the project's or pythonfmu's names
    assert sorted(p.split("_")[1] for p in got["packages"]) == sorted([*FMU_SOURCES, "BeltDrive"])
    with zipfile.ZipFile(other) as a, zipfile.ZipFile(folder / "BeltDrive.fmu") as b:
        assert a.read("modelDescription.xml") != b.read("modelDescription.xml")    # another instantiationToken
    values = got["values"]
    assert set(FMU_SOURCES) <= set(values)
    nominal, changed = values["BeltDrive.y_true"], values["variant.y_true"]
    assert values["BeltDrive again.y_true"] == nominal > 0
    assert 0 < changed < nominal                                # the other build's own Kt, in the same process


# --- a non-editable install, outside the checkout ---------------------------------------------
def test_a_non_editable_install_builds_fmi3_and_runs_belt_sigmoid_as_fmi2_outside_the_checkout(installed,  # noqa: F811
                                                                                               tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    cosim_cli = ["-m", "cosim.cli"]
    built = run(installed, cosim_cli + ["build", "--fmi", "3"], cwd=work, timeout=300)
    assert built.returncode == 0, built.stderr[-3000:]
    assert sorted(built.stdout.split()) == sorted(str(work / "fmus" / "fmi3" / f"{n}.fmu") for n in FMU_SOURCES)
    results = {}
    for version in ("2", "3"):
        out = work / f"run-{version}"
        done = run(installed, cosim_cli + ["run", "belt-sigmoid", "--fmi", version, "--stop-time", "0.05",
                                           "--out", str(out)], cwd=work, timeout=300)
        assert done.returncode == 0, f"--fmi {version}: {done.stderr[-3000:]}"
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["status"] == "ok", metrics
        assert {r["fmi_version"] for r in metrics["provenance"]["fmus"].values()} == {f"{version}.0"}
        assert all(str(ROOT) not in r["path"] for r in metrics["provenance"]["fmus"].values())
        results[version] = (out / "result.csv").read_bytes()
    assert results["3"] == results["2"] and results["3"].count(b"\n") == 502


def test_a_non_editable_install_runs_belt_sigmoid_with_the_sample_clock_as_fmi2_outside_the_checkout(
        installed, tmp_path):  # noqa: F811
    """The clocked builds from a normal install, run by its master: the FMI 2.0 run's result.csv, byte for byte."""
    work = tmp_path / "work"
    work.mkdir()
    cosim_cli = ["-m", "cosim.cli"]
    built = run(installed, cosim_cli + ["build", "--fmi", "3", "--sample-clock"], cwd=work, timeout=300)
    assert built.returncode == 0, built.stderr[-3000:]
    assert sorted(built.stdout.split()) == sorted(str(work / "fmus" / "fmi3-clock" / f"{n}.fmu") for n in FMU_SOURCES)
    results = {}
    for flags in (["--fmi", "2"], ["--fmi", "3", "--sample-clock"]):
        out = work / ("run-" + "-".join(f.strip("-") for f in flags))
        done = run(installed, cosim_cli + ["run", "belt-sigmoid", *flags, "--stop-time", "0.05", "--out", str(out)],
                   cwd=work, timeout=300)
        assert done.returncode == 0, f"{flags}: {done.stderr[-3000:]}"
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["status"] == "ok" and all(str(ROOT) not in r["path"]
                                                 for r in metrics["provenance"]["fmus"].values())
        results[flags[-1]] = (out / "result.csv").read_bytes()
    assert results["--sample-clock"] == results["2"] and results["2"].count(b"\n") == 502
