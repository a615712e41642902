"""A seeded search over a controller's gains (``cosim tune``), each trial a co-simulation.

The search minimises one metric of the experiment (``--objective e_rms``) over a few of the
controller's parameters, each within a log-uniform range, subject to limits on other metrics
(``--limit u_tv<=500``). A trial is one run of the experiment with the trial's gains, on the
sweep engine's workers (:func:`cosim.sweeps.cluster.task_pool`: serial in this process, a LocalCluster
or a running Dask scheduler). A trial whose run fails, or whose metrics break a limit, is kept
in the table with its status and counts as infeasible.

**The search space** (:data:`SEARCH_SPACES`) per controller FMU, each range the experiment's
value (for a baseline, the gains :func:`cosim.systems.tuning.baseline_gains` derives from the law's GB)
divided and multiplied by a factor:

- the law (``AdalineSmc``): ``eta`` (x/10 to x10), ``C`` and ``D`` (x/4 to x4). ``GB`` is left
  out: the weight update is ``eta GB s``, so scaling GB is scaling eta; ``MadalineSmc``:
  ``eta_x``, ``eta_F``, ``C``, ``D``;
- ``Pid``: ``Kp``, ``Ki``, ``Kd`` (x/10 to x10); ``PidMimo``: ``Kp_x``, ``Ki_x``, ``Kp_F``, ``Ki_F``;
- ``BoundaryLayerSmc``: the switching gain ``k`` and the boundary layer ``phi`` (x/10 to x10);
  ``BoundaryLayerSmcMimo``: ``k_x``, ``phi_x``, ``k_F``, ``phi_F``.

``--params eta=1e-6:1e-4,C=5:20`` searches exactly the parameters it names, over those ranges
(any Real parameter of the controller, LO > 0); the others keep the experiment's values.

**Reproducible.** Optuna's TPE sampler is seeded (``--seed``); it draws the first quarter of
the budget (at most 10 trials) at random, then from its model of the trials told so far. Trials are asked
:data:`BATCH` at a time (``--batch``), run in parallel, and told back in the order they
were asked once the whole batch has finished, so the completion order on the workers never
reaches the sampler: the same experiment, seed, budget and batch give the same trial table,
with any number of workers (only ``wall_s`` differs). Trial 0 is the experiment's own gains
(when they lie inside the ranges), so the table always shows the starting point.

**Why Optuna** (against nevergrad and scikit-optimize, the other well-kept optimisers):
its samplers (TPE, CMA-ES) take a seed and give the same sequence for the same history;
its ask-and-tell interface lets the client ask for a batch of trials, run them as Dask tasks
and tell the results when they come back, with no objective function called inside the
library; and its TPE sampler takes constraints (``Trial.set_constraint``, in Optuna 5 the successor
of ``constraints_func``), so a trial over a ``--limit`` or a failed run is infeasible rather than a
made-up penalty value: the sampler ranks infeasible trials by how far they are over their limits.
scikit-optimize is no longer maintained, and nevergrad's constraint handling is by penalty.
"""

from __future__ import annotations

import importlib
import math
import os
import re
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Sequence

from cosim.systems.experiments import Experiment
from cosim.analysis.metrics import metric_names
from cosim.sweeps.cluster import task_pool
from cosim.sweeps.outputs import markdown_table, write_table
from cosim.sweeps.tasks import Task, TaskResult

__all__ = ["SEARCH_SPACES", "BATCH", "Limit", "Range", "GainSearchError", "SearchResult", "parse_limit",
           "parse_params", "search_space", "check_search", "gain_search", "ranked", "short_table", "write_results",
           "summary_line", "progress_line", "experiment_file_text"]

#: controller FMU -> the parameters searched by default, each with the factor around its value
SEARCH_SPACES: dict[str, tuple[tuple[str, float], ...]] = {
    "AdalineSmc": (("eta", 10.0), ("C", 4.0), ("D", 4.0)),
    "MadalineSmc": (("eta_x", 10.0), ("eta_F", 10.0), ("C", 4.0), ("D", 4.0)),
    "Pid": (("Kp", 10.0), ("Ki", 10.0), ("Kd", 10.0)),
    "PidMimo": (("Kp_x", 10.0), ("Ki_x", 10.0), ("Kp_F", 10.0), ("Ki_F", 10.0)),
    "BoundaryLayerSmc": (("k", 10.0), ("phi", 10.0)),
    "BoundaryLayerSmcMimo": (("k_x", 10.0), ("phi_x", 10.0), ("k_F", 10.0), ("phi_F", 10.0)),
}

