"""Controller swaps and robustness studies: the paper's law against fixed baselines.

**Controllers.** An experiment names one controller component. :func:`with_controller`
puts another FMU of the same interface in its place (renaming the component and
every column that refers to it, dropping the old controller's parameters except the
shared interface ones: Ts, limits, speed filter, nominal GB). :func:`apply_controller`
does that for a named choice of :data:`CONTROLLERS`:

=============== ================================ =====================================
choice          belt (SISO)                      piezo (MIMO)
=============== ================================ =====================================
paper           AdalineSmc, the experiment's     MadalineSmc, the experiment's defaults:
                defaults: speed low-pass 500 Hz, all weights adapting on normalised
                leakage 1/s, anti-windup         inputs, leakage 1/s, anti-windup
paper-raw       the law exactly as printed: raw backward-difference speed, SI inputs, no
                leakage, no anti-windup (:data:`RAW`)
frozen          the defaults with adapt_e_weights=false (the bias path only: a fixed PID on e)
pid             Pid (triple pole, anti-windup),  PidMimo (SIMC PI per channel),
                gains from the experiment's GB   gains from GB_x, GB_F, Ts
bl-smc          BoundaryLayerSmc (its GB the     BoundaryLayerSmcMimo (GB_x, GB_F, the
                experiment's)                    experiment's)
paper-leak      paper-raw + leak = 10 1/s on the e-weights (leakage alone, raw speed)
paper-dead-zone paper-raw + dead zone on s (one sensor resolution of error, see DEAD_ZONE)
=============== ================================ =====================================

The baselines keep the experiment's shared settings (:data:`SHARED`: Ts, limits, the speed
filter, nominal GB), so every controller sees the same measurement chain.

**Studies** (:func:`belt_study`, :func:`hold_study`, :func:`piezo_study`) run a grid of
plant variants for every controller on the sweep engine (:mod:`cosim.sweeps.cluster`) and
write a table (CSV, Markdown) and figures into a folder.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from cosim.systems.controllers import (BASELINE_CHOICES, CONTROLLER_FMUS, CONTROLLERS, DEAD_ZONE, LEAK, NOMINAL, RAW,
                               SHARED, apply_controller, controller_component, project_fmu, with_controller)
from cosim.systems.experiments import EXPERIMENTS, Experiment, get_experiment
from cosim.sweeps.cluster import run_tasks
from cosim.sweeps.outputs import markdown_table, write_table
from cosim.sweeps.tasks import Task, TaskResult

__all__ = ["controllers_study", "CONTROLLERS", "CONTROLLER_FMUS", "with_controller", "apply_controller", "controller_component",
           "project_fmu",
           "Variant", "BELT_VARIANTS", "PIEZO_VARIANTS", "belt_study", "hold_study", "piezo_study",
           "draw_run_figures", "hold_metrics", "RAW", "eta_for_gain"]



# --- studies -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Variant:
    """A plant (or gain) variant of a study: overrides, and the controllers it applies to (None = all)."""

    label: str
    overrides: dict = field(default_factory=dict)
    controllers: tuple[str, ...] | None = None


def _friction(scale: float) -> dict:
    nominal = {"F_c": 8.0, "F_s": 12.0, "T_c": 0.02, "b_v": 15.0, "b_m": 2e-5}
    return {f"BeltDrive.{k}": v * scale for k, v in nominal.items()}


BELT_VARIANTS = (
    Variant("nominal"),
    Variant("m_load x0.5", {"BeltDrive.m_load": 1.0}),
    Variant("m_load x2", {"BeltDrive.m_load": 4.0}),
    Variant("m_load x5", {"BeltDrive.m_load": 10.0}),
    Variant("friction x0.5", _friction(0.5)),
    Variant("friction x2", _friction(2.0)),
    Variant("encoder 4096", {"BeltDrive.encoder_cpr": 4096}),
    Variant("eta x0.1", {"AdalineSmc.eta": 1e-6}, ("paper", "paper-raw", "frozen")),
    Variant("eta x10", {"AdalineSmc.eta": 1e-4}, ("paper", "paper-raw", "frozen")),
)

def eta_for_gain(gain: float, GB: float, Ts: float, C: float | None = None) -> float:
    """The learning rate [units of eta] whose bias update has the per-sample loop gain ``gain``.

    One bias step w_0 += eta GB s moves u by eta GB s; within one sample that move changes s =
    sigma_dot + D sigma by ``GB (C + 1/Ts) / Ts`` per unit of u on a position channel whose
    output follows u statically (sigma = e_dot + C e: the piezo's x per V1), by ``GB / Ts`` on a
    first-order channel (sigma = e: the force per V2). The dimensionless gain of the bias path is
    then eta GB^2 (C + 1/Ts) / Ts or eta GB^2 / Ts (for the belt, where u sets the acceleration,
    eta GB^2 = 0.040). Parameters: GB [units of the output per unit of u], Ts [s], C [1/s] for a
    position channel, None for a first-order one.
    """
    s_per_u = GB * (C + 1.0 / Ts) / Ts if C is not None else GB / Ts
    return gain / (GB * s_per_u)


PIEZO_VARIANTS = (
    Variant("nominal"),
    # the paper's eta = 1.5 read as the per-sample loop gain of the bias update, on both channels
    # (the experiments' eta_x, eta_F have 1.22 and 1.46)
    Variant("eta-hat 1.5", {"MadalineSmc.eta_x": eta_for_gain(1.5, 0.35e-6, 1e-4, C=1e4),
                            "MadalineSmc.eta_F": eta_for_gain(1.5, 1.8, 1e-4)}, ("paper", "paper-raw", "frozen")),
    Variant("hysteresis x0", {"PiezoPair.alpha": 0.0}),
    Variant("hysteresis x2", {"PiezoPair.alpha": 0.6}),
    Variant("d -20 %", {"PiezoPair.d1": 0.46e-6 * 0.8, "PiezoPair.d2": 0.44e-6 * 0.8}),
    Variant("d +20 %", {"PiezoPair.d1": 0.46e-6 * 1.2, "PiezoPair.d2": 0.44e-6 * 1.2}),
    Variant("k_L x1/3", {"PiezoPair.k_L": 1e7}),
    # stiffer load cell: the in-contact period falls to 50 us, 8 substeps keep dt below a third of it
    Variant("k_L x3", {"PiezoPair.k_L": 9e7, "PiezoPair.substeps": 8}),
)

#: metrics shown in the Markdown tables: (metric, heading, scale)
BELT_SHOWN = (("e_rms", "e_rms [um]", 1e6), ("e_max", "e_max [um]", 1e6), ("e_ss", "e_ss [um]", 1e6),
              ("u_tv", "u total variation [A]", 1.0))
PIEZO_SHOWN = (("x_rms", "x_rms [um]", 1e6), ("x_max", "x_max [um]", 1e6), ("F_rms", "F_rms [N]", 1.0),
               ("F_max", "F_max [N]", 1.0), ("V2_tv", "V2 total variation [V]", 1.0))


def _grid_tasks(experiment: str | Experiment, variants: Sequence[Variant], controllers: Sequence[str],
                stop_time: float | None, key_prefix: tuple = ()) -> list[Task]:
    tasks = []
    base = experiment if isinstance(experiment, Experiment) else get_experiment(experiment)
    for v in variants:
        for c in controllers:
            if v.controllers is not None and c not in v.controllers:
                continue
            tasks.append(Task(key_prefix + (v.label, c), apply_controller(base, c), dict(v.overrides), stop_time))
    return tasks


def _rows(tasks: Sequence[Task], results: Sequence[TaskResult], fields: Sequence[str]) -> list[dict]:
    rows = []
    for t, r in zip(tasks, results):
        row = dict(zip(fields, t.key))
        row.update(status=r.status, error=r.error or "", wall_s=r.wall_s,
                   overrides=json.dumps(t.overrides, sort_keys=True))
        row.update(r.metrics)
        rows.append(row)
    return rows


def _wide(rows: Sequence[dict], metric: str, scale: float, row_key: str, controllers: Sequence[str],
          fmt: str = "{:.3g}") -> str:
    """A Markdown table: one line per ``row_key`` value, one column per controller."""
    labels = list(dict.fromkeys(r[row_key] for r in rows))
    cells = {(r[row_key], r["controller"]): r for r in rows}
    lines = [f"| {row_key} | " + " | ".join(controllers) + " |", "|---|" + "---:|" * len(controllers)]
    for lab in labels:
        out = []
        for c in controllers:
            r = cells.get((lab, c))
            if r is None or (r["status"] == "ok" and metric not in r):
                out.append("—")
            elif r["status"] != "ok":
                out.append(f"failed{' (' + fmt.format(r[metric] * scale) + ')' if metric in r else ''}")
            else:
                out.append(fmt.format(r[metric] * scale))
        lines.append(f"| {lab} | " + " | ".join(out) + " |")
    return "\n".join(lines)


def _study_markdown(title: str, intro: str, rows, shown, controllers, row_key="variant") -> str:
    parts = [f"# {title}", "", intro, ""]
    for metric, heading, scale in shown:
        parts += [f"## {heading}", "", _wide(rows, metric, scale, row_key, controllers), ""]
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        parts += ["## Failed runs", ""]
        parts += [f"- {r[row_key]}, {r['controller']}: {r['error']}" for r in failed]
        parts.append("")
    return "\n".join(parts)


def _bar_figure(rows, metric, scale, ylabel, controllers, path: Path, row_key="variant", title=""):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(r[row_key] for r in rows))
    cells = {(r[row_key], r["controller"]): r for r in rows}
    fig, ax = plt.subplots(figsize=(max(7.0, 1.1 * len(labels)), 4.2))
    width = 0.8 / len(controllers)
    for j, c in enumerate(controllers):
        xs, ys, bad = [], [], []
        for i, lab in enumerate(labels):
            r = cells.get((lab, c))
            x = i + (j - (len(controllers) - 1) / 2) * width
            if r is None:
                continue
            if r["status"] == "ok" and metric in r and r[metric] > 0:
                xs.append(x)
                ys.append(r[metric] * scale)
            else:
                bad.append(x)
        bars = ax.bar(xs, ys, width, label=c)
        for x in bad:      # a failed run: a red x at the top of its slot
            ax.text(x, 0.97, "x", ha="center", va="top", color=bars.patches[0].get_facecolor() if bars.patches
                    else "red", transform=ax.get_xaxis_transform())
    ax.set_yscale("log")
    ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right")
    ax.set(ylabel=ylabel, title=title)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def belt_study(out: str | Path, *, variants: Sequence[Variant] = BELT_VARIANTS,
               controllers: Sequence[str] = BASELINE_CHOICES, stop_time: float | None = None,
               workers: int = 2, scheduler: str | None = None, fmu_dir=None, progress=True) -> list[dict]:
    """belt-sigmoid for every variant and controller: ``belt.csv``, ``belt.md``, ``belt-*.png`` in ``out``."""
    out = Path(out)
    tasks = _grid_tasks("belt-sigmoid", variants, controllers, stop_time)
    results = run_tasks(tasks, workers=workers, scheduler=scheduler, fmu_dir=fmu_dir, progress=progress)
    rows = _rows(tasks, results, ("variant", "controller"))
    write_table(rows, out, "belt")
    intro = ("belt-sigmoid (0.2 m sigmoid, 3 s) per plant variant and controller; metrics on the true motor "
             "position r theta. eta rows apply to the paper's law only. Friction scales F_c, F_s, T_c, b_v, "
             "b_m together.")
    (out / "belt.md").write_text(_study_markdown("Belt drive: robustness", intro, rows, BELT_SHOWN, controllers))
    out.mkdir(parents=True, exist_ok=True)
    _bar_figure(rows, "e_rms", 1e6, "e_rms [µm]", controllers, out / "belt-e_rms.png",
                title="belt-sigmoid: RMS tracking error")
    _bar_figure(rows, "u_tv", 1.0, "total variation of u [A]", controllers, out / "belt-u_tv.png",
                title="belt-sigmoid: control activity")
    return rows


def controllers_study(experiment: str | os.PathLike | Experiment, out: str | Path, *,
                      controllers: Sequence[str] = BASELINE_CHOICES, stop_time: float | None = None,
                      workers: int = 2, scheduler: str | None = None, fmu_dir=None, progress=True) -> list[dict]:
    """Any experiment (built-in, file, SSP archive or object) run by every controller of ``controllers``:
    ``controllers.csv`` and ``controllers.md`` in ``out``, one row per controller.

    The baselines take their gains from the experiment's GB (:func:`apply_controller`); the table
    shows each channel's RMS, maximum and final error and each control's total variation.
    """
    exp = experiment if isinstance(experiment, Experiment) else get_experiment(experiment)
    out = Path(out)
    tasks = _grid_tasks(exp, (Variant("nominal"),), controllers, stop_time)
    results = run_tasks(tasks, workers=workers, scheduler=scheduler, fmu_dir=fmu_dir, progress=progress)
    rows = _rows(tasks, results, ("variant", "controller"))
    write_table(rows, out, "controllers")
    shown = [m for ch in exp.channels for m in ((f"{ch.label}_rms", f"{ch.label}_rms [{ch.unit}]", 1.0),
                                                (f"{ch.label}_max", f"{ch.label}_max [{ch.unit}]", 1.0),
                                                (f"{ch.label}_ss", f"{ch.label}_ss [{ch.unit}]", 1.0))]
    shown += [(f"{label}_tv", f"{label} total variation", 1.0) for label, _ in exp.controls]
    lines = [f"# {exp.name}: every controller", "", f"{exp.description} ({exp.source}); stop time "
             f"{stop_time if stop_time is not None else exp.stop_time:g} s.", "",
             "| controller | status | " + " | ".join(h for _, h, _ in shown) + " |",
             "|---|---|" + "---:|" * len(shown)]
    for r in rows:
        cells = [f"{r[m] * k:.4g}" if isinstance(r.get(m), float) else "—" for m, _, k in shown]
        lines.append(f"| {r['controller']} | {r['status']} | " + " | ".join(cells) + " |")
    out.mkdir(parents=True, exist_ok=True)
    (out / "controllers.md").write_text("\n".join(lines) + "\n")
    return rows


# --- long runs ---------------------------------------------------------------------------
HOLD_CONTROLLERS = ("paper", "paper-raw", "frozen", "paper-leak", "paper-dead-zone", "pid", "bl-smc")
HOLD_ENCODERS = (16384, 4096)
HOLD_RIGS = ("belt", "piezo")
#: the long run of each rig: belt-sigmoid (then holding 0.2 m), piezo-sine (periodic, period 1 s)
HOLD_EXPERIMENTS = {"belt": "belt-sigmoid", "piezo": "piezo-sine"}
#: window [s] of the weights' means in :func:`hold_metrics`: one whole period of both piezo sines
WEIGHT_MEAN_WINDOW = 1.0


def hold_metrics(series: dict, experiment: Experiment, t_hold: float) -> dict[str, float]:
    """Metrics of the hold phase (t >= t_hold) of a long run from its returned columns.

    Per channel ``c``: ``{c}_rms_hold``, ``{c}_max_hold`` [its unit]; per control ``u``:
    ``{u}_tv_per_s`` [its unit per s]; per weight ``w``: ``{w}_at_hold`` (value at t_hold),
    ``{w}_final``, ``{w}_slope`` (least-squares slope over the second half of the hold, per
    second: a weight that converges has a slope near 0) and ``{w}_change`` (relative change of
    its mean over a window of :data:`WEIGHT_MEAN_WINDOW` from the middle of the run to its end:
    for a 20 s run, from 10 s to 20 s; means over whole periods, so a weight that oscillates
    with a periodic reference is judged by its level, not by its phase).
    """
    t = series["time"]
    hold = t >= t_hold - 1e-12
    out: dict[str, float] = {}
    for ch in experiment.channels:
        if ch.reference in series and ch.output in series:
            e = series[ch.reference] - series[ch.output]
            out[f"{ch.label}_rms_hold"] = float(np.sqrt(np.mean(e[hold] ** 2)))
            out[f"{ch.label}_max_hold"] = float(np.max(np.abs(e[hold])))
    for label, col in experiment.controls:
        if col in series:
            u = series[col][hold]
            span = t[hold][-1] - t[hold][0]
            out[f"{label}_tv_per_s"] = float(np.sum(np.abs(np.diff(u))) / span) if span > 0 else math.nan
    half = t >= 0.5 * (t_hold + t[-1])
    t_mid = 0.5 * t[-1]
    at_mid = (t > t_mid - WEIGHT_MEAN_WINDOW - 1e-12) & (t <= t_mid + 1e-12)
    at_end = t > t[-1] - WEIGHT_MEAN_WINDOW - 1e-12
    for label, col in experiment.weights:
        if col in series:
            w = series[col]
            out[f"{label}_at_hold"] = float(np.interp(t_hold, t, w))
            out[f"{label}_final"] = float(w[-1])
            out[f"{label}_slope"] = float(np.polyfit(t[half], w[half], 1)[0]) if half.sum() > 2 else math.nan
            mid, end = float(np.mean(w[at_mid])), float(np.mean(w[at_end]))
            out[f"{label}_change"] = (end - mid) / abs(mid) if mid != 0.0 else (0.0 if end == 0.0 else math.inf)
    return out


#: where the hold study's metrics start [s] (the sigmoid has reached its end by then)
HOLD_START = 3.0


def _series_columns(exp: Experiment) -> tuple[str, ...]:
    return tuple(sorted({ch.reference for ch in exp.channels} | {ch.output for ch in exp.channels}
                        | {col for _, col in exp.controls} | {col for _, col in exp.weights}))


def hold_study(out: str | Path, *, stop_time: float = 20.0, t_hold: float = HOLD_START,
               controllers: Sequence[str] = HOLD_CONTROLLERS, encoders: Sequence[int] = HOLD_ENCODERS,
               rigs: Sequence[str] = HOLD_RIGS, workers: int = 2, scheduler: str | None = None, fmu_dir=None,
               progress=True, keep_every: int = 10) -> list[dict]:
    """Long runs of both rigs to ``stop_time``: do the weights converge or drift?

    belt: belt-sigmoid (the sigmoid ends by 2.5 s, then holds 0.2 m) with each encoder of
    ``encoders``; piezo: piezo-sine (periodic). Writes ``hold.csv``, ``hold.md`` and
    ``hold-weights.png`` (belt) / ``hold-piezo-weights.png`` into ``out``.
    """
    out = Path(out)
    unknown = [r for r in rigs if r not in HOLD_EXPERIMENTS]
    if unknown:
        raise ValueError(f"unknown rig {unknown[0]!r}: choose from {', '.join(HOLD_EXPERIMENTS)}")
    tasks = []
    for rig in rigs:
        base = get_experiment(HOLD_EXPERIMENTS[rig])
        cases = [(f"encoder {cpr}", {"BeltDrive.encoder_cpr": cpr}) for cpr in encoders] if rig == "belt" else \
            [(base.name, {})]
        for case, overrides in cases:
            for c in controllers:
                exp = apply_controller(base, c)
                tasks.append(Task((rig, case, c), exp, overrides, stop_time, columns=_series_columns(exp),
                                  keep_every=keep_every))
    results = run_tasks(tasks, workers=workers, scheduler=scheduler, fmu_dir=fmu_dir, progress=progress)
    rows = []
    for t, r in zip(tasks, results):
        row = {"rig": t.key[0], "case": t.key[1], "controller": t.key[2], "status": r.status,
               "error": r.error or "", "wall_s": r.wall_s}
        row.update({k: v for k, v in r.metrics.items() if k.endswith(("_rms", "_max", "_ss"))})
        if r.series is not None:
            row.update(hold_metrics(r.series, t.experiment, t_hold))
        rows.append(row)
    write_table(rows, out, "hold")
    parts = ["# Long runs: do the weights converge?", "",
             f"Each run to {stop_time:g} s, nominal plant, metrics of the hold from t = {t_hold:g} s. "
             "'change' is the relative change of a weight's mean over 1 s from the middle of the run to its "
             "end (10 s to 20 s for a 20 s run). Weights: the belt's w1 = w_e, w2 = w_de, w3 = w_0; "
             "— for controllers without weights.", ""]
    for rig in rigs:
        sub = [r for r in rows if r["rig"] == rig]
        if rig == "belt":
            shown = (("e_max", "e_max over the whole run (the motion included) [um]", 1e6),
                     ("e_rms_hold", f"e_rms in the hold, t >= {t_hold:g} s [um]", 1e6),
                     ("e_ss", "e_ss, last 0.2 s [um]", 1e6),
                     ("u_tv_per_s", "u total variation per second in the hold [A/s]", 1.0),
                     ("w_de_at_hold", f"w_de at t = {t_hold:g} s [A s/m]", 1.0),
                     ("w_de_final", f"w_de at t = {stop_time:g} s [A s/m]", 1.0),
                     ("w_de_change", "w_de change, middle to end [%]", 100.0),
                     ("w_e_change", "w_e change, middle to end [%]", 100.0),
                     ("w_de_slope", "w_de slope over the second half of the hold [A s/m per s]", 1.0),
                     ("w_0_final", f"w_0 at t = {stop_time:g} s [A]", 1.0))
        else:
            shown = (("x_rms_hold", f"x_rms for t >= {t_hold:g} s [um]", 1e6),
                     ("F_rms_hold", f"F_rms for t >= {t_hold:g} s [N] (the load cell drifts 0.1 N/s)", 1.0),
                     ("V2_tv_per_s", "V2 total variation per second [V/s]", 1.0),
                     *((f"{w}_change", f"{w} change, middle to end [%]", 100.0) for w in
                       ("w_x_e", "w_x_de", "w_x_eF", "w_F_e", "w_F_de", "w_F_eF")),
                     ("w_F_eF_final", f"w_F_eF at t = {stop_time:g} s [V/N]", 1.0))
        parts += [f"# {HOLD_EXPERIMENTS[rig]}", ""]
        for metric, heading, scale in shown:
            parts += [f"## {heading}", "", _wide(sub, metric, scale, "case", list(controllers)), ""]
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        parts += ["## Failed runs", ""] + [f"- {r['case']}, {r['controller']}: {r['error']}" for r in failed] + [""]
    (out / "hold.md").write_text("\n".join(parts))
    if "belt" in rigs:
        _hold_figure([(t, r) for t, r in zip(tasks, results) if t.key[0] == "belt"], out / "hold-weights.png",
                     t_hold, (("w_de", "A·s/m"), ("w_e", "A/m"), ("w_0", "A")),
                     "Weights in a long hold (sigmoid, then holding 0.2 m)")
    if "piezo" in rigs:
        _hold_figure([(t, r) for t, r in zip(tasks, results) if t.key[0] == "piezo"], out / "hold-piezo-weights.png",
                     t_hold, (("w_x_e", "V/m"), ("w_x_de", "V·s/m"), ("w_F_eF", "V/N"), ("w_F_0", "V")),
                     "Weights in a long piezo-sine run")
    return rows


def _hold_figure(pairs, path: Path, t_hold: float, weights, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(t.key[1] for t, _ in pairs))
    fig, axes = plt.subplots(len(weights), len(cases), figsize=(5.5 * len(cases), 2.7 * len(weights)), sharex=True,
                             squeeze=False)
    for t, r in pairs:
        if r.series is None:
            continue
        j = cases.index(t.key[1])
        for i, (label, unit) in enumerate(weights):
            col = dict(t.experiment.weights).get(label)
            if col and col in r.series:
                axes[i, j].plot(r.series["time"], r.series[col], lw=0.8, label=t.key[2])
                axes[i, j].set(ylabel=f"{label} [{unit}]")
    for j, case in enumerate(cases):
        axes[0, j].set_title(case)
        axes[-1, j].set(xlabel="time [s]")
        for i in range(len(weights)):
            axes[i, j].axvline(t_hold, color="0.7", lw=0.8)
            axes[i, j].grid(True, alpha=0.3)
        axes[0, j].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --- piezo -------------------------------------------------------------------------------
PIEZO_EXPERIMENTS = ("piezo-sigmoid", "piezo-sine")
PIEZO_CONTROLLERS = ("paper", "paper-raw", "frozen", "pid", "bl-smc")


def piezo_study(out: str | Path, *, experiments: Sequence[str] = PIEZO_EXPERIMENTS,
                variants: Sequence[Variant] = PIEZO_VARIANTS, controllers: Sequence[str] = PIEZO_CONTROLLERS,
                stop_time: float | None = None, workers: int = 2, scheduler: str | None = None, fmu_dir=None,
                progress=True) -> list[dict] | None:
    """The piezo experiments for every variant and controller: ``piezo.csv``, ``piezo.md``, figures.

    Returns None (and writes nothing) while the piezo experiments do not exist.
    """
    missing = [e for e in experiments if e not in EXPERIMENTS]
    if missing:
        return None
    out = Path(out)
    tasks = []
    for e in experiments:
        tasks += _grid_tasks(e, variants, controllers, stop_time, key_prefix=(e,))
    results = run_tasks(tasks, workers=workers, scheduler=scheduler, fmu_dir=fmu_dir, progress=progress)
    rows = _rows(tasks, results, ("experiment", "variant", "controller"))
    write_table(rows, out, "piezo")
    parts = ["# Piezo pair: robustness", "",
             "Metrics after the 0.3 s contact hold, on the true plant outputs. 'paper' is MadalineSmc as the "
             "experiments set it (every weight adapting on normalised inputs, leakage 1/s, anti-windup); "
             "'paper-raw' the law as printed (SI inputs, no leakage); 'frozen' the bias path only. Hysteresis scales PiezoPair.alpha (0.3), d scales d1 and d2 together, k_L the load cell "
             "(k_L x3 with 8 substeps).", ""]
    for e in experiments:
        sub = [r for r in rows if r["experiment"] == e]
        for metric, heading, scale in PIEZO_SHOWN:
            parts += [f"## {e}: {heading}", "", _wide(sub, metric, scale, "variant", list(controllers)), ""]
        _bar_figure(sub, "x_rms", 1e6, "x_rms [µm]", list(controllers), out / f"{e}-x_rms.png",
                    title=f"{e}: RMS position error")
        _bar_figure(sub, "F_rms", 1.0, "F_rms [N]", list(controllers), out / f"{e}-F_rms.png",
                    title=f"{e}: RMS force error")
    (out / "piezo.md").write_text("\n".join(parts))
    return rows


# --- figures of a single run with a swapped controller -------------------------------------
def draw_run_figures(run, out: str | Path) -> dict[str, Path]:
    """The experiment's own figures, or, for a swapped controller, a generic tracking figure.

    :mod:`cosim.analysis.figures` reads AdalineSmc/MadalineSmc columns by name; with a baseline
    controller this draws each channel (reference, output, error) and each control.
    """
    from cosim.analysis.figures import add_subtitle, draw_figures

    comp, family = controller_component(run.experiment)
    if comp == CONTROLLER_FMUS[family][0]:
        return draw_figures(run, out)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    r, exp = run.result, run.experiment
    n = len(exp.channels)
    fig, axes = plt.subplots(n + 1, 2, figsize=(11, 3.2 * (n + 1)), squeeze=False)
    for i, ch in enumerate(exp.channels):
        axes[i, 0].plot(r.time, r[ch.reference], "k--", lw=1.2, label="reference")
        axes[i, 0].plot(r.time, r[ch.output], lw=1.0, label=ch.output)
        axes[i, 0].set(ylabel=f"{ch.label} [{ch.unit}]")
        axes[i, 0].legend(fontsize=8)
        axes[i, 1].plot(r.time, r[ch.reference] - r[ch.output], lw=0.8)
        axes[i, 1].set(ylabel=f"error [{ch.unit}]")
    for label, col in exp.controls:
        axes[n, 0].plot(r.time, r[col], lw=0.6, label=label)
    axes[n, 0].legend(fontsize=8)
    axes[n, 0].set(xlabel="time [s]", ylabel="control")
    axes[n, 1].axis("off")
    add_subtitle(fig, exp, prefix=exp.description)
    fig.tight_layout()
    path = out / f"{exp.name}-tracking.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return {"tracking": path}


def study_markdown_table(rows: Sequence[dict]) -> str:
    """All rows of a study as one Markdown table (for quick looks)."""
    return markdown_table(rows)
