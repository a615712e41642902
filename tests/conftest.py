"""Shared fixtures: the FMUs, built once per session from the current sources.

In CI (``CI=true``) a skipped test is a failure (tests/ci_skips.py).
"""

from __future__ import annotations

import pytest

import cosim.master.loop  # noqa: F401  (ends the test process without the FMU libraries' exit finalisers)
from cosim.fmus.build import ensure_built
from cosim.fmus.sources import FMU_SOURCES, ROOT

pytest_plugins = ["tests.ci_skips"]


def _available():
    return [n for n, s in FMU_SOURCES.items() if (ROOT / s.script).is_file()]


@pytest.fixture(scope="session")
def fmus():
    """Paths of every FMU whose source exists, rebuilt when stale."""
    return ensure_built(_available())
