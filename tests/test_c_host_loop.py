"""Whole closed loops in a C process: tests/c_host/loop_host.c, a small FMI 2.0 master in C.

The C process has only PATH, HOME and what ``cosim host-env`` prints (LD_PRELOAD of libpython,
PYTHONHOME): no PYTHONPATH, no virtualenv. The FMUs carry their Python code and need only the
standard library. loop_host makes the calls cosim.master.loop.Master makes, in the same order, with
time from the integer step count, so its result must equal our master's bit for bit.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description

from cosim.systems.experiments import get_experiment
from cosim.hosts.c_host import host_env
from cosim.master.loop import CoSimulationError, Master

HERE = Path(__file__).resolve().parent
NULL_SEEN = re.compile(r"NULL (category|instance name|message) from")   # loop_host's report of a bad log call


@pytest.fixture(scope="module")
def loop_host(tmp_path_factory):
    gcc = shutil.which("gcc") or shutil.which("cc")
    assert gcc, "these tests need a C compiler (gcc) on PATH"
    exe = tmp_path_factory.mktemp("loop_host") / "loop_host"
    done = subprocess.run([gcc, "-O2", "-Wall", "-Werror", "-o", str(exe), str(HERE / "c_host" / "loop_host.c"),
                           "-ldl"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return exe


@pytest.fixture(scope="module")
def unzip_root(tmp_path_factory):
    return tmp_path_factory.mktemp("loop_fmus")


def _bare_env() -> dict[str, str]:
    """PATH (without the virtualenv's folders), HOME and host_env(): nothing else."""
    venv = Path(sys.prefix).resolve()
    path = [p for p in os.environ.get("PATH", "/usr/bin:/bin").split(os.pathsep)
            if p and venv not in Path(p).resolve().parents and Path(p).resolve() != venv]
    return {"PATH": os.pathsep.join(path), "HOME": os.environ.get("HOME", "/tmp"), **host_env()}


def _literal(var, value) -> str:
    if var.type == "Real":
        return repr(float(value))               # repr round-trips: strtod gives the same double
    if var.type in ("Integer", "Boolean"):
        return str(int(value))
    text = str(value)
    assert "\n" not in text and "#" not in text and text == text.strip(), f"{text!r} cannot be written"
    return text


def write_system(exp, fmus, unzip_root: Path, file: Path, outputs) -> list[str]:
    """The system file for ``exp`` (its stop time and step give the step count); ``outputs`` printed.

    Values are the ones our master sets (``Master.parameters``, converted to each variable's FMI
    type). Returns the lines.
    """
    models, variables, lines = {}, {}, []
    for comp, fmu_name in exp.fmus.items():
        path = fmus[fmu_name]
        md = models.setdefault(fmu_name, read_model_description(str(path)))
        variables[comp] = {v.name: v for v in md.modelVariables}
        folder = unzip_root / fmu_name
        if not folder.is_dir():                   # one unzip folder per FMU file, as our master
            extract(str(path), unzipdir=str(folder))
        lines.append(f"fmu {comp} {folder} {md.coSimulation.modelIdentifier} {md.guid}")

    def var(qname):
        comp, _, name = qname.partition(".")
        return comp, variables[comp][name]

    master = Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
                    step=exp.step, order=exp.order)
    for comp, v, value in master.parameters:
        lines.append(f"{v.type.lower()} {comp} {v.valueReference} {_literal(v, value)}")
    for src, dst in exp.connections:
        (sc, sv), (dc, dv) = var(src), var(dst)
        assert sv.type == dv.type == "Real"
        lines.append(f"connect {sc} {sv.valueReference} {dc} {dv.valueReference}")
    n_steps = round(exp.stop_time / exp.step)
    assert abs(n_steps * exp.step - exp.stop_time) < 1e-12
    lines += [f"order {' '.join(exp.order)}", f"algorithm {exp.algorithm}", f"step {exp.step!r}",
              f"steps {n_steps}"]
    for qname in outputs:
        comp, v = var(qname)
        lines.append(f"output {comp} {v.valueReference}")
    file.write_text("\n".join(lines) + "\n")
    return lines


