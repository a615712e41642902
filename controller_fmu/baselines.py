"""Baseline control laws to compare the sliding-mode neuro-controller with, plain Python.

The FMU classes ``Pid``, ``PidMimo``, ``BoundaryLayerSmc`` and ``BoundaryLayerSmcMimo``
are thin shells over these laws. Every law samples at ``Ts`` and, like
:class:`controller_fmu.smc.SlidingModeNeuroController`, computes u(k) from the
errors at sample k (no added delay).

- :class:`PidLaw`: ``u = Kp e + Kd e_dot + I``, ``I(k) = I(k-1) + Ts Ki e(k)
  + (Ts/Tt) (u(k) - v(k))`` with ``v`` the unlimited and ``u`` the limited output
  (back-calculation anti-windup, Åström & Hägglund; ``Tt = 0`` turns it off).
  With ``Kd = 0`` it is the PI of one MIMO channel.
- :class:`BoundaryLayerSmcLaw`: the classic boundary-layer sliding-mode controller
  of a second-order loop (Slotine & Li, *Applied Nonlinear Control*, 1991, 7.2),
  ``sigma = e_dot + C e``, ``u = GB^-1 (y_ref'' + C e_dot + k sat(sigma/phi))``,
  ``y_ref''`` the backward difference of the analytic ``dy_ref``.
- :class:`RateSmcLaw`: the same design for a quasi-static MIMO plant ``y = GB V + d``
  (the piezo stacks at 10 kHz): the sliding function is the error itself,
  ``sigma = e``, and the switching law acts on the rate of the command,
  ``V_dot = GB^-1 (r_dot + k sat(sigma/phi))``; V is integrated and clamped to its
  limits (that clamp is the anti-windup).

``sat(x) = x`` for ``|x| <= 1``, else ``sign(x)``.
"""

from __future__ import annotations

import math
from math import isfinite
from typing import Sequence

from controller_fmu.smc import VelocityEstimator

__all__ = ["PidLaw", "BoundaryLayerSmcLaw", "RateSmcLaw", "sat", "triple_pole_pid", "simc_pi"]


def sat(x: float) -> float:
    """The unit saturation: x on [-1, 1], else its sign."""
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)


def _positive(name, value, unit, allow_zero=False):
    ok = isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        rel = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} = {value!r} {unit} is out of range: must be finite and {rel}")


def triple_pole_pid(GB: float, omega: float) -> dict[str, float]:
    """PID gains placing all three closed-loop poles of ``y'' = GB u`` at ``-omega``.

    ``s^3 + GB Kd s^2 + GB Kp s + GB Ki = (s + omega)^3``, so ``Kd = 3 omega / GB``,
    ``Kp = 3 omega^2 / GB``, ``Ki = omega^3 / GB``; tracking time of the
    anti-windup ``Tt = sqrt(Ti Td) = sqrt(3) / omega`` (Ti = Kp/Ki, Td = Kd/Kp).

    Parameters
    ----------
    GB : float
        Nominal input gain [m/(A s^2)].
    omega : float
        Pole [rad/s].

    Returns
    -------
    dict
        ``Kp`` [A/m], ``Ki`` [A/(m s)], ``Kd`` [A s/m], ``Tt`` [s].
    """
    return {"Kp": 3 * omega ** 2 / GB, "Ki": omega ** 3 / GB, "Kd": 3 * omega / GB, "Tt": math.sqrt(3.0) / omega}


def simc_pi(g: float, tau: float, theta: float, tau_c: float) -> dict[str, float]:
    """SIMC PI (Skogestad 2003) of a first-order plant ``g e^(-theta s) / (tau s + 1)``.

    ``Kp = tau / (g (tau_c + theta))``, ``Ti = min(tau, 4 (tau_c + theta))``,
    ``Ki = Kp / Ti``; anti-windup tracking time ``Tt = Ti``.

    Parameters
    ----------
    g : float
        Static gain [output unit per V].
    tau, theta, tau_c : float
        Lag, dead time and desired closed-loop time constant [s].

    Returns
    -------
    dict
        ``Kp`` [V per output unit], ``Ki`` [V per output unit and s], ``Tt`` [s].
    """
    Kp = tau / (g * (tau_c + theta))
    Ti = min(tau, 4.0 * (tau_c + theta))
    return {"Kp": Kp, "Ki": Kp / Ti, "Tt": Ti}


