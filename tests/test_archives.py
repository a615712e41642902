"""What the archive check (cosim/archives.py) refuses beyond entries that climb out with '/'.

* A zip bomb inside an SSP archive (an unreferenced ``resources/Bomb.fmu`` that unpacks to
  1 GiB of zeros) is refused by its compression ratio, naming the entries and the limit,
  without unpacking it; many entries that each stay under the ratio rule are refused by
  the total size. Nested archives are streamed, never read whole into memory.
* Entries rooted at a backslash or a drive (``\\tmp\\evil``, ``C:evil``) and ``..\\``
  forms are refused: extractors that take ``\\`` as a separator write them outside.
* Nested archives are checked to any depth (an SSP archive holding an FMU holding an FMU
  holding ``../evil``), and nesting deeper than ``cosim.archives.MAX_DEPTH`` is refused by name.
"""

from __future__ import annotations

import io
import os
import struct
import subprocess
import sys
import tracemalloc
import zipfile
import zlib
from pathlib import Path

import pytest

from cosim import archives
from cosim.archives import check_archive
from cosim.fmus.sources import ROOT
from cosim.master.loop import ConfigurationError

MiB = 2**20


def raw_zip(entries) -> bytes:
    """A zip file of ``(name, raw deflate bytes, crc32, uncompressed size[, method])`` entries (method
    8, deflate, or 0, stored), written by hand so that an entry can unpack to far more than the test
    ever holds."""
    body, central = b"", b""
    for name, raw, crc, size, *method in entries:
        method = method[0] if method else 8
        n = name.encode()
        offset = len(body)
        body += struct.pack("<4s5H3L2H", b"PK\x03\x04", 20, 0, method, 0, 0x21, crc, len(raw), size, len(n), 0) + n + raw
        central += struct.pack("<4s6H3L5H2L", b"PK\x01\x02", 20, 20, 0, method, 0, 0x21, crc, len(raw), size, len(n),
                               0, 0, 0, 0, 0, offset) + n
    end = struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, len(entries), len(entries), len(central), len(body), 0)
    return body + central + end


def deflated_zeros(mib: int) -> tuple[bytes, int]:
    """(raw deflate stream, crc32) of ``mib`` MiB of zeros, made from one compressed MiB repeated."""
    co = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = co.compress(bytes(MiB)) + co.flush(zlib.Z_FULL_FLUSH)   # the state is reset after each block
    crc = 0
    for _ in range(mib):
        crc = zlib.crc32(bytes(MiB), crc)
    return block * mib + co.flush(), crc


def ssp_holding(tmp_path: Path, name: str, data: bytes, *, stored=True) -> Path:
    path = tmp_path / "rig.ssp"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", "<ssd:SystemStructureDescription/>")
        z.writestr(zipfile.ZipInfo(name), data, zipfile.ZIP_STORED if stored else zipfile.ZIP_DEFLATED)
    return path


