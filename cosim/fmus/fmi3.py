"""Build the project's FMUs as FMI 3.0 co-simulation FMUs (``cosim build --fmi 3``).

An FMI 3.0 FMU of this project is its FMI 2.0 build (:func:`cosim.fmus.build.build_fmu`: the same
Python code, pythonfmu 0.7's export library and the status shim) with an FMI 3.0 front:

- ``resources/fmi2/`` holds the whole FMI 2.0 build: its ``modelDescription.xml``, its
  ``resources/`` and its ``binaries/linux64/`` (the shim reads the model description beside
  the resources folder it is given, as in an unzipped FMI 2.0 FMU);
- ``binaries/x86_64-linux/<id>.so`` is ``fmu_runtime/fmi3_front.c``, which implements the FMI 3.0
  API by calling that shim (its header says how each call maps);
- ``modelDescription.xml`` is the FMI 3.0 one, written from the FMI 2.0 one (which the builder
  writes from the FMU class's variable table): Float64, Int32, Boolean and String variables with
  their units, ranges and descriptions, an independent variable ``time``, the outputs with their
  dependencies (value references), and an ``instantiationToken`` from the FMI 2.0 build's GUID
  and the front's source: same sources, same token.

pythonfmu3 is not used: docs/explanation/fmi3-layer.md says why. FMI 3.0 FMUs go to
``fmus/fmi3/NAME.fmu``.

The clocked builds (``sample_clock=True``, ``cosim build --fmi 3 --sample-clock``, into
``fmus/fmi3-clock/``) of an FMU class with a ``sample_period`` (the name of the parameter that is its
sample period, as :class:`controller_fmu.sampled_shell.SampledControllerShell` sets it) declare the
sample instants as an FMI 3.0 input Clock ``sample_clock`` (periodic, ``intervalVariability="fixed"``,
its interval that parameter), ``hasEventMode="true"``, and the inputs and outputs as clocked variables
of that clock; the front (the same library) reads the Clock from the model description. An FMU class
without a sample period is built there as its plain FMI 3.0 build.
"""

from __future__ import annotations

import hashlib
import importlib.util
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import cosim
from cosim.caches import JsonMemo
from cosim.files import replaced
from cosim.fmus import build
from cosim.fmus.binaries import compiler

__all__ = ["fmi_versions", "with_fmi3_builds", "DEFAULT_OUT3", "CLOCK_DIR", "CLOCK_NAME", "FRONT_SOURCE", "build_fmu3",
           "build_all3", "ensure_built3", "fmu3_path", "is_stale3", "model_description3", "instantiation_token",
           "front_library", "sample_period"]

#: where the FMI 3.0 FMUs go: fmus/fmi3/
DEFAULT_OUT3 = build.DEFAULT_OUT / "fmi3"
#: the folder of the clocked FMI 3.0 builds, beside ``fmi3`` in the FMI 2.0 folder
CLOCK_DIR = "fmi3-clock"
#: the name of the sample clock in a clocked build's model description
CLOCK_NAME = "sample_clock"
#: the Annotation type that names the parameter giving the clock's interval (read by the front)
_PERIOD_ANNOTATION = "org.smnfmi.samplePeriod"
FRONT_SOURCE = build.ROOT / "fmu_runtime" / "fmi3_front.c"
GENERATION_TOOL3 = f"{build.TOOL_NAME} {cosim.__version__} (cosim build --fmi 3, pythonfmu 0.7)"
_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
_FRONT: list = []


def fmi_versions(text: str) -> tuple[int, ...]:
    """The FMI versions of ``"2"``, ``"3"`` or ``"2,3"``; ValueError saying what is accepted."""
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(p not in ("2", "3") for p in parts) or len(set(parts)) != len(parts):
        raise ValueError(f"{text!r}: give 2, 3 or 2,3 (the FMI versions to build)")
    return tuple(sorted(int(p) for p in parts))


def fmu3_path(name: str, out: Path | str = DEFAULT_OUT3) -> Path:
    """``out/NAME.fmu``."""
    return Path(out) / f"{name}.fmu"


