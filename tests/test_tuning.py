"""cosim.systems.tuning: the bias path as a PID (both ways, exact), GB from open-loop steps, ``cosim identify``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller_fmu.baselines import PidLaw, triple_pole_pid
from controller_fmu.smc import SlidingModeNeuroController
from cosim.cli import main
from cosim.studies.swaps import CONTROLLERS
from cosim.systems.tuning import PidGains, SmcGains, estimate_gb, pid_from_smc, smc_from_pid
from plant_models.belt_drive import BeltDriveParameters
from tests.fmu_helpers import build_c_plant

BELT = dict(C=10.0, D=200.0, eta=1e-5, GB=63.0, Ts=1e-4)
CASES = [BELT, dict(C=1e4, D=400.0, eta=5e4, GB=0.35e-6, Ts=1e-4), dict(C=3.0, D=3.0, eta=2e-3, GB=7.5, Ts=1e-3),
         dict(C=0.7, D=1234.5, eta=0.25, GB=1e3, Ts=2.5e-5)]


# --- the equivalence, both ways ---------------------------------------------------------------
def test_the_belts_bias_path_is_the_pid_the_readme_states():
    pid = pid_from_smc(**BELT)
    K = 1e-5 * 63.0 / 1e-4                                    # 6.3 A s/m
    assert (pid.Kd, pid.Kp, pid.Ki, pid.Ts) == pytest.approx((K, K * 210.0, K * 2000.0, 1e-4), rel=1e-15)


@pytest.mark.parametrize("g", CASES)
def test_round_trip_smc_pid_smc_and_pid_smc_pid(g):
    which = "smaller" if g["C"] <= g["D"] else "larger"        # the piezo's C = 1e4 > D = 400 1/s
    back = smc_from_pid(*_kpid(pid_from_smc(**g)), g["GB"], g["Ts"], C_is=which)
    for name in ("C", "D", "eta", "GB", "Ts"):
        assert getattr(back, name) == pytest.approx(g[name], rel=1e-13, abs=0.0), name
    pid = pid_from_smc(**g)
    again = pid_from_smc(**vars(smc_from_pid(*_kpid(pid), g["GB"], g["Ts"], C_is=which)))
    for name in ("Kp", "Ki", "Kd", "Ts"):
        assert getattr(again, name) == pytest.approx(getattr(pid, name), rel=1e-13, abs=0.0), name


def test_c_is_the_smaller_root_unless_asked_otherwise():
    pid = pid_from_smc(**BELT)
    assert (smc_from_pid(*_kpid(pid), 63.0, 1e-4).C, smc_from_pid(*_kpid(pid), 63.0, 1e-4).D) == \
        pytest.approx((10.0, 200.0), rel=1e-14)
    swapped = smc_from_pid(*_kpid(pid), 63.0, 1e-4, C_is="larger")
    assert (swapped.C, swapped.D) == pytest.approx((200.0, 10.0), rel=1e-14)
    assert _kpid(pid_from_smc(**vars(swapped))) == pytest.approx(_kpid(pid), rel=1e-14)   # symmetric in C, D


def _kpid(p: PidGains):
    return p.Kp, p.Ki, p.Kd


def _frozen_law(g, w0_init=0.0):
    """The "frozen" controller's law (cosim.studies.swaps), unlimited: the e-weights held at zero."""
    assert CONTROLLERS["frozen"]["siso"] == ("AdalineSmc", {"adapt_e_weights": False})
    return SlidingModeNeuroController([[g["C"], 1.0]], g["GB"], g["D"], g["eta"], g["Ts"], adapt_e_weights=False,
                                      w0_init=[w0_init])


def _pid_law(pid: PidGains, integral: float = 0.0) -> PidLaw:
    law = PidLaw(pid.Kp, pid.Ki, pid.Kd, pid.Ts)
    law.set_state([integral, 0.0, 0.0])
    return law


def _errors(n: int, Ts: float, seed: int, scale: float = 1e-3):
    """A random error sequence and its backward difference (e_dot(0) random: the law has no e(-1))."""
    rng = np.random.default_rng(seed)
    e = np.cumsum(rng.normal(scale=scale, size=n)) + scale * np.sin(np.arange(n) * 0.01)
    de = np.empty(n)
    de[0] = rng.normal(scale=scale / Ts)
    de[1:] = np.diff(e) / Ts
    return e, de


