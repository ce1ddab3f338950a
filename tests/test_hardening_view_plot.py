"""Hardening of `berth view` and `berth plot` (issue 31, docs/reliability.md).

The viewer's server listens on the one address it is given; bad flags and hostile or damaged
trajectory files, sidecars and run directories end `berth view` / `berth plot` with exit 2, one
line and the folder as before; figure names that come from files are names, never paths.
"""

from __future__ import annotations

import errno
import json
import os
import socket
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import pytest

from refusals import assert_one_line, free_port, serve_on_a_free_port

from rlfd.cli import main
from test_bad_input import _snapshot
from viz_helpers import METRICS_HEADER, make_run, rewrite
from visualization.synthetic import write_synthetic_trajectory


@pytest.fixture(scope="module")
def traj_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_trajectory(tmp_path_factory.mktemp("traj") / "case1.csv", case=1, steps=40)


def _refused(argv: list[str], folder: Path, capsys: pytest.CaptureFixture[str], says: str = "") -> str:
    """Run berth; assert exit 2, one line containing ``says``, no traceback, ``folder`` unchanged."""
    before = _snapshot(folder)
    capsys.readouterr()
    try:
        status = main(argv)
    except SystemExit as exit_:
        status = exit_.code
    err = capsys.readouterr().err
    return assert_one_line(status, err, says, _snapshot(folder) == before)


# ---- berth view --serve: one address only ----------------------------------------------------------

def _socket_inodes(pid: int) -> set[str]:
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:["):-1])
    return inodes


def _address(hex_address: str) -> str:
    """/proc/net/tcp's ``0100007F:1F40`` -> ``127.0.0.1:8000`` (IPv6 likewise, in brackets)."""
    host, port = hex_address.split(":")
    raw = bytes.fromhex(host)
    words = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))  # each 32-bit word is host order
    family = socket.AF_INET if len(raw) == 4 else socket.AF_INET6
    text = socket.inet_ntop(family, words)
    return f"{text}:{int(port, 16)}" if family == socket.AF_INET else f"[{text}]:{int(port, 16)}"


def listening(pid: int) -> list[str]:
    """The TCP addresses process ``pid`` listens on (state 0A in /proc/net/tcp and tcp6)."""
    inodes = _socket_inodes(pid)
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not Path(table).exists():
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:
                found.append(_address(fields[1]))
    return found


def test_serve_listens_on_the_given_address_only(traj_file: Path) -> None:
    proc, port, url = serve_on_a_free_port(["view", str(traj_file), "--serve", "--host", "127.0.0.1"], stderr=subprocess.PIPE)
    try:
        assert url == f"http://127.0.0.1:{port}/static/", url  # printed once the server is bound
        deadline = time.monotonic() + 10
        addresses = listening(proc.pid)
        while not addresses and time.monotonic() < deadline:
            time.sleep(0.1)
            addresses = listening(proc.pid)
        assert addresses == [f"127.0.0.1:{port}"], addresses  # not 0.0.0.0, not [::], no zmq port
    finally:
        proc.kill()
        proc.wait(timeout=10)


def _berth(argv: list[str], timeout: float = 30) -> subprocess.CompletedProcess[str]:
    """berth in a subprocess, killed after ``timeout`` s (a server that should have refused keeps running)."""
    return subprocess.run([sys.executable, "-m", "rlfd.cli", *argv], capture_output=True, text=True, timeout=timeout)


def _is_local(address: str) -> bool:
    with socket.socket(socket.AF_INET) as s:
        try:
            s.bind((address, 0))
        except OSError:
            return False
    return True


@pytest.mark.parametrize("flags, says", [
    (["--host", "256.1.1.1"], "--host: '256.1.1.1' is not an IP address"),
    (["--host", "203.0.113.7"], "--host: 203.0.113.7 is not an address of this machine"),
    (["--host", "example.org"], "--host: 'example.org' is not an IP address"),
    (["--port", "99999"], "--port: must be a port number from 1 to 65535, got 99999"),
    (["--port", "0"], "--port: must be a port number from 1 to 65535"),
    (["--port=-1"], "--port: must be a port number from 1 to 65535"),
    (["--port", "0", "--speed", "inf"], "--speed: must be a number"),  # argparse reads the flags first
    (["--speed", "inf"], "--speed: must be a number"),
])
def test_serve_refuses_an_address_or_speed_it_cannot_use(flags: list[str], says: str, traj_file: Path) -> None:
    if "203.0.113.7" in flags and _is_local("203.0.113.7"):
        pytest.skip("203.0.113.7 (TEST-NET-3) is an address of this machine")
    if not any(f.startswith("--port") for f in flags):
        flags = [*flags, "--port", str(free_port())]
    done = _berth(["view", str(traj_file), "--serve", *flags])
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and says in lines[0], done.stderr
    assert done.stdout == ""


