"""In initialisation mode an FMU's outputs and locals are its values at the start time.

Every output and local is ``initial="calculated"`` (no start value): the FMU computes its value at the
start time from the parameters (and inputs) set so far, at fmi2EnterInitializationMode and again at a
get after a set (fmu_runtime/fmu_base.py, FmuShell._initial_values; the status shim sends such a get
to Python). So a host that exchanges values in initialisation mode (FMI's initialisation, our master's
initial exchange) reads what the FMU gives right after fmi2ExitInitializationMode, through FMI 2.0
and FMI 3.0 alike. A parameter the model refuses is still an error at fmi2ExitInitializationMode only
(tests/test_fmu_errors.py).
"""

from __future__ import annotations

import shutil

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave

from cosim.fmus.fmi3 import ensure_built3
from cosim.fmus.sources import FMU_SOURCES, ROOT
from cosim.master.loop import Master
from cosim.systems.experiments import get_experiment
from tests.fmu_helpers import Slave

PROJECT_FMUS = sorted(n for n, s in FMU_SOURCES.items() if (ROOT / s.script).is_file())

#: a parameter set in initialisation mode, and an output whose value at the start time it changes
SET_IN_INITIALISATION = [("Trajectory", "offset", 0.25, "y", 0.25),
                         ("PiezoPair", "seed", 7, "F", None)]


def _computed(md, types=("Real",)):
    return [v.name for v in md.modelVariables if v.causality in ("output", "local") and v.type in types]


@pytest.mark.parametrize("name", PROJECT_FMUS)
def test_outputs_got_in_initialisation_mode_are_those_after_it(fmus, name):
    md = read_model_description(str(fmus[name]))
    for v in md.modelVariables:
        if v.causality in ("output", "local"):
            assert v.initial == "calculated" and v.start is None, f"{name}.{v.name}: {v.initial}, start {v.start}"
    names = _computed(md)
    with Slave(fmus[name], initialize=False) as s:
        during = s.get(*names)
        s.fmu.exitInitializationMode()
        assert s.get(*names) == during


def test_trajectory_gives_its_derivatives_at_the_start_time_in_initialisation_mode(fmus):
    with Slave(fmus["Trajectory"], initialize=False) as s:
        y, dy, ddy = s.get("y", "dy", "ddy")
        assert y == 0.0 and dy > 0.0 and ddy > 0.0          # the sigmoid starts moving at once
        s.fmu.exitInitializationMode()
        assert s.get("y", "dy", "ddy") == [y, dy, ddy]


@pytest.mark.parametrize("name, parameter, value, output, expected", SET_IN_INITIALISATION)
def test_a_parameter_set_in_initialisation_mode_is_in_the_next_get(fmus, name, parameter, value, output, expected):
    with Slave(fmus[name], initialize=False) as s:
        names = _computed(s.md)
        default = s.get(output)[0]
        s.set(parameter, value)
        during = s.get(*names)
        assert during[names.index(output)] != default
        if expected is not None:
            assert during[names.index(output)] == expected
        s.fmu.exitInitializationMode()
        assert s.get(*names) == during


def test_a_refused_parameter_leaves_the_values_and_is_an_error_when_initialisation_ends(fmus):
    s = Slave(fmus["Trajectory"], initialize=False)
    try:
        s.set("offset", 0.25)
        good = s.get("y", "dy", "ddy")
        assert good[0] == 0.25
        s.set("a", -1.0)                                   # refused: a must be >= 0
        assert s.get("y", "dy", "ddy") == good             # no error yet, the values as they were
        with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed with status 3"):
            s.fmu.exitInitializationMode()
    finally:
        s.fmu.fmi2FreeInstance(s.fmu.component)            # state error: no fmi2Terminate
        shutil.rmtree(s.dir, ignore_errors=True)


def test_an_input_set_in_initialisation_mode_leaves_outputs_as_the_model_computes_them(fmus):
    """An input set (served by the shim without Python) marks the outputs for computing: the get
    after it enters Python and still gives the values at the start time."""
    with Slave(fmus["PiezoPair"], initialize=False) as s:
        names = _computed(s.md)
        before = s.get(*names)
        s.set("V1_cmd", 1.5)
        assert s.get(*names) == before
        assert s.get("V1_cmd") == [1.5]
        s.fmu.exitInitializationMode()
        assert s.get(*names) == before
        assert before[names.index("F")] != 0.0             # the load cell's noise at the start time


@pytest.fixture(scope="module")
def fmus3():
    return ensure_built3(PROJECT_FMUS)


@pytest.mark.parametrize("name", PROJECT_FMUS)
def test_fmi3_outputs_got_in_initialisation_mode_are_those_after_it(fmus3, name):
    md = read_model_description(str(fmus3[name]))
    assert {u.variable.name for u in md.initialUnknowns} == {v.name for v in md.modelVariables
                                                            if v.causality == "output"}
    names = [v.name for v in md.modelVariables if v.causality in ("output", "local") and v.type == "Float64"]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    refs = [vr[n] for n in names]
    where = extract(str(fmus3[name]))
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="x")
    try:
        fmu.instantiate()
        fmu.enterInitializationMode(startTime=0.0)
        setting = [(p, value, out) for n, p, value, out, _ in SET_IN_INITIALISATION if n == name]
        if setting:
            p, value, out = setting[0]
            default = fmu.getFloat64([vr[out]])[0]
            (fmu.setInt32 if isinstance(value, int) else fmu.setFloat64)([vr[p]], [value])
        during = fmu.getFloat64(refs)
        if setting:
            assert during[names.index(out)] != default
        fmu.exitInitializationMode()
        assert fmu.getFloat64(refs) == during
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(where, ignore_errors=True)


def test_the_master_hands_the_controller_the_trajectory_at_the_start_time(fmus):
    exp = get_experiment("belt-sigmoid")
    record = ["Trajectory.y", "Trajectory.dy", "AdalineSmc.y_ref", "AdalineSmc.dy_ref"]
    master = Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
                    order=exp.order, record=record)
    r = master.run(2e-4)
    assert r["AdalineSmc.dy_ref"][0] == r["Trajectory.dy"][0] > 0.0
    assert r["AdalineSmc.y_ref"][0] == r["Trajectory.y"][0]
