"""FMI 3.0 co-simulation FMUs in the master: each instance behind the FMI 2.0 surface the loops step.

An FMI 3.0 component runs in both loops, bit for bit the same, through the adapter of
``fmi3_adapter.c`` (compiled into the native loop's library, :mod:`cosim.master.stepper`): its
handle is the adapter's record and its access functions are the adapter's, with FMI 2.0 signatures,
forwarding to the FMU's own. So the master needs a C compiler for an FMI 3.0 FMU, in either loop.

What the master takes of FMI 3.0 (anything else is refused by name before a run):

- the co-simulation interface without early return (``earlyReturnAllowed`` false), with
  ``terminateSimulation`` ending a run as FMI 2.0's fmi2Terminated does; without event mode
  (``eventModeUsed`` false) unless the FMU has a clock;
- one time-based periodic input clock per FMU (:class:`Clock`: ``intervalVariability`` constant,
  fixed, or tunable, which the master treats as fixed since it sets no parameter after
  initialisation), whose ticks fit the communication step (:func:`tick_plan`). Such an FMU is
  instantiated with ``eventModeUsed`` true and its ticks are made by the adapter (the call order at a
  tick is in fmi3_adapter.c); output, local and triggered clocks, changing and countdown clocks, and
  more than one clock are refused for the whole FMU (:func:`clock_of`);
- variables of the types Float64 and Float32 (the loop's Reals), Int8, UInt8, Int16, UInt16 and Int32
  (its Integers, within each type's range), Enumeration (as an Integer, through fmi3SetInt64), Boolean
  and String, scalars only, clocked ones too except String. Int64, UInt32 and UInt64 (values beyond
  the loop's C int), Binary, Clock variables themselves and arrays are refused where a system uses
  them.
"""

from __future__ import annotations

import ctypes
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from fmpy.fmi1 import FMICallException

from cosim.errors import ConfigurationError

#: the adapter's kinds of variable (``enum kind`` in fmi3_adapter.c), by FMI 3.0 type
KINDS = {"Float64": 0, "Float32": 1, "Int8": 2, "UInt8": 3, "Int16": 4, "UInt16": 5, "Int32": 6,
         "Enumeration": 7, "Boolean": 8, "String": 9}
