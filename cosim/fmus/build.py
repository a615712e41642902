"""Build the project's FMUs: self-contained archives, one namespace of code per FMU build.

An FMU is made from one FMU class (``plant_models/belt_drive_fmu.py`` holding
``BeltDrive``, say: :mod:`cosim.fmus.sources`). The build

1. collects every module that class's module reaches through the bundled packages and
   pythonfmu's runtime (:mod:`cosim.fmus.bundle`);
2. computes a content stamp over those sources, the status shim, the export library
   and the builder (:mod:`cosim.fmus.stamp`); the FMU's GUID and the name of its code
   package, ``smnfmi_<Model>_<12 hex digits>``, derive from it;
3. copies the modules under that package in ``resources/``, their imports made relative,
   with the entry module that pythonfmu's export library loads (:mod:`cosim.fmus.bundle`);
4. imports the FMU class from that bundle (so a module the bundle lacks fails the
   build, not the user's run), writes the model description from its variable table
   (:mod:`cosim.fmus.model_description`), puts in the binaries (:mod:`cosim.fmus.binaries`)
   and zips it all with fixed timestamps: same sources, same bytes (with the same C compiler).

Inside a host the FMU's code is found through its entry module's own folder only,
never through ``sys.path``; nothing of the project, the checkout or another FMU is
imported, and two builds with different code have different package names. What the
host must provide: a CPython of the version the FMU was built with (the standard
library only).

An FMU is written to a temporary file beside its target and renamed into place. It
is stale when its GUID is not the one its sources and options give now, or when it
cannot be read; an FMU in the folder that this project did not build (its
``generationTool`` says so) is used as it is and never overwritten.
"""

from __future__ import annotations

import os
import tempfile
import time
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import cosim
from cosim.caches import JsonMemo
from cosim.files import replaced
from cosim.fmus.binaries import export_library, status_shim
from cosim.fmus.bundle import bundled_class, stage_bundle
from cosim.fmus.model_description import TOOL_NAME, finish_model_description
from cosim.fmus.sources import DEFAULT_OUT, FMU_SOURCES, FmuSource, ROOT, is_source_spec, source_from_spec
from cosim.fmus.stamp import content_stamp, fmu_guid

__all__ = ["build_fmu", "build_all", "ensure_built", "resolve_fmus", "fmu_path", "is_stale", "built_by_us"]


def fmu_path(name: str, out: Path | str = DEFAULT_OUT) -> Path:
    return Path(out) / f"{name}.fmu"


def _source(name: str | FmuSource) -> FmuSource:
    if isinstance(name, FmuSource):
        return name
    if name in FMU_SOURCES:
        return FMU_SOURCES[name]
    raise KeyError(f"unknown FMU {name!r}: known are {', '.join(FMU_SOURCES)}")


def _licenses() -> dict[str, bytes]:
    """The license texts an FMU carries: the project's and pythonfmu's (whose runtime it bundles)."""
    import importlib.metadata
    out = {}
    if (ROOT / "LICENSE").is_file():                     # the checkout; an installed copy has it in its metadata
        out["documentation/licenses/LICENSE.txt"] = (ROOT / "LICENSE").read_bytes()
    for dist_name, arcname in ((cosim.DISTRIBUTION, "LICENSE.txt"), ("pythonfmu", "pythonfmu-LICENSE.txt")):
        arcname = f"documentation/licenses/{arcname}"
        if arcname in out:
            continue
        try:
            dist = importlib.metadata.distribution(dist_name)
        except importlib.metadata.PackageNotFoundError:
            continue
        for f in dist.files or ():
            if f.name.upper().startswith(("LICENSE", "COPYING")):
                out[arcname] = Path(dist.locate_file(f)).read_bytes()
                break
    return out


