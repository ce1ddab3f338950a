"""Shared checks of the tests: a refusal is one line and exit status 2, the folder untouched; a
served page is fetched once the server answers."""

from __future__ import annotations

import time
import urllib.request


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
