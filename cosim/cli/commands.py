"""``cosim``: build the FMUs, list and run the experiments.

    cosim build [--fmi 2|3|2,3] [--out DIR]
    cosim build-fmu PATH.py:CLASS [--fmi 2|3|2,3] [--out DIR]
    cosim list [FILE.toml ...]
    cosim run EXPERIMENT|FILE.toml|FILE.ssp|FILE.fmu [--set COMPONENT.NAME=VALUE ...] [--input FILE.csv]
              [--controller CHOICE] [--start-time T]
              [--stop-time T] [--step-size H] [--output-interval T] [--output-variables A.x,B.y]
              [--fmi-logging] [--algorithm gauss-seidel|jacobi] [--order A,B,C] [--fmi 2|3] [--out DIR] [--plot]
    cosim sweep EXPERIMENT [--grid C.N=V1,V2 ...] [--sample C.N=DIST:A:B ... --samples N --seed S]
                [--set C.N=V ...] [--controller CHOICE] [--workers N | --scheduler ADDRESS] [--stop-time T]
                [--output-interval T] [--timeout SECONDS] [--out DIR]
    cosim study {belt,hold,piezo,all} [--out DIR] [--workers N | --scheduler ADDRESS]
    cosim tune EXPERIMENT|FILE --controller NAME --objective METRIC [--limit METRIC<=X ...] [--budget N]
               [--seed S] [--params NAME=LO:HI,...] [--workers N | --scheduler ADDRESS] [--stop-time T] [--out DIR]
    cosim study controllers --experiment EXPERIMENT|FILE.toml|FILE.ssp [--out DIR] [--workers N]
    cosim study pareto --experiment EXPERIMENT|FILE.toml|FILE.ssp [--points N] [--conditions nominal,load5,coarse]
                [--controllers paper,pid,bl-smc,frozen] [--load C.N=FACTOR] [--encoder C.N=FACTOR] [--stop-time T]
    cosim export-ssp EXPERIMENT FILE.ssp [--set COMPONENT.NAME=VALUE ...] [--stop-time T]
    cosim info EXPERIMENT|FMU|FILE.fmu [--fmus DIR]
    cosim identify FMU_OR_PATH --input NAME --output NAME [--amplitude U] [--duration T]
    cosim host-env
    cosim compare A.csv B.csv [--columns A.x,B.y] [--rtol R] [--atol A]
    cosim cache {info,clear}

Bad input gives one line on stderr and exit code 2 (``--debug``, before or after the
command, shows the traceback). The options of ``run`` follow ``fmpy simulate``'s names.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import errno
import math
import os
import sys
import tempfile
import traceback
from pathlib import Path

__all__ = ["main"]


class UsageError(Exception):
    """Bad command-line input."""


class _Parser(argparse.ArgumentParser):
    """argparse's parser, its refusals in one line (``cosim: error: ...``, exit 2) with where to get help."""

    def error(self, message):
        self.exit(2, f"cosim: error: {message} (see {self.prog} --help)\n")


def _parse_sets(items) -> dict[str, str]:
    overrides = {}
    for item in items or ():
        name, eq, value = item.partition("=")
        if not eq or "." not in name or not value:
            raise UsageError(f"--set {item!r}: expected COMPONENT.NAME=VALUE, e.g. BeltDrive.m_load=10")
        name = name.strip()
        if name in overrides:
            raise UsageError(f"--set {name} is given twice ({overrides[name]!r} and {value.strip()!r}): "
                             "give each name once")
        overrides[name] = value.strip()
    return overrides


def _fmi_versions(args) -> tuple[int, ...]:
    """``--fmi 2|3|2,3``: the FMI versions to build."""
    from cosim.fmus.fmi3 import fmi_versions
    try:
        return fmi_versions(args.fmi)
    except ValueError as exc:
        raise UsageError(f"--fmi {exc}") from None


def _cmd_build(args) -> int:
    from cosim.fmus.build import FMU_SOURCES, build_all
    from cosim.fmus.fmi3 import build_all3
    from cosim.runs.runner import Interrupted, StopSignals
    versions = _fmi_versions(args)
    built, kept = [], []
    # SIGINT/SIGTERM: stop once the FMU being built is written (its temporary folders removed)
    with StopSignals(load_polars=False) as signals, signals.deferred("stopping once the FMU being built is written"):
        for name in FMU_SOURCES:
            for version in versions:
                b, k = build_all(args.out, [name]) if version == 2 else \
                    build_all3(Path(args.out) / "fmi3", [name], args.out)
                built += b
                kept += k
            if signals.pending():
                raise Interrupted(signals.signum)
    for path in built:
        print(path)
    for path in kept:
        print(f"{path}: kept, not built by this project (move it away to have it built)", file=sys.stderr)
    return 0


def _cmd_list(args) -> int:
    """The built-in experiments, then those of the files given (each checked against the schema)."""
    from cosim.systems.experiments import BUILT_IN_DIR, EXPERIMENTS, ExperimentFileError, load_experiment
    rows = [(name, f"{exp.stop_time:g} s", exp.description) for name, exp in EXPERIMENTS.items()]
    for path in args.files or ():
        try:
            exp = load_experiment(path)
        except ExperimentFileError as exc:
            raise UsageError(str(exc)) from None
        rows.append((path, f"{exp.stop_time:g} s", f"{exp.name}: {exp.description}"))
    width = max(len(r[0]) for r in rows)
    for i, (name, stop, text) in enumerate(rows):
        if i == len(EXPERIMENTS):
            print("experiment files:")
        print(f"{name:<{width}}  {stop:>5}  {text}")
    print(f"(built-in experiment files: {BUILT_IN_DIR}; run a file of your own with cosim run FILE.toml)")
    return 0


