"""The master before the first step: start values of every type, what a host may set, declared ranges,
the initialisation exchange (dependency order, algebraic loops) and the messages for misspelt names.

The FMUs are the C test FMUs of tests/c_fmus (not built with pythonfmu); where one FMU runs alone, the
t = 0 row is compared with fmpy.simulate_fmu's.
"""

from __future__ import annotations

import re
import shutil
import zipfile

import pytest
from fmpy import read_model_description, simulate_fmu

from cosim.master.initialisation import INIT_ATOL, INIT_RTOL, initial_dependencies
from cosim.master.loop import ConfigurationError, Master, \
    start_value_refusal
from tests.c_fmus import build_c_fmu
from tests.test_bad_input import cosim, one_line_error, rewrite


@pytest.fixture(scope="module")
def c_fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("c_fmus")
    return {name: build_c_fmu(name, out) for name in ("TypesPassThrough", "Feedthrough", "IntegerSource")}


def first_row(result) -> dict:
    return {name: result[name][0] for name in result.names}


# --- start values -----------------------------------------------------------------------------

def test_an_enumeration_takes_an_item_name_or_its_number_and_refuses_the_rest_listing_the_items(c_fmus):
    tpt = {"TypesPassThrough": c_fmus["TypesPassThrough"]}
    for value, code in (("fast", 3), (" slow ", 2), (1, 1), ("3", 3), (2.0, 2)):
        m = Master(tpt, parameters={"TypesPassThrough.enum_in": value})
        assert [(c, v.name, x) for c, v, x in m.parameters] == [("TypesPassThrough", "enum_in", code)]
        assert type(m.parameters[0][2]) is int
    for value in ("medium", 0, 4, True, 1.5):
        with pytest.raises(ConfigurationError, match=r"^TypesPassThrough.enum_in = .* is not a known value: give one "
                                                     r"of off \(1\), slow \(2\), fast \(3\)$"):
            Master(tpt, parameters={"TypesPassThrough.enum_in": value})


def test_start_values_of_every_type_and_of_an_exact_output_give_the_first_row_fmpy_gives(c_fmus):
    """x_exact is an output with initial exact: FMI 2.0 lets a host give it a start value, as fmpy does."""
    path = c_fmus["TypesPassThrough"]
    ours = {"real_in": 3.0, "gain": 2.0, "offset": 0.5, "x_exact": 2.0, "e": 1.5, "int_in": 4, "int_offset": 3,
            "enum_in": "fast", "bool_in": "true", "invert": "1", "string_in": "x", "prefix": "p-"}
    theirs = {**ours, "enum_in": 3, "bool_in": True, "invert": True}
    result = Master({"T": path}, parameters={f"T.{k}": v for k, v in ours.items()}, step=0.1).run(0.5)
    outputs = ["real_out", "x_exact", "int_out", "enum_out", "bool_out", "string_out"]
    reference = simulate_fmu(str(path), start_values=theirs, stop_time=0.5, step_size=0.1, output_interval=0.1,
                             output=outputs)
    row = first_row(result)
    assert {name: row[f"T.{name}"] for name in outputs} == {
        "real_out": 6.5, "x_exact": 2.0, "int_out": 7, "enum_out": 3, "bool_out": False, "string_out": "p-x"}
    assert {name: row[f"T.{name}"] for name in outputs if name != "string_out"} == \
        {name: reference[name][0] for name in outputs if name != "string_out"}
    assert result["T.x_exact"] == pytest.approx(reference["x_exact"], rel=1e-12)   # e real_in integrated from 2


@pytest.mark.parametrize("name, why", [
    ("T.real_out", 'T.real_out takes no start value: it is an output the FMU calculates (initial="calculated"); '
                   "FMI 2.0 lets a host set parameters, inputs and variables with initial exact or approx"),
    ("T.int_out", 'it is an output the FMU calculates (initial="calculated")'),
])
def test_a_calculated_output_is_refused_saying_why(c_fmus, name, why):
    with pytest.raises(ConfigurationError, match=re.escape(why)):
        Master({"T": c_fmus["TypesPassThrough"]}, parameters={name: 1})