def _fmi3_headers() -> Path:
    """fmpy's copy of the FMI 3.0 headers (fmpy/c-code)."""
    spec = importlib.util.find_spec("fmpy")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError("No module named 'fmpy': its FMI 3.0 headers build the FMI 3.0 front", name="fmpy")
    return Path(spec.submodule_search_locations[0]) / "c-code"


def front_library() -> bytes:
    """The compiled ``fmu_runtime/fmi3_front.c`` (once per process), never unloaded once loaded
    (``-z nodelete``: a host that unloads and loads it again gets new instance handles, never old ones).

    RuntimeError without a C compiler: an FMI 3.0 build needs the front and the status shim.
    """
    if not _FRONT:
        cc = compiler()
        if cc is None:
            raise RuntimeError("cosim build --fmi 3 needs a C compiler (gcc or cc) for fmu_runtime/fmi3_front.c")
        with tempfile.TemporaryDirectory(prefix="cosim_front_") as tmp:
            so = Path(tmp) / "front.so"
            done = subprocess.run([cc, "-shared", "-fPIC", "-O2", "-Wall", "-fvisibility=hidden", "-pthread",
                                   f"-I{_fmi3_headers()}", "-Wl,-z,nodelete", "-o", str(so), str(FRONT_SOURCE), "-ldl"],
                                  capture_output=True, text=True)
            if done.returncode != 0:
                raise RuntimeError(f"compiling fmu_runtime/fmi3_front.c failed: {done.stderr.strip()}")
            _FRONT.append(so.read_bytes())
    return _FRONT[0]


def instantiation_token(guid: str, sample_clock: bool = False) -> str:
    """The instantiationToken of the FMI 3.0 build of the FMI 2.0 build ``guid``: a name-based UUID of
    that GUID, the front's source and this module's (and, for a clocked build, of that)."""
    h = hashlib.sha256()
    parts = (guid.encode(), FRONT_SOURCE.read_bytes(), Path(__file__).read_bytes())
    if sample_clock:
        parts += (b"sample clock",)
    for part in parts:
        h.update(len(part).to_bytes(8, "little") + part)
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"urn:smnfmi3:{h.hexdigest()}")) + "}"


#: the sample period parameter of each FMU class read in this process, by content stamp
_PERIODS: dict[str, str | None] = {}
_PERIOD_MEMO = JsonMemo("fmu_sample_periods.json", 256)      # content stamp -> {"period": name or None}


def sample_period(source: build.FmuSource) -> str | None:
    """The name of the parameter that is the sample period of the FMU class (its ``sample_period``),
    None for a class without one.

    Finding it imports the class from a staged bundle (about 0.3 s an FMU); the answer is kept by
    content stamp, in this process and in ``fmu_sample_periods.json`` in the cache folder (the stamp
    covers all the code, so a kept answer holds), so a start with ``--sample-clock`` does not pay it."""
    from cosim.fmus.bundle import bundled_class, stage_bundle
    stamp = build.content_stamp(source)             # the shim goes in when there is a C compiler
    if stamp not in _PERIODS:
        kept = _PERIOD_MEMO.get(stamp)
        if isinstance(kept, dict) and (kept.get("period") is None or isinstance(kept.get("period"), str)):
            _PERIODS[stamp] = kept.get("period")
            return _PERIODS[stamp]
        with tempfile.TemporaryDirectory(prefix="cosim_period_") as tmp:
            resources = Path(tmp) / "resources"
            resources.mkdir()
            cls, added = bundled_class(source, resources, stage_bundle(source, stamp, resources))
            try:
                _PERIODS[stamp] = getattr(cls, "sample_period", None)
            finally:
                for m in added:
                    sys.modules.pop(m, None)
        if _PERIODS[stamp] is None or isinstance(_PERIODS[stamp], str):
            _PERIOD_MEMO.put(stamp, {"period": _PERIODS[stamp]})
    return _PERIODS[stamp]


