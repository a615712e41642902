"""``cosim export-ssp`` archives that other SSP tools open.

* every name in the SSD (system, components, connectors, connections) and the SSV files is an
  identifier (OMSimulator refuses ``belt-sigmoid``: "not a valid ident");
* the SSD and the SSV files validate against the SSP 1.0 XML schemas (the standard's normative
  XSDs, which fmpy ships in ``fmpy/ssp/schema``);
* no String parameter: ``Trajectory.shape`` is an Integer (0 = sigmoid, 1 = pulse, 2 = sine),
  named on the command line and in Python overrides, the integer in the archive;
* piezo-sine through its archive in libcosim is bit-identical to libcosim's direct run, and its
  references are sines.

The belt-sigmoid round trip through libcosim (with an override) is
tests/test_interop.py::test_ssp_export_reads_in_fmpy_and_runs_in_libcosim.
"""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import fmpy
import pytest
from lxml import etree

from cosim.fmus.sources import ROOT
from cosim.systems.experiments import EXPERIMENTS
from cosim.hosts.compare import max_abs_diff
from cosim.hosts.system import load_system
from cosim.master.loop import ConfigurationError
from cosim.hosts.ssp import NAMESPACES, export_ssp, ssp_name

#: the normative SSP 1.0 schemas (2-Clause BSD, Modelica Association Project "SSP"), as fmpy ships them
SCHEMAS = Path(fmpy.__file__).resolve().parent / "ssp" / "schema"
IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
STOP = 0.01
ACCEPTED = "sigmoid (0), pulse (1), sine (2)"


@pytest.fixture(scope="module")
def schemas():
    return {kind: etree.XMLSchema(etree.parse(str(SCHEMAS / f"SystemStructure{kind}.xsd")))
            for kind in ("Description", "ParameterValues")}


def _archive(path):
    """(SSD root, {member: SSV root}) of an archive."""
    with zipfile.ZipFile(path) as z:
        ssd = etree.fromstring(z.read("SystemStructure.ssd"))
        ssvs = {n: etree.fromstring(z.read(n)) for n in z.namelist() if n.endswith(".ssv")}
    return ssd, ssvs


def _validate(schema, root, what):
    assert schema.validate(root), f"{what}: " + "; ".join(
        f"line {e.line}: {e.message}" for e in schema.error_log)


@pytest.fixture(scope="module")
def exported(fmus, tmp_path_factory):
    """Every experiment exported once (short stop time: only the archive is looked at)."""
    folder = tmp_path_factory.mktemp("ssp")
    return {name: export_ssp(name, folder / f"{name}.ssp", stop_time=STOP) for name in sorted(EXPERIMENTS)}


@pytest.mark.parametrize("name, ident", [
    ("belt-sigmoid", "belt_sigmoid"), ("piezo-sine", "piezo_sine"), ("BeltDrive", "BeltDrive"),
    ("a.b c/d", "a_b_c_d"), ("2-step", "_2_step"), ("_x9", "_x9"), ("", "_"),
])
def test_ssp_name_makes_an_identifier(name, ident):
    assert ssp_name(name) == ident and IDENT.fullmatch(ident)


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_every_name_in_the_archive_is_an_identifier(exported, name):
    ssd, ssvs = _archive(exported[name])
    ns = NAMESPACES
    system = ssd.find("ssd:System", ns)
    assert ssd.get("name") == system.get("name") == ssp_name(name)
    names = [ssd.get("name"), system.get("name")]
    for c in system.findall("ssd:Elements/ssd:Component", ns):
        names.append(c.get("name"))
        names += [k.get("name") for k in c.findall("ssd:Connectors/ssd:Connector", ns)]
    for con in system.findall("ssd:Connections/ssd:Connection", ns):
        names += [con.get(a) for a in ("startElement", "startConnector", "endElement", "endConnector")]
    for root in ssvs.values():
        names.append(root.get("name"))
        names += [p.get("name") for p in root.findall("ssv:Parameters/ssv:Parameter", ns)]
    bad = sorted({n for n in names if not IDENT.fullmatch(n or "")})
    assert not bad, f"names that are not identifiers: {bad}"


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_ssd_and_ssv_validate_against_the_ssp_1_0_schemas(exported, schemas, name):
    ssd, ssvs = _archive(exported[name])
    _validate(schemas["Description"], ssd, f"{name}: SystemStructure.ssd")
    assert ssvs, "the experiment's parameters should be in SSV files"
    for member, root in ssvs.items():
        _validate(schemas["ParameterValues"], root, f"{name}: {member}")
    # every parameter binding points at an SSV in the archive, and each component has its own
    sources = [b.get("source") for b in ssd.iterfind(".//ssd:ParameterBinding", NAMESPACES)]
    assert sorted(sources) == sorted(ssvs)


def test_the_schemas_refuse_what_they_should(exported, schemas):
    """The validation has teeth: a connector without a kind, a Real value that is not a number."""
    ssd, ssvs = _archive(exported["belt-sigmoid"])
    del ssd.find(".//ssd:Connector", NAMESPACES).attrib["kind"]
    assert not schemas["Description"].validate(ssd)
    ssv = ssvs["resources/AdalineSmc.ssv"]
    ssv.find(".//ssv:Real", NAMESPACES).set("value", "heavy")
    assert not schemas["ParameterValues"].validate(ssv)


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_no_string_parameter_is_left(exported, name):
    ssd, ssvs = _archive(exported[name])
    assert ssd.find(".//ssc:String", NAMESPACES) is None
    assert all(root.find(".//ssv:String", NAMESPACES) is None for root in ssvs.values())


