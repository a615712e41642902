"""The four built-in experiments against their reference results (tests/reference/*.csv).

The references are the results of the experiments as they are, decimated so that they stay small.
Same FMUs, inputs and seeds give the same doubles, so on this kind of machine (x86_64 Linux,
glibc) a run reproduces its reference bit for bit; the tolerance, rtol = 1e-9, only leaves room for
the last digits of a different libm. A changed law, gain, step or plant moves the tracking by far
more (the belt's encoder count alone is 3.9e-6 m against positions of 0.2 m: 2e-5 relative).
belt-sigmoid is the exception: from t = 2.0 s, where its true position crosses an encoder edge,
one ULP of difference anywhere grows to 0.1 A in u (tests/test_belt_closed_loop.py), so there
rtol = 1e-9 holds on the same kind of machine only.

tests/test_belt_closed_loop.py and tests/test_piezo_closed_loop.py compare the same runs (the
plugin's cache makes each once per session) at 1e-9 of each column's largest value, and say why.

Rewrite them, after a change that is meant to change the results, with
``pytest tests/test_references.py --cosim-update-references`` (and say why in the commit).
"""

from __future__ import annotations

from pathlib import Path

import pytest

REFERENCE = Path(__file__).with_name("reference")

#: experiment -> (the columns kept, seconds between kept rows)
KEPT = {
    "belt-sigmoid": (["Trajectory.y", "BeltDrive.y_true", "BeltDrive.dy_true", "AdalineSmc.u", "AdalineSmc.w_e",
                      "AdalineSmc.w_de", "AdalineSmc.w_0"], 2e-3),
    "belt-pulse": (["Trajectory.y", "BeltDrive.y_true", "AdalineSmc.u", "AdalineSmc.sigma"], 1e-3),
    "piezo-sigmoid": (["PositionRef.y", "ForceRef.y", "PiezoPair.x1_true", "PiezoPair.F_true", "MadalineSmc.V1",
                       "MadalineSmc.V2"], 2e-3),
    "piezo-sine": (["PositionRef.y", "ForceRef.y", "PiezoPair.x1_true", "PiezoPair.F_true", "MadalineSmc.V1",
                    "MadalineSmc.V2"], 2e-3),
}

#: reference name -> (experiment, overrides): runs the built-in experiments do not cover. In
#: belt-pulse-saturated the pulse asks for 0.31 A and the current limit is 0.2 A, so the law's
#: anti-windup and the limit itself are in the reference (none of the four above reaches a limit)
VARIANTS = {"belt-pulse-saturated": ("belt-pulse", {"AdalineSmc.u_max": 0.2})}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_a_saturated_run_reproduces_its_reference(fmus, cosim_run, cosim_reference, name):
    experiment, overrides = VARIANTS[name]
    columns, every = KEPT[experiment]
    run = cosim_run(experiment, overrides, fmu_dir=next(iter(fmus.values())).parent)
    assert abs(run.result["AdalineSmc.u"]).max() == overrides["AdalineSmc.u_max"]   # it does saturate
    cosim_reference(run, REFERENCE / f"{name}.csv", columns=columns, rtol=1e-9, every=every)


@pytest.mark.parametrize("experiment", list(KEPT))
def test_a_built_in_experiment_reproduces_its_reference(fmus, cosim_run, cosim_reference, experiment):
    columns, every = KEPT[experiment]
    run = cosim_run(experiment, fmu_dir=next(iter(fmus.values())).parent)
    cosim_reference(run, REFERENCE / f"{experiment}.csv", columns=columns, rtol=1e-9, every=every)
