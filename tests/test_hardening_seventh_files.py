"""Regression tests of the seventh hostile pass (experiments/hostile_pass_7.py, groups files, env and
checkpoints): damaged run tables a resume reads, sweep files with endless dotted keys, garbage in
USV_BERTHING_FAULT and SOURCE_DATE_EPOCH, files of a run or sweep folder that are links out
of it, and the line of a checkpoint that a safe load refuses (docs/reliability.md)."""

from __future__ import annotations

import io
import os
import shutil
import time
from pathlib import Path

import pytest
import torch

from fmu.errors import UserError
from fmu.files import DirectoryLock
from rlfd.sweep.sweep import parse_override, parse_sweep
from rlfd.training.callbacks import MetricsCSV, read_rows
from test_bad_input import _snapshot
from test_hardening_second import _berth, _refused

TINY = ["--algo", "td3", "--case", "1", "--seed", "0", "--backend", "twin", "--warmup-steps", "50", "--batch-size", "16",
        "--checkpoint-every", "1", "--eval-every", "2", "--quiet"]
SWEEP = ('algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\nrun_dir = "{algo}-case{case}-seed{seed}"\n'
         "[settings]\nwarmup_steps = 50\nbatch_size = 16\ncheckpoint_every = 1\neval_every = 2\n")



def _copy(run: Path, tmp_path: Path) -> Path:
    target = tmp_path / "run"
    shutil.copytree(run, target)
    return target


def _victim(tmp_path: Path) -> tuple[Path, bytes]:
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"the victim's own text\n")
    return victim, victim.read_bytes()


# -- 1. a run's tables: one strict reader -----------------------------------------------------------------------

def _damaged(data: bytes, how: str) -> bytes:
    """The hostile pass's damages of a table csv.writer wrote (\\r\\n line ends), plus a few more."""
    lines = data.split(b"\r\n")  # header, rows..., b""
    return {"nul": data[:-3] + b"\0" + data[-3:],
            "bom-in-row": b"\r\n".join(lines[:-2] + [b"\xef\xbb\xbf" + lines[-2]]) + b"\r\n",
            "cr-in-row": data[:-4] + b"\r" + data[-4:],
            "mixed-ends": b"\r\n".join(lines[:-2]) + b"\n" + lines[-2] + b"\r\n",
            "last-row-doubled": data + lines[-2] + b"\r\n",
            "blank-line": b"\r\n".join(lines[:-2] + [b""] + lines[-2:]),
            "not-a-number": data[:-3] + b"x" + data[-2:],
            "unicode-digit": b"\r\n".join(lines[:-2] + [lines[-2].replace(b",", ",\u0661".encode(), 1)]) + b"\r\n"}[how]


DAMAGES = ["nul", "bom-in-row", "cr-in-row", "mixed-ends", "last-row-doubled", "blank-line", "not-a-number", "unicode-digit"]


@pytest.mark.parametrize("table", ["metrics.csv", "evaluations.csv"])
@pytest.mark.parametrize("how", DAMAGES)
def test_a_damaged_table_is_one_line_and_the_run_untouched(tiny_run: Path, tmp_path: Path, capsys, table: str, how: str) -> None:
    """A NUL or BOM in episode 2's row dropped the row (the resumed table lacked episode 2), a doubled last
    row gave episode 2 twice, a CR inside a field and mixed line ends were taken."""
    run = _copy(tiny_run, tmp_path)
    (run / table).write_bytes(_damaged((run / table).read_bytes(), how))
    line = _refused(["train", "--out", str(run), "--resume", *TINY, "--episodes", "3"], tmp_path, capsys, table)
    assert ": line " in line and "damaged table" in line, line


def test_metrics_episodes_must_follow_one_another(tmp_path: Path) -> None:
    table = tmp_path / "metrics.csv"
    header = "episode,steps,return,success,final_distance,lambda,wall_time\r\n"
    table.write_bytes((header + "1,150,-3.5,0,9.2,0.5,1.2\r\n3,300,-3.1,0,9.0,0.5,2.4\r\n").encode())
    with pytest.raises(UserError, match=r"metrics.csv: line 3: episode 3 after episode 1"):
        read_rows(table)
    rising = tmp_path / "evaluations.csv"  # evaluations come every eval_every episodes: they need only rise
    rising.write_bytes((header + "2,300,-3.5,0,9.2,0.5,1.2\r\n4,600,-3.1,0,9.0,0.5,2.4\r\n").encode())
    assert [r[0] for r in read_rows(rising)] == ["2", "4"]
    rising.write_bytes((header + "4,600,-3.5,0,9.2,0.5,1.2\r\n2,300,-3.1,0,9.0,0.5,2.4\r\n").encode())
    with pytest.raises(UserError, match=r"evaluations.csv: line 3: episode 2 after episode 4"):
        read_rows(rising)


