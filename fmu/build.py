"""Build FMI 2.0 or FMI 3.0 Co-Simulation FMUs from C: one model description, generated XML and C table, a cache.

A model is described once, as a :class:`ModelSpec`. From it come both ``modelDescription.xml`` and
the C side of the variables (``variables.h``: the struct ``ModelVariables``; ``variables.c``: the
table the generic wrapper in ``fmu/c/common`` uses for value references, types, settability and
bounds, and the start values). :func:`build_fmu` compiles the wrapper, the generated files and the
model's own sources with the system C compiler, zips a standard ``.fmu`` (``binaries/<platform>/``,
``sources/`` with every C file and header, the file list in ``<SourceFiles>``) and keeps it in a
cache keyed by a hash of all inputs, so an unchanged model is not compiled twice.

``fmi_version`` (2, the default, or 3) chooses the face: the same model sources are compiled with
``fmu/c/common/fmi2_wrapper.c`` or, with ``-DFMI_VERSION=3``, with ``fmi3_wrapper.c``; the FMI 3.0
model description and ``sources/buildDescription.xml`` come from :mod:`fmu.fmi3` (docs/export.md).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import subprocess
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
import zlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import fmpy
from fmpy.util import create_zip_archive

from fmu.annotations import add_annotations
from fmu.errors import UserError
from fmu.files import atomic_output
from fmu.fmi3 import FMI3_DEFINE, FMI3_HEADERS, build_description_xml, model_description_xml3

C_DIR = Path(__file__).parent / "c"
COMMON_SOURCES = ("fmi2_wrapper.c", "model.h", "fmu_types.h", "vessel_dynamics.h")  # in fmu/c/common
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")  # shipped by fmpy
FMI_VERSIONS = (2, 3)
# per FMI version: (files of fmu/c/common, fmpy's headers)
FACES = {
    2: (COMMON_SOURCES, FMI_HEADERS),
    3: (("fmi3_wrapper.c", *COMMON_SOURCES[1:]), FMI3_HEADERS),
}
CFLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra")
LIBS = ("-lm",)
LOG_CATEGORIES = ("logStatusError", "logModel")  # must match LOG_CATEGORIES in fmi2_wrapper.c
GENERATION_TOOL = "usv-berthing"
CACHE_ENV = "USV_BERTHING_CACHE"

# ModelState bits of fmu/c/common/fmu_types.h that matter for settability
_INSTANTIATED, _INITIALIZATION_MODE, _STEP_COMPLETE = 1 << 0, 1 << 1, 1 << 2
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
    .split()
)


@dataclass(frozen=True)
class VariableSpec:
    """One FMI scalar variable. ``depends_on`` (outputs only): the inputs it depends on without delay."""

    name: str
    causality: str  # "parameter" | "input" | "output" | "local"
    type: str = "Real"  # "Real" | "Integer"
    start: float | int | None = None
    unit: str = ""
    description: str = ""
    variability: str = ""  # default: parameters fixed, Reals continuous, Integers discrete
    initial: str = ""  # "exact" | "approx" | "calculated" | "" (FMI default)
    min: float | None = None
    max: float | None = None
    depends_on: tuple[str, ...] = ()

    @property
    def resolved_variability(self) -> str:
        if self.variability:
            return self.variability
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"

    @property
    def c_type(self) -> str:
        return "double" if self.type == "Real" else "int"

    def settable_mask(self) -> int:
        """States in which fmi2Set* may write this variable (FMI 2.0 section 2.2.7 and 4.2.4)."""
        if self.causality == "parameter":
            tunable = self.resolved_variability == "tunable"
            return _INSTANTIATED | _INITIALIZATION_MODE | (_STEP_COMPLETE if tunable else 0)
        if self.causality == "input":
            return _INSTANTIATED | _INITIALIZATION_MODE | _STEP_COMPLETE
        if self.initial == "exact":
            return _INSTANTIATED | _INITIALIZATION_MODE
        if self.initial == "approx":
            return _INSTANTIATED
        return 0


@dataclass(frozen=True)
class ModelSpec:
    """Everything the model description and the generated C table need, written once."""

    model_identifier: str
    description: str
    variables: tuple[VariableSpec, ...]
    units: Mapping[str, Mapping[str, int]] = field(default_factory=dict)  # unit -> SI base exponents
    step_size: float = 1.0  # DefaultExperiment
    stop_time: float = 150.0
    attributes: Mapping[str, str] = field(default_factory=dict)  # extra fmiModelDescription attributes
    annotations: Mapping[str, str] = field(default_factory=dict)  # VendorAnnotations (fmu.annotations)

    def __post_init__(self) -> None:
        names = [v.name for v in self.variables]
        assert re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", self.model_identifier), self.model_identifier
        assert len(set(names)) == len(names), f"duplicate variable names in {self.model_identifier}"
        inputs = {v.name for v in self.variables if v.causality == "input"}
        for v in self.variables:
            assert re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", v.name) and v.name not in _C_KEYWORDS, v.name
            assert v.causality in ("parameter", "input", "output", "local"), v.name
            assert v.type in ("Real", "Integer"), v.name
            assert v.unit == "" or v.unit in self.units, f"{v.name}: unit {v.unit!r} not defined"
            assert set(v.depends_on) <= inputs and (not v.depends_on or v.causality == "output"), v.name
            needs_start = v.causality in ("parameter", "input") or v.initial in ("exact", "approx")
            assert (v.start is not None) == needs_start, f"{v.name}: start value and initial disagree"
            assert v.start is None or float(v.start) == float(v.start) and abs(float(v.start)) != float("inf"), v.name

    def variable(self, name: str) -> VariableSpec:
        return next(v for v in self.variables if v.name == name)

    def value_reference(self, name: str) -> int:
        """Value references are positions in ``variables``, from 1."""
        return [v.name for v in self.variables].index(name) + 1


# ---------------------------------------------------------------- generated text


def _number(value: float | int, type_: str) -> str:
    return str(int(value)) if type_ == "Integer" else repr(float(value))


def add_common_elements(root: ET.Element, spec: ModelSpec, log_categories: Sequence[str]) -> None:
    """UnitDefinitions, LogCategories and DefaultExperiment: the same in FMI 2.0 and 3.0 model descriptions."""
    if spec.units:
        units = ET.SubElement(root, "UnitDefinitions")
        for name, exponents in spec.units.items():
            unit = ET.SubElement(units, "Unit", {"name": name})
            ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in exponents.items()})
    categories = ET.SubElement(root, "LogCategories")
    for name in log_categories:
        ET.SubElement(categories, "Category", {"name": name})
    ET.SubElement(
        root, "DefaultExperiment", {"startTime": "0.0", "stopTime": repr(spec.stop_time), "stepSize": repr(spec.step_size)}
    )


def model_description_xml(spec: ModelSpec, guid: str, source_files: Sequence[str]) -> str:
    """The FMI 2.0 ``modelDescription.xml`` of ``spec``; ``source_files``: the .c files for <SourceFiles>."""
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": spec.model_identifier,
            "guid": guid,
            "description": spec.description,
            "generationTool": GENERATION_TOOL,
            "variableNamingConvention": "flat",
            "numberOfEventIndicators": "0",
            **spec.attributes,
        },
    )
    cs = ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": spec.model_identifier,
            "needsExecutionTool": "false",
            "canHandleVariableCommunicationStepSize": "true",
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canRunAsynchronuously": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "true",
            "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "false",
        },
    )
    files = ET.SubElement(cs, "SourceFiles")
    for name in source_files:
        ET.SubElement(files, "File", {"name": name})
    add_common_elements(root, spec, LOG_CATEGORIES)
    if spec.annotations:
        add_annotations(root, spec.annotations)
    variables = ET.SubElement(root, "ModelVariables")
    for index, v in enumerate(spec.variables, start=1):
        attributes = {"name": v.name, "valueReference": str(index), "causality": v.causality, "variability": v.resolved_variability}
        if v.initial:
            attributes["initial"] = v.initial
        if v.description:
            attributes["description"] = v.description
        scalar = ET.SubElement(variables, "ScalarVariable", attributes)
        typed: dict[str, str] = {}
        if v.unit:
            typed["unit"] = v.unit
        for key in ("min", "max"):
            if getattr(v, key) is not None:
                typed[key] = _number(getattr(v, key), v.type)
        if v.start is not None:
            typed["start"] = _number(v.start, v.type)
        ET.SubElement(scalar, v.type, typed)
    structure = ET.SubElement(root, "ModelStructure")
    outputs = ET.SubElement(structure, "Outputs")
    for v in spec.variables:
        if v.causality == "output":
            dependencies = " ".join(str(spec.value_reference(n)) for n in v.depends_on)
            ET.SubElement(outputs, "Unknown", {"index": str(spec.value_reference(v.name)), "dependencies": dependencies})
    initial_unknowns = [v for v in spec.variables if v.causality == "output" and v.initial in ("", "approx", "calculated")]
    if initial_unknowns:
        unknowns = ET.SubElement(structure, "InitialUnknowns")
        for v in initial_unknowns:  # dependencies omitted: may depend on all knowns
            ET.SubElement(unknowns, "Unknown", {"index": str(spec.value_reference(v.name))})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def variables_header(spec: ModelSpec, guid: str) -> str:
    """``variables.h``: identifier, token, the struct of all variables and their value references."""
    assert len(guid) < 64
    lines = [
        f"/* Generated by fmu/build.py from the ModelSpec of {spec.model_identifier}: do not edit. */",
        "#ifndef GENERATED_VARIABLES_H",
        "#define GENERATED_VARIABLES_H",
        '#include "fmu_types.h"',
        "",
        f'#define MODEL_IDENTIFIER_STRING "{spec.model_identifier}"',
        f'#define INSTANTIATION_TOKEN "{guid}"',
        f"#define N_VARIABLES {len(spec.variables)}",
        "",
        "typedef struct {",
    ]
    for v in spec.variables:
        unit = f" [{v.unit}]" if v.unit else ""
        lines.append(f"    {v.c_type} {v.name}; /* {v.causality}{unit} {v.description} */")
    lines += ["} ModelVariables;", ""]
    lines += [f"#define VR_{v.name} {spec.value_reference(v.name)}u" for v in spec.variables]
    lines += [
        "",
        "extern const VariableInfo VARIABLES[N_VARIABLES];",
        "void set_start_values(ModelVariables *v);",
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def variables_source(spec: ModelSpec) -> str:
    """``variables.c``: the variable table (sorted by value reference) and the start values."""

    def bound(value: float | None, default: str) -> str:
        return default if value is None else repr(float(value))

    lines = [
        f"/* Generated by fmu/build.py from the ModelSpec of {spec.model_identifier}: do not edit. */",
        "#include <math.h>",
        "#include <stddef.h>",
        '#include "variables.h"',
        "",
        "const VariableInfo VARIABLES[N_VARIABLES] = {",
    ]
    for v in spec.variables:
        kind = "VAR_REAL" if v.type == "Real" else "VAR_INTEGER"
        lines.append(
            f"    {{VR_{v.name}, {kind}, offsetof(ModelVariables, {v.name}), {v.settable_mask()}, "
            f'{bound(v.min, "-INFINITY")}, {bound(v.max, "INFINITY")}, "{v.name}"}},'
        )
    lines += ["};", "", "void set_start_values(ModelVariables *v) {"]
    for v in spec.variables:
        if v.start is not None:
            lines.append(f"    v->{v.name} = {_number(v.start, v.type)};")
    lines += ["}", ""]
    return "\n".join(lines)


# ---------------------------------------------------------------- compiling, zipping, caching


def cache_root() -> Path:
    """``$USV_BERTHING_CACHE``, else ``$XDG_CACHE_HOME/usv-berthing``, else ``~/.cache/usv-berthing``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "usv-berthing"


