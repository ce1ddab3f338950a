"""The fourth hostile pass (issue 31, docs/reliability.md; the harness is experiments/hostile_pass_4.py):
each test is a case that broke a promise (one line on stderr and exit status 2 for a user mistake,
nothing written outside --out, nothing good destroyed by a failed run, no hang, no silent wrong
result) on the code after the third pass, fixed at its root."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from test_bad_input import _snapshot
from test_hardening_second import _berth, _refused


# ---- a group of outputs is renamed only when every member is synced -----------------------------

def _failing_fsync(monkeypatch: pytest.MonkeyPatch, nth: int) -> None:
    """os.fsync fails with ENOSPC on its ``nth`` call (a full disk seen at the sync, as delayed allocation does)."""
    real, calls = os.fsync, [0]

    def fsync(fd: int) -> None:
        calls[0] += 1
        if calls[0] == nth:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(fd)
    monkeypatch.setattr(os, "fsync", fsync)


def _count_fsyncs(monkeypatch: pytest.MonkeyPatch, run) -> int:
    real, calls = os.fsync, [0]

    def fsync(fd: int) -> None:
        calls[0] += 1
        real(fd)
    with monkeypatch.context() as m:
        m.setattr(os, "fsync", fsync)
        run()
    return calls[0]


@pytest.mark.parametrize("argv_of", [
    lambda: ["simulate", "--case", "2", "--steps", "4", "--out", "o.csv"],
    lambda: ["plot", "o.csv", "p.csv", "--out", "figs"],
], ids=["trajectory-and-sidecar", "figures"])
def test_a_full_disk_at_any_sync_leaves_the_whole_group_as_it_was(argv_of, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A trajectory and its sidecar (and a command's figures) were each synced and renamed in turn
    (nested fmu.files.atomic_output): ENOSPC at the CSV's sync came after the sidecar was renamed,
    so a failed `berth simulate` left the old CSV with the new run's sidecar."""
    monkeypatch.chdir(tmp_path)
    for name, case in (("o.csv", "1"), ("p.csv", "3")):
        assert _berth(["simulate", "--case", case, "--steps", "3", "--out", name], capsys)[0] == 0
    assert _berth(["plot", "o.csv", "--out", "figs"], capsys)[0] == 0
    argv = argv_of()
    scratch = tmp_path / "count"
    scratch.mkdir()
    for name in ("o.csv", "o.json", "p.csv", "p.json"):
        (scratch / name).write_bytes((tmp_path / name).read_bytes())
    monkeypatch.chdir(scratch)
    syncs = _count_fsyncs(monkeypatch, lambda: _berth(argv, capsys))
    monkeypatch.chdir(tmp_path)
    assert syncs >= 2
    for nth in range(1, syncs + 1):
        with monkeypatch.context() as m:
            _failing_fsync(m, nth)
            _refused(argv, tmp_path, capsys, "no space left on device")
