"""The master's stepping beyond Real-only connections: transforms on connections, inputs from outside,
every FMI 2.0 type, and an FMU that ends the simulation itself, in the Python and the native loop alike."""

from __future__ import annotations

import numpy as np
import pytest

import cosim.master.loop as master
import cosim.master.stepper as stepping
from cosim.master.coupling import Linear, ValueMap
from cosim.systems.experiments import get_experiment
from cosim.master.loop import ConfigurationError, Master
from tests.test_native_loop import assert_identical, both  # noqa: F401  (the two loops compared bit for bit)


@pytest.fixture(scope="module")
def native():
    stepper, why = stepping.native_stepper()
    if stepper is None:
        pytest.skip(f"the native loop cannot be built here: {why}")
    return stepper


def belt(fmus, loop="python", connections=None, **kw):
    exp = get_experiment("belt-sigmoid")
    return Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections if connections is None else connections,
                  parameters=exp.parameters, step=exp.step, order=exp.order, loop=loop, **kw)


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
    ("x2", "is not a cosim.master.coupling.Linear"),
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
        return [self.values[n][:len(times)] for n in self.names]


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


# --- every FMI 2.0 type ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def c_fmus(tmp_path_factory):
    from tests.c_fmus import build_c_fmu

    folder = tmp_path_factory.mktemp("c_fmus")
    return {name: build_c_fmu(name, folder) for name in ("IntegerSource", "TypesPassThrough", "Counter")}


