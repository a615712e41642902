"""FMI 3.0 FMUs in a container FMU (fmu-manipulation-toolbox 2.0), and libcosim's refusal of them.

The container's runtime calls each embedded FMU through its own FMI version, so the project's FMI 3.0
builds, FMI 3.0 FMUs it did not build (tests/c_fmus3) and systems that mix FMI 2.0 and FMI 3.0
components run in it, in a container of either interface version, bit for bit as in our master.
libcosim (libcosimpy 0.0.6) cannot load an FMI 3.0 FMU: it is refused before libcosim sees it.
"""

from __future__ import annotations

import zipfile
from dataclasses import replace

import numpy as np
import pytest
from fmpy.validation import validate_fmu

import cosim.master.stepper as stepping
from cosim.errors import ConfigurationError
from cosim.fmus.fmi3 import with_fmi3_builds
from cosim.hosts.compare import max_abs_diff
from cosim.hosts.system import HostError
from cosim.runs.runner import run_experiment
from cosim.systems.experiments import experiment_from_fmu, get_experiment
from tests.c_fmus3 import build_c_fmu3

pytest.importorskip("fmu_manipulation_toolbox", reason="fmu-manipulation-toolbox is in the 'interop' extra")
from cosim.hosts.container import build_container, run_container  # noqa: E402

STOP = 0.05                                             # 500 steps of the loop


@pytest.fixture(scope="module", autouse=True)
def _adapter():
    if stepping.native_stepper()[0] is None:
        pytest.skip(f"our master runs FMI 3.0 FMUs through its C adapter, which cannot be built here: "
                    f"{stepping.native_stepper()[1]}")


@pytest.fixture(scope="module")
def c_fmus3(tmp_path_factory):
    folder = tmp_path_factory.mktemp("c_fmus3")
    return {name: build_c_fmu3(name, folder) for name in ("Lag3", "Types3", "Counter3")}


def with_fmi3(name: str, algorithm: str, fmi2_components=()):
    """Experiment ``name`` to STOP with the FMI 3.0 builds, but the FMI 2.0 build for ``fmi2_components``."""
    exp = replace(get_experiment(name), algorithm=algorithm, stop_time=STOP)
    fmus = with_fmi3_builds(exp.fmus)
    fmus.update({c: exp.fmus[c] for c in fmi2_components})
    return replace(exp, fmus=fmus)


def same_as_our_master(exp, path):
    """The container's run of ``exp`` and our master's, after checking that each output of the container's is
    our master's, bit for bit."""
    res = run_container(path, exp.stop_time, exp.step)
    ours = run_experiment(exp, stop_time=exp.stop_time).result
    assert res.names and set(res.names) <= set(ours.names)
    diff = max_abs_diff(res, ours)
    assert all(d == 0.0 for d in diff.values()), {n: d for n, d in diff.items() if d}
    return res, ours


@pytest.mark.parametrize("name, algorithm, fmi_version, control", [
    ("belt-sigmoid", "gauss-seidel", 2, "AdalineSmc.u"), ("belt-sigmoid", "gauss-seidel", 3, "AdalineSmc.u"),
    ("belt-sigmoid", "jacobi", 3, "AdalineSmc.u"), ("piezo-sine", "gauss-seidel", 2, "MadalineSmc.V1")])
def test_the_fmi3_builds_in_a_container_give_our_masters_result_bit_for_bit(tmp_path, name, algorithm, fmi_version,
                                                                           control):
    exp = with_fmi3(name, algorithm)
    path = build_container(exp, tmp_path / "Loop.fmu", algorithm=algorithm, fmi_version=fmi_version)
    with zipfile.ZipFile(path) as z:
        assert f'fmiVersion="{fmi_version}.0"' in z.read("modelDescription.xml").decode()
    assert validate_fmu(str(path)) == []
    res, ours = same_as_our_master(exp, path)
    assert res.names == ours.names                                              # every Real output, in order
    assert np.max(np.abs(res[control])) > 0                                     # the controller acted


def test_a_system_of_fmi2_and_fmi3_fmus_runs_in_a_container_as_in_our_master(tmp_path):
    exp = with_fmi3("belt-sigmoid", "gauss-seidel", fmi2_components=["BeltDrive"])
    assert exp.fmus["BeltDrive"] == "BeltDrive" and exp.fmus["AdalineSmc"].endswith("fmi3/AdalineSmc.fmu")
    same_as_our_master(exp, build_container(exp, tmp_path / "Mixed.fmu"))


