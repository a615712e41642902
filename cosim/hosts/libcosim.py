"""Run an experiment's FMUs in other hosts: libcosim, a container FMU, a C program.

* :func:`run_libcosim` runs any :class:`cosim.systems.experiments.Experiment` in
  libcosimpy, the C++ master of the Open Simulation Platform (fixed step, all
  slaves stepped in parallel from the previous step's outputs: Jacobi).
* :func:`build_container` packs the experiment into one container FMU with
  fmu-manipulation-toolbox (its C code runs the exchange; ``gauss-seidel`` uses
  its sequential mode in the experiment's order, ``jacobi`` its parallel
  mode); :func:`run_container` runs it with fmpy.
* :func:`host_env` gives the environment a C host needs to load these FMUs;
  :func:`make_standalone` makes a copy of an FMU that needs none.
* :func:`max_abs_diff` compares two results signal by signal.

Every runner returns a :class:`cosim.master.result.Result` whose row k is the state
after k communication steps (row 0: after initialisation), like
:class:`cosim.master.loop.Master`, so results compare row by row.
"""

from __future__ import annotations

import math
import os
import shlex
import shutil
import sys
import sysconfig
import tempfile
import time as _time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from fmpy import read_model_description

from cosim.fmus.build import resolve_fmus
from cosim.fmus.sources import DEFAULT_OUT
from cosim.systems.experiments import Experiment, get_experiment
from cosim.archives import check_archive
from cosim.master.loop import ALGORITHMS, ConfigurationError, _convert, no_such_variable
from cosim.master.result import Result

__all__ = ["System", "load_system", "HostError", "run_libcosim", "build_container", "run_container",
           "host_env", "host_env_lines", "make_standalone", "max_abs_diff"]

NS = 1_000_000_000          # libcosim counts time in integer nanoseconds


class HostError(RuntimeError):
    """A host other than our master failed to load or run the FMUs."""


@dataclass
class System:
    """An experiment resolved against its built FMUs.

    Attributes
    ----------
    experiment : Experiment
        With overrides and stop time applied.
    paths : dict
        Component name -> FMU file.
    models : dict
        Component name -> fmpy ``ModelDescription``.
    parameters : list of (component, ScalarVariable, value)
        Values converted to the variable's type.
    connections : list of ((component, ScalarVariable), (component, ScalarVariable))
        Output -> input, Real only.
    outputs : list of str
        ``Component.variable`` of every Real output, components in the order of ``fmus``.
    """

    experiment: Experiment
    paths: dict
    models: dict
    parameters: list
    connections: list
    outputs: list

    @property
    def n_steps(self) -> int:
        """Communication steps from 0 to the stop time."""
        return round(self.experiment.stop_time / self.experiment.step)

    def variable(self, component: str, name: str):
        return {v.name: v for v in self.models[component].modelVariables}[name]


