"""Parameter sweeps on Dask (dask.distributed): many runs of an experiment in parallel.

A sweep is a list of points (``--set``-style overrides); each point is one
:func:`cosim.runner.run_experiment` on a worker. Points come from a grid
(:func:`grid_points`, the Cartesian product of value lists) or a seeded random
sample (:func:`sample_points`), or both (every sampled point at every grid point).

Workers get the FMU files as bytes (scattered once to every worker, no shared
filesystem assumed) and keep them in a per-process cache keyed by their SHA-256,
so each worker writes each FMU once. The cosim package itself must be importable
on the workers (it is on a LocalCluster).

A failed run (an FMU that refuses a value, a carriage that leaves its stroke, a
bad name) is a row with ``status = failed`` and its error; the others go on.
Rows are ordered by point index, so the same points (the same grid, or the
same ``--sample`` specs, ``--samples`` and ``--seed``) give the same table; only
``wall_s`` (the run's wall time) differs between repetitions.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from cosim.experiments import Experiment

__all__ = ["Task", "TaskResult", "grid_points", "sample_points", "parse_grid", "parse_sample", "run_tasks",
           "sweep", "sweep_rows", "write_table", "markdown_table", "SweepError"]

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

    if int(n) != n or n < 1:
        raise SweepError(f"--samples {n!r}: must be a whole number >= 1")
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


def combine_points(grid: list[dict] | None, sample: list[dict] | None) -> list[dict]:
    """Every sampled point at every grid point (either may be missing)."""
    grid = grid or [{}]
    sample = sample or [{}]
    return [{**g, **s} for g in grid for s in sample]


# --- tasks and workers -------------------------------------------------------------------
@dataclass(frozen=True)
class Task:
    """One run: an experiment (already with its controller), overrides, and what to bring back.

    ``columns`` names result columns to return, decimated to every ``keep_every``-th
    recorded row (default: none, metrics only).
    """

    key: Any
    experiment: Experiment
    overrides: dict = field(default_factory=dict)
    stop_time: float | None = None
    record_every: int = 1
    columns: tuple[str, ...] = ()
    keep_every: int = 1


@dataclass
class TaskResult:
    """What a worker sends back: status, error, metrics, wall time, optional columns."""

    key: Any
    status: str
    error: str | None
    metrics: dict
    wall_s: float
    series: dict | None = None


_WORKER_FMUS: dict[str, str] = {}     # sha256 -> path, per worker process
_WORKER_DIR: list[str] = []


def _materialise(blobs: dict[str, tuple[str, bytes]]) -> Path:
    """The folder holding this process's copy of the FMUs (each written once per process).

    ``blobs`` maps FMU name to ``(sha256, bytes)``. The folder per content set keeps the
    names ``NAME.fmu`` that :func:`cosim.build.ensure_built` expects.
    """
    if not _WORKER_DIR:
        _WORKER_DIR.append(tempfile.mkdtemp(prefix=f"cosim_worker_{os.getpid()}_"))
    key = hashlib.sha256("".join(f"{n}:{h}" for n, (h, _) in sorted(blobs.items())).encode()).hexdigest()[:16]
    if key in _WORKER_FMUS:
        return Path(_WORKER_FMUS[key])
    folder = Path(_WORKER_DIR[0]) / key
    folder.mkdir(parents=True, exist_ok=True)
    for name, (digest, data) in blobs.items():
        if hashlib.sha256(data).hexdigest() != digest:
            raise RuntimeError(f"FMU {name} arrived corrupted (SHA-256 mismatch)")
        (folder / f"{name}.fmu").write_bytes(data)
    _WORKER_FMUS[key] = str(folder)
    return folder


def execute_task(task: Task, blobs: dict[str, tuple[str, bytes]] | None = None,
                 fmu_dir: str | os.PathLike | None = None) -> TaskResult:
    """Run one task here (on a worker, or in this process); never raises for a failed run.

    With ``blobs`` the FMUs are the shipped bytes, used as they are (a worker may have no
    sources to rebuild from); without, they come from ``fmu_dir`` (built when stale).
    """
    t0 = time.perf_counter()
    try:
        if blobs is not None:
            folder = _materialise(blobs)
            paths = {f: folder / f"{f}.fmu" for f in set(task.experiment.fmus.values())}
            missing = sorted(f for f, p in paths.items() if not p.is_file())
            if missing:
                raise FileNotFoundError(f"FMUs not shipped to the worker: {', '.join(missing)}")
        else:
            from cosim.build import DEFAULT_OUT, ensure_built
            paths = ensure_built(sorted(set(task.experiment.fmus.values())), fmu_dir or DEFAULT_OUT)
        run = _run(task, paths)
        series = None
        if task.columns and len(run.result):
            k = max(1, int(task.keep_every))
            series = {"time": run.result.time[::k].copy()}
            for c in task.columns:
                if c in run.result:
                    series[c] = run.result[c][::k].copy()
        status = "ok" if run.error is None else "failed"
        return TaskResult(task.key, status, run.error, dict(run.metrics), time.perf_counter() - t0, series)
    except Exception as exc:                                   # a bad name, a bad value, anything
        return TaskResult(task.key, "failed", f"{type(exc).__name__}: {exc}", {}, time.perf_counter() - t0)


def _run(task: Task, paths: dict):
    """:func:`cosim.runner.run_on` for a task (no build step)."""
    from cosim.runner import run_on

    exp = with_stop_time(task.experiment.with_parameters(task.overrides), task.stop_time)
    return run_on(exp, paths, record_every=task.record_every)


def fmu_blobs(names: Iterable[str], fmu_dir=None) -> dict[str, tuple[str, bytes]]:
    """Build (if stale) and read the named FMUs: ``{name: (sha256, bytes)}``."""
    from cosim.build import DEFAULT_OUT, ensure_built

    paths = ensure_built(sorted(set(names)), fmu_dir or DEFAULT_OUT)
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


def run_tasks(tasks: Sequence[Task], *, workers: int = 2, scheduler: str | None = None,
              fmu_dir=None, progress: bool | Callable[[int, int], None] = True) -> list[TaskResult]:
    """Run the tasks on Dask; results in the order of ``tasks``.

    Parameters
    ----------
    tasks : sequence of Task
    workers : int
        Worker processes of the LocalCluster (one thread each); 0 runs the tasks one after
        the other in this process, without Dask. Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``) instead of a LocalCluster.
    fmu_dir : path, optional
        Where the FMUs are built (default ``fmus/``).
    progress : bool or callable
        A progress bar on stderr, or ``progress(done, total)``.
    """
    if scheduler is None and (isinstance(workers, bool) or int(workers) != workers or workers < 0):
        raise SweepError(f"--workers {workers!r}: must be a whole number >= 0")
    if not tasks:
        return []
    if scheduler is None and workers == 0:                 # serial, in this process (no Dask)
        bar = _Bar(len(tasks)) if progress is True else None
        results = []
        for task in tasks:
            results.append(execute_task(task, fmu_dir=fmu_dir))
            if bar is not None:
                bar.update(results[-1].status != "ok")
            elif callable(progress):
                progress(len(results), len(tasks))
        return results
    from distributed import Client, LocalCluster, as_completed

    names = {f for t in tasks for f in t.experiment.fmus.values()}
    blobs = fmu_blobs(names, fmu_dir)
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(**local_cluster_options(int(workers)))
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout="10s")
    bar = _Bar(len(tasks)) if progress is True else None
    try:
        shipped = client.scatter(blobs, broadcast=True, hash=False)
        futures = [client.submit(execute_task, task, shipped, pure=False) for task in tasks]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[TaskResult | None] = [None] * len(tasks)
        done = 0
        for fut in as_completed(futures):
            i = index[fut.key]
            try:
                res = fut.result()
            except Exception as exc:                     # the worker died or the task could not be sent
                res = TaskResult(tasks[i].key, "failed", f"{type(exc).__name__}: {exc}", {}, math.nan)
            results[i] = res
            done += 1
            if bar is not None:
                bar.update(res.status != "ok")
            elif callable(progress):
                progress(done, len(tasks))
        return results  # type: ignore[return-value]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def local_cluster_options(workers: int) -> dict:
    """LocalCluster keywords: ``workers`` processes of one thread each on the loopback
    interface, no dashboard, the scheduler's HTTP endpoint on a free loopback port."""
    return dict(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, silence_logs=40,
                scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})


