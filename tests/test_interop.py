"""The FMUs in other hosts: model descriptions, libcosim, a container FMU, SSP, a C host, the CLI.

Each host runs belt-sigmoid for 0.3 s (3000 steps of 0.1 ms) and is compared
signal by signal with our master: libcosim and the Jacobi container with our
Jacobi run, the sequential container with our Gauss-Seidel run.
"""

from __future__ import annotations

import math
import os
import shlex
import shutil
import subprocess
import sys
import threading
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from cosim.fmus.build import ensure_built
from cosim.fmus.sources import FMU_SOURCES, ROOT
from cosim.systems.experiments import EXPERIMENTS, get_experiment
from cosim.hosts.c_host import host_env
from cosim.hosts.compare import max_abs_diff
from cosim.hosts.container import build_container, run_container
from cosim.hosts.libcosim import run_libcosim
from cosim.hosts.system import load_system
from cosim.runs.runner import run_experiment

STOP = 0.3
EXP = "belt-sigmoid"
HERE = Path(__file__).resolve().parent


def _available():
    return [n for n, s in FMU_SOURCES.items() if (ROOT / s.script).is_file()]


@pytest.fixture(scope="module")
def ours():
    """Our master's Gauss-Seidel and Jacobi runs of belt-sigmoid to STOP."""
    exp = get_experiment(EXP)
    return {alg: run_experiment(replace(exp, algorithm=alg), stop_time=STOP).result
            for alg in ("gauss-seidel", "jacobi")}


def _agree(diff, reference, rel=1e-10):
    """Every signal within rel of its own scale (rounding), with the worst named on failure."""
    bad = {n: (d, float(np.max(np.abs(reference[n])))) for n, d in diff.items()
           if d > rel * max(float(np.max(np.abs(reference[n]))), 1e-300)}
    assert not bad, f"signals differ beyond rounding (max |diff|, scale): {bad}"


# --- 1. model descriptions ---------------------------------------------------------------
@pytest.mark.parametrize("name", _available())
def test_model_description_is_valid_and_complete(name):
    path = ensure_built([name])[name]
    assert validate_fmu(str(path)) == [], f"fmpy validate reports problems for {name}"
    md = read_model_description(str(path))
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, f"{name}.{v.name} has no description"
        if v.causality in ("output", "local"):        # its value at the start time: the FMU computes it
            assert v.initial == "calculated" and v.start is None, f"{name}.{v.name}: {v.initial}, start {v.start}"
        else:
            assert v.start is not None, f"{name}.{v.name} has no start value"
        if v.type == "Real" and v.unit:
            assert v.unit in units, f"{name}.{v.name}: unit {v.unit} is not in UnitDefinitions"
        if v.type == "Real" and name != "Trajectory":      # Trajectory's signal is in the user's unit
            assert v.unit, f"{name}.{v.name} has no unit"
    assert md.outputs and all(u.dependencies == [] for u in md.outputs), "outputs must depend on no input"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.defaultExperiment is not None and md.defaultExperiment.stepSize == "0.0001"


# --- 3. libcosim ------------------------------------------------------------------------
def fmu_module(name: str, module: str):
    """A module of the FMU ``name``'s own code (its bundled package), as this process runs it.

    A one-step run loads the package; every instance of that build in this process then uses it,
    libcosim's from their own unzip folders too (same content, same package name).
    """
    path = ensure_built([name])[name]
    with zipfile.ZipFile(path) as z:
        package = z.read("resources/slavemodule.txt").decode().strip().removesuffix("_entry")
    if f"{package}.{module}" not in sys.modules:
        run_libcosim(EXP, stop_time=1e-4, record=["Trajectory.y"])
    return sys.modules[f"{package}.{module}"]


