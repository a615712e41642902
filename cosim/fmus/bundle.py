"""An FMU's code bundle: every module its FMU class reaches, under a package of the build's own.

:func:`closure` follows the imports of the FMU class's module, recursively, through the bundled
packages (:meth:`cosim.fmus.sources.FmuSource.roots`: the project's, the script's own) and the
runtime modules of pythonfmu (:data:`PYTHONFMU_RUNTIME`), and collects every module they reach.
:func:`stage_bundle` copies them into ``resources/`` under :func:`package_name`, with every import
of a bundled package made relative (``from plant_models.belt_drive import X`` becomes
``from ..plant_models.belt_drive import X``; line numbers are kept), and writes the entry module
that pythonfmu's export library loads (``fmu_runtime/pythonfmu_entry.py``).
:func:`bundled_class` imports the FMU class back from the staged bundle, so a module the bundle
lacks fails the build, not the user's run.
"""

from __future__ import annotations

import ast
import contextlib
import functools
import hashlib
import importlib.util
import json
import re
from importlib.util import module_from_spec, spec_from_file_location
from pathlib import Path

from cosim.caches import cache_dir
from cosim.files import replaced
from cosim.fmus.sources import PROJECT_PACKAGES, ROOT, FmuSource

__all__ = ["PYTHONFMU_RUNTIME", "ENTRY_HELPER", "closure", "package_name", "stage_bundle", "bundled_class",
           "pythonfmu_dir", "entry_file"]

#: the pythonfmu modules an FMU runs (its builder and command line stay out)
PYTHONFMU_RUNTIME = ("fmi2slave", "enums", "variables", "logmsg", "default_experiment", "_version")
#: the module the generated entry module imports (it is bundled too)
ENTRY_HELPER = "fmu_runtime.pythonfmu_entry"


@functools.lru_cache(maxsize=None)
def pythonfmu_dir() -> Path:
    """pythonfmu's package folder, found without importing it (its builder imports much)."""
    spec = importlib.util.find_spec("pythonfmu")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError("No module named 'pythonfmu'", name="pythonfmu")
    return Path(spec.submodule_search_locations[0]).resolve()


def _module_file(module: str, roots: tuple[str, ...], root: Path = ROOT) -> Path | None:
    """The source file of a module of a bundled package (``__init__.py`` for a package)."""
    parts = module.split(".")
    if parts[0] == "pythonfmu":
        base = pythonfmu_dir()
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


def entry_file() -> Path:
    """``fmu_runtime/pythonfmu_entry.py``, found without importing fmu_runtime (which imports pythonfmu)."""
    spec = importlib.util.find_spec("fmu_runtime")
    return Path(spec.submodule_search_locations[0]) / "pythonfmu_entry.py"


def package_name(source: FmuSource, stamp: str) -> str:
    """The name of the FMU's code package in ``resources/``."""
    return f"smnfmi_{source.name}_{stamp[:12]}"


def stage_bundle(source: FmuSource, stamp: str, resources: Path) -> str:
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


def bundled_class(source: FmuSource, resources: Path, package: str):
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
