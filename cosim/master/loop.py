"""A fixed-step co-simulation master on fmpy: FMUs, connections and time, no physics.

:class:`Master` loads each FMU once, instantiates one slave per component,
sets parameters by name, connects outputs to inputs by name and steps all
components at a fixed communication step h with time from an integer tick,
``t = t0 + k h``, in Gauss-Seidel order (each component sees the outputs its
predecessors in ``order`` have just produced) or as Jacobi (every component sees
the outputs of the previous step).

FMI 3.0 co-simulation FMUs run beside FMI 2.0 ones, each instance behind the same calls
(:mod:`cosim.master.fmi3`). Variables of every FMI 2.0 type are connected (type to same type, or through a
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

import ctypes
import itertools
import logging
import math
import os
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from cosim.errors import ConfigurationError
from cosim.master.budget import _bytes, record_every_for, recording_budget
from cosim.master.coupling import InputSignals, ValueMap
from cosim.master.fmi3 import Fmi3Slave, call_name, clock_of, is_fmi3, loop_variables, refusal, tick_plan
from cosim.master.initialisation import (
    INIT_ATOL, INIT_RTOL, INIT_SWEEPS, _change, _settled, _strongly_connected, initial_dependencies
)
from cosim.master.messages import _STATUS, _Logger, _callbacks
from cosim.master.opening import FMU2TypedSlave, _is_pythonfmu, _open_fmu
from cosim.master.result import Result
from cosim.master.stepper import _CALLS, _DiscretePlan, _Failure, _Plan, _Strings, _TextPlan, native_stepper
from cosim.master.variables import (
    INT32, VALUE_NAMES, _checked_transform, _closest, _convert, _fmi_type, _get_value, _qualified, _set_value,
    no_such_variable, start_value_refusal
)

__all__ = ["Master", "CoSimulationError", "ConfigurationError", "ALGORITHMS", "LOOPS", "VALUE_NAMES",
           "record_every_for", "recording_budget", "native_stepper"]

ALGORITHMS = ("gauss-seidel", "jacobi")
#: the stepping loops: native (C) when it can be compiled else Python, native only, Python only
LOOPS = ("auto", "native", "python")
_LOG = logging.getLogger(__name__)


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
    #: an FMI 3.0 FMU's periodic input clock (cosim.master.fmi3.Clock), which the adapter ticks; None: none
    clock: Any = None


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
            if is_fmi3(md) and native_stepper()[0] is None:
                raise ConfigurationError(f"{name}: {str(path)!r} is an FMI 3.0 FMU, which the master steps through "
                                         f"its FMI 3.0 adapter, compiled with the native loop: {native_stepper()[1]}")
            variables = loop_variables(md) if is_fmi3(md) else {v.name: v for v in md.modelVariables}
            self.components[name] = _Component(name, path, md, variables)
            if is_fmi3(md):                                # its clock, refused here unless it fits the step
                clock = self.components[name].clock = clock_of(name, md, unzip)
                if clock is not None and clock.interval is not None:
                    tick_plan(name, clock, clock.interval, clock.shift, self.step)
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
        why = refusal(qname, variables[var])
        if why is not None:
            raise ConfigurationError(why)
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
            why = refusal(qname, var)
            if why is not None:
                raise ConfigurationError(why)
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
            if is_fmi3(md):
                comp.slave = Fmi3Slave(md, self._unzip[comp.path], comp.name, native_stepper()[0].library,
                                       clock=comp.clock, step=self.step)
                self._call(comp, "fmi2Instantiate", start_time,
                           lambda s=comp.slave: s.instantiate(loggingOn=True, logger=self._logger))
            else:
                comp.slave = FMU2TypedSlave(guid=md.guid, unzipDirectory=self._unzip[comp.path],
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
            before = self._logger.count(comp.name)
            self._call(comp, "fmi2ExitInitializationMode", start_time, comp.slave.exitInitializationMode)
            comp.terminable = True
            logged = self._logger.since(comp.name, before)
            errors = [m for m in logged if m.startswith(("[error]", "[fatal]"))]
            if errors:
                comp.terminable = False
                raise CoSimulationError(comp.name, call_name(comp.md, "fmi2ExitInitializationMode"), start_time,
                                        "error", errors)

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
        except ConfigurationError:                          # refused by name (an FMI 3.0 clock's interval)
            raise
        except FMICallException as exc:
            if exc.status >= 3:
                comp.terminable = False
            raise CoSimulationError(comp.name, call_name(getattr(comp, "md", None), call), t, _STATUS[exc.status]
                                    if 0 <= exc.status < 6 else str(exc.status), self._messages(comp)) from None
        except Exception as exc:
            raise CoSimulationError(comp.name, call_name(getattr(comp, "md", None), call), t, "failure",
                                    self._logger.last(comp.name) + [str(exc)]) from None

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
            raise CoSimulationError(comp.name, call_name(getattr(comp, "md", None), call), t,
                                    _STATUS[status] if status < 6 else str(status), self._messages(comp))

    def _messages(self, comp) -> list[str]:
        """The last log messages of ``comp`` for an error report, and an FMI 3.0 adapter's own reason."""
        found = self._logger.last(comp.name)
        slave = getattr(comp, "slave", None)
        why = slave.adapter_message() if isinstance(slave, Fmi3Slave) else ""
        return found + [f"[error] {why}"] if why else found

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
        """The log messages a component has sent so far: the first 200 and the last 2000 of them, with a
        line ``[...] N messages not kept`` for those in between."""
        return self._logger.messages(component)


