"""examples/own-system, as a user runs it: the project installed non-editable in a venv of its own,
pytest started in a copy of the example's folder outside the checkout.

The example builds its Python plant (stage_fmu.py:Stage) with the project's tooling from its own
folder, runs the loop and a built-in experiment with the pytest plugin's fixtures and compares the
loop with its reference CSV. A changed reference value fails naming the column and the time; a bad
parameter fails with the FMU's message.
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile

import pytest

from cosim.fmus.sources import ROOT
from tests.clean_venvs import installed_project, run

EXAMPLE = ROOT / "examples" / "own-system"


@pytest.fixture(scope="module")
def python(tmp_path_factory):
    """A venv with the project installed from a copy (not editable) and pytest."""
    return installed_project(ROOT, tmp_path_factory.mktemp("source"), "installed-deps-pytest", ["pytest>=7"])


def pytest_in(python, folder, *args):
    return run(python, ["-m", "pytest", "-q", "-p", "no:cacheprovider", *args], cwd=folder, timeout=900,
               TMPDIR=str(folder.parent))


def test_the_example_project_passes_where_users_run_it(python, tmp_path):
    work = shutil.copytree(EXAMPLE, tmp_path / "own-system", ignore=shutil.ignore_patterns("__pycache__", "fmus"))
    where = run(python, ["-c", "import cosim; print(cosim.__file__)"], cwd=work)
    assert "site-packages" in where.stdout and str(ROOT / "cosim") not in where.stdout, where
    done = pytest_in(python, work)
    assert done.returncode == 0 and "4 passed" in done.stdout, done.stdout[-3000:] + done.stderr[-3000:]

    # cosim build-fmu from the example's folder: a self-contained FMU that fmpy validates
    built = run(python, ["-m", "cosim.cli", "build-fmu", "stage_fmu.py:Stage", "--out", "fmus"], cwd=work)
    assert built.returncode == 0, built.stderr
    fmu = work / "fmus" / "Stage.fmu"
    check = run(python, ["-c", f"from fmpy.validation import validate_fmu; print(validate_fmu({str(fmu)!r}))"],
                cwd=work)
    assert check.stdout.strip() == "[]", check.stdout + check.stderr
    with zipfile.ZipFile(fmu) as z:
        md = z.read("modelDescription.xml").decode()
        bundled = [n for n in z.namelist() if n.endswith("/stage_fmu.py")]
    assert 'unit="N/A"' in md and 'description="moving mass"' in md and len(bundled) == 1

    # one changed value of the reference: the failure names the column and the time
    reference = work / "tests" / "reference" / "loop.csv"
    lines = reference.read_text().splitlines()
    t, y, u = lines[100].split(",")
    lines[100] = f"{t},{float(y) * 1.001!r},{u}"
    reference.write_text("\n".join(lines) + "\n")
    broken = pytest_in(python, work, "-k", "reference")
    assert broken.returncode == 1, broken.stdout[-3000:]
    assert f"Stage.y_true: first out of tolerance at t = {float(t):.9g} s" in broken.stdout, broken.stdout[-3000:]


def test_a_bad_parameter_fails_the_users_test_with_the_fmu_message(python, tmp_path):
    work = shutil.copytree(EXAMPLE, tmp_path / "own-system", ignore=shutil.ignore_patterns("__pycache__", "fmus"))
    (work / "tests" / "test_bad.py").write_text(
        "from pathlib import Path\n"
        "from cosim.testing import assert_metric\n\n"
        "def test_bad(cosim_run):\n"
        "    run = cosim_run(Path(__file__).parent.parent / 'own-system.toml', {'Stage.m': -1.0})\n"
        "    assert_metric(run, 'e_rms', lt=1.0)\n")
    done = pytest_in(python, work, "tests/test_bad.py")
    assert done.returncode == 1, done.stdout[-3000:]
    # refused by the FMU at initialisation (RunFailed) or by the master's range check before it
    # (ConfigurationError): either way the test fails, with the value and the range named
    assert ("RunFailed" in done.stdout or "ConfigurationError" in done.stdout) and "m = -1" in done.stdout, \
        done.stdout[-3000:]


def test_the_example_is_tracked_by_git():
    listed = subprocess.run(["git", "ls-files", "examples/own-system"], cwd=ROOT, capture_output=True, text=True)
    assert {"examples/own-system/pyproject.toml", "examples/own-system/stage_fmu.py",
            "examples/own-system/own-system.toml", "examples/own-system/tests/test_loop.py",
            "examples/own-system/tests/reference/loop.csv"} <= set(listed.stdout.split())
