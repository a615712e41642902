"""Drive one FMU through fmpy in a test: parameters, an input table, recorded outputs."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


class Slave:
    """One instantiated and initialised FMU (context manager)."""

    def __init__(self, path, parameters=None, name="instance", start_time=0.0, initialize=True):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="fmu_test_"))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        for key, value in (parameters or {}).items():
            self.set(key, value)
        if initialize:
            self.fmu.exitInitializationMode()

    def set(self, name, value):
        setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
                  "String": self.fmu.setString}[self.types[name]]
        setter([self.vr[name]], [value])

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def close(self):
        try:
            self.fmu.terminate()
            # free the instance, keep the library loaded: unloading a pythonfmu library
            # while Python objects it made are alive crashes the garbage collector
            self.fmu.fmi2FreeInstance(self.fmu.component)
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def drive(path, inputs: dict, outputs, parameters=None, step=1e-4):
    """Set ``inputs[name][k]`` before step k, record ``outputs`` after it; returns {name: array}."""
    n = len(next(iter(inputs.values()))) if inputs else 0
    rec = np.empty((n, len(outputs)))
    with Slave(path, parameters) as s:
        in_vr = [s.vr[k] for k in inputs]
        out_vr = [s.vr[k] for k in outputs]
        columns = list(inputs.values())
        for k in range(n):
            if in_vr:
                s.fmu.setReal(in_vr, [float(c[k]) for c in columns])
            s.fmu.doStep(k * step, step)
            rec[k] = s.fmu.getReal(out_vr)
    return {name: rec[:, i] for i, name in enumerate(outputs)}


def renamed(qname: str, suffix: str) -> str:
    """``Component.variable`` of the copy of a loop whose components are ``<Component><suffix>``."""
    comp, _, var = qname.partition(".")
    return f"{comp}{suffix}.{var}"


def loop_copies(exp, paths, suffixes, overrides=None) -> dict:
    """Master arguments for one copy of ``exp``'s loop per suffix, components ``<component><suffix>``.

    ``paths`` maps FMU names to files; ``overrides(suffix)`` gives that copy's extra parameters
    (qualified names of the experiment, e.g. ``BeltDrive.m_load``).
    """
    components, connections, parameters, order = {}, [], {}, []
    for s in suffixes:
        components.update({c + s: paths[f] for c, f in exp.fmus.items()})
        connections += [(renamed(a, s), renamed(b, s)) for a, b in exp.connections]
        extra = overrides(s) if overrides else {}
        parameters.update({renamed(k, s): v for k, v in {**exp.parameters, **extra}.items()})
        order += [c + s for c in exp.order]
    return {"fmus": components, "connections": connections, "parameters": parameters, "order": order}


C_PLANT = Path(__file__).parent / "c_plant"


def build_c_plant(out: Path, name: str = "Carriage") -> Path:
    """Compile tests/c_plant/carriage.c with the C compiler and zip it with its model description into ``out/NAME.fmu``.

    The FMU is a plant the project does not ship: a C source, a hand-written
    modelDescription.xml (fixed GUID), ``binaries/linux64/Carriage.so`` (tests.c_fmus.compile_fmu:
    the calling test is skipped without a C compiler). Raises RuntimeError with the compiler's
    message if the source does not compile.
    """
    from tests.c_fmus import compile_fmu

    return compile_fmu(C_PLANT / "modelDescription.xml", [C_PLANT / "carriage.c"], out, fmu_name=name)


def build_linear_stage(out: Path) -> Path:
    """The tests' own Python plant (tests/linear_stage_fmu.py, GB = Kf/m = 10 m/(A s^2)) as ``out/LinearStage.fmu``."""
    from cosim.fmus.build import build_fmu
    from cosim.fmus.sources import FmuSource

    return build_fmu(FmuSource("LinearStage", "tests/linear_stage_fmu.py"), out)


def fake_master(algorithm: str, fail=(), step_times: bool = False):
    """A Master's stepping state over two fake components, for the Python and the C loop alike.

    A publishes y = t + h after its step, B publishes z = 2 u with u connected to A.y. Their FMI
    functions are ctypes callbacks (what the C loop calls through, and the Python loop calls too);
    each appends ``(component, "set" | "step" | "get")`` to ``calls`` (a step with its time, with
    ``step_times``) and returns the status ``fail`` gives for ``(component, call)``, else 0.
    ``algorithm`` is copied, as argv gives it: not interned. Returns (master, plan, buffer, calls).
    """
    import ctypes
    from types import SimpleNamespace

    from cosim.master.loop import Master
    from cosim.master.messages import _Logger

    get_set = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                               ctypes.POINTER(ctypes.c_double))
    step = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
    fail = dict(fail)
    m = Master.__new__(Master)
    m.algorithm, m._logger = "".join(list(algorithm)), _Logger(False)
    m._buffer = buf = (ctypes.c_double * 2)()
    calls = []

    def component(name, offset, copies, law):
        state = {"u": 0.0, "y": 0.0}

        def set_real(handle, vr, n, vals):
            calls.append((name, "set"))
            state["u"] = vals[0]
            return fail.get((name, "set"), 0)

        def do_step(handle, t, h, flag):
            calls.append((name, "step", t) if step_times else (name, "step"))
            state["y"] = law(t + h, state["u"])
            return fail.get((name, "step"), 0)

        def get_real(handle, vr, n, out):
            calls.append((name, "get"))
            out[0] = state["y"]
            return fail.get((name, "get"), 0)

        return SimpleNamespace(name=name, handle=None, n_in=len(copies), in_vr=(ctypes.c_uint * 1)(7),
                               copies=copies, scaled=[], typed=False, in_val=(ctypes.c_double * 1)(), n_out=1, out_vr=(ctypes.c_uint * 1)(),
                               terminable=True, out_val=(ctypes.c_double * 1).from_buffer(buf, offset * 8),
                               set_real=get_set(set_real), do_step=step(do_step), get_real=get_set(get_real))

    plan = [component("A", 0, [], lambda t, u: t), component("B", 1, [(0, 0)], lambda t, u: 2 * u)]
    return m, plan, buf, calls
