"""The master's stepping beyond Real-only connections: transforms on connections, inputs from outside,
every FMI 2.0 type, and an FMU that ends the simulation itself, in the Python and the native loop alike."""

from __future__ import annotations

import numpy as np
import pytest

import cosim.master as master
from cosim.coupling import Linear, ValueMap
from cosim.experiments import get_experiment
from cosim.master import ConfigurationError, Master


@pytest.fixture(scope="module")
def native():
    stepper, why = master.native_stepper()
    if stepper is None:
        pytest.skip(f"the native loop cannot be built here: {why}")
    return stepper


def belt(fmus, loop="python", connections=None, **kw):
    exp = get_experiment("belt-sigmoid")
    return Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections if connections is None else connections,
                  parameters=exp.parameters, step=exp.step, order=exp.order, loop=loop, **kw)


def both(make, *args, **kw):
    """The results of the Python and the native loop (the masters made by ``make(loop)``)."""
    out = []
    for loop in ("python", "native"):
        m = make(loop)
        out.append(m.run(*args, **kw))
        assert m.used_loop == loop
    return out


def assert_identical(a, b):
    assert a.names == b.names and a.data.shape == b.data.shape
    assert a.time.tobytes() == b.time.tobytes()
    assert a.data.tobytes() == b.data.tobytes()


# --- connection transforms ----------------------------------------------------------------------

def with_transform(transform):
    exp = get_experiment("belt-sigmoid")
    return [(*c, transform) if c == ("Trajectory.y", "AdalineSmc.y_ref") else c for c in exp.connections]


RECORD = ["Trajectory.y", "AdalineSmc.y_ref", "AdalineSmc.u", "BeltDrive.y"]


def test_a_linear_transform_hands_factor_times_value_plus_offset_on_in_both_loops(fmus, native):
    """AdalineSmc steps first: at step k it gets Trajectory.y of step k - 1 (the initial output at k = 0)."""
    tf = Linear(1000.0, 5.0)
    py, c = both(lambda loop: belt(fmus, loop, with_transform(tf), record=RECORD), 0.01)
    assert_identical(py, c)
    assert py["AdalineSmc.y_ref"][1:].tolist() == [1000.0 * y + 5.0 for y in py["Trajectory.y"][:-1]]
    plain = belt(fmus, connections=None, record=RECORD).run(0.01)
    assert not np.array_equal(plain["AdalineSmc.u"], py["AdalineSmc.u"])      # the controller saw it


def test_an_identity_transform_changes_nothing_bit_for_bit(fmus, native):
    plain = belt(fmus, "native").run(0.01)
    for tf in (None, Linear(), Linear(1, 0)):
        for loop in ("python", "native"):
            assert_identical(belt(fmus, loop, with_transform(tf)).run(0.01), plain)


@pytest.mark.parametrize("transform, wanted", [
    ("x2", "is not a cosim.coupling.Linear"),
    (Linear(float("nan"), 0.0), "needs a finite factor and offset"),
    (Linear(1.0, float("inf")), "needs a finite factor and offset"),
])
def test_a_transform_the_master_cannot_apply_is_refused_naming_the_connection(fmus, transform, wanted):
    with pytest.raises(ConfigurationError) as err:
        belt(fmus, connections=with_transform(transform))
    assert str(err.value).startswith("Trajectory.y -> AdalineSmc.y_ref: ") and wanted in str(err.value)
    assert "\n" not in str(err.value)


def test_a_connection_of_four_items_is_refused(fmus):
    with pytest.raises(ConfigurationError, match="give \\(source, destination\\) or \\(source, destination, "
                                                 "transform\\)"):
        belt(fmus, connections=[("Trajectory.y", "AdalineSmc.y_ref", None, None)])


# --- input signals --------------------------------------------------------------------------------

class Table:
    """Input signals from a table: ``values[name][k]`` at the k-th communication point asked for."""

    def __init__(self, values: dict, check_times=None):
        self.names = list(values)
        self.values, self.check_times, self.asked = values, check_times, []

    def values_at(self, times):
        self.asked.append(np.array(times))
        return [np.asarray(self.values[n])[:len(times)] for n in self.names]


def open_loop(fmus, loop, signals, **kw):
    """belt-sigmoid without its Trajectory: AdalineSmc's references come from ``signals``."""
    exp = get_experiment("belt-sigmoid")
    return Master({"AdalineSmc": fmus["AdalineSmc"], "BeltDrive": fmus["BeltDrive"]},
                  [c for c in exp.connections if not c[0].startswith("Trajectory.")],
                  parameters={k: v for k, v in exp.parameters.items() if not k.startswith("Trajectory.")},
                  step=exp.step, order=["AdalineSmc", "BeltDrive"], inputs=signals, loop=loop, **kw)


def test_input_signals_feed_unconnected_inputs_as_a_source_fmu_would_in_both_loops(fmus, native):
    """The Trajectory's outputs at t_k, given as input signals, make the loop run bit for bit as with
    the Trajectory FMU (which AdalineSmc, stepping first, sees at t_k too)."""
    record = ["AdalineSmc.u", "BeltDrive.y"]
    full = belt(fmus, "native", record=["Trajectory.y", "Trajectory.dy", *record]).run(0.02, start_time=0.01)
    signals = {"AdalineSmc.y_ref": full["Trajectory.y"], "AdalineSmc.dy_ref": full["Trajectory.dy"]}
    tables = [Table(signals), Table(signals)]
    py, c = both(lambda loop: open_loop(fmus, loop, tables[loop == "native"], record=record), 0.02, 0.01)
    assert_identical(py, c)
    assert_identical(py, full.select(record))
    for table in tables:                                   # asked once, for the steps' start times
        assert len(table.asked) == 1 and table.asked[0].tolist() == [0.01 + k * 1e-4 for k in range(100)]


@pytest.mark.parametrize("names, wanted", [
    (["AdalineSmc.u"], "AdalineSmc has no input 'u': valid names are"),
    (["BeltDrive.i_ref"], "input signal BeltDrive.i_ref: BeltDrive.i_ref is connected (from AdalineSmc.u); "
                          "an input signal feeds only unconnected inputs"),
    (["AdalineSmc.y_ref", "AdalineSmc.y_ref"], "input signal AdalineSmc.y_ref is given twice"),
    (["Nobody.u"], "unknown component 'Nobody'"),
])
def test_an_input_signal_for_what_is_no_free_input_is_refused_in_one_line(fmus, names, wanted):
    with pytest.raises(ConfigurationError) as err:
        open_loop(fmus, "python", Table({n: [0.0] for n in names}) if len(set(names)) == len(names) else
                  type("Twice", (), {"names": names, "values_at": lambda self, t: []})())
    assert wanted in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("values, wanted", [
    ([0.0] * 5, "input signal AdalineSmc.y_ref: (5,) values for 10 times"),
    ([0.0] * 3 + [float("nan")] + [0.0] * 6, "input signal AdalineSmc.y_ref = nan at t = 0.0003 s: "
                                             "AdalineSmc.y_ref takes finite numbers"),
    (["a"] * 10, "input signal AdalineSmc.y_ref: its values are not numbers"),
])
def test_input_signal_values_that_cannot_be_set_are_refused_before_the_run(fmus, values, wanted):
    m = open_loop(fmus, "python", Table({"AdalineSmc.y_ref": values, "AdalineSmc.dy_ref": [0.0] * 10}))
    with pytest.raises(ConfigurationError) as err:
        m.run(1e-3)
    assert str(err.value).startswith(wanted)
