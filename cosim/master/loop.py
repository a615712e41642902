"""A fixed-step co-simulation master on fmpy: FMUs, connections and time, no physics.

:class:`Master` loads each FMU once, instantiates one slave per component,
sets parameters by name, connects outputs to inputs by name and steps all
components at a fixed communication step h with time from an integer tick,
``t = t0 + k h``, in Gauss-Seidel order (each component sees the outputs its
predecessors in ``order`` have just produced) or as Jacobi (every component sees
the outputs of the previous step).

Variables of every FMI 2.0 type are connected (type to same type, or through a
transform of :mod:`cosim.master.coupling` where the types differ), fed from input signals and
recorded. Per step and component it makes at most one batched fmi2SetReal, fmi2SetInteger
(Integer and Enumeration inputs), fmi2SetBoolean and fmi2SetString, one fmi2DoStep, and
one batched fmi2GetReal, fmi2GetInteger, fmi2GetBoolean and fmi2GetString (connected and
recorded outputs), on preallocated ctypes arrays through fmpy's raw function pointers;
every status is checked. The loop holds every value as a double: a Real's value, an
Integer's or Enumeration's number, a Boolean's 0 or 1, a String's index in
:attr:`Master.strings` (each distinct value once).
On an error or discard the run stops with :class:`CoSimulationError`, which
names the component, the call, the time and the FMU's own log messages, and
carries the result recorded up to that point.

The stepping loop runs in C by default (the native loop, ``cosim/master/stepper.c``): the
same calls in the same order through the same function pointers, with the same time
grid, so the results are bit-identical to the Python loop's; only the interpreter's
work per step is gone. The native loop steps every type: it copies each new String value
an FMU returns into a table of its own (an FMU's string lives only until its next call),
which the master reads after each call of the loop. The C source is
compiled with the system C compiler (``$CC``, else ``gcc`` or ``cc``) on first use into
``$XDG_CACHE_HOME/sliding-mode-neuro-fmi`` (default ``~/.cache/...``), keyed by a hash of
the source and the compiler. Without a compiler the master steps in Python. ``Master(loop=...)`` chooses: ``"auto"`` (native
when it can be compiled, else Python), ``"native"`` or ``"python"``; the environment
variable ``COSIM_LOOP`` (``auto``, ``native`` or ``python``) sets the default, e.g.
``COSIM_LOOP=python`` for a machine without a C compiler. A profiled run
(``run(profile=True)``) always steps in Python, which times each call.
"""

from __future__ import annotations

import atexit
import ctypes
import difflib
import hashlib
import itertools
import json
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
from cosim.caches import cache_dir as _cache_dir
from cosim.master.coupling import InputSignals, Linear, ValueMap
from cosim.errors import ConfigurationError, shown
from cosim.leftovers import owned_tempdir, remove_dead_tempdirs
from cosim.master.result import Result
from plant_models.trajectory import SHAPES

__all__ = ["Master", "CoSimulationError", "ConfigurationError", "ALGORITHMS", "LOOPS", "VALUE_NAMES",
           "record_every_for", "recording_budget", "native_stepper"]

ALGORITHMS = ("gauss-seidel", "jacobi")
#: the stepping loops: native (C) when it can be compiled else Python, native only, Python only
LOOPS = ("auto", "native", "python")
_LOG = logging.getLogger(__name__)
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


class CoSimulationError(RuntimeError):
    """An FMU call failed during the run; ``result`` holds what was computed before."""

    def __init__(self, component: str, call: str, time: float, status: str, messages: Sequence[str],
                 result: Result | None = None):
        self.component, self.call, self.time, self.status = component, call, time, status
        self.messages = list(messages)
        self.result = result
        log = "; ".join(self.messages) if self.messages else "(the FMU logged no message)"
        super().__init__(f"{component}: {call} at t = {time:.6g} s returned {status}: {log}")


class _Terminated(Exception):
    """A component's doStep returned fmi2Discard and its fmi2Terminated status is true: the run ends."""

    def __init__(self, component, time: float, messages: Sequence[str]):
        super().__init__(component.name, time)
        self.component, self.time, self.messages = component, time, list(messages)

    @property
    def status(self) -> str:
        """``terminated by COMPONENT at t = T s: the FMU's last message``."""
        last = self.messages[-1].split("] ", 1)[-1] if self.messages else "(the FMU logged no message)"
        return f"terminated by {self.component.name} at t = {self.time:.9g} s: {last}"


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


class _DiscretePlan(ctypes.Structure):
    """The Integer or the Boolean variables of one component of the native loop (``cosim_discrete``)."""
    _fields_ = [("set", ctypes.c_void_p), ("get", ctypes.c_void_p), ("in_vr", ctypes.c_void_p),
                ("in_val", ctypes.c_void_p), ("in_src", ctypes.c_void_p), ("in_map", ctypes.c_void_p),
                ("n_in", ctypes.c_size_t), ("pairs", ctypes.c_void_p), ("map_start", ctypes.c_void_p),
                ("strict", ctypes.c_void_p), ("out_vr", ctypes.c_void_p), ("out_val", ctypes.c_void_p),
                ("out_dst", ctypes.c_void_p), ("n_out", ctypes.c_size_t), ("boolean", ctypes.c_int64)]


class _TextPlan(ctypes.Structure):
    """The String variables of one component of the native loop (``cosim_text``)."""
    _fields_ = [("set", ctypes.c_void_p), ("get", ctypes.c_void_p), ("in_vr", ctypes.c_void_p),
                ("in_val", ctypes.c_void_p), ("in_src", ctypes.c_void_p), ("n_in", ctypes.c_size_t),
                ("out_vr", ctypes.c_void_p), ("out_val", ctypes.c_void_p), ("out_dst", ctypes.c_void_p),
                ("n_out", ctypes.c_size_t), ("strings", ctypes.c_void_p)]


class _Strings(ctypes.Structure):
    """The native loop's table of a run's String values (``cosim_strings``: malloc'ed copies)."""
    _fields_ = [("items", ctypes.POINTER(ctypes.c_char_p)), ("n", ctypes.c_int64), ("cap", ctypes.c_int64)]


class _Plan(ctypes.Structure):
    """One component of the native loop's plan (``cosim_component`` in cosim/master/stepper.c)."""
    _fields_ = [("handle", ctypes.c_void_p), ("set_real", ctypes.c_void_p), ("do_step", ctypes.c_void_p),
                ("get_real", ctypes.c_void_p), ("in_vr", ctypes.c_void_p), ("in_val", ctypes.c_void_p),
                ("in_src", ctypes.c_void_p), ("n_in", ctypes.c_size_t), ("scaled", ctypes.c_void_p),
                ("scale", ctypes.c_void_p), ("n_scaled", ctypes.c_size_t), ("out_vr", ctypes.c_void_p),
                ("out_val", ctypes.c_void_p), ("n_out", ctypes.c_size_t), ("discrete", ctypes.c_int64),
                ("groups", _DiscretePlan * 2), ("texts", ctypes.c_int64), ("text", _TextPlan)]


class _Failure(ctypes.Structure):
    """Where the native loop stopped (``cosim_failure``): plan index, call (an index of :data:`_CALLS`),
    status; for a value a strict map does not hold, the discrete group, the input and the value."""
    _fields_ = [("component", ctypes.c_int64), ("call", ctypes.c_int64), ("status", ctypes.c_int64),
                ("group", ctypes.c_int64), ("input", ctypes.c_int64), ("value", ctypes.c_double)]


_CALLS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal", "fmi2SetInteger", "fmi2GetInteger", "fmi2SetBoolean",
          "fmi2GetBoolean", "map", "fmi2SetString", "fmi2GetString", "copying the values of fmi2GetString")
_NATIVE: list = []                      # [(the loaded function or None, why not)] once tried in this process


def _compiler() -> list[str] | None:
    """The C compiler command: ``$CC`` if set (split as a shell would), else gcc or cc; None if not found."""
    cc = shlex.split(os.environ.get("CC", ""))
    if cc:
        found = shutil.which(cc[0])
        return [found, *cc[1:]] if found else None
    found = shutil.which("gcc") or shutil.which("cc")
    return [found] if found else None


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
    library = ctypes.CDLL(str(path))
    fn = library.cosim_run_rows                         # CDLL: the GIL is released while it runs
    fn.strings_add, fn.strings_free = library.cosim_strings_add, library.cosim_strings_free
    fn.strings_add.argtypes, fn.strings_add.restype = [ctypes.POINTER(_Strings), ctypes.c_char_p], ctypes.c_int64
    fn.strings_free.argtypes, fn.strings_free.restype = [ctypes.POINTER(_Strings)], None
    i64, ptr = ctypes.c_int64, ctypes.c_void_p
    fn.argtypes = [ptr, i64, ctypes.c_int, ptr, ctypes.c_double, ctypes.c_double, ctypes.POINTER(i64), i64, i64,
                   i64, i64, ptr, i64, ptr, ptr, i64, ptr, ptr, i64, ptr, ctypes.POINTER(_Failure)]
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


#: the FMI 2.0 types whose values are whole numbers (an Enumeration's is its item's number)
_DISCRETE = ("Integer", "Enumeration", "Boolean")


