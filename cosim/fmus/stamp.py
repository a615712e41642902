"""The content stamp of an FMU build: a SHA-256 of everything that makes the FMU, from which the
FMU's GUID (:func:`fmu_guid`) and the name of its code package derive.

The stamp covers the FMU's modules (:func:`cosim.fmus.bundle.closure`), pythonfmu's export
library, the status shim's source (when the shim goes in), the entry module and the builder
itself: every module of :mod:`cosim.fmus` (:func:`builder_files`), so a change to any part of the
builder makes every FMU stale.

Computing a stamp reads and hashes every one of those files (a few ms an FMU); the answer is kept in
``$XDG_CACHE_HOME/sliding-mode-neuro-fmi/fmu_stamps.json`` with the times of each file it read and
of the folders the module search looked in, so a start whose sources are as they were only stats
them.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import uuid
from pathlib import Path

import cosim
from cosim.caches import JsonMemo
from cosim.fmus.binaries import SHIM_SOURCE, compiler, export_library
from cosim.fmus.bundle import closure, entry_file
from cosim.fmus.sources import FmuSource

__all__ = ["builder_files", "stamp_inputs", "content_stamp", "fmu_guid"]

_STAMP_FORMAT = "smnfmi-build-3"


def builder_files() -> list[Path]:
    """The builder's modules the stamp covers: every ``.py`` file of :mod:`cosim.fmus`, by name."""
    return sorted(Path(__file__).resolve().parent.glob("*.py"))


def stamp_inputs(source: FmuSource, shim: bool | None = None) -> list[tuple[str, bytes]]:
    """What :func:`content_stamp` hashes, in order: ``(label, content)`` pairs.

    ``shim`` says whether the status shim goes in (default: whether a C compiler is there).
    """
    return _inputs(source, compiler() is not None if shim is None else shim, closure(source))


def _inputs(source: FmuSource, shim: bool, modules: dict[str, Path]) -> list[tuple[str, bytes]]:
    """:func:`stamp_inputs` of the FMU's module closure ``modules`` (dotted name -> file)."""
    inputs = [("format", _STAMP_FORMAT.encode()),
              ("model", f"{source.name} {source.module} {cosim.__version__}".encode())]
    for module, path in modules.items():
        inputs.append((f"module {module}", b"" if module == "pythonfmu" else path.read_bytes()))
    inputs.append(("export library", export_library().read_bytes()))
    inputs.append(("shim", SHIM_SOURCE.read_bytes() if shim else b"none"))
    for path in builder_files():
        inputs.append((f"builder {path.name}", path.read_bytes()))
    inputs.append(("entry", entry_file().read_bytes()))
    return inputs


def content_stamp(source: FmuSource, shim: bool | None = None) -> str:
    """SHA-256 (hex) of what makes the FMU (:func:`stamp_inputs`): its modules, the export library,
    the shim, the builder's modules, the entry module.

    Kept between processes by the files' versions (the module docstring says how): a file or a
    searched folder changed in the last 2 s is not kept, so an edit is always seen.
    """
    if shim is None:
        shim = compiler() is not None
    fixed = [str(p) for p in (export_library(), SHIM_SOURCE, entry_file(), *builder_files())]
    key = json.dumps([_STAMP_FORMAT, source.name, source.module, str(Path(source.root).resolve()),
                      cosim.__version__, bool(shim), fixed])
    known = _STAMPS.get(key)
    if isinstance(known, dict) and isinstance(known.get("stamp"), str) and isinstance(known.get("watch"), dict) \
            and all(_version(path) == seen for path, seen in known["watch"].items()):
        return known["stamp"]
    found = closure(source)
    h = hashlib.sha256()
    for label, data in _inputs(source, bool(shim), found):
        h.update(f"{label}\0{len(data)}\0".encode())
        h.update(data)
    stamp = h.hexdigest()
    modules = list(found.values())
    watched = {*fixed, *map(str, modules), *(str(p.parent) for p in modules), str(Path(source.root)),
               *(str(Path(source.root) / top) for top in source.roots())}
    watch = {path: _version(path) for path in sorted(watched)}
    settled = time.time_ns() - _SETTLED_S * 10**9
    if all(v is None or v[-1] < settled for v in watch.values()):
        _STAMPS.put(key, {"stamp": stamp, "watch": watch})
    return stamp


#: content stamps by the versions of the files and folders they were computed from (:func:`content_stamp`)
_STAMPS = JsonMemo("fmu_stamps.json", 256)
_SETTLED_S = 2


def _version(path: str) -> list[int] | None:
    """[device, inode, size, modification, change time (ns)] of a file or folder; None if there is none."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return [st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]


def fmu_guid(stamp: str) -> str:
    """The GUID of an FMU build: a name-based UUID of its content stamp."""
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"urn:smnfmi:{stamp}")) + "}"