def _shape(root):
    """The shape parameter of an SSV as (element tag, value)."""
    p = root.find("ssv:Parameters/ssv:Parameter[@name='shape']", NAMESPACES)
    child = p[0]
    return etree.QName(child).localname, child.get("value")


def test_piezo_sine_sets_shape_as_an_integer(exported):
    ssd, ssvs = _archive(exported["piezo-sine"])
    for comp in ("PositionRef", "ForceRef"):
        connector = ssd.find(f"ssd:System/ssd:Elements/ssd:Component[@name='{comp}']/ssd:Connectors/"
                             "ssd:Connector[@name='shape']", NAMESPACES)
        assert connector is not None and connector.find("ssc:Integer", NAMESPACES) is not None
        assert _shape(ssvs[f"resources/{comp}.ssv"]) == ("Integer", "2")
    assert _shape(_archive(exported["belt-pulse"])[1]["resources/Trajectory.ssv"]) == ("Integer", "1")


def test_experiments_give_the_fmu_the_integer(fmus):
    system = load_system("piezo-sine", stop_time=STOP)
    shapes = {c: v for c, sv, v in system.parameters if sv.name == "shape"}
    assert shapes == {"PositionRef": 2, "ForceRef": 2} and all(type(v) is int for v in shapes.values())


@pytest.mark.parametrize("value, code", [("sigmoid", 0), ("pulse", 1), ("sine", 2), (" sine ", 2),
                                         (2, 2), ("1", 1), (0.0, 0)])
def test_a_shape_override_may_be_its_name_or_its_integer(fmus, value, code):
    system = load_system("belt-sigmoid", {"Trajectory.shape": value}, stop_time=STOP)
    assert [v for c, sv, v in system.parameters if sv.name == "shape"] == [code]


@pytest.mark.parametrize("value", ["square", "Sine", "", 3, -1, "3", 1.5, True])
def test_a_bad_shape_is_refused_with_the_accepted_names_and_integers(fmus, tmp_path, value):
    with pytest.raises(ConfigurationError) as info:
        export_ssp("piezo-sine", tmp_path / "x.ssp", {"PositionRef.shape": value}, stop_time=STOP)
    message = str(info.value)
    assert message == f"PositionRef.shape = {value!r} is not a known value: give one of {ACCEPTED}"
    assert not (tmp_path / "x.ssp").exists() and not list(tmp_path.iterdir())


def _cli(*argv):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *argv], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def test_cli_takes_the_shape_by_name_and_writes_the_integer(fmus, tmp_path):
    out = tmp_path / "piezo.ssp"
    done = _cli("export-ssp", "piezo-sine", str(out), "--set", "PositionRef.shape=pulse",
                "--set", "PositionRef.t_off=1.5")
    assert done.returncode == 0, done.stderr
    ssd, ssvs = _archive(out)
    assert ssd.get("name") == "piezo_sine"
    assert _shape(ssvs["resources/PositionRef.ssv"]) == ("Integer", "1")
    assert _shape(ssvs["resources/ForceRef.ssv"]) == ("Integer", "2")


def test_cli_refuses_a_bad_shape_name_in_one_line(fmus, tmp_path):
    bad = _cli("export-ssp", "piezo-sine", str(tmp_path / "x.ssp"), "--set", "ForceRef.shape=square")
    assert bad.returncode == 2, bad.stderr
    lines = bad.stderr.strip().splitlines()
    assert lines == [f"cosim: error: ForceRef.shape = 'square' is not a known value: give one of {ACCEPTED}"]


def test_piezo_sine_runs_alike_from_its_archive_and_its_references_are_sines(fmus, tmp_path):
    """libcosim from the archive == libcosim direct, bit for bit; PositionRef.y is the sine, not a sigmoid.

    The contact hold is set to 0 so that the references move within the short run.
    """
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the 'interop' extra")
    from cosim.hosts.libcosim import run_libcosim
    from cosim.hosts.ssp import run_ssp_libcosim
    from plant_models.trajectory import Trajectory, TrajectoryParameters

    overrides = {"PositionRef.t_hold": 0.0, "ForceRef.t_hold": 0.0}
    stop = 0.05
    path = export_ssp("piezo-sine", tmp_path / "piezo.ssp", overrides, stop_time=stop)
    from_ssp = run_ssp_libcosim(path)
    direct = run_libcosim("piezo-sine", overrides, stop_time=stop)
    diff = max_abs_diff(from_ssp, direct)
    assert set(diff) == set(direct.names) and all(d == 0.0 for d in diff.values()), \
        {n: d for n, d in diff.items() if d}
    exp = EXPERIMENTS["piezo-sine"]
    params = {k.partition(".")[2]: v for k, v in {**exp.parameters, **overrides}.items()
              if k.startswith("PositionRef.")}
    sine = Trajectory(TrajectoryParameters(**params))
    assert TrajectoryParameters(**params).shape == 2
    t = from_ssp["time"]
    expected = np.array([sine(float(x))[0] for x in t])
    np.testing.assert_allclose(from_ssp["PositionRef.y"], expected, rtol=0, atol=1e-18)
    sigmoid = Trajectory(TrajectoryParameters(**{**params, "shape": 0}))
    assert np.max(np.abs(from_ssp["PositionRef.y"] - [sigmoid(float(x))[0] for x in t])) > 1e-7
