"""Run an experiment from its data: build missing FMUs, co-simulate, judge, write files.

Stopping a run. The FMUs run Python in this interpreter, called from the master's loop
in the main thread, so a Python exception raised by a signal handler while FMU code runs
(Python's default SIGINT handler raises KeyboardInterrupt) becomes fmi2Fatal in the FMU.
:class:`StopSignals` installs SIGINT and SIGTERM handlers that only record the signal
while FMU code may run; the master's progress callback, called between steps (outside
FMU code, about every 0.1 s), checks it, and the run stops there with its partial result, status
"interrupted at t = ... s by SIGINT". A second signal ends the process at once.

Writing results. :func:`write_outputs` writes ``result.csv``, its metadata, the figures
and ``metrics.json`` (strict JSON, :func:`cosim.analysis.metrics.json_safe`; written after the
figures, so it says which were drawn and why one was not) into a temporary folder beside
the target (``.NAME.partial-PID-...``, same file system) and swaps it into place in one
rename (``renameat2(RENAME_EXCHANGE)``; two renames where that is missing); the old
folder is then removed. Where the folder itself cannot be renamed (a mount point, a bind
mount: EBUSY or EXDEV), its files are replaced one by one, each atomically. A figure
that cannot be drawn never costs the run: the other files are written, the reason is
in ``metrics.json`` and :attr:`Run.figures`.

A run's folder holds :data:`RUN_MARKER`, the list of the files the run wrote; only a
folder holding it (or, written before the marker existed, a run's ``metrics.json``) whose
every entry is on its list is ever replaced. :func:`output_lock` holds a lock file
``.NAME.lock`` beside the folder for a whole run, so a second run into it is refused; holding
it, a run removes what killed runs into the folder left beside it (:mod:`cosim.leftovers`).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import glob
import json
import os
import platform
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

from cosim.fmus.build import resolve_fmus
from cosim.fmus.sources import DEFAULT_OUT
from cosim.master.coupling import InputSignals
from cosim.systems.experiments import Experiment, get_experiment
from cosim.systems.inputs import FileInputs, InputTable
from cosim.leftovers import remove_dead_beside
from cosim.master.loop import CoSimulationError, ConfigurationError, Master
from cosim.master.opening import _open_fmu as open_fmu
from cosim.analysis.metrics import columns_needed, compute_metrics, json_safe
from cosim.runs.provenance import column_info, csv_metadata, provenance
from cosim.master.result import CsvStream, Result

__all__ = ["Run", "RunFailed", "run_experiment", "run_on", "write_outputs", "ProgressBar", "StopSignals", "Interrupted",
           "RunInterrupted", "OutputError", "output_lock", "RUN_FILES", "RUN_MARKER", "run_folder_files",
           "check_replaceable"]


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


def run_experiment(experiment: Experiment | str, overrides: dict[str, Any] | None = None, *,
                   stop_time: float | None = None, fmu_dir: Path | str = DEFAULT_OUT,
                   record_every: int = 1, progress: Callable[[float, float], None] | None = None,
                   profile: bool = False, signals: "StopSignals | None" = None, start_time: float | None = None,
                   output_variables: list[str] | None = None, fmi_logging: bool = False,
                   stream_to: Path | str | None = None, inputs: InputTable | InputSignals | None = None,
                   figures: bool = False, check: bool = True) -> Run:
    """Co-simulate an experiment; the :class:`Run` with its result and metrics.

    A run that an FMU stops part way raises :class:`RunFailed` (``check=True``, the default),
    which carries the :class:`Run` with the partial result (``exc.run``) and the FMU's messages;
    with ``check=False`` the Run is returned with ``run.error`` set (call
    :meth:`Run.raise_for_status` to raise then).

    Configuration errors (unknown names, bad values, bad time grid) raise
    :class:`cosim.master.loop.ConfigurationError` before anything runs. With active
    ``signals`` (:class:`StopSignals`), a SIGINT or SIGTERM during the build raises
    :class:`Interrupted` once the FMU being built is written (a compiler killed part way
    would leave its temporary files), and one during the run stops it between steps
    (``run.interrupted``). ``output_variables`` limits the columns of the written result
    (the metrics' columns are recorded too); ``fmi_logging`` prints every FMU log message.
    ``stream_to``: write result.csv there while the run goes on (see :func:`run_on`). ``inputs``:
    values of unconnected inputs (see :func:`run_on`). ``figures``: record every output whatever
    ``output_variables`` says (the figures read them; result.csv still gets the ``output_variables``
    columns).
    """
    exp = get_experiment(experiment) if isinstance(experiment, (str, os.PathLike)) else experiment
    exp = exp.with_parameters(overrides or {})
    if stop_time is not None:
        from dataclasses import replace
        exp = replace(exp, stop_time=stop_time)
    names = sorted(set(exp.fmus.values()))
    more = dict(start_time=start_time, output_variables=output_variables, fmi_logging=fmi_logging,
                stream_to=stream_to, inputs=inputs, figures=figures)
    if signals is None:
        paths = resolve_fmus(names, fmu_dir)
        run = run_on(exp, paths, record_every=record_every, progress=progress, profile=profile, **more)
        return run.raise_for_status() if check else run
    paths = {}
    with signals.deferred("stopping once the FMU being built is written"):
        for name in names:
            if signals.signum is not None:
                raise Interrupted(signals.signum)
            paths.update(resolve_fmus([name], fmu_dir))
    if signals.signum is not None:
        raise Interrupted(signals.signum)
    with signals.deferred():                                           # FMU code from here: signals only mark
        run = run_on(exp, paths, record_every=record_every, progress=progress, profile=profile,
                     interrupt=signals.pending, **more)
    return run.raise_for_status() if check else run


def run_on(exp: Experiment, paths: dict[str, Path], *, record_every: int = 1,
           progress: Callable[[float, float], None] | None = None, profile: bool = False,
           interrupt: Callable[[], str | None] | None = None, start_time: float | None = None,
           output_variables: list[str] | None = None, fmi_logging: bool = False,
           stream_to: Path | str | None = None, inputs: InputTable | InputSignals | None = None,
           figures: bool = False) -> Run:
    """Co-simulate an experiment on given FMU files (``paths[fmu_name]``), no build step.

    The metrics are judged at every step whatever ``record_every``: the master keeps the columns
    they read (:func:`cosim.analysis.metrics.columns_needed`) at every step (``run.judged``), and these count
    against the recording budget (:func:`cosim.master.budget.recording_budget`: a run they would not fit in
    is refused with ConfigurationError before it runs). Streams and ``result`` get the recorded rows.

    ``interrupt``, if given, is asked whenever the master reports progress (between steps):
    a name (``"SIGINT"``) stops the run there with its partial result, status
    ``"interrupted at t = ... s by SIGINT"``, where t is the time of the last recorded row.

    With ``stream_to`` (a file path), the result's CSV (:meth:`Result.to_csv`'s bytes, the
    ``output_variables`` columns) is written there while the run goes on, by a thread of its
    own (:class:`cosim.master.result.CsvStream`); ``run.csv_file`` is that file once it holds every row
    of the result, and :func:`write_outputs` moves it into place instead of writing it again.
    A stream that fails leaves ``run.csv_file`` None (the file is removed): nothing is lost, the
    CSV is written from the result then.

    ``inputs``: values of inputs no connection feeds, set before each step: an input file
    (:func:`cosim.systems.inputs.read_input_file`, whose columns are checked against the system's inputs
    here, before anything runs) or any :class:`cosim.master.coupling.InputSignals`. An input file's values at
    the start time are set in initialisation mode too, as fmpy does.
    """
    checked = progress
    if interrupt is not None:
        def checked(t: float, stop: float) -> None:          # called by the master between steps
            if progress is not None:
                progress(t, stop)
            reason = interrupt()
            if reason is not None and t < stop - 0.5 * exp.step:   # at the stop time the run is complete
                raise RunInterrupted(reason, t)
    record = None
    if output_variables is not None and not figures:   # those asked for, and what the metrics read
        record = list(dict.fromkeys([*output_variables, *columns_needed(exp)]))
    if isinstance(inputs, InputTable):
        inputs = inputs.bind({c: {v.name: v for v in open_fmu(c, Path(paths[f]))[1].modelVariables}
                              for c, f in exp.fmus.items()}, connected=[c[1] for c in exp.connections])
    parameters = exp.parameters
    if isinstance(inputs, FileInputs):                 # the values fmpy sets in initialisation mode
        parameters = {**parameters, **inputs.initial_values(exp.start_time if start_time is None else start_time)}
    master = Master({c: paths[f] for c, f in exp.fmus.items()}, exp.connections, parameters=parameters,
                    step=exp.step, algorithm=exp.algorithm, order=exp.order, record_every=record_every,
                    record=record, echo_log=fmi_logging, inputs=inputs)
    master.judged = [n for n in columns_needed(exp) if n in master.recorded_names]   # kept at every step
    try:
        _check_judged_columns(exp, master)
    except ConfigurationError:
        master.close()
        raise
    interrupted = failure = None
    stream = _csv_stream(master, stream_to, output_variables)
    result = None
    try:
        start = exp.start_time if start_time is None else start_time
        result = master.run(exp.stop_time, start_time=start, progress=checked, profile=profile,
                            on_rows=None if stream is None else stream.rows)
        error = None
    except RunInterrupted as exc:
        result, interrupted = exc.result, exc.reason
        if result is None:
            result = Result([], [], [])
        last = float(result.time[-1]) if len(result) else exc.time
        result.status = error = f"interrupted at t = {last:.9g} s by {exc.reason}"
    except CoSimulationError as exc:
        result, error, failure = exc.result, str(exc), exc
        if result is None:
            result = Result([], [], [], status=f"failed: {exc}")
    finally:
        master.close()
        csv_file = _close_stream(stream, -1 if result is None else len(result))
    reasons: dict[str, str] = {}
    metrics = compute_metrics(result if result.full_rate is None else result.full_rate, exp, reasons)
    return Run(exp, result, metrics, error, reasons, interrupted, provenance=provenance(master, exp.source),
               columns=column_info(master, result.names),
               output_variables=list(output_variables) if output_variables is not None else None,
               parameters_set={f"{c}.{v.name}": value for c, v, value in master.parameters},
               csv_file=csv_file, failure=failure)


def _check_judged_columns(exp: Experiment, master: Master) -> None:
    """ConfigurationError, before the run, for a channel, control, weight or step-response column the
    metrics cannot judge: a Boolean or a String (they judge numbers)."""
    types = dict(zip(master.recorded_names, master.recorded_types))
    for name in columns_needed(exp):
        if types.get(name) in ("Boolean", "String"):
            raise ConfigurationError(f"{exp.name}: the metrics judge {name}, which is {types[name]}: channels, "
                                     "controls, weights and the step response take Real, Integer or Enumeration "
                                     "columns")


def stream_file_for(out: Path | str) -> Path:
    """Where a run into ``out`` streams result.csv (``run_on(stream_to=...)``): ``.NAME.result-PID.csv``
    beside the folder, on its file system, so that :func:`write_outputs` moves it into place. Call it
    holding :func:`output_lock`: such files of earlier runs into ``out`` (left by a killed run) are
    removed."""
    target = _target(out)
    for stale in target.parent.glob(f".{glob.escape(target.name)}.result-*.csv"):
        with contextlib.suppress(OSError):
            stale.unlink()
    return target.parent / f".{target.name}.result-{os.getpid()}.csv"


def _csv_stream(master: Master, path: Path | str | None, output_variables: list[str] | None):
    """A :class:`CsvStream` into ``path`` of the columns result.csv gets, or None (no path, or the
    file cannot be made: the CSV is written from the result afterwards)."""
    if path is None:
        return None
    recorded = master.recorded_names
    names = recorded if output_variables is None else [n for n in output_variables if n != "time"]
    try:
        columns = [recorded.index(n) for n in names]
        return CsvStream(path, ["time", *names], columns, types=master.recorded_types, strings=master.strings)
    except (ValueError, OSError):
        return None


def _close_stream(stream, rows: int) -> Path | None:
    """The stream's file if it holds exactly the ``rows`` (> 0) of the result; else None, the file removed."""
    if stream is None:
        return None
    try:
        if stream.close() == rows > 0:
            return stream.path
    except BaseException:             # whatever stopped the writing thread: the CSV is written from the result
        pass
    with contextlib.suppress(OSError):
        stream.path.unlink()
    return None


