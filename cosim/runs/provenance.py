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

import functools
import hashlib
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

from cosim.master.result import DATATYPES

__all__ = ["provenance", "software", "fmu_record", "parameters_in_effect", "column_info", "csv_metadata"]

_ROOT = Path(__file__).resolve().parents[2]


@functools.lru_cache(maxsize=1)
def software() -> dict[str, Any]:
    """The package's name and version, its git commit when run from a checkout, and the main libraries."""
    from cosim import __version__

    out: dict[str, Any] = {"package": "sliding-mode-neuro-fmi", "version": __version__,
                           "git_commit": None, "git_dirty": None}
    if (_ROOT / ".git").exists():
        try:
            commit = subprocess.run(["git", "-C", str(_ROOT), "rev-parse", "HEAD"], capture_output=True,
                                    text=True, timeout=10)
            status = subprocess.run(["git", "-C", str(_ROOT), "status", "--porcelain", "--untracked-files=no"],
                                    capture_output=True, text=True, timeout=10)
            if commit.returncode == 0:
                out["git_commit"] = commit.stdout.strip()
                out["git_dirty"] = bool(status.stdout.strip()) if status.returncode == 0 else None
        except (OSError, subprocess.SubprocessError):
            pass
    out["python"] = platform.python_version()
    for lib in ("fmpy", "pythonfmu", "numpy", "polars"):
        try:
            out[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[lib] = None
    return out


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
