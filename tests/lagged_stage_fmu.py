"""A plant FMU of the tests' own, in Python: a mass behind a first-order current loop.

    tau_i di/dt = u - i,   m y'' = Kf i,

solved exactly over each step (u held). Its input gain is GB = Kf / m [m/(A s^2)]; from rest with u
held at U, ``y(t) = GB U (t^2/2 - tau_i t + tau_i^2 (1 - exp(-t/tau_i)))``: a parabola delayed by the
lag, plus a transient that dies out with tau_i. The tests of :func:`cosim.systems.tuning.estimate_gb` use it to
show what its skip window is for.
"""

from __future__ import annotations

import math

from fmu_runtime.fmu_base import FmuShell, input_, output, parameter


class LaggedStage(FmuShell):
    """A carriage of mass m pushed by Kf i, the current i following u with the time constant tau_i."""

    variables = (
        parameter("m", 1.0, "kg", "moving mass", min=0.0, min_open=True),
        parameter("Kf", 10.0, "N/A", "force constant", min=0.0, min_open=True),
        parameter("tau_i", 1e-3, "s", "time constant of the current loop", min=0.0, min_open=True),
        input_("u", 0.0, "A", "current command"),
        output("y", 0.0, "m", "position"),
        output("v", 0.0, "m/s", "speed"),
        output("i", 0.0, "A", "current"),
    )

    def step(self, t, h):
        gb, tau, u = self.Kf / self.m, self.tau_i, self.u
        d = self.i - u                               # the current's distance from u [A]
        lag = tau * -math.expm1(-h / tau)            # integral of exp(-s/tau) over the step [s]
        self.y += self.v * h + gb * (0.5 * u * h * h + d * tau * (h - lag))
        self.v += gb * (u * h + d * lag)
        self.i = u + d * math.exp(-h / tau)

    def get_internal_state(self):
        return []