#: the file a run writes into its folder: the names of the files it wrote there (JSON)
RUN_MARKER = ".cosim-run.json"
#: what a run writes into its folder (the figures are ``NAME-KIND.png``)
RUN_FILES = ("result.csv", "result.csv-metadata.json", "metrics.json", "*.png", RUN_MARKER)
_LEGACY_FILES = ("result.csv", "result.csv-metadata.json", "metrics.json")


class OutputError(RuntimeError):
    """The output folder cannot take this run's results (in use, not a run's folder)."""


def write_outputs(run: Run, out: Path | str, plot: bool = False,
                  draw: Callable[[Run, Path], dict[str, Path]] | None = None) -> dict[str, Path]:
    """``result.csv``, its metadata, ``metrics.json`` and, with ``plot``, the figures (PNG) into ``out``.

    Everything is written into a temporary folder beside ``out`` and swapped into place
    at once: ``out`` then holds exactly this run's files (no figure of an earlier run),
    and a write that fails part way leaves ``out`` as it was. Where ``out`` cannot be
    renamed (a mount point), its files are replaced one by one, each atomically.
    ``draw(run, folder)`` draws the figures (default :func:`cosim.analysis.figures.draw_figures`); a
    figure that cannot be drawn is no error: the run's other files are written, and
    ``run.figures`` (and ``metrics.json``'s ``figures``) gives the reason. Returns the files
    written, by kind. Raises :class:`OutputError` if ``out`` holds files that no run wrote.
    """
    out = _target(out)
    check_replaceable(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-{os.getpid()}-", dir=out.parent))
    try:
        files = _write_files(run, stage, plot, draw)
        _swap_into_place(stage, out)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
    return {kind: out / path.name for kind, path in files.items()}


def _write_files(run: Run, out: Path, plot: bool, draw) -> dict[str, Path]:
    written = run.result if run.output_variables is None else run.result.select(run.output_variables)
    if run.csv_file is not None and run.csv_file.is_file():     # streamed during the run: moved, not rewritten
        shutil.move(run.csv_file, out / "result.csv")
        run.csv_file = None
        files = {"result": out / "result.csv"}
    else:
        files = {"result": written.to_csv(out / "result.csv")}
    meta = out / "result.csv-metadata.json"
    meta.write_text(json.dumps(csv_metadata("result.csv", run.columns, written.names), indent=2) + "\n")
    files["columns"] = meta
    if plot:
        figures = _draw_figures(run, out, draw)
        files.update(figures)
    summary = {
        "experiment": run.experiment.name,
        "status": run.status,
        "start_time": float(run.result.time[0]) if len(run.result) else None,
        "stop_time": run.experiment.stop_time,
        "step": run.experiment.step,
        "algorithm": run.experiment.algorithm,
        "parameters": typed_parameters(run),
        "wall_time_s": run.result.wall_time,
        "real_time_factor": run.result.real_time_factor,
        "metrics": json_safe(run.metrics, run.reasons),
        "metrics_rate": {"step": run.experiment.step, "every": 1},   # judged at every step (Run.judged)
        "python": platform.python_version(),
        "provenance": run.provenance,
    }
    if plot:
        summary["figures"] = run.figures
    summary = json_safe(summary, {"wall_time_s": "the wall time of the run was not measured",
                                  "real_time_factor": "no simulated time or no measured wall time"})
    path = out / "metrics.json"
    path.write_text(json.dumps(summary, indent=2, allow_nan=False, default=_json_default) + "\n")
    files["metrics"] = path
    _write_marker(out, run.experiment.name, [p.name for p in files.values()])
    return files


def _draw_figures(run: Run, out: Path, draw) -> dict[str, Path]:
    """The figures drawn into ``out``, by kind; ``run.figures`` says which, or why none.

    Any failure of the drawing (a column the figures read is missing, a figure kind that
    does not fit the system) leaves no figure and gives the reason; nothing else is lost.
    """
    before = {p.name for p in out.iterdir()}
    reason, drawn = None, {}
    if len(run.result) < 2:
        reason = f"the run recorded {len(run.result)} row{'s' if len(run.result) != 1 else ''}: nothing to draw"
    elif not _plain_file_name(run.experiment.name):
        reason = (f"the experiment's name {run.experiment.name!r} is not a plain file name, which the "
                  "figures' file names start with")
    else:
        if draw is None:
            from cosim.analysis.figures import draw_figures as draw
        try:
            drawn = dict(draw(run, out))
        except Exception as exc:               # noqa: BLE001 - any failure: one reason, the run kept
            reason = _figure_failure(exc, run.experiment.figures)
            drawn = {}
        else:
            stray = [p for p in drawn.values() if Path(p).parent.resolve() != out.resolve()]
            if stray:
                reason = f"a figure would be written outside the output folder ({stray[0]}): none kept"
                drawn = {}
            elif not drawn:
                reason = ("the experiment has nothing to draw: no channels, controls or weights "
                          f"(figures = {run.experiment.figures!r})")
    if reason is not None:                      # no half set of figures
        for p in out.iterdir():
            if p.name not in before and p.name.endswith(".png"):
                with contextlib.suppress(OSError):
                    p.unlink()
    files = {kind: out / Path(p).name for kind, p in drawn.items()}
    run.figures = {"files": sorted(p.name for p in files.values()), "error": reason}
    return files


def _figure_failure(exc: Exception, kind: str) -> str:
    """Why the figures could not be drawn, in one line."""
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    missing = re.match(r"no column ('[^']*')", text)
    if missing:
        return (f"the {kind} figures read the column {missing.group(1)}, which this run did not record "
                f"(figures = {kind!r} of the experiment)")
    return f"{type(exc).__name__}: {text}".splitlines()[0]


def _plain_file_name(name: str) -> bool:
    return bool(name) and not name.startswith(".") and os.sep not in name and "\0" not in name \
        and name not in (".", "..") and len(name) <= 200


def _write_marker(folder: Path, experiment: str, names: list[str]) -> None:
    data = {"written_by": "cosim run", "experiment": experiment, "files": sorted(set(names))}
    tmp = folder / f".{RUN_MARKER}.{os.getpid()}"
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, folder / RUN_MARKER)


