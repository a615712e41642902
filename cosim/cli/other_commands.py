"""The commands besides run, sweep, tune and study: build, build-fmu, list, info, cache, export-ssp,
identify, compare, host-env."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from cosim.cli.errors import UsageError
from cosim.cli.options import check_stop_time, experiment_arg, fmi_versions_arg, parse_sets, sample_clock_arg

__all__ = ["cmd_build", "cmd_list", "cmd_cache", "cmd_export_ssp", "cmd_info", "cmd_identify", "cmd_build_fmu",
           "cmd_compare", "cmd_host_env"]


def cmd_build(args) -> int:
    """``cosim build``: every project FMU into ``--out``; a signal stops it once the FMU being built is written."""
    from cosim.fmus.build import build_all
    from cosim.fmus.fmi3 import CLOCK_DIR, build_all3
    from cosim.fmus.sources import FMU_SOURCES
    from cosim.runs.signals import Interrupted, StopSignals
    versions = fmi_versions_arg(args)
    clocked = sample_clock_arg(args, versions)
    folder3 = CLOCK_DIR if clocked else "fmi3"
    built, kept = [], []
    # SIGINT/SIGTERM: stop once the FMU being built is written (its temporary folders removed)
    with StopSignals(load_polars=False) as signals, signals.deferred("stopping once the FMU being built is written"):
        for name in FMU_SOURCES:
            for version in versions:
                b, k = build_all(args.out, [name]) if version == 2 else \
                    build_all3(Path(args.out) / folder3, [name], args.out, clocked)
                built += b
                kept += k
            if signals.pending():
                raise Interrupted(signals.signum)
    for path in built:
        print(path)
    for path in kept:
        print(f"{path}: kept, not built by this project (move it away to have it built)", file=sys.stderr)
    return 0


def cmd_list(args) -> int:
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


def cmd_cache(args) -> int:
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


def cmd_export_ssp(args) -> int:
    """``cosim export-ssp``: an experiment as an SSP 1.0 archive (cosim.hosts.ssp)."""
    from cosim.hosts.ssp import export_ssp_command

    experiment_arg(args.experiment, None)
    check_stop_time(args.stop_time)
    return export_ssp_command(args.experiment, args.file, parse_sets(args.set), stop_time=args.stop_time,
                              fmu_dir=args.fmus)


def cmd_info(args) -> int:
    """``cosim info``: every parameter of an experiment or an FMU (cosim.runs.info)."""
    from cosim.runs.info import info_lines
    print("\n".join(info_lines(args.target, args.fmus)))
    return 0


def cmd_identify(args) -> int:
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


def cmd_build_fmu(args) -> int:
    """``cosim build-fmu PATH.py:CLASS``: a user's FMU class (an fmu_runtime.FmuShell) as a self-contained FMU."""
    from cosim.fmus.build import build_fmu
    from cosim.fmus.fmi3 import CLOCK_DIR, build_fmu3
    from cosim.fmus.sources import source_from_spec
    versions = fmi_versions_arg(args)
    clocked = sample_clock_arg(args, versions)
    try:
        source = source_from_spec(args.source)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    for version in versions:
        try:
            path = build_fmu(source, args.out) if version == 2 else \
                build_fmu3(source, Path(args.out) / (CLOCK_DIR if clocked else "fmi3"), args.out, clocked)
        except (ValueError, RuntimeError, SyntaxError) as exc:
            raise UsageError(f"{args.source}: {exc}") from None
        print(path)
    return 0


def cmd_compare(args) -> int:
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


def cmd_host_env(args) -> int:
    """``cosim host-env``: the environment a C host needs for these FMUs (cosim.hosts.libcosim)."""
    from cosim.hosts.c_host import host_env_command
    return host_env_command()
