"""Figure of a pareto study (:mod:`cosim.studies.pareto`): tracking error against control effort."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # noqa: E402

from cosim.analysis.figure_parts import readable  # noqa: E402

__all__ = ["pareto_figure"]

#: effort panels: (row field, axis label)
EFFORTS = (("u_rms", "RMS of u [A]"), ("u_tv", "total variation of u [A]"))


def pareto_figure(rows: Sequence[dict], path: str | Path, *, unit: str = "m", title: str = "") -> Path:
    """``path`` (PNG): e_rms against u_rms (left) and u_tv (right), one line per controller in knob order.

    Rows are those of one condition of :func:`cosim.studies.pareto.pareto_study`. The nominal knob
    (scale 1) has a larger marker, the non-dominated front is drawn as a grey step line through
    the ringed points, failed runs are left out.
    """
    ok = [r for r in rows if r["status"] == "ok" and math.isfinite(r["e_rms"])]
    k, shown = readable([r["e_rms"] for r in ok] or [0.0], unit)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
    for ax, (effort, label) in zip(axes, EFFORTS):
        for c in dict.fromkeys(r["controller"] for r in rows):
            line = sorted((r for r in ok if r["controller"] == c and math.isfinite(r[effort])),
                          key=lambda r: r["knob_value"])
            if not line:
                continue
            knob = line[0]["knob"]
            (h,) = ax.plot([r[effort] for r in line], [k * r["e_rms"] for r in line], "o-", ms=4, lw=1.1,
                           label=f"{c} ({knob} {line[0]['knob_value']:.3g} … {line[-1]['knob_value']:.3g})")
            nominal = [r for r in line if abs(r["scale"] - 1.0) < 1e-9]
            if nominal:
                ax.plot([nominal[0][effort]], [k * nominal[0]["e_rms"]], "o", ms=9, mfc="none", color=h.get_color())
        front = sorted((r for r in ok if r.get(f"front_{effort}")), key=lambda r: r[effort])
        if front:
            ax.plot([r[effort] for r in front], [k * r["e_rms"] for r in front], "s", ms=10, mfc="none",
                    color="0.35", label="non-dominated front")
            ax.step([r[effort] for r in front], [k * r["e_rms"] for r in front], where="post", color="0.6",
                    lw=0.8, zorder=0)
        ax.set(xscale="log", yscale="log", xlabel=label, ylabel=f"e_rms [{shown}]")
        xs = [r[effort] for r in ok if math.isfinite(r[effort]) and r[effort] > 0]
        if xs and np.log10(max(xs) / min(xs)) < 2:         # a narrow range: ticks at 1, 2, 5 of each decade
            ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())      # minor labels would crowd the axis
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title + " (large ring: the nominal gain)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