#: the FMI 3.0 access functions of each kind (an Enumeration's are the Int64 ones)
_ACCESS = ("Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "Int64", "Boolean", "String")
#: FMI 3.0 type -> the loop's type (FMI 2.0's names, which the master's groups use)
LOOP_TYPE = {"Float64": "Real", "Float32": "Real", "Int8": "Integer", "UInt8": "Integer", "Int16": "Integer",
             "UInt16": "Integer", "Int32": "Integer", "Enumeration": "Enumeration", "Boolean": "Boolean",
             "String": "String"}
#: the value range of the smaller integer types and Float32 (their variables' min and max when they declare none)
_RANGE = {"Int8": (-128, 127), "UInt8": (0, 255), "Int16": (-32768, 32767), "UInt16": (0, 65535),
          "Float32": (-3.4028234663852886e38, 3.4028234663852886e38)}
#: the FMI 2.0 call names of the loop -> the FMI 3.0 call that an FMI 3.0 component answered
CALLS = {"fmi2Instantiate": "fmi3InstantiateCoSimulation", "fmi2SetupExperiment": "fmi3EnterInitializationMode",
         "fmi2EnterInitializationMode": "fmi3EnterInitializationMode",
         "fmi2ExitInitializationMode": "fmi3ExitInitializationMode", "fmi2DoStep": "fmi3DoStep",
         "fmi2SetReal": "fmi3SetFloat64", "fmi2GetReal": "fmi3GetFloat64", "fmi2SetInteger": "fmi3SetInt32",
         "fmi2GetInteger": "fmi3GetInt32", "fmi2SetBoolean": "fmi3SetBoolean", "fmi2GetBoolean": "fmi3GetBoolean",
         "fmi2SetString": "fmi3SetString", "fmi2GetString": "fmi3GetString"}


def is_fmi3(md) -> bool:
    """Whether a model description is of an FMI 3.0 FMU."""
    return str(getattr(md, "fmiVersion", "")).startswith("3.")


def call_name(md, call: str) -> str:
    """``call`` (an FMI 2.0 call name, or text that starts with one) as the FMU's FMI version names it."""
    if not is_fmi3(md):
        return call
    head, space, rest = call.partition(" ")
    return CALLS.get(head, head) + space + rest


class LoopVariable:
    """An FMI 3.0 variable as the loop sees it: fmpy's variable, with the loop's ``type`` (Real,
    Integer, Enumeration, Boolean, String), FMI 3.0's in ``fmi3_type``, and ``min`` and ``max``
    defaulting to its type's range; every other attribute is fmpy's."""

    def __init__(self, var):
        self._var, self.fmi3_type = var, var.type
        self.type, self.min, self.max = var.type, var.min, var.max
        self.clocked = bool(getattr(var, "clocks", None))
        if var.type in LOOP_TYPE and not getattr(var, "dimensions", None):
            self.type = LOOP_TYPE[var.type]
            lo, hi = _RANGE.get(var.type, (None, None))
            if lo is not None:
                self.min = var.min if var.min is not None else str(lo)
                self.max = var.max if var.max is not None else str(hi)

    def __getattr__(self, name):
        return getattr(self._var, name)

    def __repr__(self) -> str:
        return f"LoopVariable({self._var.name!r}, {self.fmi3_type})"


def loop_variables(md) -> dict:
    """The variables of an FMI 3.0 model description by name, as :class:`LoopVariable`; a variable of a
    type the loop cannot hold keeps its FMI 3.0 type, which :func:`refusal` names."""
    return {v.name: LoopVariable(v) for v in md.modelVariables}


def refusal(qname: str, var) -> str | None:
    """Why the master cannot exchange the FMI 3.0 variable ``var`` (``qname``), or None."""
    t = getattr(var, "fmi3_type", None)
    if t == "String" and getattr(var, "clocked", False):
        return (f"{qname} is a clocked String: the master exchanges clocked Float64, Float32, Int8, UInt8, Int16, "
                "UInt16, Int32, Enumeration and Boolean variables")
    if t == "Clock":
        return (f"{qname} is an FMI 3.0 Clock: a clock is not exchanged; the master ticks an FMU's periodic input "
                "clock itself, at the tick instants the FMU declares")
    if t is None or (t in LOOP_TYPE and not getattr(var, "dimensions", None)):
        return None
    what = f"an array ({t} with dimensions)" if getattr(var, "dimensions", None) else f"an FMI 3.0 {t}"
    return (f"{qname} is {what}: the master exchanges scalar Float64, Float32, Int8, UInt8, Int16, UInt16, Int32, "
            "Enumeration, Boolean and String variables")


#: the clocks the master ticks: time-based periodic input clocks, by intervalVariability
PERIODIC = ("constant", "fixed", "tunable")
#: the adapter's group of a clocked variable (``G_REAL`` ... in fmi3_adapter.c), by the loop's type
_CLOCKED_GROUP = {"Real": 0, "Integer": 1, "Enumeration": 1, "Boolean": 2}
_ACCEPTED = ("one time-based periodic input clock (causality input, intervalVariability constant, fixed or "
             "tunable)")


@dataclass
class Clock:
    """The periodic input clock of an FMI 3.0 FMU, as its modelDescription.xml declares it.

    ``interval`` and ``shift`` [s] are None when the FMU gives them with fmi3GetIntervalDecimal and
    fmi3GetShiftDecimal in initialisation mode (intervalVariability fixed or tunable without
    intervalDecimal); ``clocked`` are the variables clocked by it that the adapter exchanges.
    """

    name: str
    vr: int
    variability: str
    interval: float | None
    shift: float | None
    clocked: list = field(default_factory=list)


def _clock_attributes(unzip, vr: int) -> dict:
    """The attributes of the Clock of value reference ``vr`` in ``unzip``/modelDescription.xml, over
    those of its ClockType (declaredType)."""
    root = ET.parse(Path(unzip) / "modelDescription.xml").getroot()
    element = next(e for e in root.iterfind("ModelVariables/Clock") if int(e.get("valueReference")) == vr)
    attributes = {}
    declared = element.get("declaredType")
    if declared:
        for t in root.iterfind("TypeDefinitions/ClockType"):
            if t.get("name") == declared:
                attributes.update(t.attrib)
    attributes.update(element.attrib)
    return attributes


def clock_of(name: str, md, unzip) -> Clock | None:
    """The periodic input clock of the FMI 3.0 FMU ``name`` (None if it has no Clock variable);
    ConfigurationError, naming the FMU and the clock, for any clock the master does not run."""
    clocks = [v for v in md.modelVariables if v.type == "Clock"]
    if not clocks:
        return None
    if len(clocks) > 1:
        raise ConfigurationError(f"{name}: it has {len(clocks)} clocks ({', '.join(c.name for c in clocks)}): the "
                                 f"master runs an FMI 3.0 FMU with {_ACCEPTED}")
    c = clocks[0]
    attributes = _clock_attributes(unzip, c.valueReference)
    variability = attributes.get("intervalVariability")
    if c.causality != "input":
        article = "an" if c.causality[0] in "aeiou" else "a"
        raise ConfigurationError(f"{name}: its clock {c.name} is {article} {c.causality} clock (intervalVariability "
                                 f"{variability}): the master runs an FMI 3.0 FMU with {_ACCEPTED}")
    if variability not in PERIODIC:
        raise ConfigurationError(f"{name}: its clock {c.name} is an input clock with intervalVariability "
                                 f"{variability}: the master runs an FMI 3.0 FMU with {_ACCEPTED}")
    if not md.coSimulation.hasEventMode:
        raise ConfigurationError(f"{name}: it has the clock {c.name} but hasEventMode is false: FMI 3.0 runs an FMU "
                                 "with clocks in event mode (eventModeUsed true)")
    interval = shift = None
    if "intervalDecimal" in attributes:
        interval = float(attributes["intervalDecimal"])
        if "shiftDecimal" in attributes:
            shift = float(attributes["shiftDecimal"])
        elif "shiftCounter" in attributes:
            shift = int(attributes["shiftCounter"]) / int(attributes.get("resolution", "1"))
        else:
            shift = 0.0
    elif variability == "constant":
        raise ConfigurationError(f"{name}: its constant clock {c.name} has no intervalDecimal: a constant clock "
                                 "declares its interval in modelDescription.xml")
    clocked = [v for v in md.modelVariables if v.clocks and not getattr(v, "dimensions", None)
               and LOOP_TYPE.get(v.type) in _CLOCKED_GROUP]
    return Clock(c.name, c.valueReference, variability, interval, shift, clocked)


def _whole(x: float) -> int | None:
    """``x`` as a whole number >= 0, if it is one within rounding (relative 1e-9)."""
    n = round(x)
    return n if n >= 0 and abs(x - n) <= 1e-9 * max(1.0, abs(x)) else None


def tick_plan(name: str, clock: Clock, interval: float, shift: float, step: float) -> tuple[int, int, int]:
    """Where the ticks of ``clock`` fall in the master's communication steps of ``step`` [s]:
    (sub-steps per step m, sub-steps per interval p, the sub-step of the first tick q).

    The tick instants start + shift + k * interval must be communication points (interval and
    shift whole multiples of the step: m = 1), or the step a whole multiple of the interval (and
    the shift of the interval), which the adapter splits into m sub-steps of one interval with a
    tick at each. Anything else is a ConfigurationError naming the FMU and the clock.
    """
    where = f"{name}: its clock {clock.name}"
    if not (math.isfinite(interval) and interval > 0):
        raise ConfigurationError(f"{where} has the interval {interval!r} s: a periodic clock's interval must be "
                                 "finite and > 0")
    if not (math.isfinite(shift) and shift >= 0):
        raise ConfigurationError(f"{where} has the shift {shift!r} s: a periodic clock's shift must be finite "
                                 "and >= 0")
    if interval >= step or _whole(interval / step) == 1:
        m, p, q = 1, _whole(interval / step), _whole(shift / step)
    else:
        m, p, q = _whole(step / interval), 1, _whole(shift / interval)
    if None in (m, p, q) or m < 1 or p < 1:
        raise ConfigurationError(
            f"{where} ticks every {interval!r} s from a shift of {shift!r} s, which does not fit the communication "
            f"step {step!r} s: the tick instants start + shift + k * interval must be communication points (the "
            "interval and the shift whole multiples of the step), or the step a whole multiple of the interval "
            "(and the shift a whole multiple of the interval)")
    return m, p, q


#: the C type of a value of each of the loop's types, in the adapter's access functions
_ITEM = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int, "String": ctypes.c_char_p}


