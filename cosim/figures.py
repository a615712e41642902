"""Figures of a run, like the paper's (PNG, SI axes scaled to readable units)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["draw_figures"]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
    ax.set(xlabel="time [s]", ylabel="position [mm]", title="Position tracking (fig. 5)")
    ax.legend()
    ax = axes[0, 1]
    ax.plot(t, e * 1e6, lw=0.8)
    count = 2 * np.pi * 0.0105 / 16384 * 1e6
    ax.axhspan(-count, count, color="0.85", label="±1 encoder count")
    ax.set(xlabel="time [s]", ylabel="error [µm]", title="Position tracking error (fig. 6)")
    ax.legend(loc="upper right")
    ax = axes[1, 0]
    ax.plot(t, dy_ref, "k--", lw=1.2, label="reference")
    ax.plot(t, dy, lw=0.8, label="motor r·ω")
    ax.set(xlabel="time [s]", ylabel="velocity [m/s]", title="Velocity tracking (fig. 7)")
    ax.legend()
    ax = axes[1, 1]
    ax.plot(t, r["AdalineSmc.u"], lw=0.6)
    ax.set(xlabel="time [s]", ylabel="current command u [A]", title="Control input (fig. 8)")
    files["tracking"] = _save(fig, out / f"{name}-tracking.png")

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, (col, label, unit) in zip(axes, (("AdalineSmc.w_e", "w1 = w_e", "A/m"),
                                            ("AdalineSmc.w_de", "w2 = w_de", "A·s/m"),
                                            ("AdalineSmc.w_0", "w3 = w_0 (bias)", "A"))):
        ax.plot(t, r[col], lw=0.8)
        ax.set(ylabel=f"{label} [{unit}]")
    axes[0].set_title("Time evolution of the weights (figs. 9-11)")
    axes[-1].set(xlabel="time [s]")
    files["weights"] = _save(fig, out / f"{name}-weights.png")

    if exp.step_response is not None:
        spec = exp.step_response
        C = float(exp.parameters.get("AdalineSmc.C", 10.0))
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        ax = axes[0]
        win = (t >= spec.t_on - 0.02) & (t <= spec.t_on + 0.25)
        ax.plot(t[win], y_ref[win] * 1e3, "k--", lw=1.2, label="reference")
        ax.plot(t[win], y[win] * 1e3, lw=1.0, label="motor r·θ")
        ax.set(xlabel="time [s]", ylabel="position [mm]", title="Step transient (fig. 12)")
        ax.legend()
        ax = axes[1]
        on = (t > spec.t_on) & (t < spec.t_off)
        ax.plot(e[on] * 1e3, de[on] * 1e3, lw=0.8, label="trajectory")
        lim = np.array([0.0, max(1e-9, np.max(np.abs(e[on])))]) * 1e3
        ax.plot(lim, -C * lim, "k--", lw=1.0, label=f"σ = 0 (ė = −{C:g} e)")
        ax.set(xlabel="e [mm]", ylabel="ė [mm/s]", title="Phase plane (fig. 13)")
        ax.legend()
        files["step"] = _save(fig, out / f"{name}-step.png")
    return files


def draw_figures(run, out: Path | str) -> dict[str, Path]:
    """Write the experiment's figures into ``out``; returns their paths by kind."""
    out = Path(out)
    kind = run.experiment.figures
    if kind == "belt":
        return _belt(run, out)
    if kind == "piezo":
        from cosim.figures_piezo import piezo_figures
        return piezo_figures(run, out)
    raise ValueError(f"unknown figure kind {kind!r}")
