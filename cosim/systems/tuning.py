"""Tuning helpers for a plant of one's own: the bias path as a PID, and the input gain GB.

**The bias path is a PID.** With the e-weights frozen at zero (``adapt_e_weights =
false``, zero initial e-weights) and u inside its limits (no leakage, no dead zone,
linear activation, mu = 0), the law of :mod:`controller_fmu.smc` is, per sample k::

    sigma(k)     = e_dot(k) + C e(k)
    sigma_dot(k) = (sigma(k) - sigma(k-1)) / Ts,   sigma_dot(0) = 0
    s(k)         = sigma_dot(k) + D sigma(k)
    w_0(k+1)     = w_0(k) + eta GB s(k)
    u(k)         = w_0(k+1)

so ``u(k) = u(k-1) + K (sigma(k) - sigma(k-1)) + K D Ts sigma(k)`` with ``K = eta GB / Ts``:
the sample time enters once, through the backward difference of sigma. Summed from 0,
``u(k) = w_0(0) + K (sigma(k) - sigma(0)) + K D Ts sum_{j=0..k} sigma(j)``, a PI on sigma.
When ``e_dot`` is the backward difference of e (``e_dot(j) = (e(j) - e(j-1)) / Ts`` for
j >= 1, as for a reference sampled with the measurement), ``Ts sum_{j=0..k} e_dot(j) =
e(k) - e(0) + Ts e_dot(0)`` and this is exactly the discrete PID of
:class:`controller_fmu.baselines.PidLaw`, ``u(k) = Kp e(k) + Kd e_dot(k) + I(k)``,
``I(k) = I(k-1) + Ts Ki e(k)``, with::

    Kd = K,   Kp = K (C + D),   Ki = K C D,   K = eta GB / Ts,

and the integral started at ``I(-1) = w_0(0) - Kp e(0) - Kd (1 - D Ts) e_dot(0)`` (0 from
rest; :meth:`PidGains.integral_start`). With an analytic reference speed ``e_dot`` is not
exactly the difference of e, and the law exceeds the PID by
``K D (Ts sum_{j=1..k} e_dot(j) - (e(k) - e(0)))``, the integral of that mismatch. The two laws limit u differently (the PID by back-calculation,
the law by skipping the weight step), so they agree only while u is inside its limits.

Conversely the PID has real zeros ``-C`` and ``-D``, the roots of ``z^2 - (Kp/Kd) z + Ki/Kd``:
a PID with ``Kp^2 < 4 Ki Kd`` (complex zeros, e.g. the triple-pole PID of
:func:`controller_fmu.baselines.triple_pole_pid`) is no bias path of this law.

**GB from an open-loop step.** :func:`estimate_gb` runs a plant FMU alone twice, its input
held at ``U`` and at ``U/2``, fits ``y(t) = c0 + c1 t + c2 t^2 + c3 t^3`` to the position
over ``[skip, duration]`` of each run, and takes the accelerations at t = 0, ``2 c2``:
``GB = (a(U) - a(U/2)) / (U/2)``. The difference of two amplitudes of the same sign cancels
every force that does not depend on u while the plant moves one way (Coulomb friction,
gravity, a preload); the cubic term takes the first-order loss with speed (viscous friction,
``y''' = -(b/m) y''``); skipping the first tenth of the run skips an actuator lag (the belt's
current loop) and the fit over many periods averages a fast resonance out. What it measures is
the rigid-body gain of the whole moving mass: for the belt drive ``Kt r / (J_M + r^2 M_L)``
(15.2 m/(A s^2) with the 2 kg load), not the motor-side ``Kt r / J_M`` = 63 the paper's
experiments give the controller.

**Baselines for the experiment's plant.** :func:`baseline_gains` gives the fixed baselines of
:mod:`cosim.studies.swaps` their gains from the nominal plant knowledge the experiment gives the law
(GB, GB_x, GB_F, C, Ts), with the baselines' own design rules and constants unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real
from pathlib import Path
from typing import Any, Mapping

__all__ = ["PidGains", "SmcGains", "GbEstimate", "pid_from_smc", "smc_from_pid", "estimate_gb",
           "baseline_gains"]


def _finite(name: str, value, unit: str, *, positive: bool = True, allow_zero: bool = False) -> float:
    """``value`` as a float, or ValueError naming the argument."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} = {value!r} must be a number [{unit}]")
    x = float(value)
    ok = math.isfinite(x) and (not positive or x > 0 or (allow_zero and x == 0))
    if not ok:
        rel = (" and >= 0" if allow_zero else " and > 0") if positive else ""
        raise ValueError(f"{name} = {value!r} {unit} is out of range: must be finite{rel}")
    return x


