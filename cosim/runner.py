"""Run an experiment from its data: build missing FMUs, co-simulate, judge, write files."""

from __future__ import annotations

import json
import math
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from cosim.build import DEFAULT_OUT, ensure_built
from cosim.experiments import Experiment, get_experiment
from cosim.master import CoSimulationError, Master
from cosim.metrics import compute_metrics
from cosim.result import Result

__all__ = ["Run", "run_experiment", "run_on", "write_outputs", "ProgressBar"]


@dataclass
class Run:
    """A finished (or failed) experiment run."""

    experiment: Experiment
    result: Result
    metrics: dict[str, float]
    error: str | None = None

    @property
    def status(self) -> str:
        return self.result.status


def run_experiment(experiment: Experiment | str, overrides: dict[str, Any] | None = None, *,
                   stop_time: float | None = None, fmu_dir: Path | str = DEFAULT_OUT,
                   record_every: int = 1, progress: Callable[[float, float], None] | None = None,
                   profile: bool = False) -> Run:
    """Co-simulate an experiment; a run that fails part way returns its partial result.

    Configuration errors (unknown names, bad values, bad time grid) raise
    :class:`cosim.master.ConfigurationError` before anything runs.
    """
    exp = get_experiment(experiment) if isinstance(experiment, str) else experiment
    exp = exp.with_parameters(overrides or {})
    if stop_time is not None:
        from dataclasses import replace
        exp = replace(exp, stop_time=stop_time)
    paths = ensure_built(sorted(set(exp.fmus.values())), fmu_dir)
    return run_on(exp, paths, record_every=record_every, progress=progress, profile=profile)


def run_on(exp: Experiment, paths: dict[str, Path], *, record_every: int = 1,
           progress: Callable[[float, float], None] | None = None, profile: bool = False) -> Run:
    """Co-simulate an experiment on given FMU files (``paths[fmu_name]``), no build step."""
    master = Master({c: paths[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
                    step=exp.step, algorithm=exp.algorithm, order=exp.order, record_every=record_every)
    try:
        result = master.run(exp.stop_time, progress=progress, profile=profile)
        error = None
    except CoSimulationError as exc:
        result, error = exc.result, str(exc)
        if result is None:
            result = Result([], [], [], status=f"failed: {exc}")
    finally:
        master.close()
    return Run(exp, result, compute_metrics(result, exp), error)


def write_outputs(run: Run, out: Path | str, plot: bool = False) -> dict[str, Path]:
    """``result.csv``, ``metrics.json`` and, with ``plot``, the figures (PNG) into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {"result": run.result.to_csv(out / "result.csv")}
    summary = {
        "experiment": run.experiment.name,
        "status": run.status,
        "stop_time": run.experiment.stop_time,
        "step": run.experiment.step,
        "algorithm": run.experiment.algorithm,
        "parameters": run.experiment.parameters,
        "wall_time_s": run.result.wall_time,
        "real_time_factor": run.result.real_time_factor,
        "metrics": run.metrics,
        "python": platform.python_version(),
    }
    path = out / "metrics.json"
    path.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    files["metrics"] = path
    if plot and len(run.result) > 1:
        from cosim.figures import draw_figures
        files.update(draw_figures(run, out))
    return files


def profile_lines(result: Result) -> list[str]:
    """The breakdown of a profiled run: FMI calls per component, recording, master overhead."""
    prof = result.profile
    if not prof:
        return []
    k = max(1, int(prof["steps"]))
    us = lambda seconds: seconds / k * 1e6  # noqa: E731
    comps = list(dict.fromkeys(key.split(".")[0] for key in prof if "." in key))
    lines = ["profile, us per step (timing adds its own cost):"]
    fmi = 0.0
    for comp in comps:
        calls = [prof[f"{comp}.{c}"] for c in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")]
        fmi += sum(calls)
        lines.append(f"  {comp:14s} setReal {us(calls[0]):6.2f}  doStep {us(calls[1]):6.2f}"
                     f"  getReal {us(calls[2]):6.2f}")
    loop = prof["loop"]
    overhead = loop - fmi - prof["recording"]
    lines.append(f"  FMI calls {us(fmi):.2f}, recording {us(prof['recording']):.2f}, master overhead "
                 f"{us(overhead):.2f} ({100 * overhead / loop:.1f} % of {us(loop):.2f})")
    return lines


def _json_default(x):
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    raise TypeError(f"cannot write {x!r} to JSON")


class ProgressBar:
    """Shows progress on stderr once a run has taken more than ``after`` seconds."""

    def __init__(self, after: float = 2.0, stream=sys.stderr, width: int = 30):
        self.after, self.stream, self.width = after, stream, width
        self.start = time.perf_counter()
        self.shown = False
        self.last_mark = -1

    def __call__(self, t: float, stop: float) -> None:
        elapsed = time.perf_counter() - self.start
        if elapsed < self.after and t < stop:
            return
        if not self.shown and t >= stop:
            return
        frac = min(1.0, t / stop) if stop > 0 else 1.0
        tty = getattr(self.stream, "isatty", lambda: False)()
        if not tty:
            mark = int(frac * 4)
            if mark == self.last_mark:
                return
            self.last_mark = mark
        filled = int(frac * self.width)
        bar = "#" * filled + "-" * (self.width - filled)
        end = "\r" if tty and frac < 1.0 else "\n"
        self.stream.write(f"[{bar}] {100 * frac:5.1f} %  t = {t:.3f} / {stop:.3f} s  {elapsed:.1f} s{end}")
        self.stream.flush()
        self.shown = True
