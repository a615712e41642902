"""The system a host other than our master is given: an experiment resolved against its built FMUs.

:func:`load_system` checks the experiment's names and values against the FMUs' model
descriptions (as our master does) and gives a :class:`System`: the FMU files, their
parameters converted to each variable's type, the Real connections and outputs.
libcosim (:mod:`cosim.hosts.libcosim`), the container FMU (:mod:`cosim.hosts.container`)
and SSP export (:mod:`cosim.hosts.ssp`) run or write that; :class:`HostError` is how any of
them says that a host failed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

from fmpy import read_model_description

from cosim.archives import check_archive
from cosim.fmus.build import resolve_fmus
from cosim.fmus.sources import DEFAULT_OUT
from cosim.errors import ConfigurationError
from cosim.master.fmi3 import is_fmi3, loop_variables, refusal
from cosim.master.variables import _convert, no_such_variable
from cosim.systems.experiments import Experiment, get_experiment

__all__ = ["HostError", "System", "load_system", "value_text"]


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
    #: component -> its variables by name, as the loop types them (an FMI 3.0 Float64 is a Real)
    variables: dict

    @property
    def n_steps(self) -> int:
        """Communication steps from 0 to the stop time."""
        return round(self.experiment.stop_time / self.experiment.step)

    def variable(self, component: str, name: str):
        return self.variables[component][name]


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
    # an FMI 3.0 FMU's variables by the loop's types (cosim.master.fmi3): Float64 a Real, Int32 an Integer
    tables = {c: loop_variables(md) if is_fmi3(md) else {v.name: v for v in md.modelVariables}
              for c, md in models.items()}

    def lookup(qname, causalities):
        comp, dot, var = qname.partition(".")
        if not dot or comp not in tables:
            raise ConfigurationError(f"{qname!r}: unknown component; components are {', '.join(tables)}")
        sv = tables[comp].get(var)
        if sv is not None and refusal(qname, sv) is not None:
            raise ConfigurationError(refusal(qname, sv))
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
    outputs = [f"{c}.{v.name}" for c, table in tables.items() for v in table.values()
               if v.causality == "output" and v.type == "Real"]
    return System(exp, paths, models, parameters, connections, outputs, tables)


def fmi2_only(system: System, host: str, why: str | None = None) -> None:
    """ConfigurationError naming the first FMI 3.0 component of ``system``: ``host`` runs FMI 2.0 FMUs
    (``why``: the message's reason and remedy instead of the general one)."""
    for comp, md in system.models.items():
        if is_fmi3(md):
            raise ConfigurationError(f"{comp}: an FMI 3.0 FMU ({system.paths[comp]}): " + (
                why or f"{host} runs the FMI 2.0 FMUs of a system here; cosim run runs FMI 3.0 FMUs in our master"))


def value_text(value) -> str:
    """A parameter value as FMI and SSP files write it: true/false, repr of a float."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)