def typed_parameters(run: Run) -> dict[str, Any]:
    """The experiment's parameter values as the FMUs got them (``--set`` strings converted to the
    variable's type: ``"10"`` -> 10.0 for a Real); a value given by name (a Trajectory shape) keeps it."""
    out = {}
    for qname, value in run.experiment.parameters.items():
        typed = run.parameters_set.get(qname, value)
        out[qname] = value if isinstance(value, str) and not isinstance(typed, str) and not _numeric(value) \
            else typed
    return out


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return text.strip().lower() in ("true", "false")
    return True


def _target(out: Path | str) -> Path:
    """The folder a run writes, absolute, symbolic links resolved (so its lock is one file)."""
    target = Path(os.path.realpath(out))
    if target.parent == target:
        raise OutputError(f"{str(out)!r} is the root folder: give a folder for the results")
    return target


def run_folder_files(out: Path | str) -> set[str] | None:
    """The names of the files a run wrote into ``out`` (its :data:`RUN_MARKER`'s list), or None
    when ``out`` is no run's folder. A folder written before the marker existed is recognised by
    its ``metrics.json`` (a run's: experiment, status and provenance)."""
    out = Path(out)
    try:
        data = json.loads((out / RUN_MARKER).read_text(encoding="utf-8"))
    except FileNotFoundError:
        data = None
    except (OSError, ValueError):
        return None
    if data is not None:
        files = data.get("files") if isinstance(data, dict) else None
        if not (isinstance(files, list) and all(isinstance(f, str) and f not in ("", ".", "..") and os.sep not in f
                                                and "\0" not in f for f in files)):
            return None
        return set(files)
    try:
        legacy = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not (isinstance(legacy, dict) and {"experiment", "status", "provenance"} <= set(legacy)):
        return None
    with os.scandir(out) as entries:
        return {e.name for e in entries if e.name in _LEGACY_FILES or e.name.endswith(".png")}


