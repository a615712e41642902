"""Speed of the co-simulation, measured side by side in one run.

    python benchmarks/bench.py [--repeat 5] [--stop-time 1.0] [--quick] [--skip PART] [EXPERIMENT ...]

One table per experiment (default belt-sigmoid and piezo-sine), medians [min, max] per 0.1 ms step,
each row's ratio to the model-code floor and its real-time factor. The whole loop:

(a)  our master over the built FMUs, recording every step as ``cosim run`` does;
(a') the same recording every 10th step (``--output-interval 1e-3``);
(a0) the same as (a) with ``COSIM_SHIM_STEP=pythonfmu``: each doStep through pythonfmu's export library,
     FmuShell moving the shared values in Python (as before the status shim made doStep itself);
(a3) the same as (a) over the FMI 3.0 builds (``cosim build --fmi 3``: the FMI 3.0 front over the FMI
     2.0 build inside each FMU; our master steps them through its FMI 3.0 adapter);
(b)  the same FMU classes called directly in one Python loop, no FMI: the floor for this model
     code (their ``do_step`` and attributes, nothing recorded);
(c)  the loop a user writes first: fmpy's FMU2Slave with list-based getReal/setReal per variable,
     recording every output into a list;
(d)  libcosimpy (libcosim, C++) over the same FMUs and connections, if installed;
(e)  a C host (tests/c_host/timing_host.c, only ``cosim host-env``'s environment) making our
     master's calls;
(g)  ``python -m cosim.cli run`` as whole processes, the full stop time and a short one: the
     difference over the simulated-time difference, so start-up is left out;
(r)  the share of an in-process run of the full stop time that recording every step and writing
     result.csv (during the run, as ``cosim run`` does) and metrics.json take (against the same run
     recording two rows, writing nothing);
(h)  OMSimulator's Python API on ``cosim export-ssp``'s archive, if a Python with the
     OMSimulator package is given (``--omsimulator PYTHON``) or this one has it.

The plant alone, its inputs held at 0.1 (floor (b'): its model code inside run (b)): (f) the
C host, (f') our master, (i) one ``fmpy.simulate_fmu`` call of 1 s (extraction and instantiation
included) and, for BeltDrive, (p) a C host reading every Real variable (all causalities, as the
FMU Compliance Checker does) with one fmi2GetReal each after every step, 30,000 steps
(tests/c_host/pervar_host.c), and (p0) the same with ``COSIM_SHIM_VALUES=io``: the status shim then
serves only Real inputs and outputs, and every parameter read enters Python, as before the shim served
parameters, locals, Integers and Booleans. Then C host / our master per call (get, set, doStep; our master's
from a profiled run) and per step, and a breakdown of (a): FMI calls per component, the model
code inside each FMU, recording and the master's own overhead; a profiled run times each call from
Python, so it runs the master's Python loop, not the native one (cosim/master/stepper.c) that (a) uses.

After the tables: the time to make, initialise, step once and free the belt loop's three FMUs,
with the same instance names every time (the status shim hands back parked instances) and with
new names (real fmi2Instantiate calls), and the peak memory of a 60 s belt run with decimated
recording against a 3 s run recorded every step (fresh processes).

The full run takes 1 to 2.5 minutes on 2 cores; ``--quick`` (2 repetitions, one of each process,
no breakdown, instantiation or memory) under a minute; ``--skip`` leaves out one part.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cosim.fmus.build import ensure_built  # noqa: E402
from cosim.fmus.fmi3 import ensure_built3  # noqa: E402
from cosim.fmus.sources import FMU_SOURCES  # noqa: E402
from cosim.systems.experiments import EXPERIMENTS, get_experiment  # noqa: E402
from cosim.master.loop import Master
from cosim.master.variables import _convert


def _classes(exp):
    out = {}
    for comp, fmu in exp.fmus.items():
        source = FMU_SOURCES[fmu]
        module = importlib.import_module(source.script[:-3].replace("/", "."))
        out[comp] = getattr(module, fmu)
    return out


def run_master(exp, paths, profile=False):
    m = Master({c: paths[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
               step=exp.step, algorithm=exp.algorithm, order=exp.order)
    t0 = time.perf_counter()
    r = m.run(exp.stop_time, profile=profile)
    return time.perf_counter() - t0, r


def run_floor(exp, inside=None):
    """The FMU classes as plain Python objects, wired by attribute; optional per-component timing."""
    classes = _classes(exp)
    objs = {c: cls(instance_name=c) for c, cls in classes.items()}
    for name, value in exp.parameters.items():
        comp, var = name.split(".", 1)
        setattr(objs[comp], var, value)
    for o in objs.values():
        o.setup_experiment(0.0)
        o.exit_initialization_mode()
        assert o._initialized, o._failed
    wires = {c: [] for c in objs}
    for src, dst in exp.connections:
        (sc, sv), (dc, dv) = src.split(".", 1), dst.split(".", 1)
        wires[dc].append((dv, objs[sc], sv))
    plan = [(objs[c], tuple(wires[c])) for c in exp.order]
    h, n = exp.step, round(exp.stop_time / exp.step)
    clock = time.perf_counter
    t0 = clock()
    if inside is None:
        for k in range(n):
            t = k * h
            for obj, w in plan:
                for dv, src, sv in w:
                    setattr(obj, dv, getattr(src, sv))
                obj.do_step(t, h)
    else:
        names = [o.instance_name for o, _ in plan]
        for name in names:
            inside[name] = 0.0
        for k in range(n):
            t = k * h
            for (obj, w), name in zip(plan, names):
                for dv, src, sv in w:
                    setattr(obj, dv, getattr(src, sv))
                s0 = clock()
                obj.do_step(t, h)
                inside[name] += clock() - s0
    return clock() - t0


def run_naive(exp, paths):
    """fmpy FMU2Slave, one getReal/setReal call per variable, lists everywhere."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    slaves, mds = {}, {}
    for comp, fmu in exp.fmus.items():
        md = read_model_description(str(paths[fmu]))
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(paths[fmu])),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=comp)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        slaves[comp], mds[comp] = s, {v.name: v for v in md.modelVariables}
    for name, value in exp.parameters.items():
        comp, var = name.split(".", 1)
        v = mds[comp][var]
        value = _convert(name, v, value, exp.fmus[comp])     # as the master converts it (shape names)
        {"Real": slaves[comp].setReal, "Integer": slaves[comp].setInteger, "Boolean": slaves[comp].setBoolean,
         "String": slaves[comp].setString}[v.type]([v.valueReference], [value])
    for s in slaves.values():
        s.exitInitializationMode()
    outputs = {c: [v.valueReference for v in mds[c].values() if v.causality == "output" and v.type == "Real"]
               for c in slaves}
    wires = {c: [] for c in slaves}
    for src, dst in exp.connections:
        (sc, sv), (dc, dv) = src.split(".", 1), dst.split(".", 1)
        wires[dc].append((mds[dc][dv].valueReference, sc, mds[sc][sv].valueReference))
    h, n = exp.step, round(exp.stop_time / exp.step)
    rows = []
    t0 = time.perf_counter()
    for k in range(n):
        t = k * h
        for c in exp.order:
            s = slaves[c]
            for dvr, sc, svr in wires[c]:
                s.setReal([dvr], [slaves[sc].getReal([svr])[0]])
            s.doStep(t, h)
        rows.append([slaves[c].getReal([vr])[0] for c in exp.order for vr in outputs[c]])
    elapsed = time.perf_counter() - t0
    for s in slaves.values():
        s.terminate()
        s.fmi2FreeInstance(s.component)
    return elapsed


