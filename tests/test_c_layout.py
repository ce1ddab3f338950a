"""The layout of the C tree (docs/architecture.md, "The C tree"): one Co-Simulation core under two thin
FMI faces, no copied runs between the faces or between the fuzz drivers, every C build of the tests
with ``-Werror``, every FMU's sources/ compiling alone, and the FMUs' outputs those of before."""

from __future__ import annotations

import hashlib
import importlib.util
import re
import shutil
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from fmu.fmi import build
from fmu.fmi import compiler as cc
from fmu.errors import UserError

ROOT = Path(__file__).resolve().parent.parent
COMMON = ROOT / "fmu" / "c" / "common"
FUZZ = ROOT / "fmu" / "c" / "fuzz"
MIN_LINES = 6  # a run of this many shared lines is a copy (the `duplicates` tool's default)


def _load_fuzz_script():
    spec = importlib.util.spec_from_file_location("fuzz_fmi", ROOT / "scripts" / "fuzz_fmi.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("fuzz_fmi", module)
    spec.loader.exec_module(module)
    return module


fuzz = _load_fuzz_script()


# ---------------------------------------------------------------- no copied runs

_TOKEN = re.compile(r'"(?:\\.|[^"\\])*"|\'(?:\\.|[^\'\\])*\'|[A-Za-z_]\w*|\d[\w.]*|\S')


def _code_lines(path: Path) -> list[str]:
    """The lines that count, each as its shape: comments, blank lines, includes and lone punctuation
    dropped, names, numbers and strings made alike (as `duplicates --help` describes)."""
    text = re.sub(r"/\*.*?\*/", lambda m: "\n" * m.group(0).count("\n"), path.read_text(), flags=re.S)
    shapes = []
    for line in text.splitlines():
        line = line.split("//", 1)[0].strip()
        if not line or line.startswith("#include") or re.fullmatch(r"[{}()\[\];,\\]+", line):
            continue
        shapes.append(" ".join("N" if t[0].isalpha() or t[0] == "_" else "0" if t[0].isdigit() else
                               "S" if t[0] in "\"'" else t for t in _TOKEN.findall(line)))
    return shapes


def shared_runs(a: Path, b: Path, n: int = MIN_LINES) -> list[str]:
    """The runs of ``n`` lines of the same shape that both files hold (the first line of each)."""
    windows = lambda lines: {tuple(lines[i:i + n]) for i in range(len(lines) - n + 1)}  # noqa: E731
    return sorted(w[0] for w in windows(_code_lines(a)) & windows(_code_lines(b)))


PAIRS = {"faces": (COMMON / "fmi2_wrapper.c", COMMON / "fmi3_wrapper.c"),
         "fuzz drivers": (FUZZ / "fuzz_driver.c", FUZZ / "fuzz3_driver.c")}


@pytest.mark.parametrize("pair", PAIRS)
def test_the_pair_shares_no_run_of_six_lines(pair: str) -> None:
    a, b = PAIRS[pair]
    assert not shared_runs(a, b), f"{a.name} and {b.name} share runs: {shared_runs(a, b)[:5]}"


@pytest.mark.skipif(shutil.which("duplicates") is None, reason="the duplicates tool is not installed")
@pytest.mark.parametrize("pair", PAIRS)
def test_duplicates_finds_no_pair_between_the_two_files(pair: str, tmp_path: Path) -> None:
    for path in PAIRS[pair]:
        shutil.copy(path, tmp_path / path.name)
    report = subprocess.run(["duplicates", "--repo", str(tmp_path), "--most", "40"], capture_output=True, text=True).stdout
    names = [p.name for p in PAIRS[pair]]
    rows = [r for r in report.splitlines() if all(n in r for n in names)]
    assert not rows and "incomplete" not in report, report


def test_the_own_check_sees_a_copied_run(tmp_path: Path) -> None:
    """The check above is not blind: a renamed copy of six lines of the core is found."""
    core = COMMON / "cosim_core.c"
    lines = core.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("fmi2Status cosim_free_state("))
    (tmp_path / "copy.c").write_text("\n".join(lines[start:start + 12]).replace("cosim_", "other_") + "\n")
    assert shared_runs(core, tmp_path / "copy.c")


# ---------------------------------------------------------------- -Werror


def test_c_warnings_are_errors_in_the_tests_and_warnings_for_users(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "warns.c").write_text("int f(int x) { int unused; return x; }\n")
    compiler = cc.find_compiler()
    monkeypatch.setenv(cc.WERROR_ENV, "1")  # what tests/conftest.py sets for every build of the tests
    with pytest.raises(UserError, match="unused"):
        build.compile_library(compiler, tmp_path, ["warns.c"], tmp_path / "warns.so", "warns")
    monkeypatch.delenv(cc.WERROR_ENV)  # a user's build: a warning is a warning
    build.compile_library(compiler, tmp_path, ["warns.c"], tmp_path / "warns.so", "warns")
    assert (tmp_path / "warns.so").is_file()


def test_the_build_key_follows_werror_and_the_core(monkeypatch: pytest.MonkeyPatch) -> None:
    from fmu.fmi.models import VESSEL_SOURCES, VESSEL_SPEC

    for version in build.FMI_VERSIONS:
        files = build._collect_files(VESSEL_SPEC, VESSEL_SOURCES, version)
        assert {"cosim_core.c", "cosim_core.h", f"fmi{version}_wrapper.c"} <= set(files)
        key = build._build_key(VESSEL_SPEC, files, version)
        changed = {**files, "cosim_core.c": files["cosim_core.c"] + b"\n"}
        assert build._build_key(VESSEL_SPEC, changed, version) != key
        monkeypatch.setenv(cc.WERROR_ENV, "0")
        assert build._build_key(VESSEL_SPEC, files, version) != key
        monkeypatch.setenv(cc.WERROR_ENV, "1")


