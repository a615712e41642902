"""Build the project's FMUs with pythonfmu and finish their model descriptions.

Each FMU is one script (the FMU class) plus the plain-Python modules it imports,
bundled under their package names in ``resources/``. pythonfmu writes no units,
ranges or output dependencies; :func:`finish_model_description` adds them from
the class's :class:`cosim.fmu_base.Variable` table, so other FMI tools see units,
descriptions, accepted ranges and no direct feed-through (no algebraic loop).
"""

from __future__ import annotations

import importlib
import re
import shutil
import subprocess
import sys
import tempfile
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from cosim.pythonfmu_entry import entry_module_name, entry_source

ROOT = Path(__file__).resolve().parent.parent
#: fmus/ of the source checkout (an installed copy builds into ./fmus)
DEFAULT_OUT = ROOT / "fmus" if (ROOT / "pyproject.toml").is_file() else Path.cwd() / "fmus"

__all__ = ["FmuSource", "FMU_SOURCES", "build_fmu", "build_all", "ensure_built", "fmu_path"]


ENTRY_HELPER = "cosim/pythonfmu_entry.py"


@dataclass(frozen=True)
class FmuSource:
    """An FMU's script (``package/module.py`` holding the class) and the modules it bundles.

    Every FMU also bundles ``cosim/pythonfmu_entry.py`` (its entry module's helper).
    """

    name: str
    script: str
    modules: tuple[str, ...]

    def bundled(self) -> tuple[str, ...]:
        """The modules bundled under ``resources/``, by path in the project."""
        return tuple(dict.fromkeys(self.modules + (ENTRY_HELPER,)))

    def files(self) -> list[Path]:
        return [ROOT / self.script] + [ROOT / m for m in self.bundled()] + [ROOT / "cosim" / "status_shim.c"]


FMU_SOURCES = {
    s.name: s for s in (
        FmuSource("AdalineSmc", "controller_fmu/adaline_smc_fmu.py",
                  ("controller_fmu/smc.py", "controller_fmu/sampled_shell.py", "cosim/fmu_base.py")),
        FmuSource("MadalineSmc", "controller_fmu/madaline_smc_fmu.py",
                  ("controller_fmu/smc.py", "controller_fmu/sampled_shell.py", "cosim/fmu_base.py")),
        *(FmuSource(name, f"controller_fmu/{script}.py",
                    ("controller_fmu/baselines.py", "controller_fmu/smc.py", "controller_fmu/sampled_shell.py",
                     "cosim/fmu_base.py"))
          for name, script in (("Pid", "pid_fmu"), ("BoundaryLayerSmc", "boundary_layer_smc_fmu"),
                               ("PidMimo", "pid_mimo_fmu"), ("BoundaryLayerSmcMimo", "boundary_layer_smc_mimo_fmu"))),
        FmuSource("BeltDrive", "plant_models/belt_drive_fmu.py",
                  ("plant_models/belt_drive.py", "cosim/fmu_base.py")),
        FmuSource("PiezoPair", "plant_models/piezo_pair_fmu.py",
                  ("plant_models/piezo_pair.py", "cosim/fmu_base.py")),
        FmuSource("Trajectory", "plant_models/trajectory_fmu.py",
                  ("plant_models/trajectory.py", "cosim/fmu_base.py")),
    )
}

# --- units -------------------------------------------------------------------------------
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


def finish_model_description(xml: bytes, cls) -> bytes:
    """Add units, descriptions, ranges, output dependencies and a default experiment."""
    root = ET.fromstring(xml)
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
        cs_index = list(root).index(root.find("CoSimulation"))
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


def _fmu_class(source: FmuSource):
    module = source.script[:-3].replace("/", ".")
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    return getattr(importlib.import_module(module), source.name)


