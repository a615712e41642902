"""FMI 3.0 co-simulation FMUs in our master: alone, and in systems with FMI 2.0 FMUs, in both loops.

The FMI 3.0 FMUs are the tests' own C FMUs (tests/c_fmus3), the FMI 2.0 ones those of tests/c_fmus:
none of them built by the project.
"""

from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest

import cosim.master.stepper as stepping
from cosim.cli import main
from cosim.errors import ConfigurationError
from cosim.master.loop import CoSimulationError, Master
from tests.c_fmus import build_c_fmu
from tests.c_fmus3 import build_c_fmu3

LOOPS = ("python", "native")


@pytest.fixture(scope="module")
def c_fmus(tmp_path_factory):
    if stepping.native_stepper()[0] is None:
        pytest.skip(f"the FMI 3.0 adapter cannot be built here: {stepping.native_stepper()[1]}")
    folder = tmp_path_factory.mktemp("fmi3")
    built = {name: build_c_fmu3(name, folder) for name in ("Lag3", "Types3", "Counter3")}
    built.update({name: build_c_fmu(name, folder) for name in ("Feedthrough", "TypesPassThrough")})
    return built


def identical(a, b):
    assert a.names == b.names and a.status == b.status
    assert np.array_equal(a.time, b.time) and np.array_equal(a.data, b.data) and a.strings == b.strings


def lag_from_feedthrough(c_fmus, loop, algorithm="gauss-seidel"):
    """Source (FMI 2.0, y = k u + b with u = 0: y = b) -> Lag (FMI 3.0) -> Sink (FMI 2.0, y = 2 u)."""
    return Master({"Source": c_fmus["Feedthrough"], "Lag": c_fmus["Lag3"], "Sink": c_fmus["Feedthrough"]},
                  [("Source.y", "Lag.u"), ("Lag.y", "Sink.u")],
                  parameters={"Source.b": 1.5, "Lag.k": 2.0, "Lag.tau": 0.25, "Lag.y0": 0.5, "Sink.k": 2.0},
                  step=0.01, algorithm=algorithm, loop=loop)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_an_fmi3_lag_between_fmi2_fmus_follows_its_closed_form_in_both_loops_bit_for_bit(c_fmus, algorithm):
    runs = {loop: lag_from_feedthrough(c_fmus, loop, algorithm).run(1.0) for loop in LOOPS}
    identical(runs["python"], runs["native"])
    r = runs["native"]
    assert r.status == "ok" and r.names == ["Source.y", "Lag.y", "Sink.y"]
    t, y = r.time, r["Lag.y"]
    exact = 2.0 * 1.5 + (0.5 - 2.0 * 1.5) * np.exp(-t / 0.25)          # y0 e^(-t/tau) + k b (1 - e^(-t/tau))
    assert np.max(np.abs(y - exact)) < 1e-12
    lag = y if algorithm == "gauss-seidel" else np.concatenate([[y[0]], y[:-1]])   # Jacobi: a step behind
    assert np.array_equal(r["Sink.y"], 2.0 * lag)


def test_every_type_passes_between_fmi2_and_fmi3_in_both_loops(c_fmus):
    """TypesPassThrough (FMI 2.0) -> Types3 (FMI 3.0): Real to Float64, Integer to Int32, Boolean, String,
    Enumeration to Enumeration."""
    def make(loop):
        pairs = [("real_out", "float_in"), ("int_out", "int_in"), ("bool_out", "bool_in"),
                 ("string_out", "string_in"), ("enum_out", "enum_in")]
        return Master({"A": c_fmus["TypesPassThrough"], "B": c_fmus["Types3"]},
                      [(f"A.{a}", f"B.{b}") for a, b in pairs],
                      parameters={"A.real_in": 1.25, "A.int_in": 4, "A.bool_in": True, "A.string_in": "x",
                                  "A.enum_in": "fast", "A.prefix": "a:", "B.gain": 3.0, "B.int_offset": 10,
                                  "B.prefix": "b:"},
                      record=["B.float_out", "B.int_out", "B.bool_out", "B.string_out", "B.enum_out"],
                      step=0.25, loop=loop)
    runs = {loop: make(loop).run(1.0) for loop in LOOPS}
    identical(runs["python"], runs["native"])
    r = runs["native"]
    a_real, a_int, a_bool = 1.25, 4, True            # A's outputs (gain 1, offsets 0, not inverted)
    assert r["B.float_out"][-1] == 3.0 * a_real
    assert r["B.int_out"][-1] == a_int + 10
    assert r["B.bool_out"][-1] == float(not a_bool)
    assert r["B.string_out"][-1] == "b:a:x"
    assert r["B.enum_out"][-1] == 3                  # fast
    assert r.types == ["Real", "Integer", "Boolean", "String", "Enumeration"]


