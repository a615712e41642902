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

from controller_fmu.baselines import BoundaryLayerSmcLaw, PidLaw, RateSmcLaw, sat, simc_pi, triple_pole_pid
from controller_fmu.smc import SlidingModeNeuroController, VelocityEstimator
from cosim.runner import run_experiment
from cosim.studies import apply_controller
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


def test_pid_fmu_equals_the_plain_law(fmus, siso_inputs):
    p = {"Kp": 900.0, "Ki": 2e4, "Kd": 3.0, "Tt": 2e-3, "u_max": 0.5, "f_velocity": 300.0}
    got = drive(fmus["Pid"], siso_inputs, ["u", "integral", "sigma"], p)
    law, vel = PidLaw(900.0, 2e4, 3.0, 1e-4, u_min=-0.5, u_max=0.5, Tt=2e-3), VelocityEstimator(1e-4, 300.0)
    u, integral, sigma = [], [], []
    for y_ref, dy_ref, y in zip(*siso_inputs.values()):
        e, de = y_ref - y, dy_ref - vel.step(y)
        u.append(law.step(e, de))
        integral.append(law.integral)
        sigma.append(de + 10.0 * e)
    assert np.abs(u).max() == pytest.approx(0.5)               # the limit was reached
    for name, g, w in (("u", got["u"], u), ("integral", got["integral"], integral), ("sigma", got["sigma"], sigma)):
        _close(g, np.array(w), name)


def test_boundary_layer_smc_fmu_equals_the_plain_law(fmus, siso_inputs):
    p = {"C": 200.0, "k": 20.0, "phi": 0.05, "GB": 63.0, "u_max": 1.0}
    got = drive(fmus["BoundaryLayerSmc"], siso_inputs, ["u", "sigma", "ddy_ref"], p)
    law, vel = BoundaryLayerSmcLaw(200.0, 20.0, 0.05, 63.0, 1e-4, u_min=-1.0, u_max=1.0), VelocityEstimator(1e-4)
    u, sigma, ddy = [], [], []
    for y_ref, dy_ref, y in zip(*siso_inputs.values()):
        u.append(law.step(y_ref - y, dy_ref - vel.step(y), dy_ref))
        sigma.append(law.sigma)
        ddy.append(law.ddy_ref)
    assert np.ptp(u) > 0.1
    for name, g, w in (("u", got["u"], u), ("sigma", got["sigma"], sigma), ("ddy_ref", got["ddy_ref"], ddy)):
        _close(g, np.array(w), name)
    # the reference acceleration is the backward difference of dy_ref (0 at the first sample)
    dy = siso_inputs["dy_ref"]
    np.testing.assert_allclose(got["ddy_ref"][1:], np.diff(dy) / 1e-4, rtol=1e-9)
    assert got["ddy_ref"][0] == 0.0


def test_pid_mimo_fmu_equals_two_plain_pi(fmus, mimo_inputs):
    got = drive(fmus["PidMimo"], mimo_inputs, ["V1", "V2", "integral_x", "integral_F"], {"V_max": 60.0})
    gx = simc_pi(0.35e-6, 0.159e-3, 0.5e-4, 1 / 1500)
    gF = simc_pi(1.8, 0.159e-3, 0.5e-4, 1 / 1500)
    px = PidLaw(gx["Kp"], gx["Ki"], 0.0, 1e-4, u_min=-30, u_max=60, Tt=gx["Tt"])
    pF = PidLaw(gF["Kp"], gF["Ki"], 0.0, 1e-4, u_min=-30, u_max=60, Tt=gF["Tt"])
    V1, V2 = [], []
    for x_ref, dx_ref, x, F_ref, F in zip(*mimo_inputs.values()):
        V1.append(px.step(x_ref - x, 0.0))
        V2.append(pF.step(F_ref - F, 0.0))
    assert max(V2) == 60.0                                      # the force PI saturated
    _close(got["V1"], np.array(V1), "V1")
    _close(got["V2"], np.array(V2), "V2")


def test_boundary_layer_smc_mimo_fmu_equals_the_plain_law(fmus, mimo_inputs):
    got = drive(fmus["BoundaryLayerSmcMimo"], mimo_inputs, ["V1", "V2", "dF_ref"], {"GB_FV1": 0.5})
    law = RateSmcLaw([[0.35e-6, 0.0], [0.5, 1.8]], [2e-4, 2000.0], [2e-4 / 1500, 2000.0 / 1500], 1e-4,
                     V_min=-30, V_max=150)
    dF = VelocityEstimator(1e-4)
    V = [law.step((x_ref - x, F_ref - F), (dx_ref, dF.step(F_ref)))
         for x_ref, dx_ref, x, F_ref, F in zip(*mimo_inputs.values())]
    V = np.array(V)
    assert np.ptp(V[:, 1]) > 1.0
    _close(got["V1"], V[:, 0], "V1")
    _close(got["V2"], V[:, 1], "V2")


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