#: trials asked from the sampler at a time (and run in parallel)
BATCH = 4

#: how many rows of the trial table ``cosim tune`` prints
SHOWN = 10


class GainSearchError(ValueError):
    """A bad search specification (raised before anything runs)."""


@dataclass(frozen=True)
class Limit:
    """A bound on a metric: ``metric <= bound`` (``op`` "<=") or ``metric >= bound``."""

    metric: str
    op: str
    bound: float

    def violation(self, value: float) -> float:
        """How far ``value`` is past the bound, relative to it (<= 0: within the limit)."""
        over = value - self.bound if self.op == "<=" else self.bound - value
        return over / abs(self.bound) if self.bound != 0 else over

    def __str__(self) -> str:
        return f"{self.metric}{self.op}{self.bound:g}"


@dataclass(frozen=True)
class Range:
    """A searched parameter of the controller: log-uniform from ``low`` to ``high`` (its unit)."""

    name: str
    low: float
    high: float


_LIMIT = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=)\s*(\S+)\s*$")


def parse_limit(spec: str, metrics: Sequence[str]) -> Limit:
    """``"u_tv<=500"`` -> ``Limit("u_tv", "<=", 500.0)``; GainSearchError for a bad one."""
    m = _LIMIT.match(spec)
    if not m:
        raise GainSearchError(f"--limit {spec!r}: expected METRIC<=VALUE or METRIC>=VALUE, e.g. u_tv<=500")
    name, op, text = m.groups()
    if name not in metrics:
        raise GainSearchError(f"--limit {spec!r}: {name!r} is not a metric of the experiment: its metrics are "
                              f"{', '.join(metrics)}")
    try:
        bound = float(text)
    except ValueError:
        bound = math.nan
    if not math.isfinite(bound):
        raise GainSearchError(f"--limit {spec!r}: {text!r} is not a finite number")
    return Limit(name, op, bound)


def _variables(fmu: str) -> dict:
    """Name -> :class:`fmu_runtime.fmu_base.Variable` of a project controller FMU."""
    from cosim.fmus.sources import FMU_SOURCES

    module = importlib.import_module(FMU_SOURCES[fmu].script[:-3].replace("/", "."))
    return {v.name: v for v in getattr(module, fmu).variables}


def _real_parameters(variables: dict) -> list[str]:
    return [n for n, v in variables.items() if v.causality == "parameter" and type(v.start) is float]


def parse_params(spec: str, fmu: str) -> list[Range]:
    """``"eta=1e-6:1e-4,C=5:20"`` -> ranges of the controller ``fmu``'s Real parameters."""
    reals = _real_parameters(_variables(fmu))
    out: list[Range] = []
    for item in (s.strip() for s in spec.split(",")):
        name, eq, rest = item.partition("=")
        name = name.strip()
        lo_text, colon, hi_text = rest.partition(":")
        if not (eq and colon and name):
            raise GainSearchError(f"--params {item!r}: expected NAME=LO:HI, e.g. eta=1e-6:1e-4")
        if name not in reals:
            raise GainSearchError(f"--params {item!r}: {fmu} has no Real parameter {name!r}: its Real parameters "
                                  f"are {', '.join(reals)}")
        try:
            lo, hi = float(lo_text), float(hi_text)
        except ValueError:
            raise GainSearchError(f"--params {item!r}: LO and HI must be numbers") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
            raise GainSearchError(f"--params {item!r}: need 0 < LO < HI (the range is log-uniform)")
        if any(r.name == name for r in out):
            raise GainSearchError(f"--params names {name!r} twice")
        out.append(Range(name, lo, hi))
    return out


def search_space(experiment: Experiment, component: str, fmu: str) -> tuple[list[Range], dict[str, float]]:
    """The default ranges of the controller ``component`` (FMU ``fmu``) and its values in the experiment."""
    if fmu not in SEARCH_SPACES:
        raise GainSearchError(f"no search space for the controller FMU {fmu!r}: the controllers are "
                              f"{', '.join(SEARCH_SPACES)}")
    ranges = []
    for name, factor in SEARCH_SPACES[fmu]:
        value = _value(experiment, component, fmu, name)
        if not (math.isfinite(value) and value > 0):
            raise GainSearchError(f"{component}.{name} = {value:g} in the experiment: a log-uniform range around it "
                                  f"needs a value > 0: give --params {name}=LO:HI")
        ranges.append(Range(name, value / factor, value * factor))
    return ranges, {r.name: _value(experiment, component, fmu, r.name) for r in ranges}