def run_libcosim(exp):
    try:
        from cosim.hosts.libcosim import run_libcosim as libcosim
        import libcosimpy  # noqa: F401
    except ImportError:
        return None
    t0 = time.perf_counter()
    libcosim(exp)
    return time.perf_counter() - t0


def stats(xs):
    return statistics.median(xs), min(xs), max(xs)


def memory_probe():
    ensure_built(sorted(set(get_experiment("belt-sigmoid").fmus.values())))   # no build inside the probe

    def probe(*args):
        out = subprocess.run([sys.executable, "-m", "tests.memory_probe", *args], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout
        return json.loads(out.strip().splitlines()[-1])
    return probe("long", "3", "1"), probe("long", "60", "100")


def instantiation(rounds=4, per_round=50):
    """Median ms to make, step once and free the belt loop: (same names, new names)."""
    from tests.memory_probe import master

    times = {"same": [], "new": []}
    count = 0
    for _ in range(rounds):                            # interleaved blocks
        for kind in times:
            for _ in range(per_round):
                count += 1
                suffix = f"_{count}" if kind == "new" else ""
                t0 = time.perf_counter()
                master(suffix, record=[f"BeltDrive{suffix}.y"]).run(1e-4)
                times[kind].append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times["same"]), statistics.median(times["new"])


def plant(exp) -> str:
    """The plant's component: the experiments step the controller, then the plant, then the references."""
    return exp.order[1]


