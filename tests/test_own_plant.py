"""Bring your own plant: a plant FMU written in C, under the project's AdalineSmc, in our master and in libcosim.

The plant (tests/c_plant/carriage.c, a hand-written modelDescription.xml) is compiled with gcc
and zipped in the test's folder: a DC motor driving a carriage with stiction and viscous friction,
``m v' = Kf u - b v - F_c sign(v)``, input gain ``GB = Kf / m`` = 10 m/(A s^2) at its defaults.
The controller's gains are chosen as a user would (cosim.systems.tuning): GB identified from two open-loop
steps, then the belt experiment's loop moved to that GB (the same bias-path PID per unit of plant
gain, i.e. the same nominal closed loop: C, D unchanged, eta scaled by (63/GB)^2).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.systems.experiments import EXPERIMENTS, Channel, Experiment, load_experiment
from cosim.master.loop import CoSimulationError, ConfigurationError, Master
from cosim.runs.runner import run_experiment
from cosim.hosts.ssp import export_ssp, load_ssp
from cosim.sweeps.sweep import sweep
from cosim.systems.tuning import SmcGains, estimate_gb, pid_from_smc, smc_from_pid
from tests.clean_venvs import run
from tests.fmu_helpers import C_PLANT, build_c_plant
from tests.test_portability import HOSTS, libcosim_python  # noqa: F401  (the libcosim venv fixture)

GUID = "{5b1c6f0e-3d2a-4c8e-9a41-7f0c2e6d9b13}"
M, KF, F_C, B = 2.0, 20.0, 4.0, 10.0            # the C plant's defaults: kg, N/A, N, N.s/m
GB_TRUE = KF / M                                  # m/(A s^2)
BELT_SIGMOID = EXPERIMENTS["belt-sigmoid"]
#: what the belt experiment adds to the law as printed (speed filter, leakage, anti-windup)
BELT_ADDITIONS = {k: BELT_SIGMOID.parameters[k] for k in
                  ("AdalineSmc.f_velocity", "AdalineSmc.leak", "AdalineSmc.anti_windup")}
BELT = {k.split(".")[1]: BELT_SIGMOID.parameters[k] for k in
        ("AdalineSmc.C", "AdalineSmc.D", "AdalineSmc.eta", "AdalineSmc.GB", "AdalineSmc.Ts")}

# Tracking bounds of the belt's 0.2 m sigmoid on the carriage, gains from the identified GB
# (measured: e_rms 11.2 um, e_max 28.9 um, |e(3 s)| 1.8 nm, Gauss-Seidel and Jacobi alike).
# e_rms and e_max: 1.8x and 2.1x the measured values; the belt's gains left unchanged give
# 24.9 um and 83 um, so the e_max bound tells a plant-fitted loop from the belt's.
# The final error: at rest the carriage is held by stiction at a few nm (exact sensor); 1e-8 m
# is 5x the measured value and 400x below one belt encoder count.
E_RMS_BOUND, E_MAX_BOUND, E_FINAL_BOUND = 2.0e-5, 6.0e-5, 1.0e-8


@pytest.fixture(scope="module")
def carriage(tmp_path_factory):
    """The C plant, compiled and zipped as Carriage.fmu."""
    return build_c_plant(tmp_path_factory.mktemp("c_plant"))


def belt_loop_for(GB: float):
    """The belt experiment's gains moved to a plant of input gain GB: same PID per unit of plant gain."""
    pid = pid_from_smc(**BELT)
    scale = BELT["GB"] / GB
    return smc_from_pid(pid.Kp * scale, pid.Ki * scale, pid.Kd * scale, GB, pid.Ts)


