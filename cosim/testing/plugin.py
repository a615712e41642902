"""pytest plugin of cosim, installed with the package (entry point ``pytest11``: ``cosim``).

Fixtures:

- ``cosim_fmus``: a folder, one per test session, into which the project's FMUs are built the
  first time a run needs them (``--cosim-fmus DIR`` to use a folder of one's own instead).
- ``cosim_run``: ``cosim_run(experiment, overrides=None, **options)`` runs an experiment (a
  built-in name, a TOML or SSP path, an :class:`cosim.systems.experiments.Experiment`) with
  :func:`cosim.run_experiment <cosim.runs.runner.run_experiment>` on those FMUs, once per session
  for the same arguments; a run that fails raises :class:`cosim.RunFailed
  <cosim.runs.run.RunFailed>` with the FMU's messages, so a test cannot pass on it.
- ``cosim_reference``: ``cosim_reference(actual, path, columns=None, rtol=..., atol=...,
  every=None)`` asserts that a result matches the reference CSV at ``path``
  (:func:`cosim.testing.assert_results_close`); with ``--cosim-update-references`` it writes
  ``path`` from the result instead (every ``every`` seconds, e.g. 1e-3, to keep it small) and
  the test is reported as skipped ("reference rewritten") so the rewrite is never taken for a pass.

:mod:`cosim.testing` is registered for pytest's assertion rewriting.
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.register_assert_rewrite("cosim.testing")


def pytest_addoption(parser) -> None:
    group = parser.getgroup("cosim", "co-simulation results (cosim)")
    group.addoption("--cosim-update-references", action="store_true", default=False,
                    help="write the reference CSVs that cosim_reference compares against, from this run's results")
    group.addoption("--cosim-fmus", default=None, metavar="DIR",
                    help="folder of the project's FMUs for cosim_run (default: a temporary folder per session)")


@pytest.fixture(scope="session")
def cosim_fmus(request, tmp_path_factory) -> Path:
    """The folder of the project's FMUs for this session (built there when a run first needs them)."""
    given = request.config.getoption("cosim_fmus")
    if given:
        folder = Path(given).expanduser().resolve()
        folder.mkdir(parents=True, exist_ok=True)
        return folder
    return tmp_path_factory.mktemp("cosim-fmus")


def _key(experiment, overrides, options) -> tuple:
    exp = repr(experiment) if not isinstance(experiment, (str, Path)) else str(Path(experiment).resolve()) \
        if str(experiment).endswith((".toml", ".ssp", ".fmu")) else str(experiment)
    return exp, tuple(sorted((overrides or {}).items())), tuple(sorted((k, repr(v)) for k, v in options.items()))


@pytest.fixture(scope="session")
def cosim_run(cosim_fmus):
    """``run(experiment, overrides=None, **options)`` -> :class:`cosim.Run <cosim.runs.run.Run>`,
    cached per arguments."""
    from cosim.runs.runner import RunFailed, run_experiment
    cache: dict[tuple, object] = {}

    def run(experiment, overrides=None, **options):
        key = _key(experiment, overrides, options)
        if key not in cache:
            try:
                cache[key] = run_experiment(experiment, overrides, **{"fmu_dir": cosim_fmus, **options})
            except RunFailed as exc:
                cache[key] = exc
        found = cache[key]
        if isinstance(found, RunFailed):
            raise found
        return found
    return run


@pytest.fixture
def cosim_reference(request):
    """``check(actual, path, columns=None, rtol=1e-9, atol=0.0, every=None)``: compare with the reference
    CSV at ``path``, or (``--cosim-update-references``) rewrite it."""
    from cosim.testing.assertions import assert_results_close, decimate, load_result

    update = request.config.getoption("cosim_update_references")

    def check(actual, path, columns=None, *, rtol: float = 1e-9, atol: float = 0.0, every: float | None = None):
        path = Path(path)
        if update:
            result = load_result(actual)
            if columns is not None:
                result = result.select(columns)
            if every is not None:
                result = decimate(result, every)
            path.parent.mkdir(parents=True, exist_ok=True)
            result.to_csv(path)
            pytest.skip(f"reference rewritten: {path} ({len(result)} rows)")
        if not path.is_file():
            raise AssertionError(f"no reference {path}: run pytest with --cosim-update-references to write it")
        return assert_results_close(actual, path, columns, rtol=rtol, atol=atol)
    return check
