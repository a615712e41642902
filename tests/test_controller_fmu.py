"""The controller FMUs against the plain-Python law, and their sampling."""

from __future__ import annotations

import numpy as np
import pytest

from controller_fmu.smc import SlidingModeNeuroController, VelocityEstimator
from tests.fmu_helpers import drive

N = 400


@pytest.fixture(scope="module")
def recorded_inputs():
    """A reference, its derivative and a noisy quantised measurement, as recorded in a loop."""
    rng = np.random.default_rng(7)
    t = np.arange(N) * 1e-4
    y_ref = 1e-3 * np.sin(2 * np.pi * 5 * t)
    dy_ref = 1e-3 * 2 * np.pi * 5 * np.cos(2 * np.pi * 5 * t)
    y = np.floor((y_ref + rng.normal(0, 2e-5, N)) / 4e-6) * 4e-6
    return {"y_ref": y_ref, "dy_ref": dy_ref, "y": y}


PARAMS = {"C": 12.0, "D": 180.0, "eta": 3e-5, "GB": 70.0, "u_max": 2.0, "f_velocity": 400.0}
OUTS = ["u", "sigma", "sigma_dot", "E", "w_e", "w_de", "w_0"]


def plain_law(inputs, p):
    law = SlidingModeNeuroController([[p["C"], 1.0]], p["GB"], p["D"], p["eta"], 1e-4,
                                     u_min=-p["u_max"], u_max=p["u_max"])
    vel = VelocityEstimator(1e-4, p["f_velocity"])
    out = {k: [] for k in OUTS}
    for y_ref, dy_ref, y in zip(inputs["y_ref"], inputs["dy_ref"], inputs["y"]):
        u = law.step((y_ref - y, dy_ref - vel.step(y)))[0]
        for k, v in zip(OUTS, (u, law.sigma[0], law.sigma_dot[0], law.E, law.W[0][0], law.W[0][1], law.w0[0])):
            out[k].append(v)
    return {k: np.array(v) for k, v in out.items()}


def test_adaline_fmu_equals_the_plain_law(fmus, recorded_inputs):
    got = drive(fmus["AdalineSmc"], recorded_inputs, OUTS, PARAMS)
    want = plain_law(recorded_inputs, PARAMS)
    assert np.abs(want["u"]).max() > 0.01          # the run exercised the law
    for k in OUTS:
        np.testing.assert_allclose(got[k], want[k], rtol=0, atol=1e-12 * max(1.0, np.abs(want[k]).max()),
                                   err_msg=k)


def test_madaline_with_one_channel_equals_adaline(fmus, recorded_inputs):
    a = drive(fmus["AdalineSmc"], recorded_inputs, ["u", "sigma", "w_e", "w_de", "w_0"], PARAMS)
    mparams = {"m": 1, "C": PARAMS["C"], "D": PARAMS["D"], "eta_x": PARAMS["eta"], "GB_x": PARAMS["GB"],
               "V_min": -PARAMS["u_max"], "V_max": PARAMS["u_max"], "f_velocity": PARAMS["f_velocity"]}
    inputs = {"x_ref": recorded_inputs["y_ref"], "dx_ref": recorded_inputs["dy_ref"], "x": recorded_inputs["y"]}
    m = drive(fmus["MadalineSmc"], inputs, ["V1", "sigma_x", "w_x_e", "w_x_de", "w_x_0"], mparams)
    for ka, km in (("u", "V1"), ("sigma", "sigma_x"), ("w_e", "w_x_e"), ("w_de", "w_x_de"), ("w_0", "w_x_0")):
        np.testing.assert_allclose(m[km], a[ka], rtol=0, atol=1e-12 * max(1.0, np.abs(a[ka]).max()), err_msg=km)


def test_a_step_of_half_ts_samples_every_other_step(fmus, recorded_inputs):
    """h = Ts/2: u changes only at the sample instants and equals the h = Ts run there."""
    fast = {k: np.repeat(v, 2) for k, v in recorded_inputs.items()}
    half = drive(fmus["AdalineSmc"], fast, ["u"], PARAMS, step=0.5e-4)["u"]
    full = drive(fmus["AdalineSmc"], recorded_inputs, ["u"], PARAMS)["u"]
    np.testing.assert_array_equal(half[0::2], full)
    np.testing.assert_array_equal(half[1::2], full)     # held between samples