@pytest.mark.parametrize("g", CASES)
@pytest.mark.parametrize("from_rest", [True, False])
def test_the_frozen_law_and_pid_law_give_the_same_u_for_the_same_errors(g, from_rest):
    e, de = _errors(4000, g["Ts"], seed=7)
    w0_init = 0.0 if from_rest else 0.37
    if from_rest:
        e, de = e - e[0], np.concatenate(([0.0], de[1:]))
    pid = pid_from_smc(**g)
    smc, law = _frozen_law(g, w0_init), _pid_law(pid, pid.integral_start(g["C"], g["D"], e[0], de[0], w0_init))
    u_smc = np.array([smc.step((a, b))[0] for a, b in zip(e, de)])
    u_pid = np.array([law.step(a, b) for a, b in zip(e, de)])
    scale = np.max(np.abs(u_smc))
    assert scale > 0
    assert np.max(np.abs(u_smc - u_pid)) <= 1e-12 * scale
    assert smc.W == [[0.0, 0.0]]


def test_with_an_analytic_e_dot_the_laws_differ_by_the_integral_of_the_mismatch():
    """The docstring's formula: u_smc - u_pid = K D (Ts sum_{j=1..k} e_dot(j) - (e(k) - e(0)))."""
    g = BELT
    e, de = _errors(3000, g["Ts"], seed=3)
    de = de + np.random.default_rng(4).normal(scale=0.05, size=de.size)   # not the difference of e
    pid = pid_from_smc(**g)
    smc, law = _frozen_law(g), _pid_law(pid, pid.integral_start(g["C"], g["D"], e[0], de[0]))
    diff = np.array([smc.step((a, b))[0] - law.step(a, b) for a, b in zip(e, de)])
    K = g["eta"] * g["GB"] / g["Ts"]
    mismatch = K * g["D"] * (g["Ts"] * np.cumsum(de) - (e - e[0]) - g["Ts"] * de[0])
    assert np.max(np.abs(mismatch)) > 1e-3                         # the case is not trivial
    assert np.max(np.abs(diff - mismatch)) <= 1e-9 * np.max(np.abs(mismatch))


def test_closed_loop_on_a_double_integrator_the_two_laws_give_the_same_u():
    """y'' = GB_true u - F: errors from the loop itself, e_dot the difference of the sampled e."""
    g, GB_true, F, Ts = BELT, 15.0, 2.0, BELT["Ts"]
    pid = pid_from_smc(**g)
    runs = []
    for make in (lambda: _frozen_law(g), lambda: _pid_law(pid)):
        law, y, v, e_prev, us = make(), 0.0, 0.0, 0.0, []
        for k in range(20000):
            r = 1e-3 * min(1.0, k * Ts / 0.2)                      # 1 mm ramp over 0.2 s, then hold
            e = r - y
            de = (e - e_prev) / Ts if k else 0.0
            u = law.step((e, de))[0] if isinstance(law, SlidingModeNeuroController) else law.step(e, de)
            a = GB_true * u - F
            v += a * Ts
            y += v * Ts
            e_prev = e
            us.append(u)
        runs.append(np.array(us))
    assert abs(runs[0][-1]) == pytest.approx(F / GB_true, rel=1e-3)   # the integral holds the load
    assert np.max(np.abs(runs[0] - runs[1])) <= 1e-12 * np.max(np.abs(runs[0]))


# --- refusals --------------------------------------------------------------------------------
@pytest.mark.parametrize("name, value, message", [
    ("C", -1.0, r"C = -1.0 1/s is out of range"), ("D", 0.0, r"D = 0.0 1/s is out of range"),
    ("eta", math.nan, r"eta = nan"), ("GB", math.inf, r"GB = inf"), ("Ts", "1e-4", r"Ts = '1e-4' must be a number"),
    ("Ts", True, r"Ts = True must be a number"),
])
def test_pid_from_smc_refuses_a_bad_argument_by_name(name, value, message):
    with pytest.raises(ValueError, match=message):
        pid_from_smc(**{**BELT, name: value})


@pytest.mark.parametrize("name, value, message", [
    ("Kp", 0.0, r"Kp = 0.0 A/m is out of range"), ("Ki", -2.0, r"Ki = -2.0"), ("Kd", math.nan, r"Kd = nan"),
    ("GB", -63.0, r"GB = -63.0"), ("Ts", 0.0, r"Ts = 0.0 s is out of range"),
])
def test_smc_from_pid_refuses_a_bad_argument_by_name(name, value, message):
    args = dict(zip(("Kp", "Ki", "Kd"), _kpid(pid_from_smc(**BELT))), GB=63.0, Ts=1e-4)
    with pytest.raises(ValueError, match=message):
        smc_from_pid(**{**args, name: value})


def test_smc_from_pid_refuses_complex_zeros_such_as_the_triple_pole_pid():
    tp = triple_pole_pid(63.0, 250.0)
    with pytest.raises(ValueError, match=r"Kp\^2 < 4 Ki Kd, the PID's zeros are complex"):
        smc_from_pid(tp["Kp"], tp["Ki"], tp["Kd"], 63.0, 1e-4)
    with pytest.raises(ValueError, match=r"C_is = 'middle'"):
        smc_from_pid(*_kpid(pid_from_smc(**BELT)), 63.0, 1e-4, C_is="middle")