def load_system(experiment: Experiment | str, overrides: Mapping[str, Any] | None = None, *,
                stop_time: float | None = None, fmu_dir: Path | str = DEFAULT_OUT) -> System:
    """Resolve an experiment (by name or object) against its FMUs, building missing ones.

    Raises :class:`cosim.master.loop.ConfigurationError` for unknown names or bad values.
    """
    exp = get_experiment(experiment) if isinstance(experiment, (str, os.PathLike)) else experiment
    exp = exp.with_parameters(dict(overrides or {}))
    if stop_time is not None:
        exp = replace(exp, stop_time=float(stop_time))
    n = round(exp.stop_time / exp.step)
    if n < 1 or abs(n * exp.step - exp.stop_time) > 1e-9 * max(1.0, exp.stop_time):
        raise ConfigurationError(f"step {exp.step!r} s does not divide the stop time {exp.stop_time!r} s "
                                 "into whole steps")
    built = resolve_fmus(sorted(set(exp.fmus.values())), fmu_dir)
    paths = {c: Path(built[f]) for c, f in exp.fmus.items()}
    for c, p in paths.items():             # before any host extracts them (libcosim writes '../' entries out)
        check_archive(p, kind="FMU", label=f"{c}: ")
    models = {c: read_model_description(str(p)) for c, p in paths.items()}
    tables = {c: {v.name: v for v in md.modelVariables} for c, md in models.items()}

    def lookup(qname, causalities):
        comp, dot, var = qname.partition(".")
        if not dot or comp not in tables:
            raise ConfigurationError(f"{qname!r}: unknown component; components are {', '.join(tables)}")
        sv = tables[comp].get(var)
        if sv is None or sv.causality not in causalities:
            valid = sorted(n for n, v in tables[comp].items() if v.causality in causalities)
            raise ConfigurationError(no_such_variable(comp, " or ".join(causalities), var, valid,
                                                      models[comp].modelName, paths[comp]))
        return comp, sv

    parameters = []
    for qname, value in exp.parameters.items():
        comp, sv = lookup(qname, ("parameter", "input"))
        parameters.append((comp, sv, _convert(qname, sv, value, models[comp].modelName)))
    connections = []
    for src, dst, *transform in exp.connections:
        if transform:
            raise ConfigurationError(f"{src} -> {dst} carries a transform ({transform[0]}), which libcosim, the "
                                     "container FMU and export-ssp do not apply: run it in our master (cosim run)")
        s, d = lookup(src, ("output",)), lookup(dst, ("input",))
        if s[1].type != "Real" or d[1].type != "Real":
            raise ConfigurationError(f"{src} -> {dst}: only Real connections are supported")
        connections.append((s, d))
    outputs = [f"{c}.{v.name}" for c, md in models.items() for v in md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    return System(exp, paths, models, parameters, connections, outputs)


def step_ns(step: float) -> int:
    """The step [s] as whole nanoseconds; ConfigurationError if it is none."""
    h = round(step * NS)
    if h < 1 or abs(h / NS - step) > 1e-12 * step:
        raise ConfigurationError(f"step {step!r} s is not a whole number of nanoseconds (libcosim's time unit)")
    return h


# --- libcosim ------------------------------------------------------------------------
def libcosim_classes():
    """libcosimpy's execution, local slave, observer and variable type classes; HostError without the extra."""
    try:
        from libcosimpy import CosimExecution, CosimLogging, CosimObserver, CosimSlave
        from libcosimpy.CosimEnums import CosimVariableType
    except ImportError as exc:                      # pragma: no cover - depends on the extra
        raise HostError("libcosimpy is not installed: pip install 'sliding-mode-neuro-fmi[interop]'") from exc
    CosimLogging.log_output_level(CosimLogging.CosimLogLevel.WARNING)
    return CosimExecution.CosimExecution, CosimSlave.CosimLocalSlave, CosimObserver.CosimObserver, \
        CosimVariableType


def _last_error() -> str:
    try:
        from libcosimpy._internal import get_last_error_message
        return get_last_error_message()
    except Exception:                               # pragma: no cover
        return "(no message)"


def record_libcosim(execution, slaves: Mapping[str, int], names: Sequence[str], n_steps: int, h_ns: int,
                    start_time: float = 0.0) -> Result:
    """Run a prepared libcosim execution for ``n_steps`` steps and record ``names``.

    Parameters
    ----------
    execution : libcosimpy CosimExecution
        Slaves added, values and connections set, not yet run.
    slaves : mapping
        Component name -> slave index.
    names : sequence of str
        ``Component.variable`` Real variables to record.
    n_steps, h_ns : int
        Steps and step [ns].
    start_time : float
        Start time [s] of the execution.
    """
    _, _, Observer, VarType = libcosim_classes()
    observer = Observer.create_time_series(buffer_size=n_steps + 2)
    execution.add_observer(observer)
    refs = []
    for qname in names:
        comp, _, var = qname.partition(".")
        index = slaves[comp]
        table = {v.name.decode(): v for v in execution.slave_variables(index)}
        if var not in table:
            raise ConfigurationError(f"{qname}: libcosim sees no such variable")
        refs.append((index, table[var].reference))
        if not observer.start_time_series(index, table[var].reference, VarType.REAL):
            raise HostError(f"libcosim: cannot observe {qname}: {_last_error()}")
    wall0 = _time.perf_counter()
    t_end = round(start_time * NS) + n_steps * h_ns
    if not execution.simulate_until(t_end):
        raise HostError(f"libcosim run failed at t = {execution.status().current_time / NS:.6g} s: "
                        f"{_last_error()}")
    wall = _time.perf_counter() - wall0
    if execution.status().current_time != t_end:
        raise HostError(f"libcosim stopped at {execution.status().current_time} ns, not at {t_end} ns")
    data = np.empty((n_steps + 1, len(names)))
    times = None
    for j, (index, ref) in enumerate(refs):
        # libcosimpy trims its sample arrays by counting step numbers equal to 0, which also drops the
        # real sample of step 0: read step 0 alone (two asked, one kept) and steps 1..n after it
        t0, s0, v0 = observer.time_series_real_samples(index, ref, from_step=0, sample_count=2)
        t1, s1, v1 = observer.time_series_real_samples(index, ref, from_step=1, sample_count=n_steps)
        steps = list(s0[:1]) + list(s1)
        if steps != list(range(n_steps + 1)):
            raise HostError(f"libcosim recorded steps {steps[:3]}...{steps[-2:]} of {names[j]}, "
                            f"expected 0..{n_steps}")
        data[:, j] = list(v0[:1]) + list(v1)
        if times is None:
            times = np.array(list(t0[:1]) + list(t1), dtype=np.int64)
    if times is None:
        times = round(start_time * NS) + np.arange(n_steps + 1, dtype=np.int64) * h_ns
    return Result(times / NS, list(names), data, status="ok", wall_time=wall)


def run_libcosim(experiment: Experiment | str, overrides: Mapping[str, Any] | None = None, *,
                 stop_time: float | None = None, fmu_dir: Path | str = DEFAULT_OUT,
                 record: Sequence[str] | None = None) -> Result:
    """Run an experiment in libcosim with the same FMUs, parameters and connections.

    libcosim's fixed-step algorithm is Jacobi whatever ``experiment.algorithm``
    says: compare it with our master's ``algorithm="jacobi"``. It calls the
    FMUs from its worker threads (each call takes the GIL through pythonfmu's
    PyGILState_Ensure), so the slaves run one at a time, not in parallel.

    Parameters
    ----------
    experiment : Experiment or str
    overrides : mapping, optional
        ``{"BeltDrive.m_load": 10.0}``, as ``--set``.
    stop_time : float, optional
        Stop time [s] (default the experiment's).
    fmu_dir : path
        Folder of the built FMUs (missing ones are built).
    record : sequence of str, optional
        Variables to record (default every Real output).

    Returns
    -------
    Result
        Row k is the state after k steps; times from libcosim's nanosecond clock [s].
    """
    system = load_system(experiment, overrides, stop_time=stop_time, fmu_dir=fmu_dir)
    exp = system.experiment
    Execution, LocalSlave, _, _ = libcosim_classes()
    h_ns = step_ns(exp.step)
    execution = Execution.from_step_size(h_ns)
    slaves, keep = {}, []
    for comp, path in system.paths.items():
        slave = LocalSlave(fmu_path=str(path), instance_name=comp)
        keep.append(slave)
        index = execution.add_local_slave(slave)
        if index < 0:
            raise HostError(f"libcosim cannot load {comp} from {path}: {_last_error()}")
        slaves[comp] = index
    setters = {"Real": execution.real_initial_value, "Integer": execution.integer_initial_value,
               "Boolean": execution.boolean_initial_value, "String": execution.string_initial_value}
    for comp, sv, value in system.parameters:
        if not setters[sv.type](slaves[comp], sv.valueReference, value):
            raise HostError(f"libcosim refused {comp}.{sv.name} = {value!r}: {_last_error()}")
    for (sc, sv), (dc, dv) in system.connections:
        status = execution.connect_real_variables(slaves[sc], sv.valueReference, slaves[dc], dv.valueReference)
        if status != 0:
            raise HostError(f"libcosim cannot connect {sc}.{sv.name} -> {dc}.{dv.name}: {_last_error()}")
    return record_libcosim(execution, slaves, list(record or system.outputs), system.n_steps, h_ns)


# --- container FMU ---------------------------------------------------------------------
def value_text(value) -> str:
    """A parameter value as FMI and SSP files write it: true/false, repr of a float."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def build_container(experiment: Experiment | str, path: Path | str, overrides: Mapping[str, Any] | None = None,
                    *, algorithm: str | None = None, fmu_dir: Path | str = DEFAULT_OUT) -> Path:
    """Pack an experiment's FMUs, connections and parameters into one container FMU.

    Parameters
    ----------
    experiment : Experiment or str
    path : path
        The container FMU to write (``NAME.fmu``; NAME becomes its model identifier).
    overrides : mapping, optional
        Parameter values written as start values of the embedded FMUs.
    algorithm : {"gauss-seidel", "jacobi"}, optional
        Default the experiment's. Gauss-Seidel steps the embedded FMUs one after
        the other in ``experiment.order`` (the toolbox's sequential mode), Jacobi
        all from the previous step's outputs.
    fmu_dir : path
        Folder of the built FMUs.

    Returns
    -------
    Path
        The container. Its outputs are every Real output, named ``Component.variable``;
        its internal step is the experiment's step.
    """
    try:
        from fmu_manipulation_toolbox.assembly import AssemblyNode
    except ImportError as exc:                      # pragma: no cover - depends on the extra
        raise HostError("fmu-manipulation-toolbox is not installed: "
                        "pip install 'sliding-mode-neuro-fmi[interop]'") from exc
    system = load_system(experiment, overrides, fmu_dir=fmu_dir)
    exp = system.experiment
    algorithm = algorithm or exp.algorithm
    if algorithm not in ALGORITHMS:
        raise ConfigurationError(f"algorithm {algorithm!r} is unknown: use one of {', '.join(ALGORITHMS)}")
    path = Path(path)
    if path.suffix != ".fmu" or not path.stem.isidentifier():
        raise ConfigurationError(f"{str(path)!r}: the container must be NAME.fmu with NAME a C identifier")
    with tempfile.TemporaryDirectory(prefix="cosim_container_") as tmp:
        stage = Path(tmp)
        for comp, fmu in system.paths.items():
            shutil.copy2(fmu, stage / f"{comp}.fmu")
        node = AssemblyNode(path.name, step_size=exp.step, sequential=(algorithm == "gauss-seidel"),
                            auto_link=False, auto_input=False, auto_output=False, auto_parameter=False)
        for comp in exp.order if algorithm == "gauss-seidel" else system.paths:
            node.add_fmu(f"{comp}.fmu")
        for (sc, sv), (dc, dv) in system.connections:
            node.add_link(f"{sc}.fmu", sv.name, f"{dc}.fmu", dv.name)
        for comp, sv, value in system.parameters:
            node.add_start_value(f"{comp}.fmu", sv.name, value_text(value))
        for qname in system.outputs:
            comp, _, var = qname.partition(".")
            node.add_output(f"{comp}.fmu", var, qname)
        import logging
        toolbox_log = logging.getLogger("fmu_manipulation_toolbox")
        level = toolbox_log.level
        toolbox_log.setLevel(logging.ERROR)           # its warnings restate the chosen order
        try:
            node.make_fmu(stage)
        except Exception as exc:
            raise HostError(f"fmucontainer failed: {exc}") from exc
        finally:
            toolbox_log.setLevel(level)
        path.parent.mkdir(parents=True, exist_ok=True)
        _fix_initial_unknowns(stage / path.name, path)
    return path


def _fix_initial_unknowns(src: Path, dest: Path) -> None:
    """Copy a container FMU, dropping InitialUnknowns entries of ``initial="exact"`` variables.

    fmucontainer 2.0 lists its outputs there although it declares them exact,
    which FMI 2.0 forbids (``fmpy validate`` reports it).
    """
    import zipfile
    from xml.etree import ElementTree as ET

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                variables = root.findall("ModelVariables/ScalarVariable")
                unknowns = root.find("ModelStructure/InitialUnknowns")
                if unknowns is not None:
                    for u in list(unknowns):
                        if variables[int(u.get("index")) - 1].get("initial") == "exact":
                            unknowns.remove(u)
                    if not len(unknowns):
                        root.find("ModelStructure").remove(unknowns)
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            zout.writestr(item, data)


def run_container(path: Path | str, stop_time: float, step: float, *, start_time: float = 0.0,
                  record: Sequence[str] | None = None) -> Result:
    """Run a container FMU (or any co-simulation FMU) with fmpy at communication step ``step``.

    ``output_interval`` is the step: without it fmpy coarsens the step to at
    most about 1000 output points.

    Parameters
    ----------
    path : path
    stop_time, step, start_time : float
        [s].
    record : sequence of str, optional
        Outputs to record (default every Real output).
    """
    import fmpy

    check_archive(path, kind="FMU")
    md = read_model_description(str(path))
    names = list(record or [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"])
    messages = []

    def logger(component, instance, status, category, message):
        messages.append(message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message))

    wall0 = _time.perf_counter()
    try:
        res = fmpy.simulate_fmu(str(path), start_time=start_time, stop_time=stop_time, output_interval=step,
                                output=names, logger=logger)
    except Exception as exc:
        raise HostError(f"{Path(path).name}: {exc}; log: {'; '.join(messages[-5:])}") from exc
    wall = _time.perf_counter() - wall0
    n = round((stop_time - start_time) / step)
    if len(res) != n + 1:
        raise HostError(f"{Path(path).name}: fmpy returned {len(res)} rows, expected {n + 1}")
    data = np.column_stack([res[name] for name in names]) if names else np.zeros((len(res), 0))
    return Result(res["time"], names, data, status="ok", wall_time=wall)


# --- C hosts -----------------------------------------------------------------------------
def host_env() -> dict[str, str]:
    """What a C host needs so that these FMUs find this Python.

    The FMUs carry all their Python code and import only the standard library, so a C
    host needs the interpreter alone.

    Returns
    -------
    dict
        ``LD_PRELOAD`` (the libpython shared library of this interpreter) and
        ``PYTHONHOME`` (its prefix, where the standard library is).

    Raises
    ------
    HostError
        If this Python has no shared libpython (built without --enable-shared).
    """
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    names = [sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")]
    names = [n for n in names if n and (n.endswith(".so") or ".so." in n)]
    multiarch = sysconfig.get_config_var("MULTIARCH")
    dirs = [Path(libdir)] + ([Path(libdir) / multiarch] if multiarch else [])
    candidates = [d / n for n in names for d in dirs]
    lib = next((p for p in candidates if p.is_file()), None)
    if lib is None or not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        raise HostError(f"this Python ({sys.executable}) has no shared libpython (looked for "
                        f"{', '.join(str(c) for c in candidates) or 'nothing'}): a C host cannot load its FMUs")
    return {"LD_PRELOAD": str(lib), "PYTHONHOME": sys.base_prefix}


def host_env_lines() -> list[str]:
    """``export NAME=value`` lines (POSIX shell, values quoted for it) of :func:`host_env`."""
    return [f"export {k}={shlex.quote(v)}" for k, v in host_env().items()]


# --- FMUs that start in a C host with no environment ----------------------------------
_SHIM = r"""
/* Loader in front of pythonfmu's export library (generated by cosim.hosts.libcosim.make_standalone).
 * With no Python in the process (a C host), it sets PYTHONHOME (unless set) and loads the libpython
 * the FMU was built with, RTLD_GLOBAL, so that the export library beside it finds Python's symbols;
 * in a Python host it only forwards. Every fmi2 function is forwarded to the export library. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *LIBPYTHON = "@LIBPYTHON@", *SONAME = "@SONAME@", *PYHOME = "@PYTHONHOME@",
                  *REAL = "@REAL@";
static void *real = NULL;

static int load(void)
{
    char path[4096];
    Dl_info self;
    if (real) return 1;
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        if (!getenv("PYTHONHOME")) setenv("PYTHONHOME", PYHOME, 0);
        if (!dlopen(LIBPYTHON, RTLD_NOW | RTLD_GLOBAL) && !dlopen(SONAME, RTLD_NOW | RTLD_GLOBAL)) {
            fprintf(stderr, "FMU loader: cannot load %s: %s\n", LIBPYTHON, dlerror());
            return 0;
        }
    }
    if (!dladdr((void *)&load, &self) || strlen(self.dli_fname) + strlen(REAL) + 2 > sizeof path) return 0;
    strcpy(path, self.dli_fname);
    char *slash = strrchr(path, '/');
    strcpy(slash ? slash + 1 : path, REAL);
    real = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!real) fprintf(stderr, "FMU loader: cannot load %s: %s\n", path, dlerror());
    return real != NULL;
}

static void *fn(const char *name) { return load() ? dlsym(real, name) : NULL; }

#define FWD(ret, fail, name, params, args) \
    ret name params { static ret (*f) params = NULL; if (!f) f = (ret (*) params)fn(#name); \
                      return f ? f args : fail; }
typedef void *C;
typedef const unsigned int *VR;
FWD(const char *, "default", fmi2GetTypesPlatform, (void), ())
FWD(const char *, "2.0", fmi2GetVersion, (void), ())
FWD(int, 3, fmi2SetDebugLogging, (C c, int on, size_t n, const char *const cat[]), (c, on, n, cat))
FWD(C, NULL, fmi2Instantiate, (const char *a, int t, const char *g, const char *r, const void *cb, int v, int l),
    (a, t, g, r, cb, v, l))
void fmi2FreeInstance(C c) { static void (*f)(C) = NULL; if (!f) f = (void (*)(C))fn("fmi2FreeInstance"); if (f) f(c); }
FWD(int, 3, fmi2SetupExperiment, (C c, int a, double tol, double t0, int b, double t1), (c, a, tol, t0, b, t1))
FWD(int, 3, fmi2EnterInitializationMode, (C c), (c))
FWD(int, 3, fmi2ExitInitializationMode, (C c), (c))
FWD(int, 3, fmi2Terminate, (C c), (c))
FWD(int, 3, fmi2Reset, (C c), (c))
FWD(int, 3, fmi2GetReal, (C c, VR vr, size_t n, double v[]), (c, vr, n, v))
FWD(int, 3, fmi2GetInteger, (C c, VR vr, size_t n, int v[]), (c, vr, n, v))
FWD(int, 3, fmi2GetBoolean, (C c, VR vr, size_t n, int v[]), (c, vr, n, v))
FWD(int, 3, fmi2GetString, (C c, VR vr, size_t n, const char *v[]), (c, vr, n, v))
FWD(int, 3, fmi2SetReal, (C c, VR vr, size_t n, const double v[]), (c, vr, n, v))
FWD(int, 3, fmi2SetInteger, (C c, VR vr, size_t n, const int v[]), (c, vr, n, v))
FWD(int, 3, fmi2SetBoolean, (C c, VR vr, size_t n, const int v[]), (c, vr, n, v))
FWD(int, 3, fmi2SetString, (C c, VR vr, size_t n, const char *const v[]), (c, vr, n, v))
FWD(int, 3, fmi2GetFMUstate, (C c, void **s), (c, s))
FWD(int, 3, fmi2SetFMUstate, (C c, void *s), (c, s))
FWD(int, 3, fmi2FreeFMUstate, (C c, void **s), (c, s))
FWD(int, 3, fmi2SerializedFMUstateSize, (C c, void *s, size_t *n), (c, s, n))
FWD(int, 3, fmi2SerializeFMUstate, (C c, void *s, char b[], size_t n), (c, s, b, n))
FWD(int, 3, fmi2DeSerializeFMUstate, (C c, const char b[], size_t n, void **s), (c, b, n, s))
FWD(int, 3, fmi2GetDirectionalDerivative, (C c, VR u, size_t nu, VR z, size_t nz, const double dz[], double du[]),
    (c, u, nu, z, nz, dz, du))
FWD(int, 3, fmi2SetRealInputDerivatives, (C c, VR vr, size_t n, const int o[], const double v[]), (c, vr, n, o, v))
FWD(int, 3, fmi2GetRealOutputDerivatives, (C c, VR vr, size_t n, const int o[], double v[]), (c, vr, n, o, v))
FWD(int, 3, fmi2DoStep, (C c, double t, double h, int p), (c, t, h, p))
FWD(int, 3, fmi2CancelStep, (C c), (c))
FWD(int, 3, fmi2GetStatus, (C c, int k, int *v), (c, k, v))
FWD(int, 3, fmi2GetRealStatus, (C c, int k, double *v), (c, k, v))
FWD(int, 3, fmi2GetIntegerStatus, (C c, int k, int *v), (c, k, v))
FWD(int, 3, fmi2GetBooleanStatus, (C c, int k, int *v), (c, k, v))
FWD(int, 3, fmi2GetStringStatus, (C c, int k, const char **v), (c, k, v))
"""


def make_standalone(fmu: Path | str, out: Path | str, *, cc: str | None = None) -> Path:
    """A copy of an FMU that starts in a C host with no LD_PRELOAD, PYTHONHOME or PYTHONPATH.

    Its ``binaries/linux64/ID.so`` becomes a small loader (compiled here with
    ``cc``, default gcc) and pythonfmu's export library moves beside it as
    ``ID_pythonfmu.so``. In a process without Python the loader sets PYTHONHOME
    to this interpreter's prefix (unless set) and loads this interpreter's
    libpython globally; in a Python host it only forwards. The FMU is tied to
    this Python installation (as any pythonfmu FMU is to a Python of its version);
    the Windows binary is left as it is.

    Parameters
    ----------
    fmu, out : path
        The FMU and the copy to write.
    cc : str, optional
        C compiler (default ``gcc`` or ``cc`` on PATH).

    Returns
    -------
    Path
    """
    import subprocess
    import zipfile

    cc = cc or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise HostError("make_standalone needs a C compiler (gcc or cc on PATH)")
    env = host_env()
    check_archive(fmu, kind="FMU")
    identifier = read_model_description(str(fmu)).coSimulation.modelIdentifier
    binary = f"binaries/linux64/{identifier}.so"
    real = f"{identifier}_pythonfmu.so"
    source = (_SHIM.replace("@LIBPYTHON@", env["LD_PRELOAD"]).replace("@SONAME@", Path(env["LD_PRELOAD"]).name)
              .replace("@PYTHONHOME@", env["PYTHONHOME"]).replace("@REAL@", real))
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="cosim_standalone_") as tmp:
        c_file, so_file = Path(tmp) / "loader.c", Path(tmp) / "loader.so"
        c_file.write_text(source)
        done = subprocess.run([cc, "-shared", "-fPIC", "-O2", "-Wall", "-o", str(so_file), str(c_file), "-ldl"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise HostError(f"compiling the FMU loader failed: {done.stderr.strip()}")
        out.parent.mkdir(parents=True, exist_ok=True)
        part = out.with_name(out.name + ".part")
        with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as zout:
            if binary not in zin.namelist():
                raise HostError(f"{fmu} has no {binary}")
            for item in zin.infolist():
                data = zin.read(item.filename)
                if item.filename == binary:
                    zout.writestr(f"binaries/linux64/{real}", data)
                    data = so_file.read_bytes()
                zout.writestr(item, data)
        part.replace(out)
    return out


# --- comparing -------------------------------------------------------------------------
def max_abs_diff(a: Result, b: Result, names: Sequence[str] | None = None) -> dict[str, float]:
    """Largest ``|a - b|`` per signal over all rows.

    Raises ValueError if the two results have different rows or times (more than
    1e-9 s apart) or lack a name.
    """
    if len(a) != len(b):
        raise ValueError(f"results have {len(a)} and {len(b)} rows")
    if len(a) and np.max(np.abs(a.time - b.time)) > 1e-9:
        raise ValueError("results have different times")
    names = list(names) if names is not None else [n for n in a.names if n in b]
    out = {}
    for n in names:
        d = np.abs(a[n] - b[n])
        out[n] = float(np.max(d)) if len(d) else 0.0
        if len(d) and not np.all(np.isfinite(d)):
            out[n] = math.inf
    return out


def host_env_command() -> int:
    """``cosim host-env``: print the environment lines for a C host; returns the exit code."""
    for line in host_env_lines():
        print(line)
    return 0
