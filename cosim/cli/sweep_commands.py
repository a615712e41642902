"""``cosim sweep``, ``cosim tune`` and ``cosim study``: many runs of an experiment, on Dask, into one folder."""

from __future__ import annotations

import contextlib
import csv
import math
import sys
from pathlib import Path

from cosim.cli.errors import UsageError
from cosim.cli.options import (check_stop_time, check_workers, experiment_arg, holding, parse_sets,
                               record_every_arg, writable)

__all__ = ["cmd_sweep", "cmd_tune", "cmd_study"]


def cmd_sweep(args) -> int:
    """``cosim sweep``: the runs of a grid or a sample of parameters, their table (and figures); exit 1 when
    every run failed."""
    from cosim.sweeps import points as sp
    from cosim.sweeps.outputs import clear_outputs
    from cosim.sweeps.points import SweepError

    exp = experiment_arg(args.experiment, args.controller)
    check_stop_time(args.stop_time)
    check_workers(args)
    if (args.samples is not None or args.seed is not None) and not args.sample:
        raise UsageError("--samples and --seed need at least one --sample")
    try:
        samples = (10 if args.samples is None else args.samples) if args.sample else None
        sp.check_point_count(args.grid or (), samples)
        grid = sp.grid_points(args.grid) if args.grid else None
        sample = sp.sample_points(args.sample, samples, args.seed or 0) if args.sample else None
        points = sp.combine_points(grid, sample)
        fixed = parse_sets(args.set)
        sp.check_fixed(fixed, points)
        sp.check_names(exp, list(fixed) + list(points[0]), args.fmus)
    except SweepError as exc:
        raise UsageError(str(exc)) from None
    if args.timeout is not None and not args.timeout > 0:
        raise UsageError(f"--timeout {args.timeout!r}: must be a number of seconds > 0")
    record_every = record_every_arg(args, exp)
    out = writable(args.out or Path("results") / f"sweep-{exp.name}")
    stream = out / "sweep.csv"                       # rows as they finish: an interrupted sweep keeps them
    from cosim.runs.signals import StopSignals
    # on Dask the runs are in the workers: here SIGTERM, like Ctrl-C, stops the sweep at once (the Dask
    # cluster and the temporary folders are removed, the finished rows kept); serial runs are in this
    # process, in FMU code, where Ctrl-C stays Python's own
    signals = StopSignals() if args.workers or args.scheduler else contextlib.nullcontext()
    with holding(out):
        try:
            clear_outputs(out)                       # the folder describes one sweep: no older figures or runs/
        except SweepError as exc:
            raise UsageError(f"--out {exc}") from None
        return _sweep_into(args, exp, points, fixed, record_every, out, stream, signals)


def _sweep_into(args, exp, points, fixed, record_every, out: Path, stream: Path, signals) -> int:
    """The sweep's runs, table and figures, holding its folder's lock."""
    from cosim.sweeps.outputs import write_table
    from cosim.sweeps.points import SweepError
    from cosim.sweeps.sweep import sweep

    kept: dict[int, tuple[str | None, str | None]] = {}
    try:
        with signals:
            rows = sweep(exp, points, fixed=fixed, stop_time=args.stop_time, workers=args.workers,
                         scheduler=args.scheduler, fmu_dir=args.fmus, timeout=args.timeout,
                         record_every=record_every, stream=stream,
                         keep=out / "runs" if args.keep_results else None,
                         on_result=lambda i, r: kept.__setitem__(i, (r.folder, r.folder_error)))
    except SweepError as exc:                     # no scheduler answered, or not one
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        if stream.is_file():
            with stream.open(newline="") as f:
                kept = max(0, sum(1 for _ in csv.reader(f)) - 1)
            print(f"cosim: sweep interrupted: the {kept} of {len(points)} runs that finished are in {stream}",
                  file=sys.stderr)
        raise
    files = write_table(rows, out, "sweep", title=f"sweep of {exp.name}")
    failed = sum(r["status"] != "ok" for r in rows)
    timed_out = sum(r["status"] == "timeout" for r in rows)
    wall = sum(r["wall_s"] for r in rows if r["wall_s"] == r["wall_s"])
    print(f"{exp.name}: {len(rows)} runs, {failed} failed" + (f" ({timed_out} timed out)" if timed_out else "")
          + f", {wall:.1f} s of run wall time")
    print(f"table in {files['csv']} and {files['md']}")
    if args.keep_results:
        _report_run_folders(out / "runs", kept, len(rows))
    if args.plot:
        _sweep_figures(args, exp.with_parameters(fixed), rows, out)
    return 1 if failed == len(rows) else 0