class CHosts:
    """The C hosts of tests/c_host/, compiled once, with their system files for one experiment; they
    run with only ``cosim host-env``'s environment. ``CHosts.make`` gives None without a C compiler."""

    def __init__(self, work: Path, gcc: str, name: str):
        from tests.test_c_host_loop import write_system

        self.work, self.exp = work, get_experiment(name)
        self.paths = ensure_built(sorted(set(self.exp.fmus.values())))
        self.exe = {}
        for source in ("timing_host.c", "pervar_host.c"):
            exe = self.exe[source] = work / Path(source).stem
            subprocess.run([gcc, "-O2", "-o", str(exe), str(ROOT / "tests" / "c_host" / source), "-ldl",
                            "-lpthread"], check=True, capture_output=True)
        self.system = work / "system.txt"
        write_system(replace(self.exp, stop_time=0.01), self.paths, work / "fmus", self.system, [])

    @classmethod
    def make(cls, work: Path, name: str):
        import shutil

        gcc = shutil.which("gcc") or shutil.which("cc")
        return cls(work, gcc, name) if gcc else None

    def calls(self, reps=9, steps=2000):
        """Maps "loop" and "PLANT alone" (inputs held at 0.1) to per-call get, set, doStep and the whole
        loop per step [us], medians of ``reps`` x ``steps`` steps on the main thread (timing_host.c)."""
        import re

        from tests.test_c_host_loop import _bare_env

        out = {}
        for label, extra in (("loop", []), (f"{plant(self.exp)} alone", [plant(self.exp)])):
            done = subprocess.run([str(self.exe["timing_host.c"]), str(self.system), str(reps), str(steps), "main",
                                   *extra], env=_bare_env(), capture_output=True, text=True, check=True)
            m = re.search(r"get +([0-9.]+) +set +([0-9.]+) +doStep +([0-9.]+) us/call +loop +([0-9.]+) us/step",
                          done.stdout)
            out[label] = tuple(float(x) for x in m.groups())
        return out

    def pervar(self, runs=1, steps=30000, comp="BeltDrive", values=None):
        """((median, min, max) seconds, number of variables) for ``steps`` steps of ``comp`` alone
        (inputs held at 0.1), every Real variable read with one fmi2GetReal each after every step
        (pervar_host.c); ``values="io"`` sets COSIM_SHIM_VALUES=io (only Real inputs and outputs served
        by the shim)."""
        from tests.test_c_host_loop import write_system
        from tests.test_c_host_pervar import alone, real_variables, run_pervar

        one = alone(self.exp, comp, self.paths, stop_time=steps * self.exp.step)
        names = real_variables(self.paths[self.exp.fmus[comp]], comp)
        system = self.work / f"pervar_{comp}.txt"
        write_system(one, self.paths, self.work / "fmus", system, names)
        summary, _ = run_pervar(self.exe["pervar_host.c"], system, runs, rows=False,
                                env={"COSIM_SHIM_VALUES": values} if values else None)
        return tuple(float(x) for x in summary.groups()[2:]), len(names)


def c_host_calls(reps=9, steps=2000, name="belt-sigmoid"):
    """:meth:`CHosts.calls` for the experiment; None when no C compiler is installed."""
    with tempfile.TemporaryDirectory(prefix="bench_c_host_") as tmp:
        hosts = CHosts.make(Path(tmp), name)
        return hosts.calls(reps, steps) if hosts else None


def pervar_host(runs=3, steps=30000, comp="BeltDrive", name="belt-sigmoid"):
    """:meth:`CHosts.pervar` for the experiment; None when no C compiler is installed."""
    with tempfile.TemporaryDirectory(prefix="bench_pervar_") as tmp:
        hosts = CHosts.make(Path(tmp), name)
        return hosts.pervar(runs, steps, comp) if hosts else None


def master_calls(exp, paths):
    """Our master's mean cost [us] per fmi2GetReal, fmi2SetReal and fmi2DoStep call (profiled run,
    recording every output), counting the components that make each call."""
    _, r = run_master(exp, paths, profile=True)
    prof, k = r.profile, r.profile["steps"]
    out = []
    for call in ("fmi2GetReal", "fmi2SetReal", "fmi2DoStep"):
        times = [prof[f"{c}.{call}"] for c in exp.order if prof.get(f"{c}.{call}", 0.0) > 0]
        out.append(sum(times) / (k * len(times)) * 1e6 if times else float("nan"))
    return tuple(out)


def run_master_alone(exp, paths, comp, stop_time):
    """Seconds for our master running ``comp`` alone, inputs held at 0.1, recording every output."""
    from tests.test_c_host_pervar import alone

    one = alone(exp, comp, paths, stop_time=stop_time)
    return run_master(one, paths)[0]


def run_simulate_fmu(exp, paths, comp, stop_time=1.0):
    """Seconds for one ``fmpy.simulate_fmu`` call of ``comp`` alone (inputs held at 0.1, the
    experiment's parameters of it), output every step: extraction and instantiation included."""
    from fmpy import simulate_fmu

    from tests.test_c_host_pervar import alone

    one = alone(exp, comp, paths, stop_time=stop_time)
    m = Master({comp: paths[exp.fmus[comp]]}, parameters=one.parameters, step=exp.step)
    start = {v.name: value for _, v, value in m.parameters}
    t0 = time.perf_counter()
    simulate_fmu(str(paths[exp.fmus[comp]]), stop_time=stop_time, step_size=exp.step, output_interval=exp.step,
                 start_values=start, fmi_type="CoSimulation")
    return time.perf_counter() - t0


