"""Build the project's FMUs: self-contained archives, one namespace of code per FMU build.

An FMU is made from one FMU class (``plant_models/belt_drive_fmu.py`` holding
``BeltDrive``, say). The build

1. follows the imports of that module, recursively, through the project's packages
   (:data:`PROJECT_PACKAGES`, plus the script's own) and the runtime modules of
   pythonfmu, and collects every module they reach (:func:`closure`);
2. computes a content stamp over those sources, the status shim, the export library
   and this builder (:func:`content_stamp`); the FMU's GUID and the name of its code
   package, ``smnfmi_<Model>_<12 hex digits>``, derive from it;
3. copies the modules under that package in ``resources/``, with every import of a
   bundled package made relative (``from plant_models.belt_drive import X`` becomes
   ``from ..plant_models.belt_drive import X``; line numbers are kept), and writes the
   entry module that pythonfmu's export library loads (``fmu_runtime/pythonfmu_entry.py``);
4. imports the FMU class from that bundle (so a module the bundle lacks fails the
   build, not the user's run), writes the model description from its variable table
   (units, ranges, output dependencies, version, author, license) and zips it all
   with fixed timestamps: same sources, same bytes (with the same C compiler).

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

import ast
import contextlib
import functools
import hashlib
import importlib.util
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
import uuid
import warnings
import zipfile
from dataclasses import dataclass
from importlib.util import module_from_spec, spec_from_file_location
from pathlib import Path
from xml.etree import ElementTree as ET

import cosim
from cosim.caches import JsonMemo, cache_dir
from cosim.files import replaced

ROOT = Path(__file__).resolve().parents[2]
#: fmus/ of the source checkout (an installed copy builds into ./fmus)
DEFAULT_OUT = ROOT / "fmus" if (ROOT / "pyproject.toml").is_file() else Path.cwd() / "fmus"

__all__ = ["FmuSource", "source_from_spec", "is_source_spec", "FMU_SOURCES", "PROJECT_PACKAGES", "GENERATION_TOOL", "build_fmu", "build_all",
           "ensure_built", "resolve_fmus", "fmu_path", "is_stale", "closure", "content_stamp", "fmu_guid", "built_by_us"]

#: the project's packages whose modules an FMU may import; they are bundled, never shared
PROJECT_PACKAGES = ("controller_fmu", "plant_models", "fmu_runtime")
#: the generationTool of every FMU this builder writes (its prefix marks the FMU as ours)
TOOL_NAME = "sliding-mode-neuro-fmi"
GENERATION_TOOL = f"{TOOL_NAME} {cosim.__version__} (cosim build, pythonfmu 0.7)"
AUTHOR = "The sliding-mode-neuro-fmi authors"
LICENSE = "MIT"
COPYRIGHT = "Copyright (c) 2026 The sliding-mode-neuro-fmi authors"
#: the pythonfmu modules an FMU runs (its builder and command line stay out)
PYTHONFMU_RUNTIME = ("fmi2slave", "enums", "variables", "logmsg", "default_experiment", "_version")
#: the module the generated entry module imports (it is bundled too)
ENTRY_HELPER = "fmu_runtime.pythonfmu_entry"
SHIM_SOURCE = ROOT / "fmu_runtime" / "status_shim.c"
_STAMP_FORMAT = "smnfmi-build-2"


@dataclass(frozen=True)
class FmuSource:
    """An FMU: its model name (the FMU class) and the module file that defines the class.

    ``script`` is a path relative to ``root`` (the project's root by default), inside
    one of :data:`PROJECT_PACKAGES` or another package folder of the root (``tests/``).
    The bundled modules are read from ``root`` too.
    """

    name: str
    script: str
    root: Path = ROOT

    @property
    def module(self) -> str:
        """The dotted module name of the script (``plant_models.belt_drive_fmu``)."""
        return self.script[:-3].replace("/", ".")

    def roots(self) -> tuple[str, ...]:
        """The top-level packages whose modules are bundled: the project's, the script's own and, for a
        folder outside the project, every module and package of that folder (what the script imports
        of them is bundled)."""
        local: tuple[str, ...] = ()
        if Path(self.root).resolve() != ROOT:
            local = tuple(sorted({p.stem for p in Path(self.root).glob("*.py") if p.stem.isidentifier()}
                                 | {p.parent.name for p in Path(self.root).glob("*/__init__.py")
                                    if p.parent.name.isidentifier()}))
        return tuple(dict.fromkeys(PROJECT_PACKAGES + (self.module.split(".")[0],) + local))


def source_from_spec(spec: str | os.PathLike, base: Path | None = None) -> FmuSource:
    """The :class:`FmuSource` of ``"PATH.py:CLASS"`` (a user's FMU class in a module of their own folder,
    relative to ``base`` or the current folder); ValueError saying what is accepted."""
    text = str(spec)
    path_text, sep, cls = text.rpartition(":")
    if not sep or not path_text.endswith(".py") or not cls.isidentifier():
        raise ValueError(f"{text!r}: give the FMU class as PATH.py:CLASS, e.g. stage_fmu.py:Stage")
    path = Path(path_text).expanduser()
    if not path.is_absolute():
        path = (base or Path.cwd()) / path
    if not path.is_file():
        raise ValueError(f"{text!r}: no such file {str(path)!r}")
    if not path.stem.isidentifier():
        raise ValueError(f"{text!r}: the module name {path.stem!r} is not a Python identifier")
    return FmuSource(cls, path.name, root=path.parent.resolve())


def is_source_spec(value: str) -> bool:
    """True for an experiment's component value that names an FMU class to build (``PATH.py:CLASS``)."""
    path, sep, cls = str(value).rpartition(":")
    return bool(sep) and path.endswith(".py") and cls.isidentifier()


FMU_SOURCES = {
    s.name: s for s in (
        FmuSource("AdalineSmc", "controller_fmu/adaline_smc_fmu.py"),
        FmuSource("MadalineSmc", "controller_fmu/madaline_smc_fmu.py"),
        FmuSource("Pid", "controller_fmu/pid_fmu.py"),
        FmuSource("BoundaryLayerSmc", "controller_fmu/boundary_layer_smc_fmu.py"),
        FmuSource("PidMimo", "controller_fmu/pid_mimo_fmu.py"),
        FmuSource("BoundaryLayerSmcMimo", "controller_fmu/boundary_layer_smc_mimo_fmu.py"),
        FmuSource("BeltDrive", "plant_models/belt_drive_fmu.py"),
        FmuSource("PiezoPair", "plant_models/piezo_pair_fmu.py"),
        FmuSource("Trajectory", "plant_models/trajectory_fmu.py"),
    )
}


# --- what an FMU carries ----------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def _pythonfmu_dir() -> Path:
    """pythonfmu's package folder, found without importing it (its builder imports much)."""
    spec = importlib.util.find_spec("pythonfmu")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError("No module named 'pythonfmu'", name="pythonfmu")
    return Path(spec.submodule_search_locations[0]).resolve()


def _module_file(module: str, roots: tuple[str, ...], root: Path = ROOT) -> Path | None:
    """The source file of a module of a bundled package (``__init__.py`` for a package)."""
    parts = module.split(".")
    if parts[0] == "pythonfmu":
        base = _pythonfmu_dir()
        if len(parts) == 1:
            return base / "__init__.py"
        path = base.joinpath(*parts[1:])
    elif parts[0] in roots:
        path = _package_root(parts[0], root).joinpath(*parts)
    else:
        return None
    if path.with_suffix(".py").is_file():
        return path.with_suffix(".py")
    if (path / "__init__.py").is_file():
        return path / "__init__.py"
    return None


def _package_root(top: str, root: Path) -> Path:
    """Where the modules of the top-level package ``top`` are read: ``root``, or for a project package
    that ``root`` (a user's folder) does not hold, the project's own copy (the checkout or site-packages)."""
    if top in PROJECT_PACKAGES and not (Path(root) / top / "__init__.py").is_file():
        return ROOT
    return Path(root)


def _is_package(module: str, roots, root: Path = ROOT) -> bool:
    f = _module_file(module, roots, root)
    return f is not None and f.name == "__init__.py"


def _imports(module: str, source: str, roots, root: Path = ROOT) -> list[tuple[ast.ImportFrom, str]]:
    """The ``from`` imports of bundled modules in ``source`` with the absolute module each names.

    Raises ValueError for a plain ``import`` of a bundled package (its binding cannot be
    made relative) and for a relative import that leaves the bundled packages.
    """
    tree = ast.parse(source, filename=module)
    package = module if _is_package(module, roots, root) else module.rpartition(".")[0]
    found = []
    bundled = set(roots) | {"pythonfmu"}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in bundled:
                    raise ValueError(f"{module}, line {node.lineno}: 'import {alias.name}': an FMU's code imports "
                                     "bundled modules with 'from ... import ...'")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                if node.level - 1 >= len(base):
                    raise ValueError(f"{module}, line {node.lineno}: relative import beyond the package")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] in bundled:
                found.append((node, target))
    return found


