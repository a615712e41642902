"""One FMU alone in a C host that reads every Real variable with its own fmi2GetReal call.

tests/c_host/pervar_host.c reads each Real variable of BeltDrive (every causality, as the FMU
Compliance Checker does) with one call after every step, in a C process with only ``cosim
host-env``'s environment. Its values must equal what our master records for the same run, bit
for bit. The time of 30,000 such steps is in benchmarks/bench.py.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.systems.experiments import get_experiment
from tests.test_c_host_loop import _bare_env, our_master, write_system

HERE = Path(__file__).resolve().parent
SUMMARY = re.compile(r"pervar: (\d+) steps x (\d+) Real variables, one fmi2GetReal each: "
                     r"median ([0-9.]+) s \[([0-9.]+), ([0-9.]+)\]")
CONSTANT_INPUT = 0.1        # the value timing_host.c gives an FMU's inputs when it runs alone


def compile_host(source: str, exe: Path) -> Path:
    """``tests/c_host/SOURCE`` compiled with -O2 -Wall -Werror into ``exe``."""
    gcc = shutil.which("gcc") or shutil.which("cc")
    assert gcc, "these tests need a C compiler (gcc) on PATH"
    done = subprocess.run([gcc, "-O2", "-Wall", "-Werror", "-o", str(exe), str(HERE / "c_host" / source), "-ldl",
                           "-lpthread"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return exe


def alone(exp, comp: str, fmus, stop_time: float, value: float = CONSTANT_INPUT):
    """``exp`` reduced to its component ``comp``: its own parameters, each Real input held at ``value``."""
    md = read_model_description(str(fmus[exp.fmus[comp]]))
    inputs = {f"{comp}.{v.name}": value for v in md.modelVariables if v.causality == "input" and v.type == "Real"}
    own = {k: v for k, v in exp.parameters.items() if k.split(".", 1)[0] == comp}
    return replace(exp, fmus={comp: exp.fmus[comp]}, connections=(), parameters={**own, **inputs}, order=(comp,),
                   stop_time=stop_time)


def real_variables(path, comp: str) -> list[str]:
    """Every Real variable of the FMU, all causalities, in the model description's order."""
    return [f"{comp}.{v.name}" for v in read_model_description(str(path)).modelVariables if v.type == "Real"]


def run_pervar(exe: Path, system: Path, runs: int, rows: bool, env: dict | None = None):
    """(summary match: steps, variables, median, min, max seconds; rows as an array or None) of one
    pervar_host process; ``env`` is added to its environment."""
    done = subprocess.run([str(exe), str(system), str(runs), *(["print"] if rows else [])],
                          env={**_bare_env(), **(env or {})},
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, (done.stdout[-2000:], done.stderr[-3000:])
    lines = done.stdout.splitlines()
    summary = SUMMARY.match(lines[-1])
    assert summary, lines[-1]
    table = np.array([[float(x) for x in line.split("\t")] for line in lines[:-1]]) if rows else None
    return summary, table


@pytest.fixture(scope="module")
def pervar_host(tmp_path_factory):
    return compile_host("pervar_host.c", tmp_path_factory.mktemp("pervar_host") / "pervar_host")


def test_every_real_variable_read_one_call_each_equals_our_master(pervar_host, fmus, tmp_path):
    exp = alone(get_experiment("belt-sigmoid"), "BeltDrive", fmus, stop_time=0.03, value=0.25)
    names = real_variables(fmus["BeltDrive"], "BeltDrive")
    md = read_model_description(str(fmus["BeltDrive"]))
    assert {v.causality for v in md.modelVariables if v.type == "Real"} >= {"parameter", "input", "output"}
    system = tmp_path / "system.txt"
    write_system(exp, fmus, tmp_path / "fmus", system, names)
    summary, printed = run_pervar(pervar_host, system, 2, rows=True)
    n = round(exp.stop_time / exp.step)
    assert (int(summary.group(1)), int(summary.group(2))) == (n, len(names))
    assert printed.shape == (n + 1, 1 + len(names)), "a row per step, a column per Real variable"
    result = our_master(exp, fmus, names)
    np.testing.assert_array_equal(printed[:, 0], result.time)
    for j, name in enumerate(names):
        differ = np.flatnonzero(printed[:, 1 + j] != result[name])
        assert not len(differ), f"{name} differs from row {differ[0]}: C {printed[differ[0], 1 + j]!r}, " \
                                f"ours {result[name][differ[0]]!r}"
    assert printed[-1, 1 + names.index("BeltDrive.i_ref")] == 0.25
    assert np.ptp(printed[:, 1 + names.index("BeltDrive.y_true")]) > 0, "the carriage should have moved"


def test_a_host_that_reads_the_wrong_variables_is_caught(pervar_host, fmus, tmp_path):
    """The comparison above sees a shifted read: columns of other variables do not pass for these."""
    exp = alone(get_experiment("belt-sigmoid"), "BeltDrive", fmus, stop_time=0.01, value=0.25)
    names = real_variables(fmus["BeltDrive"], "BeltDrive")
    system = tmp_path / "system.txt"
    lines = write_system(exp, fmus, tmp_path / "fmus", system, names)
    outputs = [line for line in lines if line.startswith("output ")]
    rotated = [line for line in lines if not line.startswith("output ")] + outputs[1:] + outputs[:1]
    system.write_text("\n".join(rotated) + "\n")
    _, printed = run_pervar(pervar_host, system, 1, rows=True)
    result = our_master(exp, fmus, names)
    assert any(np.any(printed[:, 1 + j] != result[name]) for j, name in enumerate(names))


def test_pervar_host_refuses_a_loop_and_bad_usage(pervar_host, fmus, tmp_path):
    system = tmp_path / "loop.txt"
    write_system(replace(get_experiment("belt-sigmoid"), stop_time=0.001), fmus, tmp_path / "fmus", system,
                 ["BeltDrive.y"])
    done = subprocess.run([str(pervar_host), str(system), "1"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "one fmu line only" in done.stderr, done.stderr
    assert subprocess.run([str(pervar_host)], capture_output=True).returncode == 2