def _value(experiment: Experiment, component: str, fmu: str, name: str) -> float:
    value = experiment.parameters.get(f"{component}.{name}", _variables(fmu)[name].start)
    try:
        return float(value)
    except (TypeError, ValueError):
        raise GainSearchError(f"{component}.{name} = {value!r} in the experiment is not a number") from None


@dataclass
class SearchResult:
    """What a search found: the trial table (best first), the best trial's row (None if no trial was
    feasible), the row of the experiment's own gains (trial 0, None if outside the ranges) and the
    tuned experiment (the best gains as its parameters; None without a best trial)."""

    rows: list[dict]
    best: dict | None
    start: dict | None
    tuned: Experiment | None
    component: str
    ranges: list[Range]


def _status(res: TaskResult, objective: str, limits: Sequence[Limit]) -> tuple[str, str]:
    """``(status, error)`` of a trial: ok, limit (a limit broken), failed or timeout."""
    if res.status != "ok":
        return res.status, res.error or ""
    value = res.metrics.get(objective, math.nan)
    if not (isinstance(value, float) and math.isfinite(value)):
        return "failed", f"{objective} has no value ({res.metrics.get('note', value)})"
    broken = [str(lim) for lim in limits
              if not (math.isfinite(res.metrics.get(lim.metric, math.nan)) and lim.violation(res.metrics[lim.metric]) <= 0)]
    if broken:
        return "limit", "over " + ", ".join(broken)
    return "ok", ""


def check_search(experiment: Experiment, *, objective: str, limits: Sequence[Limit] = (), budget: int = 40,
                 batch: int = BATCH, ranges: Sequence[Range] | None = None,
                 stop_time: float | None = None) -> tuple[str, list[Range], dict]:
    """GainSearchError for a search that cannot run (see :func:`gain_search`), before anything runs;
    else ``(controller component, ranges, the experiment's values of the searched parameters)``."""
    from cosim.studies.swaps import controller_component, project_fmu

    component, _ = controller_component(experiment)
    fmu = project_fmu(experiment.fmus[component])
    metrics = metric_names(experiment)
    if objective not in metrics:
        raise GainSearchError(f"--objective {objective!r} is not a metric of {experiment.name}: its metrics are "
                              f"{', '.join(metrics)}")
    for lim in limits:
        if lim.metric not in metrics:
            raise GainSearchError(f"--limit {lim}: {lim.metric!r} is not a metric of {experiment.name}: its metrics "
                                  f"are {', '.join(metrics)}")
    for option, value in (("--budget", budget), ("--batch", batch)):
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise GainSearchError(f"{option} {value!r}: give a whole number >= 1")
    if stop_time is not None and stop_time <= experiment.t_metrics:
        raise GainSearchError(f"--stop-time {stop_time:g}: the metrics of {experiment.name} count from "
                              f"t = {experiment.t_metrics:g} s on: give a stop time after it")
    if ranges is None:
        ranges, start = search_space(experiment, component, fmu)
    else:
        start = {r.name: _value(experiment, component, fmu, r.name) for r in ranges}
    if not ranges:
        raise GainSearchError("no parameters to search: give --params NAME=LO:HI")
    experiment_file_text(experiment)          # the best gains can be written as an experiment file
    return component, list(ranges), start


