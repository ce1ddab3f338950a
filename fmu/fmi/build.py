"""Build FMI 2.0 or FMI 3.0 Co-Simulation FMUs from C: one model description, generated XML and C table, a cache.

A model is described once, as a :class:`ModelSpec`. From it come both ``modelDescription.xml`` and
the C side of the variables (``variables.h``: the struct ``ModelVariables``; ``variables.c``: the
table the generic wrapper in ``fmu/c/common`` uses for value references, types, settability and
bounds, and the start values). :func:`build_fmu` compiles the wrapper, the generated files and the
model's own sources with the system C compiler, zips a standard ``.fmu`` (``binaries/<platform>/``,
``sources/`` with every C file and header, the file list in ``<SourceFiles>``) and keeps it in a
cache keyed by a hash of all inputs, so an unchanged model is not compiled twice. ``platforms``
adds a win64 DLL cross-compiled with MinGW-w64 beside this machine's library (:mod:`fmu.fmi.platforms`).

``fmi_version`` (2, the default, or 3) chooses the face: the same model sources are compiled with
``fmu/c/common/fmi2_wrapper.c`` or, with ``-DFMI_VERSION=3``, with ``fmi3_wrapper.c``; the FMI 3.0
model description and ``sources/buildDescription.xml`` come from :mod:`fmu.fmi.fmi3` (docs/export.md).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import time
import uuid
import xml.etree.ElementTree as ET
import zipfile
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fmpy

from fmu.errors import UserError
from fmu.archives import folder_members, write_zip
from fmu.files import atomic_output, atomic_outputs, new_folder, scratch_folder
from fmu.fmi.description import GENERATION_TOOL, LOG_CATEGORIES, ModelSpec, model_description_xml, variables_header, variables_source
from fmu.fmi.compiler import LIBS, Compile, c_flags, compile_command, compile_library, compile_timeout, find_compiler
from fmu.fmi.fmi3 import FMI3_DEFINE, FMI3_HEADERS, build_description_xml, model_description_xml3
from fmu.fmi.platforms import CROSS_CC_ENV, NATIVE, WIN64, Platform, dll_problem, find_cross_compiler, note_skipped, resolve_platforms

C_DIR = Path(__file__).parent.parent / "c"
# in fmu/c/common: the Co-Simulation core and the model interface, under either face (docs/architecture.md)
COMMON_SOURCES = ("cosim_core.c", "cosim_core.h", "model.h", "fmu_types.h", "vessel_dynamics.h")
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")  # shipped by fmpy
FMI_VERSIONS = (2, 3)
# per FMI version: (files of fmu/c/common, fmpy's headers)
FACES = {
    2: (("fmi2_wrapper.c", *COMMON_SOURCES), FMI_HEADERS),
    3: (("fmi3_wrapper.c", *COMMON_SOURCES), FMI3_HEADERS),
}
CACHE_ENV = "USV_BERTHING_CACHE"


# ---------------------------------------------------------------- generated text


# ---------------------------------------------------------------- compiling, zipping, caching


def cache_root() -> Path:
    """``$USV_BERTHING_CACHE``, else ``$XDG_CACHE_HOME/usv-berthing``, else ``~/.cache/usv-berthing``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "usv-berthing"


def cache_folder(kind: str) -> Path | None:
    """``cache_root()/kind``, made if missing; None when it cannot be (a file in its way, a read-only or
    missing parent such as ``/proc``): the caller builds without the cache (docs/reliability.md)."""
    folder = cache_root() / kind
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return folder


def _fmi_header_dir() -> Path:
    return Path(fmpy.__file__).parent / "c-code"


def check_fmi_version(fmi_version: int | str) -> int:
    """2 or 3 (also "2", "2.0", "3", "3.0"); a UserError otherwise."""
    text = str(fmi_version).strip()
    version = {"2": 2, "2.0": 2, "3": 3, "3.0": 3}.get(text)
    if version is None:
        raise UserError(f"FMI version {fmi_version!r}: choose 2 (FMI 2.0) or 3 (FMI 3.0)")
    return version