def _adapter_functions(lib) -> dict:
    """The adapter's functions of the native loop's library ``lib``, typed once per process: its access
    functions and doStep under the FMI 2.0 names the loops call."""
    known = vars(lib).get("cosim_fmi3_functions")       # kept on the library object itself
    if known is not None:
        return known
    ptr, u32p, size = ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint32), ctypes.c_size_t
    lib.cosim_fmi3_new.restype = ptr
    lib.cosim_fmi3_new.argtypes = [ptr, ptr, ptr, ptr, u32p, ctypes.POINTER(ctypes.c_int32), size]
    lib.cosim_fmi3_free.argtypes, lib.cosim_fmi3_free.restype = [ptr], None
    lib.cosim_fmi3_terminated.argtypes, lib.cosim_fmi3_terminated.restype = [ptr], ctypes.c_int
    lib.cosim_fmi3_last_time.argtypes, lib.cosim_fmi3_last_time.restype = [ptr], ctypes.c_double
    lib.cosim_fmi3_message.argtypes, lib.cosim_fmi3_message.restype = [ptr], ctypes.c_char_p
    functions = {}
    for t, c in _ITEM.items():
        for op in ("set", "get"):
            fn = getattr(lib, f"cosim_fmi3_{op}_{t.lower()}")
            fn.argtypes, fn.restype = [ptr, ctypes.POINTER(ctypes.c_uint), size, ctypes.POINTER(c)], ctypes.c_int
            functions[f"fmi2{op.capitalize()}{t}"] = fn
    step = lib.cosim_fmi3_do_step
    step.argtypes, step.restype = [ptr, ctypes.c_double, ctypes.c_double, ctypes.c_int], ctypes.c_int
    functions["fmi2DoStep"] = step
    lib.cosim_fmi3_functions = functions
    return functions