@pytest.mark.parametrize("table", ["metrics.csv", "evaluations.csv"])
def test_tables_the_run_wrote_read_as_before(tiny_run: Path, tmp_path: Path, table: str) -> None:
    """As written (CRLF), with LF line ends (a checkout that converted them), a BOM in front, no final line
    end, cut between CR and LF, and cut short inside the next row (a kill): the same rows."""
    data = (tiny_run / table).read_bytes()
    rows = read_rows(tiny_run / table)
    assert rows and all(len(r) == 7 for r in rows)
    cut = data + b"3,450,-1.2"  # a kill in the middle of the next row
    for name, variant in {"lf": data.replace(b"\r\n", b"\n"), "bom": b"\xef\xbb\xbf" + data, "no-end": data[:-2],
                          "no-lf": data[:-1], "cut": cut, "cut-lf": cut.replace(b"\r\n", b"\n"), "cut-episode": data + b"1"}.items():
        path = tmp_path / name / table
        path.parent.mkdir()
        path.write_bytes(variant)
        assert read_rows(path) == rows, name


def test_a_table_that_links_to_nothing_is_refused_not_appended_through(tiny_run: Path, tmp_path: Path, capsys) -> None:
    """A dangling link metrics.csv -> ../made.csv: the resume appended to it, creating a file outside the run."""
    run = _copy(tiny_run, tmp_path)
    (run / "metrics.csv").unlink()
    (run / "metrics.csv").symlink_to("../made.csv")
    state = lambda: sorted((str(p), os.readlink(p) if p.is_symlink() else p.is_dir() or p.read_bytes()) for p in run.rglob("*"))
    before = state()
    status, err = _berth(["train", "--out", str(run), "--resume", *TINY, "--episodes", "3"], capsys)
    assert status == 2 and err.count("\n") == 1 and "metrics.csv: is a symbolic link to nothing" in err, err
    assert not (tmp_path / "made.csv").exists() and state() == before


def test_the_appender_never_writes_through_a_link(tmp_path: Path) -> None:
    victim, before = _victim(tmp_path)
    (tmp_path / "metrics.csv").symlink_to(victim)
    with pytest.raises(UserError, match="metrics.csv: is a symbolic link"):
        MetricsCSV(tmp_path / "metrics.csv")._open()
    assert victim.read_bytes() == before


def test_export_reads_its_test_result_from_the_strict_table(tiny_run: Path, tmp_path: Path, capsys) -> None:
    run = _copy(tiny_run, tmp_path)
    data = (run / "evaluations.csv").read_bytes()
    (run / "evaluations.csv").write_bytes(data[:-3] + b"\0" + data[-3:])
    _refused(["export", str(run), "--out", str(tmp_path / "c.fmu")], tmp_path, capsys, "evaluations.csv: line 2: a NUL byte")


# -- 2. TOML: a dotted key too long for tomllib ------------------------------------------------------------------

def test_a_long_dotted_key_is_refused_before_tomllib(tmp_path: Path, capsys) -> None:
    """tomllib's time and memory grow with the square of a key's parts: 100,000 parts exhausted the memory."""
    with pytest.raises(UserError, match=r"s.toml: line 2: a dotted key of more than 32 parts"):
        parse_sweep('title = "t"\n' + ".".join(["a"] * 2000) + " = 1\n", "s.toml")
    start = time.perf_counter()
    for text in (".".join(["a"] * 200_000) + " = 1\n", "[" + " . ".join(["a"] * 100_000) + "]\n",
                 "x = 1\n" + ".".join(['"k"'] * 50_000) + " = 1\n"):
        with pytest.raises(UserError, match="dotted key of more than 32 parts"):
            parse_sweep(text, "s.toml")
    assert time.perf_counter() - start < 5
    (tmp_path / "s.toml").write_text(".".join(["a"] * 100_000) + " = 1\n")
    _refused(["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")], tmp_path, capsys, "dotted key")
    with pytest.raises(UserError, match="dotted key of more than 32 parts"):
        parse_override("title={" + ".".join(["a"] * 2000) + "=1}")


