"""The thin FMI shell that every FMU class of this project builds on (pythonfmu).

An FMU class lists its variables once, as :class:`Variable` rows with unit,
description and range; :class:`FmuShell` registers them with pythonfmu, checks
calls and inputs, turns exceptions into an FMI status with a log message, and
puts the model's internal state into the FMU state. ``cosim build`` writes the
same rows into modelDescription.xml (units, min/max, dependencies).

Status mapping (what pythonfmu 0.7's export library does with Python results):
a ``do_step`` that returns False gives fmi2Discard, with the message in the FMU
log; the return value of the initialisation calls is ignored, and an exception
escaping into the export library gives fmi2Fatal and corrupts the host's memory.
So nothing here raises into pythonfmu: a bad parameter is logged with status
error at fmi2ExitInitializationMode, and every later doStep is refused with it; a
bad value reference or a parameter set after initialisation is logged and ignored.
``fmu_runtime/status_shim.c``, which ``cosim build`` puts in front of the export library,
turns an error logged during initialisation, value access or an FMU state call into
that call's fmi2Error status, and enforces the FMI 2.0 call order before a call gets
here (a doStep after that failed initialisation is then refused by the shim, with
fmi2Error and both messages). The checks here stay for an FMU built without the shim.

Shared values: the shim serves fmi2GetReal/fmi2GetInteger/fmi2GetBoolean of every variable of
those types and fmi2SetReal of Real inputs from an array it owns, without entering Python (its
section 9). Each new FmuShell leaves a weak reference to itself in ``sys.fmu_shell_new_slaves`` (by
thread id); the shim hands the one the export library has just made the array through
:meth:`FmuShell._share_values`. From then on the inputs are pulled from the array at the start of
doStep, exitInitializationMode, the FMU state calls and the sets that enter Python; inputs, outputs
and locals are pushed into it at the end of doStep, and every value at the end of
enterInitializationMode, exitInitializationMode, fmi2SetFMUstate, such a set and a get in
initialisation mode (which computes the outputs and locals at the start time first: the shim sends
the first get of an output or local after a set there). The shim also steps such a slave itself
(its section 12): it sets the inputs' attributes from the array, calls :meth:`FmuShell.do_step` and
reads the inputs, outputs and locals back, so that do_step does no pulling or pushing then. Without
the shim (pythonfmu's own export library) nobody calls ``_share_values`` and the attributes are the
only store, as before.

An exception in the model's code (:meth:`FmuShell.step`, :meth:`FmuShell.initialize`) never reaches
pythonfmu: in a step it is logged with status error, its type, text and time, and the shim makes
that doStep fmi2Error (the export library alone gives fmi2Discard). A step the model refuses on
purpose raises :class:`StepRefused`, and the checks of inputs and step size refuse theirs: fmi2Discard,
logged with status discard.
"""

from __future__ import annotations

import json
import math
import struct
import sys
import weakref
from _thread import get_ident
from dataclasses import dataclass, fields
from operator import attrgetter
from typing import Any, ClassVar, Sequence

from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real, String

__all__ = ["Variable", "FmuShell", "PlantShell", "SampleClock", "StepRefused", "parameter", "input_", "output", "local",
           "dataclass_parameters"]


@dataclass(frozen=True)
class Variable:
    """One FMU variable: name, causality, start value, unit, description, range.

    ``causality`` is "parameter", "input", "output" or "local" (a value the model
    computes that is no output: the host may read it, not connect it); the Python type
    of ``start`` (float, int, bool, str) gives the FMI type. ``min``/``max`` are the
    accepted range of a parameter (checked at initialisation) or the physical
    range of an input or output (written to the model description).
    ``min_open`` makes the lower bound exclusive (value must be > min).
    ``tunable`` lets the host set a parameter between steps too (the model's
    :meth:`FmuShell.step` reads it from the attribute); other parameters are fixed
    once initialisation ends.
    """

    name: str
    causality: str
    start: Any
    unit: str = ""
    description: str = ""
    min: float | None = None
    max: float | None = None
    min_open: bool = False
    tunable: bool = False

    def check(self, value) -> str | None:
        """A message if ``value`` is outside the accepted range, else None."""
        if isinstance(self.start, bool) or isinstance(self.start, str):
            return None
        unit = f" {self.unit}" if self.unit and self.unit != "1" else ""
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} = {value!r}{unit} is not finite"
        lo, hi = self.min, self.max
        if lo is not None and (value <= lo if self.min_open else value < lo):
            rel = ">" if self.min_open else ">="
            rng = f"{rel} {lo:g}" + (f" and <= {hi:g}" if hi is not None else "")
            return f"{self.name} = {value!r}{unit} is out of range: must be {rng}"
        if hi is not None and value > hi:
            rng = (f">= {lo:g} and " if lo is not None else "") + f"<= {hi:g}"
            return f"{self.name} = {value!r}{unit} is out of range: must be {rng}"
        return None