def closure(source: FmuSource) -> dict[str, Path]:
    """Every module the FMU class's module reaches through bundled imports: dotted name -> file.

    Parent packages are included (their ``__init__.py``); pythonfmu contributes its
    runtime modules only (:data:`PYTHONFMU_RUNTIME`), under a package ``__init__`` of
    the bundle's own.
    """
    roots = source.roots()
    found: dict[str, Path] = {}
    queue = [source.module, ENTRY_HELPER]   # the entry module imports reentered() from the helper
    while queue:
        module = queue.pop()
        if module in found:
            continue
        path = _module_file(module, roots, source.root)
        if path is None:
            raise ValueError(f"{source.name}: module {module} is imported but has no source file in the project "
                             "or pythonfmu")
        if module.split(".")[0] == "pythonfmu" and module != "pythonfmu" and \
                module.split(".")[1] not in PYTHONFMU_RUNTIME:
            raise ValueError(f"{source.name}: pythonfmu.{module.split('.')[1]} is not part of pythonfmu's runtime "
                             f"({', '.join(PYTHONFMU_RUNTIME)})")
        found[module] = path
        parts = module.split(".")
        queue.extend(".".join(parts[:i]) for i in range(1, len(parts)))   # parent packages
        if module == "pythonfmu":
            continue                                                       # replaced, not read
        queue.extend(_reached(module, path, roots, source.root))
    return dict(sorted(found.items()))


