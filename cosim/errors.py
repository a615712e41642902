"""The error types every layer of cosim raises, and how a message shows a bad value.

Below every other module of the package (it imports none of them), so the master, the
experiment files, the archive checks and the caches share one :class:`ConfigurationError`.
The types are also importable where they were first defined (``cosim.master.loop.ConfigurationError``,
``cosim.systems.experiments.ExperimentFileError``).
"""

from __future__ import annotations

__all__ = ["ConfigurationError", "ExperimentFileError", "shown"]


class ConfigurationError(ValueError):
    """A system that cannot run: unknown names, bad values, bad time grid. Raised before the run."""


class ExperimentFileError(ValueError):
    """An experiment file that cannot be read or does not follow the schema (docs/reference/experiment-files.md)."""


def shown(value, limit: int = 200) -> str:
    """``repr(value)``, cut to about ``limit`` characters (a 400-digit number, a 10,000-character name)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit - 20]}...{text[-10:]} ({len(text)} characters)"
