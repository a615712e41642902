"""cosim.analysis.metrics against closed-form answers on synthetic signals.

Every metric is checked on a signal whose value is known without running the metric's own
formula: a sine over whole periods (RMS A/sqrt 2, peak A), a staircase (RMS, peak, extremes,
total variation are sums of its levels and jumps), a ramp (final value, range over the last
0.5 s), a first-order step response (2 % settling at tau ln 50), an underdamped second-order
response sampled at its peak (overshoot exp(-zeta pi / sqrt(1 - zeta^2))), and a sigma with a
known first sign change. The results are built as :class:`cosim.master.result.Result` over the columns
of the real experiments, the way the runner hands them to :func:`cosim.analysis.metrics.compute_metrics`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cosim.systems.experiments import get_experiment
from cosim.analysis.metrics import SS_WINDOW, WEIGHT_WINDOW, compute_metrics, json_safe, step_metrics
from cosim.master.result import Result

REL = 1e-9
DT = 1e-4


def _result(t, columns: dict) -> Result:
    names = list(columns)
    return Result(t, names, np.column_stack([np.asarray(columns[n], dtype=float) for n in names]))


def _grid(n):
    return np.arange(n) * DT


# --- tracking, controls, weights (belt-sigmoid's columns) --------------------------------
A_E = 2e-3          # m, amplitude of the tracking error
F_E = 5.0           # Hz: 2 s of samples at 1e-4 s = exactly 10 periods of 2000 samples
LEVELS = (0.0, 2.0, -4.0, 3.0)     # A, the control's staircase, each level a quarter of the run
N_BELT = 20000                     # t = 0 ... 1.9999 s


@pytest.fixture(scope="module")
def belt():
    exp = get_experiment("belt-sigmoid")
    assert exp.t_metrics == 0.0 and exp.step_response is None
    t = _grid(N_BELT)
    y_ref = 0.1 + 0.05 * t                         # any reference: only ref - y matters
    e = A_E * np.sin(2 * np.pi * F_E * t)
    tail = t >= 1.7 - 1e-12
    assert np.all(tail[t >= t[-1] - SS_WINDOW - 1e-12])
    # from t = 1.7 s on (the steady-state window and more) the error is a +-c square wave:
    # mean |e| = c, mean e = 0
    c = 7e-6
    e = np.where(tail, c * np.where(np.arange(N_BELT) % 2 == 0, 1.0, -1.0), e)
    u = np.repeat(LEVELS, N_BELT // len(LEVELS))
    w_e = 1.0 + 3.0 * t                            # ramp: final 1 + 3 t_end, last-0.5 s range 1.5
    w_de = np.where(t < 1.0, 50.0 * np.sin(40 * t), -2.5)   # flat over the last 0.5 s
    w_0 = np.where(np.arange(N_BELT) % 2 == 0, 0.25, -0.75)  # alternating: range 1.0 everywhere
    res = _result(t, {"Trajectory.y": y_ref, "BeltDrive.y_true": y_ref - e, "AdalineSmc.u": u,
                      "AdalineSmc.w_e": w_e, "AdalineSmc.w_de": w_de, "AdalineSmc.w_0": w_0})
    return exp, res, t, e, tail, c


def test_tracking_metrics_are_rms_peak_and_steady_state_mean_abs(belt):
    exp, res, t, e, tail, c = belt
    m = compute_metrics(res, exp)
    n_tail = int(tail.sum())
    n_sine = N_BELT - n_tail
    # the sine runs for whole half-periods of 1000 samples before the tail: sum sin^2 = n_sine / 2
    assert n_sine % 1000 == 0
    rms = math.sqrt((A_E ** 2 * n_sine / 2 + c ** 2 * n_tail) / N_BELT)
    assert m["e_rms"] == pytest.approx(rms, rel=REL)
    assert m["e_max"] == pytest.approx(A_E, rel=REL)      # the sine's peak (t = 0.05 s is a sample)
    assert m["e_ss"] == pytest.approx(c, rel=REL)         # mean |e|, not mean e (= 0) nor rms


def test_rms_of_a_whole_number_of_periods_is_amplitude_over_root_two():
    exp = get_experiment("belt-sigmoid")
    t = _grid(N_BELT)
    e = A_E * np.sin(2 * np.pi * F_E * t)
    ones = np.ones_like(t)
    res = _result(t, {"Trajectory.y": ones, "BeltDrive.y_true": ones - e, "AdalineSmc.u": 1.5 * e / A_E,
                      "AdalineSmc.w_e": ones, "AdalineSmc.w_de": ones, "AdalineSmc.w_0": ones})
    m = compute_metrics(res, exp)
    assert m["e_rms"] == pytest.approx(A_E / math.sqrt(2), rel=REL)
    assert m["u_rms"] == pytest.approx(1.5 / math.sqrt(2), rel=REL)
    assert m["u_max"] == pytest.approx(1.5, rel=REL)
    assert m["u_min_value"] == pytest.approx(-1.5, rel=REL)
    # total variation of 10 periods of a sine of amplitude 1.5 sampled at its peaks: 10 * 4 * 1.5,
    # less the last quarter-swing's final sample short of 0 (the run ends one sample before 2 s)
    assert m["u_tv"] == pytest.approx(60.0 - 1.5 * math.sin(2 * math.pi / 2000), rel=REL)


def test_control_metrics_of_a_staircase(belt):
    exp, res, *_ = belt
    m = compute_metrics(res, exp)
    assert m["u_rms"] == pytest.approx(math.sqrt(sum(x * x for x in LEVELS) / len(LEVELS)), rel=REL)
    assert m["u_max"] == 4.0                 # max |u|, the negative level
    assert m["u_min_value"] == -4.0
    assert m["u_max_value"] == 3.0
    assert m["u_tv"] == 2.0 + 6.0 + 7.0      # |0 -> 2| + |2 -> -4| + |-4 -> 3|


def test_weight_metrics_final_value_and_range_over_the_last_half_second(belt):
    exp, res, t, *_ = belt
    m = compute_metrics(res, exp)
    assert WEIGHT_WINDOW == 0.5
    assert m["w_e_final"] == pytest.approx(1.0 + 3.0 * t[-1], rel=REL)
    assert m["w_e_range_last"] == pytest.approx(3.0 * 0.5, rel=REL)
    assert m["w_de_final"] == -2.5
    assert m["w_de_range_last"] == 0.0       # the large swing before t = 1 s is outside the window
    assert m["w_0_final"] == -0.75
    assert m["w_0_range_last"] == 1.0


# --- the piezo channels are judged from t_metrics on ---------------------------------------
def test_piezo_metrics_start_at_t_metrics():
    exp = get_experiment("piezo-sine")
    assert exp.t_metrics == 0.3 and [c.label for c in exp.channels] == ["x", "F"]
    n = 20000                                        # t = 0 ... 1.9999 s
    t = _grid(n)
    after = t >= exp.t_metrics - 1e-12
    k0 = int(np.argmax(after))
    assert k0 == 3000 and (n - k0) % 1000 == 0      # 17 whole periods of 10 Hz after t_metrics
    ph = 2 * np.pi * 10.0 * (t - t[k0])
    A_x, A_F = 3e-6, 4.0
    e_x = np.where(after, A_x * np.sin(ph), 1e-3)   # the hold phase: a large error that must not count
    b_F = -1.0                                       # an offset: the largest |e_F| is the negative peak
    e_F = np.where(after, b_F + A_F * np.cos(ph), -50.0)
    V1 = np.where(after, 20.0, 140.0)
    V2 = np.where(after, np.where(np.arange(n) % 2 == 0, -3.0, 4.0), -30.0)
    x_ref, F_ref = 15e-6 + 0 * t, 35.0 + 0 * t
    cols = {"PositionRef.y": x_ref, "PiezoPair.x1_true": x_ref - e_x, "ForceRef.y": F_ref,
            "PiezoPair.F_true": F_ref - e_F, "MadalineSmc.V1": V1, "MadalineSmc.V2": V2}
    cols.update({col: np.full(n, i + 0.5) for i, (_, col) in enumerate(exp.weights)})
    m = compute_metrics(_result(t, cols), exp)
    assert m["x_rms"] == pytest.approx(A_x / math.sqrt(2), rel=REL)
    assert m["F_rms"] == pytest.approx(math.sqrt(b_F ** 2 + A_F ** 2 / 2), rel=REL)
    assert m["x_max"] == pytest.approx(A_x, rel=REL)
    assert m["F_max"] == pytest.approx(A_F - b_F, rel=REL)   # |b_F - A_F| at cos = -1 (k - k0 = 50)
    assert m["V1_rms"] == 20.0 and m["V1_max"] == 20.0 and m["V1_tv"] == 0.0
    assert m["V1_min_value"] == 20.0 and m["V1_max_value"] == 20.0
    assert m["V2_rms"] == pytest.approx(math.sqrt((9.0 + 16.0) / 2), rel=REL)
    assert m["V2_max"] == 4.0 and m["V2_min_value"] == -3.0 and m["V2_max_value"] == 4.0
    assert m["V2_tv"] == 7.0 * (n - k0 - 1)          # n - k0 samples after t_metrics, all jumps of 7
    # the steady-state window, t >= 1.9999 - 0.2 s: samples 17999 ... 19999 (2 periods and one
    # sample); mean |A sin| there by a plain loop, and close to the continuous 2 A / pi
    ks = range(17999, 20000)
    want_x = math.fsum(abs(A_x * math.sin(2 * math.pi * 10.0 * (k - 3000) * DT)) for k in ks) / len(ks)
    want_F = math.fsum(abs(b_F + A_F * math.cos(2 * math.pi * 10.0 * (k - 3000) * DT)) for k in ks) / len(ks)
    assert m["x_ss"] == pytest.approx(want_x, rel=1e-9)
    assert m["F_ss"] == pytest.approx(want_F, rel=1e-9)
    assert m["x_ss"] == pytest.approx(2 * A_x / math.pi, rel=1e-3)
    for i, (label, _) in enumerate(exp.weights):
        assert m[f"{label}_final"] == i + 0.5 and m[f"{label}_range_last"] == 0.0


# --- step response (belt-pulse's columns) --------------------------------------------------
def _pulse_result(exp, y_step, sigma_step, n=20000, measured_sigma=None):
    """belt-pulse columns: y(t) = y_step(t - t_on) inside (t_on, t_off), 0 elsewhere.

    The true-state sigma, (dy_ref - dy_true) + C (y_ref - y), is sigma_step: dy_ref = 0 and
    dy_true = C e - sigma (not the derivative of y: the metrics take the columns as given).
    The controller's sigma column is measured_sigma (default: the same as the true one).
    """
    spec = exp.step_response
    C = spec.sliding_C(exp.parameters)
    t = _grid(n)
    inside = (t > spec.t_on + 1e-12) & (t < spec.t_off - 1e-12)
    tau = np.where(inside, t - spec.t_on, 0.0)
    y = np.where(inside, y_step(tau), 0.0)
    sigma = np.where(inside, sigma_step(tau), 0.0)
    y_ref = np.where(inside, spec.amplitude, 0.0)
    z = np.zeros(n)
    measured = sigma if measured_sigma is None else np.where(inside, measured_sigma(tau), 0.0)
    return _result(t, {"Trajectory.y": y_ref, "BeltDrive.y_true": y, "Trajectory.dy": z,
                       "BeltDrive.dy_true": C * (y_ref - y) - sigma, "AdalineSmc.u": z,
                       "AdalineSmc.w_e": z, "AdalineSmc.w_de": z, "AdalineSmc.w_0": z,
                       "AdalineSmc.sigma": measured})


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_first_order_step_settles_at_tau_ln_50_without_overshoot(sign):
    exp = get_experiment("belt-pulse")
    exp = replace(exp, step_response=replace(exp.step_response, amplitude=sign * 1e-3))
    A, tau = exp.step_response.amplitude, 0.01
    res = _pulse_result(exp, lambda s: A * (1 - np.exp(-s / tau)), lambda s: A * np.exp(-s / tau))
    m = compute_metrics(res, exp)
    t_settle = tau * math.log(50.0)                 # |y - A| = 0.02 |A| exactly here: 0.03912 s
    assert 0.0391 < t_settle < 0.0392
    assert m["settling_time_2pct"] == pytest.approx(0.0392, abs=1e-12)   # first sample inside for good
    assert m["overshoot"] == 0.0


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_underdamped_step_overshoot_is_exp_minus_zeta_pi_over_root(sign):
    exp = get_experiment("belt-pulse")
    exp = replace(exp, step_response=replace(exp.step_response, amplitude=sign * 1e-3))
    A, zeta, t_peak = exp.step_response.amplitude, 0.3, 0.05     # the peak is a sample (k = 500)
    wd = math.pi / t_peak
    wn = wd / math.sqrt(1 - zeta ** 2)

    def y(s):
        return A * (1 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta / math.sqrt(1 - zeta ** 2)
                                                  * np.sin(wd * s)))

    res = _pulse_result(exp, y, lambda s: A * np.cos(wd * s) * np.exp(-zeta * wn * s))
    m = compute_metrics(res, exp)
    assert m["overshoot"] == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)), rel=1e-9)
    # settling: the last sample outside the 2 % band, independently by a plain loop
    tt = np.arange(1, 10000) * DT
    last_out = max(i for i, s in enumerate(tt) if abs(y(s) - A) > 0.02 * abs(A))
    assert m["settling_time_2pct"] == pytest.approx(tt[last_out + 1], abs=1e-12)
    # envelope bound: settled once e^(-zeta wn t) / sqrt(1 - zeta^2) <= 0.02
    assert m["settling_time_2pct"] <= math.log(50 / math.sqrt(1 - zeta ** 2)) / (zeta * wn) + DT
    # sigma = A cos(wd t) e^(..) changes sign first at t = t_peak / 2 = 0.025 s (a sample, cos ~ 0):
    # the first sample with the other sign is the one after the zero, or the zero itself
    assert m["t_reach_sigma"] == pytest.approx(0.0251, abs=1.5e-4)
    assert m["t_reach_sigma"] >= 0.025 - 1e-12


def test_t_reach_sigma_and_sliding_share_of_a_known_sigma():
    exp = get_experiment("belt-pulse")
    spec = exp.step_response
    n_in = int(round((spec.t_off - spec.t_on) / DT)) - 1        # samples strictly inside the pulse: 9999
    S0 = 0.4

    def sigma(s):
        j = np.rint(s / DT).astype(int)                          # sample number after t_on, 1 ... 9999
        out = np.where(j < 200, S0 * (1 - j / 400.0),             # S0 down to 0.5 S0, positive
                       np.where(j < 250, -0.3 * S0,               # first sign change at j = 200: 50 outside
                                np.where(j % 2 == 0, 0.1 * S0, -0.1 * S0)))  # then inside the 20 % band
        return out

    res = _pulse_result(exp, lambda s: spec.amplitude * (1 - np.exp(-s / 0.01)), sigma)
    m = compute_metrics(res, exp)
    assert m["t_reach_sigma"] == pytest.approx(200 * DT, abs=1e-12)
    n_after = n_in - 200 + 1                                     # j = 200 ... 9999
    assert m["sliding_share"] == pytest.approx((n_after - 50) / n_after, rel=1e-12)


def test_undefined_step_metrics_are_nan_with_a_reason():
    exp = get_experiment("belt-pulse")
    A = exp.step_response.amplitude
    # never settles (stays at half the step), sigma never changes sign
    res = _pulse_result(exp, lambda s: 0.5 * A + 0 * s, lambda s: 1.0 + 0 * s)
    reasons = {}
    m = compute_metrics(res, exp, reasons)
    assert math.isnan(m["settling_time_2pct"]) and "not settled" in reasons["settling_time_2pct"]
    assert math.isnan(m["t_reach_sigma"]) and "sign" in reasons["t_reach_sigma"]
    assert m["sliding_share"] == 0.0 and m["overshoot"] == 0.0
    # the run ends before the step
    short = _pulse_result(exp, lambda s: A + 0 * s, lambda s: 1.0 + 0 * s, n=500)
    reasons = {}
    sm = step_metrics(short, exp, reasons)
    assert all(math.isnan(v) for v in sm.values()) and "before the step" in reasons["overshoot"]
    safe = json_safe(sm, reasons)
    assert safe["overshoot"] is None and "before the step" in safe["overshoot_reason"]
    # zero height
    flat = replace(exp, step_response=replace(exp.step_response, amplitude=0.0))
    reasons = {}
    sm = step_metrics(res, flat, reasons)
    assert all(math.isnan(v) for v in sm.values()) and "zero height" in reasons["settling_time_2pct"]


def test_a_response_inside_the_band_from_the_first_sample_settles_there():
    exp = get_experiment("belt-pulse")
    A = exp.step_response.amplitude
    res = _pulse_result(exp, lambda s: 1.01 * A + 0 * s, lambda s: -1.0 + 0 * s)
    m = compute_metrics(res, exp)
    assert m["settling_time_2pct"] == pytest.approx(DT, abs=1e-12)
    assert m["overshoot"] == pytest.approx(0.01, rel=1e-9)


def test_non_finite_samples_give_nan_with_a_reason():
    exp = get_experiment("belt-sigmoid")
    t = _grid(100)
    z = np.zeros(100)
    u = z.copy()
    u[50] = np.nan
    res = _result(t, {"Trajectory.y": z, "BeltDrive.y_true": z, "AdalineSmc.u": u,
                      "AdalineSmc.w_e": z, "AdalineSmc.w_de": z, "AdalineSmc.w_0": z})
    reasons = {}
    m = compute_metrics(res, exp, reasons)
    assert math.isnan(m["u_rms"]) and "not all finite" in reasons["u_rms"]
    assert m["e_rms"] == 0.0 and "e_rms" not in reasons


def test_reaching_is_judged_on_the_true_state_and_the_measured_sigma_reported_beside_it():
    exp = get_experiment("belt-pulse")
    A = exp.step_response.amplitude
    # true sigma: positive until 30 ms (sample 300), then negative; the controller's sigma
    # (quantised) flips at 2.5 ms already
    res = _pulse_result(exp, lambda s: A * (1 - np.exp(-s / 0.01)),
                        lambda s: np.where(np.rint(s / DT) < 300, 1.0, -0.05),
                        measured_sigma=lambda s: np.where(np.rint(s / DT) < 25, 1.0, -0.05))
    m = compute_metrics(res, exp)
    assert m["t_reach_sigma"] == pytest.approx(300 * DT, abs=1e-12)
    assert m["t_reach_sigma_measured"] == pytest.approx(25 * DT, abs=1e-12)
    assert m["sliding_share"] == 1.0


def test_the_judged_sliding_line_follows_the_experiments_C():
    base = get_experiment("belt-pulse")
    A, tau, b = base.step_response.amplitude, 0.1, 5e-3
    for C in (10.0, 30.0):
        exp = base.with_parameters({"AdalineSmc.C": C})
        assert exp.step_response.sliding_C(exp.parameters) == C
        # e = A exp(-t/tau), dy_true = b: sigma_true = C e - b, zero at t* = tau ln(C A / b)
        res = _pulse_result(exp, lambda s: A * (1 - np.exp(-s / tau)), lambda s: 0 * s)
        inside = res["Trajectory.y"] != 0.0
        res.data[:, res.names.index("BeltDrive.dy_true")] = np.where(inside, b, 0.0)
        t_star = tau * math.log(C * A / b)
        m = compute_metrics(res, exp)
        assert t_star <= m["t_reach_sigma"] <= t_star + DT + 1e-12


def test_a_sigma_exactly_zero_right_after_the_step_is_not_a_sign_change():
    exp = get_experiment("belt-pulse")
    A = exp.step_response.amplitude
    j = lambda s: np.rint(s / DT)  # noqa: E731
    res = _pulse_result(exp, lambda s: A * (1 - np.exp(-s / 0.01)),
                        lambda s: np.where(j(s) < 3, 0.0, np.where(j(s) < 100, 0.5, -0.01)))
    m = compute_metrics(res, exp)
    assert m["t_reach_sigma"] == pytest.approx(100 * DT, abs=1e-12)
    # all zero: on the line from the start
    res = _pulse_result(exp, lambda s: A * (1 - np.exp(-s / 0.01)), lambda s: 0 * s)
    m = compute_metrics(res, exp)
    assert m["t_reach_sigma"] == 0.0 and m["sliding_share"] == 1.0


# --- mutation audit (scripts/mutation.py metrics --fast) ------------------------------------
def test_the_reasons_name_the_times_they_speak_of():
    exp = get_experiment("belt-pulse")
    A = exp.step_response.amplitude
    j = lambda s: np.rint(s / DT)  # noqa: E731
    res = _pulse_result(exp, lambda s: 0.5 * A + 0 * s, lambda s: 1.0 + 0 * s, n=5000,
                        measured_sigma=lambda s: 1.0 + 0 * s)
    reasons = {}
    compute_metrics(res, exp, reasons)
    last = res.time[-1]                                           # 0.4999 s: the step window's end
    assert reasons["settling_time_2pct"] == ("the response has not settled within 2 % of the step by the end of "
                                             f"the step window (t = {last:g} s)")
    assert reasons["t_reach_sigma"] == f"sigma has not changed sign after the step by the end of the step window (t = {last:g} s)"
    assert reasons["t_reach_sigma_measured"] == ("the controller's sigma has not changed sign after the step by the "
                                                 f"end of the step window (t = {last:g} s)")
    short = _pulse_result(exp, lambda s: A + 0 * s, lambda s: 1.0 + 0 * s, n=500)
    reasons = {}
    step_metrics(short, exp, reasons)
    assert reasons["overshoot"] == "the run ended (t = 0.0499 s) before the step at t_on = 0.1 s"
    # a negative step that the run does not reach is not a step "of zero height"
    neg = replace(exp, step_response=replace(exp.step_response, amplitude=-1e-3))
    reasons = {}
    step_metrics(short, neg, reasons)
    assert "before the step" in reasons["overshoot"]


def test_the_step_metrics_keys_with_and_without_the_controllers_sigma():
    exp = get_experiment("belt-pulse")
    A = exp.step_response.amplitude
    res = _pulse_result(exp, lambda s: A * (1 - np.exp(-s / 0.01)), lambda s: np.where(s < 0.01, 1.0, -0.1))
    assert set(step_metrics(res, exp)) == {"overshoot", "settling_time_2pct", "t_reach_sigma", "sliding_share",
                                            "t_reach_sigma_measured"}
    no_sigma = replace(exp, step_response=replace(exp.step_response, sigma="Pid.sigma"))
    assert set(step_metrics(res, no_sigma)) == {"overshoot", "settling_time_2pct", "t_reach_sigma", "sliding_share"}
    flat = replace(exp, step_response=replace(exp.step_response, amplitude=0.0))
    assert set(step_metrics(res, flat)) == set(step_metrics(res, exp))
    # the controller's sigma exactly 0 throughout: on the line from the start
    zero = _pulse_result(exp, lambda s: A * (1 - np.exp(-s / 0.01)), lambda s: np.where(s < 0.01, 1.0, -0.1),
                         measured_sigma=lambda s: 0 * s)
    assert step_metrics(zero, exp)["t_reach_sigma_measured"] == 0.0


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_reaching_and_sliding_share_for_either_sign_of_the_initial_sigma(sign):
    exp = get_experiment("belt-pulse")
    A = exp.step_response.amplitude
    S0 = sign * 0.4
    j = lambda s: np.rint(s / DT)  # noqa: E731
    # sigma: S0 at the first sample after the step, the other sign from the second on (a crossing at
    # once), within 20 % of |S0| from sample 100 on (0.15 |S0|: outside 20 % of any later value)
    res = _pulse_result(exp, lambda s: A * (1 - np.exp(-s / 0.01)),
                        lambda s: np.where(j(s) < 2, S0, np.where(j(s) < 100, -0.5 * S0, -0.15 * S0)))
    m = compute_metrics(res, exp)
    assert m["t_reach_sigma"] == pytest.approx(2 * DT, abs=1e-12)
    n_after = 9999 - 2 + 1
    assert m["sliding_share"] == pytest.approx((n_after - 98) / n_after, rel=1e-12)


def test_one_sample_gives_no_metrics():
    exp = get_experiment("belt-sigmoid")
    one = _result(_grid(1), {"Trajectory.y": [1e-3], "BeltDrive.y_true": [0.0], "AdalineSmc.u": [1.0],
                             "AdalineSmc.w_e": [0.0], "AdalineSmc.w_de": [0.0], "AdalineSmc.w_0": [0.0]})
    assert compute_metrics(one, exp) == {}


def test_two_samples_are_enough_for_the_tracking_metrics():
    exp = get_experiment("belt-sigmoid")
    t = _grid(2)
    m = compute_metrics(_result(t, {"Trajectory.y": [0.0, 1e-3], "BeltDrive.y_true": [0.0, 0.0],
                                    "AdalineSmc.u": [0.0, 1.0], "AdalineSmc.w_e": [0.0, 0.0],
                                    "AdalineSmc.w_de": [0.0, 0.0], "AdalineSmc.w_0": [0.0, 0.5]}), exp)
    assert m["e_max"] == 1e-3 and m["e_rms"] == pytest.approx(1e-3 / math.sqrt(2), rel=1e-12)
    assert m["u_tv"] == 1.0 and m["w_0_final"] == 0.5


def test_json_safe_replaces_non_finite_numbers_in_lists_only():
    assert json_safe([1.0, math.nan, 2, math.inf, "x"]) == [1.0, None, 2, None, "x"]
    assert json_safe({"a": [math.nan, 3.0]}) == {"a": [None, 3.0]}


def test_a_step_spec_with_one_rate_column_is_refused():
    from cosim.systems.experiments import StepSpec

    with pytest.raises(ValueError, match="rate_reference and rate_output go together"):
        StepSpec(0.1, 1.1, 1e-3, "AdalineSmc.sigma", rate_reference="Trajectory.dy")