def parameter(name, start, unit="", description="", min=None, max=None, min_open=False,
              tunable=False) -> Variable:
    """A parameter row (fixed during the run, unless ``tunable``)."""
    return Variable(name, "parameter", start, unit, description, min, max, min_open, tunable)


def input_(name, start, unit="", description="", min=None, max=None) -> Variable:
    """An input row."""
    return Variable(name, "input", start, unit, description, min, max)


def output(name, start, unit="", description="", min=None, max=None) -> Variable:
    """An output row."""
    return Variable(name, "output", start, unit, description, min, max)


def local(name, start, unit="", description="") -> Variable:
    """A local row: a value the model computes that the host may read (plot, record), not connect."""
    return Variable(name, "local", start, unit, description)


def dataclass_parameters(datacls, table) -> tuple[Variable, ...]:
    """Parameter rows for every field of a parameter dataclass, defaults from the dataclass.

    ``table[name] = (unit, description[, min[, min_open]])`` for each field.
    """
    defaults = datacls()
    rows = []
    for f in fields(datacls):
        unit, description, *limits = table[f.name]
        lo = limits[0] if limits else None
        rows.append(parameter(f.name, getattr(defaults, f.name), unit, description, min=lo,
                              min_open=bool(limits[1]) if len(limits) > 1 else False))
    return tuple(rows)


_TYPES = {float: Real, int: Integer, bool: Boolean, str: String}

#: the attribute of ``sys`` through which the status shim finds a new slave (status_shim.c, NEW_SLAVES)
NEW_SLAVES = "fmu_shell_new_slaves"


def _tuple_getter(names):
    """A function giving the tuple of an object's attributes ``names`` (one C call for several)."""
    if not names:
        return lambda obj: ()
    get = attrgetter(*names)
    return get if len(names) > 1 else lambda obj: (get(obj),)


def _first_not_finite(names, values):
    """``(name, value)`` of the first of ``values`` that is not finite, or None.

    One sum for all first (every step): a nan or inf among them makes it not finite; then, or if
    the sum overflowed or a value is no number, they are looked at in turn (a value that is no
    number raises math.isfinite's TypeError there).
    """
    try:
        if math.isfinite(sum(values)):
            return None
    except TypeError:
        pass
    for name, value in zip(names, values):
        if not math.isfinite(value):
            return name, value
    return None


class StepRefused(ValueError):
    """Raised by :meth:`FmuShell.step` to refuse a step the model cannot make as asked (a step size
    its sampling does not fit, a carriage that left its stroke): fmi2Discard, with the message. The
    host may go on from an FMU state or with another step. Any other exception in the model's code
    is an error of the model: fmi2Error, with the exception's type, text and the time."""


class SampleClock:
    """Which samples of period Ts fall into a communication step [t, t + h).

    A step h that is a whole multiple of Ts computes h/Ts samples; a step that
    divides Ts computes one sample every Ts/h steps. Anything else is refused
    (:class:`StepRefused`).
    """

    def __init__(self, Ts: float, t0: float = 0.0):
        self.Ts = float(Ts)
        self.t0 = float(t0)
        self.next_k = 0

    def samples(self, t: float, h: float) -> int:
        """Number of sample instants t0 + k Ts in [t, t + h); raises StepRefused if h fits not."""
        Ts = self.Ts
        ratio = h / Ts
        if ratio >= 1.0:
            if abs(ratio - round(ratio)) > 1e-6 * ratio:
                raise StepRefused(f"communication step {h!r} s is neither a multiple nor a divisor "
                                 f"of the sampling time Ts = {Ts!r} s")
        else:
            inv = Ts / h
            if abs(inv - round(inv)) > 1e-6 * inv:
                raise StepRefused(f"communication step {h!r} s is neither a multiple nor a divisor "
                                 f"of the sampling time Ts = {Ts!r} s")
        eps = 1e-6 * min(h, Ts)
        end = t + h - eps
        n = 0
        while self.t0 + self.next_k * Ts < end:
            self.next_k += 1
            n += 1
        return n


