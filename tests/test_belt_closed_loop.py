"""The belt-drive experiments, closed loop through the master and the built FMUs.

Bounds, from the runs they guard (nominal belt-sigmoid measured: e_rms 2.8e-5 m,
e_max 7.0e-5 m, e_ss 4.3e-6 m = about one encoder count; m_load x5: e_rms 4.9e-5 m,
e_max 1.6e-4 m), with a margin of about 1.5 to 2 for model or rounding changes,
and e_ss held to two encoder counts (8.1 um) as the paper claims it reaches the
encoder's resolution.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.runner import run_experiment

COUNT = 2 * math.pi * 0.0105 / 16384       # m of belt per encoder count


@pytest.fixture(scope="module")
def sigmoid(fmus):
    return run_experiment("belt-sigmoid")


def test_sigmoid_tracks(sigmoid):
    m = sigmoid.metrics
    assert sigmoid.status == "ok"
    assert m["e_rms"] < 5e-5
    assert m["e_max"] < 1.2e-4
    assert m["e_ss"] < 2 * COUNT


def test_sigmoid_control_stays_within_u_max_and_weights_finite(sigmoid):
    u = sigmoid.result["AdalineSmc.u"]
    assert np.all(np.abs(u) <= 6.6)
    for w in ("w_e", "w_de", "w_0"):
        assert np.all(np.isfinite(sigmoid.result[f"AdalineSmc.{w}"]))


def test_sigmoid_records_every_step(sigmoid):
    r = sigmoid.result
    assert len(r) == 30001
    assert r.time[-1] == pytest.approx(3.0)


def test_pulse_reaches_the_sliding_manifold(fmus):
    run = run_experiment("belt-pulse")
    m = run.metrics
    assert run.status == "ok"
    assert 0 < m["t_reach_sigma"] < 0.05          # sigma crosses zero within 50 ms of the step
    assert m["sliding_share"] > 0.5                # and stays near it most of the pulse
    # measured 5 % overshoot (the paper shows none): the regularised friction's creep band
    # below 1 mm/s lets the integral part of the bias path overshoot a little
    assert m["overshoot"] < 0.1


def test_still_tracks_with_five_times_the_load(fmus):
    run = run_experiment("belt-sigmoid", {"BeltDrive.m_load": 10.0})
    m = run.metrics
    assert m["e_rms"] < 1e-4
    assert m["e_max"] < 3e-4
    assert m["e_ss"] < 2 * COUNT
