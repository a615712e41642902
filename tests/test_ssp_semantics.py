"""SSP 1.0 as the standard means it, in `cosim run FILE.ssp` (cosim.hosts.ssp.load_ssp): units, connection
transformations, parameter binding precedence, the SSD as the truth over the project's annotation,
the DefaultExperiment's start, `--step-size`, what is refused by name, and `--controller` and the
controllers study on an archive. The archives are variants of `cosim export-ssp belt-sigmoid`.
"""

from __future__ import annotations

import re
import zipfile

import numpy as np
import pytest
from lxml import etree

from cosim.cli import main
from cosim.master.coupling import Linear, ValueMap
from cosim.master.loop import ConfigurationError
from cosim.master.result import Result
from cosim.runs.runner import run_experiment
from cosim.hosts.ssp import NAMESPACES, export_ssp, load_ssp
from cosim.studies.swaps import apply_controller

STOP = 0.05
SSV_NS = 'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"'
SSC_NS = 'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"'


@pytest.fixture(scope="module")
def belt(fmus, tmp_path_factory):
    """`cosim export-ssp belt-sigmoid` with a short stop time."""
    return export_ssp("belt-sigmoid", tmp_path_factory.mktemp("belt") / "belt.ssp", stop_time=STOP)


def _variant(src, dst, ssd=lambda s: s, members=None):
    """A copy of the archive ``src`` with its SSD edited by ``ssd`` and ``members`` added or replaced."""
    members = members or {}
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            if name in members:
                continue
            data = zin.read(name)
            if name == "SystemStructure.ssd":
                data = ssd(data.decode()).encode()
            zout.writestr(name, data)
        for name, data in members.items():
            zout.writestr(name, data)
    return dst


def _connection(start: str, end: str, inner: str = "", **attrs) -> str:
    """The SSD text of a connection start -> end (Component.connector), with a transformation inside."""
    (a, ac), (b, bc) = start.split("."), end.split(".")
    more = "".join(f' {k}="{v}"' for k, v in attrs.items())
    return (f'<ssd:Connection startElement="{a}" startConnector="{ac}" endElement="{b}" endConnector="{bc}"{more}>'
            f"{inner}</ssd:Connection>")


def _replace_connection(ssd: str, start: str, end: str, new: str) -> str:
    (a, ac), (b, bc) = start.split("."), end.split(".")
    old = re.compile(rf'<ssd:Connection startElement="{a}" startConnector="{ac}" endElement="{b}" '
                     rf'endConnector="{bc}"\s*/>')
    assert old.search(ssd), f"no connection {start} -> {end} in the SSD"
    return old.sub(new, ssd)


def _connector_unit(ssd: str, component: str, connector: str, unit: str) -> str:
    """The SSD with a Real connector declared in ``unit``."""
    root = etree.fromstring(ssd.encode())
    k = root.find(f"ssd:System/ssd:Elements/ssd:Component[@name='{component}']/ssd:Connectors/"
                  f"ssd:Connector[@name='{connector}']", NAMESPACES)
    k.find("ssc:Real", NAMESPACES).set("unit", unit)
    return etree.tostring(root, encoding="unicode")


def _add_units(ssd: str, units: str) -> str:
    """Unit definitions added to the SSD's ssd:Units."""
    return ssd.replace("<ssd:Units>", f"<ssd:Units>{units}", 1)


def _add_component_binding(ssd: str, component: str, parameters: str) -> str:
    """An inline ParameterBinding appended to a component's (after its own ones)."""
    binding = (f'<ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="extra">'
               f"<ssv:Parameters>{parameters}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>"
               f"</ssd:ParameterBinding>")
    start = ssd.index(f'<ssd:Component name="{component}"')
    end = ssd.index("</ssd:Component>", start)
    body = ssd[start:end]
    if "</ssd:ParameterBindings>" in body:
        body = body.replace("</ssd:ParameterBindings>", binding + "</ssd:ParameterBindings>")
    else:
        body += f"<ssd:ParameterBindings>{binding}</ssd:ParameterBindings>"
    return ssd[:start] + body + ssd[end:]


def _add_system_binding(ssd: str, parameters: str) -> str:
    binding = (f'<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
               f'<ssv:ParameterSet version="1.0" name="system"><ssv:Parameters>{parameters}</ssv:Parameters>'
               f"</ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>")
    return ssd.replace("<ssd:Annotations>", binding + "<ssd:Annotations>", 1)


def _real(name: str, value, unit: str | None = None) -> str:
    u = f' unit="{unit}"' if unit else ""
    return f'<ssv:Parameter name="{name}"><ssv:Real value="{value}"{u}/></ssv:Parameter>'


