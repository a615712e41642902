"""The SSP cache: the FMUs of the SSP archives that :func:`cosim.systems.ssp_reader.read_ssp` read,
extracted once per archive content, bounded and shared between processes (:data:`cosim.caches.SSP_CACHE`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from cosim.caches import SSP_CACHE

__all__ = ["SSP_CACHE_LIMIT", "ssp_cache_limit", "ssp_cache_dir", "cache_entry", "ssp_cache_entries",
           "trim_ssp_cache", "clear_ssp_cache"]

#: the most bytes the SSP cache keeps (``$COSIM_SSP_CACHE_MB`` MiB if set): past it, the archives
#: used least recently are removed
SSP_CACHE_LIMIT = SSP_CACHE.default


def ssp_cache_limit() -> int:
    """The SSP cache's bound [bytes]: ``$COSIM_SSP_CACHE_MB`` MiB, else :data:`SSP_CACHE_LIMIT`."""
    return SSP_CACHE.limit()


def ssp_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/sliding-mode-neuro-fmi/ssp`` (``~/.cache`` without it): a folder per archive
    content (16 hex digits of its SHA-256) holding its FMUs as
    :func:`cosim.systems.ssp_reader.read_ssp` extracted them."""
    return SSP_CACHE.root


def cache_entry(archive: Path) -> Path:
    """The cache folder of ``archive``'s content, made if need be, marked as just used (its time) and
    held (a shared lock for the rest of this process, so another process does not remove it)."""
    digest = hashlib.sha256()
    with open(archive, "rb") as f:
        for chunk in iter(lambda: f.read(2**20), b""):
            digest.update(chunk)
    folder = ssp_cache_dir() / digest.hexdigest()[:16]
    SSP_CACHE.hold(folder, make=True)
    return folder


def ssp_cache_entries() -> list[tuple[Path, int, float]]:
    """The cache's folders as ``(folder, bytes, last use [s since the epoch])``, least recently used first."""
    return SSP_CACHE.entries()


def trim_ssp_cache(limit: int | None = None) -> list[Path]:
    """Remove the least recently used cache folders until the cache holds at most ``limit`` bytes
    (default :func:`ssp_cache_limit`); folders in use are kept. Returns the folders removed."""
    return SSP_CACHE.trim(limit)


def clear_ssp_cache() -> tuple[list[Path], list[Path]]:
    """Remove every cache folder not in use: ``(removed, kept because in use)``."""
    return SSP_CACHE.clear()
