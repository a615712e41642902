"""Metrics of a run, in SI units, on the true plant outputs.

Tracking, per channel ``c`` of the experiment (``e = reference - output``), from
``t_metrics`` on: ``{c}_rms``, ``{c}_max`` (max |e|), ``{c}_ss`` (mean |e| over the
last 0.2 s). Per control ``u``: ``{u}_rms``, ``{u}_max`` (max |u|), ``{u}_min_value``,
``{u}_max_value``, ``{u}_tv`` (total variation). Per weight ``w``: ``{w}_final`` and
``{w}_range_last`` (max - min over the last 0.5 s). For a pulse: ``overshoot``
(fraction of the step), ``settling_time_2pct`` (from t_on), ``t_reach_sigma``
(first zero of sigma after t_on, from t_on) and ``sliding_share`` (share of the
time from then to t_off with |sigma| within 20 % of its value just after the step),
both on the true-state sigma (:class:`cosim.systems.experiments.StepSpec`), and
``t_reach_sigma_measured`` on the controller's own sigma (quantised: an encoder count
flips its sign long before the true state reaches the line).

Undefined values. A metric that has no value for a run is NaN in the dict that
:func:`compute_metrics` returns (so tables and sums keep working), and the reason is
put into the ``reasons`` dict the caller may pass: ``settling_time_2pct`` when the
response is still outside the 2 % band at the end of the run, ``t_reach_sigma`` when
sigma never changes sign after t_on, every step metric when the run ends before the
step (t_on) or the step has zero height, any metric whose samples are not finite.
Files hold strict JSON (no NaN, no Infinity): :func:`json_safe` writes a non-finite
number as ``null`` with the reason beside it under ``NAME_reason``, e.g.
``"settling_time_2pct": null, "settling_time_2pct_reason": "the response has not settled
within 2 % by the end of the run (t = 0.5 s)"``. The same scheme holds for every number
in ``metrics.json`` (``real_time_factor``, ``wall_time_s``, ...).
"""

from __future__ import annotations

import math

import numpy as np

from cosim.systems.experiments import Experiment
from cosim.master.result import Result

__all__ = ["columns_needed", "metric_names", "compute_metrics", "step_metrics", "json_safe", "SS_WINDOW", "WEIGHT_WINDOW"]

SS_WINDOW = 0.2      # s, steady-state window at the end of the run
WEIGHT_WINDOW = 0.5  # s, window for the weights' range at the end of the run


def _window(t: np.ndarray, start: float) -> np.ndarray:
    return t >= start - 1e-12


def columns_needed(experiment: Experiment) -> list[str]:
    """The result columns :func:`compute_metrics` reads for this experiment, in order, once each."""
    names = [n for ch in experiment.channels for n in (ch.reference, ch.output)]
    names += [col for _, col in experiment.controls] + [col for _, col in experiment.weights]
    spec = experiment.step_response
    if spec is not None:
        names += [n for n in (spec.sigma, spec.rate_reference, spec.rate_output) if n]
    return list(dict.fromkeys(names))


#: the metrics of a control (``u`` gives ``u_rms``, ...) and of a weight, as :func:`compute_metrics` names them
CONTROL_METRICS = ("rms", "max", "min_value", "max_value", "tv")
WEIGHT_METRICS = ("final", "range_last")
STEP_METRICS = ("overshoot", "settling_time_2pct", "t_reach_sigma", "sliding_share", "t_reach_sigma_measured")


def metric_names(experiment: Experiment) -> list[str]:
    """The names of the metrics :func:`compute_metrics` gives for this experiment, before any run."""
    names = [f"{ch.label}_{m}" for ch in experiment.channels for m in ("rms", "max", "ss")]
    names += [f"{label}_{m}" for label, _ in experiment.controls for m in CONTROL_METRICS]
    names += [f"{label}_{m}" for label, _ in experiment.weights for m in WEIGHT_METRICS]
    spec = experiment.step_response
    if spec is not None:
        names += list(STEP_METRICS if spec.rate_reference else STEP_METRICS[:4])
    return names


def compute_metrics(result: Result, experiment: Experiment,
                    reasons: dict[str, str] | None = None) -> dict[str, float | str]:
    """All metrics of the experiment's result (see module docstring).

    ``reasons``, if given, receives the reason of every metric that is NaN or infinite.
    """
    reasons = {} if reasons is None else reasons
    t = result.time
    out: dict[str, float] = {}
    if len(t) < 2:
        return out
    active = _window(t, experiment.t_metrics)
    if not active.any():          # the run ended before the metrics window (e.g. inside a hold)
        return {"note": f"no samples after t_metrics = {experiment.t_metrics:g} s"}
    last_ss = _window(t, t[-1] - SS_WINDOW)
    last_w = _window(t, t[-1] - WEIGHT_WINDOW)
    with np.errstate(all="ignore"):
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
            out.update(step_metrics(result, experiment, reasons))
    for key, value in out.items():
        if isinstance(value, float) and not math.isfinite(value) and key not in reasons:
            reasons[key] = "the recorded samples it is computed from are not all finite numbers"
    return out