class FmuShell(Fmi2Slave):
    """pythonfmu slave with a variable table, checked calls and full FMU state.

    Subclasses set ``variables`` and implement :meth:`initialize` (build the
    model from the parameters; raise ValueError for bad ones), :meth:`step`
    (advance from t by h, read inputs and parameters, write outputs and locals;
    raise :class:`StepRefused` to refuse the step) and, for FMU state,
    :meth:`get_internal_state` / :meth:`set_internal_state`. A step does not
    change parameters: with the status shim a host reads them from the values
    Python gave it when they were last set, which a step does not refresh.
    """

    variables: ClassVar[Sequence[Variable]] = ()
    #: outputs are set from the state only (no direct feed-through from inputs)
    output_dependencies: ClassVar[str] = ""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._initialized = False
        self._failed = ""
        self._t0 = 0.0
        self._t = 0.0          # where the next communication step starts [s]
        for v in self.variables:
            setattr(self, v.name, v.start)
            cls = _TYPES[type(v.start)]
            discrete = not isinstance(v.start, float)
            if v.causality == "parameter":
                var = cls(v.name, causality=Fmi2Causality.parameter,
                          variability=Fmi2Variability.tunable if v.tunable else Fmi2Variability.fixed,
                          description=v.description or None)
            elif v.causality == "input":
                var = cls(v.name, causality=Fmi2Causality.input,
                          variability=Fmi2Variability.discrete if discrete else Fmi2Variability.continuous,
                          description=v.description or None)
            elif v.causality in ("output", "local"):
                # calculated: the FMU computes the value at the start time (see _initial_values)
                var = cls(v.name, causality=getattr(Fmi2Causality, v.causality), initial=Fmi2Initial.calculated,
                          variability=Fmi2Variability.discrete if discrete else Fmi2Variability.continuous,
                          description=v.description or None)
            else:
                raise ValueError(f"{v.name}: causality {v.causality!r} is not parameter, input, output or local")
            self.register_variable(var)
        self._inputs = tuple(v.name for v in self.variables
                             if v.causality == "input" and isinstance(v.start, float))
        self._outputs = tuple(v.name for v in self.variables
                              if v.causality == "output" and isinstance(v.start, float))
        self._computed = tuple(v.name for v in self.variables if v.causality in ("output", "local"))
        self._get_computed = _tuple_getter(self._computed)
        self._in_initialization = False    # between fmi2EnterInitializationMode and fmi2ExitInitializationMode
        # value reference -> attribute name of each Real variable (None for other types); the
        # settable ones are never outputs, and lose the parameters at initialisation
        self._real_names = tuple(sv.name if isinstance(sv, Real) else None for sv in self.vars.values())
        self._settable_real_names = self._settable(False)
        self._parameters_fixed = False
        self._tunable = {v.name: v for v in self.variables if v.causality == "parameter" and v.tunable}
        self._get_inputs = _tuple_getter(self._inputs)
        self._get_outputs = _tuple_getter(self._outputs)
        self._values = None         # the status shim's shared values (see _share_values), if it gave them
        self._step_values = None    # ... if do_step pulls and pushes them itself (None: the shim does, or none)
        self._n_stepped = 0         # ... how many of their first slots a doStep may change (inputs, outputs, locals)
        self._unpack_inputs = struct.Struct(f"{len(self._inputs)}d").unpack_from
        sys.__dict__.setdefault(NEW_SLAVES, {})[get_ident()] = weakref.ref(self)

    # --- values shared with the status shim ----------------------------------------------
    def _share_values(self, values, vrs, kinds, direct=False):
        """Take the shim's shared values (bytes of doubles) laid out by ``vrs`` and ``kinds`` (bytes of
        value references, and of their types 'R', 'I', 'B').

        The layout (status_shim.c, make_slots): this FMU's Real inputs in the order of the variable
        table, then variables a doStep changes (outputs, locals), then others (parameters, ...), each
        a registered variable of that type. Taken, and filled with the current values, only if it is
        such a layout; True if taken, False if not. With ``direct`` the shim offers to make each
        doStep itself (status_shim.c, 12.): set the inputs' attributes, call :meth:`do_step`, read
        back the first slots' attributes. Accepted if this class's do_step is FmuShell's and each of
        those slots is a row of the variable table: then the tuple (do_step, their attribute names,
        the log queue) instead of True, and do_step leaves the shared values to the shim. Called by
        the status shim right after the export library made this slave; never raises.
        """
        try:
            view = values.cast("d")
            layout = list(zip(bytes(kinds).decode("ascii"), vrs.cast("I").tolist()))
            kind_of = {Real: "R", Integer: "I", Boolean: "B"}
            variables = [self.vars.get(vr) for _, vr in layout]
            if len(view) != len(layout) or any(kind_of.get(type(sv)) != kind for sv, (kind, _) in
                                               zip(variables, layout)):
                return False
            n_in = len(self._inputs)
            if [sv.name for sv in variables[:n_in]] != list(self._inputs):
                return False
            changing = (Fmi2Causality.output, Fmi2Causality.local)
            stepped = [sv.causality in changing for sv in variables[n_in:]]
            n_stepped = n_in + stepped.count(True)
            if any(stepped[n_stepped - n_in:]) or any(sv.name in self._inputs for sv in variables[n_in:]):
                return False
            self._get_stepped = self._slot_getter(variables[:n_stepped])
            self._get_all = self._slot_getter(variables)
            self._pack_stepped = struct.Struct(f"{n_stepped}d").pack_into
            self._pack_all = struct.Struct(f"{len(variables)}d").pack_into
            self._slot_variables = variables
            self._n_stepped = n_stepped
            self._values = self._step_values = view
            self._push(everything=True)
            rows = {v.name for v in self.variables}
            if direct and type(self).do_step is FmuShell.do_step and all(sv.name in rows for sv in
                                                                          variables[:n_stepped]):
                self._step_values = None
                return self.do_step, tuple(sys.intern(sv.name) for sv in variables[:n_stepped]), self.log_queue
            return True
        except Exception:
            self._values = self._step_values = None
            return False

    def _slot_getter(self, variables):
        """A function giving the tuple of the values of ``variables`` (registered variables) of an
        instance: the attributes in one C call if they are all rows of the variable table, their
        getters otherwise."""
        names = {v.name for v in self.variables}
        if all(sv.name in names for sv in variables):
            return _tuple_getter([sv.name for sv in variables])
        getters = [sv.getter for sv in variables]
        return lambda obj: tuple(get() for get in getters)

    def _pull(self) -> tuple:
        """The host's input values from the shared values into the attributes; returns them."""
        inputs = self._unpack_inputs(self._values)
        for name, value in zip(self._inputs, inputs):
            setattr(self, name, value)
        return inputs

    def _push(self, everything: bool = False) -> None:
        """The values a doStep changes (inputs, outputs, locals), or ``everything``, into the shared
        values (one that is no number as nan, which the shim does not serve); never raises."""
        try:
            if everything:
                self._pack_all(self._values, 0, *self._get_all(self))
            else:
                self._pack_stepped(self._values, 0, *self._get_stepped(self))
        except Exception:
            for slot, sv in enumerate(self._slot_variables[:None if everything else self._n_stepped]):
                try:
                    self._values[slot] = sv.getter()
                except Exception:
                    self._values[slot] = math.nan

    # --- value access (the export library calls get_real/set_real every step) -------------
    # Nothing here raises into pythonfmu (that is fmi2Fatal): a value reference that is not a
    # variable of the call's type, or a parameter set after initialisation, is logged as an
    # error and ignored (the status shim then returns fmi2Error for the call).
    # With shared values the shim serves every get of a Real, Integer or Boolean variable and the sets
    # of Real inputs itself: a call gets here when it names another variable (a String, one the model
    # description does not have) or sets one that needs checking. A get reads the host's inputs from
    # the shared values first; a set does too, and then puts every value back there.
    def get_real(self, vrs):
        names = self._real_names
        if self._in_initialization:
            self._initial_values()
        elif self._values is not None:
            self._pull()
        try:
            return [getattr(self, names[vr]) for vr in vrs]
        except (IndexError, TypeError):
            self._error(self._refused("getReal", vrs, Real))
            return [math.nan] * len(vrs)

    def set_real(self, vrs, values):
        names = self._settable_real_names
        if self._parameters_fixed and self._tunable and self._tunable_out_of_range("setReal", vrs, values):
            return
        if self._values is not None:
            self._pull()
        try:
            for vr, value in zip(vrs, values):
                setattr(self, names[vr], value)
        except (IndexError, TypeError):
            self._error(self._refused("setReal", vrs, Real))
        if self._values is not None:
            self._push(everything=True)

    def get_integer(self, vrs):
        return self._get("getInteger", vrs, Integer, int, 0)

    def get_boolean(self, vrs):
        return self._get("getBoolean", vrs, Boolean, bool, False)

    def get_string(self, vrs):
        return self._get("getString", vrs, String, str, "")

    def set_integer(self, vrs, values):
        self._set("setInteger", vrs, values, Integer)

    def set_boolean(self, vrs, values):
        self._set("setBoolean", vrs, values, Boolean)

    def set_string(self, vrs, values):
        self._set("setString", vrs, values, String)

    def _get(self, call, vrs, kind, convert, default):
        if self._in_initialization:
            self._initial_values()
        if any(not isinstance(self.vars.get(vr), kind) for vr in vrs):
            self._error(self._refused(call, vrs, kind))
            return [default] * len(vrs)
        return [convert(self.vars[vr].getter()) for vr in vrs]

    def _set(self, call, vrs, values, kind):
        variables = [self.vars.get(vr) for vr in vrs]
        if any(not isinstance(v, kind) or v.causality == Fmi2Causality.output
               or (self._parameters_fixed and v.causality == Fmi2Causality.parameter
                   and v.variability != Fmi2Variability.tunable) for v in variables):
            self._error(self._refused(call, vrs, kind))
            return
        if self._parameters_fixed and self._tunable and self._tunable_out_of_range(call, vrs, values):
            return
        if self._values is not None:
            self._pull()
        for v, value in zip(variables, values):
            v.setter(value)
        if self._values is not None:
            self._push(everything=True)

    def _tunable_out_of_range(self, call, vrs, values) -> bool:
        """True, after logging an error naming it, if a value set for a tunable parameter after
        initialisation is outside its accepted range (nothing is set then)."""
        for vr, value in zip(vrs, values):
            sv = self.vars.get(vr)
            row = self._tunable.get(sv.name) if sv is not None else None
            problem = row.check(value) if row is not None else None
            if problem:
                self._error(f"{self.instance_name}: {call}: {problem}")
                return True
        return False

    def _refused(self, call, vrs, kind) -> str:
        """Why a value access was refused: references that are not of ``kind``, outputs or fixed parameters."""
        wrong = [vr for vr in vrs if not isinstance(self.vars.get(vr) if vr >= 0 else None, kind)]
        if wrong:
            return f"{self.instance_name}: {call}: value references {wrong} are not {kind.__name__} variables"
        outputs = [self.vars[vr].name for vr in vrs if self.vars[vr].causality == Fmi2Causality.output]
        fixed = [self.vars[vr].name for vr in vrs if self.vars[vr].causality == Fmi2Causality.parameter
                 and self.vars[vr].variability != Fmi2Variability.tunable and self._parameters_fixed]
        return f"{self.instance_name}: {call}: " + "; ".join(part for part in (
            f"outputs {', '.join(outputs)} are computed by the FMU: the host cannot set them" if outputs else "",
            f"parameters {', '.join(fixed)} are fixed after initialisation: set them before "
            "fmi2ExitInitializationMode" if fixed else "") if part)

    # --- to implement -----------------------------------------------------------------
    def initialize(self) -> None:
        """Build the model from the parameters; raise ValueError for a bad one."""

    def step(self, t: float, h: float) -> None:
        """Advance from t to t + h."""
        raise NotImplementedError

    def get_internal_state(self) -> list:
        """Model state that is not a registered variable (JSON-serialisable)."""
        return []

    def set_internal_state(self, state: list) -> None:
        """Restore what :meth:`get_internal_state` returned."""

    # --- FMI plumbing ------------------------------------------------------------------
    def _error(self, msg: str) -> None:
        # an FMI log message is a printf format: '%' doubled, so that a value with '%' in it
        # (a string parameter) cannot make a host that formats the message read arguments
        self.log(msg.replace("%", "%%"), Fmi2Status.error)

    def _discard(self, msg: str) -> None:
        """Log why a step is refused (fmi2Discard, the status doStep returns)."""
        self.log(msg.replace("%", "%%"), Fmi2Status.discard)

    def log(self, msg: str, status=Fmi2Status.ok, category=None, debug=None) -> None:
        """Log a message to the host's logger; ``status`` an Fmi2Status or its number (0 ok to 4 fatal).

        A status that is neither (``status="bad"``, 7) is logged as an error saying so: pythonfmu's
        export library would otherwise fail on it, and the call would be fmi2Fatal.
        """
        if not isinstance(status, Fmi2Status):
            try:
                status = Fmi2Status(status)
            except (ValueError, TypeError):
                msg = f"{msg} (logged with status {status!r}, which is no FMI status: give 0 to 4 or an Fmi2Status)"
                status = Fmi2Status.error
        if category is not None and not isinstance(category, str):
            category = str(category)
        super().log(str(msg), status, category)

    def read_parameters(self, datacls):
        """An instance of a parameter dataclass from this FMU's parameter values."""
        return datacls(**{f.name: getattr(self, f.name) for f in fields(datacls)})

    def check_parameters(self) -> None:
        """Raise ValueError for the first parameter outside its accepted range."""
        for v in self.variables:
            if v.causality == "parameter":
                msg = v.check(getattr(self, v.name))
                if msg:
                    raise ValueError(msg)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t0 = float(start_time)

    def enter_initialization_mode(self):
        self._in_initialization = True
        self._initial_values()

    def _initial_values(self) -> None:
        """In initialisation mode: the outputs and locals at the start time, from the parameters and
        inputs set so far (:meth:`check_parameters` and :meth:`initialize`, as at
        fmi2ExitInitializationMode); into the shared values too. Called at
        fmi2EnterInitializationMode and by every get that reaches Python before
        fmi2ExitInitializationMode (the status shim sends a get of an output or local there after a
        set since the last one). A parameter the model refuses is no error yet: the outputs and
        locals keep their values, and fmi2ExitInitializationMode reports it. Never raises.
        """
        if self._values is not None:
            self._pull()
        kept = self._get_computed(self)
        try:
            self.check_parameters()
            self.initialize()
        except Exception:
            for name, value in zip(self._computed, kept):
                setattr(self, name, value)
        if self._values is not None:
            self._push(everything=True)

    def exit_initialization_mode(self):
        self._in_initialization = False
        if self._values is None:
            return self._exit_initialization_mode()
        self._pull()
        try:
            return self._exit_initialization_mode()
        finally:
            self._push(everything=True)

    def _exit_initialization_mode(self):
        # Never raise into pythonfmu: its export library turns an exception into fmi2Fatal
        # and corrupts the interpreter's memory on that path. The error is logged (status
        # error) and every later doStep returns fmi2Discard with the same message.
        try:
            self.check_parameters()
            self.initialize()
        except Exception as exc:
            self._failed = f"initialisation failed: {exc}"
            self._error(f"{self.instance_name}: {self._failed}")
            return
        self._t = self._t0
        self._set_initialized(True)

    def _set_initialized(self, initialized: bool) -> None:
        """Mark the instance (un)initialised; parameters are settable only before initialisation."""
        self._initialized = self._parameters_fixed = initialized
        self._settable_real_names = self._settable(initialized)

    def _settable(self, initialized: bool) -> tuple:
        """The attribute name of each Real variable the host may set (None for the others), by value reference."""
        return tuple(None if sv.causality == Fmi2Causality.output or (
            initialized and sv.causality == Fmi2Causality.parameter and sv.variability != Fmi2Variability.tunable)
            else name for sv, name in zip(self.vars.values(), self._real_names))

    def terminate(self):
        self._in_initialization = self._initialized = False
        self._failed = "the instance was terminated (fmi2Terminate)"

    def do_step(self, current_time: float, step_size: float) -> bool:
        values = self._step_values
        if values is None:
            inputs = self._get_inputs(self)
        else:                                              # the pull, inlined: this is every step
            inputs = self._unpack_inputs(values)
            for name, value in zip(self._inputs, inputs):
                setattr(self, name, value)
        try:
            if not self._initialized:
                self._discard(f"{self.instance_name}: doStep at t = {current_time!r} s before "
                              "initialisation (call enterInitializationMode and exitInitializationMode first)"
                              if not self._failed else f"{self.instance_name}: doStep refused: {self._failed}")
                return False
            if not (math.isfinite(step_size) and step_size > 0.0):
                self._discard(f"{self.instance_name}: communication step {step_size!r} s must be finite and > 0")
                return False
            if not abs(current_time - self._t) <= 1e-9 * max(1.0, abs(self._t)):
                self._discard(f"{self.instance_name}: doStep at t = {current_time!r} s, but the instance is at "
                              f"t = {self._t!r} s: a step starts where the last one ended (fmi2SetFMUstate moves it)")
                return False
            bad = _first_not_finite(self._inputs, inputs)
            if bad is not None:
                self._discard(f"{self.instance_name}: input {bad[0]} = {bad[1]!r} at t = {current_time!r} s "
                              "is not finite")
                return False
            try:
                self.step(current_time, step_size)
                # an output that is not finite is this FMU's own failure: the step is discarded here, naming
                # it, rather than by the FMU it feeds (which would refuse its input and be blamed)
                bad = _first_not_finite(self._outputs, self._get_outputs(self))
                if bad is not None:
                    self._discard(self._not_finite(bad[0], current_time + step_size))
                    return False
            except StepRefused as exc:
                self._discard(f"{self.instance_name}: doStep at t = {current_time!r} s refused: {exc}")
                return False
            except Exception as exc:
                # the model's own error: logged with status error, which the status shim returns as
                # doStep's fmi2Error (the export library would give fmi2Discard); never raised into
                # pythonfmu, which would be fmi2Fatal
                self._error(f"{self.instance_name}: doStep at t = {current_time!r} s failed: {_exception_text(exc)}")
                return False
            self._t = current_time + step_size
            return True
        finally:
            if values is not None:
                self._push()

    def _not_finite(self, name: str, t: float) -> str:
        inputs = ", ".join(f"{n} = {getattr(self, n)!r}" for n in self._inputs) or "none"
        return (f"{self.instance_name}: output {name} = {getattr(self, name)!r} at t = {t!r} s is not finite "
                f"(inputs {inputs})")

    def _get_fmu_state(self):
        # The export library keeps this dict itself as the fmi2FMUstate (and JSON-encodes it
        # to serialise): it must hold plain copies, never lists the model goes on mutating.
        # Like every entry point, it never raises into pythonfmu: a failure is logged and
        # travels in the state, and restoring that state makes the instance refuse doStep.
        if self._in_initialization:
            self._initial_values()
        elif self._values is not None:
            self._pull()
        state = super()._get_fmu_state()
        state["_initialized"] = self._initialized
        state["_t0"] = self._t0
        state["_t"] = self._t
        try:
            state["_internal"] = _plain(self.get_internal_state()) if self._initialized else None
        except Exception as exc:
            state["_internal"] = None
            state["_failed"] = f"the state was saved from a failed fmi2GetFMUstate ({exc})"
            self._error(f"{self.instance_name}: fmi2GetFMUstate failed: {exc}")
        return state

    #: the keys of an FMU state besides the registered variables' names (``_failed`` only in one
    #: saved from a failed fmi2GetFMUstate)
    _STATE_KEYS = ("_initialized", "_t0", "_t", "_internal")

    @classmethod
    def _state_key_problem(cls, keys) -> str:
        """Why ``keys`` are not those of an FMU state of this FMU ("" if they are)."""
        expected = [v.name for v in cls.variables] + list(cls._STATE_KEYS)
        unknown = [k for k in keys if k not in expected and k != "_failed"]
        absent = [k for k in expected if k not in keys]
        return "; ".join(part for part in (
            f"unknown keys {', '.join(map(repr, unknown))}" if unknown else "",
            f"missing keys {', '.join(map(repr, absent))}" if absent else "") if part)

    @classmethod
    def _state_problem(cls, state: dict) -> str:
        """Why ``state`` is not an FMU state of this FMU ("" if it is): its keys (see
        :meth:`_state_key_problem`), then each value against the FMU's own: a variable's of its
        start value's type (a Real a finite number, an Integer a whole number within int32),
        ``_initialized`` a boolean, ``_t0`` and ``_t`` finite numbers, ``_internal`` null exactly
        when the state is not initialised (or was saved from a failed fmi2GetFMUstate, whose
        ``_failed`` is a string)."""
        problem = cls._state_key_problem(state)
        if problem:
            return f"not the keys of a state of {cls.__name__}: {problem}"

        def number(value):
            return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)

        def integer(value):
            return isinstance(value, int) and not isinstance(value, bool) and -2**31 <= value < 2**31

        expected = [(v.name, type(v.start)) for v in cls.variables] + [
            ("_initialized", bool), ("_t0", float), ("_t", float)] + ([("_failed", str)] if "_failed" in state else [])
        accepted = {float: ("a finite number", number), bool: ("true or false", lambda x: isinstance(x, bool)),
                    int: ("a whole number from -2147483648 to 2147483647", integer),
                    str: ("a string", lambda x: isinstance(x, str))}
        for name, kind in expected:
            what, ok = accepted[kind]
            if not ok(state[name]):
                return f"{name!r} is {json.dumps(state[name], default=repr)[:80]}, not {what}"
        internal, initialized = state["_internal"], state["_initialized"]
        if internal is not None and not initialized:
            return "'_internal' is not null in a state that is not initialised"
        if internal is None and initialized and "_failed" not in state:
            return "'_internal' is null in an initialised state"
        return ""

    @classmethod
    def _fmu_state_from_bytes(cls, state: bytes):
        # fmi2DeSerializeFMUstate: bytes that are not a serialised state of this FMU (not JSON, not
        # an object, other keys, or a value of another type than this FMU's) become {"_refused": why}:
        # raising here would be fmi2Fatal, and this class method has no instance to log with. The
        # status shim refuses such a state at fmi2DeSerializeFMUstate with the reason; without the
        # shim, fmi2SetFMUstate refuses it
        try:
            decoded = json.loads(state.decode("utf-8"))
            if not isinstance(decoded, dict):
                raise ValueError(f"a JSON {type(decoded).__name__}, not an object")
            problem = cls._state_problem(decoded)
            if problem:
                raise ValueError(problem)
            return decoded
        except Exception as exc:
            return {"_refused": f"not a serialised FMU state of {cls.__name__} ({exc})"}

    def _set_fmu_state(self, state):
        if self._values is None:
            return self._restore(state)
        self._pull()
        try:
            return self._restore(state)
        finally:
            self._push(everything=True)

    def _restore(self, state):
        """fmi2SetFMUstate on the attributes."""
        # never raises into pythonfmu (see exit_initialization_mode): a bad state is logged (the
        # status shim returns fmi2Error for it and puts the instance into FMI state error) and every
        # later doStep returns fmi2Discard with the message, until a good state is set. Only
        # registered variables are set: a key that is not one is refused, never made an attribute.
        try:
            if not isinstance(state, dict):
                raise ValueError(f"the FMU state is a {type(state).__name__}, not a dict")
            if "_refused" in state:
                raise ValueError(f"the bytes given to fmi2DeSerializeFMUstate are {state['_refused']}")
            problem = self._state_problem(state)
            if problem:
                raise ValueError(f"not an FMU state of {type(self).__name__}: {problem}")
            state = dict(state)
            failed = state.pop("_failed", "")
            if failed:
                raise ValueError(failed)
            internal = state.pop("_internal")
            initialized = bool(state.pop("_initialized"))
            self._t0 = float(state.pop("_t0"))
            t = float(state.pop("_t"))
            super()._set_fmu_state(state)
            if initialized:
                self.initialize()          # the model as the restored parameters define it
                if internal is not None:
                    self.set_internal_state(_plain(internal))
                # initialize() may have written outputs (start values, published initial state):
                # the registered variables are put back exactly as they were saved
                super()._set_fmu_state(state)
            self._set_initialized(initialized)
            self._t = t
            self._failed = ""
        except Exception as exc:
            self._initialized = False
            self._failed = f"fmi2SetFMUstate failed: {exc}"
            self._error(f"{self.instance_name}: {self._failed}")


