"""The controllers' sample period as an FMI 3.0 input Clock (cosim build --fmi 3 --sample-clock).

The clocked builds validate with fmpy and declare the clock, event mode and clocked inputs and
outputs; the FMUs without a sample period are their plain FMI 3.0 builds there. A host that ticks the
clock at each t0 + k Ts in event mode (fmpy's FMU3Slave, and the tests' C host) gets the FMI 2.0
build's outputs bit for bit, with a communication step of Ts or Ts/2; each call the standard rules
out is fmi3Error with a message; FMU states carry the front's own time; the default FMI 3.0 build
has no clock and no event mode.
"""

from __future__ import annotations

import ctypes
import io
import json
import subprocess
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave

from cosim.cli import main
from cosim.fmus.build import DEFAULT_OUT, FMU_SOURCES, ROOT, ensure_built
from cosim.fmus.fmi3 import CLOCK_DIR, ensure_built3, with_fmi3_builds
from tests.fmu_helpers import Slave as Slave2
from tests.test_c_host_fmi3 import fmi3_host  # noqa: F401  (the module fixture that builds the C host)
from tests.test_c_host_loop import _bare_env

CONTROLLERS = ("AdalineSmc", "MadalineSmc", "Pid", "BoundaryLayerSmc", "PidMimo", "BoundaryLayerSmcMimo")
UNCLOCKED = ("BeltDrive", "PiezoPair", "Trajectory")
TS = 1e-4                                   # the controllers' default sample period [s]
INPUTS = ("y_ref", "dy_ref", "y")
OUTPUTS = ("u", "sigma", "sigma_dot", "w_e", "w_de", "w_0")


@pytest.fixture(scope="module")
def clocked():
    """Every project FMU's clocked FMI 3.0 build, in fmus/fmi3-clock/ (rebuilt when stale)."""
    return ensure_built3(list(FMU_SOURCES), DEFAULT_OUT / CLOCK_DIR, DEFAULT_OUT, sample_clock=True)


@pytest.fixture(scope="module")
def plain():
    """The plain FMI 3.0 builds, in fmus/fmi3/."""
    return ensure_built3(list(FMU_SOURCES))


@pytest.fixture(scope="module")
def recorded():
    """A closed belt loop of the FMI 2.0 builds stepped at Ts: the controller's inputs before each step
    and its outputs after it."""
    f2 = ensure_built(["AdalineSmc", "BeltDrive", "Trajectory"])
    ins, outs = [], []
    with Slave2(f2["AdalineSmc"]) as ctl, Slave2(f2["BeltDrive"]) as plant, Slave2(f2["Trajectory"]) as traj:
        for k in range(120):
            t = k * TS
            inputs = [*traj.get("y", "dy"), *plant.get("y")]
            ctl.fmu.setReal([ctl.vr[n] for n in INPUTS], inputs)
            ctl.fmu.doStep(t, TS)
            out = ctl.get(*OUTPUTS)
            plant.fmu.setReal([plant.vr["i_ref"]], [out[0]])
            plant.fmu.doStep(t, TS)
            traj.fmu.doStep(t, TS)
            ins.append(inputs)
            outs.append(out)
    assert max(abs(np.array(outs)[:, 0])) > 0
    return np.array(ins), np.array(outs)


