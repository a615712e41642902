"""FMI 3.0 co-simulation FMUs written in C, for testing hosts on FMI 3.0 FMUs not built with Python.

Each model is a folder here: its C source and a hand-written modelDescription.xml (fmiVersion 3.0,
an instantiationToken, units); all share slave3.c / slave3.h (the FMI 3.0 co-simulation API, its
state machine, FMU states and statuses) and the FMI 3.0 headers that fmpy ships.
``build_c_fmu3(name, out_dir)`` compiles one with the C compiler (``$CC``, else gcc or cc) into
``out_dir/NAME.fmu`` (binaries/x86_64-linux/NAME.so and modelDescription.xml); builds are kept and
reused as tests/c_fmus keeps its own. Without a C compiler the calling test is skipped
(tests/ci_skips.py makes that a failure in CI).

Models (C_FMUS3, then CLOCKED_C_FMUS3; each folder's C file says the equations, its modelDescription.xml the variables):

- Lag3: tau dy/dt = k u - y (Float64 u in V, y in m), integrated exactly per step with u held;
  k [m/V] tunable, tau [s] > 0 and y0 [m] (y at the start time) fixed.
- Types3: an input and an output of each of Float64, Int32, Boolean, String and an Enumeration
  (type Mode: off = 1, slow = 2, fast = 3; accessed with fmi3Get/SetInt64), outputs from inputs.
- Counter3: Int32 count = start_count + floor((t - t_start) / period); the step that reaches
  t_end ends the simulation (terminateSimulation = true, lastSuccessfulTime = t_end).
- Sampler3: a discrete controller at the periodic input Clock "tick" (intervalVariability constant,
  interval 0.1 s): at each tick k, u = K x and count = k + 1 (x, u and count clocked by "tick"), held
  between ticks; event mode (hasEventMode true), and eventModeUsed = true required. Fixed parameters
  make its event handling ask more of a host: iterations (fmi3UpdateDiscreteStates calls per event
  mode), event_after [s] (a time event so long after each tick, as nextEventTime), step_events (each
  fmi3DoStep says eventHandlingNeeded), last_tick (the tick that ends the simulation); the Int32
  output events counts the event modes completed.
- Sampler3Fixed: Sampler3 with intervalVariability fixed, the interval the fixed parameter period [s]
  and the shift the fixed parameter delay [s] (read with fmi3GetIntervalDecimal and
  fmi3GetShiftDecimal in initialisation mode).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from tests.c_fmus import CACHE, CFLAGS, _cannot_build, _key, compiler, fmi2_headers

HERE = Path(__file__).parent
C_FMUS3 = ("Lag3", "Types3", "Counter3")
CLOCKED_C_FMUS3 = ("Sampler3", "Sampler3Fixed")             # with a Clock: instantiated with eventModeUsed = true
PLATFORM = "x86_64-linux"                                  # the FMI 3.0 platform tuple of the binaries
FLAGS3 = (*CFLAGS, "-Wno-unused-parameter")                 # the API has many arguments these FMUs ignore


def build_c_fmu3(name: str, out_dir) -> Path:
    """Compile the FMI 3.0 C FMU ``name`` (one of C_FMUS3, CLOCKED_C_FMUS3) into ``out_dir/NAME.fmu``; returns
    its path."""
    if name not in C_FMUS3 + CLOCKED_C_FMUS3:
        raise ValueError(f"unknown FMI 3.0 C FMU {name!r}: the FMI 3.0 C FMUs are "
                         f"{', '.join(C_FMUS3 + CLOCKED_C_FMUS3)}")
    model = HERE / name
    shared = [HERE / "Sampler3" / "sampler3.c"] if name == "Sampler3Fixed" else []   # which it includes
    return compile_fmu3(model / "modelDescription.xml", sorted(model.glob("*.c")) + [HERE / "slave3.c"], out_dir,
                        headers=[HERE / "slave3.h", *shared], include=[HERE])


def compile_fmu3(model_description: Path, sources, out_dir, headers=(), include=()) -> Path:
    """Compile ``sources`` into the FMI 3.0 co-simulation FMU of ``model_description`` as ``out_dir/ID.fmu``.

    The library is binaries/x86_64-linux/<modelIdentifier>.so, compiled with MODEL_IDENTIFIER and
    MODEL_TOKEN (the instantiationToken) defined as C strings from the model description. Skips the
    calling test when no C compiler is found or this is not 64-bit Linux, as
    tests.c_fmus.compile_fmu does; raises RuntimeError with the compiler's message when the sources
    do not compile.
    """
    import platform
    import sys

    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        _cannot_build(f"the C test FMUs are built for x86_64-linux only, not {sys.platform} {platform.machine()}")
    cc = compiler()
    if cc is None:
        _cannot_build("no C compiler ($CC, gcc or cc) on PATH: the C test FMUs cannot be built")
    model_description, sources, headers = Path(model_description), [Path(s) for s in sources], [Path(h) for h in headers]
    root = ET.parse(model_description).getroot()
    identifier, token = root.find("CoSimulation").get("modelIdentifier"), root.get("instantiationToken")
    flags = [*FLAGS3, f'-DMODEL_IDENTIFIER="{identifier}"', f'-DMODEL_TOKEN="{token}"',
             *(f"-I{d}" for d in [*include, fmi2_headers()])]        # fmpy's c-code folder has the FMI 3.0 headers too
    cached = CACHE / f"{identifier}-{_key(cc, flags, [model_description, *sources, *headers])}.fmu"
    if not cached.is_file():
        CACHE.mkdir(parents=True, exist_ok=True)
        built = _compile3(cc, flags, identifier, model_description, sources)
        os.replace(shutil.move(built, CACHE / f"{cached.name}.{os.getpid()}"), cached)   # whole or not at all
        shutil.rmtree(built.parent, ignore_errors=True)
    out = Path(out_dir) / f"{identifier}.fmu"
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(cached, out)
    return out


def _compile3(cc: str, flags, identifier: str, model_description: Path, sources) -> Path:
    build = Path(tempfile.mkdtemp(prefix=f"c_fmu3_{identifier}_"))
    library = build / f"{identifier}.so"
    proc = subprocess.run([cc, *flags, "-o", str(library), *map(str, sources), "-lm"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{cc} could not build the FMI 3.0 C FMU {identifier}: {proc.stderr}")
    fmu = build / f"{identifier}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(model_description, "modelDescription.xml")
        z.write(library, f"binaries/{PLATFORM}/{identifier}.so")
    library.unlink()
    return fmu