def _format(value: float) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _cmd_run(args) -> int:
    """Run, then write the results (atomically; partial ones too) and say how it ended.

    Exit 0 for a complete run, 1 for one an FMU stopped part way, 128 + the signal (130 for
    SIGINT, 143 for SIGTERM) for one a signal stopped (its partial result is written), 2 for
    bad input or an output folder in use by another run (nothing runs).
    """
    from cosim.runs.runner import (OutputError, ProgressBar, StopSignals, output_lock, profile_lines, run_experiment,
                              stream_file_for, write_outputs)

    if args.step_size is not None and not (math.isfinite(args.step_size) and args.step_size > 0):
        raise UsageError(f"--step-size {args.step_size!r}: give a communication step in seconds > 0")
    exp = _experiment(args.experiment, args.controller, step=args.step_size, start_time=args.start_time,
                      stop_time=args.stop_time)
    if args.stop_time is not None and not (math.isfinite(args.stop_time) and args.stop_time > 0):
        raise UsageError(f"--stop-time {args.stop_time!r}: must be > 0 and finite (a time in seconds)")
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
    if args.fmi == "3":                          # the project's FMUs as their FMI 3.0 builds (fmus/fmi3/)
        from cosim.fmus.fmi3 import with_fmi3_builds
        exp = replace(exp, fmus=with_fmi3_builds(exp.fmus, args.fmus))
    overrides = _parse_sets(args.set)
    inputs = _input_file(args.input)
    record_every = _record_every(args, exp)
    output_variables = _output_variables(args.output_variables)
    out = _writable(args.out or Path("results") / exp.name)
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


def _record_every(args, exp) -> int:
    """The master's ``record_every`` for ``--output-interval`` (a whole multiple of the experiment's step)."""
    if args.output_interval is None:
        return 1
    from cosim.master.loop import ConfigurationError
    from cosim.master.budget import record_every_for
    try:
        return record_every_for(args.output_interval, exp.step)
    except ConfigurationError as exc:
        raise UsageError(str(exc).replace("output interval", "--output-interval", 1)) from None


def _input_file(path: str | None):
    """``--input FILE.csv``: the input file as read (cosim.systems.inputs), its columns checked at the run."""
    if path is None:
        return None
    from cosim.systems.inputs import InputFileError, read_input_file
    try:
        return read_input_file(path)
    except InputFileError as exc:
        raise UsageError(str(exc)) from None


def _experiment(name: str, controller: str | None, step: float | None = None, start_time: float | None = None,
                stop_time: float | None = None):
    """The named experiment (or file), with its controller swapped for ``--controller`` (cosim.studies.swaps)."""
    from cosim.systems.experiments import ExperimentFileError, get_experiment

    try:
        exp = get_experiment(name, step=step, start_time=start_time, stop_time=stop_time)
    except KeyError as exc:
        raise UsageError(exc.args[0]) from None
    except ExperimentFileError as exc:
        raise UsageError(str(exc)) from None
    if controller is None:
        return exp
    from cosim.studies.swaps import apply_controller
    try:
        return apply_controller(exp, controller)
    except (KeyError, ValueError) as exc:
        raise UsageError(f"--controller {controller!r}: {exc.args[0] if exc.args else exc}") from None


def _writable(out) -> Path:
    """``out`` if it is a folder that can be made and written there; creates nothing (bad input
    found later leaves no empty folder behind): the probe is a folder made and removed in ``out``
    or in its nearest existing parent."""
    out = Path(out)
    try:
        existing = out
        while not existing.exists() and existing.parent != existing:
            existing = existing.parent
        if not existing.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, f"{str(existing)!r} is not a folder")
        tempfile.TemporaryDirectory(prefix=".cosim-write-test-", dir=existing).cleanup()
    except OSError as exc:
        raise UsageError(f"--out {str(out)!r}: cannot write there ({exc.strerror or exc})") from None
    return out


@contextlib.contextmanager
def _holding(out: Path):
    """The lock of a sweep's or a study's output folder (the one of ``cosim run``: ``.DIR.lock``
    beside it); a folder in use by another run, sweep or study is refused in one line."""
    from cosim.runs.runner import OutputError, output_lock

    with contextlib.ExitStack() as held:
        try:
            held.enter_context(output_lock(out, replaceable=False))
        except OutputError as exc:
            raise UsageError(f"--out {exc}") from None
        yield


def _cmd_sweep(args) -> int:
    from cosim.sweeps import sweep as sw

    exp = _experiment(args.experiment, args.controller)
    if args.stop_time is not None and not (math.isfinite(args.stop_time) and args.stop_time > 0):
        raise UsageError(f"--stop-time {args.stop_time!r}: must be > 0 and finite (a time in seconds)")
    _check_workers(args)
    if (args.samples is not None or args.seed is not None) and not args.sample:
        raise UsageError("--samples and --seed need at least one --sample")
    try:
        samples = (10 if args.samples is None else args.samples) if args.sample else None
        sw.check_point_count(args.grid or (), samples)
        grid = sw.grid_points(args.grid) if args.grid else None
        sample = sw.sample_points(args.sample, samples, args.seed or 0) if args.sample else None
        points = sw.combine_points(grid, sample)
        fixed = _parse_sets(args.set)
        sw.check_fixed(fixed, points)
        sw.check_names(exp, list(fixed) + list(points[0]), args.fmus)
    except sw.SweepError as exc:
        raise UsageError(str(exc)) from None
    if args.timeout is not None and not args.timeout > 0:
        raise UsageError(f"--timeout {args.timeout!r}: must be a number of seconds > 0")
    record_every = _record_every(args, exp)
    out = _writable(args.out or Path("results") / f"sweep-{exp.name}")
    stream = out / "sweep.csv"                       # rows as they finish: an interrupted sweep keeps them
    from cosim.runs.runner import StopSignals
    # on Dask the runs are in the workers: here SIGTERM, like Ctrl-C, stops the sweep at once (the Dask
    # cluster and the temporary folders are removed, the finished rows kept); serial runs are in this
    # process, in FMU code, where Ctrl-C stays Python's own
    signals = StopSignals() if args.workers or args.scheduler else contextlib.nullcontext()
    with _holding(out):
        try:
            sw.clear_outputs(out)                    # the folder describes one sweep: no older figures or runs/
        except sw.SweepError as exc:
            raise UsageError(f"--out {exc}") from None
        return _sweep_into(args, sw, exp, points, fixed, record_every, out, stream, signals)


