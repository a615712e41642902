"""In CI a skipped test fails the run (tests/ci_skips.py); elsewhere it stays a skip."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from cosim.fmus.sources import ROOT

SKIPPING = '''
import pytest

def test_needs_a_compiler():
    pytest.skip("no C compiler")

def test_needs_an_extra():
    pytest.importorskip("no_such_extra_module")

@pytest.mark.xfail(reason="known")
def test_known_failure():
    assert False
'''


@pytest.mark.parametrize("ci, summary", [("true", "2 failed, 1 xfailed"), ("", "2 skipped, 1 xfailed")])
def test_a_skip_is_a_failure_in_ci_only(tmp_path, ci, summary):
    (tmp_path / "test_skipping.py").write_text(SKIPPING)
    env = {**os.environ, "CI": ci, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "tests.ci_skips",
                           "--rootdir", str(tmp_path), str(tmp_path / "test_skipping.py")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert summary in done.stdout, done.stdout[-2000:]
    assert (done.returncode == 1) == bool(ci)
    if ci:
        assert "skipped in CI, where every test must run: Skipped: no C compiler" in done.stdout
