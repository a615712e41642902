"""The pieces of cosim.analysis.figures / cosim.analysis.figures_piezo (logic, not pixels) and that the figures are written."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from cosim.systems.experiments import EXPERIMENTS, StepSpec
from cosim.analysis.figures import (base_name, display_lowpass, encoder_count, overrides, overrides_text, paper_title,
                           step_window, subtitle)

PNG = b"\x89PNG\r\n\x1a\n"


# --- subtitle: name and overrides --------------------------------------------------------
def test_a_built_in_experiment_has_no_overrides():
    for exp in EXPERIMENTS.values():
        assert overrides(exp) == {}
        assert overrides_text(exp) == "defaults"
        assert subtitle(exp) == f"{exp.name} — defaults"


def test_overrides_are_the_parameters_that_differ_from_the_built_in_experiment():
    exp = EXPERIMENTS["belt-pulse"].with_parameters({"AdalineSmc.eta": 1.0, "BeltDrive.encoder_cpr": 4096,
                                                    "AdalineSmc.C": 10.0})      # C = 10 is the default
    assert overrides(exp) == {"AdalineSmc.eta": 1.0, "BeltDrive.encoder_cpr": 4096}
    assert overrides_text(exp) == "AdalineSmc.eta=1, BeltDrive.encoder_cpr=4096"
    assert subtitle(exp) == "belt-pulse — overrides: AdalineSmc.eta=1, BeltDrive.encoder_cpr=4096"


def test_a_long_list_of_overrides_is_cut_short():
    exp = EXPERIMENTS["belt-sigmoid"].with_parameters({f"BeltDrive.p{i}": 0.5 for i in range(7)})
    assert overrides_text(exp) == "BeltDrive.p0=0.5, BeltDrive.p1=0.5, BeltDrive.p2=0.5, BeltDrive.p3=0.5, … (+3)"
    assert overrides_text(exp, max_items=10, max_chars=40) == "BeltDrive.p0=0.5, BeltDrive.p1=0.5, … (+5)"
    long = EXPERIMENTS["belt-sigmoid"].with_parameters({"BeltDrive.x": "y" * 300})
    text = overrides_text(long)
    assert len(text) == 110 and text.endswith("…")


def test_a_controller_swap_is_compared_with_the_experiment_before_the_plus():
    from cosim.studies.swaps import apply_controller

    assert base_name("belt-sigmoid+pid") == "belt-sigmoid" and base_name("piezo-sine") == "piezo-sine"
    # the PID's own parameters, and the shared ones carried over unchanged (Ts, u_max), are no overrides
    assert subtitle(apply_controller("belt-pulse", "pid")) == "belt-pulse+pid — defaults"
    assert subtitle(apply_controller("piezo-sine", "pid")) == "piezo-sine+pid — defaults"
    raw = apply_controller("belt-sigmoid", "paper-raw")
    assert raw.name == "belt-sigmoid+paper-raw"
    over = overrides(raw)
    assert over["AdalineSmc.leak"] == 0.0 and over["AdalineSmc.f_velocity"] == 0.0
    assert "AdalineSmc.C" not in over                       # unchanged from belt-sigmoid
    swapped = replace(apply_controller("belt-pulse", "pid"), parameters={
        **apply_controller("belt-pulse", "pid").parameters, "Pid.Ts": 2e-4})
    assert overrides(swapped) == {"Pid.Ts": 2e-4}           # a carried parameter with another value is one


def test_an_experiment_of_no_built_in_name_lists_all_its_parameters():
    exp = replace(EXPERIMENTS["belt-pulse"], name="my-belt", parameters={"AdalineSmc.C": 5.0})
    assert subtitle(exp) == "my-belt — overrides: AdalineSmc.C=5"


# --- paper figure numbers ----------------------------------------------------------------
def test_paper_figure_numbers_only_where_the_panel_is_that_figure():
    assert paper_title("Position tracking", "belt-sigmoid", "position") == "Position tracking (fig. 5)"
    assert paper_title("Control input", "belt-sigmoid+paper-raw", "control") == "Control input (fig. 8)"
    assert paper_title("Time evolution of the weights", "belt-sigmoid", "weights").endswith("(figs. 9-11)")
    # belt-pulse is figs. 12-13 only: its tracking and weights panels are not figs. 5-11
    for panel in ("position", "error", "velocity", "control", "weights"):
        assert paper_title("T", "belt-pulse", panel) == "T"
    assert paper_title("Step transient", "belt-pulse", "step") == "Step transient (fig. 12)"
    assert paper_title("Phase plane", "belt-pulse", "phase") == "Phase plane (fig. 13)"
    assert paper_title("T", "piezo-sigmoid", "x_tracking") == "T (fig. 15)"
    assert paper_title("T", "piezo-sigmoid", "V2") == "T (fig. 20)"
    assert paper_title("T", "piezo-sigmoid", "x2") == "T (fig. 21)"
    # piezo-sine is figs. 22-23: position tracking 22a, PD-2 22b, force 23; no error or voltage figure
    assert paper_title("T", "piezo-sine", "x_tracking") == "T (fig. 22a)"
    assert paper_title("T", "piezo-sine", "x2") == "T (fig. 22b)"
    assert paper_title("T", "piezo-sine", "F_tracking") == "T (fig. 23)"
    for panel in ("x_error", "V1", "F_error", "V2"):
        assert paper_title("T", "piezo-sine", panel) == "T"
    assert paper_title("T", "my-run", "position") == "T"


# --- encoder band ------------------------------------------------------------------------
def test_the_encoder_count_comes_from_the_run_parameters():
    count, cpr = encoder_count({})
    assert cpr == 16384 and count == pytest.approx(2 * math.pi * 0.0105 / 16384)
    assert count == pytest.approx(4.027e-6, rel=1e-3)
    count, cpr = encoder_count(EXPERIMENTS["belt-pulse"].parameters)
    assert cpr == 16384
    count, cpr = encoder_count({"BeltDrive.encoder_cpr": 4096})
    assert cpr == 4096 and count == pytest.approx(4 * 2 * math.pi * 0.0105 / 16384)
    count, cpr = encoder_count({"BeltDrive.encoder_cpr": 1000, "BeltDrive.r": 0.02})
    assert cpr == 1000 and count == pytest.approx(2 * math.pi * 0.02 / 1000)


# --- step window -------------------------------------------------------------------------
SPEC = StepSpec(0.1, 1.1, 1e-3, "AdalineSmc.sigma")


def test_the_step_window_spans_the_settling_time():
    t0, t1, settled = step_window(SPEC, {"settling_time_2pct": 0.4})
    assert t0 == pytest.approx(0.08) and settled == pytest.approx(0.5)
    assert t1 == pytest.approx(0.1 + 1.25 * 0.4) and t1 >= settled
    t0, t1, settled = step_window(SPEC, {"settling_time_2pct": 0.95})    # near t_off: not past it
    assert settled == pytest.approx(1.05) and t1 == pytest.approx(1.1)
    t0, t1, settled = step_window(SPEC, {"settling_time_2pct": 0.0})     # settled at once: 50 ms shown
    assert settled == pytest.approx(0.1) and t1 == pytest.approx(0.15)


def test_the_step_window_runs_to_t_off_when_not_settled():
    for metrics in ({"settling_time_2pct": math.nan}, {}, {"settling_time_2pct": None}):
        t0, t1, settled = step_window(SPEC, metrics)
        assert (t0, t1, settled) == (pytest.approx(0.08), 1.1, None)


# --- display low-pass --------------------------------------------------------------------
def test_the_display_lowpass_is_zero_phase_and_cuts_the_chatter():
    t = np.arange(0.0, 2.0, 1e-4)
    slow, fast = np.sin(2 * np.pi * 2 * t), 0.5 * np.sin(2 * np.pi * 2000 * t)
    y = display_lowpass(t, slow + fast, 50.0)
    mid = slice(2000, -2000)
    assert np.max(np.abs(y[mid] - slow[mid])) < 0.01      # 2 Hz passes, no lag (forward-backward)
    assert np.max(np.abs(display_lowpass(t, fast)[mid])) < 1e-3      # 2 kHz: gain 6e-4
    # the gain is 1 / (1 + (f / f_c)^2): 1/2 at f_c
    at_fc = display_lowpass(t, np.sin(2 * np.pi * 50 * t))
    assert np.max(np.abs(at_fc[mid])) == pytest.approx(0.5, abs=0.02)
    assert np.allclose(display_lowpass(t, np.full_like(t, 3.0)), 3.0)   # a constant is unchanged, ends too
    assert len(display_lowpass(t[:1], np.ones(1))) == 1


def test_the_display_lowpass_holds_over_nans():
    t = np.arange(0.0, 0.1, 1e-4)
    u = np.ones_like(t)
    u[100:110] = np.nan
    assert np.allclose(display_lowpass(t, u), 1.0)


# --- the figures are written -------------------------------------------------------------
@pytest.mark.parametrize("experiment, stop, kinds, allowed", [
    ("belt-pulse", 0.4, {"tracking", "weights", "step"}, {12, 13}),
    ("piezo-sine", 0.4, {"position", "force", "pd2", "weights", "sine"}, {22, 23}),
])
def test_the_figures_are_written_as_png(fmus, tmp_path, monkeypatch, experiment, stop, kinds, allowed):
    """What `cosim run EXPERIMENT --plot` writes; the titles and subtitles of what it drew are kept."""
    import cosim.analysis.figures
    import cosim.analysis.figures_piezo
    from cosim.runs.outputs import write_outputs
    from cosim.runs.runner import run_experiment

    drawn = {}
    save = cosim.analysis.figures.save_figure

    def keep_titles(fig, path):
        drawn[path.name] = (fig._suptitle.get_text() if fig._suptitle else "",
                            [ax.get_title() for ax in fig.axes], [t.get_text() for ax in fig.axes for t in ax.texts],
                            [t.get_text() for ax in fig.axes if ax.get_legend()
                             for t in ax.get_legend().get_texts()])
        return save(fig, path)

    monkeypatch.setattr(cosim.analysis.figures, "save_figure", keep_titles)
    monkeypatch.setattr(cosim.analysis.figures_piezo, "save_figure", keep_titles)
    run = run_experiment(experiment, {"BeltDrive.encoder_cpr": 4096} if experiment == "belt-pulse" else None,
                         stop_time=stop)
    assert run.status == "ok", run.error
    files = write_outputs(run, tmp_path / "out", plot=True)
    assert kinds <= set(files)
    for kind in kinds:
        data = files[kind].read_bytes()
        assert files[kind].suffix == ".png" and data.startswith(PNG), kind
        assert len(data) > 20_000, (kind, len(data))
        sup, titles, texts, legends = drawn[files[kind].name]
        assert sup.endswith(subtitle(run.experiment)), kind
        numbers = {int(n) for n in re.findall(r"figs?\. (\d+)", " ".join(titles + texts))}
        assert numbers <= allowed, (kind, titles)      # belt-pulse is figs. 12-13 only, piezo-sine 22-23
    if experiment == "belt-pulse":
        sup, titles, texts, legends = drawn[files["tracking"].name]
        assert sup == "belt-pulse — overrides: BeltDrive.encoder_cpr=4096"
        assert "±1 encoder count (4096 counts/rev)" in legends
        assert "u low-passed 50 Hz (display only)" in legends
        _, titles, _, legends = drawn[files["step"].name]
        assert titles == ["Step transient (fig. 12)", "Phase plane (fig. 13)"]
        assert "±2 % of the step" in legends
    else:
        _, titles, _, legends = drawn[files["position"].name]
        assert titles == ["Position tracking of PD-1 (fig. 22a)", "Tracking error of PD-1", "Control input for PD-1"]
        assert "command $V_1$ low-passed 50 Hz (display only)" in legends
        assert drawn[files["sine"].name][1][2] == "Force tracking (fig. 23)"


def test_generic_figures_show_si_values_with_a_readable_prefix():
    """Errors of a few µm are drawn in µm, a 0.2 m stroke in mm; units that are no plain symbol stay."""
    import numpy as np
    from cosim.analysis.figures import readable
    assert readable(np.array([3e-6, -2e-6]), "m") == (1e6, "µm")
    assert readable(np.array([0.2, 0.0]), "m") == (1e3, "mm")
    assert readable(np.array([0.004]), "m/s") == (1e3, "mm/s")
    assert readable(np.array([25.0]), "N") == (1.0, "N")
    assert readable(np.array([0.0, 0.0]), "m") == (1.0, "m")
    assert readable(np.array([2e-5]), "") == (1.0, "")
    assert readable(np.array([2e-5]), "rad") == (1.0, "rad")
    assert readable(np.array([np.nan, 5e-9]), "m") == (1e9, "nm")
