"""A plant FMU of the tests' own with what the project's FMUs do not have: tunable parameters, locals,
Integer and Boolean variables of every causality, and a log call with a numeric status.

A linear stage, m y'' = direction Kf u - b y' (exact over each step, u held), as a user would write it
on :class:`fmu_runtime.FmuShell`. Its step divides by ``b``: a ``b`` of 0 (a tunable parameter, so also
set mid-run) is a ZeroDivisionError in the model's code, which the tests expect as fmi2Error.
"""

from __future__ import annotations

import math

from fmu_runtime.fmu_base import FmuShell, input_, local, output, parameter


class TunableStage(FmuShell):
    """A carriage of mass m pushed by direction Kf u against viscous friction b."""

    variables = (
        parameter("m", 1.0, "kg", "moving mass", min=0.0, min_open=True),
        parameter("Kf", 10.0, "N/A", "force constant", min=0.0, tunable=True),
        parameter("b", 5.0, "N.s/m", "viscous friction", min=0.0, tunable=True),
        parameter("direction", 1, "1", "sign of the force, 1 or -1", min=-1, max=1, tunable=True),
        parameter("frozen", False, "", "hold the force at 0 (u ignored)", tunable=True),
        parameter("warn_above", 1e9, "A", "|u| above which each step logs a message with status 3"),
        input_("u", 0.0, "A", "current command"),
        output("y", 0.0, "m", "position"),
        output("v", 0.0, "m/s", "speed"),
        local("a", 0.0, "m/s2", "acceleration at the start of the last step"),
        local("steps", 0, "1", "steps made"),
        local("moving", False, "", "the speed is not 0 after the last step"),
    )

    def step(self, t, h):
        if abs(self.u) > self.warn_above:
            self.log(f"u = {self.u} A is above {self.warn_above} A", status=3)
        force = 0.0 if self.frozen else self.direction * self.Kf * self.u      # N
        self.a = (force - self.b * self.v) / self.m
        tau = self.m / self.b                        # s
        v_end = force / self.b                       # the speed the force would settle at [m/s]
        decay = math.exp(-h / tau)
        self.y += v_end * h + (self.v - v_end) * tau * (1.0 - decay)
        self.v = v_end + (self.v - v_end) * decay
        self.steps += 1
        self.moving = self.v != 0.0
