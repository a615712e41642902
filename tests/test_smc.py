"""The control law in plain Python: sliding function, sign of the update, bias-path equivalence."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from controller_fmu.smc import SlidingModeNeuroController, VelocityEstimator, siso_sliding_row, sliding_matrix

finite = dict(allow_nan=False, allow_infinity=False)


def test_siso_sliding_row_is_binomial():
    assert siso_sliding_row(1, 5.0) == [1.0]
    assert siso_sliding_row(2, 10.0) == [10.0, 1.0]
    assert siso_sliding_row(4, 2.0) == [8.0, 12.0, 6.0, 1.0]   # (d/dt + 2)^3


def test_sliding_matrix_blocks():
    assert sliding_matrix((2, 1), 50.0) == [[50.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


@settings(max_examples=60, deadline=None)
@given(
    e=st.floats(-1e-2, 1e-2, **finite), de=st.floats(-1.0, 1.0, **finite),
    e_prev=st.floats(-1e-2, 1e-2, **finite), de_prev=st.floats(-1.0, 1.0, **finite),
    w=st.lists(st.floats(-100, 100, **finite), min_size=3, max_size=3),
)
def test_one_update_lowers_s_squared_for_the_nominal_plant(e, de, e_prev, de_prev, w):
    """u moves along -dE/du: with sigma_dot = a - GB u, the new u gives a smaller |s| than the old."""
    GB, D, C, Ts, eta = 63.0, 200.0, 10.0, 1e-4, 1e-6
    law = SlidingModeNeuroController([[C, 1.0]], GB, D, eta, Ts, w_init=[w[:2]], w0_init=[w[2]])
    law.step((e_prev, de_prev))
    W_before, w0_before = [list(r) for r in law.W], list(law.w0)
    u_new = law.step((e, de))[0]
    s = law.s[0]
    u_old = W_before[0][0] * e + W_before[0][1] * de + w0_before[0]   # old weights, same e_t
    # the nominal plant that produced the measured s with u_old: s(u) = s - GB (u - u_old)
    s_new = s - GB * (u_new - u_old)
    assume(abs(s) > 1e-6)           # below that, rounding decides the sign
    assert math.copysign(1.0, u_new - u_old) == math.copysign(1.0, GB * s)
    assert abs(s_new) < abs(s)
    # the flipped sign (the misprint the paper-notes warn of) would raise |s|
    s_flipped = s + GB * (u_new - u_old)
    assert abs(s_flipped) >= abs(s)


@settings(max_examples=60, deadline=None)
@given(
    errors=st.lists(st.tuples(st.floats(-1e-2, 1e-2, **finite), st.floats(-1.0, 1.0, **finite)),
                    min_size=1, max_size=60),
    C=st.floats(0.5, 100.0), D=st.floats(1.0, 1000.0), eta=st.floats(1e-7, 1e-4), GB=st.floats(1.0, 500.0),
)
def test_bias_path_is_a_fixed_pi_on_sigma(errors, C, D, eta, GB):
    """e-weights frozen at 0: u(k) = K (sigma(k) - sigma(0)) + K D Ts sum_{j<=k} sigma(j), K = eta GB / Ts."""
    Ts = 1e-4
    law = SlidingModeNeuroController([[C, 1.0]], GB, D, eta, Ts, adapt_e_weights=False)
    K = eta * GB / Ts
    sigmas = []
    for e, de in errors:
        u = law.step((e, de))[0]
        sigmas.append(C * e + de)
        expected = K * (sigmas[-1] - sigmas[0]) + K * D * Ts * math.fsum(sigmas)
        assert u == pytest.approx(expected, rel=1e-9, abs=1e-12)
        assert law.W == [[0.0, 0.0]]


def test_bias_path_is_a_pid_on_e():
    """Kd = K, Kp = K (C + D), Ki = K C D (continuous limit), checked on a ramp error."""
    C, D, eta, GB, Ts = 10.0, 200.0, 1e-5, 63.0, 1e-4
    K = eta * GB / Ts
    law = SlidingModeNeuroController([[C, 1.0]], GB, D, eta, Ts, adapt_e_weights=False)
    rate = 1e-3          # e(t) = rate t, e_dot = rate
    n = 2000
    for k in range(n + 1):
        u = law.step((rate * k * Ts, rate))[0]
    t = n * Ts
    pid = K * (C + D) * rate * t + K * C * D * rate * t * t / 2
    assert u == pytest.approx(pid, rel=2e-3)


def test_u_uses_the_weights_after_the_update():
    law = SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4)
    u = law.step((1e-3, 0.0))[0]
    W, w0 = law.W[0], law.w0[0]
    assert u == pytest.approx(W[0] * 1e-3 + W[1] * 0.0 + w0, rel=1e-15)
    assert w0 != 0.0 and W[0] != 0.0


def test_output_limit_and_tanh_activation():
    law = SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1.0, 1e-4, u_min=-2.0, u_max=2.0)
    assert law.step((1.0, 1.0))[0] == 2.0
    law = SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4, u_min=-2.0, u_max=2.0,
                                     activation="tanh")
    u = law.step((1e-2, 0.0))[0]
    # k = 0, zero weights: g' = 1, grad = eta GB D sigma, n = grad (e^2 + 1), u = 2 tanh(n / 2)
    grad = 1e-5 * 63.0 * 200.0 * (10.0 * 1e-2)
    assert u == pytest.approx(2.0 * math.tanh(grad * (1e-4 + 1.0) / 2.0), rel=1e-12)
    assert 0.0 < u < 2.0


def test_discontinuous_term_adds_mu_sign_sigma():
    a = SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4)
    b = SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4, mu=5.0)
    a.step((1e-3, 0.0))
    b.step((1e-3, 0.0))
    assert b.s[0] - a.s[0] == pytest.approx(5.0)


def test_state_round_trip_reproduces_the_future():
    rng = np.random.default_rng(1)
    inputs = rng.normal(size=(40, 3)) * [1e-3, 1e-2, 1.0]
    law = SlidingModeNeuroController(sliding_matrix((2, 1), 50.0), [[1.0, 0.1], [0.2, 2.0]], 400.0,
                                     [1e-4, 1e-5], 1e-4)
    for row in inputs[:20]:
        law.step(row)
    saved = law.get_state()
    first = [law.step(row) for row in inputs[20:]]
    law.set_state(saved)
    second = [law.step(row) for row in inputs[20:]]
    assert first == second


@pytest.mark.parametrize("kwargs, match", [
    (dict(eta=0.0), "eta"), (dict(D=-1.0), "D"), (dict(Ts=0.0), "Ts"), (dict(GB=0.0), "GB"),
    (dict(mu=-1.0), "mu"), (dict(activation="relu"), "activation"),
    (dict(activation="tanh"), "tanh"), (dict(e_scale=[1.0, 0.0]), r"e_scale\[1\] = 0.0 is out of range"),
    (dict(e_scale=[1.0, 2.0, 3.0]), "e_scale has 3 entries: must be a scalar or one per error input"),
    (dict(e_scale=math.nan), "e_scale"), (dict(leak=-1.0), "leak"),
])
def test_bad_parameters_are_named(kwargs, match):
    args = dict(G=[[10.0, 1.0]], GB=63.0, D=200.0, eta=1e-5, Ts=1e-4)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        SlidingModeNeuroController(**args)


def test_velocity_estimator_difference_and_filter():
    v = VelocityEstimator(1e-4)
    assert v.step(1.0) == 0.0                         # no previous sample
    assert v.step(1.0 + 1e-6) == pytest.approx(1e-2)
    f = VelocityEstimator(1e-4, 100.0)
    f.step(0.0)
    out = [f.step(1e-4 * (k + 1)) for k in range(2000)]   # unit ramp: v -> 1
    assert out[0] == pytest.approx(1.0 - math.exp(-2 * math.pi * 100 * 1e-4))
    assert out[-1] == pytest.approx(1.0, rel=1e-6)


@settings(max_examples=40, deadline=None)
@given(
    C=st.floats(0.1, 1e4), D=st.floats(0.1, 1e4), eta=st.floats(1e-9, 1.0), GB=st.floats(1e-3, 1e4),
    u_max=st.floats(0.1, 100.0), mu=st.floats(0.0, 10.0), f=st.floats(0.0, 5e3),
    seed=st.integers(0, 2**32 - 1),
)
def test_weights_and_outputs_stay_finite_under_bounded_inputs(C, D, eta, GB, u_max, mu, f, seed):
    rng = np.random.default_rng(seed)
    law = SlidingModeNeuroController([[C, 1.0]], GB, D, eta, 1e-4, mu=mu, u_min=-u_max, u_max=u_max)
    vel = VelocityEstimator(1e-4, f)
    for y_ref, y in rng.uniform(-1.0, 1.0, size=(300, 2)):
        e_t = (y_ref - y, -vel.step(y))
        u = law.step(e_t)[0]
        assert abs(u) <= u_max
        # not just inside the limits: the clipped net input of the weights after the update
        net = law.W[0][0] * e_t[0] + law.W[0][1] * e_t[1] + law.w0[0]
        assert u == min(max(net, -u_max), u_max)
    assert all(math.isfinite(x) for x in law.get_state())


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), mu=st.sampled_from([0.0, 3.0]), activation=st.sampled_from(["linear", "tanh"]),
       adapt=st.booleans(), scaled=st.booleans(), anti_windup=st.booleans(), leak=st.sampled_from([0.0, 5.0]))
def test_the_one_output_fast_path_equals_the_general_law_bit_for_bit(seed, mu, activation, adapt, scaled,
                                                                   anti_windup, leak):
    rng = np.random.default_rng(seed)
    args = dict(G=[[10.0, 1.0]], GB=63.0, D=200.0, eta=1e-5, Ts=1e-4)
    kw = dict(mu=mu, activation=activation, u_min=-6.6, u_max=6.6, adapt_e_weights=adapt,
              w_init=[[1.0, -2.0]], w0_init=[0.3], e_scale=[3e-3, 0.05] if scaled else 1.0,
              anti_windup=anti_windup, leak=leak)
    fast, general = SlidingModeNeuroController(**args, **kw), SlidingModeNeuroController(**args, **kw)
    for e_t in rng.normal(size=(200, 2)) * [1e-3, 1e-2]:
        assert fast.step(e_t) == general._step_general(e_t)
    assert fast.get_state() == general.get_state()


# --- the update law against a hand derivation --------------------------------------------------
def _hand_madaline(inputs, C, GB, D, eta, Ts, mu=0.0, u_max=None):
    """The paper's law for m = 2, e_t = [e_x, de_x, e_F], written out channel by channel.

    sigma_x = C e_x + de_x, sigma_F = e_F; sigma_dot by backward difference (0 at k = 0);
    s_i = sigma_dot_i + D_i sigma_i + mu sigma_i / ||sigma||; GB[r][c] is the effect of output c
    on sigma_r, so output c's update is eta_c g_c' (s_x GB[0][c] + s_F GB[1][c]);
    g = identity (u_max None) or u_max tanh(n / u_max), g' taken at the net input before the update;
    u from the weights after the update.
    """
    Wx, WF = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    bx, bF = 0.0, 0.0
    prev = None
    rows = []
    for e_x, de_x, e_F in inputs:
        sx, sF = C * e_x + de_x, e_F
        if prev is None:
            dsx = dsF = 0.0
        else:
            dsx, dsF = (sx - prev[0]) / Ts, (sF - prev[1]) / Ts
        prev = (sx, sF)
        s_x, s_F = dsx + D[0] * sx, dsF + D[1] * sF
        norm = math.hypot(sx, sF)
        if mu and norm > 0:
            s_x, s_F = s_x + mu * sx / norm, s_F + mu * sF / norm
        gx = eta[0] * (s_x * GB[0][0] + s_F * GB[1][0])       # V1: column 1 of GB
        gF = eta[1] * (s_x * GB[0][1] + s_F * GB[1][1])       # V2: column 2 of GB
        if u_max is not None:
            nx = Wx[0] * e_x + Wx[1] * de_x + Wx[2] * e_F + bx
            nF = WF[0] * e_x + WF[1] * de_x + WF[2] * e_F + bF
            gx *= 1 - math.tanh(nx / u_max[0]) ** 2
            gF *= 1 - math.tanh(nF / u_max[1]) ** 2
        Wx = [Wx[0] + gx * e_x, Wx[1] + gx * de_x, Wx[2] + gx * e_F]
        WF = [WF[0] + gF * e_x, WF[1] + gF * de_x, WF[2] + gF * e_F]
        bx, bF = bx + gx, bF + gF
        nx = Wx[0] * e_x + Wx[1] * de_x + Wx[2] * e_F + bx
        nF = WF[0] * e_x + WF[1] * de_x + WF[2] * e_F + bF
        if u_max is not None:
            nx, nF = u_max[0] * math.tanh(nx / u_max[0]), u_max[1] * math.tanh(nF / u_max[1])
        rows.append(dict(u=[nx, nF], W=[list(Wx), list(WF)], w0=[bx, bF], sigma=[sx, sF],
                         sigma_dot=[dsx, dsF], s=[s_x, s_F], E=0.5 * (s_x ** 2 + s_F ** 2)))
    return rows


MIMO_E = [(2e-3, -1e-2, 0.5), (1.5e-3, 4e-2, -0.2), (-1e-3, 3e-2, 0.8), (2.5e-3, -2e-2, 0.1),
          (0.0, 1e-2, -0.4)]
MIMO_GB = [[2.0, 0.7], [-1.3, 3.0]]          # distinct, non-zero couplings: GB != GB^T


@pytest.mark.parametrize("mu, activation", [(0.0, "linear"), (0.6, "linear"), (0.0, "tanh")])
def test_madaline_update_with_couplings_equals_the_hand_derivation(mu, activation):
    C, D, eta, Ts = 20.0, [150.0, 80.0], [2e-3, 5e-4], 1e-3
    u_max = [0.05, 0.02] if activation == "tanh" else None
    kw = dict(u_min=[-u_max[0], -u_max[1]], u_max=u_max) if u_max else {}
    law = SlidingModeNeuroController(sliding_matrix((2, 1), C), MIMO_GB, D, eta, Ts, mu=mu,
                                     activation=activation, **kw)
    want = _hand_madaline(MIMO_E, C, MIMO_GB, D, eta, Ts, mu, u_max)
    transposed = _hand_madaline(MIMO_E, C, [list(r) for r in zip(*MIMO_GB)], D, eta, Ts, mu, u_max)
    for k, (e_t, w) in enumerate(zip(MIMO_E, want)):
        u = law.step(e_t)
        for name in ("sigma", "sigma_dot", "s"):
            assert getattr(law, name) == pytest.approx(w[name], rel=1e-12, abs=1e-15), (k, name)
        assert law.E == pytest.approx(w["E"], rel=1e-12)
        assert u == pytest.approx(w["u"], rel=1e-12, abs=1e-15), k
        for i in range(2):
            assert law.W[i] == pytest.approx(w["W"][i], rel=1e-12, abs=1e-18), (k, i)
        assert law.w0 == pytest.approx(w["w0"], rel=1e-12, abs=1e-18), k
    # the oracle tells GB from its transpose: the weights differ by far more than the tolerance
    assert abs(want[-1]["w0"][0] - transposed[-1]["w0"][0]) > 1e-3 * abs(want[-1]["w0"][0])
    assert abs(want[-1]["w0"][1] - transposed[-1]["w0"][1]) > 1e-3 * abs(want[-1]["w0"][1])


def test_madaline_first_sample_by_hand():
    """k = 0, numbers written out: sigma_dot = 0, s = D sigma, w_c0 = eta_c (s^T GB)_c."""
    law = SlidingModeNeuroController(sliding_matrix((2, 1), 20.0), MIMO_GB, [150.0, 80.0], [2e-3, 5e-4], 1e-3)
    u = law.step((2e-3, -1e-2, 0.5))
    # sigma = [20 * 2e-3 - 1e-2, 0.5] = [0.03, 0.5]; s = [150 * 0.03, 80 * 0.5] = [4.5, 40]
    assert law.s == pytest.approx([4.5, 40.0], rel=1e-12)
    g1 = 2e-3 * (4.5 * 2.0 + 40.0 * -1.3)          # = -0.086
    g2 = 5e-4 * (4.5 * 0.7 + 40.0 * 3.0)           # = 0.061575
    assert law.w0 == pytest.approx([-0.086, 0.061575], rel=1e-12)
    assert law.W[0] == pytest.approx([g1 * 2e-3, g1 * -1e-2, g1 * 0.5], rel=1e-12)
    assert law.W[1] == pytest.approx([g2 * 2e-3, g2 * -1e-2, g2 * 0.5], rel=1e-12)
    n2 = 2e-3 ** 2 + 1e-2 ** 2 + 0.5 ** 2 + 1.0    # |e_t|^2 + 1 (the bias input)
    assert u == pytest.approx([g1 * n2, g2 * n2], rel=1e-12)


def test_tanh_activation_and_its_derivative_in_the_update():
    """u = u_max tanh(n / u_max); the update carries g' = 1 - tanh^2 at the net input before it."""
    C, GB, D, eta, Ts, u_max = 10.0, 63.0, 200.0, 2e-6, 1e-3, 2.0
    w, b = [30.0, 0.5], 1.2                      # n/u_max ~ 0.6 at the start: g' ~ 0.7, far from 1
    law = SlidingModeNeuroController([[C, 1.0]], GB, D, eta, Ts, activation="tanh", u_min=-u_max,
                                     u_max=u_max, w_init=[list(w)], w0_init=[b])
    sigma_prev = None
    for e, de in [(1e-2, 0.1), (2e-2, -0.3), (1.5e-2, 0.2), (-5e-3, 0.4)]:
        sigma = C * e + de
        sd = 0.0 if sigma_prev is None else (sigma - sigma_prev) / Ts
        sigma_prev = sigma
        s = sd + D * sigma
        n_before = w[0] * e + w[1] * de + b
        gprime = 1.0 - math.tanh(n_before / u_max) ** 2
        assert 0.05 < gprime < 0.95                       # the factor matters at every sample
        grad = eta * s * GB * gprime
        w, b = [w[0] + grad * e, w[1] + grad * de], b + grad
        n_after = w[0] * e + w[1] * de + b
        u = law.step((e, de))[0]
        assert law.w0[0] == pytest.approx(b, rel=1e-12)
        assert law.W[0] == pytest.approx(w, rel=1e-12)
        assert u == pytest.approx(u_max * math.tanh(n_after / u_max), rel=1e-12)
        assert abs(u) < u_max                             # tanh, not the clip, keeps it inside


