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
Integration: the current loop exactly, the mechanics by classic RK4 with
``substeps`` steps per communication step.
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
    substeps: int = 1           #: RK4 steps per communication step (mechanics)

    @property
    def count(self) -> float:
        """Position y per encoder count [m]: 2 pi r / encoder_cpr."""
        return 2 * math.pi * self.r / self.encoder_cpr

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
        Validated and read on construction (later changes to it have no effect).
    """

    def __init__(self, params: BeltDriveParameters | None = None):
        self.params = p = params or BeltDriveParameters()
        p.validate()
        self.substeps = int(p.substeps)
        self.count = p.count                              # m of y per encoder count
        self._prepare()
        self.reset()

    def reset(self) -> None:
        """At rest, no current, belt unstretched."""
        self.theta = self.omega = self.x = self.v = self.i = 0.0
        self._end = None

    # --- outputs -------------------------------------------------------------------
    @property
    def y_true(self) -> float:
        """Motor position in belt units r theta [m]."""
        return self._r * self.theta

    @property
    def y(self) -> float:
        """Encoder reading of r theta [m] (whole counts, towards minus infinity)."""
        y = self._r * self.theta
        if self._quantize:
            return math.floor(y / self.count) * self.count
        return y

    def stroke_violation(self) -> str | None:
        """A message if the carriage has left its stroke, else None."""
        xa0, lo, hi = self._span
        span = xa0 + self.x
        if lo <= span <= hi:
            return None
        return (f"carriage at x = {self.x:.4g} m has left its stroke: x must stay in "
                f"[{lo - xa0:.4g}, {hi - xa0:.4g}] m (stroke {self.params.stroke:g} m)")

    def belt_force(self) -> float:
        """Belt force F_b on the carriage [N]."""
        end = self._end                                   # (theta, omega, x, v, F_b) after the last step
        if end is not None and end[0] is self.theta and end[1] is self.omega and end[2] is self.x \
                and end[3] is self.v:
            return end[4]
        r, c_spec, L_lo, L_hi, cb_fac = self._belt_constants
        x = self.x
        L_A = max(L_lo + x, L_MIN)
        L_B = max(L_hi - x, L_MIN)
        k_b = c_spec * (1.0 / L_A + 1.0 / L_B)
        return k_b * (r * self.theta - x) + cb_fac * sqrt(k_b) * (r * self.omega - self.v)

    def outputs(self) -> tuple[float, float, float, float, float, float, float, float]:
        """``(y, y_true, x, v, omega, r omega, i, F_b)`` of the current state, in one call [SI]."""
        r, count = self._r, self.count
        th, w, x, v = self.theta, self.omega, self.x, self.v
        y_true = r * th
        y = math.floor(y_true / count) * count if self._quantize else y_true
        end = self._end                                   # belt_force(), its reuse of the end-of-step value inline
        F_b = end[4] if end is not None and end[0] is th and end[1] is w and end[2] is x and end[3] is v \
            else self.belt_force()
        return y, y_true, x, v, w, r * w, self.i, F_b

    def _prepare(self) -> None:
        """Constants of the right-hand side and of the outputs, computed once from the parameters."""
        p = self.params
        r = p.r
        inv_JM, inv_ML = 1.0 / p.J_M, 1.0 / p.M_L
        m_red = 1.0 / (inv_ML + r * r * inv_JM)
        cb_fac = 2 * p.zeta_b * sqrt(m_red)            # c_b = cb_fac sqrt(k_b)
        L_lo, L_hi = p.xa0, 2 * p.L_ax - p.xa0           # L_A = L_lo + x, L_B = L_hi - x
        self._belt_constants = (r, p.c_spec, L_lo, L_hi, cb_fac)
        self._rhs_constants = (r, p.Kt, inv_JM, inv_ML, p.c_spec, L_lo, L_hi, cb_fac, p.T_c, 1.0 / p.w_s,
                               p.b_m, p.F_c, p.F_s - p.F_c, 1.0 / p.v_st, 1.0 / p.v_eps, p.b_v)
        self._r, self._quantize, self._i_max, self._tau_i = r, bool(p.quantize), p.i_max, p.tau_i
        self._span = (p.xa0, *p.span_range())
        self._h = None

    def accel(self, th: float, w: float, x: float, v: float, i: float) -> tuple[float, float]:
        """``(domega/dt [rad/s2], dv/dt [m/s2])`` of the mechanics at a state and current i [A].

        The right-hand side that :meth:`step` integrates (it writes this out inline in each
        RK4 stage, the same operations in the same order).
        """
        (r, Kt, inv_JM, inv_ML, c_spec, L_lo, L_hi, cb_fac, T_c, inv_ws, b_m,
         F_c, dF, inv_vst, inv_veps, b_v) = self._rhs_constants
        L_A = L_lo + x
        L_B = L_hi - x
        if L_A < L_MIN:
            L_A = L_MIN
        if L_B < L_MIN:
            L_B = L_MIN
        k_b = c_spec * (1.0 / L_A + 1.0 / L_B)
        F_b = k_b * (r * th - x) + cb_fac * sqrt(k_b) * (r * w - v)
        vs = v * inv_vst
        return ((Kt * i - r * F_b - (T_c * tanh(w * inv_ws) + b_m * w)) * inv_JM,
                (F_b - ((F_c + dF * exp(-vs * vs)) * tanh(v * inv_veps) + b_v * v)) * inv_ML)

    # --- integration ---------------------------------------------------------------
    def step(self, u: float, h: float) -> None:
        """Advance the state by h [s] with the current command u [A] held.

        The current loop is linear and its input is held, so i(t) is exact:
        ``i = i_cmd + (i_0 - i_cmd) exp(-t / tau_i)``; the mechanics (theta, omega, x, v)
        are integrated by classic RK4 with ``substeps`` steps, fed the exact i(t) at the
        stage times. Each stage is :meth:`accel` written out inline (no calls, no tuples).
        """
        (r, Kt, inv_JM, inv_ML, c_spec, L_lo, L_hi, cb_fac, T_c, inv_ws, b_m,
         F_c, dF, inv_vst, inv_veps, b_v) = self._rhs_constants
        if h != self._h:                                  # decay of the current over dt/2 and dt
            n = self.substeps
            dt = h / n
            tau = self._tau_i
            self._h, self._steps = h, (n, dt, 0.5 * dt, dt / 6.0, exp(-0.5 * dt / tau), exp(-dt / tau))
        n, dt, half, sixth, d_half, d_full = self._steps
        i_max = self._i_max
        i_cmd = -i_max if u < -i_max else (i_max if u > i_max else u)

        th, w, x, v, i = self.theta, self.omega, self.x, self.v, self.i
        # the belt force at the start: the last step's end value while the state is untouched
        end = self._end
        F_b1 = end[4] if end is not None and end[0] is th and end[1] is w and end[2] is x and end[3] is v \
            else None
        for _ in range(n):
            di = i - i_cmd
            i_mid = i_cmd + di * d_half
            i_end = i_cmd + di * d_full
            # stage 1 at (th, w, x, v, i): the belt force F_b, then J_M domega/dt and M_L dv/dt
            if F_b1 is None:
                L_A = L_lo + x
                L_B = L_hi - x
                if L_A < L_MIN:
                    L_A = L_MIN
                if L_B < L_MIN:
                    L_B = L_MIN
                k_b = c_spec * (1.0 / L_A + 1.0 / L_B)
                F_b = k_b * (r * th - x) + cb_fac * sqrt(k_b) * (r * w - v)
            else:
                F_b, F_b1 = F_b1, None
            vs = v * inv_vst
            a1w = (Kt * i - r * F_b - (T_c * tanh(w * inv_ws) + b_m * w)) * inv_JM
            a1v = (F_b - ((F_c + dF * exp(-vs * vs)) * tanh(v * inv_veps) + b_v * v)) * inv_ML
            # stage 2 at the midpoint along stage 1's slopes, current i_mid
            w2, v2 = w + half * a1w, v + half * a1v
            xs = x + half * v
            L_A = L_lo + xs
            L_B = L_hi - xs
            if L_A < L_MIN:
                L_A = L_MIN
            if L_B < L_MIN:
                L_B = L_MIN
            k_b = c_spec * (1.0 / L_A + 1.0 / L_B)
            F_b = k_b * (r * (th + half * w) - xs) + cb_fac * sqrt(k_b) * (r * w2 - v2)
            vs = v2 * inv_vst
            Kt_i = Kt * i_mid
            a2w = (Kt_i - r * F_b - (T_c * tanh(w2 * inv_ws) + b_m * w2)) * inv_JM
            a2v = (F_b - ((F_c + dF * exp(-vs * vs)) * tanh(v2 * inv_veps) + b_v * v2)) * inv_ML
            # stage 3 at the midpoint along stage 2's slopes, current i_mid
            w3, v3 = w + half * a2w, v + half * a2v
            xs = x + half * v2
            L_A = L_lo + xs
            L_B = L_hi - xs
            if L_A < L_MIN:
                L_A = L_MIN
            if L_B < L_MIN:
                L_B = L_MIN
            k_b = c_spec * (1.0 / L_A + 1.0 / L_B)
            F_b = k_b * (r * (th + half * w2) - xs) + cb_fac * sqrt(k_b) * (r * w3 - v3)
            vs = v3 * inv_vst
            a3w = (Kt_i - r * F_b - (T_c * tanh(w3 * inv_ws) + b_m * w3)) * inv_JM
            a3v = (F_b - ((F_c + dF * exp(-vs * vs)) * tanh(v3 * inv_veps) + b_v * v3)) * inv_ML
            # stage 4 at the end along stage 3's slopes, current i_end
            w4, v4 = w + dt * a3w, v + dt * a3v
            xs = x + dt * v3
            L_A = L_lo + xs
            L_B = L_hi - xs
            if L_A < L_MIN:
                L_A = L_MIN
            if L_B < L_MIN:
                L_B = L_MIN
            k_b = c_spec * (1.0 / L_A + 1.0 / L_B)
            F_b = k_b * (r * (th + dt * w3) - xs) + cb_fac * sqrt(k_b) * (r * w4 - v4)
            vs = v4 * inv_vst
            a4w = (Kt * i_end - r * F_b - (T_c * tanh(w4 * inv_ws) + b_m * w4)) * inv_JM
            a4v = (F_b - ((F_c + dF * exp(-vs * vs)) * tanh(v4 * inv_veps) + b_v * v4)) * inv_ML
            # the RK4 combination
            th += sixth * (w + 2.0 * (w2 + w3) + w4)
            x += sixth * (v + 2.0 * (v2 + v3) + v4)
            w += sixth * (a1w + 2.0 * (a2w + a3w) + a4w)
            v += sixth * (a1v + 2.0 * (a2v + a3v) + a4v)
            i = i_end
        # the belt force at the end state: the output belt_force() and stage 1 of the next step
        L_A = L_lo + x
        L_B = L_hi - x
        if L_A < L_MIN:
            L_A = L_MIN
        if L_B < L_MIN:
            L_B = L_MIN
        k_b = c_spec * (1.0 / L_A + 1.0 / L_B)
        F_b = k_b * (r * th - x) + cb_fac * sqrt(k_b) * (r * w - v)
        self.theta, self.omega, self.x, self.v, self.i = th, w, x, v, i
        self._end = (th, w, x, v, F_b)

    def get_state(self) -> list[float]:
        """[theta, omega, x, v, i]."""
        return [self.theta, self.omega, self.x, self.v, self.i]

    def set_state(self, state) -> None:
        self.theta, self.omega, self.x, self.v, self.i = (float(s) for s in state)
        self._end = None
