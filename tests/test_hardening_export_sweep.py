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
    from fmu.fmi.models import build_vessel_fmu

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

        def full_in_the_archive(self: zipfile.ZipFile, name: object, mode: str = "r", *args: object, **kwargs: object):
            if mode == "w":
                _no_space()
            return real_write(self, name, mode, *args, **kwargs)  # ZipFile.read passes pwd by position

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
    from rlfd.sweep.sweep import parse_sweep

    start = time.perf_counter()
    for spec in ("{seed:01000000000d}", "{variant:>1000000000}", "{seed:.1000000000}"):
        with pytest.raises(UserError, match="too wide"):
            parse_sweep(GRID + f'run_dir = "{spec}"\n', "g.toml")
    with pytest.raises(UserError, match="too wide"):
        parse_sweep(GRID + '[variants.a]\nlabel = "{learner:1000000000}"\n', "g.toml")
    assert time.perf_counter() - start < 5


def test_good_templates_still_give_their_run_directories() -> None:
    from rlfd.sweep.sweep import parse_sweep

    one = parse_sweep(GRID + 'run_dir = "x/{algo}-{seed:02d}/{case:>3}"\n', "o.toml")
    assert [r.run_dir for r in one.runs] == ["x/td3-00/  1"]
    from rlfd.sweep.sweep import load_sweep

    for toml in sorted((ROOT / "examples" / "sweeps").glob("*.toml")):
        assert load_sweep(toml).runs


