"""Shared checks of the tests: a refusal is one line and exit status 2, the folder untouched; a
served page is fetched once the server answers; a viewer server started on a free port."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Sequence


def assert_one_line(status: int, err: str, says: str, unchanged: bool) -> str:
    """``berth``'s promise for a user mistake: exit 2, one line naming ``says``, no traceback, the
    folder as before (``unchanged``); returns the line."""
    lines = err.strip().splitlines()
    assert status == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert says.lower() in lines[0].lower(), lines[0]
    assert unchanged, "the folder changed"
    return lines[0]


def fetch_when_served(url: str, seconds: float = 10.0) -> str:
    """The page at ``url`` once the server answers (a bounded wait)."""
    deadline = time.monotonic() + seconds
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as response:
                return response.read().decode()
        except OSError:
            assert time.monotonic() < deadline, "the server did not answer"
            time.sleep(0.1)


def free_port() -> int:
    """A port of 127.0.0.1 that was free when probed (the system's choice for port 0)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def serve_on_a_free_port(args: Sequence[str], attempts: int = 5, command: Sequence[str] = (), **popen,
                         ) -> tuple[subprocess.Popen, int, str]:
    """``berth view ... --serve`` (``args`` before ``--port``; ``command``: the berth to run, by default
    ``python -m rlfd.cli``) on a port the system had free, and the URL it printed once bound. A port is only
    free when it is probed: another test process may take it before the server binds it, so a server that
    exits without a URL is started again on another port."""
    err = ""
    for _ in range(attempts):
        port = free_port()
        proc = subprocess.Popen([*(command or (sys.executable, "-m", "rlfd.cli")), *args, "--port", str(port)],
                                stdout=subprocess.PIPE, text=True, **popen)
        assert proc.stdout is not None
        url = proc.stdout.readline().strip()
        if url:
            return proc, port, url
        err = proc.communicate(timeout=10)[1] or ""  # it exited: its stderr, when piped, says why
    raise AssertionError(f"berth view --serve printed no URL in {attempts} attempts: {err}")
