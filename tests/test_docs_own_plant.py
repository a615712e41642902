"""docs/tutorials/your-own-plant.md, run as its reader runs it: every ```sh block of the page, in order, in an
empty folder outside the checkout, with the project installed non-editable in a venv of its own
(with its sweep and tune extras and pytest, as the page's install line has them), that venv's bin first on PATH.

The page's files are its fenced blocks whose first line is ``# file: NAME``: each is written to
NAME in that folder when the walk through the page reaches it. Blocks fenced as ``text`` (and any
other language) are shown only; a block fenced as bash, console or shell is refused, so that a
command meant to run cannot be left out of the walk by its fence. A block added to the page (a
``cosim tune`` step) runs with the others, in its place.

Besides every block exiting 0, the page's promises are checked on what the blocks made: the built
FMU validates in fmpy with no problem, ``cosim identify`` finds the plant's Kf/m, the closed loop
tracks within the e_rms the page states, and the same loop in the venv with only fmpy (none of the
project there) gives our master's e_rms.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest

from cosim.fmus.sources import ROOT
from tests.clean_venvs import clean_env, extra_requirements, installed_project

PAGE = ROOT / "docs" / "tutorials" / "your-own-plant.md"
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.M | re.S)
FILE_LINE = re.compile(r"#\s*file:\s*(\S+)\s*$")
RUN, SHOWN = "sh", "text"
REFUSED = {"bash", "console", "shell", "zsh", "shell-session"}

KF, M = 5.0, 0.25                  # the page's VoiceCoil defaults: N/A, kg
GB_TRUE = KF / M                   # m/(A s^2)
#: cosim identify on the page's plant, against Kf/m: the cubic fit leaves the flexures' stiffness
#: (a t^4 term, k/m = 100 1/s^2 over 50 ms) and part of the damping in the acceleration; measured +0.5 %
GB_TOLERANCE = 0.02
#: the steps the page promises, each in an sh block
PROMISED = ("cosim build-fmu plant.py:", "fmpy validate", "cosim info", "cosim identify", "python gains.py",
            "cosim run voice-coil.toml --plot", "cosim tune", "cosim sweep", "pytest", "fmpy-only/bin/python loop_alone.py")
#: the e_rms bound the page states for its 0.5 s run, as it states it
E_RMS_BOUND, E_RMS_TEXT = 3e-6, "e_rms under 3 µm"


def page_blocks(text: str) -> list[tuple[str, str, int]]:
    """The page's fenced blocks as (language, body, line of the fence), in page order."""
    return [(m.group(1).strip().split(" ")[0], m.group(2), text.count("\n", 0, m.start()) + 1)
            for m in FENCE.finditer(text)]


def steps(text: str) -> list[tuple[str, str, str, int]]:
    """What the walk does: ("file", NAME, body, line) or ("run", "", body, line), in page order."""
    out = []
    for lang, body, line in page_blocks(text):
        if lang in REFUSED:
            raise ValueError(f"{PAGE.name}, line {line}: a block fenced as {lang!r}; fence commands "
                             f"as {RUN!r} (run by this test) or {SHOWN!r} (shown only)")
        first = body.split("\n", 1)[0]
        named = FILE_LINE.fullmatch(first.strip())
        if named:
            out.append(("file", named.group(1), body, line))
        elif lang == RUN:
            out.append(("run", "", body, line))
    return out


def test_the_extractor_writes_files_runs_sh_blocks_and_refuses_other_shell_fences():
    text = ("intro\n```sh\necho one\n```\n\n```python\n# file: a.py\nprint(1)\n```\n"
            "```text\n$ shown only\n```\n```toml\nx = 1\n```\n")
    assert steps(text) == [("run", "", "echo one\n", 2), ("file", "a.py", "# file: a.py\nprint(1)\n", 6)]
    with pytest.raises(ValueError, match=r"line 1: a block fenced as 'console'"):
        steps("```console\n$ cosim run x.toml\n```\n")