def _sweep_into(args, sw, exp, points, fixed, record_every, out: Path, stream: Path, signals) -> int:
    """The sweep's runs, table and figures, holding its folder's lock."""
    kept: dict[int, tuple[str | None, str | None]] = {}
    try:
        with signals:
            rows = sw.sweep(exp, points, fixed=fixed, stop_time=args.stop_time, workers=args.workers,
                            scheduler=args.scheduler, fmu_dir=args.fmus, timeout=args.timeout,
                            record_every=record_every, stream=stream,
                            keep=out / "runs" if args.keep_results else None,
                            on_result=lambda i, r: kept.__setitem__(i, (r.folder, r.folder_error)))
    except sw.SweepError as exc:                     # no scheduler answered, or not one
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        if stream.is_file():
            with stream.open(newline="") as f:
                kept = max(0, sum(1 for _ in csv.reader(f)) - 1)
            print(f"cosim: sweep interrupted: the {kept} of {len(points)} runs that finished are in {stream}",
                  file=sys.stderr)
        raise
    files = sw.write_table(rows, out, "sweep", title=f"sweep of {exp.name}")
    failed = sum(r["status"] != "ok" for r in rows)
    timed_out = sum(r["status"] == "timeout" for r in rows)
    wall = sum(r["wall_s"] for r in rows if r["wall_s"] == r["wall_s"])
    print(f"{exp.name}: {len(rows)} runs, {failed} failed" + (f" ({timed_out} timed out)" if timed_out else "")
          + f", {wall:.1f} s of run wall time")
    print(f"table in {files['csv']} and {files['md']}")
    if args.keep_results:
        _report_run_folders(out / "runs", kept, len(rows))
    if args.plot:
        _sweep_figures(args, sw, exp.with_parameters(fixed), rows, out)
    return 1 if failed == len(rows) else 0


def _report_run_folders(runs: Path, kept: dict, count: int) -> None:
    """Say where the runs' folders are, and which could not be written (or are not on this machine)."""
    from cosim.sweeps.sweep import run_folder_name

    missing = {i: why for i, (folder, why) in kept.items() if folder is None}
    elsewhere = sorted(i for i, (folder, _) in kept.items() if folder is not None and not Path(folder).is_dir())
    written = len(kept) - len(missing) - len(elsewhere)
    print(f"run folders in {runs}/ ({written} of {count}, {run_folder_name(0, count)}/ to "
          f"{run_folder_name(count - 1, count)}/ as the table's run: result.csv, result.csv-metadata.json, "
          "metrics.json)")
    if missing:
        i = min(missing)
        print(f"cosim: warning: {len(missing)} run folder{'s' if len(missing) > 1 else ''} not written "
              f"(run {i}: {missing[i]})", file=sys.stderr)
    if elsewhere:
        print(f"cosim: warning: {len(elsewhere)} run folders were written on the workers' machines, not here "
              f"(run {elsewhere[0]}): --keep-results with --scheduler needs a folder the workers share", file=sys.stderr)


def _sweep_figures(args, sw, exp, rows, out: Path) -> None:
    """The sweep's figures beside its table; one that cannot be drawn is a warning line, the table kept."""
    from cosim.analysis import figures_sweep

    axes = {n: "grid" for n in (sw.parse_grid(g)[0] for g in args.grid or ())}
    axes.update({n: "sample" for n in (sw.parse_sample(x)[0] for x in args.sample or ())})
    log_axes = [sw.parse_sample(x)[0] for x in args.sample or () if sw.parse_sample(x)[1] == "loguniform"]
    before = {p.name for p in out.glob("*.png")}
    try:
        units = figures_sweep.variable_units(exp, args.fmus)
        drawn = figures_sweep.sweep_figures(rows, exp, axes, out, units=units, log_axes=log_axes)
    except Exception as exc:                         # noqa: BLE001 - any failure: one line, the table kept
        for p in out.glob("*.png"):
            if p.name not in before:
                with contextlib.suppress(OSError):
                    p.unlink()
        why = str(exc) if type(exc) is ValueError else f"{type(exc).__name__}: {exc}"
        print(f"cosim: warning: no sweep figures drawn: {(why.splitlines() or [''])[0]}", file=sys.stderr)
        return
    sw.write_marker(out, drawn.values())
    print(f"figures in {out}/ ({', '.join(sorted(p.name for p in drawn.values()))})")