class Clocked:
    """A clocked FMI 3.0 FMU in fmpy's FMU3Slave, its messages collected."""

    def __init__(self, path, unzipdir=None):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.clock = self.vr["sample_clock"]
        self.messages = []
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=unzipdir or extract(str(path)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="c")

    def log(self, env, status, category, message):
        self.messages.append(message.decode())

    def start(self, event_mode=True):
        self.fmu.instantiate(logMessage=self.log, eventModeUsed=event_mode)
        self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()
        return self

    def raw(self, name, *args):
        return getattr(self.fmu.dll, name)(self.fmu.component, *args)

    def interval(self):
        """(interval [s], qualifier) of fmi3GetIntervalDecimal."""
        vr, iv, q = (ctypes.c_uint32 * 1)(self.clock), (ctypes.c_double * 1)(), (ctypes.c_int * 1)()
        assert self.raw("fmi3GetIntervalDecimal", vr, 1, iv, q) == 0
        return iv[0], q[0]

    def tick(self, inputs, first=False, read_first=False):
        """One sample: event mode, the clock set, the inputs set, the update; the outputs read (before the
        update, while the clock is active, with ``read_first``); step mode."""
        if not first:
            self.fmu.enterEventMode()
        self.fmu.setClock([self.clock], [True])
        self.fmu.setFloat64([self.vr[n] for n in INPUTS], list(inputs))
        if read_first:
            out = self.fmu.getFloat64([self.vr[n] for n in OUTPUTS])
        self.fmu.updateDiscreteStates()
        if not read_first:
            out = self.fmu.getFloat64([self.vr[n] for n in OUTPUTS])
        self.fmu.enterStepMode()
        return out

    def last(self):
        return self.messages[-1] if self.messages else None


def run_ticks(s, ins, k0, h, t, read_first=False):
    """Ticks k0, k0 + 1, ... with ``ins``, steps of h in between from t; (outputs, t at the end)."""
    out = []
    for k, inputs in enumerate(ins, start=k0):
        out.append(s.tick(inputs, first=k == 0, read_first=read_first))
        for _ in range(int(round(TS / h))):
            s.fmu.doStep(t, h)
            t = t + h
    return np.array(out), t


def step_out():
    return tuple(ctypes.byref(x) for x in (ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()))


def test_clocked_builds_declare_the_clock_and_validate_the_others_and_the_default_builds_have_none(clocked, plain):
    from fmpy.validation import validate_fmu
    assert set(CONTROLLERS) | set(UNCLOCKED) == set(FMU_SOURCES)
    for name in CONTROLLERS:
        assert clocked[name].parent.name == CLOCK_DIR
        assert validate_fmu(str(clocked[name])) == [], name
        md = read_model_description(str(clocked[name]))
        clock = [v for v in md.modelVariables if v.type == "Clock"]
        assert len(clock) == 1 and clock[0].name == "sample_clock" and clock[0].causality == "input"
        assert md.coSimulation.hasEventMode
        xml = zipfile.ZipFile(clocked[name]).read("modelDescription.xml").decode()
        assert 'intervalVariability="fixed"' in xml and "intervalDecimal" not in xml
        for v in md.modelVariables:
            if v.causality in ("input", "output") and v.type != "Clock":
                assert v.variability == "discrete" and v.clocks == [clock[0]], (name, v.name)
        assert md.guid != read_model_description(str(plain[name])).guid         # the token differs
    for name in UNCLOCKED:
        assert clocked[name].read_bytes() == plain[name].read_bytes(), name
    for name in CONTROLLERS:                                # the default FMI 3.0 builds: no clock, no event mode
        md = read_model_description(str(plain[name]))
        assert not md.coSimulation.hasEventMode
        assert not any(v.type == "Clock" or v.clocks for v in md.modelVariables)
        assert [v.variability for v in md.modelVariables if v.causality == "input"] == \
            ["continuous"] * sum(v.causality == "input" for v in md.modelVariables)


@pytest.mark.parametrize("divisor, read_first", [(1, False), (2, False), (2, True)])
def test_ticking_the_clock_gives_the_fmi2_build_bit_for_bit(clocked, recorded, divisor, read_first):
    ins, outs = recorded
    s = Clocked(clocked["AdalineSmc"])
    s.fmu.instantiate(logMessage=s.log, eventModeUsed=True)
    s.fmu.enterInitializationMode(startTime=0.0)
    assert s.interval() == (TS, 2)                          # fmi3IntervalChanged in initialization mode
    s.fmu.exitInitializationMode()
    assert s.interval() == (TS, 1)                          # fmi3IntervalUnchanged after it
    got, t = run_ticks(s, ins, 0, TS / divisor, 0.0, read_first)
    assert np.array_equal(got, outs)
    assert t == pytest.approx(len(ins) * TS)
    s.fmu.terminate()
    s.fmu.freeInstance()