def test_dots_in_strings_and_comments_and_short_keys_are_fine() -> None:
    dotted = ".".join(["a"] * 40)
    sweep = parse_sweep(f'title = "{dotted}"  # {dotted}\nalgos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\n'
                        f"[variants.long.settings]\nwarmup_steps = 5\n", "s.toml")
    assert sweep.title == dotted
    assert parse_override(f'title="{dotted}"') == ("title", dotted)
    for text, wanted in (('"""\n' + dotted + '\n"""', dotted + "\n"), ("'''" + dotted + "'''", dotted)):
        assert parse_sweep(f"title = {text}\nalgos = [\"td3\"]\ncases = [1]\nseeds = [0]\nepisodes = 2\n", "s.toml").title == wanted


# -- 3, 4. environment variables ------------------------------------------------------------------------------

@pytest.mark.parametrize("value", ["garbage", "step=0", "export=1", "step=\u00b2", "step=" + "9" * 5000, "step=1e3"])
def test_a_garbage_fault_hook_is_one_line_before_anything_is_written(tmp_path: Path, capsys, monkeypatch, value: str) -> None:
    """USV_BERTHING_FAULT is the test hook of rlfd.runs.faults: garbage was a ValueError traceback."""
    monkeypatch.setenv("USV_BERTHING_FAULT", value)
    line = _refused(["train", "--out", str(tmp_path / "r"), *TINY, "--episodes", "1"], tmp_path, capsys, "USV_BERTHING_FAULT=")
    assert not (tmp_path / "r").exists(), line


def test_a_fault_hook_that_never_fires_is_taken(monkeypatch) -> None:
    from rlfd.runs.faults import check_fault_hook

    for value in ("step=99999999999999999999999", "checkpoint=1", ""):  # a huge N is never reached; empty is unset
        monkeypatch.setenv("USV_BERTHING_FAULT", value)
        check_fault_hook()


@pytest.mark.parametrize("value", ["99999999999999999999", "garbage", "-1", "1.5", " 5", "253402300800", "\u0661\u0662"])
def test_a_bad_source_date_epoch_is_one_line(tiny_run: Path, tmp_path: Path, capsys, monkeypatch, value: str) -> None:
    """99999999999999999999 was an OverflowError traceback from time.gmtime; garbage silently meant now."""
    monkeypatch.setenv("SOURCE_DATE_EPOCH", value)
    _refused(["export", str(tiny_run), "--out", str(tmp_path / "c.fmu")], tmp_path, capsys, "SOURCE_DATE_EPOCH=")


def test_a_good_source_date_epoch_is_the_date(monkeypatch) -> None:
    from rlfd.export.policy import generation_date

    for value, date in (("0", "1970-01-01T00:00:00Z"), ("1700000000", "2023-11-14T22:13:20Z"),
                        ("253402300799", "9999-12-31T23:59:59Z")):
        monkeypatch.setenv("SOURCE_DATE_EPOCH", value)
        assert generation_date() == date
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "")  # empty: unset
    assert generation_date().startswith(time.strftime("%Y-", time.gmtime()))


# -- 5. files written in place: never through a link --------------------------------------------------------------

def test_a_linked_lock_of_a_fresh_run_is_refused(tmp_path: Path, capsys) -> None:
    """train truncated the link's target and wrote its pid into it."""
    victim, before = _victim(tmp_path)
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / ".lock").symlink_to("../victim.txt")
    _refused(["train", "--out", str(tmp_path / "r"), *TINY, "--episodes", "1"], tmp_path, capsys, ".lock: is a symbolic link")
    assert victim.read_bytes() == before


def test_a_linked_lock_of_a_resumed_run_is_refused(tiny_run: Path, tmp_path: Path, capsys) -> None:
    run = _copy(tiny_run, tmp_path)
    victim, before = _victim(tmp_path)
    (run / ".lock").unlink()
    (run / ".lock").symlink_to("../victim.txt")
    _refused(["train", "--out", str(run), "--resume", *TINY, "--episodes", "3"], tmp_path, capsys, ".lock: is a symbolic link")
    assert victim.read_bytes() == before


