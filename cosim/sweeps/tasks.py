"""One run of a sweep: the task a worker is given, what it sends back, and running it.

:func:`execute_task` runs a :class:`Task` (an experiment at one point) here, on a worker or in
this process, and never raises for a failed run: a failed run (an FMU that refuses a value, a
carriage that leaves its stroke, a bad name) is a :class:`TaskResult` with ``status = failed`` and
its error. With a ``timeout`` a run still going after that many seconds of wall time stops between
two steps, ``status = timeout`` (:class:`RunTimedOut`). With a ``folder`` the worker writes the
run's folder, as ``cosim run`` does, so the client holds no run's rows.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace
from typing import Any

from cosim.master.loop import CoSimulationError
from cosim.sweeps.shipping import materialise, shipped_folder, shipped_name
from cosim.systems.experiments import Experiment

__all__ = ["Task", "TaskResult", "RunTimedOut", "execute_task", "with_stop_time"]


@dataclass(frozen=True)
class Task:
    """One run: an experiment (already with its controller), overrides, and what to bring back.

    ``columns`` names result columns to return, decimated to every ``keep_every``-th
    recorded row (default: none, metrics only). ``timeout`` [s of wall time] stops a run
    that takes longer: its status is then ``timeout``. With ``folder``, the worker writes the
    run's folder there (:func:`cosim.runs.runner.write_outputs`: result.csv, its metadata and
    metrics.json), finished, failed or stopped.
    """

    key: Any
    experiment: Experiment
    overrides: dict = field(default_factory=dict)
    stop_time: float | None = None
    record_every: int = 1
    columns: tuple[str, ...] = ()
    keep_every: int = 1
    timeout: float | None = None
    folder: str | None = None


@dataclass
class TaskResult:
    """What a worker sends back: status (ok, failed, timeout), error, metrics, wall time, optional columns;
    with :attr:`Task.folder`, the run's folder as written (``folder``) or why it was not (``folder_error``)."""

    key: Any
    status: str
    error: str | None
    metrics: dict
    wall_s: float
    series: dict | None = None
    folder: str | None = None
    folder_error: str | None = None


class RunTimedOut(CoSimulationError):
    """A run passed its wall-clock limit (``Task.timeout``); raised between steps, it keeps the rows so far."""

    def __init__(self, seconds: float, t: float, stop: float):
        RuntimeError.__init__(self, f"timed out: still at t = {t:.6g} s of {stop:g} s after {seconds:g} s "
                                    "of wall time (--timeout)")
        self.component, self.call, self.time, self.status = None, "run", t, "timeout"
        self.messages, self.result = [], None


class _Deadline:
    """A master progress callback that stops the run once ``seconds`` of wall time have passed."""

    def __init__(self, seconds: float):
        self.seconds = seconds
        self.end = time.monotonic() + seconds
        self.fired = False

    def __call__(self, t: float, stop: float) -> None:
        if t < stop and time.monotonic() > self.end:
            self.fired = True
            raise RunTimedOut(self.seconds, t, stop)


def execute_task(task: Task, blobs: dict[str, tuple[str, bytes]] | None = None,
                 fmu_dir: str | os.PathLike | None = None, shipped: str | None = None) -> TaskResult:
    """Run one task here (on a worker, or in this process); never raises for a failed run.

    With ``blobs`` the FMUs are the shipped bytes, used as they are (a worker may have no
    sources to rebuild from); with ``shipped``, the ones already written under that key
    (:class:`cosim.sweeps.worker.ShipFmus`); else they come from ``fmu_dir`` (built when stale).
    """
    t0 = time.perf_counter()
    run = None
    try:
        if blobs is not None or shipped is not None:
            folder = shipped_folder(shipped) if shipped is not None else materialise(blobs)
            paths = {f: folder / shipped_name(f) for f in set(task.experiment.fmus.values())}
            missing = sorted(f for f, p in paths.items() if not p.is_file())
            if missing:
                raise FileNotFoundError(f"FMUs not shipped to the worker: {', '.join(missing)}")
        else:
            from cosim.fmus.build import resolve_fmus
            from cosim.fmus.sources import DEFAULT_OUT
            paths = resolve_fmus(sorted(set(task.experiment.fmus.values())), fmu_dir or DEFAULT_OUT)
        deadline = _Deadline(task.timeout) if task.timeout is not None else None
        run = _run(task, paths, deadline)
        series = None
        if task.columns and len(run.result):
            k = max(1, int(task.keep_every))
            series = {"time": run.result.time[::k].copy()}
            for c in task.columns:
                if c in run.result:
                    series[c] = run.result[c][::k].copy()
        status = "ok" if run.error is None else "timeout" if deadline is not None and deadline.fired else "failed"
        res = TaskResult(task.key, status, run.error, dict(run.metrics), time.perf_counter() - t0, series)
    except Exception as exc:                                   # a bad name, a bad value, anything
        res = TaskResult(task.key, "failed", f"{type(exc).__name__}: {exc}", {}, time.perf_counter() - t0)
    if task.folder is not None:
        res.folder, res.folder_error = _keep_folder(task, run, res)
    return res


def _keep_folder(task: Task, run, res: TaskResult) -> tuple[str | None, str | None]:
    """Write the run's folder :attr:`Task.folder` here, on the worker (so the client holds no run's
    rows), holding its lock as ``cosim run`` does; a run that failed before its first step gets one
    too, with no rows and its status. Returns (folder, None) or (None, why not)."""
    from cosim.master.result import Result
    from cosim.runs.runner import Run, output_lock, write_outputs

    if run is None:                                            # refused before it ran: its status, no rows
        exp = with_stop_time(task.experiment, task.stop_time)
        run = Run(exp, Result([], [], [], status=f"failed: {res.error}"), {}, res.error)
    try:
        with output_lock(task.folder):
            write_outputs(run, task.folder)
    except Exception as exc:                                   # a full disk, a folder in use: the row is kept
        return None, f"{type(exc).__name__}: {exc}"
    return task.folder, None


def _run(task: Task, paths: dict, deadline: _Deadline | None = None):
    """:func:`cosim.runs.runner.run_on` for a task (no build step); ``deadline`` stops it between steps."""
    from cosim.runs.runner import run_on

    exp = with_stop_time(task.experiment.with_parameters(task.overrides), task.stop_time)
    return run_on(exp, paths, record_every=task.record_every, progress=deadline)


def with_stop_time(experiment: Experiment, stop_time: float | None) -> Experiment:
    """``experiment`` with ``stop_time`` [s] (as it is when None)."""
    return experiment if stop_time is None else replace(experiment, stop_time=stop_time)