# ---------------------------------------------------------------- every FMU: its sources/ compile alone, its outputs


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], Path]:
    """Vessel, controller (a small random actor with governor and drift estimate), environment with a
    current field and the uniform one, FMI 2.0 and 3.0, built from the current sources (no cache)."""
    from fmu.environment.model import build_environment_fmu

    work = tmp_path_factory.mktemp("layout_fmus")
    built = {}
    for version in build.FMI_VERSIONS:
        for kind in fuzz.FMUS:
            built[kind, version] = fuzz.build_fmu(kind, work / f"{kind}{version}", "random", fmi_version=version)
        built["environment-uniform", version] = build_environment_fmu(work / f"uniform{version}", use_cache=False,
                                                                       fmi_version=version)
    return built


def _listed_sources(path: Path, version: int) -> list[str]:
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(path) as archive:
        if version == 3:
            root = ET.fromstring(archive.read("sources/buildDescription.xml"))
            return [e.get("name") for e in root.iter("SourceFile")]
        root = ET.fromstring(archive.read("modelDescription.xml"))
        return [e.get("name") for e in root.iter("File")]


def test_every_fmu_lists_the_core_and_its_sources_compile_alone(fmus: dict[tuple[str, int], Path], tmp_path: Path) -> None:
    for (kind, version), path in fmus.items():
        listed = _listed_sources(path, version)
        assert {"cosim_core.c", f"fmi{version}_wrapper.c", "model.c", "variables.c"} <= set(listed), (kind, listed)
        sources = fuzz.extract_sources(path, tmp_path / f"{kind}{version}")
        defines = build._defines(version)
        command = [cc.find_compiler(), *cc.CFLAGS, "-Werror", *defines, "-I", str(sources),
                   "-o", str(tmp_path / f"{kind}{version}.so"), *(str(sources / n) for n in listed), *cc.LIBS]
        result = subprocess.run(command, capture_output=True, text=True)
        assert result.returncode == 0, (kind, version, result.stderr[-2000:])


# sha256 of the float64 outputs of _trajectory, by the FMUs of main before the core was split out
# (commit 064a989); the same for both faces
BEFORE = {
    "vessel": "ae4c16d442882b127697c88cbfdc513256602d51bb65c65645d4d2614729d829",
    "controller": "6ad9fadbaa5dcdb9c6ca2294aeea21515b70196d38427286a988cee4aeac623b",
    "environment": "7df3fe8daf10ee351ec7664ba853e8ab763cdebb277f9bd3e0e3c7cb77f1488c",
    "environment-uniform": "f3f65f83917632ebc18daefcbdf8515f83e937fcceb3503d544b3391722326e9",
}
PARAMETERS = {"current_speed": 0.2, "current_direction": 0.5, "wind_speed": 3.0, "wind_direction": -1.0, "gust_std": 0.7,
              "relative_wind": 1, "seed": 7, "u0": 0.1, "psi0": 0.3, "integrator": 1, "h": 0.3}


def _trajectory(path: Path, version: int) -> str:
    """60 steps of 1 s on scripted inputs (parameters of PARAMETERS where the FMU has them), the FMU
    state saved at step 20, serialized, deserialized and restored at step 40: sha256 of all outputs read."""
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    md = fmpy.read_model_description(str(path))
    slave = (FMU3Slave if version == 3 else FMU2Slave)(
        guid=md.guid, unzipDirectory=fmpy.extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    get_real, set_real = (slave.getFloat64, slave.setFloat64) if version == 3 else (slave.getReal, slave.setReal)
    set_integer = slave.setInt32 if version == 3 else slave.setInteger
    slave.instantiate()
    by_name = {v.name: v for v in md.modelVariables}
    for name, value in PARAMETERS.items():
        if name in by_name:
            integer = isinstance(value, int) and by_name[name].type in ("Integer", "Int32")
            (set_integer if integer else set_real)([by_name[name].valueReference], [value if integer else float(value)])
    if version == 3:
        slave.enterInitializationMode(startTime=0.0)
    else:
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
    slave.exitInitializationMode()
    real = ("Real", "Float64")
    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input" and v.type in real]
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type in real]
    values: list[float] = []
    t, saved = 0.0, None
    for k in range(60):
        if inputs:
            set_real(inputs, [0.3 * np.sin(0.17 * k + j) * (1 + j) for j in range(len(inputs))])
        values += get_real(outputs)
        if k == 20:
            saved = slave.getFMUState() if version == 3 else slave.getFMUstate()
        slave.doStep(currentCommunicationPoint=t, communicationStepSize=1.0)
        t += 1.0
        values += get_real(outputs)
        if k == 40:
            if version == 3:
                slave.setFMUState(slave.deserializeFMUState(slave.serializeFMUState(saved)))
            else:
                slave.setFMUstate(slave.deSerializeFMUstate(slave.serializeFMUstate(saved)))
            t = 20.0
    slave.terminate()
    slave.freeInstance()
    return hashlib.sha256(struct.pack(f"<{len(values)}d", *values)).hexdigest()


@pytest.mark.skipif(fmpy.platform != "linux64", reason="the digests were taken on linux64 (gcc, glibc's libm)")
def test_every_fmus_outputs_are_those_of_before(fmus: dict[tuple[str, int], Path]) -> None:
    got = {key: _trajectory(path, key[1]) for key, path in fmus.items()}
    assert got == {(kind, version): BEFORE[kind] for kind, version in fmus}