def find_compiler() -> str:
    """The C compiler: ``$CC`` if set, else cc, gcc or clang on PATH; a UserError if there is none."""
    requested = os.environ.get("CC")
    if requested:
        found = shutil.which(requested)
        if not found:
            raise UserError(f"C compiler {requested!r} (from $CC) not found: install it or unset CC")
        return found
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return found
    raise UserError("no C compiler found (cc, gcc or clang): install one (e.g. apt-get install gcc) or set CC")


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


def _build_key(spec: ModelSpec, files: Mapping[str, bytes], fmi_version: int = 2) -> str:
    digest = hashlib.sha256()
    if fmi_version == 3:
        digest.update(model_description_xml3(spec, "", GENERATION_TOOL, LOG_CATEGORIES).encode())
        digest.update(build_description_xml(spec.model_identifier, []).encode())
    digest.update(model_description_xml(spec, "", []).encode())
    digest.update(variables_header(spec, "").encode() + variables_source(spec).encode())
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name] + b"\0")
    digest.update(" ".join((os.environ.get("CC", ""), *CFLAGS, *_defines(fmi_version), *LIBS, fmpy.platform)).encode())
    return digest.hexdigest()


def compile_library(compiler: str, source_dir: Path, c_files: Sequence[str], library: Path, identifier: str,
                    defines: Sequence[str] = ()) -> None:
    """Compile ``c_files`` of ``source_dir`` into the shared library ``library`` with the package's C flags
    (``CFLAGS``, ``LIBS``) and ``defines`` (any extra flags); a failure is one UserError line naming
    ``identifier`` and the compiler's first error. Used for the FMUs and for MPBE's C rollout."""
    command = [compiler, *CFLAGS, *defines, "-I", str(source_dir), "-o", str(library), *(str(source_dir / f) for f in c_files), *LIBS]
    result = subprocess.run(command, capture_output=True, text=True, errors="replace")  # any bytes a compiler says
    if result.returncode != 0:
        first = next((line for line in result.stderr.splitlines() if "error" in line), result.stderr.strip()[:300])
        first = " ".join(first.split()) or f"exit status {result.returncode}, no message"
        raise UserError(f"C compiler {compiler} failed on {identifier}: {first}")


