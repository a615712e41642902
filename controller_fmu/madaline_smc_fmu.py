"""FMU ``MadalineSmc``: the MIMO sliding-mode neuro-controller (position and force).

The same law as ``AdalineSmc`` (:class:`controller_fmu.smc.SlidingModeNeuroController`)
with m = 2 outputs and ``e_t = [e_x, e_x_dot, e_F]``:
``sigma_x = e_x_dot + C e_x`` (PD-1's position, V1) and ``sigma_F = e_F``
(the load-cell force, V2), ``e_x = x_ref - x``, ``e_F = F_ref - F``,
``e_x_dot = dx_ref - v`` with v the backward-difference speed of the measured x.
GB is the nominal 2 x 2 ``G B``: column 1 is the effect of V1, column 2 of V2;
per-channel learning rates eta_x, eta_F are the same as scaling those columns.
With ``m = 1`` only the position channel runs (e_t = [e_x, e_x_dot], output V1):
then it is exactly ``AdalineSmc``.
"""

from __future__ import annotations

from controller_fmu.smc import SlidingModeNeuroController, VelocityEstimator, sliding_matrix
from controller_fmu.sampled_shell import MIMO_INTERFACE, SampledControllerShell
from fmu_runtime.fmu_base import output, parameter

_WEIGHTS = (("w_x_e", "V/m"), ("w_x_de", "V.s/m"), ("w_x_eF", "V/N"), ("w_x_0", "V"),
            ("w_F_e", "V/m"), ("w_F_de", "V.s/m"), ("w_F_eF", "V/N"), ("w_F_0", "V"))