def _collect_files(spec: ModelSpec, sources: Sequence[Path], fmi_version: int = 2) -> dict[str, bytes]:
    """All files of sources/ except the generated ones: name -> content (names must be unique)."""
    files: dict[str, bytes] = {}
    common, headers = FACES[fmi_version]
    paths = [C_DIR / "common" / n for n in common] + [_fmi_header_dir() / n for n in headers]
    paths += [Path(p) for p in sources]
    for path in paths:
        assert path.name not in files and path.name not in ("variables.h", "variables.c"), f"duplicate {path.name}"
        try:
            files[path.name] = path.read_bytes()
        except OSError as exc:
            raise UserError(f"{path}: cannot read model source: {exc.strerror}") from exc
    return files


def _defines(fmi_version: int) -> tuple[str, ...]:
    return (f"-D{FMI3_DEFINE[0]}={FMI3_DEFINE[1]}",) if fmi_version == 3 else ()


def platform_flags(platform: Platform) -> tuple[str, ...]:
    """The compiler flags for ``platform``: :func:`c_flags` (the same arithmetic everywhere, no ``-march``;
    ``-Werror`` in the tests), without ``-fPIC`` for Windows (its DLLs are relocatable anyway), plus the
    platform's link flags."""
    if platform.native:
        return c_flags()
    return (*(f for f in c_flags() if f != "-fPIC"), *platform.link_flags)


def _build_key(spec: ModelSpec, files: Mapping[str, bytes], fmi_version: int = 2,
               platforms: Sequence[Platform] = (NATIVE,)) -> str:
    digest = hashlib.sha256()
    if fmi_version == 3:
        digest.update(model_description_xml3(spec, "", GENERATION_TOOL, LOG_CATEGORIES).encode())
        digest.update(build_description_xml(spec.model_identifier, []).encode())
    digest.update(model_description_xml(spec, "", []).encode())
    digest.update(variables_header(spec, "").encode() + variables_source(spec).encode())
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name] + b"\0")
    digest.update(" ".join((os.environ.get("CC", ""), *c_flags(), *_defines(fmi_version), *LIBS, fmpy.platform)).encode())
    if tuple(platforms) != (NATIVE,):  # the key (and GUID) of a build for this machine only is what it always was
        for platform in platforms:
            compiler = "" if platform.native else os.environ.get(CROSS_CC_ENV, "")
            digest.update(" ".join(("platform", platform.name, compiler, *platform_flags(platform))).encode())
    return digest.hexdigest()


def cached_library(name: str, source: Path, identifier: str, flags: Sequence[str] = (), headers: Sequence[Path] = ()) -> Any:
    """The shared library of the one C file ``source`` (:func:`compile_library` with the extra ``flags``), loaded
    with ctypes: built on first use and cached as ``cache_root()/kernels/<name>-<hash>.so`` by a hash of the
    source, its ``headers``, the compiler and every flag, its SHA-256 beside it (``<name>-<hash>.so.sha256``),
    both written atomically and never in place. An entry is loaded only when its bytes have that digest (a
    truncated library ends a process in ``dlopen`` with SIGBUS): a damaged or missing one is built again. A
    cache that cannot be used (a file in its way, read-only) is left as it is: the library is built in a
    temporary folder and loaded from there (docs/reliability.md). Used for MPBE's C rollout and the critics'
    output layer (rlfd.networks.output_layer)."""
    import ctypes

    compiler = find_compiler()
    sources = source.read_bytes() + b"".join(h.read_bytes() for h in headers)
    key = hashlib.sha256(sources + " ".join((compiler, *c_flags(), *flags, *LIBS)).encode()).hexdigest()[:20]
    file_name = f"{name}-{key}.so"

    def build(library: Path) -> None:
        compile_library(compiler, source.parent, [source.name], library, identifier, flags)

    folder = cache_folder("kernels")
    if folder is not None:
        try:
            return ctypes.CDLL(str(_cached_entry(folder / file_name, build)))
        except OSError:  # an entry that cannot be written or does not load: built as without a cache
            pass
    try:
        with scratch_folder(f"usv-berthing-{name}-") as scratch:
            library = scratch / file_name
            build(library)
            return ctypes.CDLL(str(library))  # loaded, it outlives its file
    except OSError as exc:
        raise UserError(f"{identifier}: cannot be built and loaded in the cache {cache_root()} nor in a temporary "
                        f"folder ({' '.join(str(exc).split())})") from None