def _load(path, tmp_path, **kw):
    return load_ssp(path, extract_to=tmp_path / "x", **kw)


def _refused(path, tmp_path, capsys, *extra):
    """`cosim run` of the archive: exit 2 and its one line on stderr."""
    assert main(["run", str(path), "--out", str(tmp_path / "o"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


# --- connection transformations -----------------------------------------------------------------
@pytest.mark.parametrize("connection, written, linear, expected", [
    (("BeltDrive.y", "AdalineSmc.y"), ("BeltDrive.y", "AdalineSmc.y"), 'factor="1000" offset="5"', Linear(1000.0, 5.0)),
    # SSP: start and end do not say the direction; the connectors' kinds do
    (("AdalineSmc.u", "BeltDrive.i_ref"), ("BeltDrive.i_ref", "AdalineSmc.u"), 'factor="0.5"', Linear(0.5, 0.0)),
])
def test_a_linear_transformation_is_the_connections_transform(belt, tmp_path, connection, written, linear, expected):
    ssp = _variant(belt, tmp_path / "lin.ssp", lambda s: _replace_connection(
        s, *connection, _connection(*written, f"<ssc:LinearTransformation {linear}/>")))
    exp = _load(ssp, tmp_path)
    assert (*connection, expected) in exp.connections
    assert ("Trajectory.y", "AdalineSmc.y_ref") in exp.connections          # the others carry none


def _reference_in_mm(linear: str, **attrs):
    """An SSD edit: Trajectory.y (no unit in its FMU) declared in mm, its connection to AdalineSmc.y_ref
    (in m) carrying the LinearTransformation ``linear``."""
    def edit(s):
        s = _add_units(s, '<ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>')
        s = _connector_unit(s, "Trajectory", "y", "mm")
        return _replace_connection(s, "Trajectory.y", "AdalineSmc.y_ref",
                                   _connection("Trajectory.y", "AdalineSmc.y_ref", linear, **attrs))
    return edit


def test_connector_units_convert_on_the_connection_before_the_linear_transformation(belt, tmp_path):
    edit = _reference_in_mm('<ssc:LinearTransformation factor="2" offset="0.5"/>')
    exp = _load(_variant(belt, tmp_path / "mm.ssp", edit), tmp_path)
    (transform,) = [c[2] for c in exp.connections if c[:2] == ("Trajectory.y", "AdalineSmc.y_ref")]
    # mm -> m first, then target = 2 source + 0.5 in the target's unit
    assert transform == Linear(0.001 * 2, 0.5)
    assert transform(200.0) == pytest.approx(0.9, rel=1e-15)


def test_suppress_unit_conversion_leaves_only_the_linear_transformation(belt, tmp_path):
    edit = _reference_in_mm('<ssc:LinearTransformation factor="3"/>', suppressUnitConversion="true")
    exp = _load(_variant(belt, tmp_path / "sup.ssp", edit), tmp_path)
    assert ("Trajectory.y", "AdalineSmc.y_ref", Linear(3.0, 0.0)) in exp.connections


@pytest.mark.parametrize("inner, message", [
    ('<ssc:BooleanMappingTransformation><ssc:MapEntry source="true" target="false"/>'
     "</ssc:BooleanMappingTransformation>", "ssc:BooleanMappingTransformation is for Boolean connectors, not "
                                            "Real -> Real"),
    ('<ssc:IntegerMappingTransformation><ssc:MapEntry source="1" target="2"/></ssc:IntegerMappingTransformation>',
     "ssc:IntegerMappingTransformation is for Integer or Enumeration connectors, not Real -> Real"),
    ('<ssc:LinearTransformation factor="much"/>', "factor='much'"),
])
def test_a_transformation_on_the_wrong_type_is_refused(belt, tmp_path, capsys, inner, message):
    ssp = _variant(belt, tmp_path / "bad.ssp", lambda s: _replace_connection(
        s, "BeltDrive.y", "AdalineSmc.y", _connection("BeltDrive.y", "AdalineSmc.y", inner)))
    line = _refused(ssp, tmp_path, capsys)
    assert message in line and "BeltDrive.y -> AdalineSmc.y" in line and str(ssp) in line


def test_mapping_transformations_give_a_value_map_that_keeps_unmapped_values():
    from cosim.systems.ssp_reader import _mapping

    el = etree.fromstring(f'<ssc:IntegerMappingTransformation {SSC_NS}><ssc:MapEntry source="1" target="10"/>'
                          '<ssc:MapEntry source="2" target="20"/></ssc:IntegerMappingTransformation>')
    m = _mapping("here", el, "IntegerMappingTransformation", None, None)
    assert m == ValueMap(((1, 10), (2, 20)), unmapped="keep") and (m(1), m(2), m(3)) == (10, 20, 3)
    el = etree.fromstring(f'<ssc:BooleanMappingTransformation {SSC_NS}><ssc:MapEntry source="true" target="false"/>'
                          '</ssc:BooleanMappingTransformation>')
    m = _mapping("here", el, "BooleanMappingTransformation", None, None)
    assert (m(True), m(False)) == (False, False)

    class Var:                                       # an Enumeration variable as fmpy reads it
        def __init__(self, name, items):
            self.name = name
            self.declaredType = type("T", (), {"items": [type("I", (), {"name": n, "value": v})
                                                         for n, v in items]})

    el = etree.fromstring(f'<ssc:EnumerationMappingTransformation {SSC_NS}><ssc:MapEntry source="low" target="LO"/>'
                          '</ssc:EnumerationMappingTransformation>')
    m = _mapping("here", el, "EnumerationMappingTransformation", Var("a", [("low", 1), ("high", 2)]),
                 Var("b", [("LO", 7), ("HI", 8)]))
    assert m == ValueMap(((1, 7),), unmapped="keep")
    el = etree.fromstring(f'<ssc:IntegerMappingTransformation {SSC_NS}><ssc:MapEntry source="1" target="10"/>'
                          '<ssc:MapEntry source="1" target="20"/></ssc:IntegerMappingTransformation>')
    with pytest.raises(ConfigurationError, match="maps one source value twice"):
        _mapping("here", el, "IntegerMappingTransformation", None, None)


# --- units of parameter values ------------------------------------------------------------------
@pytest.mark.parametrize("units_in", ["ssd", "ssv"])
def test_an_ssv_value_is_converted_from_its_unit_to_the_variables(belt, tmp_path, units_in):
    """4000 g of load is 4 kg (BeltDrive.m_load is in kg), whether the SSD or the SSV defines g; the
    run is the TOML experiment's with m_load = 4, value for value."""
    gram = '<ssc:Unit name="g"><ssc:BaseUnit kg="1" factor="0.001"/></ssc:Unit>'
    ssv = (f'<?xml version="1.0" encoding="UTF-8"?><ssv:ParameterSet {SSV_NS} {SSC_NS} version="1.0" name="b">'
           f'<ssv:Parameters>{_real("m_load", 4000, "g")}</ssv:Parameters>'
           + (f"<ssv:Units>{gram}</ssv:Units>" if units_in == "ssv" else "") + "</ssv:ParameterSet>")

    ssp = _variant(belt, tmp_path / "g.ssp", lambda s: _bind_file(_add_units(s, gram) if units_in == "ssd" else s,
                                                                  "BeltDrive", "resources/BeltDrive.ssv"),
                   {"resources/BeltDrive.ssv": ssv})
    exp = _load(ssp, tmp_path)
    assert exp.parameters["BeltDrive.m_load"] == 4.0
    a = run_experiment(exp)
    b = run_experiment("belt-sigmoid", {"BeltDrive.m_load": 4.0}, stop_time=STOP)
    assert a.result.names == b.result.names
    np.testing.assert_array_equal(a.result.data, b.result.data)


def _bind_file(ssd: str, component: str, source: str) -> str:
    """A ParameterBinding of an SSV file added to a component that has none."""
    start = ssd.index(f'<ssd:Component name="{component}"')
    end = ssd.index("</ssd:Component>", start)
    assert "ParameterBindings" not in ssd[start:end]
    return (ssd[:end] + f'<ssd:ParameterBindings><ssd:ParameterBinding source="{source}"/></ssd:ParameterBindings>'
            + ssd[end:])


@pytest.mark.parametrize("unit, defined, message", [
    ("mm", "", "BeltDrive.m_load is given in 'mm', which neither the parameter set's ssv:Units nor the SSD's"),
    ("s", "", "the units 's' (s) and 'kg' (kg) are not convertible"),
    ("lb", '<ssc:Unit name="lb"><ssc:BaseUnit m="1"/></ssc:Unit>', "the units 'lb' (m) and 'kg' (kg) are not "
                                                                    "convertible"),
])
def test_a_value_in_a_unit_that_is_not_the_variables_kind_is_refused(belt, tmp_path, capsys, unit, defined,
                                                                      message):
    ssp = _variant(belt, tmp_path / "u.ssp", lambda s: _add_component_binding(
        _add_units(s, defined), "BeltDrive", _real("m_load", 3, unit)))
    line = _refused(ssp, tmp_path, capsys)
    assert message in line and str(ssp) in line


def test_a_value_with_a_unit_for_a_variable_without_one_is_refused(belt, tmp_path, capsys):
    ssp = _variant(belt, tmp_path / "nu.ssp", lambda s: _add_component_binding(
        _add_units(s, '<ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>'), "Trajectory",
        _real("A", 200, "mm")))
    line = _refused(ssp, tmp_path, capsys)
    assert "Trajectory.A is given in 'mm', but the variable has no unit" in line


def test_a_value_in_mm_for_a_variable_whose_connector_the_ssd_declares_in_m_is_converted(belt, tmp_path):
    """Trajectory.A has no unit in its FMU; the SSD says its connector is in m: 200 mm are 0.2 m."""
    def edit(s):
        s = _add_units(s, '<ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>')
        s = _connector_unit(s, "Trajectory", "A", "m")
        return _add_component_binding(s, "Trajectory", _real("A", 200, "mm"))
    exp = _load(_variant(belt, tmp_path / "mm.ssp", edit), tmp_path)
    assert exp.parameters["Trajectory.A"] == 200 * 0.001


def test_a_connector_declared_in_another_unit_than_its_variable_is_refused(belt, tmp_path, capsys):
    """AdalineSmc.y is in m in its FMU; a connector saying mm would make the FMU's number mean mm."""
    def edit(s):
        s = _add_units(s, '<ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>')
        return _connector_unit(s, "AdalineSmc", "y", "mm")
    line = _refused(_variant(belt, tmp_path / "c.ssp", edit), tmp_path, capsys)
    assert "connector AdalineSmc.y is declared in 'mm', but its FMU variable is in 'm'" in line


# --- parameter bindings -------------------------------------------------------------------------
def test_the_later_of_two_bindings_on_one_component_wins(belt, tmp_path):
    ssp = _variant(belt, tmp_path / "two.ssp", lambda s: _add_component_binding(s, "Trajectory", _real("A", 0.3)))
    exp = _load(ssp, tmp_path)
    assert exp.parameters["Trajectory.A"] == 0.3              # the SSV file's binding says 0.2, and comes first
    assert exp.parameters["Trajectory.a"] == 8.0              # what the later binding does not give is kept


def test_a_system_binding_wins_over_a_component_binding(belt, tmp_path):
    """SSP 1.0 (ParameterBinding): bindings at a higher level of the hierarchy take precedence."""
    ssp = _variant(belt, tmp_path / "sys.ssp", lambda s: _add_system_binding(
        _add_component_binding(s, "Trajectory", _real("A", 0.3)), _real("Trajectory.A", 0.4)))
    exp = _load(ssp, tmp_path)
    assert exp.parameters["Trajectory.A"] == 0.4


def test_a_parameter_given_twice_in_one_parameter_set_is_refused(belt, tmp_path, capsys):
    ssp = _variant(belt, tmp_path / "dup.ssp", lambda s: _add_component_binding(
        s, "BeltDrive", _real("m_load", 3) + _real("m_load", 4)))
    line = _refused(ssp, tmp_path, capsys)
    assert "parameter 'm_load' is given twice in one parameter set" in line and "component 'BeltDrive'" in line


def test_two_components_of_one_name_are_refused(belt, tmp_path, capsys):
    ssp = _variant(belt, tmp_path / "two.ssp", lambda s: s.replace(
        '<ssd:Component name="Trajectory"', '<ssd:Component name="BeltDrive"', 1))
    line = _refused(ssp, tmp_path, capsys)
    assert "two components are named 'BeltDrive'" in line and str(ssp) in line


# --- the SSD is the truth -----------------------------------------------------------------------
def _annotation(ssd: str, extra: dict) -> str:
    import json
    m = re.search(r"(<cosim:Experiment[^>]*>)(.*?)(</cosim:Experiment>)", ssd, re.S)
    data = json.loads(m.group(2))
    data.update(extra)
    from xml.sax.saxutils import escape
    return ssd[:m.start(2)] + escape(json.dumps(data)) + ssd[m.end(2):]


@pytest.mark.parametrize("key, value", [
    ("parameters", {"AdalineSmc.GB": 1.0}), ("connections", []), ("components", {"AdalineSmc": "/tmp/x.fmu"}),
    ("step", 0.001), ("stop_time", 1.0), ("start_time", 0.5),
])
def test_the_experiment_annotation_cannot_replace_what_the_ssd_says(belt, tmp_path, capsys, key, value):
    ssp = _variant(belt, tmp_path / "ann.ssp", lambda s: _annotation(s, {key: value}))
    line = _refused(ssp, tmp_path, capsys, "--step-size", "1e-4")
    assert f"annotation gives {key!r}, which is the SSD's to say" in line and str(ssp) in line


def test_the_annotation_still_gives_the_order_and_the_judging(belt, tmp_path):
    ssp = _variant(belt, tmp_path / "ord.ssp", lambda s: _annotation(s, {"order": ["Trajectory", "AdalineSmc",
                                                                                   "BeltDrive"]}))
    exp = _load(ssp, tmp_path)
    assert exp.order == ("Trajectory", "AdalineSmc", "BeltDrive")
    assert [ch.label for ch in exp.channels] == ["e"] and exp.figures == "belt"


def test_an_explicit_step_size_wins_over_the_archives_annotation(belt, tmp_path):
    assert _load(belt, tmp_path).step == 1e-4                      # the OSP and OMSimulator annotations
    assert _load(belt, tmp_path, step=2e-4).step == 2e-4
    out = tmp_path / "o"
    assert main(["run", str(belt), "--step-size", "2e-4", "--out", str(out)]) == 0
    t = Result.from_csv(out / "result.csv")["time"]
    assert len(t) == round(STOP / 2e-4) + 1 and t[1] == pytest.approx(2e-4, rel=1e-12)


def test_the_default_experiments_start_time_is_honoured(belt, tmp_path):
    ssp = _variant(belt, tmp_path / "start.ssp", lambda s: s.replace('startTime="0.0"', 'startTime="0.5"').replace(
        f'stopTime="{STOP!r}"', 'stopTime="0.52"'))
    exp = _load(ssp, tmp_path)
    assert exp.start_time == 0.5 and exp.stop_time == 0.52
    out = tmp_path / "o"
    assert main(["run", str(ssp), "--out", str(out)]) == 0
    t = Result.from_csv(out / "result.csv")["time"]
    assert t[0] == 0.5 and t[-1] == pytest.approx(0.52, abs=1e-12) and len(t) == 201


# --- what cosim run does not run is refused by name ---------------------------------------------
@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace('<ssd:Component name="Trajectory"', '<ssd:System name="inner"/><ssd:Component '
                         'name="Trajectory"', 1), "element 'inner' uses a nested ssd:System (a sub-system), which "
                                                  "cosim run does not support"),
    (lambda s: s.replace('<ssd:Component name="Trajectory"', '<ssd:SignalDictionaryReference name="bus" '
                         'dictionary="d"/><ssd:Component name="Trajectory"', 1),
     "element 'bus' uses ssd:SignalDictionaryReference, which cosim run does not support"),
    (lambda s: s.replace("</ssd:Connections>", '</ssd:Connections><ssd:SignalDictionaries><ssd:SignalDictionary '
                         'name="d" source="resources/d.ssb"/></ssd:SignalDictionaries>', 1),
     "uses ssd:SignalDictionary, which cosim run does not support"),
    (lambda s: s.replace('type="application/x-fmu-sharedlibrary" source="resources/Trajectory.fmu"',
                         'type="application/x-ssp-definition" source="resources/Trajectory.fmu"', 1),
     "component 'Trajectory' uses type 'application/x-ssp-definition'"),
    (lambda s: s.replace('source="resources/Trajectory.fmu"', 'source="resources/Trajectory.fmu" '
                         'implementation="ModelExchange"', 1), "component 'Trajectory' uses implementation "
                                                               "'ModelExchange'"),
    (lambda s: s.replace('<ssd:ParameterBinding type="application/x-ssp-parameter-set" '
                         'source="resources/Trajectory.ssv"/>', '<ssd:ParameterBinding source="resources/'
                         'Trajectory.ssv"><ssd:ParameterMapping source="resources/m.ssm"/></ssd:ParameterBinding>', 1),
     "uses ssd:ParameterMapping, which cosim run does not support"),
    (lambda s: _replace_connection(s, "AdalineSmc.u", "BeltDrive.i_ref", '<ssd:Connection endElement="BeltDrive" '
                                   'startConnector="u_in" endConnector="i_ref"/>'),
     "uses a connector of the system itself"),
    (lambda s: s.replace('<ssd:Connector name="u" kind="output"', '<ssd:Connector name="u" kind="input"', 1),
     "connector AdalineSmc.u is of kind 'input', but its FMU variable has causality 'output'"),
    (lambda s: re.sub(r'(<ssd:Connector name="activation" kind="parameter"[^>]*>\s*)<ssc:Integer/>',
                      r"\1<ssc:Real/>", s, count=1),
     "connector AdalineSmc.activation is declared ssc:Real, but its FMU variable is a Integer"),
])
def test_what_cosim_run_does_not_run_is_refused_by_name(belt, tmp_path, capsys, edit, message):
    ssp = _variant(belt, tmp_path / "no.ssp", edit)
    line = _refused(ssp, tmp_path, capsys)
    assert message in line and str(ssp) in line


