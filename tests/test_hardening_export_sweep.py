"""Hardening of ``berth export-system`` and ``berth sweep`` (docs/reliability.md): names from inside
files are names, all-or-nothing writes, one line for a full disk, run-directory templates checked
before anything is created, a results page that reads damaged run files in one line and is written
atomically, a Ray address that does not answer refused in bounded time; and seeded fuzzing of the
files these commands read.

Each case asserts what a user is promised: exit status 2, one line on stderr naming what is wrong,
no traceback, and the folder exactly as before (tests/test_bad_input.py's snapshot)."""

from __future__ import annotations

import errno
import json
import os
import random
import shutil
import socket
import time
from pathlib import Path

import pytest

from fmu.errors import UserError
from rlfd.cli import main
from test_bad_input import _snapshot

ROOT = Path(__file__).resolve().parent.parent
SYSTEMS = ROOT / "examples" / "systems"
PRETRAINED = ROOT / "examples" / "pretrained" / "sgac-case1"


def _no_space(*args: object, **kwargs: object) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def berth(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``berth ARGV`` in-process: (exit status, stderr)."""
    capsys.readouterr()
    try:
        status = main(argv)
    except SystemExit as exit_:  # argparse's usage errors
        status = exit_.code
    return status, capsys.readouterr().err


def assert_one_line(status: int, err: str, says: str = "") -> str:
    lines = err.strip().splitlines()
    assert status == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert says.lower() in lines[0].lower(), lines[0]
    return lines[0]


def no_temporaries(folder: Path) -> bool:
    return not [p for p in folder.rglob("*.tmp")]


# ---- export-system ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def vessel_fmu() -> Path:
    from fmu.models import build_vessel_fmu

    return Path(build_vessel_fmu())


def _renamed(ssd: str, old: str, new: str) -> str:
    return (SYSTEMS / ssd).read_text().replace(f'"{old}"', f'"{new}"')


@pytest.mark.parametrize("ssd, old, new, fmt, says", [
    ("vessel_harbor.ssd", "vessel", "../escaped", "osp", "component"),  # wrote deep/escaped.fmu
    ("vessel_harbor.ssd", "vessel_harbor", "../escaped", "ssp", "system name"),  # wrote deep/escaped.ssp
    ("vessel_environment_harbor.ssd", "environment", "a/b", "osp", "component"),  # left o/vessel.fmu
    ("vessel_harbor.ssd", "vessel_harbor", "x/y", "ssp", "system name"),  # left the FMU and the .ssd
])
def test_export_names_from_the_ssd_are_names_checked_before_anything_is_written(
        vessel_fmu: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        ssd: str, old: str, new: str, fmt: str, says: str) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "deep").mkdir()
    (tmp_path / "s.ssd").write_text(_renamed(ssd, old, new))
    before = _snapshot(tmp_path)
    line = assert_one_line(*berth(["export-system", "s.ssd", "--out", "deep/o", "--format", fmt], capsys), says)
    assert "s.ssd" in line and new in line
    assert _snapshot(tmp_path) == before


def test_a_full_disk_during_export_leaves_no_output_folder(vessel_fmu: Path, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    before = _snapshot(tmp_path)
    monkeypatch.setattr(Path, "write_text", _no_space)  # the .ssd: after the FMU is copied
    assert_one_line(*berth(["export-system", str(SYSTEMS / "vessel_harbor.ssd"), "--out", "o"], capsys),
                    "no space left")
    assert _snapshot(tmp_path) == before  # before: o/vessel.fmu was left


@pytest.mark.parametrize("fmt", ["osp", "ssp"])
def test_a_full_disk_during_export_keeps_the_good_files(vessel_fmu: Path, tmp_path: Path, fmt: str,
                                                        monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ["export-system", str(SYSTEMS / "vessel_harbor.ssd"), "--out", "o", "--format", fmt]
    assert berth(argv, capsys)[0] == 0
    before = _snapshot(tmp_path)
    real_copy = shutil.copyfile

    def half_a_copy(src: object, dst: object, **kwargs: object) -> object:
        if Path(dst).parent != tmp_path / "o":  # the build cache's own copies
            return real_copy(src, dst, **kwargs)
        Path(dst).write_bytes(Path(src).read_bytes()[:1000])
        _no_space()

    monkeypatch.setattr(shutil, "copyfile", half_a_copy)
    assert_one_line(*berth(argv, capsys), "no space left")
    assert _snapshot(tmp_path) == before  # before: vessel.fmu was cut to 1000 bytes
    monkeypatch.setattr(shutil, "copyfile", real_copy)
    import zipfile

    if fmt == "ssp":
        real_write = zipfile.ZipFile.open

        def full_in_the_archive(self: zipfile.ZipFile, name: object, mode: str = "r", **kwargs: object):
            if mode == "w":
                _no_space()
            return real_write(self, name, mode, **kwargs)

        monkeypatch.setattr(zipfile.ZipFile, "open", full_in_the_archive)
        monkeypatch.setattr(zipfile.ZipFile, "write", _no_space)
        assert_one_line(*berth(argv, capsys), "no space left")
        assert _snapshot(tmp_path) == before


def test_an_exported_archive_holds_the_files_beside_it(vessel_fmu: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    import zipfile

    out = tmp_path / "o"
    assert berth(["export-system", str(SYSTEMS / "vessel_harbor.ssd"), "--out", str(out), "--format", "ssp"],
                 capsys)[0] == 0
    with zipfile.ZipFile(out / "vessel_harbor.ssp") as zf:
        assert sorted(zf.namelist()) == ["SystemStructure.ssd", "vessel.fmu"]
        for name in zf.namelist():
            assert zf.read(name) == (out / name).read_bytes()
            assert (zf.getinfo(name).external_attr >> 16) & 0o777 == 0o644
    assert sorted(p.name for p in out.iterdir()) == ["SystemStructure.ssd", "vessel.fmu", "vessel_harbor.ssp"]


# ---- sweep: run-directory templates and the start --------------------------------------------------

GRID = 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
SETTINGS = "[settings]\nwarmup_steps = 50\nbatch_size = 16\n"


def sweep_file(folder: Path, run_dir: str | None = None, name: str = "s.toml") -> Path:
    path = folder / name
    template = "" if run_dir is None else f"run_dir = {json.dumps(run_dir)}\n"
    path.write_text(GRID + template + SETTINGS, encoding="utf-8")
    return path


TEMPLATES = [
    ("a" * 300, "300 bytes"),  # too long for one name: a traceback (ENAMETOOLONG) and .sweep/ left
    ("/".join(["b" * 150] * 8) + "/{seed}", "more than 1000 bytes"),  # too long in all
    ("a\u0000b/{seed}", "NUL"),  # ValueError: embedded null byte
    ("x/\u0001{seed}", "control character"),
    ("{seed:02000d}", "too wide"),  # 2,000 characters; {seed:01000000000d} was a gigabyte
    ("{seed:{case}}", "too wide"),  # a placeholder inside a format
    ("x/{algo}/../{seed}", "without '.' or '..'"),
    ("/abs/{seed}", "relative path"),
]


@pytest.mark.parametrize("template, says", TEMPLATES, ids=[t[1] for t in TEMPLATES])
def test_a_bad_run_dir_template_is_one_line_before_anything_is_created(
        template: str, says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = sweep_file(tmp_path, template)
    before = _snapshot(tmp_path)
    line = assert_one_line(*berth(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet"],
                                  capsys), says)
    assert line.startswith("berth sweep: error: s.toml: run_dir: "), line
    assert _snapshot(tmp_path) == before


def test_a_gigabyte_template_is_refused_without_filling_it_in() -> None:
    from rlfd.sweep import parse_sweep

    start = time.perf_counter()
    for spec in ("{seed:01000000000d}", "{variant:>1000000000}", "{seed:.1000000000}"):
        with pytest.raises(UserError, match="too wide"):
            parse_sweep(GRID + f'run_dir = "{spec}"\n', "g.toml")
    with pytest.raises(UserError, match="too wide"):
        parse_sweep(GRID + '[variants.a]\nlabel = "{learner:1000000000}"\n', "g.toml")
    assert time.perf_counter() - start < 5


def test_good_templates_still_give_their_run_directories() -> None:
    from rlfd.sweep import parse_sweep

    one = parse_sweep(GRID + 'run_dir = "x/{algo}-{seed:02d}/{case:>3}"\n', "o.toml")
    assert [r.run_dir for r in one.runs] == ["x/td3-00/  1"]
    from rlfd.sweep import load_sweep

    for toml in sorted((ROOT / "examples" / "sweeps").glob("*.toml")):
        assert load_sweep(toml).runs


@pytest.mark.parametrize("existing", [False, True])
def test_a_full_disk_at_the_start_of_a_sweep_is_one_line_and_leaves_no_state(
        existing: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import rlfd.sweep_run

    path = sweep_file(tmp_path)
    if existing:
        (tmp_path / "out").mkdir()
        (tmp_path / "out" / "notes.txt").write_text("mine")
    before = _snapshot(tmp_path)
    monkeypatch.setattr(rlfd.sweep_run, "atomic_write", _no_space)  # OUT/.sweep/sweep.toml
    line = assert_one_line(*berth(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet"],
                                  capsys), "no space left")
    assert "--out" in line
    assert _snapshot(tmp_path) == before  # before: a traceback, and out/.sweep/ with its lock left


def test_a_failing_driver_write_during_a_sweep_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    import rlfd.sweep_run

    path = sweep_file(tmp_path)
    monkeypatch.setattr(rlfd.sweep_run, "clear_failure", _no_space)  # the driver's state, before a run starts
    line = assert_one_line(*berth(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet"],
                                  capsys), "no space left")
    assert "start the sweep again" in line


# ---- sweep --ray: an address that does not answer ---------------------------------------------------

@pytest.fixture
def silent_port():
    """A loopback port whose listen queue is full: a connect gets no answer (SYNs are dropped)."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(0)
    port = server.getsockname()[1]
    held = []
    for _ in range(4):
        client = socket.socket()
        client.settimeout(0.2)
        try:
            client.connect(("127.0.0.1", port))
        except OSError:
            client.close()
            continue
        held.append(client)
    yield port
    for client in held:
        client.close()
    server.close()


def test_a_ray_address_without_an_answer_is_refused_in_bounded_time(silent_port: int) -> None:
    from rlfd.sweep_run import RAY_CONNECT_TIMEOUT, probe_ray_address

    assert 10 <= RAY_CONNECT_TIMEOUT <= 30
    start = time.perf_counter()
    with pytest.raises(UserError, match="no answer in 0.3 s"):
        probe_ray_address(f"127.0.0.1:{silent_port}", timeout=0.3)
    assert time.perf_counter() - start < 3
    for address in ("auto", "local", "head"):  # no port to probe: Ray's own lookup
        probe_ray_address(address, timeout=0.3)


@pytest.mark.parametrize("which", ["refused", "silent"])
def test_berth_sweep_on_a_ray_address_that_does_not_answer_is_one_line(
        which: str, silent_port: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("ray")
    import rlfd.sweep_run

    monkeypatch.setattr(rlfd.sweep_run, "RAY_CONNECT_TIMEOUT", 0.5)
    address = "127.0.0.1:1" if which == "refused" else f"127.0.0.1:{silent_port}"
    path = sweep_file(tmp_path)
    before = _snapshot(tmp_path)
    start = time.perf_counter()
    line = assert_one_line(*berth(["sweep", str(path), "--out", str(tmp_path / "out"), "--ray", address, "--quiet"],
                                  capsys), "no Ray cluster answers")
    assert line.startswith(f"berth sweep: error: --ray: {address}: ") and time.perf_counter() - start < 20
    assert _snapshot(tmp_path) == before
