"""Run an experiment from its data: build missing FMUs, co-simulate, judge (:func:`run_experiment`, :func:`run_on`).

The run's result is a :class:`cosim.runs.run.Run`; its files are written by
:func:`cosim.runs.outputs.write_outputs` into a folder :mod:`cosim.runs.folders` locks and
replaces; SIGINT and SIGTERM stop it between steps (:mod:`cosim.runs.signals`). Those names
are importable from here too.
"""

from __future__ import annotations

import contextlib
import glob
import os
from pathlib import Path
from typing import Any, Callable

from cosim.analysis.metrics import columns_needed, compute_metrics
from cosim.fmus.build import resolve_fmus
from cosim.fmus.sources import DEFAULT_OUT
from cosim.master.coupling import InputSignals
from cosim.master.loop import CoSimulationError, ConfigurationError, Master
from cosim.master.opening import _open_fmu as open_fmu      # the master's own reading of an FMU (cached)
from cosim.master.result import CsvStream, Result
from cosim.runs.folders import (RUN_FILES, RUN_MARKER, OutputError, _target, check_replaceable,  # noqa: F401
                                output_lock, run_folder_files)
from cosim.runs.outputs import write_outputs  # noqa: F401
from cosim.runs.progress import ProgressBar, profile_lines  # noqa: F401
from cosim.runs.provenance import column_info, provenance, start_software
from cosim.runs.run import Run, RunFailed
from cosim.runs.signals import Interrupted, RunInterrupted, StopSignals
from cosim.systems.experiments import Experiment, get_experiment
from cosim.systems.inputs import FileInputs, InputTable

__all__ = ["run_experiment", "run_on", "stream_file_for",
           # defined in the modules named above, importable from here too
           "Run", "RunFailed", "write_outputs", "ProgressBar", "profile_lines", "StopSignals", "Interrupted",
           "RunInterrupted", "OutputError", "output_lock", "RUN_FILES", "RUN_MARKER", "run_folder_files",
           "check_replaceable"]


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
    start_software()                                   # git's answers for provenance, while the run goes on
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
