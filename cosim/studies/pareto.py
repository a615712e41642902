"""A fair comparison: each controller's gain scaled over a range, tracking error against control effort.

For every controller of :data:`KNOBS` one knob is scaled geometrically over ``points``
factors from ``1/span`` to ``span`` of its nominal value (:data:`SPANS`), every point is one
co-simulation on the sweep engine (:func:`cosim.sweeps.cluster.run_tasks`, Dask), under each
condition of :data:`CONDITIONS`. Tracking error (e_rms) against effort (u_rms, and u's
total variation u_tv) then shows each controller's trade-off curve, and the points that no
other point beats on both (:func:`non_dominated`) are the front.

=========== ===================================== ==============================================
controller  knob                                  what moves with it
=========== ===================================== ==============================================
paper       eta GB^2/Ts, the law's per-sample     eta (C, D, GB and the rest as the experiment
            loop gain (dimensionless)             has them)
frozen      the same eta as paper                 the law with adapt_e_weights = false: its bias
                                                  path alone, a PID of gain K = eta GB/Ts
pid         omega [rad/s], the triple pole        Kp = 3 omega^2/GB, Ki = omega^3/GB,
            (``triple_pole_pid`` in baselines),   Kd = 3 omega/GB, Tt = sqrt(3)/omega, from the
            nominal 250 rad/s                     experiment's GB
bl-smc      lambda [rad/s], the layer's           C = lambda and phi = k/lambda (the balance
            bandwidth k/phi, nominal 250 rad/s    condition: both poles inside the layer at
                                                  -lambda); the switching gain k stays 30 m/s^2
=========== ===================================== ==============================================

Every row also has ``Kd`` [A s/m], each controller's gain on e_dot (the law's K, the PID's
Kd, the BL-SMC's 2 lambda/GB inside its layer), so points can be compared at equal K.

Conditions: ``nominal``; ``load5``, the plant's load (mass) parameter times 5; ``coarse``,
an encoder resolution ten times coarser. For the belt these are ``BeltDrive.m_load`` x5 and
``BeltDrive.encoder_cpr`` x0.1 (:data:`PLANT_CONDITIONS`); for another plant the caller names
the parameter and its factor (``load=("Carriage.m", 5.0)``, ``encoder=("Carriage.resolution",
10.0)``), and a condition with no such parameter is refused before any run.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Sequence

import numpy as np

from cosim.systems.experiments import Experiment, get_experiment
from cosim.systems.controllers import CONTROLLER_FMUS, apply_controller, controller_component, nominal_values, project_fmu
from cosim.sweeps.cluster import run_tasks
from cosim.sweeps.outputs import write_table
from cosim.sweeps.points import SweepError, check_names
from cosim.sweeps.tasks import Task

__all__ = ["KNOBS", "SPANS", "CONDITIONS", "PLANT_CONDITIONS", "ParetoError", "scales", "knob_point",
           "condition_overrides", "pareto_tasks", "non_dominated", "pareto_study"]

#: knob of each controller: (name in the table, unit)
KNOBS = {"paper": ("eta GB^2/Ts", "1"), "frozen": ("eta GB^2/Ts", "1"),
         "pid": ("omega", "rad/s"), "bl-smc": ("lambda", "rad/s")}
#: the knob runs over factors 1/span .. span of its nominal value
SPANS = {"paper": 10.0, "frozen": 10.0, "pid": 4.0, "bl-smc": 4.0}
CONDITIONS = ("nominal", "load5", "coarse")
#: conditions of the project's plants: condition -> (parameter, factor)
PLANT_CONDITIONS = {"BeltDrive": {"load5": ("m_load", 5.0), "coarse": ("encoder_cpr", 0.1)}}


class ParetoError(ValueError):
    """A pareto study that cannot be made as asked (the message names what and why)."""


def scales(points: int, span: float) -> list[float]:
    """``points`` factors spaced geometrically from ``1/span`` to ``span`` (1 for one point)."""
    if isinstance(points, bool) or int(points) != points or points < 1:
        raise ParetoError(f"--points {points!r}: give a whole number >= 1")
    if points == 1:
        return [1.0]
    return [float(x) for x in np.geomspace(1.0 / span, span, int(points))]


def knob_point(base: Experiment, choice: str, scale: float) -> tuple[Experiment, dict]:
    """The experiment run by ``choice`` with its knob at ``scale`` times the nominal value.

    Returns the experiment and ``{"knob", "knob_value", "scale", "Kd", "parameters"}`` (the
    controller parameters the knob set, by their qualified names).
    """
    if choice not in KNOBS:
        raise ParetoError(f"unknown controller {choice!r} for a pareto study: choose from {', '.join(KNOBS)}")
    plant = nominal_values(base, controller_component(base)[0], ("GB", "Ts"))     # what the law knows of the plant
    GB, Ts = plant["GB"], plant["Ts"]
    exp = apply_controller(base, choice)
    comp, _ = controller_component(exp)
    if choice in ("paper", "frozen"):
        eta = nominal_values(exp, comp, ("eta",))["eta"] * scale
        params, value, Kd = {"eta": eta}, eta * GB ** 2 / Ts, eta * GB / Ts
    elif choice == "pid":
        from controller_fmu.baselines import triple_pole_pid
        from controller_fmu.pid_fmu import OMEGA

        value = OMEGA * scale
        params = triple_pole_pid(GB, value)
        Kd = params["Kd"]
    else:
        from controller_fmu.boundary_layer_smc_fmu import K_SWITCH, LAMBDA

        value = LAMBDA * scale
        params, Kd = {"C": value, "k": K_SWITCH, "phi": K_SWITCH / value}, 2.0 * value / GB
    qualified = {f"{comp}.{k}": float(v) for k, v in params.items()}
    exp = replace(exp, parameters={**exp.parameters, **qualified})
    return exp, {"knob": KNOBS[choice][0], "knob_value": float(value), "scale": float(scale), "Kd": float(Kd),
                 "parameters": qualified}


def _start_value(exp: Experiment, qname: str, fmu_dir=None):
    """The value of a plant parameter in the experiment: its override, else the FMU's start value."""
    from fmpy import read_model_description

    from cosim.fmus.build import resolve_fmus
    from cosim.fmus.sources import DEFAULT_OUT

    if qname in exp.parameters:
        return exp.parameters[qname]
    comp, _, var = qname.partition(".")
    path = resolve_fmus([exp.fmus[comp]], fmu_dir or DEFAULT_OUT)[exp.fmus[comp]]
    for v in read_model_description(str(path)).modelVariables:
        if v.name == var:
            return int(v.start) if v.type == "Integer" else float(v.start)
    raise ParetoError(f"{qname} has no start value")                          # pragma: no cover