def test_a_step_of_two_ts_computes_two_samples(fmus):
    """h = 2 Ts with held inputs: two updates per step, as the plain law with each input twice."""
    inputs = {"y_ref": np.full(50, 1e-3), "dy_ref": np.zeros(50), "y": np.zeros(50)}
    two = drive(fmus["AdalineSmc"], inputs, ["w_0"], PARAMS, step=2e-4)["w_0"]
    doubled = {k: np.repeat(v, 2) for k, v in inputs.items()}
    want = plain_law(doubled, PARAMS)["w_0"][1::2]
    np.testing.assert_allclose(two, want, rtol=1e-14)


# --- the FMUs against the law written out by hand (not the module they bundle) ----------------
HAND_IN = {"y_ref": np.array([1e-3, 1.2e-3, 1.5e-3, 1.4e-3, 1.0e-3, 0.6e-3]),
           "dy_ref": np.array([0.0, 2e-3, 3e-3, -1e-3, -4e-3, -4e-3]),
           "y": np.array([0.0, 1e-7, 3e-7, 6e-7, 8e-7, 8.5e-7])}
HAND_OUTS = ["u", "sigma", "sigma_dot", "E", "w_e", "w_de", "w_0", "e", "de"]
HAND_BASE = {"C": 12.0, "D": 180.0, "eta": 1e-5, "GB": 70.0, "u_max": 2.0, "Ts": 1e-4}


def hand_adaline(inputs, p):
    """AdalineSmc by hand: e = y_ref - y, de = dy_ref - v with v = (y(k) - y(k-1))/Ts (0 at
    k = 0), low-passed v(k) = a v(k-1) + (1 - a) v_raw, a = exp(-2 pi f_velocity Ts) when
    f_velocity > 0, sigma = C e + de, s = sigma_dot + D sigma + mu sign(sigma),
    grad = eta GB s g'(n_before), 0 with anti-windup when n_before is at a limit and grad points
    outwards; w_e += grad e / N_e^2 - leak Ts w_e, w_de likewise with N_de, w_0 += grad,
    u = g(n_after) limited to +-u_max; g = n or u_max tanh(n/u_max)."""
    C, D, eta, GB, Ts, u_max = (p[k] for k in ("C", "D", "eta", "GB", "Ts", "u_max"))
    mu, tanh_act = p.get("mu", 0.0), p.get("activation", 0) == 1
    N_e, N_de, leak = p.get("N_e", 1.0), p.get("N_de", 1.0), p.get("leak", 0.0)
    a = np.exp(-2 * np.pi * p["f_velocity"] * Ts) if p.get("f_velocity", 0.0) > 0 else 0.0
    we, wde, w0 = p.get("w_e_init", 0.0), p.get("w_de_init", 0.0), p.get("w_0_init", 0.0)
    out = {k: [] for k in HAND_OUTS}
    y_prev = sigma_prev = None
    v = 0.0
    for y_ref, dy_ref, y in zip(inputs["y_ref"], inputs["dy_ref"], inputs["y"]):
        v = a * v + (1 - a) * (0.0 if y_prev is None else (y - y_prev) / Ts)
        e, de = y_ref - y, dy_ref - v
        sigma = C * e + de
        sd = 0.0 if sigma_prev is None else (sigma - sigma_prev) / Ts
        y_prev, sigma_prev = y, sigma
        s = sd + D * sigma + (mu * np.sign(sigma) if mu else 0.0)
        grad = eta * GB * s
        n_before = we * e + wde * de + w0
        if tanh_act:
            grad *= 1.0 - np.tanh(n_before / u_max) ** 2
        elif p.get("anti_windup") and ((grad > 0 and n_before >= u_max) or (grad < 0 and n_before <= -u_max)):
            grad = 0.0
        we = we + grad * e / N_e ** 2 - leak * Ts * we
        wde = wde + grad * de / N_de ** 2 - leak * Ts * wde
        w0 = w0 + grad
        n = we * e + wde * de + w0
        u = u_max * np.tanh(n / u_max) if tanh_act else n
        u = min(max(u, -u_max), u_max)
        for k, val in zip(HAND_OUTS, (u, sigma, sd, 0.5 * s * s, we, wde, w0, e, de)):
            out[k].append(val)
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("extra", [
    {}, {"w_e_init": 150.0}, {"w_de_init": 40.0}, {"w_0_init": -0.3}, {"mu": 0.8},
    {"activation": 1, "w_0_init": 1.0}, {"activation": 1, "u_max": 0.05},
    {"N_e": 2e-3}, {"N_de": 0.05}, {"leak": 400.0, "w_de_init": 40.0}, {"f_velocity": 300.0},
    {"anti_windup": True},
], ids=lambda d: ",".join(f"{k}={v}" for k, v in d.items()) or "defaults")
def test_adaline_fmu_equals_the_law_by_hand(fmus, extra):
    p = {**HAND_BASE, **extra}
    got = drive(fmus["AdalineSmc"], HAND_IN, HAND_OUTS, p)
    want = hand_adaline(HAND_IN, p)
    assert np.abs(want["u"]).max() < p["u_max"]            # the limit does not hide the law
    for k in HAND_OUTS:
        np.testing.assert_allclose(got[k], want[k], rtol=1e-12, atol=1e-18, err_msg=k)
    if extra and extra != {"anti_windup": True}:           # the parameter changes what the law says
        base = hand_adaline(HAND_IN, HAND_BASE)
        assert np.abs(want["u"] - base["u"]).max() > 1e-3 * np.abs(base["u"]).max()


