"""`cosim run FILE.ssp`: our master runs any SSP 1.0 archive (cosim.hosts.ssp.load_ssp): one written by
hand around a plant FMU of the tests' own (tests/linear_stage_fmu.py), and the round trip of
`cosim export-ssp`."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from cosim.cli import main
from cosim.master.loop import ConfigurationError
from cosim.master.result import Result
from cosim.runs.runner import run_experiment
from cosim.hosts.ssp import export_ssp, load_ssp
from tests.fmu_helpers import build_linear_stage

SSD_NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
          'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
          'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"')

#: a system as another tool writes it: no step annotation, the controller's values inline, the plant's
#: in an SSV file, the reference's on the system by Component.variable names, components in an order
#: of their own, connectors only where connected
SSD = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="stage">
  <ssd:System name="stage">
    <ssd:Elements>
      <ssd:Component name="Controller" source="resources/AdalineSmc.fmu">
        <ssd:Connectors>
          <ssd:Connector name="u" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="gains">
                <ssv:Parameters>
                  <ssv:Parameter name="GB"><ssv:Real value="10.0"/></ssv:Parameter>
                  <ssv:Parameter name="eta"><ssv:Real value="3.969e-4"/></ssv:Parameter>
                  <ssv:Parameter name="f_velocity"><ssv:Real value="500"/></ssv:Parameter>
                  <ssv:Parameter name="anti_windup"><ssv:Boolean value="true"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="Stage" source="resources/LinearStage.fmu">
        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="resources/stage.ssv" prefix="Stage."/>
        </ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="Reference" source="resources/Trajectory.fmu"/>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="Reference" startConnector="y" endElement="Controller" endConnector="y_ref"/>
      <ssd:Connection startElement="Reference" startConnector="dy" endElement="Controller" endConnector="dy_ref"/>
      <ssd:Connection startElement="Stage" startConnector="y" endElement="Controller" endConnector="y"/>
      <ssd:Connection startElement="Controller" startConnector="u" endElement="Stage" endConnector="u"/>
    </ssd:Connections>
    <ssd:ParameterBindings>
      <ssd:ParameterBinding>
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="reference">
            <ssv:Parameters>
              <ssv:Parameter name="stage.Reference.A"><ssv:Real value="0.02"/></ssv:Parameter>
              <ssv:Parameter name="Reference.a"><ssv:Real value="40"/></ssv:Parameter>
              <ssv:Parameter name="Reference.t0"><ssv:Real value="0.15"/></ssv:Parameter>
              <ssv:Parameter name="Reference.shape"><ssv:Integer value="0"/></ssv:Parameter>
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="0.3"/>
</ssd:SystemStructureDescription>
"""
SSV = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet {SSD_NS} version="1.0" name="stage">
  <ssv:Parameters>
    <ssv:Parameter name="Stage.m"><ssv:Real value="2.0"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""


@pytest.fixture(scope="module")
def stage_fmu(tmp_path_factory):
    return build_linear_stage(tmp_path_factory.mktemp("stage"))


def _archive(path, fmus, stage, ssd=SSD, extra=None):
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.writestr("resources/stage.ssv", SSV)
        z.write(fmus["AdalineSmc"], "resources/AdalineSmc.fmu")
        z.write(stage, "resources/LinearStage.fmu")
        z.write(fmus["Trajectory"], "resources/Trajectory.fmu")
        for name, data in (extra or {}).items():
            z.writestr(name, data)
    return path


#: the same system as an experiment file (the FMU paths filled in)
TOML = """name = "stage"
stop_time = 0.3
step = 1e-4
order = ["Controller", "Stage", "Reference"]
connections = [["Reference.y", "Controller.y_ref"], ["Reference.dy", "Controller.dy_ref"],
               ["Stage.y", "Controller.y"], ["Controller.u", "Stage.u"]]
[components]
Controller = "AdalineSmc"
Stage = "{stage}"
Reference = "Trajectory"
[parameters.Controller]
GB = 10.0
eta = 3.969e-4
f_velocity = 500.0
anti_windup = true
[parameters.Stage]
m = 2.0
[parameters.Reference]
A = 0.02
a = 40.0
t0 = 0.15
shape = 0
"""


def _same_csv(a, b):
    """Two result.csv files hold the same columns and values."""
    ra, rb = Result.from_csv(a), Result.from_csv(b)
    assert ra.names == rb.names
    np.testing.assert_array_equal(ra.data, rb.data)
    return ra