def _cmd_tune(args) -> int:
    """``cosim tune``: a seeded search over the controller's gains (cosim.studies.gain_search); exit 1 when no
    trial was feasible."""
    from cosim.studies import gain_search as gs
    from cosim.analysis.metrics import metric_names
    from cosim.studies.swaps import controller_component, project_fmu

    exp = _experiment(args.experiment, args.controller)
    if args.stop_time is not None and not (math.isfinite(args.stop_time) and args.stop_time > 0):
        raise UsageError(f"--stop-time {args.stop_time!r}: must be > 0 and finite (a time in seconds)")
    _check_workers(args)
    try:
        component, _ = controller_component(exp)
        limits = [gs.parse_limit(spec, metric_names(exp)) for spec in args.limit or ()]
        ranges = gs.parse_params(args.params, project_fmu(exp.fmus[component])) if args.params else None
        gs.check_search(exp, objective=args.objective, limits=limits, budget=args.budget, batch=args.batch,
                        ranges=ranges, stop_time=args.stop_time)
    except ValueError as exc:                         # GainSearchError, or no single controller to tune
        raise UsageError(str(exc)) from None
    out = _writable(args.out or Path("results") / f"tune-{exp.name}")
    header = (f"cosim tune {exp.name}: {args.budget} trials minimising {args.objective}"
              + (f" with {', '.join(map(str, limits))}" if limits else "") + f", seed {args.seed}"
              + (f", stop time {args.stop_time:g} s" if args.stop_time is not None else ""))
    from cosim.runs.runner import StopSignals
    from cosim.sweeps.sweep import write_table

    def batch_done(rows):                             # the table so far: an interrupted search keeps it
        write_table(rows, out, "trials")
        gs.progress_line(rows, args.budget, args.objective)
    # as in cosim sweep: on Dask, SIGTERM like Ctrl-C stops the search at once
    signals = StopSignals() if args.workers or args.scheduler else contextlib.nullcontext()
    with _holding(out):
        try:
            with signals:
                result = gs.gain_search(exp, objective=args.objective, limits=limits, budget=args.budget,
                                        seed=args.seed, ranges=ranges, batch=args.batch, stop_time=args.stop_time,
                                        workers=args.workers, scheduler=args.scheduler, fmu_dir=args.fmus,
                                        on_batch=batch_done)
        except ValueError as exc:                     # no Dask scheduler answered there, or not one
            raise UsageError(str(exc)) from None
        except KeyboardInterrupt:
            if (out / "trials.csv").is_file():
                print(f"cosim: search interrupted: the trials of the finished batches are in {out / 'trials.csv'}",
                      file=sys.stderr)
            raise
        files = gs.write_results(result, out, args.objective, limits, header)
    print(header)
    print(gs.short_table(result.rows, result, args.objective, limits, gs.SHOWN))
    if len(result.rows) > gs.SHOWN:
        print(f"({len(result.rows) - gs.SHOWN} more trials in {files['md']})")
    print(gs.summary_line(result, args.objective, limits))
    print(f"trials in {files['csv']} and {files['md']}" + (f"; best gains in {files['toml']}" if "toml" in files else ""))
    return 0 if result.best is not None else 1


def _cmd_study(args) -> int:
    from cosim.studies import swaps as studies

    _check_workers(args)
    stop = args.stop_time
    if stop is not None and not (math.isfinite(stop) and stop > 0):
        raise UsageError(f"--stop-time {stop!r}: give a time in seconds > 0")
    if stop is not None and args.study in ("hold", "all") and stop <= studies.HOLD_START:
        raise UsageError(f"--stop-time {stop:g}: the hold study measures from t = {studies.HOLD_START:g} s on: "
                         f"give a stop time > {studies.HOLD_START:g} s")
    if args.rig and args.study not in ("hold", "all"):
        raise UsageError(f"--rig is for the hold study: cosim study hold --rig {args.rig[0]}")
    if args.study in ("controllers", "pareto") and args.experiment is None:
        raise UsageError(f"cosim study {args.study} --experiment EXPERIMENT|FILE.toml|FILE.ssp: the {args.study} "
                         "study needs --experiment")
    if args.study not in ("controllers", "pareto") and args.experiment is not None:
        raise UsageError(f"--experiment is for the controllers and pareto studies: cosim study {args.study} "
                         "takes none")
    pareto_only = [o for o in ("points", "conditions", "controllers", "load", "encoder")
                   if getattr(args, o) is not None]
    if pareto_only and args.study != "pareto":
        raise UsageError(f"--{pareto_only[0]} is for the pareto study: cosim study pareto --experiment ...")
    out = _writable(args.out or Path("results") / "studies")
    with _holding(out):
        return _study_into(args, studies, stop, out)


def _study_into(args, studies, stop, out: Path) -> int:
    """The study's runs and tables, holding its folder's lock."""
    kw = dict(workers=args.workers, scheduler=args.scheduler, fmu_dir=args.fmus)
    if stop is not None:
        kw["stop_time"] = stop
    if args.study == "pareto":
        return _pareto_into(args, stop, out, kw)
    if args.study == "controllers":
        exp = _experiment(args.experiment, None)
        rows = studies.controllers_study(exp, out, **kw)
        bad = sum(r["status"] != "ok" for r in rows)
        print(f"controllers: {out / 'controllers.md'} ({len(rows)} runs, {bad} failed)")
        if bad:
            print(f"error: {bad} of {len(rows)} study runs failed (the table says which and why)", file=sys.stderr)
        return 1 if bad else 0
    names = ("belt", "hold", "piezo") if args.study == "all" else (args.study,)
    runs = failed = 0
    for name in names:
        if name == "belt":
            rows = studies.belt_study(out, **kw)
        elif name == "hold":
            rows = studies.hold_study(out, **kw, **({"rigs": tuple(args.rig)} if args.rig else {}))
        else:
            rows = studies.piezo_study(out, **kw)
            if rows is None:
                print("piezo study skipped: the experiments piezo-sigmoid and piezo-sine do not exist yet")
                continue
        bad = sum(r["status"] != "ok" for r in rows)
        runs, failed = runs + len(rows), failed + bad
        print(f"{name}: {out / (name + '.md')} ({len(rows)} runs, {bad} failed)")
    if failed:
        print(f"error: {failed} of {runs} study runs failed (the tables say which and why)", file=sys.stderr)
        return 1
    return 0


def _factor_option(option: str, text: str | None) -> tuple[str, float] | None:
    """``--load``/``--encoder COMPONENT.NAME=FACTOR`` as (name, factor)."""
    if text is None:
        return None
    name, sep, value = text.partition("=")
    try:
        factor = float(value)
    except ValueError:
        factor = math.nan
    if not sep or "." not in name or not (math.isfinite(factor) and factor > 0):
        raise UsageError(f"{option} {text!r}: give COMPONENT.NAME=FACTOR, a plant parameter and a number > 0")
    return name, factor