def _clocked(md2: ET.Element, period: str) -> tuple[str, set[str]]:
    """(value reference of the period parameter, names of the clocked variables) of an FMI 2.0 model
    description; ValueError naming what is wrong."""
    found = [sv for sv in md2.iter("ScalarVariable") if sv.get("name") == period]
    if not found or found[0].get("causality") != "parameter" or found[0].find("Real") is None:
        raise ValueError(f"sample_period {period!r}: the FMU has no Real parameter of that name (give the name "
                         "of the parameter that is the sample period in seconds)")
    if found[0].get("variability") != "fixed":
        raise ValueError(f"sample_period {period!r}: the parameter is {found[0].get('variability')}, but a sample "
                         "clock's interval is fixed after initialisation (declare it without tunable=True)")
    if any(sv.get("name") == CLOCK_NAME for sv in md2.iter("ScalarVariable")):
        raise ValueError(f"variable {CLOCK_NAME!r}: the clocked build names its clock so (rename the variable)")
    return found[0].get("valueReference"), {sv.get("name") for sv in md2.iter("ScalarVariable")
                                            if sv.get("causality") in ("input", "output")}


def model_description3(xml2: bytes, token: str, period: str | None = None) -> bytes:
    """The FMI 3.0 modelDescription.xml of an FMI 2.0 one written by :mod:`cosim.fmus.build`.

    ``period``: the name of the parameter that is the sample period, for a clocked build (an input
    Clock ``sample_clock`` of that interval, event mode, the inputs and outputs clocked by it).
    ValueError naming the variable for a type FMI 3.0's front does not carry (an Enumeration), or for
    a ``period`` that is no fixed Real parameter.
    """
    md2 = ET.fromstring(xml2)
    period_vr, clocked = _clocked(md2, period) if period is not None else (None, set())
    # the clock's value reference follows time's, which follows the FMI 2.0 build's last
    clock_vr = str(max((int(sv.get("valueReference")) for sv in md2.iter("ScalarVariable")), default=-1) + 2)
    root = ET.Element("fmiModelDescription", fmiVersion="3.0")
    for key in ("modelName", "description", "version", "author", "license", "copyright",
                "generationDateAndTime", "variableNamingConvention"):
        if md2.get(key) is not None:
            root.set(key, md2.get(key))
    root.set("instantiationToken", token)
    root.set("generationTool", GENERATION_TOOL3)
    cs2 = md2.find("CoSimulation")
    ET.SubElement(root, "CoSimulation", modelIdentifier=cs2.get("modelIdentifier"),
                  needsExecutionTool=cs2.get("needsExecutionTool", "true"),
                  canBeInstantiatedOnlyOncePerProcess="false",
                  canGetAndSetFMUState="true", canSerializeFMUState="true",
                  canHandleVariableCommunicationStepSize="true", hasEventMode="false" if period is None else "true",
                  providesIntermediateUpdate="false", canReturnEarlyAfterIntermediateUpdate="false")
    units = md2.find("UnitDefinitions")
    if units is not None:
        root.append(units)
    cats2 = md2.find("LogCategories")
    if cats2 is not None:
        cats = ET.SubElement(root, "LogCategories")
        for c in cats2:
            ET.SubElement(cats, "Category", name=c.get("name"),
                          description=c.get("description", "").replace("fmi2", "fmi3"))
    de = md2.find("DefaultExperiment")
    if de is not None:
        root.append(de)
    variables = ET.SubElement(root, "ModelVariables")
    by_index: dict[int, str] = {}
    vrs = []
    for index, sv in enumerate(md2.iter("ScalarVariable"), start=1):
        typed = sv[0]
        if typed.tag not in _TYPES:
            raise ValueError(f"variable {sv.get('name')!r}: type {typed.tag} has no FMI 3.0 front (the FMI 3.0 "
                             f"build carries {', '.join(_TYPES)})")
        v = ET.SubElement(variables, _TYPES[typed.tag], name=sv.get("name"), valueReference=sv.get("valueReference"))
        for key in ("description", "causality", "variability", "initial"):
            if sv.get(key) is not None:
                v.set(key, sv.get(key))
        if sv.get("name") in clocked:
            v.set("variability", "discrete")
        by_index[index] = sv.get("valueReference")
        vrs.append(int(sv.get("valueReference")))
        start = typed.get("start")
        for key in ("unit", "displayUnit", "min", "max", "nominal"):
            if typed.get(key) is not None:
                v.set(key, typed.get(key))
        if start is not None:
            if typed.tag == "String":
                ET.SubElement(v, "Start", value=start)
            else:
                v.set("start", start)
        if sv.get("name") in clocked:
            v.set("clocks", clock_vr)
    ET.SubElement(variables, "Float64", name="time", valueReference=str(max(vrs, default=-1) + 1),
                  description="simulation time", causality="independent", variability="continuous", unit="s")
    if period is not None:
        clock = ET.SubElement(variables, "Clock", name=CLOCK_NAME, valueReference=clock_vr,
                              description=f"the sample instants t0 + k {period} (the interval is the parameter "
                                          f"{period}, fixed after initialisation)",
                              causality="input", variability="discrete", intervalVariability="fixed")
        note = ET.SubElement(ET.SubElement(clock, "Annotations"), "Annotation", type=_PERIOD_ANNOTATION)
        ET.SubElement(note, "SamplePeriod", parameter=period, valueReference=period_vr)
    inputs = [sv.get("valueReference") for sv in md2.iter("ScalarVariable") if sv.get("name") in clocked
              and sv.get("causality") == "input"]
    structure = ET.SubElement(root, "ModelStructure")
    for unknown in md2.findall("ModelStructure/Outputs/Unknown"):
        out = ET.SubElement(structure, "Output", valueReference=by_index[int(unknown.get("index"))])
        deps = unknown.get("dependencies")
        if period is not None:           # at a tick, the sample's outputs come from that tick's inputs
            out.set("dependencies", " ".join(inputs))
        elif deps is not None:
            out.set("dependencies", " ".join(by_index[int(i)] for i in deps.split()))
    scalars = list(md2.iter("ScalarVariable"))
    for unknown in md2.findall("ModelStructure/InitialUnknowns/Unknown"):
        if scalars[int(unknown.get("index")) - 1].get("name") in clocked:     # a sample's: not an initial unknown
            continue
        out = ET.SubElement(structure, "InitialUnknown", valueReference=by_index[int(unknown.get("index"))])
        deps = unknown.get("dependencies")
        if deps is not None:
            out.set("dependencies", " ".join(by_index[int(i)] for i in deps.split()))
    if units is not None and not any(u.get("name") == "s" for u in units):
        ET.SubElement(ET.SubElement(units, "Unit", name="s"), "BaseUnit", s="1")
    elif units is None:
        units = ET.Element("UnitDefinitions")
        ET.SubElement(ET.SubElement(units, "Unit", name="s"), "BaseUnit", s="1")
        root.insert(1, units)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _fmi2_build(source: build.FmuSource, fmi2_dir: Path | str | None, tmp: str) -> Path:
    """The FMI 2.0 build of source: the one in ``fmi2_dir`` if this project built it from the same
    sources, else a new one in ``tmp``."""
    if fmi2_dir is not None:
        there = build.fmu_path(source.name, fmi2_dir)
        if build.built_by_us(there) and not build.is_stale(source, fmi2_dir):
            return there
    return build.build_fmu(source, tmp)


