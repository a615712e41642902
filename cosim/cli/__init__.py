"""``cosim``, the command line: build the FMUs, list, run, sweep and study the experiments.

:mod:`~cosim.cli.entry` parses (:mod:`~cosim.cli.parser`: every command's options), runs the command and
turns errors into one line (:mod:`~cosim.cli.errors`); the commands are in :mod:`~cosim.cli.run_command`
(``run``), :mod:`~cosim.cli.sweep_commands` (``sweep``, ``tune``, ``study``) and
:mod:`~cosim.cli.other_commands` (the rest), the checks of options they share in :mod:`~cosim.cli.options`.
``python -m cosim.cli`` runs it.
"""

from cosim.cli.entry import main  # noqa: F401

__all__ = ["main"]
