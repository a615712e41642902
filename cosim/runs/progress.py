"""What a run prints on the console: its progress bar and the breakdown of a profiled run."""

from __future__ import annotations

import sys
import time

from cosim.master.result import Result

__all__ = ["ProgressBar", "profile_lines"]


def profile_lines(result: Result) -> list[str]:
    """The breakdown of a profiled run: FMI calls per component, recording, master overhead."""
    prof = result.profile
    if not prof:
        return []
    k = max(1, int(prof["steps"]))
    us = lambda seconds: seconds / k * 1e6  # noqa: E731
    comps = list(dict.fromkeys(key.split(".")[0] for key in prof if "." in key))
    lines = ["profile, us per step (timing adds its own cost):"]
    fmi = 0.0
    for comp in comps:
        calls = [prof[f"{comp}.{c}"] for c in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")]
        fmi += sum(calls)
        lines.append(f"  {comp:14s} setReal {us(calls[0]):6.2f}  doStep {us(calls[1]):6.2f}"
                     f"  getReal {us(calls[2]):6.2f}")
    loop = prof["loop"]
    overhead = loop - fmi - prof["recording"]
    lines.append(f"  FMI calls {us(fmi):.2f}, recording {us(prof['recording']):.2f}, master overhead "
                 f"{us(overhead):.2f} ({100 * overhead / loop:.1f} % of {us(loop):.2f})")
    return lines



class ProgressBar:
    """Shows progress on stderr once a run has taken more than ``after`` seconds."""

    def __init__(self, after: float = 2.0, stream=sys.stderr, width: int = 30):
        self.after, self.stream, self.width = after, stream, width
        self.start = time.perf_counter()
        self.shown = False
        self.last_mark = -1

    def __call__(self, t: float, stop: float) -> None:
        elapsed = time.perf_counter() - self.start
        if elapsed < self.after and t < stop:
            return
        if not self.shown and t >= stop:
            return
        frac = min(1.0, t / stop) if stop > 0 else 1.0
        tty = getattr(self.stream, "isatty", lambda: False)()
        if not tty:
            mark = int(frac * 4)
            if mark == self.last_mark:
                return
            self.last_mark = mark
        filled = int(frac * self.width)
        bar = "#" * filled + "-" * (self.width - filled)
        end = "\r" if tty and frac < 1.0 else "\n"
        self.stream.write(f"[{bar}] {100 * frac:5.1f} %  t = {t:.3f} / {stop:.3f} s  {elapsed:.1f} s{end}")
        self.stream.flush()
        self.shown = True
