"""Figures of a sweep (``cosim sweep --plot``): each headline metric against each swept parameter.

One PNG per swept parameter, ``sweep-COMPONENT.NAME.png``, a row of two panels per channel
(``e_rms``, ``e_max``), per control (``u_rms``, ``u_tv``) and, for a pulse, overshoot and 2 %
settling time: what a control engineer reads off a sweep. Values are in readable units
(:func:`cosim.analysis.figures.readable`: errors of µm in µm), the x axis is logarithmic where the grid
is geometric (1, 2, 4, 8) or the sample log-uniform, a metric spanning more than two decades
has a log y axis. On a grid the points of one combination of the other grid axes are joined,
one line each; with a random sample (``--sample``) the points are a scatter. Failed or timed-out
runs are left out, and the figure says how many.
"""

from __future__ import annotations

import math
import re
from numbers import Real
from pathlib import Path
from typing import Sequence

import numpy as np

from matplotlib import ticker

from cosim.analysis.figure_parts import add_subtitle, plt, readable

__all__ = ["sweep_figures", "sweep_figure", "headline_metrics", "variable_units", "geometric", "figure_name"]

#: most lines of one panel that get a legend entry each (more: no legend)
MAX_LEGEND = 8


def headline_metrics(experiment) -> list[tuple[tuple[str, str, str], ...]]:
    """Rows of panels, each ``(metric, label, unit)``: per channel its rms and max error, per control
    its rms and total variation, for a pulse the overshoot [%] and 2 % settling time [s]. ``unit`` is
    the column's variable whose unit the metric has (``"%"`` and ``"s"`` are units themselves)."""
    rows = []
    for ch in experiment.channels:
        unit = ch.unit or f"@{ch.output}"
        rows.append(((f"{ch.label}_rms", f"rms of {ch.label}", unit), (f"{ch.label}_max", f"max |{ch.label}|", unit)))
    for label, col in experiment.controls:
        rows.append(((f"{label}_rms", f"rms of {label}", f"@{col}"),
                     (f"{label}_tv", f"total variation of {label}", f"@{col}")))
    if experiment.step_response is not None:
        rows.append((("overshoot", "overshoot", "%"), ("settling_time_2pct", "2 % settling time", "s")))
    return rows


def variable_units(experiment, fmu_dir=None) -> dict[str, str]:
    """``{COMPONENT.NAME: unit}`` of every variable of the experiment's FMUs that declares one."""
    from fmpy import read_model_description

    from cosim.fmus.build import resolve_fmus
    from cosim.fmus.sources import DEFAULT_OUT

    paths = resolve_fmus(sorted(set(experiment.fmus.values())), fmu_dir or DEFAULT_OUT)
    units: dict[str, str] = {}
    for comp, fmu in experiment.fmus.items():
        for v in read_model_description(str(paths[fmu])).modelVariables:
            unit = getattr(v, "unit", None) or getattr(getattr(v, "declaredType", None), "unit", None)
            if unit:
                units[f"{comp}.{v.name}"] = unit
    return units


def geometric(values: Sequence) -> bool:
    """True for three or more distinct positive numbers with one ratio between neighbours (1, 2, 4, 8)."""
    if not all(isinstance(v, Real) and not isinstance(v, bool) for v in values):
        return False
    x = np.unique(np.asarray(values, float))
    if len(x) < 3 or not (np.all(np.isfinite(x)) and x[0] > 0):
        return False
    ratios = x[1:] / x[:-1]
    return bool(np.allclose(ratios, ratios[0], rtol=1e-6))


def figure_name(parameter: str) -> str:
    """``sweep-BeltDrive.m_load.png``: the figure of one swept parameter (other characters as ``_``)."""
    return "sweep-" + re.sub(r"[^A-Za-z0-9_.+-]", "_", parameter) + ".png"


def _numbers(values) -> bool:
    return all(isinstance(v, Real) and not isinstance(v, bool) and math.isfinite(v) for v in values)


def sweep_figures(rows: Sequence[dict], experiment, axes: dict[str, str], out: str | Path, *,
                  units: dict[str, str] | None = None, log_axes: Sequence[str] = ()) -> dict[str, Path]:
    """Draw the sweep's figures into ``out``; their paths by swept parameter.

    Parameters
    ----------
    rows : sequence of dict
        The sweep's table (:func:`cosim.sweeps.outputs.sweep_rows`).
    experiment : Experiment
        The swept experiment (with the ``--set`` values), for its channels, controls and subtitle.
    axes : dict
        Swept parameter -> ``"grid"`` or ``"sample"``, in the table's order.
    out : path
        Folder the PNGs are written into.
    units : dict, optional
        ``{COMPONENT.NAME: unit}`` (:func:`variable_units`) for the axes' labels.
    log_axes : sequence of str
        Parameters drawn on a log x axis whatever their values (log-uniform samples).

    Raises
    ------
    ValueError
        When there is nothing to draw: no run ended ok, or the experiment has no channel or control.
    """
    out = Path(out)
    files = {}
    for name in axes:
        fig = sweep_figure(rows, experiment, axes, name, units=units, log_axes=log_axes)
        fig.savefig(out / figure_name(name), dpi=110)
        plt.close(fig)
        files[name] = out / figure_name(name)
    return files