def carriage_experiment(gains, carriage: Path | None = None) -> Experiment:
    """The belt-sigmoid wiring (cosim.systems.experiments) with the carriage in the belt's place (its FMU
    by path when ``carriage`` is given)."""
    parameters = {"AdalineSmc.C": gains.C, "AdalineSmc.D": gains.D, "AdalineSmc.eta": gains.eta,
                  "AdalineSmc.GB": gains.GB, "AdalineSmc.Ts": gains.Ts, "AdalineSmc.u_max": 6.6, **BELT_ADDITIONS,
                  **{k: v for k, v in BELT_SIGMOID.parameters.items() if k.startswith("Trajectory.")}}
    connections = tuple((a.replace("BeltDrive.", "Carriage."), b.replace("BeltDrive.i_ref", "Carriage.u"))
                        for a, b in BELT_SIGMOID.connections)
    return Experiment(
        name="carriage-sigmoid", description="AdalineSmc on a C plant of the user's own: the belt's sigmoid",
        fmus={"AdalineSmc": "AdalineSmc", "Carriage": str(carriage) if carriage else "Carriage",
              "Trajectory": "Trajectory"},
        connections=connections, parameters=parameters, stop_time=BELT_SIGMOID.stop_time,
        order=("AdalineSmc", "Carriage", "Trajectory"),
        channels=(Channel("e", "Trajectory.y", "Carriage.y", "m"),), controls=(("u", "AdalineSmc.u"),),
        weights=(), figures="belt")


def _paths(fmus, carriage) -> dict[str, Path]:
    return {"AdalineSmc": fmus["AdalineSmc"], "Carriage": carriage, "Trajectory": fmus["Trajectory"]}


