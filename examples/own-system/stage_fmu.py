"""A plant of one's own: a linear stage, m y'' = Kf u - b y', read by a 1 um encoder.

Built with the project's tooling from this folder (``cosim build-fmu stage_fmu.py:Stage``, or by
``cosim run own-system.toml``, whose components name ``stage_fmu.py:Stage``). Its input gain is
GB = Kf / m [m/(A s^2)].
"""

from __future__ import annotations

import math

from fmu_runtime import FmuShell, input_, output, parameter


class Stage(FmuShell):
    """A carriage of mass m pushed by Kf u against viscous friction b; u is held over each step."""

    variables = (
        parameter("m", 1.2, "kg", "moving mass", min=0.0, min_open=True),
        parameter("Kf", 8.0, "N/A", "force constant", min=0.0, min_open=True),
        parameter("b", 4.0, "N.s/m", "viscous friction", min=0.0),
        parameter("resolution", 1e-6, "m", "encoder resolution (0: exact position)", min=0.0),
        input_("u", 0.0, "A", "current command"),
        output("y", 0.0, "m", "position as the encoder reads it"),
        output("y_true", 0.0, "m", "true position"),
        output("v", 0.0, "m/s", "true speed"),
    )

    def step(self, t, h):
        a = self.Kf * self.u / self.m                # acceleration from rest [m/s^2]
        if self.b == 0.0:
            self.y_true += self.v * h + 0.5 * a * h * h
            self.v += a * h
        else:
            tau = self.m / self.b                    # s
            v_end = a * tau                          # the speed u would settle at [m/s]
            decay = math.exp(-h / tau)
            self.y_true += v_end * h + (self.v - v_end) * tau * (1.0 - decay)
            self.v = v_end + (self.v - v_end) * decay
        q = self.resolution
        self.y = q * math.floor(self.y_true / q + 0.5) if q > 0 else self.y_true

    def get_internal_state(self):
        return []