def _write_fmu(spec: ModelSpec, files: Mapping[str, bytes], guid: str, target: Path, fmi_version: int = 2) -> None:
    """Compile and zip into ``target`` (in a scratch directory next to nothing else)."""
    c_files = sorted(n for n in files if n.endswith(".c")) + ["variables.c"]
    compiler = find_compiler()
    with tempfile.TemporaryDirectory(prefix=f"fmu-{spec.model_identifier}-") as scratch:
        root = Path(scratch) / "fmu"
        source_dir = root / "sources"
        binary_dir = root / "binaries" / (fmpy.platform_tuple if fmi_version == 3 else fmpy.platform)
        source_dir.mkdir(parents=True)
        binary_dir.mkdir(parents=True)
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
        library = binary_dir / (spec.model_identifier + fmpy.sharedLibraryExtension)
        defines = _defines(fmi_version)
        if defines:
            compile_library(compiler, source_dir, c_files, library, spec.model_identifier, defines)
        else:  # the FMI 2.0 call as before (its five arguments)
            compile_library(compiler, source_dir, c_files, library, spec.model_identifier)
        create_zip_archive(str(target), str(root))


@dataclass(frozen=True)
class Build:
    """What one build made: the FMU that :func:`fmu_problem` expects."""

    model_identifier: str
    guid: str  # FMI 3.0: the instantiationToken
    fmi_version: int

    @property
    def binary(self) -> str:
        """The shared library's member name in the archive."""
        folder = fmpy.platform_tuple if self.fmi_version == 3 else fmpy.platform
        return f"binaries/{folder}/{self.model_identifier}{fmpy.sharedLibraryExtension}"


