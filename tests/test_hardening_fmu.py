"""Hardening of the FMU surfaces (issue 31, docs/reliability.md): a freed instance refuses every
call, integer parameters are range-checked, a built or cached FMU is checked before it is handed
out, ``berth fmu build --out`` creates its folder only with the FMU in it, and every FMU the
package builds runs in every role it can take, in FMI 2.0 and FMI 3.0.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rlfd.cli import main

ROOT = Path(__file__).resolve().parent.parent


def _python(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter with this checkout first on the path (a crash is its exit status)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=env,
                          timeout=timeout, cwd=ROOT)


# ---------------------------------------------------------------- 1. a freed instance refuses every call

FREED = """
    from fmu.errors import FMUError
    from fmu.fmi.models import build_vessel_fmu
    from fmu.fmi.runtime import FMU, FMUInstance
    from fmu.fmi.runtime3 import FMU3Instance
    import numpy as np

    fmu = FMU(build_vessel_fmu(fmi_version={version}))
    instance = (FMU3Instance if fmu.fmi_version == 3 else FMUInstance)(fmu)
    instance.setup(0.0)
    state = instance.get_state()
    data = instance.serialize(state)
    instance.free()
    calls = {{
        "setup": lambda: instance.setup(0.0),
        "reset": instance.reset,
        "terminate": instance.terminate,
        "set_value": lambda: instance.set_value("m11", 20.0),
        "get_value": lambda: instance.get_value("u"),
        "set_inputs": lambda: instance.set_inputs(np.zeros(len(instance.input_names))),
        "do_step": lambda: instance.do_step(0.0, 1.0),
        "get_outputs": instance.get_outputs,
        "get_state": instance.get_state,
        "set_state": lambda: instance.set_state(state),
        "free_state": lambda: instance.free_state(state),
        "serialize": lambda: instance.serialize(state),
        "deserialize": lambda: instance.deserialize(data),
    }}
    for name, call in calls.items():
        try:
            call()
        except FMUError as exc:
            assert "after free()" in str(exc), (name, str(exc))
        else:
            raise AssertionError(name + " did not raise")
    instance.free()  # a second free does nothing
    instance.free()
    print("all refused")
"""


@pytest.mark.parametrize("version", [2, 3])
def test_a_freed_instance_refuses_every_call_instead_of_crashing(version: int) -> None:
    result = _python(FREED.format(version=version))
    assert result.returncode == 0, f"exit {result.returncode}: {result.stderr[-2000:]}"
    assert "all refused" in result.stdout


# ---------------------------------------------------------------- the contract's check (docs/reliability.md)

def refused(argv: list[str], folder: Path, capsys: pytest.CaptureFixture[str], says: str) -> str:
    """berth ``argv`` run in ``folder``: exit 2, one line containing ``says``, no traceback, the folder as before."""
    from tests.test_bad_input import _snapshot

    before = _snapshot(folder)
    capsys.readouterr()
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        status = main(argv)
    finally:
        os.chdir(cwd)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert status == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert says in lines[0], lines[0]
    assert _snapshot(folder) == before, "the folder changed"
    return lines[0]


# ---------------------------------------------------------------- 2. integer parameters do not wrap

@pytest.mark.parametrize("seed", [4294967296, 2**31, -(2**31) - 1, 2**53 + 1])
def test_an_environment_fmus_seed_beyond_int32_is_refused_in_the_spec(seed: int, tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """The seed of the disturbance spec's FMU wrapped (4294967296 ran as seed 0, the sidecar said 4294967296)."""
    from fmu.environment.model import build_environment_fmu

    spec = '{"fmu": "%s", "parameters": {"seed": %d, "gust_std": 1}}' % (build_environment_fmu(), seed)
    line = refused(["simulate", "--case", "1", "--steps", "3", "--disturbance", spec, "--out", "o.csv"], tmp_path,
                   capsys, "parameters.seed")
    assert "[-2147483648, 2147483647]" in line