def test_the_gains_are_frozen_dataclasses():
    pid, smc = pid_from_smc(**BELT), SmcGains(**BELT)
    with pytest.raises(AttributeError):
        pid.Kp = 1.0
    with pytest.raises(AttributeError):
        smc.eta = 1.0


# --- GB from open-loop steps -------------------------------------------------------------------
def belt_rigid_body_gb(p: BeltDriveParameters | None = None) -> float:
    """Kt r / (J_M + r^2 M_L) [m/(A s^2)]: the motor, the belt and the load as one rigid body."""
    p = p or BeltDriveParameters()
    return p.Kt * p.r / (p.J_M + p.r ** 2 * p.M_L)


@pytest.mark.parametrize("output, amplitude, m_load", [("y", 3.0, 2.0), ("y_true", 1.0, 2.0), ("y", 3.0, 10.0)])
def test_gb_of_the_belt_drive_is_its_rigid_body_gain_within_10_percent(fmus, output, amplitude, m_load):
    """A step identifies the rigid body (15.2 m/(A s^2) at 2 kg): the motor-side 63 of the experiments
    (Kt r / J_M, the load decoupled) lasts only behind the 0.25 ms current loop and the 171 Hz belt mode."""
    est = estimate_gb(fmus["BeltDrive"], "i_ref", output, amplitude=amplitude, parameters={"m_load": m_load})
    true = belt_rigid_body_gb(BeltDriveParameters(m_load=m_load))
    assert est.GB == pytest.approx(true, rel=0.10)          # measured 15.03 / 15.22 at 2 kg (-1.3 %)
    p = BeltDriveParameters()
    assert est.GB < 0.5 * p.Kt * p.r / p.J_M                 # not the motor-side gain
    assert est.unit == "m/(A.s2)"


@pytest.mark.parametrize("m, Kf, F_c, b", [(2.0, 20.0, 4.0, 10.0), (5.0, 10.0, 1.0, 2.0), (0.5, 3.0, 0.5, 4.0)])
def test_gb_of_the_c_plant_is_kf_over_m_within_10_percent(tmp_path, m, Kf, F_c, b):
    fmu = build_c_plant(tmp_path)
    est = estimate_gb(fmu, "u", "y", amplitude=1.0, parameters={"m": m, "Kf": Kf, "F_c": F_c, "b": b})
    assert est.GB == pytest.approx(Kf / m, rel=0.10)
    assert est.amplitudes == (1.0, 0.5) and est.window == (0.005, 0.05)


@pytest.fixture(scope="module")
def carriage(tmp_path_factory):
    return build_c_plant(tmp_path_factory.mktemp("c_plant"))


@pytest.mark.parametrize("kwargs, message", [
    (dict(input="y", output="y"), r"Carriage has no Real input 'y': its Real inputs are u"),
    (dict(input="u", output="m"), r"Carriage has no Real output 'm': its Real outputs are v, y"),
    (dict(input="u", output="y", amplitude=0.0), r"amplitude = 0"),
    (dict(input="u", output="y", amplitude=math.nan), r"amplitude = nan"),
    (dict(input="u", output="y", duration=1e-3), r"duration = 0.001 s is out of range: must be at least 20 steps"),
    (dict(input="u", output="y", skip=0.05), r"skip = 0.05 s is out of range"),
    # 0.15 A: 3 N against 4 N of stiction, the carriage does not move
    (dict(input="u", output="y", amplitude=0.15), r"did not accelerate with u = 0.15 .* try a larger amplitude"),
    # 0.3 A: moves at U but not at U/2 (stuck)
    (dict(input="u", output="y", amplitude=0.3), r"did not accelerate with u = 0.15"),
])
def test_estimate_gb_refuses_bad_input_clearly(carriage, kwargs, message):
    with pytest.raises(ValueError, match=message):
        estimate_gb(carriage, **kwargs)


def test_estimate_gb_refuses_what_is_no_fmu(tmp_path):
    with pytest.raises(ValueError, match=r"'NoSuchPlant' is neither an FMU file nor a project FMU"):
        estimate_gb("NoSuchPlant", "u", "y")
    text = tmp_path / "plant.fmu"
    text.write_text("not a zip")
    with pytest.raises(ValueError, match=r"plant.fmu' is not an FMU: "):
        estimate_gb(text, "u", "y")


# --- cosim identify ------------------------------------------------------------------------------
def test_cosim_identify_prints_gb(carriage, capsys):
    assert main(["identify", str(carriage), "--input", "u", "--output", "y", "--amplitude", "2"]) == 0
    out = capsys.readouterr().out
    GB = estimate_gb(carriage, "u", "y", amplitude=2.0).GB
    assert out.startswith(f"GB = {GB:.6g} m/(A.s2)\n") and 9.0 < GB < 11.0
    assert "with u held at 2 and 1" in out