def fmu_problem(path: Path, build: Build) -> str | None:
    """What is wrong with the FMU file ``path`` as the result of ``build`` (None: nothing): it must be a
    zip whose every member passes its CRC, whose ``modelDescription.xml`` has the version and the
    GUID (instantiationToken) of the build, and whose binary loads and has the instantiate function.

    The binary is loaded here with ctypes (``RTLD_LOCAL``, unloaded again): a damaged cached copy
    never gets that far (the CRC check), so what is loaded is what the compiler wrote, and a garbage
    file fails ``dlopen`` cleanly. About 3.5 ms for the vessel FMU, a subprocess would cost tens of
    milliseconds (docs/reliability.md)."""
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
            if damaged is not None:
                return f"member {damaged} is damaged"
            missing = [m for m in ("modelDescription.xml", build.binary) if m not in archive.namelist()]
            if missing:
                return f"no member {missing[0]}"
            root = ET.fromstring(archive.read("modelDescription.xml"))
            binary = archive.read(build.binary)
    except (zipfile.BadZipFile, ET.ParseError, zlib.error, EOFError, NotImplementedError, ValueError) as exc:
        return f"not a readable FMU archive ({type(exc).__name__}: {' '.join(str(exc).split())})"
    version, token = ("3.0", "instantiationToken") if build.fmi_version == 3 else ("2.0", "guid")
    if root.get("fmiVersion") != version or root.get(token) != build.guid:
        return f"modelDescription.xml is not that of this build (fmiVersion {root.get('fmiVersion')}, {token} {root.get(token)})"
    return _library_problem(binary, build)


