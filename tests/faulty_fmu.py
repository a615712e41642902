"""A test FMU that fails on purpose: its step raises from ``t_fail`` on, which is fmi2Error."""

from __future__ import annotations

from fmu_runtime.fmu_base import FmuShell, input_, output, parameter


class Faulty(FmuShell):
    """Doubles its input until t_fail, then reports an error."""

    variables = (
        parameter("t_fail", 0.05, "s", "time of the failure"),
        input_("u", 0.0, "", "input"),
        output("y", 0.0, "", "2 u"),
    )

    def step(self, t, h):
        if t >= self.t_fail - 1e-12:
            raise RuntimeError(f"simulated sensor fault at t = {t:.4f} s")
        self.y = 2.0 * self.u
