"""Run an experiment in libcosim, the C++ master of the Open Simulation Platform (libcosimpy).

:func:`run_libcosim` runs any :class:`cosim.systems.experiments.Experiment` there (fixed step,
all slaves stepped from the previous step's outputs: Jacobi); :func:`record_libcosim` runs a
prepared execution and records it. The result is a :class:`cosim.master.result.Result` whose
row k is the state after k communication steps (row 0: after initialisation), like
:class:`cosim.master.loop.Master`'s, so results compare row by row
(:func:`cosim.hosts.compare.max_abs_diff`).
"""

from __future__ import annotations

import time as _time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from cosim.fmus.sources import DEFAULT_OUT
from cosim.hosts.system import HostError, fmi2_only, load_system
from cosim.master.loop import ConfigurationError
from cosim.master.result import Result
from cosim.systems.experiments import Experiment

__all__ = ["run_libcosim", "record_libcosim", "libcosim_classes", "step_ns", "NS"]

NS = 1_000_000_000          # libcosim counts time in integer nanoseconds

#: why libcosim is given no FMI 3.0 FMU, and what runs one instead
FMI3_REFUSAL = ("the libcosim of libcosimpy 0.0.6 loads FMI 1.0 and 2.0 FMUs only (it answers \"Unsupported FMI "
                "version\" and makes no slave, which crashes the process once added): run it in our master "
                "(cosim run), or put the system in a container FMU with an FMI 2.0 interface "
                "(cosim.hosts.container.build_container), which libcosim and fmpy run")


def step_ns(step: float) -> int:
    """The step [s] as whole nanoseconds; ConfigurationError if it is none."""
    h = round(step * NS)
    if h < 1 or abs(h / NS - step) > 1e-12 * step:
        raise ConfigurationError(f"step {step!r} s is not a whole number of nanoseconds (libcosim's time unit)")
    return h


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
    PyGILState_Ensure), so the slaves run one at a time, not in parallel. An
    FMI 3.0 FMU is refused before libcosim sees it (:data:`FMI3_REFUSAL`).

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
    fmi2_only(system, "libcosim", FMI3_REFUSAL)
    exp = system.experiment
    Execution, LocalSlave, _, _ = libcosim_classes()
    h_ns = step_ns(exp.step)
    execution = Execution.from_step_size(h_ns)
    slaves, keep = {}, []
    for comp, path in system.paths.items():
        slave = LocalSlave(fmu_path=str(path), instance_name=comp)
        if not slave.ptr():                       # libcosim made none: adding it would crash the process
            raise HostError(f"libcosim cannot load {comp} from {path}: {_last_error()}")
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