def _clocked_functions(lib) -> dict:
    """The adapter's functions for an FMU with a clock (:func:`_adapter_functions`, its Real, Integer
    and Boolean access and doStep replaced by the ``*_clocked`` ones), typed once per process."""
    known = vars(lib).get("cosim_fmi3_clocked_functions")
    if known is not None:
        return known
    functions = dict(_adapter_functions(lib))
    ptr, i64, u32 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_uint32
    for t in ("Real", "Integer", "Boolean"):
        for op in ("set", "get"):
            fn = getattr(lib, f"cosim_fmi3_{op}_{t.lower()}_clocked")
            fn.argtypes = [ptr, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t, ctypes.POINTER(_ITEM[t])]
            fn.restype = ctypes.c_int
            functions[f"fmi2{op.capitalize()}{t}"] = fn
    step = lib.cosim_fmi3_do_step_clocked
    step.argtypes, step.restype = [ptr, ctypes.c_double, ctypes.c_double, ctypes.c_int], ctypes.c_int
    functions["fmi2DoStep"] = step
    lib.cosim_fmi3_clock_new.restype = ctypes.c_int
    lib.cosim_fmi3_clock_new.argtypes = [ptr, u32, ctypes.POINTER(u32), ctypes.POINTER(ctypes.c_int32),
                                         ctypes.POINTER(ctypes.c_int32), ctypes.c_size_t, ptr, ptr, ptr, ptr, ptr]
    lib.cosim_fmi3_clock_plan.argtypes, lib.cosim_fmi3_clock_plan.restype = [ptr, i64, i64, i64], None
    lib.cosim_fmi3_clock_initialising.argtypes = [ptr, ctypes.c_double]
    lib.cosim_fmi3_clock_initialising.restype = ctypes.c_int
    lib.cosim_fmi3_exit_initialization.argtypes = [ptr, ctypes.c_double]
    lib.cosim_fmi3_exit_initialization.restype = ctypes.c_int
    lib.cosim_fmi3_clocked_functions = functions
    return functions