def _digest_path(library: Path) -> Path:
    return library.with_name(library.name + ".sha256")


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()  # a kernel is some 20 KB


def _intact(library: Path) -> bool:
    """The cached ``library`` is a file whose bytes have the digest recorded beside it when it was built."""
    try:
        return library.is_file() and _digest_path(library).read_text(encoding="ascii").strip() == _file_digest(library)
    except (OSError, UnicodeDecodeError):
        return False


def _cached_entry(library: Path, build: Callable[[Path], None]) -> Path:
    """``library`` in the cache, built by ``build(path)`` with its digest beside it unless it is intact
    (:func:`_intact`); both are written whole (fsynced, renamed over what was there). OSError: the cache
    cannot be written."""
    if not _intact(library):
        with atomic_outputs() as stage:
            partial, digest = stage(library), stage(_digest_path(library))
            build(partial)
            digest.write_text(_file_digest(partial) + "\n", encoding="ascii")
    return library


@contextlib.contextmanager
def _cross_compiles(jobs: Sequence[tuple[str, list[str], str]]) -> Iterator[None]:
    """Run the cross compiles ``jobs`` (compiler, command, identifier) while the block runs (the native
    compile, on another core) and check them after it; if the block fails they are stopped."""
    deadline = time.monotonic() + compile_timeout()
    running: list[tuple[str, Compile, str]] = []
    try:
        for compiler, command, name in jobs:
            running.append((compiler, Compile(command), name))
        yield
    except BaseException:
        for _, compile_, _ in running:
            compile_.stop()
        raise
    for i, (compiler, compile_, name) in enumerate(running):
        try:
            compile_.finish(compiler, name, deadline)
        except BaseException:
            for _, later, _ in running[i + 1:]:
                later.stop()
            raise


def _write_fmu(spec: ModelSpec, files: Mapping[str, bytes], guid: str, target: Path, fmi_version: int = 2,
               platforms: Sequence[Platform] = (NATIVE,)) -> None:
    """Compile for each of ``platforms`` and zip into ``target`` (in a scratch directory next to nothing else)."""
    c_files = sorted(n for n in files if n.endswith(".c")) + ["variables.c"]
    compiler = find_compiler() if NATIVE in platforms else ""
    with scratch_folder(f"fmu-{spec.model_identifier}-") as scratch:
        root = scratch / "fmu"
        source_dir = root / "sources"
        source_dir.mkdir(parents=True)
        for platform in platforms:
            (root / "binaries" / platform.folder(fmi_version)).mkdir(parents=True)
        for name, content in files.items():
            (source_dir / name).write_bytes(content)
        (source_dir / "variables.h").write_text(variables_header(spec, guid))
        (source_dir / "variables.c").write_text(variables_source(spec))
        if fmi_version == 3:
            (root / "modelDescription.xml").write_text(
                model_description_xml3(spec, guid, GENERATION_TOOL, LOG_CATEGORIES))
            (source_dir / "buildDescription.xml").write_text(build_description_xml(spec.model_identifier, c_files))
        else:
            (root / "modelDescription.xml").write_text(model_description_xml(spec, guid, c_files))
        defines = _defines(fmi_version)
        cross = [(p, find_cross_compiler()) for p in platforms if not p.native]
        assert all(c for _, c in cross), "resolve_platforms checked the cross compiler"
        jobs = [(c, compile_command(c, source_dir, c_files, root / p.member(spec.model_identifier, fmi_version),
                                     defines, platform_flags(p)), f"{spec.model_identifier} ({p.name})") for p, c in cross]
        with _cross_compiles(jobs):
            if NATIVE in platforms:
                library = root / NATIVE.member(spec.model_identifier, fmi_version)
                if defines:
                    compile_library(compiler, source_dir, c_files, library, spec.model_identifier, defines)
                else:  # the FMI 2.0 call as before (its five arguments)
                    compile_library(compiler, source_dir, c_files, library, spec.model_identifier)
        write_zip(target, folder_members(root))  # the same sources give the same bytes (docs/export.md)