def _checked_transform(label: str, sv, dv, transform):
    """The transform of the connection ``label`` from ``sv`` to ``dv`` (None for none or an identity
    Linear), or ConfigurationError naming what the connection's types do not allow.

    Without a transform the types must be the same. A :class:`Linear` feeds a Real from a Real, an
    Integer or an Enumeration; a :class:`ValueMap` connects Integer, Enumeration and Boolean
    variables, its values of the source's and the destination's types (into a Boolean from
    another type only with ``unmapped="error"``).
    """
    types = f"{sv.type} {label.partition(' -> ')[0]} -> {dv.type} {label.partition(' -> ')[2]}"
    if transform is None:
        if sv.type != dv.type:
            hint = ("a Linear transform" if dv.type == "Real" and sv.type in ("Integer", "Enumeration") else
                    "a ValueMap" if sv.type in _DISCRETE and dv.type in _DISCRETE else None)
            raise ConfigurationError(f"{label}: {types} connects different types"
                                     + (f": give the connection {hint}" if hint else ""))
        return None
    if isinstance(transform, Linear):
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                   for x in (transform.factor, transform.offset)):
            raise ConfigurationError(f"{label}: {transform!r} needs a finite factor and offset")
        if dv.type != "Real" or sv.type not in ("Real", "Integer", "Enumeration"):
            raise ConfigurationError(f"{label}: {types}: a Linear transform feeds a Real input from a Real, "
                                     f"Integer or Enumeration output")
        return None if transform.is_identity else transform
    if isinstance(transform, ValueMap):
        if sv.type not in _DISCRETE or dv.type not in _DISCRETE:
            raise ConfigurationError(f"{label}: {types}: a ValueMap connects Integer, Enumeration and Boolean "
                                     f"variables")
        for side, var, values in (("source", sv, [a for a, _ in transform.pairs]),
                                  ("destination", dv, [b for _, b in transform.pairs])):
            for v in values:
                if not (isinstance(v, bool) if var.type == "Boolean" else
                        isinstance(v, int) and not isinstance(v, bool) and INT32[0] <= v <= INT32[1]):
                    wanted = "true or false" if var.type == "Boolean" else "whole numbers (a C int)"
                    raise ConfigurationError(f"{label}: the ValueMap's {side} value {v!r} is not a {var.type} "
                                             f"value: give {wanted}")
        if dv.type == "Boolean" and sv.type != "Boolean" and transform.unmapped == "keep":
            raise ConfigurationError(f"{label}: {types}: an unmapped {sv.type} value is no Boolean: give the "
                                     f"ValueMap unmapped='error' (or map every value)")
        return transform
    raise ConfigurationError(f"{label}: the transform {transform!r} is not a cosim.master.coupling.Linear or ValueMap")


def no_such_variable(comp: str, kind: str, var: str, valid: Sequence[str], model: str, path) -> str:
    """The message for a name the component's FMU lacks: the valid names and the closest of them; for a
    file named like one of the project's FMUs that holds another model, what the file holds."""
    from cosim.fmus.sources import FMU_SOURCES

    path = Path(path)
    if model != path.stem and path.stem in FMU_SOURCES:
        return (f"{comp} has no {kind} {var!r}: its FMU file {str(path)!r} holds the model {model!r}, "
                f"not {path.stem!r}, and {model!r} has no such variable")
    if not valid:
        return f"{comp} has no {kind} {var!r}: the model {model!r} has no {kind} at all"
    return f"{comp} has no {kind} {var!r}: valid names are {', '.join(valid)}{_closest(var, valid)}"