@pytest.mark.parametrize("existing", [False, True])
def test_a_full_disk_at_the_start_of_a_sweep_is_one_line_and_leaves_no_state(
        existing: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import rlfd.sweep.sweep_run

    path = sweep_file(tmp_path)
    if existing:
        (tmp_path / "out").mkdir()
        (tmp_path / "out" / "notes.txt").write_text("mine")
    before = _snapshot(tmp_path)
    monkeypatch.setattr(rlfd.sweep.sweep_run, "atomic_write", _no_space)  # OUT/.sweep/sweep.toml
    line = assert_one_line(*berth(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet"],
                                  capsys), "no space left")
    assert "--out" in line
    assert _snapshot(tmp_path) == before  # before: a traceback, and out/.sweep/ with its lock left


def test_a_failing_driver_write_during_a_sweep_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    import rlfd.sweep.sweep_run

    path = sweep_file(tmp_path)
    monkeypatch.setattr(rlfd.sweep.sweep_run, "clear_failure", _no_space)  # the driver's state, before a run starts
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
    from rlfd.sweep.sweep_run import RAY_CONNECT_TIMEOUT, probe_ray_address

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
    import rlfd.sweep.sweep_run

    monkeypatch.setattr(rlfd.sweep.sweep_run, "RAY_CONNECT_TIMEOUT", 0.5)
    address = "127.0.0.1:1" if which == "refused" else f"127.0.0.1:{silent_port}"
    path = sweep_file(tmp_path)
    before = _snapshot(tmp_path)
    start = time.perf_counter()
    line = assert_one_line(*berth(["sweep", str(path), "--out", str(tmp_path / "out"), "--ray", address, "--quiet"],
                                  capsys), "no Ray cluster answers")
    assert line.startswith(f"berth sweep: error: --ray: {address}: ") and time.perf_counter() - start < 20
    assert _snapshot(tmp_path) == before


# ---- sweep --report: damaged run files, the page's target, a full disk --------------------------------

HEADER = "episode,steps,return,success,final_distance,lambda,wall_time\n"
FINAL = {"episodes": 1, "mean_return": -200.0, "success_rate": 1.0, "berthed_rate": 1.0, "final_position_error": 0.1,
         "final_heading_error": 0.0, "max_yaw_rate": 4.5}
GOOD = {
    "metrics.csv": HEADER + "1,150,-499,0,1.0,1.0,1.0\n2,300,-498,0,1.0,1.0,2.0\n",
    "evaluations.csv": HEADER + "2,300,-200,1,0.1,1.0,2.0\n",
    "final_test.json": json.dumps({"episode": 2, "seeds": [1000], "actor": FINAL}),
}


def report_folder(folder: Path) -> tuple[Path, Path]:
    """A finished one-run sweep: its file, and DIR with the run ``r`` (config.json from the pretrained run)."""
    path = sweep_file(folder, "r")
    run = folder / "runs" / "r"
    run.mkdir(parents=True)
    for name, text in GOOD.items():
        (run / name).write_text(text)
    shutil.copy(PRETRAINED / "config.json", run / "config.json")
    return path, run


def report_argv(folder: Path, *extra: str) -> list[str]:
    return ["sweep", str(folder / "s.toml"), "--report", str(folder / "runs"), "--out", str(folder / "page" / "p.md"),
            *extra]


REPORT_CASES: list[tuple[str, str, str | bytes, str]] = [
    ("metrics-garbage", "metrics.csv", "this is not a table\nat all\n", "metrics.csv: no column 'episode'"),
    ("metrics-short-row", "metrics.csv", HEADER + "1,150,-499\n2,300,-498,0,1.0,1.0,2.0\n", "line 2: 3 values"),
    ("metrics-long-row", "metrics.csv", HEADER + "1,150,-499,0,1.0,1.0,1.0,7,8\n2,300,-498,0,1.0,1.0,2.0\n", "9 values"),
    ("metrics-not-a-number", "metrics.csv", HEADER + "1,150,lots,0,1.0,1.0,1.0\n2,300,-498,0,1.0,1.0,2.0\n",
     "return: 'lots' is not a number"),
    ("metrics-not-utf8", "metrics.csv", HEADER.encode() + b"1,150,-499,0,1.0,1.0,\xff\n", "not UTF-8"),
    ("metrics-nul", "metrics.csv", HEADER + "1,150,-4\x0099,0,1.0,1.0,1.0\n2,300,-498,0,1.0,1.0,2.0\n", "metrics.csv"),
    ("evaluations-garbage", "evaluations.csv", HEADER + "2,300,,1\n", "evaluations.csv: line 2"),
    ("final-garbage", "final_test.json", "{half", "final_test.json: not JSON"),
    ("final-not-utf8", "final_test.json", b'{"actor": "\xff"}', "final_test.json: final test file is not UTF-8"),
    ("final-a-list", "final_test.json", "[1, 2]", "final_test.json: must be a JSON object"),
    ("final-actor-a-number", "final_test.json", '{"actor": 5}', "actor: must be an object"),
    ("final-rate-a-string", "final_test.json", json.dumps({"actor": {**FINAL, "success_rate": "all"}}),
     "actor.success_rate: must be a number"),
    ("final-mpbe-missing-field", "final_test.json", json.dumps({"actor": FINAL, "mpbe": {"success_rate": 1.0}}),
     "mpbe.berthed_rate: must be a number"),
    ("final-nan", "final_test.json", json.dumps({"actor": {**FINAL, "max_yaw_rate": float("nan")}}),
     "final_test.json"),
    ("config-garbage", "config.json", "{not json", "config.json: not JSON"),
    ("config-not-utf8", "config.json", b'{"algo": "\xfe"}', "config.json: run configuration is not UTF-8"),
]


def _good_page(folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, err = berth(report_argv(folder), capsys)
    assert status == 0, err
    assert (folder / "page" / "p.md").is_file() and (folder / "page" / "figures" / "p_curves.png").is_file()


@pytest.mark.parametrize("name, file, content, says", REPORT_CASES, ids=[c[0] for c in REPORT_CASES])
def test_a_damaged_run_file_is_one_line_and_keeps_the_old_page(
        name: str, file: str, content: str | bytes, says: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    _, run = report_folder(tmp_path)
    _good_page(tmp_path, capsys)
    (run / file).write_bytes(content if isinstance(content, bytes) else content.encode())
    before = _snapshot(tmp_path)
    line = assert_one_line(*berth(report_argv(tmp_path), capsys), says)
    assert str(run / file) in line, line
    assert _snapshot(tmp_path) == before


def test_a_report_into_a_directory_or_a_read_only_page_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    report_folder(tmp_path)
    (tmp_path / "page" / "p.md").mkdir(parents=True)
    before = _snapshot(tmp_path)
    assert_one_line(*berth(report_argv(tmp_path), capsys), "is a directory")
    assert _snapshot(tmp_path) == before  # before: the figures were written, then IsADirectoryError
    (tmp_path / "page" / "p.md").rmdir()
    _good_page(tmp_path, capsys)
    before = _snapshot(tmp_path)

    def read_only(self: Path, *args: object, **kwargs: object) -> None:
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(self))

    monkeypatch.setattr(Path, "write_text", read_only)  # a read-only file system (root ignores file modes)
    assert_one_line(*berth(report_argv(tmp_path), capsys), "read-only")
    assert _snapshot(tmp_path) == before


def test_a_read_only_page_file_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    report_folder(tmp_path)
    _good_page(tmp_path, capsys)
    before = _snapshot(tmp_path)
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode, **kw: False if str(path).endswith("p.md") else
                        real_access(path, mode, **kw))  # as a user without write permission sees it
    assert_one_line(*berth(report_argv(tmp_path), capsys), "p.md: is read-only")
    assert _snapshot(tmp_path) == before


def test_notes_that_are_not_utf8_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    report_folder(tmp_path)
    (tmp_path / "notes.md").write_bytes(b"caf\xe9 notes\n")
    before = _snapshot(tmp_path)
    line = assert_one_line(*berth(report_argv(tmp_path, "--notes", str(tmp_path / "notes.md")), capsys), "not UTF-8")
    assert "notes.md" in line
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("where", ["page", "figure"])
def test_a_full_disk_keeps_the_old_page_and_its_figures(where: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    report_folder(tmp_path)
    _good_page(tmp_path, capsys)
    before = _snapshot(tmp_path)
    if where == "page":
        real_write = Path.write_text

        def half_a_page(self: Path, text: str, *args: object, **kwargs: object) -> int:
            real_write(self, text[:1428])
            _no_space()

        monkeypatch.setattr(Path, "write_text", half_a_page)
    else:
        import matplotlib.figure

        def half_a_figure(self: object, target: object, **kwargs: object) -> None:
            Path(target).write_bytes(b"\x89PNG half")
            _no_space()

        monkeypatch.setattr(matplotlib.figure.Figure, "savefig", half_a_figure)
    assert_one_line(*berth(report_argv(tmp_path), capsys), "no space left")
    assert _snapshot(tmp_path) == before  # before: the page was cut to 1428 bytes
    assert no_temporaries(tmp_path)


def test_a_failed_first_report_leaves_no_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    report_folder(tmp_path)
    before = _snapshot(tmp_path)
    monkeypatch.setattr(Path, "write_text", _no_space)
    assert_one_line(*berth(report_argv(tmp_path), capsys), "no space left")
    assert _snapshot(tmp_path) == before  # no page/ and no page/figures/


# ---- fuzzing the files these commands read ------------------------------------------------------------

def _mutate(data: bytes, rng: random.Random) -> bytes:
    """One seeded damage: cut short, bytes flipped, garbage inserted, a range dropped, a line doubled."""
    if not data:
        return bytes(rng.randrange(256) for _ in range(8))
    kind = rng.randrange(5)
    at = rng.randrange(len(data))
    if kind == 0:
        return data[:at]
    if kind == 1:
        out = bytearray(data)
        for _ in range(rng.randint(1, 4)):
            out[rng.randrange(len(out))] = rng.randrange(256)
        return bytes(out)
    if kind == 2:
        return data[:at] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 12))) + data[at:]
    if kind == 3:
        return data[:at] + data[at + rng.randint(1, 40):]
    lines = data.split(b"\n")
    i = rng.randrange(len(lines))
    return b"\n".join(lines[:i] + [lines[i], lines[i]] + lines[i + 1:])