@dataclass(frozen=True)
class Build:
    """What one build made: the FMU that :func:`fmu_problem` expects."""

    model_identifier: str
    guid: str  # FMI 3.0: the instantiationToken
    fmi_version: int
    platforms: tuple[Platform, ...] = (NATIVE,)

    @property
    def binary(self) -> str:
        """This machine's shared library's member name in the archive."""
        return NATIVE.member(self.model_identifier, self.fmi_version)

    @property
    def binaries(self) -> tuple[str, ...]:
        """The member names of all its binaries."""
        return tuple(p.member(self.model_identifier, self.fmi_version) for p in self.platforms)

    @property
    def instantiate(self) -> str:
        return "fmi3InstantiateCoSimulation" if self.fmi_version == 3 else "fmi2Instantiate"


def fmu_problem(path: Path, build: Build) -> str | None:
    """What is wrong with the FMU file ``path`` as the result of ``build`` (None: nothing): it must be a
    zip whose every member passes its CRC, whose ``modelDescription.xml`` has the version and the
    GUID (instantiationToken) of the build, and whose binaries load and have the instantiate function.

    This machine's binary is loaded here with ctypes (``RTLD_LOCAL``, unloaded again): a damaged cached copy
    never gets that far (the CRC check), so what is loaded is what the compiler wrote, and a garbage
    file fails ``dlopen`` cleanly. About 3.5 ms for the vessel FMU, a subprocess would cost tens of
    milliseconds (docs/reliability.md). A win64 DLL, which cannot be loaded here, is read with MinGW's
    objdump (:func:`fmu.fmi.platforms.dll_problem`: a PE DLL with the function, needing only Windows' own DLLs)."""
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
            if damaged is not None:
                return f"member {damaged} is damaged"
            missing = [m for m in ("modelDescription.xml", *build.binaries) if m not in archive.namelist()]
            if missing:
                return f"no member {missing[0]}"
            root = ET.fromstring(archive.read("modelDescription.xml"))
            binaries = [(p, archive.read(m)) for p, m in zip(build.platforms, build.binaries)]
    except (zipfile.BadZipFile, ET.ParseError, zlib.error, EOFError, NotImplementedError, ValueError) as exc:
        return f"not a readable FMU archive ({type(exc).__name__}: {' '.join(str(exc).split())})"
    version, token = ("3.0", "instantiationToken") if build.fmi_version == 3 else ("2.0", "guid")
    if root.get("fmiVersion") != version or root.get(token) != build.guid:
        return f"modelDescription.xml is not that of this build (fmiVersion {root.get('fmiVersion')}, {token} {root.get(token)})"
    for platform, binary in binaries:
        name = f"{build.model_identifier}{platform.extension}"
        problem = _library_problem(binary, build) if platform.native else dll_problem(binary, name, build.instantiate)
        if problem is not None:
            return problem
    return None


def _library_problem(binary: bytes, build: Build) -> str | None:
    """Why the shared library ``binary`` does not load or lacks the instantiate function (None: it is fine)."""
    import _ctypes
    import ctypes

    instantiate = build.instantiate
    name = build.binary.rsplit("/", 1)[-1]
    with scratch_folder("fmu-check-") as scratch:
        library = scratch / name
        library.write_bytes(binary)
        try:
            loaded = ctypes.CDLL(str(library), mode=os.RTLD_LOCAL | os.RTLD_NOW)
        except OSError as exc:
            return f"its binary {name} does not load ({' '.join(str(exc).replace(str(library), name).split())})"
        try:
            if not hasattr(loaded, instantiate):
                return f"its binary {name} has no function {instantiate}"
        finally:
            _ctypes.dlclose(loaded._handle)
    return None


def _hand_out(source: Path, target: Path, build: Build) -> Path:
    """Copy ``source`` to ``target`` atomically, the copy checked (:func:`fmu_problem`) before it is
    renamed over ``target`` (:class:`_BrokenFMU` if it fails); ``target``'s folder is made only now,
    when the FMU exists, and removed again if the copy fails."""
    with new_folder(target.parent), atomic_output(target) as partial:
        shutil.copyfile(source, partial)
        problem = fmu_problem(partial, build)
        if problem is not None:
            raise _BrokenFMU(problem)
    return target


