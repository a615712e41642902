"""The optimised per-step model code against plain references, to the last bit.

The fast paths of the law, the inline RK4 stages of the belt drive, the per-shape
trajectory evaluators and the FMU classes' one-call outputs must give exactly the
numbers of the plain code they stand for: every comparison here is of the bits
(``struct`` packing tells -0.0 from 0.0), over seeded random inputs. Nothing is
stored: the references are the general law, the model's own right-hand side and
properties, and the formulas written out here.
"""

from __future__ import annotations

import math
import random
import struct

import pytest

from controller_fmu.adaline_smc_fmu import AdalineSmc
from controller_fmu.madaline_smc_fmu import MadalineSmc
from controller_fmu.smc import SlidingModeNeuroController, VelocityEstimator, sliding_matrix
from plant_models.belt_drive import BeltDrive, BeltDriveParameters
from plant_models.belt_drive_fmu import BeltDrive as BeltDriveFmu
from plant_models.piezo_pair import PiezoPair, PiezoPairParameters
from plant_models.piezo_pair_fmu import PiezoPair as PiezoPairFmu
from plant_models.trajectory import PULSE, SIGMOID, SINE, Trajectory, TrajectoryParameters
from plant_models.trajectory_fmu import Trajectory as TrajectoryFmu

H = 1e-4


def bits(values) -> bytes:
    """The IEEE 754 bits of a sequence of floats."""
    values = [float(v) for v in values]
    return struct.pack(f"{len(values)}d", *values)


def fmu(cls, **parameters):
    """An initialised FMU class instance (plain Python, no FMI)."""
    obj = cls(instance_name=cls.__name__)
    for name, value in parameters.items():
        setattr(obj, name, value)
    obj.setup_experiment(0.0)
    obj.exit_initialization_mode()
    assert obj._initialized, obj._failed
    return obj


def outputs(obj) -> bytes:
    return bits(getattr(obj, name) for name in obj._outputs)


# --- the law: fast paths against the general path -------------------------------------------------
def _random_law_options(rng: random.Random, m: int) -> dict:
    tanh_act = rng.random() < 0.3
    u_max = [rng.uniform(0.5, 5.0) for _ in range(m)]
    u_min = [-x if tanh_act else -rng.uniform(0.5, 5.0) for x in u_max]
    return dict(
        mu=rng.choice([0.0, rng.uniform(0.1, 3.0)]), activation="tanh" if tanh_act else "linear",
        u_min=u_min, u_max=u_max, adapt_e_weights=rng.random() < 0.8,
        leak=rng.choice([0.0, 5.0]), leak_bias=rng.choice([0.0, 0.0, 2.0]), dead_zone=rng.choice([0.0, 0.0, 0.3]),
        e_scale=rng.choice([1.0, [rng.uniform(1e-3, 1.0) for _ in range(m + 1)]]),
        anti_windup=rng.random() < 0.5,
        w_init=[[rng.gauss(0.0, 30.0) for _ in range(m + 1)] for _ in range(m)],
        w0_init=[rng.gauss(0.0, 0.5) for _ in range(m)])


