"""The pieces every figure of cosim is drawn with (tested in tests/test_figures.py).

Titles that name a paper figure only for the experiment it shows (:data:`PAPER_FIGURES`), the
subtitle with the experiment's name and the parameters that differ from the built-in experiment
of that name (:func:`subtitle`), units scaled to readable prefixes (:func:`readable`), the
display-only low-pass over control signals (:func:`display_lowpass`), and saving a figure.
:mod:`cosim.analysis.figures` and the other figure modules draw with them.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from plant_models.belt_drive import BeltDriveParameters  # noqa: E402

__all__ = ["readable", "PAPER_FIGURES", "base_name", "paper_title", "overrides", "overrides_text", "subtitle",
           "add_subtitle", "encoder_count", "step_window", "display_lowpass", "plot_control", "save_figure",
           "DISPLAY_CUTOFF_HZ", "ENCODER_CPR", "BELT_RADIUS", "plt"]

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
    from cosim.systems.experiments import EXPERIMENTS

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
    """The parameters of ``base+choice`` as :func:`cosim.systems.controllers.apply_controller` makes it (the
    baseline's gains derived from the experiment's GB), for a name ``base+choice``; else empty."""
    from cosim.systems.controllers import CONTROLLERS, apply_controller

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
    from cosim.systems.experiments import EXPERIMENTS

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


def save_figure(fig, path: Path) -> Path:
    """Lay out, write (110 dpi) and close ``fig``; returns ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
