"""The content stamp of an FMU build: a SHA-256 of everything that makes the FMU, from which the
FMU's GUID (:func:`fmu_guid`) and the name of its code package derive.

The stamp covers the FMU's modules (:func:`cosim.fmus.bundle.closure`), pythonfmu's export
library, the status shim's source (when the shim goes in), the entry module and the builder
itself: every module of :mod:`cosim.fmus` (:func:`builder_files`), so a change to any part of the
builder makes every FMU stale.
"""

from __future__ import annotations

import hashlib
import uuid
from pathlib import Path

import cosim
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
    if shim is None:
        shim = compiler() is not None
    inputs = [("format", _STAMP_FORMAT.encode()),
              ("model", f"{source.name} {source.module} {cosim.__version__}".encode())]
    for module, path in closure(source).items():
        inputs.append((f"module {module}", b"" if module == "pythonfmu" else path.read_bytes()))
    inputs.append(("export library", export_library().read_bytes()))
    inputs.append(("shim", SHIM_SOURCE.read_bytes() if shim else b"none"))
    for path in builder_files():
        inputs.append((f"builder {path.name}", path.read_bytes()))
    inputs.append(("entry", entry_file().read_bytes()))
    return inputs


def content_stamp(source: FmuSource, shim: bool | None = None) -> str:
    """SHA-256 (hex) of what makes the FMU (:func:`stamp_inputs`): its modules, the export library,
    the shim, the builder's modules, the entry module."""
    h = hashlib.sha256()
    for label, data in stamp_inputs(source, shim):
        h.update(f"{label}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


def fmu_guid(stamp: str) -> str:
    """The GUID of an FMU build: a name-based UUID of its content stamp."""
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"urn:smnfmi:{stamp}")) + "}"