def run_cli(name, stop_time):
    """Seconds for ``python -m cosim.cli run NAME --out DIR --stop-time T`` as a whole process."""
    with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "cosim.cli", "run", name, "--out", str(Path(tmp) / "out"),
                        "--stop-time", repr(stop_time)], cwd=ROOT, check=True, capture_output=True)
        return time.perf_counter() - t0


_PEAK_WRAPPER = """import atexit, os, runpy, sys
def peak():
    with open('/proc/self/status') as f:
        kib = next(int(line.split()[1]) for line in f if line.startswith('VmHWM:'))
    with open(os.environ['BENCH_PEAK_FILE'], 'w') as f:
        f.write(str(kib))
atexit.register(peak)
sys.argv = ['cosim', *sys.argv[1:]]
if os.environ.get('BENCH_FLOOR'):                       # what any fmpy master imports: the floor of a start
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')  # as cosim sets it
    import fmpy, fmpy.fmi2, numpy
    sys.exit(0)
if os.environ.get('BENCH_POLARS_FIRST'):
    os.environ.setdefault('POLARS_MAX_THREADS', '1')     # as cosim run sets it before importing polars
    import polars
runpy.run_module('cosim.cli', run_name='__main__', alter_sys=True)
"""


def _start_process(args, environ, root=ROOT):
    """(wall seconds, peak RSS [MiB], CPU seconds: user + system, its children's too) of one process
    ``python -m cosim.cli ARGS`` run to its end, of the tree at ``root`` (its ``cosim`` first on the path).

    The peak is the process's own (``VmHWM`` at exit): a child's ``ru_maxrss`` also counts the
    memory of the parent it was forked from."""
    with tempfile.TemporaryDirectory(prefix="bench_peak_") as tmp:
        peak = Path(tmp) / "peak"
        path = os.pathsep.join([str(root), *filter(None, [environ.get("PYTHONPATH")])])
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-c", _PEAK_WRAPPER, *args], cwd=root, capture_output=True,
                              env={**environ, "BENCH_PEAK_FILE": str(peak), "PYTHONPATH": path})
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if done.returncode != 0:
            raise RuntimeError(f"cosim {' '.join(args)} failed: {done.stderr.decode().strip()}")
        cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
        return wall, int(peak.read_text()) / 1024, cpu


def start_up(runs=5, name="belt-sigmoid", stop_time=0.001, before=None):
    """(s): ``cosim run NAME --stop-time 0.001`` as whole processes, interleaved: ``cosim --version``;
    the floor (a process that imports what any master on fmpy imports: fmpy, fmpy.fmi2, numpy);
    the run with an empty FMU cache (every FMU extracted), with the cache warm, and warm with polars
    imported first (what a start cost before: a run of more than 1000 rows still imports it).
    With ``before`` (the folder of another checkout, an older tree, its FMUs built by it), each row
    again for that tree, in turn with this one's ("... (before)" rows).
    Returns ``{row: [(wall [s], peak RSS [MiB], CPU [s]), ...]}``. The children write bytecode as a user's
    Python does (PYTHONDONTWRITEBYTECODE unset)."""
    from cosim.caches import cache_dir

    environ = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    stepper = sorted(cache_dir().glob("stepper-*.so"))           # compiled once: not part of a start
    with tempfile.TemporaryDirectory(prefix="bench_start_") as tmp:
        run = ["run", name, "--stop-time", repr(stop_time), "--out", str(Path(tmp) / "out")]
        warm = {**environ, "XDG_CACHE_HOME": str(Path(tmp) / "warm")}
        rows = {"cosim --version": (["--version"], warm),
                "floor: import fmpy, fmpy.fmi2, numpy": (["--version"], {**warm, "BENCH_FLOOR": "1"}),
                "run, FMU cache cold": (run, None),
                "run, FMU cache warm": (run, warm),
                "run, warm, polars imported too": (run, {**warm, "BENCH_POLARS_FIRST": "1"})}
        trees = {"": ROOT, **({" (before)": Path(before).resolve()} if before is not None else {})}
        for root in trees.values():
            _start_process(run, warm, root)                        # fills the warm cache (and bytecode)
        out: dict[str, list] = {row + tag: [] for row in rows for tag in trees}
        for i in range(runs):
            for row, (args, environ_i) in rows.items():
                for tag, root in trees.items():
                    env_i = environ_i
                    if env_i is None:                              # a new empty FMU cache
                        cold = Path(tmp) / f"cold{i}{tag.strip(' ()')}" / "sliding-mode-neuro-fmi"
                        cold.mkdir(parents=True)
                        for lib in stepper:
                            (cold / lib.name).write_bytes(lib.read_bytes())
                        env_i = {**environ, "XDG_CACHE_HOME": str(cold.parent)}
                    out[row + tag].append(_start_process(args, env_i, root))
    return out


