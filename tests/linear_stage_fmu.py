"""A plant FMU of the tests' own, in Python: a linear stage, m y'' = Kf u - b y' (exact over each step).

Not one of the project's plants: the tests build it (``cosim.fmus.build.build_fmu(FmuSource("LinearStage",
"tests/linear_stage_fmu.py"), folder)``) to run the controller in front of a plant a user brings.
Its input gain is GB = Kf / m [m/(A s^2)].
"""

from __future__ import annotations

import math

from fmu_runtime.fmu_base import FmuShell, input_, output, parameter


class LinearStage(FmuShell):
    """A carriage of mass m pushed by Kf u against viscous friction b; u is held over each step."""

    variables = (
        parameter("m", 1.0, "kg", "moving mass", min=0.0, min_open=True),
        parameter("Kf", 10.0, "N/A", "force constant", min=0.0, min_open=True),
        parameter("b", 5.0, "N.s/m", "viscous friction", min=0.0),
        input_("u", 0.0, "A", "current command"),
        output("y", 0.0, "m", "position"),
        output("v", 0.0, "m/s", "speed"),
    )

    def step(self, t, h):
        a = self.Kf * self.u / self.m                # acceleration at rest [m/s^2]
        if self.b == 0.0:
            self.y += self.v * h + 0.5 * a * h * h
            self.v += a * h
            return
        tau = self.m / self.b                        # s
        v_end = a * tau                              # the speed u would settle at [m/s]
        decay = math.exp(-h / tau)
        self.y += v_end * h + (self.v - v_end) * tau * (1.0 - decay)
        self.v = v_end + (self.v - v_end) * decay

    def get_internal_state(self):
        return []
