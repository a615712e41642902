"""The one check of every zip archive the project opens or hands to another host.

FMUs and SSP archives are zip files that a host extracts into a folder of its own.
An entry named ``../../x``, ``/tmp/x``, ``\\tmp\\x`` or ``C:x``, or an entry that is a
symbolic link (a Unix mode with ``S_IFLNK`` in the entry's ``external_attr``), makes
some extractors write outside that folder: libcosim does, and reports success. An
entry that unpacks to far more than it takes in the archive (a "zip bomb": 1 GiB of
zeros in 1 MiB) fills the disk of the host that extracts it. :func:`check_archive`
refuses such an archive before anything is extracted or handed on, with one line
naming the archive, the entry and the limit; archives inside it that a host extracts
in turn (``resources/*.fmu`` of an SSP archive, the FMUs of a container FMU) are checked
the same way, to any depth up to :data:`MAX_DEPTH`, each streamed through a temporary
file (never read whole into memory).

Used by our master (:func:`cosim.master.opening._open_fmu`), the libcosim runs and the SSP
export and import (:mod:`cosim.hosts.system`, :mod:`cosim.hosts.ssp`), the container FMU
(:mod:`cosim.hosts.container`) and :func:`cosim.hosts.c_host.make_standalone`.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import tempfile
import zipfile

__all__ = ["check_archive", "unsafe_entry", "MAX_TOTAL_SIZE", "MAX_RATIO", "RATIO_MIN_SIZE", "MAX_DEPTH"]

#: entries that hosts extract in turn: checked inside the archive that holds them
NESTED_SUFFIXES = (".fmu", ".ssp")
#: bytes that an archive's entries may unpack to, all together, the archives inside it included
MAX_TOTAL_SIZE = 2 * 2**30
#: how many times its compressed size an entry of more than :data:`RATIO_MIN_SIZE` bytes may unpack to
MAX_RATIO = 100
RATIO_MIN_SIZE = 2**20
#: archives inside archives: an SSP archive (0) holding a container FMU (1) holding FMUs (2), ...
MAX_DEPTH = 4
#: bytes of a nested archive held in memory while it is checked; the rest goes to a temporary file
_SPOOL_IN_MEMORY = 8 * 2**20
_DRIVE = re.compile(r"^[A-Za-z]:")
_SAFE_NAMES = "entries must be relative paths inside the archive, without '..', and not links"


def unsafe_entry(info: zipfile.ZipInfo) -> str | None:
    """Why the entry could land outside the folder its archive is extracted to ("is a symbolic link"), or None.

    ``\\`` counts as a separator (extractors on Windows, and some elsewhere, take it as one):
    ``\\tmp\\x``, ``\\\\server\\x``, ``C:x`` and ``C:\\x`` are absolute, ``..\\x`` climbs out.
    """
    name = info.filename
    if name.startswith(("/", "\\")) or _DRIVE.match(name):
        return "is an absolute path"
    if ".." in re.split(r"[/\\]", name):
        return "has a '..' component"
    if stat.S_ISLNK(info.external_attr >> 16):
        return "is a symbolic link"
    return None


def check_archive(path: str | os.PathLike, *, kind: str = "archive", label: str = "") -> None:
    """Refuse an archive that is no zip file, has an unsafe entry, or unpacks to too much.

    Parameters
    ----------
    path : path
        The archive (an FMU, an SSP archive).
    kind : str
        What it is, for the message: "FMU", "SSP archive".
    label : str
        Put in front of the message (``"BeltDrive: "``).

    Raises
    ------
    cosim.master.loop.ConfigurationError
        One line naming the archive, the entry (and the archives it is in) and what is
        accepted: entries inside the folder (:func:`unsafe_entry`), at most
        :data:`MAX_RATIO` times their compressed size, :data:`MAX_TOTAL_SIZE` bytes in all,
        archives nested at most :data:`MAX_DEPTH` deep.
    """
    from cosim.errors import ConfigurationError

    where = f"{label}{str(path)!r}"
    try:
        with zipfile.ZipFile(path) as z:
            problem = _first_problem(z, depth=0, total=[0])
    except (OSError, zipfile.BadZipFile, EOFError, ValueError, NotImplementedError) as exc:
        raise ConfigurationError(f"{where} is not a readable {kind}: {exc}") from None
    if problem is not None:
        inner, entry, reason, accepted = problem
        inside = "".join(f" (in its entry {n!r})" for n in inner)
        raise ConfigurationError(f"{where}{inside} has the entry {entry!r}, which {reason}: refused ({accepted})")


def _size(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.3g} {unit}"
        n /= 1024
    return ""                                                 # pragma: no cover


def _size_problem(info: zipfile.ZipInfo, total: list[int]) -> tuple[str, str] | None:
    """(reason, what is accepted) if the entry unpacks to too much, alone or with those before it."""
    ratio = info.file_size / max(info.compress_size, 1)
    if info.file_size > RATIO_MIN_SIZE and ratio > MAX_RATIO:
        return (f"unpacks to {_size(info.file_size)} from {_size(info.compress_size)} ({ratio:.0f} times its "
                f"compressed size)", f"an entry over {_size(RATIO_MIN_SIZE)} may unpack to at most {MAX_RATIO} "
                "times its compressed size: cosim.archives.MAX_RATIO")
    total[0] += info.file_size
    if total[0] > MAX_TOTAL_SIZE:
        return (f"brings what the archive unpacks to, the archives inside it included, to {_size(total[0])}",
                f"at most {_size(MAX_TOTAL_SIZE)} in all: cosim.archives.MAX_TOTAL_SIZE")
    return None


def _first_problem(z: zipfile.ZipFile, depth: int, total: list[int]):
    """(nested archive names, entry, reason, what is accepted) of the first refused entry, or None.

    ``total`` holds the bytes counted so far, over every archive checked.
    """
    infos = z.infolist()
    for info in infos:
        reason = unsafe_entry(info)
        if reason is not None:
            return [], info.filename, reason, _SAFE_NAMES
    for info in infos:
        found = _size_problem(info, total)
        if found is not None:
            return [], info.filename, *found
    for info in infos:
        if not info.filename.lower().endswith(NESTED_SUFFIXES) or info.is_dir():
            continue
        with tempfile.SpooledTemporaryFile(max_size=_SPOOL_IN_MEMORY) as spool:
            with z.open(info) as member:                      # at most info.file_size bytes, streamed
                shutil.copyfileobj(member, spool, 2**20)
            spool.seek(0)
            if not zipfile.is_zipfile(spool):
                continue                                      # not an archive: the host that loads it says so
            if depth + 1 > MAX_DEPTH:
                return ([], info.filename, f"is an archive {depth + 1} levels inside the outer one",
                        f"archives may be nested at most {MAX_DEPTH} deep: cosim.archives.MAX_DEPTH")
            with zipfile.ZipFile(spool) as inner:
                found = _first_problem(inner, depth + 1, total)
        if found is not None:
            return [info.filename] + found[0], *found[1:]
    return None