def condition_overrides(exp: Experiment, conditions: Sequence[str], *, load: tuple[str, float] | None = None,
                        encoder: tuple[str, float] | None = None, fmu_dir=None) -> dict[str, dict]:
    """``{condition: plant overrides}`` for the experiment, or ParetoError naming what it cannot express.

    ``load`` and ``encoder`` are ``(COMPONENT.NAME, factor)``; without them a project plant of
    :data:`PLANT_CONDITIONS` gives its own. An Integer parameter (counts per revolution) is
    rounded to the nearest whole number >= 1. A parameter that is 0 (an exact sensor) is refused:
    no factor changes it.
    """
    given = {"load5": load, "coarse": encoder}
    known = {}
    for comp, fmu in exp.fmus.items():
        for cond, (name, factor) in PLANT_CONDITIONS.get(project_fmu(fmu) or "", {}).items():
            known.setdefault(cond, (f"{comp}.{name}", factor))
    out = {}
    for cond in conditions:
        if cond not in CONDITIONS:
            raise ParetoError(f"unknown condition {cond!r}: choose from {', '.join(CONDITIONS)}")
        if cond == "nominal":
            out[cond] = {}
            continue
        spec = given[cond] or known.get(cond)
        option = "--load" if cond == "load5" else "--encoder"
        if spec is None:
            what = "load (mass)" if cond == "load5" else "encoder resolution"
            raise ParetoError(f"condition {cond}: experiment {exp.name!r} names no {what} parameter: give "
                              f"{option} COMPONENT.NAME=FACTOR")
        name, factor = spec
        if not (isinstance(factor, (int, float)) and math.isfinite(factor) and factor > 0):
            raise ParetoError(f"{option} {name}={factor!r}: the factor must be a number > 0")
        try:
            check_names(exp, [name], fmu_dir)
        except SweepError as exc:
            raise ParetoError(f"condition {cond} ({option} {name}): {exc}") from None
        value = _start_value(exp, name, fmu_dir)
        if value == 0:
            raise ParetoError(f"condition {cond} ({option} {name}={factor:g}): {name} is 0 in experiment "
                              f"{exp.name!r}, and a factor leaves it 0: set it to a value > 0 in the experiment")
        scaled = max(1, round(value * factor)) if isinstance(value, int) else float(value) * factor
        out[cond] = {name: scaled}
    return out


