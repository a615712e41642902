"""Tests of the piezo-pair plant physics (plant_models.piezo_pair, plants.md section 2)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant_models.piezo_pair import STATE_SIZE, PiezoPair, PiezoPairParameters

H = 1e-4  # communication step [s]
P0 = PiezoPairParameters()
SLEW = P0.I_max / P0.C_p  # amplifier slew limit [V/s], about 1.1e4


def run(params, commands, h=H):
    """Step a fresh plant through ``commands``; return an array of the outputs per step."""
    plant = PiezoPair(params)
    rows = []
    for c1, c2 in commands:
        plant.step(c1, c2, h)
        rows.append((plant.t, plant.x1, plant.x2, plant.v1, plant.v2, plant.V1, plant.V2,
                     plant.h1, plant.h2, plant.F, plant.x1_meas, plant.F_meas))
    return np.array(rows)


T, X1, X2, VEL1, VEL2, U1, U2, HY1, HY2, FF, X1M, FM = range(12)


def contact_run():
    """Commands that close the gap, load the cell, release it, and hit it again.

    Slow ramps (contact onset near 50 V, release on the way down), slew-limited steps
    (impact at about 1e-2 m/s closing speed, then release), and sinusoids in contact.
    """
    c = []
    for k in range(200):
        v = 150.0 * k / 200
        c.append((v, 0.9 * v))
    c += [(150.0, 135.0)] * 50
    for k in range(200):
        v = 150.0 * (1 - k / 200)
        c.append((v, 0.9 * v))
    c += [(0.0, 0.0)] * 50
    c += [(120.0, 120.0)] * 100 + [(0.0, 0.0)] * 100
    c += [(90 + 40 * math.sin(2 * math.pi * k / 50), 90 - 30 * math.sin(2 * math.pi * k / 70))
          for k in range(200)]
    return c


# ---------------------------------------------------------------- 1. hysteresis loop
def bouc_wen_loop_widths(alpha, d, beta, gamma, v_max=150.0, n=6000, cycles=4):
    """Rate-independent Bouc-Wen loop x(V) = d*V - h(V) for triangular sweeps 0 -> v_max -> 0.

    Integrates dh/dV = alpha*d - beta*s*h - gamma*|h| (s = sign of dV) by RK4 in V,
    independently of the plant's closed form. Returns the loop width / stroke per cycle
    (the first cycle starts at h = 0; later cycles converge to the steady loop).
    """

    def f(h, s):
        return alpha * d - beta * s * h - gamma * abs(h)

    dv = v_max / n
    h = 0.0
    widths = []
    for _ in range(cycles):
        branches = []
        for s in (1.0, -1.0):
            hs = [h]
            for _ in range(n):
                k1 = f(h, s)
                k2 = f(h + 0.5 * s * dv * k1, s)
                k3 = f(h + 0.5 * s * dv * k2, s)
                k4 = f(h + s * dv * k3, s)
                h += s * dv / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
                hs.append(h)
            branches.append(np.array(hs))
        up, down = branches[0], branches[1][::-1]
        v = np.linspace(0.0, v_max, n + 1)
        stroke = max((d * v - up).max(), (d * v - down).max())
        widths.append(np.max(np.abs(up - down)) / stroke)
    return widths


def sweep_widths(alpha, cycles=2, period=1.0):
    """Plant response to triangular V1 sweeps 0 -> 150 V -> 0 (out of contact).

    Returns the loop width (ascending vs descending x1 at the same actual voltage V1) as a
    fraction of the stroke max(x1), for each cycle.
    """
    params = PiezoPairParameters(g0=1e-3, alpha=alpha, sensor_noise=False)
    n = int(round(period / H))
    cmd = [150.0 * (2 * k / n if k <= n // 2 else 2 - 2 * k / n) for k in range(1, n + 1)]
    out = run(params, [(c, 0.0) for c in cmd * cycles])
    assert np.all(out[:, FF] == 0.0)
    widths = []
    for j in range(cycles):
        v = out[j * n:(j + 1) * n, U1]
        x = out[j * n:(j + 1) * n, X1]
        i = int(np.argmax(v))
        va, xa = v[:i + 1], x[:i + 1]
        vd, xd = v[i:][::-1], x[i:][::-1]
        assert np.all(np.diff(va) > 0) and np.all(np.diff(vd) > 0)
        grid = np.linspace(max(va[0], vd[0]), min(va[-1], vd[-1]), 4001)
        width = np.max(np.abs(np.interp(grid, vd, xd) - np.interp(grid, va, xa)))
        widths.append(width / x.max())
    return widths


def test_hysteresis_loop_width_matches_bouc_wen():
    p = P0
    expected = bouc_wen_loop_widths(p.alpha, p.d1, p.beta, p.gamma)
    # Steady Bouc-Wen loop with the plants.md values: 10.77 % of the stroke ("about 11 %");
    # the first loop, starting from h = 0, is wider: 11.97 %.
    assert expected[-1] == pytest.approx(0.1077, abs=5e-4)
    assert expected[0] == pytest.approx(0.1197, abs=5e-4)
    first, second = sweep_widths(p.alpha)
    # Bouc-Wen is rate independent; at 300 V/s the plant adds only a viscous lag of about
    # 2*(b_p/k_p)*d1*300 V/s = 1.7 nm (2.4e-5 of the stroke) to the loop, and the amplifier
    # lag is removed by using the actual V1 as abscissa. Hence the 1e-3 tolerance.
    assert first == pytest.approx(expected[0], abs=1e-3)
    assert second == pytest.approx(expected[1], abs=1e-3)
    assert 0.10 < second < 0.115


def test_no_hysteresis_without_alpha():
    # alpha = 0: h stays 0, the stack is linear; only the viscous lag above remains,
    # at most 2.4e-5 of the stroke. A bound of 1e-4 is 1000 times below the 11 % loop.
    first, second = sweep_widths(0.0)
    assert first < 1e-4 and second < 1e-4


# ---------------------------------------------------------------- 2. integration accuracy
def test_default_integration_matches_10x_finer():
    """Default substeps vs 10x more over a run with contact onsets, releases and impacts.

    Bound: 1e-4 of the range of x1 (32 um here) and of F (430 N here), i.e. 3 nm and 0.04 N,
    below the sensor noise (sigma_x = 10 nm = 3e-4 of the range, sigma_F = 0.05 N = 1.2e-4):
    the integration error is invisible to the controller. Measured: 5.2e-5 (x1) and 6.9e-5
    (F) with 4 substeps; 2 substeps give 1.9e-4 and 2.5e-4 and fail this bound.
    """
    commands = contact_run()
    coarse = run(PiezoPairParameters(sensor_noise=False), commands)
    fine = run(PiezoPairParameters(sensor_noise=False, substeps=10 * P0.substeps), commands)
    contact = fine[:, FF] > 0.0
    assert 0.3 < contact.mean() < 0.9
    assert np.count_nonzero(np.diff(contact.astype(int)) == 1) >= 2  # two onsets at least
    range_x = np.ptp(fine[:, X1])
    range_f = np.ptp(fine[:, FF])
    assert range_x > 20e-6 and range_f > 300.0
    err_x = np.max(np.abs(coarse[:, X1] - fine[:, X1])) / range_x
    err_f = np.max(np.abs(coarse[:, FF] - fine[:, FF])) / range_f
    assert err_x < 1e-4, err_x
    assert err_f < 1e-4, err_f


def _rk4_reference(params, commands, h, n):
    """Direct RK4 of the plants.md equations, n substeps per communication step."""
    p = params
    bp = 2.0 * p.zeta * math.sqrt(p.k_p * p.m_e)
    slew = p.I_max / p.C_p

    def force(x1, v1, x2, v2):
        delta = x1 + x2 - p.g0
        return max(0.0, p.k_L * delta + p.c_L * (v1 + v2)) if delta > 0.0 else 0.0

    def rhs(y, c1, c2):
        x1, v1, x2, v2, V1, V2, h1, h2 = y
        r1 = min(max((c1 - V1) / p.tau_a, -slew), slew)
        r2 = min(max((c2 - V2) / p.tau_a, -slew), slew)
        F = force(x1, v1, x2, v2)
        return (v1, (p.k_p * (p.d1 * V1 - h1 - x1) - bp * v1 - F) / p.m_e,
                v2, (p.k_p * (p.d2 * V2 - h2 - x2) - bp * v2 - F) / p.m_e,
                r1, r2,
                p.alpha * p.d1 * r1 - p.beta * abs(r1) * h1 - p.gamma * r1 * abs(h1),
                p.alpha * p.d2 * r2 - p.beta * abs(r2) * h2 - p.gamma * r2 * abs(h2))

    y = [0.0] * 8
    dt = h / n
    out = []
    for c1, c2 in commands:
        c1 = min(max(c1, p.V_min), p.V_max)
        c2 = min(max(c2, p.V_min), p.V_max)
        for _ in range(n):
            k1 = rhs(y, c1, c2)
            k2 = rhs([a + 0.5 * dt * b for a, b in zip(y, k1)], c1, c2)
            k3 = rhs([a + 0.5 * dt * b for a, b in zip(y, k2)], c1, c2)
            k4 = rhs([a + dt * b for a, b in zip(y, k3)], c1, c2)
            y = [a + dt / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
                 for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)]
        out.append((y[0], force(*y[:4]), y[4], y[6]))
    return np.array(out)


def test_matches_direct_rk4_of_the_model_equations():
    """The closed-form amplifier/hysteresis and the exact mechanics solve the plants.md ODEs.

    Small gap: onset at 1.3 ms, loaded, release at 5.8 ms; then, while the stacks ring near
    the cell, a 90 V command reversal drives them in again at 6.08 ms with a bounce whose
    separation lasts only 14 us, inside one 25 us substep. Reference: direct RK4 of the equations with
    2e-7 s steps (its own error: 2e-8 V, under 1 pm in x1, 1e-3 N in F). Bounds as in the
    10x test: 3 nm in x1 and 0.04 N in F, below the sensor noise. Measured: 0.5 nm and
    6e-3 N; without the search for switches inside a substep the bounce is missed (0.23 N).
    """
    params = PiezoPairParameters(g0=10e-6, sensor_noise=False)
    commands = ([(40.0, 36.0)] * 30 + [(0.0, 0.0)] * 20 + [(-30.0, 20.0)] * 10
                + [(60.0, 60.0)] * 30)
    ref = _rk4_reference(params, commands, H, 500)
    out = run(params, commands)
    assert ref[0, 1] == 0.0 and np.all(ref[58:60, 1] == 0.0) and ref[-1, 1] > 50.0
    assert np.count_nonzero(ref[:, 1] > 0) > 60
    assert np.max(np.abs(out[:, U1] - ref[:, 2])) < 1e-6
    assert np.max(np.abs(out[:, HY1] - ref[:, 3])) < 1e-13
    assert np.max(np.abs(out[:, X1] - ref[:, 0])) < 3e-9
    assert np.max(np.abs(out[:, FF] - ref[:, 1])) < 0.04


# ---------------------------------------------------------------- 3. no contact, no force
def test_force_exactly_zero_while_gap_open_and_no_chatter():
    out = run(PiezoPairParameters(sensor_noise=False), contact_run()[:500])
    gap_open = out[:, X1] + out[:, X2] < P0.g0
    assert gap_open.sum() > 100
    assert np.all(out[gap_open, FF] == 0.0)
    assert np.all(out[:, FF] >= 0.0)
    # one slow ramp up and down: exactly one onset and one release, no chattering
    loaded = (out[:, FF] > 0.0).astype(int)
    assert np.count_nonzero(np.diff(loaded) == 1) == 1
    assert np.count_nonzero(np.diff(loaded) == -1) == 1


def test_initial_state():
    plant = PiezoPair(PiezoPairParameters(sensor_noise=False))
    assert (plant.t, plant.x1, plant.x2, plant.v1, plant.v2) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert (plant.V1, plant.V2, plant.h1, plant.h2, plant.F) == (0.0, 0.0, 0.0, 0.0, 0.0)
    plant.step(0.0, 0.0, H)
    assert plant.x1 == 0.0 and plant.F == 0.0 and plant.t == H


# ---------------------------------------------------------------- 4. static contact force
@pytest.mark.parametrize("v1, v2", [(120.0, 100.0), (150.0, 60.0), (70.0, 70.0)])
def test_static_contact_force(v1, v2):
    p = PiezoPairParameters(sensor_noise=False)
    plant = PiezoPair(p)
    for _ in range(300):  # 30 ms: 100 decay times of the slowest mode (0.3 ms)
        plant.step(v1, v2, H)
    a1 = p.d1 * plant.V1 - plant.h1
    a2 = p.d2 * plant.V2 - plant.h2
    # k_p*(a_i - x_i) = F and F = k_L*(x1 + x2 - g0)  =>  F = k_L*(a1 + a2 - g0)/(1 + 2k_L/k_p)
    f_static = p.k_L * (a1 + a2 - p.g0) / (1.0 + 2.0 * p.k_L / p.k_p)
    assert f_static > 10.0
    assert plant.F == pytest.approx(f_static, rel=1e-9)
    assert p.k_p * (a1 - plant.x1) == pytest.approx(plant.F, rel=1e-8)
    assert p.k_p * (a2 - plant.x2) == pytest.approx(plant.F, rel=1e-8)
    assert p.k_L * (plant.x1 + plant.x2 - p.g0) == pytest.approx(plant.F, rel=1e-8)


# ---------------------------------------------------------------- 5. sensor noise
def test_noise_seeded_and_switchable():
    commands = contact_run()[:400]
    a = run(PiezoPairParameters(seed=7), commands)
    b = run(PiezoPairParameters(seed=7), commands)
    c = run(PiezoPairParameters(seed=8), commands)
    assert np.array_equal(a, b)
    assert not np.any(a[:, X1M] == c[:, X1M])
    assert np.array_equal(a[:, X1], c[:, X1])  # the noise does not touch the physics
    off = run(PiezoPairParameters(sensor_noise=False), commands)
    assert np.array_equal(off[:, X1M], off[:, X1])
    assert np.array_equal(off[:, FM], off[:, FF])
    assert np.array_equal(off[:, X1], a[:, X1])
    # noise statistics: standard deviations sigma_x, sigma_F (400 samples: +-15 %)
    nx = (a[:, X1M] - a[:, X1]) / P0.sigma_x
    nf = (a[:, FM] - a[:, FF] - P0.F_drift * a[:, T]) / P0.sigma_F
    for n in (nx, nf):
        assert abs(n.mean()) < 0.2 and 0.85 < n.std() < 1.15
    assert abs(np.corrcoef(nx, nf)[0, 1]) < 0.2


def test_force_drift_grows_linearly():
    p = PiezoPairParameters(sigma_F=0.0, sigma_x=0.0, F_drift=0.1)
    out = run(p, [(0.0, 0.0)] * 2000)
    assert np.all(out[:, FF] == 0.0)
    np.testing.assert_allclose(out[:, FM], 0.1 * out[:, T], rtol=1e-12, atol=0)
    assert out[-1, FM] == pytest.approx(0.02, rel=1e-9)  # after 0.2 s
    # with noise: the fitted slope of F_meas is still F_drift
    noisy = run(PiezoPairParameters(F_drift=0.5), [(0.0, 0.0)] * 3000)
    slope = np.polyfit(noisy[:, T], noisy[:, FM], 1)[0]
    assert slope == pytest.approx(0.5, abs=0.1)


# ---------------------------------------------------------------- 6. state round trip
def _outputs(plant):
    return (plant.t, plant.x1, plant.x2, plant.v1, plant.v2, plant.V1, plant.V2, plant.h1,
            plant.h2, plant.F, plant.x1_meas, plant.F_meas)


def test_state_round_trip_is_bit_exact():
    commands = contact_run()
    plant = PiezoPair(PiezoPairParameters(seed=3))
    for c in commands[:230]:  # in contact at the snapshot
        plant.step(*c, H)
    assert plant.F > 0.0
    state = plant.get_state()
    assert len(state) == STATE_SIZE
    assert all(isinstance(v, (int, float)) for v in state)
    first = []
    for c in commands[230:600]:
        plant.step(*c, H)
        first.append(_outputs(plant))
    before = _outputs(plant)
    plant.set_state(state)
    second = []
    for c in commands[230:600]:
        plant.step(*c, H)
        second.append(_outputs(plant))
    assert first == second
    assert _outputs(plant) == before
    # into a fresh instance, with a pending cached normal deviate in the generator
    plant.set_state(state)
    plant._rng.gauss()
    state2 = plant.get_state()
    other = PiezoPair(PiezoPairParameters(seed=99))
    other.set_state(state2)
    for c in commands[230:300]:
        plant.step(*c, H)
        other.step(*c, H)
        assert _outputs(plant) == _outputs(other)
    with pytest.raises(ValueError):
        plant.set_state(state[:-1])


# ---------------------------------------------------------------- 7. validation
@pytest.mark.parametrize("name, value, text", [
    ("k_p", -1.0, "k_p = -1.0 N/m is out of range: must be > 0"),
    ("m_e", 0.0, "m_e = 0.0 kg"),
    ("tau_a", 0.0, "tau_a"),
    ("C_p", -5e-6, "C_p"),
    ("I_max", 0.0, "I_max"),
    ("zeta", -0.1, "zeta = -0.1"),
    ("V_min", 150.0, "V_min = 150.0 V is out of range: must be < V_max = 150.0 V"),
    ("substeps", 0, "substeps = 0"),
    ("sigma_x", -1e-9, "sigma_x"),
    ("sigma_F", -0.05, "sigma_F"),
    ("gamma", 0.05, "gamma"),
    ("d2", float("nan"), "d2"),
    ("k_L", float("inf"), "k_L"),
])
def test_validate_names_bad_parameter(name, value, text):
    params = PiezoPairParameters(**{name: value})
    with pytest.raises(ValueError, match=name) as info:
        params.validate()
    assert text in str(info.value)
    with pytest.raises(ValueError):
        PiezoPair(params)


def test_default_parameters_are_valid():
    PiezoPairParameters().validate()
    PiezoPairParameters(alpha=0.0, beta=0.0, gamma=0.0, c_L=0.0, sensor_noise=False).validate()


# ---------------------------------------------------------------- 8. amplifier
@pytest.mark.parametrize("h", [H, 1e-6])
def test_amplifier_slew_limit_and_saturation(h):
    plant = PiezoPair(PiezoPairParameters(sensor_noise=False))
    n = int(round(0.03 / h))
    vs = [0.0]
    for cmd in (1000.0, -1000.0):
        for _ in range(n):
            plant.step(cmd, 0.5 * cmd, h)
            vs.append(plant.V1)
            assert P0.V_min <= plant.V2 <= P0.V_max
        assert plant.V1 == pytest.approx(P0.V_max if cmd > 0 else P0.V_min, abs=1e-9)
    rate = np.abs(np.diff(vs)) / h
    assert SLEW == pytest.approx(1.111e4, rel=1e-3)
    assert rate.max() <= SLEW * (1 + 1e-9)
    assert rate.max() > SLEW * (1 - 1e-9)  # the limit is reached, not merely respected
    assert np.count_nonzero(rate > 0.999 * SLEW) * h == pytest.approx(
        (150.0 + 180.0 - 2 * SLEW * P0.tau_a) / SLEW, abs=2 * h)


def test_amplifier_small_signal_is_first_order():
    plant = PiezoPair(PiezoPairParameters(sensor_noise=False))
    plant.step(1.0, 1.0, H)  # 1 V < slew_limit*tau_a = 1.77 V: linear response
    assert plant.V1 == pytest.approx(1.0 - math.exp(-H / P0.tau_a), rel=1e-12)


# ---------------------------------------------------------------- invariants
@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-100.0, 300.0), st.floats(-100.0, 300.0),
                          st.integers(1, 40)), min_size=1, max_size=8))
def test_invariants_under_random_commands(segments):
    plant = PiezoPair(PiezoPairParameters(sensor_noise=False))
    for c1, c2, steps in segments:
        for _ in range(steps):
            v_prev = (plant.V1, plant.V2)
            plant.step(c1, c2, H)
            assert P0.V_min <= plant.V1 <= P0.V_max and P0.V_min <= plant.V2 <= P0.V_max
            assert abs(plant.V1 - v_prev[0]) <= SLEW * H * (1 + 1e-9)
            assert abs(plant.V2 - v_prev[1]) <= SLEW * H * (1 + 1e-9)
            assert plant.F >= 0.0
            if plant.x1 + plant.x2 <= P0.g0:
                assert plant.F == 0.0
            assert abs(plant.h1) <= P0.alpha * P0.d1 / (P0.beta - P0.gamma)
            assert all(math.isfinite(v) for v in _outputs(plant))


# ---------------------------------------------------------------- the right values (issue 16: mutation testing)
def test_defaults_are_the_values_of_plants_md():
    """Every default is the plants.md section 2 table: a changed default is a different rig."""
    table = dict(k_p=13.3e6, m_e=0.012, zeta=0.10, d1=0.46e-6, d2=0.44e-6, alpha=0.30, beta=0.020,
                 gamma=0.010, C_p=5.4e-6, I_max=0.06, V_min=-30.0, V_max=150.0, k_L=3.0e7, c_L=30.0,
                 g0=40e-6, sigma_x=10e-9, sigma_F=0.05, F_drift=0.1)
    for name, value in table.items():
        assert getattr(P0, name) == value, name
    assert P0.tau_a == pytest.approx(1 / (2 * math.pi * 1000), rel=1e-15)
    assert (P0.seed, P0.sensor_noise, P0.substeps) == (0, True, 4)


def test_slew_then_exponential_inside_one_substep():
    """From rest, a 1.9 V command: the error 1.9 V exceeds slew*tau_a = 1.77 V, so V ramps at the slew
    limit S for t1 = (1.9 - S tau_a)/S = 12 us (inside the first 25 us substep), then approaches 1.9 V
    exponentially: V(t) = 1.9 - S tau_a exp(-(t - t1)/tau_a) (closed form of the plants.md ODE)."""
    plant = PiezoPair(PiezoPairParameters(sensor_noise=False))
    St = SLEW * P0.tau_a
    t1 = (1.9 - St) / SLEW
    assert 0 < t1 < H / P0.substeps
    for k in range(1, 4):
        plant.step(1.9, 1.9, H)
        assert plant.V1 == pytest.approx(1.9 - St * math.exp(-(k * H - t1) / P0.tau_a), rel=1e-12)
        assert plant.V2 == plant.V1
    for _ in range(200):                                        # settle at 1.9 V, then command 0 V
        plant.step(1.9, 1.9, H)
    assert plant.V1 == pytest.approx(1.9, abs=1e-12)
    for k in range(1, 4):                                       # the mirror image: ramp down, then decay
        plant.step(0.0, 0.0, H)
        assert plant.V1 == pytest.approx(St * math.exp(-(k * H - t1) / P0.tau_a), rel=1e-9)
        assert plant.V2 == plant.V1


@pytest.mark.parametrize("h", [math.inf, math.nan, -1e-4])
def test_a_step_that_is_not_finite_and_positive_is_refused(h):
    plant = PiezoPair(PiezoPairParameters(sensor_noise=False))
    with pytest.raises(ValueError, match="h = "):
        plant.step(10.0, 10.0, h)
    plant.step(10.0, 10.0, 0.0)                                 # h = 0 does nothing
    assert plant.t == 0.0 and plant.V1 == 0.0


def test_steady_contact_and_free_motion_take_the_fast_path(monkeypatch):
    """The event search is for substeps whose contact mode changes; held in contact, or moving freely
    far from the cell, the exact propagators alone advance the state: no substep takes the careful
    path (a wrong fast propagator that the careful path silently repairs is caught here)."""
    calls = []
    original = PiezoPair._substep_with_events

    def counted(self, *args):
        calls.append(args)
        return original(self, *args)

    monkeypatch.setattr(PiezoPair, "_substep_with_events", counted)
    plant = PiezoPair(PiezoPairParameters(sensor_noise=False))
    for k in range(300):                                        # free: a slow sine, far from the cell
        plant.step(20.0 + 10.0 * math.sin(2 * math.pi * k / 100), 10.0, H)
    assert not plant.in_contact and calls == []
    for _ in range(300):                                        # close the gap, load the cell
        plant.step(120.0, 110.0, H)
    assert plant.in_contact and 0 < len(calls) < 10
    calls.clear()
    for k in range(300):                                        # stay in contact, force varying
        plant.step(110.0 + 20.0 * math.sin(2 * math.pi * k / 100), 110.0, H)
        assert plant.in_contact
    assert calls == []


@pytest.mark.parametrize("changed", [dict(gamma=0.02), dict(gamma=-0.02), dict(beta=0.0, gamma=0.0),
                                     dict(zeta=1.5), dict(c_L=2000.0)],
                         ids=["gamma=beta", "gamma=-beta", "no-decay", "overdamped", "stiff-damped-cell"])
def test_matches_direct_rk4_with_other_parameters(changed):
    """The run of test_matches_direct_rk4_of_the_model_equations with the parameters that take the
    other branches: a Bouc-Wen branch without decay (beta - gamma = 0, beta + gamma = 0, both), an
    overdamped free stack mode (zeta = 1.5), and a load-cell damping that ends contact when
    k_L Delta + c_L dDelta/dt reaches 0, well before Delta does (c_L = 2000 N s/m). Same bounds;
    measured: 4e-12 V, 1e-15 m of h, 5e-10 m of x1, 6e-3 N."""
    params = PiezoPairParameters(g0=10e-6, sensor_noise=False, **changed)
    commands = ([(40.0, 36.0)] * 30 + [(0.0, 0.0)] * 20 + [(-30.0, 20.0)] * 10
                + [(60.0, 60.0)] * 30)
    ref = _rk4_reference(params, commands, H, 500)
    out = run(params, commands)
    assert np.count_nonzero(ref[:, 1] > 0) > 50
    assert np.max(np.abs(out[:, U1] - ref[:, 2])) < 1e-6
    assert np.max(np.abs(out[:, HY1] - ref[:, 3])) < 1e-13
    assert np.max(np.abs(out[:, X1] - ref[:, 0])) < 3e-9
    assert np.max(np.abs(out[:, FF] - ref[:, 1])) < 0.04


def _state_with(plant, x1, v1, x2, v2):
    state = list(plant.get_state())
    state[1:5] = [x1, v1, x2, v2]
    return state


@pytest.mark.parametrize("gap, speed, force", [
    (-1e-6, 1.0, 0.0),            # gap open (Delta = -1 um), closing at 2 m/s: k_L Delta + c_L dDelta > 0, still no force
    (1e-6, 0.0, 30.0),            # pressed 1 um, at rest: k_L Delta = 30 N
    (1e-6, -0.4, 6.0),            # pressed 1 um, opening at 0.8 m/s: 30 - 24 = 6 N
    (1e-6, -0.49, 0.6),           # 30 - 29.4 = 0.6 N: a small force is a force
    (1e-6, -0.6, 0.0),            # opening faster than the cell follows: 30 - 36 < 0, no pull
])
def test_load_cell_force_is_the_plants_md_law(gap, speed, force):
    """F = max(0, k_L Delta + c_L dDelta/dt) where Delta = x1 + x2 - g0 > 0, else 0 (k_L = 3e7 N/m,
    c_L = 30 N s/m); in_contact is F > 0."""
    plant = PiezoPair(PiezoPairParameters(sensor_noise=False))
    x = 0.5 * (P0.g0 + gap)
    plant.set_state(_state_with(plant, x, speed, x, speed))
    assert plant.F == pytest.approx(force, rel=1e-6, abs=1e-9)
    assert plant.in_contact == (force > 0.0)


def _bouc_wen_rk4(g, u, ad, lp, lm, n=4000):
    """dg/du = ad - lam(g) g, lam = lp for g >= 0 and lm for g < 0, by RK4 in u (independent of the plant)."""
    def f(y):
        return ad - (lp if y >= 0.0 else lm) * y
    du = u / n
    for _ in range(n):
        k1 = f(g)
        k2 = f(g + 0.5 * du * k1)
        k3 = f(g + 0.5 * du * k2)
        k4 = f(g + du * k3)
        g += du / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return g


@pytest.mark.parametrize("beta, gamma", [(0.02, 0.01), (0.02, 0.02), (0.02, -0.02), (0.0, 0.0)])
@pytest.mark.parametrize("ad", [0.3 * 0.46e-6, 0.0])
@pytest.mark.parametrize("g, u", [(-5e-6, 30.0), (-5e-6, 200.0), (-1e-7, 0.5), (0.0, 40.0), (3e-6, 80.0),
                                  (8e-6, 10.0)])
def test_bouc_wen_advance_matches_its_ode(beta, gamma, ad, g, u):
    """The closed form of every branch (g < 0 reaching or not reaching 0; no decay; no gain) against RK4
    of its ODE in u. Where g crosses 0 the RK4 of the kinked right-hand side is good to ~1e-12 m."""
    from plant_models.piezo_pair import _bouc_wen
    lp, lm = beta + gamma, beta - gamma
    got = _bouc_wen(g, u, ad, lp, ad / lp if lp > 0 else 0.0, lm, ad / lm if lm > 0 else 0.0)
    assert got == pytest.approx(_bouc_wen_rk4(g, u, ad, lp, lm), rel=1e-9, abs=1e-12)


def _touch_reference(p, v0, steps, n=2000, x0=0.0):
    """RK4 at H/n of the stacks and the load cell alone (voltages 0), both tips starting at x0 with v0."""
    bp = 2.0 * p.zeta * math.sqrt(p.k_p * p.m_e)

    def force(x1, v1, x2, v2):
        delta = x1 + x2 - p.g0
        return max(0.0, p.k_L * delta + p.c_L * (v1 + v2)) if delta > 0.0 else 0.0

    def rhs(y):
        x1, v1, x2, v2 = y
        F = force(*y)
        return v1, (-p.k_p * x1 - bp * v1 - F) / p.m_e, v2, (-p.k_p * x2 - bp * v2 - F) / p.m_e

    y, dt, out, touching = [x0, v0, x0, v0], H / n, [], 0
    for _ in range(steps):
        for _ in range(n):
            k1 = rhs(y)
            k2 = rhs([a + 0.5 * dt * b for a, b in zip(y, k1)])
            k3 = rhs([a + 0.5 * dt * b for a, b in zip(y, k2)])
            k4 = rhs([a + dt * b for a, b in zip(y, k3)])
            y = [a + dt / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)]
            touching += force(*y) > 0.0
        out.append(y[:2])
    return np.array(out), touching * dt


@pytest.mark.parametrize("below_peak", [0.005, 0.02])
def test_a_touch_shorter_than_a_substep_is_not_missed(below_peak):
    """Tips flung towards each other at 0.1 m/s swing freely to a peak of x1 + x2 = 5.182 um at 47 us;
    with the cell 0.5 % (2 %) below that peak they touch it for 5 us (10 us) inside one 25 us substep
    and bounce off. Reference: RK4 at 50 ns. Bound 1e-9 m in x1; measured 1e-11 m; with the search for
    a switch inside the substep left out the touch is missed: 6e-9 m (4e-8 m)."""
    s_peak = 5.182083844e-06                    # free swing, measured with 1e-7 s steps
    p = PiezoPairParameters(g0=s_peak * (1 - below_peak), sensor_noise=False, alpha=0.0)
    ref, touching = _touch_reference(p, 0.1, 3)
    assert 3e-6 < touching < 1.2e-5
    plant = PiezoPair(p)
    plant.set_state(_state_with(plant, 0.0, 0.1, 0.0, 0.1))
    _assert_unforced_steps_follow(plant, ref)


def _assert_unforced_steps_follow(plant, ref):
    """One step of H at zero command per row of ``ref`` (x1, v1): x1 within 1e-9 m, v1 within 1e-5 m/s."""
    out = []
    for _ in range(len(ref)):
        plant.step(0.0, 0.0, H)
        out.append((plant.x1, plant.v1))
    assert np.max(np.abs(np.array(out)[:, 0] - ref[:, 0])) < 1e-9
    assert np.max(np.abs(np.array(out)[:, 1] - ref[:, 1])) < 1e-5


@pytest.mark.parametrize("commands", [(math.nan, 10.0), (10.0, math.nan)])
def test_a_nan_command_on_either_channel_is_refused_and_changes_nothing(commands):
    plant = PiezoPair(PiezoPairParameters(sensor_noise=False))
    plant.step(10.0, 10.0, H)
    before = plant.get_state()
    with pytest.raises(ValueError, match="NaN"):
        plant.step(*commands, H)
    assert plant.get_state() == before


def test_one_substep_is_a_valid_choice():
    plant = PiezoPair(PiezoPairParameters(substeps=1, sensor_noise=False))
    plant.step(1.0, 1.0, H)
    assert plant.V1 == pytest.approx(1.0 - math.exp(-H / P0.tau_a), rel=1e-12)


def test_a_release_faster_than_the_cell_relaxes_leaves_no_pull():
    """Pressed 1 um (k_L Delta = 30 N) but opening at 2 m/s (c_L dDelta/dt = -60 N): the cell cannot
    pull, F = 0 from the start although Delta > 0, and the stacks swing freely (and hit the cell again
    later). Reference: RK4 at 50 ns. Bound 1e-9 m in x1 (measured 3e-11 m); a contact indicator of
    k_L Delta alone, instead of min(k_L Delta, k_L Delta + c_L dDelta/dt), keeps the cell pulling: 8e-9 m."""
    p = PiezoPairParameters(sensor_noise=False, alpha=0.0)
    x0 = 0.5 * (p.g0 + 1e-6)
    ref, _ = _touch_reference(p, -1.0, 5, x0=x0)
    plant = PiezoPair(p)
    plant.set_state(_state_with(plant, x0, -1.0, x0, -1.0))
    assert plant.F == 0.0 and not plant.in_contact
    _assert_unforced_steps_follow(plant, ref)


def test_the_sensor_noise_draws_run_where_random_gauss_needs_its_arguments():
    """Python 3.10's ``random.Random.gauss(mu, sigma)`` has no defaults: the plant (and so PiezoPair.fmu
    in a 3.10 host) passes them, and draws the same numbers as gauss() with its 3.11 defaults."""
    import random

    class Gauss310(random.Random):
        def gauss(self, mu, sigma):                  # the 3.10 signature
            return super().gauss(mu, sigma)

    plant, other = PiezoPair(), PiezoPair()
    plant._rng = Gauss310()
    plant.reset()                                    # seeds it, and takes the first measurement with it
    other.reset()
    for _ in range(20):
        plant.step(10.0, 10.0, 1e-4)
        other.step(10.0, 10.0, 1e-4)
    assert plant.x1_meas == other.x1_meas and plant.F_meas == other.F_meas
    assert plant.x1_meas != plant.x1                 # the noise is on