def test_refusals_are_fmi3_errors_with_a_message(clocked, recorded):
    ins, _ = recorded
    s = Clocked(clocked["AdalineSmc"])
    with pytest.raises(Exception, match="Failed to instantiate"):
        s.fmu.instantiate(logMessage=s.log)                 # eventModeUsed = false
    assert s.last().startswith("fmi3InstantiateCoSimulation: eventModeUsed is false, but this FMU has the clock "
                               "sample_clock (its sample instants): FMI 3.0 (2.3.1, fmi3InstantiateCoSimulation) "
                               'says "For FMUs that have clocks, eventModeUsed == fmi3True is required"')
    s.start()
    y = (ctypes.c_uint32 * 1)(s.vr["y"])
    one = (ctypes.c_double * 1)(1.0)
    assert s.raw("fmi3EnterStepMode") == 0
    assert s.raw("fmi3DoStep", 0.0, TS / 2, True, *step_out()) == 3    # the tick at t0 skipped
    assert s.last() == ("fmi3DoStep from t = 0 s to 5.0000000000000002e-05 s: sample_clock ticks at t = 0 s (t0 + k "
                        "Ts, Ts = 0.0001 s) and did not tick there: the host skipped an event (at each tick: "
                        "fmi3EnterEventMode, fmi3SetClock, set the inputs, fmi3UpdateDiscreteStates, "
                        "fmi3EnterStepMode)")
    assert s.raw("fmi3SetFloat64", y, 1, one, 1) == 3                  # a clocked input in step mode
    assert s.last() == ("fmi3SetFloat64: y (value reference 21) is a clocked variable of sample_clock: FMI 3.0 lets "
                        "a clocked variable be set only while its clock is active (in event mode, after "
                        "fmi3SetClock and before fmi3UpdateDiscreteStates) or in initialization mode, and the "
                        "instance is in step mode")
    s.fmu.enterEventMode()
    assert s.raw("fmi3SetFloat64", y, 1, one, 1) == 3                  # event mode, the clock inactive
    assert s.last().endswith("and the instance is in event mode with the clock inactive")
    s.fmu.setClock([s.clock], [True])
    assert s.raw("fmi3EnterStepMode") == 3
    assert s.last() == ("fmi3EnterStepMode: sample_clock is active at t = 0 s: call fmi3UpdateDiscreteStates first "
                        "(it takes the sample and deactivates the clock)")
    s.fmu.getFloat64([s.vr["u"]])                                      # the first get takes the sample
    assert s.raw("fmi3SetFloat64", y, 1, one, 1) == 3
    assert s.last().startswith("fmi3SetFloat64: y (value reference 21) is a clocked variable of sample_clock, whose "
                               "sample at t = 0 s was already taken by a get of a clocked output")
    s.fmu.updateDiscreteStates()
    clock, active = (ctypes.c_uint32 * 1)(s.clock), (ctypes.c_bool * 1)(True)
    assert s.raw("fmi3SetClock", clock, 1, active) == 3                # a second tick in one event mode
    assert s.last().startswith("fmi3SetClock: sample_clock already ticked in this event mode at t = 0 s: a "
                               "time-based clock must not be active for more than one call of "
                               "fmi3UpdateDiscreteStates per event mode")
    s.fmu.enterStepMode()
    s.fmu.doStep(0.0, TS / 2)
    s.fmu.enterEventMode()
    assert s.raw("fmi3SetClock", clock, 1, active) == 3                # no tick at Ts/2
    assert s.last() == ("fmi3SetClock: sample_clock ticks at t0 + k Ts (Ts = 0.0001 s; its next tick is at t = "
                        "0.0001 s), but the instance is at t = 5.0000000000000002e-05 s")
    assert s.raw("fmi3SetIntervalDecimal", clock, 1, (ctypes.c_double * 1)(1e-3)) == 3
    assert s.last().startswith("fmi3SetIntervalDecimal: the sample clock's interval is the FMU's sample period "
                               "parameter (Ts)")
    assert s.raw("fmi3SetClock", (ctypes.c_uint32 * 1)(s.vr["u"]), 1, active) == 3
    assert s.last() == "fmi3SetClock: value reference 22 is not a clock (this FMU's clock is sample_clock, value " \
                       "reference 32)"
    s.fmu.enterStepMode()
    assert s.raw("fmi3GetClock", clock, 1, active) == 3
    assert s.last() == "fmi3GetClock is not allowed in step mode (allowed in event mode)"
    assert s.raw("fmi3DoStep", 0.0, TS / 2, True, *step_out()) == 3    # not where the instance is
    assert s.last().startswith("fmi3DoStep at t = 0 s, but the instance is at t = 5.0000000000000002e-05 s")
    s.fmu.doStep(TS / 2, TS / 2)                                       # what is refused changed nothing
    s.fmu.freeInstance()


