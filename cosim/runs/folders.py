"""A run's output folder: its lock, what it holds, and its atomic replacement.

A run's folder holds :data:`RUN_MARKER`, the list of the files the run wrote; only a
folder holding it (or, written before the marker existed, a run's ``metrics.json``) whose
every entry is on its list is ever replaced. :func:`output_lock` holds a lock file
``.NAME.lock`` beside the folder for a whole run, so a second run into it is refused; holding
it, a run removes what killed runs into the folder left beside it (:mod:`cosim.leftovers`).
A new folder is swapped into place in one rename (``renameat2(RENAME_EXCHANGE)``; two renames
where that is missing); where the folder itself cannot be renamed (a mount point, a bind
mount: EBUSY or EXDEV), its files are replaced one by one, each atomically.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from cosim.leftovers import remove_dead_beside

__all__ = ["OutputError", "output_lock", "RUN_FILES", "RUN_MARKER", "run_folder_files", "check_replaceable"]


#: the file a run writes into its folder: the names of the files it wrote there (JSON)
RUN_MARKER = ".cosim-run.json"
#: what a run writes into its folder (the figures are ``NAME-KIND.png``)
RUN_FILES = ("result.csv", "result.csv-metadata.json", "metrics.json", "*.png", RUN_MARKER)
_LEGACY_FILES = ("result.csv", "result.csv-metadata.json", "metrics.json")


class OutputError(RuntimeError):
    """The output folder cannot take this run's results (in use, not a run's folder)."""


def _write_marker(folder: Path, experiment: str, names: list[str]) -> None:
    data = {"written_by": "cosim run", "experiment": experiment, "files": sorted(set(names))}
    tmp = folder / f".{RUN_MARKER}.{os.getpid()}"
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, folder / RUN_MARKER)



def _target(out: Path | str) -> Path:
    """The folder a run writes, absolute, symbolic links resolved (so its lock is one file)."""
    target = Path(os.path.realpath(out))
    if target.parent == target:
        raise OutputError(f"{str(out)!r} is the root folder: give a folder for the results")
    return target


def run_folder_files(out: Path | str) -> set[str] | None:
    """The names of the files a run wrote into ``out`` (its :data:`RUN_MARKER`'s list), or None
    when ``out`` is no run's folder. A folder written before the marker existed is recognised by
    its ``metrics.json`` (a run's: experiment, status and provenance)."""
    out = Path(out)
    try:
        data = json.loads((out / RUN_MARKER).read_text(encoding="utf-8"))
    except FileNotFoundError:
        data = None
    except (OSError, ValueError):
        return None
    if data is not None:
        files = data.get("files") if isinstance(data, dict) else None
        if not (isinstance(files, list) and all(isinstance(f, str) and f not in ("", ".", "..") and os.sep not in f
                                                and "\0" not in f for f in files)):
            return None
        return set(files)
    try:
        legacy = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not (isinstance(legacy, dict) and {"experiment", "status", "provenance"} <= set(legacy)):
        return None
    with os.scandir(out) as entries:
        return {e.name for e in entries if e.name in _LEGACY_FILES or e.name.endswith(".png")}


def check_replaceable(out: Path | str) -> None:
    """OutputError unless ``out`` is missing, empty, or a run's folder (:func:`run_folder_files`)
    holding only the files that run wrote."""
    out = Path(out)
    if not os.path.lexists(out):
        return
    if not out.is_dir():
        raise OutputError(f"{str(out)!r} is not a folder")
    with os.scandir(out) as it:
        entries = [(e.name, e.is_file(follow_symlinks=False)) for e in it]
    if not entries:
        return
    known = run_folder_files(out) or set()
    foreign = sorted(name + ("" if is_file else "/") for name, is_file in entries
                     if not is_file or (name not in known and name != RUN_MARKER))
    if foreign:
        shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise OutputError(f"{str(out)!r} holds files that are not a run's results ({shown}): a run replaces "
                          "the whole folder, so give a new or empty folder, or one a run wrote "
                          f"(a run's folder lists its files in {RUN_MARKER})")


def _swap_into_place(new: Path, target: Path) -> None:
    """Make ``new`` the folder ``target`` (its old contents removed) with one atomic exchange; where
    ``target`` cannot be renamed (a mount point: EBUSY, EXDEV), replace its files one by one."""
    if os.path.lexists(target):
        os.chmod(new, target.stat().st_mode & 0o7777)
        check_replaceable(target)                    # nothing foreign appeared there during the run
        try:
            if not _exchange(new, target):
                aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-{os.getpid()}-", dir=target.parent))
                try:
                    os.rename(target, aside / "old")
                except OSError:
                    os.rmdir(aside)
                    raise
                os.rename(new, target)
                new = aside
        except OSError as exc:
            if exc.errno not in (errno.EBUSY, errno.EXDEV):
                raise
            _replace_files(new, target)
            return
        shutil.rmtree(new, ignore_errors=True)       # now the old folder
    else:
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(new, 0o777 & ~mask)
        os.rename(new, target)


def _replace_files(new: Path, target: Path) -> None:
    """Move the files of ``new`` into the folder ``target`` one by one, each atomically (a temporary
    name in ``target``, then a rename over the old file), and remove the older run's other files.

    Killed part way, ``target`` holds old and new files, and a marker listing both: the next run
    into it recognises them as a run's and replaces them.
    """
    old = run_folder_files(target) or set()
    names = sorted(p.name for p in new.iterdir() if p.name != RUN_MARKER)
    temporary = {name: f".{name}.partial-{os.getpid()}" for name in names}
    _write_marker(target, "(being replaced)", [*old, *names, *temporary.values()])
    for name in names:
        tmp = target / temporary[name]
        try:
            os.replace(new / name, tmp)
        except OSError as exc:
            if exc.errno != errno.EXDEV:
                raise
            shutil.copyfile(new / name, tmp)
        os.replace(tmp, target / name)
    for name in old - set(names) - {RUN_MARKER}:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(target / name)
    try:
        os.replace(new / RUN_MARKER, target / RUN_MARKER)
    except OSError as exc:
        if exc.errno != errno.EXDEV:
            raise
        shutil.copyfile(new / RUN_MARKER, target / f".{RUN_MARKER}.{os.getpid()}")
        os.replace(target / f".{RUN_MARKER}.{os.getpid()}", target / RUN_MARKER)


_RENAME_EXCHANGE, _AT_FDCWD = 2, -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2); False where the system cannot."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    renameat2.restype = ctypes.c_int
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EPERM):   # file system or kernel without it
        return False
    raise OSError(err, os.strerror(err), str(b))


