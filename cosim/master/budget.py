"""How much a run may record: the memory budget and the rows kept per output interval."""

from __future__ import annotations

import math

from cosim.errors import ConfigurationError


#: the most memory a run's recording may take [bytes]; None: half of the available memory
RECORDING_BUDGET: int | None = None


def recording_budget() -> tuple[int, str]:
    """The bytes a run's recording may take, and what they are: :data:`RECORDING_BUDGET` if set,
    else half of MemAvailable in /proc/meminfo (4 GiB where that cannot be read)."""
    if RECORDING_BUDGET is not None:
        return int(RECORDING_BUDGET), "the recording budget"
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024 // 2, "half of the available memory"
    except (OSError, ValueError, IndexError):
        pass
    return 4 << 30, "the recording budget"


def _bytes(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.0f} bytes" if unit == "bytes" else f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"


def record_every_for(output_interval: float, step: float) -> int:
    """The ``record_every`` of an output interval [s] (fmpy's convention: a row every T seconds).

    T must be a whole multiple of the communication step; else ConfigurationError.
    """
    if isinstance(output_interval, bool) or not (isinstance(output_interval, (int, float))
                                                 and math.isfinite(output_interval) and output_interval > 0):
        raise ConfigurationError(f"output interval {output_interval!r} s: must be a finite number > 0")
    ratio = output_interval / step
    if not math.isfinite(ratio):
        raise ConfigurationError(f"output interval {output_interval!r} s is more steps of {step!r} s than a number "
                                 "can hold: give a shorter interval")
    k = round(ratio)
    if k < 1 or abs(k * step - output_interval) > 1e-9 * output_interval:
        lower = max(1, math.floor(output_interval / step))
        raise ConfigurationError(f"output interval {output_interval!r} s is not a whole multiple of the step "
                                 f"{step!r} s: give e.g. {lower * step:.6g} or {(lower + 1) * step:.6g} s")
    return k