def recording_share(name, runs=7):
    """(r): of an in-process ``cosim run NAME`` over the full stop time (the run recording every step,
    result.csv written while it runs as ``cosim run`` does, then metrics.json written and the files
    moved into place), the share that the recording and the writing take: against the same run
    recording two rows and writing nothing, in pairs (which one goes first alternates). Returns the
    median share of the pairs with its min and max, the median seconds with and without, and the
    median seconds from the run's end to the files in place."""
    from cosim.runs.outputs import write_outputs
    from cosim.runs.runner import run_on

    exp = get_experiment(name)
    paths = ensure_built(sorted(set(exp.fmus.values())))
    n = round(exp.stop_time / exp.step)
    full, bare, after = [], [], []
    with tempfile.TemporaryDirectory(prefix="bench_write_") as tmp:
        write_outputs(run_on(exp, paths, stream_to=Path(tmp) / "warm.csv"), Path(tmp) / "warm")   # imports
        for k in range(runs):
            for which in ((0, 1) if k % 2 == 0 else (1, 0)):
                t0 = time.perf_counter()
                if which == 0:
                    run = run_on(exp, paths, stream_to=Path(tmp) / f"stream{k}.csv")
                    t1 = time.perf_counter()
                    write_outputs(run, Path(tmp) / f"run{k}")
                    t2 = time.perf_counter()
                    full.append(t2 - t0)
                    after.append(t2 - t1)
                else:
                    run_on(exp, paths, record_every=n)
                    bare.append(time.perf_counter() - t0)
    shares = [(f - b) / f for f, b in zip(full, bare)]
    return (statistics.median(shares), min(shares), max(shares), statistics.median(full),
            statistics.median(bare), statistics.median(after))


_OMS_SCRIPT = r"""
import sys, time
from OMSimulator import OMSimulator
oms = OMSimulator()
path, stop, step = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
t0 = time.perf_counter()
model, status = oms.importFile(path)
assert status == 0, status
oms.setResultFile(model, "")
oms.setStopTime(model, stop)
oms.setFixedStepSize(model + ".root", step)
for call in (oms.instantiate, oms.initialize, oms.simulate, oms.terminate, oms.delete):
    assert call(model) == 0, call
print(time.perf_counter() - t0)
"""


def omsimulator_python(python=None):
    """A Python interpreter that imports OMSimulator (``python``, else this one), or None."""
    for exe in ([python] if python else []) + [sys.executable]:
        if subprocess.run([exe, "-c", "import OMSimulator"], capture_output=True).returncode == 0:
            return exe
    return None


def run_omsimulator(python, name, stop_time):
    """Seconds (import, instantiate, simulate, no result file) for OMSimulator's Python API on the
    experiment's SSP archive (``cosim export-ssp``)."""
    exp = get_experiment(name)
    with tempfile.TemporaryDirectory(prefix="bench_oms_") as tmp:
        ssp = Path(tmp) / f"{name}.ssp"
        subprocess.run([sys.executable, "-m", "cosim.cli", "export-ssp", name, str(ssp), "--stop-time",
                        repr(stop_time)], cwd=ROOT, check=True, capture_output=True)
        done = subprocess.run([python, "-c", _OMS_SCRIPT, str(ssp), repr(stop_time), repr(exp.step)], cwd=tmp,
                              check=True, capture_output=True, text=True)
        return float(done.stdout.strip().splitlines()[-1])


SECTIONS = ("chost", "pervar", "fmpy", "cli", "write", "oms", "breakdown", "instantiation", "memory", "startup",
            "tables")
CLI_SHORT = {"belt-sigmoid": 0.3, "piezo-sine": 0.4}     # the short `cosim run` of the end-to-end rows


def _row(label, seconds, steps, floor, h, note=""):
    """One table line: us/step median [min, max], ratio to the floor, real-time factor."""
    if seconds is None:
        return f"  {label:50s} {note or 'not installed':>22s}"
    med, lo, hi = (x / steps * 1e6 for x in (seconds if isinstance(seconds, tuple) else (seconds,) * 3))
    rt = h * 1e6 / med
    return f"  {label:50s} {med:7.2f} [{lo:6.2f}, {hi:6.2f}] {med / floor:7.2f} {rt:9.2f}  {note}".rstrip()


