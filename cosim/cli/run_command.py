"""``cosim run``: one experiment, SSP archive or FMU run, its results written, its metrics printed."""

from __future__ import annotations

import contextlib
import math
import os
import sys
from pathlib import Path

from cosim.cli.errors import UsageError
from cosim.cli.options import check_stop_time, experiment_arg, parse_sets, record_every_arg, sample_clock_arg, writable

__all__ = ["cmd_run"]


def _format(value: float) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def cmd_run(args) -> int:
    """Run, then write the results (atomically; partial ones too) and say how it ended.

    Exit 0 for a complete run, 1 for one an FMU stopped part way, 128 + the signal (130 for
    SIGINT, 143 for SIGTERM) for one a signal stopped (its partial result is written), 2 for
    bad input or an output folder in use by another run (nothing runs).
    """
    from cosim.runs.folders import OutputError, output_lock
    from cosim.runs.outputs import write_outputs
    from cosim.runs.progress import ProgressBar, profile_lines
    from cosim.runs.runner import run_experiment, stream_file_for
    from cosim.runs.signals import StopSignals

    if args.step_size is not None and not (math.isfinite(args.step_size) and args.step_size > 0):
        raise UsageError(f"--step-size {args.step_size!r}: give a communication step in seconds > 0")
    exp = experiment_arg(args.experiment, args.controller, step=args.step_size, start_time=args.start_time,
                      stop_time=args.stop_time)
    check_stop_time(args.stop_time)
    start = exp.start_time if args.start_time is None else args.start_time
    if not math.isfinite(start):
        raise UsageError(f"--start-time {start!r}: give a finite time in seconds")
    stop = exp.stop_time if args.stop_time is None else args.stop_time
    if not stop > start:
        raise UsageError(f"--start-time {start:g}: must be before the stop time {stop:g} s"
                         + (" (or give --stop-time)" if args.stop_time is None else ""))
    from dataclasses import replace
    if args.algorithm is not None:
        exp = replace(exp, algorithm=args.algorithm)
    if args.order is not None:
        exp = replace(exp, order=tuple(c.strip() for c in args.order.split(",")))
    sample_clock_arg(args, (int(args.fmi),), several=False)
    if args.fmi == "3":                          # the project's FMUs as their FMI 3.0 builds (fmus/fmi3/, fmi3-clock/)
        from cosim.fmus.fmi3 import with_fmi3_builds
        exp = replace(exp, fmus=with_fmi3_builds(exp.fmus, args.fmus, args.sample_clock))
    overrides = parse_sets(args.set)
    inputs = _input_file(args.input)
    record_every = record_every_arg(args, exp)
    output_variables = _output_variables(args.output_variables)
    out = writable(args.out or Path("results") / exp.name)
    draw = None
    if args.plot and args.controller is not None:
        from cosim.studies.swaps import draw_run_figures as draw
    # result.csv is formatted beside the run by polars (cosim.master.result.CsvStream); on one thread, so
    # that on a machine of few cores it leaves the simulation its core (unless the user set it;
    # no effect once polars is imported)
    os.environ.setdefault("POLARS_MAX_THREADS", "1")
    stream = None
    try:
        with output_lock(out), StopSignals(load_polars=_many_rows(start, stop, exp.step, record_every)) as signals, \
                signals.deferred("stopping once the results are written"):
            stream = stream_file_for(out)              # result.csv, written while the run goes on
            run = run_experiment(exp, overrides, stop_time=args.stop_time, fmu_dir=args.fmus,
                                 progress=ProgressBar(), profile=args.profile, signals=signals,
                                 record_every=record_every, start_time=start,
                                 output_variables=output_variables, fmi_logging=args.fmi_logging,
                                 stream_to=stream, figures=args.plot, check=False, inputs=inputs)
            if run.error and len(run.result) == 0 and not run.interrupted:
                raise UsageError(run.error)            # refused before the first step: bad input, nothing computed
            files = write_outputs(run, out, plot=args.plot, draw=draw)
    except OutputError as exc:
        raise UsageError(f"--out {exc}") from None
    finally:
        if stream is not None:
            with contextlib.suppress(OSError):
                stream.unlink()                        # moved into place, unless the run or the write failed
    width = max((len(k) for k in run.metrics), default=10)
    print(f"{run.experiment.name}: {run.experiment.description}")
    bare = not (run.experiment.channels or run.experiment.controls or run.experiment.weights)
    if not run.metrics and bare:
        print("  no channels, so no metrics: result.csv holds every output"
              + ("; --plot draws no figures" if args.plot else ""))
    for key, value in run.metrics.items():
        reason = run.reasons.get(key)
        print(f"  {key:<{width}}  {_format(value)}" + (f"  ({reason})" if reason else ""))
    r = run.result
    print(f"wall time {r.wall_time:.2f} s for {r.simulated_time:.3f} s simulated: "
          f"real-time factor {r.real_time_factor:.2f}")
    for line in profile_lines(r):
        print(line)
    if run.error is None and r.status != "ok" and not run.interrupted:
        print(f"the run ended before its stop time, {r.status}")     # an FMU ended the simulation
    print(f"results in {out}/ ({', '.join(sorted(p.name for p in files.values()))})")
    if args.plot and run.figures and run.figures.get("error"):
        print(f"cosim: warning: no figures drawn: {run.figures['error']}", file=sys.stderr)
    if signals.signum is not None:
        what = run.status if run.interrupted else f"{signals.pending()} received after the last step"
        print(f"cosim: {what}; results written", file=sys.stderr)
        return signals.exit_code
    if run.error:
        print(f"error: run failed part way: {run.error}", file=sys.stderr)
        return 1
    return 0


def _many_rows(start: float, stop: float, step: float, record_every: int) -> bool:
    """Whether a run records enough rows for polars to write result.csv (cosim.master.result.SMALL_WRITE):
    a short run's is written in Python, without importing polars (0.15 s, 40 MiB)."""
    from cosim.master.result import SMALL_WRITE

    return (stop - start) / step / record_every > SMALL_WRITE / 100     # rows of about 100 columns


def _output_variables(text: str | None) -> list[str] | None:
    """``--output-variables A.x,B.y``: the columns of result.csv (time is always written)."""
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise UsageError(f"--output-variables {text!r}: give COMPONENT.VARIABLE names separated by commas")
    bad = [n for n in names if n != "time" and n.count(".") < 1]
    if bad:
        raise UsageError(f"--output-variables: {', '.join(map(repr, bad))} is not of the form COMPONENT.VARIABLE")
    return [n for n in dict.fromkeys(names) if n != "time"]



def _input_file(path: str | None):
    """``--input FILE.csv``: the input file as read (cosim.systems.inputs), its columns checked at the run."""
    if path is None:
        return None
    from cosim.systems.inputs import InputFileError, read_input_file
    try:
        return read_input_file(path)
    except InputFileError as exc:
        raise UsageError(str(exc)) from None