class Fmi3Slave:
    """One FMI 3.0 co-simulation instance, with the FMI 2.0 surface the master uses of fmpy's FMU2Slave.

    ``component`` is the adapter's record (the loops' handle), ``_functions`` the adapter's access
    functions under the FMI 2.0 names; ``setReal``, ``getReal`` (and Integer, Boolean, String) take
    lists as fmpy's do and go through the adapter too, so a start value is converted as a stepped
    one is. Statuses above fmi3Warning raise fmpy's FMICallException, as fmpy does. An FMU with a
    ``clock`` (:func:`clock_of`) is ticked by the adapter for the master's communication ``step`` [s].
    """

    def __init__(self, md, unzip: str, name: str, library, clock: Clock | None = None, step: float | None = None):
        if md.coSimulation is None:
            raise ConfigurationError(f"{name}: the FMI 3.0 FMU has no co-simulation interface")
        from fmpy.fmi3 import FMU3Slave            # only where an FMI 3.0 FMU is run

        self.md, self.name, self._lib = md, name, library
        self._fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                              instanceName=name)
        self.component = None
        self._start = 0.0
        self.clock, self.step = clock, step
        self._functions = _clocked_functions(library) if clock is not None else _adapter_functions(library)
        self._item = _ITEM

    # --- the life of the instance ------------------------------------------------------
    def instantiate(self, callbacks=None, loggingOn: bool = True, logger=None) -> None:
        """fmi3InstantiateCoSimulation (event mode only with a clock, no early return); the FMU's messages
        go to ``logger(env, instance_name, status, category, message)``, the master's logger."""
        name = self.name.encode("utf-8")

        def log(env, status, category, message):
            if logger is not None:
                logger(None, name, status, category, message)
        self._fmu.instantiate(loggingOn=loggingOn, eventModeUsed=self.clock is not None, logMessage=log)
        fmu = self._fmu
        symbol = lambda n: ctypes.cast(getattr(fmu.dll, n), ctypes.c_void_p).value   # noqa: E731
        sets = (ctypes.c_void_p * len(_ACCESS))(*[symbol(f"fmi3Set{t}") for t in _ACCESS])
        gets = (ctypes.c_void_p * len(_ACCESS))(*[symbol(f"fmi3Get{t}") for t in _ACCESS])
        known = [(v.valueReference, KINDS[v.type]) for v in self.md.modelVariables if v.type in KINDS]
        vrs = (ctypes.c_uint32 * max(len(known), 1))(*[vr for vr, _ in known])
        kinds = (ctypes.c_int32 * max(len(known), 1))(*[k for _, k in known])
        handle = self._lib.cosim_fmi3_new(fmu.component, sets, gets, symbol("fmi3DoStep"), vrs, kinds, len(known))
        if not handle:
            fmu.fmi3FreeInstance(fmu.component)
            fmu.component = None
            raise MemoryError("no memory for the FMI 3.0 adapter")
        self.component = handle
        if self.clock is not None:
            clocked = self.clock.clocked
            n = max(len(clocked), 1)
            vrs = (ctypes.c_uint32 * n)(*[v.valueReference for v in clocked])
            groups = (ctypes.c_int32 * n)(*[_CLOCKED_GROUP[LOOP_TYPE[v.type]] for v in clocked])
            inputs = (ctypes.c_int32 * n)(*[v.causality == "input" for v in clocked])
            calls = [symbol(f) for f in ("fmi3ExitInitializationMode", "fmi3EnterEventMode", "fmi3EnterStepMode",
                                         "fmi3SetClock", "fmi3UpdateDiscreteStates")]
            if self._lib.cosim_fmi3_clock_new(handle, self.clock.vr, vrs, groups, inputs, len(clocked), *calls):
                raise MemoryError("no memory for the FMI 3.0 adapter's clock")

    def setupExperiment(self, startTime: float = 0.0, **_) -> int:
        """FMI 3.0 has no fmi2SetupExperiment: the start time goes to fmi3EnterInitializationMode."""
        self._start = float(startTime)
        return 0

    def enterInitializationMode(self) -> None:
        """fmi3EnterInitializationMode; with a clock, the values kept of clocked inputs set before it (FMI 3.0
        sets clocked variables in initialisation mode, not before) are set now, and later ones pass."""
        self._fmu.enterInitializationMode(startTime=self._start)
        if self.clock is not None and self._lib.cosim_fmi3_clock_initialising(self.component, self._start) > 1:
            raise FMICallException("fmi3EnterInitializationMode", 3)

    def exitInitializationMode(self) -> None:
        """fmi3ExitInitializationMode; with a clock, first its interval and shift (fmi3GetIntervalDecimal and
        fmi3GetShiftDecimal, if modelDescription.xml does not give them) fitted to the step (:func:`tick_plan`),
        then the adapter's exit (its event mode held for a tick at the start time, made at the first step)."""
        if self.clock is None:
            self._fmu.exitInitializationMode()
            return
        interval, shift = self.clock.interval, self.clock.shift
        if interval is None:
            vr = (ctypes.c_uint32 * 1)(self.clock.vr)
            got, qualifier, shifted = (ctypes.c_double * 1)(), (ctypes.c_int * 1)(), (ctypes.c_double * 1)()
            self._fmu.getIntervalDecimal(vr, got, qualifier)
            if qualifier[0] == 0:                       # fmi3IntervalNotYetKnown
                raise ConfigurationError(f"{self.name}: fmi3GetIntervalDecimal of its {self.clock.variability} clock "
                                         f"{self.clock.name} says fmi3IntervalNotYetKnown in initialisation mode: "
                                         "the master runs a periodic clock whose interval is known there")
            self._fmu.getShiftDecimal(vr, shifted)
            interval, shift = got[0], shifted[0]
        m, p, q = tick_plan(self.name, self.clock, interval, shift, self.step)
        self._lib.cosim_fmi3_clock_plan(self.component, m, p, q)
        status = self._lib.cosim_fmi3_exit_initialization(self.component, self._start)
        if status > 1:
            raise FMICallException("fmi3ExitInitializationMode", status)

    def terminate(self) -> None:
        self._fmu.terminate()

    def fmi2FreeInstance(self, component) -> None:
        """fmi3FreeInstance and the adapter's record (the FMU's library stays loaded)."""
        if self._fmu.component:
            self._fmu.fmi3FreeInstance(self._fmu.component)
            self._fmu.component = None
        if self.component:
            self._lib.cosim_fmi3_free(self.component)
        self.component = None

    # --- FMI 2.0's status queries, from the last fmi3DoStep -----------------------------
    def getBooleanStatus(self, kind: int) -> bool:
        """fmi2Terminated (3): whether the last fmi3DoStep said terminateSimulation."""
        if kind != 3:
            raise FMICallException("fmi2GetBooleanStatus", 3)
        return bool(self._lib.cosim_fmi3_terminated(self.component))

    def getRealStatus(self, kind: int) -> float:
        """fmi2LastSuccessfulTime (2): the lastSuccessfulTime of the fmi3DoStep that ended the simulation."""
        if kind != 2:
            raise FMICallException("fmi2GetRealStatus", 3)
        return float(self._lib.cosim_fmi3_last_time(self.component))

    def adapter_message(self) -> str:
        """The adapter's own reason for its last refusal ("" if none)."""
        text = self._lib.cosim_fmi3_message(self.component) if self.component else b""
        return (text or b"").decode("utf-8", "replace")

    # --- values, as fmpy's FMU2Slave takes them -------------------------------------------
    def _set(self, t: str, vr, values) -> None:
        n = len(vr)
        c = self._item[t]
        if t == "String":
            data = (c * n)(*[v.encode("utf-8") if isinstance(v, str) else v for v in values])
        elif t == "Real":
            data = (c * n)(*[float(v) for v in values])
        else:
            data = (c * n)(*[int(v) for v in values])
        status = self._functions[f"fmi2Set{t}"](self.component, (ctypes.c_uint * n)(*vr), n, data)
        if status > 1:
            raise FMICallException(call_name(self.md, f"fmi2Set{t}"), status)

    def _get(self, t: str, vr) -> list:
        n = len(vr)
        data = (self._item[t] * n)()
        status = self._functions[f"fmi2Get{t}"](self.component, (ctypes.c_uint * n)(*vr), n, data)
        if status > 1:
            raise FMICallException(call_name(self.md, f"fmi2Get{t}"), status)
        return list(data)

    def setReal(self, vr, values):
        self._set("Real", vr, values)

    def getReal(self, vr):
        return self._get("Real", vr)

    def setInteger(self, vr, values):
        self._set("Integer", vr, values)

    def getInteger(self, vr):
        return self._get("Integer", vr)

    def setBoolean(self, vr, values):
        self._set("Boolean", vr, [bool(v) for v in values])

    def getBoolean(self, vr):
        return [bool(v) for v in self._get("Boolean", vr)]

    def setString(self, vr, values):
        self._set("String", vr, values)

    def getString(self, vr):
        return self._get("String", vr)
