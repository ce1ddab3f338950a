"""The seventh hostile pass's standard streams and signals (issue 31, docs/reliability.md; the harness is
experiments/hostile_pass_7.py, groups ``fds`` and ``signals``): each test is a case that broke a promise on
the code after the sixth pass, fixed at its root in :mod:`rlfd.stdio`. ``berth`` runs as a process with
real descriptors: closed (``2>&-``), /dev/full, a pipe whose reader left."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

TINY = ["--episodes", "2", "--seed", "0", "--backend", "twin", "--warmup-steps", "50", "--batch-size", "16"]
TRAIN = ["train", "--algo", "td3", "--case", "1", "--out", "r", *TINY]  # with its progress bar on stderr
SIMULATE = ["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"]
REFUSED = ["simulate", "--case", "1", "--harbor", "nope.json", "--out", "o.csv"]


def _closing(*fds: int) -> Callable[[], None]:
    def close() -> None:  # in the child, after its 0, 1, 2 are set up: as a shell's ``2>&-``
        _signals_at_their_defaults()
        for fd in fds:
            os.close(fd)
    return close


def _signals_at_their_defaults() -> None:
    """In the child: the stop signals as a terminal's process has them, whatever this test run inherited
    (``nohup pytest`` ignores SIGHUP, a shell's background job SIGINT; an ignored signal stays ignored)."""
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_DFL)


def _berth(folder: Path, argv: list[str], *, close: tuple[int, ...] = (), python: list[str] | None = None,
           buffered: bool = False, **streams: object) -> subprocess.CompletedProcess:
    """``berth argv`` (or ``python ...``) as a process in ``folder``, ``close`` descriptors closed; stdout and
    stderr piped unless ``streams`` says otherwise. ``buffered``: stdout without PYTHONUNBUFFERED, as a user has it."""
    env = {**os.environ, "PYTHONUNBUFFERED": "" if buffered else "1"}
    streams = {"stdin": subprocess.DEVNULL, "stdout": subprocess.PIPE, "stderr": subprocess.PIPE, **streams}
    return subprocess.run([sys.executable, *(python or ["-m", "rlfd.cli", *argv])], cwd=folder, env=env, timeout=300,
                          preexec_fn=_closing(*close) if close else _signals_at_their_defaults,
                          **streams)  # type: ignore[arg-type]


def _finished(run: Path) -> bool:
    return (run / "final_test.json").is_file() and len((run / "metrics.csv").read_text().splitlines()) == 3


# ---- a closed stderr (2>&-) is os.devnull: progress bars and stderr lines write into nothing ----------------

@pytest.mark.parametrize("close", [(2,), (0, 1, 2)], ids=["stderr", "all"])
def test_a_training_with_its_progress_bar_and_stderr_closed_finishes(close: tuple[int, ...], tmp_path: Path) -> None:
    """tqdm's bar on a None sys.stderr was an AttributeError: exit 1 and a half run."""
    done = _berth(tmp_path, TRAIN, close=close, **({"stdout": subprocess.DEVNULL} if 1 in close else {}))
    assert done.returncode == 0 and _finished(tmp_path / "r")
    if 1 not in close:
        assert done.stdout == b"r\n"


def test_a_sweep_with_stderr_closed_trains_its_runs(tmp_path: Path) -> None:
    """os.open's devnull on fd 2 is not inheritable: a sweep's worker started without stderr and died (exit 1)."""
    (tmp_path / "s.toml").write_text('algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
                                     'run_dir = "{algo}-case{case}-seed{seed}"\n[settings]\nwarmup_steps = 50\nbatch_size = 16\n')
    done = _berth(tmp_path, ["sweep", "s.toml", "--out", "o", "--workers", "1"], close=(2,))
    assert done.returncode == 0 and _finished(tmp_path / "o" / "td3-case1-seed0")


def test_a_closed_stderr_sends_no_stderr_line_to_stdout(tmp_path: Path) -> None:
    """print(file=sys.stderr) with sys.stderr None writes on stdout: the outcome line was mixed into the result,
    and a refusal's error line was a refused command's stdout."""
    done = _berth(tmp_path, SIMULATE, close=(2,))
    assert (done.returncode, done.stdout) == (0, b"o.csv\n")
    refused = _berth(tmp_path, REFUSED, close=(2,))
    assert (refused.returncode, refused.stdout) == (2, b"")