class _BrokenFMU(Exception):
    """An FMU that :func:`fmu_problem` refuses (turned into a UserError by :func:`build_fmu`)."""


def _fresh_build(spec: ModelSpec, files: Mapping[str, bytes], build: Build, target: Path) -> None:
    """Compile and zip into ``target`` and check the result: a compiler that wrote garbage is one
    UserError line, and ``target`` is not written (it is written atomically)."""
    with atomic_output(target) as partial:
        _write_fmu(spec, files, build.guid, partial, build.fmi_version, build.platforms)
        problem = fmu_problem(partial, build)
        if problem is not None:
            dll = f"{spec.model_identifier}{WIN64.extension}" in problem and not WIN64.native
            compiler = find_cross_compiler() if dll else find_compiler()
            raise UserError(f"C compiler {compiler} built a broken FMU of {spec.model_identifier}: {problem}")


def build_fmu(spec: ModelSpec, sources: Sequence[Path], out_path: Path, *, use_cache: bool = True,
              fmi_version: int = 2, platforms: str | Sequence[str] | None = None) -> Path:
    """Build the FMU of ``spec`` from the model's own ``sources`` (its model.c, config.h and any extra
    .c/.h files; the generic wrapper and the generated variable files are added) into ``out_path``,
    as an FMI 2.0 (``fmi_version=2``, the default) or FMI 3.0 (``3``) Co-Simulation FMU, with binaries
    for ``platforms`` (:func:`fmu.fmi.platforms.resolve_platforms`: None, this machine's only; ``"auto"``,
    also win64 when MinGW-w64 is installed, else one line on stderr says the FMU has none).

    A cached build is reused while sources, spec, version and flags are unchanged. Every FMU is
    checked (:func:`fmu_problem`) before it enters the cache and again as it is copied out: a broken
    one is one UserError line, a damaged cache entry is removed (the next build compiles again).
    ``out_path``'s folder is made only once the FMU exists. Returns ``out_path``."""
    out_path = Path(out_path)
    fmi_version = check_fmi_version(fmi_version)
    selection = resolve_platforms(platforms)
    files = _collect_files(spec, sources, fmi_version)
    key = _build_key(spec, files, fmi_version, selection.platforms)
    build = Build(spec.model_identifier, "{" + str(uuid.UUID(hex=key[:32])) + "}", fmi_version, selection.platforms)
    written = _build_cached(spec, files, build, key, out_path, use_cache)
    note_skipped(selection, spec.model_identifier)  # only once the FMU exists (docs/reliability.md: one line for an error)
    return written


def _build_cached(spec: ModelSpec, files: Mapping[str, bytes], build: Build, key: str, out_path: Path,
                  use_cache: bool) -> Path:
    """:func:`build_fmu` once the build is known: from the cache (filled first if need be) or afresh."""
    fmi_version = build.fmi_version
    suffix = "-fmi3" if fmi_version == 3 else ""
    folder = cache_folder("fmu") if use_cache else None
    try:
        if folder is not None:
            cached = folder / f"{spec.model_identifier}{suffix}-{key[:20]}.fmu"
            try:
                if not cached.is_file():
                    _fresh_build(spec, files, build, cached)
            except OSError:
                pass  # a cache that cannot be written (read-only, full, a folder in the way): build without it
            else:
                try:
                    return _hand_out(cached, out_path, build)
                except _BrokenFMU as exc:
                    cached.unlink(missing_ok=True)
                    raise UserError(f"{cached}: the cached build of {spec.model_identifier} is damaged ({exc}): "
                                    "removed it, run again to rebuild") from None
        with scratch_folder(f"fmu-{spec.model_identifier}-") as scratch:
            fresh = scratch / out_path.name
            _fresh_build(spec, files, build, fresh)
            return _hand_out(fresh, out_path, build)
    except _BrokenFMU as exc:  # a checked build changed on its way out: not expected
        raise UserError(f"{out_path}: the FMU of {spec.model_identifier} is broken ({exc})") from None
    except OSError as exc:
        raise UserError(f"{out_path}: cannot write the FMU: {exc.strerror or exc}") from exc


# ---------------------------------------------------------------- the vessel