def check_replaceable(out: Path | str) -> None:
    """OutputError unless ``out`` is missing, empty, or a run's folder (:func:`run_folder_files`)
    holding only the files that run wrote."""
    out = Path(out)
    if not os.path.lexists(out):
        return
    if not out.is_dir():
        raise OutputError(f"{str(out)!r} is not a folder")
    with os.scandir(out) as it:
        entries = [(e.name, e.is_file(follow_symlinks=False)) for e in it]
    if not entries:
        return
    known = run_folder_files(out) or set()
    foreign = sorted(name + ("" if is_file else "/") for name, is_file in entries
                     if not is_file or (name not in known and name != RUN_MARKER))
    if foreign:
        shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise OutputError(f"{str(out)!r} holds files that are not a run's results ({shown}): a run replaces "
                          "the whole folder, so give a new or empty folder, or one a run wrote "
                          f"(a run's folder lists its files in {RUN_MARKER})")


def _swap_into_place(new: Path, target: Path) -> None:
    """Make ``new`` the folder ``target`` (its old contents removed) with one atomic exchange; where
    ``target`` cannot be renamed (a mount point: EBUSY, EXDEV), replace its files one by one."""
    if os.path.lexists(target):
        os.chmod(new, target.stat().st_mode & 0o7777)
        check_replaceable(target)                    # nothing foreign appeared there during the run
        try:
            if not _exchange(new, target):
                aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-{os.getpid()}-", dir=target.parent))
                try:
                    os.rename(target, aside / "old")
                except OSError:
                    os.rmdir(aside)
                    raise
                os.rename(new, target)
                new = aside
        except OSError as exc:
            if exc.errno not in (errno.EBUSY, errno.EXDEV):
                raise
            _replace_files(new, target)
            return
        shutil.rmtree(new, ignore_errors=True)       # now the old folder
    else:
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(new, 0o777 & ~mask)
        os.rename(new, target)