def test_a_closed_stderr_is_devnull_so_no_file_takes_its_number(tmp_path: Path) -> None:
    """fd 2 free, the first file a command opened became fd 2, where a compiler's or a library's warnings land."""
    probe = ("import os, sys; from rlfd.cli import main; status = main(sys.argv[1:]); "
             "open('fd2', 'w').write(os.readlink('/proc/self/fd/2')); sys.exit(status)")
    done = _berth(tmp_path, [], close=(0, 2), python=["-c", probe, *SIMULATE])
    assert done.returncode == 0 and (tmp_path / "fd2").read_text() == os.devnull


# ---- a stderr that cannot be written never changes the outcome ---------------------------------------------

def _dead_pipe() -> int:
    read, written = os.pipe()
    os.close(read)  # the reader left before the first byte
    return written


@pytest.mark.parametrize("how", ["full", "deadpipe"])
def test_a_refusal_is_exit_2_whatever_stderr_is(how: str, tmp_path: Path) -> None:
    """The error line's failing print raised out of main's handler: exit 1."""
    stderr = open("/dev/full", "wb") if how == "full" else _dead_pipe()
    try:
        done = _berth(tmp_path, REFUSED, stderr=stderr)
    finally:
        stderr.close() if how == "full" else os.close(stderr)  # type: ignore[union-attr,arg-type]
    assert (done.returncode, done.stdout) == (2, b"")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_training_with_stderr_on_dev_full_finishes(tmp_path: Path) -> None:
    """The progress bar's write error was taken for the run directory's ("r: cannot write"), or a traceback."""
    with open("/dev/full", "wb") as full:
        done = _berth(tmp_path, TRAIN, stderr=full)
    assert (done.returncode, done.stdout) == (0, b"r\n") and _finished(tmp_path / "r")


# ---- a stdout that cannot take the result: exit 1, one line saying so, the outputs kept ------------------------

@pytest.mark.parametrize("buffered", [False, True], ids=["unbuffered", "buffered"])
def test_a_result_that_cannot_be_printed_is_exit_1_and_the_outputs_are_kept(buffered: bool, tmp_path: Path) -> None:
    """stdout on /dev/full was "error: a scratch file: No space left on device", exit 2, beside complete outputs
    (PYTHONUNBUFFERED), or Python's "Exception ignored" at the exit flush and exit 120 (buffered)."""
    (tmp_path / "ref").mkdir()
    assert _berth(tmp_path / "ref", SIMULATE).returncode == 0
    with open("/dev/full", "wb") as full:
        done = _berth(tmp_path, SIMULATE, stdout=full, buffered=buffered)
    lines = done.stderr.decode().splitlines()
    assert done.returncode == 1, done.stderr
    assert lines[-1] == "berth simulate: error: cannot write to stdout: No space left on device", lines
    assert len(lines) == 2 and "Traceback" not in done.stderr.decode()  # the outcome line, then that one
    for name in ("o.csv", "o.json"):
        assert (tmp_path / name).read_bytes() == (tmp_path / "ref" / name).read_bytes()


def test_a_training_whose_run_directory_cannot_be_printed_is_exit_1_and_finished(tmp_path: Path) -> None:
    with open("/dev/full", "wb") as full:
        done = _berth(tmp_path, [*TRAIN, "--quiet"], stdout=full)
    assert done.returncode == 1 and _finished(tmp_path / "r")
    assert done.stderr.decode().splitlines()[-1] == "berth train: error: cannot write to stdout: No space left on device"


def test_a_reader_that_left_is_still_141(tmp_path: Path) -> None:
    written = _dead_pipe()
    try:
        done = _berth(tmp_path, SIMULATE, stdout=written, buffered=True)
    finally:
        os.close(written)
    assert (done.returncode, done.stderr.decode().count("\n")) == (141, 1), done.stderr  # the outcome line alone


@pytest.mark.parametrize("how", ["full", "deadpipe"])
def test_help_into_a_failing_stdout_ends_without_the_interpreters_complaint(how: str, tmp_path: Path) -> None:
    """argparse's help left in stdout's buffer failed at the interpreter's exit: "Exception ignored", status 120."""
    stdout = open("/dev/full", "wb") if how == "full" else _dead_pipe()
    try:
        done = _berth(tmp_path, ["simulate", "--help"], stdout=stdout, buffered=True)
    finally:
        stdout.close() if how == "full" else os.close(stdout)  # type: ignore[union-attr,arg-type]
    assert (done.returncode, done.stderr) == (0, b"")


