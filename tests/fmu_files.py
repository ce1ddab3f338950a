"""Damaged copies of an FMU archive, for the tests of bad-FMU errors."""

from __future__ import annotations

import struct
import zipfile
from pathlib import Path


def rewrite_fmu(source: Path, target: Path, change) -> Path:
    """A copy of ``source`` with each member's bytes passed through ``change(name, data)`` (None drops it)."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zout:
        for name in zin.namelist():
            data = change(name, zin.read(name))
            if data is not None:
                zout.writestr(name, data)
    return target


def corrupt_member(source: Path, target: Path, member: str) -> Path:
    """Zero 16 bytes in the middle of ``member``'s compressed data (its CRC no longer matches)."""
    data = bytearray(source.read_bytes())
    info = zipfile.ZipFile(source).getinfo(member)
    name_len, extra_len = struct.unpack("<HH", data[info.header_offset + 26: info.header_offset + 30])
    middle = info.header_offset + 30 + name_len + extra_len + info.compress_size // 2
    data[middle: middle + 16] = bytes(16)
    target.write_bytes(bytes(data))
    return target