# --- the project's controllers on an archive ----------------------------------------------------
def test_controller_swap_runs_on_the_exported_archive_as_on_the_experiment(belt, tmp_path):
    out = tmp_path / "pid"
    assert main(["run", str(belt), "--controller", "pid", "--out", str(out)]) == 0
    from_ssp = Result.from_csv(out / "result.csv")
    direct = run_experiment(apply_controller("belt-sigmoid", "pid"), stop_time=STOP).result
    assert from_ssp.names == direct.names and "Pid.u" in from_ssp.names
    np.testing.assert_array_equal(from_ssp.data, direct.data)


def test_the_paper_controller_on_an_archive_keeps_its_component_file_and_values(belt, tmp_path):
    def edit(s):
        s = _replace_connection(s, "BeltDrive.y", "AdalineSmc.y", _connection(
            "BeltDrive.y", "AdalineSmc.y", '<ssc:LinearTransformation factor="0.5"/>'))
        return s.replace('"AdalineSmc"', '"Controller"').replace('"AdalineSmc.', '"Controller.').replace(
            "&quot;AdalineSmc", "&quot;Controller")
    exp = _load(_variant(belt, tmp_path / "ctl.ssp", edit), tmp_path)
    assert "Controller" in exp.fmus and exp.parameters["Controller.GB"] == 63.0
    paper = apply_controller(exp, "paper")
    assert paper.fmus["Controller"] == exp.fmus["Controller"]
    assert paper.parameters == {**exp.parameters, "Controller.adapt_e_weights": True}
    pid = apply_controller(exp, "pid")
    assert pid.fmus["Pid"] == "Pid" and "Controller" not in pid.fmus
    assert ("BeltDrive.y", "Pid.y", Linear(0.5, 0.0)) in pid.connections        # the transform goes along


