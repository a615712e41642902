"""Running a sweep's tasks on Dask (dask.distributed): a LocalCluster, or the cluster of a scheduler.

:func:`run_tasks` runs a batch of :class:`cosim.sweeps.tasks.Task` and gives their results in
the tasks' order; :func:`task_pool` sets a cluster up once, ships the FMUs to its workers
(:mod:`cosim.sweeps.shipping`) and runs batch after batch there. The cosim package itself must
be importable on the workers (it is on a LocalCluster).

A run still going :func:`hard_timeout` after its start (stuck inside a single FMU call, so it
never got to stop between two steps at its ``--timeout``) is given up by the client, status
``timeout``, and its worker restarted; runs left waiting in a cluster that has had no worker for
:data:`NO_WORKERS_GRACE` s are given up as failed. ``--scheduler ADDRESS`` is checked first
(:func:`check_scheduler`): within :data:`CONNECT_TIMEOUT` s something must answer there, and as
a Dask scheduler.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
import uuid
from typing import Any, Callable, Iterable, Sequence

from cosim.leftovers import owned_tempdir, remove_dead_tempdirs, remove_owned
from cosim.sweeps.points import SweepError
from cosim.sweeps.shipping import fmu_blobs, materialise, ship_key
from cosim.sweeps.tasks import Task, TaskResult, execute_task

__all__ = ["run_tasks", "task_pool", "SchedulerError", "check_scheduler", "CONNECT_TIMEOUT", "hard_timeout",
           "NO_WORKERS_GRACE", "local_cluster_options"]


class _Bar:
    """A text progress bar on stderr: runs done, failed, elapsed."""

    def __init__(self, total: int, stream=sys.stderr, width: int = 30):
        self.total, self.stream, self.width = total, stream, width
        self.done = self.failed = 0
        self.t0 = time.perf_counter()
        self.tty = getattr(stream, "isatty", lambda: False)()

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += bool(failed)
        frac = self.done / self.total if self.total else 1.0
        filled = int(frac * self.width)
        end = "\r" if self.tty and self.done < self.total else "\n"
        if not self.tty and self.done < self.total and self.done % max(1, self.total // 10):
            return
        self.stream.write(f"[{'#' * filled}{'-' * (self.width - filled)}] {self.done}/{self.total} runs, "
                          f"{self.failed} failed, {time.perf_counter() - self.t0:.1f} s{end}")
        self.stream.flush()


#: seconds to wait for a Dask scheduler to answer (and to have a worker)
CONNECT_TIMEOUT = 10.0


class SchedulerError(SweepError):
    """``--scheduler`` names no Dask scheduler that answers (raised before anything runs)."""


def hard_timeout(timeout: float) -> float:
    """Seconds after its start when the client gives up on a run that has not returned.

    The run itself stops at ``timeout`` between two steps; this is for a run stuck in one
    FMU call (``BeltDrive.substeps=1e9``): its worker is restarted.
    """
    return timeout + 5.0 + 0.1 * timeout


def check_scheduler(address: str, timeout: float | None = None) -> None:
    """SchedulerError unless a Dask scheduler answers at ``address`` within ``timeout`` seconds.

    ``distributed.Client(address, timeout=...)`` bounds the TCP connection only: a server
    that accepts and never answers held it for ever, and one that answers something else
    (HTTP) made it read the answer's first 8 bytes as a frame length ("Unable to allocate
    3.01 EiB"). Here the whole exchange (connect, handshake, the ``identity`` call) has one
    deadline, and the answer must come from a scheduler.
    """
    import asyncio
    import threading

    from distributed.comm import connect

    timeout = CONNECT_TIMEOUT if timeout is None else timeout

    async def identity():
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    box: dict[str, Any] = {}

    def ask():
        try:
            box["reply"] = asyncio.run(asyncio.wait_for(identity(), timeout))
        except BaseException as exc:                    # anything at all: the answer is judged below
            box["error"] = exc

    thread = threading.Thread(target=ask, name="cosim-scheduler-check", daemon=True)
    thread.start()
    thread.join(timeout + 5.0)                          # wait_for ends it; this only guards against a hang
    error, reply = box.get("error"), box.get("reply")
    if isinstance(error, ValueError):                   # not an address distributed can parse
        raise SchedulerError(f"--scheduler {address!r} is not an address such as tcp://HOST:8786 ({error})")
    if thread.is_alive() or isinstance(error, (asyncio.TimeoutError, TimeoutError)):
        raise SchedulerError(f"no Dask scheduler answered at {address} within {timeout:g} s"
                             f"{_silence(address)}")
    if isinstance(error, OSError) and "Timed out" in str(error):   # distributed's own connect timeout
        raise SchedulerError(f"no Dask scheduler answered at {address} within {timeout:g} s{_silence(address)}")
    if error is not None or not isinstance(reply, dict):
        raise SchedulerError(f"not a Dask scheduler at {address}: it does not answer in Dask's protocol")
    if reply.get("type") != "Scheduler":
        raise SchedulerError(f"not a Dask scheduler at {address}: it is a Dask {reply.get('type', 'server')}"
                             + (f"; its scheduler is {reply['scheduler']}" if reply.get("scheduler") else ""))


def _silence(address: str) -> str:
    """Why a TCP address did not answer: nothing listens there, or it accepts and stays silent."""
    import socket

    try:
        from distributed.comm.addressing import parse_address, parse_host_port
        scheme, loc = parse_address(address)
        if scheme != "tcp":
            return ""
        host, port = parse_host_port(loc)
        socket.create_connection((host, port), timeout=1.0).close()
    except ConnectionRefusedError:
        return " (connection refused: nothing listens there)"
    except Exception:
        return ""
    return " (it accepts connections but does not answer)"


def run_tasks(tasks: Sequence[Task], *, workers: int = 2, scheduler: str | None = None,
              fmu_dir=None, progress: bool | Callable[[int, int], None] = True,
              on_result: Callable[[int, TaskResult], None] | None = None,
              connect_timeout: float | None = None) -> list[TaskResult]:
    """Run the tasks on Dask; results in the order of ``tasks``.

    Parameters
    ----------
    tasks : sequence of Task
    workers : int
        Worker processes of the LocalCluster (one thread each); 0 runs the tasks one after
        the other in this process, without Dask. Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``) instead of a LocalCluster;
        :class:`SchedulerError` if none answers there within ``connect_timeout`` seconds
        (default :data:`CONNECT_TIMEOUT`), or it has no worker by then.
    fmu_dir : path, optional
        Where the FMUs are built (default ``fmus/``).
    progress : bool or callable
        A progress bar on stderr, or ``progress(done, total)``.
    on_result : callable, optional
        ``on_result(index, result)`` as each task finishes (in finishing order).

    Notes
    -----
    A task with a ``timeout`` stops between two steps when its time is up (status
    ``timeout``, its partial metrics); on Dask, one still running :func:`hard_timeout`
    seconds after it started (stuck in one FMU call) is given up, status ``timeout``, and its
    worker is restarted (a worker without a nanny cannot be: it stays busy).
    """
    if scheduler is None and (isinstance(workers, bool) or int(workers) != workers or workers < 0):
        raise SweepError(f"--workers {workers!r}: must be a whole number >= 0")
    if not tasks:
        return []
    bar = _Bar(len(tasks)) if progress is True else None
    results: list[TaskResult | None] = [None] * len(tasks)
    count = [0]

    def deliver(i: int, res: TaskResult) -> None:
        results[i] = res
        count[0] += 1
        if bar is not None:
            bar.update(res.status != "ok")
        elif callable(progress):
            progress(count[0], len(tasks))
        if on_result is not None:
            on_result(i, res)

    with task_pool({f for t in tasks for f in t.experiment.fmus.values()}, workers=workers, scheduler=scheduler,
                   fmu_dir=fmu_dir, connect_timeout=connect_timeout) as run:
        run(tasks, deliver)
    return results  # type: ignore[return-value]


@contextlib.contextmanager
def task_pool(fmus: Iterable[str], *, workers: int = 2, scheduler: str | None = None, fmu_dir=None,
              connect_timeout: float | None = None):
    """A place to run batches of tasks one after the other: yields ``run(tasks, deliver)``.

    ``run`` runs the tasks (their experiments' FMUs among ``fmus``) and calls ``deliver(index,
    result)`` as each finishes, in finishing order, and returns when all have. With ``workers``
    0 the tasks run one after the other in this process; else on one Dask cluster (a
    LocalCluster of ``workers`` processes, or the one at ``scheduler``) set up once, with the
    FMUs shipped to its workers once, for every batch. :func:`run_tasks` is one batch.
    """
    if scheduler is None and workers == 0:                 # serial, in this process (no Dask)
        def serial(tasks: Sequence[Task], deliver) -> None:
            for i, task in enumerate(tasks):
                deliver(i, execute_task(task, fmu_dir=fmu_dir))
        yield serial
        return
    if connect_timeout is None:
        connect_timeout = CONNECT_TIMEOUT
    if scheduler is not None:
        check_scheduler(scheduler, connect_timeout)
    from distributed import Client, LocalCluster

    from cosim.sweeps.worker import ShipFmus

    blobs = fmu_blobs(fmus, fmu_dir)
    cluster = None
    scratch = None
    if scheduler is None:
        # the workers' temporary files (their FMU copies, Dask's scratch space) in one folder of ours,
        # removed with the cluster
        remove_dead_tempdirs("cosim_sweep_")              # what killed sweeps left
        scratch = owned_tempdir("cosim_sweep_")
        import dask
        with dask.config.set({"temporary-directory": scratch}):
            cluster = LocalCluster(**local_cluster_options(int(workers), scratch))
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout=f"{connect_timeout}s")
    token = uuid.uuid4().hex[:12]
    plugin = f"cosim-fmus-{token}"
    try:
        if scheduler is not None:
            try:
                client.wait_for_workers(1, timeout=connect_timeout)
            except TimeoutError:
                raise SchedulerError(f"the Dask scheduler at {scheduler} has no workers (none within "
                                     f"{connect_timeout:g} s)") from None
        client.register_plugin(ShipFmus(blobs, materialise), name=plugin)   # on every worker, restarted ones too
        yield lambda tasks, deliver: _gather(client, tasks, ship_key(blobs), token, deliver)
    finally:
        try:
            client.unregister_worker_plugin(plugin)
        except Exception:
            pass
        client.close()
        if cluster is not None:
            cluster.close()
        if scratch is not None:
            remove_owned(scratch)


def _gather(client, tasks: Sequence[Task], shipped: str, token: str, deliver) -> None:
    """Submit the tasks, deliver each result as it comes, give up on runs stuck past their timeout."""
    from distributed import wait

    from cosim.sweeps.worker import execute_shipped

    timed = any(t.timeout is not None for t in tasks)
    topic = f"cosim-sweep-{token}" if timed else None
    started: dict[int, tuple[float, str]] = {}            # index -> (monotonic start, worker address)
    if topic:
        client.subscribe_topic(topic, lambda event: started.setdefault(
            event[1]["index"], (time.monotonic(), event[1]["worker"])))
    pending = {client.submit(execute_shipped, i, task, shipped, topic, execute_task, pure=False): i
               for i, task in enumerate(tasks)}
    no_workers_since = None
    try:
        while pending:
            try:
                done, _ = wait(list(pending), timeout=0.5, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = ()
            for fut in done:
                i = pending.pop(fut)
                try:
                    res = fut.result()
                except Exception as exc:                 # the worker died or the task could not be sent
                    res = TaskResult(tasks[i].key, "failed", f"{type(exc).__name__}: {exc}", {}, math.nan)
                deliver(i, res)
            if timed:
                _give_up_stuck(client, tasks, pending, started, deliver)
            if pending and not done:
                no_workers_since = _no_workers_since(client, no_workers_since)
                if no_workers_since is not None and time.monotonic() - no_workers_since > NO_WORKERS_GRACE:
                    for fut, i in sorted(pending.items(), key=lambda item: item[1]):
                        deliver(i, TaskResult(tasks[i].key, "failed",
                                              f"not run: the cluster has had no worker for {NO_WORKERS_GRACE:g} s "
                                              "(its workers died and none came back)", {}, math.nan))
                    break
    finally:
        if topic:
            try:
                client.unsubscribe_topic(topic)
            except Exception:
                pass
        if pending:
            client.cancel(list(pending))


#: s a sweep waits with runs left and no worker in the cluster before it gives those runs up
NO_WORKERS_GRACE = 120.0


def _no_workers_since(client, since: float | None) -> float | None:
    """When the cluster was first seen without workers (monotonic s), kept while it has none; None
    while it has some (or cannot be asked)."""
    try:
        workers = client.scheduler_info().get("workers", {})
    except Exception:                                       # the scheduler cannot be asked: no verdict
        return since
    if workers:
        return None
    return time.monotonic() if since is None else since


def _give_up_stuck(client, tasks, pending: dict, started: dict, deliver) -> None:
    """Runs still going :func:`hard_timeout` after their start: status timeout, their workers restarted."""
    now = time.monotonic()
    stuck = [(fut, i) for fut, i in pending.items() if tasks[i].timeout is not None and i in started
             and now - started[i][0] > hard_timeout(tasks[i].timeout)]
    if not stuck:
        return
    for fut, _ in stuck:
        del pending[fut]
    client.cancel([fut for fut, _ in stuck])
    addresses = sorted({started[i][1] for _, i in stuck})
    try:
        restarted = client.restart_workers(addresses, timeout=60, raise_for_error=False)
    except Exception as exc:                                # no nanny, or the scheduler refused
        restarted = {a: f"not restarted: {exc}" for a in addresses}
    for _, i in stuck:
        t = tasks[i].timeout
        state = restarted.get(started[i][1], "not restarted")
        fate = "its worker was restarted" if state == "OK" else f"its worker {started[i][1]} {state}: it stays busy"
        deliver(i, TaskResult(tasks[i].key, "timeout",
                              f"timed out: no result {hard_timeout(t):g} s after the run started (--timeout {t:g} s): "
                              f"it never got to the end of a step (stuck in an FMU call?); {fate}", {},
                              now - started[i][0]))


def local_cluster_options(workers: int, scratch: str | None = None) -> dict:
    """LocalCluster keywords: ``workers`` processes of one thread each on the loopback
    interface, no dashboard, the scheduler's HTTP endpoint on a free loopback port; with
    ``scratch``, the workers' temporary folder and Dask's local directory."""
    options = dict(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                   dashboard_address=None, silence_logs=40,
                   scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
    if scratch is not None:
        options.update(local_directory=scratch, env={"TMPDIR": scratch})
    return options