@dataclass(frozen=True)
class PidGains:
    """Gains of :class:`controller_fmu.baselines.PidLaw` (and of the ``Pid`` FMU).

    Attributes
    ----------
    Kp : float
        Proportional gain [A/m] (units of u per unit of e).
    Ki : float
        Integral gain [A/(m s)].
    Kd : float
        Derivative gain on e_dot [A s/m].
    Ts : float
        Sampling time [s] of the integral ``I(k) = I(k-1) + Ts Ki e(k)``.
    """

    Kp: float
    Ki: float
    Kd: float
    Ts: float

    def integral_start(self, C: float, D: float, e0: float = 0.0, de0: float = 0.0, w0_init: float = 0.0) -> float:
        """``I(-1)`` [A] that makes the PID equal the bias path from sample 0.

        ``w0_init - Kp e0 - Kd (1 - D Ts) de0`` for the law's first errors ``e0`` [m],
        ``de0`` [m/s] and initial bias ``w0_init`` [A]; 0 from rest.
        """
        return w0_init - self.Kp * e0 - self.Kd * (1.0 - D * self.Ts) * de0


@dataclass(frozen=True)
class SmcGains:
    """Gains of the sliding-mode neuro-controller (``AdalineSmc``'s C, D, eta, GB, Ts).

    Attributes
    ----------
    C : float
        Sliding line ``sigma = e_dot + C e`` [1/s].
    D : float
        Reaching law ``sigma_dot + D sigma = 0`` [1/s].
    eta : float
        Learning rate [A^2 s^4/m^2].
    GB : float
        Nominal input gain [m/(A s^2)].
    Ts : float
        Sampling time [s].
    """

    C: float
    D: float
    eta: float
    GB: float
    Ts: float


def pid_from_smc(C: float, D: float, eta: float, GB: float, Ts: float) -> PidGains:
    """The PID that the law's bias path is (module docstring): ``Kd = K``, ``Kp = K (C + D)``, ``Ki = K C D``.

    Parameters
    ----------
    C, D : float
        Sliding line and reaching law [1/s], > 0.
    eta : float
        Learning rate [A^2 s^4/m^2], > 0.
    GB : float
        Nominal input gain [m/(A s^2)], > 0.
    Ts : float
        Sampling time [s], > 0; ``K = eta GB / Ts`` [A s/m].

    Returns
    -------
    PidGains
    """
    C, D = _finite("C", C, "1/s"), _finite("D", D, "1/s")
    eta, GB, Ts = _finite("eta", eta, "A2.s4/m2"), _finite("GB", GB, "m/(A.s2)"), _finite("Ts", Ts, "s")
    K = eta * GB / Ts
    return PidGains(Kp=K * (C + D), Ki=K * C * D, Kd=K, Ts=Ts)


def smc_from_pid(Kp: float, Ki: float, Kd: float, GB: float, Ts: float, *, C_is: str = "smaller") -> SmcGains:
    """The law whose bias path is this PID: ``C``, ``D`` the roots of ``z^2 - (Kp/Kd) z + Ki/Kd``, ``eta = Kd Ts / GB``.

    Parameters
    ----------
    Kp : float
        [A/m], > 0.
    Ki : float
        [A/(m s)], > 0.
    Kd : float
        [A s/m], > 0.
    GB : float
        Nominal input gain [m/(A s^2)] of the plant, > 0: eta and GB enter the bias path
        only as ``eta GB``.
    Ts : float
        Sampling time [s], > 0.
    C_is : {"smaller", "larger"}
        Which root is the sliding line C (the paper: C = 10 < D = 200 1/s, the default).
        The bias path is symmetric in C and D; the e-weights' updates are not.

    Returns
    -------
    SmcGains

    Raises
    ------
    ValueError
        For a bad argument (named), or if ``Kp^2 < 4 Ki Kd``: complex zeros, no real C, D.
    """
    Kp, Ki, Kd = _finite("Kp", Kp, "A/m"), _finite("Ki", Ki, "A/(m.s)"), _finite("Kd", Kd, "A.s/m")
    GB, Ts = _finite("GB", GB, "m/(A.s2)"), _finite("Ts", Ts, "s")
    if C_is not in ("smaller", "larger"):
        raise ValueError(f"C_is = {C_is!r}: must be 'smaller' or 'larger'")
    p, q = Kp / Kd, Ki / Kd                       # C + D [1/s], C D [1/s2]
    disc = p * p - 4.0 * q
    if disc < 0.0:
        raise ValueError(f"Kp = {Kp!r}, Ki = {Ki!r}, Kd = {Kd!r}: Kp^2 < 4 Ki Kd, the PID's zeros are complex "
                         "and no real C, D give it (the bias path has its zeros at -C and -D)")
    big = 0.5 * (p + math.sqrt(disc))             # the larger root, without cancellation
    small = q / big
    C, D = (small, big) if C_is == "smaller" else (big, small)
    return SmcGains(C=C, D=D, eta=Kd * Ts / GB, GB=GB, Ts=Ts)


