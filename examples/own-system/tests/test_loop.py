"""The closed loop of own-system.toml, judged by its metrics and against its reference result.

Rewrite the reference after a change that is meant to change the results:
``pytest --cosim-update-references``.
"""

from pathlib import Path

from cosim.testing import assert_metric

HERE = Path(__file__).parent
SYSTEM = HERE.parent / "own-system.toml"


def test_the_stage_tracks_the_sigmoid(cosim_run):
    run = cosim_run(SYSTEM)
    assert_metric(run, "e_rms", lt=1e-5)                 # m: a few encoder counts
    assert_metric(run, "u_max", lt=5.0)                  # A: inside the current limit


def test_the_loop_reproduces_its_reference(cosim_run, cosim_reference):
    run = cosim_run(SYSTEM)
    cosim_reference(run, HERE / "reference" / "loop.csv", columns=["Stage.y_true", "AdalineSmc.u"],
                    rtol=1e-9, every=2e-3)


def test_a_heavier_stage_still_tracks(cosim_run):
    run = cosim_run(SYSTEM, {"Stage.m": 3.6})
    assert_metric(run, "e_rms", lt=2e-5)


def test_a_built_in_experiment_runs_beside_it(cosim_run):
    run = cosim_run("belt-sigmoid", stop_time=0.5)
    assert_metric(run, "e_rms", lt=5e-5)                 # m