MODEL = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Kinds" guid="{00000000-0000-0000-0000-000000000001}">
  <CoSimulation modelIdentifier="Kinds"/>
  <ModelVariables>
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="c" valueReference="1" causality="local" variability="constant"><Real start="3"/></ScalarVariable>
    <ScalarVariable name="cp" valueReference="2" causality="calculatedParameter" variability="fixed"><Real/></ScalarVariable>
    <ScalarVariable name="p" valueReference="3" causality="parameter" variability="tunable"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="4" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="guess" valueReference="5" causality="local" variability="continuous" initial="approx"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="6" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="z" valueReference="7" causality="output" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="w" valueReference="8" causality="local" variability="continuous"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="7" dependencies=""/><Unknown index="8"/></Outputs>
    <InitialUnknowns><Unknown index="8" dependencies="5"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def test_what_fmi2_lets_a_host_set_before_initialisation_and_why_not_the_rest(tmp_path):
    (tmp_path / "modelDescription.xml").write_text(MODEL)
    md = read_model_description(str(tmp_path / "modelDescription.xml"))
    why = {v.name: start_value_refusal(v) for v in md.modelVariables}
    assert {name for name, reason in why.items() if reason is None} == {"p", "u", "guess", "y"}
    assert why["time"] == "is the independent variable (time): give the start time instead"
    assert why["c"] == "is a constant (its value 3 is fixed by the FMU)"
    assert why["cp"] == "is a calculatedParameter: the FMU computes it from its parameters"
    assert why["z"] == 'is an output the FMU calculates (initial="calculated")'
    assert why["w"] == 'is a local the FMU calculates (initial="calculated")'


def test_initial_dependencies_read_initial_unknowns_then_outputs(tmp_path):
    """y (initial exact) is only in Outputs: none there; z's InitialUnknowns entry (u) wins over its Outputs
    entry (no dependencies attribute: every input)."""
    (tmp_path / "modelDescription.xml").write_text(MODEL)
    md = read_model_description(str(tmp_path / "modelDescription.xml"))
    assert initial_dependencies(md) == {"y": set(), "z": {"u"}}
    md.outputs[0].dependencies = None                     # y: no dependencies attribute, every input
    md.initialUnknowns[0].dependencies = []               # z: none at initialisation
    assert initial_dependencies(md) == {"y": {"u"}, "z": set()}
    md.initialUnknowns.clear()                            # z: its Outputs entry, no attribute
    assert initial_dependencies(md) == {"y": {"u"}, "z": {"u"}}


# --- declared ranges ----------------------------------------------------------------------------

@pytest.mark.parametrize("name, value, message", [
    ("e", 0.3, "T.e = 0.3 is below its minimum 0.5 (range 0.5 to 2)"),
    ("e", "2.5", "T.e = 2.5 is above its maximum 2 (range 0.5 to 2)"),
    ("real_in", -11, "T.real_in = -11 V is below its minimum -10 V (range -10 to 10 V)"),
])
def test_a_value_outside_the_declared_range_is_refused_before_the_run_with_the_range(c_fmus, name, value, message):
    with pytest.raises(ConfigurationError, match=f"^{re.escape(message)}$"):
        Master({"T": c_fmus["TypesPassThrough"]}, parameters={f"T.{name}": value})
    for inside in (0.5, 2, 1.25) if name == "e" else (-10, 10):
        Master({"T": c_fmus["TypesPassThrough"]}, parameters={f"T.{name}": inside})


def test_the_cli_refuses_a_value_below_the_declared_minimum_in_one_line(c_fmus, tmp_path):
    toml = tmp_path / "one.toml"
    shutil.copy(c_fmus["TypesPassThrough"], tmp_path / "TypesPassThrough.fmu")
    toml.write_text('stop_time = 1.0\nstep = 0.1\n[components]\nTypesPassThrough = "TypesPassThrough.fmu"\n')
    proc = cosim("run", str(toml), "--set", "TypesPassThrough.e=0.3", "--out", str(tmp_path / "out"))
    assert one_line_error(proc) == "cosim: error: TypesPassThrough.e = 0.3 is below its minimum 0.5 (range 0.5 to 2)"
    assert not (tmp_path / "out").exists()