REPORT_FUZZ = 30


def test_fuzzed_run_files_give_a_page_or_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Seeded damage of each file the report reads: the page is written, or one line and nothing changed."""
    rng = random.Random(31)
    _, run = report_folder(tmp_path)
    good = {name: (run / name).read_bytes() for name in (*GOOD, "config.json")}
    outcomes = {0: 0, 2: 0}
    for i in range(REPORT_FUZZ):
        name = sorted(good)[i % len(good)]
        for other, data in good.items():
            (run / other).write_bytes(data)
        (run / name).write_bytes(_mutate(good[name], rng))
        before = _snapshot(tmp_path)
        status, err = berth(report_argv(tmp_path), capsys)
        assert status in (0, 2) and "Traceback" not in err, (name, err)
        if status == 2:
            assert len(err.strip().splitlines()) == 1, err
            assert _snapshot(tmp_path) == before, name
        outcomes[status] += 1
    assert outcomes[2] > 0


SWEEP_FUZZ = 300


def test_fuzzed_sweep_files_are_a_sweep_or_one_line(tmp_path: Path) -> None:
    """Seeded damage of the shipped sweep files and random run_dir templates: parse_sweep gives a sweep
    whose every run directory is made of names, or one UserError; never another exception."""
    from fmu.names import name_problem
    from rlfd.sweep.sweep import MAX_RUN_DIR_BYTES, parse_sweep

    rng = random.Random(31)
    texts = [p.read_bytes() for p in sorted((ROOT / "examples" / "sweeps").glob("*.toml"))]
    alphabet = ["{seed}", "{algo}", "{seed:0900d}", "{case:>250}", "/", "..", ".", "\x00", "\x1f", "\\", "a", "é",
                "\ud800", "{", "}", "{variant!r}", "{seed:{case}}", "b" * 120]
    for i in range(SWEEP_FUZZ):
        if i % 2:
            data = _mutate(rng.choice(texts), rng)
            try:
                text = data.decode("utf-8")
            except UnicodeDecodeError:
                continue  # fmu.files.read_text refuses it before parse_sweep (test_bad_input)
        else:
            template = "".join(rng.choice(alphabet) for _ in range(rng.randint(1, 8)))
            text = GRID + f"run_dir = {json.dumps(template)}\n"
        try:
            sweep = parse_sweep(text, "f.toml", base=ROOT / "examples" / "sweeps")
        except UserError as exc:
            assert "\n" not in str(exc) and str(exc).startswith("f.toml: "), str(exc)
            continue
        for run in sweep.runs:
            assert len(run.run_dir.encode("utf-8")) <= MAX_RUN_DIR_BYTES
            assert all(name_problem(part) is None for part in run.run_dir.split("/")), run.run_dir

