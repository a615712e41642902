"""Baseline controllers (PID, boundary-layer SMC; SISO and MIMO) and the law's leakage and dead zone.

Tracking bounds on belt-sigmoid (nominal plant):
- Pid: measured e_rms 2.5 um, e_ss 2.5 um. Bound: e_rms < 10 um (4x margin, and well below the
  paper's law, 28 um, which the PID beats here), e_ss within two encoder counts.
- BoundaryLayerSmc: measured e_rms 181 um, e_max 317 um. Bound: Slotine and Li's guaranteed
  precision inside the boundary layer, |e| <= phi / C = 0.12 / 250 = 480 um, for e_max; e_ss
  (28 um: no integral action, friction leaves an offset) below 0.1 mm.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller_fmu.baselines import BoundaryLayerSmcLaw, PidLaw, RateSmcLaw, sat, triple_pole_pid
from controller_fmu.smc import SlidingModeNeuroController, VelocityEstimator
from cosim.runs.runner import run_experiment
from cosim.studies.swaps import apply_controller
from tests.fmu_helpers import drive

COUNT = 2 * math.pi * 0.0105 / 16384
N = 400


@pytest.fixture(scope="module")
def siso_inputs():
    rng = np.random.default_rng(3)
    t = np.arange(N) * 1e-4
    y_ref = 2e-3 * np.sin(2 * np.pi * 4 * t)
    dy_ref = 2e-3 * 2 * np.pi * 4 * np.cos(2 * np.pi * 4 * t)
    y = np.floor((0.9 * y_ref + rng.normal(0, 3e-5, N)) / 4e-6) * 4e-6
    return {"y_ref": y_ref, "dy_ref": dy_ref, "y": y}


@pytest.fixture(scope="module")
def mimo_inputs():
    rng = np.random.default_rng(5)
    t = np.arange(N) * 1e-4
    x_ref = 10e-6 + 5e-6 * np.sin(2 * np.pi * 20 * t)
    return {"x_ref": x_ref, "dx_ref": 5e-6 * 2 * np.pi * 20 * np.cos(2 * np.pi * 20 * t),
            "x": 0.8 * x_ref + rng.normal(0, 1e-8, N), "F_ref": 20 + 10 * np.sin(2 * np.pi * 10 * t),
            "F": 15 + rng.normal(0, 0.05, N)}


def _close(got, want, name):
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(1.0, np.abs(want).max()), err_msg=name)


def _speed_by_hand(y, Ts, f_c=0.0):
    """Backward difference of y (0 at the first sample), low-passed: v = a v + (1 - a) v_raw."""
    a = math.exp(-2 * math.pi * f_c * Ts) if f_c > 0 else 0.0
    v, out = 0.0, []
    for k in range(len(y)):
        raw = 0.0 if k == 0 else (y[k] - y[k - 1]) / Ts
        v = a * v + (1 - a) * raw
        out.append(v)
    return np.array(out)


def _pid_by_hand(e, de, Kp, Ki, Kd, Ts, Tt, lo, hi):
    """u = Kp e + Kd de + I(k-1) + Ts Ki e, limited; I(k) = I(k-1) + Ts Ki e + (Ts/Tt)(u - v)."""
    I, us, Is = 0.0, [], []
    for ek, dek in zip(e, de):
        v = Kp * ek + Kd * dek + I + Ts * Ki * ek
        u = min(max(v, lo), hi)
        I = I + Ts * Ki * ek + ((Ts / Tt) * (u - v) if Tt > 0 else 0.0)
        us.append(u)
        Is.append(I)
    return np.array(us), np.array(Is)


def _sat(x):
    return max(-1.0, min(1.0, x))


def test_pid_fmu_equals_the_discrete_pid_by_hand(fmus, siso_inputs):
    p = {"Kp": 900.0, "Ki": 2e4, "Kd": 3.0, "Tt": 2e-3, "u_max": 0.5, "f_velocity": 300.0}
    got = drive(fmus["Pid"], siso_inputs, ["u", "integral", "sigma"], p)
    y_ref, dy_ref, y = (siso_inputs[k] for k in ("y_ref", "dy_ref", "y"))
    e, de = y_ref - y, dy_ref - _speed_by_hand(y, 1e-4, 300.0)
    u, integral = _pid_by_hand(e, de, 900.0, 2e4, 3.0, 1e-4, 2e-3, -0.5, 0.5)
    assert np.abs(u).max() == pytest.approx(0.5)               # the limit was reached
    assert np.mean(np.abs(u) == 0.5) < 0.9                     # ... and left: the formula shows
    for name, g, w in (("u", got["u"], u), ("integral", got["integral"], integral),
                       ("sigma", got["sigma"], de + 10.0 * e)):
        _close(g, w, name)


def test_pid_fmu_first_samples_by_hand(fmus):
    """Two samples, the numbers written out (no limit reached, no anti-windup term)."""
    p = {"Kp": 100.0, "Ki": 1e3, "Kd": 2.0, "Tt": 1e-2, "u_max": 5.0}
    got = drive(fmus["Pid"], {"y_ref": [1e-3, 2e-3], "dy_ref": [0.0, 1e-2], "y": [0.0, 1e-4]},
                ["u", "integral"], p)
    # k = 0: e = 1e-3, de = 0: I = 1e-4 * 1e3 * 1e-3 = 1e-4; u = 0.1 + 1e-4
    # k = 1: e = 1.9e-3, v = 1e-4 / 1e-4 = 1, de = 1e-2 - 1 = -0.99:
    #        I = 1e-4 + 1e-4 * 1e3 * 1.9e-3 = 2.9e-4; u = 0.19 - 1.98 + 2.9e-4
    np.testing.assert_allclose(got["integral"], [1e-4, 2.9e-4], rtol=1e-12)
    np.testing.assert_allclose(got["u"], [0.1 + 1e-4, 0.19 - 1.98 + 2.9e-4], rtol=1e-12)


def test_boundary_layer_smc_fmu_equals_the_law_by_hand(fmus, siso_inputs):
    C, k, phi, GB, Ts, u_max = 200.0, 20.0, 0.05, 63.0, 1e-4, 1.0
    got = drive(fmus["BoundaryLayerSmc"], siso_inputs, ["u", "sigma", "ddy_ref"],
                {"C": C, "k": k, "phi": phi, "GB": GB, "u_max": u_max})
    y_ref, dy_ref, y = (siso_inputs[n] for n in ("y_ref", "dy_ref", "y"))
    e, de = y_ref - y, dy_ref - _speed_by_hand(y, Ts)
    ddy = np.concatenate([[0.0], np.diff(dy_ref) / Ts])       # backward difference, 0 at k = 0
    sigma = de + C * e
    u = np.array([min(max((a + C * b + k * _sat(sg / phi)) / GB, -u_max), u_max)
                  for a, b, sg in zip(ddy, de, sigma)])
    assert np.ptp(u) > 0.1 and np.mean(np.abs(sigma) < phi) > 0.05   # inside and outside the layer
    for name, g, w in (("u", got["u"], u), ("sigma", got["sigma"], sigma), ("ddy_ref", got["ddy_ref"], ddy)):
        _close(g, w, name)


def test_pid_mimo_fmu_equals_two_simc_pi_by_hand(fmus, mimo_inputs):
    got = drive(fmus["PidMimo"], mimo_inputs, ["V1", "V2", "integral_x", "integral_F"], {"V_max": 60.0})
    tau, theta, tau_c = 0.159e-3, 0.5e-4, 1 / 1500           # SIMC: Kp = tau / (g (tau_c + theta))
    Ti = min(tau, 4 * (tau_c + theta))                        # = tau; Ki = Kp / Ti, Tt = Ti
    assert Ti == tau
    x_ref, x, F_ref, F = (mimo_inputs[n] for n in ("x_ref", "x", "F_ref", "F"))
    want = {}
    for ch, g, e in (("x", 0.35e-6, x_ref - x), ("F", 1.8, F_ref - F)):
        Kp = tau / (g * (tau_c + theta))
        want[ch] = _pid_by_hand(e, np.zeros_like(e), Kp, Kp / Ti, 0.0, 1e-4, Ti, -30.0, 60.0)
    assert want["F"][0].max() == 60.0                          # the force PI saturated
    _close(got["V1"], want["x"][0], "V1")
    _close(got["V2"], want["F"][0], "V2")
    _close(got["integral_x"], want["x"][1], "integral_x")
    _close(got["integral_F"], want["F"][1], "integral_F")


def test_boundary_layer_smc_mimo_fmu_equals_the_law_by_hand(fmus, mimo_inputs):
    """V(k) = clip(V(k-1) + Ts GB^-1 (r_dot + k sat(e/phi))), r_dot: dx_ref and the difference of F_ref."""
    got = drive(fmus["BoundaryLayerSmcMimo"], mimo_inputs, ["V1", "V2", "dF_ref"], {"GB_FV1": 0.5})
    a, b, c, d = 0.35e-6, 0.0, 0.5, 1.8                      # GB = [[a, b], [c, d]]
    det = a * d - b * c
    inv = [[d / det, -b / det], [-c / det, a / det]]
    k, phi, Ts = [2e-4, 2000.0], [2e-4 / 1500, 2000.0 / 1500], 1e-4
    x_ref, dx_ref, x, F_ref, F = (mimo_inputs[n] for n in ("x_ref", "dx_ref", "x", "F_ref", "F"))
    dF_ref = _speed_by_hand(F_ref, Ts)
    V = [0.0, 0.0]
    want = []
    for ex, eF, rx, rF in zip(x_ref - x, F_ref - F, dx_ref, dF_ref):
        q = [rx + k[0] * _sat(ex / phi[0]), rF + k[1] * _sat(eF / phi[1])]
        V = [min(max(V[i] + Ts * (inv[i][0] * q[0] + inv[i][1] * q[1]), -30.0), 150.0) for i in range(2)]
        want.append(V)
    want = np.array(want)
    assert np.ptp(want[:, 1]) > 1.0
    _close(got["V1"], want[:, 0], "V1")
    _close(got["V2"], want[:, 1], "V2")
    _close(got["dF_ref"], dF_ref, "dF_ref")


def test_triple_pole_gains_place_the_poles():
    g = triple_pole_pid(63.0, 250.0)
    poles = np.roots([1.0, 63.0 * g["Kd"], 63.0 * g["Kp"], 63.0 * g["Ki"]])
    np.testing.assert_allclose(poles, [-250.0] * 3, rtol=1e-4)
    assert g["Tt"] == pytest.approx(math.sqrt(3) / 250.0)


def test_back_calculation_keeps_the_integral_bounded_and_recovers_fast():
    """A long saturating error, then a reversal: with anti-windup u leaves the limit at once."""
    def run(Tt):
        law = PidLaw(10.0, 1000.0, 0.0, 1e-4, u_min=-1.0, u_max=1.0, Tt=Tt)
        for _ in range(5000):                               # 0.5 s of e = 1: u saturates at 1
            law.step(1.0, 0.0)
        i_sat = law.integral
        k = 0
        while law.step(-0.05, 0.0) >= 1.0 and k < 100000:  # small reverse error
            k += 1
        return i_sat, k

    i_aw, k_aw = run(Tt=1e-2)
    i_free, k_free = run(Tt=0.0)
    assert i_free == pytest.approx(1000.0 * 0.5, rel=1e-3)   # free integral winds up to Ki t
    assert abs(i_aw) < 1.0                                   # back-calculation holds it near u_max - Kp e
    assert k_aw < 50 and k_free > 1000 * k_aw // 10


def test_rate_smc_clamps_its_integrated_command():
    law = RateSmcLaw([[1.0]], [100.0], [0.1], 1e-3, V_min=0.0, V_max=2.0)
    for _ in range(200):
        V = law.step([5.0], [0.0])
    assert V == [2.0]                                        # clamped, not wound up
    V = law.step([-5.0], [0.0])
    assert V[0] == pytest.approx(2.0 - 1e-3 * 100.0)        # leaves the limit at the first reversed sample
    assert sat(3.0) == 1.0 and sat(-0.25) == -0.25


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="phi"):
        BoundaryLayerSmcLaw(10.0, 1.0, 0.0, 63.0, 1e-4)
    with pytest.raises(ValueError, match="singular"):
        RateSmcLaw([[1.0, 2.0], [2.0, 4.0]], [1, 1], [1, 1], 1e-4)
    with pytest.raises(ValueError, match="u_min"):
        PidLaw(1.0, 1.0, 0.0, 1e-4, u_min=1.0, u_max=0.0)


@pytest.mark.parametrize("choice", ["pid", "bl-smc"])
def test_baselines_track_belt_sigmoid(fmus, choice):
    run = run_experiment(apply_controller("belt-sigmoid", choice))
    m = run.metrics
    assert run.status == "ok"
    assert np.all(np.abs(run.result[run.experiment.controls[0][1]]) <= 6.6)
    if choice == "pid":
        assert m["e_rms"] < 1e-5
        assert m["e_ss"] < 2 * COUNT
    else:
        assert m["e_max"] < 0.12 / 250.0                     # |e| <= phi / C
        assert 1e-5 < m["e_ss"] < 1e-4                       # no integral action: a friction offset remains


# --- leakage and dead zone of the paper's law ---------------------------------------------
def _law(**kw):
    kw = {"u_min": -6.6, "u_max": 6.6, **kw}
    return SlidingModeNeuroController([[10.0, 1.0]], 63.0, 200.0, 1e-5, 1e-4, **kw)


def test_leak_and_dead_zone_off_are_the_paper_law_bit_for_bit():
    rng = np.random.default_rng(11)
    a, b = _law(), _law(leak=0.0, leak_bias=0.0, dead_zone=0.0)
    for e_t in rng.normal(size=(300, 2)) * [1e-3, 1e-2]:
        assert a.step(e_t) == b.step(e_t)
    assert a.get_state() == b.get_state()


def test_leak_bounds_the_weights_under_a_biased_update():
    """A constant e_t: without leak w_de grows linearly; with leak it settles at grad e / (leak Ts)."""
    e_t = (1e-3, 1e-2)
    free, leaky = _law(u_max=1e9, u_min=-1e9), _law(leak=50.0, u_max=1e9, u_min=-1e9)
    for _ in range(4000):
        free.step(e_t)
        leaky.step(e_t)
    grad = 1e-5 * 63.0 * (200.0 * (10.0 * 1e-3 + 1e-2))
    assert free.W[0][1] == pytest.approx(4000 * grad * 1e-2, rel=1e-3)
    assert leaky.W[0][1] == pytest.approx(grad * 1e-2 / (50.0 * 1e-4), rel=2e-3)
    assert leaky.w0[0] == pytest.approx(free.w0[0])          # the bias is not leaked (leak_bias = 0)


def test_dead_zone_stops_every_update_inside_it():
    law = _law(dead_zone=1.0)
    law.step((1e-4, 0.0))                                    # s = D C e = 0.2 < 1: no update
    assert law.W == [[0.0, 0.0]] and law.w0 == [0.0]
    law.step((1e-3, 0.0))                                    # sigma_dot = 0.09/1e-4 = 900: outside
    assert law.w0[0] != 0.0


@pytest.mark.parametrize("kw", [dict(leak=30.0), dict(dead_zone=0.5), dict(leak=5.0, leak_bias=2.0, dead_zone=0.1)])
def test_fast_path_equals_the_general_law_with_leak_and_dead_zone(kw):
    rng = np.random.default_rng(2)
    a, b = _law(**kw), _law(**kw)
    for e_t in rng.normal(size=(300, 2)) * [1e-4, 1e-3]:
        assert a.step(e_t) == b._step_general(e_t)
    assert a.get_state() == b.get_state()


def test_adaline_fmu_passes_leak_and_dead_zone_to_the_law(fmus, siso_inputs):
    p = {"leak": 20.0, "leak_bias": 1.0, "dead_zone": 0.05}
    got = drive(fmus["AdalineSmc"], siso_inputs, ["u", "w_de", "w_0"], p)
    law, vel = _law(**p), VelocityEstimator(1e-4)
    w_de = []
    for y_ref, dy_ref, y in zip(*siso_inputs.values()):
        law.step((y_ref - y, dy_ref - vel.step(y)))
        w_de.append(law.W[0][1])
    _close(got["w_de"], np.array(w_de), "w_de")
    plain = drive(fmus["AdalineSmc"], siso_inputs, ["w_de"], {})["w_de"]
    assert np.abs(got["w_de"]).max() < np.abs(plain).max()


def test_madaline_fmu_has_the_leak_and_dead_zone_parameters(fmus, mimo_inputs):
    on = drive(fmus["MadalineSmc"], mimo_inputs, ["w_F_eF", "w_x_0"], {"leak": 100.0, "dead_zone_F": 10.0})
    off = drive(fmus["MadalineSmc"], mimo_inputs, ["w_F_eF", "w_x_0"], {})
    assert np.abs(on["w_F_eF"][-1]) < np.abs(off["w_F_eF"][-1])
    with pytest.raises(ValueError, match="leak"):
        _law(leak=-1.0)