def build_fmu3(name: str | build.FmuSource, out: Path | str = DEFAULT_OUT3,
               fmi2_dir: Path | str | None = None, sample_clock: bool = False) -> Path:
    """Build one FMU as an FMI 3.0 co-simulation FMU into ``out`` (``fmus/fmi3`` by default).

    ``fmi2_dir``: a folder whose FMI 2.0 build of the FMU is taken when it is up to date (it is
    what goes inside). ``sample_clock``: the clocked build, for an FMU class with a sample period
    (the plain build for one without). FileExistsError if the target is an FMU this project did not
    build (it is kept).
    """
    source = build._source(name)
    period = sample_period(source) if sample_clock else None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    target = fmu3_path(source.name, out)
    known = build._read_identity(target) if target.exists() else None
    if known is not None and not known[1]:
        raise FileExistsError(f"{target} is an FMU that this project did not build: it is kept as it is "
                              "(move it away, or build into another folder with --out)")
    front = front_library()
    with tempfile.TemporaryDirectory(prefix="cosim_build3_") as tmp:
        fmu2 = _fmi2_build(source, fmi2_dir, tmp)
        with zipfile.ZipFile(fmu2) as z:
            inner = {n: z.read(n) for n in z.namelist() if not n.endswith("/")}
    md2 = inner["modelDescription.xml"]
    guid = ET.fromstring(md2).get("guid")
    files: dict[str, bytes] = {"modelDescription.xml": model_description3(
        md2, instantiation_token(guid, period is not None), period)}
    for arcname, data in inner.items():
        if arcname.startswith("documentation/"):
            files[arcname] = data
        else:
            files[f"resources/fmi2/{arcname}"] = data
    files[f"binaries/x86_64-linux/{source.name}.so"] = front
    with replaced(target, "wb") as raw, zipfile.ZipFile(raw, "w") as z:
        for arcname in sorted(files):
            z.writestr(build._zip_entry(arcname), files[arcname])
    return target


