"""The folders ``cosim`` keeps between runs, under ``$XDG_CACHE_HOME/sliding-mode-neuro-fmi``.

Each cache (:data:`SSP_CACHE`: the FMUs of the SSP archives run; :data:`FMU_CACHE`: every FMU
file extracted) holds one folder per content, named by the SHA-256 of that content. A process
using a folder holds a shared ``flock`` on it for the rest of its life; past the cache's bound
the folders used least recently are removed, never one a process holds (the removal takes the
lock exclusively and renames the folder aside first, so a process waiting for it finds it gone).
What a killed process left (``.removed-PID-*``, ``.extract-PID-*``) is removed by the next trim
once process PID is gone. Byte-identical binaries of the FMU cache's folders are hard links to one
file in ``.libraries`` (so a process loads one library), removed once no folder links it.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
from pathlib import Path

__all__ = ["cache_dir", "Cache", "release", "SSP_CACHE", "FMU_CACHE", "JsonMemo"]


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/sliding-mode-neuro-fmi`` (``~/.cache/sliding-mode-neuro-fmi`` without it)."""
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "sliding-mode-neuro-fmi"


_HELD: dict[str, int] = {}               # cache folder -> descriptor of its shared lock, for this process


class Cache:
    """A bounded cache of folders ``cache_dir()/NAME/KEY``.

    ``variable`` names the environment variable of the bound in MiB (``default`` bytes without
    it); ``what`` is the cache's name in messages.
    """

    def __init__(self, name: str, variable: str, default: int, what: str):
        self.name, self.variable, self.default, self.what = name, variable, default, what

    @property
    def root(self) -> Path:
        return cache_dir() / self.name

    def limit(self) -> int:
        """The bound [bytes]: ``$VARIABLE`` MiB, else the default; ConfigurationError for a bad value."""
        text = os.environ.get(self.variable, "").strip()
        if not text:
            return self.default
        try:
            mib = float(text)
        except ValueError:
            mib = -1.0
        if not (mib >= 0 and mib < 2**40):
            from cosim.errors import ConfigurationError
            raise ConfigurationError(f"{self.variable}={text!r}: give {self.what}'s size in MiB, a number >= 0")
        return int(mib * 2**20)

    def hold(self, folder: Path, make: bool = False) -> bool:
        """Hold ``folder`` (a shared lock for the rest of this process) and mark it as just used (its
        time); with ``make`` the folder is made if need be. False if it is not there (or was removed
        while the lock was awaited)."""
        while str(folder) not in _HELD:
            if make:
                folder.mkdir(parents=True, exist_ok=True)
            try:
                fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC | os.O_NOFOLLOW)
            except FileNotFoundError:
                if make:
                    continue
                return False
            fcntl.flock(fd, fcntl.LOCK_SH)
            try:
                same = os.stat(folder).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:                              # not removed while the lock was awaited
                _HELD[str(folder)] = fd
            else:
                os.close(fd)
                if not make:
                    return False
        os.utime(folder)
        return True

    def entries(self) -> list[tuple[Path, int, float]]:
        """The folders as ``(folder, bytes, last use [s since the epoch])``, least recently used first."""
        root = self.root
        if not root.is_dir():
            return []
        out = []
        for folder in root.iterdir():
            if folder.is_dir() and not folder.is_symlink() and not folder.name.startswith("."):
                size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file() and not f.is_symlink())
                out.append((folder, size, folder.stat().st_mtime))
        return sorted(out, key=lambda e: e[2])

    def remove(self, folder: Path) -> bool:
        """Remove a folder unless a process holds it (one using it now, this one included)."""
        if str(folder) in _HELD:
            return False
        try:
            fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC | os.O_NOFOLLOW)
        except OSError:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            aside = folder.with_name(f".removed-{os.getpid()}-{folder.name}")
            os.rename(folder, aside)              # a process waiting for the folder finds it gone
            shutil.rmtree(aside, ignore_errors=True)
            return True
        except OSError:                           # held by a process using it
            return False
        finally:
            os.close(fd)

    def trim(self, limit: int | None = None) -> list[Path]:
        """Remove the least recently used folders until the cache holds at most ``limit`` bytes
        (default :meth:`limit`); folders in use are kept. Returns the folders removed."""
        from cosim.leftovers import pid_alive

        limit = self.limit() if limit is None else limit
        root = self.root
        for aside in root.glob(".*-*") if root.is_dir() else ():   # a removal or extraction a kill cut short
            kind, _, rest = aside.name[1:].partition("-")
            pid = rest.split("-")[0]
            if kind in ("removed", "extract") and pid.isdigit() and not pid_alive(int(pid)):
                shutil.rmtree(aside, ignore_errors=True)
        entries = self.entries()
        total = sum(size for _, size, _ in entries)
        removed = []
        for folder, size, _ in entries:
            if total <= limit:
                break
            if self.remove(folder):
                total -= size
                removed.append(folder)
        self._prune_shared()
        return removed

    def _prune_shared(self) -> None:
        """Remove the files of ``.libraries`` (binaries the folders share as hard links) that no folder
        links any more."""
        shared = self.root / ".libraries"
        for f in shared.iterdir() if shared.is_dir() else ():
            with contextlib.suppress(OSError):
                if f.stat().st_nlink == 1:
                    f.unlink()

    def clear(self) -> tuple[list[Path], list[Path]]:
        """Remove every folder not in use: ``(removed, kept because in use)``."""
        removed, kept = [], []
        for folder, _, _ in self.entries():
            (removed if self.remove(folder) else kept).append(folder)
        self._prune_shared()
        return removed, kept


#: the FMUs of the SSP archives :func:`cosim.hosts.ssp.load_ssp` read, one folder per archive
SSP_CACHE = Cache("ssp", "COSIM_SSP_CACHE_MB", 256 * 2**20, "the SSP cache")
#: every FMU file our master opens, extracted, one folder per FMU file content
FMU_CACHE = Cache("fmus", "COSIM_FMU_CACHE_MB", 256 * 2**20, "the FMU cache")


def release(folder: Path) -> None:
    """Drop this process's hold of a cache folder (see :meth:`Cache.hold`)."""
    fd = _HELD.pop(str(folder), None)
    if fd is not None:
        os.close(fd)


class JsonMemo:
    """A table of answers kept between processes in ``cache_dir()/NAME`` (JSON), read once per process,
    written whole (:func:`cosim.files.replaced`) at each new answer; at most ``size`` entries, the oldest
    dropped. A file that cannot be read is an empty table, one that cannot be written is skipped."""

    def __init__(self, name: str, size: int):
        self.name, self.size = name, size
        self._table: dict | None = None

    def table(self) -> dict:
        if self._table is None:
            try:
                loaded = json.loads((cache_dir() / self.name).read_text())
            except (OSError, ValueError):
                loaded = None
            self._table = loaded if isinstance(loaded, dict) else {}
        return self._table

    def get(self, key: str):
        return self.table().get(key)

    def put(self, key: str, value) -> None:
        from cosim.files import replaced

        table = self.table()
        table[key] = value
        while len(table) > self.size:
            del table[next(iter(table))]
        with contextlib.suppress(OSError):
            cache_dir().mkdir(parents=True, exist_ok=True)
            with replaced(cache_dir() / self.name, "w") as f:
                json.dump(table, f)