class PidLaw:
    """Discrete PID with output limits and back-calculation anti-windup.

    Parameters
    ----------
    Kp, Ki, Kd : float
        Gains [u/e], [u/(e s)], [u s/e]; Kp, Ki, Kd >= 0.
    Ts : float
        Sampling time [s].
    u_min, u_max : float
        Output limits [unit of u].
    Tt : float
        Tracking time of the anti-windup [s]; 0 = none (the integral runs free).
    """

    def __init__(self, Kp, Ki, Kd, Ts, *, u_min=-math.inf, u_max=math.inf, Tt=0.0):
        self.Kp, self.Ki, self.Kd = float(Kp), float(Ki), float(Kd)
        self.Ts, self.Tt = float(Ts), float(Tt)
        self.u_min, self.u_max = float(u_min), float(u_max)
        for name, unit in (("Kp", ""), ("Ki", ""), ("Kd", "")):
            _positive(name, getattr(self, name), unit, allow_zero=True)
        _positive("Ts", self.Ts, "s")
        _positive("Tt", self.Tt, "s", allow_zero=True)
        if not self.u_min < self.u_max:
            raise ValueError(f"u_min = {self.u_min!r} must be < u_max = {self.u_max!r}")
        self.reset()

    def reset(self) -> None:
        """Integral to zero."""
        self.integral = 0.0
        self.u = 0.0
        self.v = 0.0

    def step(self, e: float, de: float) -> float:
        """One sample: error e(k) and its rate de(k) in, limited u(k) out."""
        i_pre = self.integral + self.Ts * self.Ki * e
        v = self.Kp * e + self.Kd * de + i_pre
        u = min(max(v, self.u_min), self.u_max)
        if self.Tt > 0.0:
            i_pre += (self.Ts / self.Tt) * (u - v)
        self.integral, self.u, self.v = i_pre, u, v
        return u

    def get_state(self) -> list[float]:
        return [self.integral, self.u, self.v]

    def set_state(self, state: Sequence[float]) -> None:
        self.integral, self.u, self.v = (float(x) for x in state)


class BoundaryLayerSmcLaw:
    """Boundary-layer SMC of ``y'' = GB u + d``: ``u = (y_ref'' + C e_dot + k sat(sigma/phi)) / GB``.

    Inside the layer (``|sigma| <= phi``) this is ``u = (y_ref'' + (C + lam) e_dot
    + C lam e) / GB`` with ``lam = k/phi``: acceleration feed-forward plus a PD,
    both nominal closed-loop poles at ``-C`` and ``-lam``. No integral action: a
    constant disturbance d leaves ``sigma = -d/lam``, ``e = -d/(C lam)`` (units of
    ``y''``).

    Parameters
    ----------
    C : float
        Sliding line ``sigma = e_dot + C e`` [1/s].
    k : float
        Switching gain [m/s^2] (units of y''), at least the disturbance bound.
    phi : float
        Boundary-layer thickness [m/s] (units of sigma).
    GB : float
        Nominal input gain [m/(A s^2)].
    Ts : float
        Sampling time [s]; ``y_ref''`` is the backward difference of ``dy_ref``.
    u_min, u_max : float
        Output limits [A].
    """

    def __init__(self, C, k, phi, GB, Ts, *, u_min=-math.inf, u_max=math.inf):
        self.C, self.k, self.phi, self.GB, self.Ts = (float(x) for x in (C, k, phi, GB, Ts))
        _positive("C", self.C, "1/s")
        _positive("k", self.k, "m/s2", allow_zero=True)
        _positive("phi", self.phi, "m/s")
        _positive("GB", self.GB, "m/(A.s2)")
        _positive("Ts", self.Ts, "s")
        self.u_min, self.u_max = float(u_min), float(u_max)
        if not self.u_min < self.u_max:
            raise ValueError(f"u_min = {self.u_min!r} must be < u_max = {self.u_max!r}")
        self.ref_rate = VelocityEstimator(self.Ts)
        self.reset()

    def reset(self) -> None:
        self.ref_rate.reset()
        self.sigma = 0.0
        self.ddy_ref = 0.0
        self.u = 0.0

    def step(self, e: float, de: float, dy_ref: float) -> float:
        """One sample from ``e(k)``, ``e_dot(k)`` and the reference rate ``dy_ref(k)``; returns u(k)."""
        ddy_ref = self.ref_rate.step(dy_ref)
        sigma = de + self.C * e
        v = (ddy_ref + self.C * de + self.k * sat(sigma / self.phi)) / self.GB
        self.u = min(max(v, self.u_min), self.u_max)
        self.sigma, self.ddy_ref = sigma, ddy_ref
        return self.u

    def get_state(self) -> list[float]:
        return [self.sigma, self.ddy_ref, self.u] + self.ref_rate.get_state()

    def set_state(self, state: Sequence[float]) -> None:
        self.sigma, self.ddy_ref, self.u = (float(x) for x in state[:3])
        self.ref_rate.set_state(state[3:])


