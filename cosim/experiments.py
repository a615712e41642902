"""The experiments, as data: which FMUs, parameters, connections, references, stop time.

An :class:`Experiment` names its components (component name -> FMU name), the
connections, the parameter values, the time grid and coupling, what to record
and how to judge it (:mod:`cosim.metrics`) and draw it (:mod:`cosim.figures`).
``--set COMPONENT.NAME=VALUE`` overrides any parameter.

A Trajectory's ``shape`` is given here by name (``"sigmoid"``, ``"pulse"``, ``"sine"``); it is an
Integer parameter of the FMU, and the master, the other hosts and the SSP export give it the
integer (0, 1, 2; :data:`cosim.master.VALUE_NAMES`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

__all__ = ["Channel", "StepSpec", "Experiment", "EXPERIMENTS", "PIEZO_HOLD", "BELT_ADDITIONS", "PIEZO_ADDITIONS",
           "get_experiment"]


@dataclass(frozen=True)
class Channel:
    """A tracked signal: metrics ``{label}_rms``, ``{label}_max``, ``{label}_ss`` of ``reference - output``."""

    label: str
    reference: str
    output: str
    unit: str


@dataclass(frozen=True)
class StepSpec:
    """A pulse reference judged as a step response from t_on to t_off [s] of height amplitude.

    The reaching of the sliding line is judged on the true state: ``sigma_true = (rate_reference -
    rate_output) + C (reference - output)`` of the first channel, with C the value of the
    parameter ``C_parameter`` when the experiment sets it, else ``C`` [1/s]. ``sigma`` is the
    controller's own (measured, quantised) sigma column, reported beside it.
    """

    t_on: float
    t_off: float
    amplitude: float
    sigma: str
    rate_reference: str = ""
    rate_output: str = ""
    C: float = 0.0
    C_parameter: str = ""

    def __post_init__(self):
        if bool(self.rate_reference) != bool(self.rate_output):
            raise ValueError("StepSpec: rate_reference and rate_output go together (both column names, or "
                             f"neither to judge the controller's sigma), got {self.rate_reference!r}, "
                             f"{self.rate_output!r}")

    def sliding_C(self, parameters: dict[str, Any]) -> float:
        """C [1/s] of the judged sliding line in an experiment with these parameters."""
        return float(parameters.get(self.C_parameter, self.C)) if self.C_parameter else float(self.C)


@dataclass(frozen=True)
class Experiment:
    """A complete co-simulation setup.

    ``order`` is the Gauss-Seidel stepping order. The experiments here step the
    sampled controller first, then the plant, then the reference: the controller
    samples y_ref(t_k) and y(t_k) together, the plant integrates with u(t_k) over
    [t_k, t_k+1] (no added delay), and the reference, a function of time only, is
    advanced last so the controller never sees y_ref(t_k+1) beside y(t_k).
    """

    name: str
    description: str
    fmus: dict[str, str]
    connections: tuple[tuple[str, str], ...]
    parameters: dict[str, Any]
    stop_time: float
    order: tuple[str, ...]
    channels: tuple[Channel, ...]
    controls: tuple[tuple[str, str], ...]      # (label, column)
    weights: tuple[tuple[str, str], ...]       # (label, column)
    figures: str
    step: float = 1e-4
    algorithm: str = "gauss-seidel"
    t_metrics: float = 0.0                     # metrics from this time on (after a hold phase)
    step_response: StepSpec | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    source: str = "built-in"                   # where the experiment came from: "built-in" or a file

    def with_parameters(self, overrides: dict[str, Any]) -> "Experiment":
        """A copy with some parameters overridden (names are checked by the master)."""
        return replace(self, parameters={**self.parameters, **overrides})


_BELT_FMUS = {"AdalineSmc": "AdalineSmc", "BeltDrive": "BeltDrive", "Trajectory": "Trajectory"}
_BELT_CONNECTIONS = (
    ("Trajectory.y", "AdalineSmc.y_ref"),
    ("Trajectory.dy", "AdalineSmc.dy_ref"),
    ("BeltDrive.y", "AdalineSmc.y"),
    ("AdalineSmc.u", "BeltDrive.i_ref"),
)
# The paper's gains (C, D, eta, Ts) and, around the law as printed, what a real rig has
# (docs/findings.md, "Smooth control and bounded weights"):
# - a first-order low-pass at 500 Hz on the backward-difference speed: the raw difference of a
#   16384-count encoder jumps by 0.04 m/s per count and makes u chatter in a +-2.2 A band.
#   500 Hz (3140 rad/s, 16x above D) cuts u's total variation 23x at the best e_rms of the
#   300-2000 Hz range; its lag (0.32 ms) still lets a 10x learning rate work (12.8 um), where
#   300 Hz (0.53 ms) makes that loop oscillate (1.8 mm). Sweep: docs/findings.md;
# - leakage 1/s on the e-weights: quantisation feeds w_de a term that never decreases
#   (the drift identity); a 1 s forgetting time is 2x the sigmoid's motion, so tracking is
#   unchanged (e_rms equal to 4 digits) while the weights stay bounded;
# - anti-windup on the current limit. The bias weight is not leaked (it is the integral action).
# ``--controller paper-raw`` (cosim.studies) is the law exactly as printed.
BELT_ADDITIONS = {"AdalineSmc.f_velocity": 500.0, "AdalineSmc.leak": 1.0, "AdalineSmc.anti_windup": True}
_BELT_GAINS = {"AdalineSmc.C": 10.0, "AdalineSmc.D": 200.0, "AdalineSmc.eta": 1e-5,
               "AdalineSmc.GB": 63.0, "AdalineSmc.Ts": 1e-4, "AdalineSmc.u_max": 6.6, **BELT_ADDITIONS}
_BELT_COMMON = dict(
    fmus=_BELT_FMUS, connections=_BELT_CONNECTIONS, order=("AdalineSmc", "BeltDrive", "Trajectory"),
    channels=(Channel("e", "Trajectory.y", "BeltDrive.y_true", "m"),),
    controls=(("u", "AdalineSmc.u"),),
    weights=(("w_e", "AdalineSmc.w_e"), ("w_de", "AdalineSmc.w_de"), ("w_0", "AdalineSmc.w_0")),
    figures="belt",
)

BELT_SIGMOID = Experiment(
    name="belt-sigmoid",
    description="Belt drive tracks a 0.2 m sigmoid (paper figs. 5-11), nominal 2 kg load",
    parameters={**_BELT_GAINS, "Trajectory.shape": "sigmoid", "Trajectory.A": 0.2,
                "Trajectory.a": 8.0, "Trajectory.t0": 1.25},
    stop_time=3.0, **_BELT_COMMON)

BELT_PULSE = Experiment(
    name="belt-pulse",
    description="Belt drive answers a 1 mm pulse, 0.1 s to 1.1 s (paper figs. 12-13)",
    parameters={**_BELT_GAINS, "Trajectory.shape": "pulse", "Trajectory.A": 1e-3,
                "Trajectory.t_on": 0.1, "Trajectory.t_off": 1.1},
    stop_time=2.0, step_response=StepSpec(0.1, 1.1, 1e-3, "AdalineSmc.sigma", "Trajectory.dy", "BeltDrive.dy_true",
                                          C=10.0, C_parameter="AdalineSmc.C"), **_BELT_COMMON)

# --- piezo pair (MIMO, paper section V.B) ------------------------------------------------
# Gains: docs/mimo-tuning.md. The full law, every weight adapting, on normalised inputs:
# the network sees e_x / 60 um, e_x_dot / 0.6 m/s, e_F / 100 N (full-scale values), which is a
# per-weight learning rate eta / N_j^2. In SI units the e_F weights would learn 1e10 times faster
# than the e_x weights (e_F^2 in N^2 against e_x^2 in m^2) and carry the contact approach into a
# force P gain past its stability limit. Leakage 1/s on the e-weights, anti-windup on the limits.
# ``--controller paper-raw`` is the law as printed (SI inputs, no leakage), ``frozen`` the bias
# path alone (a fixed PID on e_x, PI on e_F).
PIEZO_ADDITIONS = {"MadalineSmc.adapt_e_weights": True, "MadalineSmc.N_x": 60e-6, "MadalineSmc.N_dx": 0.6,
                   "MadalineSmc.N_F": 100.0, "MadalineSmc.leak": 1.0, "MadalineSmc.anti_windup": True}
PIEZO_HOLD = 0.3  # s, contact phase: both references hold their offsets until then
_PIEZO_FMUS = {"MadalineSmc": "MadalineSmc", "PiezoPair": "PiezoPair",
               "PositionRef": "Trajectory", "ForceRef": "Trajectory"}
_PIEZO_CONNECTIONS = (
    ("PositionRef.y", "MadalineSmc.x_ref"),
    ("PositionRef.dy", "MadalineSmc.dx_ref"),
    ("PiezoPair.x1", "MadalineSmc.x"),
    ("ForceRef.y", "MadalineSmc.F_ref"),
    ("PiezoPair.F", "MadalineSmc.F"),
    ("MadalineSmc.V1", "PiezoPair.V1_cmd"),
    ("MadalineSmc.V2", "PiezoPair.V2_cmd"),
)
_PIEZO_GAINS = {"MadalineSmc.m": 2, "MadalineSmc.C": 1e4, "MadalineSmc.D": 400.0,
                "MadalineSmc.eta_x": 5e4, "MadalineSmc.eta_F": 4.5e-5,
                "MadalineSmc.GB_x": 0.35e-6, "MadalineSmc.GB_F": 1.8, "MadalineSmc.Ts": 1e-4,
                "MadalineSmc.V_min": -30.0, "MadalineSmc.V_max": 150.0,
                **PIEZO_ADDITIONS,
                "PositionRef.t_hold": PIEZO_HOLD, "ForceRef.t_hold": PIEZO_HOLD}
_PIEZO_COMMON = dict(
    fmus=_PIEZO_FMUS, connections=_PIEZO_CONNECTIONS,
    order=("MadalineSmc", "PiezoPair", "PositionRef", "ForceRef"),
    channels=(Channel("x", "PositionRef.y", "PiezoPair.x1_true", "m"),
              Channel("F", "ForceRef.y", "PiezoPair.F_true", "N")),
    controls=(("V1", "MadalineSmc.V1"), ("V2", "MadalineSmc.V2")),
    weights=tuple((w, f"MadalineSmc.{w}") for w in
                  ("w_x_e", "w_x_de", "w_x_eF", "w_x_0", "w_F_e", "w_F_de", "w_F_eF", "w_F_0")),
    figures="piezo", t_metrics=PIEZO_HOLD,
)

PIEZO_SIGMOID = Experiment(
    name="piezo-sigmoid",
    description="Piezo pair: contact hold 0.3 s, then x1 5 -> 25 um and F 10 -> 60 N sigmoids (paper figs. 15-21)",
    parameters={**_PIEZO_GAINS,
                "PositionRef.shape": "sigmoid", "PositionRef.offset": 5e-6, "PositionRef.A": 20e-6,
                "PositionRef.a": 15.0, "PositionRef.t0": 0.7,
                "ForceRef.shape": "sigmoid", "ForceRef.offset": 10.0, "ForceRef.A": 50.0,
                "ForceRef.a": 15.0, "ForceRef.t0": 0.7},
    stop_time=2.0, **_PIEZO_COMMON)

PIEZO_SINE = Experiment(
    name="piezo-sine",
    description="Piezo pair: contact hold 0.3 s at 15 um / 35 N, then x1 = 15 + 10 sin(2 pi 2 t) um and "
                "F = 35 + 25 sin(2 pi t) N, ramped in over 0.25 s (paper figs. 22-23)",
    parameters={**_PIEZO_GAINS,
                "PositionRef.shape": "sine", "PositionRef.offset": 15e-6, "PositionRef.A": 10e-6,
                "PositionRef.f": 2.0, "PositionRef.t_ramp": 0.25,
                "ForceRef.shape": "sine", "ForceRef.offset": 35.0, "ForceRef.A": 25.0,
                "ForceRef.f": 1.0, "ForceRef.t_ramp": 0.25},
    stop_time=2.0, **_PIEZO_COMMON)

EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (BELT_SIGMOID, BELT_PULSE, PIEZO_SIGMOID, PIEZO_SINE)}


def get_experiment(name: str) -> Experiment:
    """The experiment of that name, or KeyError listing the known ones."""
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise KeyError(f"unknown experiment {name!r}: known are {', '.join(EXPERIMENTS)}") from None
