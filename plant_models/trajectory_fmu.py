"""FMU ``Trajectory``: a reference signal and its analytic derivatives (:mod:`plant_models.trajectory`).

After doStep(t, h) the outputs are the values at t + h; after initialisation, at
the start time. The signal's unit is the user's (m for a position, N for a force).
``shape`` is an Integer parameter: 0 = sigmoid, 1 = pulse, 2 = sine; any other value
is refused at fmi2ExitInitializationMode with a message naming the accepted ones.
"""

from __future__ import annotations

from fmu_runtime.fmu_base import FmuShell, dataclass_parameters, output
from plant_models.trajectory import SHAPES, TrajectoryParameters
from plant_models.trajectory import Trajectory as TrajectoryModel

_PARAMETERS = {
    "shape": ("", "reference shape: " + ", ".join(f"{code} = {name}" for code, name in enumerate(SHAPES)), None),
    "offset": ("", "value before and at the start (signal units)", None),
    "A": ("", "amplitude; the sigmoid's total travel (signal units)", None),
    "a": ("1/s", "sigmoid steepness", 0.0),
    "t0": ("s", "sigmoid mid-point after t_hold", None),
    "t_on": ("s", "pulse start after t_hold", None),
    "t_off": ("s", "pulse end after t_hold", None),
    "f": ("Hz", "sine frequency", 0.0),
    "t_ramp": ("s", "sine amplitude ramp-in time", 0.0),
    "t_hold": ("s", "hold at offset before the shape starts", 0.0),
}


class Trajectory(FmuShell):
    """Sigmoid, pulse or ramped sine reference with its first two derivatives."""

    description = "Reference trajectory: sigmoid, pulse or ramped sine, with analytic derivatives"
    variables = dataclass_parameters(TrajectoryParameters, _PARAMETERS) + (
        output("y", 0.0, "", "reference value"),
        output("dy", 0.0, "", "first time derivative (signal units per s)"),
        output("ddy", 0.0, "", "second time derivative (signal units per s2)"),
    )

    def initialize(self):
        params = self.read_parameters(TrajectoryParameters)
        self.model = TrajectoryModel(params)
        self.publish(self._t0)

    def step(self, t, h):
        self.publish(t + h)

    def publish(self, t):
        """Outputs at time t [s]."""
        self.y, self.dy, self.ddy = self.model.evaluate(t)
