"""The binaries an FMU carries in ``binaries/linux64``: pythonfmu's export library
(:func:`export_library`) and, in front of it, the status shim compiled from
``fmu_runtime/status_shim.c`` (:func:`status_shim`)."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

from cosim.fmus.bundle import pythonfmu_dir
from cosim.fmus.sources import ROOT

__all__ = ["SHIM_SOURCE", "export_library", "compiler", "status_shim"]

SHIM_SOURCE = ROOT / "fmu_runtime" / "status_shim.c"


def export_library() -> Path:
    """pythonfmu's export library (``libpythonfmu-export.so``), which every FMU's binary is or loads."""
    return pythonfmu_dir() / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"


_SHIM: list = []


def compiler() -> str | None:
    """The C compiler the shim is compiled with (gcc or cc on PATH), or None."""
    return shutil.which("gcc") or shutil.which("cc")


def status_shim() -> bytes | None:
    """The compiled ``fmu_runtime/status_shim.c`` (once per process), or None without a C compiler.

    The shim goes in front of pythonfmu's export library in ``binaries/linux64``: it
    gives the statuses pythonfmu cannot (an initialisation that logged an error is
    fmi2Error), enforces the FMI call order, checks handles, and reuses freed
    instances, since the export library keeps memory at every instantiation.
    """
    if not _SHIM:
        cc = compiler()
        if cc is None:
            warnings.warn("no C compiler: FMUs are built without the status shim (a refused parameter "
                          "then returns fmi2OK at initialisation and fmi2Discard at the first step)")
            _SHIM.append(None)
        else:
            with tempfile.TemporaryDirectory(prefix="cosim_shim_") as tmp:
                so = Path(tmp) / "shim.so"
                done = subprocess.run([cc, "-shared", "-fPIC", "-O2", "-Wall", "-fvisibility=hidden", "-pthread",
                                       "-o", str(so), str(SHIM_SOURCE), "-ldl"],
                                      capture_output=True, text=True)
                if done.returncode != 0:
                    raise RuntimeError(f"compiling fmu_runtime/status_shim.c failed: {done.stderr.strip()}")
                _SHIM.append(so.read_bytes())
    return _SHIM[0]