def test_an_fmu_with_only_integer_outputs_records_them_as_fmpy_does_in_both_loops(c_fmus, native):
    from fmpy import simulate_fmu

    py, c = both(lambda loop: Master({"S": c_fmus["IntegerSource"]}, step=0.1, loop=loop), 3.0)
    assert_identical(py, c)
    assert py.names == ["S.i1", "S.i2"] and py.types == ["Integer", "Integer"]
    reference = simulate_fmu(str(c_fmus["IntegerSource"]), stop_time=3.0, step_size=0.1, output_interval=0.1)
    assert py.time.tolist() == reference["time"].tolist()
    for name in ("i1", "i2"):
        column = py.column(f"S.{name}")
        assert column.dtype == np.int64 and column.tolist() == reference[name].tolist()
    assert py["S.i1"].tolist() == [int(t // 0.5 + 1e-9) for t in py.time]


PASS_ALL = [("A.real_out", "B.real_in"), ("A.int_out", "B.int_in"), ("A.enum_out", "B.enum_in"),
            ("A.bool_out", "B.bool_in"), ("A.string_out", "B.string_in")]


class Typed(Table):
    """Input signals of A's input of every type: k, k % 3 + 1 (an Enumeration), k odd, "k,"."""

    def __init__(self, with_string=True):
        values = {"A.real_in": lambda k: 0.5 * k, "A.int_in": lambda k: k - 3, "A.enum_in": lambda k: k % 3 + 1,
                  "A.bool_in": lambda k: k % 2 == 1, "A.string_in": lambda k: f'{k},"q"'}
        if not with_string:
            del values["A.string_in"]
        self.names, self.laws, self.asked = list(values), list(values.values()), []

    def values_at(self, times):
        return [[law(k) for k in range(len(times))] for law in self.laws]


def pass_through(c_fmus, loop, connections=PASS_ALL, signals=None, record=None, **kw):
    return Master({"A": c_fmus["TypesPassThrough"], "B": c_fmus["TypesPassThrough"]}, connections,
                  parameters={"A.prefix": "a:", "A.int_offset": 10, "A.invert": True, "B.gain": 2.0},
                  step=0.25, inputs=signals, record=record, loop=loop, **kw)


@pytest.mark.parametrize("loop", ["python", "native"])
def test_variables_of_every_type_are_connected_fed_and_recorded_with_their_types(c_fmus, native, loop):
    """A gets its inputs from input signals, B from A (Gauss-Seidel: A's outputs of this step)."""
    m = pass_through(c_fmus, loop, signals=Typed())
    r = m.run(2.0)
    assert m.used_loop == loop
    assert dict(zip(r.names, r.types)) == {
        "A.real_out": "Real", "A.x_exact": "Real", "A.int_out": "Integer", "A.enum_out": "Enumeration",
        "A.bool_out": "Boolean", "A.string_out": "String", "B.real_out": "Real", "B.x_exact": "Real",
        "B.int_out": "Integer", "B.enum_out": "Enumeration", "B.bool_out": "Boolean", "B.string_out": "String"}
    k = np.arange(8)                                          # the step from t_k; row k + 1 is after it
    assert r["A.real_out"][1:].tolist() == (0.5 * k).tolist() and r["B.real_out"][1:].tolist() == (k * 1.0).tolist()
    assert r["A.int_out"][1:].tolist() == (k - 3 + 10).tolist() == r["B.int_out"][1:].tolist()
    assert r["A.enum_out"][1:].tolist() == (k % 3 + 1).tolist() == r["B.enum_out"][1:].tolist()
    assert r["A.bool_out"][1:].tolist() == (k % 2 == 0).tolist() == r["B.bool_out"][1:].tolist()
    assert r.column("B.bool_out").dtype == bool and r.column("B.int_out").dtype == np.int64
    assert r["A.string_out"][1:].tolist() == [f'a:{i},"q"' for i in k] == r["B.string_out"][1:].tolist()
    assert r["A.string_out"][0] == 'a:0,"q"' == r["B.string_out"][0]     # the initialisation exchange


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_every_type_steps_bit_for_bit_in_both_loops(c_fmus, native, algorithm):
    """The same columns, values and String table; a String that comes back is added again, in both."""
    class Back(Typed):                                        # "x" and "y" by turns: A.string_out changes each step
        def values_at(self, times):
            values = super().values_at(times)
            values[-1] = ["xy"[k % 2] for k in range(len(times))]
            return values

    py, c = both(lambda loop: pass_through(c_fmus, loop, signals=Back(), algorithm=algorithm), 5.0)
    assert_identical(py, c)
    assert py.types == c.types and py.strings == c.strings
    assert py["B.string_out"].tolist() == c["B.string_out"].tolist()
    assert len(py.strings) > 20 and set(py.strings) == {"x", "y", "a:x", "a:y"}   # from t0 on: no start values


def test_transforms_connect_different_types_in_both_loops(c_fmus, native):
    """Integer -> Real through Linear, Boolean -> Integer and Integer -> Enumeration through ValueMaps."""
    connections = [("A.int_out", "B.real_in", Linear(0.5, 1.0)),
                   ("A.bool_out", "B.int_in", ValueMap(((False, -1), (True, 7)))),
                   ("A.int_out", "B.enum_in", ValueMap(tuple((v, v % 3 + 1) for v in range(7, 15)), "error")),
                   ("A.enum_out", "B.bool_in", ValueMap(((1, False), (2, True), (3, True)), unmapped="error"))]
    record = ["A.int_out", "A.bool_out", "A.enum_out", "B.real_out", "B.int_out", "B.enum_out", "B.bool_out"]
    py, c = both(lambda loop: pass_through(c_fmus, loop, connections, Typed(with_string=False), record), 2.0)
    assert_identical(py, c)
    a_int, a_bool, a_enum = py["A.int_out"][1:], py["A.bool_out"][1:], py["A.enum_out"][1:]
    assert py["B.real_out"][1:].tolist() == (2.0 * (0.5 * a_int + 1.0)).tolist()          # B.gain = 2
    assert py["B.int_out"][1:].tolist() == np.where(a_bool, 7, -1).tolist()
    assert py["B.enum_out"][1:].tolist() == (a_int % 3 + 1).tolist()
    assert py["B.bool_out"][1:].tolist() == (a_enum != 1).tolist()
    kept = [("A.enum_out", "B.int_in", ValueMap(((1, 100),), unmapped="keep"))]       # others passed on
    py, c = both(lambda loop: pass_through(c_fmus, loop, kept, Typed(with_string=False), ["A.enum_out", "B.int_out"]),
                 2.0)
    assert_identical(py, c)
    assert py["B.int_out"][1:].tolist() == [100 if v == 1 else v for v in py["A.enum_out"][1:]]


def test_a_value_a_strict_value_map_does_not_hold_stops_both_loops_alike(c_fmus, native):
    connections = [("A.int_out", "B.bool_in", ValueMap(((7, False), (8, True)), unmapped="error"))]
    errors = []
    for loop in ("python", "native"):
        with pytest.raises(master.CoSimulationError) as err:
            pass_through(c_fmus, loop, connections, Typed(with_string=False), ["A.int_out", "B.bool_out"]).run(2.0)
        errors.append(err.value)
    for e in errors:                                  # A.int_out = k + 7 after the step from t_k: 9 at k = 2
        assert str(e) == ("B: the connection A.int_out -> B.bool_in at t = 0.5 s returned a value its ValueMap "
                          "does not hold: 9 (mapped are 7, 8)")
        assert len(e.result) == 3 and e.result["B.bool_out"].tolist() == [False, False, True]
    assert_identical(errors[0].result, errors[1].result)


@pytest.mark.parametrize("connection, wanted", [
    (("A.int_out", "B.real_in"), "A.int_out -> B.real_in: Integer A.int_out -> Real B.real_in connects different "
                                 "types: give the connection a Linear transform"),
    (("A.bool_out", "B.int_in"), "connects different types: give the connection a ValueMap"),
    (("A.string_out", "B.real_in"), "String A.string_out -> Real B.real_in connects different types"),
    (("A.real_out", "B.int_in", Linear(2.0)), "a Linear transform feeds a Real input from a Real, Integer or "
                                              "Enumeration output"),
    (("A.real_out", "B.real_in", ValueMap(((1, 2),))), "a ValueMap connects Integer, Enumeration and Boolean"),
    (("A.bool_out", "B.int_in", ValueMap(((1, 2),))), "the ValueMap's source value 1 is not a Boolean value: "
                                                     "give true or false"),
    (("A.int_out", "B.int_in", ValueMap(((1, 2 ** 31),))), "the ValueMap's destination value 2147483648 is not "
                                                          "a Integer value"),
    (("A.int_out", "B.bool_in", ValueMap(((1, True),))), "an unmapped Integer value is no Boolean: give the "
                                                        "ValueMap unmapped='error'"),
])
def test_a_connection_its_types_do_not_allow_is_refused_in_one_line(c_fmus, connection, wanted):
    with pytest.raises(ConfigurationError) as err:
        pass_through(c_fmus, "python", [connection])
    assert wanted in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("name, values, wanted", [
    ("A.int_in", [1.5] * 8, "input signal A.int_in = 1.5 at t = 0 s: A.int_in takes whole numbers"),
    ("A.bool_in", [0, 1, 2] + [0] * 5, "input signal A.bool_in = 2 at t = 0.5 s: A.bool_in takes true or false"),
    ("A.string_in", ["a", 3] + ["b"] * 6, "input signal A.string_in = 3 at t = 0.25 s: A.string_in takes strings"),
])
def test_input_signal_values_not_of_the_inputs_type_are_refused(c_fmus, name, values, wanted):
    with pytest.raises(ConfigurationError) as err:
        pass_through(c_fmus, "python", [], Table({name: values})).run(2.0)
    assert str(err.value).startswith(wanted)


# --- typed results and result.csv -----------------------------------------------------------------

def typed_result():
    from cosim.master.result import Result

    strings = ["", "a,b", 'q"x', "line\nbreak", " sp ", "12"]
    data = np.array([[0.5, 3, 2, 1, 0], [-0.0, -7, 1, 0, 1], [float("nan"), 2**31 - 1, 3, 1, 2],
                     [1e-7, -2**31, 1, 0, 3], [float("inf"), 0, 2, 1, 4], [2.0, 1, 1, 0, 5]])
    return Result(np.arange(6) * 0.1, ["A.r", "A.i", "A.e", "A.b", "A.s"], data,
                  types=["Real", "Integer", "Enumeration", "Boolean", "String"], strings=strings)


def test_result_columns_have_their_types():
    r = typed_result()
    assert r.column("A.i").dtype == np.int64 and r["A.i"].tolist() == [3, -7, 2**31 - 1, -2**31, 0, 1]
    assert r["A.e"].tolist() == [2, 1, 3, 1, 2, 1] and r["A.b"].dtype == bool
    assert r["A.b"].tolist() == [True, False, True, False, True, False]
    assert r["A.s"].tolist() == ["", "a,b", 'q"x', "line\nbreak", " sp ", "12"]
    assert r["A.r"].dtype == np.float64 and r.type_of("A.s") == "String" and r.type_of("time") == "Real"
    picked = r.select(["A.s", "A.b"])
    assert picked.types == ["String", "Boolean"] and picked["A.s"].tolist() == r["A.s"].tolist()


def test_to_csv_writes_integers_booleans_and_quoted_strings_that_any_csv_reader_gets_back(tmp_path):
    import csv

    path = typed_result().to_csv(tmp_path / "r.csv")
    text = path.read_text()
    assert text.splitlines()[:3] == ["time,A.r,A.i,A.e,A.b,A.s", '0.0,0.5,3,2,true,""', "0.1,-0.0,-7,1,false,\"a,b\""]
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    assert [row[5] for row in rows[1:]] == ["", "a,b", 'q"x', "line\nbreak", " sp ", "12"]
    assert [row[4] for row in rows[1:]] == ["true", "false", "true", "false", "true", "false"]
    assert [int(row[2]) for row in rows[1:]] == [3, -7, 2**31 - 1, -2**31, 0, 1]


@pytest.mark.parametrize("how", ["metadata", "types", "inferred"])
def test_from_csv_reads_every_column_back_with_its_type(tmp_path, how):
    import json

    from cosim.runs.provenance import csv_metadata
    from cosim.master.result import Result

    r = typed_result()
    path = r.to_csv(tmp_path / "result.csv")
    columns = {n: {"unit": "", "description": "", "type": t} for n, t in zip(r.names, r.types)}
    if how == "metadata":
        (tmp_path / "result.csv-metadata.json").write_text(json.dumps(csv_metadata("result.csv", columns, r.names)))
    back = Result.from_csv(path, types=r.types if how == "types" else None)
    expected = {"metadata": ["Real", "Integer", "Integer", "Boolean", "String"], "types": r.types,
                "inferred": ["Real", "Integer", "Integer", "Boolean", "String"]}[how]
    assert back.types == expected
    assert back.time.tobytes() == r.time.tobytes() and back["A.r"].tobytes() == r["A.r"].tobytes()
    for name in ("A.i", "A.e", "A.b", "A.s"):
        assert back[name].tolist() == r[name].tolist()
    only_numbers = Result(r.time, ["A.s"], np.zeros((6, 1)), types=["String"], strings=["12"])
    only_numbers.to_csv(tmp_path / "n.csv")
    assert Result.from_csv(tmp_path / "n.csv").types == ["Integer"]              # what it looks like
    assert Result.from_csv(tmp_path / "n.csv", types=["String"])["A.s"].tolist() == ["12"] * 6


def test_the_csv_metadata_gives_each_columns_datatype(c_fmus):
    from cosim.runs.provenance import column_info, csv_metadata

    m = pass_through(c_fmus, "python")
    meta = csv_metadata("result.csv", column_info(m, m.recorded_names), m.recorded_names)
    types = {c["name"]: c["datatype"] for c in meta["tableSchema"]["columns"]}
    assert types == {"time": "double", "A.real_out": "double", "A.x_exact": "double", "A.int_out": "integer",
                     "A.enum_out": "integer", "A.bool_out": "boolean", "A.string_out": "string",
                     "B.real_out": "double", "B.x_exact": "double", "B.int_out": "integer",
                     "B.enum_out": "integer", "B.bool_out": "boolean", "B.string_out": "string"}


@pytest.mark.parametrize("loop", ["python", "native"])
def test_the_csv_streamed_during_a_run_of_every_type_is_the_file_to_csv_writes(c_fmus, native, tmp_path, monkeypatch,
                                                                              loop):
    from cosim.master.result import CsvStream

    monkeypatch.setattr("cosim.master.loop._TELL_EVERY", 0.0)               # a row at a time
    m = pass_through(c_fmus, loop, signals=Typed())
    stream = CsvStream(tmp_path / "s.csv", ["time", *m.recorded_names], types=m.recorded_types, strings=m.strings)
    r = m.run(2.0, on_rows=stream.rows)
    assert stream.close() == len(r) == 9
    assert (tmp_path / "s.csv").read_bytes() == r.to_csv(tmp_path / "r.csv").read_bytes()
    assert b'"a:3,""q"""' in (tmp_path / "s.csv").read_bytes()


def test_the_csv_of_a_real_only_run_is_unchanged(fmus, tmp_path):
    """The bytes of one polars frame of Float64 columns (the writer of Real-only results before types)."""
    import io

    import polars as pl

    r = belt(fmus, "native").run(0.01)
    frame = pl.DataFrame([pl.Series("time", r.time)] + [pl.Series(n, r.data[:, j]) for j, n in enumerate(r.names)])
    expected = io.BytesIO()
    frame.write_csv(expected, line_terminator="\n")
    assert r.to_csv(tmp_path / "r.csv").read_bytes() == expected.getvalue()
    assert r.types == ["Real"] * len(r.names)


# --- an FMU that ends the simulation (terminateSimulation) ----------------------------------------

COUNTER_END = "terminated by C at t = 9 s: terminated at t = 9 s: the simulation ends here (fmi2Terminated)"


@pytest.mark.parametrize("every", [1, 4])
def test_an_fmu_that_ends_the_simulation_ends_the_run_normally_as_fmpy_does(c_fmus, native, every):
    from fmpy import simulate_fmu

    py, c = both(lambda loop: Master({"C": c_fmus["Counter"]}, step=0.25, record_every=every, loop=loop), 10.0)
    assert_identical(py, c)
    assert py.status == c.status == COUNTER_END and py.ok
    assert py.time[-1] == 9.0 and py["C.count"][-1] == 9
    reference = simulate_fmu(str(c_fmus["Counter"]), stop_time=10.0, step_size=0.25, output_interval=0.25 * every)
    assert py.time.tolist() == reference["time"].tolist() and py["C.count"].tolist() == reference["count"].tolist()


def test_the_run_ends_at_the_fmus_last_successful_time_inside_a_step(c_fmus, native):
    from fmpy import simulate_fmu

    py, c = both(lambda loop: Master({"C": c_fmus["Counter"]}, parameters={"C.t_end": 9.1}, step=0.4, loop=loop), 10.0)
    assert_identical(py, c)
    assert py.status.startswith("terminated by C at t = 9.1 s: ") and py.time[-2:].tolist() == [8.8, 9.1]
    reference = simulate_fmu(str(c_fmus["Counter"]), stop_time=10.0, step_size=0.4, output_interval=0.4,
                             start_values={"t_end": 9.1})
    assert py.time.tolist() == reference["time"].tolist() and py["C.count"].tolist() == reference["count"].tolist()


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_component_ending_the_simulation_ends_a_system_run_in_both_loops(c_fmus, native, algorithm):
    """The last row holds the counter's count at 9 s; P (after it) has not made that step."""
    def make(loop):
        return Master({"C": c_fmus["Counter"], "P": c_fmus["TypesPassThrough"]}, [("C.count", "P.int_in")],
                      step=0.5, algorithm=algorithm, record=["C.count", "P.int_out"], loop=loop)
    py, c = both(make, 20.0)
    assert_identical(py, c)
    assert py.status == c.status == COUNTER_END and len(py) == 19
    assert py["C.count"][-1] == 9 and py["P.int_out"][-1] == py["P.int_out"][-2]


def test_a_discard_that_does_not_end_the_simulation_stays_an_error(fmus):
    """pythonfmu FMUs cannot end a simulation: their discard (the belt leaving its stroke) is a failure."""
    exp = get_experiment("belt-sigmoid").with_parameters({"Trajectory.A": 2.0})
    m = Master({c: fmus[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
               step=exp.step, order=exp.order)
    with pytest.raises(master.CoSimulationError) as err:
        m.run(3.0)
    assert err.value.status == "discard" and "has left its stroke" in str(err.value)
    assert err.value.result.status.startswith("failed at t = ") and not err.value.result.ok


def test_cosim_run_of_a_system_that_an_fmu_ends_exits_0_with_the_status_in_metrics(c_fmus, tmp_path, capsys):
    import json
    import shutil

    from cosim.cli import main

    shutil.copy(c_fmus["Counter"], tmp_path / "Counter.fmu")
    (tmp_path / "counter.toml").write_text('stop_time = 10.0\nstep = 0.25\n[components]\nC = "Counter.fmu"\n')
    assert main(["run", str(tmp_path / "counter.toml"), "--out", str(tmp_path / "out")]) == 0
    assert f"the run ended before its stop time, {COUNTER_END}" in capsys.readouterr().out
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["status"] == COUNTER_END
    lines = (tmp_path / "out" / "result.csv").read_text().splitlines()
    assert lines[0] == "time,C.count" and lines[-1] == "9.0,9" and len(lines) == 38
    meta = json.loads((tmp_path / "out" / "result.csv-metadata.json").read_text())
    assert [c["datatype"] for c in meta["tableSchema"]["columns"]] == ["double", "integer"]
