"""The result of one run of an experiment: :class:`Run` and :class:`RunFailed`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.analysis.metrics import columns_needed
from cosim.master.loop import CoSimulationError
from cosim.master.result import Result
from cosim.systems.experiments import Experiment

__all__ = ["Run", "RunFailed"]


@dataclass
class Run:
    """A finished (or failed, or interrupted) experiment run.

    ``error`` is None for a run that reached its stop time; ``interrupted`` names the signal
    (``"SIGINT"``) that stopped it part way; ``reasons`` says why a metric is NaN. ``metrics`` are
    judged at every step of the experiment, whatever ``record_every``: :attr:`judged` holds the
    columns they read, at that rate.
    """

    experiment: Experiment
    result: Result
    metrics: dict[str, float]
    error: str | None = None
    reasons: dict[str, str] = field(default_factory=dict)
    interrupted: str | None = None
    provenance: dict[str, Any] = field(default_factory=dict)      # cosim.runs.provenance.provenance
    columns: dict[str, dict[str, str]] = field(default_factory=dict)  # unit and description per column
    output_variables: list[str] | None = None                     # the columns result.csv gets (None: all)
    parameters_set: dict[str, Any] = field(default_factory=dict)  # the values the FMUs got, by FMI type
    csv_file: Path | None = None              # result.csv already written while the run went on (run_on)
    figures: dict[str, Any] | None = None     # after write_outputs(plot=True): {"files": [...], "error": ...}

    failure: CoSimulationError | None = None   # the master's error of a run an FMU stopped part way

    @property
    def status(self) -> str:
        return self.result.status

    @property
    def judged(self) -> Result:
        """The columns the metrics judge (:func:`cosim.analysis.metrics.columns_needed`) at every step [s, SI
        units], up to the last completed step of a run that stopped part way: ``result.full_rate``
        of a run recorded less often, else those columns of ``result``."""
        if self.result.full_rate is not None:
            return self.result.full_rate
        return self.result.select([n for n in columns_needed(self.experiment) if n in self.result])

    @property
    def ok(self) -> bool:
        """True for a run that reached its stop time (or that an FMU ended normally)."""
        return self.error is None

    def raise_for_status(self) -> "Run":
        """This run, or :class:`RunFailed` (with this run, its partial result and the FMU's messages)
        if it did not reach its stop time."""
        if self.error is not None:
            raise RunFailed(self)
        return self

    def __repr__(self) -> str:
        r = self.result
        span = f"t = {r.time[0]:.6g} to {r.time[-1]:.6g} s" if len(r) else "no rows"
        shown = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v!r}"
                          for k, v in list(self.metrics.items())[:3])
        more = f", +{len(self.metrics) - 3} metrics" if len(self.metrics) > 3 else ""
        return (f"<Run {self.experiment.name!r} {self.status!r}: {len(r)} rows, {span}, "
                f"{len(r.names)} columns; {shown or 'no metrics'}{more}>")


class RunFailed(RuntimeError):
    """A run that did not reach its stop time: an FMU's error, a time-out, a signal.

    ``run`` is the :class:`Run` with the partial result and metrics judged on it; ``component``,
    ``call``, ``time`` [s] and ``messages`` (the FMU's last log lines) say where it stopped, when
    an FMU stopped it.
    """

    def __init__(self, run: Run):
        self.run = run
        failure = run.failure
        self.component = getattr(failure, "component", None)
        self.call = getattr(failure, "call", None)
        self.time = getattr(failure, "time", None)
        self.messages = list(getattr(failure, "messages", []) or [])
        super().__init__(f"run of {run.experiment.name!r} failed: {run.error}")