_REACHED: dict = {}


def _reached(module: str, path: Path, roots, root: Path) -> list[str]:
    """The bundled modules that ``module``'s imports name (memoised per file version in this process)."""
    st = path.stat()
    key = (module, str(path), st.st_mtime_ns, st.st_size, roots, str(root))
    if key not in _REACHED:
        out = []
        for target, names in _bundled_imports(module, path, roots, root):
            out.append(target)
            for name in names:                                             # from package import submodule
                if _module_file(f"{target}.{name}", roots, root) is not None and \
                        _is_package(target, roots, root):
                    out.append(f"{target}.{name}")
        _REACHED[key] = out
    return _REACHED[key]


_IMPORTS_MEMO: list[dict] = []          # the memo file's table, once read in this process
_IMPORTS_MEMO_SIZE = 4096               # its most entries (the oldest are dropped)


def _bundled_imports(module: str, path: Path, roots, root: Path) -> list[tuple[str, list[str]]]:
    """``(module, imported names)`` of each ``from`` import of a bundled module in ``module``'s
    source (:func:`_imports`), memoised across processes by the SHA-256 of the source, the module's
    name and its roots in ``$XDG_CACHE_HOME/sliding-mode-neuro-fmi/imports.json`` (parsing every
    module an FMU bundles costs about 0.1 s at each start)."""
    data = path.read_bytes()
    key = hashlib.sha256("\0".join([module, str(path.name == "__init__.py"), *roots, ""]).encode()
                         + data).hexdigest()
    if not _IMPORTS_MEMO:
        try:
            _IMPORTS_MEMO.append(dict(json.loads((cache_dir() / "imports.json").read_text())))
        except (OSError, ValueError, TypeError):
            _IMPORTS_MEMO.append({})
    memo = _IMPORTS_MEMO[0]
    if key not in memo:
        memo[key] = [(target, [a.name for a in node.names])
                     for node, target in _imports(module, data.decode("utf-8"), roots, root)]
        while len(memo) > _IMPORTS_MEMO_SIZE:
            del memo[next(iter(memo))]
        with contextlib.suppress(OSError):
            cache_dir().mkdir(parents=True, exist_ok=True)
            with replaced(cache_dir() / "imports.json", "w") as f:
                json.dump(memo, f)
    return memo[key]