def test_the_controllers_study_runs_on_an_archive(belt, tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["study", "controllers", "--experiment", str(belt), "--workers", "0", "--stop-time", "0.02",
                 "--out", str(out)]) == 0
    assert f"controllers: {out / 'controllers.md'} (5 runs, 0 failed)" in capsys.readouterr().out
    table = (out / "controllers.md").read_text()
    for choice in ("paper", "paper-raw", "frozen", "pid", "bl-smc"):
        assert f"| {choice} | ok |" in table


# --- the master runs what the loader gives ------------------------------------------------------
def test_unit_conversions_and_a_linear_transformation_run_as_the_equivalent_experiment(belt, tmp_path):
    """Trajectory.y and .dy (no unit in the FMU) declared in a unit of 2 m (and 2 m/s), the position
    connection with offset 0.1: the controller and the plant see the reference of A = 0.4, offset
    0.1, which the TOML experiment with those values gives, value for value (powers of two and one
    addition: the same floating-point numbers)."""
    def edit(s):
        s = _add_units(s, '<ssc:Unit name="two_m"><ssc:BaseUnit m="1" factor="2"/></ssc:Unit>'
                          '<ssc:Unit name="two_m/s"><ssc:BaseUnit m="1" s="-1" factor="2"/></ssc:Unit>')
        s = _connector_unit(_connector_unit(s, "Trajectory", "y", "two_m"), "Trajectory", "dy", "two_m/s")
        return _replace_connection(s, "Trajectory.y", "AdalineSmc.y_ref", _connection(
            "Trajectory.y", "AdalineSmc.y_ref", '<ssc:LinearTransformation offset="0.1"/>'))
    ssp = _variant(belt, tmp_path / "two.ssp", edit)
    exp = _load(ssp, tmp_path)
    assert ("Trajectory.y", "AdalineSmc.y_ref", Linear(2.0, 0.1)) in exp.connections
    assert ("Trajectory.dy", "AdalineSmc.dy_ref", Linear(2.0, 0.0)) in exp.connections
    out = tmp_path / "o"
    assert main(["run", str(ssp), "--stop-time", "0.3", "--out", str(out)]) == 0
    a = Result.from_csv(out / "result.csv")
    b = run_experiment("belt-sigmoid", {"Trajectory.A": 0.4, "Trajectory.offset": 0.1}, stop_time=0.3).result
    assert a.names == b.names and len(a) == 3001
    for name in a.names:
        if not name.startswith("Trajectory."):
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    np.testing.assert_array_equal(2.0 * a["Trajectory.y"] + 0.1, b["Trajectory.y"])
    assert np.max(np.abs(a["AdalineSmc.u"])) > 0                               # the loop did act