def test_libcosim_agrees_with_our_jacobi_and_lags_our_gauss_seidel(ours):
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the 'interop' extra")
    calls = set()
    trajectory = fmu_module("Trajectory", "plant_models.trajectory")   # the FMU's own code, loaded here
    shapes = ("_sigmoid", "_pulse", "_sine")          # evaluate() is the instance's shape, bound at construction
    originals = {name: getattr(trajectory.Trajectory, name) for name in shapes}

    def spying(original):
        def spy(self, t):
            calls.add(threading.get_ident())
            return original(self, t)
        return spy

    for name, original in originals.items():
        setattr(trajectory.Trajectory, name, spying(original))
    try:
        lc = run_libcosim(EXP, stop_time=STOP)
    finally:
        for name, original in originals.items():
            setattr(trajectory.Trajectory, name, original)
    assert len(lc) == round(STOP / 1e-4) + 1 and lc.time[-1] == pytest.approx(STOP, abs=1e-12)
    _agree(max_abs_diff(lc, ours["jacobi"]), ours["jacobi"])
    gs = max_abs_diff(lc, ours["gauss-seidel"])
    assert gs["AdalineSmc.u"] > 0.1 * np.max(np.abs(ours["gauss-seidel"]["AdalineSmc.u"])), \
        "libcosim (Jacobi) should differ from Gauss-Seidel by the one-step delay"
    assert gs["Trajectory.y"] < 1e-15, "the reference depends on time only"
    assert calls and threading.get_ident() not in calls, "libcosim calls the FMUs from its worker threads"


def test_libcosim_differs_from_our_jacobi_only_by_its_nanosecond_clock(ours):
    """Our master ends step k at t_{k-1} + h with t_{k-1} = (k - 1) h; libcosim at (k * 100000 ns) / 1e9.

    The two clocks are 1 ulp apart at about a third of the steps; the reference, a function of
    time alone, shows exactly that: row k is y(end of step k) for each clock, bit for bit. The step
    sizes libcosim passes (differences of its double time points) differ from h by ulps too, and the
    plant integrates with them.
    """
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the 'interop' extra")
    from plant_models.trajectory import Trajectory, TrajectoryParameters

    exp = get_experiment(EXP)
    model = Trajectory(TrajectoryParameters(**{k.partition(".")[2]: v for k, v in exp.parameters.items()
                                               if k.startswith("Trajectory.")}))
    belt_drive = fmu_module("BeltDrive", "plant_models.belt_drive")   # spy on the step sizes in the FMU's code
    steps, original = [], belt_drive.BeltDrive.step

    def spy(self, u, h):
        steps.append(h)
        return original(self, u, h)

    belt_drive.BeltDrive.step = spy
    try:
        lc = run_libcosim(EXP, stop_time=STOP, record=["Trajectory.y"])
    finally:
        belt_drive.BeltDrive.step = original
    n = len(lc) - 1
    assert len(steps) == n and len(set(steps)) > 1, "libcosim's step sizes as doubles vary by ulps"
    assert max(abs(h - exp.step) for h in steps) <= math.ulp(STOP), "within an ulp of the time point"
    h_ns, h = 100_000, exp.step
    ours_t = [(k - 1) * h + h for k in range(1, n + 1)]
    libcosim_t = [k * h_ns / 1e9 for k in range(1, n + 1)]
    assert lc["Trajectory.y"][1:].tolist() == [model(t)[0] for t in libcosim_t]
    assert ours["jacobi"]["Trajectory.y"][1:].tolist() == [model(t)[0] for t in ours_t]
    assert sum(a != b for a, b in zip(ours_t, libcosim_t)) > n // 10


LOAD_FAILS = """
import sys, zipfile
from cosim.hosts.libcosim import run_libcosim
from cosim.hosts.system import HostError
from cosim.systems.experiments import experiment_from_fmu
with zipfile.ZipFile(sys.argv[1]) as a, zipfile.ZipFile(sys.argv[2], "w") as b:
    for entry in a.infolist():
        if not entry.filename.startswith("binaries/"):        # no binary for this platform
            b.writestr(entry, a.read(entry))
try:
    run_libcosim(experiment_from_fmu(sys.argv[2]), stop_time=0.01)
except HostError as exc:
    print("refused:", exc)
"""


