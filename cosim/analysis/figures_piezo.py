"""Figures of a piezo-pair run, like the paper's figs. 15-23 (PNG; axes in um, N, V, s).

Titles name a paper figure only where the panel shows it: figs. 15-21 are the sigmoid run's
(piezo-sigmoid), figs. 22-23 the sine run's (piezo-sine; there the position tracking is fig. 22a,
PD-2's position fig. 22b and the force tracking fig. 23, the error and voltage panels are no paper
figure). Voltages are drawn raw (faint) under a display-only low-pass
(:func:`cosim.analysis.figures.plot_control`); every figure has the subtitle of :func:`cosim.analysis.figures.subtitle`.

Every time plot shades the contact hold (``t < t_metrics``) and marks the first contact
(first ``F_true > 0``). Error plots are scaled to the errors after the hold; the larger
errors of the contact phase are clipped there, the hold is shown in the tracking plots.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.analysis.figure_parts import DISPLAY_CUTOFF_HZ, add_subtitle, base_name, display_lowpass, paper_title, plt, save_figure

__all__ = ["piezo_figures"]

UM = 1e6  # m -> um


def _mark(ax, t_hold: float, t_contact: float | None, label: bool = False) -> None:
    """Shade the contact hold [s] and draw the first-contact instant [s]."""
    if t_hold > 0:
        ax.axvspan(0.0, t_hold, color="0.92", zorder=0, label="contact hold" if label else None)
    if t_contact is not None:
        ax.axvline(t_contact, color="0.5", ls=":", lw=1.0, label="first contact" if label else None)
    ax.grid(True, lw=0.4, alpha=0.6)


def _error_limits(ax, t: np.ndarray, e: np.ndarray, t_hold: float) -> None:
    """y-limits from the error after the hold (the hold's transient is clipped)."""
    after = t >= t_hold
    if after.any():
        lim = float(np.max(np.abs(e[after])))
        if lim > 0:
            ax.set_ylim(-1.3 * lim, 1.9 * lim)   # headroom for the legend


def _channel_figure(t, marks, limits, *, scale, unit, quantity, ref, true, meas, labels, titles, command,
                    applied):
    """Three panels for one channel: tracking, error (true and as measured), voltage."""
    t_hold, t_contact = marks
    V_lo, V_hi = limits
    l_ref, l_true, l_meas, l_err, l_cmd = labels
    fig, axes = plt.subplots(3, 1, figsize=(8.5, 9), sharex=True)
    ax = axes[0]
    _mark(ax, t_hold, t_contact, label=True)
    ax.plot(t, ref * scale, "k--", lw=1.3, label=l_ref)
    ax.plot(t, true * scale, lw=1.0, label=l_true)
    ax.set(ylabel=f"{quantity} [{unit}]", title=titles[0])
    ax.legend(loc="upper left", fontsize=9)
    ax = axes[1]
    _mark(ax, t_hold, t_contact)
    ax.plot(t, (ref - meas) * scale, color="0.7", lw=0.5, label=l_meas)
    ax.plot(t, (ref - true) * scale, lw=0.9, label=l_err)
    _error_limits(ax, np.concatenate([t, t]), np.concatenate([ref - true, ref - meas]) * scale, t_hold)
    ax.set(ylabel=f"error [{unit}]", title=titles[1])
    ax.legend(loc="upper left", ncol=2, fontsize=9)
    ax = axes[2]
    _mark(ax, t_hold, t_contact)
    ax.plot(t, command, color="C0", alpha=0.3, lw=0.4, label=f"{l_cmd} (raw)")
    ax.plot(t, display_lowpass(t, command), color="C0", lw=1.1,
            label=f"{l_cmd} low-passed {DISPLAY_CUTOFF_HZ:g} Hz (display only)")
    ax.plot(t, applied, color="C1", lw=0.7, ls="--", label="amplifier output (raw)")
    ax.axhline(V_hi, color="r", lw=0.6, ls=":")
    ax.axhline(V_lo, color="r", lw=0.6, ls=":", label=f"limits {V_lo:g} / {V_hi:g} V")
    ax.set(xlabel="time [s]", ylabel="voltage [V]", title=titles[2])
    ax.legend(loc="lower right", fontsize=8)
    return fig


def piezo_figures(run, out: Path | str) -> dict[str, Path]:
    """Write the figures of a ``piezo-*`` run into ``out``.

    Parameters
    ----------
    run : cosim.runs.run.Run
        A finished run of an experiment with figures kind ``"piezo"``.
    out : path
        Output folder (exists).

    Returns
    -------
    dict of str to Path
        ``position`` (PD-1 tracking, its error, V1; figs. 15-17 of piezo-sigmoid), ``force``
        (force tracking, its error, V2; figs. 18-20), ``pd2`` (PD-2's position; fig. 21),
        ``weights`` (bias weights) and, for a sine reference, ``sine`` (figs. 22-23 of piezo-sine).
    """
    out = Path(out)
    r, exp = run.result, run.experiment
    name, t_hold = exp.name, exp.t_metrics
    t = r.time
    x_ref, x1, x1_meas = r["PositionRef.y"], r["PiezoPair.x1_true"], r["PiezoPair.x1"]
    F_ref, F, F_meas = r["ForceRef.y"], r["PiezoPair.F_true"], r["PiezoPair.F"]
    x2 = r["PiezoPair.x2_true"]
    V1c, V2c = r["MadalineSmc.V1"], r["MadalineSmc.V2"]
    V1, V2 = r["PiezoPair.V1"], r["PiezoPair.V2"]
    touching = np.nonzero(F > 0.0)[0]
    t_contact = float(t[touching[0]]) if len(touching) else None
    V_lo = float(exp.parameters.get("MadalineSmc.V_min", -30.0))
    V_hi = float(exp.parameters.get("MadalineSmc.V_max", 150.0))
    files = {}

    marks = (t_hold, t_contact)
    limits = (V_lo, V_hi)
    def title(text, panel):
        return paper_title(text, name, panel)

    # PD-1 (figs. 15-17 of the sigmoid run)
    fig = _channel_figure(
        t, marks, limits, scale=UM, unit="µm", quantity="position", ref=x_ref, true=x1, meas=x1_meas,
        labels=("reference $x_{1r}$", "PD-1 position $x_1$", "as the strain gauge reads it",
                "true $e_x = x_{1r} - x_1$", "command $V_1$"),
        titles=(title("Position tracking of PD-1", "x_tracking"), title("Tracking error of PD-1", "x_error"),
                title("Control input for PD-1", "V1")), command=V1c, applied=V1)
    add_subtitle(fig, exp)
    files["position"] = save_figure(fig, out / f"{name}-position.png")

    # force (PD-2; figs. 18-20 of the sigmoid run)
    fig = _channel_figure(
        t, marks, limits, scale=1.0, unit="N", quantity="force", ref=F_ref, true=F, meas=F_meas,
        labels=("reference $F_r$", "load-cell force $F$", "as the load cell reads it (noise, drift)",
                "true $e_F = F_r - F$", "command $V_2$"),
        titles=(title("Force tracking", "F_tracking"), title("Force tracking error", "F_error"),
                title("Control input for PD-2", "V2")),
        command=V2c, applied=V2)
    add_subtitle(fig, exp)
    files["force"] = save_figure(fig, out / f"{name}-force.png")

    # PD-2 (fig. 21 of the sigmoid run)
    fig, ax = plt.subplots(figsize=(8.5, 3.8))
    _mark(ax, t_hold, t_contact, label=True)
    ax.plot(t, x2 * UM, lw=1.0, label="PD-2 position $x_2$")
    ax.set(xlabel="time [s]", ylabel="position [µm]", title=title("Position of PD-2", "x2"))
    ax.legend(loc="best", fontsize=9)
    add_subtitle(fig, exp)
    files["pd2"] = save_figure(fig, out / f"{name}-pd2.png")

    # bias weights (the e-weights are recorded too; frozen at 0 in the piezo experiments)
    fig, axes = plt.subplots(2, 1, figsize=(8.5, 5.5), sharex=True)
    for ax, (col, label) in zip(axes, (("MadalineSmc.w_x_0", "$w_{x0}$ (bias of $V_1$)"),
                                       ("MadalineSmc.w_F_0", "$w_{F0}$ (bias of $V_2$)"))):
        _mark(ax, t_hold, t_contact)
        ax.plot(t, r[col], lw=0.9)
        ax.set(ylabel=f"{label} [V]")
    frozen = exp.parameters.get("MadalineSmc.adapt_e_weights") is False
    axes[0].set_title("Bias weights" + (" (e-weights frozen at 0)" if frozen else ""))
    axes[-1].set(xlabel="time [s]")
    add_subtitle(fig, exp)
    files["weights"] = save_figure(fig, out / f"{name}-weights.png")

    if exp.parameters.get("PositionRef.shape") == "sine":
        sine = base_name(name) == "piezo-sine"     # figs. 22-23 are that experiment's
        fig, axes = plt.subplots(3, 1, figsize=(8.5, 9), sharex=True)
        ax = axes[0]
        _mark(ax, t_hold, t_contact, label=True)
        ax.plot(t, x_ref * UM, "k--", lw=1.3, label="reference $x_{1r}$")
        ax.plot(t, x1 * UM, lw=1.0, label="PD-1 position $x_1$")
        ax.set(ylabel="position [µm]", title=title("(a) Position tracking of PD-1", "x_tracking") if sine
               else "(a) Position tracking of PD-1")
        ax.legend(loc="upper left", fontsize=9)
        ax = axes[1]
        _mark(ax, t_hold, t_contact)
        ax.plot(t, x2 * UM, lw=1.0, color="C2", label="PD-2 position $x_2$")
        ax.set(ylabel="position [µm]", title=title("(b) Position of PD-2 producing the force below", "x2") if sine
               else "(b) Position of PD-2 producing the force below")
        ax.legend(loc="lower right", fontsize=9)
        ax = axes[2]
        _mark(ax, t_hold, t_contact)
        ax.plot(t, F_ref, "k--", lw=1.3, label="reference $F_r$")
        ax.plot(t, F, lw=1.0, label="load-cell force $F$")
        ax.set(xlabel="time [s]", ylabel="force [N]", title=title("Force tracking", "F_tracking") if sine
               else "Force tracking")
        ax.legend(loc="upper left", fontsize=9)
        add_subtitle(fig, exp)
        files["sine"] = save_figure(fig, out / f"{name}-figs22-23.png")
    return files