def _replace_files(new: Path, target: Path) -> None:
    """Move the files of ``new`` into the folder ``target`` one by one, each atomically (a temporary
    name in ``target``, then a rename over the old file), and remove the older run's other files.

    Killed part way, ``target`` holds old and new files, and a marker listing both: the next run
    into it recognises them as a run's and replaces them.
    """
    old = run_folder_files(target) or set()
    names = sorted(p.name for p in new.iterdir() if p.name != RUN_MARKER)
    temporary = {name: f".{name}.partial-{os.getpid()}" for name in names}
    _write_marker(target, "(being replaced)", [*old, *names, *temporary.values()])
    for name in names:
        tmp = target / temporary[name]
        try:
            os.replace(new / name, tmp)
        except OSError as exc:
            if exc.errno != errno.EXDEV:
                raise
            shutil.copyfile(new / name, tmp)
        os.replace(tmp, target / name)
    for name in old - set(names) - {RUN_MARKER}:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(target / name)
    try:
        os.replace(new / RUN_MARKER, target / RUN_MARKER)
    except OSError as exc:
        if exc.errno != errno.EXDEV:
            raise
        shutil.copyfile(new / RUN_MARKER, target / f".{RUN_MARKER}.{os.getpid()}")
        os.replace(target / f".{RUN_MARKER}.{os.getpid()}", target / RUN_MARKER)


