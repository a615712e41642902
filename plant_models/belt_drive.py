"""Toothed-belt linear drive (Festo DGEL-25 axis, MTR-AC-70 servo): the SISO plant.

Plain Python, no FMI; :mod:`plant_models.belt_drive_fmu` is its FMU shell.
States: motor angle theta [rad], motor speed omega [rad/s], carriage position
x [m], carriage speed v [m/s], motor current i [A]. Input: current command u [A].
The controlled output is the motor position in belt units, y = r theta [m], read
by an incremental encoder of ``encoder_cpr`` counts per revolution.

Equations (shared/design/plants.md, section 1)::

    delta = r theta - x,   L_A = max(xa0 + x, L_min),  L_B = max(2 L_ax - xa0 - x, L_min)
    k_b = c_spec (1/L_A + 1/L_B),  c_b = 2 zeta_b sqrt(k_b m_red),  m_red = 1/(1/M_L + r^2/J_M)
    F_b = k_b delta + c_b (r omega - v)
    J_M domega/dt = Kt i - r F_b - (T_c tanh(omega/w_s) + b_m omega)
    M_L dv/dt     = F_b - (F_st(v) tanh(v/v_eps) + b_v v),  F_st = F_c + (F_s - F_c) exp(-(v/v_st)^2)
    di/dt         = (clip(u, +-i_max) - i) / tau_i
    J_M = J_m + J_1,  M_L = m_carr + J_2/r^2 + m_belt + m_load

Friction is the regularised (tanh) Coulomb/Stribeck law: below breakaway the
carriage creeps at about ``v_eps atanh(F/F_s)`` instead of sticking.
Integration: classic RK4 with ``substeps`` steps per communication step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from math import exp, sqrt, tanh

__all__ = ["BeltDriveParameters", "BeltDrive"]

L_MIN = 0.02  # m, shortest span the stiffness law accepts


@dataclass
class BeltDriveParameters:
    """Belt-drive parameters, SI units (defaults: plants.md section 1)."""

    Kt: float = 0.60            #: N.m/A, motor torque constant
    J_m: float = 0.8e-4         #: kg.m2, rotor inertia
    J_1: float = 0.2e-4         #: kg.m2, drive pulley + coupling
    i_max: float = 6.6          #: A, peak current of the drive
    tau_i: float = 0.25e-3      #: s, closed current-loop time constant
    T_c: float = 0.02           #: N.m, motor bearing Coulomb friction
    b_m: float = 2e-5           #: N.m.s/rad, motor viscous friction
    w_s: float = 0.05           #: rad/s, tanh smoothing speed of the motor friction
    r: float = 0.0105           #: m, drive pulley radius
    m_carr: float = 0.6         #: kg, slide + clamp
    J_2: float = 1e-5           #: kg.m2, idle pulley
    m_belt: float = 0.0459 * 3.4  #: kg, belt (0.0459 kg/m x 3.4 m)
    m_load: float = 2.0         #: kg, payload (unknown to the controller)
    c_spec: float = 1.5e5       #: N, specific belt stiffness (k = c_spec / length)
    zeta_b: float = 0.05        #: 1, belt damping ratio
    L_ax: float = 1.70          #: m, pulley centre distance
    xa0: float = 0.20           #: m, initial length of span A
    stroke: float = 1.5         #: m, usable carriage travel, centred between the pulleys
    F_c: float = 8.0            #: N, carriage Coulomb friction
    F_s: float = 12.0           #: N, carriage breakaway (static) friction
    v_st: float = 0.01          #: m/s, Stribeck speed
    b_v: float = 15.0           #: N.s/m, carriage viscous friction
    v_eps: float = 1e-3         #: m/s, tanh smoothing speed of the carriage friction
    encoder_cpr: int = 16384    #: counts per motor revolution (4096 lines x 4)
    quantize: bool = True       #: y is quantised to whole encoder counts
    substeps: int = 2           #: RK4 steps per communication step

    def validate(self) -> None:
        """Raise ValueError naming the first parameter out of its accepted range."""
        positive = ("Kt", "J_m", "i_max", "tau_i", "w_s", "r", "m_carr", "c_spec", "L_ax",
                    "v_st", "v_eps")
        non_negative = ("J_1", "T_c", "b_m", "J_2", "m_belt", "m_load", "zeta_b", "F_c", "F_s", "b_v")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"{f.name} = {value!r} is not finite")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} = {getattr(self, name)!r} is out of range: must be > 0")
        for name in non_negative:
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} = {getattr(self, name)!r} is out of range: must be >= 0")
        if not 0 < self.stroke <= self.L_ax:
            raise ValueError(f"stroke = {self.stroke!r} m is out of range: must be > 0 and <= L_ax = {self.L_ax!r} m")
        lo, hi = self.span_range()
        if not lo <= self.xa0 <= hi:
            raise ValueError(f"xa0 = {self.xa0!r} m is out of range: the carriage must start within its "
                             f"stroke, xa0 in [{lo:g}, {hi:g}] m")
        if int(self.encoder_cpr) != self.encoder_cpr or self.encoder_cpr < 1:
            raise ValueError(f"encoder_cpr = {self.encoder_cpr!r} is out of range: must be an integer >= 1")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"substeps = {self.substeps!r} is out of range: must be an integer >= 1")

    def span_range(self) -> tuple[float, float]:
        """Allowed length of span A, (L_ax - stroke)/2 to (L_ax + stroke)/2 [m]."""
        return 0.5 * (self.L_ax - self.stroke), 0.5 * (self.L_ax + self.stroke)

    @property
    def J_M(self) -> float:
        """Motor-side inertia J_m + J_1 [kg.m2]."""
        return self.J_m + self.J_1

    @property
    def M_L(self) -> float:
        """Load-side mass m_carr + J_2/r^2 + m_belt + m_load [kg]."""
        return self.m_carr + self.J_2 / self.r ** 2 + self.m_belt + self.m_load

    def resonance_hz(self, x: float = 0.0) -> float:
        """Belt resonance sqrt(k_b (1/M_L + r^2/J_M)) / 2 pi at carriage position x [Hz]."""
        L_A = max(self.xa0 + x, L_MIN)
        L_B = max(2 * self.L_ax - self.xa0 - x, L_MIN)
        k_b = self.c_spec * (1 / L_A + 1 / L_B)
        return sqrt(k_b * (1 / self.M_L + self.r ** 2 / self.J_M)) / (2 * math.pi)


class BeltDrive:
    """The belt-drive model: state, RK4 integration and the encoder reading.

    Parameters
    ----------
    params : BeltDriveParameters
        Validated on construction.
    """

    def __init__(self, params: BeltDriveParameters | None = None):
        self.params = p = params or BeltDriveParameters()
        p.validate()
        self.substeps = int(p.substeps)
        self.count = 2 * math.pi * p.r / p.encoder_cpr   # m of y per encoder count
        self.reset()

    def reset(self) -> None:
        """At rest, no current, belt unstretched."""
        self.theta = self.omega = self.x = self.v = self.i = 0.0

    # --- outputs -------------------------------------------------------------------
    @property
    def y_true(self) -> float:
        """Motor position in belt units r theta [m]."""
        return self.params.r * self.theta

    @property
    def y(self) -> float:
        """Encoder reading of r theta [m] (whole counts, towards minus infinity)."""
        y = self.params.r * self.theta
        if self.params.quantize:
            return math.floor(y / self.count) * self.count
        return y

    def stroke_violation(self) -> str | None:
        """A message if the carriage has left its stroke, else None."""
        p = self.params
        lo, hi = p.span_range()
        span = p.xa0 + self.x
        if lo <= span <= hi:
            return None
        return (f"carriage at x = {self.x:.4g} m has left its stroke: x must stay in "
                f"[{lo - p.xa0:.4g}, {hi - p.xa0:.4g}] m (stroke {p.stroke:g} m)")

    def belt_force(self) -> float:
        """Belt force F_b on the carriage [N]."""
        return self._belt(self.theta, self.omega, self.x, self.v)

    def _belt(self, th, w, x, v):
        p = self.params
        L_A = max(p.xa0 + x, L_MIN)
        L_B = max(2 * p.L_ax - p.xa0 - x, L_MIN)
        k_b = p.c_spec * (1 / L_A + 1 / L_B)
        m_red = 1.0 / (1.0 / p.M_L + p.r * p.r / p.J_M)
        c_b = 2 * p.zeta_b * sqrt(k_b * m_red)
        return k_b * (p.r * th - x) + c_b * (p.r * w - v)

    # --- integration ---------------------------------------------------------------
    def step(self, u: float, h: float) -> None:
        """Advance the state by h [s] with the current command u [A] held."""
        p = self.params
        r, Kt = p.r, p.Kt
        inv_JM, inv_ML = 1.0 / p.J_M, 1.0 / p.M_L
        m_red = 1.0 / (inv_ML + r * r * inv_JM)
        c_spec, L_lo, L_hi = p.c_spec, p.xa0, 2 * p.L_ax - p.xa0
        cb_fac = 2 * p.zeta_b * sqrt(m_red)
        T_c, inv_ws, b_m = p.T_c, 1.0 / p.w_s, p.b_m
        F_c, dF, inv_vst, inv_veps, b_v = p.F_c, p.F_s - p.F_c, 1.0 / p.v_st, 1.0 / p.v_eps, p.b_v
        i_cmd = min(max(u, -p.i_max), p.i_max)
        inv_tau = 1.0 / p.tau_i

        def deriv(th, w, x, v, i):
            L_A = L_lo + x
            L_B = L_hi - x
            if L_A < L_MIN:
                L_A = L_MIN
            if L_B < L_MIN:
                L_B = L_MIN
            k_b = c_spec * (1.0 / L_A + 1.0 / L_B)
            F_b = k_b * (r * th - x) + cb_fac * sqrt(k_b) * (r * w - v)
            dw = (Kt * i - r * F_b - (T_c * tanh(w * inv_ws) + b_m * w)) * inv_JM
            vs = v * inv_vst
            dv = (F_b - ((F_c + dF * exp(-vs * vs)) * tanh(v * inv_veps) + b_v * v)) * inv_ML
            return w, dw, v, dv, (i_cmd - i) * inv_tau

        dt = h / self.substeps
        half = 0.5 * dt
        th, w, x, v, i = self.theta, self.omega, self.x, self.v, self.i
        for _ in range(self.substeps):
            k1 = deriv(th, w, x, v, i)
            k2 = deriv(th + half * k1[0], w + half * k1[1], x + half * k1[2], v + half * k1[3], i + half * k1[4])
            k3 = deriv(th + half * k2[0], w + half * k2[1], x + half * k2[2], v + half * k2[3], i + half * k2[4])
            k4 = deriv(th + dt * k3[0], w + dt * k3[1], x + dt * k3[2], v + dt * k3[3], i + dt * k3[4])
            s = dt / 6.0
            th += s * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            w += s * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            x += s * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
            v += s * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
            i += s * (k1[4] + 2 * k2[4] + 2 * k3[4] + k4[4])
        self.theta, self.omega, self.x, self.v, self.i = th, w, x, v, i

    def get_state(self) -> list[float]:
        """[theta, omega, x, v, i]."""
        return [self.theta, self.omega, self.x, self.v, self.i]

    def set_state(self, state) -> None:
        self.theta, self.omega, self.x, self.v, self.i = (float(s) for s in state)