# --- input normalisation and anti-windup ------------------------------------------------------
@pytest.mark.parametrize("m", [1, 2])
def test_normalised_inputs_are_the_law_on_scaled_errors(m):
    """e_scale N: the law on e_t, weights reported for e_t, equals the law as printed fed with
    e_t / N (its weights w' = w N): the same u at every sample, to rounding."""
    rng = np.random.default_rng(3)
    if m == 1:
        G, GB, N = [[10.0, 1.0]], 63.0, [2e-3, 0.05]
    else:
        G, GB, N = sliding_matrix((2, 1), 50.0), [[2.0, 0.4], [-0.7, 1.5]], [1e-3, 0.02, 0.5]
    n = len(G[0])
    scaled = SlidingModeNeuroController(G, GB, 200.0, 1e-5, 1e-4, e_scale=N, u_min=-5, u_max=5)
    # the printed law on e' = e / N: its sliding matrix must see the physical errors, so G' = G N
    G_prime = [[g * Nj for g, Nj in zip(row, N)] for row in G]
    printed = SlidingModeNeuroController(G_prime, GB, 200.0, 1e-5, 1e-4, u_min=-5, u_max=5)
    for e_t in rng.normal(size=(300, n)) * np.array(N) * 0.3:
        u1 = scaled.step(list(e_t))
        u2 = printed.step([e / Nj for e, Nj in zip(e_t, N)])
        np.testing.assert_allclose(u1, u2, rtol=1e-9, atol=1e-12)
    for i in range(m):
        np.testing.assert_allclose(scaled.W[i], [w / Nj for w, Nj in zip(printed.W[i], N)], rtol=1e-9)
    assert scaled.w0 == pytest.approx(printed.w0, rel=1e-9)
    assert max(abs(w) for w in scaled.W[0]) > 0     # the e-weights did learn


