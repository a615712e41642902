"""Reference trajectories with analytic first and second derivatives.

Plain Python, no FMI; :mod:`plant_models.trajectory_fmu` is the FMU shell.
``shape`` is an integer code, the index in :data:`SHAPES`: 0 = sigmoid, 1 = pulse,
2 = sine (an FMI Integer parameter: SSP hosts such as OMSimulator refuse String
parameters). :class:`TrajectoryParameters` also takes the name and converts it.
Every shape holds ``offset`` until ``t_hold`` [s] and starts there (local time
``tau = t - t_hold``):

- ``sigmoid`` (0): ``offset + A (S(tau) - S(0)) / (1 - S(0))``,
  ``S = 1/(1 + exp(-a (tau - t0)))``: starts at offset, ends near offset + A;
- ``pulse`` (1): ``offset + A`` for ``t_on <= tau < t_off``, else offset; its derivatives
  are 0 (the step is not differentiated);
- ``sine`` (2): ``offset + A rho(tau) sin(2 pi f tau)``, ``rho`` a C1 ramp
  ``(1 - cos(pi tau / t_ramp)) / 2`` over ``t_ramp`` (1 after it; t_ramp = 0 is no ramp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import cos, exp, pi, sin

__all__ = ["SHAPES", "SIGMOID", "PULSE", "SINE", "shape_values", "TrajectoryParameters", "Trajectory"]

#: the shape names; a shape's code is its index (0 = sigmoid, 1 = pulse, 2 = sine)
SHAPES = ("sigmoid", "pulse", "sine")
SIGMOID, PULSE, SINE = range(len(SHAPES))


def shape_values() -> str:
    """The accepted shape codes with their names: ``0 (sigmoid), 1 (pulse) or 2 (sine)``."""
    items = [f"{code} ({name})" for code, name in enumerate(SHAPES)]
    return ", ".join(items[:-1]) + " or " + items[-1]


@dataclass
class TrajectoryParameters:
    """Reference parameters; units of the signal (m, N, ...) and seconds."""

    shape: int = SIGMOID     #: 0 = sigmoid, 1 = pulse, 2 = sine (a name is converted to its code)
    offset: float = 0.0      #: value before and at the start
    A: float = 0.2           #: amplitude (sigmoid: total travel)
    a: float = 8.0           #: 1/s, sigmoid steepness
    t0: float = 1.25         #: s, sigmoid mid-point (local time)
    t_on: float = 0.1        #: s, pulse start (local time)
    t_off: float = 1.1       #: s, pulse end (local time)
    f: float = 1.0           #: Hz, sine frequency
    t_ramp: float = 0.25     #: s, sine amplitude ramp-in time
    t_hold: float = 0.0      #: s, hold at offset before the shape starts

    def __post_init__(self):
        if isinstance(self.shape, str) and self.shape in SHAPES:
            self.shape = SHAPES.index(self.shape)

    def validate(self) -> None:
        """Raise ValueError naming the first parameter out of its accepted range."""
        if isinstance(self.shape, bool) or not isinstance(self.shape, int) or not 0 <= self.shape < len(SHAPES):
            raise ValueError(f"shape = {self.shape!r} is not a known shape: must be {shape_values()}")
        for name in ("offset", "A", "a", "t0", "t_on", "t_off", "f", "t_ramp", "t_hold"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"{name} = {value!r} is not finite")
        for name in ("a", "t_ramp", "t_hold", "f"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} = {getattr(self, name)!r} is out of range: must be >= 0")
        if self.shape == SIGMOID and self.a <= 0:
            raise ValueError(f"a = {self.a!r} 1/s is out of range: must be > 0 for a sigmoid")
        if self.shape == PULSE and not self.t_off > self.t_on:
            raise ValueError(f"t_off = {self.t_off!r} s must be > t_on = {self.t_on!r} s")


class Trajectory:
    """Evaluate a reference and its derivatives at time t.

    The parameters are read at construction: each shape's constants are computed once
    and :attr:`evaluate` is the shape's own evaluation (what :meth:`__call__` calls).
    """

    def __init__(self, params: TrajectoryParameters | None = None):
        self.params = p = params or TrajectoryParameters()
        p.validate()
        self._S0 = 1.0 / (1.0 + exp(p.a * p.t0)) if p.shape == SIGMOID else 0.0
        if p.shape == SIGMOID:
            self._constants = (p.t_hold, p.offset, p.a, -p.a, p.t0, self._S0, p.A / (1.0 - self._S0))
            self.evaluate = self._sigmoid
        elif p.shape == PULSE:
            self._constants = (p.t_hold, p.offset, p.offset + p.A, p.t_on, p.t_off)
            self.evaluate = self._pulse
        else:
            k = pi / p.t_ramp if p.t_ramp > 0.0 else 0.0
            self._constants = (p.t_hold, p.offset, p.A, 2.0 * pi * p.f, p.t_ramp, k, 0.5 * k, 0.5 * k * k)
            self.evaluate = self._sine

    def __call__(self, t: float) -> tuple[float, float, float]:
        """``(y, dy/dt, d2y/dt2)`` at time t [s]."""
        return self.evaluate(t)

    def _sigmoid(self, t: float) -> tuple[float, float, float]:
        """``offset + A (S - S0) / (1 - S0)``, ``S = 1/(1 + exp(-a (tau - t0)))``, and its derivatives."""
        t_hold, offset, a, neg_a, t0, S0, scale = self._constants      # scale = A / (1 - S0)
        tau = t - t_hold
        if tau < 0.0:
            return offset, 0.0, 0.0
        z = neg_a * (tau - t0)
        if z > 700.0:                           # S underflows to 0 long before the mid-point
            S = 0.0
        else:
            S = 1.0 / (1.0 + exp(z))
        dS = a * S * (1.0 - S)
        ddS = a * dS * (1.0 - 2.0 * S)
        return offset + scale * (S - S0), scale * dS, scale * ddS

    def _pulse(self, t: float) -> tuple[float, float, float]:
        """``offset + A`` for ``t_on <= tau < t_off``, else offset; derivatives 0."""
        t_hold, offset, on_value, t_on, t_off = self._constants        # on_value = offset + A
        tau = t - t_hold
        if tau < 0.0:
            return offset, 0.0, 0.0
        return (on_value if t_on <= tau < t_off else offset), 0.0, 0.0

    def _sine(self, t: float) -> tuple[float, float, float]:
        """``offset + A rho sin(w tau)``, ``w = 2 pi f``, ramp ``rho = (1 - cos(k tau))/2``, ``k = pi/t_ramp``."""
        t_hold, offset, A, w, t_ramp, k, half_k, half_kk = self._constants   # half_k = k/2, half_kk = k^2/2
        tau = t - t_hold
        if tau < 0.0:
            return offset, 0.0, 0.0
        wt = w * tau
        sn, cs = sin(wt), cos(wt)
        if t_ramp > 0.0 and tau < t_ramp:
            kt = k * tau
            c = cos(kt)
            rho = 0.5 * (1.0 - c)
            drho = half_k * sin(kt)
            ddrho = half_kk * c
        else:
            rho, drho, ddrho = 1.0, 0.0, 0.0
        y = offset + A * rho * sn
        dy = A * (drho * sn + rho * w * cs)
        ddy = A * (ddrho * sn + 2.0 * drho * w * cs - rho * w * w * sn)
        return y, dy, ddy