@pytest.fixture(scope="module")
def passthrough(tmp_path_factory):
    from tests.c_fmus import build_c_fmu, compiler

    if compiler() is None:
        pytest.skip("no C compiler for the C test FMUs")
    return build_c_fmu("TypesPassThrough", tmp_path_factory.mktemp("c"))


#: two TypesPassThrough FMUs (tests/c_fmus: an input and an output of every FMI 2.0 type), A into B
PASS_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="pass">
  <ssd:System name="pass">
    <ssd:Elements>
      <ssd:Component name="A" source="resources/TypesPassThrough.fmu">
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="a"><ssv:Parameters>
            <ssv:Parameter name="real_in"><ssv:Real value="2000" unit="mV"/></ssv:Parameter>
            {more}
          </ssv:Parameters></ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="B" source="resources/TypesPassThrough.fmu"/>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="A" startConnector="real_out" endElement="B" endConnector="real_in">
        <ssc:LinearTransformation factor="3" offset="1"/></ssd:Connection>
      {connections}
    </ssd:Connections>
  </ssd:System>
  <ssd:Units>
    <ssc:Unit name="mV"><ssc:BaseUnit kg="1" m="2" s="-3" A="-1" factor="0.001"/></ssc:Unit>
    <ssc:Unit name="percent"><ssc:BaseUnit factor="0.01"/></ssc:Unit>
  </ssd:Units>
  <ssd:DefaultExperiment startTime="0" stopTime="0.3"/>