def test_anti_windup_of_the_general_law_holds_each_output_at_its_own_limit():
    G, GB = sliding_matrix((2, 1), 10.0), [[1.0, 0.0], [0.0, 1.0]]
    kw = dict(u_min=[-1.0, -1.0], u_max=[0.2, 50.0], anti_windup=True)
    law = SlidingModeNeuroController(G, GB, 100.0, 1e-2, 1e-4, **kw)
    free = SlidingModeNeuroController(G, GB, 100.0, 1e-2, 1e-4, **{**kw, "anti_windup": False})
    e_t = [1e-2, 0.0, 1e-2]                      # a constant error: both outputs integrate upwards
    for _ in range(3000):
        u, uf = law.step(e_t), free.step(e_t)
    assert u[0] == 0.2 and uf[0] == 0.2           # output 0 at its limit ...
    net0 = sum(w * e for w, e in zip(law.W[0], e_t)) + law.w0[0]
    assert 0.2 <= net0 < 0.2 + 0.01               # ... and its net input stopped just past it
    assert free.w0[0] > 10 * law.w0[0]            # while the free one winds up
    assert u[1] == pytest.approx(uf[1]) and u[1] < 50.0   # output 1 is free of its limit: untouched


# --- mutation audit (scripts/mutation.py law --fast): the right values, not just a sign ---------
def test_siso_samples_by_hand():
    """Three samples of the printed SISO law written out: sigma = C e + de, sigma_dot by backward
    difference (0 at k = 0), s = sigma_dot + D sigma, grad = eta GB s, w += grad [e, de, 1]."""
    C, D, eta, GB, Ts = 10.0, 200.0, 1e-5, 63.0, 1e-4
    law = SlidingModeNeuroController([[C, 1.0]], GB, D, eta, Ts)
    w = [0.0, 0.0, 0.0]
    sigma_prev = None
    for e, de in ((1e-3, 0.0), (1.1e-3, 2e-3), (0.9e-3, -1e-3)):
        sigma = C * e + de
        sd = 0.0 if sigma_prev is None else (sigma - sigma_prev) / Ts
        s = sd + D * sigma
        grad = eta * GB * s
        w = [w[0] + grad * e, w[1] + grad * de, w[2] + grad]
        u = law.step((e, de))[0]
        assert (law.sigma[0], law.sigma_dot[0], law.s[0]) == pytest.approx((sigma, sd, s), rel=1e-12)
        assert law.W[0] + [law.w0[0]] == pytest.approx(w, rel=1e-12)
        assert u == pytest.approx(w[0] * e + w[1] * de + w[2], rel=1e-12)
        assert law.E == pytest.approx(0.5 * s * s, rel=1e-12)
        sigma_prev = sigma