def step_metrics(result: Result, experiment: Experiment,
                 reasons: dict[str, str] | None = None) -> dict[str, float]:
    """Overshoot, 2 % settling time and sliding-mode reaching of a pulse response.

    A metric without a value is NaN, and ``reasons`` (if given) says why.
    """
    reasons = {} if reasons is None else reasons
    spec = experiment.step_response
    ch = experiment.channels[0]
    t = result.time
    y = result[ch.output]
    if spec.rate_reference and spec.rate_output:
        C = spec.sliding_C(experiment.parameters)
        sigma = (result[spec.rate_reference] - result[spec.rate_output]) + C * (result[ch.reference] - y)
    else:
        sigma = result[spec.sigma]
    on = (t > spec.t_on + 1e-12) & (t < spec.t_off - 1e-12)
    tt, yy, ss = t[on], y[on], sigma[on]
    A = spec.amplitude
    keys = ("overshoot", "settling_time_2pct", "t_reach_sigma", "sliding_share")
    measured = spec.rate_reference and spec.sigma in result.names
    if measured:
        keys += ("t_reach_sigma_measured",)
    if len(tt) == 0 or A == 0:
        why = (f"the step has zero height" if A == 0 else
               f"the run ended (t = {t[-1]:g} s) before the step at t_on = {spec.t_on:g} s")
        reasons.update({k: why for k in keys})
        return {k: math.nan for k in keys}
    out = {"overshoot": float(max(0.0, (np.max(yy) - A) / A)) if A > 0 else float(max(0.0, (A - np.min(yy)) / -A))}
    outside = np.abs(yy - A) > 0.02 * abs(A)
    if not outside.any():
        out["settling_time_2pct"] = float(tt[0] - spec.t_on)
    elif outside[-1]:
        out["settling_time_2pct"] = math.nan
        reasons["settling_time_2pct"] = (f"the response has not settled within 2 % of the step by the end of "
                                         f"the step window (t = {tt[-1]:g} s)")
    else:
        last_out = np.nonzero(outside)[0][-1]
        out["settling_time_2pct"] = float(tt[last_out + 1] - spec.t_on)
    i = _first_sign_change(ss)
    if i is None:
        out["t_reach_sigma"], out["sliding_share"] = math.nan, 0.0
        reasons["t_reach_sigma"] = (f"sigma has not changed sign after the step by the end of the step "
                                    f"window (t = {tt[-1]:g} s)")
    elif i < 0:                   # sigma exactly 0 throughout: on the line from the start
        out["t_reach_sigma"], out["sliding_share"] = 0.0, 1.0
    else:
        s0 = ss[np.nonzero(ss != 0.0)[0][0]]
        out["t_reach_sigma"] = float(tt[i] - spec.t_on)
        out["sliding_share"] = float(np.mean(np.abs(ss[i:]) <= 0.2 * abs(s0)))
    if measured:
        j = _first_sign_change(result[spec.sigma][on])
        out["t_reach_sigma_measured"] = math.nan if j is None else 0.0 if j < 0 else float(tt[j] - spec.t_on)
        if j is None:
            reasons["t_reach_sigma_measured"] = (f"the controller's sigma has not changed sign after the step "
                                                 f"by the end of the step window (t = {tt[-1]:g} s)")
    return out


def _first_sign_change(sigma: np.ndarray) -> int | None:
    """Index of the first sample whose sign differs from the first non-zero one.

    Leading exact zeros (the sample at the step itself) are not a sign: the reference is taken
    at the first non-zero sample. None when sigma never changes sign, -1 when it is all zero.
    """
    nonzero = np.nonzero(sigma != 0.0)[0]
    if len(nonzero) == 0:
        return -1
    start = nonzero[0]
    crossed = np.nonzero(np.sign(sigma[start:]) != np.sign(sigma[start]))[0]
    return None if len(crossed) == 0 else int(start + crossed[0])


def json_safe(value, reasons: dict[str, str] | None = None, generic: str = "not a finite number"):
    """``value`` with every NaN or infinite float replaced by None, for strict JSON.

    In a dict, an entry ``NAME`` so replaced gets ``NAME_reason`` beside it: ``reasons[NAME]``
    if given, else ``generic``. Nested dicts and lists are handled alike (a nested dict's
    reasons are ``generic``). Numpy scalars become Python numbers.
    """
    reasons = reasons or {}
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            if _non_finite(item):
                out[key] = None
                out.setdefault(f"{key}_reason", reasons.get(key, generic))
            else:
                out[key] = json_safe(item, None, generic)
        return out
    if isinstance(value, (list, tuple)):
        return [None if _non_finite(v) else json_safe(v, None, generic) for v in value]
    if isinstance(value, np.generic):
        return json_safe(value.item(), None, generic)
    if _non_finite(value):
        return None
    return value


def _non_finite(x) -> bool:
    return isinstance(x, (float, np.floating)) and not math.isfinite(x)