_RENAME_EXCHANGE, _AT_FDCWD = 2, -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2); False where the system cannot."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    renameat2.restype = ctypes.c_int
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EPERM):   # file system or kernel without it
        return False
    raise OSError(err, os.strerror(err), str(b))


@contextlib.contextmanager
def output_lock(out: Path | str, *, replaceable: bool = True) -> Iterator[Path]:
    """Hold ``.NAME.lock`` beside the output folder for a run; OutputError if another run holds it.

    With ``replaceable`` (a run's folder) it also refuses (OutputError) a folder
    :func:`write_outputs` would not replace; a sweep or a study, which write their own files
    into the folder, pass False. Yields the folder's resolved path. The lock file is removed
    when the run ends; one left by a killed run is harmless (the kernel drops a dead process's
    lock), and what a killed run left beside the folder is removed
    (:func:`cosim.leftovers.remove_dead_beside`).
    """
    out = _target(out)
    made = []                                         # parents made for the lock, removed if nothing is written
    for folder in reversed([out.parent, *out.parent.parents]):
        if not folder.exists():
            try:
                folder.mkdir()
            except FileExistsError:
                continue
            except OSError as exc:
                raise OutputError(f"{str(out)!r}: cannot make the folder {str(folder)!r} "
                                  f"({exc.strerror or exc})") from None
            made.append(folder)
    try:
        with _locked(out, replaceable):
            yield out
    finally:
        if not os.path.lexists(out):
            for folder in reversed(made):
                with contextlib.suppress(OSError):
                    folder.rmdir()