@pytest.mark.parametrize("m", [1, 2])
def test_leakage_and_dead_zone_by_hand(m):
    """w_ij += grad e_j / N_j^2 - leak Ts w_ij, w_i0 += grad - leak_bias Ts w_i0, and no change at
    all at a sample where |s_i| < dead_zone_i; with each of leak, leak_bias alone on as well."""
    Ts = 1e-4
    if m == 1:
        G, GB, eta, N = [[10.0, 1.0]], [[63.0]], [1e-5], [2e-3, 0.1]
    else:
        G, GB, eta, N = sliding_matrix((2, 1), 10.0), [[2.0, 0.4], [-0.7, 1.5]], [1e-3, 2e-3], [1e-3, 1e-2, 0.5]
    rng = np.random.default_rng(5)
    inputs = rng.normal(size=(30, len(G[0]))) * np.array(N) * 0.5
    sig_all = np.array([[sum(g * e for g, e in zip(row, e_t)) for row in G] for e_t in inputs])
    s_all = np.vstack([200.0 * sig_all[:1], np.diff(sig_all, axis=0) / Ts + 200.0 * sig_all[1:]])
    median_s = float(np.median(np.abs(s_all)))        # s does not depend on the weights: half the samples skip
    for leak, leak_bias, dz in ((40.0, 0.0, 0.0), (0.0, 30.0, 0.0), (40.0, 30.0, 0.0), (0.0, 0.0, median_s)):
        law = SlidingModeNeuroController(G, GB, 200.0, eta, Ts, leak=leak, leak_bias=leak_bias, dead_zone=dz,
                                         e_scale=N, w_init=[[0.5] * len(G[0])] * m, w0_init=[0.2] * m)
        W = [[0.5] * len(G[0]) for _ in range(m)]
        w0 = [0.2] * m
        prev = None
        skipped = 0
        for e_t in inputs:
            sig = [sum(g * e for g, e in zip(row, e_t)) for row in G]
            sd = [0.0] * m if prev is None else [(a - b) / Ts for a, b in zip(sig, prev)]
            prev = sig
            s = [sd[i] + 200.0 * sig[i] for i in range(m)]
            for i in range(m):
                if abs(s[i]) < dz:
                    skipped += 1
                    continue
                grad = eta[i] * sum(s[j] * GB[j][i] for j in range(m))
                W[i] = [w + grad * e / n ** 2 - leak * Ts * w for w, e, n in zip(W[i], e_t, N)]
                w0[i] = w0[i] + grad - leak_bias * Ts * w0[i]
            u = law.step(list(e_t))
            for i in range(m):
                np.testing.assert_allclose(law.W[i], W[i], rtol=1e-11, atol=1e-15)
                assert law.w0[i] == pytest.approx(w0[i], rel=1e-11, abs=1e-15)
                assert u[i] == pytest.approx(sum(w * e for w, e in zip(W[i], e_t)) + w0[i], rel=1e-11, abs=1e-15)
        if dz:
            assert 0 < skipped < 30 * m                 # the dead zone acts on some samples, not all


