"""The belt-drive experiments, closed loop through the master and the built FMUs.

The runs the reference results cover (belt-sigmoid and belt-pulse as they are,
tests/reference/*.csv, the runs tests/test_references.py makes) are compared with them
(``assert_results_close``) and their metrics held to their values (``assert_metric``) at the
tolerances below; the runs no reference covers keep two-sided bands of +-25 % around the
measured values:

==========================  ==========  ==========  =========  =========  =========
run                         e_rms [um]  e_max [um]  e_ss [um]  u_rms [A]  u_tv [A]
==========================  ==========  ==========  =========  =========  =========
belt-sigmoid, m_load 0 kg   24.5        69.0        3.88
belt-sigmoid, m_load 10 kg  46.9        153.7       3.91
paper-raw, m_load 2 kg      27.7        69.6        4.34       0.509      11473
==========================  ==========  ==========  =========  =========  =========

Tolerance. On one machine a run is bit-reproducible; across machines and numpy or libm versions
the last bits of a few results may differ and grow through the loop. Measured, one ULP more on
AdalineSmc.eta (or on GB): belt-pulse moves by at most 2e-15 of a column's largest value by its
end (2 s), its metrics by at most 1.5e-12 relative; belt-sigmoid grows as smoothly (1e-12 of
dy_true's largest value at 0.58 s, 1e-9 at 1.90 s) until the true position crosses an encoder
edge a step earlier or later (t = 2.002 s): from there the controller reads another sequence of
counts, and u differs by up to 0.10 A (of 0.41 A), w_0 by 0.098, y_true by 2.4e-7 m (0.06 of a
count). eta x (1 + 1e-3) changes belt-pulse's u by 0.32 of its largest value and belt-sigmoid's
by 0.104 A. So:

- every reference column within ``SCALED_TOL`` = 1e-9 of its largest value, on belt-pulse and on
  belt-sigmoid up to 1.4 s (about 1e-11 there for the ULP); after that belt-sigmoid's y_true
  within 1e-6 m (a quarter of a count, 4 x what the ULP gave). eta x (1 + 1e-3) fails it by far:
  :func:`test_the_tolerance_passes_one_ulp_and_catches_eta_changed_by_1e_3`;
- each metric within 1e-9 relative (belt-pulse; belt-sigmoid's decided before the edge: e_max,
  u_max, w_0_final) or, for belt-sigmoid's that the counts after the edge decide, within 10 x the
  largest relative change the two ULP perturbations made (``SIGMOID_REL``, with that change and
  eta x (1 + 1e-3)'s beside it). e_ss, u_min_value and the weights' ranges over the last 0.5 s
  are set by those counts alone (eta x (1 + 1e-3) moves them less than one ULP does) and are not
  pinned.

After a change that is meant to change the results, rewrite the references
(``pytest tests/test_references.py --cosim-update-references``) and the metric values here (the
reference runs' ``run.metrics``), and say why in the commit.

The built-in runs never reach the current limit (u peaks at 0.41 A, u_max = 6.6 A), so a changed
limit shows in none of them; the reference belt-pulse-saturated (belt-pulse at u_max = 0.2 A, the
pulse asking for 0.31 A) has the limit and the anti-windup in it, and a limit 1 % higher fails it.

The default law (500 Hz speed filter, leakage 1/s, anti-windup; cosim.systems.experiments) and, one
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

from cosim.runs.runner import run_experiment
from cosim.studies.swaps import apply_controller
from cosim.testing import assert_metric
from tests.reference_runs import SCALED_TOL, assert_reproduces, reference, reference_run

COUNT = 2 * math.pi * 0.0105 / 16384       # m of belt per encoder count
BAND = 0.25                                # relative half-width of the bands of the runs no reference covers
EDGE_FREE = 1.4                            # s: belt-sigmoid up to here is compared at SCALED_TOL
#: belt-sigmoid's metrics and their relative tolerance; beside each: the largest relative change of
#: one ULP more on eta or GB, and of eta x (1 + 1e-3)
SIGMOID = {
    "e_rms": (2.694637974179791e-05, 1.3e-5),    # ULP 1.2e-6, eta 8.0e-4
    "e_max": (6.934668882167084e-05, 1e-9),      # ULP 3.5e-15, eta 1.5e-3
    "u_rms": (0.18291026280333927, 9.4e-6),      # ULP 9.4e-7, eta 3.6e-5
    "u_max": (0.40601534271429335, 1e-9),        # ULP 9.6e-16, eta 2.6e-4
    "u_tv": (478.791042670144, 4.4e-4),          # ULP 4.4e-5, eta 2.4e-3
    "w_e_final": (8.523234745663799e-05, 4.5e-3),  # ULP 4.5e-4, eta 3.7e-3
    "w_de_final": (0.31091607465358034, 4e-4),   # ULP 3.9e-5, eta 5.0e-3
    "w_0_final": (-0.005172791799507039, 1e-9),  # ULP 2.8e-13, eta 9.8e-3
}
#: belt-pulse's metrics (the pulse: 1 mm from 0.1 s to 1.1 s), held to SCALED_TOL relative
PULSE = {"e_rms": 0.00025781671706494465, "u_max": 0.3086787431049001, "u_tv": 82.7403063276829,
         "w_0_final": 0.03384330309664862, "overshoot": 0.05074914248041798, "settling_time_2pct": 0.7543000000000001,
         "t_reach_sigma": 0.029599999999999987, "sliding_share": 0.9388911788953009,
         "t_reach_sigma_measured": 0.0025000000000000022}


def within(value, measured, band=BAND):
    return measured * (1 - band) <= value <= measured * (1 + band)


@pytest.fixture(scope="module")
def sigmoid(cosim_run, fmus):
    return reference_run(cosim_run, fmus, "belt-sigmoid")


@pytest.fixture(scope="module")
def heavy(fmus):
    return run_experiment("belt-sigmoid", {"BeltDrive.m_load": 10.0})


def test_sigmoid_tracks(sigmoid):
    m = sigmoid.metrics
    assert sigmoid.status == "ok"
    assert m["e_rms"] <= 35e-6 and m["e_ss"] <= 8e-6 and m["u_tv"] <= 1500.0     # the targets
    assert m["e_ss"] < 2 * COUNT


def test_sigmoid_reproduces_its_reference(sigmoid):
    """Every column up to 1.4 s; the true position to a quarter count after (module docstring)."""
    assert_reproduces(sigmoid, reference("belt-sigmoid", stop=EDGE_FREE))
    assert_reproduces(sigmoid, reference("belt-sigmoid", start=EDGE_FREE), ["BeltDrive.y_true"], atol=1e-6)


@pytest.mark.parametrize("name", list(SIGMOID))
def test_sigmoid_metrics_as_the_reference_run(sigmoid, name):
    value, rel = SIGMOID[name]
    assert_metric(sigmoid, name, approx=value, rel=rel)


def test_sigmoid_control_effort_and_final_weights(sigmoid):
    """u_max = 6.6 A is never reached (u peaks at 0.406 A); the metrics are those of the recorded u."""
    m = sigmoid.metrics
    u = sigmoid.result["AdalineSmc.u"]
    assert np.max(np.abs(u)) == pytest.approx(m["u_max"])
    assert m["u_tv"] == pytest.approx(np.sum(np.abs(np.diff(u))), rel=1e-12)
    for w in ("w_e", "w_de", "w_0"):
        assert np.all(np.isfinite(sigmoid.result[f"AdalineSmc.{w}"]))


@pytest.fixture(scope="module")
def perturbed(fmus):
    """belt-sigmoid up to 1.4 s with eta one ULP more, and 1e-3 more."""
    eta = 1e-5
    return {label: run_experiment("belt-sigmoid", {"AdalineSmc.eta": value}, stop_time=EDGE_FREE)
            for label, value in (("ulp", math.nextafter(eta, 1.0)), ("1e-3", eta * (1 + 1e-3)))}


def test_the_tolerance_passes_one_ulp_and_catches_eta_changed_by_1e_3(perturbed):
    ref = reference("belt-sigmoid", stop=EDGE_FREE)
    assert_reproduces(perturbed["ulp"], ref)
    with pytest.raises(AssertionError, match=r"AdalineSmc.u: first out of tolerance at t = "):
        assert_reproduces(perturbed["1e-3"], ref, ["AdalineSmc.u"])
    with pytest.raises(AssertionError, match=r"BeltDrive.y_true: first out of tolerance at t = "):
        assert_reproduces(perturbed["1e-3"], ref, ["BeltDrive.y_true"])
    assert SCALED_TOL == 1e-9


def test_the_saturated_reference_catches_a_current_limit_changed_by_1_percent(fmus):
    """belt-pulse at u_max = 0.2 A (the pulse asks for 0.31 A) reproduces its reference
    (test_references.py); the same run with the limit 1 % higher, or one ULP higher, shows what the
    tolerance tells apart: the ULP passes, the 1 % fails on u, from the first saturated step on."""
    ref = reference("belt-pulse-saturated")
    ulp = run_experiment("belt-pulse", {"AdalineSmc.u_max": math.nextafter(0.2, 1.0)})
    assert_reproduces(ulp, ref)
    wider = run_experiment("belt-pulse", {"AdalineSmc.u_max": 0.202})
    with pytest.raises(AssertionError, match=r"AdalineSmc.u: first out of tolerance at t = "):
        assert_reproduces(wider, ref, ["AdalineSmc.u"])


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


def test_pulse_reaches_the_sliding_manifold(cosim_run, fmus):
    """Measured on the true state: sigma crosses zero 29.6 ms after the step, 93.9 % of the pulse
    after that within 20 % of sigma's initial value; the controller's own (quantised) sigma flips
    2.5 ms after the step (one encoder count), with the raw speed as with the filtered. 5.1 % overshoot (the
    paper shows none: the regularised friction's creep band below 1 mm/s lets the integral part
    of the bias path overshoot a little; 0.27 % without friction), 2 % settling in 0.754 s.
    The run reproduces its reference and these values (SCALED_TOL); the law as printed, which no
    reference covers, keeps +-25 %."""
    run = reference_run(cosim_run, fmus, "belt-pulse")
    assert run.status == "ok"
    assert_reproduces(run, reference("belt-pulse"))
    for name, value in PULSE.items():
        assert_metric(run, name, approx=value, rel=SCALED_TOL)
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
