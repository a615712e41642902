"""FMU ``BoundaryLayerSmcMimo``: the classic boundary-layer SMC for the piezo pair, MadalineSmc's interface.

The piezo stacks are quasi-static at 10 kHz (``docs/how-to/mimo-tuning.md``): the nominal
plant is ``[x, F] = GB [V1, V2] + d`` with MadalineSmc's nominal 2 x 2 GB, relative
degree 0 in V. The classic design therefore applies to the command rate
(:class:`controller_fmu.baselines.RateSmcLaw`): ``sigma = e = [x_ref - x, F_ref - F]``,
``V_dot = GB^-1 (r_dot + k sat(sigma/phi))``, V integrated and clamped to
``[V_min, V_max]`` (the clamp is the anti-windup). ``x_ref_dot`` is the analytic
``dx_ref``; ``F_ref_dot`` the backward difference of ``F_ref`` (the interface carries
no force-reference rate).

Tuning (defaults): ``k/phi = lambda = 1500 rad/s`` per channel (about
1/(3 (tau_a + Ts/2)), tau_a = 0.159 ms: Slotine & Li's bound for actuator lag; the
same lambda as PidMimo). ``k_x = 2e-4 m/s`` and ``k_F = 2000 N/s``: about 1.5 x the
disturbance rates in the sine (position: hysteresis alpha d1 |V1_dot|, gain error
(d1 - GB_x) |V1_dot|, load compliance F_dot/k_p, about 1.2e-4 m/s; force: the
coupling 2.5 N/V x |V1_dot| = 900 N/s plus PD-2's hysteresis and gain error).
"""

from __future__ import annotations

from controller_fmu.baselines import RateSmcLaw
from controller_fmu.sampled_shell import MIMO_INTERFACE, SampledControllerShell
from controller_fmu.smc import VelocityEstimator
from fmu_runtime.fmu_base import output, parameter

LAMBDA = 1500.0   # rad/s
K_X, K_F = 2e-4, 2000.0


class BoundaryLayerSmcMimo(SampledControllerShell):
    """Boundary-layer SMC on the command rate, position (V1) and force (V2) (baseline for MadalineSmc)."""

    description = "Classic boundary-layer sliding-mode controller on the command rate, V_dot = GB^-1 (r_dot + " \
                  "k sat(e/phi)) (baseline for MadalineSmc)"
    variables = (
        parameter("GB_x", 0.35e-6, "m/V", "nominal gain of PD-1's position per V1", min=0.0, min_open=True),
        parameter("GB_F", 1.8, "N/V", "nominal gain of the force per V2", min=0.0, min_open=True),
        parameter("GB_xV2", 0.0, "m/V", "nominal coupling: position per V2"),
        parameter("GB_FV1", 0.0, "N/V", "nominal coupling: force per V1"),
        parameter("k_x", K_X, "m/s", "position switching gain (bound on the disturbance rate)", min=0.0),
        parameter("k_F", K_F, "N/s", "force switching gain (bound on the disturbance rate)", min=0.0),
        parameter("phi_x", K_X / LAMBDA, "m", "position boundary layer (k_x / lambda)", min=0.0, min_open=True),
        parameter("phi_F", K_F / LAMBDA, "N", "force boundary layer (k_F / lambda)", min=0.0, min_open=True),
        parameter("Ts", 1e-4, "s", "sampling time", min=0.0, min_open=True),
        parameter("V_min", -30.0, "V", "lower output limit"),
        parameter("V_max", 150.0, "V", "upper output limit"),
    ) + MIMO_INTERFACE + (
        output("sigma_x", 0.0, "m", "position sliding function sigma_x = e_x"),
        output("sigma_F", 0.0, "N", "force sliding function sigma_F = e_F"),
        output("dF_ref", 0.0, "N/s", "force-reference rate: backward difference of F_ref"),
    )

    def build(self):
        self.law = RateSmcLaw([[self.GB_x, self.GB_xV2], [self.GB_FV1, self.GB_F]], [self.k_x, self.k_F],
                              [self.phi_x, self.phi_F], self.Ts, V_min=self.V_min, V_max=self.V_max)
        # the shell's second estimator: the force reference's rate (a backward difference, no filter)
        self.velocity = VelocityEstimator(self.Ts)

    def sample(self):
        """One controller sample from the current inputs."""
        dF_ref = self.velocity.step(self.F_ref)
        e_x, e_F = self.x_ref - self.x, self.F_ref - self.F
        self.V1, self.V2 = self.law.step((e_x, e_F), (self.dx_ref, dF_ref))
        self.sigma_x, self.sigma_F, self.dF_ref = e_x, e_F, dF_ref
