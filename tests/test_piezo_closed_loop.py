"""The piezo-pair experiments, closed loop through the master and the built FMUs.

Measured (after the 0.3 s contact hold, true plant outputs; the runs are deterministic), the
experiments' default law: every weight adapting on normalised inputs (N = 60 um, 0.6 m/s, 100 N),
leakage 1/s, anti-windup (cosim/systems/experiment_files/piezo-*.toml):

==============  ==========  ==========  =========  =========
run             x_rms [um]  x_max [um]  F_rms [N]  F_max [N]
==============  ==========  ==========  =========  =========
sigmoid         0.0989      0.327       0.160      0.499
sigmoid a x2    0.111       0.360       0.175      0.530
sigmoid a = 0   0.0899      0.298       0.164      0.551
sigmoid d-20%   0.123       0.393       0.180      0.571
sine            0.328       0.540       0.738      1.386
sine a x2       0.425       0.743       0.927      1.824
sine a = 0      0.260       0.446       0.613      1.272
sine d-20%      0.405       0.654       0.914      1.609
==============  ==========  ==========  =========  =========

The nominal runs (the experiments as they are, which tests/reference/*.csv hold: the runs
tests/test_references.py makes) are compared with their references (``assert_results_close``) and
their metrics held to their values (``assert_metric``), both to ``SCALED_TOL`` = 1e-9: every column
within 1e-9 of its largest value, every metric within 1e-9 relative. Why: on one machine the runs
are bit-reproducible; across machines and numpy or libm versions a few ULP may differ and grow
through the loop. Measured, one ULP more on MadalineSmc.eta_x moves no column by more than 3e-14 of
its largest value by the end (2 s) and no metric by more than 4e-13 relative; eta_x x (1 + 1e-3)
moves them by 2e-5 to 1.7e-4 of their largest values and the metrics by up to 9e-3
(test_the_tolerance_passes_one_ulp_and_catches_eta_x_changed_by_1e_3 shows both). No reference
run reaches a voltage limit (V1 0 to 69 V, V2 0 to 98 V of -30 to 150 V): a changed limit shows in
none of them (1 % lower V_max leaves both bit for bit the same).

After a change that is meant to change the results, rewrite the references
(``pytest tests/test_references.py --cosim-update-references``) and the metric values here (the
reference runs' ``run.metrics``), and say why in the commit.

The variants, which no reference covers, keep a two-sided band of +-25 % around each measured value,
so a regression either way fails; a chattering loop (the law as printed, SI inputs, gives x_rms 4 to 22 um, V1
and V2 bang-bang between the limits) or a lost contact fails them by far. What the hysteresis
does is asserted as ratios to the nominal run (a stack force without hysteresis makes every
variant equal to the nominal run): on the sine, alpha x2 raises x_rms by 30 % and F_rms by 26 %,
alpha = 0 lowers them by 21 % and 17 %; on the sigmoid x_rms by +12 % / -9 %.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.systems.experiments import PIEZO_HOLD
from cosim.runs.runner import run_experiment
from cosim.testing import assert_metric
from plant_models.piezo_pair import PiezoPairParameters
from tests.reference_runs import SCALED_TOL, assert_reproduces, reference, reference_run

UM = 1e-6
BAND = 0.25
MEASURED = {  # (experiment, variant): (x_rms, x_max [m], F_rms, F_max [N])
    ("piezo-sigmoid", "hysteresis x2"): (0.111 * UM, 0.360 * UM, 0.175, 0.530),
    ("piezo-sigmoid", "d -20 %"): (0.123 * UM, 0.393 * UM, 0.180, 0.571),
    ("piezo-sine", "hysteresis x2"): (0.425 * UM, 0.743 * UM, 0.927, 1.824),
    ("piezo-sine", "d -20 %"): (0.405 * UM, 0.654 * UM, 0.914, 1.609),
}
#: the nominal runs' metrics [m, N, V], as the reference runs give them (held to SCALED_TOL relative)
NOMINAL = {
    "piezo-sigmoid": {"x_rms": 9.893034095818278e-08, "x_max": 3.265197666550869e-07, "F_rms": 0.15966459061800006,
                      "F_max": 0.49929405229031687, "V1_rms": 50.244848845584805, "V2_rms": 63.663524656719154,
                      "V1_max_value": 66.74711619755327, "V2_max_value": 82.8717752738297,
                      "V1_tv": 1263.8976509102367, "w_x_0_final": 64.1117020088224, "w_F_0_final": 48.831309294266354},
    "piezo-sine": {"x_rms": 3.2760756440492e-07, "x_max": 5.396620756331189e-07, "F_rms": 0.7383023951970568,
                   "F_max": 1.3861794492979058, "V1_rms": 43.761194389546496, "V2_rms": 67.8510264204813,
                   "V1_max_value": 69.00812112940523, "V2_max_value": 97.63154526169461,
                   "V1_tv": 1327.5821920285368, "w_x_0_final": 47.75537260578506, "w_F_0_final": 44.01233214071759},
}
_P = PiezoPairParameters()        # the PiezoPair FMU's defaults
VARIANTS = {
    "hysteresis x2": {"PiezoPair.alpha": 2 * _P.alpha},
    "d -20 %": {"PiezoPair.d1": 0.8 * _P.d1, "PiezoPair.d2": 0.8 * _P.d2},
}
EXPERIMENTS = ("piezo-sigmoid", "piezo-sine")


def _within(name, value, measured, band=BAND):
    assert measured * (1 - band) <= value <= measured * (1 + band), \
        f"{name} = {value:.4g}, measured {measured:.4g} +- {band:.0%}"


def _assert_tracks(run, measured):
    m = run.metrics
    assert run.status == "ok", run.error
    for name, value in zip(("x_rms", "x_max", "F_rms", "F_max"), measured):
        _within(name, m[name], value)


def _assert_finite(run):
    r = run.result
    for name in r.names:
        assert np.all(np.isfinite(r[name])), f"{name} is not finite"


@pytest.fixture(scope="module")
def sigmoid(cosim_run, fmus):
    return reference_run(cosim_run, fmus, "piezo-sigmoid")


@pytest.fixture(scope="module")
def sine(cosim_run, fmus):
    return reference_run(cosim_run, fmus, "piezo-sine")


@pytest.fixture(params=["sigmoid", "sine"])
def nominal(request):
    return request.getfixturevalue(request.param)


@pytest.fixture(scope="module")
def variant_runs(fmus):
    """(experiment, variant) -> its run, made when first asked for."""
    class Runs(dict):
        def __missing__(self, key):
            self[key] = run_experiment(key[0], VARIANTS[key[1]])
            return self[key]
    return Runs()


@pytest.fixture(params=[(e, v) for e in EXPERIMENTS for v in VARIANTS], ids=lambda p: f"{p[0]}, {p[1]}")
def variant(request, variant_runs):
    exp, name = request.param
    return name, variant_runs[exp, name]


def test_reproduces_its_reference(nominal):
    assert nominal.status == "ok", nominal.error
    assert_reproduces(nominal, reference(nominal.experiment.name))


def test_metrics_as_the_reference_run_and_nothing_nan(nominal):
    """Tracking, the voltages' values (the clip to [V_min, V_max] holds by construction: not tested
    here) and the bias weights at the end."""
    _assert_finite(nominal)
    for name, value in NOMINAL[nominal.experiment.name].items():
        assert_metric(nominal, name, approx=value, rel=SCALED_TOL)


@pytest.fixture(scope="module")
def perturbed(fmus):
    """piezo-sigmoid up to 0.5 s (0.2 s past the contact hold) with eta_x one ULP more, and 1e-3 more."""
    eta = 5e4
    return {label: run_experiment("piezo-sigmoid", {"MadalineSmc.eta_x": value}, stop_time=0.5)
            for label, value in (("ulp", math.nextafter(eta, math.inf)), ("1e-3", eta * (1 + 1e-3)))}


def test_the_tolerance_passes_one_ulp_and_catches_eta_x_changed_by_1e_3(perturbed):
    ref = reference("piezo-sigmoid", stop=0.5)
    assert_reproduces(perturbed["ulp"], ref)
    for column in ("PiezoPair.x1_true", "MadalineSmc.V1"):
        with pytest.raises(AssertionError, match=rf"{column}: first out of tolerance at t = "):
            assert_reproduces(perturbed["1e-3"], ref, [column])


def test_contact_is_made_and_settled_within_the_hold(nominal):
    r = nominal.result
    t, F, F_ref = r.time, r["PiezoPair.F_true"], r["ForceRef.y"]
    assert F[0] == 0.0                                     # the stacks start apart
    touching = np.nonzero(F > 0.0)[0]
    assert len(touching) and t[touching[0]] < 0.1          # measured 7 to 27 ms
    late = (t > PIEZO_HOLD - 0.1) & (t < PIEZO_HOLD)
    assert np.max(np.abs(F_ref - F)[late]) < 0.5           # measured 0.18 N
    assert np.all(F[t > t[touching[0]] + 0.01] > 0.0)      # and stays in contact


def _bias_path_is_a_fixed_pid(run):
    """w_x0 = K_x (sigma(k) - sigma(0) + D Ts sum sigma), K = eta GB / Ts, whatever the e-weights
    do (the bias update depends on s alone; the limits are not reached, so anti-windup is idle)."""
    r, p = run.result, run.experiment.parameters
    g = {k.removeprefix("MadalineSmc."): v for k, v in p.items()}
    Ts, D = g["Ts"], g["D"]
    assert r.time[1] - r.time[0] == pytest.approx(Ts)      # one sample per recorded row
    sigma_x = r["MadalineSmc.de_x"][1:] + g["C"] * r["MadalineSmc.e_x"][1:]
    sigma_F = r["MadalineSmc.e_F"][1:]
    for sigma, eta, GB, w in ((sigma_x, g["eta_x"], g["GB_x"], "w_x_0"), (sigma_F, g["eta_F"], g["GB_F"], "w_F_0")):
        K = eta * GB / Ts
        pid = K * (sigma - sigma[0]) + K * D * Ts * np.cumsum(sigma)
        np.testing.assert_allclose(r[f"MadalineSmc.{w}"][1:], pid, rtol=1e-9, atol=1e-9)


E_WEIGHTS = ("w_x_e", "w_x_de", "w_x_eF", "w_F_e", "w_F_de", "w_F_eF")


def test_every_weight_adapts_and_the_bias_path_is_the_fixed_pid_of_the_analysis(nominal):
    _bias_path_is_a_fixed_pid(nominal)
    m = nominal.metrics
    for w in E_WEIGHTS:                                    # the full law: not frozen
        assert np.count_nonzero(nominal.result[f"MadalineSmc.{w}"]) > 0.9 * len(nominal.result), w
    assert m["V1_max_value"] < 150.0 and m["V2_max_value"] < 150.0 and m["V1_min_value"] > -30.0


def test_frozen_e_weights_leave_the_bias_path_alone(fmus):
    run = run_experiment("piezo-sine", {"MadalineSmc.adapt_e_weights": False}, stop_time=1.0)
    _bias_path_is_a_fixed_pid(run)
    for w in E_WEIGHTS:
        assert np.all(run.result[f"MadalineSmc.{w}"] == 0.0), w


def test_true_force_is_off_by_the_sensor_drift(sigmoid):
    """The loop servoes the drifting load-cell reading: at rest, e_F = F_drift t (paper fig. 20)."""
    r = sigmoid.result
    last = r.time >= r.time[-1] - 0.2
    e_F = (r["ForceRef.y"] - r["PiezoPair.F_true"])[last]
    drift = _P.F_drift * np.mean(r.time[last])              # N
    assert 0.7 * drift < np.mean(e_F) < 1.3 * drift         # measured 0.19 N at t = 1.9 s
    assert sigmoid.metrics["x_ss"] < 20e-9                  # measured 4 nm; strain-gauge noise 10 nm


def test_variant_tracks_as_measured(variant):
    name, run = variant
    _assert_tracks(run, MEASURED[run.experiment.name, name])
    _assert_finite(run)


@pytest.fixture(scope="module")
def hysteresis_runs(sigmoid, sine, variant_runs):
    """x_rms and F_rms of each experiment at alpha x1 (the nominal runs), x2 and 0."""
    out = {}
    for exp, nominal in (("piezo-sigmoid", sigmoid), ("piezo-sine", sine)):
        runs = {"nominal": nominal, "x2": variant_runs[exp, "hysteresis x2"],
                "off": run_experiment(exp, {"PiezoPair.alpha": 0.0})}
        for label, run in runs.items():
            out[exp, label] = (run.metrics["x_rms"], run.metrics["F_rms"])
    return out


@pytest.mark.parametrize("exp, quantity, x2_band, off_band", [
    ("piezo-sine", 0, (1.15, 1.45), (0.65, 0.90)),      # measured 1.296, 0.792
    ("piezo-sine", 1, (1.12, 1.40), (0.70, 0.93)),      # measured 1.255, 0.830
    ("piezo-sigmoid", 0, (1.06, 1.18), (0.84, 0.96)),   # measured 1.117, 0.908
], ids=["sine x_rms", "sine F_rms", "sigmoid x_rms"])
def test_hysteresis_changes_the_tracking_error_both_ways(hysteresis_runs, exp, quantity, x2_band, off_band):
    """Hysteresis x2 raises the error, alpha = 0 lowers it, each by the measured share."""
    nominal = hysteresis_runs[exp, "nominal"][quantity]
    x2 = hysteresis_runs[exp, "x2"][quantity] / nominal
    off = hysteresis_runs[exp, "off"][quantity] / nominal
    assert x2_band[0] < x2 < x2_band[1], x2
    assert off_band[0] < off < off_band[1], off


@pytest.mark.parametrize("experiment", ["piezo-sine", "piezo-sigmoid"])
def test_figures_are_drawn(fmus, tmp_path, experiment):
    """What `cosim run piezo-sine --plot` calls (cosim.runs.outputs.write_outputs with plot, which draws
    cosim.analysis.figures_piezo's figures), on a short run past the contact hold."""
    from cosim.runs.outputs import write_outputs
    run = run_experiment(experiment, stop_time=0.6)
    assert run.status == "ok", run.error
    files = write_outputs(run, tmp_path / "out", plot=True)
    kinds = {"position", "force", "pd2", "weights"} | ({"sine"} if experiment == "piezo-sine" else set())
    assert kinds <= set(files)
    for kind in kinds:
        path = files[kind]
        assert path.is_file() and path.suffix == ".png", kind
        data = path.read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n"), kind
        assert len(data) > 20_000, (kind, len(data))       # a drawn figure, not an empty canvas
