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
    (dict(activation="tanh"), "tanh"),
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
        u = law.step((y_ref - y, -vel.step(y)))[0]
        assert abs(u) <= u_max
    assert all(math.isfinite(x) for x in law.get_state())


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), mu=st.sampled_from([0.0, 3.0]), activation=st.sampled_from(["linear", "tanh"]),
       adapt=st.booleans())
def test_the_one_output_fast_path_equals_the_general_law_bit_for_bit(seed, mu, activation, adapt):
    rng = np.random.default_rng(seed)
    args = dict(G=[[10.0, 1.0]], GB=63.0, D=200.0, eta=1e-5, Ts=1e-4)
    kw = dict(mu=mu, activation=activation, u_min=-6.6, u_max=6.6, adapt_e_weights=adapt,
              w_init=[[1.0, -2.0]], w0_init=[0.3])
    fast, general = SlidingModeNeuroController(**args, **kw), SlidingModeNeuroController(**args, **kw)
    for e_t in rng.normal(size=(200, 2)) * [1e-3, 1e-2]:
        assert fast.step(e_t) == general._step_general(e_t)
    assert fast.get_state() == general.get_state()
