"""What a killed process leaves, and its removal by the next one.

A process killed with SIGKILL runs no cleanup: its temporary folders stay. Each such
folder or file of ours carries the process id in its name (``cosim_fmus_PID_...`` in the
temporary folder, ``.NAME.partial-PID-...``, ``.NAME.old-PID-...`` and
``.NAME.result-PID.csv`` beside an output folder), and a temporary folder is also held
locked (``flock`` on the folder) by the process that made it, for its whole life. The
next process removes those whose process is gone and whose lock is free
(:func:`remove_dead_tempdirs`, :func:`remove_dead_beside`).
"""

from __future__ import annotations

import contextlib
import fcntl
import glob
import os
import re
import shutil
import tempfile
from pathlib import Path

__all__ = ["pid_alive", "owned_tempdir", "remove_owned", "remove_dead_tempdirs", "remove_dead_beside"]

_HELD: dict[str, int] = {}                # folder -> descriptor holding its lock, for this process


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (ours, another user's, or a zombie not yet reaped)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def owned_tempdir(prefix: str) -> str:
    """A new folder ``PREFIX{pid}_...`` in the temporary folder, locked by this process while it lives."""
    folder = tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}_")
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    fcntl.flock(fd, fcntl.LOCK_SH)
    _HELD[folder] = fd
    return folder


def remove_owned(folder: str) -> None:
    """Remove a folder of :func:`owned_tempdir` now, and drop its lock."""
    shutil.rmtree(folder, ignore_errors=True)
    fd = _HELD.pop(folder, None)
    if fd is not None:
        os.close(fd)


def remove_dead_tempdirs(prefix: str) -> list[Path]:
    """Remove the folders ``PREFIX{pid}_...`` in the temporary folder of processes that are gone
    and whose lock is free; returns them."""
    removed = []
    pattern = re.compile(re.escape(prefix) + r"(\d+)_")
    for path in Path(tempfile.gettempdir()).glob(glob.escape(prefix) + "*"):
        m = pattern.match(path.name)
        if m is None or int(m.group(1)) == os.getpid() or pid_alive(int(m.group(1))):
            continue
        try:
            fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC | os.O_NOFOLLOW)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:                                  # a live process holds it (its pid came back)
            os.close(fd)
            continue
        try:
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
        finally:
            os.close(fd)
    return removed


def remove_dead_beside(target: Path) -> list[Path]:
    """Remove ``.NAME.partial-PID-*``, ``.NAME.old-PID-*`` and ``.NAME.result-PID.csv`` beside the
    folder ``target`` whose process is gone; returns them. Call it holding the folder's lock."""
    removed = []
    name = re.escape(target.name)
    pattern = re.compile(rf"\.{name}\.(?:partial-(\d+)-.*|old-(\d+)-.*|result-(\d+)\.csv)\Z", re.S)
    for path in target.parent.glob(f".{glob.escape(target.name)}.*"):
        m = pattern.match(path.name)
        if m is None:
            continue
        pid = int(next(g for g in m.groups() if g is not None))
        if pid == os.getpid() or pid_alive(pid):
            continue
        with contextlib.suppress(OSError):
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
            removed.append(path)
    return removed
