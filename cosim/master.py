"""A fixed-step co-simulation master on fmpy: FMUs, connections and time, no physics.

:class:`Master` loads each FMU once, instantiates one slave per component,
sets parameters by name, connects outputs to inputs by name and steps all
components at a fixed communication step h with time from an integer tick,
``t = t0 + k h``, in Gauss-Seidel order (each component sees the outputs its
predecessors in ``order`` have just produced) or as Jacobi (every component sees
the outputs of the previous step).

Per step and component it makes at most one batched fmi2SetReal (inputs), one
fmi2DoStep and one fmi2GetReal (connected and recorded outputs), on preallocated
ctypes arrays through fmpy's raw function pointers; every status is checked.
On an error or discard the run stops with :class:`CoSimulationError`, which
names the component, the call, the time and the FMU's own log messages, and
carries the result recorded up to that point.

The stepping loop runs in C by default (the native loop, ``cosim/stepper.c``): the
same calls in the same order through the same function pointers, with the same time
grid, so the results are bit-identical to the Python loop's; only the interpreter's
work per step is gone. The C source is compiled with the system C compiler (``$CC``,
else ``gcc`` or ``cc``) on first use into ``$XDG_CACHE_HOME/sliding-mode-neuro-fmi``
(default ``~/.cache/...``), keyed by a hash of the source and the compiler. Without a
compiler the master steps in Python. ``Master(loop=...)`` chooses: ``"auto"`` (native
when it can be compiled, else Python), ``"native"`` or ``"python"``; the environment
variable ``COSIM_LOOP`` (``auto``, ``native`` or ``python``) sets the default, e.g.
``COSIM_LOOP=python`` for a machine without a C compiler. A profiled run
(``run(profile=True)``) always steps in Python, which times each call.
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import itertools
import logging
import math
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time as _time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
    fmi2CallbackFreeMemoryTYPE
from fmpy.fmi1 import FMICallException, printLogMessage

from cosim.archives import check_archive
from cosim.result import Result
from plant_models.trajectory import SHAPES

__all__ = ["Master", "CoSimulationError", "ConfigurationError", "ALGORITHMS", "LOOPS", "VALUE_NAMES",
           "record_every_for", "recording_budget", "native_stepper"]

ALGORITHMS = ("gauss-seidel", "jacobi")
#: the stepping loops: native (C) when it can be compiled else Python, native only, Python only
LOOPS = ("auto", "native", "python")
_LOG = logging.getLogger(__name__)
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


class ConfigurationError(ValueError):
    """A system that cannot run: unknown names, bad values, bad time grid. Raised before the run."""


class CoSimulationError(RuntimeError):
    """An FMU call failed during the run; ``result`` holds what was computed before."""

    def __init__(self, component: str, call: str, time: float, status: str, messages: Sequence[str],
                 result: Result | None = None):
        self.component, self.call, self.time, self.status = component, call, time, status
        self.messages = list(messages)
        self.result = result
        log = "; ".join(self.messages) if self.messages else "(the FMU logged no message)"
        super().__init__(f"{component}: {call} at t = {time:.6g} s returned {status}: {log}")


#: wall-clock seconds between two calls of a run's progress callback
_PROGRESS_EVERY = 0.1

#: the most wall-clock seconds one call of the native loop runs (a whole number of rows, at least one)
_CHUNK_SECONDS = 0.1

#: wall-clock seconds between two calls of a run's on_rows observer (short: a stream writing the
#: rows keeps up, and little is left to write at the end)
_TELL_EVERY = 0.02

#: the most memory a run's recording may take [bytes]; None: half of the available memory
RECORDING_BUDGET: int | None = None

STEPPER_SOURCE = Path(__file__).with_name("stepper.c")
_STEPPER_FLAGS = ("-shared", "-fPIC", "-O2", "-Wall", "-std=c99", "-ffp-contract=off", "-fno-fast-math")


class _Plan(ctypes.Structure):
    """One component of the native loop's plan (``cosim_component`` in cosim/stepper.c)."""
    _fields_ = [("handle", ctypes.c_void_p), ("set_real", ctypes.c_void_p), ("do_step", ctypes.c_void_p),
                ("get_real", ctypes.c_void_p), ("in_vr", ctypes.c_void_p), ("in_val", ctypes.c_void_p),
                ("in_src", ctypes.c_void_p), ("n_in", ctypes.c_size_t), ("out_vr", ctypes.c_void_p),
                ("out_val", ctypes.c_void_p), ("n_out", ctypes.c_size_t)]


class _Failure(ctypes.Structure):
    """Where the native loop stopped (``cosim_failure``): plan index, call (0 set, 1 step, 2 get), status."""
    _fields_ = [("component", ctypes.c_int64), ("call", ctypes.c_int64), ("status", ctypes.c_int64)]


_CALLS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
_NATIVE: list = []                      # [(the loaded function or None, why not)] once tried in this process


def _compiler() -> list[str] | None:
    """The C compiler command: ``$CC`` if set (split as a shell would), else gcc or cc; None if not found."""
    cc = shlex.split(os.environ.get("CC", ""))
    if cc:
        found = shutil.which(cc[0])
        return [found, *cc[1:]] if found else None
    found = shutil.which("gcc") or shutil.which("cc")
    return [found] if found else None


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "sliding-mode-neuro-fmi"