@contextlib.contextmanager
def _locked(out: Path, replaceable: bool = True) -> Iterator[None]:
    lock = out.parent / f".{out.name}.lock"
    for _ in range(10):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise OutputError(f"{str(out)!r}: cannot make the lock file {str(lock)!r} "
                              f"({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            os.close(fd)
            by = f" (pid {holder})" if holder.isdigit() else ""
            raise OutputError(f"{str(out)!r} is in use by another run{by}: wait for it to end, "
                              "or give another folder") from None
        try:                                          # the lock file may have been removed meanwhile
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    else:                                             # pragma: no cover - ten lost races
        raise OutputError(f"{str(out)!r}: cannot take the lock file {str(lock)!r}")
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        remove_dead_beside(out)
        if replaceable:
            check_replaceable(out)
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)                           # while locked: a waiting run then finds the path gone
        os.close(fd)


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM before the run (e.g. during the build): nothing was run."""

    def __init__(self, signum: int):
        self.signum = signum
        self.name = signal.Signals(signum).name
        super().__init__(f"interrupted by {self.name}")


class RunInterrupted(CoSimulationError):
    """A stop request between steps; the master keeps the partial result in ``result``."""

    def __init__(self, reason: str, time: float):
        super().__init__("master", "interrupt", time, "interrupted", [f"{reason} received"])
        self.reason = reason
        self.args = (f"interrupted at t = {time:.9g} s by {reason}",)

    def __str__(self) -> str:
        return self.args[0]


class StopSignals:
    """While active (``with``): SIGINT and SIGTERM stop the run instead of killing the process.

    Outside :meth:`deferred` a signal raises :class:`Interrupted` at once (no FMU code runs
    there). Inside, the handler only records it (a Python exception raised while FMU code
    runs would become fmi2Fatal) and :meth:`pending` tells the run to stop; a second signal
    ends the process at once, as without these handlers. The first signal prints ``note``
    of the innermost :meth:`deferred`. The previous handlers are
    restored on leaving; a signal that was ignored (SIG_IGN) stays ignored. In a thread
    other than the main one nothing is installed. ``load_polars``: import polars first (which
    writes large result files), so that its SIGINT hook is behind these handlers.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, load_polars: bool = True):
        self.signum: int | None = None
        self.load_polars = load_polars
        self._notes: list[str] = []
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            # polars (which writes result.csv) puts a SIGINT handler of its own in front of Python's
            # when first imported, and then aborts its writing with KeyboardInterrupt: imported
            # here, before ours, it never sees the signal (a short run's result.csv is written
            # without it: load_polars False)
            if self.load_polars:
                with contextlib.suppress(ImportError):
                    import polars  # noqa: F401
            for sig in self.SIGNALS:
                previous = signal.getsignal(sig)
                if previous is signal.SIG_IGN:
                    continue
                self._previous[sig] = previous
                signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    @contextlib.contextmanager
    def deferred(self, note: str = "stopping after the current steps and writing the partial result"
                 ) -> Iterator["StopSignals"]:
        """FMU code may run in here: a signal only marks the run to stop (and prints ``note``)."""
        self._notes.append(note)
        try:
            yield self
        finally:
            self._notes.pop()

    def _handle(self, signum, frame) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        if not self._notes:
            raise Interrupted(signum)
        name = signal.Signals(signum).name
        if first:                                     # os.write: a print here could re-enter stderr's buffer
            os.write(2, f"\ncosim: {name}: {self._notes[-1]} (send it again to stop at once)\n".encode())
            return
        os.write(2, f"\ncosim: {name} again: stopping at once, nothing written\n".encode())
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)

    def pending(self) -> str | None:
        """The name of the signal received (``"SIGTERM"``), or None."""
        return signal.Signals(self.signum).name if self.signum is not None else None

    @property
    def exit_code(self) -> int | None:
        """128 + the signal number (130 for SIGINT, 143 for SIGTERM), or None."""
        return 128 + self.signum if self.signum is not None else None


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
    if hasattr(x, "item"):                            # a numpy scalar
        return x.item()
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