def _pareto_into(args, stop, out: Path, kw: dict) -> int:
    """The pareto study's runs, table and figures, holding its folder's lock."""
    from cosim.studies import pareto

    exp = _experiment(args.experiment, None)
    lists = {o: [x.strip() for x in getattr(args, o).split(",") if x.strip()] if getattr(args, o) else None
             for o in ("conditions", "controllers")}
    try:
        rows = pareto.pareto_study(exp, out, points=5 if args.points is None else args.points,
                                   conditions=lists["conditions"] or pareto.CONDITIONS,
                                   controllers=lists["controllers"] or tuple(pareto.KNOBS),
                                   load=_factor_option("--load", args.load),
                                   encoder=_factor_option("--encoder", args.encoder), **kw)
    except pareto.ParetoError as exc:
        raise UsageError(str(exc)) from None
    bad = sum(r["status"] != "ok" for r in rows)
    figures = ", ".join(sorted(p.name for p in out.glob("pareto-*.png")))
    print(f"pareto: {out / 'pareto.md'} ({len(rows)} runs, {bad} failed); figures {figures}")
    if bad == len(rows):
        print(f"error: all {len(rows)} pareto runs failed (the table says why)", file=sys.stderr)
        return 1
    return 0


#: the end of ``cosim run --help``: a lone FMU's defaults (fmpy simulate's rule) and the input file
LONE_FMU_HELP = """\
FILE.fmu runs alone: its component is named after the FMU's modelIdentifier, the columns are
COMPONENT.VARIABLE, every output of every type is recorded, and there are no channels (no metrics).
Its times are fmpy simulate's: start = --start-time, else the DefaultExperiment's startTime, else 0;
stop = --stop-time, else stopTime, else start + 1; step = --step-size, else stepSize, else fmpy's
automatic step for stop - start (10^(round(log10(stop - start)) - 3), times 5, 4 or 2 for 2500, 2000
or 1000 steps or more, divided by 5, 4 or 2 for 200, 250 or 500 steps or fewer). Unlike fmpy
simulate, a stepSize that makes more than 1000 steps is kept (give --output-interval for fewer rows).
--input FILE.csv: a header row time,NAME,... (NAME: COMPONENT.VARIABLE, or for a lone FMU the
variable's name) and one row per time [s], times never decreasing (a repeated time is a jump). As in
fmpy, continuous Real inputs are interpolated linearly, discrete ones (Integer, Boolean, String,
Enumeration, discrete Real) hold the last row at or before t; the first row holds before it, the last
after it. Values are set at each communication point, before the step from it."""

#: --workers of sweep and study: one meaning, one help text, one error
WORKERS_HELP = "worker processes of the local Dask cluster (default 2; 0 = serial, in this process, no Dask)"


def _check_workers(args) -> None:
    if args.scheduler is None and args.workers < 0:
        raise UsageError(f"--workers {args.workers!r}: give a whole number >= 1, or 0 to run serially "
                         "in this process (no Dask)")


def _cmd_cache(args) -> int:
    """``cosim cache info``: the SSP cache's and the FMU cache's folders, entries and sizes;
    ``cosim cache clear``: empty them (what a running process uses is kept)."""
    from cosim.caches import FMU_CACHE, SSP_CACHE
    from cosim.master.budget import _bytes

    for cache, what in ((SSP_CACHE, "archives' FMUs"), (FMU_CACHE, "extracted FMUs")):
        if args.action == "clear":
            removed, kept = cache.clear()
            print(f"{cache.root}: removed {len(removed)} {what}"
                  + (f"; kept {len(kept)} in use by a running process" if kept else ""))
            continue
        entries = cache.entries()
        print(f"{cache.root}: {len(entries)} {what}, {_bytes(sum(e[1] for e in entries))} "
              f"(at most {_bytes(cache.limit())}, ${cache.variable}: the least recently used are removed "
              "past it)")
    return 0


def _cmd_export_ssp(args) -> int:
    from cosim.hosts.ssp import export_ssp_command

    _experiment(args.experiment, None)
    if args.stop_time is not None and not (math.isfinite(args.stop_time) and args.stop_time > 0):
        raise UsageError(f"--stop-time {args.stop_time!r}: must be > 0 and finite (a time in seconds)")
    return export_ssp_command(args.experiment, args.file, _parse_sets(args.set), stop_time=args.stop_time,
                              fmu_dir=args.fmus)


def _cmd_info(args) -> int:
    from cosim.runs.info import info_lines
    print("\n".join(info_lines(args.target, args.fmus)))
    return 0


def _cmd_identify(args) -> int:
    """``cosim identify``: a plant FMU's input gain GB from two open-loop runs (cosim.systems.tuning.estimate_gb)."""
    from cosim.systems.tuning import estimate_gb
    try:
        est = estimate_gb(args.fmu, args.input, args.output, amplitude=args.amplitude, duration=args.duration)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    (u1, u2), (a1, a2), (t0, t1) = est.amplitudes, est.accelerations, est.window
    print(f"GB = {est.GB:.6g} {est.unit}")
    print(f"  from {args.output} with {args.input} held at {u1:g} and {u2:g}: accelerations {a1:.6g} and "
          f"{a2:.6g}, fitted over {t0:g} to {t1:g} s")
    return 0


def _cmd_build_fmu(args) -> int:
    """``cosim build-fmu PATH.py:CLASS``: a user's FMU class (an fmu_runtime.FmuShell) as a self-contained FMU."""
    from cosim.fmus.build import build_fmu, source_from_spec
    from cosim.fmus.fmi3 import build_fmu3
    versions = _fmi_versions(args)
    try:
        source = source_from_spec(args.source)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    for version in versions:
        try:
            path = build_fmu(source, args.out) if version == 2 else \
                build_fmu3(source, Path(args.out) / "fmi3", args.out)
        except (ValueError, RuntimeError, SyntaxError) as exc:
            raise UsageError(f"{args.source}: {exc}") from None
        print(path)
    return 0


