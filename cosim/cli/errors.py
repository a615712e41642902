"""The command line's own errors: bad input (:class:`UsageError`) and an optional dependency not installed."""

from __future__ import annotations

__all__ = ["UsageError", "EXTRAS", "missing_extra"]


class UsageError(Exception):
    """Bad command-line input."""


#: top-level module of an optional dependency -> the project's extra that installs it (pyproject.toml)
EXTRAS = {"dask": "sweep", "distributed": "sweep", "optuna": "tune", "tomli_w": "tune",
          "libcosimpy": "interop", "fmu_manipulation_toolbox": "interop"}


def missing_extra(exc: BaseException) -> str | None:
    """The extra to install when ``exc`` is the import of an optional dependency that is not installed."""
    if not isinstance(exc, ModuleNotFoundError) or not exc.name:
        return None
    return EXTRAS.get(exc.name.split(".")[0])
