"""Metrics of a run, in SI units, on the true plant outputs.

Tracking, per channel ``c`` of the experiment (``e = reference - output``), from
``t_metrics`` on: ``{c}_rms``, ``{c}_max`` (max |e|), ``{c}_ss`` (mean |e| over the
last 0.2 s). Per control ``u``: ``{u}_rms``, ``{u}_max`` (max |u|), ``{u}_min_value``,
``{u}_max_value``, ``{u}_tv`` (total variation). Per weight ``w``: ``{w}_final`` and
``{w}_range_last`` (max - min over the last 0.5 s). For a pulse: ``overshoot``
(fraction of the step), ``settling_time_2pct`` (from t_on), ``t_reach_sigma``
(first zero of sigma after t_on, from t_on) and ``sliding_share`` (share of the
time from then to t_off with |sigma| within 20 % of its value just after the step).
"""

from __future__ import annotations

import math

import numpy as np

from cosim.experiments import Experiment
from cosim.result import Result

__all__ = ["compute_metrics", "step_metrics", "SS_WINDOW", "WEIGHT_WINDOW"]

SS_WINDOW = 0.2      # s, steady-state window at the end of the run
WEIGHT_WINDOW = 0.5  # s, window for the weights' range at the end of the run


def _window(t: np.ndarray, start: float) -> np.ndarray:
    return t >= start - 1e-12


def compute_metrics(result: Result, experiment: Experiment) -> dict[str, float | str]:
    """All metrics of the experiment's result (see module docstring)."""
    t = result.time
    out: dict[str, float] = {}
    if len(t) < 2:
        return out
    active = _window(t, experiment.t_metrics)
    if not active.any():          # the run ended before the metrics window (e.g. inside a hold)
        return {"note": f"no samples after t_metrics = {experiment.t_metrics:g} s"}
    last_ss = _window(t, t[-1] - SS_WINDOW)
    last_w = _window(t, t[-1] - WEIGHT_WINDOW)
    for ch in experiment.channels:
        e = result[ch.reference] - result[ch.output]
        ea = e[active]
        out[f"{ch.label}_rms"] = float(np.sqrt(np.mean(ea ** 2)))
        out[f"{ch.label}_max"] = float(np.max(np.abs(ea)))
        out[f"{ch.label}_ss"] = float(np.mean(np.abs(e[last_ss])))
    for label, col in experiment.controls:
        u = result[col][active]
        out[f"{label}_rms"] = float(np.sqrt(np.mean(u ** 2)))
        out[f"{label}_max"] = float(np.max(np.abs(u)))
        out[f"{label}_min_value"] = float(np.min(u))
        out[f"{label}_max_value"] = float(np.max(u))
        out[f"{label}_tv"] = float(np.sum(np.abs(np.diff(u))))
    for label, col in experiment.weights:
        w = result[col]
        out[f"{label}_final"] = float(w[-1])
        out[f"{label}_range_last"] = float(np.ptp(w[last_w]))
    if experiment.step_response is not None:
        out.update(step_metrics(result, experiment))
    return out


def step_metrics(result: Result, experiment: Experiment) -> dict[str, float]:
    """Overshoot, 2 % settling time and sliding-mode reaching of a pulse response."""
    spec = experiment.step_response
    ch = experiment.channels[0]
    t = result.time
    y = result[ch.output]
    sigma = result[spec.sigma]
    on = (t > spec.t_on + 1e-12) & (t < spec.t_off - 1e-12)
    tt, yy, ss = t[on], y[on], sigma[on]
    A = spec.amplitude
    out = {"overshoot": float(max(0.0, (np.max(yy) - A) / A)) if A > 0 else float(max(0.0, (A - np.min(yy)) / -A))}
    outside = np.abs(yy - A) > 0.02 * abs(A)
    if not outside.any():
        out["settling_time_2pct"] = float(tt[0] - spec.t_on)
    elif outside[-1]:
        out["settling_time_2pct"] = math.nan
    else:
        last_out = np.nonzero(outside)[0][-1]
        out["settling_time_2pct"] = float(tt[last_out + 1] - spec.t_on)
    nonzero = np.nonzero(ss != 0.0)[0]
    if len(nonzero) == 0:
        out["t_reach_sigma"], out["sliding_share"] = 0.0, 1.0
        return out
    s0 = ss[nonzero[0]]
    crossed = np.nonzero(np.sign(ss) != np.sign(s0))[0]
    if len(crossed) == 0:
        out["t_reach_sigma"], out["sliding_share"] = math.nan, 0.0
        return out
    i = crossed[0]
    out["t_reach_sigma"] = float(tt[i] - spec.t_on)
    out["sliding_share"] = float(np.mean(np.abs(ss[i:]) <= 0.2 * abs(s0)))
    return out