def test_fmu_state_round_trip_carries_the_clocks_bookkeeping(clocked, recorded):
    ins, _ = recorded
    s = Clocked(clocked["AdalineSmc"]).start()
    h = TS / 2
    _, t = run_ticks(s, ins[:10], 0, h, 0.0)
    s.fmu.enterEventMode()
    s.tick(ins[10], first=True)                             # in event mode already
    s.fmu.doStep(t, h)                                      # the state is taken between two ticks
    t = t + h
    state = s.fmu.getFMUState()
    data = s.fmu.serializeFMUState(state)
    s.fmu.doStep(t, h)
    first, _ = run_ticks(s, ins[11:20], 11, h, t + h)
    s.fmu.setFMUState(state)
    s.fmu.doStep(t, h)
    again, _ = run_ticks(s, ins[11:20], 11, h, t + h)
    assert np.array_equal(first, again)
    s.fmu.freeFMUState(state)
    restored = s.fmu.deserializeFMUState(data)
    s.fmu.setFMUState(restored)
    assert s.raw("fmi3DoStep", t + h, h, True, *step_out()) == 3       # the front's time came back too
    s.fmu.doStep(t, h)
    third, _ = run_ticks(s, ins[11:20], 11, h, t + h)
    assert np.array_equal(first, third)
    s.fmu.freeFMUState(restored)
    assert restored.value is None
    assert s.raw("fmi3DeserializeFMUState", (ctypes.c_ubyte * 11)(*b"not a state"), 11,
                 ctypes.byref(ctypes.c_void_p())) == 3
    assert s.last() == ("fmi3DeserializeFMUState: the bytes are not an FMU state of a clocked build "
                        "(fmi3SerializeFMUState of this FMU writes them)")
    s.fmu.freeInstance()


