"""FMU ``AdalineSmc``: the SISO (order 2) sliding-mode neuro-controller of a position loop.

A thin shell over :class:`controller_fmu.smc.SlidingModeNeuroController` with
``e_t = [e, e_dot]``, ``G = [C, 1]``, ``e = y_ref - y`` and
``e_dot = dy_ref - v``, v the backward-difference speed of the measured y
(optionally low-passed at ``f_velocity``). It samples at its own Ts and holds u
in between; a communication step must be a multiple or a divisor of Ts.
Outputs come from the last sample: no direct feed-through within a step.
"""

from __future__ import annotations

from controller_fmu.smc import SlidingModeNeuroController, VelocityEstimator, siso_sliding_row
from controller_fmu.sampled_shell import SISO_INTERFACE, SampledControllerShell
from fmu_runtime.fmu_base import output, parameter


class AdalineSmc(SampledControllerShell):
    """SISO ADALINE sliding-mode controller (paper eqs. 8, 27-31)."""

    description = "ADALINE sliding-mode neuro-controller, SISO position loop (Yildiz, Sabanovic, Abidi 2007)"
    variables = (
        parameter("C", 10.0, "1/s", "sliding line sigma = e_dot + C e", min=0.0, min_open=True),
        parameter("D", 200.0, "1/s", "reaching law sigma_dot + D sigma = 0", min=0.0, min_open=True),
        parameter("eta", 1e-5, "A2.s4/m2", "learning rate", min=0.0, min_open=True),
        parameter("GB", 63.0, "m/(A.s2)", "nominal input gain G B = Kt r / J (the only plant knowledge)",
                  min=0.0, min_open=True),
        parameter("Ts", 1e-4, "s", "sampling time", min=0.0, min_open=True),
        parameter("u_max", 6.6, "A", "output limit |u| <= u_max", min=0.0, min_open=True),
        parameter("mu", 0.0, "m/s2", "gain of the discontinuous term mu sigma/|sigma| (eq. 6)", min=0.0),
        parameter("f_velocity", 0.0, "Hz", "cut-off of the low-pass on the speed estimate; 0 = none", min=0.0),
        parameter("activation", 0, "", "0 = linear (paper), 1 = u_max tanh(n/u_max)", min=0, max=1),
        parameter("adapt_e_weights", True, "", "false freezes w_e, w_de: only the bias learns"),
        parameter("leak", 0.0, "1/s", "sigma-modification of w_e, w_de: w_dot = ... - leak w (0 = off)", min=0.0),
        parameter("leak_bias", 0.0, "1/s", "sigma-modification of the bias w_0 (0 = off)", min=0.0),
        parameter("dead_zone", 0.0, "m/s2", "no weight update while |sigma_dot + D sigma| < dead_zone (0 = off)",
                  min=0.0),
        parameter("N_e", 1.0, "m", "input normalisation: the network sees e/N_e; = learning rate eta/N_e^2 "
                  "of w_e (1 = the law as printed)", min=0.0, min_open=True),
        parameter("N_de", 1.0, "m/s", "input normalisation: the network sees e_dot/N_de; = learning rate "
                  "eta/N_de^2 of w_de (1 = the law as printed)", min=0.0, min_open=True),
        parameter("anti_windup", False, "", "true: no weight step that drives u further into its limit"),
        parameter("w_e_init", 0.0, "A/m", "initial w_e"),
        parameter("w_de_init", 0.0, "A.s/m", "initial w_de"),
        parameter("w_0_init", 0.0, "A", "initial w_0"),
    ) + SISO_INTERFACE + (
        output("sigma", 0.0, "m/s", "sliding function sigma = e_dot + C e"),
        output("sigma_dot", 0.0, "m/s2", "backward difference of sigma"),
        output("E", 0.0, "m2/s4", "cost 1/2 (sigma_dot + D sigma)^2"),
        output("w_e", 0.0, "A/m", "weight of e"),
        output("w_de", 0.0, "A.s/m", "weight of e_dot"),
        output("w_0", 0.0, "A", "bias weight"),
        output("e", 0.0, "m", "position error the controller sees"),
        output("de", 0.0, "m/s", "speed error the controller sees"),
    )

    def build(self):
        self.law = SlidingModeNeuroController(
            [siso_sliding_row(2, self.C)], self.GB, self.D, self.eta, self.Ts,
            mu=self.mu, activation=("linear", "tanh")[self.activation],
            u_min=-self.u_max, u_max=self.u_max,
            w_init=[[self.w_e_init, self.w_de_init]], w0_init=[self.w_0_init],
            adapt_e_weights=self.adapt_e_weights, leak=self.leak, leak_bias=self.leak_bias,
            dead_zone=self.dead_zone, e_scale=[self.N_e, self.N_de], anti_windup=self.anti_windup)
        self.velocity = VelocityEstimator(self.Ts, self.f_velocity)
        self.w_e, self.w_de, self.w_0 = self.w_e_init, self.w_de_init, self.w_0_init

    def sample(self):
        """One controller sample from the current inputs."""
        y = self.y
        e = self.y_ref - y
        de = self.dy_ref - self.velocity.step(y)
        law = self.law
        self.u = law.step((e, de))[0]
        self.e, self.de = e, de
        self.sigma, self.sigma_dot, self.E = law.sigma[0], law.sigma_dot[0], law.E
        (self.w_e, self.w_de), self.w_0 = law.W[0], law.w0[0]