def _library_problem(binary: bytes, build: Build) -> str | None:
    """Why the shared library ``binary`` does not load or lacks the instantiate function (None: it is fine)."""
    import _ctypes
    import ctypes

    instantiate = "fmi3InstantiateCoSimulation" if build.fmi_version == 3 else "fmi2Instantiate"
    name = build.binary.rsplit("/", 1)[-1]
    with tempfile.TemporaryDirectory(prefix="fmu-check-") as scratch:
        library = Path(scratch) / name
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


@contextlib.contextmanager
def created_folder(folder: Path) -> Iterator[None]:
    """``folder`` and its missing parents, made for the block and removed again (the ones made here,
    if empty) when it fails: a failed run leaves no folder behind (docs/reliability.md)."""
    folder = Path(folder)
    missing = [p for p in (folder, *folder.parents) if not p.exists()]
    folder.mkdir(parents=True, exist_ok=True)
    try:
        yield
    except BaseException:
        for made in missing:  # deepest first
            try:
                made.rmdir()
            except OSError:
                break  # not empty (someone else's file) or gone: leave it and its parents
        raise


def _hand_out(source: Path, target: Path, build: Build) -> Path:
    """Copy ``source`` to ``target`` atomically, the copy checked (:func:`fmu_problem`) before it is
    renamed over ``target`` (:class:`_BrokenFMU` if it fails); ``target``'s folder is made only now,
    when the FMU exists, and removed again if the copy fails."""
    with created_folder(target.parent), atomic_output(target) as partial:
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
        _write_fmu(spec, files, build.guid, partial, build.fmi_version)
        problem = fmu_problem(partial, build)
        if problem is not None:
            raise UserError(f"C compiler {find_compiler()} built a broken FMU of {spec.model_identifier}: {problem}")


def build_fmu(spec: ModelSpec, sources: Sequence[Path], out_path: Path, *, use_cache: bool = True,
              fmi_version: int = 2) -> Path:
    """Build the FMU of ``spec`` from the model's own ``sources`` (its model.c, config.h and any extra
    .c/.h files; the generic wrapper and the generated variable files are added) into ``out_path``,
    as an FMI 2.0 (``fmi_version=2``, the default) or FMI 3.0 (``3``) Co-Simulation FMU.

    A cached build is reused while sources, spec, version and flags are unchanged. Every FMU is
    checked (:func:`fmu_problem`) before it enters the cache and again as it is copied out: a broken
    one is one UserError line, a damaged cache entry is removed (the next build compiles again).
    ``out_path``'s folder is made only once the FMU exists. Returns ``out_path``."""
    out_path = Path(out_path)
    fmi_version = check_fmi_version(fmi_version)
    files = _collect_files(spec, sources, fmi_version)
    key = _build_key(spec, files, fmi_version)
    build = Build(spec.model_identifier, "{" + str(uuid.UUID(hex=key[:32])) + "}", fmi_version)
    suffix = "-fmi3" if fmi_version == 3 else ""
    cached = cache_root() / "fmu" / f"{spec.model_identifier}{suffix}-{key[:20]}.fmu"
    try:
        if use_cache:
            try:
                if not cached.is_file():
                    cached.parent.mkdir(parents=True, exist_ok=True)
                    _fresh_build(spec, files, build, cached)
            except PermissionError:
                pass  # unwritable cache: build without it
            else:
                try:
                    return _hand_out(cached, out_path, build)
                except _BrokenFMU as exc:
                    cached.unlink(missing_ok=True)
                    raise UserError(f"{cached}: the cached build of {spec.model_identifier} is damaged ({exc}): "
                                    "removed it, run again to rebuild") from None
        with tempfile.TemporaryDirectory(prefix=f"fmu-{spec.model_identifier}-") as scratch:
            fresh = Path(scratch) / out_path.name
            _fresh_build(spec, files, build, fresh)
            return _hand_out(fresh, out_path, build)
    except _BrokenFMU as exc:  # a checked build changed on its way out: not expected
        raise UserError(f"{out_path}: the FMU of {spec.model_identifier} is broken ({exc})") from None
    except OSError as exc:
        raise UserError(f"{out_path}: cannot write the FMU: {exc.strerror or exc}") from exc


# ---------------------------------------------------------------- the vessel
