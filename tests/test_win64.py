"""FMUs for the platforms FMI tools run on: win64 DLLs beside the Linux library, checked under Wine,
and sources/ that compile alone (docs/export.md, "Platforms").

A small FMI host of our own (tests/c/fmu_host.c) is compiled twice, natively and with MinGW-w64; it
drives the linux64 .so natively and the win64 .dll under Wine with the same script, and prints every
double as its IEEE bits, so the two binaries are compared bit for bit. In CI (``CI=true``) a missing
tool (x86_64-w64-mingw32-gcc, wine, cmake) is a failure, elsewhere a skip.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import struct
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description

from fmu.fmi import build, platforms
from fmu.harbor.harbor import paper_harbor
from fmu.task import in_berth_zone, is_berthed, task_from_harbor
from fmu.vessel import ACTION_NAMES, STATE_NAMES
from rlfd.cli import main

ROOT = Path(__file__).resolve().parent.parent
HOST_SOURCE = ROOT / "tests" / "c" / "fmu_host.c"
RUN = ROOT / "examples" / "pretrained" / "sgac-governor-case1"
MINGW = "x86_64-w64-mingw32-gcc"
OBJDUMP = "x86_64-w64-mingw32-objdump"
IN_CI = os.environ.get("CI") == "true"
STEPS = 150  # MAX_STEPS of the task: the closed loop of case 1
MODELS = ("vessel", "environment", "controller")


def need(*tools: str) -> None:
    """Skip (fail in CI: .ci/run installs them) when a tool is not on PATH."""
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        message = f"{', '.join(missing)} not installed (Debian: gcc-mingw-w64-x86-64, wine64, cmake)"
        if IN_CI:
            pytest.fail(message)
        pytest.skip(message)


def bits(value: float) -> str:
    return struct.pack(">d", value).hex()


def from_bits(text: str) -> float:
    return struct.unpack(">d", bytes.fromhex(text))[0]


# ---------------------------------------------------------------- FMUs and hosts


@dataclass(frozen=True)
class Unzipped:
    """An unzipped FMU: its folder, version, model identifier, token and value references."""

    root: Path
    version: int
    identifier: str
    token: str
    vr: dict[str, int]

    @classmethod
    def of(cls, fmu: Path, folder: Path) -> Unzipped:
        with zipfile.ZipFile(fmu) as archive:
            archive.extractall(folder)
        md = read_model_description(str(folder / "modelDescription.xml"))
        version = 3 if md.fmiVersion.startswith("3") else 2
        token = md.instantiationToken if version == 3 else md.guid
        vr = {v.name: v.valueReference for v in md.modelVariables}
        return cls(folder, version, md.coSimulation.modelIdentifier, token, vr)

    def library(self, platform: platforms.Platform) -> Path:
        return self.root / platform.member(self.identifier, self.version)


@dataclass(frozen=True)
class Host:
    """The host program for one platform: the command that runs it, and how it names a file."""

    command: tuple[str, ...]
    path: Callable[[Path], str]
    env: dict[str, str] | None = None

    def run(self, script: str) -> list[list[float]]:
        """Run ``script``; the lines the host printed, as numbers. Through files, not pipes: Wine's
        background processes (wineserver, winedevice) inherit the pipes and would hold them open for
        seconds after the host has exited."""
        with tempfile.TemporaryFile("w+") as commands, tempfile.TemporaryFile("w+") as out, \
                tempfile.TemporaryFile("w+") as err:
            commands.write(script)
            commands.seek(0)
            status = subprocess.run(self.command, stdin=commands, stdout=out, stderr=err, env=self.env, timeout=300).returncode
            out.seek(0)
            err.seek(0)
            assert status == 0, err.read()[-2000:]
            return [[from_bits(t) for t in line.split()] for line in out.read().splitlines() if line.strip()]


def windows_path(path: Path) -> str:
    """Wine's name of a Unix path (drive Z: is /)."""
    return "Z:" + str(path).replace("/", "\\")


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The module's folder and its own FMU build cache."""
    folder = tmp_path_factory.mktemp("win64")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(build.CACHE_ENV, str(folder / "cache"))
        yield folder


