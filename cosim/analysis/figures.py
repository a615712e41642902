"""Figures of a run, like the paper's (PNG, SI axes scaled to readable units).

A title names a paper figure only for the experiment that figure shows (:data:`PAPER_FIGURES`):
the belt-pulse run's tracking panels are not figs. 5-11, which are the sigmoid's. Every
figure carries a subtitle with the experiment's name and the parameters that differ from
the built-in experiment of that name (:func:`subtitle`). Control signals are drawn raw
(faint) with a display-only low-passed overlay (:func:`display_lowpass`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.analysis.figure_parts import (DISPLAY_CUTOFF_HZ, PAPER_FIGURES, add_subtitle, base_name, display_lowpass,
                                encoder_count, overrides, overrides_text, paper_title, plot_control, plt, readable,
                                save_figure, step_window, subtitle)

__all__ = ["draw_figures", "generic_figures", "readable", "FIGURE_KINDS", "PAPER_FIGURES", "base_name", "paper_title", "overrides", "overrides_text",
           "subtitle", "add_subtitle", "encoder_count", "step_window", "display_lowpass", "plot_control",
           "DISPLAY_CUTOFF_HZ"]


def _belt(run, out: Path) -> dict[str, Path]:
    r, exp = run.result, run.experiment
    t = r.time
    y_ref, y = r["Trajectory.y"], r["BeltDrive.y_true"]
    dy_ref, dy = r["Trajectory.dy"], r["BeltDrive.dy_true"]
    e, de = y_ref - y, dy_ref - dy
    files = {}
    name = exp.name

    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    ax = axes[0, 0]
    ax.plot(t, y_ref * 1e3, "k--", lw=1.2, label="reference")
    ax.plot(t, y * 1e3, lw=1.0, label="motor r·θ")
    ax.set(xlabel="time [s]", ylabel="position [mm]", title=paper_title("Position tracking", name, "position"))
    ax.legend()
    ax = axes[0, 1]
    ax.plot(t, e * 1e6, lw=0.8)
    count, cpr = encoder_count(exp.parameters)
    ax.axhspan(-count * 1e6, count * 1e6, color="0.85", label=f"±1 encoder count ({cpr} counts/rev)")
    ax.set(xlabel="time [s]", ylabel="error [µm]", title=paper_title("Position tracking error", name, "error"))
    ax.legend(loc="upper right")
    ax = axes[1, 0]
    ax.plot(t, dy_ref, "k--", lw=1.2, label="reference")
    ax.plot(t, dy, lw=0.8, label="motor r·ω")
    ax.set(xlabel="time [s]", ylabel="velocity [m/s]", title=paper_title("Velocity tracking", name, "velocity"))
    ax.legend()
    ax = axes[1, 1]
    plot_control(ax, t, r["AdalineSmc.u"], "u")
    ax.set(xlabel="time [s]", ylabel="current command u [A]", title=paper_title("Control input", name, "control"))
    ax.legend(loc="upper right", fontsize=8)
    add_subtitle(fig, exp)
    files["tracking"] = save_figure(fig, out / f"{name}-tracking.png")

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, (col, label, unit, panel) in zip(axes, (("AdalineSmc.w_e", "w1 = w_e", "A/m", "w1"),
                                                   ("AdalineSmc.w_de", "w2 = w_de", "A·s/m", "w2"),
                                                   ("AdalineSmc.w_0", "w3 = w_0 (bias)", "A", "w3"))):
        ax.plot(t, r[col], lw=0.8)
        ax.set(ylabel=f"{label} [{unit}]")
        fig_no = PAPER_FIGURES.get(base_name(name), {}).get(panel)
        if fig_no:
            ax.text(0.99, 0.95, fig_no, transform=ax.transAxes, ha="right", va="top", fontsize=8, color="0.4")
    axes[0].set_title(paper_title("Time evolution of the weights", name, "weights"))
    axes[-1].set(xlabel="time [s]")
    add_subtitle(fig, exp)
    files["weights"] = save_figure(fig, out / f"{name}-weights.png")

    if exp.step_response is not None:
        spec = exp.step_response
        C = spec.sliding_C(exp.parameters)
        A = spec.amplitude
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        ax = axes[0]
        t0, t1, settled = step_window(spec, run.metrics)
        win = (t >= t0) & (t <= t1)
        ax.axhspan((A - 0.02 * abs(A)) * 1e3, (A + 0.02 * abs(A)) * 1e3, color="0.88", zorder=0,
                   label="±2 % of the step")
        ax.plot(t[win], y_ref[win] * 1e3, "k--", lw=1.2, label="reference")
        ax.plot(t[win], y[win] * 1e3, lw=1.0, label="motor r·θ")
        if settled is not None:
            ax.axvline(settled, color="C3", ls=":", lw=1.0,
                       label=f"settled (2 %) {1e3 * (settled - spec.t_on):.0f} ms after the step")
        else:
            ax.text(0.98, 0.04, "not settled within 2 % in this window", transform=ax.transAxes, ha="right",
                    fontsize=8, color="C3")
        if len(t):
            ax.set_xlim(t0, min(t1, max(float(t[-1]), t0 + 1e-3)))
        ax.set(xlabel="time [s]", ylabel="position [mm]", title=paper_title("Step transient", name, "step"))
        ax.legend(loc="lower right", fontsize=8)
        ax = axes[1]
        on = (t > spec.t_on) & (t < spec.t_off)
        ax.plot(e[on] * 1e3, de[on] * 1e3, lw=0.8, label="trajectory")
        lim = np.array([0.0, max(1e-9, np.max(np.abs(e[on])) if on.any() else 0.0)]) * 1e3
        ax.plot(lim, -C * lim, "k--", lw=1.0, label=f"σ = 0 (ė = −{C:g} e)")
        ax.set(xlabel="e [mm]", ylabel="ė [mm/s]", title=paper_title("Phase plane", name, "phase"))
        ax.legend()
        add_subtitle(fig, exp)
        files["step"] = save_figure(fig, out / f"{name}-step.png")
    return files


def _unit(run, column: str, fallback: str = "") -> str:
    unit = (run.columns.get(column) or {}).get("unit", "") if getattr(run, "columns", None) else ""
    return unit or fallback


def generic_figures(run, out: Path) -> dict[str, Path]:
    """Figures of any experiment from its channels, controls and weights (SI units of the FMUs).

    ``NAME-tracking.png``: per channel, the reference with the output, and the error; ``NAME-signals.png``:
    every control (raw, with the display low-pass) and every weight. A figure with nothing to draw
    is left out.
    """
    exp, r, name = run.experiment, run.result, run.experiment.name
    t = r.time
    files: dict[str, Path] = {}
    if exp.channels:
        fig, axes = plt.subplots(len(exp.channels), 2, figsize=(11, 3.2 * len(exp.channels) + 0.6), squeeze=False)
        for row, ch in zip(axes, exp.channels):
            unit = ch.unit or _unit(run, ch.output)
            ref, y = np.asarray(r[ch.reference], float), np.asarray(r[ch.output], float)
            k, shown = readable(np.concatenate([ref, y]), unit)
            row[0].plot(t, k * ref, "k--", lw=1.2, label=f"reference {ch.reference}")
            row[0].plot(t, k * y, lw=0.9, label=f"output {ch.output}")
            row[0].set(xlabel="time [s]", ylabel=f"{ch.output}" + (f" [{shown}]" if shown else ""),
                       title=f"Tracking: {ch.output}")
            row[0].legend(loc="best", fontsize=8)
            err = ref - y
            k, shown = readable(err, unit)
            row[1].plot(t, k * err, lw=0.8)
            row[1].set(xlabel="time [s]", ylabel=f"{ch.label} = reference - output" + (f" [{shown}]" if shown else ""),
                       title=f"Tracking error {ch.label}")
            if exp.t_metrics > 0:
                for ax in row:
                    ax.axvline(exp.t_metrics, color="0.6", ls=":", lw=1.0)
        add_subtitle(fig, exp)
        files["tracking"] = save_figure(fig, out / f"{name}-tracking.png")
    panels = [("control", label, col) for label, col in exp.controls] + \
             [("weight", label, col) for label, col in exp.weights]
    if panels:
        fig, axes = plt.subplots(len(panels), 1, figsize=(8, 1.9 * len(panels) + 0.8), sharex=True, squeeze=False)
        for ax, (kind, label, col) in zip(axes[:, 0], panels):
            values = np.asarray(r[col], float)
            k, unit = readable(values, _unit(run, col))
            if kind == "control":
                plot_control(ax, t, k * values, label)
                ax.legend(loc="upper right", fontsize=7)
            else:
                ax.plot(t, k * values, lw=0.8)
            ax.set(ylabel=f"{label}" + (f" [{unit}]" if unit else ""))
        axes[0, 0].set_title("Controls and weights")
        axes[-1, 0].set(xlabel="time [s]")
        add_subtitle(fig, exp)
        files["signals"] = save_figure(fig, out / f"{name}-signals.png")
    return files


#: figure kinds of an experiment (its ``figures``): the paper's rigs, and any experiment
FIGURE_KINDS = ("belt", "piezo", "generic")


def draw_figures(run, out: Path | str) -> dict[str, Path]:
    """Write the experiment's figures into ``out``; returns their paths by kind."""
    out = Path(out)
    kind = run.experiment.figures
    if kind == "belt":
        return _belt(run, out)
    if kind == "piezo":
        from cosim.analysis.figures_piezo import piezo_figures
        return piezo_figures(run, out)
    if kind == "generic":
        return generic_figures(run, out)
    raise ValueError(f"unknown figure kind {kind!r}: the kinds are {', '.join(FIGURE_KINDS)}")