@pytest.mark.parametrize("seed", range(24))
@pytest.mark.parametrize("m", [1, 2])
def test_the_fast_paths_equal_the_general_law_bit_for_bit(m, seed):
    """One output over [e, e_dot] and two over [e_x, e_x_dot, e_F], with random options (mu, tanh,
    anti-windup, leakage, dead zone, scaling, couplings, initial weights), 300 samples."""
    rng = random.Random(seed)
    kw = _random_law_options(rng, m)
    if m == 1:
        args = ([[rng.uniform(1.0, 50.0), 1.0]], rng.uniform(10.0, 100.0), rng.uniform(50.0, 500.0))
    else:
        GB = [[rng.uniform(0.5, 3.0), rng.choice([0.0, rng.uniform(-1.0, 1.0)])],
              [rng.choice([0.0, rng.uniform(-1.0, 1.0)]), rng.uniform(0.5, 3.0)]]
        args = (sliding_matrix((2, 1), rng.uniform(1.0, 50.0)), GB, [rng.uniform(50.0, 500.0) for _ in range(2)])
    eta = [rng.uniform(1e-6, 1e-3) for _ in range(m)]
    fast = SlidingModeNeuroController(*args, eta, 1e-4, **kw)
    general = SlidingModeNeuroController(*args, eta, 1e-4, **kw)
    assert fast._fast != fast._step_general                        # the fast path is the one taken
    scale = [1e-3, 1e-2, 0.5][:m + 1]
    for k in range(300):
        e_t = [rng.gauss(0.0, x) for x in scale] if k % 50 else [(-0.0, 0.0)[k % 100 // 50]] * (m + 1)
        # (exact zeros of both signs too)
        assert bits(fast.step(e_t)) == bits(general._step_general(e_t)), k
        assert bits(fast.get_state()) == bits(general.get_state()), k


@pytest.mark.parametrize("m", [1, 2])
def test_a_sigma_whose_square_underflows_skips_the_discontinuous_term_on_every_path(m):
    """mu > 0 and |sigma| ~ 1e-170: sigma^2 is 0, so the norm is 0 and the term is left out (no division)."""
    G = [[10.0, 1.0]] if m == 1 else sliding_matrix((2, 1), 10.0)
    fast = SlidingModeNeuroController(G, 63.0, 200.0, 1e-5, 1e-4, mu=2.0)
    general = SlidingModeNeuroController(G, 63.0, 200.0, 1e-5, 1e-4, mu=2.0)
    e_t = [1e-171, 0.0, 0.0][:m + 1]
    assert bits(fast.step(e_t)) == bits(general._step_general(e_t))
    assert fast.s[0] == 200.0 * 1e-170


# --- the controller FMUs against the plain law ------------------------------------------------------
def _plain_controller(law, velocity, inputs, channels):
    """Outputs of the plain law (general path) and speed estimate, sample by sample."""
    for values in inputs:
        if channels == 1:
            y_ref, dy_ref, y = values
            e_t = (y_ref - y, dy_ref - velocity.step(y))
        else:
            x_ref, dx_ref, x, F_ref, F = values
            e_t = (x_ref - x, dx_ref - velocity.step(x), F_ref - F)
        u = law._step_general(e_t)
        yield e_t, u


@pytest.mark.parametrize("options", [dict(), dict(f_velocity=500.0, leak=1.0, anti_windup=True),
                                     dict(activation=1, mu=0.5, leak_bias=0.5, dead_zone=0.01, N_e=0.01, N_de=0.1)])
def test_adaline_fmu_outputs_equal_the_general_law(options):
    rng = random.Random(3)
    p = dict(C=10.0, D=200.0, eta=1e-5, GB=63.0, Ts=1e-4, u_max=6.6, mu=0.0, f_velocity=0.0, activation=0,
             adapt_e_weights=True, leak=0.0, leak_bias=0.0, dead_zone=0.0, N_e=1.0, N_de=1.0, anti_windup=False)
    p.update(options)
    obj = fmu(AdalineSmc, **p)
    law = SlidingModeNeuroController(
        [[p["C"], 1.0]], p["GB"], p["D"], p["eta"], p["Ts"], mu=p["mu"],
        activation=("linear", "tanh")[p["activation"]], u_min=-p["u_max"], u_max=p["u_max"],
        leak=p["leak"], leak_bias=p["leak_bias"], dead_zone=p["dead_zone"], e_scale=[p["N_e"], p["N_de"]],
        anti_windup=p["anti_windup"])
    inputs = [(rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-2, 1e-2), rng.uniform(-1e-3, 1e-3)) for _ in range(400)]
    plain = _plain_controller(law, VelocityEstimator(1e-4, p["f_velocity"]), inputs, 1)
    for k, (values, (e_t, u)) in enumerate(zip(inputs, plain)):
        obj.y_ref, obj.dy_ref, obj.y = values
        assert obj.do_step(k * H, H)
        want = [u[0], law.sigma[0], law.sigma_dot[0], law.E, *law.W[0], law.w0[0], *e_t]
        got = [obj.u, obj.sigma, obj.sigma_dot, obj.E, obj.w_e, obj.w_de, obj.w_0, obj.e, obj.de]
        assert bits(got) == bits(want), k


@pytest.mark.parametrize("m", [1, 2])
def test_madaline_fmu_outputs_equal_the_general_law(m):
    rng = random.Random(5)
    p = dict(m=m, C=1e4, D=400.0, eta_x=5e4, eta_F=4.5e-5, GB_x=0.35e-6, GB_F=1.8, GB_xV2=0.02e-6, GB_FV1=0.1,
             Ts=1e-4, V_min=-30.0, V_max=150.0, mu=0.0, f_velocity=0.0, adapt_e_weights=True, leak=1.0,
             leak_bias=0.0, dead_zone_x=0.0, dead_zone_F=0.0, N_x=60e-6, N_dx=0.6, N_F=100.0, anti_windup=True)
    obj = fmu(MadalineSmc, **p)
    if m == 2:
        G, GB, eta = sliding_matrix((2, 1), p["C"]), [[p["GB_x"], p["GB_xV2"]], [p["GB_FV1"], p["GB_F"]]], \
            [p["eta_x"], p["eta_F"]]
    else:
        G, GB, eta = sliding_matrix((2,), p["C"]), p["GB_x"], p["eta_x"]
    law = SlidingModeNeuroController(G, GB, p["D"], eta, p["Ts"], u_min=p["V_min"], u_max=p["V_max"], leak=p["leak"],
                                     e_scale=[p["N_x"], p["N_dx"], p["N_F"]][:m + 1], anti_windup=True)
    inputs = [(rng.uniform(0.0, 3e-5), rng.uniform(-1e-3, 1e-3), rng.uniform(0.0, 3e-5), rng.uniform(10.0, 60.0),
               rng.uniform(0.0, 70.0)) for _ in range(400)]
    plain = _plain_controller(law, VelocityEstimator(1e-4, 0.0), inputs if m == 2 else [v[:3] for v in inputs],
                              m)
    for k, (values, (e_t, u)) in enumerate(zip(inputs, plain)):
        obj.x_ref, obj.dx_ref, obj.x, obj.F_ref, obj.F = values
        assert obj.do_step(k * H, H)
        if m == 2:
            want = [*u, *law.sigma, law.E, *e_t, *law.W[0], law.w0[0], *law.W[1], law.w0[1]]
            got = [obj.V1, obj.V2, obj.sigma_x, obj.sigma_F, obj.E, obj.e_x, obj.de_x, obj.e_F,
                   obj.w_x_e, obj.w_x_de, obj.w_x_eF, obj.w_x_0, obj.w_F_e, obj.w_F_de, obj.w_F_eF, obj.w_F_0]
        else:
            want = [u[0], law.sigma[0], law.E, *e_t, *law.W[0], law.w0[0]]
            got = [obj.V1, obj.sigma_x, obj.E, obj.e_x, obj.de_x, obj.w_x_e, obj.w_x_de, obj.w_x_0]
        assert bits(got) == bits(want), k


# --- the belt drive: inline RK4 stages against RK4 over the right-hand side -------------------------
def _reference_belt_step(plant: BeltDrive, u: float, h: float) -> list[float]:
    """Classic RK4 over ``plant.accel`` with the exact current, as the step is specified."""
    p = plant.params
    n = int(p.substeps)
    dt = h / n
    d_half, d_full = math.exp(-0.5 * dt / p.tau_i), math.exp(-dt / p.tau_i)
    i_cmd = -p.i_max if u < -p.i_max else (p.i_max if u > p.i_max else u)
    half, sixth = 0.5 * dt, dt / 6.0
    accel = plant.accel
    th, w, x, v, i = plant.get_state()
    for _ in range(n):
        di = i - i_cmd
        i_mid = i_cmd + di * d_half
        i_end = i_cmd + di * d_full
        a1w, a1v = accel(th, w, x, v, i)
        w2, v2 = w + half * a1w, v + half * a1v
        a2w, a2v = accel(th + half * w, w2, x + half * v, v2, i_mid)
        w3, v3 = w + half * a2w, v + half * a2v
        a3w, a3v = accel(th + half * w2, w3, x + half * v2, v3, i_mid)
        w4, v4 = w + dt * a3w, v + dt * a3v
        a4w, a4v = accel(th + dt * w3, w4, x + dt * v3, v4, i_end)
        th += sixth * (w + 2.0 * (w2 + w3) + w4)
        x += sixth * (v + 2.0 * (v2 + v3) + v4)
        w += sixth * (a1w + 2.0 * (a2w + a3w) + a4w)
        v += sixth * (a1v + 2.0 * (a2v + a3v) + a4v)
        i = i_end
    return [th, w, x, v, i]


@pytest.mark.parametrize("kw", [dict(), dict(substeps=3), dict(substeps=2, xa0=0.05, stroke=1.66, m_load=0.0)])
def test_the_belt_step_equals_rk4_over_its_right_hand_side_bit_for_bit(kw):
    """1500 steps of a random current (beyond i_max at times), every state bit for bit; with xa0 = 5 cm
    the span A clips at L_MIN when the carriage runs back."""
    rng = random.Random(11)
    plant, twin = BeltDrive(BeltDriveParameters(**kw)), BeltDrive(BeltDriveParameters(**kw))
    u = 0.0
    for k in range(1500):
        if k % 40 == 0:
            u = rng.uniform(-8.0, 8.0)
        want = _reference_belt_step(twin, u, H)
        twin.set_state(want)
        plant.step(u, H)
        assert bits(plant.get_state()) == bits(want), k


def test_the_belt_fmu_outputs_equal_the_model_properties():
    rng = random.Random(12)
    obj = fmu(BeltDriveFmu, quantize=True)
    m = obj.model
    for k in range(800):
        if k % 50 == 0:
            obj.i_ref = rng.uniform(-3.0, 3.0)
        assert obj.do_step(k * H, H)
        want = [m.y, m.y_true, m.x, m.v, m.omega, m.params.r * m.omega, m.i, m.belt_force()]
        got = [obj.y, obj.y_true, obj.x_load, obj.v_load, obj.omega, obj.dy_true, obj.current, obj.belt_force]
        assert bits(got) == bits(want), k
        assert m.y == math.floor(m.params.r * m.theta / m.count) * m.count


# --- the trajectory: per-shape evaluators against the formulas -------------------------------------
def _reference_trajectory(p: TrajectoryParameters, t: float) -> tuple[float, float, float]:
    """The module docstring's formulas, read from the parameters at every call."""
    tau = t - p.t_hold
    if tau < 0.0:
        return p.offset, 0.0, 0.0
    if p.shape == SIGMOID:
        S0 = 1.0 / (1.0 + math.exp(p.a * p.t0))
        z = -p.a * (tau - p.t0)
        S = 0.0 if z > 700.0 else 1.0 / (1.0 + math.exp(z))
        scale = p.A / (1.0 - S0)
        dS = p.a * S * (1.0 - S)
        ddS = p.a * dS * (1.0 - 2.0 * S)
        return p.offset + scale * (S - S0), scale * dS, scale * ddS
    if p.shape == PULSE:
        return (p.offset + p.A if p.t_on <= tau < p.t_off else p.offset), 0.0, 0.0
    w = 2.0 * math.pi * p.f
    sn, cs = math.sin(w * tau), math.cos(w * tau)
    if p.t_ramp > 0.0 and tau < p.t_ramp:
        k = math.pi / p.t_ramp
        rho = 0.5 * (1.0 - math.cos(k * tau))
        drho = 0.5 * k * math.sin(k * tau)
        ddrho = 0.5 * k * k * math.cos(k * tau)
    else:
        rho, drho, ddrho = 1.0, 0.0, 0.0
    y = p.offset + p.A * rho * sn
    dy = p.A * (drho * sn + rho * w * cs)
    ddy = p.A * (ddrho * sn + 2.0 * drho * w * cs - rho * w * w * sn)
    return y, dy, ddy


@pytest.mark.parametrize("params", [
    dict(shape=SIGMOID), dict(shape=SIGMOID, offset=0.05, A=-0.3, a=15.0, t0=0.7, t_hold=0.3),
    dict(shape=PULSE, offset=-1e-3, A=2e-3, t_on=0.1, t_off=1.1, t_hold=0.2),
    dict(shape=SINE, offset=15e-6, A=10e-6, f=2.0, t_ramp=0.25, t_hold=0.3), dict(shape=SINE, A=25.0, t_ramp=0.0)])
def test_the_trajectory_evaluators_equal_the_formulas_bit_for_bit(params):
    rng = random.Random(13)
    p = TrajectoryParameters(**params)
    traj = Trajectory(p)
    obj = fmu(TrajectoryFmu, **params)
    assert bits([obj.y, obj.dy, obj.ddy]) == bits(_reference_trajectory(p, 0.0))
    for t in [rng.uniform(0.0, 3.0) for _ in range(500)] + [p.t_hold, p.t_hold + p.t_on, 1e3]:
        assert bits(traj(t)) == bits(_reference_trajectory(p, t)), t
    for k in range(3000):
        assert obj.do_step(k * H, H)
        assert bits([obj.y, obj.dy, obj.ddy]) == bits(_reference_trajectory(p, k * H + H)), k


# --- the piezo pair: one-call readings and the force ------------------------------------------------
@pytest.mark.parametrize("kw", [dict(), dict(sensor_noise=False, substeps=2), dict(gamma=-0.02, seed=4)])
def test_the_piezo_fmu_outputs_equal_the_model_properties(kw):
    """Voltages that press the stacks into the load cell and pull them out again; after every step the
    FMU's outputs are the model's properties and F is the model's own contact law."""
    rng = random.Random(14)
    obj = fmu(PiezoPairFmu, **kw)
    m = obj.model
    twin = PiezoPair(PiezoPairParameters(**kw))
    V1 = V2 = 0.0
    contacts = 0
    for k in range(1500):
        if k % 60 == 0:
            V1, V2 = rng.uniform(-30.0, 150.0), rng.uniform(-30.0, 150.0)
        obj.V1_cmd, obj.V2_cmd = V1, V2
        assert obj.do_step(k * H, H)
        twin.step(V1, V2, H)
        want = [m.x1_meas, m.F_meas, m.x1, m.x2, m.F, m.V1, m.V2, m.h1, m.h2]
        got = [obj.x1, obj.F, obj.x1_true, obj.x2_true, obj.F_true, obj.V1, obj.V2, obj.h1, obj.h2]
        assert bits(got) == bits(want), k
        F = m.F
        m._update_force()
        assert bits([m.F]) == bits([F]), k
        assert bits(twin.get_state()) == bits(m.get_state()), k
        contacts += m.in_contact
    assert 0 < contacts < 1500


def test_the_piezo_noise_is_two_gauss_draws_of_the_seeded_generator():
    """The readings' noise is ``random.Random(seed).gauss()`` twice per step, x1 first, bit for bit, and
    the generator's state follows; a pending cached deviate (a restored state) is used first."""
    p = PiezoPairParameters(seed=21)
    plant = PiezoPair(p)
    twin = random.Random(21)

    def expect():
        n_x, n_F = twin.gauss(), twin.gauss()
        return [plant.x1 + p.sigma_x * n_x, plant.F + p.F_drift * plant.t + p.sigma_F * n_F]

    assert bits([plant.x1_meas, plant.F_meas]) == bits(expect())
    rng = random.Random(22)
    for k in range(400):
        if k == 200:                                   # a state with a cached deviate pending
            plant._rng.gauss()
            twin.gauss()
            plant.set_state(plant.get_state())
        plant.step(rng.uniform(0.0, 150.0), rng.uniform(0.0, 150.0), H)
        assert bits([plant.x1_meas, plant.F_meas]) == bits(expect()), k
        assert plant._rng.getstate() == twin.getstate(), k


def test_the_belt_force_follows_a_state_changed_between_steps():
    """The end-of-step belt force is reused only for the state it was computed at: after an attribute
    or set_state change (even to an equal value, or -0.0 for 0.0) it is computed anew."""
    plant, twin = BeltDrive(), BeltDrive()
    for k in range(60):
        plant.step(2.0, H)
        twin.set_state(_reference_belt_step(twin, 2.0, H))
    for change in (lambda m: setattr(m, "theta", m.theta + 1e-5), lambda m: setattr(m, "x", float(repr(m.x))),
                   lambda m: m.set_state([a * 1.001 for a in m.get_state()]),
                   lambda m: m.set_state([-0.0, 0.0, -0.0, -0.0, 0.0])):
        change(plant)
        twin.set_state(plant.get_state())
        fresh = BeltDrive()
        fresh.set_state(plant.get_state())
        assert bits([plant.belt_force()]) == bits([fresh.belt_force()])
        for k in range(5):
            plant.step(-1.0, H)
            twin.set_state(_reference_belt_step(twin, -1.0, H))
            assert bits(plant.get_state()) == bits(twin.get_state()), k
