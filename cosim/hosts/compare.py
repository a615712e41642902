"""Comparing two results signal by signal: our master's against another host's, or two runs."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from cosim.master.result import Result

__all__ = ["max_abs_diff"]


def max_abs_diff(a: Result, b: Result, names: Sequence[str] | None = None) -> dict[str, float]:
    """Largest ``|a - b|`` per signal over all rows.

    Raises ValueError if the two results have different rows or times (more than
    1e-9 s apart) or lack a name.
    """
    if len(a) != len(b):
        raise ValueError(f"results have {len(a)} and {len(b)} rows")
    if len(a) and np.max(np.abs(a.time - b.time)) > 1e-9:
        raise ValueError("results have different times")
    names = list(names) if names is not None else [n for n in a.names if n in b]
    out = {}
    for n in names:
        d = np.abs(a[n] - b[n])
        out[n] = float(np.max(d)) if len(d) else 0.0
        if len(d) and not np.all(np.isfinite(d)):
            out[n] = math.inf
    return out