@pytest.fixture(scope="module")
def native(work: Path) -> Host:
    exe = work / "fmu_host"
    subprocess.run([build.find_compiler(), "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-I", str(build._fmi_header_dir()),
                    "-o", str(exe), str(HOST_SOURCE), "-ldl", "-Wl,--no-as-needed", "-lm"], check=True)
    return Host((str(exe),), str)  # with libm, as every FMI tool's process (fmpy's CMake does not link it to an FMU)


@pytest.fixture(scope="module")
def wine(work: Path) -> Iterator[Host]:
    """The host cross-compiled with MinGW-w64, run by wine in a prefix of its own (no display,
    no debug output); its wineserver is stopped at the end."""
    need(MINGW, "wine")
    exe = work / "fmu_host.exe"
    subprocess.run([MINGW, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-static", "-static-libgcc", "-I",
                    str(build._fmi_header_dir()), "-o", str(exe), str(HOST_SOURCE)], check=True)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(WINEPREFIX=str(work / "wineprefix"), WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")
    yield Host(("wine", str(exe)), windows_path, env)
    if shutil.which("wineserver"):  # the prefix's wineserver, started by the first run
        subprocess.run(["wineserver", "-k"], env=env, capture_output=True, timeout=60)


def berth(*argv: str) -> None:
    assert main(list(argv)) == 0


@pytest.fixture(scope="module")
def fmus(work: Path) -> dict[tuple[str, int], Unzipped]:
    """(model, FMI version) -> the unzipped FMU, built by the CLI for linux64 and win64."""
    need(MINGW, OBJDUMP)
    out: dict[tuple[str, int], Unzipped] = {}
    for version in (2, 3):
        folder = work / f"fmi{version}"
        for model in ("vessel", "environment"):
            berth("fmu", "build", "--model", model, "--fmi-version", str(version), "--out", str(folder),
                  "--platforms", "linux64,win64")
        berth("export", str(RUN), "--feedthrough", "--fmi-version", str(version), "--out", str(folder / "controller.fmu"))
        for model in MODELS:
            out[model, version] = Unzipped.of(folder / f"{model}.fmu", work / f"unzipped{version}" / model)
    return out


# ---------------------------------------------------------------- scripts


def load(fmu: Unzipped, library: Path, host: Host, name: str) -> str:
    return f"load {name} {fmu.version} {host.path(library)} {fmu.token}"


def sets(index: int, fmu: Unzipped, values: dict[str, float]) -> list[str]:
    return [f"set {index} {fmu.vr[n]} {bits(v)}" for n, v in values.items()]


def get(index: int, fmu: Unzipped, names: Sequence[str]) -> str:
    return f"get {index} " + " ".join(str(fmu.vr[n]) for n in names)


def step(index: int, k: int) -> str:
    return f"step {index} {bits(float(k))} {bits(1.0)}"


ENVIRONMENT_PARAMETERS = {"current_speed": 0.08, "current_direction": 2.0, "wind_speed": 3.0, "wind_direction": -0.7,
                          "gust_std": 0.8, "gust_time": 5.0}
ENVIRONMENT_OUTPUTS = ("tau_d_u", "tau_d_v", "tau_d_r", "wind")


def replay(model: str, fmu: Unzipped, library: Path, host: Host, states: np.ndarray) -> str:
    """The script of one model on recorded inputs: the vessel on scripted actions (from a start pose),
    the environment and the controller on recorded vessel states; outputs before and after each step."""
    rng = np.random.default_rng(34)
    lines = [load(fmu, library, host, model)]
    if model == "vessel":
        lines += sets(0, fmu, {"X0": 3.0, "Y0": -2.0, "psi0": 1.2})
        outputs: Sequence[str] = STATE_NAMES
    elif model == "environment":
        lines += sets(0, fmu, ENVIRONMENT_PARAMETERS)
        outputs = ENVIRONMENT_OUTPUTS
    else:
        outputs = ACTION_NAMES
    lines.append(f"init 0 {bits(0.0)}")
    for k, state in enumerate(states):
        if model == "vessel":
            lines += sets(0, fmu, dict(zip(("tau_u", "tau_r", "tau_d_v"), rng.uniform(-1.0, 1.0, 3))))
        else:
            lines += sets(0, fmu, dict(zip(STATE_NAMES, state)))
        lines += [get(0, fmu, outputs), step(0, k), get(0, fmu, outputs)]
    return "\n".join([*lines, "free 0", ""])


def closed_loop(vessel: Unzipped, controller: Unzipped, host: Host, platform: platforms.Platform) -> str:
    """Case 1 with the vessel and the feedthrough controller only: vessel -> controller -> vessel, 150 steps;
    prints the state and the action of each step, then the final state."""
    start = paper_harbor().start_state(1)
    lines = [load(vessel, vessel.library(platform), host, "vessel"), load(controller, controller.library(platform), host, "ctrl")]
    lines += sets(0, vessel, {f"{n}0": float(x) for n, x in zip(STATE_NAMES, start)})
    lines += [f"init 0 {bits(0.0)}", f"init 1 {bits(0.0)}"]
    for k in range(STEPS):
        lines += [f"copy 0 {vessel.vr[n]} 1 {controller.vr[n]}" for n in STATE_NAMES]
        lines += [f"copy 1 {controller.vr[n]} 0 {vessel.vr[n]}" for n in ACTION_NAMES]
        lines += [get(0, vessel, STATE_NAMES), get(1, controller, ACTION_NAMES), step(1, k), step(0, k)]
    lines += [get(0, vessel, STATE_NAMES), "free 1", "free 0", ""]
    return "\n".join(lines)


@pytest.fixture(scope="module")
def recorded(fmus: dict[tuple[str, int], Unzipped], native: Host) -> np.ndarray:
    """Vessel states to replay: the Linux closed loop of case 1 (150 states), then 150 random ones
    (some far out, where the observation clips)."""
    lines = native.run(closed_loop(fmus["vessel", 2], fmus["controller", 2], native, platforms.NATIVE))
    loop = np.array(lines[0:-1:2])
    rng = np.random.default_rng(7)
    scale = np.array([0.5, 0.25, 0.2, 8.0, 8.0, 6.0])
    return np.vstack([loop, rng.normal(size=(STEPS, 6)) * scale * rng.choice([1.0, 30.0], size=(STEPS, 1))])


# How close the win64 DLL comes to the linux64 library (docs/export.md, "Platforms"): the vessel and the
# environment give the same doubles (their sin, cos, exp, log, atan2 and sqrt are MinGW-w64's, linked into
# the DLL, and round as glibc's do on all these inputs); the controller's tanh is the C runtime's
# (msvcrt.dll: Wine's here, Microsoft's on Windows), which differs from glibc's in the last bit now and then.
TOLERANCE = {"vessel": 0.0, "environment": 0.0, "controller": 1e-12}


def assert_close(linux: list[list[float]], windows: list[list[float]], atol: float) -> None:
    """Within ``atol`` (0: bit for bit, the same IEEE doubles), line by line."""
    a, b = np.array(linux), np.array(windows)
    assert a.shape == b.shape and a.size > 0, (a.shape, b.shape)
    if atol == 0.0:
        different = np.flatnonzero((a.view(np.uint64) != b.view(np.uint64)).any(axis=1))
        assert different.size == 0, f"line {different[0]}: {a[different[0]]} != {b[different[0]]}, not bit for bit"
    else:
        worst = np.abs(a - b).max()
        assert worst <= atol, f"largest difference {worst:.3g} > {atol:g}"


# ---------------------------------------------------------------- what the FMUs carry


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("model", MODELS)
def test_every_fmu_carries_linux64_and_win64_binaries_and_the_dll_needs_only_windows(
        model: str, version: int, fmus: dict[tuple[str, int], Unzipped], work: Path) -> None:
    """Before: binaries/linux64 (x86_64-linux) only."""
    fmu = fmus[model, version]
    names = zipfile.ZipFile(work / f"fmi{version}" / f"{model}.fmu").namelist()
    assert {platforms.NATIVE.member(fmu.identifier, version), platforms.WIN64.member(fmu.identifier, version)} <= set(names)
    dump = subprocess.run([OBJDUMP, "-p", str(fmu.library(platforms.WIN64))], capture_output=True, text=True, check=True).stdout
    assert "file format pei-x86-64" in dump
    assert {d.lower() for d in re.findall(r"DLL Name: (\S+)", dump)} == {"kernel32.dll", "msvcrt.dll"}
    exported = set(re.findall(r"\]\s+(fmi[23]\w+)\s*$", dump, re.MULTILINE))
    assert ("fmi3DoStep" if version == 3 else "fmi2DoStep") in exported


def test_berth_export_unzip_lists_both_platforms_in_both_versions(work: Path, fmus: dict) -> None:
    for version, folders in ((2, ("linux64", "win64")), (3, ("x86_64-linux", "x86_64-windows"))):
        listing = subprocess.run(["unzip", "-l", str(work / f"fmi{version}" / "controller.fmu")], capture_output=True,
                                 text=True, check=True).stdout if shutil.which("unzip") else "\n".join(
            zipfile.ZipFile(work / f"fmi{version}" / "controller.fmu").namelist())
        for folder in folders:
            assert f"binaries/{folder}/BerthingController" in listing


# ---------------------------------------------------------------- under Wine


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("model", MODELS)
def test_the_win64_binary_under_wine_computes_what_the_linux64_one_does(
        model: str, version: int, fmus: dict[tuple[str, int], Unzipped], recorded: np.ndarray, native: Host,
        wine: Host) -> None:
    """The vessel on scripted actions, the environment (current, wind, gusts) and the exported
    controller on recorded states: the .dll under Wine equals the .so, bit for bit."""
    fmu = fmus[model, version]
    states = recorded if model != "vessel" else recorded[:STEPS]
    linux = native.run(replay(model, fmu, fmu.library(platforms.NATIVE), native, states))
    windows = wine.run(replay(model, fmu, fmu.library(platforms.WIN64), wine, states))
    assert len(linux) == 2 * len(states)
    assert_close(linux, windows, TOLERANCE[model])


@pytest.mark.parametrize("version", [2, 3])
def test_the_closed_loop_of_case_1_berths_under_wine_as_on_linux(version: int, fmus: dict[tuple[str, int], Unzipped],
                                                                  native: Host, wine: Host) -> None:
    vessel, controller = fmus["vessel", version], fmus["controller", version]
    linux = native.run(closed_loop(vessel, controller, native, platforms.NATIVE))
    windows = wine.run(closed_loop(vessel, controller, wine, platforms.WIN64))
    assert len(linux) == 2 * STEPS + 1
    final_linux, final_windows = np.array(linux[-1]), np.array(windows[-1])
    np.testing.assert_allclose(final_windows, final_linux, rtol=0, atol=1e-9)
    assert_close(linux[0::2], windows[0::2], 1e-9)  # the states of every step
    assert_close(linux[1::2], windows[1::2], 1e-9)  # and the actions
    task = task_from_harbor(paper_harbor())
    assert in_berth_zone(final_windows, task) and is_berthed(final_windows, task, False)


# ---------------------------------------------------------------- sources that compile alone


def fresh_copy(fmu: Unzipped, folder: Path) -> Unzipped:
    """The unzipped FMU without its binaries/ (what a tool on another platform has)."""
    shutil.copytree(fmu.root, folder)
    shutil.rmtree(folder / "binaries")
    return Unzipped(folder, fmu.version, fmu.identifier, fmu.token, fmu.vr)


def declared_compile(fmu: Unzipped, compiler: str, platform: platforms.Platform) -> list[str]:
    """A plain compiler line from what the FMU declares alone: FMI 3.0's buildDescription.xml, or FMI
    2.0's <SourceFiles> (C, include directory sources/); -shared and, for win64, the static runtime."""
    sources = fmu.root / "sources"
    if fmu.version == 3:
        config = ET.parse(sources / "buildDescription.xml").getroot().find("BuildConfiguration")
        assert config.get("modelIdentifier") == fmu.identifier
        file_set = config.find("SourceFileSet")
        flags = {"C99": ["-std=c99"]}.get(file_set.get("language", ""), [])
        flags += shlex.split(file_set.get("compilerOptions", ""))
        flags += [f"-D{d.get('name')}={d.get('value', '')}" for d in file_set.findall("PreprocessorDefinition")]
        flags += [f"-I{sources / d.get('name')}" for d in file_set.findall("IncludeDirectory")]
        files = [str(sources / f.get("name")) for f in file_set.findall("SourceFile")]
        libraries = [f"-l{lib.get('name')}" for lib in config.findall("Library")]
    else:
        md = ET.parse(fmu.root / "modelDescription.xml").getroot()
        files = [str(sources / f.get("name")) for f in md.findall("./CoSimulation/SourceFiles/File")]
        flags, libraries = [f"-I{sources}"], ["-lm"]
    target = fmu.library(platform)
    target.parent.mkdir(parents=True, exist_ok=True)
    shared = ["-shared", "-fPIC"] if platform.native else ["-shared", "-static", "-static-libgcc"]
    return [compiler, "-O2", *shared, *flags, "-o", str(target), *files, *libraries]


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("model", MODELS)
def test_sources_compile_alone_and_compute_what_the_shipped_binaries_do(
        model: str, version: int, fmus: dict[tuple[str, int], Unzipped], recorded: np.ndarray, native: Host,
        wine: Host, tmp_path: Path) -> None:
    """binaries/ deleted, sources/ compiled with nothing but what the FMU declares: FMI 2.0 by fmpy's
    build_platform_binary (CMake), FMI 3.0 by a cc line from buildDescription.xml, and win64 by
    MinGW-w64 from the same declarations (run under Wine); each gives the shipped binary's outputs."""
    fmu = fmus[model, version]
    states = recorded[: STEPS // 3]
    shipped = native.run(replay(model, fmu, fmu.library(platforms.NATIVE), native, states))
    rebuilt = fresh_copy(fmu, tmp_path / "fmu")
    if version == 2:
        need("cmake")
        from fmpy.build import build_platform_binary

        (tmp_path / "cmake").mkdir()
        build_platform_binary(rebuilt.root, build_dir=tmp_path / "cmake")
    else:
        subprocess.run(declared_compile(rebuilt, build.find_compiler(), platforms.NATIVE), check=True)
    assert rebuilt.library(platforms.NATIVE).is_file()
    assert_close(shipped, native.run(replay(model, rebuilt, rebuilt.library(platforms.NATIVE), native, states)), 0.0)
    subprocess.run(declared_compile(rebuilt, MINGW, platforms.WIN64), check=True)
    assert_close(shipped, wine.run(replay(model, rebuilt, rebuilt.library(platforms.WIN64), wine, states)), TOLERANCE[model])


# ---------------------------------------------------------------- choosing platforms, the cache, the checks


def one_line(capsys: pytest.CaptureFixture[str], argv: Sequence[str], status: int) -> str:
    assert main(list(argv)) == status
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_platforms_asked_and_missing_is_one_line_and_nothing_written(work: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv(platforms.CROSS_CC_ENV, str(tmp_path / "no-mingw-gcc"))
    monkeypatch.chdir(tmp_path)
    line = one_line(capsys, ["fmu", "build", "--out", "d", "--platforms", "linux64,win64"], 2)
    assert line.startswith("berth fmu build: error: --platforms: win64:") and "no-mingw-gcc" in line
    line = one_line(capsys, ["export", str(RUN), "--out", "c.fmu", "--platforms", "win64"], 2)
    assert "--platforms: win64:" in line
    line = one_line(capsys, ["fmu", "build", "--out", "d", "--platforms", "linux64,macos"], 2)
    assert "--platforms: macos: not a platform" in line
    line = one_line(capsys, ["export", str(RUN), "--out", "c.onnx", "--platforms", "linux64"], 2)
    assert "--platforms" in line
    assert sorted(os.listdir(tmp_path)) == []


def test_not_asked_and_missing_is_a_note_and_the_linux_binary(work: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv(platforms.CROSS_CC_ENV, str(tmp_path / "no-mingw-gcc"))
    for argv, fmu in ((["fmu", "build", "--out", str(tmp_path / "d")], tmp_path / "d" / "vessel.fmu"),
                      (["export", str(RUN), "--out", str(tmp_path / "c.fmu")], tmp_path / "c.fmu")):
        line = one_line(capsys, argv, 0)
        assert line.startswith("note: the FMU of ") and "has no win64 binary" in line
        names = zipfile.ZipFile(fmu).namelist()
        assert any(n.startswith(f"binaries/{fmpy.platform}/") for n in names)
        assert not any(n.startswith("binaries/win64/") for n in names)


def test_the_cache_key_holds_the_platforms_and_a_linux_only_build_is_unchanged(work: Path, tmp_path: Path) -> None:
    """A linux64-only build keeps the GUID (and cache entry) it always had; adding win64 is another build."""
    need(MINGW)
    from fmu.fmi.models import build_vessel_fmu

    default = read_model_description(str(build_vessel_fmu(tmp_path / "a"))).guid
    linux = read_model_description(str(build_vessel_fmu(tmp_path / "b", platforms="linux64"))).guid
    both = build_vessel_fmu(tmp_path / "c", platforms="linux64,win64")
    assert default == linux != read_model_description(str(both)).guid
    assert "binaries/win64/Vessel.dll" in zipfile.ZipFile(both).namelist()
    assert "binaries/win64/Vessel.dll" not in zipfile.ZipFile(tmp_path / "b" / "vessel.fmu").namelist()
    entries = [p for p in (work / "cache" / "fmu").glob("Vessel-*.fmu") if not p.name.startswith("Vessel-fmi3-")]
    assert len(entries) == 2  # one per platform set


def test_the_built_fmu_check_reads_the_dll(work: Path, tmp_path: Path) -> None:
    """fmu_problem cannot load a DLL here: it reads its PE header, exports and imports with objdump."""
    need(MINGW, OBJDUMP)
    source = tmp_path / "f.c"
    source.write_text('#include <winsock2.h>\n__declspec(dllexport) int fmi2Instantiate(void) { return WSAGetLastError(); }\n')
    needy = tmp_path / "needy.dll"
    subprocess.run([MINGW, "-shared", "-o", str(needy), str(source), "-lws2_32"], check=True)
    assert "needs WS2_32.dll" in platforms.dll_problem(needy.read_bytes(), "X.dll", "fmi2Instantiate")
    assert "has no function fmi3InstantiateCoSimulation" in platforms.dll_problem(needy.read_bytes(), "X.dll",
                                                                                  "fmi3InstantiateCoSimulation")
    assert "is not a win64 DLL" in platforms.dll_problem(b"MZ" + bytes(200), "X.dll", "fmi2Instantiate")


FAILING_CC = "#!/bin/sh\necho 'model.c:1:1: error: the cross compiler refuses' >&2\nexit 1\n"


@pytest.mark.parametrize("compiler", ["garbage", "failing"])
def test_a_cross_compiler_that_writes_garbage_or_fails_is_one_line_and_no_fmu(
        compiler: str, work: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """The DLL is checked like the Linux library: nothing broken is written or cached."""
    from tests.test_hardening_fmu import GARBAGE_CC, refused

    if compiler == "garbage":
        need(OBJDUMP)  # the check reads the DLL with it
    script = tmp_path.parent / f"{tmp_path.name}-{compiler}-mingw-gcc"
    script.write_text(GARBAGE_CC if compiler == "garbage" else FAILING_CC)
    script.chmod(0o755)
    monkeypatch.setenv(platforms.CROSS_CC_ENV, str(script))
    monkeypatch.setenv(build.CACHE_ENV, str(tmp_path.parent / f"{tmp_path.name}-cache"))
    says = "built a broken FMU of Vessel: its binary Vessel.dll is not a win64 DLL" if compiler == "garbage" else \
        "failed on Vessel (win64): model.c:1:1: error: the cross compiler refuses"
    for extra in ([], ["--no-cache"]):
        line = refused(["fmu", "build", "--out", "d", "--platforms", "linux64,win64", *extra], tmp_path, capsys, says)
        assert str(script) in line
        assert not list((tmp_path.parent / f"{tmp_path.name}-cache").rglob("*.fmu"))


def test_a_cached_build_with_a_garbage_dll_is_refused_dropped_and_rebuilt(work: Path, tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    """A cache entry whose DLL is no DLL (its zip intact, so the CRC holds) is found by the check."""
    need(MINGW, OBJDUMP)
    from fmu.fmi.models import build_vessel_fmu
    from tests.test_hardening_fmu import refused

    monkeypatch.setenv(build.CACHE_ENV, str(tmp_path.parent / f"{tmp_path.name}-cache"))
    build_vessel_fmu(platforms="linux64,win64")
    [entry] = (tmp_path.parent / f"{tmp_path.name}-cache" / "fmu").glob("Vessel-*.fmu")
    with zipfile.ZipFile(entry) as archive:
        members = {i.filename: archive.read(i) for i in archive.infolist()}
    members["binaries/win64/Vessel.dll"] = b"MZ" + bytes(1000)
    with zipfile.ZipFile(entry, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    argv = ["fmu", "build", "--out", str(tmp_path / "d"), "--platforms", "linux64,win64"]
    line = refused(argv, tmp_path, capsys, "is damaged (its binary Vessel.dll is not a win64 DLL)")
    assert str(entry) in line and not entry.exists()
    assert main(argv) == 0 and "binaries/win64/Vessel.dll" in zipfile.ZipFile(tmp_path / "d" / "vessel.fmu").namelist()