def _compile_stepper(cc: list[str], folder: Path) -> Path:
    """``stepper-HASH.so`` in ``folder``, compiled from :data:`STEPPER_SOURCE` by the command ``cc``
    unless it is there.

    HASH covers the source, the flags, the machine and the compiler (the command, and the
    resolved executable's path, size and time).
    The library is compiled into a temporary file and renamed into place, so processes
    compiling at once each rename a whole library. RuntimeError if the compiler fails.
    """
    source = STEPPER_SOURCE.read_bytes()
    real = os.path.realpath(cc[0])
    st = os.stat(real)
    key = hashlib.sha256(b"\0".join([source, " ".join([*cc, *_STEPPER_FLAGS]).encode(), real.encode(),
                                     f"{st.st_size}:{st.st_mtime_ns}:{os.uname().machine}".encode()])
                         ).hexdigest()[:16]
    target = folder / f"stepper-{key}.so"
    if target.is_file():
        return target
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".stepper-", suffix=".so", dir=folder)
    os.close(fd)
    try:
        done = subprocess.run([*cc, *_STEPPER_FLAGS, "-o", tmp, str(STEPPER_SOURCE)], capture_output=True,
                              text=True)
        if done.returncode != 0:
            raise RuntimeError(f"compiling {STEPPER_SOURCE.name} with {shlex.join(cc)} failed: "
                               f"{done.stderr.strip() or f'exit status {done.returncode}'}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _load_stepper():
    """The native loop's C function, compiled if need be; raises OSError or RuntimeError with the reason."""
    cc = _compiler()
    if cc is None:
        wanted = f"$CC = {os.environ['CC']!r} is not found" if shlex.split(os.environ.get("CC", "")) else \
            "no C compiler (gcc or cc) on PATH"
        raise RuntimeError(wanted)
    try:
        path = _compile_stepper(cc, _cache_dir())
    except OSError:                                     # no writable cache: a folder for this process
        folder = Path(tempfile.mkdtemp(prefix="cosim_stepper_"))
        atexit.register(shutil.rmtree, str(folder), True)
        path = _compile_stepper(cc, folder)
    fn = ctypes.CDLL(str(path)).cosim_run_rows          # CDLL: the GIL is released while it runs
    i64, ptr = ctypes.c_int64, ctypes.c_void_p
    fn.argtypes = [ptr, i64, ctypes.c_int, ptr, ctypes.c_double, ctypes.c_double, ctypes.POINTER(i64), i64, i64,
                   i64, i64, ptr, i64, ptr, ctypes.POINTER(_Failure)]
    fn.restype = i64
    return fn


def native_stepper():
    """The native loop's C function ``cosim_run_rows`` and None, or None and why it is not available.

    Compiled and loaded once per process (see the module docstring).
    """
    if not _NATIVE:
        try:
            _NATIVE.append((_load_stepper(), None))
        except (OSError, RuntimeError, AttributeError) as exc:
            _NATIVE.append((None, str(exc)))
            _LOG.debug("the native stepping loop is not available, stepping in Python: %s", exc)
    return _NATIVE[0]


def recording_budget() -> tuple[int, str]:
    """The bytes a run's recording may take, and what they are: :data:`RECORDING_BUDGET` if set,
    else half of MemAvailable in /proc/meminfo (4 GiB where that cannot be read)."""
    if RECORDING_BUDGET is not None:
        return int(RECORDING_BUDGET), "the recording budget"
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024 // 2, "half of the available memory"
    except (OSError, ValueError, IndexError):
        pass
    return 4 << 30, "the recording budget"


def _bytes(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.0f} bytes" if unit == "bytes" else f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"


def record_every_for(output_interval: float, step: float) -> int:
    """The ``record_every`` of an output interval [s] (fmpy's convention: a row every T seconds).

    T must be a whole multiple of the communication step; else ConfigurationError.
    """
    if isinstance(output_interval, bool) or not (isinstance(output_interval, (int, float))
                                                 and math.isfinite(output_interval) and output_interval > 0):
        raise ConfigurationError(f"output interval {output_interval!r} s: must be a finite number > 0")
    ratio = output_interval / step
    if not math.isfinite(ratio):
        raise ConfigurationError(f"output interval {output_interval!r} s is more steps of {step!r} s than a number "
                                 "can hold: give a shorter interval")
    k = round(ratio)
    if k < 1 or abs(k * step - output_interval) > 1e-9 * output_interval:
        lower = max(1, math.floor(output_interval / step))
        raise ConfigurationError(f"output interval {output_interval!r} s is not a whole multiple of the step "
                                 f"{step!r} s: give e.g. {lower * step:.6g} or {(lower + 1) * step:.6g} s")
    return k


def _qualified(name: str) -> tuple[str, str]:
    comp, dot, var = name.partition(".")
    if not dot or not comp or not var:
        raise ConfigurationError(f"{name!r} is not a variable name of the form COMPONENT.VARIABLE")
    return comp, var


def no_such_variable(comp: str, kind: str, var: str, valid: Sequence[str], model: str, path) -> str:
    """The message for a name the component's FMU lacks: the valid names, or what the file holds instead."""
    path = Path(path)
    if model != path.stem:
        return (f"{comp} has no {kind} {var!r}: its FMU file {str(path)!r} holds the model {model!r}, "
                f"not {path.stem!r}, and {model!r} has no such variable")
    if not valid:
        return f"{comp} has no {kind} {var!r}: the model {model!r} has no {kind} at all"
    return f"{comp} has no {kind} {var!r}: valid names are {', '.join(valid)}"


@dataclass
class _Component:
    name: str
    path: Path
    md: Any
    vars: dict
    slave: FMU2Slave | None = None
    in_vr: Any = None
    in_val: Any = None
    n_in: int = 0
    out_vr: Any = None
    out_val: Any = None
    n_out: int = 0
    out_names: list = field(default_factory=list)
    copies: list = field(default_factory=list)
    #: initialised and no call answered fmi2Error or fmi2Fatal: fmi2Terminate is allowed (FMI 2.0 call order)
    terminable: bool = False


class _Logger:
    """FMU log messages, per component, kept for error reports."""

    def __init__(self, echo: bool):
        self.messages: dict[str, list[str]] = {}
        self.echo = echo

    def __call__(self, env, instance, status, category, message):
        name = instance.decode("utf-8", "replace") if instance else "?"
        text = message.decode("utf-8", "replace") if message else ""
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self.messages.setdefault(name, []).append(f"[{label}] {text}")
        if self.echo and status >= 1:
            print(f"[{label}] {name}: {text}", file=sys.stderr)

    def last(self, name: str, n: int = 5) -> list[str]:
        return self.messages.get(name, [])[-n:]


# fmpy's logger proxy (it formats the variadic message in C) keeps ONE process-wide pointer to
# the Python logger it forwards to, whoever installed it last. A logger thunk that dies while
# that pointer still names it makes every later FMU message, from any host in the process, call
# freed memory. So one dispatcher lives for the whole process and routes each message by the
# callbacks' componentEnvironment to the master that made them; others print as fmpy does.
_SINKS: "weakref.WeakValueDictionary[int, _Logger]" = weakref.WeakValueDictionary()
_SINK_KEYS = itertools.count(1)


def _dispatch(env, instance, status, category, message):
    sink = _SINKS.get(env or 0)
    if sink is not None:
        sink(env, instance, status, category, message)
    else:
        printLogMessage(env, instance, status, category, message)


_DISPATCH = fmi2CallbackLoggerTYPE(_dispatch)


def _callbacks(logger: _Logger) -> fmi2CallbackFunctions:
    """Callback functions whose log messages reach ``logger`` (kept alive by the caller)."""
    key = next(_SINK_KEYS)
    _SINKS[key] = logger
    cb = fmi2CallbackFunctions()
    cb.logger = _DISPATCH
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = key
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(ctypes.byref(cb))                  # points the proxy at _DISPATCH, which never dies
    except Exception:                                     # pragma: no cover - fmpy without the proxy
        pass
    return cb


class Master:
    """Fixed-step co-simulation of connected FMUs.

    Parameters
    ----------
    fmus : mapping of component name to FMU file
        One component per entry; two components may share an FMU file.
    connections : sequence of (source, destination)
        ``("Trajectory.y", "AdalineSmc.y_ref")``: an output to an input.
    parameters : mapping, optional
        ``{"BeltDrive.m_load": 10.0}``: start values of parameters (or inputs).
    step : float
        Communication step h [s].
    algorithm : {"gauss-seidel", "jacobi"}
    order : sequence of component names, optional
        Stepping order for Gauss-Seidel (default: the order of ``fmus``).
    record : sequence of names, optional
        Variables to record (default: every output of every component).
    record_every : int
        Record every k-th step (and the start).
    echo_log : bool
        Print the FMUs' warnings and errors to stderr as they come.
    loop : {"auto", "native", "python"}, optional
        The stepping loop: native (C) if it can be compiled, else Python; native only
        (ConfigurationError at :meth:`run` without it); Python only. Default: the
        environment variable ``COSIM_LOOP``, else ``"auto"``. After a run,
        ``used_loop`` says which one ran.
    """

    def __init__(self, fmus: Mapping[str, str | os.PathLike], connections: Sequence[tuple[str, str]] = (),
                 *, parameters: Mapping[str, Any] | None = None, step: float = 1e-4,
                 algorithm: str = "gauss-seidel", order: Sequence[str] | None = None,
                 record: Sequence[str] | None = None, record_every: int = 1, echo_log: bool = False,
                 loop: str | None = None):
        if not fmus:
            raise ConfigurationError("no FMUs given")
        if loop is None:
            loop = os.environ.get("COSIM_LOOP", "").strip().lower() or "auto"
            if loop not in LOOPS:
                raise ConfigurationError(f"COSIM_LOOP = {os.environ['COSIM_LOOP']!r} is unknown: use one of "
                                         f"{', '.join(LOOPS)}")
        if loop not in LOOPS:
            raise ConfigurationError(f"loop {loop!r} is unknown: use one of {', '.join(LOOPS)}")
        self.loop, self.used_loop = loop, None
        if algorithm not in ALGORITHMS:
            raise ConfigurationError(f"algorithm {algorithm!r} is unknown: use one of {', '.join(ALGORITHMS)}")
        if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
            raise ConfigurationError(f"step = {step!r} s: must be a finite number > 0")
        if int(record_every) != record_every or record_every < 1:
            raise ConfigurationError(f"record_every = {record_every!r}: must be an integer >= 1")
        self.step, self.algorithm, self.record_every = float(step), algorithm, int(record_every)
        self._logger = _Logger(echo_log)
        self.components: dict[str, _Component] = {}
        self._unzip = {}
        for name, path in fmus.items():
            path = Path(path)
            unzip, md = _open_fmu(name, path)
            self._unzip[path] = unzip
            self.components[name] = _Component(name, path, md, {v.name: v for v in md.modelVariables})
        self.order = list(order) if order is not None else list(self.components)
        if sorted(self.order) != sorted(self.components):
            raise ConfigurationError(f"order {self.order} must name every component exactly once: "
                                     f"{', '.join(self.components)}")
        self.connections = [(self._variable(s, "output"), self._variable(d, "input")) for s, d in connections]
        seen = {}
        for (sc, sv), (dc, dv) in self.connections:
            if (dc, dv.name) in seen:
                raise ConfigurationError(f"input {dc}.{dv.name} is connected twice")
            seen[(dc, dv.name)] = sc
            if sv.type != "Real" or dv.type != "Real":
                raise ConfigurationError(f"{sc}.{sv.name} -> {dc}.{dv.name}: only Real connections are supported")
        self.parameters = []
        for qname, value in (parameters or {}).items():
            comp, var = self._variable(qname, ("parameter", "input"))
            self.parameters.append((comp, var, _convert(qname, var, value, self.components[comp].md.modelName)))
        if record is None:
            record = [f"{c.name}.{v.name}" for c in self.components.values()
                      for v in c.md.modelVariables if v.causality == "output" and v.type == "Real"]
        self.record = []
        for qname in record:
            comp, var = self._variable(qname, None)
            if var.type != "Real":
                raise ConfigurationError(f"{qname} is a {var.type}: only Real variables are recorded")
            self.record.append((comp, var))

    @property
    def recorded_names(self) -> list[str]:
        """The result's columns, ``Component.variable``, in the order recorded."""
        return [f"{c}.{v.name}" for c, v in self.record]

    def _variable(self, qname: str, causality):
        comp, var = _qualified(qname)
        if comp not in self.components:
            raise ConfigurationError(f"unknown component {comp!r} in {qname!r}: components are "
                                     f"{', '.join(self.components)}")
        variables = self.components[comp].vars
        wanted = (causality,) if isinstance(causality, str) else causality
        if var not in variables or (wanted and variables[var].causality not in wanted):
            valid = sorted(v for v, sv in variables.items() if not wanted or sv.causality in wanted)
            kind = " or ".join(wanted) if wanted else "variable"
            c = self.components[comp]
            raise ConfigurationError(no_such_variable(comp, kind, var, valid, c.md.modelName, c.path))
        return comp, variables[var]

    # --- running -------------------------------------------------------------------
    def run(self, stop_time: float, start_time: float = 0.0,
            progress: Callable[[float, float], None] | None = None, profile: bool = False,
            on_rows: Callable[[np.ndarray, np.ndarray, int, int], None] | None = None) -> Result:
        """Run from ``start_time`` to ``stop_time`` [s]; returns the recorded :class:`Result`.

        A run whose recording would not fit in :func:`recording_budget` is refused with
        :class:`ConfigurationError` before anything is instantiated. ``progress(t, stop_time)``
        is called about every 0.1 s of wall time (between recorded rows) and at the end; a
        :class:`CoSimulationError` it raises stops the run like an FMU's, with the rows so far.
        The native loop steps in calls of whole rows that end about when progress is due
        (at most about 0.1 s each), and progress runs between them.

        ``on_rows(time, data, r0, r1)`` (an observer of the recording, such as
        :class:`cosim.result.CsvStream`) is told of rows ``r0 .. r1 - 1`` of the arrays the result
        will hold once they are recorded and final: after each call of the native loop (calls of
        about 0.02 s then), about every 0.02 s of the Python loop, at the end and before a failure is raised (so it has seen every
        row of the partial result too). It must not raise or keep the GIL long.

        With ``profile``, every FMI call and the recording are timed: ``result.profile``
        maps ``"Component.fmi2DoStep"`` (and SetReal, GetReal), ``"recording"`` and
        ``"loop"`` (the whole stepping loop) to seconds. Timing adds its own overhead,
        and a profiled run steps in Python.
        """
        h = self.step
        if not (isinstance(stop_time, (int, float)) and math.isfinite(stop_time) and stop_time > start_time):
            raise ConfigurationError(f"stop time {stop_time!r} s must be a finite number > start time "
                                     f"{start_time!r} s")
        ratio = (stop_time - start_time) / h
        if not math.isfinite(ratio):                       # 1e308 s in steps of 5e-324 s: no step count
            raise ConfigurationError(f"step {h!r} s: the run from {start_time!r} s to {stop_time!r} s would take "
                                     "more steps than a number can hold: give a larger step or a shorter run")
        n_steps = round(ratio)
        if n_steps < 1 or abs(n_steps * h - (stop_time - start_time)) > 1e-9 * max(1.0, abs(stop_time)):
            raise ConfigurationError(f"step {h!r} s does not divide the run from {start_time!r} s to "
                                     f"{stop_time!r} s into whole steps")
        every = self.record_every
        # rows at the start, after every `every` steps, and after the last step if the run is not a
        # multiple: row r is at step min(r * every, n_steps)
        n_rows = n_steps // every + 1 + (n_steps % every != 0)
        self._check_recording(n_rows, stop_time)           # before anything is allocated or instantiated
        stepper = None
        if not profile and self.loop != "python":
            stepper, why = native_stepper()
            if stepper is None and self.loop == "native":
                raise ConfigurationError(f"the native stepping loop is not available: {why} "
                                         f"(loop='auto' or COSIM_LOOP=python steps in Python)")
        self.used_loop = "python" if stepper is None else "native"
        wall0 = _time.perf_counter()
        try:
            self._instantiate(start_time)
            buffer, names = self._wire()
            view = np.frombuffer(buffer, dtype=np.float64) if len(buffer) else np.zeros(0)
            keep_names = self.recorded_names
            # only the recorded columns are kept (the rest of the buffer feeds connections)
            keep = np.array([names.index(n) for n in keep_names], dtype=np.intp)
            whole = keep_names == names
            data = np.empty((n_rows, len(keep_names)))
            times = np.arange(0, n_rows * every, every, dtype=np.int64)
            times[-1] = n_steps
            times = times.astype(float)
            times *= h
            times += start_time
            np.take(view, keep, out=data[0])
            done = 1                                           # rows 0 .. done-1 are recorded
            told = 0                                           # rows 0 .. told-1 are on_rows'

            def tell():
                nonlocal told
                if on_rows is not None and done > told:
                    on_rows(times, data, told, done)
                    told = done
            k = 0
            plan = [self.components[c] for c in self.order]
            timers = {f"{c.name}.{call}": 0.0 for c in plan
                      for call in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")} if profile else None
            step = (lambda p, t, dt: self._step_profiled(p, t, dt, timers)) if profile else self._step
            clock = _time.perf_counter
            recording = 0.0
            loop0 = clock()
            report = loop0 + _PROGRESS_EVERY
            tell_at = loop0 + _TELL_EVERY
            try:
                if stepper is not None:
                    native = self._native_plan(plan, buffer, keep, data)
                    rows, row_seconds = 1, None                # rows in the next call, seconds per row
                    while done < n_rows:
                        rows = min(rows, n_rows - done)
                        c0 = clock()
                        got, k, failed = self._native_rows(stepper, native, plan, start_time, h, k, n_steps,
                                                           every, done, done + rows)
                        now = clock()
                        done += got
                        tell()
                        if failed is not None:
                            self._check(*failed)
                        if got:
                            row_seconds = max(now - c0, 1e-9) / got
                        if progress is not None and now >= report:
                            progress(start_time + k * h, stop_time)
                            now = clock()
                            report = now + _PROGRESS_EVERY
                        # the next call ends about when progress is due, and within _CHUNK_SECONDS
                        # (_TELL_EVERY with an observer)
                        budget = _CHUNK_SECONDS if on_rows is None else _TELL_EVERY
                        if progress is not None:
                            budget = min(budget, report - now)
                        rows = max(1, min(4 * rows, int(budget / row_seconds))) if row_seconds else 1
                else:
                    for row in range(1, n_rows):
                        end = row * every
                        for _ in range((end if end < n_steps else n_steps) - k):
                            step(plan, start_time + k * h, h)
                            k += 1
                        if profile:
                            r0 = clock()
                            np.take(view, keep, out=data[row])
                            recording += clock() - r0
                        elif whole:
                            data[row] = view
                        else:
                            np.take(view, keep, out=data[row])
                        done = row + 1
                        if on_rows is not None and clock() >= tell_at:
                            tell()
                            tell_at = clock() + _TELL_EVERY
                        if progress is not None and clock() >= report:
                            progress(start_time + k * h, stop_time)
                            report = clock() + _PROGRESS_EVERY
                tell()
                if progress is not None:
                    progress(start_time + k * h, stop_time)
            except CoSimulationError as exc:
                tell()
                exc.result = Result(times[:done], keep_names, data[:done],
                                    status=f"failed at t = {exc.time:.6g} s: {exc}",
                                    wall_time=_time.perf_counter() - wall0)
                raise
            loop = clock() - loop0
            result = Result(times, keep_names, data, status="ok", wall_time=_time.perf_counter() - wall0)
            if profile:
                result.profile = {**timers, "recording": recording, "loop": loop, "steps": k}
            return result
        finally:
            self._free()

    def _native_rows(self, stepper, native, plan, start_time, h, k, n_steps, every, row0, row1):
        """Step from step count ``k`` through rows ``row0 .. row1 - 1`` in C (see cosim/stepper.c).

        Returns the rows recorded, the step count reached, and None, or after a call that
        returned more than fmi2Warning the arguments of :meth:`_check` that report it: the
        component, the call and its time (the step's start, its end for fmi2GetReal), the status.
        """
        reached, failure = ctypes.c_int64(k), _Failure()
        got = stepper(*native["head"], start_time, h, ctypes.byref(reached), n_steps, every, row0, row1,
                      *native["tail"], ctypes.byref(failure))
        k = reached.value
        if got == row1 - row0:
            return got, k, None
        call = _CALLS[failure.call]
        t = start_time + k * h
        return got, k, (plan[failure.component], call, t + h if call == "fmi2GetReal" else t, failure.status)

    def _native_plan(self, plan, buffer, keep, data) -> dict:
        """The native loop's arguments before and after the time ones, and the arrays they point to.

        ``head``: the plan (one :class:`_Plan` per component, in stepping order), its length, Jacobi
        or not, the output buffer; ``tail``: the recorded columns' buffer indices, their number and
        the result array (C order, a row per record).
        """
        structs = (_Plan * len(plan))()
        sources = []
        address = ctypes.addressof
        for s, c in zip(structs, plan):
            src = (ctypes.c_int64 * max(c.n_in, 1))(*[j for _, j in sorted(c.copies)])
            sources.append(src)
            s.handle = c.handle
            s.set_real, s.do_step, s.get_real = (ctypes.cast(f, ctypes.c_void_p).value
                                                 for f in (c.set_real, c.do_step, c.get_real))
            s.in_vr, s.in_val, s.in_src, s.n_in = address(c.in_vr), address(c.in_val), address(src), c.n_in
            s.out_vr, s.out_val, s.n_out = address(c.out_vr), address(c.out_val), c.n_out
        columns = np.ascontiguousarray(keep, dtype=np.int64)
        if not (data.flags.c_contiguous and data.flags.writeable and data.dtype == np.float64):
            raise ValueError("the result array must be a writeable C-ordered float64 array")
        return {"head": (address(structs), len(plan), int(self.algorithm == "jacobi"), address(buffer)),
                "tail": (columns.ctypes.data, len(columns), data.ctypes.data),
                "keep": (structs, sources, columns, buffer, data)}

    def _check_recording(self, n_rows: int, stop_time: float) -> None:
        """ConfigurationError if ``n_rows`` rows of the recorded columns would not fit in the budget."""
        need = n_rows * (len(self.record) + 2) * 8          # the columns, time, and the time grid made
        budget, what = recording_budget()
        if need > budget:
            every = "every step" if self.record_every == 1 else f"every {self.record_every} steps"
            raise ConfigurationError(
                f"recording {n_rows:,} rows of {len(self.record)} columns ({every} of {self.step:g} s up to "
                f"t = {stop_time:g} s) needs {_bytes(need)}, more than {what} ({_bytes(budget)}): "
                f"use --output-interval or a shorter --stop-time")

    def _instantiate(self, start_time):
        self._callbacks = cb = _callbacks(self._logger)
        for comp in self.components.values():
            md = comp.md
            comp.slave = FMU2Slave(guid=md.guid, unzipDirectory=self._unzip[comp.path],
                                   modelIdentifier=md.coSimulation.modelIdentifier, instanceName=comp.name)
            self._call(comp, "fmi2Instantiate", start_time,
                       lambda s=comp.slave: s.instantiate(callbacks=cb, loggingOn=True))
            self._call(comp, "fmi2SetupExperiment", start_time,
                       lambda s=comp.slave: s.setupExperiment(startTime=start_time))
            self._call(comp, "fmi2EnterInitializationMode", start_time, comp.slave.enterInitializationMode)
        for comp_name, var, value in self.parameters:
            comp = self.components[comp_name]
            setter = {"Real": comp.slave.setReal, "Integer": comp.slave.setInteger,
                      "Boolean": comp.slave.setBoolean, "String": comp.slave.setString}[var.type]
            self._call(comp, f"set {var.name} = {value!r}", start_time,
                       lambda: setter([var.valueReference], [value]))
        for comp in self.components.values():
            before = len(self._logger.messages.get(comp.name, []))
            self._call(comp, "fmi2ExitInitializationMode", start_time, comp.slave.exitInitializationMode)
            comp.terminable = True
            # an FMU that logs an error here has refused its parameters even if the call says OK
            logged = self._logger.messages.get(comp.name, [])[before:]
            errors = [m for m in logged if m.startswith(("[error]", "[fatal]"))]
            if errors:
                comp.terminable = False
                raise CoSimulationError(comp.name, "fmi2ExitInitializationMode", start_time, "error", errors)

    def _call(self, comp, call, t, fn):
        try:
            return fn()
        except FMICallException as exc:
            if exc.status >= 3:
                comp.terminable = False
            raise CoSimulationError(comp.name, call, t, _STATUS[exc.status] if 0 <= exc.status < 6 else
                                    str(exc.status), self._logger.last(comp.name)) from None
        except Exception as exc:
            raise CoSimulationError(comp.name, call, t, "failure", self._logger.last(comp.name) + [str(exc)]) \
                from None

    def _wire(self):
        """Preallocated value-reference and value arrays, one output buffer for all components."""
        reads: dict[str, list] = {c: [] for c in self.components}
        for comp, var in self.record:
            if var not in reads[comp]:
                reads[comp].append(var)
        for (sc, sv), _ in self.connections:
            if sv not in reads[sc]:
                reads[sc].append(sv)
        total = sum(len(v) for v in reads.values())
        buffer = (ctypes.c_double * total)()
        names, offset, position = [], 0, {}
        for name, comp in self.components.items():
            variables = reads[name]
            comp.n_out = len(variables)
            comp.out_vr = (ctypes.c_uint * comp.n_out)(*[v.valueReference for v in variables])
            comp.out_val = (ctypes.c_double * comp.n_out).from_buffer(buffer, offset * 8)
            for i, v in enumerate(variables):
                position[(name, v.name)] = offset + i
                names.append(f"{name}.{v.name}")
            offset += comp.n_out
            inputs = [(dv, sc, sv) for (sc, sv), (dc, dv) in self.connections if dc == name]
            comp.n_in = len(inputs)
            comp.in_vr = (ctypes.c_uint * comp.n_in)(*[dv.valueReference for dv, _, _ in inputs])
            comp.in_val = (ctypes.c_double * comp.n_in)()
            comp.copies = [(j, position_key) for j, (_, sc, sv) in enumerate(inputs)
                           for position_key in [(sc, sv.name)]]
        for comp in self.components.values():
            comp.copies = [(j, position[key]) for j, key in comp.copies]
            f = comp.slave._functions
            comp.set_real, comp.do_step, comp.get_real = f["fmi2SetReal"], f["fmi2DoStep"], f["fmi2GetReal"]
            comp.handle = comp.slave.component
        self._buffer = buffer
        for comp in self.components.values():            # initial outputs
            if comp.n_out:
                self._check(comp, "fmi2GetReal", 0.0, comp.get_real(comp.handle, comp.out_vr, comp.n_out,
                                                                   comp.out_val))
        return buffer, names

    def _check(self, comp, call, t, status):
        if status > 1:
            if status >= 3:
                comp.terminable = False
            raise CoSimulationError(comp.name, call, t, _STATUS[status] if status < 6 else str(status),
                                    self._logger.last(comp.name))

    def _step(self, plan, t, h):
        buf = self._buffer
        if self.algorithm == "gauss-seidel":
            for c in plan:
                if c.n_in:
                    vals = c.in_val
                    for j, src in c.copies:
                        vals[j] = buf[src]
                    status = c.set_real(c.handle, c.in_vr, c.n_in, vals)
                    if status > 1:
                        self._check(c, "fmi2SetReal", t, status)
                status = c.do_step(c.handle, t, h, 1)
                if status > 1:
                    self._check(c, "fmi2DoStep", t, status)
                if c.n_out:
                    status = c.get_real(c.handle, c.out_vr, c.n_out, c.out_val)
                    if status > 1:
                        self._check(c, "fmi2GetReal", t + h, status)
        else:
            for c in plan:
                if c.n_in:
                    vals = c.in_val
                    for j, src in c.copies:
                        vals[j] = buf[src]
                    status = c.set_real(c.handle, c.in_vr, c.n_in, vals)
                    if status > 1:
                        self._check(c, "fmi2SetReal", t, status)
            for c in plan:
                status = c.do_step(c.handle, t, h, 1)
                if status > 1:
                    self._check(c, "fmi2DoStep", t, status)
            for c in plan:
                if c.n_out:
                    status = c.get_real(c.handle, c.out_vr, c.n_out, c.out_val)
                    if status > 1:
                        self._check(c, "fmi2GetReal", t + h, status)

    def _step_profiled(self, plan, t, h, timers):
        """:meth:`_step` with every FMI call timed into ``timers``."""
        clock, buf = _time.perf_counter, self._buffer
        jacobi = self.algorithm == "jacobi"
        for phase in (("set", "step", "get"),) if not jacobi else (("set",), ("step",), ("get",)):
            for c in plan:
                if "set" in phase and c.n_in:
                    t0 = clock()
                    vals = c.in_val
                    for j, src in c.copies:
                        vals[j] = buf[src]
                    status = c.set_real(c.handle, c.in_vr, c.n_in, vals)
                    timers[f"{c.name}.fmi2SetReal"] += clock() - t0
                    self._check(c, "fmi2SetReal", t, status)
                if "step" in phase:
                    t0 = clock()
                    status = c.do_step(c.handle, t, h, 1)
                    timers[f"{c.name}.fmi2DoStep"] += clock() - t0
                    self._check(c, "fmi2DoStep", t, status)
                if "get" in phase and c.n_out:
                    t0 = clock()
                    status = c.get_real(c.handle, c.out_vr, c.n_out, c.out_val)
                    timers[f"{c.name}.fmi2GetReal"] += clock() - t0
                    self._check(c, "fmi2GetReal", t + h, status)

    def _free(self):
        for comp in self.components.values():
            if comp.slave is not None and getattr(comp.slave, "component", None):
                if comp.terminable:               # FMI 2.0: not after an error, nor before initialisation
                    try:
                        comp.slave.terminate()
                    except Exception:
                        pass
                comp.terminable = False
                try:
                    # fmi2FreeInstance only: the shared library stays loaded (see _open_fmu)
                    comp.slave.fmi2FreeInstance(comp.slave.component)
                except Exception:
                    pass
            comp.slave = None

    def close(self) -> None:
        """Free the instances (a run frees them itself; kept for symmetry)."""
        self._free()

    def messages(self, component: str) -> list[str]:
        """The log messages a component has sent so far."""
        return list(self._logger.messages.get(component, []))


def _skip_native_finalisers_at_exit() -> None:
    """End this process with ``_exit`` once Python has finalised itself.

    pythonfmu 0.7's export library has an exit-time finaliser that reads memory the
    C++ runtime freed before it; with several copies of the library loaded (one per
    FMU file a host extracts: libcosim, fmpy, ours) that corrupts the heap and the
    process aborts after its work is done. Registered with glibc's ``on_exit``, the
    C function ``_exit`` runs after Python's finalisation (stdout and stderr are
    flushed, Python's atexit handlers have run) and before the libraries' finalisers,
    with the process's exit status. Only the native libraries' exit-time finalisers
    are skipped. Linux/glibc only; elsewhere nothing is registered.
    """
    try:
        libc = ctypes.CDLL(None)
        on_exit, _exit = libc.on_exit, libc._exit
    except (OSError, AttributeError):                  # pragma: no cover - not glibc
        return
    on_exit.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    on_exit(ctypes.cast(_exit, ctypes.c_void_p), None)   # called as _exit(status, arg): status in the first register


if sys.platform.startswith("linux"):
    _skip_native_finalisers_at_exit()

_EXTRACTED: dict[tuple, tuple[str, Any]] = {}
_EXTRACT_ROOT: list[str] = []


def _open_fmu(name: str, path: Path):
    """Model description and unzip folder of an FMU file, extracted once per process.

    A pythonfmu FMU's library must stay loaded while Python objects it made are
    alive (unloading it crashes the garbage collector later), so every instance of
    the same file shares one unzip folder and one loaded library; a rebuilt file
    (new size or time) is extracted anew. The folders are removed at exit.

    Refused with ConfigurationError: an archive with an entry outside its folder
    (:func:`cosim.archives.check_archive`, before extracting), and a pythonfmu FMU whose
    ``resources/slavemodule.txt`` names no module there (:func:`_pythonfmu_problem`).
    """
    if not path.is_file():
        raise ConfigurationError(f"{name}: FMU file {str(path)!r} does not exist")
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _EXTRACTED:
        check_archive(path, kind="FMU", label=f"{name}: ")   # no '..', absolute or link entries
        if not _EXTRACT_ROOT:
            _EXTRACT_ROOT.append(tempfile.mkdtemp(prefix="cosim_fmus_"))
            atexit.register(shutil.rmtree, _EXTRACT_ROOT[0], True)
        unzip = os.path.join(_EXTRACT_ROOT[0], f"{len(_EXTRACTED)}_{path.stem}")
        try:
            md = read_model_description(str(path))
            unzip = extract(str(path), unzipdir=unzip)
        except Exception as exc:
            shutil.rmtree(unzip, ignore_errors=True)
            raise ConfigurationError(f"{name}: {str(path)!r} is not a readable FMU: {exc}") from exc
        problem = "has no co-simulation interface" if md.coSimulation is None else _pythonfmu_problem(Path(unzip))
        if problem:
            shutil.rmtree(unzip, ignore_errors=True)
            raise ConfigurationError(f"{name}: {str(path)!r} {problem}")
        _share_library(Path(unzip), md.coSimulation.modelIdentifier)
        _EXTRACTED[key] = (unzip, md)
    return _EXTRACTED[key]


def _pythonfmu_problem(unzip: Path) -> str | None:
    """What keeps pythonfmu's export library from finding an extracted FMU's Python class, or None.

    An FMU that declares itself a pythonfmu FMU (``binaries/linux64/pythonfmu-export.so``
    or ``resources/slavemodule.txt``) needs ``resources/slavemodule.txt`` whose first line
    names a module ``resources/NAME.py``: without it the export library crashes the process.
    """
    resources = unzip / "resources"
    listed = resources / "slavemodule.txt"
    if not (unzip / "binaries" / "linux64" / "pythonfmu-export.so").is_file() and not listed.exists():
        return None
    wanted = "(its first line must name the FMU's Python module, resources/NAME.py)"
    if not listed.is_file():
        return f"is a pythonfmu FMU without resources/slavemodule.txt {wanted}"
    try:
        module = listed.read_bytes().decode("utf-8").split("\n", 1)[0]   # the line the export library reads
    except UnicodeDecodeError:
        return f"has a resources/slavemodule.txt that is not UTF-8 text {wanted}"
    parts = module.split(".")
    if not module or not all(p.isidentifier() for p in parts):
        return f"has a resources/slavemodule.txt naming {module!r}, which is no Python module name {wanted}"
    file = Path("resources", *parts[:-1], parts[-1] + ".py")
    if not (unzip / file).is_file():
        return f"has a resources/slavemodule.txt naming the module {module!r}, but no {file.as_posix()} {wanted}"
    return None


_LIBRARIES: dict[str, Path] = {}


def _share_library(unzip: Path, model_identifier: str) -> None:
    """Make byte-identical FMU binaries one file, so the process loads one library.

    Our FMUs' ``binaries/linux64/ID.so`` is the shim (``fmu_runtime/status_shim.c``), the
    same for all of them: one loaded copy holds one pool of parked instances. (The
    shim itself loads pythonfmu's export library once per process.) In an FMU built
    without a C compiler, ``ID.so`` is the export library itself: loaded once per FMU
    file, each copy runs pythonfmu's exit-time finaliser, which reads memory the C++
    runtime has already freed; with several copies that corrupts the heap at exit.
    dlopen of a hard link to an already loaded file returns the loaded library.
    """
    lib = unzip / "binaries" / "linux64" / f"{model_identifier}.so"
    if not lib.is_file():
        return
    digest = hashlib.sha256(lib.read_bytes()).hexdigest()
    first = _LIBRARIES.setdefault(digest, lib)
    if first != lib:
        try:
            lib.unlink()
            os.link(first, lib)
        except OSError:                       # another file system: keep the copy
            shutil.copy2(first, lib)


#: Integer parameters whose values have names: (FMU model name, variable) -> the names, the
#: value of a name being its index. Overrides and experiments may give the name or the integer;
#: the FMU gets the integer (SSP hosts such as OMSimulator refuse String parameters).
VALUE_NAMES: dict[tuple[str, str], tuple[str, ...]] = {
    ("Trajectory", "shape"): SHAPES,
}


def _named(qname: str, value, names: Sequence[str]) -> int:
    """The code of a named Integer value (a name or one of the integers), or a one-line ConfigurationError."""
    if isinstance(value, str) and value.strip() in names:
        return names.index(value.strip())
    try:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise ValueError
        code = int(value, 10) if isinstance(value, str) else int(value)
        if 0 <= code < len(names):
            return code
    except (TypeError, ValueError):
        pass
    accepted = ", ".join(f"{name} ({code})" for code, name in enumerate(names))
    raise ConfigurationError(f"{qname} = {value!r} is not a known value: give one of {accepted}")


#: the range of an fmi2Integer (a C int)
INT32 = (-2**31, 2**31 - 1)


def _convert(qname: str, var, value, model: str | None = None):
    """A parameter value of the variable's FMI type, or ConfigurationError.

    ``model`` is the FMU's model name: an Integer in :data:`VALUE_NAMES` also takes its names.
    """
    t = var.type
    names = VALUE_NAMES.get((model, var.name)) if t == "Integer" else None
    if names is not None:
        return _named(qname, value, names)
    try:
        if t == "Real":
            if isinstance(value, bool):
                raise ValueError
            v = float(value)
            if not math.isfinite(v):
                raise ValueError
            return v
        if t == "Integer":
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            code = int(value) if not isinstance(value, str) else int(value, 10)
            if not INT32[0] <= code <= INT32[1]:             # an fmi2Integer is a C int: it would wrap
                raise ValueError
            return code
        if t == "Boolean":
            if isinstance(value, str):
                lowered = value.strip().lower()
                if lowered in ("true", "1", "yes", "on"):
                    return True
                if lowered in ("false", "0", "no", "off"):
                    return False
                raise ValueError
            if value in (0, 1, True, False):
                return bool(value)
            raise ValueError
        if t == "String":
            return str(value)
    except (TypeError, ValueError, OverflowError):      # OverflowError: an int beyond a double's range
        pass
    accepted = {"Real": "a finite number", "Integer": f"a whole number from {INT32[0]} to {INT32[1]}",
                "Boolean": "true or false",
                "String": "a string"}.get(t, t)
    from cosim.experiments import shown
    raise ConfigurationError(f"{qname} = {shown(value)}: {qname} is {t}, give {accepted}")
