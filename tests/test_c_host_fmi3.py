"""A C host written against the FMI 3.0 headers (tests/c_host/fmi3_host.c) on the FMI 3.0 C FMUs of tests/c_fmus3.

The host reads the model identifier and instantiation token from the unzipped FMU, sets start values
and a constant input, steps at a fixed step and prints Float64 variables as CSV. On Lag3 its
numbers must be fmpy's (fmpy.simulate_fmu of the same FMU); a refused call ends it with exit code 1,
the FMU's message and the call's name; a bad command line with exit code 2 and one line.
"""

from __future__ import annotations

import io
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, simulate_fmu

from tests.c_fmus import _cannot_build, compiler, fmi2_headers
from tests.test_c_fmus3 import fmus3  # noqa: F401  (the module fixture that builds the FMUs)

HERE = Path(__file__).resolve().parent


def compile_fmi3_host(source: str, exe: Path) -> Path:
    """``tests/c_host/SOURCE``, written against fmpy's FMI 3.0 headers, compiled into ``exe``."""
    cc = compiler()
    if cc is None:
        _cannot_build(f"no C compiler ($CC, gcc or cc) on PATH: {source} cannot be built")
    done = subprocess.run([cc, "-O2", "-Wall", "-Wextra", "-Werror", f"-I{fmi2_headers()}", "-o", str(exe),
                           str(HERE / "c_host" / source), "-ldl", "-lpthread"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return exe


@pytest.fixture(scope="module")
def fmi3_host(tmp_path_factory):
    return compile_fmi3_host("fmi3_host.c", tmp_path_factory.mktemp("fmi3_host") / "fmi3_host")


@pytest.fixture(scope="module")
def unzipped(fmus3, tmp_path_factory):  # noqa: F811
    root = tmp_path_factory.mktemp("unzipped3")
    return {name: extract(str(path), unzipdir=str(root / name)) for name, path in fmus3.items()}


def run_host(exe, folder, *args):
    return subprocess.run([str(exe), str(folder), *map(str, args)], capture_output=True, text=True, timeout=60)


def test_fmi3_host_runs_lag3_like_fmpy(fmi3_host, fmus3, unzipped):  # noqa: F811
    start = {"k": 0.5, "tau": 0.2, "y0": 3.0, "u": 2.0}
    done = run_host(fmi3_host, unzipped["Lag3"], 0.01, 100, "p:3=0.5", "p:4=0.2", "p:5=3.0", "u:1=2.0", "y:2")
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    rows = np.loadtxt(io.StringIO(done.stdout), delimiter=",", skiprows=1)
    assert done.stdout.splitlines()[0] == "time,vr2" and rows.shape == (101, 2)
    ref = simulate_fmu(str(fmus3["Lag3"]), output_interval=0.01, start_values=start)
    np.testing.assert_allclose(rows[:, 0], ref["time"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[:, 1], ref["y"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[:, 1], 1.0 + 2.0 * np.exp(-rows[:, 0] / 0.2), rtol=0, atol=1e-12)


def test_fmi3_host_stops_where_the_fmu_ends_the_simulation(fmi3_host, unzipped):
    done = run_host(fmi3_host, unzipped["Counter3"], 0.4, 30, "p:4=2.0", "y:0")    # t_end = 2 s; vr 0 is time
    assert done.returncode == 0, done.stderr
    rows = np.loadtxt(io.StringIO(done.stdout), delimiter=",", skiprows=1)
    assert rows.shape == (6, 2) and rows[-1].tolist() == [2.0, 2.0]
    assert done.stderr.splitlines()[-1] == "fmi3_host: the FMU ended the simulation at t = 2 s (terminateSimulation)"


def test_fmi3_host_ends_with_the_fmus_message_when_a_call_is_refused(fmi3_host, unzipped):
    done = run_host(fmi3_host, unzipped["Lag3"], 0.01, 10, "p:4=0", "y:2")
    assert done.returncode == 1 and done.stdout == ""
    assert done.stderr.splitlines() == [
        "[fmi3Error] instance (logStatusError): tau = 0 s is out of range: must be > 0",
        "fmi3_host: fmi3ExitInitializationMode returned fmi3Error (3)"]
    done = run_host(fmi3_host, unzipped["Lag3"], 0.01, 10, "p:2=1.0", "y:2")          # y is an output
    assert done.returncode == 1
    assert done.stderr.splitlines()[-1] == "fmi3_host: fmi3SetFloat64 (start values) returned fmi3Error (3)"
    assert "y (causality output, variability continuous) cannot be set in state instantiated" in done.stderr


@pytest.mark.parametrize("args, message", [
    ((0.01, 10, "p:4=x"), "fmi3_host: spec p:4=x: 'x' is not a number"),
    ((0.01, 10, "y:2=1"), "fmi3_host: bad spec y:2=1: y:VR takes no value"),
    ((0.01, 10, "q:2=1"), "fmi3_host: bad spec q:2=1: kind q is none of p, i, b, s, u, y, c"),
    ((0.0, 10), "fmi3_host: STEP must be a number > 0 (seconds)"),
    ((0.01, "ten"), "fmi3_host: N_STEPS must be a whole number >= 0"),
])
def test_fmi3_host_refuses_a_bad_command_line_in_one_line(fmi3_host, unzipped, args, message):
    done = run_host(fmi3_host, unzipped["Lag3"], *args)
    assert done.returncode == 2 and done.stderr.splitlines()[0] == message


def test_fmi3_host_refuses_a_folder_that_is_no_fmi3_fmu(fmi3_host, tmp_path):
    done = run_host(fmi3_host, tmp_path, 0.01, 10)
    assert done.returncode == 2
    assert done.stderr.splitlines()[0] == (f"fmi3_host: cannot read {tmp_path}/modelDescription.xml: give the folder "
                                           "of an unzipped FMU")
    (tmp_path / "modelDescription.xml").write_text('<fmiModelDescription fmiVersion="2.0" guid="{x}"/>')
    done = run_host(fmi3_host, tmp_path, 0.01, 10)
    assert done.returncode == 2
    assert done.stderr.splitlines()[0] == (f"fmi3_host: {tmp_path}/modelDescription.xml: fmiVersion is not 3.x: "
                                           "this host runs FMI 3.0 FMUs only")
