"""The drift identity of the e-weight w_de (docs/explanation/findings.md), checked on co-simulated runs.

With sigma_dot by backward difference and no leakage, the update w_de += eta GB s de with
de = sigma - C e and s = sigma_dot + D sigma sums exactly to

    w_de(k) = K [ 1/2 (sigma_k^2 - sigma_0^2) + 1/2 sum_{i=1..k} (sigma_i - sigma_{i-1})^2
                  + D Ts sum_{i=0..k} sigma_i^2 ]  -  eta GB C sum_{i=0..k} s_i e_i,   K = eta GB / Ts.

The middle term never decreases: every jump of sigma (an encoder count in the raw speed) adds to
it. The test rebuilds each term from the recorded sigma, sigma_dot and e of the run.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim.runs.runner import run_experiment
from cosim.studies.swaps import apply_controller


def _terms(run):
    r, p = run.result, run.experiment.parameters
    eta, GB, Ts, C, D = (p[f"AdalineSmc.{k}"] for k in ("eta", "GB", "Ts", "C", "D"))
    # row 0 is the initial state (t = 0, no sample yet); row i + 1 holds sample i
    sigma, sigma_dot, e = (r[f"AdalineSmc.{k}"][1:] for k in ("sigma", "sigma_dot", "e"))
    assert sigma_dot[0] == 0.0 and r["AdalineSmc.w_de"][0] == 0.0
    s = sigma_dot + D * sigma
    K = eta * GB / Ts
    jumps = 0.5 * K * np.concatenate([[0.0], np.cumsum(np.diff(sigma) ** 2)])
    ends = 0.5 * K * (sigma ** 2 - sigma[0] ** 2)
    reaching = K * D * Ts * np.cumsum(sigma ** 2)
    tracking = -eta * GB * C * np.cumsum(s * e)
    return r["AdalineSmc.w_de"][1:], ends, jumps, reaching, tracking


@pytest.fixture(scope="module")
def runs(fmus):
    raw = run_experiment(apply_controller("belt-sigmoid", "paper-raw"), stop_time=3.0)
    filtered = run_experiment(apply_controller("belt-sigmoid", "paper-raw"),
                              {"AdalineSmc.f_velocity": 300.0}, stop_time=3.0)
    return raw, filtered


def test_w_de_equals_the_sum_of_its_four_terms_at_every_sample(runs):
    for run in runs:
        w_de, ends, jumps, reaching, tracking = _terms(run)
        total = ends + jumps + reaching + tracking
        scale = np.max(np.abs(w_de))
        np.testing.assert_allclose(w_de, total, rtol=0, atol=1e-12 * scale)
        assert np.all(np.diff(jumps) >= 0.0)              # the drift term never decreases


def test_the_jump_term_carries_the_raw_drift_and_the_speed_filter_shrinks_it(runs):
    (w_raw, _, jumps_raw, *_), (w_filt, _, jumps_filt, *_) = (_terms(r) for r in runs)
    # raw speed: w_de at 3 s is almost all jump term (about 49 A s/m of which 47 from jumps)
    assert 40.0 < w_raw[-1] < 60.0
    assert jumps_raw[-1] > 0.9 * w_raw[-1]
    # a 300 Hz low-pass on the speed: the jumps of sigma, and so the drift, 50 times smaller
    assert jumps_filt[-1] < jumps_raw[-1] / 50
