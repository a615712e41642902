"""FMU ``PiezoPair``: two piezo stacks and a load cell (:mod:`plant_models.piezo_pair`).

Inputs ``V1_cmd``, ``V2_cmd`` [V] are held over each communication step; the
outputs are the state and the sensor readings at the end of the step (no direct
feed-through). ``x1`` and ``F`` are what the strain gauge and the load cell read
(seeded noise, force drift); the ``_true`` outputs are the model's values.
"""

from __future__ import annotations

from fmu_runtime.fmu_base import PlantShell, dataclass_parameters, input_, output
from plant_models.piezo_pair import PiezoPair as PiezoPairModel
from plant_models.piezo_pair import PiezoPairParameters

#: (unit, description, min, min_open) per parameter of PiezoPairParameters
_PARAMETERS = {
    "k_p": ("N/m", "stack stiffness (blocking force / stroke)", 0.0, True),
    "m_e": ("kg", "effective moving mass per stack", 0.0, True),
    "zeta": ("1", "stack damping ratio", 0.0, False),
    "d1": ("m/V", "piezo gain of PD-1 (unknown to the controller)", 0.0, True),
    "d2": ("m/V", "piezo gain of PD-2 (unknown to the controller)", 0.0, True),
    "alpha": ("1", "Bouc-Wen hysteresis weight", 0.0, False),
    "beta": ("1/V", "Bouc-Wen loop shape", 0.0, False),
    "gamma": ("1/V", "Bouc-Wen loop shape (|gamma| <= beta)", None, False),
    "tau_a": ("s", "amplifier time constant", 0.0, True),
    "C_p": ("F", "stack capacitance", 0.0, True),
    "I_max": ("A", "amplifier current limit (slew I_max / C_p)", 0.0, True),
    "V_min": ("V", "amplifier lower output limit", None, False),
    "V_max": ("V", "amplifier upper output limit", None, False),
    "k_L": ("N/m", "load-cell stiffness", 0.0, True),
    "c_L": ("N.s/m", "load-cell damping", 0.0, False),
    "g0": ("m", "gap between the tips at zero extension", 0.0, True),
    "sigma_x": ("m", "strain-gauge noise standard deviation", 0.0, False),
    "sigma_F": ("N", "load-cell noise standard deviation", 0.0, False),
    "F_drift": ("N/s", "load-cell drift rate", None, False),
    "seed": ("1", "seed of the sensor noise", None, False),
    "sensor_noise": ("", "sensor noise and drift on", None, False),
    "substeps": ("1", "integration substeps per communication step", 1, False),
}


class PiezoPair(PlantShell):
    """PD-1 and PD-2 (PSt150/5/60 class) with amplifiers, Bouc-Wen hysteresis and a load cell."""

    description = "Two piezo stacks with slew-limited amplifiers and Bouc-Wen hysteresis, pressing on a load cell"
    parameters_class = PiezoPairParameters
    model_class = PiezoPairModel
    variables = dataclass_parameters(PiezoPairParameters, _PARAMETERS) + (
        input_("V1_cmd", 0.0, "V", "voltage command of PD-1"),
        input_("V2_cmd", 0.0, "V", "voltage command of PD-2"),
        output("x1", 0.0, "m", "PD-1 tip position as the strain gauge reads it"),
        output("F", 0.0, "N", "load-cell force as the load cell reads it (noise, drift)"),
        output("x1_true", 0.0, "m", "PD-1 tip position"),
        output("x2_true", 0.0, "m", "PD-2 tip position"),
        output("F_true", 0.0, "N", "load-cell force"),
        output("V1", 0.0, "V", "PD-1 amplifier output voltage"),
        output("V2", 0.0, "V", "PD-2 amplifier output voltage"),
        output("h1", 0.0, "m", "PD-1 hysteresis state"),
        output("h2", 0.0, "m", "PD-2 hysteresis state"),
    )

    def step(self, t, h):
        self.model.step(self.V1_cmd, self.V2_cmd, h)
        self.publish()

    def publish(self):
        """Outputs from the model state."""
        (self.x1, self.F, self.x1_true, self.x2_true, self.F_true,
         self.V1, self.V2, self.h1, self.h2) = self.model.readings()
