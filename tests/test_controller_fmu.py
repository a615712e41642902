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
