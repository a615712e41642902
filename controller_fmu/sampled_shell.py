"""FMI shell shared by the controller FMUs: a law sampled at its own Ts, held in between."""

from __future__ import annotations

from cosim.fmu_base import FmuShell, SampleClock


class SampledControllerShell(FmuShell):
    """A controller FMU that computes :meth:`sample` at each instant t0 + k Ts.

    Subclasses build ``self.law`` (a :class:`controller_fmu.smc.SlidingModeNeuroController`)
    and ``self.velocity`` (a :class:`controller_fmu.smc.VelocityEstimator`) in
    :meth:`build`, and write outputs in :meth:`sample`. Inputs are held over a
    communication step; outputs come from the last sample (no direct feed-through).
    """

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