@pytest.mark.parametrize("at, grad_sign, held", [
    ("max", +1, True), ("max", -1, False), ("min", -1, True), ("min", +1, False),
    ("above", +1, True), ("below", -1, True), ("below", +1, False),
])
def test_anti_windup_holds_only_what_points_outwards_even_exactly_at_the_limit(at, grad_sign, held):
    """The net input exactly at a limit (w_0 = u_max or u_min, e = 0 in the weights) or beyond it: a
    step further out is dropped, a step back in is taken."""
    u_min, u_max = -2.0, 3.0
    w0 = {"max": u_max, "min": u_min, "above": u_max + 1.0, "below": u_min - 1.0}[at]
    # e_t = [e, de] with zero e-weights: net = w0 exactly; s = D C e at k = 0, its sign that of e
    e = grad_sign * 1e-3
    law = SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4, u_min=u_min, u_max=u_max,
                                     w0_init=[w0], anti_windup=True)
    law.step((e, 0.0))
    grad = 1e-5 * 63.0 * 200.0 * 10.0 * e
    assert law.w0[0] == (w0 if held else pytest.approx(w0 + grad, rel=1e-12))
    general = SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4, u_min=u_min, u_max=u_max,
                                         w0_init=[w0], anti_windup=True)
    general._step_general((e, 0.0))
    assert general.w0 == law.w0


