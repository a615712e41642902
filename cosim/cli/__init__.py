"""``cosim``, the command line: build the FMUs, list, run, sweep and study the experiments.

The parser and the commands are in :mod:`cosim.cli.sweep_commands`; ``python -m cosim.cli`` runs it.
"""

from cosim.cli.sweep_commands import main  # noqa: F401

__all__ = ["main"]
