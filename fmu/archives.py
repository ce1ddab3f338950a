"""The package's archives (FMUs, .ssp files, saved models), byte-reproducible: one zip writer with
fixed member dates and modes (docs/export.md, "Provenance")."""

from __future__ import annotations

import os
import shutil
import stat
import time
import zipfile
from collections.abc import Iterable
from pathlib import Path

from fmu.errors import UserError

SOURCE_DATE_ENV = "SOURCE_DATE_EPOCH"  # the reproducible-builds convention's date of a build (docs/export.md)
MAX_SOURCE_DATE = 253_402_300_799  # 9999-12-31T23:59:59Z: the last second xs:dateTime writes with a four-digit year
ZIP_DATES = ((1980, 1, 1, 0, 0, 0), (2107, 12, 31, 23, 59, 58))  # the first and the last date a zip member can carry


def source_date_epoch() -> int | None:
    """``$SOURCE_DATE_EPOCH``: whole seconds since 1970-01-01 UTC as ``date +%s`` prints them, 0 to
    :data:`MAX_SOURCE_DATE` (the reproducible-builds convention, which asks a tool to stop on a malformed
    value: anything else is a UserError naming it); None when unset or empty (docs/export.md, "Provenance")."""
    epoch = os.environ.get(SOURCE_DATE_ENV)
    if not epoch:
        return None
    if not (epoch.isascii() and epoch.isdigit() and len(epoch) <= 12 and int(epoch) <= MAX_SOURCE_DATE):
        raise UserError(f"{SOURCE_DATE_ENV}={epoch[:30]!r}: expected whole seconds since 1970-01-01 UTC, 0 to "
                        f"{MAX_SOURCE_DATE} (as date +%s prints them), or leave it unset")
    return int(epoch)


def zip_date() -> tuple[int, int, int, int, int, int]:
    """The date of every member of an archive the package writes: ``$SOURCE_DATE_EPOCH``'s (UTC, within the
    dates a zip can carry), else the first of them, 1980-01-01 00:00: never the files' own times."""
    epoch = source_date_epoch()
    if epoch is None:
        return ZIP_DATES[0]
    return max(ZIP_DATES[0], min(ZIP_DATES[1], tuple(time.gmtime(epoch)[:6])))  # type: ignore[return-value]


def folder_members(root: str | os.PathLike) -> list[tuple[str, Path]]:
    """Every folder and file below ``root`` as (its name in an archive, its path): ``/``-separated names
    relative to ``root``, a folder's ending in ``/``."""
    root = Path(root)
    return [(p.relative_to(root).as_posix() + ("/" if p.is_dir() else ""), p) for p in root.rglob("*")]


def write_zip(target: str | os.PathLike, members: Iterable[tuple[str, Path]]) -> None:
    """The zip file ``target`` of ``members`` ((name, path): a file, or a folder whose name ends in ``/``), in
    the order of their names, each dated :func:`zip_date`, a file deflated as an ordinary file (rw-r--r--),
    a folder stored (rwxr-xr-x): the same files give the same bytes, wherever and whenever they were made
    (docs/export.md, "Provenance"). The one writer of the package's archives (FMUs, .ssp, saved models)."""
    date = zip_date()
    with zipfile.ZipFile(target, "w") as archive:
        for name, path in sorted(members):
            info = zipfile.ZipInfo(name, date)
            info.create_system = 3  # Unix: the permission bits below are read as such on every system
            if name.endswith("/"):
                info.external_attr = (stat.S_IFDIR | 0o755) << 16 | 0x10  # 0x10: MS-DOS's directory flag
                archive.writestr(info, b"")
                continue
            info.external_attr = (stat.S_IFREG | 0o644) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            info.file_size = path.stat().st_size  # so that a member beyond 2 GiB gets its ZIP64 header up front
            with path.open("rb") as source, archive.open(info, "w") as entry:
                shutil.copyfileobj(source, entry)