@pytest.fixture(scope="module")
def python(tmp_path_factory):
    """A venv with the project installed from a copy (not editable), its sweep (Dask) and tune (Optuna) extras and pytest."""
    return installed_project(ROOT, tmp_path_factory.mktemp("source"), "installed-deps-sweep-tune-pytest",
                             ["pytest>=7", *extra_requirements("sweep"), *extra_requirements("tune")])


def test_every_command_of_the_page_runs_in_an_empty_folder_outside_the_checkout(python, tmp_path):
    work = tmp_path / "voice-coil"
    work.mkdir()
    assert ROOT not in work.resolve().parents
    env = clean_env(PATH=os.pathsep.join([str(python.parent), clean_env()["PATH"]]), MPLBACKEND="Agg",
                    TMPDIR=str(tmp_path))
    text = PAGE.read_text()
    walk = steps(text)
    commands = "".join(body for kind, _, body, _ in walk if kind == "run")
    missing = [c for c in PROMISED if c not in commands]
    assert not missing, f"the page runs none of {missing} in an sh block"
    outputs = {}
    for kind, name, body, line in walk:
        if kind == "file":
            (work / name).parent.mkdir(parents=True, exist_ok=True)
            (work / name).write_text(body)
            continue
        done = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", body], cwd=work, env=env,
                              capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, (f"{PAGE.name}, the block at line {line} exited {done.returncode}:\n{body}\n"
                                      f"{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
        outputs[line] = (body, done.stdout)

    def output_of(command: str) -> str:
        found = [out for body, out in outputs.values() if command in body]
        assert found, f"no block of the page runs {command!r}"
        return found[0]

    # the plant's FMU validates in fmpy with no problem
    validated = output_of("fmpy validate")
    assert "problem" in validated.lower() and "no problems found" in validated.lower(), validated
    # identify finds Kf/m to the accuracy of its cubic fit
    gb = float(re.search(r"GB = ([0-9.eE+-]+)", output_of("cosim identify")).group(1))
    assert abs(gb - GB_TRUE) <= GB_TOLERANCE * GB_TRUE, gb
    # the closed loop run from the experiment file tracks within the bound the page states
    metrics = json.loads((work / "results" / "voice-coil" / "metrics.json").read_text())["metrics"]
    assert metrics["e_rms"] < E_RMS_BOUND and E_RMS_TEXT in text, metrics
    # the search beat the file's own gains within its limit, and best.toml runs as it is
    tuned = json.loads((work / "results" / "voice-coil-tuned" / "metrics.json").read_text())["metrics"]
    assert tuned["e_rms"] < metrics["e_rms"] and tuned["u_tv"] <= 80, (tuned, metrics)
    # the sweep kept its runs' folders and drew its figure
    swept = work / "results" / "sweep-voice-coil"
    assert (swept / "sweep-VoiceCoil.m.png").is_file() and (swept / "runs" / "0001" / "result.csv").is_file()
    # the sweep's workers wrote their copy of the plant's FMU in their own folder, not beside plant.py
    assert not [p.name for p in work.iterdir() if p.name.endswith(".fmu")], sorted(p.name for p in work.iterdir())
    # the closed loop ran where only fmpy is installed, with nothing of the project there, as in our master
    alone_rms = float(re.search(r"e_rms = ([0-9.eE+-]+) m", output_of("loop_alone.py")).group(1))
    assert abs(alone_rms - metrics["e_rms"]) <= 1e-3 * metrics["e_rms"], (alone_rms, metrics["e_rms"])
    alone = work / "fmpy-only" / "bin" / "python"
    bare = subprocess.run([str(alone), "-c", "import cosim"], cwd=work, env=env, capture_output=True, text=True)
    assert bare.returncode != 0 and "No module named 'cosim'" in bare.stderr, bare.stderr
