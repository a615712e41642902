"""The sliding-mode neuro-controller: a (M)ADALINE whose weights learn online.

Plain Python, no FMI: the FMU classes in this package are thin shells over
:class:`SlidingModeNeuroController` and :class:`VelocityEstimator`.

The law (Yildiz, Šabanović, Abidi, IEEE Trans. Ind. Electron. 54(3), 2007):

- sliding function ``sigma = G @ e_t`` (eq. 2), ``e = y_ref - y``;
- network output ``u_i = g_i(n_i)``, ``n_i = sum_j w_ij e_tj + w_i0`` (eq. 8);
- cost ``E = 1/2 s^T s`` with ``s = sigma_dot + D sigma`` (eq. 9);
- weight update ``w_ij += eta_i g_i' (s^T GB_i) e_tj`` and
  ``w_i0 += eta_i g_i' (s^T GB_i)`` (eqs. 15-16 in the discrete form of
  eqs. 29-31), ``GB_i`` the i-th column of the nominal ``G B``, ``sigma_dot``
  by backward difference over the sampling time ``Ts``.

Timing convention, per sample k:

1. ``sigma(k) = G e_t(k)``; ``sigma_dot(k) = (sigma(k) - sigma(k-1)) / Ts``,
   and ``sigma_dot(0) = 0`` (there is no sigma(-1));
2. ``s(k) = sigma_dot(k) + D sigma(k) [+ mu sigma(k)/||sigma(k)||]``;
3. ``g'`` is evaluated at the net input of the weights before the update;
4. the weights are updated, ``W(k+1) = W(k) + ...``;
5. ``u(k) = g(W(k+1) e_t(k) + w_0(k+1))``, limited to ``[u_min, u_max]``:
   **u(k) uses the weights after the update at sample k**.

With this convention the bias path telescopes exactly: with the e-weights
frozen at zero, ``w_i0(k+1) = K (sigma(k) - sigma(0)) + K D Ts sum_{j=0..k}
sigma(j)`` with ``K = eta GB / Ts`` (SISO), a fixed PI on sigma, i.e. a PID on e.
"""

from __future__ import annotations

import math
from math import comb, isfinite, sqrt, tanh
from typing import Sequence

__all__ = [
    "SlidingModeNeuroController",
    "VelocityEstimator",
    "siso_sliding_row",
    "sliding_matrix",
]

ACTIVATIONS = ("linear", "tanh")


def siso_sliding_row(order: int, C: float) -> list[float]:
    """Row of G for ``sigma = (d/dt + C)^(order-1) e`` over ``[e, e', ..., e^(order-1)]``.

    Parameters
    ----------
    order : int
        Order n of the SISO subsystem (n >= 1); 2 for a position loop.
    C : float
        Root of the sliding line [1/s], C > 0.

    Returns
    -------
    list of float
        ``[binom(n-1, 0) C^(n-1), binom(n-1, 1) C^(n-2), ..., 1]``.
    """
    if int(order) != order or order < 1:
        raise ValueError(f"order = {order!r} is out of range: must be an integer >= 1")
    if not (isfinite(C) and C > 0):
        raise ValueError(f"C = {C!r} 1/s is out of range: must be finite and > 0")
    n = int(order)
    return [float(comb(n - 1, j) * C ** (n - 1 - j)) for j in range(n)]


def sliding_matrix(orders: Sequence[int], C: float | Sequence[float]) -> list[list[float]]:
    """Block-diagonal G (m x n) for m channels of the given orders.

    Channel i has ``sigma_i = (d/dt + C_i)^(n_i - 1) e_i``; the error vector is
    ``e_t = [e_1, ..., e_1^(n_1-1), ..., e_m, ..., e_m^(n_m-1)]``.
    For a first-order channel, ``sigma_i = e_i`` and C_i is not used.
    """
    m = len(orders)
    Cs = list(C) if isinstance(C, (list, tuple)) else [C] * m
    if len(Cs) != m:
        raise ValueError(f"C has {len(Cs)} entries: must be a scalar or one per channel ({m})")
    n = sum(orders)
    G = [[0.0] * n for _ in range(m)]
    col = 0
    for i, (order, Ci) in enumerate(zip(orders, Cs)):
        row = siso_sliding_row(order, Ci) if order > 1 else [1.0]
        G[i][col:col + order] = row
        col += order
    return G


