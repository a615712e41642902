"""What produced a result: software, FMUs, every parameter value in effect, column units.

``metrics.json`` carries :func:`provenance` (under ``"provenance"``), and ``result.csv``
has a sidecar ``result.csv-metadata.json`` (:func:`csv_metadata`) in the convention of
the W3C "CSV on the Web" metadata (CSVW, found by appending ``-metadata.json`` to the
file's name): one entry per column, in order, with its ``name``, ``datatype`` (``double`` for a
Real, ``integer`` for an Integer or Enumeration, ``boolean``, ``string``),
``schema:unitText`` (the unit of the FMU's model description, ``s`` for time, ``""``
where the FMU gives none) and ``dc:description``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import platform
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

from cosim.master.result import DATATYPES

__all__ = ["provenance", "software", "start_software", "installed_version", "fmu_record", "parameters_in_effect", "column_info", "csv_metadata"]

_ROOT = Path(__file__).resolve().parents[2]


@functools.lru_cache(maxsize=1)
def software() -> dict[str, Any]:
    """The package's name and version, its git commit when run from a checkout, and the main libraries."""
    from cosim import __version__

    out: dict[str, Any] = {"package": "sliding-mode-neuro-fmi", "version": __version__,
                           "git_commit": None, "git_dirty": None}
    if (_ROOT / ".git").exists():
        try:
            out["git_commit"], out["git_dirty"] = _git_state()
        except (OSError, subprocess.SubprocessError):
            pass
    out["python"] = platform.python_version()
    for lib in ("fmpy", "pythonfmu", "numpy", "polars"):
        out[lib] = installed_version(lib)
    return out


_GIT: list[tuple[subprocess.Popen, subprocess.Popen]] = []    # started by start_software, not yet read
_READ: list[bool] = []                                         # software() has asked git (once a process)


def start_software() -> None:
    """Start the ``git`` calls :func:`software` reads in a checkout, so that they run while the run does."""
    if _GIT or _READ or not (_ROOT / ".git").exists():
        return
    with contextlib.suppress(OSError):
        _GIT.append(_git_calls())


def _git_calls() -> tuple[subprocess.Popen, subprocess.Popen]:
    git = ["git", "-C", str(_ROOT)]
    commit = subprocess.Popen([*git, "rev-parse", "HEAD"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              text=True)
    status = subprocess.Popen([*git, "status", "--porcelain", "--untracked-files=no"], stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, text=True)
    return commit, status


def _git_state() -> tuple[str | None, bool | None]:
    """(commit, whether tracked files differ from it) of the checkout, the two ``git`` calls at once."""
    _READ.append(True)
    commit, status = _GIT.pop() if _GIT else _git_calls()
    try:
        head, changes = commit.communicate(timeout=10)[0], status.communicate(timeout=10)[0]
    finally:
        for proc in (commit, status):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    if commit.returncode != 0:
        return None, None
    return head.strip(), bool(changes.strip()) if status.returncode == 0 else None


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


def installed_version(name: str) -> str | None:
    """The version of the installed distribution ``name`` (None when it is not installed), as
    ``importlib.metadata.version`` gives it: the ``Version`` of the first ``NAME-VERSION.dist-info``
    on ``sys.path``, read without importing ``importlib.metadata`` (which costs a start 25-50 ms);
    for a distribution installed any other way (an ``.egg-info``), importlib.metadata's answer."""
    wanted = _normal(name)
    for entry in sys.path:
        try:
            names = os.listdir(entry or ".")
        except OSError:
            continue
        for n in names:
            stem, dot, kind = n.rpartition(".")
            if not dot or kind not in ("dist-info", "egg-info") or _normal(stem.split("-")[0]) != wanted:
                continue
            if kind == "dist-info":
                try:
                    with open(os.path.join(entry or ".", n, "METADATA"), encoding="utf-8") as f:
                        for line in f:
                            if not line.strip():
                                break
                            if line.startswith("Version:"):
                                return line.partition(":")[2].strip()
                except OSError:
                    pass
            return _metadata_version(name)
    return _metadata_version(name)


def _metadata_version(name: str) -> str | None:
    from importlib import metadata
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def fmu_record(path: Path | str, md) -> dict[str, Any]:
    """An FMU file's identity: path, model name, GUID, sha256, generation tool and FMI version."""
    path = Path(path)
    return {"path": str(path.resolve()), "model": md.modelName, "guid": md.guid, "sha256": _sha256(path),
            "generation_tool": md.generationTool, "fmi_version": md.fmiVersion}


def _start(var) -> Any:
    """A model variable's start value with its FMI type (None when it has none)."""
    s = var.start
    if s is None:
        return None
    if var.type in ("Real", "Float64", "Float32"):
        return float(s)
    if var.type in ("Integer", "Enumeration") or var.type.startswith(("Int", "UInt")):      # FMI 3.0: Int32, UInt8, ...
        return int(s)
    if var.type == "Boolean":
        return str(s).strip().lower() in ("true", "1")
    return str(s)


def parameters_in_effect(master) -> dict[str, dict[str, Any]]:
    """``{component: {parameter: value}}``: every parameter of every component, the values the run
    set (converted to the variable's FMI type) over the model descriptions' start values."""
    set_values = {(comp, var.name): value for comp, var, value in master.parameters}
    out: dict[str, dict[str, Any]] = {}
    for name, comp in master.components.items():
        out[name] = {v.name: set_values.get((name, v.name), _start(v))
                     for v in comp.md.modelVariables if v.causality == "parameter"}
    return out


def provenance(master, source: str) -> dict[str, Any]:
    """Software, each component's FMU (GUID, sha256), the parameters in effect and the experiment's source."""
    return {
        "software": software(),
        "experiment_source": source,
        "fmus": {name: fmu_record(comp.path, comp.md) for name, comp in master.components.items()},
        "parameters_in_effect": parameters_in_effect(master),
    }


def column_info(master, names) -> dict[str, dict[str, str]]:
    """``{column: {"unit": ..., "description": ..., "type": ...}}`` for ``Component.variable`` columns
    and time (``type``: the FMI type)."""
    info = {"time": {"unit": "s", "description": "simulation time", "type": "Real"}}
    for qname in names:
        comp, _, var = qname.partition(".")
        v = master.components[comp].vars[var]
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None) or ""
        info[qname] = {"unit": unit, "description": v.description or "", "type": v.type}
    return info


def csv_metadata(csv_name: str, columns: dict[str, dict[str, str]], names) -> dict[str, Any]:
    """The CSVW metadata of a result file whose columns are ``time`` then ``names``."""
    cols = []
    for name in ["time", *names]:
        c = columns.get(name, {"unit": "", "description": ""})
        cols.append({"name": name, "titles": name, "datatype": DATATYPES[c.get("type", "Real")],
                     "schema:unitText": c["unit"],
                     "dc:description": c["description"]})
    return {"@context": ["http://www.w3.org/ns/csvw", {"@language": "en"}], "url": csv_name,
            "dialect": {"header": True, "delimiter": ","}, "tableSchema": {"columns": cols}}