def test_fmi3_fmus_the_project_did_not_build_run_in_a_container_with_parameters_of_every_type(c_fmus3, tmp_path):
    """Types3 (C, strict about types: a set of the wrong kind is fmi3Error) takes Float64, Int32, Boolean,
    String and Enumeration start values from the container; Lag3 its tunable gain and its input."""
    lag = replace(experiment_from_fmu(c_fmus3["Lag3"]), stop_time=0.5,
                  parameters={"Lag3.k": 2.0, "Lag3.u": 1.5, "Lag3.tau": 0.2})
    res, _ = same_as_our_master(lag, build_container(lag, tmp_path / "Lag.fmu", fmi_version=3))
    assert abs(res["Lag3.y"][-1] - 3.0 * (1 - np.exp(-0.5 / 0.2))) < 1e-12     # k u (1 - exp(-t / tau))
    types = replace(experiment_from_fmu(c_fmus3["Types3"]), stop_time=0.3, parameters={
        "Types3.gain": 2.0, "Types3.float_in": 1.5, "Types3.int_offset": 3, "Types3.int_in": 4,
        "Types3.bool_in": True, "Types3.prefix": "p:", "Types3.string_in": "x", "Types3.enum_in": "fast"})
    res, _ = same_as_our_master(types, build_container(types, tmp_path / "Types.fmu"))
    assert res.names == ["Types3.float_out"] and list(res["Types3.float_out"]) == [3.0] * 4


def test_what_the_container_cannot_carry_is_refused_before_it_builds(c_fmus3, tmp_path):
    exp = experiment_from_fmu(c_fmus3["Types3"])
    with pytest.raises(ConfigurationError, match=r"^fmi_version 4: the container's interface is FMI 2 or 3$"):
        build_container(exp, tmp_path / "X.fmu", fmi_version=4)
    spaced = replace(exp, parameters={"Types3.prefix": "a b"})
    with pytest.raises(ConfigurationError, match=r"^Types3.prefix = 'a b': the container's start values cannot hold "
                                                 r"a space \(fmucontainer splits them at spaces\); run it in our "
                                                 r"master \(cosim run\)$"):
        build_container(spaced, tmp_path / "X.fmu")
    # Lag3 with its output declared Float32: an FMI 2.0 container has no such type
    lag32 = tmp_path / "Lag32.fmu"
    with zipfile.ZipFile(c_fmus3["Lag3"]) as zin, zipfile.ZipFile(lag32, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'<Float64 name="y"', b'<Float32 name="y"')
            zout.writestr(item, data)
    with pytest.raises(ConfigurationError, match=r"^Lag3.y is an FMI 3.0 Float32 output, which an FMI 2.0 container "
                                                 r"cannot expose: build the container with fmi_version=3$"):
        build_container(experiment_from_fmu(lag32), tmp_path / "X.fmu")
    assert not (tmp_path / "X.fmu").exists()


def test_an_embedded_fmu_that_ends_the_simulation_makes_the_container_fail_with_its_message(c_fmus3, tmp_path):
    """Our master ends such a run normally ("terminated by ..."); the toolbox's runtime answers an error."""
    exp = replace(experiment_from_fmu(c_fmus3["Counter3"]), stop_time=0.5, parameters={"Counter3.t_end": 0.3})
    assert run_experiment(exp).result.status.startswith("terminated by Counter3 at t = 0.3 s")
    path = build_container(exp, tmp_path / "Counter.fmu", fmi_version=3)
    with pytest.raises(HostError, match=r"FMU 'Counter3.fmu' requested to end the simulation"):
        run_container(path, 0.5, exp.step, record=[])


def test_libcosim_refuses_an_fmi3_fmu_before_it_sees_it_and_says_why(c_fmus3):
    """libcosimpy 0.0.6's libcosim makes no slave of an FMI 3.0 FMU, and adding that slave kills the process."""
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the 'interop' extra")
    from cosim.hosts.libcosim import run_libcosim

    with pytest.raises(ConfigurationError, match=r"^Lag3: an FMI 3.0 FMU \(.*Lag3.fmu\): the libcosim of libcosimpy "
                                                 r"0.0.6 loads FMI 1.0 and 2.0 FMUs only \(it answers \"Unsupported "
                                                 r"FMI version\" and makes no slave, which crashes the process once "
                                                 r"added\): run it in our master \(cosim run\), or put the system in a "
                                                 r"container FMU with an FMI 2.0 interface "
                                                 r"\(cosim.hosts.container.build_container\), which libcosim and "
                                                 r"fmpy run$"):
        run_libcosim(experiment_from_fmu(c_fmus3["Lag3"]))