def _relative_source(module: str, source: str, roots, is_package: bool, root: Path = ROOT) -> str:
    """``source`` with every absolute import of a bundled module made relative to the bundle's root."""
    lines = source.splitlines(keepends=True)
    depth = len(module.split(".")) + (1 if is_package else 0)
    edits = []
    for node, _target in _imports(module, source, roots, root):
        if node.level == 0:
            edits.append((node.lineno - 1, node.col_offset, node.module))
    for line, col, name in sorted(edits, reverse=True):
        text = lines[line]
        match = re.compile(r"from\s+" + re.escape(name) + r"\b").match(text, col)
        if match is None:
            raise ValueError(f"{module}, line {line + 1}: cannot rewrite the import of {name}")
        lines[line] = text[:col] + "from " + "." * depth + name + text[match.end():]
    out = "".join(lines)
    compile(out, module, "exec")
    return out


def _bundle_init(source: FmuSource, stamp: str) -> str:
    return (f'"""The code of the FMU {source.name}, build {stamp[:12]} (cosim build).\n\n'
            f"Every module the FMU class {source.module}.{source.name} imports from the project and from\n"
            "pythonfmu's runtime, with the imports made relative to this package: it shares nothing with\n"
            'the host\'s packages or another FMU."""\n')


def _pythonfmu_init() -> str:
    return ('"""pythonfmu 0.7\'s runtime modules, as this FMU carries them (MIT License, '
            'documentation/licenses/pythonfmu-LICENSE.txt)."""\n')


def _export_library() -> Path:
    return _pythonfmu_dir() / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"


def _entry_file() -> Path:
    """``fmu_runtime/pythonfmu_entry.py``, found without importing fmu_runtime (which imports pythonfmu)."""
    spec = importlib.util.find_spec("fmu_runtime")
    return Path(spec.submodule_search_locations[0]) / "pythonfmu_entry.py"


def content_stamp(source: FmuSource, shim: bool | None = None) -> str:
    """SHA-256 (hex) of what makes the FMU: its modules, the shim, the export library, this builder.

    ``shim`` says whether the status shim goes in (default: whether a C compiler is there).
    """
    if shim is None:
        shim = _compiler() is not None
    h = hashlib.sha256()

    def add(label: str, data: bytes) -> None:
        h.update(f"{label}\0{len(data)}\0".encode())
        h.update(data)

    add("format", _STAMP_FORMAT.encode())
    add("model", f"{source.name} {source.module} {cosim.__version__}".encode())
    for module, path in closure(source).items():
        add(f"module {module}", b"" if module == "pythonfmu" else path.read_bytes())
    add("export library", _export_library().read_bytes())
    add("shim", SHIM_SOURCE.read_bytes() if shim else b"none")
    add("builder", Path(__file__).read_bytes())
    add("entry", _entry_file().read_bytes())
    return h.hexdigest()


def fmu_guid(stamp: str) -> str:
    """The GUID of an FMU build: a name-based UUID of its content stamp."""
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"urn:smnfmi:{stamp}")) + "}"


def package_name(source: FmuSource, stamp: str) -> str:
    """The name of the FMU's code package in ``resources/``."""
    return f"smnfmi_{source.name}_{stamp[:12]}"