# --- a sweep of one experiment -----------------------------------------------------------
def sweep(experiment: Experiment, points: Sequence[dict], *, fixed: dict | None = None,
          stop_time: float | None = None, workers: int = 2, scheduler: str | None = None,
          fmu_dir=None, progress=True) -> list[dict]:
    """Run ``experiment`` at every point (``fixed`` overrides at all of them); one row per point."""
    fixed = dict(fixed or {})
    tasks = [Task(i, experiment, {**fixed, **p}, stop_time) for i, p in enumerate(points)]
    results = run_tasks(tasks, workers=workers, scheduler=scheduler, fmu_dir=fmu_dir, progress=progress)
    return sweep_rows(points, results)


def sweep_rows(points: Sequence[dict], results: Sequence[TaskResult]) -> list[dict]:
    """Table rows: ``run``, the point's overrides, ``status``, ``error``, ``wall_s``, the metrics."""
    rows = []
    for i, (p, r) in enumerate(zip(points, results)):
        row = {"run": i, **p, "status": r.status, "error": r.error or "", "wall_s": r.wall_s}
        row.update(r.metrics)
        rows.append(row)
    return rows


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


def write_table(rows: Sequence[dict], out: str | os.PathLike, stem: str = "sweep",
                title: str | None = None) -> dict[str, Path]:
    """``STEM.csv`` (full precision) and ``STEM.md`` (4 significant digits) into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cols = _columns(rows)
    csv_path = out / f"{stem}.csv"
    with csv_path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for row in rows:
            w.writerow([repr(row[c]) if isinstance(row.get(c), float) else _cell(row.get(c, "")) for c in cols])
    md_path = out / f"{stem}.md"
    md_path.write_text((f"# {title}\n\n" if title else "") + markdown_table(rows, cols) + "\n")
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

    from cosim.build import DEFAULT_OUT, ensure_built

    names = list(names)
    if not names:
        return
    paths = ensure_built(sorted(set(experiment.fmus.values())), fmu_dir or DEFAULT_OUT)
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
