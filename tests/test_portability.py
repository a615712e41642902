"""The FMUs where users run them: processes without the project, several FMUs in one process.

Each FMU carries all its Python code under a package of its own build (``smnfmi_<Model>_<stamp>``)
and imports only the standard library. Tested here in clean virtual environments (made once and
cached, see tests/clean_venvs.py): fmpy alone, libcosimpy alone, and a non-editable install of the
project run outside the checkout; and two builds of one FMU with different code in one process.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import zipfile
from importlib.metadata import requires
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim.fmus.build import build_fmu, ensure_built, is_stale
from cosim.fmus.sources import FMU_SOURCES, FmuSource, ROOT
from cosim.systems.experiments import get_experiment
from cosim.master.loop import Master
from tests.clean_venvs import installed_project, run, venv

HOSTS = Path(__file__).parent / "hosts"
PROJECT_TOP_LEVEL = {"cosim", "controller_fmu", "plant_models", "fmu_runtime", "pythonfmu", "tests"}


def _requirement(package: str, extra: str | None = None) -> str:
    """The project's own pin of ``package`` (from its installed metadata)."""
    for line in requires(cosim.DISTRIBUTION) or ():
        spec, _, marker = line.partition(";")
        if re.match(rf"{re.escape(package)}\b", spec.strip(), re.I) and \
                (extra is None) == ("extra" not in marker) and (extra is None or extra in marker):
            return spec.strip()
    raise LookupError(f"{cosim.DISTRIBUTION} does not require {package}")


@pytest.fixture(scope="session")
def fmpy_python():
    """A venv with fmpy and what it needs, nothing else."""
    return venv("fmpy", [_requirement("fmpy")])


@pytest.fixture(scope="session")
def libcosim_python():
    """A venv with libcosimpy, nothing else."""
    return venv("libcosim", [_requirement("libcosimpy", "interop")])


def _loop_spec(master: Master, steps: int, outputs: list[str]) -> dict:
    return {
        "fmus": {c.name: str(c.path) for c in master.components.values()},
        "parameters": [[c, v.name, v.type, value] for c, v, value in master.parameters],
        "connections": [[f"{sc}.{sv.name}", f"{dc}.{dv.name}"] for (sc, sv), (dc, dv) in master.connections],
        "order": master.order, "step": master.step, "steps": steps, "outputs": outputs,
    }


def _master(experiment: str, fmus: dict[str, Path], record: list[str]) -> Master:
    exp = get_experiment(experiment)
    return Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
                  step=exp.step, algorithm=exp.algorithm, order=exp.order, record=record)


