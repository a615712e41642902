"""Run an experiment's FMUs in other hosts: libcosim, a container FMU, a C program.

* :func:`run_libcosim` runs any :class:`cosim.experiments.Experiment` in
  libcosimpy, the C++ master of the Open Simulation Platform (fixed step, all
  slaves stepped in parallel from the previous step's outputs: Jacobi).
* :func:`build_container` packs the experiment into one container FMU with
  fmu-manipulation-toolbox (its C code runs the exchange; ``gauss-seidel`` uses
  its sequential mode in the experiment's order, ``jacobi`` its parallel
  mode); :func:`run_container` runs it with fmpy.
* :func:`host_env` gives the environment a C host needs to load these FMUs.
* :func:`max_abs_diff` compares two results signal by signal.

Every runner returns a :class:`cosim.result.Result` whose row k is the state
after k communication steps (row 0: after initialisation), like
:class:`cosim.master.Master`, so results compare row by row.
"""

from __future__ import annotations

import math
import os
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

from cosim.build import DEFAULT_OUT, ensure_built
from cosim.experiments import Experiment, get_experiment
from cosim.master import ALGORITHMS, ConfigurationError, _convert
from cosim.result import Result

__all__ = ["System", "load_system", "HostError", "run_libcosim", "build_container", "run_container",
           "host_env", "host_env_lines", "max_abs_diff"]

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

    Raises :class:`cosim.master.ConfigurationError` for unknown names or bad values.
    """
    exp = get_experiment(experiment) if isinstance(experiment, str) else experiment
    exp = exp.with_parameters(dict(overrides or {}))
    if stop_time is not None:
        exp = replace(exp, stop_time=float(stop_time))
    n = round(exp.stop_time / exp.step)
    if n < 1 or abs(n * exp.step - exp.stop_time) > 1e-9 * max(1.0, exp.stop_time):
        raise ConfigurationError(f"step {exp.step!r} s does not divide the stop time {exp.stop_time!r} s "
                                 "into whole steps")
    built = ensure_built(sorted(set(exp.fmus.values())), fmu_dir)
    paths = {c: Path(built[f]) for c, f in exp.fmus.items()}
    models = {c: read_model_description(str(p)) for c, p in paths.items()}
    tables = {c: {v.name: v for v in md.modelVariables} for c, md in models.items()}

    def lookup(qname, causalities):
        comp, dot, var = qname.partition(".")
        if not dot or comp not in tables:
            raise ConfigurationError(f"{qname!r}: unknown component; components are {', '.join(tables)}")
        sv = tables[comp].get(var)
        if sv is None or sv.causality not in causalities:
            valid = sorted(n for n, v in tables[comp].items() if v.causality in causalities)
            raise ConfigurationError(f"{comp} has no {' or '.join(causalities)} {var!r}: valid names are "
                                     f"{', '.join(valid)}")
        return comp, sv

    parameters = []
    for qname, value in exp.parameters.items():
        comp, sv = lookup(qname, ("parameter", "input"))
        parameters.append((comp, sv, _convert(qname, sv, value)))
    connections = []
    for src, dst in exp.connections:
        s, d = lookup(src, ("output",)), lookup(dst, ("input",))
        if s[1].type != "Real" or d[1].type != "Real":
            raise ConfigurationError(f"{src} -> {dst}: only Real connections are supported")
        connections.append((s, d))
    outputs = [f"{c}.{v.name}" for c, md in models.items() for v in md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    return System(exp, paths, models, parameters, connections, outputs)


def _step_ns(step: float) -> int:
    """The step [s] as whole nanoseconds; ConfigurationError if it is none."""
    h = round(step * NS)
    if h < 1 or abs(h / NS - step) > 1e-12 * step:
        raise ConfigurationError(f"step {step!r} s is not a whole number of nanoseconds (libcosim's time unit)")
    return h


# --- libcosim ------------------------------------------------------------------------
def _libcosim():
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
    _, _, Observer, VarType = _libcosim()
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
    Execution, LocalSlave, _, _ = _libcosim()
    h_ns = _step_ns(exp.step)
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
def _start_text(value) -> str:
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
            node.add_start_value(f"{comp}.fmu", sv.name, _start_text(value))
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
        shutil.move(str(stage / path.name), path)
    return path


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

    Returns
    -------
    dict
        ``LD_PRELOAD`` (the libpython shared library of this interpreter),
        ``PYTHONHOME`` (its prefix) and ``PYTHONPATH`` (the site-packages of the
        current environment, for what an FMU imports beyond its resources).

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
    paths = sysconfig.get_paths()
    site = []
    for key in ("purelib", "platlib"):
        if paths[key] not in site:
            site.append(paths[key])
    return {"LD_PRELOAD": str(lib), "PYTHONHOME": sys.base_prefix, "PYTHONPATH": os.pathsep.join(site)}


def host_env_lines() -> list[str]:
    """``export NAME='value'`` lines (POSIX shell) of :func:`host_env`."""
    return [f"export {k}='{v}'" for k, v in host_env().items()]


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