def test_a_hand_written_archive_runs_in_our_master(fmus, stage_fmu, tmp_path, capsys):
    ssp = _archive(tmp_path / "stage.ssp", fmus, stage_fmu)
    exp = load_ssp(ssp, step=1e-4, extract_to=tmp_path / "x")
    assert exp.order == ("Controller", "Stage", "Reference")              # the SSD's order
    assert exp.parameters["Stage.m"] == 2.0                                # SSV file, prefix removed
    assert exp.parameters["Controller.anti_windup"] is True                # inline, with its type
    assert exp.parameters["Reference.A"] == 0.02                           # system level, system name dropped
    assert exp.start_time == 0.0 and exp.stop_time == 0.3
    toml = tmp_path / "stage.toml"
    toml.write_text(TOML.format(stage=stage_fmu))
    out = tmp_path / "out"
    assert main(["run", str(ssp), "--step-size", "1e-4", "--out", str(out)]) == 0
    assert main(["run", str(toml), "--out", str(tmp_path / "toml")]) == 0
    r = _same_csv(out / "result.csv", tmp_path / "toml" / "result.csv")      # the TOML system, value for value
    e = r["Reference.y"] - r["Stage.y"]
    assert len(r) == 3001
    # the controller tracks the 20 mm sigmoid on the 2 kg stage (measured: e_rms 40.0 um, 22.4 um at the end)
    assert np.sqrt(np.mean(e ** 2)) == pytest.approx(3.998e-5, rel=1e-3)
    assert abs(e[-1]) == pytest.approx(2.235e-5, rel=1e-3)
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["provenance"]["experiment_source"] == str(ssp.resolve())
    assert summary["parameters"]["Stage.m"] == 2.0
    # another algorithm and another order, as a user asks for them: the TOML system's run with the same
    for extra, name in ((["--algorithm", "jacobi"], "j"), (["--order", "Reference,Controller,Stage"], "o")):
        more = [*extra, "--stop-time", "0.05"]
        assert main(["run", str(ssp), "--step-size", "1e-4", "--out", str(tmp_path / name), *more]) == 0
        assert main(["run", str(toml), "--out", str(tmp_path / f"{name}-toml"), *more]) == 0
        _same_csv(tmp_path / name / "result.csv", tmp_path / f"{name}-toml" / "result.csv")


def test_the_export_round_trip_is_the_experiment_bit_for_bit(fmus, tmp_path):
    ssp = export_ssp("belt-pulse", tmp_path / "bp.ssp", {"BeltDrive.m_load": "3"}, stop_time=0.3)
    a = run_experiment("belt-pulse", {"BeltDrive.m_load": 3.0}, stop_time=0.3)
    b = run_experiment(load_ssp(ssp, extract_to=tmp_path / "x"))        # step from the archive's annotation
    assert a.result.names == b.result.names
    np.testing.assert_array_equal(a.result.data, b.result.data)
    assert b.metrics == a.metrics                  # channels, controls, weights, step response kept
    assert b.experiment.order == a.experiment.order and b.experiment.name == "belt-pulse"


@pytest.mark.parametrize("change, message", [
    (lambda s: s, "gives no fixed step (no osp:FixedStepAlgorithm or oms:FixedStepMaster annotation): "
                  "give --step-size"),
    (lambda s: s.replace('stopTime="0.3"', ""), "gives no stopTime: give --stop-time"),
    (lambda s: s.replace("resources/LinearStage.fmu", "resources/Gone.fmu"),
     "component 'Stage': its FMU 'resources/Gone.fmu' is not in the archive"),
    (lambda s: s.replace("resources/stage.ssv", "resources/none.ssv"),
     "the parameter binding's source 'resources/none.ssv' is not in the archive"),
    (lambda s: s.replace('<ssd:Component name="Reference" source="resources/Trajectory.fmu"/>',
                         '<ssd:System name="inner"/>'), "element 'inner' uses a nested ssd:System"),
    (lambda s: s.replace('"Reference.a"', '"Ref.a"'), "system parameter 'Ref.a' names no component"),
    (lambda s: s.replace('<ssv:Real value="10.0"/>', '<ssv:Real value="much"/>'), "'much' is not a valid ssv:Real value"),
])
def test_what_an_archive_lacks_is_named(fmus, stage_fmu, tmp_path, capsys, change, message):
    ssp = _archive(tmp_path / "bad.ssp", fmus, stage_fmu, ssd=change(SSD))
    args = ["run", str(ssp), "--out", str(tmp_path / "o")] + ([] if "step-size" in message else
                                                               ["--step-size", "1e-4"])
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and str(ssp) in err[0], err


def test_an_archive_with_a_wrong_connector_is_refused_by_the_master(fmus, stage_fmu, tmp_path, capsys):
    ssp = _archive(tmp_path / "c.ssp", fmus, stage_fmu,
                   ssd=SSD.replace('endConnector="u"', 'endConnector="current"'))
    with pytest.raises(ConfigurationError, match="current"):
        run_experiment(load_ssp(ssp, step=1e-4, extract_to=tmp_path / "x"))