class RateSmcLaw:
    """Boundary-layer SMC on the command rate of a quasi-static plant ``y = GB V + d`` (m channels).

    ``sigma = e = r - y``; ``V_dot = GB^-1 (r_dot + k sat(sigma/phi))`` per channel,
    ``V(k) = clip(V(k-1) + Ts V_dot(k), V_min, V_max)``. Inside the layer it is an
    integral controller with reference-rate feed-forward: the nominal loop is
    ``e_dot = -(k/phi) e``, a first-order pole at ``-k/phi``. The clamp of the
    integrated V is the anti-windup.

    Parameters
    ----------
    GB : m x m
        Nominal static gains [output unit per V] (rows: outputs, columns: commands).
    k : m entries
        Switching gains [output unit per s], at least the bound on ``|d_dot|``.
    phi : m entries
        Boundary layers [output unit].
    Ts : float
        Sampling time [s].
    V_min, V_max : float
        Command limits [V].
    """

    def __init__(self, GB, k, phi, Ts, *, V_min=-math.inf, V_max=math.inf):
        self.GB = [[float(x) for x in row] for row in GB]
        m = len(self.GB)
        if m not in (1, 2) or any(len(r) != m for r in self.GB):
            raise ValueError("GB must be 1 x 1 or 2 x 2")
        self.m = m
        det = self.GB[0][0] if m == 1 else self.GB[0][0] * self.GB[1][1] - self.GB[0][1] * self.GB[1][0]
        if not (isfinite(det) and det != 0.0):
            raise ValueError(f"GB = {self.GB!r} is singular: the nominal plant must be invertible")
        self.GBinv = [[1.0 / det]] if m == 1 else [[self.GB[1][1] / det, -self.GB[0][1] / det],
                                                  [-self.GB[1][0] / det, self.GB[0][0] / det]]
        self.k = [float(x) for x in k]
        self.phi = [float(x) for x in phi]
        if len(self.k) != m or len(self.phi) != m:
            raise ValueError(f"k and phi need {m} entries")
        for i in range(m):
            _positive(f"k[{i}]", self.k[i], "", allow_zero=True)
            _positive(f"phi[{i}]", self.phi[i], "")
        self.Ts = float(Ts)
        _positive("Ts", self.Ts, "s")
        self.V_min, self.V_max = float(V_min), float(V_max)
        if not self.V_min < self.V_max:
            raise ValueError(f"V_min = {self.V_min!r} V must be < V_max = {self.V_max!r} V")
        self.reset()

    def reset(self) -> None:
        self.V = [min(max(0.0, self.V_min), self.V_max)] * self.m
        self.sigma = [0.0] * self.m

    def step(self, e: Sequence[float], r_dot: Sequence[float]) -> list[float]:
        """One sample from the errors ``e(k)`` and reference rates ``r_dot(k)``; returns V(k)."""
        m = self.m
        a = [r_dot[i] + self.k[i] * sat(e[i] / self.phi[i]) for i in range(m)]
        V = []
        for i in range(m):
            rate = sum(self.GBinv[i][j] * a[j] for j in range(m))
            V.append(min(max(self.V[i] + self.Ts * rate, self.V_min), self.V_max))
        self.V, self.sigma = V, list(e)
        return V

    def get_state(self) -> list[float]:
        return list(self.V) + list(self.sigma)

    def set_state(self, state: Sequence[float]) -> None:
        m = self.m
        self.V = [float(x) for x in state[:m]]
        self.sigma = [float(x) for x in state[m:2 * m]]