def _exception_text(exc: BaseException) -> str:
    """``ZeroDivisionError: division by zero (in step, stage.py line 30)``: the exception's type and
    text, and where in the model's code it was raised (the innermost frame outside this file)."""
    import traceback

    text = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if f.filename != __file__]
    if frames:
        last = frames[-1]
        text += f" (in {last.name}, {last.filename.rsplit('/', 1)[-1]} line {last.lineno})"
    return text


def _plain(value):
    """A deep copy of ``value`` made of lists, dicts, float, int, bool, str and None.

    Tuples and numpy arrays become lists and numpy scalars Python numbers, so the
    FMU state is independent of the live model and JSON-serialisable.
    """
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if hasattr(value, "tolist"):                      # numpy array or scalar
        return _plain(value.tolist())
    raise TypeError(f"FMU state holds a {type(value).__name__}: get_internal_state must return "
                    "numbers, strings, lists and dicts")


class PlantShell(FmuShell):
    """An FMU over a plain-Python model built from a parameter dataclass.

    Subclasses set ``parameters_class`` and ``model_class`` (its constructor takes the
    parameters; it has ``get_state``/``set_state``) and implement :meth:`step` and
    :meth:`publish` (outputs from the model state).
    """

    parameters_class: ClassVar[type]
    model_class: ClassVar[type]

    def initialize(self):
        self.model = self.model_class(self.read_parameters(self.parameters_class))
        self.publish()

    def publish(self) -> None:
        """Write the outputs from the model state."""
        raise NotImplementedError

    def get_internal_state(self):
        return list(self.model.get_state())

    def set_internal_state(self, state):
        self.model.set_state(state)
        self.publish()