class MadalineSmc(SampledControllerShell):
    """MADALINE sliding-mode controller: PD-1 position (V1) and load-cell force (V2)."""

    description = "MADALINE sliding-mode neuro-controller, position and force (Yildiz, Sabanovic, Abidi 2007)"
    variables = (
        parameter("m", 2, "1", "controlled channels: 2 = position and force, 1 = position only", min=1, max=2),
        parameter("C", 1e4, "1/s", "position sliding line sigma_x = e_x_dot + C e_x (tuned: docs/how-to/mimo-tuning.md)",
                  min=0.0, min_open=True),
        parameter("D", 400.0, "1/s", "reaching law sigma_dot + D sigma = 0 (both channels)",
                  min=0.0, min_open=True),
        parameter("eta_x", 5e4, "V2.s2/m2", "learning rate of the position channel (V1); bias path "
                  "K_x = eta_x GB_x / Ts = 175 V.s/m", min=0.0, min_open=True),
        parameter("eta_F", 4.5e-5, "V2.s/N2", "learning rate of the force channel (V2); bias path "
                  "K_F = eta_F GB_F / Ts = 0.81 V/N", min=0.0, min_open=True),
        parameter("GB_x", 0.35e-6, "m/V", "nominal gain of PD-1's position per V1 (symmetry line of the "
                  "hysteresis)", min=0.0, min_open=True),
        parameter("GB_F", 1.8, "N/V", "nominal gain of the force per V2 (symmetry line of the hysteresis)",
                  min=0.0, min_open=True),
        parameter("GB_xV2", 0.0, "m/V", "nominal coupling: position per V2"),
        parameter("GB_FV1", 0.0, "N/V", "nominal coupling: force per V1"),
        parameter("Ts", 1e-4, "s", "sampling time", min=0.0, min_open=True),
        parameter("V_min", -30.0, "V", "lower output limit"),
        parameter("V_max", 150.0, "V", "upper output limit"),
        parameter("mu", 0.0, "1", "gain of the discontinuous term mu sigma/|sigma| (eq. 6)", min=0.0),
        parameter("f_velocity", 0.0, "Hz", "cut-off of the low-pass on the speed estimate; 0 = none", min=0.0),
        parameter("adapt_e_weights", True, "", "false freezes the e-weights: only the biases learn (the "
                  "piezo experiments do: in SI the e_F weights grow with e_F^2 [N2] and diverge)"),
        parameter("leak", 0.0, "1/s", "sigma-modification of the e-weights: w_dot = ... - leak w (0 = off)",
                  min=0.0),
        parameter("leak_bias", 0.0, "1/s", "sigma-modification of the bias weights (0 = off)", min=0.0),
        parameter("dead_zone_x", 0.0, "m/s2", "no update of the V1 weights while |s_x| < dead_zone_x (0 = off)",
                  min=0.0),
        parameter("dead_zone_F", 0.0, "N/s", "no update of the V2 weights while |s_F| < dead_zone_F (0 = off)",
                  min=0.0),
        parameter("N_x", 1.0, "m", "input normalisation: the network sees e_x/N_x; = learning rate "
                  "eta/N_x^2 of the e_x weights (1 = the law as printed)", min=0.0, min_open=True),
        parameter("N_dx", 1.0, "m/s", "input normalisation of e_x_dot (learning rate eta/N_dx^2 of its weights)",
                  min=0.0, min_open=True),
        parameter("N_F", 1.0, "N", "input normalisation of e_F (learning rate eta/N_F^2 of its weights)",
                  min=0.0, min_open=True),
        parameter("anti_windup", False, "", "true: no weight step that drives V1 or V2 further into its limit"),
    ) + MIMO_INTERFACE + (
        output("sigma_x", 0.0, "m/s", "position sliding function"),
        output("sigma_F", 0.0, "N", "force sliding function"),
        output("E", 0.0, "1", "cost 1/2 s^T s (mixed units: (m/s2)^2 + (N/s)^2)"),
        output("e_x", 0.0, "m", "position error the controller sees"),
        output("de_x", 0.0, "m/s", "speed error the controller sees"),
        output("e_F", 0.0, "N", "force error the controller sees"),
    ) + tuple(output(name, 0.0, unit, f"weight {name}") for name, unit in _WEIGHTS)

    def build(self):
        if not self.V_min < self.V_max:
            raise ValueError(f"V_min = {self.V_min!r} V must be < V_max = {self.V_max!r} V")
        m = self.m
        if m == 2:
            G = sliding_matrix((2, 1), self.C)
            GB = [[self.GB_x, self.GB_xV2], [self.GB_FV1, self.GB_F]]
            eta = [self.eta_x, self.eta_F]
            e_scale = [self.N_x, self.N_dx, self.N_F]
        else:
            G, GB, eta = sliding_matrix((2,), self.C), self.GB_x, self.eta_x
            e_scale = [self.N_x, self.N_dx]
        self.law = SlidingModeNeuroController(
            G, GB, self.D, eta, self.Ts, mu=self.mu, u_min=self.V_min, u_max=self.V_max,
            adapt_e_weights=self.adapt_e_weights, leak=self.leak, leak_bias=self.leak_bias,
            dead_zone=[self.dead_zone_x, self.dead_zone_F][:m], e_scale=e_scale, anti_windup=self.anti_windup)
        self.velocity = VelocityEstimator(self.Ts, self.f_velocity)

    def sample(self):
        """One controller sample from the current inputs."""
        x = self.x
        e_x = self.x_ref - x
        de_x = self.dx_ref - self.velocity.step(x)
        law = self.law
        if self.m == 2:
            e_F = self.F_ref - self.F
            self.V1, self.V2 = law.step((e_x, de_x, e_F))
            self.sigma_x, self.sigma_F = law.sigma
            (self.w_x_e, self.w_x_de, self.w_x_eF), (self.w_F_e, self.w_F_de, self.w_F_eF) = law.W
            self.w_x_0, self.w_F_0 = law.w0
            self.e_F = e_F
        else:
            self.V1 = law.step((e_x, de_x))[0]
            self.sigma_x = law.sigma[0]
            self.w_x_e, self.w_x_de = law.W[0]
            self.w_x_0 = law.w0[0]
        self.E, self.e_x, self.de_x = law.E, e_x, de_x
