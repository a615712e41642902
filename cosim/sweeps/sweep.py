"""Parameter sweeps on Dask (dask.distributed): many runs of an experiment in parallel.

A sweep is a list of points (``--set``-style overrides); each point is one
:func:`cosim.runs.runner.run_experiment` on a worker. Points come from a grid
(:func:`grid_points`, the Cartesian product of value lists) or a seeded random
sample (:func:`sample_points`), or both (every sampled point at every grid point: the
product; a name is on one of them only). A ``--set`` name is not an axis too, and a sweep
whose points would not fit in memory is refused before any is made (:func:`check_point_count`).

Workers get the FMU files as bytes (a worker plugin, :class:`cosim.sweeps.worker.ShipFmus`:
on every worker, restarted and late ones too; no shared filesystem assumed) and keep
them in a per-process cache keyed by their SHA-256, so each worker writes each FMU
once. The cosim package itself must be importable on the workers (it is on a
LocalCluster).

A failed run (an FMU that refuses a value, a carriage that leaves its stroke, a
bad name) is a row with ``status = failed`` and its error; the others go on.
With ``--timeout T`` a run still going after T s of wall time stops between two
steps, a row with ``status = timeout``; one stuck inside a single FMU call is given
up by the client a little later (:func:`hard_timeout`) and its worker restarted.
Rows are ordered by point index, so the same points (the same grid, or the
same ``--sample`` specs, ``--samples`` and ``--seed``) give the same table; only
``wall_s`` (the run's wall time) differs between repetitions. ``cosim sweep`` also
writes each row to ``sweep.csv`` as its run finishes (:class:`RowWriter`), so an
interrupted sweep keeps the rows it has; the finished sweep rewrites the file in order.
With ``keep`` (``cosim sweep --keep-results``) each worker also writes its run's folder, as
``cosim run`` does, under ``runs/NNNN`` (:func:`run_folder_name`); the client holds no run's rows.
A sweep into a folder first removes what an earlier one wrote beside its table (:func:`clear_outputs`).

``--scheduler ADDRESS`` is checked first (:func:`check_scheduler`): within 10 s
something must answer there, and as a Dask scheduler.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import itertools
import math
import os
import sys
import time
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from cosim.systems.experiments import Experiment
from cosim.files import replaced
from cosim.leftovers import owned_tempdir, remove_dead_tempdirs, remove_owned
from cosim.master.loop import CoSimulationError

__all__ = ["Task", "TaskResult", "grid_points", "sample_points", "parse_grid", "parse_sample", "run_tasks",
           "sweep", "sweep_rows", "write_table", "markdown_table", "SweepError", "SchedulerError", "RunTimedOut",
           "RowWriter", "check_scheduler", "hard_timeout", "CONNECT_TIMEOUT", "combine_points", "check_fixed",
           "check_point_count", "POINT_BYTES", "run_folder_name", "clear_runs",
           "clear_outputs", "write_marker", "SWEEP_MARKER", "task_pool"]

#: distributions of ``--sample NAME=DIST:ARGS``
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "int", "choice")


class SweepError(ValueError):
    """Bad sweep specification (raised before anything runs)."""


# --- points ------------------------------------------------------------------------------
def _value(text: str):
    """A grid value: int, float, true/false, or the string itself."""
    t = text.strip()
    low = t.lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            pass
    return t


def _split_spec(spec: str, option: str) -> tuple[str, str]:
    name, eq, rest = spec.partition("=")
    name = name.strip()
    if not eq or "." not in name or not rest.strip():
        raise SweepError(f"{option} {spec!r}: expected COMPONENT.NAME=..., e.g. BeltDrive.m_load=1,2,4")
    return name, rest.strip()


def parse_grid(spec: str) -> tuple[str, list]:
    """``"BeltDrive.m_load=1,2,4"`` -> ``("BeltDrive.m_load", [1, 2, 4])``."""
    name, rest = _split_spec(spec, "--grid")
    values = [_value(v) for v in rest.split(",") if v.strip()]
    if not values:
        raise SweepError(f"--grid {spec!r}: no values")
    return name, values


def parse_sample(spec: str) -> tuple[str, str, list]:
    """``"BeltDrive.m_load=uniform:1:10"`` -> ``(name, "uniform", [1.0, 10.0])``.

    Distributions: ``uniform:LO:HI``, ``loguniform:LO:HI`` (LO > 0), ``normal:MEAN:SD``,
    ``int:LO:HI`` (both included), ``choice:A|B|C``.
    """
    name, rest = _split_spec(spec, "--sample")
    dist, _, args = rest.partition(":")
    dist = dist.strip().lower()
    if dist not in DISTRIBUTIONS:
        raise SweepError(f"--sample {spec!r}: unknown distribution {dist!r}: use one of {', '.join(DISTRIBUTIONS)}")
    if dist == "choice":
        values = [_value(v) for v in args.split("|") if v.strip()]
        if not values:
            raise SweepError(f"--sample {spec!r}: choice needs values, e.g. choice:1|2|4")
        return name, dist, values
    parts = args.split(":")
    try:
        a, b = (float(p) for p in parts)
    except ValueError:
        raise SweepError(f"--sample {spec!r}: expected {dist}:A:B with two numbers") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise SweepError(f"--sample {spec!r}: bounds must be finite")
    if dist in ("uniform", "loguniform", "int") and not a <= b:
        raise SweepError(f"--sample {spec!r}: need LO <= HI")
    if dist == "loguniform" and a <= 0:
        raise SweepError(f"--sample {spec!r}: loguniform needs LO > 0")
    if dist == "normal" and b < 0:
        raise SweepError(f"--sample {spec!r}: the standard deviation must be >= 0")
    if dist == "int" and not (a.is_integer() and b.is_integer()):
        raise SweepError(f"--sample {spec!r}: int needs whole bounds")
    return name, dist, [a, b]


def grid_points(specs: Sequence[str]) -> list[dict[str, Any]]:
    """The Cartesian product of the ``--grid`` specs, last spec varying fastest."""
    axes = [parse_grid(s) for s in specs]
    names = [n for n, _ in axes]
    if len(set(names)) != len(names):
        raise SweepError(f"--grid names a variable twice: {', '.join(names)}")
    return [dict(zip(names, combo)) for combo in itertools.product(*(v for _, v in axes))]


def sample_points(specs: Sequence[str], n: int, seed: int) -> list[dict[str, Any]]:
    """``n`` points drawn with ``numpy.random.default_rng(seed)``, one spec after the other."""
    import numpy as np

    _check_samples(n)
    parsed = [parse_sample(s) for s in specs]
    names = [p[0] for p in parsed]
    if len(set(names)) != len(names):
        raise SweepError(f"--sample names a variable twice: {', '.join(names)}")
    rng = np.random.default_rng(seed)
    columns = []
    for _, dist, args in parsed:
        if dist == "uniform":
            col = rng.uniform(args[0], args[1], n).tolist()
        elif dist == "loguniform":
            col = np.exp(rng.uniform(math.log(args[0]), math.log(args[1]), n)).tolist()
        elif dist == "normal":
            col = rng.normal(args[0], args[1], n).tolist()
        elif dist == "int":
            col = [int(x) for x in rng.integers(int(args[0]), int(args[1]) + 1, n)]
        else:
            col = [args[int(i)] for i in rng.integers(0, len(args), n)]
        columns.append(col)
    return [dict(zip(names, values)) for values in zip(*columns)]


def _check_samples(n) -> None:
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise SweepError(f"--samples {n!r}: must be a whole number >= 1")


def combine_points(grid: list[dict] | None, sample: list[dict] | None) -> list[dict]:
    """Every sampled point at every grid point (either may be missing): the product, grid points
    outer. SweepError if a name is on both (the sample would replace the grid's values)."""
    grid = grid or [{}]
    sample = sample or [{}]
    both = sorted(set(grid[0]) & set(sample[0]))
    if both:
        raise SweepError(f"{both[0]} is given to both --grid and --sample: give each name to one of them "
                         "(with both options every sampled point runs at every grid point)")
    return [{**g, **s} for g in grid for s in sample]


def check_fixed(fixed: dict, points: Sequence[dict]) -> None:
    """SweepError if a ``--set`` name is also an axis of the points (it would be overridden there)."""
    both = sorted(set(fixed) & {k for p in points[:1] for k in p})
    if both:
        raise SweepError(f"--set {both[0]} is also a --grid or --sample axis: give the name once "
                         "(--set holds a value at every point, an axis varies it)")


#: memory one point takes while its sweep runs (its overrides, task, Dask future, result, table row) [bytes]
POINT_BYTES = 4096


def check_point_count(grid_specs: Sequence[str], samples: int | None) -> int:
    """The number of points ``--grid`` specs and ``--samples`` make (grid values x samples); SweepError
    before any point is made if that is not a whole number >= 1 or their table would not fit in memory
    (:data:`POINT_BYTES` a point, against :func:`cosim.master.loop.recording_budget`)."""
    from cosim.master.loop import _bytes, recording_budget

    if samples is not None:
        _check_samples(samples)
    axes = [parse_grid(s) for s in grid_specs]
    count = math.prod(len(values) for _, values in axes) * (samples or 1)
    budget, what = recording_budget()
    if count * POINT_BYTES > budget:
        made = " x ".join([*(f"{len(values)} values of {name}" for name, values in axes),
                           *([f"{samples} samples"] if samples else [])])
        raise SweepError(f"the sweep has {count:,} points ({made}): they need about {_bytes(count * POINT_BYTES)} "
                         f"({_bytes(POINT_BYTES)} a point), more than {what} ({_bytes(budget)}): give fewer "
                         "points, or split the sweep")
    return count


# --- tasks and workers -------------------------------------------------------------------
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


_WORKER_FMUS: dict[str, str] = {}     # shipping key -> folder, per worker process
_WORKER_DIR: list[str] = []


def _ship_key(blobs: dict[str, tuple[str, bytes]]) -> str:
    """The key of a set of FMU files: their names and SHA-256."""
    return hashlib.sha256("".join(f"{n}:{h}" for n, (h, _) in sorted(blobs.items())).encode()).hexdigest()[:16]


def shipped_name(fmu: str) -> str:
    """The file name an experiment's FMU value gets in a worker's folder: ``NAME.fmu`` for a project
    FMU, the file's own name behind a hash of its path for an FMU given by path or by its Python
    source (``path/plant.py:Plant`` becomes ``HASH-Plant.fmu``: always a plain name inside the folder)."""
    if not fmu.endswith(".fmu") and "/" not in fmu and os.sep not in fmu and ":" not in fmu:
        return f"{fmu}.fmu"
    tail = fmu.rsplit(":", 1)[1] + ".fmu" if not fmu.endswith(".fmu") and ":" in fmu else Path(fmu).name
    return f"{hashlib.sha256(fmu.encode()).hexdigest()[:12]}-{Path(tail).name}"


def _materialise(blobs: dict[str, tuple[str, bytes]]) -> Path:
    """The folder holding this process's copy of the FMUs (each written once per process).

    ``blobs`` maps FMU name to ``(sha256, bytes)``. The folder per content set keeps the
    names ``NAME.fmu`` that :func:`cosim.fmus.build.ensure_built` expects.
    """
    if not _WORKER_DIR:
        remove_dead_tempdirs("cosim_worker_")
        _WORKER_DIR.append(owned_tempdir("cosim_worker_"))
    key = _ship_key(blobs)
    if key in _WORKER_FMUS:
        return Path(_WORKER_FMUS[key])
    folder = Path(_WORKER_DIR[0]) / key
    folder.mkdir(parents=True, exist_ok=True)
    for name, (digest, data) in blobs.items():
        if hashlib.sha256(data).hexdigest() != digest:
            raise RuntimeError(f"FMU {name} arrived corrupted (SHA-256 mismatch)")
        (folder / shipped_name(name)).write_bytes(data)
    _WORKER_FMUS[key] = str(folder)
    return folder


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
            if shipped is not None and shipped not in _WORKER_FMUS:
                raise FileNotFoundError("the FMUs were not shipped to this worker")
            folder = Path(_WORKER_FMUS[shipped]) if shipped is not None else _materialise(blobs)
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


def run_folder_name(index: int, count: int) -> str:
    """The folder of run ``index`` of ``count`` under a sweep's ``runs/``: its number, zero-padded to
    at least 4 digits (``0007``), so the folders sort in the table's order."""
    return f"{index:0{max(4, len(str(count - 1)))}d}"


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


def fmu_blobs(names: Iterable[str], fmu_dir=None) -> dict[str, tuple[str, bytes]]:
    """Build (if stale) and read the named FMUs (or FMU paths): ``{name: (sha256, bytes)}``."""
    from cosim.fmus.build import resolve_fmus
    from cosim.fmus.sources import DEFAULT_OUT

    paths = resolve_fmus(sorted(set(names)), fmu_dir or DEFAULT_OUT)
    out = {}
    for name, path in paths.items():
        data = Path(path).read_bytes()
        out[name] = (hashlib.sha256(data).hexdigest(), data)
    return out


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
        client.register_plugin(ShipFmus(blobs, _materialise), name=plugin)   # on every worker, restarted ones too
        yield lambda tasks, deliver: _gather(client, tasks, _ship_key(blobs), token, deliver)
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


# --- a sweep of one experiment -----------------------------------------------------------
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
    (:func:`run_folder_name`, NNNN the row's ``run``; no figures: ``cosim run --plot`` of the
    point draws them); the workers must see that folder (a LocalCluster does; a remote one needs a shared file
    system). ``on_result(index, result)`` is called as each run finishes.
    ``experiment`` is an :class:`Experiment`, a built-in name or an experiment file.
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


def clear_runs(runs: str | os.PathLike) -> None:
    """Remove the run folders an earlier sweep wrote into ``runs`` (``NNNN/``, each a run's folder
    :func:`cosim.runs.runner.check_replaceable` accepts) and what killed runs left beside them, then
    ``runs`` itself; SweepError, before anything is removed, if it holds anything else."""
    import re
    import shutil

    from cosim.runs.runner import OutputError, check_replaceable

    runs = Path(runs)
    if not os.path.lexists(runs):
        return
    if not runs.is_dir() or runs.is_symlink():
        raise SweepError(f"{str(runs)!r} is not a folder of run folders: a sweep writes its runs there "
                         "(--keep-results): move it away, or give another --out")
    folders, leftovers = [], []
    for entry in sorted(os.scandir(runs), key=lambda e: e.name):
        if entry.is_dir(follow_symlinks=False) and entry.name.isdigit():
            try:
                check_replaceable(entry.path)
            except OutputError as exc:
                raise SweepError(f"{str(runs)!r} holds {entry.name}/, which is no sweep's run folder ({exc})") from None
            folders.append(entry.path)
        elif re.fullmatch(r"\.\d+\.(lock|(partial|old)-\d+-.*|result-\d+\.csv)", entry.name):
            leftovers.append(entry)
        else:
            raise SweepError(f"{str(runs)!r} holds {entry.name}, which no sweep wrote: a sweep replaces its "
                             "runs/ folder whole, so move that away, or give another --out")
    for path in folders:
        shutil.rmtree(path)
    for entry in leftovers:
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(entry.path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
    with contextlib.suppress(OSError):
        runs.rmdir()


#: the file a sweep writes into its folder: the figures it drew there (JSON), removed by the next sweep
SWEEP_MARKER = ".cosim-sweep.json"


def clear_outputs(out: str | os.PathLike) -> None:
    """Remove what an earlier sweep into ``out`` wrote beside its table: the figures its
    :data:`SWEEP_MARKER` lists and its ``runs/`` (:func:`clear_runs`), so the folder describes one
    sweep. SweepError, before anything is removed, if ``runs/`` holds files no sweep wrote."""
    import json

    out = Path(out)
    clear_runs(out / "runs")
    marker = out / SWEEP_MARKER
    try:
        listed = json.loads(marker.read_text(encoding="utf-8")).get("figures", [])
    except (OSError, ValueError, AttributeError):
        listed = []
    for name in listed if isinstance(listed, list) else []:
        if isinstance(name, str) and name.endswith(".png") and "/" not in name and os.sep not in name:
            with contextlib.suppress(OSError):
                os.unlink(out / name)
    with contextlib.suppress(OSError):
        marker.unlink()


def write_marker(out: str | os.PathLike, figures: Iterable[str | os.PathLike]) -> None:
    """:data:`SWEEP_MARKER` in ``out``, listing the figures (file names) the sweep drew there."""
    import json

    with replaced(Path(out) / SWEEP_MARKER) as f:
        f.write(json.dumps({"written_by": "cosim sweep", "figures": sorted(Path(p).name for p in figures)},
                           indent=1) + "\n")


def sweep_rows(points: Sequence[dict], results: Sequence[TaskResult], first: int = 0) -> list[dict]:
    """Table rows: ``run``, the point's overrides, ``status``, ``error``, ``wall_s``, the metrics.

    ``first`` is the run number of the first point.
    """
    rows = []
    for i, (p, r) in enumerate(zip(points, results), start=first):
        row = {"run": i, **p, "status": r.status, "error": r.error or "", "wall_s": r.wall_s}
        row.update(r.metrics)
        rows.append(row)
    return rows


class RowWriter:
    """A CSV file of sweep rows written as they come: each row appended (and on disk, not in a
    buffer) when it arrives; the file rewritten, atomically, when a row brings new columns."""

    def __init__(self, path: str | os.PathLike, columns: Sequence[str]):
        self.path = Path(path)
        self.columns = list(columns)
        self.rows: list[dict] = []
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rewrite()

    def add(self, row: dict) -> None:
        self.rows.append(row)
        new = [k for k in row if k not in self.columns]
        if new:
            self.columns += new
            self._rewrite()
            return
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow(_csv_cells(row, self.columns))

    def _rewrite(self) -> None:
        _write_csv(self.path, self.rows, self.columns)


def _columns(rows: Sequence[dict]) -> list[str]:
    cols: list[str] = []
    for row in rows:
        for k in row:
            if k not in cols:
                cols.append(k)
    return cols


def _cell(value, fmt: str = "{:.4g}") -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return fmt.format(value) if math.isfinite(value) else str(value)
    return str(value)


def _csv_cells(row: dict, cols: Sequence[str]) -> list[str]:
    return [repr(row[c]) if isinstance(row.get(c), float) else _cell(row.get(c, "")) for c in cols]


def _write_csv(path: Path, rows: Sequence[dict], cols: Sequence[str]) -> None:
    with replaced(path, newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for row in rows:
            w.writerow(_csv_cells(row, cols))


def write_table(rows: Sequence[dict], out: str | os.PathLike, stem: str = "sweep",
                title: str | None = None) -> dict[str, Path]:
    """``STEM.csv`` (full precision) and ``STEM.md`` (4 significant digits) into ``out``, each
    written beside and renamed into place (a file there is replaced whole or not at all)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cols = _columns(rows)
    csv_path = out / f"{stem}.csv"
    _write_csv(csv_path, rows, cols)
    md_path = out / f"{stem}.md"
    with replaced(md_path) as f:
        f.write((f"# {title}\n\n" if title else "") + markdown_table(rows, cols) + "\n")
    return {"csv": csv_path, "md": md_path}


def markdown_table(rows: Sequence[dict], cols: Sequence[str] | None = None, fmt: str = "{:.4g}") -> str:
    """A Markdown table of ``rows`` (``|`` in cells escaped)."""
    cols = list(cols or _columns(rows))
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in rows:
        cells = [_cell(row.get(c, ""), fmt).replace("|", "\\|").replace("\n", " ") for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def check_names(experiment: Experiment, names: Iterable[str], fmu_dir=None) -> None:
    """Raise SweepError if a name is not a parameter (or input) of the experiment's components."""
    from fmpy import read_model_description

    from cosim.fmus.build import resolve_fmus
    from cosim.fmus.sources import DEFAULT_OUT

    names = list(names)
    if not names:
        return
    try:
        paths = resolve_fmus(sorted(set(experiment.fmus.values())), fmu_dir or DEFAULT_OUT)
    except KeyError as exc:
        raise SweepError(exc.args[0]) from None
    cache: dict[str, dict] = {}
    for qname in names:
        comp, _, var = qname.partition(".")
        if comp not in experiment.fmus:
            raise SweepError(f"unknown component {comp!r} in {qname!r}: components are "
                             f"{', '.join(experiment.fmus)}")
        fmu = experiment.fmus[comp]
        if fmu not in cache:
            md = read_model_description(str(paths[fmu]))
            cache[fmu] = {v.name: v.causality for v in md.modelVariables}
        if cache[fmu].get(var) not in ("parameter", "input"):
            valid = sorted(v for v, c in cache[fmu].items() if c in ("parameter", "input"))
            raise SweepError(f"{comp} has no parameter or input {var!r}: valid names are {', '.join(valid)}")


def with_stop_time(experiment: Experiment, stop_time: float | None) -> Experiment:
    return experiment if stop_time is None else replace(experiment, stop_time=stop_time)