def _plain_fmpy(python: Path, spec: dict, tmp_path: Path) -> dict:
    proc = subprocess.run([str(python), str(HOSTS / "plain_fmpy_loop.py")], input=json.dumps(spec),
                          cwd=str(tmp_path), capture_output=True, text=True, timeout=300,
                          env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


LOOPS = {
    "belt-sigmoid": (3000, ["BeltDrive.y_true", "BeltDrive.y", "AdalineSmc.u", "AdalineSmc.w_de",
                            "AdalineSmc.w_0", "Trajectory.y"]),
    "piezo-sine": (5000, ["PiezoPair.x1_true", "PiezoPair.F_true", "MadalineSmc.V1", "MadalineSmc.V2",
                          "MadalineSmc.w_F_0"]),
}


@pytest.mark.parametrize("experiment", sorted(LOOPS))
def test_a_plain_fmpy_process_runs_the_closed_loop_exactly_as_our_master(fmus, fmpy_python, tmp_path, experiment):
    """The user's first loop, written with fmpy in a venv without the project: bit-identical results."""
    steps, outputs = LOOPS[experiment]
    master = _master(experiment, fmus, outputs)
    spec = _loop_spec(master, steps, outputs)
    assert_plain_equals_ours(_plain_fmpy(fmpy_python, spec, tmp_path), master.run(steps * master.step), steps,
                             outputs)


def assert_plain_equals_ours(plain: dict, ours, steps: int, outputs: list[str]) -> None:
    """The plain fmpy loop's rows are our master's, bit for bit, and it ran only the FMUs' own code."""
    rows = np.array(plain["rows"])
    assert rows.shape == (steps + 1, len(outputs) + 1)
    for j, name in enumerate(outputs):
        assert np.array_equal(rows[:, j + 1], ours[name]), name
    assert np.max(np.abs(ours[outputs[0]])) > 0                 # the loop moved
    loaded, from_fmus = set(plain["modules"]), set(plain["fmu_modules"])
    assert not loaded & PROJECT_TOP_LEVEL, loaded               # nothing under the project's or pythonfmu's names
    assert from_fmus and all(m.startswith("smnfmi_") for m in from_fmus), from_fmus   # only the FMUs' own


def test_all_nine_fmus_in_one_plain_fmpy_process(fmus, fmpy_python, tmp_path):
    """Every FMU instantiated, initialised and stepped beside all the others, each from its own package."""
    assert set(fmus) >= set(FMU_SOURCES)
    script = f"""
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
paths = {json.dumps({n: str(fmus[n]) for n in FMU_SOURCES})}
slaves = []
for name, path in paths.items():
    md = read_model_description(path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=name, instanceName=name)
    s.instantiate(); s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.exitInitializationMode()
    for k in range(10):
        s.doStep(currentCommunicationPoint=k * 1e-4, communicationStepSize=1e-4)
    slaves.append(s)
top = sorted({{m.split(".")[0] for m in sys.modules if m.startswith("smnfmi_") and not m.endswith("_entry")}})
print(json.dumps(top))
"""
    proc = run(fmpy_python, ["-c", script], cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    packages = json.loads(proc.stdout.strip().splitlines()[-1])
    assert sorted(p.split("_")[1] for p in packages) == sorted(FMU_SOURCES)


def _exported(experiment: str, tmp_path: Path) -> Path:
    from cosim.hosts.ssp import export_ssp
    return export_ssp(experiment, tmp_path / f"{experiment}.ssp", {})


@pytest.mark.parametrize("experiment, steps, names", [
    ("belt-sigmoid", 3000, ["BeltDrive.y_true", "AdalineSmc.u"]),
    ("piezo-sine", 5000, ["PiezoPair.x1_true", "PiezoPair.F_true", "MadalineSmc.V2"]),
])
def test_libcosim_without_the_project_runs_the_exported_ssp(fmus, libcosim_python, tmp_path, experiment, steps,
                                                            names):
    """libcosim (C++) in a venv of its own runs `cosim export-ssp`'s archive; it tracks like our Jacobi run."""
    archive = _exported(experiment, tmp_path)
    proc = run(libcosim_python, [str(HOSTS / "libcosim_ssp.py"), str(archive), "1e-4", str(steps), *names],
               cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = np.array(json.loads(proc.stdout)["rows"])
    exp = get_experiment(experiment)
    jacobi = Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
                    step=exp.step, algorithm="jacobi", order=exp.order, record=names).run(steps * exp.step)
    for j, name in enumerate(names):
        ours = jacobi[name]
        scale = max(np.max(np.abs(ours)), 1e-300)
        # libcosim's clock counts integer nanoseconds, ours t = k h: the same sampled loop, to rounding
        assert np.max(np.abs(rows[:, j + 1] - ours)) <= 1e-6 * scale, name
        assert np.max(np.abs(ours)) > 0, name


# --- a non-editable install, outside the checkout ---------------------------------------------
@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A venv with the project's dependencies (cached) and the project installed from a copy, not editable."""
    return installed_project(ROOT, tmp_path_factory.mktemp("source"), "installed-deps")


def test_a_non_editable_install_builds_and_runs_every_experiment_twice_outside_the_checkout(installed, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    cosim_cli = ["-m", "cosim.cli"]
    where = run(installed, ["-c", "import cosim, fmu_runtime; print(cosim.__file__, fmu_runtime.__file__)"],
                cwd=work)
    assert where.returncode == 0 and str(ROOT) not in where.stdout and "site-packages" in where.stdout, where
    built = run(installed, cosim_cli + ["build"], cwd=work, timeout=300)
    assert built.returncode == 0, built.stderr[-3000:]
    assert sorted(Path(p).name for p in built.stdout.split()) == sorted(f"{n}.fmu" for n in FMU_SOURCES)
    with zipfile.ZipFile(work / "fmus" / "BeltDrive.fmu") as z:
        names = z.namelist()
    assert "documentation/licenses/LICENSE.txt" in names and "binaries/linux64/pythonfmu-export.so" in names
    for experiment, stop in (("belt-sigmoid", "0.2"), ("belt-pulse", "0.2"), ("piezo-sigmoid", "0.4"),
                             ("piezo-sine", "0.4")):
        outputs = []
        for k in (1, 2):
            out = work / f"{experiment}-{k}"
            done = run(installed, cosim_cli + ["run", experiment, "--stop-time", stop, "--out", str(out)],
                       cwd=work, timeout=300)
            assert done.returncode == 0, f"{experiment} run {k}: {done.stderr[-3000:]}"
            metrics = json.loads((out / "metrics.json").read_text())
            assert metrics["status"] == "ok", metrics
            outputs.append((out / "result.csv").read_bytes())
        assert outputs[0] == outputs[1], f"{experiment}: two runs differ"
    version = run(installed, cosim_cli + ["--version"], cwd=work)
    assert version.stdout.strip() == f"cosim {cosim.__version__}"


# --- two builds of one FMU ---------------------------------------------------------------------
def _variant_tree(dest: Path, kt: float) -> Path:
    """A copy of the FMU packages with one constant changed: the default torque constant Kt."""
    for package in ("controller_fmu", "plant_models", "fmu_runtime"):
        shutil.copytree(ROOT / package, dest / package, ignore=shutil.ignore_patterns("__pycache__"))
    model = dest / "plant_models" / "belt_drive.py"
    text, n = re.subn(r"(\n    Kt: float = )[0-9.eE+-]+", rf"\g<1>{kt!r}", model.read_text())
    assert n == 1, "BeltDriveParameters.Kt not found"
    model.write_text(text)
    return dest


def test_two_builds_of_belt_drive_with_different_code_each_run_their_own_in_one_process(fmus, fmpy_python,
                                                                                       tmp_path):
    variant = FmuSource("BeltDrive", "plant_models/belt_drive_fmu.py", root=_variant_tree(tmp_path / "src", 0.1))
    other = build_fmu(variant, tmp_path / "variant")
    nominal = fmus["BeltDrive"]
    with zipfile.ZipFile(other) as a, zipfile.ZipFile(nominal) as b:
        ga = re.search(rb'guid="([^"]+)"', a.read("modelDescription.xml")).group(1)
        gb = re.search(rb'guid="([^"]+)"', b.read("modelDescription.xml")).group(1)
        pa = {n.split("/")[1] for n in a.namelist() if n.startswith("resources/smnfmi_")}
        pb = {n.split("/")[1] for n in b.namelist() if n.startswith("resources/smnfmi_")}
    assert ga != gb and not pa & pb
    script = f"""
import json
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
out = []
for k, path in enumerate({json.dumps([str(nominal), str(other), str(nominal)])}):
    md = read_model_description(path)
    vr = {{v.name: v.valueReference for v in md.modelVariables}}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="BeltDrive", instanceName=f"b{{k}}")
    s.instantiate(); s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.exitInitializationMode()
    s.setReal([vr["i_ref"]], [1.0])
    for i in range(200):
        s.doStep(currentCommunicationPoint=i * 1e-4, communicationStepSize=1e-4)
    out.append(s.getReal([vr["y_true"]])[0])
print(json.dumps(out))
"""
    proc = run(fmpy_python, ["-c", script], cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    first, changed, again = json.loads(proc.stdout.strip().splitlines()[-1])
    assert first == again and first > 0
    assert changed != first                     # the other build's own Kt
    assert 0 < changed < first                  # a smaller torque constant moves the carriage less


def test_identity_is_content_based_and_the_build_atomic(tmp_path):
    out = tmp_path / "fmus"
    first = build_fmu("Trajectory", out).read_bytes()
    again = build_fmu("Trajectory", out).read_bytes()
    assert first == again                       # same sources, same bytes (same GUID)
    assert not is_stale("Trajectory", out)
    assert list(out.iterdir()) == [out / "Trajectory.fmu"]     # no partial file left
    (out / "Trajectory.fmu").write_bytes(first[: len(first) // 2])  # a truncated FMU, newer than the sources
    assert is_stale("Trajectory", out)
    assert ensure_built(["Trajectory"], out)["Trajectory"].read_bytes() == first


def test_an_fmu_of_the_users_own_in_the_folder_is_used_and_never_overwritten(tmp_path, capsys):
    out = tmp_path / "fmus"
    out.mkdir()
    theirs = out / "BeltDrive.fmu"
    with zipfile.ZipFile(theirs, "w") as z:
        z.writestr("modelDescription.xml", '<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" '
                   'modelName="BeltDrive" guid="{0}" generationTool="SomeoneElse 1.0"/>')
    before = theirs.read_bytes()
    assert not is_stale("BeltDrive", out)
    assert ensure_built(["BeltDrive"], out)["BeltDrive"] == theirs
    with pytest.raises(FileExistsError, match="did not build"):
        build_fmu("BeltDrive", out)
    from cosim.cli import main
    assert main(["build", "--out", str(out)]) == 0
    assert "BeltDrive.fmu: kept, not built by this project" in capsys.readouterr().err
    assert theirs.read_bytes() == before