# ---- SIGHUP (a closed terminal) ends a command like Ctrl-C; signals after main are the process's own ----------

def _long_simulation(folder: Path, **popen: object) -> subprocess.Popen:
    (folder / "tmp").mkdir()
    (folder / "act.csv").write_text("tau_u,tau_r\n" + "0,0\n" * 100_000)
    argv = ["simulate", "--case", "1", "--steps", "100000", "--actions", "act.csv", "--out", "o.csv"]
    return subprocess.Popen([sys.executable, "-m", "rlfd.cli", *argv], cwd=folder, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env={**os.environ, "TMPDIR": str(folder / "tmp")},
                            start_new_session=True, **{"preexec_fn": _signals_at_their_defaults, **popen})  # type: ignore[call-overload]


def _wait_for_scratch(folder: Path) -> None:
    """Until the simulation has unpacked its FMU into $TMPDIR (it runs then), at most 120 s."""
    deadline = time.time() + 120
    while time.time() < deadline and not any((folder / "tmp").glob("usv-berthing-fmu-*/binaries")):
        time.sleep(0.05)
    time.sleep(0.5)


def test_sighup_removes_the_scratch_folders_as_ctrl_c_does(tmp_path: Path) -> None:
    """SIGHUP killed the process where it stood: its FMU's scratch folder was left in $TMPDIR."""
    p = _long_simulation(tmp_path)
    _wait_for_scratch(tmp_path)
    assert p.poll() is None, "the simulation ended before the signal"
    os.killpg(p.pid, signal.SIGHUP)  # as a closed terminal does
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130 and err.decode().splitlines() == ["berth simulate: interrupted"], err
    assert sorted((tmp_path / "tmp").iterdir()) == [] and not (tmp_path / "o.csv").exists()


def test_an_ignored_sighup_stays_ignored(tmp_path: Path) -> None:
    """``nohup berth ...``: a closed terminal does not stop the command."""
    p = _long_simulation(tmp_path, preexec_fn=lambda: (_signals_at_their_defaults(), signal.signal(signal.SIGHUP, signal.SIG_IGN)))
    _wait_for_scratch(tmp_path)
    os.killpg(p.pid, signal.SIGHUP)
    time.sleep(1)
    assert p.poll() is None, p.communicate()
    p.terminate()  # SIGTERM still stops it, as Ctrl-C
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and err.decode().splitlines() == ["berth simulate: interrupted"], err


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_a_signal_after_main_returned_ends_the_process_by_that_signal(signum: int, tmp_path: Path) -> None:
    """The handler that raises KeyboardInterrupt stayed installed after main: a SIGTERM in the interpreter's
    shutdown was "Exception ignored ... KeyboardInterrupt" or a death by SIGINT."""
    probe = ("import os, signal, sys, time; from rlfd.cli import main; main(sys.argv[2:]); "
             "os.kill(os.getpid(), int(sys.argv[1])); time.sleep(5)")
    done = _berth(tmp_path, [], python=["-c", probe, str(int(signum)), *SIMULATE])
    assert done.returncode == -signum and b"KeyboardInterrupt" not in done.stderr, done.stderr


def test_a_handled_stop_is_its_exit_status_under_python_m(tmp_path: Path) -> None:
    """A KeyboardInterrupt (a stop signal's) that left code run by exec, as a dataclass made during an import,
    was marked unhandled by CPython although main caught it: ``python -m rlfd.cli`` died by SIGINT, not 130."""
    (tmp_path / "stopped.py").write_text(
        "import sys\nimport rlfd.commands.simulate_cmd as simulate\n"
        "def run(args):\n    exec('raise KeyboardInterrupt')\n"
        "simulate.run = run\nfrom rlfd.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    done = _berth(tmp_path, [], python=["-m", "stopped", *SIMULATE])
    assert (done.returncode, done.stderr) == (130, b"berth simulate: interrupted\n")


def test_main_in_process_gives_back_the_streams_and_handlers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from rlfd.cli import main

    monkeypatch.chdir(tmp_path)
    before = sys.stdin, sys.stdout, sys.stderr, signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGHUP)
    assert main(SIMULATE) == 0
    assert (sys.stdin, sys.stdout, sys.stderr, signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGHUP)) == before
