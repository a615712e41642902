"""``cosim``'s entry: parse, run the command (its module imported then), one line per error.

    cosim build [--fmi 2|3|2,3] [--sample-clock] [--out DIR]
    cosim build-fmu PATH.py:CLASS [--fmi 2|3|2,3] [--sample-clock] [--out DIR]
    cosim list [FILE.toml ...]
    cosim run EXPERIMENT|FILE.toml|FILE.ssp|FILE.fmu [--set COMPONENT.NAME=VALUE ...] [--input FILE.csv]
              [--controller CHOICE] [--start-time T]
              [--stop-time T] [--step-size H] [--output-interval T] [--output-variables A.x,B.y]
              [--fmi-logging] [--algorithm gauss-seidel|jacobi] [--order A,B,C] [--fmi 2|3] [--sample-clock]
              [--out DIR] [--plot]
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

import contextlib
import errno
import os
import sys
import traceback
from pathlib import Path

from cosim.cli.errors import UsageError, missing_extra
from cosim.cli.options import experiment_arg
from cosim.cli.parser import build_parser, command_in, negative_values

__all__ = ["main", "COMMANDS"]

#: command -> the function that runs it (``module:function``, imported when the command runs)
COMMANDS = {"build": "other_commands:cmd_build", "list": "other_commands:cmd_list", "run": "run_command:cmd_run",
            "export-ssp": "other_commands:cmd_export_ssp", "sweep": "sweep_commands:cmd_sweep",
            "study": "sweep_commands:cmd_study", "tune": "sweep_commands:cmd_tune", "info": "other_commands:cmd_info",
            "host-env": "other_commands:cmd_host_env", "identify": "other_commands:cmd_identify",
            "compare": "other_commands:cmd_compare", "build-fmu": "other_commands:cmd_build_fmu",
            "cache": "other_commands:cmd_cache"}


def _command(name: str):
    import importlib
    module, _, function = COMMANDS[name].partition(":")
    return getattr(importlib.import_module(f"cosim.cli.{module}"), function)


def _disk_full(args) -> str:
    """The line for a full disk (polars' and zipfile's errors name no file): where, and what was kept."""
    target = getattr(args, "file", None) or getattr(args, "out", None)
    if target is None and args.command == "run":
        with contextlib.suppress(Exception):
            target = Path("results") / experiment_arg(args.experiment, args.controller).name
    kept = {"run": f"nothing of this run was written ({'the folder' if target else 'its output folder'} is as it "
                   "was before the run)",
            "build": "the FMUs written before are kept, whole",
            "export-ssp": "nothing was written"}.get(args.command, "what was written before is kept")
    where = f" for {str(target)!r}" if target else ""
    return f"no space left on the device{where}: {kept}; free some space and run it again"


def _reader_gone(stream) -> bool:
    """Whether ``stream`` is a pipe whose reading end is closed (``cosim info X | head``)."""
    import select
    try:
        poll = select.poll()
        poll.register(stream.fileno(), select.POLLOUT)
        return any(events & select.POLLERR for _, events in poll.poll(0))
    except (AttributeError, OSError, ValueError):
        return False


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


#: the threads of numpy's OpenBLAS in a ``cosim`` process (unless the user sets it): cosim does no
#: large linear algebra, and starting a thread pool costs a start of numpy about 0.1 s on 2 cores
OPENBLAS_THREADS = "1"


def _main(argv=None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", OPENBLAS_THREADS)     # before numpy is first imported
    argv = negative_values(sys.argv[1:] if argv is None else list(argv))
    args = build_parser(only=command_in(argv)).parse_args(argv)
    from cosim.fmus.sources import DEFAULT_OUT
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
        return _command(args.command)(args)
    except KeyboardInterrupt as exc:                 # SIGINT; cosim.runs.signals.Interrupted: a signal before a run
        if args.debug:
            traceback.print_exc()
        signum = getattr(exc, "signum", 2)
        print(f"cosim: interrupted by {getattr(exc, 'name', 'SIGINT')}", file=sys.stderr)
        return 128 + signum
    except Exception as exc:
        if isinstance(exc, BrokenPipeError) and _reader_gone(sys.stdout):
            raise                                    # stdout's reader has gone: main() stops quietly
        from cosim.errors import ConfigurationError, ExperimentFileError
        if args.debug:
            traceback.print_exc()
        if isinstance(exc, OSError) and (exc.errno == errno.ENOSPC or "(os error 28)" in str(exc)):
            print(f"cosim: error: {_disk_full(args)}", file=sys.stderr)
            return 2
        extra = missing_extra(exc)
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