@pytest.mark.parametrize("version", [2, 3])
def test_integer_parameters_are_range_checked_where_values_are_set(version: int) -> None:
    from fmu.errors import UserError
    from fmu.environment.model import build_environment_fmu
    from fmu.fmi.fmu_component import FMUComponent

    component = FMUComponent(build_environment_fmu(fmi_version=version))
    try:
        for bad in (2**32, 2**31, -(2**31) - 1, 1e300):
            with pytest.raises(UserError, match=r"parameter 'seed' is (Integer|Int32) \(32 bits\).*outside"):
                component.setup(0.0, {"seed": bad}, {})
        with pytest.raises(UserError, match=r"parameter 'seed' is (Integer|Int32), got 2.5"):
            component.setup(0.0, {"seed": 2.5}, {})
        for good in (2**31 - 1, -(2**31), 7.0):
            component.setup(0.0, {"seed": good}, {})
            assert component.instance.get_value("seed") == int(good)
    finally:
        component.terminate()


# ---------------------------------------------------------------- 3. a built or cached FMU is checked before it is handed out

GARBAGE_CC = """#!/bin/sh
# a broken compiler: exit 0 and garbage where the library should be
while [ $# -gt 0 ]; do
  if [ "$1" = "-o" ]; then shift; printf 'not a library' > "$1"; fi
  shift
done
exit 0
"""
PRETRAINED = ROOT / "examples" / "pretrained" / "sgac-case1"


@pytest.fixture
def cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A build cache of the test's own (never the shared one), outside the folder under test."""
    folder = tmp_path_factory.mktemp("cache")
    monkeypatch.setenv("USV_BERTHING_CACHE", str(folder))
    return folder


@pytest.fixture
def garbage_cc(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch, cache: Path) -> Path:
    script = tmp_path_factory.mktemp("cc") / "garbage-cc"
    script.write_text(GARBAGE_CC)
    script.chmod(0o755)
    monkeypatch.setenv("CC", str(script))
    return script


def cache_entries(cache: Path) -> list[str]:
    return sorted(p.name for p in (cache / "fmu").glob("*")) if (cache / "fmu").is_dir() else []


@pytest.mark.parametrize("version", ["2", "3"])
@pytest.mark.parametrize("model", ["vessel", "environment"])
def test_a_compiler_that_writes_garbage_is_one_line_and_no_fmu(model: str, version: str, garbage_cc: Path, cache: Path,
                                                               tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Before: exit 0 and DIR/vessel.fmu whose binary could not load (and the same in the cache)."""
    argv = ["fmu", "build", "--model", model, "--fmi-version", version, "--out", "d"]
    line = refused(argv, tmp_path, capsys, "built a broken FMU")
    assert "does not load" in line and str(garbage_cc) in line
    assert cache_entries(cache) == []  # nothing broken entered the cache
    refused([*argv, "--no-cache"], tmp_path, capsys, "built a broken FMU")


@pytest.mark.parametrize("version", ["2", "3"])
def test_berth_export_with_a_compiler_that_writes_garbage_is_one_line(version: str, garbage_cc: Path, tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "sub").mkdir()
    for out in ("c.fmu", "sub/c.fmu"):  # and nothing is left in the folder (a missing one is refused first: test_user_cli)
        argv = ["export", str(PRETRAINED), "--out", out, "--fmi-version", version]
        refused(argv, tmp_path, capsys, "built a broken FMU of BerthingController")


def _damage_binary(path: Path) -> None:
    """Flip a byte inside the stored binary (the archive stays a zip; the member's CRC no longer holds)."""
    import zipfile

    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = next(i for i in archive.infolist() if i.filename.startswith("binaries/"))
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start + info.compress_size // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _other_guid(path: Path) -> None:
    """The same FMU with another build's GUID (instantiationToken) in its model description."""
    import re
    import zipfile

    with zipfile.ZipFile(path) as archive:
        members = {i.filename: archive.read(i) for i in archive.infolist()}
    members["modelDescription.xml"] = re.sub(rb'(guid|instantiationToken)="[^"]*"', rb'\1="{0-0-0-0-0}"',
                                             members["modelDescription.xml"])
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)


DAMAGES = {
    "eight bytes": (lambda entry: entry.write_bytes(b"12345678"), "not a readable FMU archive"),
    "a flipped byte in the binary": (_damage_binary, "is damaged"),
    "another build's GUID": (_other_guid, "not that of this build"),
    "no binary": (lambda entry: _drop_binary(entry), "no member binaries/"),
}


def _drop_binary(path: Path) -> None:
    import zipfile

    with zipfile.ZipFile(path) as archive:
        members = {i.filename: archive.read(i) for i in archive.infolist() if not i.filename.startswith("binaries/")}
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)