def _closest(name: str, valid: Sequence[str]) -> str:
    """`` (did you mean 'x'?)`` for the valid name closest to a misspelt one, else ``""``."""
    close = difflib.get_close_matches(name, list(valid), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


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
    #: (j, factor, offset) of the inputs whose connection has a Linear transform: in_val[j] = f * value + o
    scaled: list = field(default_factory=list)
    #: its Integer and Boolean :class:`_Group` (empty when it has none), its String group or None
    discrete: list = field(default_factory=list)
    text: Any = None
    #: it has Integer, Boolean or String variables in the loop
    typed: bool = False
    groups: Any = None                    # _wire's list of each group's inputs and outputs, while it wires
    #: initialised and no call answered fmi2Error or fmi2Fatal: fmi2Terminate is allowed (FMI 2.0 call order)
    terminable: bool = False


#: the loop's groups of variables: Real, Integer (and Enumeration), Boolean, String
_GROUP = {"Real": 0, "Integer": 1, "Enumeration": 1, "Boolean": 2, "String": 3}
_GROUP_TYPE = ("Real", "Integer", "Boolean", "String")


def _discrete_text(value: float, fmi_type: str) -> str:
    """A discrete value of the loop (a double) as a user writes it: ``true``, ``3``."""
    if fmi_type == "Boolean":
        return "true" if value else "false"
    return str(int(value))


class _Group:
    """The Integer (and Enumeration), Boolean or String variables of one component in the loop.

    ``inputs``: (variable, its source's slot in the buffer, the connection's transform or None,
    what feeds it, the source's FMI type); ``outputs``: (variable, its slot in the buffer).
    Inputs are set through ``in_val`` (C ints, or ``char *`` for Strings), outputs read into
    ``out_val`` and copied into the buffer; ``copies`` holds (j, source slot, value map or None,
    strict) per input, ``dst`` (j, slot) per output.
    """

    def __init__(self, g: int, functions, inputs, outputs):
        name = _GROUP_TYPE[g]
        self.set_name, self.get_name = f"fmi2Set{name}", f"fmi2Get{name}"
        self.set, self.get = functions[self.set_name], functions[self.get_name]
        self.boolean = g == 2
        item = ctypes.c_char_p if g == 3 else ctypes.c_int
        self.n_in, self.n_out = len(inputs), len(outputs)
        self.in_vr = (ctypes.c_uint * self.n_in)(*[dv.valueReference for dv, *_ in inputs])
        self.in_val = (item * self.n_in)()
        maps = [None if tf is None else {float(a): float(b) for a, b in tf.pairs} for _, _, tf, _, _ in inputs]
        self.copies = [(j, src, table, tf is not None and tf.unmapped == "error")
                       for j, ((_, src, tf, _, _), table) in enumerate(zip(inputs, maps))]
        self.labels = [label for *_, label, _ in inputs]
        self.source_types = [t for *_, t in inputs]
        self.out_vr = (ctypes.c_uint * self.n_out)(*[v.valueReference for v, _ in outputs])
        self.out_val = (item * self.n_out)()
        self.dst = [(j, slot) for j, (_, slot) in enumerate(outputs)]

    def text_plan(self, strings) -> tuple[_TextPlan, list]:
        """This String group as the native loop's ``cosim_text`` over the table ``strings``
        (a :class:`_Strings`), and the arrays it points to."""
        x = _TextPlan()
        i64, address = ctypes.c_int64, ctypes.addressof
        in_src = (i64 * max(self.n_in, 1))(*[src for _, src, _, _ in self.copies])
        out_dst = (i64 * max(self.n_out, 1))(*[slot for _, slot in self.dst])
        x.set, x.get = (ctypes.cast(f, ctypes.c_void_p).value for f in (self.set, self.get))
        x.in_vr, x.in_val, x.in_src, x.n_in = address(self.in_vr), address(self.in_val), address(in_src), self.n_in
        x.out_vr, x.out_val, x.out_dst, x.n_out = address(self.out_vr), address(self.out_val), address(out_dst), \
            self.n_out
        x.strings = address(strings)
        return x, [in_src, out_dst]

    def plan(self) -> tuple[_DiscretePlan, list]:
        """This group as the native loop's ``cosim_discrete``, and the arrays it points to."""
        d = _DiscretePlan()
        i64 = ctypes.c_int64
        tables = [(table, strict) for _, _, table, strict in self.copies if table is not None]
        index = iter(range(len(tables)))
        in_src = (i64 * max(self.n_in, 1))(*[src for _, src, _, _ in self.copies])
        in_map = (i64 * max(self.n_in, 1))(*[-1 if table is None else next(index) for _, _, table, _ in self.copies])
        pairs = (ctypes.c_double * max(2 * sum(len(t) for t, _ in tables), 1))(
            *[x for t, _ in tables for pair in t.items() for x in pair])
        starts = (i64 * (len(tables) + 1))(*itertools.accumulate([0] + [len(t) for t, _ in tables]))
        strict = (i64 * max(len(tables), 1))(*[int(s) for _, s in tables])
        out_dst = (i64 * max(self.n_out, 1))(*[slot for _, slot in self.dst])
        address = ctypes.addressof
        d.set, d.get = (ctypes.cast(f, ctypes.c_void_p).value for f in (self.set, self.get))
        d.in_vr, d.in_val, d.in_src, d.in_map, d.n_in = (address(self.in_vr), address(self.in_val), address(in_src),
                                                         address(in_map), self.n_in)
        d.pairs, d.map_start, d.strict = address(pairs), address(starts), address(strict)
        d.out_vr, d.out_val, d.out_dst, d.n_out = address(self.out_vr), address(self.out_val), address(out_dst), \
            self.n_out
        d.boolean = int(self.boolean)
        return d, [in_src, in_map, pairs, starts, strict, out_dst]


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
    connections : sequence of (source, destination) or (source, destination, transform)
        ``("Trajectory.y", "AdalineSmc.y_ref")``: an output to an input. A transform
        (:class:`cosim.master.coupling.Linear`) changes the value on its way: the destination gets
        ``factor * source + offset`` at every step (in both loops, the first step's values
        from the initial outputs included); None or an identity transform hands the value on
        unchanged, bit for bit.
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
    judged : sequence of names, optional
        Recorded variables that are also kept at every step whatever ``record_every`` (the
        columns a caller's metrics judge). With ``record_every`` > 1 the result's
        ``full_rate`` holds them, one row per step (see :meth:`run`); with 1 the result
        itself has every step.
    echo_log : bool
        Print the FMUs' warnings and errors to stderr as they come.
    inputs : cosim.master.coupling.InputSignals, optional
        Values of inputs that no connection feeds (``cosim run --input FILE.csv``): before the
        step from ``t_k = t0 + k h`` the master sets each named input to its value at ``t_k``
        (``inputs.values_at`` is asked once per run for the whole time grid of the steps), in
        both loops. A name that is not an input, or is connected, is refused (ConfigurationError).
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
                 inputs: InputSignals | None = None, loop: str | None = None, judged: Sequence[str] | None = None):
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
        self.connections, self.transforms = [], {}
        for connection in connections:
            if len(connection) not in (2, 3):
                raise ConfigurationError(f"connection {connection!r}: give (source, destination) or "
                                         f"(source, destination, transform)")
            (sc, sv), (dc, dv) = self._variable(connection[0], "output"), self._variable(connection[1], "input")
            if (dc, dv.name) in self.transforms:
                raise ConfigurationError(f"input {dc}.{dv.name} is connected twice")
            transform = connection[2] if len(connection) == 3 else None
            self.transforms[(dc, dv.name)] = _checked_transform(f"{sc}.{sv.name} -> {dc}.{dv.name}", sv, dv,
                                                                transform)
            self.connections.append(((sc, sv), (dc, dv)))
        self.signals, self.inputs = inputs, self._signal_inputs(inputs)
        #: the String values of the last run, which String columns and buffer slots index
        self.strings: list[str] = []
        self._string_bytes: list[bytes] = []
        self._string_codes: dict[bytes, int] = {}
        self.parameters = []
        for qname, value in (parameters or {}).items():
            comp, var = self._start_variable(qname)
            self.parameters.append((comp, var, _convert(qname, var, value, self.components[comp].md.modelName)))
        if record is None:
            record = [f"{c.name}.{v.name}" for c in self.components.values()
                      for v in c.md.modelVariables if v.causality == "output"]
        self.record = [self._variable(qname, None) for qname in record]
        recorded = set(self.recorded_names)
        unrecorded = [q for q in (judged or ()) if q not in recorded]
        if unrecorded:
            raise ConfigurationError(f"judged column {unrecorded[0]!r} is not recorded: the judged columns are "
                                     f"among the recorded ones ({', '.join(self.recorded_names)})")
        #: the recorded variables kept at every step (``judged``), each once
        self.judged = list(dict.fromkeys(judged or ()))

    def _signal_inputs(self, signals) -> list[tuple[str, Any]]:
        """The (component, variable) of each name of the input signals, checked."""
        if signals is None:
            return []
        if not isinstance(signals, InputSignals) or isinstance(signals.names, str):
            raise ConfigurationError(f"inputs {signals!r}: give a cosim.master.coupling.InputSignals (names and "
                                     f"values_at(times))")
        fed = {(dc, dv.name): f"{sc}.{sv.name}" for (sc, sv), (dc, dv) in self.connections}
        out = []
        for qname in signals.names:
            comp, var = self._variable(qname, "input")
            if (comp, var.name) in fed:
                raise ConfigurationError(f"input signal {qname}: {qname} is connected (from {fed[comp, var.name]}); "
                                         f"an input signal feeds only unconnected inputs")
            if (comp, var) in out:
                raise ConfigurationError(f"input signal {qname} is given twice")
            out.append((comp, var))
        return out

    def _signal_values(self, times: np.ndarray) -> np.ndarray | None:
        """The input signals' values at the steps' start ``times`` [s], one row per step (None without
        signals), or ConfigurationError naming the signal and what is wrong with its values."""
        if not self.inputs:
            return None
        got = list(self.signals.values_at(times))
        if len(got) != len(self.inputs):
            raise ConfigurationError(f"the input signals gave {len(got)} value arrays for {len(self.inputs)} "
                                     f"names ({', '.join(self.signals.names)})")
        out = np.empty((len(times), len(self.inputs)))
        for i, ((comp, var), values) in enumerate(zip(self.inputs, got)):
            out[:, i] = self._signal_column(f"{comp}.{var.name}", var, values, times)
        return out

    def _signal_column(self, qname: str, var, values, times: np.ndarray) -> np.ndarray:
        """An input signal's values as the loop holds them (doubles: a number, 0 or 1, a String's index
        in :attr:`strings`), or ConfigurationError naming the first value not of the input's type."""
        accepted = {"Real": "finite numbers", "Integer": f"whole numbers from {INT32[0]} to {INT32[1]}",
                    "Enumeration": f"whole numbers from {INT32[0]} to {INT32[1]}",
                    "Boolean": "true or false (or 0 and 1)", "String": "strings"}[var.type]
        values = np.asarray(values, dtype=object if var.type == "String" else None)
        if values.shape != (len(times),):
            raise ConfigurationError(f"input signal {qname}: {values.shape} values for {len(times)} times")
        if var.type == "String":
            bad = [k for k, v in enumerate(values) if not isinstance(v, str)]
            if not bad:
                codes = {}
                return np.array([codes.setdefault(v, self._intern(v.encode("utf-8"))) for v in values], dtype=float)
        else:
            try:
                column = values.astype(np.float64)
            except (TypeError, ValueError):
                raise ConfigurationError(f"input signal {qname}: its values are not numbers "
                                         f"({var.type} {qname} takes {accepted})") from None
            ok = np.isfinite(column)
            if var.type in ("Integer", "Enumeration"):
                ok &= (column == np.round(column)) & (column >= INT32[0]) & (column <= INT32[1])
            elif var.type == "Boolean":
                ok &= (column == 0) | (column == 1)
            bad = np.flatnonzero(~ok)
            if not len(bad):
                return column
        value = values[bad[0]]
        value = value.item() if isinstance(value, np.generic) else value
        raise ConfigurationError(f"input signal {qname} = {value!r} at t = {times[bad[0]]:.9g} s: "
                                 f"{qname} takes {accepted}")

    def _intern(self, value: bytes) -> int:
        """The index in :attr:`strings` of an input signal's String value, added if it is new."""
        code = self._string_codes.get(value)
        if code is None:
            code = self._string_codes[value] = self._add_string(value)
        return code

    def _add_string(self, value: bytes) -> int:
        """Add a String value to :attr:`strings`; its index."""
        self.strings.append(value.decode("utf-8", "replace"))
        self._string_bytes.append(value)
        return len(self._string_bytes) - 1

    def _native_strings(self, table: "_Strings") -> None:
        """Take the String values the native loop has added to its ``table`` since the last call."""
        texts = self._string_bytes
        for i in range(len(texts), table.n):
            self._add_string(table.items[i])

    @property
    def recorded_names(self) -> list[str]:
        """The result's columns, ``Component.variable``, in the order recorded."""
        return [f"{c}.{v.name}" for c, v in self.record]

    @property
    def recorded_types(self) -> list[str]:
        """The FMI type of each recorded column ("Real", "Integer", "Enumeration", "Boolean", "String")."""
        return [v.type for _, v in self.record]

    @property
    def string_variables(self) -> list[str]:
        """The String variables the loop exchanges or records (the native loop does not step them)."""
        found = [f"{c}.{v.name}" for c, v in self.record if v.type == "String"]
        found += [f"{c}.{v.name}" for pair in self.connections for c, v in pair if v.type == "String"]
        found += [f"{c}.{v.name}" for c, v in self.inputs if v.type == "String"]
        return list(dict.fromkeys(found))

    def _variable(self, qname: str, causality):
        comp, var = _qualified(qname)
        if comp not in self.components:
            raise ConfigurationError(f"unknown component {comp!r} in {qname!r}: components are "
                                     f"{', '.join(self.components)}{_closest(comp, list(self.components))}")
        variables = self.components[comp].vars
        wanted = (causality,) if isinstance(causality, str) else causality
        if var not in variables or (wanted and variables[var].causality not in wanted):
            valid = sorted(v for v, sv in variables.items() if not wanted or sv.causality in wanted)
            kind = " or ".join(wanted) if wanted else "variable"
            c = self.components[comp]
            raise ConfigurationError(no_such_variable(comp, kind, var, valid, c.md.modelName, c.path))
        return comp, variables[var]

    def _start_variable(self, qname: str):
        """The component and variable of a start value's name: one that FMI 2.0 lets a host set before
        initialisation (:func:`start_value_refusal`), else ConfigurationError saying why not."""
        comp, name = _qualified(qname)
        if comp in self.components and name in self.components[comp].vars:
            var = self.components[comp].vars[name]
            why = start_value_refusal(var)
            if why is not None:
                raise ConfigurationError(f"{qname} takes no start value: it {why}; FMI 2.0 lets a host set "
                                         "parameters, inputs and variables with initial exact or approx")
            return comp, var
        c = self.components.get(comp)
        if c is None:
            return self._variable(qname, None)              # names the unknown component
        valid = sorted(v for v, sv in c.vars.items() if sv.causality in ("parameter", "input")
                       and start_value_refusal(sv) is None)
        raise ConfigurationError(no_such_variable(comp, "parameter or input", name, valid, c.md.modelName, c.path))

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
        :class:`cosim.master.result.CsvStream`) is told of rows ``r0 .. r1 - 1`` of the arrays the result
        will hold once they are recorded and final: after each call of the native loop (calls of
        about 0.02 s then), about every 0.02 s of the Python loop, at the end and before a failure is raised (so it has seen every
        row of the partial result too). It must not raise or keep the GIL long.

        A component whose doStep returns fmi2Discard with its fmi2Terminated status true ends the
        run normally (FMI 2.0's terminateSimulation): at its fmi2LastSuccessfulTime T if it gives
        one within the step, else at the step's end. Its outputs are read and recorded as the last
        row, at T (the other components' values as last read: in Gauss-Seidel those before it in
        ``order`` have made that step, those after it have not; in Jacobi none has been read), and
        the result's status is "terminated by COMPONENT at t = T s: its last log message". A
        discard without fmi2Terminated stops the run with :class:`CoSimulationError`.

        With ``judged`` columns and ``record_every`` > 1, ``result.full_rate`` is a :class:`Result`
        of those columns at every step, ``t = t0 + k h`` for k = 0 .. the last completed step (and
        the end time of a run an FMU ended), the same doubles a run recording every step records;
        a :class:`CoSimulationError`'s partial result has it up to the last completed step, which
        may lie past the last recorded row. Otherwise ``full_rate`` is None. Both loops fill it.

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
        self._check_recording(n_rows, stop_time, n_steps)  # before anything is allocated or instantiated
        for kept in (self.strings, self._string_bytes, self._string_codes):   # in place: a CsvStream reads them
            kept.clear()
        signals = self._signal_values(start_time + np.arange(n_steps, dtype=float) * h)
        stepper, table = None, None
        if not profile and self.loop != "python":
            stepper, why = native_stepper()
            if stepper is None and self.loop == "native":
                raise ConfigurationError(f"the native stepping loop is not available: {why} "
                                         f"(loop='auto' or COSIM_LOOP=python steps in Python)")
        self.used_loop = "python" if stepper is None else "native"
        wall0 = _time.perf_counter()
        try:
            self._instantiate(start_time, None if signals is None else signals[0])
            buffer, names = self._wire()
            view = np.frombuffer(buffer, dtype=np.float64) if len(buffer) else np.zeros(0)
            keep_names = self.recorded_names
            # only the recorded columns are kept (the rest of the buffer feeds connections)
            keep = np.array([names.index(n) for n in keep_names], dtype=np.intp)
            judged = np.array([names.index(n) for n in self.judged], dtype=np.intp)
            full = ftimes = None                               # the judged columns at every step
            if every > 1 and len(judged):
                full = np.empty((n_steps + 1, len(judged)))
                ftimes = np.arange(n_steps + 1, dtype=np.int64).astype(float)
                ftimes *= h                                    # as the recorded times: the same doubles
                ftimes += start_time
                np.take(view, judged, out=full[0])
            whole = keep_names == names and not self.inputs
            signal_slots = np.arange(len(names), len(names) + len(self.inputs))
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
                    if self.string_variables:                  # the C loop's table, from Python's values
                        table = _Strings()
                        for value in self._string_bytes:
                            if stepper.strings_add(table, value) < 0:
                                raise MemoryError("no memory for the String values of the native loop")
                    native = self._native_plan(plan, buffer, keep, data, signals, table, judged, full)
                    rows, row_seconds = 1, None                # rows in the next call, seconds per row
                    while done < n_rows:
                        rows = min(rows, n_rows - done)
                        c0 = clock()
                        got, k, failed = self._native_rows(stepper, native, plan, start_time, h, k, n_steps,
                                                           every, done, done + rows)
                        if table is not None:
                            self._native_strings(table)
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
                            if signals is not None:
                                view[signal_slots] = signals[k]
                            step(plan, start_time + k * h, h)
                            k += 1
                            if full is not None:
                                np.take(view, judged, out=full[k])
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
            except _Terminated as end:
                try:
                    self._read_outputs(end.component, end.time)
                except CoSimulationError:                      # the outputs stay as last read
                    pass
                if end.time > times[done - 1]:                 # else the last row is at that time already
                    times[done] = end.time
                    np.take(view, keep, out=data[done])
                    done += 1
                steps = k + 1                                  # rows of the judged columns
                if full is not None and end.time > ftimes[k]:
                    ftimes[steps] = end.time
                    np.take(view, judged, out=full[steps])
                    steps += 1
                times, data = times[:done], data[:done]
                tell()
                if progress is not None:
                    try:
                        progress(end.time, stop_time)
                    except CoSimulationError:              # the run is complete: nothing left to stop
                        pass
                result = Result(times, keep_names, data, status=end.status, wall_time=_time.perf_counter() - wall0,
                                types=self.recorded_types, strings=list(self.strings))
                return self._with_full_rate(result, ftimes, full, steps)
            except CoSimulationError as exc:
                tell()
                exc.result = self._with_full_rate(
                    Result(times[:done], keep_names, data[:done], status=f"failed at t = {exc.time:.6g} s: {exc}",
                           wall_time=_time.perf_counter() - wall0, types=self.recorded_types,
                           strings=list(self.strings)), ftimes, full, k + 1)
                raise
            loop = clock() - loop0
            result = self._with_full_rate(Result(times, keep_names, data, status="ok",
                                                 wall_time=_time.perf_counter() - wall0, types=self.recorded_types,
                                                 strings=list(self.strings)), ftimes, full, n_steps + 1)
            if profile:
                result.profile = {**timers, "recording": recording, "loop": loop, "steps": k}
            return result
        finally:
            self._free()
            if table is not None:
                stepper.strings_free(table)

    def _with_full_rate(self, result: Result, times, full, rows: int) -> Result:
        """``result`` with ``full_rate``: the first ``rows`` rows of the judged columns ``full`` at the
        step times ``times`` (nothing when ``full`` is None)."""
        if full is not None:
            types = dict(zip(self.recorded_names, self.recorded_types))
            result.full_rate = Result(times[:rows], self.judged, full[:rows], status=result.status,
                                      wall_time=result.wall_time, types=[types[n] for n in self.judged],
                                      strings=result.strings)
        return result

    def _native_rows(self, stepper, native, plan, start_time, h, k, n_steps, every, row0, row1):
        """Step from step count ``k`` through rows ``row0 .. row1 - 1`` in C (see cosim/master/stepper.c).

        Returns the rows recorded, the step count reached, and None, or after a call that
        returned more than fmi2Warning the arguments of :meth:`_check` that report it: the
        component, the call and its time (the step's start, its end for the get calls), the status
        (for a value a strict ValueMap does not hold: the call "map" and, as the status, the
        discrete group's index, the input's and the value).
        """
        reached, failure = ctypes.c_int64(k), _Failure()
        got = stepper(*native["head"], start_time, h, ctypes.byref(reached), n_steps, every, row0, row1,
                      *native["tail"], ctypes.byref(failure))
        k = reached.value
        if got == row1 - row0:
            return got, k, None
        call = _CALLS[failure.call]
        t = start_time + k * h
        status = (failure.group, failure.input, failure.value) if call == "map" else failure.status
        return got, k, (plan[failure.component], call, t + h if call.startswith(("fmi2Get", "copying")) else t,
                        status)

    def _native_plan(self, plan, buffer, keep, data, signals=None, strings=None, judged=None, full=None) -> dict:
        """The native loop's arguments before and after the time ones, and the arrays they point to.

        ``head``: the plan (one :class:`_Plan` per component, in stepping order), its length, Jacobi
        or not, the output buffer; ``tail``: the recorded columns' buffer indices, their number and
        the result array (C order, a row per record), the input signals' values (a row per step,
        or None) and their number; they fill the last slots of the buffer; then the judged columns'
        buffer indices, their number and their array ``full`` (C order, a row per step; None: none
        kept). ``strings`` is the run's table of String values (a :class:`_Strings`) if String
        variables are in the loop.
        """
        structs = (_Plan * len(plan))()
        sources = []
        address = ctypes.addressof
        for s, c in zip(structs, plan):
            src = (ctypes.c_int64 * max(c.n_in, 1))(*[j for _, j in sorted(c.copies)])
            scaled = getattr(c, "scaled", [])
            which = (ctypes.c_int64 * max(len(scaled), 1))(*[j for j, _, _ in scaled])
            scale = (ctypes.c_double * max(2 * len(scaled), 1))(*[x for _, f, o in scaled for x in (f, o)])
            sources += [src, which, scale]
            s.scaled, s.scale, s.n_scaled = address(which), address(scale), len(scaled)
            s.handle = c.handle
            s.set_real, s.do_step, s.get_real = (ctypes.cast(f, ctypes.c_void_p).value
                                                 for f in (c.set_real, c.do_step, c.get_real))
            s.in_vr, s.in_val, s.in_src, s.n_in = address(c.in_vr), address(c.in_val), address(src), c.n_in
            s.out_vr, s.out_val, s.n_out = address(c.out_vr), address(c.out_val), c.n_out
            discrete = getattr(c, "discrete", [])
            s.discrete = int(bool(discrete))
            for i, g in enumerate(discrete):
                s.groups[i], arrays = g.plan()
                sources += arrays
            if getattr(c, "text", None) is not None:
                s.texts = 1
                s.text, arrays = c.text.text_plan(strings)
                sources += arrays
        columns = np.ascontiguousarray(keep, dtype=np.int64)
        judged = np.ascontiguousarray([] if full is None else judged, dtype=np.int64)
        for array in (data, full):
            if array is not None and not (array.flags.c_contiguous and array.flags.writeable
                                          and array.dtype == np.float64):
                raise ValueError("the result arrays must be writeable C-ordered float64 arrays")
        return {"head": (address(structs), len(plan), int(self.algorithm == "jacobi"), address(buffer)),
                "tail": (columns.ctypes.data, len(columns), data.ctypes.data,
                         None if signals is None else signals.ctypes.data, 0 if signals is None else signals.shape[1],
                         address(buffer) + 8 * (len(buffer) - (0 if signals is None else signals.shape[1])),
                         judged.ctypes.data, len(judged), None if full is None else full.ctypes.data),
                "keep": (structs, sources, columns, buffer, data, signals, judged, full)}

    def _check_recording(self, n_rows: int, stop_time: float, n_steps: int = 0) -> None:
        """ConfigurationError if ``n_rows`` rows of the recorded columns (and the input signals' values
        at ``n_steps`` steps, and the judged columns at every step when not every step is recorded)
        would not fit in the budget."""
        need = n_rows * (len(self.record) + 2) * 8          # the columns, time, and the time grid made
        need += n_steps * (len(self.inputs) + 1) * 8 if self.inputs else 0   # the signals and their times
        full = (n_steps + 1) * (len(self.judged) + 1) * 8 if self.judged and self.record_every > 1 else 0
        budget, what = recording_budget()
        if need + full > budget:
            every = "every step" if self.record_every == 1 else f"every {self.record_every} steps"
            judged = (f" and the {len(self.judged)} columns the metrics judge at every step ({n_steps + 1:,} rows)"
                      if full else "")
            hint = ("use a shorter --stop-time (the metrics' columns are kept at every step whatever "
                    "--output-interval)" if full > budget else "use --output-interval or a shorter --stop-time")
            raise ConfigurationError(
                f"recording {n_rows:,} rows of {len(self.record)} columns ({every} of {self.step:g} s up to "
                f"t = {stop_time:g} s){judged} needs {_bytes(need + full)}, more than {what} ({_bytes(budget)}): "
                f"{hint}")

    def _instantiate(self, start_time, signals=None):
        """Instantiate and initialise every component, in FMI 2.0's order (as fmpy does).

        Per component fmi2Instantiate and fmi2SetupExperiment, then the start values
        (:attr:`parameters`), then fmi2EnterInitializationMode of every component, the input
        signals' values at the start time (``signals``: one per :attr:`inputs`, as the loop holds
        them), the initialisation exchange (:meth:`_exchange_initial_values`) and
        fmi2ExitInitializationMode of every component. An FMU that logs an error while it exits
        initialisation has refused its parameters, even if the call returns fmi2OK.
        """
        self._callbacks = cb = _callbacks(self._logger)
        for comp in self.components.values():
            md = comp.md
            comp.slave = FMU2Slave(guid=md.guid, unzipDirectory=self._unzip[comp.path],
                                   modelIdentifier=md.coSimulation.modelIdentifier, instanceName=comp.name)
            self._call(comp, "fmi2Instantiate", start_time,
                       lambda s=comp.slave: s.instantiate(callbacks=cb, loggingOn=True))
            self._call(comp, "fmi2SetupExperiment", start_time,
                       lambda s=comp.slave: s.setupExperiment(startTime=start_time))
        for comp_name, var, value in self.parameters:
            comp = self.components[comp_name]
            self._call(comp, f"set {var.name} = {value!r}", start_time,
                       lambda: _set_value(comp.slave, var, value))
        for comp in self.components.values():
            self._call(comp, "fmi2EnterInitializationMode", start_time, comp.slave.enterInitializationMode)
        for (comp_name, var), value in zip(self.inputs, [] if signals is None else signals):
            comp = self.components[comp_name]
            value = self.strings[int(value)] if var.type == "String" else value
            self._call(comp, f"fmi2Set{_fmi_type(var)} {var.name}", start_time,
                       lambda: _set_value(comp.slave, var, value))
        self._exchange_initial_values(start_time)
        for comp in self.components.values():
            before = len(self._logger.messages.get(comp.name, []))
            self._call(comp, "fmi2ExitInitializationMode", start_time, comp.slave.exitInitializationMode)
            comp.terminable = True
            logged = self._logger.messages.get(comp.name, [])[before:]
            errors = [m for m in logged if m.startswith(("[error]", "[fatal]"))]
            if errors:
                comp.terminable = False
                raise CoSimulationError(comp.name, "fmi2ExitInitializationMode", start_time, "error", errors)

    def _links(self) -> list[tuple]:
        """Each connection as (source component, its variable, destination component, its variable,
        transform or None)."""
        return [(sc, sv, dc, dv, self.transforms.get((dc, dv.name))) for (sc, sv), (dc, dv) in self.connections]

    def _exchange_initial_values(self, t: float) -> None:
        """In initialisation mode, hand every connected output to its inputs in dependency order.

        The order is a topological one of the graph whose edges run from each output to the
        inputs it is connected to and from each input to the outputs of its component that
        depend on it at initialisation (:func:`initial_dependencies`): each output is read once
        the inputs it depends on are set, so the first row is consistent. Values of every FMI 2.0
        type pass, through the connection's transform if it has one. An algebraic loop (outputs
        that depend, through connections, on themselves) is solved by fixed-point iteration, its
        components in stepping order, until no output in it changes by more than
        :data:`INIT_RTOL` relative plus :data:`INIT_ATOL` (discrete values: not at all) from one
        sweep to the next; one that has not converged after :data:`INIT_SWEEPS` sweeps is a
        ConfigurationError naming the loop's variables.
        """
        links = self._links()
        if not links:
            return
        feeds = {(dc, dv.name): (sc, sv, transform) for sc, sv, dc, dv, transform in links}
        variables = {("out", sc, sv.name): sv for sc, sv, _, _, _ in links}
        variables.update({("in", dc, dv.name): dv for _, _, dc, dv, _ in links})
        edges = {node: [] for node in variables}
        for sc, sv, dc, dv, _ in links:
            if ("in", dc, dv.name) not in edges[("out", sc, sv.name)]:
                edges[("out", sc, sv.name)].append(("in", dc, dv.name))
        depends = {}
        for kind, comp, name in list(variables):
            if kind == "out":
                if comp not in depends:
                    depends[comp] = initial_dependencies(self.components[comp].md)
                for u in sorted(depends[comp].get(name, ())):
                    if ("in", comp, u) in edges:
                        edges[("in", comp, u)].append(("out", comp, name))
        values: dict[tuple[str, str], Any] = {}          # (component, output) -> its value now

        def get(comp_name, var):
            comp = self.components[comp_name]
            values[(comp_name, var.name)] = self._call(comp, f"fmi2Get{_fmi_type(var)} {var.name}", t,
                                                       lambda: _get_value(comp.slave, var))

        def put(comp_name, var):
            sc, sv, transform = feeds[(comp_name, var.name)]
            value = values[(sc, sv.name)]
            comp = self.components[comp_name]
            if isinstance(transform, ValueMap) and transform.unmapped == "error" and value not in transform.table:
                shown = ", ".join(_discrete_text(v, sv.type) for v in transform.table)
                raise CoSimulationError(comp_name, f"the connection {sc}.{sv.name} -> {comp_name}.{var.name}", t,
                                        "a value its ValueMap does not hold",
                                        [f"{_discrete_text(value, sv.type)} (mapped are {shown})"])
            if transform is not None:
                value = transform(value)
            self._call(comp, f"fmi2Set{_fmi_type(var)} {var.name}", t, lambda: _set_value(comp.slave, var, value))

        for group in _strongly_connected(edges):
            if len(group) == 1:
                kind, comp_name, name = group[0]
                (get if kind == "out" else put)(comp_name, variables[group[0]])
                continue
            outputs = [n for n in group if n[0] == "out"]
            for _, comp_name, name in outputs:
                get(comp_name, variables[("out", comp_name, name)])
            members = [c for c in self.order if any(n[1] == c for n in group)]
            for _ in range(INIT_SWEEPS):
                before = {(c, n): values[(c, n)] for _, c, n in outputs}
                for comp_name in members:
                    for node in group:
                        if node[0] == "in" and node[1] == comp_name:
                            put(comp_name, variables[node])
                    for node in group:
                        if node[0] == "out" and node[1] == comp_name:
                            get(comp_name, variables[node])
                if all(_settled(before[key], values[key]) for key in before):
                    break
            else:
                worst = max(before, key=lambda key: _change(before[key], values[key]))
                names = ", ".join(f"{c}.{n}" for _, c, n in group)
                raise ConfigurationError(
                    f"the algebraic loop at initialisation through {names} has not converged after {INIT_SWEEPS} "
                    f"sweeps (relative tolerance {INIT_RTOL:g}, absolute {INIT_ATOL:g}): {worst[0]}.{worst[1]} went "
                    f"from {before[worst]!r} to {values[worst]!r} in the last one")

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
        """Preallocated value-reference and value arrays, one output buffer for all components.

        Every variable the loop reads (recorded, or the source of a connection) has a slot in the
        buffer, a double: a Real's value, an Integer's or Enumeration's number, a Boolean's 0 or 1,
        a String's index in :attr:`strings`. A component's Real outputs are one slice of it (its
        fmi2GetReal writes there), its other outputs follow; the input signals take the last slots.
        Returns the buffer and the name of each slot (without the input signals').
        """
        reads: dict[str, list] = {c: [] for c in self.components}
        for comp, var in self.record:
            if var not in reads[comp]:
                reads[comp].append(var)
        for (sc, sv), _ in self.connections:
            if sv not in reads[sc]:
                reads[sc].append(sv)
        total = sum(len(v) for v in reads.values())
        buffer = (ctypes.c_double * (total + len(self.inputs)))()   # the outputs read, then the input signals
        names, offset, position = [], 0, {}
        for i, (comp, var) in enumerate(self.inputs):
            position[("", f"{comp}.{var.name}")] = total + i
        for name, comp in self.components.items():
            variables = sorted(reads[name], key=lambda v: _GROUP[v.type])      # Reals first, in their order
            for i, v in enumerate(variables):
                position[(name, v.name)] = offset + i
                names.append(f"{name}.{v.name}")
            reals = [v for v in variables if v.type == "Real"]
            comp.n_out = len(reals)
            comp.out_vr = (ctypes.c_uint * comp.n_out)(*[v.valueReference for v in reals])
            comp.out_val = (ctypes.c_double * comp.n_out).from_buffer(buffer, offset * 8)
            offset += len(variables)
            # connected inputs, then those an input signal feeds: (variable, its source's key in position)
            inputs = [(dv, (sc, sv.name)) for (sc, sv), (dc, dv) in self.connections if dc == name]
            inputs += [(dv, ("", f"{dc}.{dv.name}")) for dc, dv in self.inputs if dc == name]
            real_inputs = [(dv, key) for dv, key in inputs if dv.type == "Real"]
            comp.n_in = len(real_inputs)
            comp.in_vr = (ctypes.c_uint * comp.n_in)(*[dv.valueReference for dv, _ in real_inputs])
            comp.in_val = (ctypes.c_double * comp.n_in)()
            comp.copies = [(j, key) for j, (_, key) in enumerate(real_inputs)]
            comp.scaled = [(j, float(tf.factor), float(tf.offset)) for j, (dv, _) in enumerate(real_inputs)
                           for tf in [self.transforms.get((name, dv.name))] if tf is not None]
            comp.groups = [(g, [(dv, key) for dv, key in inputs if _GROUP[dv.type] == g],
                            [(v, position[(name, v.name)]) for v in variables if _GROUP[v.type] == g])
                           for g in (1, 2, 3)]
        for comp in self.components.values():
            comp.copies = [(j, position[key]) for j, key in comp.copies]
            f = comp.slave._functions
            comp.set_real, comp.do_step, comp.get_real = f["fmi2SetReal"], f["fmi2DoStep"], f["fmi2GetReal"]
            comp.handle = comp.slave.component
            groups = [_Group(g, f, [(dv, position[key], self.transforms.get((comp.name, dv.name)),
                                     self._source_of(comp.name, dv, key),
                                     self.components[key[0]].vars[key[1]].type if key[0] else dv.type)
                                    for dv, key in ins], outs)
                      for g, ins, outs in comp.groups]
            comp.discrete = groups[:2] if any(g.n_in or g.n_out for g in groups[:2]) else []
            comp.text = groups[2] if groups[2].n_in or groups[2].n_out else None
            comp.typed = bool(comp.discrete or comp.text)
            comp.groups = None
        self._buffer = buffer
        for comp in self.components.values():            # initial outputs
            if comp.n_out:
                self._check(comp, "fmi2GetReal", 0.0, comp.get_real(comp.handle, comp.out_vr, comp.n_out,
                                                                   comp.out_val))
            if comp.typed:
                self._get_typed(comp, 0.0)
        return buffer, names

    def _source_of(self, comp: str, dv, key) -> str:
        """``SOURCE -> Comp.input``: what feeds an input (a connection's source, or "input signal")."""
        return f"{key[0]}.{key[1]} -> {comp}.{dv.name}" if key[0] else f"input signal -> {comp}.{dv.name}"

    def _set_typed(self, c, t):
        """Set the Integer, Boolean and String inputs of component ``c`` from the buffer."""
        buf = self._buffer
        for g in c.discrete:
            if g.n_in:
                vals = g.in_val
                for j, src, table, strict in g.copies:
                    v = buf[src]
                    if table is not None:
                        if v in table:
                            v = table[v]
                        elif strict:
                            raise self._unmapped(c, g, j, v, t)
                    vals[j] = (v != 0.0) if g.boolean else int(v)
                status = g.set(c.handle, g.in_vr, g.n_in, vals)
                if status > 1:
                    self._check(c, g.set_name, t, status)
        g = c.text
        if g is not None and g.n_in:
            vals, texts = g.in_val, self._string_bytes
            for j, src, _, _ in g.copies:
                code = int(buf[src])
                vals[j] = texts[code] if 0 <= code < len(texts) else b""
            status = g.set(c.handle, g.in_vr, g.n_in, vals)
            if status > 1:
                self._check(c, g.set_name, t, status)

    def _get_typed(self, c, t):
        """Get the Integer, Boolean and String outputs of component ``c`` into the buffer."""
        buf = self._buffer
        for g in c.discrete:
            if g.n_out:
                status = g.get(c.handle, g.out_vr, g.n_out, g.out_val)
                if status > 1:
                    self._check(c, g.get_name, t, status)
                vals = g.out_val
                if g.boolean:
                    for j, slot in g.dst:
                        buf[slot] = 1.0 if vals[j] else 0.0
                else:
                    for j, slot in g.dst:
                        buf[slot] = vals[j]
        g = c.text
        if g is not None and g.n_out:
            status = g.get(c.handle, g.out_vr, g.n_out, g.out_val)
            if status > 1:
                self._check(c, g.get_name, t, status)
            vals, texts = g.out_val, self._string_bytes
            for j, slot in g.dst:                      # a value new to its slot is added (as in C)
                value, code = vals[j] or b"", int(buf[slot])
                if not (0 <= code < len(texts) and texts[code] == value):
                    buf[slot] = self._add_string(value)

    def _unmapped(self, c, g, j, value, t) -> "CoSimulationError":
        """The error of a value a strict ValueMap of an input of ``c`` does not hold."""
        label, table = g.labels[j], g.copies[j][2]
        shown = ", ".join(_discrete_text(v, g.source_types[j]) for v in table)
        return CoSimulationError(c.name, f"the connection {label}", t, "a value its ValueMap does not hold",
                                 [f"{_discrete_text(value, g.source_types[j])} (mapped are {shown})"])

    def _check(self, comp, call, t, status):
        if call == "map":                                  # the native loop's unmapped value
            group, j, value = status
            raise self._unmapped(comp, comp.discrete[group], j, value, t)
        if status == 2 and call == "fmi2DoStep":
            self._check_terminated(comp, t)
        if status > 1:
            if status >= 3:
                comp.terminable = False
            raise CoSimulationError(comp.name, call, t, _STATUS[status] if status < 6 else str(status),
                                    self._logger.last(comp.name))

    def _check_terminated(self, comp, t) -> None:
        """Raise :class:`_Terminated` if ``comp``, whose doStep from ``t`` returned fmi2Discard, says
        fmi2Terminated: at its fmi2LastSuccessfulTime if it gives one, else at the step's end.

        A pythonfmu FMU cannot end a simulation (its Python class has no way to ask for it), and
        pythonfmu 0.7's export library answers fmi2Terminated with true after every discarded
        step: its discard is always an error."""
        slave = getattr(comp, "slave", None)
        if slave is None or _is_pythonfmu(Path(self._unzip[comp.path])):
            return
        try:
            if not slave.getBooleanStatus(3):                     # fmi2Terminated
                return
        except Exception:                                         # no such status: a real discard
            return
        try:
            end = float(slave.getRealStatus(2))                   # fmi2LastSuccessfulTime
            if not (math.isfinite(end) and t <= end <= t + self.step):
                end = t + self.step
        except Exception:
            end = t + self.step
        raise _Terminated(comp, end, self._logger.last(comp.name, 1))

    def _read_outputs(self, comp, t) -> None:
        """Get every output ``comp`` has in the loop into the buffer (after it ended the simulation)."""
        if comp.n_out:
            self._check(comp, "fmi2GetReal", t, comp.get_real(comp.handle, comp.out_vr, comp.n_out, comp.out_val))
        if comp.typed:
            self._get_typed(comp, t)

    def _step(self, plan, t, h):
        buf = self._buffer
        if self.algorithm == "gauss-seidel":
            for c in plan:
                if c.n_in:
                    vals = c.in_val
                    for j, src in c.copies:
                        vals[j] = buf[src]
                    for j, factor, offset in c.scaled:
                        vals[j] = factor * vals[j] + offset
                    status = c.set_real(c.handle, c.in_vr, c.n_in, vals)
                    if status > 1:
                        self._check(c, "fmi2SetReal", t, status)
                if c.typed:
                    self._set_typed(c, t)
                status = c.do_step(c.handle, t, h, 1)
                if status > 1:
                    self._check(c, "fmi2DoStep", t, status)
                if c.n_out:
                    status = c.get_real(c.handle, c.out_vr, c.n_out, c.out_val)
                    if status > 1:
                        self._check(c, "fmi2GetReal", t + h, status)
                if c.typed:
                    self._get_typed(c, t + h)
        else:
            for c in plan:
                if c.n_in:
                    vals = c.in_val
                    for j, src in c.copies:
                        vals[j] = buf[src]
                    for j, factor, offset in c.scaled:
                        vals[j] = factor * vals[j] + offset
                    status = c.set_real(c.handle, c.in_vr, c.n_in, vals)
                    if status > 1:
                        self._check(c, "fmi2SetReal", t, status)
                if c.typed:
                    self._set_typed(c, t)
            for c in plan:
                status = c.do_step(c.handle, t, h, 1)
                if status > 1:
                    self._check(c, "fmi2DoStep", t, status)
            for c in plan:
                if c.n_out:
                    status = c.get_real(c.handle, c.out_vr, c.n_out, c.out_val)
                    if status > 1:
                        self._check(c, "fmi2GetReal", t + h, status)
                if c.typed:
                    self._get_typed(c, t + h)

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
                    for j, factor, offset in c.scaled:
                        vals[j] = factor * vals[j] + offset
                    status = c.set_real(c.handle, c.in_vr, c.n_in, vals)
                    timers[f"{c.name}.fmi2SetReal"] += clock() - t0
                    self._check(c, "fmi2SetReal", t, status)
                if "set" in phase and c.typed:
                    t0 = clock()
                    self._set_typed(c, t)
                    key = f"{c.name}.fmi2SetInteger/Boolean/String"
                    timers[key] = timers.get(key, 0.0) + clock() - t0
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
                if "get" in phase and c.typed:
                    t0 = clock()
                    self._get_typed(c, t + h)
                    key = f"{c.name}.fmi2GetInteger/Boolean/String"
                    timers[key] = timers.get(key, 0.0) + clock() - t0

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

_EXTRACTED: dict[tuple, tuple[str, Any]] = {}   # (path, mtime, size, inode) -> (unzip folder, model description)
_EXTRACT_ROOT: list[str] = []                   # this process's own folder, where the FMU cache cannot be written
_MANIFEST = ".cosim-extracted.json"             # in a cache folder: its files' sizes and times, its library's sha256


def _open_fmu(name: str, path: Path):
    """Model description and unzip folder of an FMU file, extracted once and reused.

    The folder is the FMU cache's (:data:`cosim.caches.FMU_CACHE`,
    ``$XDG_CACHE_HOME/sliding-mode-neuro-fmi/fmus/SHA256``, named by the SHA-256 of the FMU
    file, kept to ``$COSIM_FMU_CACHE_MB``): a rebuilt FMU file is extracted anew, a copy of one
    reuses its folder. An FMU is extracted into a temporary folder beside and renamed into
    place, so processes extracting it at once each see a whole folder; a folder whose files
    were changed since (sizes and times against its manifest) is extracted again. Where the
    cache cannot be written, the FMU is extracted into ``cosim_fmus_PID_...`` in the temporary
    folder, removed at exit, and by the next process after a kill (:mod:`cosim.leftovers`).

    A pythonfmu FMU's library must stay loaded while Python objects it made are alive
    (unloading it crashes the garbage collector later), so in one process every instance of
    the same file shares one unzip folder and one loaded library.

    Refused with ConfigurationError: an archive with an entry outside its folder
    (:func:`cosim.archives.check_archive`, before extracting), and a pythonfmu FMU whose
    ``resources/slavemodule.txt`` names no module there (:func:`_pythonfmu_problem`).
    """
    if not path.is_file():
        raise ConfigurationError(f"{name}: FMU file {str(path)!r} does not exist")
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size, st.st_ino)
    if key not in _EXTRACTED:
        from cosim.caches import FMU_CACHE
        FMU_CACHE.limit()                                     # a bad $COSIM_FMU_CACHE_MB is refused at once
        digest = _file_sha256(path)
        cached = _cached_folder(digest)
        if cached is not None:                  # validated when it was extracted: the same bytes
            unzip, library = cached
            md = _model_description(name, path, validate=False)
            _share_library(_library(Path(unzip), md.coSimulation.modelIdentifier), library, own=False)
        else:
            check_archive(path, kind="FMU", label=f"{name}: ")   # no '..', absolute or link entries
            md = _model_description(name, path)
            unzip = _extract_into_cache(name, path, md, digest)
            if unzip is None:
                unzip = _extract_privately(name, path, md)
        _EXTRACTED[key] = (unzip, md)
    return _EXTRACTED[key]