def _master(exp: Experiment, paths, algorithm: str, record) -> Master:
    return Master({c: paths[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
                  step=exp.step, algorithm=algorithm, order=exp.order, record=record)


def _errors(t, ref, y) -> dict[str, float]:
    e = np.asarray(ref) - np.asarray(y)
    return {"e_rms": float(np.sqrt(np.mean(e ** 2))), "e_max": float(np.max(np.abs(e))), "e_final": float(abs(e[-1])),
            "moved": float(np.max(np.abs(y)))}


def _within_bounds(m: dict) -> None:
    assert m["moved"] > 0.19                      # it went the 0.2 m
    assert m["e_rms"] < E_RMS_BOUND, m
    assert m["e_max"] < E_MAX_BOUND, m
    assert m["e_final"] < E_FINAL_BOUND, m


# --- the plant itself ------------------------------------------------------------------------
def test_the_c_plant_is_a_valid_fmu_with_its_fixed_guid(carriage):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(carriage)) == []
    md = read_model_description(str(carriage))
    assert md.guid == GUID and md.coSimulation.modelIdentifier == "Carriage"
    with zipfile.ZipFile(carriage) as z:
        assert {"modelDescription.xml", "binaries/linux64/Carriage.so", "sources/carriage.c"} <= set(z.namelist())
    assert GUID in (C_PLANT / "carriage.c").read_text()     # the binary checks the same GUID


def test_the_c_plant_follows_its_equations_and_sticks_below_breakaway(carriage):
    r = Master({"P": carriage}, (), parameters={"P.u": 1.0}, step=1e-4, record=["P.y", "P.v"]).run(0.2)
    # v = v_inf (1 - exp(-t/tau)), v_inf = (Kf u - F_c)/b, tau = m/b: Euler at 1e-5 s is within 1e-4
    tau, v_inf = M / B, (KF * 1.0 - F_C) / B
    v = v_inf * (1.0 - np.exp(-r.time / tau))
    y = v_inf * (r.time - tau * (1.0 - np.exp(-r.time / tau)))
    assert np.max(np.abs(r["P.v"] - v)) < 1e-4 * v_inf
    assert np.max(np.abs(r["P.y"] - y)) < 1e-3 * y[-1]
    held = Master({"P": carriage}, (), parameters={"P.u": 0.9 * F_C / KF}, step=1e-4, record=["P.y"]).run(0.05)
    assert np.all(held["P.y"] == 0.0)             # |Kf u| < F_c: static friction holds it


@pytest.mark.parametrize("name, value, message", [
    ("m", 0.0, "m = 0 kg is out of range"),
    ("Kf", 0.0, "Kf = 0 N/A is out of range"),
])
def test_the_c_plant_refuses_a_bad_parameter_by_name(carriage, name, value, message):
    with pytest.raises(CoSimulationError, match=message):
        Master({"P": carriage}, (), parameters={f"P.{name}": value}).run(0.01)


@pytest.mark.parametrize("name, value, message", [
    ("m", -1.0, "P.m = -1 kg is below its minimum 0 kg"),
    ("b", -1.0, "P.b = -1 N.s/m is below its minimum 0 N.s/m"),
    ("F_c", -0.5, "P.F_c = -0.5 N is below its minimum 0 N"),
    ("substeps", 0, "P.substeps = 0 is below its minimum 1"),
])
def test_a_value_below_the_c_plants_declared_minimum_is_refused_before_the_run(carriage, name, value, message):
    with pytest.raises(ConfigurationError, match=f"^{message}$"):
        Master({"P": carriage}, (), parameters={f"P.{name}": value})


# --- the user's gains ------------------------------------------------------------------------
def test_gb_of_the_c_plant_is_identified_within_10_percent(carriage):
    est = estimate_gb(carriage, "u", "y")
    assert est.GB == pytest.approx(GB_TRUE, rel=0.10)      # measured 9.92 (-0.8 %)
    # Coulomb friction cancels between the two amplitudes: each acceleration alone carries -F_c/m
    assert est.accelerations[0] == pytest.approx(GB_TRUE * 1.0 - F_C / M, rel=0.10)


def test_the_belts_loop_moved_to_the_identified_gb_keeps_c_d_and_the_loop_gain(carriage):
    GB = estimate_gb(carriage, "u", "y").GB
    gains = belt_loop_for(GB)
    assert gains.C == pytest.approx(BELT["C"], rel=1e-12) and gains.D == pytest.approx(BELT["D"], rel=1e-12)
    # the nominal loop gain GB K = eta GB^2 / Ts [1/s] is the belt's
    assert gains.eta * GB ** 2 / gains.Ts == pytest.approx(BELT["eta"] * BELT["GB"] ** 2 / BELT["Ts"], rel=1e-12)


# --- closed loop, our master -----------------------------------------------------------------
RECORD = ["Trajectory.y", "Carriage.y", "AdalineSmc.u"]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_adaline_smc_tracks_the_c_plant_with_gains_from_its_identified_gb(fmus, carriage, algorithm):
    exp = carriage_experiment(belt_loop_for(estimate_gb(carriage, "u", "y").GB))
    r = _master(exp, _paths(fmus, carriage), algorithm, RECORD).run(exp.stop_time)
    _within_bounds(_errors(r.time, r["Trajectory.y"], r["Carriage.y"]))
    assert np.max(np.abs(r["AdalineSmc.u"])) < 6.6           # inside the current limit


def test_the_belts_gains_unchanged_miss_the_bound_on_the_c_plant(fmus, carriage):
    """The e_max bound above is one a plant-fitted loop meets and the belt's own gains do not."""
    exp = carriage_experiment(SmcGains(**BELT))
    r = _master(exp, _paths(fmus, carriage), "gauss-seidel", RECORD).run(exp.stop_time)
    m = _errors(r.time, r["Trajectory.y"], r["Carriage.y"])
    assert m["e_max"] > E_MAX_BOUND, m                      # measured 83 um


# --- closed loop, libcosim in a venv of its own ------------------------------------------------
def test_libcosim_runs_the_c_plant_loop_like_our_master(fmus, carriage, libcosim_python, tmp_path):  # noqa: F811
    exp = carriage_experiment(belt_loop_for(estimate_gb(carriage, "u", "y").GB))
    paths = _paths(fmus, carriage)
    archive = export_ssp(carriage_experiment(belt_loop_for(estimate_gb(carriage, "u", "y").GB), carriage),
                         tmp_path / "carriage-sigmoid.ssp")
    steps = round(exp.stop_time / exp.step)
    proc = run(libcosim_python, [str(HOSTS / "libcosim_ssp.py"), str(archive), repr(exp.step), str(steps), *RECORD],
               cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = np.array(json.loads(proc.stdout)["rows"])
    assert rows.shape == (steps + 1, len(RECORD) + 1)
    theirs = {name: rows[:, j + 1] for j, name in enumerate(RECORD)}
    _within_bounds(_errors(rows[:, 0], theirs["Trajectory.y"], theirs["Carriage.y"]))
    ours = _master(exp, paths, "jacobi", RECORD).run(exp.stop_time)   # libcosim steps Jacobi
    for name in RECORD:
        scale = np.max(np.abs(ours[name]))
        assert scale > 0, name
        # libcosim's clock counts integer nanoseconds, ours t = k h: the same sampled loop, to rounding
        assert np.max(np.abs(theirs[name] - ours[name])) <= 1e-6 * scale, name


# --- the baselines on a plant of one's own ----------------------------------------------------
# Pid from the experiment's GB (cosim.systems.tuning.baseline_gains via apply_controller), measured on the
# carriage: e_rms 0.39 um, e_max 3.9 um. Bounds 2.5x and 2.6x; the Pid FMU's defaults (tuned on the
# belt's GB = 63) give 2.2 um and 13.7 um and miss both.
PID_E_RMS_BOUND, PID_E_MAX_BOUND = 1.0e-6, 1.0e-5


def test_the_pid_baseline_takes_its_gains_from_the_experiments_gb(fmus, carriage):
    from cosim.studies.swaps import apply_controller, with_controller

    exp = carriage_experiment(belt_loop_for(estimate_gb(carriage, "u", "y").GB))
    paths = {**_paths(fmus, carriage), "Pid": fmus["Pid"]}
    record = ["Trajectory.y", "Carriage.y", "Pid.u"]
    derived = apply_controller(exp, "pid")
    assert derived.parameters["Pid.Kp"] == pytest.approx(3 * 250.0 ** 2 / exp.parameters["AdalineSmc.GB"], rel=1e-15)
    r = _master(derived, paths, "gauss-seidel", record).run(exp.stop_time)
    m = _errors(r.time, r["Trajectory.y"], r["Carriage.y"])
    assert m["moved"] > 0.19 and m["e_rms"] < PID_E_RMS_BOUND and m["e_max"] < PID_E_MAX_BOUND, m
    fixed = with_controller(exp, "Pid")                       # the FMU's defaults: the belt's GB = 63
    r = _master(fixed, paths, "gauss-seidel", record).run(exp.stop_time)
    m = _errors(r.time, r["Trajectory.y"], r["Carriage.y"])
    assert m["e_rms"] > PID_E_RMS_BOUND and m["e_max"] > PID_E_MAX_BOUND, m


# --- the experiment-file and SSP routes, and a sweep, around the C plant ------------------------
def test_the_c_plant_through_a_toml_file_an_ssp_archive_and_a_sweep(carriage, tmp_path):
    gains = belt_loop_for(estimate_gb(carriage, "u", "y").GB)
    (tmp_path / "plants").mkdir()
    (tmp_path / "plants" / "Carriage.fmu").write_bytes(carriage.read_bytes())
    params = "\n".join(f"{k.split('.')[1]} = {v!r}".replace("True", "true")
                       for k, v in carriage_experiment(gains).parameters.items() if k.startswith("AdalineSmc."))
    (tmp_path / "carriage.toml").write_text(f"""
name = "carriage-sigmoid"
stop_time = 3.0
order = ["AdalineSmc", "Carriage", "Trajectory"]
connections = [["Trajectory.y", "AdalineSmc.y_ref"], ["Trajectory.dy", "AdalineSmc.dy_ref"],
               ["Carriage.y", "AdalineSmc.y"], ["AdalineSmc.u", "Carriage.u"]]
[components]
AdalineSmc = "AdalineSmc"
Carriage = "plants/Carriage.fmu"
Trajectory = "Trajectory"
[parameters.AdalineSmc]
{params}
[parameters.Trajectory]
shape = "sigmoid"
A = 0.2
a = 8.0
t0 = 1.25
[[channels]]
label = "e"
reference = "Trajectory.y"
output = "Carriage.y"
unit = "m"
[controls]
u = "AdalineSmc.u"
""")
    exp = load_experiment(tmp_path / "carriage.toml")
    run = run_experiment(exp)
    m = run.metrics
    _within_bounds({"e_rms": m["e_rms"], "e_max": m["e_max"], "e_final": abs(run.result["Trajectory.y"][-1] -
                    run.result["Carriage.y"][-1]), "moved": float(np.max(run.result["Carriage.y"]))})
    # the same system through SSP: exported, read back by our master, the same numbers
    archive = export_ssp(exp, tmp_path / "carriage.ssp", stop_time=0.5)
    again = run_experiment(load_ssp(archive, extract_to=tmp_path / "x"))
    first = run_experiment(exp, stop_time=0.5)
    np.testing.assert_array_equal(again.result.data, first.result.data)
    assert again.result.names == first.result.names
    # a sweep over the plant's own parameter: a heavier carriage tracks worse with the same gains
    rows = sweep(exp, [{"Carriage.m": 2.0}, {"Carriage.m": 8.0}], workers=0, stop_time=1.5, progress=False)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert rows[1]["e_rms"] > rows[0]["e_rms"] > 0
