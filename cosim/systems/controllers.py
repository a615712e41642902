"""Controller swaps: the paper's law and the fixed baselines in an experiment's controller slot.

An experiment names one controller component. :func:`with_controller` puts another FMU of
the same interface in its place (renaming the component and every column that refers to it,
dropping the old controller's parameters except the shared interface ones, :data:`SHARED`:
Ts, limits, speed filter, nominal GB). :func:`apply_controller` does that for a named choice
of :data:`CONTROLLERS` (the table in :mod:`cosim.studies.swaps`), the baselines' gains derived from
the plant knowledge the experiment gives its law (:func:`cosim.systems.tuning.baseline_gains`).
The studies (:mod:`cosim.studies.swaps`) and the figures' subtitles use them.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import replace
from typing import Sequence

from cosim.systems.experiments import Experiment, get_experiment
from cosim.systems.tuning import baseline_gains
from plant_models.belt_drive import BeltDriveParameters

__all__ = ["CONTROLLERS", "CONTROLLER_FMUS", "BASELINE_CHOICES", "SHARED", "RAW", "DEAD_ZONE", "LEAK", "NOMINAL", "nominal_values",
           "with_controller", "apply_controller", "controller_component", "project_fmu"]

CONTROLLER_FMUS = {"siso": ("AdalineSmc", "Pid", "BoundaryLayerSmc"),
                   "mimo": ("MadalineSmc", "PidMimo", "BoundaryLayerSmcMimo")}
#: parameters with the same meaning on every controller of a family: kept across a swap
SHARED = ("Ts", "u_max", "V_min", "V_max", "f_velocity", "GB", "GB_x", "GB_F", "GB_xV2", "GB_FV1")

#: dead zones on s of one sensor resolution of error: D C (one encoder count, 3.8 um)
#: for the belt [m/s2]; D C sigma_x (10 nm) and D sigma_F (0.05 N) for the piezo [m/s2, N/s]
DEAD_ZONE = {"siso": {"dead_zone": 200.0 * 10.0 * BeltDriveParameters().count},
             "mimo": {"dead_zone_x": 400.0 * 1e4 * 10e-9, "dead_zone_F": 400.0 * 0.05}}
LEAK = 10.0   # 1/s: the e-weights forget over 0.1 s = 1/C of the belt

#: the law exactly as printed: every addition of the experiments' defaults switched off
RAW = {"siso": {"adapt_e_weights": True, "f_velocity": 0.0, "leak": 0.0, "leak_bias": 0.0, "dead_zone": 0.0,
                "anti_windup": False, "N_e": 1.0, "N_de": 1.0},
       "mimo": {"adapt_e_weights": True, "f_velocity": 0.0, "leak": 0.0, "leak_bias": 0.0, "dead_zone_x": 0.0,
                "dead_zone_F": 0.0, "anti_windup": False, "N_x": 1.0, "N_dx": 1.0, "N_F": 1.0}}

CONTROLLERS: dict[str, dict[str, tuple[str, dict]]] = {
    "paper": {"siso": ("AdalineSmc", {"adapt_e_weights": True}),
              "mimo": ("MadalineSmc", {"adapt_e_weights": True})},
    "paper-raw": {"siso": ("AdalineSmc", RAW["siso"]), "mimo": ("MadalineSmc", RAW["mimo"])},
    "frozen": {"siso": ("AdalineSmc", {"adapt_e_weights": False}),
               "mimo": ("MadalineSmc", {"adapt_e_weights": False})},
    "pid": {"siso": ("Pid", {}), "mimo": ("PidMimo", {})},
    "bl-smc": {"siso": ("BoundaryLayerSmc", {}), "mimo": ("BoundaryLayerSmcMimo", {})},
    "paper-leak": {"siso": ("AdalineSmc", {**RAW["siso"], "leak": LEAK}),
                   "mimo": ("MadalineSmc", {**RAW["mimo"], "leak": LEAK})},
    "paper-dead-zone": {"siso": ("AdalineSmc", {**RAW["siso"], **DEAD_ZONE["siso"]}),
                        "mimo": ("MadalineSmc", {**RAW["mimo"], **DEAD_ZONE["mimo"]})},
}
BASELINE_CHOICES = ("paper", "paper-raw", "frozen", "pid", "bl-smc")


# --- swapping the controller -------------------------------------------------------------
def _fmu_variables(fmu: str) -> dict[str, str]:
    """Variable name -> causality of a project FMU, from its class's variable table."""
    from cosim.fmus.sources import FMU_SOURCES

    if fmu not in FMU_SOURCES:
        raise KeyError(f"unknown FMU {fmu!r}: known are {', '.join(FMU_SOURCES)}")
    module = importlib.import_module(FMU_SOURCES[fmu].script[:-3].replace("/", "."))
    return {v.name: v.causality for v in getattr(module, fmu).variables}


def project_fmu(fmu: str) -> str | None:
    """The project FMU that a component's FMU is: a project FMU's name as it is, or for an ``.fmu``
    file that this project built (its generationTool says so: an FMU of an SSP archive, say) the
    name of its model; None for any other FMU."""
    from cosim.fmus.build import built_by_us
    from cosim.fmus.sources import FMU_SOURCES

    if fmu in FMU_SOURCES:
        return fmu
    if not fmu.endswith(".fmu") or not built_by_us(fmu):
        return None
    import zipfile
    from xml.etree import ElementTree

    with zipfile.ZipFile(fmu) as z:
        model = ElementTree.fromstring(z.read("modelDescription.xml")).get("modelName")
    return model if model in FMU_SOURCES else None


