"""FMI 3.0 co-simulation FMUs in the master: each instance behind the FMI 2.0 surface the loops step.

An FMI 3.0 component runs in both loops, bit for bit the same, through the adapter of
``fmi3_adapter.c`` (compiled into the native loop's library, :mod:`cosim.master.stepper`): its
handle is the adapter's record and its access functions are the adapter's, with FMI 2.0 signatures,
forwarding to the FMU's own. So the master needs a C compiler for an FMI 3.0 FMU, in either loop.

What the master takes of FMI 3.0 (anything else is refused by name before a run):

- the co-simulation interface, without event mode and early return (``eventModeUsed`` and
  ``earlyReturnAllowed`` false), with ``terminateSimulation`` ending a run as FMI 2.0's
  fmi2Terminated does;
- variables of the types Float64 and Float32 (the loop's Reals), Int8, UInt8, Int16, UInt16 and Int32
  (its Integers, within each type's range), Enumeration (as an Integer, through fmi3SetInt64), Boolean
  and String, scalars only. Int64, UInt32 and UInt64 (values beyond the loop's C int), Binary,
  Clock and arrays are refused where a system uses them.
"""

from __future__ import annotations

import ctypes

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
    if t is None or (t in LOOP_TYPE and not getattr(var, "dimensions", None)):
        return None
    what = f"an array ({t} with dimensions)" if getattr(var, "dimensions", None) else f"an FMI 3.0 {t}"
    return (f"{qname} is {what}: the master exchanges scalar Float64, Float32, Int8, UInt8, Int16, UInt16, Int32, "
            "Enumeration, Boolean and String variables")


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


class Fmi3Slave:
    """One FMI 3.0 co-simulation instance, with the FMI 2.0 surface the master uses of fmpy's FMU2Slave.

    ``component`` is the adapter's record (the loops' handle), ``_functions`` the adapter's access
    functions under the FMI 2.0 names; ``setReal``, ``getReal`` (and Integer, Boolean, String) take
    lists as fmpy's do and go through the adapter too, so a start value is converted as a stepped
    one is. Statuses above fmi3Warning raise fmpy's FMICallException, as fmpy does.
    """

    def __init__(self, md, unzip: str, name: str, library):
        if md.coSimulation is None:
            raise ConfigurationError(f"{name}: the FMI 3.0 FMU has no co-simulation interface")
        from fmpy.fmi3 import FMU3Slave            # only where an FMI 3.0 FMU is run

        self.md, self.name, self._lib = md, name, library
        self._fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                              instanceName=name)
        self.component = None
        self._start = 0.0
        self._functions = _adapter_functions(library)
        self._item = _ITEM

    # --- the life of the instance ------------------------------------------------------
    def instantiate(self, callbacks=None, loggingOn: bool = True, logger=None) -> None:
        """fmi3InstantiateCoSimulation (no event mode, no early return); the FMU's messages go to
        ``logger(env, instance_name, status, category, message)``, the master's logger."""
        name = self.name.encode("utf-8")

        def log(env, status, category, message):
            if logger is not None:
                logger(None, name, status, category, message)
        self._fmu.instantiate(loggingOn=loggingOn, logMessage=log)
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

    def setupExperiment(self, startTime: float = 0.0, **_) -> int:
        """FMI 3.0 has no fmi2SetupExperiment: the start time goes to fmi3EnterInitializationMode."""
        self._start = float(startTime)
        return 0

    def enterInitializationMode(self) -> None:
        self._fmu.enterInitializationMode(startTime=self._start)

    def exitInitializationMode(self) -> None:
        self._fmu.exitInitializationMode()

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