def _check_siso(exp: Experiment) -> None:
    comp, family = controller_component(exp)
    if family != "siso":
        raise ParetoError(f"experiment {exp.name!r}: its controller {comp} is {family.upper()}; the pareto study "
                          f"scales SISO controllers ({', '.join(CONTROLLER_FMUS['siso'])}) only")
    if not exp.channels or not exp.controls:
        raise ParetoError(f"experiment {exp.name!r} has no channel or no control: the pareto study needs both "
                          "(its error and its effort)")


def pareto_tasks(experiment: str | Experiment, *, controllers: Sequence[str] = tuple(KNOBS), points: int = 5,
                 conditions: Sequence[str] = CONDITIONS, load=None, encoder=None, stop_time: float | None = None,
                 spans: dict | None = None, fmu_dir=None) -> tuple[list[Task], list[dict]]:
    """The study's runs and, per run, its table fields (condition, controller, knob ...)."""
    base = experiment if isinstance(experiment, Experiment) else get_experiment(experiment)
    _check_siso(base)
    spans = {**SPANS, **(spans or {})}
    unknown = [c for c in controllers if c not in KNOBS]
    if unknown:
        raise ParetoError(f"unknown controller {unknown[0]!r} for a pareto study: choose from {', '.join(KNOBS)}")
    cond = condition_overrides(base, conditions, load=load, encoder=encoder, fmu_dir=fmu_dir)
    tasks, fields = [], []
    for c in conditions:
        for choice in controllers:
            for i, s in enumerate(scales(points, spans[choice])):
                exp, info = knob_point(base, choice, s)
                u_col = exp.controls[0][1]
                tasks.append(Task((c, choice, i), exp, dict(cond[c]), stop_time, columns=(u_col,)))
                fields.append({"condition": c, "controller": choice, **info,
                               "u_max": nominal_values(exp, controller_component(exp)[0], ("u_max",)).get("u_max")})
    return tasks, fields