def test_adaline_fmu_first_sample_by_hand(fmus):
    """k = 0, zero weights: sigma = C e, s = D C e, w_0 = eta GB D C e, u = w_0 (e^2 + 1)."""
    got = drive(fmus["AdalineSmc"], {"y_ref": [1e-1], "dy_ref": [0.0], "y": [0.0]}, ["u", "w_0", "w_e"], HAND_BASE)
    w0 = 1e-5 * 70.0 * 180.0 * 12.0 * 1e-1                   # = 0.1512
    assert w0 == pytest.approx(0.1512, rel=1e-12)
    assert got["w_0"][0] == pytest.approx(0.1512, rel=1e-12)
    assert got["w_e"][0] == pytest.approx(0.1512 * 1e-1, rel=1e-12)
    assert got["u"][0] == pytest.approx(0.1512 * (1.0 + 1e-2), rel=1e-12)


# unit-scale numbers (the FMU does not care about the piezo's magnitudes): every term of the
# update, couplings included, is of the same order
MIMO_IN = {"x_ref": np.array([1e-2, 1.1e-2, 1.2e-2, 1.25e-2, 1.2e-2]),
           "dx_ref": np.array([0.0, 1e-2, 1e-2, 5e-3, -5e-3]),
           "x": np.array([0.0, 1e-7, 3e-7, 4e-7, 4.5e-7]),
           "F_ref": np.array([0.1, 0.12, 0.14, 0.15, 0.15]),
           "F": np.array([0.0, 0.001, 0.003, 0.006, 0.01])}
MIMO_W = ["w_x_e", "w_x_de", "w_x_eF", "w_x_0", "w_F_e", "w_F_de", "w_F_eF", "w_F_0"]
MIMO_OUTS = ["V1", "V2", "sigma_x", "sigma_F", "E"] + MIMO_W
MIMO_P = {"m": 2, "C": 20.0, "D": 50.0, "eta_x": 2e-5, "eta_F": 7e-5, "GB_x": 2.0, "GB_F": 1.5,
          "GB_xV2": 0.4, "GB_FV1": -0.7, "Ts": 1e-4, "V_min": -1e3, "V_max": 1e3}


def hand_madaline(inputs, p):
    """MadalineSmc (m = 2) by hand: e_t = [e_x, de_x, e_F], sigma = [C e_x + de_x, e_F],
    GB = [[GB_x, GB_xV2], [GB_FV1, GB_F]] (column c: the effect of V_c), output c learns with
    eta_c (s_x GB[0][c] + s_F GB[1][c])."""
    Ts, C, D = p["Ts"], p["C"], p["D"]
    GB = [[p["GB_x"], p["GB_xV2"]], [p["GB_FV1"], p["GB_F"]]]
    eta = [p["eta_x"], p["eta_F"]]
    inv_N2 = [1.0 / p.get(k, 1.0) ** 2 for k in ("N_x", "N_dx", "N_F")] + [1.0]
    W = [[0.0] * 4, [0.0] * 4]                   # [w_e, w_de, w_eF, w_0] per output
    out = {k: [] for k in MIMO_OUTS}
    x_prev = prev = None
    for x_ref, dx_ref, x, F_ref, F in zip(*(inputs[k] for k in ("x_ref", "dx_ref", "x", "F_ref", "F"))):
        v = 0.0 if x_prev is None else (x - x_prev) / Ts
        x_prev = x
        z = [x_ref - x, dx_ref - v, F_ref - F, 1.0]
        sig = [C * z[0] + z[1], z[2]]
        sd = [0.0, 0.0] if prev is None else [(sig[0] - prev[0]) / Ts, (sig[1] - prev[1]) / Ts]
        prev = sig
        s = [sd[0] + D * sig[0], sd[1] + D * sig[1]]
        V = []
        for c in range(2):
            grad = eta[c] * (s[0] * GB[0][c] + s[1] * GB[1][c])
            W[c] = [w + grad * zj * f for w, zj, f in zip(W[c], z, inv_N2)]
            V.append(sum(w * zj for w, zj in zip(W[c], z)))
        row = V + sig + [0.5 * (s[0] ** 2 + s[1] ** 2)] + W[0] + W[1]
        for k, val in zip(MIMO_OUTS, row):
            out[k].append(val)
    return {k: np.array(v) for k, v in out.items()}


