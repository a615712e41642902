"""Figures of a run, like the paper's (PNG, SI axes scaled to readable units).

A title names a paper figure only for the experiment that figure shows (:data:`PAPER_FIGURES`):
the belt-pulse run's tracking panels are not figs. 5-11, which are the sigmoid's. Every
figure carries a subtitle with the experiment's name and the parameters that differ from
the built-in experiment of that name (:func:`subtitle`). Control signals are drawn raw
(faint) with a display-only low-passed overlay (:func:`display_lowpass`).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from plant_models.belt_drive import BeltDriveParameters  # noqa: E402

__all__ = ["draw_figures", "generic_figures", "readable", "FIGURE_KINDS", "PAPER_FIGURES", "base_name", "paper_title", "overrides", "overrides_text",
           "subtitle", "add_subtitle", "encoder_count", "step_window", "display_lowpass", "plot_control",
           "DISPLAY_CUTOFF_HZ"]

#: defaults of the belt drive for the encoder band: counts per motor revolution, pulley radius [m]
ENCODER_CPR = BeltDriveParameters.encoder_cpr
BELT_RADIUS = BeltDriveParameters.r
#: cut-off of the display-only low-pass over control signals [Hz]
DISPLAY_CUTOFF_HZ = 50.0

#: paper figure per (built-in experiment, panel); panels not listed are no paper figure
PAPER_FIGURES: dict[str, dict[str, str]] = {
    "belt-sigmoid": {"position": "fig. 5", "error": "fig. 6", "velocity": "fig. 7", "control": "fig. 8",
                     "weights": "figs. 9-11", "w1": "fig. 9", "w2": "fig. 10", "w3": "fig. 11"},
    "belt-pulse": {"step": "fig. 12", "phase": "fig. 13"},
    "piezo-sigmoid": {"x_tracking": "fig. 15", "x_error": "fig. 16", "V1": "fig. 17", "F_tracking": "fig. 18",
                      "F_error": "fig. 19", "V2": "fig. 20", "x2": "fig. 21"},
    "piezo-sine": {"x_tracking": "fig. 22a", "x2": "fig. 22b", "F_tracking": "fig. 23"},
}


# --- pieces (tested in tests/test_figures.py) --------------------------------------------
def base_name(name: str) -> str:
    """The built-in experiment a run's name comes from: the part before any ``+`` (a controller swap)."""
    return name.split("+", 1)[0]


def paper_title(title: str, experiment_name: str, panel: str) -> str:
    """``title`` with ``(fig. N)`` appended when that panel of that experiment is a paper figure."""
    fig = PAPER_FIGURES.get(base_name(experiment_name), {}).get(panel)
    return f"{title} ({fig})" if fig else title


def overrides(experiment) -> dict:
    """Parameters of ``experiment`` that differ from (or are missing in) its built-in experiment.

    Compared with ``EXPERIMENTS[base_name(name)]``; an experiment of no built-in name has all
    its parameters as overrides. Parameters of the built-in one that the run dropped (a
    controller swap drops the old controller's) are not listed: the name says ``+controller``;
    nor are ones a swap carried unchanged from the old controller to the new one
    (``AdalineSmc.Ts`` -> ``Pid.Ts``, same value), nor a new controller's parameters that have
    the value the plain swap gives them (a baseline's gains derived from the experiment's GB).
    """
    from cosim.experiments import EXPERIMENTS

    base = EXPERIMENTS.get(base_name(experiment.name))
    if base is None:
        return dict(experiment.parameters)
    ref = base.parameters
    dropped = set(base.fmus) - set(experiment.fmus)
    carried = {(k.partition(".")[2], repr(v)) for k, v in ref.items() if k.partition(".")[0] in dropped}
    swap = _plain_swap(experiment, base)
    return {k: v for k, v in experiment.parameters.items()
            if (ref[k] != v if k in ref else (k.partition(".")[2], repr(v)) not in carried
                and not (k.partition(".")[0] not in base.fmus and k in swap and repr(swap[k]) == repr(v)))}


def _plain_swap(experiment, base) -> dict:
    """The parameters of ``base+choice`` as :func:`cosim.studies.apply_controller` makes it (the
    baseline's gains derived from the experiment's GB), for a name ``base+choice``; else empty."""
    from cosim.studies import CONTROLLERS, apply_controller

    choice = experiment.name.partition("+")[2]
    return dict(apply_controller(base, choice).parameters) if choice in CONTROLLERS else {}


