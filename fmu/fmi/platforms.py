"""The platforms an FMU carries binaries for: this machine's, and win64 cross-compiled with MinGW-w64.

Every platform compiles the same ``sources/`` with the same arithmetic flags (``-O2 -std=c99
-ffp-contract=off``, no ``-march``), so the binaries compute the same numbers (docs/export.md,
"Platforms"). The native platform is fmpy's (``linux64`` here, ``binaries/x86_64-linux`` in FMI 3.0)
and is compiled with the system C compiler (:func:`fmu.fmi.compiler.find_compiler`); ``win64``
(``binaries/x86_64-windows`` in FMI 3.0) with ``$CC_WIN64``, else ``x86_64-w64-mingw32-gcc``, the
MinGW runtime linked statically so the DLL needs nothing beyond KERNEL32 and the C runtime.

Which platforms a build makes (:func:`resolve_platforms`): ``None``, the library's default, this
machine's only; ``"auto"`` (``berth fmu build`` and ``berth export``) adds win64 when its compiler is
installed; a list such as ``"linux64,win64"`` is exactly those, and a missing compiler is an error.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import fmpy

from fmu.errors import UserError, note
from fmu.files import scratch_folder

CROSS_CC_ENV = "CC_WIN64"
MINGW_PREFIX = "x86_64-w64-mingw32-"
# DLLs every Windows has: the kernel and the C runtime (msvcrt, or the UCRT and its api sets)
WINDOWS_DLLS = re.compile(r"(kernel32|msvcrt|ucrtbase|api-ms-win-crt-[a-z0-9-]+)\.dll", re.IGNORECASE)


@dataclass(frozen=True)
class Platform:
    """One binary platform: its name (``--platforms``, the FMI 2.0 folder), its FMI 3.0 folder, the
    library extension and the compiler flags besides the arithmetic ones shared by all."""

    name: str
    fmi3_folder: str
    extension: str
    link_flags: tuple[str, ...] = ()

    def folder(self, fmi_version: int) -> str:
        """``binaries/<folder>`` of this platform in an FMU of ``fmi_version``."""
        return self.fmi3_folder if fmi_version == 3 else self.name

    def member(self, model_identifier: str, fmi_version: int) -> str:
        """The library's member name in the archive."""
        return f"binaries/{self.folder(fmi_version)}/{model_identifier}{self.extension}"

    @property
    def native(self) -> bool:
        return self.name == NATIVE.name


NATIVE = Platform(fmpy.platform, fmpy.platform_tuple, fmpy.sharedLibraryExtension)
# -static -static-libgcc: no MinGW DLL needed on the target; --no-insert-timestamp and --disable-auto-image-base
# (ld's automatic base is a hash of the output's path, a random scratch folder: the default 0x180000000 instead,
# relocated by Windows' ASLR anyway): the same sources give the same DLL (docs/export.md, "Provenance")
WIN64 = Platform("win64", "x86_64-windows", ".dll", ("-static", "-static-libgcc", "-Wl,--no-insert-timestamp",
                                                    "-Wl,--disable-auto-image-base"))
PLATFORMS = {p.name: p for p in (NATIVE, WIN64)}  # on Windows itself the native one is win64


def find_cross_compiler() -> str | None:
    """The win64 compiler: ``$CC_WIN64`` if set, else ``x86_64-w64-mingw32-gcc``; None if not on PATH."""
    return shutil.which(os.environ.get(CROSS_CC_ENV) or MINGW_PREFIX + "gcc")


def _missing_cross_compiler() -> str:
    name = os.environ.get(CROSS_CC_ENV) or MINGW_PREFIX + "gcc"
    source = f" (from ${CROSS_CC_ENV})" if os.environ.get(CROSS_CC_ENV) else ""
    return f"{name}{source} not found (Debian: apt-get install gcc-mingw-w64-x86-64)"


@dataclass(frozen=True)
class Selection:
    """The platforms a build makes; ``skipped``: why win64 was left out of an ``"auto"`` build ("" if it was not)."""

    platforms: tuple[Platform, ...]
    skipped: str = ""

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.platforms)


def resolve_platforms(platforms: str | Sequence[str] | None) -> Selection:
    """The platforms to build: None, this machine's; ``"auto"``, also win64 when its compiler is
    installed (else ``skipped`` says why not); a comma-separated string or a sequence of names,
    exactly those (a UserError for an unknown name or a missing cross compiler)."""
    if platforms is None:
        return Selection((NATIVE,))
    if platforms == "auto":
        if WIN64.native or find_cross_compiler():
            return Selection(tuple(PLATFORMS.values()))
        return Selection((NATIVE,), _missing_cross_compiler())
    names = [n.strip() for n in platforms.split(",")] if isinstance(platforms, str) else [str(n) for n in platforms]
    unknown = [n for n in names if n not in PLATFORMS]
    if unknown or not names:
        shown = unknown[0] if unknown else "(none)"
        raise UserError(f"{shown}: not a platform; choose from {', '.join(PLATFORMS)}", field="platforms")
    chosen = tuple(p for p in PLATFORMS.values() if p.name in names)  # in the fixed order, each once
    if any(not p.native for p in chosen) and not find_cross_compiler():
        raise UserError(f"win64: {_missing_cross_compiler()}", field="platforms")
    return Selection(chosen)


def note_skipped(selection: Selection, model_identifier: str) -> None:
    """The one line on stderr for an ``"auto"`` build that left win64 out (nothing otherwise)."""
    if selection.skipped:
        note(f"note: the FMU of {model_identifier} has no win64 binary: {selection.skipped}")


def _objdump() -> str | None:
    """MinGW's objdump, beside the cross compiler (``...-gcc`` -> ``...-objdump``), else on PATH."""
    compiler = find_cross_compiler()
    if compiler and compiler.endswith("gcc"):
        beside = shutil.which(compiler[: -len("gcc")] + "objdump")
        if beside:
            return beside
    return shutil.which(MINGW_PREFIX + "objdump")


def dll_problem(binary: bytes, name: str, function: str) -> str | None:
    """Why the win64 DLL ``binary`` would not load on Windows (None: it is fine), read with MinGW's
    ``objdump -p``: it must be an x86-64 PE DLL that exports ``function`` and imports nothing but
    KERNEL32 and the C runtime (the MinGW runtime is linked in)."""
    objdump = _objdump()
    if objdump is None:
        return f"its binary {name} cannot be checked: {MINGW_PREFIX}objdump not found"
    with scratch_folder("fmu-check-") as scratch:
        library = scratch / name
        library.write_bytes(binary)
        result = subprocess.run([objdump, "-p", str(library)], capture_output=True, text=True)
    dump = result.stdout
    if result.returncode != 0 or "file format pei-x86-64" not in dump or not re.search(r"^\s+DLL$", dump, re.MULTILINE):
        return f"its binary {name} is not a win64 DLL"
    exports = set(re.findall(r"^\s+\[\s*\d+\]\s+([A-Za-z_]\w*)\s*$", dump, re.MULTILINE))
    if function not in exports:
        return f"its binary {name} has no function {function}"
    foreign = [d for d in re.findall(r"DLL Name: (\S+)", dump) if not WINDOWS_DLLS.fullmatch(d)]
    if foreign:
        return f"its binary {name} needs {foreign[0]}, which Windows does not have"
    return None