def _zip_entry(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
    return info


def build_fmu(name: str | FmuSource, out: Path | str = DEFAULT_OUT) -> Path:
    """Build one FMU (a name of :data:`~cosim.fmus.sources.FMU_SOURCES`, or any
    :class:`~cosim.fmus.sources.FmuSource`) into ``out``.

    The FMU is written beside its target under a temporary name and renamed into place.
    Raises FileExistsError if the target is an FMU this project did not build (it is
    never overwritten).
    """
    import sys
    source = _source(name)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    target = fmu_path(source.name, out)
    if target.exists() and _read_identity(target) is not None and not built_by_us(target):
        raise FileExistsError(f"{target} is an FMU that this project did not build: it is kept as it is "
                              "(move it away, or build into another folder with --out)")
    shim = status_shim()
    stamp = content_stamp(source, shim is not None)
    guid = fmu_guid(stamp)
    with tempfile.TemporaryDirectory(prefix="cosim_build_") as tmp:
        resources = Path(tmp) / "resources"
        resources.mkdir()
        package = stage_bundle(source, stamp, resources)
        cls, added = bundled_class(source, resources, package)
        try:
            instance = cls(instance_name="build", resources=str(resources))
            xml = finish_model_description(instance.to_xml(), cls, guid)
        finally:
            for m in added:
                sys.modules.pop(m, None)
        files: dict[str, bytes] = {"modelDescription.xml": xml}
        for f in sorted(resources.rglob("*")):
            if f.is_file() and "__pycache__" not in f.parts:
                files[f"resources/{f.relative_to(resources).as_posix()}"] = f.read_bytes()
        export = export_library().read_bytes()
        if shim is not None:
            files[f"binaries/linux64/{source.name}.so"] = shim
            files["binaries/linux64/pythonfmu-export.so"] = export
        else:
            files[f"binaries/linux64/{source.name}.so"] = export
        files.update(_licenses())
        with replaced(target, "wb") as raw, zipfile.ZipFile(raw, "w") as z:
            for arcname in sorted(files):
                z.writestr(_zip_entry(arcname), files[arcname])
    return target


#: a file of the FMUs that builds of this project before version 0.2 wrote (their generationTool was pythonfmu's)
_EARLIER_BUILD_MARK = "resources/cosim/fmu_base.py"


#: (guid, ours) of the FMU files read, by file version (:func:`_read_identity`)
_IDENTITIES = JsonMemo("fmu_identities.json", 256)
_SETTLED_S = 2.0                        # a file changed more recently is read again at every check


def _read_identity(path: Path) -> tuple[str, bool] | None:
    """(guid, built by this project) of an FMU file (an FMI 3.0 FMU's instantiationToken as its guid);
    None if it is not a readable FMU.

    Reading it tests every entry's CRC (``zipfile.testzip``), about 10 ms an FMU; the answer for
    a readable FMU is kept in ``$XDG_CACHE_HOME/sliding-mode-neuro-fmi/fmu_identities.json`` by
    the file's path, device, inode, size, modification and change times [ns], so the next start
    reads the archive again only once the file changed. A file changed in the last 2 s is read at
    every check and not kept (a change within the clock's granularity would not show in its times).
    """
    try:
        st = os.stat(path)
    except OSError:
        return None
    key = "\0".join(map(str, (os.path.realpath(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns,
                               st.st_ctime_ns)))
    known = _IDENTITIES.get(key)
    if isinstance(known, list) and len(known) == 2 and isinstance(known[0], str) and isinstance(known[1], bool):
        return known[0], known[1]
    try:
        with zipfile.ZipFile(path) as z:
            if z.testzip() is not None:
                return None
            root = ET.fromstring(z.read("modelDescription.xml"))
            ours = root.get("generationTool", "").startswith(TOOL_NAME + " ") or _EARLIER_BUILD_MARK in z.namelist()
    except (OSError, zipfile.BadZipFile, KeyError, ET.ParseError, EOFError, ValueError):
        return None
    identity = root.get("guid") or root.get("instantiationToken", ""), ours
    if time.time_ns() - st.st_ctime_ns > _SETTLED_S * 1e9:
        _IDENTITIES.put(key, list(identity))
    return identity


def built_by_us(path: Path | str) -> bool:
    """True if the FMU file was written by this project's builder (its generationTool says so)."""
    identity = _read_identity(Path(path))
    return identity is not None and identity[1]


def is_stale(name: str | FmuSource, out: Path | str = DEFAULT_OUT) -> bool:
    """True if the FMU is missing or unreadable, or if we built it from other sources or options.

    An FMU that this project did not build is never stale: it is the user's, used as it is.
    """
    source = _source(name)
    identity = _read_identity(fmu_path(source.name, out))
    if identity is None:
        return True
    guid, ours = identity
    if not ours:
        return False
    return guid != fmu_guid(content_stamp(source))


def build_all(out: Path | str = DEFAULT_OUT, names=None) -> tuple[list[Path], list[Path]]:
    """Build every FMU (or the named ones); return (built, kept).

    ``kept`` are the files in ``out`` with a project FMU's name that this project did not
    build: they are used as they are, never overwritten.
    """
    built, kept = [], []
    for n in names or FMU_SOURCES:
        target = fmu_path(_source(n).name, out)
        if target.exists() and _read_identity(target) is not None and not built_by_us(target):
            kept.append(target)
        else:
            built.append(build_fmu(n, out))
    return built, kept


def resolve_fmus(values, out: Path | str = DEFAULT_OUT) -> dict[str, Path]:
    """``{value: FMU file}`` for an experiment's FMU values: a project FMU's name (built into ``out``
    when missing or stale) or the path of an .fmu file (used as it is).

    KeyError naming the value and what is accepted, for one that is neither.
    """
    values = list(dict.fromkeys(values))
    names = [v for v in values if v in FMU_SOURCES]
    paths: dict[str, Path] = {}
    for v in values:
        if v in FMU_SOURCES:
            continue
        if is_source_spec(v):                      # a user's FMU class: built into ``out`` when stale
            source = source_from_spec(v)
            if is_stale(source, out):
                build_fmu(source, out)
            paths[v] = fmu_path(source.name, out)
            continue
        path = Path(v)
        if path.suffix != ".fmu" or not path.is_file():
            what = ("a folder, not a file" if path.is_dir() else "no such file") if path.suffix == ".fmu" \
                else "not a project FMU"
            raise KeyError(f"unknown FMU {v!r} ({what}): give a project FMU ({', '.join(FMU_SOURCES)}) or the "
                           "path of an .fmu file")
        paths[v] = path
    built = ensure_built(names, out)
    return {v: built[v] if v in built else paths[v] for v in values}


def ensure_built(names, out: Path | str = DEFAULT_OUT) -> dict[str, Path]:
    """Build the named FMUs that are missing or stale; return their paths.

    A file ``NAME.fmu`` in ``out`` that this project did not build is used as it is.
    """
    paths = {}
    for n in names:
        if is_stale(n, out):
            build_fmu(n, out)
        paths[_source(n).name] = fmu_path(_source(n).name, out)
    return paths