def run_loop_host(loop_host, system: Path):
    return subprocess.run([str(loop_host), str(system)], env=_bare_env(), capture_output=True, text=True,
                          timeout=120)


def our_master(exp, fmus, outputs):
    """Our master's result for the experiment, recording ``outputs``."""
    master = Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
                    step=exp.step, algorithm=exp.algorithm, order=exp.order, record=list(outputs))
    try:
        return master.run(exp.stop_time)
    finally:
        master.close()


def _assert_bit_identical(done, result, outputs):
    assert done.returncode == 0, done.stderr[-3000:]
    assert not NULL_SEEN.search(done.stderr), done.stderr[-3000:]
    rows = [line.split("\t") for line in done.stdout.splitlines()]
    assert len(rows) == len(result) and all(len(r) == 1 + len(outputs) for r in rows)
    printed = np.array([[float(x) for x in r] for r in rows])
    # %.17g round-trips every double: equal floats means equal bits (no NaN is expected)
    assert np.all(np.isfinite(printed))
    np.testing.assert_array_equal(printed[:, 0], result.time)
    for j, name in enumerate(outputs):
        ours = result[name]
        differ = np.flatnonzero(printed[:, 1 + j] != ours)
        assert not len(differ), (f"{name} differs from row {differ[0]} (t = {result.time[differ[0]]!r}): "
                                 f"C {printed[differ[0], 1 + j]!r}, ours {ours[differ[0]]!r}; max |diff| "
                                 f"{np.max(np.abs(printed[:, 1 + j] - ours)):.3g}")
    return printed


@pytest.mark.parametrize("name, algorithm, stop, outputs, moving", [
    ("belt-sigmoid", None, 0.5, ["BeltDrive.y_true", "AdalineSmc.u", "AdalineSmc.w_de"], "AdalineSmc.u"),
    ("belt-sigmoid", "jacobi", 0.2, ["BeltDrive.y_true", "AdalineSmc.u", "AdalineSmc.w_de"], "AdalineSmc.u"),
    ("piezo-sine", None, 0.4, ["PiezoPair.x1_true", "PiezoPair.F_true", "MadalineSmc.V1", "MadalineSmc.V2",
                               "MadalineSmc.w_F_0", "PositionRef.y", "ForceRef.y"], "MadalineSmc.V1"),
])
def test_closed_loop_in_a_c_process_equals_our_master_bit_for_bit(name, algorithm, stop, outputs, moving, loop_host,
                                                                  fmus, unzip_root, tmp_path):
    exp = replace(get_experiment(name), stop_time=stop)
    if algorithm:
        exp = replace(exp, algorithm=algorithm)
    system = tmp_path / "system.txt"
    write_system(exp, fmus, unzip_root, system, outputs)
    done = run_loop_host(loop_host, system)
    result = our_master(exp, fmus, outputs)
    printed = _assert_bit_identical(done, result, outputs)
    assert len(printed) == round(stop / exp.step) + 1
    assert np.ptp(printed[:, 1 + outputs.index(moving)]) > 0, "the loop should have done something"


def test_c_host_reports_the_call_an_fmu_refuses_with_its_log_message(loop_host, fmus, unzip_root, tmp_path):
    exp = replace(get_experiment("belt-sigmoid").with_parameters({"BeltDrive.c_spec": 0.0}), stop_time=0.01)
    system = tmp_path / "system.txt"
    write_system(exp, fmus, unzip_root, system, ["BeltDrive.y_true"])
    done = run_loop_host(loop_host, system)
    with pytest.raises(CoSimulationError) as caught:
        our_master(exp, fmus, ["BeltDrive.y_true"])
    err = caught.value
    assert (err.component, err.call) == ("BeltDrive", "fmi2ExitInitializationMode")
    assert done.returncode == 1, done.stderr
    assert done.stdout == "", "no row after a failed initialisation"
    assert "host: fmi2ExitInitializationMode of BeltDrive at t = 0 returned status 3" in done.stderr, done.stderr
    assert "c_spec = 0.0 N is out of range" in done.stderr, done.stderr
    for message in err.messages:               # the FMU's own words reach the C logger as our master's
        assert message.split("] ", 1)[1] in done.stderr
    assert not NULL_SEEN.search(done.stderr), done.stderr