def _value(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def overrides_text(experiment, max_items: int = 4, max_chars: int = 110) -> str:
    """``"defaults"`` or ``"A.x=1, B.y=2e-05, … (+3)"``: the overrides by name, at most ``max_items``
    and ``max_chars`` of them (whole items; a single longer one is cut), then how many more."""
    over = overrides(experiment)
    if not over:
        return "defaults"
    items = [f"{k}={_value(v)}" for k, v in sorted(over.items())]
    shown = items[:max_items]
    while len(shown) > 1 and len(", ".join(shown)) > max_chars:
        shown.pop()
    text = ", ".join(shown)
    if len(text) > max_chars:
        text = text[:max_chars - 1] + "…"
    rest = len(items) - len(shown)
    return text + (f", … (+{rest})" if rest else "")


def subtitle(experiment) -> str:
    """One line under a figure: the experiment's name and the overrides in effect (for an experiment
    from a file of no built-in name: the file)."""
    from cosim.experiments import EXPERIMENTS

    source = getattr(experiment, "source", "built-in")
    if source != "built-in" and base_name(experiment.name) not in EXPERIMENTS:
        return f"{experiment.name} — {Path(source).name}"
    over = overrides_text(experiment)
    return f"{experiment.name} — {'defaults' if over == 'defaults' else 'overrides: ' + over}"


def add_subtitle(fig, experiment, prefix: str | None = None) -> None:
    """Put :func:`subtitle` (after an optional first line ``prefix``) on top of ``fig``."""
    text = subtitle(experiment) if prefix is None else f"{prefix}\n{subtitle(experiment)}"
    fig.suptitle(text, fontsize=9, color="0.25")


def encoder_count(parameters: dict) -> tuple[float, int]:
    """``(metres of belt travel per encoder count, counts per revolution)`` in a run with these parameters.

    ``BeltDrive.encoder_cpr`` and ``BeltDrive.r`` when set, else the plant's defaults (16384, 0.0105 m).
    """
    cpr = int(parameters.get("BeltDrive.encoder_cpr", ENCODER_CPR))
    r = float(parameters.get("BeltDrive.r", BELT_RADIUS))
    return BeltDriveParameters(r=r, encoder_cpr=cpr).count, cpr


def step_window(spec, metrics: dict, lead: float = 0.02) -> tuple[float, float, float | None]:
    """``(t_start, t_end, t_settled)`` [s] of the step-transient panel.

    From ``t_on - lead`` to past the 2 % settling instant ``t_on + settling_time_2pct`` (a quarter
    of the settling time more, at least 50 ms, never past ``t_off`` but never before the settling
    instant), or to ``t_off`` when the settling time is not finite (``t_settled`` None then).
    """
    ts = metrics.get("settling_time_2pct", math.nan)
    ts = float(ts) if ts is not None else math.nan
    if not math.isfinite(ts):
        return spec.t_on - lead, spec.t_off, None
    settled = spec.t_on + ts
    end = max(settled, min(spec.t_off, spec.t_on + max(1.25 * ts, 0.05)))
    return spec.t_on - lead, end, settled


def display_lowpass(t: np.ndarray, u: np.ndarray, f_c: float = DISPLAY_CUTOFF_HZ) -> np.ndarray:
    """``u`` through a first-order low-pass at ``f_c`` [Hz] run forward then backward (zero phase).

    Each pass is -3 dB at ``f_c``, the two together -6 dB (gain 1 / (1 + (f / f_c)^2), no lag).

    For display only: the filter sees the future and is no part of the loop. Starts from the
    first (forward) and last (backward) sample, so a constant passes unchanged; NaNs are held over.
    """
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    if len(u) < 2:
        return u.copy()
    tau = 1.0 / (2 * math.pi * f_c)
    dt = np.diff(t)
    alpha = dt / (tau + dt)

    def one_pass(x, a):
        xs, als = x.tolist(), a.tolist()
        y = [math.nan] * len(xs)
        acc = xs[0]
        y[0] = acc
        for i in range(1, len(xs)):
            xi = xs[i]
            if not math.isnan(xi):
                acc = xi if math.isnan(acc) else acc + als[i - 1] * (xi - acc)
            y[i] = acc
        return np.array(y)

    forward = one_pass(u, alpha)
    return one_pass(forward[::-1], alpha[::-1])[::-1]


def plot_control(ax, t, u, label: str, color: str = "C0", f_c: float = DISPLAY_CUTOFF_HZ) -> None:
    """The raw control faint and thin, its :func:`display_lowpass` on top."""
    ax.plot(t, u, color=color, alpha=0.3, lw=0.4, label=f"{label} (raw)")
    ax.plot(t, display_lowpass(t, u, f_c), color=color, lw=1.1,
            label=f"{label} low-passed {f_c:g} Hz (display only)")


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
    files["tracking"] = _save(fig, out / f"{name}-tracking.png")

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
    files["weights"] = _save(fig, out / f"{name}-weights.png")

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
        files["step"] = _save(fig, out / f"{name}-step.png")
    return files


def _unit(run, column: str, fallback: str = "") -> str:
    unit = (run.columns.get(column) or {}).get("unit", "") if getattr(run, "columns", None) else ""
    return unit or fallback


#: SI prefixes the generic figures scale by: (factor the values are multiplied by, prefix)
_PREFIXES = ((1.0, ""), (1e3, "m"), (1e6, "µ"), (1e9, "n"))


def readable(values, unit: str) -> tuple[float, str]:
    """(factor, unit label) that show ``values`` of an SI ``unit`` with one to three digits before the point:
    errors of a few µm in µm, not as 1e-6 m. A unit that is not one symbol (or symbol/…) is kept as it is."""
    head, sep, tail = unit.partition("/")
    if head not in ("m", "N", "V", "A", "s", "W", "Pa") or not np.size(values):
        return 1.0, unit
    peak = float(np.nanmax(np.abs(values))) if np.isfinite(values).any() else 0.0
    for factor, prefix in _PREFIXES:
        if peak * factor >= 1.0 or factor == _PREFIXES[-1][0]:
            return (factor, prefix + unit) if peak > 0 else (1.0, unit)
    return 1.0, unit                                    # pragma: no cover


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
        files["tracking"] = _save(fig, out / f"{name}-tracking.png")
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
        files["signals"] = _save(fig, out / f"{name}-signals.png")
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
        from cosim.figures_piezo import piezo_figures
        return piezo_figures(run, out)
    if kind == "generic":
        return generic_figures(run, out)
    raise ValueError(f"unknown figure kind {kind!r}: the kinds are {', '.join(FIGURE_KINDS)}")