@pytest.mark.parametrize("damage", sorted(DAMAGES))
@pytest.mark.parametrize("version", [2, 3])
def test_a_damaged_cache_entry_is_refused_dropped_and_rebuilt_next_time(damage: str, version: int, cache: Path,
                                                                        tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """Before: the 8-byte entry was copied out as DIR/vessel.fmu, exit 0."""
    from fmu.fmi.models import build_vessel_fmu
    from fmu.fmi.fmu_component import FMUComponent

    build_vessel_fmu(fmi_version=version, platforms="auto")  # the entry `berth fmu build` uses (docs/export.md, "Platforms")
    [entry] = [cache / "fmu" / n for n in cache_entries(cache) if n.startswith("Vessel-")]
    change, says = DAMAGES[damage]
    change(entry)
    argv = ["fmu", "build", "--fmi-version", str(version), "--out", str(tmp_path / "d")]
    line = refused(argv, tmp_path, capsys, says)
    assert str(entry) in line and "run again to rebuild" in line
    assert not entry.exists()
    assert main(argv) == 0  # the next build compiles again
    component = FMUComponent(tmp_path / "d" / "vessel.fmu")
    component.setup(0.0, {}, {})
    component.do_step(0.0, 1.0)
    component.terminate()


def test_the_check_of_a_cached_build_is_cheap(cache: Path, tmp_path: Path) -> None:
    """The check runs on every cached build: it stays a few milliseconds (measured about 3.5 ms)."""
    import time

    from fmu.fmi.models import build_vessel_fmu

    build_vessel_fmu(tmp_path)
    start = time.perf_counter()
    for _ in range(10):
        build_vessel_fmu(tmp_path)
    assert (time.perf_counter() - start) / 10 < 0.1


# ---------------------------------------------------------------- 4. berth fmu build --out DIR: DIR only with the FMU in it

@pytest.mark.parametrize("compiler", ["/nonexistent/cc", "false"])
@pytest.mark.parametrize("cached", [True, False])
def test_a_missing_or_failing_compiler_leaves_no_out_folder(compiler: str, cached: bool, cache: Path, tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("CC", compiler)
    argv = ["fmu", "build", "--out", "d/sub"] + ([] if cached else ["--no-cache"])
    refused(argv, tmp_path, capsys, "C compiler")


def test_an_out_folder_that_cannot_be_written_is_removed_again(cache: Path, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    """A full disk as the FMU is copied into DIR: one line, and the DIR this run made is gone."""
    import errno
    import shutil

    from fmu.fmi.models import build_vessel_fmu

    build_vessel_fmu()  # in the cache: only the copy into DIR is left to fail
    real_copy = shutil.copyfile

    def no_space_in_d(source: object, target: object, **kwargs: object) -> object:
        if Path(str(target)).parent.name == "sub":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_copy(source, target, **kwargs)

    monkeypatch.setattr(shutil, "copyfile", no_space_in_d)
    refused(["fmu", "build", "--out", "d/sub"], tmp_path, capsys, "No space left on device")
    (tmp_path / "d").mkdir()  # a folder that was there before stays
    refused(["fmu", "build", "--out", "d/sub"], tmp_path, capsys, "No space left on device")


# ---------------------------------------------------------------- 5. every FMU, both versions, every role

SYSTEMS = ROOT / "examples" / "systems"
WEATHER = {"wind_speed": 2.0, "wind_direction": 1.0, "current_speed": 0.05, "gust_std": 0.3, "seed": 3}
STEPS = "4"


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], Path]:
    """Every FMU the package builds, in FMI 2.0 and 3.0: the vessel and the environment (cached builds)
    and the controller from ``berth export`` of the shipped run."""
    from fmu.fmi.models import build_vessel_fmu
    from fmu.environment.model import build_environment_fmu

    folder = tmp_path_factory.mktemp("matrix")
    found: dict[tuple[str, int], Path] = {}
    for version in (2, 3):
        found["vessel", version] = build_vessel_fmu(folder / f"v{version}", fmi_version=version)
        found["environment", version] = build_environment_fmu(folder / f"v{version}", fmi_version=version)
        controller = folder / f"v{version}" / "controller.fmu"
        assert main(["export", str(PRETRAINED), "--out", str(controller), "--fmi-version", str(version)]) == 0
        found["controller", version] = controller
    return found


def simulate(folder: Path, *argv: str) -> dict[str, list[str]]:
    """berth simulate ... --steps STEPS in ``folder``: exit 0, the trajectory's columns."""
    import csv

    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "o.csv"
    assert main(["simulate", *argv, "--steps", STEPS, "--out", str(out)]) == 0
    with out.open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == int(STEPS) + 1
    return {name: [row[name] for row in rows] for name in rows[0]}


def system(folder: Path, example: str, sources: dict[str, Path]) -> Path:
    """An example system with its components' sources (``usv-berthing:vessel``, ``controller.fmu``)
    replaced by the given FMUs."""
    folder.mkdir(parents=True)
    text = (SYSTEMS / example).read_text()
    for source, path in sources.items():
        assert f'source="{source}"' in text
        text = text.replace(f'source="{source}"', f'source="{path}"')
    (folder / example).write_text(text)
    return folder / example


VESSEL, ENVIRONMENT, CONTROLLER = "usv-berthing:vessel", "usv-berthing:environment", "controller.fmu"
ROLES = {
    "vessel in a system": lambda fmus, v, folder: ["--system", str(system(folder, "vessel_harbor.ssd",
                                                                          {VESSEL: fmus["vessel", v]}))],
    "vessel and environment in a system": lambda fmus, v, folder: [
        "--system", str(system(folder, "vessel_environment_harbor.ssd",
                               {VESSEL: fmus["vessel", v], ENVIRONMENT: fmus["environment", v]}))],
    "all three in a system": lambda fmus, v, folder: [
        "--system", str(system(folder, "closed_loop_environment.ssd", {
            VESSEL: fmus["vessel", v], ENVIRONMENT: fmus["environment", v], CONTROLLER: fmus["controller", v]}))],
    "environment as --disturbance": lambda fmus, v, folder: [
        "--case", "1", "--disturbance", json_text({"fmu": str(fmus["environment", v]), "parameters": WEATHER})],
    "environment in a --disturbance file": lambda fmus, v, folder: [
        "--case", "1", "--disturbance", str(spec_file(folder, {"fmu": fmus["environment", v].name, "parameters": WEATHER},
                                                      fmus["environment", v]))],
    "controller as --controller": lambda fmus, v, folder: ["--case", "1", "--controller", str(fmus["controller", v])],
    "controller with an environment": lambda fmus, v, folder: [
        "--case", "1", "--controller", str(fmus["controller", v]),
        "--disturbance", json_text({"fmu": str(fmus["environment", v]), "parameters": WEATHER})],
}


def json_text(value: object) -> str:
    import json

    return json.dumps(value)


def spec_file(folder: Path, spec: dict, fmu: Path) -> Path:
    """A disturbance spec file with the FMU beside it (its path is relative to the file's folder)."""
    import shutil

    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(fmu, folder / fmu.name)
    path = folder / "spec.json"
    path.write_text(json_text(spec))
    return path


@pytest.mark.parametrize("role", sorted(ROLES))
def test_every_fmu_runs_in_every_role_in_fmi2_and_fmi3_alike(role: str, fmus: dict[tuple[str, int], Path],
                                                             tmp_path: Path) -> None:
    """A few steps of each role with the FMI 2.0 FMUs and with the FMI 3.0 ones: both run, and give the
    same trajectory (before, the FMI 3.0 environment was refused as having no Real outputs)."""
    runs = {v: simulate(tmp_path / f"v{v}", *ROLES[role](fmus, v, tmp_path / f"in{v}")) for v in (2, 3)}
    assert runs[2] == runs[3]
    if "environment" in role:
        assert any(float(x) != 0.0 for x in runs[3]["tau_d_u"])  # the disturbance reached the vessel


@pytest.mark.parametrize("version", [2, 3])
def test_the_environment_fmu_steps_beside_the_gym_env(version: int, fmus: dict[tuple[str, int], Path]) -> None:
    """The env's role of a disturbance FMU (FMUDisturbance): reset, forces, advance, in both versions."""
    import numpy as np

    from fmu.environment.environment_fmu import FMUDisturbance, parse_environment

    spec = parse_environment({"fmu": str(fmus["environment", version]), "parameters": WEATHER})
    disturbance = FMUDisturbance(spec)
    try:
        disturbance.reset(np.random.default_rng(0))
        forces = []
        for _ in range(3):
            forces.append(disturbance.forces(np.array([0.1, 0.0, 0.0, 5.0, 5.0, 1.0])))
            disturbance.advance(1.0)
        assert np.all(np.isfinite(forces)) and np.any(np.asarray(forces) != 0.0)
    finally:
        disturbance.close()
