"""The belt-drive physics: resonance, friction, integration accuracy, encoder."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant_models.belt_drive import BeltDrive, BeltDriveParameters

H = 1e-4


def _free_oscillation_frequency(params: BeltDriveParameters, stretch: float, T: float = 0.2) -> float:
    plant = BeltDrive(params)
    plant.theta = stretch / params.r          # belt stretched by `stretch`, everything at rest
    delta = []
    for _ in range(int(T / H)):
        plant.step(0.0, H)
        delta.append(params.r * plant.theta - plant.x)
    delta = np.array(delta)
    signs = np.signbit(delta)
    crossings = np.nonzero(signs[1:] != signs[:-1])[0]
    # linear interpolation of the zero crossings; half a period between neighbours
    tc = [(k + delta[k] / (delta[k] - delta[k + 1])) * H for k in crossings]
    return 1.0 / (2 * np.mean(np.diff(tc)))


@pytest.mark.parametrize("xa0", [0.20, 1.0])
def test_free_belt_oscillation_matches_the_analytic_resonance(xa0):
    """Friction and damping off: the free oscillation is sqrt(k_b (1/M_L + r^2/J_M)) / 2 pi within 2 %."""
    p = BeltDriveParameters(T_c=0, b_m=0, F_c=0, F_s=0, b_v=0, zeta_b=0, xa0=xa0)
    f = _free_oscillation_frequency(p, stretch=1e-5)
    assert f == pytest.approx(p.resonance_hz(0.0), rel=0.02)


def test_resonance_values_of_plants_md():
    p = BeltDriveParameters()
    assert p.resonance_hz(0.0) == pytest.approx(171, abs=1)
    assert p.resonance_hz(0.2) == pytest.approx(125, abs=1)
    assert p.resonance_hz(1.0) == pytest.approx(84, abs=1)


def _travel(current: float, T: float = 0.5):
    plant = BeltDrive(BeltDriveParameters())
    v_max = 0.0
    for _ in range(int(T / H)):
        plant.step(current, H)
        v_max = max(v_max, abs(plant.v))
    return plant.x, v_max


def test_current_below_breakaway_does_not_break_the_carriage_loose():
    """0.1 A pushes 5.7 N, below the 12 N breakaway: the carriage stays in the tanh band.

    The regularised friction lets it creep at about v_eps atanh(F/F_s) (< 1 mm/s here),
    never sliding; 0.3 A (17 N) breaks it loose and it travels a hundred times further.
    """
    p = BeltDriveParameters()
    x_below, v_below = _travel(0.1)
    x_above, v_above = _travel(0.3)
    assert v_below < p.v_eps
    assert 0 <= x_below < 0.5e-3
    assert v_above > 100 * p.v_eps
    assert x_above > 100 * x_below


def test_zero_current_keeps_the_drive_at_rest():
    plant = BeltDrive()
    for _ in range(1000):
        plant.step(0.0, H)
    assert plant.get_state() == [0.0, 0.0, 0.0, 0.0, 0.0]


def _run(substeps: int, T: float = 0.4):
    plant = BeltDrive(BeltDriveParameters(substeps=substeps))
    out = []
    for k in range(int(T / H)):
        t = k * H
        u = 2.5 * math.sin(2 * math.pi * 4 * t) + (3.0 if 0.1 < t < 0.25 else 0.0)   # slides, stops, reverses
        plant.step(u, H)
        out.append((plant.y_true, plant.x, plant.omega, plant.v, plant.i, plant.belt_force()))
    return np.array(out)


def test_rk4_at_the_default_substeps_matches_a_ten_times_finer_step():
    """Max difference relative to each signal's range < 1e-5.

    Measured at the default single substep: positions 8e-9, speeds 2e-7 and 6e-8, belt
    force 1.3e-6; the current is exact (4e-16).
    """
    default = BeltDriveParameters().substeps
    coarse, fine = _run(default), _run(10 * default)
    span = np.ptp(fine, axis=0)
    rel = np.abs(coarse - fine).max(axis=0) / span
    assert np.all(rel < 1e-5), rel


def test_encoder_quantises_to_whole_counts():
    p = BeltDriveParameters()
    plant = BeltDrive(p)
    count = 2 * math.pi * p.r / p.encoder_cpr
    assert count == pytest.approx(4.03e-6, rel=1e-3)
    plant.theta = 2.5 * count / p.r
    assert plant.y == pytest.approx(2 * count)
    assert plant.y_true == pytest.approx(2.5 * count)
    plant.theta = -0.5 * count / p.r
    assert plant.y == pytest.approx(-count)


@pytest.mark.parametrize("name, value", [("m_load", -1.0), ("Kt", 0.0), ("c_spec", -5.0),
                                         ("substeps", 0), ("encoder_cpr", 0), ("tau_i", 0.0)])
def test_bad_parameters_are_refused_by_name(name, value):
    with pytest.raises(ValueError, match=name):
        BeltDrive(BeltDriveParameters(**{name: value}))


def test_leaving_the_stroke_is_reported():
    plant = BeltDrive()
    assert plant.stroke_violation() is None
    plant.x = 1.45                                  # span A = 1.65 m > (1.7 + 1.5)/2
    assert "has left its stroke" in plant.stroke_violation()
    plant.x = -0.15
    assert "[-0.1, 1.4] m" in plant.stroke_violation()


def test_start_outside_the_stroke_is_refused():
    with pytest.raises(ValueError, match="xa0"):
        BeltDrive(BeltDriveParameters(xa0=0.05))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m_load=st.floats(0.0, 50.0), c_spec=st.floats(1e4, 1e6),
       substeps=st.integers(1, 4))
def test_state_stays_finite_under_any_bounded_current(seed, m_load, c_spec, substeps):
    rng = np.random.default_rng(seed)
    plant = BeltDrive(BeltDriveParameters(m_load=m_load, c_spec=c_spec, substeps=substeps))
    decay = math.exp(-H / plant.params.tau_i)
    i_max = plant.params.i_max
    for u in rng.uniform(-20.0, 20.0, size=500):      # beyond i_max: the drive clips it
        i_before = plant.i
        plant.step(float(u), H)
        # the current loop is exact: i relaxes towards the clipped command over the step
        i_cmd = min(max(float(u), -i_max), i_max)
        assert plant.i == pytest.approx(i_cmd + (i_before - i_cmd) * decay, rel=1e-12, abs=1e-12)
    assert all(math.isfinite(x) for x in plant.get_state())


@pytest.mark.parametrize("m_load", [0.0, 2.0, 10.0])
def test_current_step_gives_the_rigid_body_acceleration(m_load):
    """Friction off, a 1 A step: motor and carriage accelerate together at r Kt i / J_total,
    J_total = J_m + J_1 + r^2 (m_carr + J_2/r^2 + m_belt + m_load), computed here from the
    parameters (not from the model's M_L). The belt oscillation rides on the parabola; a
    quadratic fit over 20-100 ms gives the acceleration within 0.05 % (measured 0.03 % for
    y, 0.01 % for x at 2 kg); a load mass doubled inside the dynamics is off by 35 %."""
    p = BeltDriveParameters(T_c=0, b_m=0, F_c=0, F_s=0, b_v=0, m_load=m_load)
    plant = BeltDrive(p)
    i = 1.0
    t, y, x = [], [], []
    for k in range(1000):
        plant.step(i, H)
        t.append((k + 1) * H)
        y.append(plant.y_true)
        x.append(plant.x)
    t, y, x = np.array(t), np.array(y), np.array(x)
    late = t > 0.02                                    # current settled (tau_i = 0.25 ms)
    J_total = p.J_m + p.J_1 + p.r ** 2 * (p.m_carr + p.J_2 / p.r ** 2 + p.m_belt + m_load)
    expected = p.r * p.Kt * i / J_total
    assert 2 * np.polyfit(t[late], y[late], 2)[0] == pytest.approx(expected, rel=5e-4)
    assert 2 * np.polyfit(t[late], x[late], 2)[0] == pytest.approx(expected, rel=5e-4)


# ---------------------------------------------------------------- the right values (issue 16: mutation testing)
def test_defaults_are_the_values_of_plants_md():
    """Every default is the plants.md section 1 table: a changed default is a different rig."""
    p = BeltDriveParameters()
    table = dict(Kt=0.60, J_m=0.8e-4, J_1=0.2e-4, i_max=6.6, tau_i=0.25e-3, T_c=0.02, b_m=2e-5, w_s=0.05,
                 r=0.0105, m_carr=0.6, J_2=1e-5, m_load=2.0, c_spec=1.5e5, zeta_b=0.05, L_ax=1.70,
                 xa0=0.20, F_c=8.0, F_s=12.0, v_st=0.01, b_v=15.0, v_eps=1e-3, encoder_cpr=16384)
    for name, value in table.items():
        assert getattr(p, name) == value, name
    assert p.m_belt == pytest.approx(0.0459 * 3.4, rel=1e-15)
    assert p.stroke == 1.5 and p.quantize is True and p.substeps == 1


def _plants_md_rhs(p: BeltDriveParameters, th, w, x, v, i, u):
    """d/dt (theta, omega, x, v, i) of the plants.md section 1 equations, written out anew here."""
    L_A = max(p.xa0 + x, 0.02)
    L_B = max(2 * p.L_ax - p.xa0 - x, 0.02)
    k_b = p.c_spec * (1 / L_A + 1 / L_B)
    J_M = p.J_m + p.J_1
    M_L = p.m_carr + p.J_2 / p.r ** 2 + p.m_belt + p.m_load
    m_red = 1 / (1 / M_L + p.r ** 2 / J_M)
    F_b = k_b * (p.r * th - x) + 2 * p.zeta_b * math.sqrt(k_b * m_red) * (p.r * w - v)
    F_st = p.F_c + (p.F_s - p.F_c) * math.exp(-(v / p.v_st) ** 2)
    return (w,
            (p.Kt * i - p.r * F_b - (p.T_c * math.tanh(w / p.w_s) + p.b_m * w)) / J_M,
            v,
            (F_b - (F_st * math.tanh(v / p.v_eps) + p.b_v * v)) / M_L,
            (min(max(u, -p.i_max), p.i_max) - i) / p.tau_i), F_b


#: (x [m], v [m/s], omega - v/r [rad/s], belt stretch [m], i [A]): the Stribeck band, the carriage and
#: motor tanh bands, sliding both ways, and both spans clipped at 0.02 m (span A 0.01 m, span B 0.01 m)
_STATES = [(0.1, 0.01, 5.0, 2e-5, 1.5), (-0.19, -0.003, -2.0, -1e-5, -0.8), (3.19, 0.2, 30.0, 4e-5, 3.0),
           (0.5, 5e-4, 0.03 - 5e-4 / 0.0105, 3e-6, 0.05), (1.2, -0.05, -0.5, -7e-6, 0.0)]


@pytest.mark.parametrize("x, v, slip, stretch, i", _STATES)
def test_belt_force_is_the_closed_form_of_plants_md(x, v, slip, stretch, i):
    """F_b = k_b (r theta - x) + 2 zeta_b sqrt(k_b m_red) (r omega - v), spans clipped at 0.02 m."""
    p = BeltDriveParameters()
    plant = BeltDrive(p)
    plant.set_state([(x + stretch) / p.r, v / p.r + slip, x, v, i])
    assert plant.belt_force() == pytest.approx(_plants_md_rhs(p, *plant.get_state(), i)[1], rel=1e-12)


@pytest.mark.parametrize("m_load, zeta_b", [(2.0, 0.05), (10.0, 0.3)])
@pytest.mark.parametrize("x, v, slip, stretch, i", _STATES)
def test_a_tiny_step_moves_the_state_along_the_plants_md_derivative(x, v, slip, stretch, i, m_load, zeta_b):
    """One step of h = 1e-9 s from a state with the current settled (i = u): (state(h) - state(0)) / h is
    the right-hand side of the plants.md equations within 1e-5 (the O(h) remainder is below 1e-6); for
    theta and x, plus the rounding of the position itself (a few ulp of it, over h)."""
    p = BeltDriveParameters(m_load=m_load, zeta_b=zeta_b)
    plant = BeltDrive(p)
    state = [(x + stretch) / p.r, v / p.r + slip, x, v, i]
    plant.set_state(state)
    h = 1e-9
    plant.step(i, h)
    slope = [(a - b) / h for a, b in zip(plant.get_state(), state)]
    expected = _plants_md_rhs(p, *state, i)[0]
    for k in range(4):
        rounding = 4 * math.ulp(state[k]) / h if k in (0, 2) else 0.0
        assert slope[k] == pytest.approx(expected[k], rel=1e-5, abs=rounding), ("theta", "omega", "x", "v")[k]
    assert plant.i == i


def test_a_run_matches_an_independent_fine_rk4_of_plants_md():
    """30 ms of a current command switching every 5 ms between -2 and 4 A (current transients, slip,
    reversals) at h = 1e-4 s with 4 substeps against RK4 of the five plants.md ODEs (the current loop
    as an ODE too) at 2 us. Bound: 1e-5 of each signal's range. Measured: 1e-4 with 1 substep (this
    run is harsher than the one above), 1e-5 with 2, 3e-9 with 10: fourth order, as RK4 should be."""
    p = BeltDriveParameters(substeps=4)
    commands = [3.0, -2.0, 4.0, 0.5, -1.0, 2.0]          # A, 5 ms each

    def u_at(t):
        return commands[min(int(t / 5e-3 + 1e-9), len(commands) - 1)]

    plant = BeltDrive(p)
    n_ref = 50
    dt = H / n_ref
    y = [0.0] * 5
    out, ref = [], []
    for k in range(300):
        u = u_at(k * H)
        plant.step(u, H)
        out.append(plant.get_state())
        for _ in range(n_ref):
            k1 = _plants_md_rhs(p, *y, u)[0]
            k2 = _plants_md_rhs(p, *[a + 0.5 * dt * b for a, b in zip(y, k1)], u)[0]
            k3 = _plants_md_rhs(p, *[a + 0.5 * dt * b for a, b in zip(y, k2)], u)[0]
            k4 = _plants_md_rhs(p, *[a + dt * b for a, b in zip(y, k3)], u)[0]
            y = [a + dt / 6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)]
        ref.append(y)
    out, ref = np.array(out), np.array(ref)
    rel = np.abs(out - ref).max(axis=0) / np.ptp(ref, axis=0)
    assert np.all(rel < 1e-5), rel


def test_span_range_and_the_stroke_check_follow_the_geometry():
    """Span A may run from (L_ax - stroke)/2 to (L_ax + stroke)/2: with L_ax = 2 m and a 0.8 m stroke,
    0.6 m to 1.4 m, so the carriage of xa0 = 1 m may go from -0.4 m to +0.4 m."""
    p = BeltDriveParameters(L_ax=2.0, stroke=0.8, xa0=1.0)
    assert p.span_range() == pytest.approx((0.6, 1.4), rel=1e-15)
    plant = BeltDrive(p)
    for x, inside in [(-0.39, True), (-0.41, False), (0.39, True), (0.41, False)]:
        plant.x = x
        assert (plant.stroke_violation() is None) == inside, x
    for xa0, ok in [(0.61, True), (0.59, False), (1.39, True), (1.41, False)]:
        if ok:
            BeltDrive(BeltDriveParameters(L_ax=2.0, stroke=0.8, xa0=xa0))
        else:
            with pytest.raises(ValueError, match="xa0"):
                BeltDrive(BeltDriveParameters(L_ax=2.0, stroke=0.8, xa0=xa0))


@pytest.mark.parametrize("name, value, text", [("m_load", math.inf, "m_load = inf is not finite"),
                                               ("b_v", math.nan, "b_v = nan is not finite"),
                                               ("stroke", 1.8, "stroke = 1.8 m is out of range"),
                                               ("F_c", -0.5, "F_c = -0.5 is out of range: must be >= 0")])
def test_non_finite_values_and_a_stroke_longer_than_the_axis_are_refused(name, value, text):
    with pytest.raises(ValueError, match=name) as err:
        BeltDrive(BeltDriveParameters(**{name: value}))
    assert text in str(err.value)
    BeltDrive(BeltDriveParameters(stroke=1.7, xa0=0.85))          # a stroke as long as the axis is fine