def test_the_cli_builds_the_clocked_folder_and_refuses_the_clock_without_fmi3(tmp_path, capsys):
    assert main(["build", "--sample-clock", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == ("cosim: error: --sample-clock: the sample clock is an FMI 3.0 clock; "
                                               "give --fmi 3 (or --fmi 2,3)")
    assert main(["run", "belt-sigmoid", "--sample-clock", "--out", str(tmp_path / "run")]) == 2
    assert capsys.readouterr().err.strip() == ("cosim: error: --sample-clock: the sample clock is an FMI 3.0 clock; "
                                               "give --fmi 3")
    assert main(["build-fmu", str(ROOT / "controller_fmu" / "pid_fmu.py") + ":Pid", "--fmi", "3", "--sample-clock",
                 "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / CLOCK_DIR / "Pid.fmu")]
    assert read_model_description(str(tmp_path / CLOCK_DIR / "Pid.fmu")).coSimulation.hasEventMode


def test_run_takes_the_rig_from_the_clocked_folder(clocked):
    fmus = with_fmi3_builds({"AdalineSmc": "AdalineSmc", "BeltDrive": "BeltDrive", "Trajectory": "Trajectory"},
                            DEFAULT_OUT, sample_clock=True)
    assert fmus == {name: str(clocked[name]) for name in fmus}



@pytest.mark.parametrize("experiment, stop, algorithm", [("belt-sigmoid", "0.02", "gauss-seidel"),
                                                         ("belt-sigmoid", "0.02", "jacobi"),
                                                         ("piezo-sine", "0.01", "gauss-seidel")])
def test_cosim_run_with_the_sample_clock_writes_the_result_csv_of_fmi2(clocked, experiment, stop, algorithm, tmp_path,
                                                                       capsys):
    """Our master ticks each controller's clock (the tick at the start time at the first step, with the
    other FMUs' outputs after initialisation): the run is the FMI 2.0 run, byte for byte."""
    ensure_built(list(FMU_SOURCES))
    for version in (["--fmi", "2"], ["--fmi", "3", "--sample-clock"]):
        assert main(["run", experiment, "--stop-time", stop, "--algorithm", algorithm, *version,
                     "--out", str(tmp_path / version[1])]) == 0
    capsys.readouterr()
    fmi3 = json.loads((tmp_path / "3" / "metrics.json").read_text())["provenance"]["fmus"]
    assert any("fmi3-clock" in str(r) for r in fmi3.values())
    assert (tmp_path / "3" / "result.csv").read_bytes() == (tmp_path / "2" / "result.csv").read_bytes()


def test_a_start_with_the_sample_clock_does_not_import_the_classes_again(clocked, monkeypatch):
    """Which classes are clocked is kept by content stamp between processes: the staleness check of a
    ``--sample-clock`` run stats files, it imports no FMU class (about 0.3 s an FMU)."""
    import cosim.fmus.bundle as bundle
    import cosim.fmus.fmi3 as fmi3
    from cosim.caches import JsonMemo

    monkeypatch.setattr(fmi3, "_PERIODS", {})                                        # a new process
    monkeypatch.setattr(fmi3, "_PERIOD_MEMO", JsonMemo("fmu_sample_periods.json", 256))

    def no_import(*args, **kwargs):
        raise AssertionError("an FMU class was imported to learn its sample period")
    monkeypatch.setattr(bundle, "bundled_class", no_import)
    assert not any(fmi3.is_stale3(name, DEFAULT_OUT / CLOCK_DIR, sample_clock=True) for name in clocked)
    assert fmi3.sample_period(FMU_SOURCES["AdalineSmc"]) == "Ts" and fmi3.sample_period(FMU_SOURCES["BeltDrive"]) is None

def test_a_c_host_in_event_mode_gives_fmpys_numbers(fmi3_host, clocked, tmp_path):  # noqa: F811
    """The C process has PATH, HOME and what ``cosim host-env`` prints, nothing else."""
    folder = extract(str(clocked["AdalineSmc"]), unzipdir=str(tmp_path / "AdalineSmc"))
    s = Clocked(clocked["AdalineSmc"], unzipdir=folder)
    inputs = (0.01, 0.002, 0.0)
    n = 30                                                  # steps of Ts/2: 16 ticks
    done = subprocess.run([str(fmi3_host), folder, str(TS / 2), str(n), f"c:{s.clock}",
                           *(f"u:{s.vr[k]}={v!r}" for k, v in zip(INPUTS, inputs)),
                           *(f"y:{s.vr[k]}" for k in OUTPUTS)], capture_output=True, text=True, env=_bare_env(),
                          timeout=120)
    assert done.returncode == 0, done.stderr
    rows = np.loadtxt(io.StringIO(done.stdout), delimiter=",", skiprows=1)
    s.start()
    ref, _ = run_ticks(s, [inputs] * (n // 2 + 1), 0, TS / 2, 0.0)
    s.fmu.freeInstance()
    assert rows.shape == (n // 2 + 1, 1 + len(OUTPUTS))
    assert np.allclose(rows[:, 0], np.arange(n // 2 + 1) * TS, rtol=0, atol=1e-15)
    assert np.array_equal(rows[:, 1:], ref) and abs(ref[-1, 0]) > 0


def test_a_sample_period_that_is_no_fixed_real_parameter_is_refused_by_name():
    from cosim.fmus.fmi3 import model_description3
    xml2 = zipfile.ZipFile(ensure_built(["AdalineSmc"])["AdalineSmc"]).read("modelDescription.xml")
    with pytest.raises(ValueError) as info:
        model_description3(xml2, "{token}", "T_sample")
    assert str(info.value) == ("sample_period 'T_sample': the FMU has no Real parameter of that name (give the name "
                               "of the parameter that is the sample period in seconds)")
    with pytest.raises(ValueError) as info:
        model_description3(xml2, "{token}", "activation")                 # an Integer parameter
    assert str(info.value).startswith("sample_period 'activation': the FMU has no Real parameter of that name")
    ts = xml2.decode().index('name="Ts"')
    tunable = xml2[:ts] + xml2[ts:].replace(b'variability="fixed"', b'variability="tunable"', 1)
    with pytest.raises(ValueError) as info:
        model_description3(tunable, "{token}", "Ts")
    assert str(info.value) == ("sample_period 'Ts': the parameter is tunable, but a sample clock's interval is fixed "
                               "after initialisation (declare it without tunable=True)")


def test_null_arguments_to_the_clock_functions_are_fmi3_errors(clocked):
    s = Clocked(clocked["AdalineSmc"]).start()
    clock = (ctypes.c_uint32 * 1)(s.clock)
    calls = [
        ("fmi3SetClock", (clock, 1, None), "fmi3SetClock: values is NULL for 1 value references"),
        ("fmi3GetClock", (None, 1, (ctypes.c_bool * 1)()),
         "fmi3GetClock: valueReferences is NULL for 1 value references"),
        ("fmi3GetIntervalDecimal", (clock, 1, (ctypes.c_double * 1)(), None),
         "fmi3GetIntervalDecimal: qualifiers is NULL for 1 value references"),
        ("fmi3UpdateDiscreteStates", (None,) * 6, "fmi3UpdateDiscreteStates: an out-argument is NULL"),
        ("fmi3GetFMUState", (None,), "fmi3GetFMUState: FMUState is NULL"),
    ]
    for name, args, message in calls:
        assert s.raw(name, *args) == 3, name
        assert s.last() == message
    s.fmu.freeInstance()


def test_every_clocked_controller_gives_its_fmi2_build_bit_for_bit(clocked):
    f2 = ensure_built(list(CONTROLLERS))
    for name in CONTROLLERS:
        s = Clocked(clocked[name])
        inputs = [v.name for v in s.md.modelVariables if v.causality == "input" and v.type == "Float64"]
        outputs = [v.name for v in s.md.modelVariables if v.causality == "output"]
        table = [[0.01 * np.sin(0.3 * k + j) for j in range(len(inputs))] for k in range(25)]
        ref = []
        with Slave2(f2[name]) as fmu2:
            for k, row in enumerate(table):
                fmu2.fmu.setReal([fmu2.vr[n] for n in inputs], row)
                fmu2.fmu.doStep(k * TS, TS)
                ref.append(fmu2.get(*outputs))
        s.start()
        got = []
        for k, row in enumerate(table):
            if k:
                s.fmu.enterEventMode()
            s.fmu.setClock([s.clock], [True])
            s.fmu.setFloat64([s.vr[n] for n in inputs], row)
            s.fmu.updateDiscreteStates()
            got.append(s.fmu.getFloat64([s.vr[n] for n in outputs]))
            s.fmu.enterStepMode()
            s.fmu.doStep(k * TS, TS)
        s.fmu.freeInstance()
        assert np.array_equal(np.array(got), np.array(ref)), name
        assert np.abs(np.array(ref)).max() > 0, name