def test_c_host_rejects_a_bad_system_file(loop_host, tmp_path):
    for text, needle in (("steps 3\n", "no fmu line"), ("fmu A /nowhere A {x}\nstep 1e-4\nstep x\n", "bad number"),
                         ("fmu A /nowhere A {x}\nconnect A 1 B 2\n", "unknown component 'B'")):
        system = tmp_path / "bad.txt"
        system.write_text(text)
        done = run_loop_host(loop_host, system)
        assert done.returncode == 2 and needle in done.stderr, done.stderr
    assert subprocess.run([str(loop_host)], capture_output=True).returncode == 2


# A fake FMU in C whose logger calls have a NULL category, instance name or message: the host's
# own check that it notices them (our FMUs must never send one).
_FAKE_FMU = r"""
#include <stddef.h>
typedef void (*Logger)(void *, const char *, int, const char *, const char *, ...);
typedef struct { Logger logger; void *a, *f, *s; void *env; } Callbacks;
static const Callbacks *cb;
static double now;
void *fmi2Instantiate(const char *name, int kind, const char *guid, const char *res, const Callbacks *c,
                      int visible, int logging) {
    (void)kind; (void)guid; (void)res; (void)visible; (void)logging;
    cb = c;
    c->logger(c->env, name, 0, NULL, "hello %d from %s", 42, name);
    c->logger(c->env, NULL, 0, "logAll", "no name");
    c->logger(c->env, name, 0, "logAll", NULL);
    return (void *)&now;
}
int fmi2SetupExperiment(void *c, int a, double b, double t0, int d, double e) {
    (void)c; (void)a; (void)b; (void)d; (void)e; now = t0; return 0; }
int fmi2EnterInitializationMode(void *c) { (void)c; return 0; }
int fmi2ExitInitializationMode(void *c) { (void)c; return 0; }
int fmi2Terminate(void *c) { (void)c; return 0; }
void fmi2FreeInstance(void *c) { (void)c; }
int fmi2SetReal(void *c, const unsigned *vr, size_t n, const double *v) { (void)c; (void)vr; (void)n; (void)v; return 0; }
int fmi2GetReal(void *c, const unsigned *vr, size_t n, double *v) {
    (void)c; (void)vr; for (size_t i = 0; i < n; i++) v[i] = now; return 0; }
int fmi2SetInteger(void *c, const unsigned *vr, size_t n, const int *v) { (void)c; (void)vr; (void)n; (void)v; return 0; }
int fmi2SetBoolean(void *c, const unsigned *vr, size_t n, const int *v) { (void)c; (void)vr; (void)n; (void)v; return 0; }
int fmi2SetString(void *c, const unsigned *vr, size_t n, const char *const *v) {
    (void)c; (void)vr; (void)n; (void)v; return 0; }
int fmi2DoStep(void *c, double t, double h, int p) { (void)c; (void)p; now = t + h; return 0; }
"""


def test_c_host_notices_null_category_instance_or_message(loop_host, tmp_path):
    fmu = tmp_path / "fake"
    (fmu / "binaries" / "linux64").mkdir(parents=True)
    (fmu / "resources").mkdir()
    (tmp_path / "fake.c").write_text(_FAKE_FMU)
    subprocess.run([shutil.which("gcc") or "cc", "-shared", "-fPIC", "-O2", "-Wall", "-Werror", "-o",
                    str(fmu / "binaries" / "linux64" / "Fake.so"), str(tmp_path / "fake.c")], check=True)
    system = tmp_path / "system.txt"
    system.write_text(f"fmu Fake {fmu} Fake {{guid}}\nstep 0.25\nsteps 4\noutput Fake 0\n")
    done = subprocess.run([str(loop_host), str(system)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 3, done.stderr
    rows = [[float(x) for x in line.split("\t")] for line in done.stdout.splitlines()]
    assert rows == [[0.25 * k, 0.25 * k] for k in range(5)], "time k h, and the fake's output (its time)"
    for needle in ("NULL category from Fake", "hello 42 from Fake", "NULL instance name from Fake",
                   "NULL message from Fake"):
        assert needle in done.stderr, done.stderr