def test_cosim_identify_of_a_project_fmu_by_name(fmus, capsys):
    assert main(["identify", "BeltDrive", "--input", "i_ref", "--output", "y", "--amplitude", "3",
                 "--duration", "0.1"]) == 0
    GB = float(capsys.readouterr().out.split()[2])
    assert GB == pytest.approx(belt_rigid_body_gb(), rel=0.10)


@pytest.mark.parametrize("argv, message", [
    (["--input", "x", "--output", "y"], "cosim: error: Carriage has no Real input 'x'"),
    (["--input", "u", "--output", "y", "--amplitude", "0.15"], "cosim: error: Carriage.y did not accelerate"),
    (["--input", "u", "--output", "y", "--duration", "-1"], "cosim: error: duration = -1.0 s is out of range"),
])
def test_cosim_identify_bad_input_is_one_line_and_exit_2(carriage, capsys, argv, message):
    assert main(["identify", str(carriage), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1, err


# --- the baselines' gains from the experiment's GB -----------------------------------------------
def _of(exp, comp):
    return {k.split(".", 1)[1]: v for k, v in exp.parameters.items() if k.startswith(comp + ".")}


def test_the_belt_and_piezo_baselines_keep_the_fmus_default_gains_exactly():
    """The studies' numbers are unchanged: the gains derived from GB = 63 (GB_x, GB_F, Ts) are the defaults."""
    from controller_fmu import pid_fmu, pid_mimo_fmu
    from cosim.studies.swaps import apply_controller

    for name in ("belt-sigmoid", "belt-pulse"):
        pid = _of(apply_controller(name, "pid"), "Pid")
        assert {k: pid[k] for k in ("Kp", "Ki", "Kd", "Tt")} == pid_fmu._GAINS and pid["C"] == 10.0
        assert _of(apply_controller(name, "bl-smc"), "BoundaryLayerSmc")["GB"] == 63.0
    for name in ("piezo-sigmoid", "piezo-sine"):
        mimo = _of(apply_controller(name, "pid"), "PidMimo")
        for ch, want in (("x", pid_mimo_fmu._X), ("F", pid_mimo_fmu._F)):
            assert {k: mimo[f"{k}_{ch}"] for k in ("Kp", "Ki", "Tt")} == want
        bl = _of(apply_controller(name, "bl-smc"), "BoundaryLayerSmcMimo")
        assert (bl["GB_x"], bl["GB_F"]) == (0.35e-6, 1.8)


def test_an_experiment_with_another_gb_gets_baselines_tuned_to_it():
    from controller_fmu.baselines import simc_pi
    from cosim.systems.experiments import get_experiment
    from cosim.studies.swaps import apply_controller

    belt = get_experiment("belt-sigmoid").with_parameters({"AdalineSmc.GB": "10", "AdalineSmc.C": 5.0})
    pid = _of(apply_controller(belt, "pid"), "Pid")
    assert {k: pid[k] for k in ("Kp", "Ki", "Kd", "Tt", "C")} == pytest.approx(
        {**triple_pole_pid(10.0, 250.0), "C": 5.0}, rel=1e-15)
    assert _of(apply_controller(belt, "bl-smc"), "BoundaryLayerSmc")["GB"] == "10"   # shared, as given
    piezo = get_experiment("piezo-sine").with_parameters({"MadalineSmc.GB_x": 0.7e-6, "MadalineSmc.Ts": 2e-4})
    mimo = _of(apply_controller(piezo, "pid"), "PidMimo")
    want = simc_pi(0.7e-6, 0.159e-3, 1e-4, 1.0 / 1500.0)
    assert (mimo["Kp_x"], mimo["Ki_x"], mimo["Tt_x"]) == pytest.approx((want["Kp"], want["Ki"], want["Tt"]),
                                                                       rel=1e-15)
    assert mimo["Kp_F"] == pytest.approx(simc_pi(1.8, 0.159e-3, 1e-4, 1.0 / 1500.0)["Kp"], rel=1e-15)


def test_a_gb_that_is_no_number_is_refused_by_name():
    from cosim.systems.experiments import get_experiment
    from cosim.studies.swaps import apply_controller

    with pytest.raises(ValueError, match=r"AdalineSmc.GB = 'fast': must be a number"):
        apply_controller(get_experiment("belt-sigmoid").with_parameters({"AdalineSmc.GB": "fast"}), "pid")
    with pytest.raises(ValueError, match=r"GB = -63.0 m/\(A.s2\) is out of range"):
        apply_controller(get_experiment("belt-sigmoid").with_parameters({"AdalineSmc.GB": -63.0}), "pid")
