"""The belt-drive experiments, closed loop through the master and the built FMUs.

Two-sided bands of +-25 % around the measured values (the runs are deterministic; the band
is for deliberate model or rounding changes), so a regression either way fails:

==========================  ==========  ==========  =========  =========  =========
run                         e_rms [um]  e_max [um]  e_ss [um]  u_rms [A]  u_tv [A]
==========================  ==========  ==========  =========  =========  =========
belt-sigmoid, m_load 0 kg   24.5        69.0        3.88
belt-sigmoid, m_load 2 kg   27.0        69.3        3.89       0.183      479
belt-sigmoid, m_load 4 kg   30.8        76.2        3.89
belt-sigmoid, m_load 10 kg  46.9        153.7       3.91
belt-sigmoid, m_load 20 kg  79.3        282.2       3.95
paper-raw, m_load 2 kg      27.7        69.6        4.34       0.509      11473
==========================  ==========  ==========  =========  =========  =========

The default law (500 Hz speed filter, leakage 1/s, anti-windup; cosim.experiments) and, one
flag away, the law as printed (``paper-raw``: the raw backward-difference speed makes u chatter
in a +-2.2 A band). e_ss is about one encoder count (4.03 um): the paper claims the loop reaches
the encoder's resolution. The load dependence is asserted as ratios to the nominal run: 10 kg /
2 kg is 1.74 (e_rms) and 2.22 (e_max); a load mass doubled inside the plant's dynamics (the
parameter untouched) makes them 20 kg / 4 kg = 2.57 and 3.70, and 0 kg / 2 kg 0.79 instead of 0.91.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.runner import run_experiment
from cosim.studies import apply_controller

COUNT = 2 * math.pi * 0.0105 / 16384       # m of belt per encoder count
BAND = 0.25                                # relative half-width of the bands


def within(value, measured, band=BAND):
    return measured * (1 - band) <= value <= measured * (1 + band)


@pytest.fixture(scope="module")
def sigmoid(fmus):
    return run_experiment("belt-sigmoid")


@pytest.fixture(scope="module")
def heavy(fmus):
    return run_experiment("belt-sigmoid", {"BeltDrive.m_load": 10.0})


def test_sigmoid_tracks(sigmoid):
    m = sigmoid.metrics
    assert sigmoid.status == "ok"
    assert within(m["e_rms"], 2.695e-5), m["e_rms"]
    assert within(m["e_max"], 6.93e-5), m["e_max"]
    assert within(m["e_ss"], 3.89e-6), m["e_ss"]
    assert m["e_rms"] <= 35e-6 and m["e_ss"] <= 8e-6 and m["u_tv"] <= 1500.0     # the targets
    assert m["e_ss"] < 2 * COUNT


def test_sigmoid_control_effort_and_final_weights(sigmoid):
    """Values, not the +-u_max limits the controller's clip guarantees anyway.

    Measured: u_rms 0.183 A, u_max 0.406 A (u_max = 6.6 A: never saturates), u total variation
    479 A over 3 s (issue target: <= 1500 A), w_de 0.311 and w_e 8.5e-5 at the end."""
    m = sigmoid.metrics
    assert within(m["u_rms"], 0.183), m["u_rms"]
    assert within(m["u_max"], 0.406), m["u_max"]
    assert within(m["u_tv"], 479.0), m["u_tv"]
    assert within(m["w_de_final"], 0.311), m["w_de_final"]
    assert within(m["w_e_final"], 8.52e-5), m["w_e_final"]
    u = sigmoid.result["AdalineSmc.u"]
    assert np.max(np.abs(u)) == pytest.approx(m["u_max"])
    assert m["u_tv"] == pytest.approx(np.sum(np.abs(np.diff(u))), rel=1e-12)
    for w in ("w_e", "w_de", "w_0"):
        assert np.all(np.isfinite(sigmoid.result[f"AdalineSmc.{w}"]))


def test_the_law_as_printed_chatters_and_drifts(fmus, sigmoid):
    """paper-raw: the same tracking (27.7 um), but u_tv 11473 A (24 times the default's) and
    w_de 48.7 A s/m at 3 s (160 times), the drift of the raw speed's quantisation."""
    m = run_experiment(apply_controller("belt-sigmoid", "paper-raw")).metrics
    assert within(m["e_rms"], 2.774e-5), m["e_rms"]
    assert within(m["u_tv"], 1.147e4), m["u_tv"]
    assert within(m["w_de_final"], 48.73), m["w_de_final"]
    assert m["u_tv"] > 20 * sigmoid.metrics["u_tv"]


def test_sigmoid_records_every_step(sigmoid):
    r = sigmoid.result
    assert len(r) == 30001
    assert r.time[-1] == pytest.approx(3.0)


def test_pulse_reaches_the_sliding_manifold(fmus):
    """Measured on the true state: sigma crosses zero 29.6 ms after the step, 93 % of the pulse
    after that within 20 % of sigma's initial value; the controller's own (quantised) sigma flips
    2.5 ms after the step (one encoder count), with the raw speed as with the filtered. 5.1 % overshoot (the
    paper shows none: the regularised friction's creep band below 1 mm/s lets the integral part
    of the bias path overshoot a little; 0.27 % without friction), 2 % settling in 0.754 s."""
    run = run_experiment("belt-pulse")
    m = run.metrics
    assert run.status == "ok"
    assert within(m["t_reach_sigma"], 29.6e-3), m["t_reach_sigma"]
    assert within(m["t_reach_sigma_measured"], 2.5e-3), m["t_reach_sigma_measured"]
    assert within(m["sliding_share"], 0.939), m["sliding_share"]
    assert within(m["overshoot"], 0.0508), m["overshoot"]
    assert within(m["settling_time_2pct"], 0.754), m["settling_time_2pct"]
    raw = run_experiment(apply_controller("belt-pulse", "paper-raw")).metrics
    assert within(raw["t_reach_sigma_measured"], 2.5e-3), raw["t_reach_sigma_measured"]
    assert within(raw["t_reach_sigma"], 30.1e-3), raw["t_reach_sigma"]


def test_still_tracks_with_five_times_the_load(heavy):
    m = heavy.metrics
    assert heavy.status == "ok"
    assert within(m["e_rms"], 4.69e-5), m["e_rms"]
    assert within(m["e_max"], 1.537e-4), m["e_max"]
    assert m["e_ss"] < 2 * COUNT


def test_tracking_error_grows_with_the_load_as_measured(sigmoid, heavy):
    """The error's dependence on m_load: 10 kg / 2 kg = 1.74 (e_rms), 2.22 (e_max).

    A load mass doubled in the dynamics gives 2.57 and 3.70; a load that does not act gives 1."""
    rms = heavy.metrics["e_rms"] / sigmoid.metrics["e_rms"]
    peak = heavy.metrics["e_max"] / sigmoid.metrics["e_max"]
    assert 1.45 < rms < 1.85, rms
    assert 2.0 < peak < 2.6, peak


def test_no_load_is_a_little_better_than_the_nominal(fmus, sigmoid):
    """m_load = 0: e_rms 0.908 of the nominal run (a doubled mass gives 0.79 of it)."""
    m = run_experiment("belt-sigmoid", {"BeltDrive.m_load": 0.0}).metrics
    ratio = m["e_rms"] / sigmoid.metrics["e_rms"]
    assert 0.88 < ratio < 0.97, ratio