</ssd:SystemStructureDescription>
"""

MAPPED = """
      <ssd:Connection startElement="A" startConnector="int_out" endElement="B" endConnector="int_in">
        <ssc:IntegerMappingTransformation><ssc:MapEntry source="1" target="10"/></ssc:IntegerMappingTransformation>
      </ssd:Connection>
      <ssd:Connection startElement="A" startConnector="bool_out" endElement="B" endConnector="bool_in">
        <ssc:BooleanMappingTransformation><ssc:MapEntry source="false" target="true"/>
        </ssc:BooleanMappingTransformation></ssd:Connection>
      <ssd:Connection startElement="A" startConnector="enum_out" endElement="B" endConnector="enum_in">
        <ssc:EnumerationMappingTransformation><ssc:MapEntry source="slow" target="fast"/>
        <ssc:MapEntry source="fast" target="off"/><ssc:MapEntry source="off" target="slow"/>
        </ssc:EnumerationMappingTransformation></ssd:Connection>"""


def _pass_archive(path, fmu, connections="", more=""):
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", PASS_SSD.format(connections=connections, more=more))
        z.write(fmu, "resources/TypesPassThrough.fmu")
    return path


def test_a_c_fmu_system_runs_with_its_units_and_transformation(passthrough, tmp_path):
    """A.real_in = 2000 mV = 2 V; A.real_out = 2 V; B.real_in = 3 * 2 + 1 = 7 V = B.real_out."""
    ssp = _pass_archive(tmp_path / "p.ssp", passthrough)
    exp = _load(ssp, tmp_path, step=0.1)
    assert exp.parameters == {"A.real_in": 2.0}
    assert exp.connections == (("A.real_out", "B.real_in", Linear(3.0, 1.0)),)
    out = tmp_path / "o"
    assert main(["run", str(ssp), "--step-size", "0.1", "--out", str(out)]) == 0
    r = Result.from_csv(out / "result.csv")
    np.testing.assert_array_equal(r["A.real_out"], [2.0] * 4)
    np.testing.assert_array_equal(r["B.real_out"][1:], [7.0] * 3)          # from the first step on


def test_mapping_transformations_of_integers_booleans_and_enumerations(passthrough, tmp_path):
    exp = _load(_pass_archive(tmp_path / "m.ssp", passthrough, MAPPED), tmp_path, step=0.1)
    transforms = {c[1]: c[2] for c in exp.connections}
    assert transforms["B.int_in"] == ValueMap(((1, 10),))
    assert transforms["B.bool_in"] == ValueMap(((False, True),))
    assert transforms["B.enum_in"] == ValueMap(((2, 3), (3, 1), (1, 2)))        # Mode: off 1, slow 2, fast 3


@pytest.mark.parametrize("int_in, int_out", [(1, 10), (2, 2)])
def test_mapped_values_run_and_an_unmapped_one_is_kept(passthrough, tmp_path, int_in, int_out):
    """A.int_in 1 -> 10, and 2, which the table does not map, reaches B unchanged (the SSP rule);
    A.bool_out false -> true; A.enum_out off -> slow."""
    ssp = _pass_archive(tmp_path / "m.ssp", passthrough, MAPPED,
                        f'<ssv:Parameter name="int_in"><ssv:Integer value="{int_in}"/></ssv:Parameter>')
    out = tmp_path / "o"
    assert main(["run", str(ssp), "--step-size", "0.1", "--out", str(out)]) == 0
    r = Result.from_csv(out / "result.csv")
    assert list(r["A.int_out"][1:]) == [int_in] * 3 and list(r["B.int_out"][1:]) == [int_out] * 3
    assert list(r["A.bool_out"][1:]) == [False] * 3 and list(r["B.bool_out"][1:]) == [True] * 3
    assert list(r["A.enum_out"][1:]) == [1] * 3 and list(r["B.enum_out"][1:]) == [2] * 3


@pytest.mark.parametrize("connections, more, message", [
    ("", '<ssv:Parameter name="gain"><ssv:Real value="50" unit="percent"/></ssv:Parameter>',
     "A.gain: cannot convert between the units 'percent' and '1': '1' has no definition"),
    ('<ssd:Connection startElement="A" startConnector="enum_out" endElement="B" endConnector="enum_in">'
     '<ssc:EnumerationMappingTransformation><ssc:MapEntry source="medium" target="fast"/>'
     "</ssc:EnumerationMappingTransformation></ssd:Connection>", "",
     "ssc:MapEntry names the item 'medium', which the enumeration of enum_out does not have (items: off, slow, "
     "fast)"),
    ('<ssd:Connection startElement="A" startConnector="int_out" endElement="B" endConnector="int_in">'
     '<ssc:LinearTransformation factor="2"/></ssd:Connection>', "",
     "ssc:LinearTransformation is for Real connectors, not Integer -> Integer"),
])
def test_c_fmu_units_and_mappings_that_cannot_be_applied_are_refused(passthrough, tmp_path, capsys, connections,
                                                                     more, message):
    ssp = _pass_archive(tmp_path / "bad.ssp", passthrough, connections, more)
    line = _refused(ssp, tmp_path, capsys, "--step-size", "0.1")
    assert message in line and str(ssp) in line


def test_hosts_that_do_not_apply_transforms_refuse_a_connection_that_carries_one(belt, tmp_path):
    ssp = _variant(belt, tmp_path / "t.ssp", lambda s: _replace_connection(
        s, "BeltDrive.y", "AdalineSmc.y", _connection("BeltDrive.y", "AdalineSmc.y",
                                                      '<ssc:LinearTransformation factor="2"/>')))
    exp = _load(ssp, tmp_path)
    with pytest.raises(ConfigurationError, match=r"BeltDrive.y -> AdalineSmc.y carries a transform \(Linear\(factor="
                                                 r"2.0, offset=0.0\)\), which libcosim, the container FMU and "
                                                 r"export-ssp do not apply"):
        export_ssp(exp, tmp_path / "again.ssp")
    assert not (tmp_path / "again.ssp").exists()


KELVIN = (0, 0, 0, 0, 1, 0, 0, 0)                   # exponents of kg m s A K mol cd rad


@pytest.mark.parametrize("source, target, value, expected", [
    (("degC", (KELVIN, 1.0, 273.15)), ("K", (KELVIN, 1.0, 0.0)), 20.0, 293.15),
    (("K", (KELVIN, 1.0, 0.0)), ("degC", (KELVIN, 1.0, 273.15)), 293.15, 20.0),
    (("degF", (KELVIN, 5 / 9, 459.67 * 5 / 9)), ("degC", (KELVIN, 1.0, 273.15)), 212.0, 100.0),
    (("mm", ((0, 1, 0, 0, 0, 0, 0, 0), 1e-3, 0.0)), ("km", ((0, 1, 0, 0, 0, 0, 0, 0), 1e3, 0.0)), 5e6, 5.0),
])
def test_a_conversion_goes_through_the_si_value_of_both_units(source, target, value, expected):
    """SI value = factor * value + offset for each unit (SSP 1.0 / FMI 2.0 BaseUnit)."""
    from cosim.systems.ssp_reader import _conversion

    assert _conversion("here", source, target)(value) == pytest.approx(expected, rel=1e-12, abs=1e-12)