def controller_component(experiment: Experiment) -> tuple[str, str]:
    """``(component, family)`` of the experiment's controller (a project controller FMU, by name or
    as a file this project built); family is "siso" or "mimo"."""
    found = [(c, fam) for c, f in experiment.fmus.items() for fam, fmus in CONTROLLER_FMUS.items()
             if project_fmu(f) in fmus]
    if len(found) != 1:
        raise ValueError(f"experiment {experiment.name!r} has {len(found)} controller components: "
                         "a controller swap needs exactly one")
    return found[0]


def with_controller(experiment: Experiment, fmu: str, parameters: dict | None = None) -> Experiment:
    """The experiment with its controller replaced by the FMU ``fmu`` (component renamed to ``fmu``).

    A controller that already is that project FMU (an SSP archive's copy of it, say) keeps its
    component name, its FMU file and all its parameters. Otherwise connections (with their
    transforms), order, channels, controls, weights and the step response's sigma are renamed;
    the old controller's parameters are dropped except the :data:`SHARED` ones the new FMU has;
    controls and weights the new FMU lacks are dropped (and so is a step response whose sigma it
    lacks). ``parameters`` (plain names) are then set on the new controller.

    Raises
    ------
    ValueError
        If ``fmu`` is not a controller of the same family (interface).
    """
    old, family = controller_component(experiment)
    if fmu not in CONTROLLER_FMUS[family]:
        raise ValueError(f"{fmu!r} cannot replace {experiment.fmus[old]!r}: the {family.upper()} controllers are "
                         f"{', '.join(CONTROLLER_FMUS[family])}")
    variables = _fmu_variables(fmu)
    outputs = {n for n, c in variables.items() if c == "output"}
    same = fmu == project_fmu(experiment.fmus[old])       # the same FMU: component, file and values kept
    new = old if same else fmu
    if new != old and new in experiment.fmus:
        raise ValueError(f"experiment {experiment.name!r} already has a component named {new!r}")

    def ren(col: str) -> str:
        comp, _, var = col.partition(".")
        return f"{new}.{var}" if comp == old else col

    def has(col: str) -> bool:
        comp, _, var = col.partition(".")
        return comp != old or var in outputs

    if same:
        params = dict(experiment.parameters)
    else:
        params = {}
        for k, v in experiment.parameters.items():
            comp, _, var = k.partition(".")
            if comp != old:
                params[k] = v
            elif var in SHARED and var in variables:
                params[f"{new}.{var}"] = v
    for k, v in (parameters or {}).items():
        if variables.get(k) != "parameter":
            raise ValueError(f"{fmu} has no parameter {k!r}")
        params[f"{new}.{k}"] = v
    for src, dst, *_ in experiment.connections:
        for col, kind in ((src, "output"), (dst, "input")):
            comp, _, var = col.partition(".")
            if comp == old and variables.get(var) != kind:
                raise ValueError(f"{fmu} has no {kind} {var!r} for the connection {src} -> {dst}")
    step = experiment.step_response
    if step is not None:
        step = replace(step, sigma=ren(step.sigma)) if has(step.sigma) else None
    return replace(
        experiment,
        fmus={(new if c == old else c): (fmu if c == old and not same else f) for c, f in experiment.fmus.items()},
        connections=tuple((ren(c[0]), ren(c[1]), *c[2:]) for c in experiment.connections),
        parameters=params,
        order=tuple(new if c == old else c for c in experiment.order),
        channels=tuple(replace(ch, reference=ren(ch.reference), output=ren(ch.output)) for ch in experiment.channels),
        controls=tuple((lab, ren(col)) for lab, col in experiment.controls if has(col)),
        weights=tuple((lab, ren(col)) for lab, col in experiment.weights if has(col)),
        step_response=step,
    )


#: what the law knows of the plant, from which the baselines take their gains (cosim.systems.tuning.baseline_gains)
NOMINAL = ("GB", "GB_x", "GB_F", "C", "Ts")


def nominal_values(experiment: Experiment, component: str, names: Sequence[str] = NOMINAL) -> dict:
    """The values of ``names`` (default :data:`NOMINAL`) the experiment's controller has: its parameters,
    else the FMU's defaults; a name the FMU lacks is left out."""
    from cosim.fmus.sources import FMU_SOURCES

    fmu = project_fmu(experiment.fmus[component])
    module = importlib.import_module(FMU_SOURCES[fmu].script[:-3].replace("/", "."))
    defaults = {v.name: v.start for v in getattr(module, fmu).variables}
    values = {n: experiment.parameters.get(f"{component}.{n}", defaults[n]) for n in names if n in defaults}
    for n, v in values.items():
        try:
            values[n] = float(v)                    # an override may be the text of a number
        except (TypeError, ValueError):
            raise ValueError(f"{component}.{n} = {v!r}: must be a number") from None
    return values


def apply_controller(experiment: Experiment | str, choice: str) -> Experiment:
    """The experiment run by a named controller of :data:`CONTROLLERS` (name gets ``+choice``).

    The baselines' gains come from the plant knowledge the experiment gives its law (GB, C, Ts:
    :func:`cosim.systems.tuning.baseline_gains`), so an experiment on another plant gets baselines tuned
    to it; for the belt and the piezo pair these are the baseline FMUs' defaults.
    """
    exp = get_experiment(experiment) if isinstance(experiment, (str, os.PathLike)) else experiment
    if choice not in CONTROLLERS:
        raise KeyError(f"unknown controller {choice!r}: choices are {', '.join(CONTROLLERS)}")
    old, family = controller_component(exp)
    fmu, params = CONTROLLERS[choice][family]
    derived = baseline_gains(fmu, nominal_values(exp, old)) if fmu != project_fmu(exp.fmus[old]) else {}
    swapped = with_controller(exp, fmu, {**derived, **params})
    return replace(swapped, name=f"{exp.name}+{choice}",
                   description=f"{exp.description} [controller: {choice}, {fmu}]")
