"""What a sweep (:mod:`cosim.sweeps.cluster`) puts on its Dask workers; imported only where Dask is used.

:class:`ShipFmus` is a worker plugin holding the FMU files as bytes: Dask runs its ``setup``
on every worker that is there when the sweep starts, and on every worker that joins or is
restarted later (a sweep restarts a worker stuck in a run past its ``--timeout``), so each
worker writes the FMUs once, with the function the sweep gives it (a per-process folder).
:func:`execute_shipped` runs one task there, after telling the client (a worker event on
the sweep's topic) that it has started, so the client can time it. The sweep hands both its
functions, so this module imports nothing of cosim.
"""

from __future__ import annotations

from typing import Callable

from distributed import WorkerPlugin, get_worker

__all__ = ["ShipFmus", "execute_shipped"]


class ShipFmus(WorkerPlugin):
    """Writes the FMU files ``{name: (sha256, bytes)}`` on each worker (once per process) with
    ``write(blobs)``."""

    def __init__(self, blobs: dict[str, tuple[str, bytes]], write: Callable[[dict], object]):
        self.blobs = blobs
        self.write = write

    def setup(self, worker) -> None:
        self.write(self.blobs)


def execute_shipped(index: int, task, shipped: str, topic: str | None, execute: Callable):
    """``execute(task, shipped=shipped)`` (the sweep's :func:`cosim.sweeps.tasks.execute_task`) on the FMUs
    :class:`ShipFmus` wrote under ``shipped``.

    With ``topic``, the event ``{"index": index, "worker": address}`` on it says the task started.
    """
    if topic:
        worker = get_worker()
        worker.log_event(topic, {"index": index, "worker": worker.address})
    return execute(task, shipped=shipped)
