"""FMU ``BeltDrive``: the toothed-belt linear drive of :mod:`plant_models.belt_drive`.

Input ``i_ref`` [A] is held over each communication step; the outputs are the
state at the end of the step (no direct feed-through).
"""

from __future__ import annotations

from fmu_runtime.fmu_base import PlantShell, StepRefused, dataclass_parameters, input_, output
from plant_models.belt_drive import BeltDrive as BeltDriveModel
from plant_models.belt_drive import BeltDriveParameters

#: (unit, description, min, min_open) per parameter of BeltDriveParameters
_PARAMETERS = {
    "Kt": ("N.m/A", "motor torque constant", 0.0, True),
    "J_m": ("kg.m2", "rotor inertia", 0.0, True),
    "J_1": ("kg.m2", "drive pulley + coupling inertia", 0.0, False),
    "i_max": ("A", "peak current of the drive", 0.0, True),
    "tau_i": ("s", "closed current-loop time constant", 0.0, True),
    "T_c": ("N.m", "motor bearing Coulomb friction", 0.0, False),
    "b_m": ("N.m.s/rad", "motor viscous friction", 0.0, False),
    "w_s": ("rad/s", "tanh smoothing speed of the motor friction", 0.0, True),
    "r": ("m", "drive pulley radius", 0.0, True),
    "m_carr": ("kg", "carriage (slide + clamp) mass", 0.0, True),
    "J_2": ("kg.m2", "idle pulley inertia", 0.0, False),
    "m_belt": ("kg", "belt mass", 0.0, False),
    "m_load": ("kg", "payload mass (unknown to the controller)", 0.0, False),
    "c_spec": ("N", "specific belt stiffness, k = c_spec / span length", 0.0, True),
    "zeta_b": ("1", "belt damping ratio", 0.0, False),
    "L_ax": ("m", "pulley centre distance", 0.0, True),
    "xa0": ("m", "initial length of span A", 0.0, False),
    "stroke": ("m", "usable carriage travel, centred between the pulleys", 0.0, True),
    "F_c": ("N", "carriage Coulomb friction", 0.0, False),
    "F_s": ("N", "carriage breakaway friction", 0.0, False),
    "v_st": ("m/s", "Stribeck speed", 0.0, True),
    "b_v": ("N.s/m", "carriage viscous friction", 0.0, False),
    "v_eps": ("m/s", "tanh smoothing speed of the carriage friction", 0.0, True),
    "encoder_cpr": ("1", "encoder counts per motor revolution", 1, False),
    "quantize": ("", "quantise y to whole encoder counts", None, False),
    "substeps": ("1", "RK4 steps per communication step", 1, False),
}


class BeltDrive(PlantShell):
    """Festo DGEL-25 toothed-belt axis with MTR-AC-70 servo motor and current loop."""

    description = "Toothed-belt linear drive: motor, flexible belt, carriage with Stribeck friction, encoder"
    parameters_class = BeltDriveParameters
    model_class = BeltDriveModel
    variables = dataclass_parameters(BeltDriveParameters, _PARAMETERS) + (
        input_("i_ref", 0.0, "A", "current command (clipped to +-i_max)"),
        output("y", 0.0, "m", "encoder reading of the motor position r theta"),
        output("y_true", 0.0, "m", "motor position r theta"),
        output("x_load", 0.0, "m", "carriage position"),
        output("v_load", 0.0, "m/s", "carriage speed"),
        output("omega", 0.0, "rad/s", "motor speed"),
        output("dy_true", 0.0, "m/s", "motor speed in belt units r omega"),
        output("current", 0.0, "A", "motor current"),
        output("belt_force", 0.0, "N", "belt force on the carriage"),
    )

    def step(self, t, h):
        self.model.step(self.i_ref, h)
        self.publish()
        problem = self.model.stroke_violation()
        if problem:
            raise StepRefused(problem)

    def publish(self):
        """Outputs from the model state."""
        (self.y, self.y_true, self.x_load, self.v_load, self.omega, self.dy_true, self.current,
         self.belt_force) = self.model.outputs()