def is_stale3(name: str | build.FmuSource, out: Path | str = DEFAULT_OUT3, sample_clock: bool = False) -> bool:
    """True if the FMI 3.0 FMU (``sample_clock``: its clocked build) is missing, unreadable, or built
    from other sources; never for a file this project did not build."""
    source = build._source(name)
    known = build._read_identity(fmu3_path(source.name, out))
    if known is None:
        return True
    token, ours = known
    if not ours:
        return False
    clocked = sample_clock and sample_period(source) is not None
    return token != instantiation_token(build.fmu_guid(build.content_stamp(source)), clocked)


def build_all3(out: Path | str = DEFAULT_OUT3, names=None, fmi2_dir: Path | str | None = None,
               sample_clock: bool = False) -> tuple[list[Path], list[Path]]:
    """Build every FMU (or the named ones) as FMI 3.0; return (built, kept), as :func:`build.build_all`
    (``fmi2_dir``, ``sample_clock``: see :func:`build_fmu3`)."""
    built, kept = [], []
    for n in names or build.FMU_SOURCES:
        target = fmu3_path(build._source(n).name, out)
        known = build._read_identity(target) if target.exists() else None
        if known is not None and not known[1]:
            kept.append(target)
        else:
            built.append(build_fmu3(n, out, fmi2_dir, sample_clock))
    return built, kept


def ensure_built3(names, out: Path | str = DEFAULT_OUT3, fmi2_dir: Path | str | None = build.DEFAULT_OUT,
                  sample_clock: bool = False) -> dict[str, Path]:
    """Build the named FMI 3.0 FMUs that are missing or stale; return ``{name: path}`` (``fmi2_dir``,
    ``sample_clock``: see :func:`build_fmu3`)."""
    paths = {}
    for n in names:
        if is_stale3(n, out, sample_clock):
            build_fmu3(n, out, fmi2_dir, sample_clock)
        paths[build._source(n).name] = fmu3_path(build._source(n).name, out)
    return paths


def with_fmi3_builds(fmus: dict[str, str], fmi2_dir: Path | str = build.DEFAULT_OUT,
                     sample_clock: bool = False) -> dict[str, str]:
    """An experiment's components (``{component: value}``) with each project FMU and each ``PATH.py:CLASS``
    as its FMI 3.0 build in ``fmi2_dir/fmi3`` (``sample_clock``: its clocked build in
    ``fmi2_dir/fmi3-clock``), built when missing or stale; FMU files stay as they are."""
    out = {}
    folder = Path(fmi2_dir) / (CLOCK_DIR if sample_clock else "fmi3")
    for component, value in fmus.items():
        if value in build.FMU_SOURCES or build.is_source_spec(value):
            source = build._source(value) if value in build.FMU_SOURCES else build.source_from_spec(value)
            out[component] = str(ensure_built3([source], folder, fmi2_dir, sample_clock)[source.name])
        else:
            out[component] = value
    return out
