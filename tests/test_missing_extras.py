"""A command whose optional dependency is not installed names the extra that installs it."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.cli.errors import EXTRAS

try:
    import tomllib
except ModuleNotFoundError:                      # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_every_optional_module_is_in_the_extra_the_message_names():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for module, extra in EXTRAS.items():
        names = [re.split(r"[<>=!~ \[;]", req, maxsplit=1)[0].lower().replace("-", "_") for req in extras[extra]]
        assert module in names, (module, extra, names)


@pytest.mark.parametrize("module, args, extra", [
    ("distributed", ["sweep", "belt-sigmoid", "--grid", "BeltDrive.m_load=1,2", "--stop-time", "0.01"], "sweep"),
    ("optuna", ["tune", "belt-sigmoid", "--objective", "e_rms", "--budget", "2", "--stop-time", "0.6"], "tune"),
])
def test_a_command_without_its_extra_says_which_to_install(fmus, tmp_path, monkeypatch, capsys, module, args, extra):
    monkeypatch.setitem(sys.modules, module, None)          # as if it were not installed
    for name in [m for m in sys.modules if m.startswith(module + ".")]:
        monkeypatch.setitem(sys.modules, name, None)
    code = main([*args, "--out", str(tmp_path / "out"), "--fmus", str(next(iter(fmus.values())).parent)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0] == (f"cosim: error: {args[0]} needs {module}, which is not installed: install the project's "
                      f"{extra!r} extra (pip install \"sliding-mode-neuro-fmi[{extra}]\")"), err[0]