# --- the initialisation exchange ------------------------------------------------------------------

def test_the_first_row_follows_connected_values_through_a_chain_in_dependency_order(c_fmus):
    """T.x_exact (start 2) -> A.u; A.y = 3 u + 1 -> B.u; B.y = -2 u + 0.5. Listed B before A, yet the
    t = 0 row holds A.y = 7 and B.y = -13.5, not the values from the inputs' start values (1 and 0.5)."""
    fmus = {"B": c_fmus["Feedthrough"], "A": c_fmus["Feedthrough"], "T": c_fmus["TypesPassThrough"]}
    params = {"T.x_exact": 2.0, "A.k": 3.0, "A.b": 1.0, "B.k": -2.0, "B.b": 0.5}
    for algorithm in ("gauss-seidel", "jacobi"):
        m = Master(fmus, [("A.y", "B.u"), ("T.x_exact", "A.u")], parameters=params, step=0.1, algorithm=algorithm,
                   record=["T.x_exact", "A.y", "B.y"])
        row = first_row(m.run(0.2))
        assert row == {"T.x_exact": 2.0, "A.y": 7.0, "B.y": -13.5}


def test_a_transform_on_a_connection_applies_at_initialisation_too(c_fmus):
    from cosim.master.coupling import Linear

    fmus = {"T": c_fmus["TypesPassThrough"], "A": c_fmus["Feedthrough"]}
    m = Master(fmus, [("T.x_exact", "A.u", Linear(1000.0, 5.0))], parameters={"T.x_exact": 2.0}, step=0.1,
               record=["A.y"])
    assert first_row(m.run(0.1)) == {"A.y": 2005.0}


def test_an_algebraic_loop_at_initialisation_is_iterated_to_its_fixed_point(c_fmus):
    """F.u = G.y, G.u = F.y with y = 0.5 u + 1 each: the fixed point is y = 2 for both."""
    fmus = {"F": c_fmus["Feedthrough"], "G": c_fmus["Feedthrough"]}
    m = Master(fmus, [("F.y", "G.u"), ("G.y", "F.u")], step=0.1,
               parameters={"F.k": 0.5, "F.b": 1.0, "G.k": 0.5, "G.b": 1.0})
    row = first_row(m.run(0.1))
    for name in ("F.y", "G.y"):
        assert abs(row[name] - 2.0) <= 10 * (INIT_ATOL + INIT_RTOL * 2.0), row


def test_an_algebraic_loop_that_does_not_converge_is_refused_naming_its_variables(c_fmus):
    fmus = {"F": c_fmus["Feedthrough"], "G": c_fmus["Feedthrough"]}
    m = Master(fmus, [("F.y", "G.u"), ("G.y", "F.u")], step=0.1, parameters={"F.k": 2.0, "G.k": -1.5, "F.b": 1.0})
    with pytest.raises(ConfigurationError) as err:
        m.run(0.1)
    message = str(err.value)
    assert message.startswith("the algebraic loop at initialisation through ")
    assert set(message.split(" through ")[1].split(" has ")[0].split(", ")) == {"F.y", "G.u", "G.y", "F.u"}
    assert "has not converged after 100 sweeps (relative tolerance 1e-10, absolute 1e-12)" in message
    assert "\n" not in message


def test_values_of_every_type_pass_at_initialisation(c_fmus):
    """A's outputs from its start values; B's t = 0 row from A's, through connections of every type."""
    fmus = {"B": c_fmus["TypesPassThrough"], "A": c_fmus["TypesPassThrough"]}
    links = [(f"A.{t}_out", f"B.{t}_in") for t in ("real", "int", "enum", "bool", "string")]
    start = {"A.real_in": 1.5, "A.int_in": 4, "A.enum_in": "slow", "A.bool_in": True, "A.string_in": "s",
             "A.prefix": "a:", "B.prefix": "b:", "B.int_offset": 10, "B.invert": True, "B.gain": 3.0}
    row = first_row(Master(fmus, links, parameters=start, step=0.1, loop="python").run(0.1))
    assert {k: row[k] for k in ("B.real_out", "B.int_out", "B.enum_out", "B.bool_out", "B.string_out")} == {
        "B.real_out": 4.5, "B.int_out": 14, "B.enum_out": 2, "B.bool_out": False, "B.string_out": "b:a:s"}