def experiment_table(name, args, oms_python):
    """Every row of one experiment, timed and printed."""
    from tests.test_c_host_pervar import alone

    exp = replace(get_experiment(name), stop_time=args.stop_time)
    full = get_experiment(name).stop_time
    paths = ensure_built(sorted(set(exp.fmus.values())))
    paths3 = ensure_built3(sorted(set(exp.fmus.values())))     # their FMI 3.0 builds, for row (a3)
    n, h, comp = round(exp.stop_time / exp.step), exp.step, plant(exp)
    skip = set(args.skip)
    keys = ("a", "a0", "a3", "a10", "b", "b1", "c", "d", "f1", "i", "p", "p0")
    times = {k: [] for k in keys}
    work = tempfile.TemporaryDirectory(prefix="bench_c_hosts_")
    hosts = CHosts.make(Path(work.name), name) if "chost" not in skip or "pervar" not in skip else None
    c_runs, m_calls, m_alone = [], [], []
    for _ in range(args.repeat):                      # interleaved, so drifts in load hit all alike
        times["a"].append(run_master(exp, paths)[0])
        os.environ["COSIM_SHIM_STEP"] = "pythonfmu"           # read by the status shim at fmi2Instantiate
        try:
            times["a0"].append(run_master(exp, paths)[0])
        finally:
            del os.environ["COSIM_SHIM_STEP"]
        times["a3"].append(run_master(exp, paths3)[0])
        m = Master({c: paths[f] for c, f in exp.fmus.items()}, exp.connections, parameters=exp.parameters,
                   step=exp.step, algorithm=exp.algorithm, order=exp.order, record_every=10)
        t0 = time.perf_counter()
        m.run(exp.stop_time)
        times["a10"].append(time.perf_counter() - t0)
        times["b"].append(run_floor(exp))
        inside = {}
        run_floor(exp, inside)
        times["b1"].append(inside[comp])
        times["c"].append(run_naive(exp, paths))
        d = run_libcosim(exp)
        if d is not None:
            times["d"].append(d)
        times["f1"].append(run_master_alone(exp, paths, comp, exp.stop_time))
        if "fmpy" not in skip:
            times["i"].append(run_simulate_fmu(exp, paths, comp, 1.0))
        if hosts and "chost" not in skip:
            c_runs.append(hosts.calls(args.c_reps))
            m_calls.append(master_calls(exp, paths))
            m_alone.append(master_calls(alone(exp, comp, paths, stop_time=exp.stop_time), paths))
        if hosts and comp == "BeltDrive" and "pervar" not in skip:
            (seconds, _, _), n_vars = hosts.pervar(1)
            times["p"].append(seconds)
            times["p0"].append(hosts.pervar(1, values="io")[0][0])
    work.cleanup()
    med = {k: stats(v) if v else None for k, v in times.items()}
    floor, floor1 = med["b"][0] / n * 1e6, med["b1"][0] / n * 1e6
    chost = calls = calls_alone = None
    if c_runs:                                        # medians over the repetitions, value by value
        chost = {label: tuple(statistics.median(r[label][j] for r in c_runs) for j in range(4))
                 for label in c_runs[0]}
        chost_range = {label: stats([r[label][3] for r in c_runs]) for label in c_runs[0]}
        calls = tuple(statistics.median(r[j] for r in m_calls) for j in range(3))
        calls_alone = tuple(statistics.median(r[j] for r in m_alone) for j in range(3))
    cli = None
    if "cli" not in skip and name in CLI_SHORT:
        runs = {"full": [], "short": []}
        for _ in range(args.cli_repeat):
            runs["full"].append(run_cli(name, full))
            runs["short"].append(run_cli(name, CLI_SHORT[name]))
        cli = {k: statistics.median(v) for k, v in runs.items()}
    share = recording_share(name, 2 * args.cli_repeat + 1) if "write" not in skip else None
    oms = None
    if "oms" not in skip and oms_python:
        oms = [run_omsimulator(oms_python, name, full) for _ in range(args.cli_repeat)]

    print(f"\n{name}: {exp.step * 1e3:g} ms steps, {n} steps a run unless said, medians of {args.repeat} "
          f"[min, max]")
    print(f"  {'':50s} {'us/step':>22s} {'/floor':>7s} {'x real':>9s}")
    print("  the whole loop (floor: (b))")
    print(_row("(a)  our master, recording every step", med["a"], n, floor, h))
    print(_row("(a0) the same, doStep through pythonfmu", med["a0"], n, floor, h, "COSIM_SHIM_STEP=pythonfmu"))
    print(_row("(a3) the same, the FMI 3.0 builds", med["a3"], n, floor, h, "cosim build --fmi 3"))
    print(_row("(a') our master, recording every 10th step", med["a10"], n, floor, h, "--output-interval 1e-3"))
    print(_row("(b)  model code, no FMI", med["b"], n, floor, h))
    print(_row("(c)  fmpy, per-variable lists", med["c"], n, floor, h))
    print(_row("(d)  libcosimpy", med["d"], n, floor, h))
    if chost:
        print(_row("(e)  C host (timing_host.c)", tuple(x * 1e-6 * n for x in chost_range["loop"]), n, floor, h,
                   f"each run: median of {args.c_reps} x 2000 steps"))
    else:
        print(_row("(e)  C host (timing_host.c)", None, n, floor, h, "skipped" if "chost" in skip else "no gcc"))
    if cli:
        d_sim = full - CLI_SHORT[name]
        d_wall = cli["full"] - cli["short"]
        d_steps = round(d_sim / exp.step)
        print(_row(f"(g)  cosim run, {full:g} s minus {CLI_SHORT[name]:g} s", d_wall, d_steps, floor, h,
                   f"whole processes: {cli['full']:.2f} s and {cli['short']:.2f} s, median of {args.cli_repeat}"))
    else:
        print(_row("(g)  cosim run, whole processes", None, n, floor, h, "skipped"))
    if share:
        print(f"  (r)  recording every step and writing the result files: {100 * share[0]:.1f} % "
              f"[{100 * share[1]:.1f}, {100 * share[2]:.1f}] of an in-process run of {full:g} s "
              f"(target <= 10 %): {share[3]:.2f} s, against {share[4]:.2f} s recording two rows and writing "
              f"nothing; after the run's end {share[5]:.3f} s")
    if oms:
        steps_full = round(full / exp.step)
        print(_row(f"(h)  OMSimulator, Python API, {full:g} s", stats(oms), steps_full, floor, h,
                   "SSP from cosim export-ssp, no result file"))
    else:
        print(_row("(h)  OMSimulator", None, n, floor, h, "skipped" if "oms" in skip else "not installed"))
    print(f"  {comp} alone, inputs held at 0.1 (floor: (b'))")
    print(_row(f"(b') model code of {comp}, in the loop's run (b)", med["b1"], n, floor1, h))
    if chost:
        print(_row("(f)  C host (timing_host.c)", tuple(x * 1e-6 * n for x in chost_range[f"{comp} alone"]), n,
                   floor1, h, "also one fmi2SetReal a step"))
    print(_row("(f') our master, recording every output", med["f1"], n, floor1, h))
    if times["i"]:
        print(_row("(i)  fmpy.simulate_fmu, 1 s, output every step", med["i"], round(1.0 / exp.step), floor1, h,
                   "the whole call"))
    if times["p"]:
        s_med, s_lo, s_hi = med["p"]
        print(_row(f"(p)  C host, {n_vars} fmi2GetReal (one per Real) a step", med["p"], 30000, floor1, h,
                   f"30,000 steps: {s_med:.3f} s [{s_lo:.3f}, {s_hi:.3f}] (target <= 1.0 s)"))
    if times["p0"]:
        s_med, s_lo, s_hi = med["p0"]
        print(_row("(p0) the same, parameters read through Python", med["p0"], 30000, floor1, h,
                   f"30,000 steps: {s_med:.3f} s [{s_lo:.3f}, {s_hi:.3f}] (COSIM_SHIM_VALUES=io)"))
    if chost:
        mg, ms, md = calls
        cg, cs, cd, cl = chost["loop"]
        a_step = med["a"][0] / n * 1e6
        print(f"  C host / our master (target <= 1.5), us per call: get {cg:.2f} / {mg:.2f} = {cg / mg:.2f}, "
              f"set {cs:.2f} / {ms:.2f} = {cs / ms:.2f}, doStep {cd:.2f} / {md:.2f} = {cd / md:.2f}")
        one = chost[f"{comp} alone"]
        f1 = med["f1"][0] / n * 1e6
        ag, _, ad = calls_alone
        print(f"    {comp} alone, us per call: get {one[0]:.2f} / {ag:.2f} = {one[0] / ag:.2f}, set {one[1]:.2f} / -, "
              f"doStep {one[2]:.2f} / {ad:.2f} = {one[2] / ad:.2f} (our master reads every output, "
              f"the C host one)")
        print(f"    us per step: loop {cl:.2f} / {a_step:.2f} = {cl / a_step:.2f}; {comp} alone {one[3]:.2f} / "
              f"{f1:.2f} = {one[3] / f1:.2f}")
        print(f"    the C host's loop: {h * 1e6 / cl:.2f}x real time (target >= 3, <= 33 us a step)")
    if "breakdown" not in skip:
        breakdown(exp, paths)


