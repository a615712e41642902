"""Speed of the co-simulation, measured side by side in one run.

    python benchmarks/bench.py [--repeat 5] [--stop-time 1.0] [EXPERIMENT ...]

For each experiment (default belt-sigmoid and piezo-sine) it times, per macro step:

(a) our master over the built FMUs, recording every step as ``cosim run`` does;
(b) the same FMU classes called directly in one Python loop, no FMI: the floor
    for this model code (their ``do_step`` and attributes, nothing recorded);
(c) the loop a user writes first: fmpy's FMU2Slave with list-based getReal/setReal
    per variable, recording every output into a list;
(d) libcosimpy (libcosim, C++) over the same FMUs and connections, if installed.

It prints medians with min and max over the repetitions, ratios to (b), the
real-time factor, and a breakdown of (a): FMI calls per component, the time the
model code takes inside each FMU (from (b)), recording and the master's own
overhead. Then the time to make, initialise, step once and free the belt loop's
three FMUs, with the same instance names every time (the status shim hands back
parked instances) and with new names (real fmi2Instantiate calls), and the peak
memory of a 60 s belt run with decimated recording against a 3 s run recorded
every step (fresh processes).
"""

from __future__ import annotations

import argparse
import importlib
import json
import statistics
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cosim.build import FMU_SOURCES, ensure_built  # noqa: E402
from cosim.experiments import EXPERIMENTS, get_experiment  # noqa: E402
from cosim.master import Master, _convert  # noqa: E402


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
        from cosim.hosts import run_libcosim as libcosim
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


def c_host_calls(reps=9, steps=2000):
    """Per-call cost [us] of get, set and doStep from a C host (tests/c_host/timing_host.c) with only
    ``cosim host-env``'s environment: the belt loop on the main thread, and BeltDrive alone.
    None when no C compiler is installed."""
    import re
    import shutil
    import tempfile

    from tests.test_c_host_loop import _bare_env, write_system

    gcc = shutil.which("gcc") or shutil.which("cc")
    if not gcc:
        return None
    exp = get_experiment("belt-sigmoid")
    paths = ensure_built(sorted(set(exp.fmus.values())))
    with tempfile.TemporaryDirectory(prefix="bench_c_host_") as tmp:
        work = Path(tmp)
        exe = work / "timing_host"
        subprocess.run([gcc, "-O2", "-o", str(exe), str(ROOT / "tests" / "c_host" / "timing_host.c"), "-ldl",
                        "-lpthread"], check=True, capture_output=True)
        system = work / "belt.txt"
        write_system(replace(exp, stop_time=0.01), paths, work / "fmus", system, ["BeltDrive.y_true"])
        out = {}
        for label, extra in (("belt loop", []), ("BeltDrive alone", ["BeltDrive"])):
            done = subprocess.run([str(exe), str(system), str(reps), str(steps), "main", *extra], env=_bare_env(),
                                  capture_output=True, text=True, check=True)
            m = re.search(r"get +([0-9.]+) +set +([0-9.]+) +doStep +([0-9.]+)", done.stdout)
            out[label] = tuple(float(x) for x in m.groups())
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("experiments", nargs="*", default=["belt-sigmoid", "piezo-sine"])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--stop-time", type=float, default=1.0, help="simulated seconds per run (default 1)")
    ap.add_argument("--no-memory", action="store_true", help="skip the 60 s memory probe")
    args = ap.parse_args(argv)
    for name in args.experiments:
        if name not in EXPERIMENTS:
            print(f"{name}: not an experiment here (known: {', '.join(EXPERIMENTS)}), skipped")
            continue
        exp = replace(get_experiment(name), stop_time=args.stop_time)
        paths = ensure_built(sorted(set(exp.fmus.values())))
        n = round(exp.stop_time / exp.step)
        times = {"a": [], "b": [], "c": [], "d": []}
        for _ in range(args.repeat):                  # interleaved, so drifts in load hit all alike
            times["a"].append(run_master(exp, paths)[0])
            times["b"].append(run_floor(exp))
            times["c"].append(run_naive(exp, paths))
            d = run_libcosim(exp)
            if d is not None:
                times["d"].append(d)
        labels = {"a": "(a) our master, recording", "b": "(b) model code, no FMI", "c": "(c) fmpy, per-variable lists",
                  "d": "(d) libcosimpy"}
        floor = statistics.median(times["b"])
        print(f"\n{name}: {n} steps of {exp.step * 1e3:g} ms, {args.repeat} repetitions, "
              f"median [min, max] per step")
        print(f"  {'':32s} {'us/step':>22s} {'÷(b)':>6s} {'real-time factor':>17s}")
        for key, label in labels.items():
            if not times[key]:
                print(f"  {label:32s} {'not installed':>22s}")
                continue
            med, lo, hi = (x / n * 1e6 for x in stats(times[key]))
            print(f"  {label:32s} {med:7.1f} [{lo:6.1f}, {hi:6.1f}] {med / (floor / n * 1e6):6.2f} "
                  f"{exp.stop_time / (med * n * 1e-6):17.2f}")
        a = statistics.median(times["a"])
        print(f"  (a) vs (c): {statistics.median(times['c']) / a:.2f}x faster", end="")
        if times["d"]:
            print(f"; (a) vs (d): {statistics.median(times['d']) / a:.2f}x faster")
        else:
            print()
        _, r = run_master(exp, paths, profile=True)
        inside = {}
        run_floor(exp, inside)
        prof = r.profile
        k = prof["steps"]
        fmi = sum(v for key, v in prof.items() if "." in key)
        print("  breakdown of (a), profiled run (timing adds its own cost), us/step:")
        for comp in exp.order:
            calls = {c: prof[f"{comp}.{c}"] / k * 1e6 for c in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")}
            model = inside[comp] / k * 1e6
            print(f"    {comp:14s} set {calls['fmi2SetReal']:5.2f}  doStep {calls['fmi2DoStep']:6.2f} "
                  f"(model code {model:5.2f}, FMI {calls['fmi2DoStep'] - model:5.2f})  get {calls['fmi2GetReal']:5.2f}")
        loop = prof["loop"] / k * 1e6
        overhead = loop - fmi / k * 1e6 - prof["recording"] / k * 1e6
        print(f"    FMI calls {fmi / k * 1e6:.2f}, recording {prof['recording'] / k * 1e6:.2f}, "
              f"master overhead {overhead:.2f} ({100 * overhead / loop:.1f} % of the loop {loop:.2f})")
    same, new = instantiation()
    print(f"\ninstantiation: belt loop (3 FMUs) made, initialised, stepped once and freed, median of 200: "
          f"{same:.2f} ms with the same names (instances reused), {new:.2f} ms with new names")
    calls = c_host_calls()
    if calls is None:
        print("\nC host: no C compiler (gcc) on PATH, skipped")
    else:
        print("\nC host (tests/c_host/timing_host.c, only `cosim host-env`'s environment), median of 9 x 2000 "
              "steps, us per call:")
        for label, (get, set_, step) in calls.items():
            print(f"  {label:16s} get {get:5.2f}  set {set_:5.2f}  doStep {step:6.2f}")
    if not args.no_memory:
        short, long = memory_probe()
        print(f"\nmemory: 3 s belt run recorded every step: peak RSS {short['peak_rss_mib']:.1f} MiB; "
              f"60 s run (600,000 steps) recorded every 100th: {long['peak_rss_mib']:.1f} MiB")


if __name__ == "__main__":
    main()
