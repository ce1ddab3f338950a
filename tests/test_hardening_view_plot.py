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
from collections.abc import Callable
from pathlib import Path

import pytest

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
    lines = err.strip().splitlines()
    assert status == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert says.lower() in lines[0].lower(), lines[0]
    assert _snapshot(folder) == before, "the folder changed"
    return lines[0]


# ---- berth view --serve: one address only ----------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "rlfd.cli", "view", str(traj_file), "--serve", "--host", "127.0.0.1", "--port", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout is not None
        url = proc.stdout.readline().strip()  # printed once the server is bound
        assert url == f"http://127.0.0.1:{port}/static/", proc.stderr.read() if proc.poll() is not None else url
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
    (["--port", "0", "--speed", "inf"], "--port"),
    (["--speed", "inf"], "--speed: must be a number from 1e-06 to 1e+06"),
])
def test_serve_refuses_an_address_or_speed_it_cannot_use(flags: list[str], says: str, traj_file: Path) -> None:
    if "203.0.113.7" in flags and _is_local("203.0.113.7"):
        pytest.skip("203.0.113.7 (TEST-NET-3) is an address of this machine")
    if not any(f.startswith("--port") for f in flags):
        flags = [*flags, "--port", str(_free_port())]
    done = _berth(["view", str(traj_file), "--serve", *flags])
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and says in lines[0], done.stderr
    assert done.stdout == ""


@pytest.mark.parametrize("speed", ["inf", "-inf", "nan", "0", "-1", "1e-320", "1e308"])
def test_view_refuses_a_speed_that_is_not_a_finite_factor(speed: str, traj_file: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    _refused(["view", str(traj_file), "--html", str(tmp_path / "v.html"), f"--speed={speed}"], tmp_path, capsys,
             "--speed: must be a number from 1e-06 to 1e+06")