class AtStart:
    """Input signals that hold one value each (``values``: name -> value)."""

    def __init__(self, values):
        self.names, self.values = list(values), list(values.values())

    def values_at(self, times):
        return [[v] * len(times) for v in self.values]


def test_input_signals_hold_their_start_values_in_initialisation_mode(c_fmus):
    """An input signal's value at t0 is set before the exchange: A.y(0) = 3 * 2 + 1, and it reaches B."""
    fmus = {"A": c_fmus["Feedthrough"], "B": c_fmus["Feedthrough"]}
    m = Master(fmus, [("A.y", "B.u")], parameters={"A.k": 3.0, "A.b": 1.0}, step=0.1, inputs=AtStart({"A.u": 2.0}))
    assert first_row(m.run(0.2)) == {"A.y": 7.0, "B.y": 7.0}


def test_a_value_a_strict_value_map_does_not_hold_at_initialisation_stops_the_run_at_t0(c_fmus):
    """S.i1 is 0 at t = 0 and 1 after the first step, which is all B gets while stepping (Gauss-Seidel)."""
    from cosim.master.coupling import ValueMap
    from cosim.master.loop import CoSimulationError

    fmus = {"S": c_fmus["IntegerSource"], "B": c_fmus["TypesPassThrough"]}
    m = Master(fmus, [("S.i1", "B.bool_in", ValueMap(((1, True),), unmapped="error"))], step=0.5)
    with pytest.raises(CoSimulationError) as err:
        m.run(0.5)
    assert str(err.value) == ("B: the connection S.i1 -> B.bool_in at t = 0 s returned a value its ValueMap "
                              "does not hold: 0 (mapped are 1)")


# --- messages -----------------------------------------------------------------------------------------

def test_a_misspelt_name_gets_the_valid_names_and_the_closest_not_a_story_about_the_file(c_fmus, tmp_path):
    """A component named after the file, whose model is named otherwise (a VanDerPol.fmu whose modelName is
    'Van der Pol oscillator'): that is no file holding another model."""
    fmu = tmp_path / "VanDerPol.fmu"
    shutil.copy(c_fmus["Feedthrough"], fmu)
    with pytest.raises(ConfigurationError) as err:
        Master({"VanDerPol": fmu}, parameters={"VanDerPol.kk": 2})
    assert str(err.value) == "VanDerPol has no parameter or input 'kk': valid names are b, k, u (did you mean 'k'?)"
    with pytest.raises(ConfigurationError, match=r"unknown component 'VanDerPo' in 'VanDerPo.k': components are "
                                                 r"VanDerPol \(did you mean 'VanDerPol'\?\)$"):
        Master({"VanDerPol": fmu}, parameters={"VanDerPo.k": 2})


def test_identify_on_an_fmu_without_units_says_so(tmp_path):
    from tests.fmu_helpers import build_c_plant

    plant = build_c_plant(tmp_path)
    bare = re.sub(rb' unit="[^"]*"', b"", model_xml(plant))
    fmu = rewrite(plant, tmp_path / "NoUnits.fmu", replace={"modelDescription.xml": bare})
    proc = cosim("identify", str(fmu), "--input", "u", "--output", "y")
    assert proc.returncode == 0, proc.stderr
    first = proc.stdout.splitlines()[0]
    assert re.fullmatch(r"GB = [0-9.]+ \(the FMU declares no units for y and u\)", first), first
    assert "?" not in proc.stdout
    from cosim.systems.tuning import estimate_gb

    current = rewrite(plant, tmp_path / "NoCurrentUnit.fmu",
                      replace={"modelDescription.xml": model_xml(plant).replace(b'unit="A"', b"")})
    assert estimate_gb(current, "u", "y").unit == "(the FMU declares no unit for u)"
    assert estimate_gb(plant, "u", "y").unit == "m/(A.s2)"


def model_xml(fmu) -> bytes:
    """The modelDescription.xml of an FMU file."""
    with zipfile.ZipFile(fmu) as z:
        return z.read("modelDescription.xml")
