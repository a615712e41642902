"""estimate_gb against plants whose input gain GB is known exactly, to the accuracy the method has.

The method (cosim.systems.tuning): hold u at U and at U/2, fit a cubic to y over [skip, duration] of each
run, a = 2 c2, GB = (a(U) - a(U/2)) / (U/2). Its error on each plant follows from y(t):

- double integrator, y = GB U t^2/2: a quadratic, which the cubic fits exactly: rounding only.
- Coulomb friction (the C carriage, b = 0): y'' = (Kf U - F_c)/m is constant while it moves, and the
  carriage's semi-implicit Euler gives x_k = a/2 (t^2 + t dt), a quadratic again: exact; the friction
  cancels in the difference of the two amplitudes.
- viscous friction, time constant T = m/b: y = GB U T (t - T (1 - exp(-t/T))) = GB U (t^2/2 - t^3/(6T)
  + t^4/(24 T^2) - ...). The cubic takes the t^3 term; the t^4 term is what is left. The best cubic
  to t^4 on [s, D] has the t^2 coefficient 6/7 k^2 - 6 c^2 (c, k the window's centre and half width),
  so the relative error is (6/7 k^2 - 6 c^2) / (12 T^2), -0.0086 at D/T = 0.25 with the default skip,
  up to the t^5 term, of relative size D/T.
- an actuator lag tau (tau di/dt = u - i, m y'' = Kf i): y = GB U (t^2/2 - tau t + tau^2 (1 -
  exp(-t/tau))), a parabola but for the transient tau^2 exp(-t/tau), which a window from s on sees
  only at exp(-s/tau) of its size: with tau = 1 ms and the default skip 5 ms, a relative error of
  3.4e-5; fitted from t = 0 it is 3.2e-3, a hundred times more.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.fmus.build import build_fmu
from cosim.fmus.sources import FmuSource
from cosim.systems.tuning import estimate_gb
from tests.fmu_helpers import build_c_plant, build_linear_stage

DURATION, STEP = 0.05, 1e-4                # estimate_gb's defaults [s]
SKIP = DURATION / 10                       # its default skip [s]
#: relative error the lag of tau = 1 ms leaves with the default skip: below this (it is 3.4e-5)
LAG_TOLERANCE = 1e-4


@pytest.fixture(scope="module")
def stage(tmp_path_factory):
    return build_linear_stage(tmp_path_factory.mktemp("stage"))


@pytest.fixture(scope="module")
def lagged(tmp_path_factory):
    return build_fmu(FmuSource("LaggedStage", "tests/lagged_stage_fmu.py"), tmp_path_factory.mktemp("lagged"))


def method_error(y_of_t, skip: float = SKIP) -> float:
    """The relative error of the method on a response ``y_of_t(t) / (GB U)`` known in closed form:
    twice the t^2 coefficient of its cubic fit over the same samples, less 1."""
    t = np.arange(round(DURATION / STEP) + 1) * STEP
    window = t >= skip - 1e-12 * DURATION
    return 2.0 * np.polyfit(t[window], y_of_t(t[window]), 3)[1] - 1.0


@pytest.mark.parametrize("m, Kf", [(1.0, 10.0), (0.3, 7.0), (4.0, 0.5)])
def test_a_double_integrator_is_fitted_exactly(stage, m, Kf):
    est = estimate_gb(stage, "u", "y", parameters={"m": m, "Kf": Kf, "b": 0.0})
    assert est.GB == pytest.approx(Kf / m, rel=1e-9)
    assert est.accelerations == pytest.approx((Kf / m, Kf / m / 2), rel=1e-9)


@pytest.mark.parametrize("m, Kf, F_c", [(2.0, 20.0, 4.0), (0.5, 3.0, 0.5), (1.0, 10.0, 9.0)])
def test_coulomb_friction_cancels_exactly_in_the_two_amplitudes(tmp_path, m, Kf, F_c):
    """The C carriage with Coulomb friction only (b = 0): GB = Kf/m, each step's acceleration short of
    Kf U/m by F_c/m."""
    carriage = build_c_plant(tmp_path)
    U = 2.0 * F_c / Kf * 1.5                        # moves at U/2 too (Kf U/2 = 1.5 F_c)
    est = estimate_gb(carriage, "u", "y", amplitude=U, parameters={"m": m, "Kf": Kf, "F_c": F_c, "b": 0.0})
    assert est.GB == pytest.approx(Kf / m, rel=1e-9)
    assert est.accelerations == pytest.approx(((Kf * U - F_c) / m, (Kf * U / 2 - F_c) / m), rel=1e-9)


@pytest.mark.parametrize("m, b", [(1.0, 5.0), (1.0, 10.0), (2.0, 5.0)])
def test_viscous_friction_leaves_the_fourth_order_term(stage, m, b):
    T = m / b                                        # s
    est = estimate_gb(stage, "u", "y", parameters={"m": m, "Kf": 10.0, "b": b})
    centre, half = (SKIP + DURATION) / 2, (DURATION - SKIP) / 2
    leading = (6 / 7 * half ** 2 - 6 * centre ** 2) / (12 * T ** 2)
    error = est.GB / (10.0 / m) - 1.0
    assert error == pytest.approx(leading, abs=abs(leading) * DURATION / T)
    exact = method_error(lambda t: T * (t - T * -np.expm1(-t / T)))
    assert error == pytest.approx(exact, abs=1e-9)   # the plant steps exactly: the method's error, no other


def lag_error(tau: float, skip: float) -> float:
    return method_error(lambda t: t ** 2 / 2 - tau * t + tau ** 2 * -np.expm1(-t / tau), skip)


def test_the_skip_window_takes_the_actuator_lag_out(lagged):
    tau = 1e-3
    est = estimate_gb(lagged, "u", "y", parameters={"tau_i": tau})
    error = est.GB / 10.0 - 1.0
    assert abs(error) < LAG_TOLERANCE
    assert error == pytest.approx(lag_error(tau, SKIP), abs=1e-9)
    assert est.window == (SKIP, DURATION)


def test_without_the_skip_window_the_lag_costs_more_than_the_tolerance(lagged):
    tau = 1e-3
    error = estimate_gb(lagged, "u", "y", skip=0.0, parameters={"tau_i": tau}).GB / 10.0 - 1.0
    assert abs(error) > 10 * LAG_TOLERANCE
    assert error == pytest.approx(lag_error(tau, 0.0), abs=1e-9)
