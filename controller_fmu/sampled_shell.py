"""FMI shell shared by the controller FMUs: a law sampled at its own Ts, held in between."""

from __future__ import annotations

from fmu_runtime.fmu_base import FmuShell, SampleClock, input_, output

#: The interface every SISO position controller shares (AdalineSmc and its baselines):
#: swap one for another and the connections stay.
SISO_INTERFACE = (
        input_("y_ref", 0.0, "m", "position reference"),
        input_("dy_ref", 0.0, "m/s", "analytic derivative of the reference"),
        input_("y", 0.0, "m", "measured position"),
        output("u", 0.0, "A", "control: current command"),
)

#: The interface every position-and-force controller shares (MadalineSmc and its baselines).
MIMO_INTERFACE = (
        input_("x_ref", 0.0, "m", "PD-1 position reference"),
        input_("dx_ref", 0.0, "m/s", "analytic derivative of the position reference"),
        input_("x", 0.0, "m", "measured PD-1 position"),
        input_("F_ref", 0.0, "N", "force reference"),
        input_("F", 0.0, "N", "measured load-cell force"),
        output("V1", 0.0, "V", "voltage command of PD-1"),
        output("V2", 0.0, "V", "voltage command of PD-2"),
)


class SampledControllerShell(FmuShell):
    """A controller FMU that computes :meth:`sample` at each instant t0 + k Ts.

    Subclasses build ``self.law`` (a :class:`controller_fmu.smc.SlidingModeNeuroController`)
    and ``self.velocity`` (a :class:`controller_fmu.smc.VelocityEstimator`) in
    :meth:`build`, and write outputs in :meth:`sample`. Inputs are held over a
    communication step; outputs come from the last sample (no direct feed-through).
    """

    #: the parameter that is the sample period [s]: the FMI 3.0 clocked build (``cosim build --fmi 3
    #: --sample-clock``) declares the sample instants as an input Clock with this interval
    sample_period = "Ts"

    def build(self) -> None:
        raise NotImplementedError

    def sample(self) -> None:
        raise NotImplementedError

    def initialize(self):
        self.build()
        self.clock = SampleClock(self.Ts, self._t0)

    def step(self, t, h):
        for _ in range(self.clock.samples(t, h)):
            self.sample()

    def get_internal_state(self):
        return [self.law.get_state(), self.velocity.get_state(), self.clock.next_k]

    def set_internal_state(self, state):
        law, velocity, next_k = state
        self.law.set_state(law)
        self.velocity.set_state(velocity)
        self.clock.next_k = int(next_k)