def _report_run_folders(runs: Path, kept: dict, count: int) -> None:
    """Say where the runs' folders are, and which could not be written (or are not on this machine)."""
    from cosim.sweeps.outputs import run_folder_name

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


def _sweep_figures(args, exp, rows, out: Path) -> None:
    """The sweep's figures beside its table; one that cannot be drawn is a warning line, the table kept."""
    from cosim.analysis import figures_sweep
    from cosim.sweeps.outputs import write_marker
    from cosim.sweeps.points import parse_grid, parse_sample

    axes = {n: "grid" for n in (parse_grid(g)[0] for g in args.grid or ())}
    axes.update({n: "sample" for n in (parse_sample(x)[0] for x in args.sample or ())})
    log_axes = [parse_sample(x)[0] for x in args.sample or () if parse_sample(x)[1] == "loguniform"]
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
    write_marker(out, drawn.values())
    print(f"figures in {out}/ ({', '.join(sorted(p.name for p in drawn.values()))})")


def cmd_tune(args) -> int:
    """``cosim tune``: a seeded search over the controller's gains (cosim.studies.gain_search); exit 1 when no
    trial was feasible."""
    from cosim.studies import gain_search as gs
    from cosim.analysis.metrics import metric_names
    from cosim.studies.swaps import controller_component, project_fmu

    exp = experiment_arg(args.experiment, args.controller)
    check_stop_time(args.stop_time)
    check_workers(args)
    try:
        component, _ = controller_component(exp)
        limits = [gs.parse_limit(spec, metric_names(exp)) for spec in args.limit or ()]
        ranges = gs.parse_params(args.params, project_fmu(exp.fmus[component])) if args.params else None
        gs.check_search(exp, objective=args.objective, limits=limits, budget=args.budget, batch=args.batch,
                        ranges=ranges, stop_time=args.stop_time)
    except ValueError as exc:                         # GainSearchError, or no single controller to tune
        raise UsageError(str(exc)) from None
    out = writable(args.out or Path("results") / f"tune-{exp.name}")
    header = (f"cosim tune {exp.name}: {args.budget} trials minimising {args.objective}"
              + (f" with {', '.join(map(str, limits))}" if limits else "") + f", seed {args.seed}"
              + (f", stop time {args.stop_time:g} s" if args.stop_time is not None else ""))
    from cosim.runs.signals import StopSignals
    from cosim.sweeps.outputs import write_table

    def batch_done(rows):                             # the table so far: an interrupted search keeps it
        write_table(rows, out, "trials")
        gs.progress_line(rows, args.budget, args.objective)
    # as in cosim sweep: on Dask, SIGTERM like Ctrl-C stops the search at once
    signals = StopSignals() if args.workers or args.scheduler else contextlib.nullcontext()
    with holding(out):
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


def cmd_study(args) -> int:
    """``cosim study``: a robustness, controllers or pareto study's runs and tables; exit 1 when runs failed."""
    from cosim.studies import swaps as studies

    check_workers(args)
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
    out = writable(args.out or Path("results") / "studies")
    with holding(out):
        return _study_into(args, studies, stop, out)


def _study_into(args, studies, stop, out: Path) -> int:
    """The study's runs and tables, holding its folder's lock."""
    kw = dict(workers=args.workers, scheduler=args.scheduler, fmu_dir=args.fmus)
    if stop is not None:
        kw["stop_time"] = stop
    if args.study == "pareto":
        return _pareto_into(args, stop, out, kw)
    if args.study == "controllers":
        exp = experiment_arg(args.experiment, None)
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

    exp = experiment_arg(args.experiment, None)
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