@dataclass(frozen=True)
class GbEstimate:
    """What :func:`estimate_gb` measured.

    Attributes
    ----------
    GB : float
        Input gain [output unit per s^2 per input unit], e.g. m/(A s^2).
    amplitudes : tuple of float
        The two held inputs U, U/2 [input unit].
    accelerations : tuple of float
        The fitted accelerations at t = 0 of the two runs [output unit/s^2].
    window : tuple of float
        The fitted time window [s].
    unit : str
        GB's unit from the model description, ``"m/(A.s2)"``; where the FMU declares no unit for the
        output or the input, which: ``"(the FMU declares no units for y and u)"``.
    """

    GB: float
    amplitudes: tuple[float, float]
    accelerations: tuple[float, float]
    window: tuple[float, float]
    unit: str = "?"


def _open_loop(fmu: Path, input: str, output: str, value: float, duration: float, step: float,
               parameters: Mapping[str, Any]):
    """Time [s] and ``output`` of one run of the plant alone with ``input`` held at ``value``."""
    import numpy as np

    from cosim.master.loop import Master

    params = {f"Plant.{k}": v for k, v in parameters.items()}
    params[f"Plant.{input}"] = value
    result = Master({"Plant": fmu}, (), parameters=params, step=step, record=[f"Plant.{output}"]).run(duration)
    return np.asarray(result.time), np.asarray(result[f"Plant.{output}"])


def estimate_gb(fmu: str | Path, input: str, output: str, *, amplitude: float = 1.0, duration: float = 0.05,
                skip: float | None = None, step: float = 1e-4,
                parameters: Mapping[str, Any] | None = None) -> GbEstimate:
    """Input gain GB of a plant FMU (``y'' = GB u + ...``) from two open-loop steps (module docstring).

    Parameters
    ----------
    fmu : str or path
        The plant's ``.fmu`` file, or the name of a project FMU (built when missing).
    input : str
        Its input variable (held at ``amplitude``, then at ``amplitude / 2``).
    output : str
        Its position output (Real).
    amplitude : float
        U [input unit], non-zero; large enough that the plant moves at U/2.
    duration : float
        Length of each run [s], at least 20 steps.
    skip : float, optional
        Start of the fitted window [s] (default ``duration / 10``).
    step : float
        Communication step [s].
    parameters : mapping, optional
        Plant parameters ``{name: value}`` (plain names).

    Returns
    -------
    GbEstimate

    Raises
    ------
    ValueError
        For a bad argument, a name that is not an input or output of the FMU, or a plant
        that did not accelerate with its input (stuck, or the wrong output).
    """
    import numpy as np
    from fmpy import read_model_description

    from cosim.fmus.build import ensure_built
    from cosim.fmus.sources import FMU_SOURCES

    U = _finite("amplitude", amplitude, "input unit", positive=False)
    if U == 0.0:
        raise ValueError("amplitude = 0: the plant must be driven (a non-zero input U)")
    duration, step = _finite("duration", duration, "s"), _finite("step", step, "s")
    if duration < 20 * step:
        raise ValueError(f"duration = {duration!r} s is out of range: must be at least 20 steps of {step!r} s")
    skip = duration / 10 if skip is None else _finite("skip", skip, "s", allow_zero=True)
    if not skip <= duration - 10 * step:
        raise ValueError(f"skip = {skip!r} s is out of range: must leave at least 10 steps before "
                         f"duration = {duration!r} s")
    path = Path(fmu)
    if not path.is_file():
        if str(fmu) in FMU_SOURCES:
            path = Path(ensure_built([str(fmu)])[str(fmu)])
        else:
            raise ValueError(f"{str(fmu)!r} is neither an FMU file nor a project FMU ({', '.join(FMU_SOURCES)})")
    try:
        md = read_model_description(str(path))
    except Exception as exc:                      # not a zip, no modelDescription.xml, bad XML
        raise ValueError(f"{str(path)!r} is not an FMU: {exc}") from None
    kinds = {v.name: (v.causality, v.type) for v in md.modelVariables}
    units = {v.name: getattr(v, "unit", None) or getattr(getattr(v, "declaredType", None), "unit", None)
             for v in md.modelVariables}
    for name, kind in ((input, "input"), (output, "output")):
        if kinds.get(name, (None, None))[0] != kind or kinds[name][1] != "Real":
            valid = sorted(n for n, (c, t) in kinds.items() if c == kind and t == "Real")
            raise ValueError(f"{md.modelName} has no Real {kind} {name!r}: its Real {kind}s are {', '.join(valid)}")
    amplitudes = (U, U / 2)
    accelerations = []
    for value in amplitudes:
        t, y = _open_loop(path, input, output, value, duration, step, parameters or {})
        window = t >= skip - 1e-12 * duration
        a = 2.0 * np.polyfit(t[window], y[window], 3)[1]
        if not (np.isfinite(a) and a * value > 0):
            raise ValueError(f"{md.modelName}.{output} did not accelerate with {input} = {value!r} "
                             f"(fitted acceleration {a:.4g}): the plant is stuck or the output is not its position; "
                             "try a larger amplitude")
        accelerations.append(float(a))
    GB = (accelerations[0] - accelerations[1]) / (amplitudes[0] - amplitudes[1])
    if not GB > 0:
        raise ValueError(f"GB = {GB:.4g}: the acceleration did not grow with the input ({accelerations[0]:.4g} at "
                         f"{amplitudes[0]!r}, {accelerations[1]:.4g} at {amplitudes[1]!r}); try a larger amplitude "
                         "or a shorter duration")
    missing = [name for name in (output, input) if not units[name]]
    unit = (f"{units[output]}/({units[input]}.s2)" if not missing else
            f"(the FMU declares no unit for {missing[0]})" if len(missing) == 1 else
            f"(the FMU declares no units for {output} and {input})")
    return GbEstimate(GB=float(GB), amplitudes=amplitudes, accelerations=tuple(accelerations),
                      window=(float(skip), float(duration)), unit=unit)