def build_fmu(name: str | FmuSource, out: Path | str = DEFAULT_OUT) -> Path:
    """Build one FMU (a name of :data:`FMU_SOURCES`, or any :class:`FmuSource`) into ``out``."""
    from pythonfmu.builder import FmuBuilder

    if isinstance(name, FmuSource):
        source = name
    elif name in FMU_SOURCES:
        source = FMU_SOURCES[name]
    else:
        raise KeyError(f"unknown FMU {name!r}: known are {', '.join(FMU_SOURCES)}")
    name = source.name
    binaries = Path(FmuBuilder.build_FMU.__code__.co_filename).parent / "resources" / "binaries"
    if not binaries.is_dir():
        raise RuntimeError(f"pythonfmu was imported from {binaries.parent.parent} (an FMU's bundled copy, "
                           "without the export libraries): build the FMUs in a fresh Python process")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cls = _fmu_class(source)
    with tempfile.TemporaryDirectory(prefix="cosim_build_") as tmp:
        stage = Path(tmp)
        script = stage / Path(source.script).name
        shutil.copy2(ROOT / source.script, script)
        packages = stage / "packages"
        for module in source.bundled():
            dest = packages / module
            dest.parent.mkdir(parents=True, exist_ok=True)
            (dest.parent / "__init__.py").touch()
            shutil.copy2(ROOT / module, dest)
        # the script imports its package modules at build time too: the project is on sys.path
        built = FmuBuilder.build_FMU(
            script, dest=stage / "fmu", project_files=[p for p in packages.iterdir()],
            canGetAndSetFMUstate=True, canSerializeFMUstate=True,
        )
        target = fmu_path(name, out)
        shim = status_shim()
        linux_binary = f"binaries/linux64/{name}.so"
        script_module = script.stem
        entry = entry_module_name(script_module)
        with zipfile.ZipFile(built) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                data = zin.read(item.filename)
                if item.filename == "modelDescription.xml":
                    data = finish_model_description(data, cls)
                elif item.filename == "resources/slavemodule.txt":
                    # the export library enters through a module that imports the class (cosim/pythonfmu_entry.py)
                    if data.decode().strip() != script_module:
                        raise RuntimeError(f"pythonfmu wrote slavemodule.txt = {data!r}, expected {script_module!r}")
                    zout.writestr(f"resources/{entry}.py", entry_source(script_module, name))
                    data = entry.encode()
                elif item.filename == linux_binary and shim is not None:
                    zout.writestr("binaries/linux64/pythonfmu-export.so", data)
                    data = shim
                zout.writestr(item, data)
    return target


_SHIM: list = []


def status_shim() -> bytes | None:
    """The compiled ``cosim/status_shim.c`` (once per process), or None without a C compiler.

    The shim goes in front of pythonfmu's export library in ``binaries/linux64``: it
    turns an initialisation that logged fmi2Error into an fmi2Error status, which the
    export library cannot (it ignores what Python returns there), and reuses freed
    instances, since the export library keeps memory at every instantiation.
    """
    if not _SHIM:
        cc = shutil.which("gcc") or shutil.which("cc")
        if cc is None:
            warnings.warn("no C compiler: FMUs are built without the status shim (a refused parameter "
                          "then returns fmi2OK at initialisation and fmi2Discard at the first step)")
            _SHIM.append(None)
        else:
            with tempfile.TemporaryDirectory(prefix="cosim_shim_") as tmp:
                so = Path(tmp) / "shim.so"
                done = subprocess.run([cc, "-shared", "-fPIC", "-O2", "-Wall", "-fvisibility=hidden", "-pthread",
                                       "-o", str(so),
                                       str(Path(__file__).with_name("status_shim.c")), "-ldl"],
                                      capture_output=True, text=True)
                if done.returncode != 0:
                    raise RuntimeError(f"compiling cosim/status_shim.c failed: {done.stderr.strip()}")
                _SHIM.append(so.read_bytes())
    return _SHIM[0]


def is_stale(name: str, out: Path | str = DEFAULT_OUT) -> bool:
    """True if the FMU is missing or older than one of its source files."""
    target = fmu_path(name, out)
    if not target.exists():
        return True
    built = target.stat().st_mtime
    return any(f.stat().st_mtime > built for f in FMU_SOURCES[name].files())


def build_all(out: Path | str = DEFAULT_OUT, names=None) -> list[Path]:
    """Build every FMU (or the named ones)."""
    return [build_fmu(n, out) for n in (names or FMU_SOURCES)]


def ensure_built(names, out: Path | str = DEFAULT_OUT) -> dict[str, Path]:
    """Build the named FMUs that are missing or stale; return their paths."""
    paths = {}
    for n in names:
        if is_stale(n, out):
            build_fmu(n, out)
        paths[n] = fmu_path(n, out)
    return paths
