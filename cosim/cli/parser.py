"""The ``cosim`` command's parser: every subcommand and its options (:func:`build_parser`)."""

from __future__ import annotations

import argparse

__all__ = ["build_parser", "command_in", "negative_values", "LONE_FMU_HELP", "WORKERS_HELP"]


class _Parser(argparse.ArgumentParser):
    """argparse's parser, its refusals in one line (``cosim: error: ...``, exit 2) with where to get help."""

    def error(self, message):
        self.exit(2, f"cosim: error: {message} (see {self.prog} --help)\n")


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


class _Unused:
    """The parser of a command that is not the one run: its options are not made (``cosim --help``
    lists the commands by their help only)."""

    def add_argument(self, *args, **kwargs) -> None:
        pass


def command_in(argv: list[str]) -> str | None:
    """The command ``argv`` names: its first word not starting with ``-`` (the options before a command
    take no value), or None."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of ``cosim`` and of every one of its commands; with ``only``, of that command's options
    only (every command is still a choice, with its help: making all the options costs a start 15 ms)."""
    parser = _Parser(prog="cosim", description="Sliding-mode neuro-controller co-simulation")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    from cosim import __version__
    parser.add_argument("--version", action="version", version=f"cosim {__version__}")
    # --debug after the command too (``cosim run X --debug``); SUPPRESS keeps the main one's value
    debug = _Parser(add_help=False)
    debug.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)

    def command(name: str, **kw) -> argparse.ArgumentParser | _Unused:
        if only is not None and name != only:
            sub.add_parser(name, help=kw.get("help"))
            return _Unused()
        return sub.add_parser(name, parents=[debug], **kw)
    fmi_help = "FMI versions to build: 2, 3 or 2,3 (default 2; FMI 3.0 FMUs go to OUT/fmi3/)"
    clock_help = ("the FMI 3.0 builds of the sampled controllers with their sample period as an FMI 3.0 input "
                  "clock (event mode), into OUT/fmi3-clock/ with the other FMUs' plain FMI 3.0 builds")
    p = command("build", help="build all FMUs")
    p.add_argument("--fmi", default="2", help=fmi_help)
    p.add_argument("--sample-clock", action="store_true", help=clock_help)
    p.add_argument("--out", default=None, help="folder for the FMUs (default fmus/)")
    p = command("list", help="list the built-in experiments (and check experiment files)")
    p.add_argument("files", nargs="*", metavar="FILE.toml", help="experiment files to list after the built-in ones")
    p = command("run", help="run an experiment, or one FMU alone", epilog=LONE_FMU_HELP,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", help="a built-in experiment (cosim list), an experiment file FILE.toml, an SSP "
                   "archive FILE.ssp or an FMI 2.0 or 3.0 co-simulation FMU FILE.fmu (run alone, as fmpy simulate does)")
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
    p.add_argument("--sample-clock", action="store_true",
                   help="with --fmi 3: the FMI 3.0 builds whose sample period is an input clock (fmus/fmi3-clock/)")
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
    p.add_argument("--sample-clock", action="store_true", help=clock_help)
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
    return parser


def negative_values(argv: list[str]) -> list[str]:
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