def non_dominated(x: Sequence[float], y: Sequence[float]) -> list[bool]:
    """Which points (x_i, y_i) no other point beats on both (smaller is better; NaN never on the front).

    A point is dominated when another has x <= and y <= its own with one of them smaller.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    front = []
    for i in range(len(x)):
        if not ok[i]:
            front.append(False)
            continue
        beaten = ok & (x <= x[i]) & (y <= y[i]) & ((x < x[i]) | (y < y[i]))
        front.append(not bool(beaten.any()))
    return front


#: the table's metric columns and the experiment's metric they are (c: channel label, u: control label)
METRICS = (("e_rms", "{c}_rms"), ("e_max", "{c}_max"), ("u_rms", "{u}_rms"), ("u_tv", "{u}_tv"))


def _row(task: Task, info: dict, result, c: str, u: str) -> dict:
    row = {k: v for k, v in info.items() if k not in ("parameters", "u_max")}
    for name, metric in METRICS:
        row[name] = result.metrics.get(metric.format(c=c, u=u), math.nan)
    series = result.series or {}
    u_col = task.columns[0]
    if info["u_max"] and u_col in series and len(series[u_col]):
        row["saturated"] = float(np.mean(np.abs(np.asarray(series[u_col], float)) >= info["u_max"] * (1 - 1e-9)))
    else:
        row["saturated"] = math.nan
    row.update(status=result.status, error=result.error or "",
               parameters=json.dumps(info["parameters"], sort_keys=True),
               overrides=json.dumps(task.overrides, sort_keys=True))
    return row


def _mark_fronts(rows: list[dict]) -> None:
    for cond in dict.fromkeys(r["condition"] for r in rows):
        sub = [r for r in rows if r["condition"] == cond]
        good = [r if r["status"] == "ok" else None for r in sub]
        for effort in ("u_rms", "u_tv"):
            marks = non_dominated([r[effort] if r else math.nan for r in good],
                                  [r["e_rms"] if r else math.nan for r in good])
            for r, m in zip(sub, marks):
                r[f"front_{effort}"] = m


def _markdown(rows: list[dict], exp: Experiment, stop_time) -> str:
    from cosim.analysis.figures import readable

    unit = exp.channels[0].unit or "m"
    ke, eu = readable([r["e_rms"] for r in rows if r["status"] == "ok"] or [0.0], unit)
    parts = [f"# {exp.name}: tracking error against control effort", "",
             f"{exp.description}; stop time {stop_time if stop_time is not None else exp.stop_time:g} s. "
             "Each controller's knob scaled geometrically (cosim.studies.pareto); Kd is its gain on e_dot [A s/m]. "
             "front: on the non-dominated front of e_rms against u_rms (r) or u_tv (v).", ""]
    for cond in dict.fromkeys(r["condition"] for r in rows):
        parts += [f"## {cond}", "", f"| controller | knob | value | Kd | e_rms [{eu}] | e_max [{eu}] | u_rms | u_tv "
                  "| saturated | front | status |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---|---|"]
        for r in (r for r in rows if r["condition"] == cond):
            front = ("r" if r.get("front_u_rms") else "") + ("v" if r.get("front_u_tv") else "")
            sat = f"{100 * r['saturated']:.1f} %" if math.isfinite(r["saturated"]) else "—"
            cells = [r["controller"], r["knob"], f"{r['knob_value']:.4g}", f"{r['Kd']:.4g}",
                     *(f"{r[m] * ke:.4g}" if math.isfinite(r[m]) else "—" for m in ("e_rms", "e_max")),
                     *(f"{r[m]:.4g}" if math.isfinite(r[m]) else "—" for m in ("u_rms", "u_tv")), sat, front,
                     r["status"] if r["status"] == "ok" else f"{r['status']}: {r['error']}"]
            parts.append("| " + " | ".join(c.replace("|", "\\|").replace("\n", " ") for c in cells) + " |")
        parts.append("")
    return "\n".join(parts)


def pareto_study(experiment: str | Experiment, out: str | Path, *, controllers: Sequence[str] = tuple(KNOBS),
                 points: int = 5, conditions: Sequence[str] = CONDITIONS, load=None, encoder=None,
                 stop_time: float | None = None, spans: dict | None = None, workers: int = 2,
                 scheduler: str | None = None, fmu_dir=None, progress=True) -> list[dict]:
    """Run the pareto study of an experiment: ``pareto.csv``, ``pareto.md`` and ``pareto-CONDITION.png`` in ``out``.

    Parameters
    ----------
    experiment : str or Experiment
        Built-in name, FILE.toml, FILE.ssp or an Experiment with a SISO project controller.
    out : path
        Output folder.
    controllers : sequence of str
        Of :data:`KNOBS`.
    points : int
        Knob values per controller (geometric, from 1/span to span of the nominal).
    conditions : sequence of str
        Of :data:`CONDITIONS`.
    load, encoder : (str, float), optional
        ``(COMPONENT.NAME, factor)`` of the load5 and coarse conditions (default: the plant's own,
        :data:`PLANT_CONDITIONS`).
    stop_time : float, optional
        [s], default the experiment's.
    spans : dict, optional
        Controller -> span, over :data:`SPANS`.
    workers, scheduler, fmu_dir, progress
        As :func:`cosim.sweeps.cluster.run_tasks`.

    Returns
    -------
    list of dict
        One row per run: condition, controller, knob, knob_value, scale, Kd, e_rms, e_max [unit of
        the channel], u_rms, u_tv [unit of u], saturated (share of samples at the limit), status,
        error, parameters, overrides, front_u_rms, front_u_tv.
    """
    from cosim.analysis.figures_pareto import pareto_figure

    exp = experiment if isinstance(experiment, Experiment) else get_experiment(experiment)
    tasks, fields = pareto_tasks(exp, controllers=controllers, points=points, conditions=conditions, load=load,
                                 encoder=encoder, stop_time=stop_time, spans=spans, fmu_dir=fmu_dir)
    results = run_tasks(tasks, workers=workers, scheduler=scheduler, fmu_dir=fmu_dir, progress=progress)
    c, u = exp.channels[0].label, exp.controls[0][0]
    rows = [_row(t, f, r, c, u) for t, f, r in zip(tasks, fields, results)]
    _mark_fronts(rows)
    out = Path(out)
    write_table(rows, out, "pareto")
    (out / "pareto.md").write_text(_markdown(rows, exp, stop_time))
    for cond in dict.fromkeys(r["condition"] for r in rows):
        pareto_figure([r for r in rows if r["condition"] == cond], out / f"pareto-{cond}.png",
                      unit=exp.channels[0].unit or "m", title=f"{exp.name}, {cond}")
    return rows