def _cmd_compare(args) -> int:
    """``cosim compare A.csv B.csv``: a per-column table; exit 0 when they agree, 1 when not."""
    from cosim.testing.assertions import compare_command
    for option in ("rtol", "atol"):
        value = getattr(args, option)
        if not (math.isfinite(value) and value >= 0):
            raise UsageError(f"--{option} {value!r}: give a tolerance >= 0")
    for path in (args.actual, args.reference):
        if not Path(path).is_file():
            raise UsageError(f"{path!r}: no such result file")
    try:
        return compare_command(args.actual, args.reference, args.columns, args.rtol, args.atol)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _cmd_host_env(args) -> int:
    from cosim.hosts.libcosim import host_env_command
    return host_env_command()


def _disk_full(args) -> str:
    """The line for a full disk (polars' and zipfile's errors name no file): where, and what was kept."""
    target = getattr(args, "file", None) or getattr(args, "out", None)
    if target is None and args.command == "run":
        with contextlib.suppress(Exception):
            target = Path("results") / _experiment(args.experiment, args.controller).name
    kept = {"run": f"nothing of this run was written ({'the folder' if target else 'its output folder'} is as it "
                   "was before the run)",
            "build": "the FMUs written before are kept, whole",
            "export-ssp": "nothing was written"}.get(args.command, "what was written before is kept")
    where = f" for {str(target)!r}" if target else ""
    return f"no space left on the device{where}: {kept}; free some space and run it again"


def _negative_values(argv: list[str]) -> list[str]:
    """``--start-time -1e-3`` as ``--start-time=-1e-3``: argparse takes a value starting with ``-``
    for an option unless it looks like ``-1`` or ``-0.5``; a number is a value."""
    out: list[str] = []
    for arg in argv:
        if out and out[-1].startswith("--") and "=" not in out[-1] and arg.startswith("-") and arg != "--":
            try:
                float(arg)
            except ValueError:
                pass
            else:
                out[-1] = f"{out[-1]}={arg}"
                continue
        out.append(arg)
    return out


def _reader_gone(stream) -> bool:
    """Whether ``stream`` is a pipe whose reading end is closed (``cosim info X | head``)."""
    import select
    try:
        poll = select.poll()
        poll.register(stream.fileno(), select.POLLOUT)
        return any(events & select.POLLERR for _, events in poll.poll(0))
    except (AttributeError, OSError, ValueError):
        return False


#: top-level module of an optional dependency -> the project's extra that installs it (pyproject.toml)
EXTRAS = {"dask": "sweep", "distributed": "sweep", "optuna": "tune", "tomli_w": "tune",
          "libcosimpy": "interop", "fmu_manipulation_toolbox": "interop"}


def _missing_extra(exc: BaseException) -> str | None:
    """The extra to install when ``exc`` is the import of an optional dependency that is not installed."""
    if not isinstance(exc, ModuleNotFoundError) or not exc.name:
        return None
    return EXTRAS.get(exc.name.split(".")[0])


def main(argv=None) -> int:
    try:
        code = _main(argv)
        sys.stdout.flush()                           # a closed pipe shows here, not at exit
        return code
    except BrokenPipeError:
        if not _reader_gone(sys.stdout):
            raise
        # the reader of stdout has gone: stop quietly, as Unix tools do (128 + SIGPIPE); what is
        # still buffered goes nowhere (Python's recipe: docs.python.org/3/library/signal.html)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13