def test_madaline_fmu_with_couplings_equals_the_law_by_hand(fmus):
    got = drive(fmus["MadalineSmc"], MIMO_IN, MIMO_OUTS, MIMO_P)
    want = hand_madaline(MIMO_IN, MIMO_P)
    assert np.abs(want["V1"]).max() < 1e3 and np.abs(want["V2"]).max() < 1e3      # inside the limits
    for k in MIMO_OUTS:
        np.testing.assert_allclose(got[k], want[k], rtol=1e-11, atol=1e-18 * max(1.0, np.abs(want[k]).max()),
                                   err_msg=k)
    # the couplings matter here: the same run with GB transposed or without couplings differs
    swapped = hand_madaline(MIMO_IN, {**MIMO_P, "GB_xV2": MIMO_P["GB_FV1"], "GB_FV1": MIMO_P["GB_xV2"]})
    plain = hand_madaline(MIMO_IN, {**MIMO_P, "GB_xV2": 0.0, "GB_FV1": 0.0})
    for other in (swapped, plain):
        for k in ("V1", "V2"):
            assert np.abs(other[k] - want[k]).max() > 1e-3 * np.abs(want[k]).max(), k


def test_madaline_fmu_with_normalised_inputs_equals_the_law_by_hand(fmus):
    p = {**MIMO_P, "N_x": 3e-3, "N_dx": 0.02, "N_F": 0.2}
    got = drive(fmus["MadalineSmc"], MIMO_IN, MIMO_OUTS, p)
    want = hand_madaline(MIMO_IN, p)
    for k in MIMO_OUTS:
        np.testing.assert_allclose(got[k], want[k], rtol=1e-11, atol=1e-18 * max(1.0, np.abs(want[k]).max()),
                                   err_msg=k)
    plain = hand_madaline(MIMO_IN, MIMO_P)
    for k in ("w_x_e", "w_F_de", "w_F_eF"):       # each scale reaches its own weights
        assert np.abs(plain[k] - want[k]).max() > 0.1 * np.abs(want[k]).max(), k


def test_adaline_fmu_anti_windup_stops_the_weights_at_the_limit(fmus):
    """A constant error the limited output cannot remove: without anti-windup w_0 integrates on
    for ever; with it the weights stop where the net input reaches u_max and u stays there."""
    n = 1000
    inputs = {"y_ref": np.full(n, 1e-3), "dy_ref": np.zeros(n), "y": np.zeros(n)}
    p = {**HAND_BASE, "u_max": 0.5}
    free = drive(fmus["AdalineSmc"], inputs, HAND_OUTS, p)
    held = drive(fmus["AdalineSmc"], inputs, HAND_OUTS, {**p, "anti_windup": True})
    want = hand_adaline(inputs, {**p, "anti_windup": True})
    for k in HAND_OUTS:
        np.testing.assert_allclose(held[k], want[k], rtol=1e-12, atol=1e-18, err_msg=k)
    n_held = held["w_e"] * 1e-3 + held["w_0"]     # de = 0 after the first sample
    k_sat = int(np.argmax(n_held >= 0.5))
    assert 0 < k_sat < n // 2
    assert np.all(np.diff(held["w_0"][k_sat + 1:]) == 0.0) and np.all(held["u"][k_sat:] == 0.5)
    assert n_held[-1] < 0.5 * (1 + 1e-2)          # stops within one step of the limit
    assert free["w_0"][-1] > 3 * held["w_0"][-1]  # the law as printed winds up
