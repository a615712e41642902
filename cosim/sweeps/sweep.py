"""Parameter sweeps on Dask (dask.distributed): many runs of an experiment in parallel.

:func:`sweep` runs an experiment at every point of a sweep and gives one row per point. The
points and their checks are in :mod:`cosim.sweeps.points`; one run, what a worker is given and
sends back, in :mod:`cosim.sweeps.tasks`; the FMUs the workers get, in
:mod:`cosim.sweeps.shipping`; running the runs on a Dask cluster (timeouts, restarted workers, the
``--scheduler`` check), in :mod:`cosim.sweeps.cluster`; the table and the folder a sweep writes,
in :mod:`cosim.sweeps.outputs`.
"""

from __future__ import annotations

import math
import os
from typing import Callable, Sequence

from cosim.sweeps.cluster import run_tasks
from cosim.sweeps.outputs import RowWriter, run_folder_name, sweep_rows
from cosim.sweeps.points import SweepError, check_fixed
from cosim.sweeps.tasks import Task, TaskResult
from cosim.systems.experiments import Experiment

__all__ = ["sweep"]


def sweep(experiment: Experiment | str | os.PathLike, points: Sequence[dict], *, fixed: dict | None = None,
          stop_time: float | None = None, workers: int = 2, scheduler: str | None = None,
          fmu_dir=None, progress=True, timeout: float | None = None, record_every: int = 1,
          stream: str | os.PathLike | None = None, connect_timeout: float | None = None,
          keep: str | os.PathLike | None = None,
          on_result: Callable[[int, TaskResult], None] | None = None) -> list[dict]:
    """Run ``experiment`` at every point (``fixed`` overrides at all of them); one row per point.

    ``timeout`` [s] limits each run (a row with status ``timeout``, the sweep goes on);
    ``record_every`` decimates each run's recording. With ``stream``, each row is written to
    that CSV file as its run finishes (finishing order), so an interrupted sweep keeps them.
    With ``keep`` (a folder), each run's folder is written by its worker as ``keep/NNNN``
    (:func:`~cosim.sweeps.outputs.run_folder_name`, NNNN the row's ``run``; no figures: ``cosim run
    --plot`` of the point draws them); the workers must see that folder (a LocalCluster does; a
    remote one needs a shared file system). ``on_result(index, result)`` is called as each run
    finishes. ``experiment`` is an :class:`~cosim.systems.experiments.Experiment`, a built-in name
    or an experiment file.
    """
    if isinstance(experiment, (str, os.PathLike)):
        from cosim.systems.experiments import get_experiment
        experiment = get_experiment(experiment)
    if timeout is not None and not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
        raise SweepError(f"--timeout {timeout!r}: must be a number of seconds > 0")
    fixed = dict(fixed or {})
    check_fixed(fixed, points)
    folders = [None] * len(points) if keep is None else \
        [os.path.join(os.path.abspath(keep), run_folder_name(i, len(points))) for i in range(len(points))]
    tasks = [Task(i, experiment, {**fixed, **p}, stop_time, record_every=record_every, timeout=timeout,
                  folder=folders[i]) for i, p in enumerate(points)]
    writer = None
    if stream is not None:
        axes = list(dict.fromkeys(k for p in points for k in p))
        writer = RowWriter(stream, ["run", *axes, "status", "error", "wall_s"])

    def delivered(i: int, r: TaskResult) -> None:
        if writer is not None:
            writer.add(sweep_rows([points[i]], [r], first=i)[0])
        if on_result is not None:
            on_result(i, r)

    results = run_tasks(tasks, workers=workers, scheduler=scheduler, fmu_dir=fmu_dir, progress=progress,
                        on_result=delivered, connect_timeout=connect_timeout)
    return sweep_rows(points, results)
