"""The checks of the options several commands share: ``--set``, the experiment and ``--controller``,
``--out``, ``--workers``, ``--output-interval``, ``--stop-time``."""

from __future__ import annotations

import contextlib
import errno
import math
import tempfile
from pathlib import Path

from cosim.cli.errors import UsageError

__all__ = ["parse_sets", "experiment_arg", "writable", "holding", "check_workers", "record_every_arg", "check_stop_time"]


def parse_sets(items) -> dict[str, str]:
    """``--set COMPONENT.NAME=VALUE ...`` as ``{COMPONENT.NAME: VALUE text}``; a name given twice is refused."""
    overrides = {}
    for item in items or ():
        name, eq, value = item.partition("=")
        if not eq or "." not in name or not value:
            raise UsageError(f"--set {item!r}: expected COMPONENT.NAME=VALUE, e.g. BeltDrive.m_load=10")
        name = name.strip()
        if name in overrides:
            raise UsageError(f"--set {name} is given twice ({overrides[name]!r} and {value.strip()!r}): "
                             "give each name once")
        overrides[name] = value.strip()
    return overrides


def record_every_arg(args, exp) -> int:
    """The master's ``record_every`` for ``--output-interval`` (a whole multiple of the experiment's step)."""
    if args.output_interval is None:
        return 1
    from cosim.master.budget import record_every_for
    from cosim.master.loop import ConfigurationError
    try:
        return record_every_for(args.output_interval, exp.step)
    except ConfigurationError as exc:
        raise UsageError(str(exc).replace("output interval", "--output-interval", 1)) from None



def experiment_arg(name: str, controller: str | None, step: float | None = None, start_time: float | None = None,
                stop_time: float | None = None):
    """The named experiment (or file), with its controller swapped for ``--controller`` (cosim.studies.swaps)."""
    from cosim.systems.experiments import ExperimentFileError, get_experiment

    try:
        exp = get_experiment(name, step=step, start_time=start_time, stop_time=stop_time)
    except KeyError as exc:
        raise UsageError(exc.args[0]) from None
    except ExperimentFileError as exc:
        raise UsageError(str(exc)) from None
    if controller is None:
        return exp
    from cosim.studies.swaps import apply_controller
    try:
        return apply_controller(exp, controller)
    except (KeyError, ValueError) as exc:
        raise UsageError(f"--controller {controller!r}: {exc.args[0] if exc.args else exc}") from None


def writable(out) -> Path:
    """``out`` if it is a folder that can be made and written there; creates nothing (bad input
    found later leaves no empty folder behind): the probe is a folder made and removed in ``out``
    or in its nearest existing parent."""
    out = Path(out)
    try:
        existing = out
        while not existing.exists() and existing.parent != existing:
            existing = existing.parent
        if not existing.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, f"{str(existing)!r} is not a folder")
        tempfile.TemporaryDirectory(prefix=".cosim-write-test-", dir=existing).cleanup()
    except OSError as exc:
        raise UsageError(f"--out {str(out)!r}: cannot write there ({exc.strerror or exc})") from None
    return out


@contextlib.contextmanager
def holding(out: Path):
    """The lock of a sweep's or a study's output folder (the one of ``cosim run``: ``.DIR.lock``
    beside it); a folder in use by another run, sweep or study is refused in one line."""
    from cosim.runs.folders import OutputError, output_lock

    with contextlib.ExitStack() as held:
        try:
            held.enter_context(output_lock(out, replaceable=False))
        except OutputError as exc:
            raise UsageError(f"--out {exc}") from None
        yield



def check_workers(args) -> None:
    if args.scheduler is None and args.workers < 0:
        raise UsageError(f"--workers {args.workers!r}: give a whole number >= 1, or 0 to run serially "
                         "in this process (no Dask)")



def check_stop_time(stop_time: float | None) -> None:
    """``--stop-time``: None (the experiment's) or a time in seconds > 0."""
    if stop_time is not None and not (math.isfinite(stop_time) and stop_time > 0):
        raise UsageError(f"--stop-time {stop_time!r}: must be > 0 and finite (a time in seconds)")


def sample_clock_arg(args, versions, several: bool = True) -> bool:
    """``--sample-clock``: only with FMI 3.0 (UsageError otherwise; ``several``: the command takes
    ``--fmi 2,3`` too)."""
    if getattr(args, "sample_clock", False) and 3 not in versions:
        raise UsageError("--sample-clock: the sample clock is an FMI 3.0 clock; give --fmi 3"
                         + (" (or --fmi 2,3)" if several else ""))
    return bool(getattr(args, "sample_clock", False))


def fmi_versions_arg(args) -> tuple[int, ...]:
    """``--fmi 2|3|2,3``: the FMI versions to build (UsageError naming what is accepted)."""
    from cosim.fmus.fmi3 import fmi_versions
    try:
        return fmi_versions(args.fmi)
    except ValueError as exc:
        raise UsageError(f"--fmi {exc}") from None