def test_an_fmi3_fmu_that_ends_the_simulation_ends_the_run_at_its_time(c_fmus):
    for loop in LOOPS:
        r = Master({"C": c_fmus["Counter3"]}, step=0.5, loop=loop).run(12.0)
        assert r.status.startswith("terminated by C at t = 9 s")
        assert r.time[-1] == 9.0 and len(r.time) == 19


def test_an_fmi3_error_is_named_with_the_fmi3_call_and_the_fmus_message(c_fmus):
    m = Master({"Lag": c_fmus["Lag3"]}, parameters={"Lag.tau": 0.0}, step=0.01)
    with pytest.raises(CoSimulationError) as info:
        m.run(0.1)
    assert info.value.call.startswith("fmi3") and "fmi2" not in str(info.value)
    assert "tau = 0 s is out of range: must be > 0" in str(info.value)


def test_a_start_value_of_an_fmi3_enumeration_takes_an_items_name_and_refuses_others(c_fmus):
    r = Master({"T": c_fmus["Types3"]}, parameters={"T.enum_in": "slow"}, step=0.1).run(0.2)
    assert r["T.enum_out"][-1] == 2
    with pytest.raises(ConfigurationError, match="T.enum_in"):
        Master({"T": c_fmus["Types3"]}, parameters={"T.enum_in": "medium"}, step=0.1)


def _with_type(src, dst, name: str, fmi3_type: str):
    """A copy of the FMU ``src`` whose model description declares the variable ``name`` as ``fmi3_type``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                start = text.index(f'name="{name}"')
                open_tag = text.rindex("<", 0, start)
                old = text[open_tag + 1:text.index(" ", open_tag)]
                text = text[:open_tag + 1] + fmi3_type + text[open_tag + 1 + len(old):]
                data = text.encode()
            zout.writestr(item, data)
    return dst


@pytest.mark.parametrize("fmi3_type", ["Int64", "UInt32", "UInt64"])
def test_an_fmi3_variable_of_a_type_the_loop_cannot_hold_is_refused_by_name_before_the_run(c_fmus, tmp_path,
                                                                                          fmi3_type):
    fmu = _with_type(c_fmus["Types3"], tmp_path / "Types3.fmu", "int_out", fmi3_type)
    with pytest.raises(ConfigurationError, match=rf"^T.int_out is an FMI 3.0 {fmi3_type}: the master exchanges "):
        Master({"T": fmu}, step=0.1)
    r = Master({"T": fmu}, step=0.1, record=["T.float_out"]).run(0.2)     # unused: the rest runs
    assert r.status == "ok"


def test_without_a_c_compiler_an_fmi3_fmu_is_refused_by_name(c_fmus, monkeypatch, tmp_path):
    monkeypatch.setattr(stepping, "_NATIVE", [])
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("CC", "no-such-compiler")
    with pytest.raises(ConfigurationError, match=r"^Lag: .* is an FMI 3.0 FMU, which the master steps through its "
                                                 r"FMI 3.0 adapter, compiled with the native loop: \$CC = "
                                                 r"'no-such-compiler' is not found"):
        Master({"Lag": c_fmus["Lag3"]}, step=0.01)


def test_cosim_run_runs_an_fmi3_fmu_alone(c_fmus, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(c_fmus["Lag3"]), "--set", "Lag3.y0=2", "--stop-time", "0.5", "--step-size", "0.1",
                 "--out", str(out)]) == 0
    rows = np.genfromtxt(out / "result.csv", delimiter=",", names=True)
    assert np.allclose(rows["Lag3y"], 2.0 * np.exp(-rows["time"]), rtol=0, atol=1e-12)
    assert math.isclose(rows["time"][-1], 0.5)


def test_an_fmi3_fmu_goes_into_an_ssp_with_ssp_types_and_runs_from_it_as_from_its_experiment(c_fmus, tmp_path):
    import dataclasses

    from cosim.hosts.ssp import export_ssp
    from cosim.runs.runner import run_experiment
    from cosim.systems.experiments import experiment_from_fmu, load_ssp

    exp = dataclasses.replace(experiment_from_fmu(c_fmus["Types3"]), stop_time=0.3,
                              parameters={"Types3.gain": 2.0, "Types3.int_offset": 3, "Types3.float_in": 1.5})
    export_ssp(exp, tmp_path / "types.ssp")
    with zipfile.ZipFile(tmp_path / "types.ssp") as z:
        ssd, ssv = z.read("SystemStructure.ssd").decode(), z.read("resources/Types3.ssv").decode()
    assert "<ssc:Real" in ssd and "<ssc:Integer" in ssd and "<ssc:Float64" not in ssd and "<ssc:Int32" not in ssd
    assert "(FMI 3.0)" in ssd and '<ssv:Real value="2.0"' in ssv and '<ssv:Integer value="3"' in ssv
    direct = run_experiment(exp, stop_time=0.3)
    via_ssp = run_experiment(load_ssp(tmp_path / "types.ssp"), stop_time=0.3)
    identical(direct.result, via_ssp.result)
    assert via_ssp.result["Types3.float_out"][-1] == 3.0