@pytest.mark.parametrize("speed", ["inf", "-inf", "nan", "0", "-1", "1e-320", "1e308"])
def test_view_refuses_a_speed_that_is_not_a_finite_factor(speed: str, traj_file: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    _refused(["view", str(traj_file), "--html", str(tmp_path / "v.html"), f"--speed={speed}"], tmp_path, capsys,
             "--speed: must be a number")  # not a decimal, or outside 1e-06 to 1e+06


# ---- berth plot: names from files are names; every input checked before the folder exists ----------

def _sidecar_edit(src: Path, dst: Path, edit: Callable[[dict], None]) -> Path:
    """Copy trajectory ``src`` to ``dst`` with its sidecar changed by ``edit``."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(src.read_bytes())
    sidecar = json.loads(src.with_suffix(".json").read_text())
    edit(sidecar)
    dst.with_suffix(".json").write_text(json.dumps(sidecar))
    return dst


def _set(*keys: str, value: object) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        for key in keys[:-1]:
            d = d.setdefault(key, {})
        d[keys[-1]] = value
    return edit


def test_plot_case_from_a_sidecar_is_a_name_never_a_path(traj_file: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    (out / "time_histories_case").mkdir(parents=True)  # so that "/../../evil" would resolve
    for case in ("../..", "/../../evil", "x\x00y"):
        bad = _sidecar_edit(traj_file, tmp_path / "in" / "t.csv", _set("case", value=case))
        _refused(["plot", str(bad), "--out", str(out)], tmp_path, capsys, "case: ")
    assert not (tmp_path / "evil.png").exists()


def test_plot_case_label_with_spaces_and_unicode_still_works(traj_file: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    good = _sidecar_edit(traj_file, tmp_path / "in" / "t.csv", _set("case", value="Hafen Süd 2"))
    assert main(["plot", str(good), "--out", str(tmp_path / "out")]) == 0
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["harbor_plane.png", "time_histories_caseHafen Süd 2.png"]


def _bad_inputs(traj_file: Path) -> dict[str, tuple[Callable[[Path], list[str]], str]]:
    """name -> (prepare(folder) -> the inputs of berth plot, a word of the one line)."""
    def with_csv(text_edit: Callable[[str], str]) -> Callable[[Path], list[str]]:
        def prepare(folder: Path) -> list[str]:
            bad = _sidecar_edit(traj_file, folder / "in" / "bad.csv", lambda d: None)
            bad.write_text(text_edit(bad.read_text()))
            return [str(traj_file), str(bad)]
        return prepare

    def with_sidecar(edit: Callable[[dict], None]) -> Callable[[Path], list[str]]:
        def prepare(folder: Path) -> list[str]:
            return [str(traj_file), str(_sidecar_edit(traj_file, folder / "in" / "bad.csv", edit))]
        return prepare

    def garbage(folder: Path) -> list[str]:
        bad = _sidecar_edit(traj_file, folder / "in" / "bad.csv", lambda d: None)
        bad.with_suffix(".json").write_bytes(b"\x00garbage{")
        return [str(traj_file), str(bad)]

    def with_columns(edit: Callable[[dict], dict]) -> Callable[[Path], list[str]]:
        def prepare(folder: Path) -> list[str]:
            return [str(traj_file), str(rewrite(traj_file, folder / "in" / "bad.csv", edit))]
        return prepare

    def with_metrics(rows: list[str], config: str = '{"algo": "td3", "case": 1, "seed": 0}') -> Callable[[Path], list[str]]:
        def prepare(folder: Path) -> list[str]:
            run = make_run(folder / "in", "run", "td3", 1, 0, [1.0, 2.0])
            (run / "metrics.csv").write_text("\n".join([METRICS_HEADER, *rows]) + "\n")
            (run / "config.json").write_text(config)
            return [str(run)]
        return prepare

    def huge(c: dict) -> dict:
        c["u"][5], c["u"][6] = 1e308, -1e308
        return c

    def two_cases(edit: Callable[[dict], None]) -> Callable[[Path], list[str]]:
        def prepare(folder: Path) -> list[str]:  # the good trajectory is drawn first: case 1, the bad one case 2
            def both(d: dict) -> None:
                d["case"] = 2
                edit(d)
            return [str(traj_file), str(_sidecar_edit(traj_file, folder / "in" / "bad.csv", both))]
        return prepare

    bow_tie = [[0, 0], [10, 6], [10, 0], [0, 6]]
    return {
        "truncated-csv": (with_csv(lambda t: t[: len(t) // 2].rsplit(",", 1)[0]), "bad.csv"),
        "wrong-header": (with_csv(lambda t: t.replace("psi", "yaw", 1)), "missing column"),
        "nan-pose": (with_columns(lambda c: {**c, "X": c["X"] * float("nan")}), "not finite"),
        "garbage-sidecar": (garbage, "bad.json"),
        "bow-tie-harbour": (two_cases(_set("harbor", "water", value=bow_tie)), "water"),
        "huge-hull": (two_cases(_set("hull", value={"length": 1e300, "beam": 0.2})), "bad.json: hull length"),
        "surrogate-harbour-name": (two_cases(_set("harbor", "name", value="\udc80")), "bad.json: harbor.name"),
        "surrogate-controller": (with_sidecar(_set("controller", "algo", value="\udc80")), "controller.algo"),
        "huge-signal": (with_columns(huge), "column u at row 6"),
        "huge-metrics": (with_metrics(["0,150,1e308,0,1.0,0.5,0.1", "1,150,-1e308,0,1.0,0.5,0.2"]), "column return at row 1"),
        "surrogate-config": (with_metrics(["0,150,1.0,0,1.0,0.5,0.1"], '{"algo": "\\udc80", "case": 1}'), "config.json: algo"),
    }


BAD_PLOT_INPUTS = ["truncated-csv", "wrong-header", "nan-pose", "garbage-sidecar", "bow-tie-harbour", "huge-hull",
                   "surrogate-harbour-name", "surrogate-controller", "huge-signal", "huge-metrics", "surrogate-config"]


@pytest.mark.parametrize("name", BAD_PLOT_INPUTS)
@pytest.mark.parametrize("out_exists", [False, True], ids=["new-out", "old-out"])
def test_plot_refuses_a_bad_input_before_it_touches_the_folder(name: str, out_exists: bool, traj_file: Path,
                                                               tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prepare, says = _bad_inputs(traj_file)[name]
    inputs = prepare(tmp_path)
    out = tmp_path / "figs" / "out"
    if out_exists:
        out.mkdir(parents=True)
        (out / "harbor_plane.png").write_bytes(b"the old figure")
    _refused(["plot", *inputs, "--out", str(out)], tmp_path, capsys, says)


def test_the_bad_plot_inputs_are_all_tested(traj_file: Path) -> None:
    assert sorted(_bad_inputs(traj_file)) == sorted(BAD_PLOT_INPUTS)


def _full_disk_at(call: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """The ``call``-th temporary file of fmu.files (mkstemp) fails with ENOSPC."""
    import fmu.files

    real, calls = fmu.files.tempfile.mkstemp, []

    def mkstemp(*args: object, **kwargs: object) -> tuple[int, str]:
        calls.append(1)
        if len(calls) == call:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(*args, **kwargs)

    monkeypatch.setattr(fmu.files.tempfile, "mkstemp", mkstemp)


@pytest.mark.parametrize("out_exists", [False, True], ids=["new-out", "old-out"])
def test_plot_on_a_full_disk_leaves_the_folder_as_before(out_exists: bool, traj_file: Path, tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "figs" / "out"
    if out_exists:
        out.mkdir(parents=True)
        (out / "harbor_plane.png").write_bytes(b"the old figure")
    _full_disk_at(2, monkeypatch)  # harbor_plane.png's temporary is made, time_histories_case1.png's is not
    line = _refused(["plot", str(traj_file), "--out", str(out)], tmp_path, capsys, "cannot write the figure")
    assert "No space left on device" in line


def test_view_html_on_a_full_disk_leaves_the_folder_as_it_was(traj_file: Path, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    """(The folder of --html must exist since the fourth pass: tests/test_hardening_fourth.py.)"""
    _full_disk_at(1, monkeypatch)
    _refused(["view", str(traj_file), "--html", str(tmp_path / "v.html")], tmp_path, capsys, "cannot write the HTML file")


def test_view_refuses_a_sidecar_text_that_is_not_unicode(traj_file: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    bad = _sidecar_edit(traj_file, tmp_path / "in" / "t.csv", _set("controller", "algo", value="\udc80"))
    _refused(["view", str(bad), "--html", str(tmp_path / "v.html")], tmp_path, capsys, "t.json: controller.algo: is not valid Unicode")


def test_plot_draws_empty_and_infinite_metrics_as_gaps_without_warnings(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    runs = []
    for seed, first in ((0, "inf"), (1, "-inf")):
        run = make_run(tmp_path, f"r{seed}", "td3", 1, seed, [1.0], with_eval=False)
        (run / "metrics.csv").write_text(f"{METRICS_HEADER}\n0,150,{first},0,,0.5,0.1\n1,150,2.0,0,1.0,0.5,0.2\n")
        runs.append(str(run))
    capsys.readouterr()
    with warnings.catch_warnings():  # a RuntimeWarning would be lines on a user's stderr
        warnings.simplefilter("error")
        assert main(["plot", *runs, "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert err.strip().splitlines() == ["berth plot: no eval trajectories found: skipping the harbor-plane and time-history figures"]
    assert (tmp_path / "out" / "learning_curves.png").is_file()


def test_a_file_name_that_is_not_utf8_is_drawn_and_viewed(traj_file: Path, tmp_path: Path) -> None:
    folder = tmp_path / "in"
    folder.mkdir()
    name = os.fsdecode(b"\xff")  # a legal Linux file name that Python holds as a lone surrogate
    (folder / f"{name}.csv").write_bytes(traj_file.read_bytes())
    (folder / f"{name}.json").write_bytes(traj_file.with_suffix(".json").read_bytes())
    assert main(["plot", str(folder), "--out", str(tmp_path / "out")]) == 0
    assert main(["view", str(folder), "--html", str(tmp_path / "v.html")]) == 0
    assert "\ufffd" in (tmp_path / "v.html").read_text(encoding="utf-8")