def _file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(2**20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _model_description(name: str, path: Path, validate: bool = True):
    """fmpy's model description of an FMU file, with a co-simulation interface, or ConfigurationError.

    ``validate``: check it against the FMI schema (fmpy's check, about 40 ms an FMU).
    """
    try:
        md = read_model_description(str(path), validate=validate)
    except Exception as exc:
        raise ConfigurationError(f"{name}: {str(path)!r} is not a readable FMU: {exc}") from exc
    if md.coSimulation is None:
        raise ConfigurationError(f"{name}: {str(path)!r} has no co-simulation interface")
    return md


def _files_of(folder: Path) -> dict[str, list[int]]:
    """``{relative path: [size, mtime_ns]}`` of every file and link in ``folder``, but Python's
    ``__pycache__`` folders (written there by the FMU's imports) and the manifest."""
    out = {}
    for parent, dirs, files in os.walk(folder):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        for f in files + [d for d in dirs if os.path.islink(os.path.join(parent, d))]:
            full = os.path.join(parent, f)
            rel = os.path.relpath(full, folder)
            if rel != _MANIFEST:
                st = os.lstat(full)
                out[rel] = [st.st_size, st.st_mtime_ns]
    return out


def _cached_folder(digest: str) -> tuple[str, str | None] | None:
    """The FMU cache's folder of an FMU file of this SHA-256, held, and its binary's SHA-256, if it
    is there as extracted; else None. A folder whose files were changed since it was extracted is
    removed (unless another process holds it)."""
    from cosim.caches import FMU_CACHE, release

    folder = FMU_CACHE.root / digest
    try:
        if not FMU_CACHE.hold(folder):
            return None
    except OSError:
        return None
    try:
        manifest = json.loads((folder / _MANIFEST).read_text())
        intact = manifest["files"] == _files_of(folder)
    except (OSError, ValueError, KeyError, TypeError):
        intact = False
    if not intact:
        _LOG.info("%s was changed since it was extracted: extracting its FMU again", folder)
        release(folder)
        FMU_CACHE.remove(folder)
        return None
    return str(folder), manifest.get("library")


def _extract_into_cache(name: str, path: Path, md, digest: str) -> str | None:
    """Extract an FMU file into the FMU cache (a temporary folder there, renamed into place) and
    hold its folder; None if the cache cannot be written. ConfigurationError for an FMU that cannot
    be extracted or run (the temporary folder is removed)."""
    from cosim.caches import FMU_CACHE

    root = FMU_CACHE.root
    try:
        root.mkdir(parents=True, exist_ok=True)
        tmp = tempfile.mkdtemp(prefix=f".extract-{os.getpid()}-", dir=root)
    except OSError:
        return None
    try:
        _extract(name, path, md, tmp)
        library = _link_library(root, Path(tmp), md.coSimulation.modelIdentifier)
        (Path(tmp) / _MANIFEST).write_text(json.dumps({"fmu": str(path), "library": library,
                                                      "files": _files_of(Path(tmp))}))
        try:
            os.rename(tmp, root / digest)
        except OSError:                       # another process put it there first
            pass
    except OSError:
        return None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    cached = _cached_folder(digest)
    FMU_CACHE.trim()
    if cached is None:
        return None
    _share_library(_library(Path(cached[0]), md.coSimulation.modelIdentifier), library, own=False)
    return cached[0]


def _extract_privately(name: str, path: Path, md) -> str:
    """Extract an FMU file into this process's own temporary folder (removed at exit)."""
    if not _EXTRACT_ROOT:
        remove_dead_tempdirs("cosim_fmus_")               # what killed processes left
        _EXTRACT_ROOT.append(owned_tempdir("cosim_fmus_"))
        atexit.register(shutil.rmtree, _EXTRACT_ROOT[0], True)
    unzip = os.path.join(_EXTRACT_ROOT[0], f"{len(_EXTRACTED)}_{path.stem}")
    try:
        _extract(name, path, md, unzip)
    except BaseException:
        shutil.rmtree(unzip, ignore_errors=True)
        raise
    lib = _library(Path(unzip), md.coSimulation.modelIdentifier)
    _share_library(lib, _file_sha256(lib) if lib.is_file() else None, own=True)
    return unzip


def _extract(name: str, path: Path, md, unzip: str) -> None:
    """Unzip an FMU file into ``unzip`` and check that pythonfmu's export library can run it."""
    try:
        extract(str(path), unzipdir=unzip)
    except Exception as exc:
        raise ConfigurationError(f"{name}: {str(path)!r} is not a readable FMU: {exc}") from exc
    problem = _pythonfmu_problem(Path(unzip))
    if problem:
        raise ConfigurationError(f"{name}: {str(path)!r} {problem}")


def _is_pythonfmu(unzip: Path) -> bool:
    """The extracted FMU is a pythonfmu FMU (its export library, or the module file it reads)."""
    return (unzip / "binaries" / "linux64" / "pythonfmu-export.so").is_file() or \
        (unzip / "resources" / "slavemodule.txt").exists()


def _pythonfmu_problem(unzip: Path) -> str | None:
    """What keeps pythonfmu's export library from finding an extracted FMU's Python class, or None.

    An FMU that declares itself a pythonfmu FMU (``binaries/linux64/pythonfmu-export.so``
    or ``resources/slavemodule.txt``) needs ``resources/slavemodule.txt`` whose first line
    names a module ``resources/NAME.py``: without it the export library crashes the process.
    """
    resources = unzip / "resources"
    listed = resources / "slavemodule.txt"
    if not _is_pythonfmu(unzip):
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


_LIBRARIES: dict[str, Path] = {}              # sha256 of an FMU binary -> the first file of it this process uses


def _library(unzip: Path, model_identifier: str) -> Path:
    return unzip / "binaries" / "linux64" / f"{model_identifier}.so"


def _link_library(root: Path, unzip: Path, model_identifier: str) -> str | None:
    """Make an FMU binary being extracted into the cache a hard link to ``root/.libraries/SHA256.so``
    (made from it if it is not there), so that byte-identical binaries of every FMU in the cache are
    one file, the one a process loads (see :func:`_share_library`); the binary's SHA-256, or None."""
    lib = _library(unzip, model_identifier)
    if not lib.is_file():
        return None
    digest = _file_sha256(lib)
    store = root / ".libraries" / f"{digest}.so"
    store.parent.mkdir(exist_ok=True)
    try:
        os.link(lib, store)
    except FileExistsError:
        aside = lib.with_name(f".{lib.name}.link")
        try:
            os.link(store, aside)
            os.replace(aside, lib)
        except FileNotFoundError:             # removed by a trim meanwhile: keep the copy
            pass
    return digest


def _share_library(lib: Path, digest: str | None, own: bool) -> None:
    """Make byte-identical FMU binaries one file, so the process loads one library.

    Our FMUs' ``binaries/linux64/ID.so`` is the shim (``fmu_runtime/status_shim.c``), the
    same for all of them: one loaded copy holds one pool of parked instances. (The
    shim itself loads pythonfmu's export library once per process.) In an FMU built
    without a C compiler, ``ID.so`` is the export library itself: loaded once per FMU
    file, each copy runs pythonfmu's exit-time finaliser, which reads memory the C++
    runtime has already freed; with several copies that corrupts the heap at exit.
    dlopen of a hard link to an already loaded file returns the loaded library. In the FMU
    cache the binaries are one file already (:func:`_link_library`) and are only noted here;
    in a folder of this process's own (``own``) the binary ``lib`` is replaced by a hard link to
    the first one of the same SHA-256 ``digest``.
    """
    if digest is None:
        return
    first = _LIBRARIES.setdefault(digest, lib)
    if own and first != lib:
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
    return _choice(qname, value, [(name, code) for code, name in enumerate(names)])


def _choice(qname: str, value, items: Sequence[tuple[str, int]]) -> int:
    """The code of one of ``items`` (name, code), given by its name or its code, or ConfigurationError."""
    codes = dict(items)
    if isinstance(value, str) and value.strip() in codes:
        return codes[value.strip()]
    try:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise ValueError
        code = int(value, 10) if isinstance(value, str) else int(value)
        if code in codes.values():
            return code
    except (TypeError, ValueError):
        pass
    accepted = ", ".join(f"{name} ({code})" for name, code in items)
    raise ConfigurationError(f"{qname} = {value!r} is not a known value: give one of {accepted}")


#: the range of an fmi2Integer (a C int)
INT32 = (-2**31, 2**31 - 1)


def _convert(qname: str, var, value, model: str | None = None):
    """A start value of the variable's FMI type within its declared range, or ConfigurationError.

    ``model`` is the FMU's model name: an Integer in :data:`VALUE_NAMES` also takes its names. An
    Enumeration takes an item's name or its number. The range is the variable's ``min`` and ``max``
    (else its declared type's).
    """
    t = var.type
    names = VALUE_NAMES.get((model, var.name)) if t == "Integer" else None
    if names is not None:
        return _in_range(qname, var, _named(qname, value, names))
    if t == "Enumeration":
        items = getattr(getattr(var, "declaredType", None), "items", None) or []
        return _in_range(qname, var, _choice(qname, value, [(item.name, int(item.value)) for item in items]))
    converted = _of_type(t, value)
    if converted is None:
        accepted = {"Real": "a finite number", "Integer": f"a whole number from {INT32[0]} to {INT32[1]}",
                    "Boolean": "true or false", "String": "a string"}.get(t, t)
        raise ConfigurationError(f"{qname} = {shown(value)}: {qname} is {t}, give {accepted}")
    return _in_range(qname, var, converted) if t in ("Real", "Integer") else converted


def _of_type(t: str, value):
    """``value`` as a Real (finite float), Integer (int32), Boolean or String; None if it is none."""
    try:
        if t == "Real":
            if isinstance(value, bool):
                return None
            v = float(value)
            return v if math.isfinite(v) else None
        if t == "Integer":
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                return None
            code = int(value) if not isinstance(value, str) else int(value, 10)
            return code if INT32[0] <= code <= INT32[1] else None   # an fmi2Integer is a C int: it would wrap
        if t == "Boolean":
            if isinstance(value, str):
                return {"true": True, "1": True, "yes": True, "on": True,
                        "false": False, "0": False, "no": False, "off": False}.get(value.strip().lower())
            return bool(value) if value in (0, 1, True, False) else None
        if t == "String":
            return str(value)
    except (TypeError, ValueError, OverflowError):      # OverflowError: an int beyond a double's range
        pass
    return None


def _number(x) -> str:
    """A number as a user wrote it: 2 for 2.0, 0.3 for 0.3."""
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e16:
        return str(int(x))
    return repr(x)


def declared_range(var) -> tuple[Any, Any]:
    """The ``min`` and ``max`` of a Real, Integer or Enumeration variable (else of its declared type), of
    the variable's Python type; None where none is declared (or it is no number)."""
    kind = float if var.type == "Real" else int
    bounds = []
    for side in ("min", "max"):
        text = getattr(var, side, None)
        if text is None:
            text = getattr(getattr(var, "declaredType", None), side, None)
        try:
            bounds.append(None if text is None else kind(float(text)) if kind is int else kind(text))
        except (TypeError, ValueError):
            bounds.append(None)
    return bounds[0], bounds[1]


def _in_range(qname: str, var, value):
    """``value`` if it lies within the variable's declared range, else ConfigurationError naming the range
    (in the variable's unit, if it declares one other than 1)."""
    lo, hi = declared_range(var)
    if (lo is None or value >= lo) and (hi is None or value <= hi):
        return value
    unit = getattr(var, "unit", None) or getattr(getattr(var, "declaredType", None), "unit", None)
    unit = f" {unit}" if unit and unit != "1" else ""
    span = f" (range {_number(lo)} to {_number(hi)}{unit})" if lo is not None and hi is not None else ""
    below = lo is not None and value < lo
    raise ConfigurationError(f"{qname} = {_number(value)}{unit} is {'below its minimum' if below else 'above its maximum'} "
                             f"{_number(lo if below else hi)}{unit}{span}")


def start_value_refusal(var) -> str | None:
    """Why FMI 2.0 lets no host give ``var`` a start value, or None if it does.

    A host may set, before initialisation, parameters (variability fixed or tunable), inputs, and
    variables with ``initial`` exact or approx (an output with initial exact, for one).
    """
    if var.variability == "constant":
        return "is a constant" + (f" (its value {var.start} is fixed by the FMU)" if var.start is not None else "")
    if var.causality == "independent":
        return "is the independent variable (time): give the start time instead"
    if var.causality == "calculatedParameter":
        return "is a calculatedParameter: the FMU computes it from its parameters"
    if var.causality in ("parameter", "input") or var.initial in ("exact", "approx"):
        return None
    return f"is {_article(var.causality)} {var.causality} the FMU calculates (initial=\"{var.initial or 'calculated'}\")"


def _article(word: str) -> str:
    return "an" if word[:1].lower() in "aeiou" else "a"


#: the initialisation exchange's algebraic loops: relative and absolute tolerance, most sweeps
INIT_RTOL, INIT_ATOL, INIT_SWEEPS = 1e-10, 1e-12, 100


def _settled(old, new) -> bool:
    """Whether an output in an algebraic loop has stopped changing: Reals within the tolerances."""
    if isinstance(new, float) and isinstance(old, float):
        return abs(new - old) <= INIT_ATOL + INIT_RTOL * abs(new)
    return new == old


def _change(old, new) -> float:
    if isinstance(new, float) and isinstance(old, float):
        return abs(new - old) if math.isfinite(new - old) else math.inf
    return 0.0 if new == old else math.inf


def initial_dependencies(md) -> dict[str, set[str]]:
    """Per output of a model description: the inputs its value depends on in initialisation mode.

    From the output's ModelStructure ``InitialUnknowns`` entry, else its ``Outputs`` entry: no
    ``dependencies`` attribute (or no entry) means every input, an empty one none.
    """
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    listed = {u.variable.name: u.dependencies for u in md.outputs}
    listed.update({u.variable.name: u.dependencies for u in md.initialUnknowns if u.variable.causality == "output"})
    return {v.name: set(inputs) if listed.get(v.name) is None else {d.name for d in listed[v.name]} & inputs
            for v in md.modelVariables if v.causality == "output"}


def _strongly_connected(edges: Mapping[Any, Sequence[Any]]) -> list[list]:
    """The strongly connected components of a directed graph, in topological order (Kosaraju's
    algorithm, without recursion); nodes within one in the order ``edges`` lists them."""
    finished, seen = [], set()
    for root in edges:
        if root in seen:
            continue
        seen.add(root)
        stack = [(root, iter(edges[root]))]
        while stack:
            node, rest = stack[-1]
            for nxt in rest:
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, iter(edges[nxt])))
                    break
            else:
                stack.pop()
                finished.append(node)
    reverse = {node: [] for node in edges}
    for node, targets in edges.items():
        for nxt in targets:
            reverse[nxt].append(node)
    rank = {node: i for i, node in enumerate(edges)}
    groups, done = [], set()
    for root in reversed(finished):
        if root in done:
            continue
        done.add(root)
        group, todo = [], [root]
        while todo:
            node = todo.pop()
            group.append(node)
            for prev in reverse[node]:
                if prev not in done:
                    done.add(prev)
                    todo.append(prev)
        groups.append(sorted(group, key=rank.__getitem__))
    return groups


def _fmi_type(var) -> str:
    """The FMI 2.0 access functions' type of a variable: an Enumeration is an Integer."""
    return "Integer" if var.type == "Enumeration" else var.type


def _get_value(slave: FMU2Slave, var):
    """One variable's value, of its Python type (float, int, bool, str)."""
    t = _fmi_type(var)
    value = getattr(slave, f"get{t}")([var.valueReference])[0]
    if t == "Boolean":
        return bool(value)
    if t == "String":
        return value.decode("utf-8", "replace") if value is not None else ""
    return value


def _set_value(slave: FMU2Slave, var, value) -> None:
    """Set one variable of any FMI 2.0 type."""
    t = _fmi_type(var)
    kind = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[t]
    getattr(slave, f"set{t}")([var.valueReference], [kind(value)])
