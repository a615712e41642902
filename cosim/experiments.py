"""The experiments, as data: which FMUs, parameters, connections, references, stop time.

An :class:`Experiment` names its components (component name -> FMU name), the
connections, the parameter values, the time grid and coupling, what to record
and how to judge it (:mod:`cosim.metrics`) and draw it (:mod:`cosim.figures`).
``--set COMPONENT.NAME=VALUE`` overrides any parameter.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

__all__ = ["Channel", "StepSpec", "Experiment", "EXPERIMENTS", "get_experiment"]


@dataclass(frozen=True)
class Channel:
    """A tracked signal: metrics ``{label}_rms``, ``{label}_max``, ``{label}_ss`` of ``reference - output``."""

    label: str
    reference: str
    output: str
    unit: str


@dataclass(frozen=True)
class StepSpec:
    """A pulse reference judged as a step response from t_on to t_off [s] of height amplitude."""

    t_on: float
    t_off: float
    amplitude: float
    sigma: str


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
_BELT_GAINS = {"AdalineSmc.C": 10.0, "AdalineSmc.D": 200.0, "AdalineSmc.eta": 1e-5,
               "AdalineSmc.GB": 63.0, "AdalineSmc.Ts": 1e-4, "AdalineSmc.u_max": 6.6}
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
    stop_time=2.0, step_response=StepSpec(0.1, 1.1, 1e-3, "AdalineSmc.sigma"), **_BELT_COMMON)

EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (BELT_SIGMOID, BELT_PULSE)}


def get_experiment(name: str) -> Experiment:
    """The experiment of that name, or KeyError listing the known ones."""
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise KeyError(f"unknown experiment {name!r}: known are {', '.join(EXPERIMENTS)}") from None