def breakdown(exp, paths):
    """Where (a)'s time goes: FMI calls per component, the model code inside them, the rest."""
    _, r = run_master(exp, paths, profile=True)
    inside = {}
    run_floor(exp, inside)
    prof = r.profile
    k = prof["steps"]
    fmi = sum(v for key, v in prof.items() if "." in key)
    print("  breakdown of (a), profiled run (the Python loop; timing adds its own cost), us/step:")
    for comp in exp.order:
        calls = {c: prof[f"{comp}.{c}"] / k * 1e6 for c in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")}
        model = inside[comp] / k * 1e6
        print(f"    {comp:14s} set {calls['fmi2SetReal']:5.2f}  doStep {calls['fmi2DoStep']:6.2f} "
              f"(model code {model:5.2f}, FMI {calls['fmi2DoStep'] - model:5.2f})  get {calls['fmi2GetReal']:5.2f}")
    loop = prof["loop"] / k * 1e6
    overhead = loop - fmi / k * 1e6 - prof["recording"] / k * 1e6
    print(f"    FMI calls {fmi / k * 1e6:.2f}, recording {prof['recording'] / k * 1e6:.2f}, "
          f"master overhead {overhead:.2f} ({100 * overhead / loop:.1f} % of the loop {loop:.2f})")


def main(argv=None):
    os.environ.setdefault("POLARS_MAX_THREADS", "1")           # as `cosim run` has it, for (r)
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("experiments", nargs="*", default=["belt-sigmoid", "piezo-sine"])
    ap.add_argument("--repeat", type=int, default=None,
                    help="repetitions of the in-process rows (default 5; 2 with --quick)")
    ap.add_argument("--stop-time", type=float, default=1.0, help="simulated seconds per in-process run (default 1)")
    ap.add_argument("--cli-repeat", type=int, default=None,
                    help="repetitions of each whole process (default 3; 1 with --quick)")
    ap.add_argument("--c-reps", type=int, default=None,
                    help="repetitions of 2000 steps in each C-host run, one run a repetition (default 5; 3 with "
                         "--quick)")
    ap.add_argument("--skip", action="append", default=[], choices=SECTIONS, help="leave a part out (repeatable)")
    ap.add_argument("--before", metavar="DIR", default=None,
                    help="start-up (s): also the checkout of an older tree in DIR, interleaved with this one "
                         "(e.g. git clone -q -b main . /tmp/before)")
    ap.add_argument("--quick", action="store_true",
                    help="2 repetitions, 1 of each process, 3 C-host reps (unless given); no breakdown, "
                         "instantiation or memory")
    ap.add_argument("--no-memory", action="store_true", help="skip the 60 s memory probe (as --skip memory)")
    ap.add_argument("--omsimulator", metavar="PYTHON", default=None,
                    help="a Python interpreter with the OMSimulator package (default: this one, if it has it)")
    args = ap.parse_args(argv)
    for option, full, quick in (("repeat", 5, 2), ("cli_repeat", 3, 1), ("c_reps", 5, 3)):
        if getattr(args, option) is None:                   # --quick sets what is not given
            setattr(args, option, quick if args.quick else full)
    if args.quick:
        args.skip += ["breakdown", "instantiation", "memory"]
    if args.no_memory:
        args.skip.append("memory")
    oms_python = omsimulator_python(args.omsimulator) if "oms" not in args.skip else None
    t_start = time.perf_counter()
    for name in args.experiments if "tables" not in args.skip else ():   # --skip tables: no experiment table
        if name not in EXPERIMENTS:
            print(f"{name}: not an experiment here (known: {', '.join(EXPERIMENTS)}), skipped")
            continue
        experiment_table(name, args, oms_python)
    if "instantiation" not in args.skip:
        same, new = instantiation()
        print(f"\ninstantiation: belt loop (3 FMUs) made, initialised, stepped once and freed, median of 200: "
              f"{same:.2f} ms with the same names (instances reused), {new:.2f} ms with new names")
    if "startup" not in args.skip:
        print(f"\nstart-up (s): `cosim run belt-sigmoid --stop-time 0.001` as a process, "
              f"{max(args.cli_repeat, 3)} interleaved rounds: wall time median [min, max], its ratio to the "
              "tree's `cosim --version`, its excess over the floor (a process importing fmpy, fmpy.fmi2 and "
              "numpy; the median of all its rounds, the same Python for both trees), CPU time (user + system) and peak RSS, medians")
        rows = start_up(runs=max(args.cli_repeat, 3), before=args.before)
        for row, xs in rows.items():
            tag = " (before)" if row.endswith(" (before)") else ""
            version = statistics.median(x[0] for x in rows["cosim --version" + tag])
            floor = statistics.median(x[0] for r, xs_r in rows.items() if r.startswith("floor:") for x in xs_r)
            walls, rss, cpu = [x[0] for x in xs], [x[1] for x in xs], [x[2] for x in xs]
            print(f"  {row:<41} {statistics.median(walls):6.3f} s [{min(walls):.3f}, {max(walls):.3f}]  "
                  f"{statistics.median(walls) / version:4.1f}x its cosim --version   "
                  f"{statistics.median(walls) - floor:+.3f} s over the floor   CPU {statistics.median(cpu):.3f} s   "
                  f"{statistics.median(rss):5.1f} MiB [{min(rss):.1f}, {max(rss):.1f}]")
    if "memory" not in args.skip:
        short, long = memory_probe()
        print(f"\nmemory: 3 s belt run recorded every step: peak RSS {short['peak_rss_mib']:.1f} MiB; "
              f"60 s run (600,000 steps) recorded every 100th: {long['peak_rss_mib']:.1f} MiB")
    print(f"\nbench: {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main()