def gain_search(experiment: Experiment, *, objective: str, limits: Sequence[Limit] = (), budget: int = 40,
                seed: int = 0, ranges: Sequence[Range] | None = None, batch: int = BATCH,
                stop_time: float | None = None, workers: int = 2, scheduler: str | None = None, fmu_dir=None,
                on_batch: Callable[[list[dict]], None] | None = None) -> SearchResult:
    """Minimise the metric ``objective`` over the controller's gains; ``budget`` trials, seeded.

    Parameters
    ----------
    experiment : Experiment
        The experiment, its controller already chosen (:func:`cosim.studies.swaps.apply_controller`).
    objective : str
        A metric of the experiment (:func:`cosim.analysis.metrics.metric_names`), minimised.
    limits : sequence of Limit
        Bounds on metrics; a trial over one is infeasible (status ``limit``).
    budget : int
        Number of trials (runs), >= 1.
    seed : int
        Seed of the sampler.
    ranges : sequence of Range, optional
        The searched parameters (default :func:`search_space`).
    batch : int
        Trials asked at a time and run in parallel, >= 1; with the seed and the budget it fixes the table.
    stop_time : float, optional
        Stop time [s] of every trial (default the experiment's).
    workers, scheduler, fmu_dir
        Where the trials run, as for :func:`cosim.sweeps.cluster.run_tasks`.
    on_batch : callable, optional
        ``on_batch(rows)`` after each batch, with the table so far (best first).

    Returns
    -------
    SearchResult
    """
    import optuna

    component, ranges, start = check_search(experiment, objective=objective, limits=limits, budget=budget,
                                            batch=batch, ranges=ranges, stop_time=stop_time)
    distributions = {r.name: optuna.distributions.FloatDistribution(r.low, r.high, log=True) for r in ranges}

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=startup_trials(budget))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    starts_inside = all(r.low <= start[r.name] <= r.high for r in ranges)
    if starts_inside:
        study.enqueue_trial(start)
    rows: list[dict] = []
    fmus = set(experiment.fmus.values())
    with task_pool(fmus, workers=workers, scheduler=scheduler, fmu_dir=fmu_dir) as run:
        while len(rows) < budget:
            trials = [study.ask(distributions) for _ in range(min(batch, budget - len(rows)))]
            tasks = [Task(t.number, experiment, {f"{component}.{n}": v for n, v in t.params.items()}, stop_time)
                     for t in trials]
            results: list[TaskResult | None] = [None] * len(tasks)

            def deliver(i: int, res: TaskResult) -> None:
                results[i] = res
            run(tasks, deliver)
            for trial, res in zip(trials, results):            # told in the order they were asked
                status, error = _status(res, objective, limits)
                value = res.metrics.get(objective, math.nan)
                ran = status in ("ok", "limit")
                trial.set_constraint("ran", 0.0 if ran else 1.0)
                for lim in limits:
                    trial.set_constraint(str(lim), _violation(lim, res.metrics) if ran else 1.0)
                study.tell(trial, value if ran else math.inf)
                rows.append({"trial": trial.number, **{r.name: trial.params[r.name] for r in ranges},
                             "status": status, objective: value,
                             **{lim.metric: res.metrics.get(lim.metric, math.nan) for lim in limits},
                             "error": error, "wall_s": res.wall_s,
                             **{k: v for k, v in res.metrics.items() if k != objective}})
            if on_batch is not None:
                on_batch(ranked(rows, objective))
    table = ranked(rows, objective)
    best = table[0] if table and table[0]["status"] == "ok" else None
    first = next((r for r in rows if r["trial"] == 0), None) if starts_inside else None
    tuned = None
    if best is not None:
        tuned = replace(experiment, name=f"{experiment.name}-tuned",
                        description=f"{experiment.description} [gains by cosim tune: {objective} "
                                    f"{best[objective]:.4g}, trial {best['trial']} of {budget}, seed {seed}]",
                        parameters={**experiment.parameters,
                                    **{f"{component}.{r.name}": best[r.name] for r in ranges}})
    return SearchResult(table, best, first, tuned, component, list(ranges))


def _violation(limit: Limit, metrics: dict) -> float:
    """The sampler's constraint value of a limit (<= 0 within it); 1 for a metric without a value."""
    value = metrics.get(limit.metric, math.nan)
    return max(-1.0, limit.violation(value)) if math.isfinite(value) else 1.0


