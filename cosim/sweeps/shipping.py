"""The FMUs a sweep ships to its workers: read as bytes here (:func:`fmu_blobs`), written once per
worker process there (:func:`materialise`).

Workers get the FMU files as bytes (a worker plugin, :class:`cosim.sweeps.worker.ShipFmus`: on
every worker, restarted and late ones too; no shared filesystem assumed) and keep them in a
per-process folder keyed by their SHA-256 (:func:`ship_key`), so each worker writes each FMU once.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Iterable

from cosim.leftovers import owned_tempdir, remove_dead_tempdirs

__all__ = ["fmu_blobs", "ship_key", "shipped_name", "materialise", "shipped_folder"]

_WORKER_FMUS: dict[str, str] = {}     # shipping key -> folder, per worker process
_WORKER_DIR: list[str] = []


def ship_key(blobs: dict[str, tuple[str, bytes]]) -> str:
    """The key of a set of FMU files: their names and SHA-256."""
    return hashlib.sha256("".join(f"{n}:{h}" for n, (h, _) in sorted(blobs.items())).encode()).hexdigest()[:16]


def shipped_name(fmu: str) -> str:
    """The file name an experiment's FMU value gets in a worker's folder: ``NAME.fmu`` for a project
    FMU, the file's own name behind a hash of its path for an FMU given by path or by its Python
    source (``path/plant.py:Plant`` becomes ``HASH-Plant.fmu``: always a plain name inside the folder)."""
    if not fmu.endswith(".fmu") and "/" not in fmu and os.sep not in fmu and ":" not in fmu:
        return f"{fmu}.fmu"
    tail = fmu.rsplit(":", 1)[1] + ".fmu" if not fmu.endswith(".fmu") and ":" in fmu else Path(fmu).name
    return f"{hashlib.sha256(fmu.encode()).hexdigest()[:12]}-{Path(tail).name}"


def materialise(blobs: dict[str, tuple[str, bytes]]) -> Path:
    """The folder holding this process's copy of the FMUs (each written once per process).

    ``blobs`` maps FMU name to ``(sha256, bytes)``. The folder per content set keeps the
    names ``NAME.fmu`` that :func:`cosim.fmus.build.ensure_built` expects.
    """
    if not _WORKER_DIR:
        remove_dead_tempdirs("cosim_worker_")
        _WORKER_DIR.append(owned_tempdir("cosim_worker_"))
    key = ship_key(blobs)
    if key in _WORKER_FMUS:
        return Path(_WORKER_FMUS[key])
    folder = Path(_WORKER_DIR[0]) / key
    folder.mkdir(parents=True, exist_ok=True)
    for name, (digest, data) in blobs.items():
        if hashlib.sha256(data).hexdigest() != digest:
            raise RuntimeError(f"FMU {name} arrived corrupted (SHA-256 mismatch)")
        (folder / shipped_name(name)).write_bytes(data)
    _WORKER_FMUS[key] = str(folder)
    return folder


def shipped_folder(key: str) -> Path:
    """The folder this process wrote the FMUs of shipping key ``key`` into (:func:`materialise`);
    FileNotFoundError if it wrote none."""
    if key not in _WORKER_FMUS:
        raise FileNotFoundError("the FMUs were not shipped to this worker")
    return Path(_WORKER_FMUS[key])


def fmu_blobs(names: Iterable[str], fmu_dir=None) -> dict[str, tuple[str, bytes]]:
    """Build (if stale) and read the named FMUs (or FMU paths): ``{name: (sha256, bytes)}``."""
    from cosim.fmus.build import resolve_fmus
    from cosim.fmus.sources import DEFAULT_OUT

    paths = resolve_fmus(sorted(set(names)), fmu_dir or DEFAULT_OUT)
    out = {}
    for name, path in paths.items():
        data = Path(path).read_bytes()
        out[name] = (hashlib.sha256(data).hexdigest(), data)
    return out