def _matrix(value, m: int, name: str, unit: str) -> list[list[float]]:
    """An m x m matrix from a scalar (times identity), a diagonal, or a matrix."""
    if isinstance(value, (int, float)):
        return [[float(value) if i == j else 0.0 for j in range(m)] for i in range(m)]
    rows = list(value)
    if len(rows) == m and all(isinstance(r, (int, float)) for r in rows):
        return [[float(rows[i]) if i == j else 0.0 for j in range(m)] for i in range(m)]
    if len(rows) == m and all(len(r) == m for r in rows):
        return [[float(x) for x in r] for r in rows]
    raise ValueError(f"{name} must be a scalar, {m} diagonal entries or an {m}x{m} matrix [{unit}]")


def _vector(value, m: int, name: str, per: str = "output") -> list[float]:
    if isinstance(value, (int, float)):
        return [float(value)] * m
    v = [float(x) for x in value]
    if len(v) != m:
        raise ValueError(f"{name} has {len(v)} entries: must be a scalar or one per {per} ({m})")
    return v


class SlidingModeNeuroController:
    """Discrete MADALINE sliding-mode neuro-controller (m outputs, n error inputs).

    Parameters
    ----------
    G : sequence of sequences, m x n
        Sliding matrix, ``sigma = G e_t`` (see :func:`sliding_matrix`).
    GB : scalar, m diagonal entries, or m x m
        Nominal ``G B`` (the only plant knowledge). SISO position loop:
        ``Kt r / J`` [m/(A s^2)].
    D : scalar, m diagonal entries, or m x m
        Reaching-law matrix [1/s], positive definite.
    eta : scalar or m entries
        Learning rate per output. Scaling eta_i is the same as scaling column i of GB.
    Ts : float
        Sampling time [s].
    mu : float
        Gain of the discontinuous term ``mu sigma/||sigma||`` of eq. 6 (default 0,
        as in the paper's experiments).
    activation : {"linear", "tanh"}
        ``u = n`` (paper) or ``u = u_max tanh(n / u_max)`` (symmetric limits only),
        with the factor ``g'`` in the update.
    u_min, u_max : scalar or m entries
        Output limits (default unlimited).
    w_init : m x n, optional
        Initial e-weights (default zeros, as in the paper).
    w0_init : m entries, optional
        Initial bias weights (default zeros).
    adapt_e_weights : bool
        False freezes the e-weights at their initial values: only the bias learns
        (the "frozen" fixed PI on sigma).
    leak : scalar or m entries
        Sigma-modification of the e-weights [1/s] (default 0 = off, the paper's
        law): ``w_ij(k+1) = w_ij(k) - leak_i Ts w_ij(k) + update``, i.e.
        ``w_dot = ... - leak w``; bounds the weights when the update term has a
        non-zero mean (quantisation, noise).
    leak_bias : scalar or m entries
        The same for the bias weights [1/s] (default 0). The bias is the
        integral action of the law: leaking it leaves a steady-state
        ``s = leak_bias w_0 / K`` (K = eta GB / Ts) against a constant load.
    dead_zone : scalar or m entries
        Dead zone on s [units of s] (default 0 = off): output i's weights are
        not updated (and not leaked) at a sample where ``|s_i| < dead_zone_i``.
    e_scale : scalar or n entries
        Input normalisation N_j [units of e_tj] (default 1 = the law as printed):
        the network sees ``e_tj / N_j``. Written in the weights of the physical
        error (``u = sum w_ij e_tj + w_i0``, as reported), this is exactly a
        per-weight learning rate: ``w_ij += eta_i g' (s^T GB_i) e_tj / N_j^2``;
        the bias path is unchanged. With N_j a full-scale value of e_tj every
        e-weight learns at a comparable rate whatever the units.
    anti_windup : bool
        True: no gradient step at a sample where output i is at a limit
        (its net input, with the weights before the update, at or beyond
        u_min or u_max) and the step would push it further out (default
        False, the paper's law). Leakage still applies. With the ``tanh``
        activation the output never reaches the limits; g' is its own brake.

    The parameters are read at construction (the fast paths' constants are computed
    once): build a new law to change them.
    """

    def __init__(self, G, GB, D, eta, Ts, *, mu=0.0, activation="linear",
                 u_min=-math.inf, u_max=math.inf, w_init=None, w0_init=None,
                 adapt_e_weights=True, leak=0.0, leak_bias=0.0, dead_zone=0.0, e_scale=1.0,
                 anti_windup=False):
        self.G = [[float(x) for x in row] for row in G]
        m = len(self.G)
        if m < 1 or any(len(r) != len(self.G[0]) for r in self.G) or not self.G[0]:
            raise ValueError("G must be a non-empty m x n matrix (a list of equal-length rows)")
        n = len(self.G[0])
        self.m, self.n = m, n
        self.GB = _matrix(GB, m, "GB", "units of sigma_dot per unit of u")
        self.D = _matrix(D, m, "D", "1/s")
        self.eta = _vector(eta, m, "eta")
        self.u_min = _vector(u_min, m, "u_min")
        self.u_max = _vector(u_max, m, "u_max")
        self.Ts = float(Ts)
        self.mu = float(mu)
        self.activation = activation
        self.adapt_e_weights = bool(adapt_e_weights)
        self.leak = _vector(leak, m, "leak")
        self.leak_bias = _vector(leak_bias, m, "leak_bias")
        self.dead_zone = _vector(dead_zone, m, "dead_zone")
        self.e_scale = _vector(e_scale, n, "e_scale", "error input")
        self.anti_windup = bool(anti_windup)
        self._robust = any(self.leak) or any(self.leak_bias) or any(self.dead_zone)
        self._w_init = [[0.0] * n for _ in range(m)] if w_init is None else \
            [[float(x) for x in row] for row in w_init]
        self._w0_init = [0.0] * m if w0_init is None else _vector(w0_init, m, "w0_init")
        self.validate()
        self._prepare()
        self.reset()

    def validate(self) -> None:
        """Raise ValueError naming the first parameter out of its accepted range."""
        if not (isfinite(self.Ts) and self.Ts > 0):
            raise ValueError(f"Ts = {self.Ts!r} s is out of range: must be finite and > 0")
        for i, e in enumerate(self.eta):
            if not (isfinite(e) and e > 0):
                raise ValueError(f"eta[{i}] = {e!r} is out of range: must be finite and > 0")
        for i in range(self.m):
            if not all(isfinite(x) for x in self.D[i]) or self.D[i][i] <= 0:
                raise ValueError(f"D[{i}][{i}] = {self.D[i][i]!r} 1/s is out of range: "
                                 "D must be positive definite (diagonal > 0)")
            if not all(isfinite(x) for x in self.GB[i]):
                raise ValueError(f"GB row {i} = {self.GB[i]!r} must be finite")
            if all(self.GB[j][i] == 0.0 for j in range(self.m)):
                raise ValueError(f"GB column {i} is zero: output {i} would never learn; "
                                 "GB must have full rank")
            if not self.u_min[i] < self.u_max[i]:
                raise ValueError(f"u_min[{i}] = {self.u_min[i]!r} must be < u_max[{i}] = {self.u_max[i]!r}")
        if not all(isfinite(x) for row in self.G for x in row):
            raise ValueError("G must be finite")
        if not (isfinite(self.mu) and self.mu >= 0):
            raise ValueError(f"mu = {self.mu!r} is out of range: must be finite and >= 0")
        for name, unit in (("leak", "1/s"), ("leak_bias", "1/s"), ("dead_zone", "units of s")):
            for i, x in enumerate(getattr(self, name)):
                if not (isfinite(x) and x >= 0):
                    raise ValueError(f"{name}[{i}] = {x!r} {unit} is out of range: must be finite and >= 0")
                if name != "dead_zone" and x * self.Ts >= 1.0:
                    raise ValueError(f"{name}[{i}] = {x!r} 1/s is out of range: leak Ts must be < 1")
        for j, x in enumerate(self.e_scale):
            if not (isfinite(x) and x > 0):
                raise ValueError(f"e_scale[{j}] = {x!r} is out of range: must be finite and > 0 "
                                 "(a full-scale value of error input j, in its units)")
        # per-weight factor 1/N_j^2 of the update (exactly 1.0 when N_j = 1)
        self._inv_N2 = [1.0 / (x * x) for x in self.e_scale]
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation = {self.activation!r}: must be one of {ACTIVATIONS}")
        if self.activation == "tanh":
            for i in range(self.m):
                if not (isfinite(self.u_max[i]) and self.u_min[i] == -self.u_max[i]):
                    raise ValueError("activation 'tanh' needs finite, symmetric limits u_min = -u_max")
        if len(self._w_init) != self.m or any(len(r) != self.n for r in self._w_init):
            raise ValueError(f"w_init must be {self.m} x {self.n}")

    def reset(self) -> None:
        """Weights to their initial values; forget the previous sigma."""
        self.W = [list(row) for row in self._w_init]
        self.w0 = list(self._w0_init)
        self.sigma = [0.0] * self.m
        self.sigma_dot = [0.0] * self.m
        self.s = [0.0] * self.m
        self.u = [0.0] * self.m
        self.E = 0.0
        self.k = 0

    def _prepare(self) -> None:
        """The fast paths' constants, computed once (the same values the general path computes)."""
        self._inv_Ts = 1.0 / self.Ts
        self._lk = [x * self.Ts for x in self.leak]                  # leak_i Ts
        self._lk_bias = [x * self.Ts for x in self.leak_bias]        # leak_bias_i Ts
        self._options = (self.mu, self.activation == "tanh", self.anti_windup, self._robust, self.adapt_e_weights)
        # per output i: eta_i, u_min_i, u_max_i, dead_zone_i, leak_i Ts, leak_bias_i Ts
        per_output = [(self.eta[i], self.u_min[i], self.u_max[i], self.dead_zone[i], self._lk[i], self._lk_bias[i])
                      for i in range(self.m)]
        m, n = self.m, self.n
        if m == 1 and n == 2:
            self._fast = self._step_siso
            self._siso_constants = (*self.G[0], self.D[0][0], self.GB[0][0], *per_output[0], *self._inv_N2)
        elif m == 2 and n == 3:
            self._fast = self._step_pair
            GB = self.GB
            self._pair_constants = (*self.G[0], *self.G[1], *self.D[0], *self.D[1], *self._inv_N2,
                                    ((0, GB[0][0], GB[1][0], *per_output[0]), (1, GB[0][1], GB[1][1], *per_output[1])))
        else:
            self._fast = self._step_general

    def step(self, e_t: Sequence[float]) -> list[float]:
        """One sample: update the weights from ``e_t(k)`` and return ``u(k)``.

        Parameters
        ----------
        e_t : sequence of n floats
            Tracking error vector ``[e_1, e_1', ..., e_m, ...]`` at sample k.

        Returns
        -------
        list of m floats
            The control ``u(k)``, computed with the weights after the update.

        One output over ``[e, e_dot]`` and two outputs over ``[e_x, e_x_dot, e_F]`` take a
        fast path (:meth:`_step_siso`, :meth:`_step_pair`), anything else
        :meth:`_step_general`: the same operations in the same order, the same numbers.
        """
        return self._fast(e_t)

    def _step_siso(self, e_t: Sequence[float]) -> list[float]:
        """:meth:`_step_general` for one output and ``e_t = [e, e_dot]``, written out.

        The same operations in the same order (sums start at 0 and run left to right),
        so the same numbers to the last bit.
        """
        e0, e1 = e_t
        g0, g1, D, GB, eta, u_min, u_max, dead_zone, lk, lk_bias, inv_N0, inv_N1 = self._siso_constants
        mu, tanh_act, anti_windup, robust, adapt = self._options
        W0 = self.W[0]
        w_e, w_de = W0
        sigma = (0 + g0 * e0) + g1 * e1                            # sigma = G e_t
        sigma_dot = 0.0 if self.k == 0 else (sigma - self.sigma[0]) * self._inv_Ts
        s = sigma_dot + (0 + D * sigma)                             # s = sigma_dot + D sigma
        if mu:
            norm = sqrt(0 + sigma * sigma)
            if norm > 0.0:
                s = s + mu * sigma / norm
        grad = eta * (0 + s * GB)                                   # eta s GB
        w0 = self.w0[0]
        if tanh_act:                                                # g' at the net input before the update
            t = tanh(((0 + w_e * e0) + w_de * e1 + w0) / u_max)
            grad *= 1.0 - t * t
        elif anti_windup:                                           # _unwound
            net = (0 + w_e * e0) + w_de * e1 + w0
            if (grad > 0.0 and net >= u_max) or (grad < 0.0 and net <= u_min):
                grad = 0.0
        if robust:                                                  # _robust_update
            if not abs(s) < dead_zone:
                if adapt:
                    w_e += grad * e0 * inv_N0 - lk * w_e
                    w_de += grad * e1 * inv_N1 - lk * w_de
                    W0[0], W0[1] = w_e, w_de
                w0 = w0 + grad - lk_bias * w0
                self.w0[0] = w0
        else:
            if adapt:
                w_e += grad * e0 * inv_N0
                w_de += grad * e1 * inv_N1
                W0[0], W0[1] = w_e, w_de
            w0 = w0 + grad
            self.w0[0] = w0
        net = (0 + w_e * e0) + w_de * e1 + w0                       # u = g(W(k+1) e_t + w_0(k+1))
        u = u_max * tanh(net / u_max) if tanh_act else net
        if u_min > u:                                               # min(max(u, u_min), u_max)
            u = u_min
        if u_max < u:
            u = u_max
        self.sigma, self.sigma_dot, self.s, self.u = [sigma], [sigma_dot], [s], [u]
        self.E = 0.5 * (0 + s * s)
        self.k += 1
        return self.u

    def _step_pair(self, e_t: Sequence[float]) -> list[float]:
        """:meth:`_step_general` for two outputs and ``e_t = [e_x, e_x_dot, e_F]``, written out.

        The same operations in the same order (sums start at 0 and run left to right),
        so the same numbers to the last bit.
        """
        e0, e1, e2 = e_t
        (G00, G01, G02, G10, G11, G12, D00, D01, D10, D11, inv_N0, inv_N1, inv_N2,
         outputs) = self._pair_constants
        mu, tanh_act, anti_windup, robust, adapt = self._options
        sigma0 = ((0 + G00 * e0) + G01 * e1) + G02 * e2             # sigma = G e_t
        sigma1 = ((0 + G10 * e0) + G11 * e1) + G12 * e2
        if self.k == 0:
            sd0 = sd1 = 0.0
        else:
            inv_Ts = self._inv_Ts
            prev0, prev1 = self.sigma
            sd0, sd1 = (sigma0 - prev0) * inv_Ts, (sigma1 - prev1) * inv_Ts
        s0 = sd0 + ((0 + D00 * sigma0) + D01 * sigma1)              # s = sigma_dot + D sigma
        s1 = sd1 + ((0 + D10 * sigma0) + D11 * sigma1)
        if mu:
            norm = sqrt((0 + sigma0 * sigma0) + sigma1 * sigma1)
            if norm > 0.0:
                s0, s1 = s0 + mu * sigma0 / norm, s1 + mu * sigma1 / norm
        W, w0s = self.W, self.w0
        u = [0.0, 0.0]
        for i, GB0i, GB1i, eta, u_min, u_max, dead_zone, lk, lk_bias in outputs:
            Wi = W[i]
            wa, wb, wc = Wi
            grad = eta * ((0 + s0 * GB0i) + s1 * GB1i)              # eta_i s^T GB_i
            w0 = w0s[i]
            if tanh_act:                                            # g' at the net input before the update
                t = tanh((((0 + wa * e0) + wb * e1) + wc * e2 + w0) / u_max)
                grad *= 1.0 - t * t
            elif anti_windup:                                       # _unwound
                net = ((0 + wa * e0) + wb * e1) + wc * e2 + w0
                if (grad > 0.0 and net >= u_max) or (grad < 0.0 and net <= u_min):
                    grad = 0.0
            if robust:                                              # _robust_update
                if not abs(s0 if i == 0 else s1) < dead_zone:
                    if adapt:
                        wa += grad * e0 * inv_N0 - lk * wa
                        wb += grad * e1 * inv_N1 - lk * wb
                        wc += grad * e2 * inv_N2 - lk * wc
                        Wi[0], Wi[1], Wi[2] = wa, wb, wc
                    w0 = w0 + grad - lk_bias * w0
                    w0s[i] = w0
            else:
                if adapt:
                    wa += grad * e0 * inv_N0
                    wb += grad * e1 * inv_N1
                    wc += grad * e2 * inv_N2
                    Wi[0], Wi[1], Wi[2] = wa, wb, wc
                w0 = w0 + grad
                w0s[i] = w0
            net = ((0 + wa * e0) + wb * e1) + wc * e2 + w0          # u_i = g(W_i(k+1) e_t + w_i0(k+1))
            ui = u_max * tanh(net / u_max) if tanh_act else net
            if u_min > ui:                                          # min(max(u_i, u_min), u_max)
                ui = u_min
            if u_max < ui:
                ui = u_max
            u[i] = ui
        self.sigma, self.sigma_dot, self.s, self.u = [sigma0, sigma1], [sd0, sd1], [s0, s1], u
        self.E = 0.5 * ((0 + s0 * s0) + s1 * s1)
        self.k += 1
        return u

    def _step_general(self, e_t: Sequence[float]) -> list[float]:
        # explicit loops (sums start at 0 and run left to right, as sum() would): no generators
        m, G, W, w0 = self.m, self.G, self.W, self.w0
        rows = range(m)
        sigma = []
        for Gi in G:
            acc = 0
            for g, e in zip(Gi, e_t):
                acc += g * e
            sigma.append(acc)
        if self.k == 0:
            sigma_dot = [0.0] * m
        else:
            inv_Ts = 1.0 / self.Ts
            prev = self.sigma
            sigma_dot = [(sigma[i] - prev[i]) * inv_Ts for i in rows]
        s = []
        for i, Di in enumerate(self.D):
            acc = 0
            for d, sg in zip(Di, sigma):
                acc += d * sg
            s.append(sigma_dot[i] + acc)
        if self.mu:
            acc = 0
            for x in sigma:
                acc += x * x
            norm = sqrt(acc)
            if norm > 0.0:
                s = [s[i] + self.mu * sigma[i] / norm for i in rows]
        GB, eta, adapt, inv_N2 = self.GB, self.eta, self.adapt_e_weights, self._inv_N2
        tanh_act = self.activation == "tanh"
        u_min, u_max = self.u_min, self.u_max
        u = [0.0] * m
        for i in rows:
            acc = 0
            for j in rows:
                acc += s[j] * GB[j][i]
            grad = eta[i] * acc                                   # eta_i s^T GB_i
            Wi = W[i]
            if tanh_act:
                net = 0
                for w, e in zip(Wi, e_t):
                    net += w * e
                t = tanh((net + w0[i]) / u_max[i])
                grad *= 1.0 - t * t
            elif self.anti_windup:
                grad = self._unwound(i, Wi, e_t, grad)
            if self._robust:
                self._robust_update(i, Wi, e_t, grad, s[i])
            else:
                if adapt:
                    for j, e in enumerate(e_t):
                        Wi[j] += grad * e * inv_N2[j]
                w0[i] += grad
            net = 0
            for w, e in zip(Wi, e_t):
                net += w * e
            net = net + w0[i]
            ui = u_max[i] * tanh(net / u_max[i]) if tanh_act else net
            u[i] = min(max(ui, u_min[i]), u_max[i])
        self.sigma, self.sigma_dot, self.s, self.u = sigma, sigma_dot, s, u
        acc = 0
        for x in s:
            acc += x * x
        self.E = 0.5 * acc
        self.k += 1
        return u

    def _robust_update(self, i: int, Wi: list, e_t: Sequence[float], grad: float, s_i: float) -> float:
        """Output i's update with dead zone and leakage (only when one of them is on)."""
        if abs(s_i) < self.dead_zone[i]:
            return self.w0[i]
        if self.adapt_e_weights:
            lk = self.leak[i] * self.Ts
            inv_N2 = self._inv_N2
            for j, e in enumerate(e_t):
                Wi[j] += grad * e * inv_N2[j] - lk * Wi[j]
        w0 = self.w0[i] + grad - self.leak_bias[i] * self.Ts * self.w0[i]
        self.w0[i] = w0
        return w0

    def _unwound(self, i: int, Wi: list, e_t: Sequence[float], grad: float) -> float:
        """Anti-windup: 0 where output i is at a limit and ``grad`` would push it further out.

        The gradient step changes the net input by ``grad (1 + sum_j e_tj^2 / N_j^2)``
        (``grad`` alone with the e-weights frozen): always the sign of ``grad``.
        """
        net = 0
        for w, e in zip(Wi, e_t):
            net += w * e
        net = net + self.w0[i]
        if (grad > 0.0 and net >= self.u_max[i]) or (grad < 0.0 and net <= self.u_min[i]):
            return 0.0
        return grad

    def get_state(self) -> list[float]:
        """Everything the next samples depend on, as a flat list of floats."""
        flat = [float(self.k)]
        for row in self.W:
            flat.extend(row)
        flat.extend(self.w0)
        flat.extend(self.sigma)
        flat.extend(self.sigma_dot)
        flat.extend(self.s)
        flat.extend(self.u)
        flat.append(self.E)
        return flat

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a state from :meth:`get_state`."""
        m, n = self.m, self.n
        expected = 1 + m * n + 5 * m + 1
        if len(state) != expected:
            raise ValueError(f"state has {len(state)} values: expected {expected}")
        it = iter(state)
        self.k = int(next(it))
        self.W = [[float(next(it)) for _ in range(n)] for _ in range(m)]
        take = lambda: [float(next(it)) for _ in range(m)]  # noqa: E731
        self.w0, self.sigma, self.sigma_dot, self.s, self.u = take(), take(), take(), take(), take()
        self.E = float(next(it))


class VelocityEstimator:
    """Speed from a sampled position: backward difference, optional first-order low-pass.

    ``v_raw(k) = (y(k) - y(k-1)) / Ts`` (0 at the first sample); with a cut-off
    ``f_c > 0`` [Hz], ``v(k) = a v(k-1) + (1 - a) v_raw(k)``, ``a = exp(-2 pi f_c Ts)``.
    """

    def __init__(self, Ts: float, f_c: float = 0.0):
        if not (isfinite(Ts) and Ts > 0):
            raise ValueError(f"Ts = {Ts!r} s is out of range: must be finite and > 0")
        if not (isfinite(f_c) and f_c >= 0):
            raise ValueError(f"f_velocity = {f_c!r} Hz is out of range: must be >= 0 (0 = no filter)")
        self.Ts = float(Ts)
        self.a = math.exp(-2.0 * math.pi * f_c * Ts) if f_c > 0 else 0.0
        self._one_minus_a = 1.0 - self.a
        self.reset()

    def reset(self) -> None:
        self.y_prev = 0.0
        self.v = 0.0
        self.started = False

    def step(self, y: float) -> float:
        """Speed estimate at this sample [units of y per second]."""
        v_raw = (y - self.y_prev) / self.Ts if self.started else 0.0
        self.v = self.a * self.v + self._one_minus_a * v_raw
        self.y_prev = y
        self.started = True
        return self.v

    def get_state(self) -> list[float]:
        return [self.y_prev, self.v, 1.0 if self.started else 0.0]

    def set_state(self, state: Sequence[float]) -> None:
        self.y_prev, self.v, started = (float(x) for x in state)
        self.started = started != 0.0
