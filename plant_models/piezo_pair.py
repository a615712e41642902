"""Piezo pair: two piezo stacks pressing on a load cell (the MIMO plant).

Two Piezomechanik PSt150/5/60-class stacks, PD-1 and PD-2, face each other with a load cell
between their tips (``/work/shared/design/plants.md``, section 2). SI units throughout.

Model, for stack ``i`` in {1, 2}::

    amplifier    dV_i/dt = clip((clip(V_ic, V_min, V_max) - V_i)/tau_a, +-I_max/C_p)
    hysteresis   dh_i/dt = alpha*d_i*dV_i/dt - beta*|dV_i/dt|*h_i - gamma*(dV_i/dt)*|h_i|
    stack        m_e*d2x_i/dt2 = k_p*(d_i*V_i - h_i - x_i) - b_p*dx_i/dt - F
                 b_p = 2*zeta*sqrt(k_p*m_e)
    load cell    Delta = x1 + x2 - g0
                 F = max(0, k_L*Delta + c_L*(v1 + v2)) if Delta > 0 else 0
    sensors      x1_meas = x1 + sigma_x*n_x,  F_meas = F + F_drift*t + sigma_F*n_F

``x_i`` [m] is stack ``i``'s tip displacement towards the other stack, ``V_i`` [V] its
amplifier output voltage, ``h_i`` [m] its Bouc-Wen hysteresis state, ``F`` [N] the load-cell
force; ``n_x``, ``n_F`` are standard normal draws from ``random.Random(seed)``, one pair per
communication step.

Integration (per communication step ``h``, commands held constant, split in ``substeps``
substeps of length ``dt = h/substeps``):

* amplifier: exact. With a constant command the ODE is a slew-limited ramp followed by a
  first-order exponential approach; both pieces are solved in closed form.
* hysteresis: exact. Bouc-Wen (n = 1) is rate independent, so ``h_i`` is a function of the
  (monotone, within a step) path of ``V_i``; in ``g = sign(dV)*h`` and ``u = |dV|`` it obeys
  ``dg/du = alpha*d - (beta + gamma*sign(g))*g``, solved piecewise exponentially, with the
  zero crossing of ``g`` located in closed form.
* stacks and load cell: exact discretisation of the linear mechanics with the stack forcing
  ``k_p*(d_i*V_i - h_i)`` interpolated linearly (first-order hold) over each substep. In the
  modal coordinates ``q = x1 - x2`` and ``s = x1 + x2`` the pair decouples into two
  second-order systems; the load cell acts on ``s`` only, as a second linear mode
  (stiffness ``k_p + 2*k_L``, damping ``b_p + 2*c_L``). The ``s`` propagator of each contact
  mode is precomputed. Contact onset and release (sign changes of
  ``min(k_L*Delta, k_L*Delta + c_L*dDelta/dt)``) are located inside the substep by an
  Illinois root search on the closed-form solution, and the substep is continued in the
  other mode from there; a brief contact or separation that begins and ends inside one
  substep is caught from the extremum of ``Delta`` (gap open) or of the force (in contact).
  There is no chattering: the mode is a function of the state and each switch happens
  once, at its located instant.

The only approximation is the first-order hold of the forcing (error O(dt^2)). With the
default 4 substeps at h = 1e-4 s the error is below the sensor noise (about 2 nm in x1 and
0.03 N in F, worst case, against a 10 times finer integration); a step costs about 6 us in
CPython. Keep ``dt`` below about a third of the in-contact period
``2*pi/sqrt((k_p + 2*k_L)/m_e)`` (80 us with the defaults) if you raise ``k_L``.

State round trip: :meth:`PiezoPair.get_state` returns a flat tuple of floats and ints
(physical state, current readings, the ``random.Random`` state); :meth:`PiezoPair.set_state`
restores it, after which the outputs repeat bit for bit.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace

__all__ = ["PiezoPairParameters", "PiezoPair", "STATE_SIZE"]

_exp = math.exp
_log = math.log

# Layout of the get_state() tuple: 11 physical/sensor floats, then the random.Random state
# (version, 625 ints of the Mersenne Twister state, has_gauss_next, gauss_next).
_N_PHYS = 11
_MT_LEN = 625
STATE_SIZE = _N_PHYS + 1 + _MT_LEN + 2
"""Length of the tuple returned by :meth:`PiezoPair.get_state`."""

_MAX_EVENTS_PER_SUBSTEP = 8
_ROOT_REL_TOL = 1e-9
_ROOT_MAX_ITER = 60


@dataclass
class PiezoPairParameters:
    """Parameters of the piezo pair, SI units (defaults: plants.md section 2).

    Attributes
    ----------
    k_p : float
        Stack stiffness [N/m] (blocking force / stroke).
    m_e : float
        Effective moving mass per stack [kg].
    zeta : float
        Stack damping ratio [-]; ``b_p = 2*zeta*sqrt(k_p*m_e)`` [N*s/m].
    d1, d2 : float
        Piezo gains of PD-1 and PD-2 [m/V].
    alpha : float
        Bouc-Wen hysteresis weight [-].
    beta, gamma : float
        Bouc-Wen loop shape parameters [1/V].
    tau_a : float
        Amplifier time constant [s].
    C_p : float
        Stack capacitance [F].
    I_max : float
        Amplifier current limit [A]; slew limit ``I_max/C_p`` [V/s].
    V_min, V_max : float
        Amplifier output range [V].
    k_L : float
        Load-cell stiffness [N/m].
    c_L : float
        Load-cell damping [N*s/m].
    g0 : float
        Gap between the stack tips and the load cell at zero extension [m].
    sigma_x : float
        Strain-gauge noise standard deviation [m].
    sigma_F : float
        Load-cell noise standard deviation [N].
    F_drift : float
        Load-cell drift rate [N/s].
    seed : int
        Seed of the sensor noise generator ``random.Random(seed)``.
    sensor_noise : bool
        If False, no noise and no drift: measured outputs equal the true values exactly.
    substeps : int
        Integration substeps per communication step [-] (default 4: integration error
        below the sensor noise at h = 1e-4 s).
    """

    k_p: float = 13.3e6  # stack stiffness [N/m]
    m_e: float = 0.012  # effective moving mass per stack [kg]
    zeta: float = 0.10  # stack damping ratio [-]
    d1: float = 0.46e-6  # PD-1 piezo gain [m/V]
    d2: float = 0.44e-6  # PD-2 piezo gain [m/V] (4 % weaker)
    alpha: float = 0.30  # Bouc-Wen weight [-]
    beta: float = 0.020  # Bouc-Wen shape [1/V]
    gamma: float = 0.010  # Bouc-Wen shape [1/V]
    tau_a: float = 1.0 / (2.0 * math.pi * 1000.0)  # amplifier time constant [s]
    C_p: float = 5.4e-6  # stack capacitance [F]
    I_max: float = 0.06  # amplifier current limit [A]
    V_min: float = -30.0  # amplifier lower output limit [V]
    V_max: float = 150.0  # amplifier upper output limit [V]
    k_L: float = 3.0e7  # load-cell stiffness [N/m]
    c_L: float = 30.0  # load-cell damping [N*s/m]
    g0: float = 40e-6  # gap at zero extension [m]
    sigma_x: float = 10e-9  # strain-gauge noise std [m]
    sigma_F: float = 0.05  # load-cell noise std [N]
    F_drift: float = 0.1  # load-cell drift rate [N/s]
    seed: int = 0  # sensor noise seed [-]
    sensor_noise: bool = True  # noise and drift on/off
    substeps: int = 4  # integration substeps per communication step [-]

    def validate(self) -> None:
        """Check every parameter; raise ValueError naming the first invalid one.

        Raises
        ------
        ValueError
            Message ``"<name> = <value> <unit> is out of range: must be <condition>"``.
        """

        def bad(name: str, unit: str, cond: str) -> None:
            value = getattr(self, name)
            u = f" {unit}" if unit else ""
            raise ValueError(f"{name} = {value!r}{u} is out of range: must be {cond}")

        def num(name: str, unit: str) -> float:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                bad(name, unit, "a real number")
            if not math.isfinite(value):
                bad(name, unit, "finite")
            return float(value)

        positive = [
            ("k_p", "N/m"), ("m_e", "kg"), ("d1", "m/V"), ("d2", "m/V"), ("tau_a", "s"),
            ("C_p", "F"), ("I_max", "A"), ("k_L", "N/m"), ("g0", "m"),
        ]
        non_negative = [
            ("zeta", ""), ("alpha", ""), ("beta", "1/V"), ("c_L", "N*s/m"),
            ("sigma_x", "m"), ("sigma_F", "N"),
        ]
        for name, unit in positive:
            if not num(name, unit) > 0.0:
                bad(name, unit, "> 0")
        for name, unit in non_negative:
            if not num(name, unit) >= 0.0:
                bad(name, unit, ">= 0")
        if not abs(num("gamma", "1/V")) <= self.beta:
            bad("gamma", "1/V", f"within [-beta, beta] = [{-self.beta!r}, {self.beta!r}] 1/V "
                "(bounded Bouc-Wen loop)")
        num("F_drift", "N/s")
        num("V_max", "V")
        if not num("V_min", "V") < self.V_max:
            bad("V_min", "V", f"< V_max = {self.V_max!r} V")
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int):
            bad("substeps", "", "an integer >= 1")
        if self.substeps < 1:
            bad("substeps", "", ">= 1")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            bad("seed", "", "an integer")
        if not isinstance(self.sensor_noise, bool):
            bad("sensor_noise", "", "True or False")


def _phi(k: float, b: float, m: float, tau: float) -> tuple[float, float, float, float]:
    """State-transition matrix of ``m*y'' + b*y' + k*y = 0`` over ``tau`` [s].

    Returns ``(f11, f12, f21, f22)`` with ``[y, y'](tau) = F @ [y, y'](0)``.
    """
    w2 = k / m
    mu = -0.5 * b / m
    r2 = mu * mu - w2
    if r2 < 0.0:
        wd = math.sqrt(-r2)
        c = math.cos(wd * tau)
        sn = math.sin(wd * tau) / wd
    elif r2 > 0.0:
        r = math.sqrt(r2)
        c = math.cosh(r * tau)
        sn = math.sinh(r * tau) / r
    else:
        c = 1.0
        sn = tau
    e = _exp(mu * tau)
    return (e * (c - mu * sn), e * sn, -w2 * e * sn, e * (c + mu * sn))


def _bouc_wen(g: float, u: float, ad: float, lp: float, gp: float, lm: float, gm: float) -> float:
    """Advance the Bouc-Wen state along a monotone voltage path.

    In ``g = sign(dV)*h`` and ``u = |dV| >= 0`` [V], ``dg/du = ad - lam*g`` with
    ``lam = lp = beta + gamma`` for ``g >= 0`` and ``lam = lm = beta - gamma`` for ``g < 0``
    [1/V]; ``ad = alpha*d`` [m/V]; ``gp = ad/lp``, ``gm = ad/lm`` [m] (0 where lam = 0).
    """
    if g < 0.0:
        if ad > 0.0:
            if lm > 0.0:
                us = _log(1.0 - g / gm) / lm  # u at which g reaches 0
                if u < us:
                    return gm + (g - gm) * _exp(-lm * u)
            else:
                us = -g / ad
                if u < us:
                    return g + ad * u
            u -= us
            g = 0.0
        else:
            return g * _exp(-lm * u) if lm > 0.0 else g
    if lp > 0.0:
        return gp + (g - gp) * _exp(-lp * u)
    return g + ad * u


class PiezoPair:
    """Two piezo stacks and a load cell between their tips (plants.md section 2).

    Parameters
    ----------
    params : PiezoPairParameters
        Validated and copied at construction; later changes to ``params`` have no effect.

    Attributes
    ----------
    t : float
        Time [s].
    x1, x2 : float
        True tip displacements [m].
    v1, v2 : float
        True tip speeds [m/s].
    V1, V2 : float
        Amplifier output voltages [V].
    h1, h2 : float
        Hysteresis states [m].
    F : float
        True load-cell force [N]; exactly 0.0 out of contact.
    x1_meas : float
        Strain-gauge reading of ``x1`` [m].
    F_meas : float
        Load-cell reading [N] (noise and drift).
    in_contact : bool
        Whether the load cell is loaded (``F > 0``).

    Notes
    -----
    The outputs are read-only properties. The sensor noise is drawn once per call of
    :meth:`step` (and once in :meth:`reset`, for the readings at t = 0).
    """

    def __init__(self, params: PiezoPairParameters | None = None) -> None:
        p = replace(params) if params is not None else PiezoPairParameters()
        p.validate()
        self.params = p
        kp, me = float(p.k_p), float(p.m_e)
        bp = 2.0 * p.zeta * math.sqrt(kp * me)
        self._kp = kp
        self._me = me
        self._bp = bp
        self._kc = kp + 2.0 * p.k_L  # s-mode stiffness in contact [N/m]
        self._bc = bp + 2.0 * p.c_L  # s-mode damping in contact [N*s/m]
        self._kd1 = kp * p.d1
        self._kd2 = kp * p.d2
        self._kL = float(p.k_L)
        self._cL = float(p.c_L)
        self._g0 = float(p.g0)
        self._f2kg0 = 2.0 * p.k_L * p.g0  # contact forcing offset on s [N]
        self._vmin = float(p.V_min)
        self._vmax = float(p.V_max)
        self._tau = float(p.tau_a)
        self._inv_tau = 1.0 / p.tau_a
        self._slew = p.I_max / p.C_p  # [V/s]
        self._slew_tau = self._slew * p.tau_a  # error beyond which the slew limit acts [V]
        lp = p.beta + p.gamma
        lm = p.beta - p.gamma
        ad1 = p.alpha * p.d1
        ad2 = p.alpha * p.d2
        self._bw1 = (ad1, lp, ad1 / lp if lp > 0.0 else 0.0, lm, ad1 / lm if lm > 0.0 else 0.0)
        self._bw2 = (ad2, lp, ad2 / lp if lp > 0.0 else 0.0, lm, ad2 / lm if lm > 0.0 else 0.0)
        self._n = int(p.substeps)
        self._noise = bool(p.sensor_noise)
        self._sx = float(p.sigma_x)
        self._sF = float(p.sigma_F)
        self._fd = float(p.F_drift)
        self._rng = random.Random(p.seed)
        self._h_cached = None
        self.reset()

    # ------------------------------------------------------------------ set-up
    def _prepare(self, h: float) -> None:
        """Precompute the substep constants for communication step ``h`` [s]."""
        n = self._n
        dt = h / n
        kp, bp, me, kc, bc = self._kp, self._bp, self._me, self._kc, self._bc
        self._dt = dt
        self._Ff = _phi(kp, bp, me, dt)  # free stack / q-mode / s-mode out of contact
        self._Fc = _phi(kc, bc, me, dt)  # s-mode in contact
        self._Ed = _exp(-dt / self._tau)
        self._h_cached = h
        # everything step() reads, in one tuple: unpacked once per step
        self._step_constants = (
            n, dt, *self._Ff, *self._Fc, kp, bp, kc, bc,
            1.0 / me, 1.0 / kp, bp / kp, 1.0 / kc, bc / kc, 1.0 / (dt * kp), 1.0 / (dt * kc),
            self._kd1, self._kd2, self._f2kg0, self._kL, self._cL, self._g0,
            self._slew, self._slew_tau, self._Ed, self._inv_tau, self._slew * dt,
            *self._bw1, self._bw2[0], self._bw2[2], self._bw2[4], self._vmin, self._vmax)

    def reset(self) -> None:
        """Initial state: t = 0, stacks at rest at zero voltage, apart (gap g0 open), h = 0.

        Reseeds the noise generator with ``seed`` and draws the readings at t = 0.
        """
        self._t = 0.0
        self._x1 = self._v1 = self._x2 = self._v2 = 0.0
        self._V1 = self._V2 = 0.0
        self._h1 = self._h2 = 0.0
        self._rng.seed(self.params.seed)
        self._update_force()
        self._measure()

    # ------------------------------------------------------------------ outputs
    t = property(lambda self: self._t, doc="Time [s].")
    x1 = property(lambda self: self._x1, doc="PD-1 tip displacement [m].")
    x2 = property(lambda self: self._x2, doc="PD-2 tip displacement [m].")
    v1 = property(lambda self: self._v1, doc="PD-1 tip speed [m/s].")
    v2 = property(lambda self: self._v2, doc="PD-2 tip speed [m/s].")
    V1 = property(lambda self: self._V1, doc="PD-1 amplifier output voltage [V].")
    V2 = property(lambda self: self._V2, doc="PD-2 amplifier output voltage [V].")
    h1 = property(lambda self: self._h1, doc="PD-1 hysteresis state [m].")
    h2 = property(lambda self: self._h2, doc="PD-2 hysteresis state [m].")
    F = property(lambda self: self._F, doc="True load-cell force [N].")
    x1_meas = property(lambda self: self._x1m, doc="Strain-gauge reading of x1 [m].")
    F_meas = property(lambda self: self._Fm, doc="Load-cell reading [N].")
    in_contact = property(lambda self: self._F > 0.0, doc="Load cell loaded (F > 0).")

    def _update_force(self) -> None:
        d = self._kL * ((self._x1 + self._x2) - self._g0)
        phi = d + self._cL * (self._v1 + self._v2)
        self._F = phi if (d > 0.0 and phi > 0.0) else 0.0

    def _measure(self) -> None:
        if self._noise:
            gauss = self._rng.gauss
            self._x1m = self._x1 + self._sx * gauss(0.0, 1.0)
            self._Fm = self._F + self._fd * self._t + self._sF * gauss(0.0, 1.0)
        else:
            self._x1m = self._x1
            self._Fm = self._F

    # ------------------------------------------------------------------ state
    def get_state(self) -> tuple:
        """Everything that determines the future, as a flat tuple of length ``STATE_SIZE``.

        Layout: ``(t, x1, v1, x2, v2, V1, V2, h1, h2, x1_meas, F_meas, rng_version,
        mt[0], ..., mt[624], has_gauss_next, gauss_next)`` -- floats, then the
        ``random.Random`` state as ints (``gauss_next`` as a float, 0.0 if absent). The
        contact mode and ``F`` are functions of the mechanical state and are recomputed.
        Every entry is exactly representable as a float64, so the tuple may be stored as an
        array of reals.
        """
        version, mt, gnext = self._rng.getstate()
        return (
            self._t, self._x1, self._v1, self._x2, self._v2, self._V1, self._V2,
            self._h1, self._h2, self._x1m, self._Fm, version, *mt,
            0 if gnext is None else 1, 0.0 if gnext is None else gnext,
        )

    def set_state(self, state) -> None:
        """Restore a tuple from :meth:`get_state`; the future then repeats bit for bit."""
        state = tuple(state)
        if len(state) != STATE_SIZE:
            raise ValueError(f"state has length {len(state)}, expected {STATE_SIZE}")
        (self._t, self._x1, self._v1, self._x2, self._v2, self._V1, self._V2,
         self._h1, self._h2, self._x1m, self._Fm) = (float(v) for v in state[:_N_PHYS])
        version = int(state[_N_PHYS])
        mt = tuple(int(v) for v in state[_N_PHYS + 1:_N_PHYS + 1 + _MT_LEN])
        has_next, gnext = state[-2], state[-1]
        self._rng.setstate((version, mt, float(gnext) if has_next else None))
        self._update_force()

    # ------------------------------------------------------------------ contact events
    def _seg(self, s: float, sd: float, a: float, c: float, contact: bool, T: float):
        """s-mode after ``T`` [s] with forcing ``a + c*tau`` [N] (closed form).

        Returns ``(s, ds/dt, d2s/dt2)``.
        """
        if contact:
            k, b = self._kc, self._bc
            a += self._f2kg0
        else:
            k, b = self._kp, self._bp
        p1 = c / k
        p0 = (a - b * p1) / k
        z, w = s - p0, sd - p1
        f11, f12, f21, f22 = _phi(k, b, self._me, T)
        s1 = p0 + p1 * T + f11 * z + f12 * w
        sd1 = p1 + f21 * z + f22 * w
        return s1, sd1, (a + c * T - k * s1 - b * sd1) / self._me

    def _event(self, s: float, sd: float) -> float:
        """Contact indicator ``min(k_L*Delta, k_L*Delta + c_L*dDelta/dt)`` [N]; > 0 in contact."""
        d = self._kL * (s - self._g0)
        phi = d + self._cL * sd
        return d if d < phi else phi

    def _root(self, fun, lo: float, flo: float, hi: float, fhi: float, tol: float):
        """Illinois search for the sign change of ``fun`` in ``[lo, hi]``.

        ``flo > 0 >= fhi`` or ``flo <= 0 < fhi``; returns ``(hi, fun-extra)`` at the final
        upper end, which keeps the sign of ``fhi``.
        """
        pos_lo = flo > 0.0
        side = 0
        extra = None
        for _ in range(_ROOT_MAX_ITER):
            if hi - lo <= tol:
                break
            m = (lo * fhi - hi * flo) / (fhi - flo)
            if not lo < m < hi:
                m = 0.5 * (lo + hi)
            fm, ex = fun(m)
            if (fm > 0.0) == pos_lo:
                lo, flo = m, fm
                if side == -1:
                    fhi *= 0.5
                side = -1
            else:
                hi, fhi, extra = m, fm, ex
                if side == 1:
                    flo *= 0.5
                side = 1
        return hi, extra

    def _interior_switch(self, s0, sd0, a, c, contact, T, s1, sd1):
        """Time of a switch hidden inside a segment whose two ends are in the same mode.

        A brief contact (or separation) starts and ends inside the segment when the guard
        function ``G`` has an extremum there that crosses zero: ``G = phi`` in contact,
        ``G = k_L*Delta`` while the gap is open (``phi`` if the stacks overlap without
        force). The extremum is found from the zero of ``dG/dt``; returns the time of the
        extremum if the contact indicator there is on the other side, else None.
        """
        kL, cL, g0 = self._kL, self._cL, self._g0
        seg = self._seg
        use_phi = contact or s0 > g0 or s1 > g0
        sdd0 = seg(s0, sd0, a, c, contact, 0.0)[2]
        sdd1 = seg(s0, sd0, a, c, contact, T)[2]
        if use_phi:
            gd0, gd1 = kL * sd0 + cL * sdd0, kL * sd1 + cL * sdd1
        else:
            gd0, gd1 = sd0, sd1
        if contact:
            if not (gd0 < 0.0 < gd1):
                return None
        elif not (gd0 > 0.0 > gd1):
            return None

        def gdot(tau):
            s, sd, sdd = seg(s0, sd0, a, c, contact, tau)
            return (kL * sd + cL * sdd if use_phi else sd), (s, sd)

        t_ext, st = self._root(gdot, 0.0, gd0, T, gd1, _ROOT_REL_TOL * T)
        if st is None:
            st = seg(s0, sd0, a, c, contact, t_ext)[:2]
        if (self._event(*st) > 0.0) != contact:
            return t_ext
        return None

    def _substep_with_events(self, s0, sd0, Ua, c, contact, dt):
        """s-mode over one substep in which the contact mode may change.

        Each switch -- at the end of the substep, or a brief contact or separation inside
        it -- is located by an Illinois search on the closed-form solution, and the substep
        is continued in the other mode from there. Returns ``(s, sd, contact)`` at its end.
        """
        seg, event = self._seg, self._event
        tol = _ROOT_REL_TOL * dt
        tau = 0.0
        s1 = sd1 = 0.0
        for _ in range(_MAX_EVENTS_PER_SUBSTEP):
            T = dt - tau
            a = Ua + c * tau
            s1, sd1, _ = seg(s0, sd0, a, c, contact, T)
            e1 = event(s1, sd1)
            if (e1 > 0.0) != contact:
                t_hi = T
            else:
                t_hi = self._interior_switch(s0, sd0, a, c, contact, T, s1, sd1)
                if t_hi is None:
                    return s1, sd1, contact
                e1 = event(*seg(s0, sd0, a, c, contact, t_hi)[:2])

            def fun(tau_, s0=s0, sd0=sd0, a=a, contact=contact):
                s_, sd_, _ = seg(s0, sd0, a, c, contact, tau_)
                return event(s_, sd_), (s_, sd_)

            hi, st = self._root(fun, 0.0, event(s0, sd0), t_hi, e1, tol)
            if st is None:
                st = seg(s0, sd0, a, c, contact, hi)[:2]
            s0, sd0 = st
            tau += hi
            contact = not contact
        return s1, sd1, (event(s1, sd1) > 0.0)

    # ------------------------------------------------------------------ integration
    def step(self, V1_cmd: float, V2_cmd: float, h: float) -> None:
        """Advance by one communication step with the commands held constant.

        Parameters
        ----------
        V1_cmd, V2_cmd : float
            Voltage commands [V] (clipped to ``[V_min, V_max]`` by the amplifier).
        h : float
            Communication step [s], >= 0; ``h == 0`` does nothing.
        """
        if not 0.0 < h < math.inf:
            if h == 0.0:
                return
            raise ValueError(f"h = {h!r} s is out of range: must be finite and >= 0")
        if h != self._h_cached:
            self._prepare(h)
        (n, dt, f11, f12, f21, f22, c11, c12, c21, c22, kp, bp, kc, bc,
         ime, ikp, bkp, ikc, bkc, idtkp, idtkc,
         kd1, kd2, f2kg0, kL, cL, g0,
         S, St, Ed, itau, Sdt,
         ad1, lp, gp1, lm, gm1, ad2, gp2, gm2, vmin, vmax) = self._step_constants
        bw = _bouc_wen

        Vc1 = vmin if V1_cmd < vmin else (vmax if V1_cmd > vmax else float(V1_cmd))
        Vc2 = vmin if V2_cmd < vmin else (vmax if V2_cmd > vmax else float(V2_cmd))
        if Vc1 != Vc1 or Vc2 != Vc2:
            raise ValueError("voltage command is NaN")

        x1, x2, v1, v2 = self._x1, self._x2, self._v1, self._v2
        V1, V2, h1, h2 = self._V1, self._V2, self._h1, self._h2
        q, qd = x1 - x2, v1 - v2
        s, sd = x1 + x2, v1 + v2
        d = kL * (s - g0)
        phi = d + cL * sd
        contact = d > 0.0 and phi > 0.0
        U1 = kd1 * V1 - kp * h1
        U2 = kd2 * V2 - kp * h2
        Uq, Us = U1 - U2, U1 + U2  # forcing of the q and s modes at the substep start [N]
        Uq_k = Uq * ikp  # its static deflection [m]
        sg1 = 1.0 if Vc1 > V1 else -1.0
        sg2 = 1.0 if Vc2 > V2 else -1.0
        neg_lp = -lp
        gd_next = None  # d(phi)/dt at the end of a contact substep: the next one's gd0 [N/s]

        for _ in range(n):
            # amplifier PD-1 (exact: slew ramp, then exponential) and its hysteresis
            V1a = V1
            e = Vc1 - V1
            if e > St:
                tr = (e - St) / S
                V1 = V1 + Sdt if tr >= dt else Vc1 - St * _exp((tr - dt) * itau)
            elif e < -St:
                tr = (-e - St) / S
                V1 = V1 - Sdt if tr >= dt else Vc1 + St * _exp((tr - dt) * itau)
            else:
                V1 = Vc1 - e * Ed
            if V1 != V1a:
                g = sg1 * h1
                if lp > 0.0 and not g < 0.0:  # _bouc_wen's last branch, inline
                    h1 = sg1 * (gp1 + (g - gp1) * _exp(neg_lp * (sg1 * (V1 - V1a))))
                else:
                    h1 = sg1 * bw(g, sg1 * (V1 - V1a), ad1, lp, gp1, lm, gm1)
            # amplifier PD-2 and its hysteresis
            V2a = V2
            e = Vc2 - V2
            if e > St:
                tr = (e - St) / S
                V2 = V2 + Sdt if tr >= dt else Vc2 - St * _exp((tr - dt) * itau)
            elif e < -St:
                tr = (-e - St) / S
                V2 = V2 - Sdt if tr >= dt else Vc2 + St * _exp((tr - dt) * itau)
            else:
                V2 = Vc2 - e * Ed
            if V2 != V2a:
                g = sg2 * h2
                if lp > 0.0 and not g < 0.0:
                    h2 = sg2 * (gp2 + (g - gp2) * _exp(neg_lp * (sg2 * (V2 - V2a))))
                else:
                    h2 = sg2 * bw(g, sg2 * (V2 - V2a), ad2, lp, gp2, lm, gm2)

            U1 = kd1 * V1 - kp * h1
            U2 = kd2 * V2 - kp * h2

            # q = x1 - x2: free mode always (the load-cell force cancels); forcing Ua -> Ub, and
            # the particular solution p0 + p1*tau of the first-order hold
            Ua, Ua_k = Uq, Uq_k
            Uq = Ub = U1 - U2
            Uq_k = Ub * ikp
            p1 = (Ub - Ua) * idtkp
            bp1 = bkp * p1
            p0 = Ua_k - bp1
            z, w = q - p0, qd - p1
            q = Uq_k - bp1 + f11 * z + f12 * w
            qd = p1 + f21 * z + f22 * w

            # s = x1 + x2: free or contact mode
            Ua = Us
            Us = Ub = U1 + U2
            s0, sd0 = s, sd
            if contact:
                Ubf = Ub + f2kg0
                p1 = (Ub - Ua) * idtkc
                bp1 = bkc * p1
                p0 = (Ua + f2kg0) * ikc - bp1
                z, w = s - p0, sd - p1
                s = Ubf * ikc - bp1 + c11 * z + c12 * w
                sd = p1 + c21 * z + c22 * w
            else:
                p1 = (Ub - Ua) * idtkp
                bp1 = bkp * p1
                p0 = Ua * ikp - bp1
                z, w = s - p0, sd - p1
                s = Ub * ikp - bp1 + f11 * z + f12 * w
                sd = p1 + f21 * z + f22 * w
            d = kL * (s - g0)
            phi = d + cL * sd
            gd0, gd_next = gd_next, None
            if (d > 0.0 and phi > 0.0) != contact:
                slow = True
            elif contact:
                # phi may dip through 0 inside the substep: its slope turns from - to +
                # and the tangents at the ends intersect below 0.5*min(phi0, phi1)
                if gd0 is None:  # else the last substep's gd1, at the same state and forcing
                    gd0 = kL * sd0 + cL * ((Ua + f2kg0 - kc * s0 - bc * sd0) * ime)
                gd1 = kL * sd + cL * ((Ubf - kc * s - bc * sd) * ime)
                slow = False
                if gd0 < 0.0 < gd1:
                    phi0 = kL * (s0 - g0) + cL * sd0
                    tx = (phi - phi0 - gd1 * dt) / (gd0 - gd1)
                    slow = phi0 + gd0 * tx < 0.5 * (phi0 if phi0 < phi else phi)
                if not slow:
                    gd_next = gd1
            elif s0 > g0 or s > g0:
                slow = True  # overlapping without force (just released): rare, careful path
            else:
                # the gap may close briefly inside the substep: s peaks there and the
                # tangents at the ends intersect beyond g0 - 0.5*min(gap0, gap1)
                slow = False
                if sd0 > 0.0 > sd:
                    tx = (s - s0 - sd * dt) / (sd0 - sd)
                    slow = s0 + sd0 * tx > g0 - 0.5 * (g0 - (s0 if s0 > s else s))
            if slow:
                s, sd, contact = self._substep_with_events(
                    s0, sd0, Ua, (Ub - Ua) / dt, contact, dt)

        self._x1 = x1 = 0.5 * (s + q)
        self._x2 = x2 = 0.5 * (s - q)
        self._v1 = v1 = 0.5 * (sd + qd)
        self._v2 = v2 = 0.5 * (sd - qd)
        self._V1, self._V2, self._h1, self._h2 = V1, V2, h1, h2
        self._t += h
        self._update_force()
        self._measure()

    def readings(self) -> tuple[float, float, float, float, float, float, float, float, float]:
        """``(x1_meas [m], F_meas [N], x1 [m], x2 [m], F [N], V1 [V], V2 [V], h1 [m], h2 [m])`` in one call."""
        return (self._x1m, self._Fm, self._x1, self._x2, self._F, self._V1, self._V2, self._h1, self._h2)