def sweep_figure(rows: Sequence[dict], experiment, axes: dict[str, str], name: str, *,
                 units: dict[str, str] | None = None, log_axes: Sequence[str] = ()):
    """The figure of one swept parameter ``name`` (a matplotlib Figure; see :func:`sweep_figures`)."""
    units = units or {}
    panels = [p for row in headline_metrics(experiment) for p in row]
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        raise ValueError(f"none of the {len(rows)} runs ended ok: nothing to draw")
    if not panels:
        raise ValueError("the experiment has no channels, controls or pulse: no metric to draw")
    shown = [p for p in panels if any(_finite(r.get(p[0])) for r in ok)]
    if not shown:
        raise ValueError("no run has a finite headline metric: nothing to draw")
    left_out = len(rows) - len(ok)
    note = f"{left_out} of {len(rows)} runs failed or timed out: not drawn" if left_out else None
    sampled = any(kind == "sample" for kind in axes.values())
    others = [a for a, k in axes.items() if a != name and k == "grid"]
    log_x = name in log_axes or (axes[name] == "grid" and geometric([r[name] for r in rows]))
    return _figure(ok, experiment, name, others, shown, units, log_x, sampled, note)


def _finite(v) -> bool:
    return isinstance(v, Real) and not isinstance(v, bool) and math.isfinite(v)


def _unit(spec: str, units: dict[str, str]) -> str:
    return units.get(spec[1:], "") if spec.startswith("@") else spec


def _figure(ok, experiment, name, others, panels, units, log_x, sampled, note):
    ncols = 2
    nrows = math.ceil(len(panels) / ncols)
    fig, grid = plt.subplots(nrows, ncols, figsize=(10, 2.9 * nrows + 0.9), squeeze=False)
    xs = [r[name] for r in ok]
    numeric = _numbers(xs)
    if numeric:
        kx, xunit = readable(np.asarray(xs, float), units.get(name, ""))
        position = {v: kx * float(v) for v in xs}
    else:                                               # true/false, a shape's name: one place each
        kx, xunit = 1.0, units.get(name, "")
        position = {v: float(i) for i, v in enumerate(dict.fromkeys(xs))}
    groups: dict[tuple, list[dict]] = {}
    for r in ok:
        groups.setdefault(tuple(r[a] for a in others), []).append(r)
    for ax, (metric, label, spec) in zip(grid.flat, panels):
        values = np.asarray([r.get(metric) if _finite(r.get(metric)) else np.nan for r in ok], float)
        ky, yunit = (100.0, "%") if spec == "%" else readable(values[np.isfinite(values)], _unit(spec, units))
        for key, members in groups.items():
            pts = sorted((position[r[name]], ky * r[metric]) for r in members if _finite(r.get(metric)))
            if not pts:
                continue
            x, y = zip(*pts)
            legend = ", ".join(f"{a.split('.')[-1]} = {_short(v)}" + (f" {units[a]}" if units.get(a) else "")
                               for a, v in zip(others, key)) or None
            if sampled:
                ax.plot(x, y, "o", ms=4, alpha=0.8, label=legend)
            else:
                ax.plot(x, y, "o-", ms=4, lw=1.2, label=legend)
        finite = values[np.isfinite(values)]
        if len(finite) and finite.min() > 0 and finite.max() / finite.min() > 100:
            ax.set_yscale("log")
        if log_x and numeric:
            ax.set_xscale("log")
            ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
            ax.xaxis.set_minor_formatter(ticker.NullFormatter())
            ticks = sorted(set(position.values()))
            if not sampled and len(ticks) <= 12:             # a grid: its values as the ticks
                ax.set_xticks(ticks)
        if not numeric:
            ax.set_xticks(list(position.values()), [_short(v) for v in position])
            ax.margins(x=0.15)
        ax.set(xlabel=f"{name}" + (f" [{xunit}]" if xunit else ""),
               ylabel=f"{label}" + (f" [{yunit}]" if yunit else ""), title=f"{metric} against {name.split('.')[-1]}")
        ax.grid(True, which="both", color="0.9", lw=0.6)
        if 1 < len(groups) <= MAX_LEGEND:
            ax.legend(fontsize=7, loc="best")
    for ax in list(grid.flat)[len(panels):]:
        ax.set_visible(False)
    add_subtitle(fig, experiment, prefix=f"sweep of {experiment.name} over {name}" + (f" ({note})" if note else ""))
    fig.tight_layout()
    return fig


def _short(v) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    return f"{v:.4g}" if isinstance(v, float) else str(v)