def baseline_gains(fmu: str, nominal: Mapping[str, float]) -> dict[str, float]:
    """Parameters of the baseline controller ``fmu`` for the plant described by ``nominal``.

    - ``Pid``: all three poles of ``y'' = GB u`` at ``-omega``, omega = 250 rad/s
      (:func:`controller_fmu.baselines.triple_pole_pid`): ``Kp``, ``Ki``, ``Kd``, ``Tt`` from
      ``GB`` [m/(A s^2)]; ``C`` [1/s] of the reported sigma from the law's C.
    - ``PidMimo``: SIMC PI per channel (:func:`controller_fmu.baselines.simc_pi`) on
      ``g e^(-theta s)/(tau s + 1)`` with g = ``GB_x`` [m/V], ``GB_F`` [N/V], the amplifier lag
      tau = 0.159 ms, theta = Ts/2 and tau_c = 1/(1500 rad/s): ``Kp_x``, ``Ki_x``, ``Tt_x``,
      ``Kp_F``, ``Ki_F``, ``Tt_F``.
    - ``BoundaryLayerSmc``, ``BoundaryLayerSmcMimo``: nothing; they take ``GB`` (``GB_x``,
      ``GB_F``, couplings) as shared parameters, and their switching gains are disturbance
      bounds in the plant's acceleration (rate) units, which GB does not give.

    Parameters
    ----------
    fmu : str
        The baseline's FMU name.
    nominal : mapping
        ``GB`` and ``C`` (SISO), ``GB_x``, ``GB_F`` and ``Ts`` (MIMO), as the experiment's law has them.

    Returns
    -------
    dict
        Parameter name -> value, for :func:`cosim.studies.swaps.with_controller`.
    """
    from controller_fmu.baselines import simc_pi, triple_pole_pid

    if fmu == "Pid":
        from controller_fmu.pid_fmu import OMEGA

        GB, C = _finite("GB", nominal["GB"], "m/(A.s2)"), _finite("C", nominal["C"], "1/s")
        return {**triple_pole_pid(GB, OMEGA), "C": C}
    if fmu == "PidMimo":
        from controller_fmu.pid_mimo_fmu import LAMBDA, TAU_A

        Ts = _finite("Ts", nominal["Ts"], "s")
        out = {}
        for ch, name, unit in (("x", "GB_x", "m/V"), ("F", "GB_F", "N/V")):
            g = simc_pi(_finite(name, nominal[name], unit), TAU_A, Ts / 2, 1.0 / LAMBDA)
            out.update({f"Kp_{ch}": g["Kp"], f"Ki_{ch}": g["Ki"], f"Tt_{ch}": g["Tt"]})
        return out
    return {}
