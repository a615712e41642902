"""Mutation testing on demand (not in CI: it is slow): does the suite fail when the answer is wrong?

    python scripts/mutation.py [TARGET ...] [--fast] [--timeout S] [--keep DIR] [--sample N [--seed S]]
                               [--exclude-operators REGEX] [--recheck]

TARGET is one of the names below (default: all). For each, cosmic-ray (the ``mutation`` extra:
``pip install -e ".[mutation]"``) makes every mutant of the module (an operator swapped, a constant
changed, a condition negated …) one at a time and runs the tests that cover it; a mutant those tests
let pass is then run against the whole suite (``--no-full-recheck`` skips that), and only a mutant the
whole suite does not catch is reported as surviving. Everything happens in a copy of the tracked files in a temporary folder
(cosmic-ray edits the files in place), so the checkout and its FMUs are never touched. The FMUs of
the copy are rebuilt by the tests' fixture whenever a mutant changes FMU code (its content stamp
changes). Prints cosmic-ray's report per target: the score and every surviving mutant.

``--fast`` runs only each target's unit tests (:data:`FAST_TESTS`: no closed loop, no FMU rebuilt per
mutant; minutes instead of hours), e.g. ``python scripts/mutation.py belt --fast --timeout 60``. A
module makes one to three thousand mutants at about 3 s each: ``--sample N`` runs a seeded uniform
sample, ``--exclude-operators`` leaves out operators by name, and ``--recheck`` (with ``--keep DIR``)
runs only the survivors of an earlier session again, after the tests were strengthened.
"""

from __future__ import annotations

import argparse
import random
import re
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: target -> (module file, the tests that must catch its mutants)
TARGETS = {
    "metrics": ("cosim/analysis/metrics.py", ["tests/test_metrics.py"]),
    "law": ("controller_fmu/smc.py", ["tests/test_smc.py", "tests/test_controller_fmu.py"]),
    "belt": ("plant_models/belt_drive.py", ["tests/test_belt_drive.py", "tests/test_belt_closed_loop.py"]),
    "piezo": ("plant_models/piezo_pair.py", ["tests/test_piezo_pair.py", "tests/test_piezo_closed_loop.py"]),
    "master": ("cosim/master/loop.py", ["tests/test_master.py"]),
}

#: target -> its fast unit tests (``--fast``): no closed-loop test, so no FMU is rebuilt per mutant
FAST_TESTS = {
    "metrics": ["tests/test_metrics.py"],
    "law": ["tests/test_smc.py"],
    "belt": ["tests/test_belt_drive.py"],
    "piezo": ["tests/test_piezo_pair.py"],
    "master": ["tests/test_master.py"],
}


def _copy_tree(dest: Path) -> None:
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in filter(None, listed.decode().split("\0")):
        if (ROOT / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, dest / name)


def _config(module: str, tests: list[str], timeout: float) -> str:
    command = " ".join([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests])
    return (f'[cosmic-ray]\nmodule-path = "{module}"\ntimeout = {timeout}\nexcluded-modules = []\n'
            f'test-command = "{command}"\n\n[cosmic-ray.distributor]\nname = "local"\n')


def _select(session: Path, sample: int | None, seed: int, exclude: str | None) -> tuple[int, int]:
    """Drop from a fresh session the mutants whose operator matches ``exclude`` (a regex), then keep a
    seeded uniform sample of ``sample`` of the rest. Dropped mutants are deleted, not marked skipped, so
    the survival rate is that of the mutants run. Returns (mutants made, mutants kept)."""
    with sqlite3.connect(session) as db:
        # job ids are random: order by what the mutant is, so the same seed picks the same mutants
        rows = db.execute("SELECT job_id, operator_name FROM mutation_specs ORDER BY operator_name, "
                          "occurrence, start_pos_row, start_pos_col").fetchall()
        keep = [job for job, op in rows if not (exclude and re.search(exclude, op))]
        if sample is not None and sample < len(keep):
            keep = random.Random(seed).sample(keep, sample)
        drop = sorted(set(job for job, _ in rows) - set(keep))
        for table in ("mutation_specs", "work_items"):
            db.executemany(f"DELETE FROM {table} WHERE job_id = ?", [(job,) for job in drop])
    return len(rows), len(keep)