def test_an_fmu_libcosim_cannot_load_is_a_host_error_not_a_crash(tmp_path):
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the 'interop' extra")
    fmu = ensure_built(["Trajectory"])["Trajectory"]
    done = subprocess.run([sys.executable, "-c", LOAD_FAILS, str(fmu), str(tmp_path / "T.fmu")], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "refused: libcosim cannot load Trajectory from" in done.stdout, done.stdout

def test_libcosim_takes_overrides_and_any_experiment():
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the 'interop' extra")
    exp = replace(get_experiment("belt-pulse"), algorithm="jacobi")
    a = run_libcosim(exp, {"BeltDrive.m_load": 6.0}, stop_time=0.12)
    b = run_experiment(exp, {"BeltDrive.m_load": 6.0}, stop_time=0.12).result
    _agree(max_abs_diff(a, b), b)
    c = run_libcosim(exp, stop_time=0.12)
    assert max_abs_diff(a, c)["BeltDrive.y_true"] > 0, "the override had no effect"


# --- 4. container FMU -------------------------------------------------------------------
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_container_fmu_matches_our_master_exactly(ours, tmp_path, algorithm):
    pytest.importorskip("fmu_manipulation_toolbox", reason="fmu-manipulation-toolbox is in the 'interop' extra")
    path = build_container(EXP, tmp_path / "BeltLoop.fmu", algorithm=algorithm)
    assert validate_fmu(str(path)) == []
    res = run_container(path, STOP, 1e-4)
    diff = max_abs_diff(res, ours[algorithm])
    assert set(diff) == set(ours[algorithm].names)
    assert all(d == 0.0 for d in diff.values()), {n: d for n, d in diff.items() if d}


def _master(exp, stop):
    from cosim.master.loop import Master
    paths = ensure_built(sorted(set(exp.fmus.values())))
    m = Master({c: paths[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
               step=exp.step, algorithm=exp.algorithm, order=exp.order)
    try:
        return m.run(stop)
    finally:
        m.close()


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_every_experiment_runs_alike_in_libcosim_and_in_a_container(name, tmp_path):
    """By name, as the piezo experiments came: libcosim ~ our Jacobi, sequential container == our Gauss-Seidel."""
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the 'interop' extra")
    pytest.importorskip("fmu_manipulation_toolbox", reason="fmu-manipulation-toolbox is in the 'interop' extra")
    exp = get_experiment(name)
    # past the pulse's t_on (0.1 s): before it every belt-pulse signal is zero and any host agrees
    stop = 0.1 if exp.step_response is None else exp.step_response.t_on + 0.05
    jacobi = _master(replace(exp, algorithm="jacobi"), stop)
    _agree(max_abs_diff(run_libcosim(exp, stop_time=stop), jacobi), jacobi)
    seidel = _master(replace(exp, algorithm="gauss-seidel"), stop)
    container = run_container(build_container(exp, tmp_path / "Loop.fmu", algorithm="gauss-seidel"), stop, exp.step)
    assert all(d == 0.0 for d in max_abs_diff(container, seidel).values())
    # what was compared moved: the reference, the plant's output and the control of every channel
    for r in (jacobi, seidel):
        for column in [c.reference for c in exp.channels] + [c.output for c in exp.channels] + \
                      [col for _, col in exp.controls]:
            assert np.max(np.abs(r[column])) > 0, f"{name}: {column} is zero throughout"


# --- 5. SSP -------------------------------------------------------------------------------
def test_ssp_export_reads_in_fmpy_and_runs_in_libcosim(tmp_path):
    from fmpy.ssp.ssd import read_ssd

    from cosim.hosts.ssp import NAMESPACES, export_ssp, run_ssp_libcosim

    path = export_ssp(EXP, tmp_path / "belt.ssp", {"BeltDrive.m_load": "4"}, stop_time=STOP)
    ssd = read_ssd(str(path))                       # validates against the SSP 1.0 schema
    exp = get_experiment(EXP)
    assert [c.name for c in ssd.system.elements] == list(exp.fmus)
    assert {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections} \
        == {tuple(s.split(".")) + tuple(d.split(".")) for s, d in exp.connections}
    values = {f"{c.name}.{p.name}": p.value for c in ssd.system.elements for b in c.parameterBindings
              for s in b.parameterValues for p in s.parameters}
    assert values["BeltDrive.m_load"] == "4.0" and values["Trajectory.shape"] == "0"     # Integer: 0 = sigmoid
    assert float(values["AdalineSmc.eta"]) == exp.parameters["AdalineSmc.eta"]
    from lxml import etree
    with zipfile.ZipFile(path) as z:
        root = etree.fromstring(z.read("SystemStructure.ssd"))
        assert sorted(n for n in z.namelist() if n.endswith(".fmu")) == \
            sorted(f"resources/{f}.fmu" for f in set(exp.fmus.values()))
    master = root.find("ssd:System/ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/"
                       "oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", NAMESPACES)
    assert master is not None and float(master.get("stepSize")) == exp.step
    de = root.find("ssd:DefaultExperiment", NAMESPACES)
    assert float(de.get("stopTime")) == STOP

    pytest.importorskip("libcosimpy", reason="libcosimpy is in the 'interop' extra")
    from_ssp = run_ssp_libcosim(path)
    direct = run_libcosim(EXP, {"BeltDrive.m_load": 4.0}, stop_time=STOP)
    assert all(d == 0.0 for d in max_abs_diff(from_ssp, direct).values())
    nominal = run_libcosim(EXP, stop_time=STOP)
    assert max_abs_diff(from_ssp, nominal)["BeltDrive.y_true"] > 0, "the SSV value was not applied"


# --- 6. a C host --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        pytest.skip("no C compiler (gcc) on this machine")
    exe = tmp_path_factory.mktemp("c_host") / "host"
    subprocess.run([gcc, "-O2", "-Wall", "-Werror", "-o", str(exe), str(HERE / "c_host" / "host.c"), "-ldl"],
                   check=True, capture_output=True, text=True)
    return exe


def _fmpy_run(path, parameters, inputs, outputs, n, h=1e-4):
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    d = extract(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="instance")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    for k, v in parameters.items():
        s.setReal([vr[k]], [v])
    s.exitInitializationMode()
    rows = [s.getReal([vr[o] for o in outputs])]
    for k in range(n):
        s.setReal([vr[i] for i in inputs], list(inputs.values()))
        s.doStep(k * h, h)
        rows.append(s.getReal([vr[o] for o in outputs]))
    s.terminate()
    s.freeInstance()
    shutil.rmtree(d, ignore_errors=True)
    return np.array(rows)


def test_c_host_runs_belt_drive_like_fmpy(c_host, tmp_path):
    path = ensure_built(["BeltDrive"])["BeltDrive"]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = tmp_path / "BeltDrive"
    with zipfile.ZipFile(path) as z:
        z.extractall(unzipped)
    outputs = ["y_true", "omega", "current", "belt_force"]
    args = [str(c_host), str(unzipped), "BeltDrive", md.guid, "1e-4", "1000", f"p:{vr['m_load']}=5",
            f"u:{vr['i_ref']}=0.5"] + [f"y:{vr[o]}" for o in outputs]
    bare = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}
    failed = subprocess.run(args, env=bare, capture_output=True, text=True, timeout=60)
    assert failed.returncode == 1 and "_Py_NoneStruct" in failed.stderr, \
        "without LD_PRELOAD the export library cannot resolve Python's symbols"
    done = subprocess.run(args, env={**bare, **host_env()}, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    printed = np.array([[float(x) for x in line.split("\t")] for line in done.stdout.splitlines()])
    assert printed.shape == (1001, 1 + len(outputs))
    np.testing.assert_array_equal(printed[:, 0], np.arange(1001) * 1e-4)
    expected = _fmpy_run(path, {"m_load": 5.0}, {"i_ref": 0.5}, outputs, 1000)
    np.testing.assert_array_equal(printed[:, 1:], expected)
    assert printed[-1, 1] > 1e-3, "the drive should have moved"


# --- CLI ----------------------------------------------------------------------------------
def _cli(*argv):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *argv], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def test_cli_host_env_prints_the_two_lines():
    done = _cli("host-env")
    assert done.returncode == 0, done.stderr
    words = [shlex.split(line) for line in done.stdout.splitlines()]     # values are quoted for the shell
    assert all(w[0] == "export" and len(w) == 2 for w in words)
    env = dict(w[1].split("=", 1) for w in words)
    assert set(env) == {"LD_PRELOAD", "PYTHONHOME"}
    assert Path(env["LD_PRELOAD"]).is_file()
    assert env == host_env()


def test_cli_export_ssp(tmp_path):
    out = tmp_path / "x.ssp"
    done = _cli("export-ssp", EXP, str(out), "--set", "BeltDrive.m_load=3")
    assert done.returncode == 0, done.stderr
    assert str(out) in done.stdout and zipfile.is_zipfile(out)
    with zipfile.ZipFile(out) as z:
        assert b'name="m_load"' in z.read("resources/BeltDrive.ssv")
        assert b'value="3.0"' in z.read("resources/BeltDrive.ssv")
    for argv, needle in ((("export-ssp", "no-such", str(out)), "unknown experiment"),
                         (("export-ssp", EXP, str(out), "--set", "BeltDrive.nope=1"), "nope"),
                         (("export-ssp", EXP, str(tmp_path / "x.zip")), ".ssp")):
        bad = _cli(*argv)
        assert bad.returncode == 2 and needle in bad.stderr and len(bad.stderr.strip().splitlines()) == 1, \
            bad.stderr


def test_load_system_names_the_bad_parameter():
    from cosim.master.loop import ConfigurationError
    with pytest.raises(ConfigurationError, match="valid names are"):
        load_system(EXP, {"AdalineSmc.nope": 1.0}, stop_time=STOP)


def test_standalone_fmu_starts_in_a_c_host_with_no_environment(c_host, tmp_path):
    from cosim.hosts.c_host import make_standalone

    original = ensure_built(["BeltDrive"])["BeltDrive"]
    path = make_standalone(original, tmp_path / "BeltDrive.fmu")
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = tmp_path / "unzipped"
    with zipfile.ZipFile(path) as z:
        z.extractall(unzipped)
    outputs = ["y_true", "omega"]
    args = [str(c_host), str(unzipped), "BeltDrive", md.guid, "1e-4", "300", f"p:{vr['m_load']}=5",
            f"u:{vr['i_ref']}=0.5"] + [f"y:{vr[o]}" for o in outputs]
    # nothing set: no LD_PRELOAD, PYTHONHOME or PYTHONPATH; the first python3 on PATH is not ours
    done = subprocess.run(args, env={"PATH": "/usr/bin:/bin"}, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    printed = np.array([[float(x) for x in line.split("\t")] for line in done.stdout.splitlines()])
    expected = _fmpy_run(original, {"m_load": 5.0}, {"i_ref": 0.5}, outputs, 300)
    np.testing.assert_array_equal(printed[:, 1:], expected)
    # in a Python host the loader only forwards
    np.testing.assert_array_equal(_fmpy_run(path, {"m_load": 5.0}, {"i_ref": 0.5}, outputs, 300), expected)
