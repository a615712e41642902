"""The piezo-pair experiments, closed loop through the master and the built FMUs.

Bounds, from the runs they guard (measured, after the 0.3 s contact hold, true plant outputs):

=============  ==========  ==========  =========  =========
run            x_rms [um]  x_max [um]  F_rms [N]  F_max [N]
=============  ==========  ==========  =========  =========
sigmoid        0.099       0.33        0.16       0.49
sigmoid a x2   0.111       0.36        0.18       0.53
sigmoid d-20%  0.123       0.39        0.18       0.57
sine           0.33        0.54        0.75       1.39
sine a x2      0.43        0.75        0.96       1.88
sine d-20%     0.41        0.66        0.93       1.61
=============  ==========  ==========  =========  =========

The bounds leave a margin of about 1.5 to 2 (nominal) and 1.5 (variants) for model or rounding
changes; a chattering loop (the paper's law with adapting e-weights gives x_rms 4 to 22 um,
V1 and V2 bang-bang between the limits) or a lost contact fails them by far.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim.experiments import PIEZO_HOLD
from cosim.runner import run_experiment
from plant_models.piezo_pair import PiezoPairParameters

UM = 1e-6
BOUNDS = {  # experiment: (nominal, variant) bounds on (x_rms, x_max [m], F_rms, F_max [N])
    "piezo-sigmoid": ((0.2 * UM, 0.6 * UM, 0.3, 0.9), (0.25 * UM, 0.8 * UM, 0.35, 1.0)),
    "piezo-sine": ((0.5 * UM, 0.8 * UM, 1.1, 2.0), (0.65 * UM, 1.1 * UM, 1.4, 2.8)),
}
_P = PiezoPairParameters()        # the PiezoPair FMU's defaults
VARIANTS = {
    "hysteresis x2": {"PiezoPair.alpha": 2 * _P.alpha},
    "d -20 %": {"PiezoPair.d1": 0.8 * _P.d1, "PiezoPair.d2": 0.8 * _P.d2},
}


def _assert_tracks(run, bounds):
    m = run.metrics
    x_rms, x_max, F_rms, F_max = bounds
    assert run.status == "ok", run.error
    assert m["x_rms"] < x_rms and m["x_max"] < x_max, (m["x_rms"], m["x_max"])
    assert m["F_rms"] < F_rms and m["F_max"] < F_max, (m["F_rms"], m["F_max"])


def _assert_bounded_and_finite(run):
    r = run.result
    p = run.experiment.parameters
    for name in r.names:
        assert np.all(np.isfinite(r[name])), f"{name} is not finite"
    for col in ("MadalineSmc.V1", "MadalineSmc.V2", "PiezoPair.V1", "PiezoPair.V2"):
        assert np.all(r[col] >= p["MadalineSmc.V_min"]) and np.all(r[col] <= p["MadalineSmc.V_max"]), col


@pytest.fixture(scope="module")
def sigmoid(fmus):
    return run_experiment("piezo-sigmoid")


@pytest.fixture(scope="module")
def sine(fmus):
    return run_experiment("piezo-sine")


@pytest.fixture(params=["sigmoid", "sine"])
def nominal(request):
    return request.getfixturevalue(request.param)


@pytest.fixture(scope="module", params=[(e, v) for e in BOUNDS for v in VARIANTS], ids=lambda p: f"{p[0]}, {p[1]}")
def variant(request, fmus):
    exp, name = request.param
    return run_experiment(exp, VARIANTS[name])


def test_tracks_position_and_force(nominal):
    _assert_tracks(nominal, BOUNDS[nominal.experiment.name][0])


def test_voltages_within_limits_and_nothing_nan(nominal):
    _assert_bounded_and_finite(nominal)


def test_contact_is_made_and_settled_within_the_hold(nominal):
    r = nominal.result
    t, F, F_ref = r.time, r["PiezoPair.F_true"], r["ForceRef.y"]
    assert F[0] == 0.0                                     # the stacks start apart
    touching = np.nonzero(F > 0.0)[0]
    assert len(touching) and t[touching[0]] < 0.1          # measured 7 to 27 ms
    late = (t > PIEZO_HOLD - 0.1) & (t < PIEZO_HOLD)
    assert np.max(np.abs(F_ref - F)[late]) < 0.5           # measured 0.18 N
    assert np.all(F[t > t[touching[0]] + 0.01] > 0.0)      # and stays in contact


def test_bias_path_is_the_fixed_pid_of_the_analysis(nominal):
    """With frozen e-weights, w_x0 = K_x (sigma(k) - sigma(0) + D Ts sum sigma), K = eta GB / Ts."""
    r, p = nominal.result, nominal.experiment.parameters
    g = {k.removeprefix("MadalineSmc."): v for k, v in p.items()}
    Ts, D = g["Ts"], g["D"]
    assert r.time[1] - r.time[0] == pytest.approx(Ts)      # one sample per recorded row
    sigma_x = r["MadalineSmc.de_x"][1:] + g["C"] * r["MadalineSmc.e_x"][1:]
    sigma_F = r["MadalineSmc.e_F"][1:]
    for sigma, eta, GB, w in ((sigma_x, g["eta_x"], g["GB_x"], "w_x_0"), (sigma_F, g["eta_F"], g["GB_F"], "w_F_0")):
        K = eta * GB / Ts
        pid = K * (sigma - sigma[0]) + K * D * Ts * np.cumsum(sigma)
        np.testing.assert_allclose(r[f"MadalineSmc.{w}"][1:], pid, rtol=1e-9, atol=1e-9)
    for w in ("w_x_e", "w_x_de", "w_x_eF", "w_F_e", "w_F_de", "w_F_eF"):
        assert np.all(r[f"MadalineSmc.{w}"] == 0.0)


def test_true_force_is_off_by_the_sensor_drift(sigmoid):
    """The loop servoes the drifting load-cell reading: at rest, e_F = F_drift t (paper fig. 20)."""
    r = sigmoid.result
    last = r.time >= r.time[-1] - 0.2
    e_F = (r["ForceRef.y"] - r["PiezoPair.F_true"])[last]
    drift = _P.F_drift * np.mean(r.time[last])              # N
    assert 0.7 * drift < np.mean(e_F) < 1.3 * drift         # measured 0.19 N at t = 1.9 s
    assert sigmoid.metrics["x_ss"] < 20e-9                  # measured 4 nm; strain-gauge noise 10 nm


def test_variant_still_tracks(variant):
    _assert_tracks(variant, BOUNDS[variant.experiment.name][1])
    _assert_bounded_and_finite(variant)