def test_a_lock_that_is_a_fifo_or_a_hard_link_is_refused_at_once(tmp_path: Path) -> None:
    victim, before = _victim(tmp_path)
    for name, make in (("fifo", lambda p: os.mkfifo(p)), ("hard", lambda p: os.link(victim, p))):
        folder = tmp_path / name
        folder.mkdir()
        make(folder / ".lock")
        with pytest.raises(UserError, match=r"\.lock: is (not a regular file|a file with 2 hard links)"):
            DirectoryLock(folder).acquire()
        assert DirectoryLock(folder).held() is False  # asked without waiting on the FIFO
    assert victim.read_bytes() == before
    (tmp_path / "link").mkdir()
    (tmp_path / "link" / ".lock").symlink_to(victim)
    assert DirectoryLock(tmp_path / "link").held() is False


def test_a_linked_sweep_lock_is_refused(tmp_path: Path, capsys) -> None:
    victim, before = _victim(tmp_path)
    (tmp_path / "s.toml").write_text(SWEEP)
    (tmp_path / "o" / ".sweep").mkdir(parents=True)
    (tmp_path / "o" / ".sweep" / ".lock").symlink_to("../../victim.txt")
    _refused(["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), "--quiet", "--workers", "1"], tmp_path, capsys,
             ".lock: is a symbolic link")
    assert victim.read_bytes() == before


def test_a_sweep_run_writes_neither_through_its_lock_nor_its_log(tmp_path: Path, capsys) -> None:
    """The run's .lock (train's DirectoryLock) and OUT/.sweep/logs/RUN.log (opened for append in the worker)."""
    victim, before = _victim(tmp_path)
    (tmp_path / "s.toml").write_text(SWEEP.replace("seeds = [0]", "seeds = [0, 1]"))
    out = tmp_path / "o"
    (out / "td3-case1-seed0").mkdir(parents=True)
    (out / "td3-case1-seed0" / ".lock").symlink_to("../../victim.txt")
    (out / ".sweep" / "logs").mkdir(parents=True)
    (out / ".sweep" / "logs" / "td3-case1-seed1.log").symlink_to("../../../victim.txt")
    status, err = _berth(["sweep", str(tmp_path / "s.toml"), "--out", str(out), "--quiet", "--workers", "1"], capsys)
    assert victim.read_bytes() == before
    assert status != 0 and "0 trained" in err and "2 failed" in err, err
    assert ".lock: is a symbolic link" in err and "td3-case1-seed1.log: is a symbolic link" in err, err


# -- 6. a checkpoint a safe load refuses ------------------------------------------------------------------------------

class _Code:
    def __reduce__(self):
        return (eval, ("1 + 1",))


@pytest.mark.parametrize("command", ["eval", "export", "resume"])
def test_a_checkpoint_holding_code_is_our_own_line(tiny_run: Path, tmp_path: Path, capsys, command: str) -> None:
    """The line carried torch's text: its ESC[1m escape cut at 120 characters, and how to load the file unsafely."""
    run = _copy(tiny_run, tmp_path)
    buffer = io.BytesIO()
    torch.save({"format": "usv-berthing-checkpoint", "version": 1, "learner": {"actor": _Code()}}, buffer)
    (run / "checkpoints" / "last.pt").write_bytes(buffer.getvalue())
    argv = {"eval": ["eval", str(run), "--quiet"], "export": ["export", str(run), "--out", str(tmp_path / "c.fmu")],
            "resume": ["train", "--out", str(run), "--resume", *TINY, "--episodes", "3"]}[command]
    line = _refused(argv, tmp_path, capsys, "checkpoints/last.pt: not a checkpoint this package wrote "
                                            "(it holds code or objects a safe load refuses)")
    assert "\x1b" not in line and "weights_only" not in line and "Weights" not in line, line


def test_two_askers_of_a_lock_never_see_each_other_as_its_holder(tmp_path: Path) -> None:
    """held() asks with a shared lock: another process asking at that moment (two forks of one source starting
    together) is no holder, while a run that holds the lock is."""
    import fcntl

    lock = DirectoryLock(tmp_path)
    lock.acquire()
    assert DirectoryLock(tmp_path).held() is True
    lock.release()
    with open(tmp_path / DirectoryLock.NAME, "rb") as other:  # another asker, caught inside its ask
        fcntl.flock(other.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        assert DirectoryLock(tmp_path).held() is False