# --- model description -------------------------------------------------------------------
_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_DERIVED = {
    "N": {"kg": 1, "m": 1, "s": -2},
    "Hz": {"s": -1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "F": {"kg": -1, "m": -2, "s": 4, "A": 2},
    "1": {},
}


def _unit_exponents(unit: str) -> dict[str, int]:
    """SI base-unit exponents of a unit string such as ``m/(A.s2)`` or ``N.m.s/rad``."""
    num, _, den = unit.partition("/")
    out: dict[str, int] = {}
    for part, sign in ((num, 1), (den, -1)):
        for token in part.strip("()").split("."):
            if not token:
                continue
            match = re.fullmatch(r"([A-Za-z]+|1)(-?\d*)", token)
            if not match:
                raise ValueError(f"unit {unit!r}: cannot read {token!r}")
            sym, exp = match.group(1), int(match.group(2) or 1)
            if sym in _BASE:
                parts = {sym: 1}
            elif sym in _DERIVED:
                parts = _DERIVED[sym]
            else:
                raise ValueError(f"unit {unit!r}: unknown symbol {sym!r}")
            for base, e in parts.items():
                out[base] = out.get(base, 0) + sign * exp * e
    return {k: v for k, v in out.items() if v}


def finish_model_description(root: ET.Element, cls, guid: str) -> bytes:
    """Add units, descriptions, ranges, output dependencies, identity and a default experiment."""
    root.set("guid", guid)
    root.set("generationTool", GENERATION_TOOL)
    root.attrib.pop("generationDateAndTime", None)       # the same sources give the same FMU
    if os.environ.get("SOURCE_DATE_EPOCH", "").isdigit():
        import datetime
        when = datetime.datetime.fromtimestamp(int(os.environ["SOURCE_DATE_EPOCH"]), datetime.timezone.utc)
        root.set("generationDateAndTime", when.strftime("%Y-%m-%dT%H:%M:%SZ"))
    for key, value in (("version", cosim.__version__), ("author", AUTHOR), ("license", LICENSE),
                       ("copyright", COPYRIGHT)):
        root.set(key, value)
    cs = root.find("CoSimulation")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    rows = {v.name: v for v in cls.variables}
    units: set[str] = set()
    for sv in root.iter("ScalarVariable"):
        row = rows.get(sv.get("name"))
        if row is None:
            continue
        if row.description:
            sv.set("description", row.description)
        real = sv.find("Real")
        if real is not None:
            if row.unit:
                real.set("unit", row.unit)
                units.add(row.unit)
            if row.min is not None:
                real.set("min", repr(float(row.min)))
            if row.max is not None:
                real.set("max", repr(float(row.max)))
        integer = sv.find("Integer")
        if integer is not None:
            if row.min is not None:
                integer.set("min", str(int(row.min)))
            if row.max is not None:
                integer.set("max", str(int(row.max)))
    if units:
        unit_defs = ET.Element("UnitDefinitions")
        for unit in sorted(units):
            u = ET.SubElement(unit_defs, "Unit", name=unit)
            ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in _unit_exponents(unit).items()})
        cs_index = list(root).index(cs)
        root.insert(cs_index + 1, unit_defs)
    outputs = root.find("ModelStructure/Outputs")
    if outputs is not None:
        for unknown in outputs:
            unknown.set("dependencies", cls.output_dependencies)
    if root.find("DefaultExperiment") is None:
        de = ET.Element("DefaultExperiment", startTime="0.0", stepSize="0.0001")
        root.insert(list(root).index(root.find("ModelVariables")), de)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


# --- building ----------------------------------------------------------------------------
def fmu_path(name: str, out: Path | str = DEFAULT_OUT) -> Path:
    return Path(out) / f"{name}.fmu"


def _source(name: str | FmuSource) -> FmuSource:
    if isinstance(name, FmuSource):
        return name
    if name in FMU_SOURCES:
        return FMU_SOURCES[name]
    raise KeyError(f"unknown FMU {name!r}: known are {', '.join(FMU_SOURCES)}")