def zip_of(*entries: tuple[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in entries:
            z.writestr(name, data)
    return buf.getvalue()


# --- row 11: zip bombs ----------------------------------------------------------------------------
def deflated(data: bytes) -> tuple[bytes, int]:
    co = zlib.compressobj(6, zlib.DEFLATED, -15)
    return co.compress(data) + co.flush(), zlib.crc32(data)


@pytest.fixture(scope="module")
def zeros_gib() -> tuple[bytes, int]:
    return deflated_zeros(1024)


@pytest.fixture(scope="module")
def exported(fmus, tmp_path_factory) -> list[tuple[str, bytes]]:
    """The entries of ``cosim export-ssp belt-sigmoid``."""
    from cosim.hosts.ssp import export_ssp

    ssp = export_ssp("belt-sigmoid", tmp_path_factory.mktemp("ssp") / "rig.ssp",
                     fmu_dir=Path(fmus["BeltDrive"]).parent)
    with zipfile.ZipFile(ssp) as z:
        return [(i.filename, z.read(i)) for i in z.infolist()]


@pytest.mark.parametrize("shape", ["the entry is the bomb", "an entry of the FMU is the bomb"])
def test_an_ssp_holding_an_unreferenced_bomb_is_refused_naming_the_entry_and_the_limit(
        exported, zeros_gib, tmp_path, shape):
    raw, crc = zeros_gib
    entries = [(name, *deflated(data), len(data)) for name, data in exported]
    if shape == "the entry is the bomb":                 # resources/Bomb.fmu: 1 GiB of zeros
        entries.append(("resources/Bomb.fmu", raw, crc, 1024 * MiB))
        inside, entry = "", "'resources/Bomb.fmu'"
    else:                                                # an FMU of 1 MiB whose entry unpacks to 1 GiB
        fmu = raw_zip([("modelDescription.xml", *deflated(b"<x/>"), 4), ("resources/zeros.bin", raw, crc, 1024 * MiB)])
        entries.append(("resources/Bomb.fmu", fmu, zlib.crc32(fmu), len(fmu), 0))      # stored
        inside, entry = "(in its entry 'resources/Bomb.fmu') ", "'resources/zeros.bin'"
    ssp = tmp_path / "rig.ssp"
    ssp.write_bytes(raw_zip(entries))                    # unreferenced by the SSD: only the check sees it
    assert ssp.stat().st_size < 4 * MiB
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(ssp), "--out", str(tmp_path / "out")],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for needle in (f"{str(ssp)!r} {inside}has the entry {entry}, which unpacks to 1 GiB from 1.0",
                   "an entry over 1 MiB may unpack to at most 100 times its compressed size: "
                   "cosim.archives.MAX_RATIO"):
        assert needle in lines[0], (needle, lines[0])
    assert not (tmp_path / "out").exists()


def test_many_entries_each_under_the_ratio_rule_are_refused_by_the_total(tmp_path):
    raw, crc = deflated_zeros(1)                          # 1 MiB each: not judged by ratio
    count = archives.MAX_TOTAL_SIZE // MiB + 1
    fmu = raw_zip([(f"resources/part{i}.bin", raw, crc, MiB) for i in range(count)])
    ssp = ssp_holding(tmp_path, "resources/Parts.fmu", fmu)
    with pytest.raises(ConfigurationError) as info:
        check_archive(ssp, kind="SSP archive")
    message = str(info.value)
    assert "(in its entry 'resources/Parts.fmu') has the entry 'resources/part" in message
    assert "at most 2 GiB in all: cosim.archives.MAX_TOTAL_SIZE" in message and "\n" not in message


def test_an_entry_that_compresses_well_but_is_small_passes(tmp_path):
    fmu = zip_of(("modelDescription.xml", "<x/>"), ("resources/table.csv", "0," * (MiB // 4)))
    check_archive(ssp_holding(tmp_path, "resources/Table.fmu", fmu), kind="SSP archive")


def test_a_nested_archive_is_streamed_not_read_whole(tmp_path):
    payload = os.urandom(48 * MiB)                        # incompressible: within every limit
    fmu = tmp_path / "Big.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_STORED) as z:
        z.writestr("modelDescription.xml", "<x/>")
        z.writestr("resources/data.bin", payload)
    del payload
    ssp = tmp_path / "big.ssp"
    with zipfile.ZipFile(ssp, "w", zipfile.ZIP_STORED) as z:
        z.writestr("SystemStructure.ssd", "<x/>")
        z.write(fmu, "resources/Big.fmu")
    tracemalloc.start()
    try:
        check_archive(ssp, kind="SSP archive")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 24 * MiB, f"the check held {peak / MiB:.0f} MiB for a nested archive of 48 MiB"


# --- mutation survivors: backslash and drive forms, depth --------------------------------------------
@pytest.mark.parametrize("entry, reason", [
    ("\\tmp\\evil", "is an absolute path"),
    ("\\\\server\\share\\evil", "is an absolute path"),
    ("C:\\evil.txt", "is an absolute path"),
    ("c:evil.txt", "is an absolute path"),
    ("..\\..\\evil.txt", "has a '..' component"),
    ("resources\\..\\..\\evil.txt", "has a '..' component"),
    ("resources/..\\evil.txt", "has a '..' component"),
])
def test_backslash_and_drive_forms_are_refused(tmp_path, entry, reason):
    path = tmp_path / "made.fmu"
    path.write_bytes(zip_of(("modelDescription.xml", "<x/>"), (entry, "evil")))
    with pytest.raises(ConfigurationError) as info:
        check_archive(path, kind="FMU")
    assert f"has the entry {entry!r}, which {reason}" in str(info.value)


def nest(levels: int, innermost: bytes) -> bytes:
    """``innermost`` as ``resources/L{levels}.fmu`` inside ``levels`` FMUs, each in the next."""
    data = innermost
    for i in range(levels, 0, -1):
        data = zip_of(("modelDescription.xml", "<x/>"), (f"resources/L{i}.fmu", data))
    return data


@pytest.mark.parametrize("levels", [1, 2, 3])
def test_an_unsafe_entry_is_found_at_any_depth(tmp_path, levels):
    """levels = 1: an SSP holding an FMU holding an FMU with ``../evil`` (it was accepted when only
    one nested level was checked); 3: four archives inside the SSP archive."""
    evil = zip_of(("modelDescription.xml", "<x/>"), ("../evil.txt", "x"))
    ssp = ssp_holding(tmp_path, "resources/Outer.fmu", nest(levels, evil))
    with pytest.raises(ConfigurationError) as info:
        check_archive(ssp, kind="SSP archive")
    inside = "(in its entry 'resources/Outer.fmu')" + "".join(f" (in its entry 'resources/L{i}.fmu')"
                                                             for i in range(1, levels + 1))
    assert inside + " has the entry '../evil.txt', which has a '..' component" in str(info.value)


def test_nesting_deeper_than_the_limit_is_refused_by_name(tmp_path):
    fine = zip_of(("modelDescription.xml", "<x/>"))
    check_archive(ssp_holding(tmp_path, "resources/L0.fmu", nest(archives.MAX_DEPTH - 1, fine)))
    ssp = ssp_holding(tmp_path, "resources/L0.fmu", nest(archives.MAX_DEPTH, fine))
    with pytest.raises(ConfigurationError) as info:
        check_archive(ssp, kind="SSP archive")
    deepest = f"resources/L{archives.MAX_DEPTH}.fmu"
    assert f"has the entry {deepest!r}, which is an archive {archives.MAX_DEPTH + 1} levels inside" in str(info.value)
    assert f"archives may be nested at most {archives.MAX_DEPTH} deep" in str(info.value)