def _main(argv=None) -> int:
    parser = _Parser(prog="cosim", description="Sliding-mode neuro-controller co-simulation")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    from cosim import __version__
    parser.add_argument("--version", action="version", version=f"cosim {__version__}")
    # --debug after the command too (``cosim run X --debug``); SUPPRESS keeps the main one's value
    debug = _Parser(add_help=False)
    debug.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)

    def command(name: str, **kw) -> argparse.ArgumentParser:
        return sub.add_parser(name, parents=[debug], **kw)
    fmi_help = "FMI versions to build: 2, 3 or 2,3 (default 2; FMI 3.0 FMUs go to OUT/fmi3/)"
    p = command("build", help="build all FMUs")
    p.add_argument("--fmi", default="2", help=fmi_help)
    p.add_argument("--out", default=None, help="folder for the FMUs (default fmus/)")
    p = command("list", help="list the built-in experiments (and check experiment files)")
    p.add_argument("files", nargs="*", metavar="FILE.toml", help="experiment files to list after the built-in ones")
    p = command("run", help="run an experiment, or one FMU alone", epilog=LONE_FMU_HELP,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", help="a built-in experiment (cosim list), an experiment file FILE.toml, an SSP "
                   "archive FILE.ssp or an FMI 2.0 co-simulation FMU FILE.fmu (run alone, as fmpy simulate does)")
    p.add_argument("--set", action="append", metavar="COMPONENT.NAME=VALUE", help="override a parameter")
    p.add_argument("--input", default=None, metavar="FILE.csv",
                   help="values of unconnected inputs over time, in fmpy's input CSV format (see below)")
    p.add_argument("--start-time", type=float, default=None,
                   help="start time [s] (default the experiment's, 0; an FMU's: see below)")
    p.add_argument("--stop-time", type=float, default=None, help="stop time [s] (an FMU's default: see below)")
    p.add_argument("--step-size", type=float, default=None, metavar="H",
                   help="communication step [s] (default the experiment's, 1e-4; an FMU's: see below)")
    p.add_argument("--output-interval", type=float, default=None, metavar="T",
                   help="record every T seconds, a whole multiple of the step (default: every step)")
    p.add_argument("--output-variables", default=None, metavar="A.x,B.y",
                   help="the columns of result.csv (default every output; the metrics' columns are recorded "
                        "for the metrics either way)")
    p.add_argument("--fmi-logging", action="store_true", help="print the FMUs' warnings and errors as they log them")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default=None,
                   help="coupling (default the experiment's; an SSP archive's: gauss-seidel)")
    p.add_argument("--fmi", choices=("2", "3"), default="2",
                   help="run the project's FMUs as their FMI 2.0 or FMI 3.0 builds (default 2; FMU files as they are)")
    p.add_argument("--order", default=None, metavar="A,B,C",
                   help="Gauss-Seidel stepping order (default the experiment's; an SSP archive's: its components')")
    p.add_argument("--out", default=None, help="output folder (default results/EXPERIMENT)")
    p.add_argument("--plot", action="store_true", help="write the figures as PNG")
    p.add_argument("--profile", action="store_true", help="time every FMI call and print the breakdown")
    p.add_argument("--fmus", default=None, help="folder of the FMUs (default fmus/; built when missing)")
    p.add_argument("--controller", default=None, metavar="CHOICE",
                   help="swap the controller: paper, paper-raw, frozen, pid, bl-smc, paper-leak, paper-dead-zone")
    p = command("sweep", help="run an experiment over a grid or a random sample of parameters, on Dask")
    p.add_argument("experiment", help="a built-in experiment (cosim list), an experiment file FILE.toml or an SSP archive FILE.ssp")
    p.add_argument("--grid", action="append", metavar="COMPONENT.NAME=V1,V2,...", help="values of one axis")
    p.add_argument("--sample", action="append", metavar="COMPONENT.NAME=DIST:A:B",
                   help="uniform:LO:HI, loguniform:LO:HI, normal:MEAN:SD, int:LO:HI or choice:A|B; with --grid, "
                        "every sampled point runs at every grid point (a name on one of them only)")
    p.add_argument("--samples", type=int, default=None, help="number of random points (default 10)")
    p.add_argument("--seed", type=int, default=None, help="seed of the random sample (default 0)")
    p.add_argument("--set", action="append", metavar="COMPONENT.NAME=VALUE",
                   help="override at every point (a name that is not a --grid or --sample axis)")
    p.add_argument("--controller", default=None, metavar="CHOICE", help="swap the controller (as for run)")
    p.add_argument("--workers", type=int, default=2, help=WORKERS_HELP)
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="use a running Dask scheduler instead")
    p.add_argument("--stop-time", type=float, default=None, help="stop time [s]")
    p.add_argument("--output-interval", type=float, default=None, metavar="T",
                   help="record every T seconds, a whole multiple of the step (default: every step)")
    p.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                   help="wall-time limit of each run: a run past it is a row with status timeout")
    p.add_argument("--out", default=None, help="output folder (default results/sweep-EXPERIMENT)")
    p.add_argument("--plot", action="store_true",
                   help="a figure per swept parameter, the headline metrics against it (PNG, beside the table)")
    p.add_argument("--keep-results", action="store_true",
                   help="each run's folder (result.csv, its metadata, metrics.json) as OUT/runs/NNNN, NNNN the table's run")
    p.add_argument("--fmus", default=None, help="folder of the FMUs (default fmus/; built when missing)")
    p = command("study", help="robustness studies, and the pareto study of error against effort: "
                                 "paper's law against the baselines")
    p.add_argument("study", choices=("belt", "hold", "piezo", "all", "controllers", "pareto"))
    p.add_argument("--experiment", default=None, metavar="EXPERIMENT",
                   help="controllers and pareto studies: the experiment (built-in, FILE.toml or FILE.ssp)")
    p.add_argument("--points", type=int, default=None, help="pareto: knob values per controller (default 5)")
    p.add_argument("--conditions", default=None, metavar="nominal,load5,coarse",
                   help="pareto: plant conditions (default all three)")
    p.add_argument("--controllers", default=None, metavar="paper,pid,bl-smc,frozen",
                   help="pareto: controllers whose knob is scaled (default all four)")
    p.add_argument("--load", default=None, metavar="COMPONENT.NAME=FACTOR",
                   help="pareto: the load5 condition's parameter and factor (the belt's: BeltDrive.m_load=5)")
    p.add_argument("--encoder", default=None, metavar="COMPONENT.NAME=FACTOR",
                   help="pareto: the coarse condition's parameter and factor (the belt's: BeltDrive.encoder_cpr=0.1)")
    p.add_argument("--rig", action="append", choices=("belt", "piezo"),
                   help="hold study: this rig only (repeatable; default both)")
    p.add_argument("--stop-time", type=float, default=None,
                   help="end every run at this time [s] (default: each experiment's; hold: 20 s, must be > 3 s)")
    p.add_argument("--out", default=None, help="output folder (default results/studies)")
    p.add_argument("--workers", type=int, default=2, help=WORKERS_HELP)
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="use a running Dask scheduler instead")
    p.add_argument("--fmus", default=None, help="folder of the FMUs (default fmus/; built when missing)")
    p = command("tune", help="search the controller's gains (Optuna, each trial a run on Dask), seeded")
    p.add_argument("experiment", help="a built-in experiment (cosim list), an experiment file FILE.toml or an SSP archive FILE.ssp")
    p.add_argument("--controller", default=None, metavar="CHOICE",
                   help="the controller whose gains are searched (as for run; default the experiment's own)")
    p.add_argument("--objective", required=True, metavar="METRIC", help="the metric minimised, e.g. e_rms")
    p.add_argument("--limit", action="append", metavar="METRIC<=X",
                   help="a bound on a metric (<= or >=); a trial past it is infeasible (repeatable)")
    p.add_argument("--budget", type=int, default=40, help="number of trials (runs; default 40)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampler (default 0)")
    p.add_argument("--batch", type=int, default=4,
                   help="trials asked at a time and run in parallel (default 4; with seed and budget it fixes the table)")
    p.add_argument("--params", default=None, metavar="NAME=LO:HI,...",
                   help="search exactly these controller parameters over these log-uniform ranges "
                        "(default: the controller's gains around the experiment's values)")
    p.add_argument("--workers", type=int, default=2, help=WORKERS_HELP)
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="use a running Dask scheduler instead")
    p.add_argument("--stop-time", type=float, default=None, help="stop time [s] of every trial")
    p.add_argument("--out", default=None, help="output folder (default results/tune-EXPERIMENT)")
    p.add_argument("--fmus", default=None, help="folder of the FMUs (default fmus/; built when missing)")
    p = command("export-ssp", help="write an experiment as an SSP 1.0 archive")
    p.add_argument("experiment", help="a built-in experiment (cosim list), an experiment file FILE.toml or an SSP archive FILE.ssp")
    p.add_argument("file", help="the .ssp file to write")
    p.add_argument("--set", action="append", metavar="COMPONENT.NAME=VALUE", help="override a parameter")
    p.add_argument("--stop-time", type=float, default=None, help="stop time [s] of the DefaultExperiment")
    p.add_argument("--fmus", default=None, help="folder of the FMUs (default fmus/; built when missing)")
    p = command("info", help="every parameter of an experiment or an FMU: default, unit, range, description")
    p.add_argument("target", help="an experiment (or FILE.toml), a project FMU's name, or a path to a .fmu file")
    p.add_argument("--fmus", default=None, help="folder of the FMUs (default fmus/; built when missing)")
    p = command("cache", help="the SSP and FMU caches (the FMUs of the SSP archives run, the FMUs extracted): "
                                "their sizes, or empty them")
    p.add_argument("action", choices=("info", "clear"))
    command("host-env", help="print the environment a C host needs for these FMUs")
    p = command("build-fmu", help="build an FMU class of one's own (PATH.py:CLASS, an fmu_runtime.FmuShell)")
    p.add_argument("source", metavar="PATH.py:CLASS", help="the module file and the FMU class in it")
    p.add_argument("--fmi", default="2", help=fmi_help)
    p.add_argument("--out", default=None, help="folder for the FMU (default ./fmus)")
    p = command("compare", help="compare two result CSV files column by column (exit 1 when they differ)")
    p.add_argument("actual", metavar="A.csv", help="a result (result.csv of a run)")
    p.add_argument("reference", metavar="B.csv", help="the reference: its columns and time points are compared")
    p.add_argument("--columns", default=None, metavar="A.x,B.y", help="only these columns (default: the reference's)")
    p.add_argument("--rtol", type=float, default=1e-9, help="relative tolerance (default 1e-9)")
    p.add_argument("--atol", type=float, default=0.0, help="absolute tolerance, in each column's unit (default 0)")
    p = command("identify", help="input gain GB of a plant FMU from two open-loop steps (cosim.systems.tuning)")
    p.add_argument("fmu", metavar="FMU_OR_PATH", help="a project FMU's name or a path to a .fmu file")
    p.add_argument("--input", required=True, help="the plant's input (held at U, then U/2)")
    p.add_argument("--output", required=True, help="the plant's position output")
    p.add_argument("--amplitude", type=float, default=1.0, metavar="U", help="held input U (default 1)")
    p.add_argument("--duration", type=float, default=0.05, metavar="T", help="length of each run [s] (default 0.05)")
    args = parser.parse_args(_negative_values(sys.argv[1:] if argv is None else list(argv)))
    from cosim.fmus.build import DEFAULT_OUT
    if getattr(args, "out", None) is None and args.command == "build":
        args.out = DEFAULT_OUT
    if getattr(args, "out", None) is None and args.command == "build-fmu":
        args.out = Path.cwd() / "fmus"
    if args.command in ("run", "export-ssp", "sweep", "study", "tune", "info") and args.fmus is None:
        args.fmus = DEFAULT_OUT
    try:
        for option in ("out", "fmus"):           # Path("") would be the current folder
            if getattr(args, option, None) == "":
                raise UsageError(f"--{option} '': give a folder")
            if getattr(args, option, None) is not None and Path(getattr(args, option)).is_file():
                raise UsageError(f"--{option} {str(getattr(args, option))!r} is a file: give a folder")
        return {"build": _cmd_build, "list": _cmd_list, "run": _cmd_run, "export-ssp": _cmd_export_ssp,
                "sweep": _cmd_sweep, "study": _cmd_study, "tune": _cmd_tune, "info": _cmd_info,
                "host-env": _cmd_host_env, "identify": _cmd_identify, "compare": _cmd_compare,
                "build-fmu": _cmd_build_fmu, "cache": _cmd_cache}[args.command](args)
    except KeyboardInterrupt as exc:                 # SIGINT; cosim.runs.runner.Interrupted: a signal before a run
        if args.debug:
            traceback.print_exc()
        signum = getattr(exc, "signum", 2)
        print(f"cosim: interrupted by {getattr(exc, 'name', 'SIGINT')}", file=sys.stderr)
        return 128 + signum
    except Exception as exc:
        if isinstance(exc, BrokenPipeError) and _reader_gone(sys.stdout):
            raise                                    # stdout's reader has gone: main() stops quietly
        from cosim.systems.experiments import ExperimentFileError
        from cosim.master.loop import ConfigurationError
        if args.debug:
            traceback.print_exc()
        if isinstance(exc, OSError) and (exc.errno == errno.ENOSPC or "(os error 28)" in str(exc)):
            print(f"cosim: error: {_disk_full(args)}", file=sys.stderr)
            return 2
        extra = _missing_extra(exc)
        if extra is not None:
            print(f"cosim: error: {args.command} needs {exc.name}, which is not installed: install the "
                  f"project's {extra!r} extra (pip install \"sliding-mode-neuro-fmi[{extra}]\")", file=sys.stderr)
            return 2
        if isinstance(exc, (UsageError, ConfigurationError, ExperimentFileError, KeyError, OSError)):
            msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
            print(f"cosim: error: {msg}", file=sys.stderr)
            return 2
        print(f"cosim: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
