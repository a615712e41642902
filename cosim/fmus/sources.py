"""The FMUs the project builds, and where: an FMU's class and module (:class:`FmuSource`), the
project's own FMUs (:data:`FMU_SOURCES`), a user's FMU class given as ``PATH.py:CLASS``.

:data:`ROOT` is the project's root (the source checkout, or site-packages for an installed copy);
:data:`DEFAULT_OUT` is the folder the FMUs are built into.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

#: the project's root: the folder holding cosim/ and the packages an FMU bundles
ROOT = Path(__file__).resolve().parents[2]
#: fmus/ of the source checkout (an installed copy builds into ./fmus)
DEFAULT_OUT = ROOT / "fmus" if (ROOT / "pyproject.toml").is_file() else Path.cwd() / "fmus"

__all__ = ["ROOT", "DEFAULT_OUT", "PROJECT_PACKAGES", "FmuSource", "source_from_spec", "is_source_spec", "FMU_SOURCES"]

#: the project's packages whose modules an FMU may import; they are bundled, never shared
PROJECT_PACKAGES = ("controller_fmu", "plant_models", "fmu_runtime")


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