def startup_trials(budget: int) -> int:
    """Trials the sampler draws at random before its model takes over: a quarter of the budget, 1 to 10
    (Optuna's default is 10, most of a small budget)."""
    return min(10, max(1, budget // 4))


def ranked(rows: Sequence[dict], objective: str) -> list[dict]:
    """The trials best first: feasible ones by the objective (then trial number), then the others by number."""
    ok = sorted((r for r in rows if r["status"] == "ok"), key=lambda r: (r[objective], r["trial"]))
    return ok + sorted((r for r in rows if r["status"] != "ok"), key=lambda r: r["trial"])


def short_table(rows: Sequence[dict], result: SearchResult, objective: str, limits: Sequence[Limit],
                count: int | None = None) -> str:
    """A Markdown table of the trials' gains, status, objective, limited metrics and error."""
    cols = ["trial", *(r.name for r in result.ranges), "status", objective,
            *dict.fromkeys(lim.metric for lim in limits if lim.metric != objective), "error"]
    rows = list(rows)[:count] if count is not None else list(rows)
    return markdown_table(rows, cols)


def write_results(result: SearchResult, out: str | os.PathLike, objective: str, limits: Sequence[Limit],
                  header: str) -> dict[str, Path]:
    """``trials.csv`` (every trial, every metric, full precision), ``trials.md`` and, with a best
    trial, ``best.toml`` (the experiment with the best gains) into ``out``."""
    from cosim.files import replaced

    out = Path(out)
    files = write_table(result.rows, out, "trials")
    with replaced(files["md"]) as f:
        f.write(f"# {header}\n\n{short_table(result.rows, result, objective, limits)}\n")
    if result.tuned is not None:
        path = out / "best.toml"
        with replaced(path) as f:
            f.write(experiment_file_text(result.tuned, f"{header}: the best trial's gains"))
        files["toml"] = path
    return files


def experiment_file_text(experiment: Experiment, comment: str = "") -> str:
    """The experiment as an experiment file (docs/reference/experiment-files.md), loadable by ``cosim run``."""
    import tomli_w

    if any(len(c) > 2 for c in experiment.connections):
        raise GainSearchError(f"{experiment.name}: a connection with a transformation (from an SSP archive) "
                              "cannot be written to an experiment file")
    parameters: dict[str, dict[str, Any]] = {}
    for qname, value in experiment.parameters.items():
        comp, _, name = qname.partition(".")
        parameters.setdefault(comp, {})[name] = value
    data: dict[str, Any] = {
        "name": experiment.name, "description": experiment.description, "start_time": experiment.start_time,
        "stop_time": experiment.stop_time, "step": experiment.step, "algorithm": experiment.algorithm,
        "t_metrics": experiment.t_metrics, "order": list(experiment.order), "figures": experiment.figures,
        "connections": [list(c) for c in experiment.connections],
        "components": dict(experiment.fmus), "parameters": parameters,
        "channels": [{"label": c.label, "reference": c.reference, "output": c.output, "unit": c.unit}
                     for c in experiment.channels],
        "controls": dict(experiment.controls), "weights": dict(experiment.weights),
    }
    spec = experiment.step_response
    if spec is not None:
        data["step_response"] = {k: getattr(spec, k) for k in ("t_on", "t_off", "amplitude", "sigma",
                                                                "rate_reference", "rate_output", "C", "C_parameter")}
    lines = "".join(f"# {line}\n" for line in comment.splitlines())
    return lines + tomli_w.dumps(data)


def summary_line(result: SearchResult, objective: str, limits: Sequence[Limit]) -> str:
    """One line: the best trial's objective and gains against the experiment's own, and how many trials failed."""
    rows = result.rows
    failed = sum(r["status"] in ("failed", "timeout") for r in rows)
    over = sum(r["status"] == "limit" for r in rows)
    counts = f"{len(rows)} trials, {failed} failed, {over} over a limit"
    if result.best is None:
        return f"no feasible trial: {counts}"
    best = result.best
    gains = ", ".join(f"{r.name} = {best[r.name]:.4g}" for r in result.ranges)
    within = "".join(f", {lim.metric} {best[lim.metric]:.4g}" for lim in limits if lim.metric != objective)
    if result.start is None:
        against = " (the experiment's own gains are outside the ranges)"
    elif result.start["status"] == "ok":
        against = f" against {result.start[objective]:.4g} with the experiment's own gains (trial 0)"
    else:
        against = f" (the experiment's own gains, trial 0: {result.start['status']})"
    return f"best {objective} {best[objective]:.4g} (trial {best['trial']}){against}: {gains}{within}; {counts}"


def progress_line(rows: Sequence[dict], budget: int, objective: str, stream=sys.stderr) -> None:
    """``trials 8/40: best e_rms 1.1e-05 (trial 6), 1 failed, 2 over a limit`` on stderr."""
    done = len(rows)
    best = rows[0] if rows and rows[0]["status"] == "ok" else None
    failed = sum(r["status"] in ("failed", "timeout") for r in rows)
    over = sum(r["status"] == "limit" for r in rows)
    what = f"best {objective} {best[objective]:.4g} (trial {best['trial']})" if best else "no feasible trial yet"
    stream.write(f"trials {done}/{budget}: {what}, {failed} failed, {over} over a limit\n")
    stream.flush()