def test_a_reset_law_and_estimator_start_from_zero():
    law = SlidingModeNeuroController(sliding_matrix((2, 1), 10.0), 1.0, 100.0, 1e-3, 1e-4)
    law.step((1.0, 2.0, 3.0))
    law.reset()
    assert law.get_state() == [0.0] * len(law.get_state())
    v = VelocityEstimator(1e-4, 50.0)
    v.step(1.0)
    v.reset()
    assert v.get_state() == [0.0, 0.0, 0.0]


def test_velocity_estimator_state_round_trip_reproduces_the_future():
    v = VelocityEstimator(1e-4, 300.0)
    ys = np.cumsum(np.random.default_rng(2).normal(size=60)) * 1e-6
    for y in ys[:30]:
        v.step(y)
    saved = v.get_state()
    assert saved[2] == 1.0
    first = [v.step(y) for y in ys[30:]]
    w = VelocityEstimator(1e-4, 300.0)
    w.set_state(saved)
    assert [w.step(y) for y in ys[30:]] == first


@pytest.mark.parametrize("call, match", [
    (lambda: siso_sliding_row(1.5, 10.0), r"order = 1.5 is out of range"),
    (lambda: siso_sliding_row(0, 10.0), r"order = 0 is out of range"),
    (lambda: siso_sliding_row(2, 0.0), r"C = 0.0 1/s is out of range"),
    (lambda: sliding_matrix((2, 1), [10.0]), r"C has 1 entries: must be a scalar or one per channel \(2\)"),
    (lambda: SlidingModeNeuroController([[1.0, 2.0], [3.0]], [[1, 0], [0, 1]], 1.0, 1.0, 1e-4), "non-empty m x n"),
    (lambda: SlidingModeNeuroController([[1.0, 2.0]] * 2, [1.0], 1.0, 1.0, 1e-4), "GB must be a scalar"),
    (lambda: SlidingModeNeuroController([[1.0, 2.0]] * 2, [[1.0, 0.0]], 1.0, 1.0, 1e-4), "GB must be a scalar"),
    (lambda: SlidingModeNeuroController([[1.0, 2.0]] * 2, 1.0, 1.0, [1.0, 2.0, 3.0], 1e-4),
     r"eta has 3 entries: must be a scalar or one per output \(2\)"),
    (lambda: SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, -1e-5, 1e-4), r"eta\[0\] = -1e-05"),
    (lambda: SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4, leak=1e4), "leak Ts must be < 1"),
    (lambda: SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4, leak_bias=2e4), "leak_bias"),
    (lambda: SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4, e_scale=[1.0, -1.0]),
     r"e_scale\[1\] = -1.0"),
    (lambda: SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4, w_init=[[0.0]]), "w_init must be 1 x 2"),
    (lambda: SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4, w_init=[[0.0, 0.0]] * 2),
     "w_init must be 1 x 2"),
    (lambda: SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4).set_state([0.0] * 3),
     r"state has 3 values: expected 9"),
    (lambda: SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4).set_state([0.0] * 10),
     r"state has 10 values: expected 9"),
    (lambda: sliding_matrix((2, 1), [10.0, 20.0, 30.0]), r"C has 3 entries"),
    (lambda: VelocityEstimator(-1e-4), r"Ts = -0.0001 s is out of range"),
    (lambda: VelocityEstimator(1e-4, -1.0), r"f_velocity = -1.0 Hz is out of range"),
])
def test_every_bad_argument_is_refused_by_name(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_accepted_edges():
    """What must be accepted: a dead zone of any size (no Ts limit), a slow filter, leak Ts just < 1."""
    SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4, dead_zone=1e6, leak=9999.0)
    assert siso_sliding_row(2, 0.5) == [0.5, 1.0]                 # any C > 0, not only C >= 1
    assert VelocityEstimator(1e-4, 0.5).a == pytest.approx(math.exp(-2 * math.pi * 0.5 * 1e-4))
    assert sliding_matrix((2, 2), [3.0, 4.0]) == [[3.0, 1.0, 0.0, 0.0], [0.0, 0.0, 4.0, 1.0]]