def _stage(source: FmuSource, stamp: str, resources: Path) -> str:
    """Write the FMU's code package and entry module into ``resources``; return the package name."""
    package = package_name(source, stamp)
    roots = source.roots()
    base = resources / package
    for module, path in closure(source).items():
        parts = module.split(".")
        is_package = path.name == "__init__.py"
        dest = base.joinpath(*parts, "__init__.py") if is_package else base.joinpath(*parts[:-1], parts[-1] + ".py")
        dest.parent.mkdir(parents=True, exist_ok=True)
        if module == "pythonfmu":
            text = _pythonfmu_init()
        else:
            text = _relative_source(module, path.read_text(encoding="utf-8"), roots, is_package, source.root)
        dest.write_text(text, encoding="utf-8")
    for folder in [base, *(p for p in base.rglob("*") if p.is_dir())]:
        init = folder / "__init__.py"
        if not init.exists():
            init.write_text("")
    (base / "__init__.py").write_text(_bundle_init(source, stamp))
    from fmu_runtime.pythonfmu_entry import entry_module_name, entry_source   # (imports pythonfmu)

    entry = entry_module_name(package)
    (resources / f"{entry}.py").write_text(entry_source(package, source.module, source.name))
    (resources / "slavemodule.txt").write_text(entry)
    return package


def _bundled_class(source: FmuSource, resources: Path, package: str):
    """The FMU class imported from the staged bundle, and the names it put into sys.modules."""
    import sys
    before = set(sys.modules)
    spec = spec_from_file_location(package, resources / package / "__init__.py",
                                   submodule_search_locations=[str(resources / package)])
    module = module_from_spec(spec)
    sys.modules[package] = module
    try:
        spec.loader.exec_module(module)
        import importlib
        bundled = importlib.import_module(f"{package}.{source.module}")
        if not hasattr(bundled, source.name):
            raise RuntimeError(f"{source.script} defines no class {source.name!r}")
        cls = getattr(bundled, source.name)
    except Exception as exc:
        raise RuntimeError(f"{source.name}: the FMU's bundled code does not import: {exc}") from exc
    finally:
        added = set(sys.modules) - before
    if not (isinstance(cls, type) and any(c.__name__ == "FmuShell" for c in cls.__mro__)):
        for m in added:
            sys.modules.pop(m, None)
        raise RuntimeError(f"{source.name} in {source.script} is not an FMU class: derive it from "
                           "fmu_runtime.FmuShell (docs/tutorials/your-own-plant.md)")
    return cls, added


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
    """Build one FMU (a name of :data:`FMU_SOURCES`, or any :class:`FmuSource`) into ``out``.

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
        package = _stage(source, stamp, resources)
        cls, added = _bundled_class(source, resources, package)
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
        export = _export_library().read_bytes()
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


_SHIM: list = []


def _compiler() -> str | None:
    return shutil.which("gcc") or shutil.which("cc")


def status_shim() -> bytes | None:
    """The compiled ``fmu_runtime/status_shim.c`` (once per process), or None without a C compiler.

    The shim goes in front of pythonfmu's export library in ``binaries/linux64``: it
    gives the statuses pythonfmu cannot (an initialisation that logged an error is
    fmi2Error), enforces the FMI call order, checks handles, and reuses freed
    instances, since the export library keeps memory at every instantiation.
    """
    if not _SHIM:
        cc = _compiler()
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


#: a file of the FMUs that builds of this project before version 0.2 wrote (their generationTool was pythonfmu's)
_EARLIER_BUILD_MARK = "resources/cosim/fmu_base.py"


#: (guid, ours) of the FMU files read, by file version (:func:`_read_identity`)
_IDENTITIES = JsonMemo("fmu_identities.json", 256)
_SETTLED_S = 2.0                        # a file changed more recently is read again at every check


def _read_identity(path: Path) -> tuple[str, bool] | None:
    """(guid, built by this project) of an FMU file; None if it is not a readable FMU.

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
    identity = root.get("guid", ""), ours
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
