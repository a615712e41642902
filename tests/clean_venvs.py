"""Virtual environments without the project, for testing the FMUs where users run them.

Each is made once per set of requirements and Python, and kept between test runs in
``$SMNFMI_TEST_VENVS`` (default ``~/.cache/sliding-mode-neuro-fmi/test-venvs``); a half-made
one (an interrupted install) is made again. The packages come from the package index.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

CACHE = Path(os.environ.get("SMNFMI_TEST_VENVS",
                            Path.home() / ".cache" / "sliding-mode-neuro-fmi" / "test-venvs"))


def clean_env(**extra: str) -> dict[str, str]:
    """An environment with nothing of the project's venv: PATH (without its bin), HOME, LANG."""
    venv_bin = str(Path(sys.prefix) / "bin")
    path = os.pathsep.join(p for p in os.environ.get("PATH", "/usr/bin:/bin").split(os.pathsep) if p != venv_bin)
    env = {"PATH": path, "HOME": os.environ.get("HOME", "/tmp"), "LANG": "C.UTF-8"}
    env.update(extra)
    return env


def venv(name: str, requirements: list[str]) -> Path:
    """The python of a venv that has exactly ``requirements`` (and their dependencies) installed."""
    key = hashlib.sha256("\n".join([sys.version, sys.base_prefix, *requirements]).encode()).hexdigest()[:12]
    folder = CACHE / f"{name}-{key}"
    python = folder / "bin" / "python"
    done = folder / ".complete"
    if done.exists():
        return python
    CACHE.mkdir(parents=True, exist_ok=True)
    with open(CACHE / f"{name}-{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)
            subprocess.run([sys.executable, "-m", "venv", str(folder)], check=True, env=clean_env())
            if requirements:
                proc = subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                                       *requirements], capture_output=True, text=True, env=clean_env())
                if proc.returncode != 0:
                    raise RuntimeError(f"pip install {' '.join(requirements)} failed: {proc.stderr[-2000:]}")
            done.write_text("\n".join(requirements) + "\n")
    return python


def run(python: Path, args: list[str], *, cwd: Path | str, timeout: float = 300, **env: str):
    """Run ``python args`` in the clean environment; returns the CompletedProcess."""
    return subprocess.run([str(python), *args], cwd=str(cwd), env=clean_env(**env), capture_output=True,
                          text=True, timeout=timeout)


def source_copy(root: Path, dest: Path) -> Path:
    """The files of the checkout ``root`` as git tracks them (what a user's `pip install <sdist or url>` gets)."""
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=root, capture_output=True, check=True).stdout
    for name in filter(None, listed.decode().split("\0")):
        src = root / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


def extra_requirements(extra: str) -> list[str]:
    """The requirements of the project's optional dependencies ``extra`` (e.g. "sweep"), as pinned in pyproject.toml."""
    from importlib.metadata import requires
    import cosim
    marker = f'extra == "{extra}"'
    found = [r.split(";")[0].strip() for r in (requires(cosim.DISTRIBUTION) or ()) if marker in r]
    if not found:
        raise ValueError(f"the project has no optional dependencies {extra!r}")
    return found


def installed_project(root: Path, scratch: Path, name: str, extra: list[str] = ()) -> Path:
    """The python of a venv with the project's dependencies (and ``extra``; cached) and the project
    installed from a copy of ``root``, not editable; the copy is removed afterwards."""
    from importlib.metadata import requires
    import cosim
    deps = [r for r in (requires(cosim.DISTRIBUTION) or ()) if "extra" not in r] + ["setuptools>=64", "wheel",
                                                                                     *extra]
    python = venv(name, deps)
    source = source_copy(root, scratch)
    proc = run(python, ["-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                        "--force-reinstall", "--disable-pip-version-check", str(source)], cwd=source, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"installing the project failed: {proc.stderr[-3000:]}")
    shutil.rmtree(source)                      # nothing of the sources is left to import from
    return python
