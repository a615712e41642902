"""FMI 2.0 co-simulation FMUs written in C, for testing hosts on FMUs not built with pythonfmu.

Each model is a folder here: its C source and a hand-written modelDescription.xml; all share
slave.c / slave.h (the FMI 2.0 API, its state machine and statuses) and the FMI 2.0 headers that
fmpy ships. ``build_c_fmu(name, out_dir)`` compiles one with the C compiler (``$CC``, else gcc or
cc) into ``out_dir/NAME.fmu`` (binaries/linux64/NAME.so, modelDescription.xml, sources/); a build
is kept in the temporary folder under a hash of its sources, flags and compiler, and reused
while they are unchanged. Without a C compiler the calling
test is skipped (tests/ci_skips.py makes that a failure in CI).

Models (C_FMUS; each folder's C file says the equations, its modelDescription.xml the variables):

- Counter: Integer output count = start_count + floor((t - t_start) / period); the step that
  reaches t_end (9 s; stopTime 10 s) stops there and returns fmi2Discard with fmi2Terminated
  true and fmi2LastSuccessfulTime = t_end (fmpy.simulate_fmu ends its result at t_end).
- TypesPassThrough: an input and an output of each type Real, Integer, Boolean, String and
  Enumeration (type Mode: off = 1, slow = 2, fast = 3), outputs from inputs and parameters
  (gain tunable; offset, int_offset, invert, prefix, e fixed); x_exact an output with
  initial="exact" whose start value a host may set; declared ranges (real_in in [-10, 10] V,
  e in [0.5, 2]) left to the host to check.
- IntegerSource: only Integer outputs (i1 = floor(t / 0.5 s), i2 = 2 i1), no Real variable.
- Feedthrough: y = k u + b, its t = 0 output from the input set in initialisation mode; two in
  a loop are an algebraic loop at initialisation.
- BouncingBall: h, v and an Integer bounces, bounces located inside the steps (exact flight).

Outputs with direct feed-through (TypesPassThrough, Feedthrough) follow the inputs on every get in
initialisation mode; after it they change in fmi2DoStep only, from the inputs held over the step.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

HERE = Path(__file__).parent
C_FMUS = ("Counter", "TypesPassThrough", "IntegerSource", "Feedthrough", "BouncingBall")
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-fvisibility=hidden")

CACHE = Path(tempfile.gettempdir()) / "smnfmi-c-fmus"     # built FMUs by build key


def build_c_fmu(name: str, out_dir) -> Path:
    """Compile the C FMU ``name`` (one of C_FMUS) into ``out_dir/NAME.fmu``; returns its path."""
    if name not in C_FMUS:
        raise ValueError(f"unknown C FMU {name!r}: the C FMUs are {', '.join(C_FMUS)}")
    model = HERE / name
    return compile_fmu(model / "modelDescription.xml", sorted(model.glob("*.c")) + [HERE / "slave.c"],
                       out_dir, headers=[HERE / "slave.h"], include=[HERE])


def compiler() -> str | None:
    """The C compiler: ``$CC`` if set, else gcc or cc on PATH; None if there is none."""
    names = [os.environ["CC"]] if os.environ.get("CC") else ["gcc", "cc"]
    return next((path for path in map(shutil.which, names) if path), None)


def fmi2_headers() -> Path:
    """The folder of the FMI 2.0 headers (fmi2Functions.h ...) that fmpy ships."""
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def compile_fmu(model_description: Path, sources, out_dir, headers=(), include=(), fmu_name: str | None = None) -> Path:
    """Compile ``sources`` into a co-simulation FMU for ``model_description`` as ``out_dir/FMU_NAME.fmu``.

    The library is binaries/linux64/<modelIdentifier>.so, compiled with MODEL_IDENTIFIER and
    MODEL_GUID defined as C strings from the model description; the sources and ``headers`` go
    to sources/. ``fmu_name`` defaults to the model identifier. Skips the calling test when no
    C compiler is found or this is not 64-bit Linux; raises RuntimeError with the compiler's
    message when the sources do not compile (outside a test: RuntimeError for all of these).
    """
    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        _cannot_build(f"the C test FMUs are built for linux64 only, not {sys.platform} {platform.machine()}")
    cc = compiler()
    if cc is None:
        _cannot_build("no C compiler ($CC, gcc or cc) on PATH: the C test FMUs cannot be built")
    model_description, sources, headers = Path(model_description), [Path(s) for s in sources], [Path(h) for h in headers]
    root = ET.parse(model_description).getroot()
    identifier, guid = root.find("CoSimulation").get("modelIdentifier"), root.get("guid")
    flags = [*CFLAGS, f'-DMODEL_IDENTIFIER="{identifier}"', f'-DMODEL_GUID="{guid}"',
             *(f"-I{d}" for d in [*include, fmi2_headers()])]
    cached = CACHE / f"{identifier}-{_key(cc, flags, [model_description, *sources, *headers])}.fmu"
    if not cached.is_file():
        CACHE.mkdir(parents=True, exist_ok=True)
        built = _compile(cc, flags, identifier, model_description, sources, headers)
        os.replace(shutil.move(built, CACHE / f"{cached.name}.{os.getpid()}"), cached)   # whole or not at all
        shutil.rmtree(built.parent, ignore_errors=True)
    out = Path(out_dir) / f"{fmu_name or identifier}.fmu"
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(cached, out)
    return out


@functools.lru_cache(maxsize=None)
def _version(cc: str) -> bytes:
    return subprocess.run([cc, "--version"], capture_output=True).stdout


def _cannot_build(reason: str):
    """Skip the calling test, or outside pytest raise RuntimeError."""
    if "PYTEST_CURRENT_TEST" in os.environ:
        import pytest

        pytest.skip(reason)
    raise RuntimeError(reason)


def _key(cc: str, flags, files) -> str:
    digest = hashlib.sha256("\0".join([cc, *flags]).encode())
    digest.update(_version(cc))
    for f in files:
        digest.update(f.name.encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()


def _compile(cc: str, flags, identifier: str, model_description: Path, sources, headers) -> Path:
    build = Path(tempfile.mkdtemp(prefix=f"c_fmu_{identifier}_"))
    library = build / f"{identifier}.so"
    proc = subprocess.run([cc, *flags, "-o", str(library), *map(str, sources), "-lm"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{cc} could not build the C FMU {identifier}: {proc.stderr}")
    fmu = build / f"{identifier}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(model_description, "modelDescription.xml")
        z.write(library, f"binaries/linux64/{identifier}.so")
        for f in [*sources, *headers]:
            z.write(f, f"sources/{f.name}")
    library.unlink()
    return fmu