def _forget_survivors(session: Path) -> int:
    """Remove the results of the surviving mutants of a kept session, so that exec runs them again."""
    with sqlite3.connect(session) as db:
        return db.execute("DELETE FROM work_results WHERE test_outcome = 'SURVIVED'").rowcount


def run(target: str, work: Path, timeout: float, fast: bool = False, sample: int | None = None, seed: int = 0,
        exclude: str | None = None, recheck: bool = False, full_recheck: bool = True) -> int:
    module, tests = TARGETS[target]
    if fast:
        tests = FAST_TESTS[target]
    config, session = work / f"mutation-{target}.toml", work / f"mutation-{target}.sqlite"
    config.write_text(_config(module, tests, timeout))
    cr = [sys.executable, "-m", "cosmic_ray.cli"]
    steps = [["baseline", str(config)]]
    if recheck and session.is_file():
        print(f"{target}: running the {_forget_survivors(session)} survivors of {session} again")
    else:
        session.unlink(missing_ok=True)
        steps.append(["init", str(config), str(session)])
    steps.append(["exec", str(config), str(session)])
    for step in steps:
        done = subprocess.run(cr + step, cwd=work)
        if done.returncode != 0:
            print(f"{target}: cosmic-ray {step[0]} failed (exit {done.returncode})", file=sys.stderr)
            return done.returncode
        if step[0] == "init" and (sample is not None or exclude):
            made, kept = _select(session, sample, seed, exclude)
            print(f"{target}: {made} mutants, running {kept} (sample {sample}, seed {seed}, exclude {exclude!r})")
    if full_recheck and not fast:
        # a survivor of the target's tests may be killed by another file of the suite (the CLI's tests
        # judge the metrics too): only a mutant the whole suite lets pass is reported as surviving
        survivors = _forget_survivors(session)
        if survivors:
            print(f"{target}: running the whole suite on its {survivors} survivors")
            config.write_text(_config(module, ["tests"], timeout))
            done = subprocess.run(cr + ["exec", str(config), str(session)], cwd=work)
            if done.returncode != 0:
                print(f"{target}: cosmic-ray exec failed (exit {done.returncode})", file=sys.stderr)
                return done.returncode
        tests = tests + ["(survivors: the whole suite)"]
    report = subprocess.run([sys.executable, "-m", "cosmic_ray.tools.survival_rate", str(session)], cwd=work,
                            capture_output=True, text=True)
    print(f"== {target} ({module}; {', '.join(tests)}): survival rate {report.stdout.strip()} %")
    subprocess.run([sys.executable, "-m", "cosmic_ray.tools.report", "--show-pending", str(session)], cwd=work)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("targets", nargs="*", choices=[[], *TARGETS], default=[], metavar="TARGET",
                        help=f"one of {', '.join(TARGETS)} (default: all)")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds per mutant's test run (300)")
    parser.add_argument("--keep", type=Path, default=None, help="work in this folder and keep it")
    parser.add_argument("--sample", type=int, default=None, metavar="N",
                        help="run a seeded uniform sample of N mutants per target (default: all)")
    parser.add_argument("--seed", type=int, default=0, help="seed of --sample (0)")
    parser.add_argument("--exclude-operators", default=None, metavar="REGEX",
                        help="leave out the mutants whose cosmic-ray operator name matches REGEX, e.g. "
                             "'_(BitAnd|BitOr|BitXor|LShift|RShift)$' (TypeErrors on floats)")
    parser.add_argument("--recheck", action="store_true",
                        help="with --keep DIR of an earlier run: run only its surviving mutants again")
    parser.add_argument("--no-full-recheck", action="store_true",
                        help="report the survivors of the target's tests without running the whole suite on them")
    parser.add_argument("--fast", action="store_true",
                        help="only each target's unit tests (FAST_TESTS), not the slow closed-loop tests")
    args = parser.parse_args(argv)
    try:
        import cosmic_ray  # noqa: F401
    except ImportError:
        print("cosmic-ray is not installed: pip install -e '.[mutation]'", file=sys.stderr)
        return 2
    work = args.keep or Path(tempfile.mkdtemp(prefix="cosim_mutation_"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        _copy_tree(work)
        subprocess.run([sys.executable, "-m", "cosim.cli", "build"], cwd=work, check=True, capture_output=True)
        return max([run(t, work, args.timeout, args.fast, args.sample, args.seed, args.exclude_operators,
                        args.recheck, not args.no_full_recheck) for t in (args.targets or list(TARGETS))] or [0])
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
