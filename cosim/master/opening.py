"""Opening an FMU file: checked, extracted once into the FMU cache and reused, its library shared.

Also what pythonfmu's FMUs need of a host (:func:`_pythonfmu_problem`) and the exit-time guard
against its export library's finaliser (:func:`_skip_native_finalisers_at_exit`).
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import json
import logging
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from cosim.archives import check_archive
from cosim.errors import ConfigurationError
from cosim.files import replaced
from cosim.leftovers import owned_tempdir, remove_dead_tempdirs

_LOG = logging.getLogger(__name__)


def _skip_native_finalisers_at_exit() -> None:
    """End this process with ``_exit`` once Python has finalised itself.

    pythonfmu 0.7's export library has an exit-time finaliser that reads memory the
    C++ runtime freed before it; with several copies of the library loaded (one per
    FMU file a host extracts: libcosim, fmpy, ours) that corrupts the heap and the
    process aborts after its work is done. Registered with glibc's ``on_exit``, the
    C function ``_exit`` runs after Python's finalisation (stdout and stderr are
    flushed, Python's atexit handlers have run) and before the libraries' finalisers,
    with the process's exit status. Only the native libraries' exit-time finalisers
    are skipped. Linux/glibc only; elsewhere nothing is registered.
    """
    try:
        libc = ctypes.CDLL(None)
        on_exit, _exit = libc.on_exit, libc._exit
    except (OSError, AttributeError):                  # pragma: no cover - not glibc
        return
    on_exit.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    on_exit(ctypes.cast(_exit, ctypes.c_void_p), None)   # called as _exit(status, arg): status in the first register


if sys.platform.startswith("linux"):
    _skip_native_finalisers_at_exit()

class FMU2TypedSlave(FMU2Slave):
    """fmpy's FMU2Slave, its FMI functions typed from a table made once per process.

    fmpy types the functions of every new FMU2Slave from the signatures of its methods
    (``inspect.signature`` of each, 3-4 ms an FMU, at every instantiation of a run); the types
    are those of the class, the same for every FMU, so here they are read once and then given to
    each FMU's functions as fmpy gives them (``argnames``, ``argtypes``, ``restype``). The class
    name starts with FMU2: fmpy picks the FMI version's functions by it.
    """

    _types: list[tuple[str, list, list, Any]] = []

    def _loadFunctions(self) -> None:
        if not FMU2TypedSlave._types:
            super()._loadFunctions()
            FMU2TypedSlave._types = [(name, f.argnames, f.argtypes, f.restype)
                                     for name, f in self._functions.items()]
            return
        for name, argnames, argtypes, restype in FMU2TypedSlave._types:
            f = getattr(self.dll, name)
            f.argnames, f.argtypes, f.restype = argnames, argtypes, restype
            self._functions[name] = f


_EXTRACTED: dict[tuple, tuple[str, Any]] = {}   # (path, mtime, size, inode) -> (unzip folder, model description)
_EXTRACT_ROOT: list[str] = []                   # this process's own folder, where the FMU cache cannot be written
_MANIFEST = ".cosim-extracted.json"             # in a cache folder: its files' sizes and times, its library's sha256
_KEPT_MD = ".cosim-model-description-{}.pickle"  # in a cache folder: fmpy's model description, by fmpy version


def _open_fmu(name: str, path: Path):
    """Model description and unzip folder of an FMU file, extracted once and reused.

    The folder is the FMU cache's (:data:`cosim.caches.FMU_CACHE`,
    ``$XDG_CACHE_HOME/sliding-mode-neuro-fmi/fmus/SHA256``, named by the SHA-256 of the FMU
    file, kept to ``$COSIM_FMU_CACHE_MB``): a rebuilt FMU file is extracted anew, a copy of one
    reuses its folder. An FMU is extracted into a temporary folder beside and renamed into
    place, so processes extracting it at once each see a whole folder; a folder whose files
    were changed since (sizes and times against its manifest) is extracted again. Where the
    cache cannot be written, the FMU is extracted into ``cosim_fmus_PID_...`` in the temporary
    folder, removed at exit, and by the next process after a kill (:mod:`cosim.leftovers`).

    A pythonfmu FMU's library must stay loaded while Python objects it made are alive
    (unloading it crashes the garbage collector later), so in one process every instance of
    the same file shares one unzip folder and one loaded library.

    Refused with ConfigurationError: an archive with an entry outside its folder
    (:func:`cosim.archives.check_archive`, before extracting), and a pythonfmu FMU whose
    ``resources/slavemodule.txt`` names no module there (:func:`_pythonfmu_problem`).
    """
    if not path.is_file():
        raise ConfigurationError(f"{name}: FMU file {str(path)!r} does not exist")
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size, st.st_ino)
    if key not in _EXTRACTED:
        from cosim.caches import FMU_CACHE
        FMU_CACHE.limit()                                     # a bad $COSIM_FMU_CACHE_MB is refused at once
        digest = _file_sha256(path)
        cached = _cached_folder(digest)
        if cached is not None:                  # validated when it was extracted: the same bytes
            unzip, library = cached
            md = _kept_model_description(name, path, Path(unzip))
            _share_library(_library(Path(unzip), md.coSimulation.modelIdentifier), library, own=False)
        else:
            check_archive(path, kind="FMU", label=f"{name}: ")   # no '..', absolute or link entries
            md = _model_description(name, path)
            unzip = _extract_into_cache(name, path, md, digest)
            if unzip is None:
                unzip = _extract_privately(name, path, md)
        _EXTRACTED[key] = (unzip, md)
    return _EXTRACTED[key]


def _file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(2**20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _model_description(name: str, path: Path, validate: bool = True):
    """fmpy's model description of an FMU file, with a co-simulation interface, or ConfigurationError.

    ``validate``: check it against the FMI schema (fmpy's check, about 40 ms an FMU).
    """
    try:
        md = read_model_description(str(path), validate=validate)
    except Exception as exc:
        raise ConfigurationError(f"{name}: {str(path)!r} is not a readable FMU: {exc}") from exc
    if md.coSimulation is None:
        raise ConfigurationError(f"{name}: {str(path)!r} has no co-simulation interface")
    return md


def _kept_model_description(name: str, path: Path, folder: Path):
    """The model description of an FMU whose cache folder ``folder`` holds it: read from the file once
    (:func:`_model_description`, validated when it was extracted) and kept in the folder as a pickle
    for the fmpy version that read it (a millisecond to load, against 5-10 ms to parse the XML)."""
    import pickle

    import fmpy
    from fmpy.model_description import ModelDescription

    kept = folder / _KEPT_MD.format(fmpy.__version__)
    try:
        with open(kept, "rb") as f:
            md = pickle.load(f)
        if isinstance(md, ModelDescription) and md.coSimulation is not None:
            return md
    except Exception:                   # none yet, or unreadable: read the FMU's own
        pass
    md = _model_description(name, path, validate=False)
    try:
        with replaced(kept, "wb") as f:
            pickle.dump(md, f, protocol=pickle.HIGHEST_PROTOCOL)
    except (OSError, pickle.PicklingError, TypeError, AttributeError):
        pass
    return md


def _kept_file(rel: str) -> bool:
    """True for a kept model description in a cache folder, or one being written (the folder's own)."""
    return "/" not in rel and rel.lstrip(".").startswith("cosim-model-description-") \
        and rel.endswith((".pickle", ".partial"))


def _files_of(folder: Path) -> dict[str, list[int]]:
    """``{relative path: [size, mtime_ns]}`` of every file and link in ``folder``, but Python's
    ``__pycache__`` folders (written there by the FMU's imports), the manifest and the kept model
    description."""
    out = {}
    for parent, dirs, files in os.walk(folder):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        for f in files + [d for d in dirs if os.path.islink(os.path.join(parent, d))]:
            full = os.path.join(parent, f)
            rel = os.path.relpath(full, folder)
            if rel != _MANIFEST and not _kept_file(rel):
                st = os.lstat(full)
                out[rel] = [st.st_size, st.st_mtime_ns]
    return out


def _cached_folder(digest: str) -> tuple[str, str | None] | None:
    """The FMU cache's folder of an FMU file of this SHA-256, held, and its binary's SHA-256, if it
    is there as extracted; else None. A folder whose files were changed since it was extracted is
    removed (unless another process holds it)."""
    from cosim.caches import FMU_CACHE, release

    folder = FMU_CACHE.root / digest
    try:
        if not FMU_CACHE.hold(folder):
            return None
    except OSError:
        return None
    try:
        manifest = json.loads((folder / _MANIFEST).read_text())
        intact = manifest["files"] == _files_of(folder)
    except (OSError, ValueError, KeyError, TypeError):
        intact = False
    if not intact:
        _LOG.info("%s was changed since it was extracted: extracting its FMU again", folder)
        release(folder)
        FMU_CACHE.remove(folder)
        return None
    return str(folder), manifest.get("library")


def _extract_into_cache(name: str, path: Path, md, digest: str) -> str | None:
    """Extract an FMU file into the FMU cache (a temporary folder there, renamed into place) and
    hold its folder; None if the cache cannot be written. ConfigurationError for an FMU that cannot
    be extracted or run (the temporary folder is removed)."""
    from cosim.caches import FMU_CACHE

    root = FMU_CACHE.root
    try:
        root.mkdir(parents=True, exist_ok=True)
        tmp = tempfile.mkdtemp(prefix=f".extract-{os.getpid()}-", dir=root)
    except OSError:
        return None
    try:
        _extract(name, path, md, tmp)
        library = _link_library(root, Path(tmp), md.coSimulation.modelIdentifier)
        (Path(tmp) / _MANIFEST).write_text(json.dumps({"fmu": str(path), "library": library,
                                                      "files": _files_of(Path(tmp))}))
        try:
            os.rename(tmp, root / digest)
        except OSError:                       # another process put it there first
            pass
    except OSError:
        return None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    cached = _cached_folder(digest)
    FMU_CACHE.trim()
    if cached is None:
        return None
    _share_library(_library(Path(cached[0]), md.coSimulation.modelIdentifier), library, own=False)
    return cached[0]


def _extract_privately(name: str, path: Path, md) -> str:
    """Extract an FMU file into this process's own temporary folder (removed at exit)."""
    if not _EXTRACT_ROOT:
        remove_dead_tempdirs("cosim_fmus_")               # what killed processes left
        _EXTRACT_ROOT.append(owned_tempdir("cosim_fmus_"))
        atexit.register(shutil.rmtree, _EXTRACT_ROOT[0], True)
    unzip = os.path.join(_EXTRACT_ROOT[0], f"{len(_EXTRACTED)}_{path.stem}")
    try:
        _extract(name, path, md, unzip)
    except BaseException:
        shutil.rmtree(unzip, ignore_errors=True)
        raise
    lib = _library(Path(unzip), md.coSimulation.modelIdentifier)
    _share_library(lib, _file_sha256(lib) if lib.is_file() else None, own=True)
    return unzip


def _extract(name: str, path: Path, md, unzip: str) -> None:
    """Unzip an FMU file into ``unzip`` and check that pythonfmu's export library can run it."""
    try:
        extract(str(path), unzipdir=unzip)
    except Exception as exc:
        raise ConfigurationError(f"{name}: {str(path)!r} is not a readable FMU: {exc}") from exc
    problem = _pythonfmu_problem(Path(unzip))
    if problem:
        raise ConfigurationError(f"{name}: {str(path)!r} {problem}")


def _is_pythonfmu(unzip: Path) -> bool:
    """The extracted FMU is a pythonfmu FMU (its export library, or the module file it reads)."""
    return (unzip / "binaries" / "linux64" / "pythonfmu-export.so").is_file() or \
        (unzip / "resources" / "slavemodule.txt").exists()


def _pythonfmu_problem(unzip: Path) -> str | None:
    """What keeps pythonfmu's export library from finding an extracted FMU's Python class, or None.

    An FMU that declares itself a pythonfmu FMU (``binaries/linux64/pythonfmu-export.so``
    or ``resources/slavemodule.txt``) needs ``resources/slavemodule.txt`` whose first line
    names a module ``resources/NAME.py``: without it the export library crashes the process.
    """
    resources = unzip / "resources"
    listed = resources / "slavemodule.txt"
    if not _is_pythonfmu(unzip):
        return None
    wanted = "(its first line must name the FMU's Python module, resources/NAME.py)"
    if not listed.is_file():
        return f"is a pythonfmu FMU without resources/slavemodule.txt {wanted}"
    try:
        module = listed.read_bytes().decode("utf-8").split("\n", 1)[0]   # the line the export library reads
    except UnicodeDecodeError:
        return f"has a resources/slavemodule.txt that is not UTF-8 text {wanted}"
    parts = module.split(".")
    if not module or not all(p.isidentifier() for p in parts):
        return f"has a resources/slavemodule.txt naming {module!r}, which is no Python module name {wanted}"
    file = Path("resources", *parts[:-1], parts[-1] + ".py")
    if not (unzip / file).is_file():
        return f"has a resources/slavemodule.txt naming the module {module!r}, but no {file.as_posix()} {wanted}"
    return None


_LIBRARIES: dict[str, Path] = {}              # sha256 of an FMU binary -> the first file of it this process uses


def _library(unzip: Path, model_identifier: str) -> Path:
    """The FMU's Linux binary: FMI 2.0's ``binaries/linux64``, else FMI 3.0's ``binaries/x86_64-linux``."""
    lib = unzip / "binaries" / "linux64" / f"{model_identifier}.so"
    if not lib.is_file() and (unzip / "binaries" / "x86_64-linux" / f"{model_identifier}.so").is_file():
        return unzip / "binaries" / "x86_64-linux" / f"{model_identifier}.so"
    return lib


def _link_library(root: Path, unzip: Path, model_identifier: str) -> str | None:
    """Make an FMU binary being extracted into the cache a hard link to ``root/.libraries/SHA256.so``
    (made from it if it is not there), so that byte-identical binaries of every FMU in the cache are
    one file, the one a process loads (see :func:`_share_library`); the binary's SHA-256, or None."""
    lib = _library(unzip, model_identifier)
    if not lib.is_file():
        return None
    digest = _file_sha256(lib)
    store = root / ".libraries" / f"{digest}.so"
    store.parent.mkdir(exist_ok=True)
    try:
        os.link(lib, store)
    except FileExistsError:
        aside = lib.with_name(f".{lib.name}.link")
        try:
            os.link(store, aside)
            os.replace(aside, lib)
        except FileNotFoundError:             # removed by a trim meanwhile: keep the copy
            pass
    return digest


def _share_library(lib: Path, digest: str | None, own: bool) -> None:
    """Make byte-identical FMU binaries one file, so the process loads one library.

    Our FMUs' ``binaries/linux64/ID.so`` is the shim (``fmu_runtime/status_shim.c``), the
    same for all of them: one loaded copy holds one pool of parked instances. (The
    shim itself loads pythonfmu's export library once per process.) In an FMU built
    without a C compiler, ``ID.so`` is the export library itself: loaded once per FMU
    file, each copy runs pythonfmu's exit-time finaliser, which reads memory the C++
    runtime has already freed; with several copies that corrupts the heap at exit.
    dlopen of a hard link to an already loaded file returns the loaded library. In the FMU
    cache the binaries are one file already (:func:`_link_library`) and are only noted here;
    in a folder of this process's own (``own``) the binary ``lib`` is replaced by a hard link to
    the first one of the same SHA-256 ``digest``.
    """
    if digest is None:
        return
    first = _LIBRARIES.setdefault(digest, lib)
    if own and first != lib:
        try:
            lib.unlink()
            os.link(first, lib)
        except OSError:                       # another file system: keep the copy
            shutil.copy2(first, lib)