@contextlib.contextmanager
def output_lock(out: Path | str, *, replaceable: bool = True) -> Iterator[Path]:
    """Hold ``.NAME.lock`` beside the output folder for a run; OutputError if another run holds it.

    With ``replaceable`` (a run's folder) it also refuses (OutputError) a folder
    :func:`~cosim.runs.outputs.write_outputs` would not replace; a sweep or a study, which write their own files
    into the folder, pass False. Yields the folder's resolved path. The lock file is removed
    when the run ends; one left by a killed run is harmless (the kernel drops a dead process's
    lock), and what a killed run left beside the folder is removed
    (:func:`cosim.leftovers.remove_dead_beside`).
    """
    out = _target(out)
    made = []                                         # parents made for the lock, removed if nothing is written
    for folder in reversed([out.parent, *out.parent.parents]):
        if not folder.exists():
            try:
                folder.mkdir()
            except FileExistsError:
                continue
            except OSError as exc:
                raise OutputError(f"{str(out)!r}: cannot make the folder {str(folder)!r} "
                                  f"({exc.strerror or exc})") from None
            made.append(folder)
    try:
        with _locked(out, replaceable):
            yield out
    finally:
        if not os.path.lexists(out):
            for folder in reversed(made):
                with contextlib.suppress(OSError):
                    folder.rmdir()


@contextlib.contextmanager
def _locked(out: Path, replaceable: bool = True) -> Iterator[None]:
    lock = out.parent / f".{out.name}.lock"
    for _ in range(10):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise OutputError(f"{str(out)!r}: cannot make the lock file {str(lock)!r} "
                              f"({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            os.close(fd)
            by = f" (pid {holder})" if holder.isdigit() else ""
            raise OutputError(f"{str(out)!r} is in use by another run{by}: wait for it to end, "
                              "or give another folder") from None
        try:                                          # the lock file may have been removed meanwhile
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    else:                                             # pragma: no cover - ten lost races
        raise OutputError(f"{str(out)!r}: cannot take the lock file {str(lock)!r}")
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        remove_dead_beside(out)
        if replaceable:
            check_replaceable(out)
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)                           # while locked: a waiting run then finds the path gone
        os.close(fd)
