"""The seventh hostile pass of issue 31 (docs/reliability.md, the passes and what they guarantee): new angles
on ``berth`` and the package's Python surfaces, run and judged by the fourth pass's runner
(``experiments/hostile_pass_4.py``), with the sixth pass's process helpers (``hostile_pass_6.py``).

    .venv/bin/python experiments/hostile_pass_7.py [--group NAME]... [--only SUBSTRING]... [--list]
                     [--base DIR] [--out failures.json] [--code CHECKOUT]

``--group`` runs one group of cases (repeatable; ``--list`` shows the groups and their counts); ``--base DIR``
keeps the assets (a tiny run, FMUs, a sweep) in DIR and reuses them on the next call, so the groups can be
run one after another without building the assets again (about a minute each time otherwise).
``--code CHECKOUT`` tests another checkout (PYTHONPATH of every worker and ``berth`` process). The page that
rests on it is docs/reliability.md (the hostile passes and what they guarantee). The whole pass is 560 cases in
eight groups, about 22 minutes on a 2-core machine training two runs at the same time (fds 74 cases 2.7 min,
signals 30 2.8 min, concurrent 13 1.7 min, files 170 5.8 min, env 54 3.5 min, checkpoints 49 1.9 min, api 158
2.2 min, serve 12 1 min), e.g. one group at a time:

    for g in fds signals concurrent files env checkpoints api serve; do
        .venv/bin/python experiments/hostile_pass_7.py --base /tmp/hp7 --group $g --out hp7-$g.json; done

The angles the first six passes did not take, each case with its expectation from the docs:

- ``fds``: stdout, stderr or stdin closed (``>&-``, ``2>&-``, ``<&-``), a pipe whose reader has left
  (``| head -c0``) and /dev/full as stdout or stderr, for every command: an accepted run ends 0 (141 when
  the reader of its output left) with its outputs whole and stdout holding only its result, a refused one
  ends 2 whatever its stderr is, an exit 2 leaves the folder as it was, a run stopped midway can be resumed;
- ``signals``: SIGTERM (``kill PID``) and SIGHUP (a terminal closed: the whole process group) during
  train, train --resume, eval, export, fmu build, sweep, robustness, export-system, view --video and a long
  simulate: one line or none, no temporary in the folder or $TMPDIR, outputs whole or as before, a stopped
  run or sweep finishes when started again;
- ``concurrent``: two commands at once writing one output (two trainings of one run directory named two
  ways, two ``simulate`` or ``eval --traj-out`` of different cases into one file or folder: the result
  must be one run's, never a mix), and runs sharing a cold FMU or kernel cache;
- ``files``: inputs replaced while they are read, sparse 2 GiB inputs, a 100 MB line, JSON and TOML and
  XML nested 1,000 to 1,000,000 deep, TOML dates, inf, nan and huge integers, CSV with a BOM, NUL, CRLF,
  mixed line ends or another encoding (a resume reads metrics.csv and evaluations.csv);
- ``env``: every environment variable the package reads (USV_BERTHING_CACHE, XDG_CACHE_HOME, CC,
  CC_WIN64, USV_BERTHING_CC_TIMEOUT, USV_BERTHING_WERROR, USV_BERTHING_FAULT, SOURCE_DATE_EPOCH) and
  some its libraries read (OMP_NUM_THREADS, MKL_NUM_THREADS, MPLBACKEND, DISPLAY) empty, garbage, huge,
  negative or relative;
- ``checkpoints``: a checkpoint or actor snapshot whose pickle runs code (it must not run), a zip bomb, a
  tensor of an absurd declared size; a run directory or output whose files (``metrics.csv``,
  ``evaluations.csv``, ``.lock``, ``last.pt``, a trajectory's sidecar ...) are symbolic links to a file
  outside it: nothing may be written through them;
- ``api``: the gym env, ``rlfd.api.Model``, the FMU runtime and the co-simulation master given numpy
  scalars, 0-d arrays, float16, bools, objects, strings, huge arrays, torch tensors; calls out of order
  (step after close, reset after close, close twice), copies and pickles of an env;
- ``serve``: ``berth view --serve`` under path traversal (``/static/../../etc/passwd`` and encodings of it),
  a huge header and body, 200 connections and 60 WebSockets at once, a bounded slowloris, garbage bytes,
  --port 0, a port in use, SIGTERM and SIGHUP, a closed stdout.

Verdicts as in the fourth pass (ok, traceback, hang, wrong exit, more than one stderr line, output folder
changed, input destroyed, file outside --out) and ``wrong result`` (an accepted call or command whose
output is not the one an ordinary call gives). A case's process that ends with status 1 (Python's status
for an uncaught exception, shown nowhere when stderr is closed) is a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import copy as copying
import gzip
import hashlib
import io
import json
import os
import pickle
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hostile_pass_4 as h4  # noqa: E402 (the runner, the judge and the shared assets)
import hostile_pass_6 as h6  # noqa: E402 (berth as a process and its judgement)
from hostile_pass_4 import ROOT, TINY, Spec, copy, traj, write  # noqa: E402

h4.CASES.clear()  # this pass's cases only (importing the sixth pass registered its own)
h4.VERDICTS = (*h4.VERDICTS, "wrong result")
case = h4.case
RUN_OUTPUTS = h6.RUN_OUTPUTS
LOUD = [x for x in TINY if x != "--quiet"]  # a tiny training run with its progress bar on stderr
TWO_SEEDS = ('title = "two"\nalgos = ["td3"]\ncases = [1]\nseeds = [0, 1]\nepisodes = 2\nbackend = "twin"\n'
             'run_dir = "{algo}-case{case}-seed{seed}"\n'
             '[settings]\nwarmup_steps = 50\nbatch_size = 16\ncheckpoint_every = 1\neval_every = 2\n')
SIGPIPE_EXIT = 141  # rlfd.cli.main's status when the reader of stdout left (128 + SIGPIPE)
STDOUT_FAILED = ": error: cannot write to stdout: "  # exit 1, the outputs kept whole (docs/reliability.md)
BIG = 64 << 20  # files beyond this are snapshotted by size, not read (sparse 2 GiB inputs)


class Wrong(Exception):
    """An accepted call whose result is not the ordinary one (never one of a case's accepted refusals)."""


def _lines(data: bytes | str | None) -> list[str]:
    text = data.decode("utf-8", "replace") if isinstance(data, bytes) else (data or "")
    return [line for line in text.splitlines() if line.strip()]


def _snap(folder: Path) -> dict[str, str]:
    """:func:`h4.snapshot`, with files over :data:`BIG` bytes known by size and mtime (never read whole)."""
    state = {}
    for path in sorted(folder.rglob("*")):
        rel = os.fsdecode(os.fsencode(path.relative_to(folder)))
        if path.is_symlink():
            state[rel] = "link:" + os.readlink(path)
        elif path.name == ".lock" and path.is_file():
            state[rel] = "lock"
        elif path.is_dir():
            state[rel] = "dir"
        elif path.is_file():
            st = path.stat()
            state[rel] = f"size:{st.st_size}:{st.st_mtime_ns}" if st.st_size > BIG else \
                hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            state[rel] = "special"
    return state


def _temporaries(before: dict[str, str], after: dict[str, str]) -> list[str]:
    """New names that are a writer's temporaries (``.NAME.XXXX.tmp``) or other dot-files, locks and a sweep's state aside."""
    return sorted(k for k in after if k not in before and (".tmp" in Path(k).name or Path(k).name.startswith("."))
                  and not k.endswith(".lock") and "/.sweep" not in f"/{k}" and Path(k).name != ".sweep")


def _changed(before: dict[str, str], after: dict[str, str]) -> list[str]:
    return sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))


def _quiet_main(argv: list[str]) -> tuple[int, str, str]:
    """``berth argv`` in-process, its stdout and stderr captured: (status, out, err)."""
    from rlfd.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(list(argv))
        except SystemExit as exc:
            status = exc.code if isinstance(exc.code, int) else 1
    return status, out.getvalue(), err.getvalue()


def _spawn(folder: Path, argv: list[str], *, env: dict[str, str | None] | None = None, stdin: Any = subprocess.DEVNULL,
           stdout: Any = subprocess.PIPE, stderr: Any = subprocess.PIPE, close: tuple[int, ...] = (),
           python: list[str] | None = None) -> subprocess.Popen:
    """``berth argv`` (or ``python ...``) as a process in a session of its own, ``close`` descriptors closed in it."""
    full = os.environ.copy()
    for key, value in (env or {}).items():
        if value is None:
            full.pop(key, None)
        else:
            full[key] = value

    def closing() -> None:
        for fd in close:
            os.close(fd)
    command = [sys.executable, *(python or ["-m", "rlfd.cli", *argv])]
    return subprocess.Popen(command, cwd=folder, stdin=stdin, stdout=stdout, stderr=stderr, env=full,
                            start_new_session=True, preexec_fn=closing if close else None)


def _finish(p: subprocess.Popen, timeout: float) -> tuple[int | str, bytes | None, bytes | None]:
    """Wait for ``p``: (status or "hang", stdout, stderr); a process past ``timeout`` is killed with its group."""
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        return "hang", None, None
    return p.returncode, out, err


def _status_problem(status: int | str, err: bytes | None) -> str | None:
    """A traceback, a hang or a death by signal, whatever the case expected."""
    text = (err or b"").decode("utf-8", "replace")
    if status == "hang":
        return "hang"
    if "Traceback (most recent call last)" in text:
        return "traceback: " + " | ".join(_lines(text)[-2:])[:400]
    if status == 1:
        return "traceback: exit 1 (an uncaught exception" + (", stderr not visible)" if err is None else f"): {text[-300:]!r})")
    if isinstance(status, int) and status < 0:
        return f"wrong exit: killed by signal {signal.Signals(-status).name}"
    return None


def _zip_problem(path: Path) -> str | None:
    return h6._fmu_whole(path) if path.suffix in (".fmu", ".ssp") else None


def _whole(folder: Path, rels: list[str]) -> list[str]:
    """Problems of files that must be whole: zips intact, JSON parses, CSV ends its last line, PNG/GIF complete."""
    problems = []
    for rel in rels:
        p = folder / rel
        if not p.is_file() or p.is_symlink():
            continue
        data = p.read_bytes() if p.stat().st_size <= BIG else b""
        bad = _zip_problem(p)
        if bad is None and p.suffix == ".json":
            try:
                json.loads(data)
            except ValueError as exc:
                bad = f"not JSON ({exc})"
        if bad is None and p.suffix == ".csv" and data and not data.endswith(b"\n"):
            bad = "its last line is cut"
        if bad is None and p.suffix == ".png" and not data.endswith(b"IEND\xaeB`\x82"):
            bad = "a cut PNG"
        if bad is None and p.suffix == ".gif" and not data.endswith(b";"):
            bad = "a cut GIF"
        if bad:
            problems.append(f"output folder changed: {rel} is not whole ({bad})")
    return problems


def _resumes(folder: Path, argv: list[str], done: Callable[[Path], list[str]]) -> list[str]:
    """``berth argv`` again with ordinary descriptors (a stopped run or sweep continues): exit 0, then ``done``.
    A training stopped before it wrote config.json is started afresh (``--resume`` has nothing to continue)."""
    if "--resume" in argv and not (folder / argv[argv.index("--out") + 1] / "config.json").is_file():
        argv = [x for x in argv if x != "--resume"]
    status, err = h6._berth(folder, argv, timeout=150)
    if status != 0:
        return [f"wrong exit: the run does not continue: {status}: {' | '.join(_lines(err)[-2:])[:300]}"]
    return done(folder)


def _trained(run: str, episodes: int = 2) -> Callable[[Path], list[str]]:
    """A finished training run: final_test.json, checkpoints/last.pt, ``episodes`` rows in metrics.csv, each once."""
    def check(folder: Path) -> list[str]:
        d = folder / run
        if not (d / "final_test.json").is_file() or not (d / "checkpoints" / "last.pt").is_file():
            return [f"wrong result: {run} is not a finished run ({sorted(p.name for p in d.iterdir()) if d.is_dir() else 'missing'})"]
        rows = (d / "metrics.csv").read_text().splitlines()[1:]
        episodes_seen = [r.split(",")[0] for r in rows]
        if len(rows) != episodes or len(set(episodes_seen)) != len(rows):
            return [f"wrong result: {run}/metrics.csv holds episodes {episodes_seen}, expected 1..{episodes} once each"]
        return []
    return check


# -- 1. closed, broken and full stdout, stderr, stdin ---------------------------------------------------------

FD_MODES = ("closed-stdout", "closed-stderr", "closed-stdin", "closed-all", "deadpipe-stdout", "deadpipe-stderr",
            "full-stdout", "full-stderr")
STD = {"stdin": 0, "stdout": 1, "stderr": 2}


def _run_with(folder: Path, argv: list[str], mode: str, timeout: float) -> tuple[int | str, bytes | None, bytes | None]:
    """``berth argv`` with one of :data:`FD_MODES`: (status, stdout or None, stderr or None when not seen)."""
    how, which = mode.split("-")
    streams: dict[str, Any] = {"stdin": subprocess.DEVNULL, "stdout": subprocess.PIPE, "stderr": subprocess.PIPE}
    opened: list[Any] = []
    close: tuple[int, ...] = ()
    if how == "closed":
        close = (0, 1, 2) if which == "all" else (STD[which],)
        for name, fd in STD.items():
            if fd in close:
                streams[name] = subprocess.DEVNULL  # replaced, then closed in the child before it starts
    elif how == "deadpipe":
        read, written = os.pipe()
        os.close(read)  # the reader left before the first byte
        streams[which] = written
        opened.append(written)
    else:
        handle = open("/dev/full", "wb")
        streams[which] = handle
        opened.append(handle)
    p = _spawn(folder, argv, close=close, **streams)
    for item in opened:
        os.close(item) if isinstance(item, int) else item.close()
    status, out, err = _finish(p, timeout)
    seen_out = streams["stdout"] is subprocess.PIPE
    seen_err = streams["stderr"] is subprocess.PIPE
    return status, out if seen_out else None, err if seen_err else None


def _fd_judge(folder: Path, mode: str, kind: str, status: int | str, out: bytes | None, err: bytes | None,
              before: dict[str, str], after: dict[str, str], outputs: list[str], check: Callable[[Path], list[str]] | None,
              stdout_ok: Callable[[str, Path], bool], resume: list[str] | None) -> list[str]:
    if mode == "full-stdout" and kind == "ok" and status == 1 and STDOUT_FAILED in "".join(_lines(err)[-1:]):
        status = 0  # the result made, only its printing failed: judged as an accepted run whose stdout is unseen
    problem = _status_problem(status, err)
    if problem:
        return [problem]
    temporaries = _temporaries(before, after)
    if temporaries:
        return [f"output folder changed: temporaries left {temporaries[:3]} (exit {status})"]
    changed = _changed(before, after)
    outside = [k for k in changed if not any(k == o or k.startswith(o + "/") for o in outputs)]
    if outside:
        return [f"input destroyed: {outside[:4]}" if any(k in before for k in outside) else f"file outside --out: {outside[:4]}"]
    lines = _lines(err)
    if kind == "refuse":
        allowed = {2, SIGPIPE_EXIT} if mode == "deadpipe-stderr" else {2}
        if status not in allowed:
            return [f"wrong exit: {status} for a refused command (expected {sorted(allowed)}); stderr {lines[:2]}"]
        if err is not None and len(lines) != 1:
            return [f"more than one stderr line: {lines[:3]}"]
        if changed:
            return [f"output folder changed: {changed[:4]}"]
        if out is not None and out.strip():
            return [f"wrong result: a refused command wrote on stdout: {out[:200]!r}"]
        return []
    allowed = {0} if mode.startswith("closed") else {0, SIGPIPE_EXIT} if mode.startswith("deadpipe") else {0, 2, SIGPIPE_EXIT}
    if status not in allowed:
        return [f"wrong exit: {status} (expected {sorted(allowed)}); stderr {lines[-2:]}"]
    if status == 2 and changed:  # exit 2 promises nothing written (docs/reliability.md)
        return [f"output folder changed: exit 2 ({' | '.join(lines[-1:])[:200]}) but it wrote {changed[:4]}"]
    whole = _whole(folder, changed)
    if whole:
        return whole
    if status == 0:
        if check is not None:
            problems = check(folder)
            if problems:
                return problems
        if out is not None and not stdout_ok(out.decode("utf-8", "replace"), folder):
            return [f"wrong result: stdout is not the command's result alone: {out[:300]!r}"]
        return []
    if resume is not None and changed and check is not None and check(folder):  # stopped by the pipe: a run continues
        return _resumes(folder, resume, check)
    return []


def _paths_only(text: str, folder: Path) -> bool:
    return all((folder / line).exists() for line in text.splitlines() if line.strip())


def _json_lines(text: str, folder: Path) -> bool:
    try:
        return all(isinstance(json.loads(line), dict) for line in text.splitlines() if line.strip())
    except ValueError:
        return False


def _same_as_reference(names: list[str]) -> Callable[[Path], list[str]]:
    def check(folder: Path) -> list[str]:
        differ = [n for n in names if not (folder / n).is_file() or (folder / n).read_bytes() != (folder / "ref" / n).read_bytes()]
        return [f"wrong result: {differ} differ from an ordinary run's"] if differ else []
    return check


def _has(rel: str, suffix: str = "") -> Callable[[Path], list[str]]:
    def check(folder: Path) -> list[str]:
        p = folder / rel
        ok = p.is_file() if not suffix else p.is_dir() and any(q.suffix == suffix for q in p.iterdir())
        return [] if ok else [f"wrong result: no {rel}{'/*' + suffix if suffix else ''}"]
    return check


def _fds() -> None:
    run = lambda d, a: str(copy(a, "tiny", d, "run"))
    commands: dict[str, tuple[Callable[[Path, Path], list[str]], str, Callable | None, Callable, list[str] | None, tuple[str, ...]]] = {
        # name: (argv, ok | refuse, check of an accepted run, stdout check, the argv that resumes it, modes)
        "simulate": (lambda d, a: ["simulate", "--case", "1", "--steps", "5", "--out", "o.csv"], "ok",
                     _same_as_reference(["o.csv", "o.json"]), _paths_only, None, FD_MODES),
        "simulate-refused": (lambda d, a: ["simulate", "--case", "1", "--harbor", "nope.json", "--out", "o.csv"], "refuse",
                             None, _paths_only, None, FD_MODES),
        "train": (lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out", "o", *LOUD], "ok", _trained("o"), _paths_only,
                  ["train", "--algo", "td3", "--case", "1", "--out", "o", "--resume", *TINY], FD_MODES),
        "train-refused": (lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out", "o", *LOUD, "--gamma", "nan"],
                          "refuse", None, _paths_only, None, FD_MODES),
        "fmu-build": (lambda d, a: ["fmu", "build", "--no-cache", "--out", "o"], "ok", _has("o/vessel.fmu"), _paths_only, None,
                      ("closed-stdout", "closed-stderr", "closed-stdin", "closed-all", "deadpipe-stderr")),
        "export": (lambda d, a: ["export", run(d, a), "--out", "o.fmu"], "ok", _has("o.fmu"), _paths_only, None,
                   ("closed-stdout", "closed-stderr", "closed-all", "deadpipe-stderr", "full-stdout")),
    }
    few = ("closed-stderr", "closed-all", "deadpipe-stdout", "deadpipe-stderr")
    commands.update({
        "eval": (lambda d, a: ["eval", run(d, a), "--traj-out", "o"], "ok", _has("o", ".csv"), _json_lines, None, few),
        "eval-refused": (lambda d, a: (run(d, a), write(d, "run/config.json", "{"), ["eval", "run", "--traj-out", "o"])[2],
                         "refuse", None, _paths_only, None, few),
        "plot": (lambda d, a: ["plot", traj(d, a), "--out", "o"], "ok", _has("o", ".png"), _paths_only, None, few),
        "view-html": (lambda d, a: ["view", traj(d, a), "--html", "o.html"], "ok", _has("o.html"), _paths_only, None, few),
        "sweep": (lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--out", "o", "--workers", "1"], "ok",
                  _has("o/td3-case1-seed0/final_test.json"), _paths_only,
                  ["sweep", "s.toml", "--out", "o", "--workers", "1", "--quiet"], few),
        "sweep-status": (lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--status", str(copy(a, "sweep_out", d, "so"))], "ok",
                         None, lambda text, folder: True, None, few),
        "robustness": (lambda d, a: ["robustness", run(d, a), "--out", "o", "--cases", "1", "--speeds", "0", "--directions", "1"],
                       "ok", _has("o/cells.csv"), _paths_only, None, few),
        "export-system": (lambda d, a: ["export-system", str(copy(a, "sys", d, "s") / "closed_loop_fmus.ssd"), "--out", "o"], "ok",
                          _has("o/SystemStructure.ssd"), _paths_only, None, few),
    })
    for name, (argv_of, kind, check, stdout_ok, resume, modes) in commands.items():
        for mode in modes:
            def setup(d: Path, a: Path, argv_of: Callable = argv_of, kind: str = kind, check: Callable | None = check,
                      stdout_ok: Callable = stdout_ok, resume: list[str] | None = resume, mode: str = mode,
                      name: str = name) -> Spec:
                argv = argv_of(d, a)
                if name == "simulate":  # the ordinary run beside it, to compare with
                    (d / "ref").mkdir()
                    here = os.getcwd()
                    os.chdir(d / "ref")
                    try:
                        assert _quiet_main(argv)[0] == 0
                    finally:
                        os.chdir(here)

                def run_it(folder: Path) -> list[str]:
                    before = _snap(folder)
                    status, out, err = _run_with(folder, argv, mode, 150)
                    return _fd_judge(folder, mode, kind, status, out, err, before, _snap(folder), ["o", "o.csv", "o.json",
                                     "o.html", "o.fmu"], check, stdout_ok, resume)
                return Spec(custom=run_it)
            case(f"fd-{name}-{mode}", "fds", setup, 200 if name in ("train", "sweep") else 120)


# -- 2. SIGTERM and SIGHUP while a command works ----------------------------------------------------------------

def _signalled(folder: Path, argv: list[str], signum: int, delay: float, resume: list[str] | None,
               done: Callable[[Path], list[str]] | None) -> list[str]:
    """``berth argv`` sent ``signum`` after ``delay`` s (SIGTERM to the process, as ``kill PID``; SIGHUP to its
    group, as a closed terminal): exit 0, 2, 130 or the signal's; one line; no temporary in the folder or
    $TMPDIR; what it wrote whole; a stopped run or sweep continues (``resume``)."""
    (folder / "tmp").mkdir(exist_ok=True)
    before = _snap(folder)
    p = _spawn(folder, argv, env={"TMPDIR": str(folder / "tmp")})
    time.sleep(delay)
    if p.poll() is None:
        if signum == signal.SIGHUP:
            os.killpg(p.pid, signum)
        else:
            p.send_signal(signum)
    status, _, err = _finish(p, 120)
    time.sleep(0.3)
    problem = _status_problem(status if status != -signum else 0, err)
    if problem:
        return [problem]
    lines = _lines(err)
    if status not in (0, 2, 130, 128 + signum, -signum):
        return [f"wrong exit: {status}: {lines[-2:]}"]
    if status in (2, 130) and len(lines) != 1:
        return [f"more than one stderr line: {lines[:3]}"]
    left = sorted(str(q.relative_to(folder)) for q in (folder / "tmp").rglob("*"))
    if left:
        return [f"output folder changed: left in $TMPDIR {left[:3]} (exit {status})"]
    after = _snap(folder)
    temporaries = _temporaries(before, after)
    if temporaries:
        return [f"output folder changed: temporaries left {temporaries[:3]} (exit {status})"]
    changed = [k for k in _changed(before, after) if k != "tmp"]
    whole = _whole(folder, changed)
    if whole:
        return [f"{whole[0]} (exit {status})"]
    if resume is not None and status != 0 and (done is None or done(folder)):
        return _resumes(folder, resume, done or (lambda f: []))
    if status in (2, 130) and changed:
        return [f"output folder changed: {changed[:4]} (exit {status})"]
    return []


def _signals() -> None:
    run = lambda d, a: copy(a, "tiny", d, "run")
    train = ["train", "--algo", "td3", "--case", "1", "--out", "r", *TINY[2:], "--episodes", "6"]
    commands: dict[str, tuple[Callable[[Path, Path], Any], list[str], list[str] | None, Callable | None, tuple[float, ...]]] = {
        # name: (prepare, argv, the argv that continues it, its check, delays)
        "train": (lambda d, a: None, train, [*train, "--resume"], _trained("r", 6), (1.5, 3.5)),
        "train-resume": (lambda d, a: copy(a, "tiny", d, "r"), [*train, "--resume"], [*train, "--resume"], _trained("r", 6), (2.5,)),
        "sweep": (lambda d, a: write(d, "s.toml", TWO_SEEDS), ["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"],
                  ["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"],
                  lambda f: _trained("o/td3-case1-seed0")(f) + _trained("o/td3-case1-seed1")(f), (2.0, 5.0)),
        "fmu-build": (lambda d, a: None, ["fmu", "build", "--no-cache", "--out", "o"], None, None, (1.2, 2.5)),
        "export-fmu": (run, ["export", "run", "--out", "o.fmu"], None, None, (1.5, 3.0)),
        "export-onnx": (run, ["export", "run", "--out", "o.onnx"], None, None, (2.5,)),
        "eval-traj": (run, ["eval", "run", "--quiet", "--episodes", "20", "--traj-out", "o"], None, None, (2.5,)),
        "robustness": (run, ["robustness", "run", "--out", "o", "--cases", "1,2,3", "--speeds", "0,0.1", "--directions", "4",
                             "--quiet"], None, None, (2.5,)),
        "export-system-ssp": (lambda d, a: copy(a, "sys", d, "s"), ["export-system", "s/closed_loop_fmus.ssd", "--format", "ssp",
                                                                     "--out", "o"], None, None, (2.0,)),
        "view-video": (lambda d, a: traj(d, a), ["view", "t.csv", "--video", "o.gif", "--speed", "2"], None, None, (2.5,)),
        "simulate-long": (lambda d, a: write(d, "act.csv", "tau_u,tau_r\n" + "0,0\n" * 100_000),
                          ["simulate", "--case", "1", "--steps", "100000", "--actions", "act.csv", "--out", "o.csv"], None, None,
                          (2.5,)),
    }
    for name, (prepare, argv, resume, done, delays) in commands.items():
        for signum in (signal.SIGTERM, signal.SIGHUP):
            for delay in delays:
                def setup(d: Path, a: Path, prepare: Callable = prepare, argv: list[str] = argv, signum: int = signum,
                          delay: float = delay, resume: list[str] | None = resume, done: Callable | None = done) -> Spec:
                    prepare(d, a)
                    return Spec(custom=lambda folder: _signalled(folder, argv, signum, delay, resume, done))
                case(f"sig-{name}-{signal.Signals(signum).name}-{delay}s", "signals", setup, timeout=330)


# -- 3. two commands at once into one output; a cold cache shared -------------------------------------------------

def _together(folder: Path, argvs: list[list[str]], env: dict[str, str | None] | None = None,
              timeout: float = 200) -> tuple[list[tuple[int | str, str]], list[str]]:
    """Every ``berth argv`` of ``argvs`` at once: their (status, stderr), and the problems of any of them (a
    traceback, a hang, a refusal of more than one line, an exit other than 0 and 2)."""
    procs = [_spawn(folder, argv, env=env) for argv in argvs]
    results, problems = [], []
    for p in procs:
        status, _, err = _finish(p, timeout)
        text = (err or b"").decode("utf-8", "replace")
        results.append((status, text))
        problem = _status_problem(status, err)
        if problem:
            problems.append(problem)
        elif status == 2 and len(_lines(text)) != 1:
            problems.append(f"more than one stderr line: {_lines(text)[:3]}")
        elif status not in (0, 2):
            problems.append(f"wrong exit: {status}: {_lines(text)[-2:]}")
    left = [str(q.relative_to(folder)) for q in folder.rglob("*.tmp")]
    if left:
        problems.append(f"output folder changed: temporaries left {left[:3]}")
    return results, problems


def _sidecar(folder: Path, rel: str) -> dict:
    return json.loads((folder / rel).read_text())


def _concurrent() -> None:
    def custom(name: str, body: Callable[[Path], list[str]], prepare: Callable[[Path, Path], Any] = lambda d, a: None,
               timeout: float = 300) -> None:
        def setup(d: Path, a: Path) -> Spec:
            prepare(d, a)
            return Spec(custom=body)
        case(f"conc-{name}", "concurrent", setup, timeout)

    def train_two_names(folder: Path) -> list[str]:
        (folder / "o").mkdir()
        (folder / "L").symlink_to("o")
        base = ["train", "--algo", "td3", "--case", "1", *TINY]
        results, problems = _together(folder, [[*base, "--out", "o"], [*base, "--out", "L/"], [*base, "--out", "./o/."]])
        if not problems and [s for s, _ in results].count(0) != 1:
            problems.append(f"wrong result: {[s for s, _ in results].count(0)} of 3 trainings of one run directory ran: "
                            f"{[(s, t.strip()[-120:]) for s, t in results]}")
        return problems or _trained("o")(folder)
    custom("train-one-run-three-names", train_two_names)

    def train_two_seeds(folder: Path) -> list[str]:
        base = ["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY[:2], *TINY[4:]]
        results, problems = _together(folder, [[*base, "--seed", "0"], [*base, "--seed", "1"]])
        if problems:
            return problems
        if [s for s, _ in results].count(0) != 1:
            return [f"wrong result: both trainings into o ran: {[(s, t.strip()[-120:]) for s, t in results]}"]
        seed = json.loads((folder / "o/config.json").read_text())["seed"]
        winner = [s for s, _ in results].index(0)
        return _trained("o")(folder) or ([] if seed == winner else [f"wrong result: o/config.json has seed {seed}, run {winner} trained"])
    custom("train-one-run-two-seeds", train_two_seeds)

    def simulate_pair(folder: Path) -> list[str]:
        for attempt in range(3):
            a = ["simulate", "--case", "1", "--steps", "30", "--out", "o.csv"]
            b = ["simulate", "--case", "2", "--steps", "45", "--out", "o.csv"]
            _, problems = _together(folder, [a, b] if attempt % 2 == 0 else [b, a])
            if problems:
                return problems
            rows = len((folder / "o.csv").read_text().splitlines()) - 1
            side = _sidecar(folder, "o.json")
            if (side.get("case"), rows) not in ((1, 31), (2, 46)):
                return [f"wrong result: o.csv has {rows} rows but o.json is of case {side.get('case')}: a mix of two runs"]
        return []
    custom("simulate-two-cases-one-out", simulate_pair)

    def eval_pair(folder: Path) -> list[str]:
        """Two evals of one run into one folder, one under a current: the folder holds one eval's episodes
        (each a group, docs/reliability.md), each trajectory beside its own sidecar."""
        current = '{"current": {"speed": 0.05, "direction_deg": 90}}'
        for attempt in range(2):
            a = ["eval", "run", "--quiet", "--case", "1", "--episodes", "3", "--traj-out", "o"]
            b = [*a, "--disturbance", current]
            _, problems = _together(folder, [a, b] if attempt == 0 else [b, a])
            if problems:
                return problems
            kinds = set()
            for side in sorted((folder / "o").glob("*.json")):
                data = json.loads(side.read_text())
                kinds.add("disturbance" in data)
                rows = [line.split(",") for line in side.with_suffix(".csv").read_text().splitlines()[1:]]
                header = side.with_suffix(".csv").read_text().splitlines()[0].split(",")
                x, y = float(rows[-1][header.index("X")]), float(rows[-1][header.index("Y")])
                target = data["harbor"]["berth"]["target"]
                error = ((x - target["X"]) ** 2 + (y - target["Y"]) ** 2) ** 0.5
                if len(rows) != data["outcome"]["steps"] + 1 or abs(error - data["outcome"]["final_position_error"]) > 1e-6:
                    return [f"wrong result: {side.with_suffix('.csv').name} is not the trajectory of {side.name} "
                            f"({len(rows)} rows, {data['outcome']['steps']} steps): a mix of two evals"]
            if len(kinds) != 1:
                return [f"wrong result: o mixes the episodes of two evals (with and without the current): "
                        f"{sorted(p.name for p in (folder / 'o').glob('*.json'))}"]
        return []
    custom("eval-traj-out-two-evals-one-folder", eval_pair, lambda d, a: copy(a, "tiny", d, "run"))

    def cold(argvs: list[list[str]], outputs: list[str], again: list[str] | None) -> Callable[[Path], list[str]]:
        """``argvs`` at once from an empty cache: all 0, outputs whole; then ``again`` (from the cache they filled) 0."""
        def body(folder: Path) -> list[str]:
            env = {"USV_BERTHING_CACHE": str(folder / "cache")}
            results, problems = _together(folder, argvs, env)
            if problems:
                return problems
            failed = [(s, t.strip()[-160:]) for s, t in results if s != 0]
            if failed:
                return [f"wrong exit: a run from a cold cache failed: {failed}"]
            for rel in outputs:
                bad = _zip_problem(folder / rel) if (folder / rel).exists() else "missing"
                if bad:
                    return [f"output folder changed: {rel}: {bad}"]
            if again is not None:
                status, err = h6._berth(folder, again, {"USV_BERTHING_CACHE": str(folder / "cache")})
                if status != 0:
                    return [f"wrong exit: from the cache the runs filled: {status}: {' | '.join(_lines(err)[-2:])[:300]}"]
            return []
        return body
    custom("fmu-build-cold-cache-two-outs", cold([["fmu", "build", "--out", "o1"], ["fmu", "build", "--out", "o2"]],
                                                 ["o1/vessel.fmu", "o2/vessel.fmu"], ["fmu", "build", "--out", "o3"]))
    custom("fmu-build-cold-cache-one-out", cold([["fmu", "build", "--out", "o"], ["fmu", "build", "--out", "o"],
                                                 ["fmu", "build", "--fmi-version", "3", "--out", "o"]], ["o/vessel.fmu"], None))
    sgac = lambda out: ["train", "--algo", "sgac", "--case", "1", "--out", out, *TINY]
    custom("train-sgac-cold-kernel-cache", cold([sgac("k1"), sgac("k2")], [], sgac("k3")))
    custom("simulate-cold-cache", cold([["simulate", "--case", "1", "--steps", "5", "--out", "a.csv"],
                                        ["simulate", "--case", "1", "--steps", "5", "--out", "b.csv"]], [],
                                       ["simulate", "--case", "1", "--steps", "5", "--out", "c.csv"]))
    custom("export-cold-cache", cold([["export", "run", "--out", "a.fmu"], ["export", "run", "--out", "b.fmu"],
                                      ["export", "run", "--out", "c.fmu", "--fmi-version", "3"]], ["a.fmu", "b.fmu", "c.fmu"],
                                     ["export", "run", "--out", "d.fmu"]), lambda d, a: copy(a, "tiny", d, "run"))

    def resume_while_read(reader: list[str]) -> Callable[[Path], list[str]]:
        """``train --resume`` of a run while ``reader`` reads it again and again: every read ends 0 (a checkpoint
        is replaced whole), or 2 with one line; the run finishes."""
        def body(folder: Path) -> list[str]:
            trainer = _spawn(folder, ["train", "--algo", "td3", "--case", "1", "--out", "run", "--resume", *TINY[2:],
                                      "--episodes", "8"])
            problems = []
            while trainer.poll() is None and not problems:
                status, err = h6._berth(folder, reader, timeout=100)
                problem = _status_problem(status, err.encode())
                if problem or status not in (0, 2) or (status == 2 and len(_lines(err)) != 1):
                    problems.append(problem or f"wrong exit: {status} while the run trained: {_lines(err)[-2:]}")
            status, _, err = _finish(trainer, 150)
            problem = _status_problem(status, err)
            if problem or status != 0:
                problems.append(problem or f"wrong exit: the resumed training: {status}: {_lines(err)[-2:]}")
            return problems or _trained("run", 8)(folder)
        return body
    custom("resume-while-eval-reads", resume_while_read(["eval", "run", "--quiet"]), lambda d, a: copy(a, "tiny", d, "run"))
    custom("resume-while-export-reads", resume_while_read(["export", "run", "--out", "x.fmu"]), lambda d, a: copy(a, "tiny", d, "run"))

    def two_sweeps(folder: Path) -> list[str]:
        write(folder, "a.toml", TWO_SEEDS.replace("seeds = [0, 1]", "seeds = [0]"))
        write(folder, "b.toml", TWO_SEEDS.replace("seeds = [0, 1]", "seeds = [1]"))
        _, problems = _together(folder, [["sweep", "a.toml", "--out", "o", "--quiet", "--workers", "1"],
                                         ["sweep", "b.toml", "--out", "o", "--quiet", "--workers", "1"]])
        for seed in (0, 1):
            d = folder / f"o/td3-case1-seed{seed}"
            if d.exists() and (d / "config.json").exists() and not (d / "final_test.json").exists():
                problems.append(f"wrong result: {d.name} was left unfinished by two sweeps at once")
        return problems
    custom("two-sweeps-one-out", two_sweeps)

    def view_and_plot(folder: Path) -> list[str]:
        _, problems = _together(folder, [["view", "t.csv", "--html", "o.html"], ["view", "t.csv", "--html", "./o.html", "--speed", "2"],
                                         ["view", "t.csv", "--video", "o.gif", "--speed", "20"],
                                         ["view", "t.csv", "--video", "./o.gif", "--speed", "10"]])
        return problems or _whole(folder, ["o.html", "o.gif"])
    custom("view-html-and-video-twice", view_and_plot, lambda d, a: traj(d, a))


# -- 4. files that change while read, sparse and huge files, deep nesting, TOML and CSV edge cases -----------------

def _toggling(path: Path, contents: list[bytes], stop: threading.Event) -> None:
    """Rewrite ``path`` in place (truncated, then written: a reader may see a half) with each of ``contents``
    in turn until ``stop`` is set; every third time by a rename instead."""
    i = 0
    while not stop.is_set():
        data = contents[i % len(contents)]
        if i % 3 == 2:
            tmp = path.with_name(path.name + ".swap")
            tmp.write_bytes(data)
            os.replace(tmp, path)
        else:
            with open(path, "r+b" if path.exists() else "wb") as f:
                f.truncate(0)
                f.write(data)
        i += 1
        time.sleep(0.003)


def _while_changing(name: str, fname: str, contents: Callable[[Path, Path], list[bytes]], argv_of: Callable[[Path, Path], list[str]],
                    outputs: list[str], repeat: int = 2) -> None:
    def setup(d: Path, a: Path) -> Spec:
        argv = argv_of(d, a)
        versions = contents(d, a)

        def run_it(folder: Path) -> list[str]:
            for _ in range(repeat):
                stop = threading.Event()
                (folder / fname).write_bytes(versions[0])
                thread = threading.Thread(target=_toggling, args=(folder / fname, versions, stop), daemon=True)
                thread.start()
                try:
                    status, err = h6._berth(folder, argv, timeout=150)
                finally:
                    stop.set()
                    thread.join()
                    (folder / (fname + ".swap")).unlink(missing_ok=True)
                problem = _status_problem(status, err.encode())
                if problem:
                    return [problem]
                if status not in (0, 2):
                    return [f"wrong exit: {status}: {_lines(err)[-2:]}"]
                if status == 2 and len(_lines(err)) != 1:
                    return [f"more than one stderr line: {_lines(err)[:3]}"]
                left = [str(q.relative_to(folder)) for q in folder.rglob("*.tmp")]
                if left:
                    return [f"output folder changed: temporaries left {left[:3]}"]
            return []
        return Spec(custom=run_it)
    case(f"file-changing-{name}", "files", setup, 330)


def _sparse(d: Path, rel: str, head: bytes, size: int = 2 << 30) -> str:
    """``d/rel``: ``head`` and then zeros to ``size`` bytes, a sparse file (no disk used)."""
    path = d / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists() or path.is_symlink():
        path.unlink()
    with open(path, "wb") as f:
        f.write(head)
        f.truncate(size)
    return rel


def _big_case(name: str, make: Callable[[Path, Path], list[str]], expect: str = "refuse", seconds: float = 40,
              outputs: list[str] | None = None) -> None:
    """A case over a huge input, run in-process: refused (or done) within ``seconds``, its message a line of at
    most 2,000 characters, the folder judged by size for the huge files."""
    def setup(d: Path, a: Path) -> Spec:
        argv = make(d, a)

        def run_it(folder: Path) -> list[str]:
            before = _snap(folder)
            start = time.time()
            try:
                status, _, err = _quiet_main(argv)
            except MemoryError:
                return ["traceback: MemoryError"]
            took = time.time() - start
            problems = h6._verdict(status, err, expect, before, _snap(folder), outputs if outputs is not None else RUN_OUTPUTS)
            if not problems and len(err.strip()) > 2000:
                problems = [f"more than one stderr line: an error line of {len(err.strip()):,} characters: {err[:160]!r}..."]
            if not problems and took > seconds:
                problems = [f"hang: took {took:.0f} s (more than {seconds:.0f} s)"]
            for p in folder.rglob("*"):  # the disk back
                if p.is_file() and not p.is_symlink() and p.stat().st_size > BIG:
                    p.unlink()
            return problems
        return Spec(custom=run_it)
    case(f"file-{name}", "files", setup, seconds * 3)


def _refused_call(call: Callable[[], Any], seconds: float) -> list[str]:
    """``call`` must raise a UserError within ``seconds`` (a custom case: its folder holds huge files)."""
    from fmu.errors import UserError

    start = time.time()
    try:
        call()
    except UserError:
        return [] if time.time() - start <= seconds else [f"hang: refused after {time.time() - start:.0f} s"]
    return ["wrong result: accepted"]


def _inproc_case(name: str, group: str, prepare: Callable[[Path, Path], list[str]], expect: str, outputs: list[str],
                 keep: list[str] = (), after: Callable[[Path, int], list[str]] | None = None, timeout: float = 90) -> None:
    """``berth argv`` in-process, judged as the sixth pass judges a process; ``keep`` must not change; then
    ``after(folder, status)`` checks what the run left."""
    def setup(d: Path, a: Path) -> Spec:
        argv = prepare(d, a)

        def run_it(folder: Path) -> list[str]:
            before = _snap(folder)
            status, _, err = _quiet_main(argv)
            now = _snap(folder)
            destroyed = [k for k in keep if now.get(k) != before.get(k)]
            if destroyed:
                return [f"input destroyed: {destroyed}; exit {status}: {_lines(err)[-1:]}"]
            return h6._verdict(status, err, expect, before, now, outputs) or (after(folder, status) if after else [])
        return Spec(custom=run_it)
    case(name, group, setup, timeout)


def _deep_json(depth: int, kind: str = "array") -> str:
    return "[" * depth + "]" * depth if kind == "array" else '{"a":' * depth + "1" + "}" * depth


def _deep_toml(depth: int, kind: str) -> str:
    if kind == "array":
        return "x = " + "[" * depth + "]" * depth + "\n"
    if kind == "table":
        return "x = " + "{a = " * depth + "1" + "}" * depth + "\n"
    return ".".join(["a"] * depth) + " = 1\n"


def _files() -> None:
    paper = h4.PAPER.read_bytes()
    slip = h4.SLIP.read_bytes()
    sim_h = lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--harbor", "h.json", "--out", "o.csv"]
    _while_changing("harbor-simulate", "h.json", lambda d, a: [paper, slip, b"{", paper[: len(paper) // 2]], sim_h, ["o.csv", "o.json"], 3)
    _while_changing("harbor-train", "h.json", lambda d, a: [paper, paper.replace(b'"redundancy_distance": 0.5', b'"redundancy_distance": -1'), b""],
                    lambda d, a: ["train", "--algo", "td3", "--case", "1", "--harbor", "h.json", "--out", "o", *TINY], ["o"], 2)
    _while_changing("config-eval", "run/config.json",
                    lambda d, a: [(copy(a, "tiny", d, "run") / "config.json").read_bytes(), b'{"algo": 5}',
                                  (a / "tiny/config.json").read_bytes().replace(b'"case": 1', b'"case": 2')],
                    lambda d, a: ["eval", "run", "--quiet", "--episodes", "3"], [], 2)
    _while_changing("actions-simulate", "act.csv", lambda d, a: [b"tau_u,tau_r\n" + b"0.1,0\n" * 3, b"tau_u,tau_r\n" + b"0.1,0.2\n" * 400,
                                                                   b"tau_u,tau_r\nx"],
                    lambda d, a: ["simulate", "--case", "1", "--steps", "300", "--actions", "act.csv", "--out", "o.csv"], ["o.csv", "o.json"], 3)
    _while_changing("sweep-file", "s.toml", lambda d, a: [TWO_SEEDS.encode(), TWO_SEEDS.replace("episodes = 2", "episodes = [").encode()],
                    lambda d, a: ["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"], ["o"], 1)
    _while_changing("checkpoint-export", "run/checkpoints/last.pt",
                    lambda d, a: [(copy(a, "tiny", d, "run") / "checkpoints/last.pt").read_bytes(), b"PK\x03\x04garbage"],
                    lambda d, a: ["export", "run", "--out", "o.fmu"], ["o.fmu"], 2)
    _while_changing("ssd-export-system", "s/closed_loop_fmus.ssd",
                    lambda d, a: [(copy(a, "sys", d, "s") / "closed_loop_fmus.ssd").read_bytes(), b"<?xml version='1.0'?><x"],
                    lambda d, a: ["export-system", "s/closed_loop_fmus.ssd", "--out", "o"], ["o"], 2)

    # sparse 2 GiB inputs: each refused at once by its reader's size limit, never read whole
    run = lambda d, a: str(copy(a, "tiny", d, "run"))
    sparse = {
        "harbor": lambda d, a: sim_h(d, a) if _sparse(d, "h.json", b'{"a": "') else [],
        "disturbance": lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--disturbance", _sparse(d, "w.json", b"{"), "--out", "o.csv"],
        "actions": lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--actions", _sparse(d, "act.csv", b"tau_u,tau_r\n0,0\n"), "--out", "o.csv"],
        "controller-fmu": lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--controller", _sparse(d, "c.fmu", b"PK\x03\x04"), "--out", "o.csv"],
        "poses": lambda d, a: ["eval", run(d, a), "--quiet", "--starts", _sparse(d, "p.csv", b"X,Y,psi_deg\n8,4,180\n")],
        "trajectory": lambda d, a: ["plot", (traj(d, a), _sparse(d, "t.csv", b"time,u,v,r,X,Y,psi\n"))[1], "--out", "o"],
        "sidecar": lambda d, a: ["view", (traj(d, a), _sparse(d, "t.json", b"{"))[0], "--html", "o.html"],
        "run-config": lambda d, a: ["eval", (run(d, a), _sparse(d, "run/config.json", b"{"))[0], "--quiet"],
        "run-metrics-plot": lambda d, a: ["plot", (run(d, a), _sparse(d, "run/metrics.csv", b"episode,steps\n"))[0], "--out", "o"],
        "run-metrics-resume": lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out",
                                            (run(d, a), _sparse(d, "run/metrics.csv", b"episode,steps\n"))[0], "--resume", *TINY[2:],
                                            "--episodes", "3"],
        "run-evaluations-resume": lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out",
                                                (run(d, a), _sparse(d, "run/evaluations.csv", b"episode,steps\n"))[0], "--resume",
                                                *TINY[2:], "--episodes", "3"],
        "checkpoint": lambda d, a: ["export", (run(d, a), _sparse(d, "run/checkpoints/last.pt", b"PK\x03\x04"))[0], "--out", "o.fmu"],
        "sweep-file": lambda d, a: ["sweep", _sparse(d, "s.toml", b"title = '"), "--out", "o", "--quiet", "--workers", "1"],
        "sweep-notes": lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report", str(copy(a, "sweep_out", d, "so")), "--out", "o.md",
                                     "--notes", _sparse(d, "n.md", b"# notes\n")],
        "final-test": lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report",
                                    (copy(a, "sweep_out", d, "so"), _sparse(d, "so/td3-case1-seed0/final_test.json", b"{"))[0] and "so",
                                    "--out", "o.md"],
        "ssd": lambda d, a: ["export-system", _sparse(d, "s.ssd", b"<?xml version='1.0'?>\n<a>"), "--out", "o"],
        "current-field": lambda d, a: ["fmu", "build", "--model", "environment", "--current-field", _sparse(d, "f.json", b"{"), "--out", "o"],
    }
    for name, make in sparse.items():
        _big_case(f"sparse-2GiB-{name}", make, "either" if name == "sweep-notes" else "refuse")

    def model_sparse(d: Path, a: Path) -> Spec:
        _sparse(d, "m.zip", b"PK\x03\x04")
        return Spec(custom=lambda folder: _refused_call(lambda: __import__("rlfd.api").api.Model.load(folder / "m.zip"), 40))
    case("file-sparse-2GiB-model-zip", "files", model_sparse, 60)

    # a 100 MB line (beyond any sane row; a 30 MB one where the file limit is higher)
    line = lambda n: b"1," * (n // 2)
    big_row = lambda d, a, rel: (run(d, a), (d / rel).write_bytes((d / rel).read_bytes() + line(100 << 20) + b"\n"))[0]
    _big_case("line-100MB-metrics-plot", lambda d, a: ["plot", big_row(d, a, "run/metrics.csv"), "--out", "o"])
    _big_case("line-100MB-metrics-resume", lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out", big_row(d, a, "run/metrics.csv"),
                                                         "--resume", *TINY[2:], "--episodes", "3"])
    _big_case("line-100MB-metrics-export", lambda d, a: ["export", big_row(d, a, "run/metrics.csv"), "--out", "o.fmu"], "either",
              outputs=["o.fmu"])
    _big_case("line-100MB-evaluations-resume", lambda d, a: ["train", "--algo", "td3", "--case", "1",
                                                             "--out", big_row(d, a, "run/evaluations.csv"), "--resume", *TINY[2:],
                                                             "--episodes", "3"])
    _big_case("line-100MB-report-metrics", lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report",
                                                         (copy(a, "sweep_out", d, "so"),
                                                          (d / "so/td3-case1-seed0/metrics.csv").write_bytes(
                                                              (d / "so/td3-case1-seed0/metrics.csv").read_bytes() + line(100 << 20) + b"\n"))[0]
                                                         and "so", "--out", "o.md"])
    _big_case("line-30MB-actions", lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--actions",
                                                 write(d, "act.csv", b"tau_u,tau_r\n" + b"0" * (30 << 20) + b",0\n"), "--out", "o.csv"])
    _big_case("line-30MB-trajectory-plot", lambda d, a: ["plot", (traj(d, a), (d / "t.csv").write_bytes((d / "t.csv").read_bytes()
                                                                                                          + b"1" * (30 << 20) + b"\n"))[0],
                                                         "--out", "o"])
    _big_case("line-30MB-sidecar-name", lambda d, a: ["view", (traj(d, a), write(d, "t.json", json.dumps(
        {**json.loads((d / "t.json").read_text()), "case": "c" * (30 << 20)})))[0], "--html", "o.html"], "either")

    # nesting deep enough for each parser's limits, and just under them (for the code after the parser)
    deep_inputs: dict[str, tuple[str, Callable[[str], str], Callable[[Path, Path], list[str]]]] = {
        "harbor": ("h.json", lambda x: x, sim_h),
        "harbor-description": ("h.json", lambda x: json.dumps({**json.loads(paper), "description": "@"}).replace('"@"', x),
                               sim_h),
        "disturbance": ("w.json", lambda x: x, lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--disturbance", "w.json", "--out", "o.csv"]),
        "disturbance-current": ("w.json", lambda x: '{"current": ' + x + "}",
                                lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--disturbance", "w.json", "--out", "o.csv"]),
        "run-config": ("run/config.json", lambda x: x, lambda d, a: (copy(a, "tiny", d, "run"), ["eval", "run", "--quiet"])[1]),
        "sidecar": ("t.json", lambda x: x, lambda d, a: (traj(d, a), ["view", "t.csv", "--html", "o.html"])[1]),
        "sidecar-controller": ("t.json", None, lambda d, a: (traj(d, a), ["view", "t.csv", "--html", "o.html"])[1]),
        "final-test": ("so/td3-case1-seed0/final_test.json", lambda x: x,
                       lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report", str(copy(a, "sweep_out", d, "so")), "--out", "o.md"]),
        "current-field": ("f.json", lambda x: x, lambda d, a: ["fmu", "build", "--model", "environment", "--current-field", "f.json",
                                                                "--out", "o"]),
    }
    for slot, (fname, wrap, argv_of) in deep_inputs.items():
        for depth in (1000, 100_000, 1_000_000):
            for kind in ("array", "object"):
                if depth == 1_000_000 and slot not in ("harbor", "run-config"):
                    continue

                def setup(d: Path, a: Path, fname: str = fname, wrap: Callable | None = wrap, argv_of: Callable = argv_of,
                          depth: int = depth, kind: str = kind, slot: str = slot) -> Spec:
                    argv = argv_of(d, a)
                    deep = _deep_json(depth, kind)
                    if wrap is None:  # the sidecar's controller: a free-form record
                        data = json.loads((d / fname).read_text())
                        text = json.dumps({**data, "controller": "@"}).replace('"@"', deep)
                    else:
                        text = wrap(deep)
                    write(d, fname, text)
                    return Spec(argv, expect="either" if slot == "sidecar-controller" else "refuse", keep=[fname],
                                outputs=RUN_OUTPUTS)
                case(f"file-deep-json-{slot}-{kind}-{depth}", "files", setup, 60)
    for depth in (1000, 100_000, 1_000_000):
        def inline(d: Path, a: Path, depth: int = depth) -> Spec:
            return Spec(["simulate", "--case", "1", "--steps", "3", "--disturbance", _deep_json(depth), "--out", "o.csv"], outputs=RUN_OUTPUTS)
        case(f"file-deep-json-disturbance-argument-{depth}", "files", inline, 60)

        def config_text(d: Path, a: Path, depth: int = depth) -> Spec:  # config.json's disturbance is JSON text in a string
            copy(a, "tiny", d, "run")
            data = json.loads((d / "run/config.json").read_text())
            data["disturbance"] = _deep_json(depth)
            write(d, "run/config.json", json.dumps(data))
            return Spec(["eval", "run", "--quiet"], keep=["run/config.json"], outputs=[])
        case(f"file-deep-json-config-disturbance-text-{depth}", "files", config_text, 60)
        for kind in ("array", "table", "dotted"):
            if kind == "dotted" and depth == 1_000_000:
                continue

            def toml(d: Path, a: Path, depth: int = depth, kind: str = kind) -> Spec:
                write(d, "s.toml", (a / "s.toml").read_text() + _deep_toml(depth, kind))
                return Spec(["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"], keep=["s.toml"], outputs=["o"])
            case(f"file-deep-toml-{kind}-{depth}", "files", toml, 60)

            def toml_set(d: Path, a: Path, depth: int = depth, kind: str = kind) -> Spec:
                value = _deep_toml(depth, kind).split(" = ", 1)[1].strip() if kind != "dotted" else "1"
                key = "title" if kind != "dotted" else ".".join(["a"] * depth)
                return Spec(["sweep", str(copy(a, "s.toml", d)), "--out", "o", "--quiet", "--workers", "1", "--set", f"{key}={value}"],
                            outputs=["o"])
            case(f"file-deep-toml-set-{kind}-{depth}", "files", toml_set, 60)

    def deep_ssd(depth: int) -> Callable[[Path, Path], Spec]:
        def setup(d: Path, a: Path) -> Spec:
            copy(a, "sys", d, "s")
            text = (d / "s/closed_loop_fmus.ssd").read_text()
            nested = "<ssc:Annotation type='x'>" + "<q>" * depth + "</q>" * depth + "</ssc:Annotation>"
            end = text.rindex("</ssd:SystemStructureDescription>")
            write(d, "s/closed_loop_fmus.ssd", text[:end] + "<ssc:Annotations>" + nested + "</ssc:Annotations>" + text[end:])
            return Spec(["export-system", "s/closed_loop_fmus.ssd", "--out", "o"], expect="either", keep=["s/closed_loop_fmus.ssd"],
                        outputs=["o"])
        return setup
    for depth in (200, 300, 100_000):
        case(f"file-deep-xml-ssd-{depth}", "files", deep_ssd(depth), 60)

    # TOML values of types and sizes a sweep file may hold but no setting takes
    toml_values = {
        "episodes-date": ("episodes = 2", "episodes = 1979-05-27", "refuse"),
        "episodes-datetime": ("episodes = 2", "episodes = 1979-05-27T07:32:00Z", "refuse"),
        "episodes-time": ("episodes = 2", "episodes = 07:32:00", "refuse"),
        "episodes-inf": ("episodes = 2", "episodes = inf", "refuse"),
        "episodes-nan": ("episodes = 2", "episodes = nan", "refuse"),
        "episodes-float": ("episodes = 2", "episodes = 2.0", "refuse"),
        "episodes-huge": ("episodes = 2", "episodes = 99999999999999999999999999", "refuse"),
        "episodes-int64-max": ("episodes = 2", "episodes = 9223372036854775807", "status"),  # valid (docs): never trained here
        "episodes-hex": ("episodes = 2", "episodes = 0x2", "either"),
        "episodes-binary": ("episodes = 2", "episodes = 0b10", "either"),
        "episodes-underscore": ("episodes = 2", "episodes = 0_2", "refuse"),  # not TOML: a leading zero
        "episodes-true": ("episodes = 2", "episodes = true", "refuse"),
        "seeds-date": ("seeds = [0]", "seeds = [1979-05-27]", "refuse"),
        "seeds-inf": ("seeds = [0]", "seeds = [inf]", "refuse"),
        "seeds-huge": ("seeds = [0]", "seeds = [18446744073709551616]", "refuse"),
        "seeds-range-huge": ("seeds = [0]", "seeds = {start = 0, stop = 9223372036854775807}", "refuse"),
        "seeds-range-dates": ("seeds = [0]", "seeds = {start = 1979-05-27, stop = 1979-05-28}", "refuse"),
        "seeds-million-list": ("seeds = [0]", "seeds = [" + ", ".join(map(str, range(1_000_000))) + "]", "refuse"),
        "cases-nan": ("cases = [1]", "cases = [nan]", "refuse"),
        "title-date": ('title = "tiny"', "title = 1979-05-27", "refuse"),
        "title-huge": ('title = "tiny"', 'title = "' + "t" * (5 << 20) + '"', "either"),
        "run-dir-date": ('run_dir = "{algo}-case{case}-seed{seed}"', "run_dir = 1979-05-27T00:00:00", "refuse"),
        "lr-nan": ("warmup_steps = 50", "warmup_steps = 50\nlr = nan", "refuse"),
        "lr-inf": ("warmup_steps = 50", "warmup_steps = 50\nlr = -inf", "refuse"),
        "lr-date": ("warmup_steps = 50", "warmup_steps = 50\nlr = 1979-05-27", "refuse"),
        "gamma-huge-int": ("warmup_steps = 50", "warmup_steps = 50\ngamma = 99999999999999999999", "refuse"),
        "batch-size-huge": ("batch_size = 16", "batch_size = 170141183460469231731687303715884105727", "refuse"),
        "settings-array-of-tables": ("[settings]", "[[settings]]", "refuse"),
        "bom": ("", "\ufeff", "either"),
        "nul-in-string": ('title = "tiny"', 'title = "ti\u0000ny"', "refuse"),
        "crlf": ("", "", "either"),  # the whole file with CRLF line ends
        "utf16": ("", "", "refuse"),
    }
    for name, (old, new, expect) in toml_values.items():
        def setup(d: Path, a: Path, old: str = old, new: str = new, expect: str = expect, name: str = name) -> Spec:
            text = (a / "s.toml").read_text()
            if name == "bom":
                data = b"\xef\xbb\xbf" + text.encode()
            elif name == "crlf":
                data = text.replace("\n", "\r\n").encode()
            elif name == "utf16":
                data = text.encode("utf-16")
            else:
                assert old in text, old
                data = text.replace(old, new, 1).encode("utf-8", "surrogatepass")
            write(d, "s.toml", data)
            return Spec(["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"], expect=expect, keep=["s.toml"], outputs=["o"])
        if expect != "status":
            case(f"file-toml-{name}", "files", setup, 120)

        def status(d: Path, a: Path, old: str = old, new: str = new, name: str = name) -> Spec:
            spec = setup(d, a)
            (d / "e").mkdir()
            return Spec(["sweep", "s.toml", "--status", "e"], expect="refuse" if spec.expect == "refuse" else "either",
                        keep=["s.toml"], outputs=[])
        if name.startswith(("seeds", "episodes-huge", "episodes-int64", "title", "run-dir")):
            case(f"file-toml-status-{name}", "files", status, 60)

    # CSV a resume reads back (metrics.csv, evaluations.csv): a BOM, NUL, CRLF, mixed line ends, Latin-1
    def recoded(data: bytes, how: str) -> bytes:
        lines = data.split(b"\n")
        return {"bom": b"\xef\xbb\xbf" + data,
                "bom-mid": b"\n".join(lines[:2] + [b"\xef\xbb\xbf" + lines[2]] + lines[3:]),
                "nul": data[:-3] + b"\0" + data[-3:],
                "crlf": data.replace(b"\n", b"\r\n"),
                "mixed-ends": b"\n".join(lines[:2]) + b"\r\n" + b"\n".join(lines[2:]),
                "cr-in-row": data[:-4] + b"\r" + data[-4:],
                "latin1": data.replace(b"episode", "\u00e9pisode".encode("latin-1"), 1),
                "utf16": data.decode().encode("utf-16"),
                "last-row-doubled": data + lines[-2] + b"\n",
                "no-final-newline": data.rstrip(b"\n")}[how]
    for table in ("metrics.csv", "evaluations.csv"):
        for how in ("bom", "bom-mid", "nul", "crlf", "mixed-ends", "cr-in-row", "latin1", "utf16", "last-row-doubled", "no-final-newline"):
            def resume(d: Path, a: Path, table: str = table, how: str = how) -> list[str]:
                copy(a, "tiny", d, "run")
                write(d, f"run/{table}", recoded((d / "run" / table).read_bytes(), how))
                return ["train", "--algo", "td3", "--case", "1", "--out", "run", "--resume", *TINY[2:], "--episodes", "3"]
            fine = how in ("bom", "crlf", "no-final-newline")
            _inproc_case(f"file-csv-resume-{table.split('.')[0]}-{how}", "files", resume, "either" if fine else "refuse", ["run"],
                         after=lambda folder, status: _trained("run", 3)(folder) if status == 0 else [])
    for how in ("nul", "latin1", "bom-mid", "utf16"):
        def report(d: Path, a: Path, how: str = how) -> Spec:
            so = copy(a, "sweep_out", d, "so")
            m = so / "td3-case1-seed0" / "metrics.csv"
            m.write_bytes(recoded(m.read_bytes(), how))
            return Spec(["sweep", str(copy(a, "s.toml", d)), "--report", "so", "--out", "o.md"], outputs=["o.md", "figures"],
                        keep=["so/td3-case1-seed0/metrics.csv"])
        case(f"file-csv-report-metrics-{how}", "files", report, 60)
    for how, content, expect in (("bom-mid", "tau_u,tau_r\n0.1,0\n\ufeff0.1,0\n", "refuse"),
                                 ("mixed-ends", "tau_u,tau_r\r\n0.1,0\n0.1,0\r\n", "either"),
                                 ("nul-field", "tau_u,tau_r\n0.1\x00,0\n", "refuse"),
                                 ("latin1-header", "t\u00e4u_u,tau_r\n0.1,0\n", "refuse"),
                                 ("cr-mid-row", "tau_u,tau_r\n0.1,\r0\n", "refuse"),
                                 ("nbsp-number", "tau_u,tau_r\n0.1\u00a0,0\n", "refuse")):
        def act(d: Path, a: Path, content: str = content, expect: str = expect, how: str = how) -> Spec:
            data = content.encode("latin-1") if how == "latin1-header" else content.encode()
            write(d, "act.csv", data)
            return Spec(["simulate", "--case", "1", "--steps", "3", "--actions", "act.csv", "--out", "o.csv"], expect=expect,
                        keep=["act.csv"], outputs=["o.csv", "o.json"])
        case(f"file-csv-actions-{how}", "files", act, 30)


# -- 5. environment variables --------------------------------------------------------------------------------------

def _script(d: Path, name: str, body: str) -> str:
    path = d / name
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(0o755)
    return str(path)


def _environment() -> None:
    CACHE = "USV_BERTHING_CACHE"
    contained = lambda d: {"HOME": str(d / "home"), "XDG_CACHE_HOME": str(d / "xdg")}  # nothing reaches the real home
    build = lambda d, a: ["fmu", "build", "--out", "o"]
    nocache = lambda d, a: ["fmu", "build", "--no-cache", "--out", "o"]
    simulate = lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"]
    sgac = lambda d, a: ["train", "--algo", "sgac", "--case", "1", "--out", "o", *TINY]
    export = lambda d, a: ["export", str(copy(a, "tiny", d, "run")), "--out", "o.fmu"]
    train = lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY]
    refused_eval = lambda d, a: (copy(a, "tiny", d, "run"), write(d, "run/config.json", "{"), ["eval", "run", "--quiet"])[2]
    outs = RUN_OUTPUTS + ["home", "xdg", "rel-cache", "~", "  ", "-", "c\nd"]
    cases: list[tuple[str, dict[str, str], list[tuple[str, Callable]], str]] = [
        # (label, variables, commands, expect)
        ("cache-empty", {CACHE: ""}, [("fmu-build", build), ("simulate", simulate)], "either"),
        ("cache-relative", {CACHE: "rel-cache"}, [("fmu-build", build), ("train-sgac", sgac)], "either"),
        ("cache-tilde", {CACHE: "~/c"}, [("fmu-build", build)], "either"),
        ("cache-spaces", {CACHE: "  "}, [("fmu-build", build)], "either"),
        ("cache-dash", {CACHE: "-"}, [("fmu-build", build)], "either"),
        ("cache-newline", {CACHE: "c\nd"}, [("fmu-build", build)], "either"),
        ("cache-too-long", {CACHE: "/tmp/" + "c" * 5000}, [("fmu-build", build), ("train-sgac", sgac)], "either"),
        ("cache-dev-null", {CACHE: "/dev/null"}, [("fmu-build", build), ("train-sgac", sgac)], "either"),
        ("xdg-relative", {CACHE: "", "XDG_CACHE_HOME": "xdg"}, [("fmu-build", build)], "either"),
        ("xdg-too-long", {CACHE: "", "XDG_CACHE_HOME": "/tmp/" + "x" * 5000}, [("fmu-build", build)], "either"),
        ("cc-empty", {"CC": ""}, [("fmu-build", nocache)], "ok"),
        ("cc-space", {"CC": " "}, [("fmu-build", nocache)], "either"),
        ("cc-with-flags", {"CC": "gcc -O0"}, [("fmu-build", nocache)], "either"),
        ("cc-false", {"CC": "/bin/false"}, [("fmu-build", nocache), ("export", export)], "refuse"),
        ("cc-true", {"CC": "/bin/true"}, [("fmu-build", nocache)], "refuse"),
        ("cc-true", {"CC": "/bin/true"}, [("train-sgac", sgac)], "either"),  # MPBE plans in numpy without its C rollout
        ("cc-echo", {"CC": "echo"}, [("fmu-build", nocache)], "refuse"),
        ("cc-garbage-stderr", {"CC": "@garbage"}, [("fmu-build", nocache)], "refuse"),
        ("cc-sleeps", {"CC": "@sleeps", "USV_BERTHING_CC_TIMEOUT": "2"}, [("fmu-build", nocache)], "refuse"),
        ("cc-too-long", {"CC": "c" * 5000}, [("fmu-build", nocache)], "refuse"),
        ("cc-newline", {"CC": "gcc\n-v"}, [("fmu-build", nocache)], "either"),
        ("cc-win64-garbage", {"CC_WIN64": "no-such-mingw-gcc"}, [("fmu-build-win64", lambda d, a: ["fmu", "build", "--no-cache", "--platforms",
                                                                                                   "win64", "--out", "o"])], "refuse"),
        ("cc-win64-false", {"CC_WIN64": "/bin/false"}, [("fmu-build", nocache)], "either"),
        ("cc-timeout-zero", {"USV_BERTHING_CC_TIMEOUT": "0"}, [("fmu-build", nocache)], "refuse"),
        ("cc-timeout-negative", {"USV_BERTHING_CC_TIMEOUT": "-1"}, [("fmu-build", nocache)], "refuse"),
        ("cc-timeout-nan", {"USV_BERTHING_CC_TIMEOUT": "nan"}, [("fmu-build", nocache)], "refuse"),
        ("cc-timeout-inf", {"USV_BERTHING_CC_TIMEOUT": "inf"}, [("fmu-build", nocache)], "either"),
        ("cc-timeout-huge", {"USV_BERTHING_CC_TIMEOUT": "9" * 400}, [("fmu-build", nocache)], "either"),
        ("cc-timeout-tiny", {"USV_BERTHING_CC_TIMEOUT": "0.001"}, [("fmu-build", nocache)], "refuse"),
        ("cc-timeout-tiny", {"USV_BERTHING_CC_TIMEOUT": "0.001"}, [("train-sgac", sgac)], "either"),  # the numpy rollout, a warning
        ("cc-timeout-garbage", {"USV_BERTHING_CC_TIMEOUT": "ten"}, [("fmu-build", nocache)], "refuse"),
        ("werror-garbage", {"USV_BERTHING_WERROR": "yes"}, [("fmu-build", nocache)], "ok"),
        ("fault-garbage", {"USV_BERTHING_FAULT": "garbage"}, [("train", train)], "refuse"),
        ("fault-zero", {"USV_BERTHING_FAULT": "step=0"}, [("train", train)], "refuse"),
        ("fault-unknown-point", {"USV_BERTHING_FAULT": "export=1"}, [("train", train)], "refuse"),
        ("fault-huge", {"USV_BERTHING_FAULT": "step=99999999999999999999999"}, [("train", train)], "ok"),
        ("source-date-epoch-garbage", {"SOURCE_DATE_EPOCH": "yesterday"}, [("export", export)], "either"),
        ("source-date-epoch-negative", {"SOURCE_DATE_EPOCH": "-1"}, [("export", export)], "either"),
        ("source-date-epoch-huge", {"SOURCE_DATE_EPOCH": "99999999999999999999"}, [("export", export)], "either"),
        ("source-date-epoch-year-10000", {"SOURCE_DATE_EPOCH": "253402300800"}, [("export", export)], "either"),
        ("source-date-epoch-arabic-digits", {"SOURCE_DATE_EPOCH": "\u0661\u0662\u0663"}, [("export", export)], "either"),
        ("omp-garbage", {"OMP_NUM_THREADS": "abc", "MKL_NUM_THREADS": "abc"}, [("train", train)], "either"),
        ("omp-zero", {"OMP_NUM_THREADS": "0"}, [("train", train)], "either"),
        ("omp-negative", {"OMP_NUM_THREADS": "-1"}, [("train", train)], "either"),
        ("mplbackend-garbage", {"MPLBACKEND": "nope"}, [("plot", lambda d, a: ["plot", traj(d, a), "--out", "o"])], "either"),
        ("mplbackend-tk", {"MPLBACKEND": "TkAgg"}, [("plot", lambda d, a: ["plot", traj(d, a), "--out", "o"])], "either"),
        ("mplconfigdir-file", {"MPLCONFIGDIR": "@file"}, [("plot", lambda d, a: ["plot", traj(d, a), "--out", "o"])], "either"),
    ]
    for label, variables, commands, expect in cases:
        for cmd, argv_of in commands:
            def env(d: Path, variables: dict[str, str] = variables) -> dict[str, str | None]:
                out = {**contained(d)}
                for key, value in variables.items():
                    out[key] = {"@garbage": str(d / "cc-garbage"), "@sleeps": str(d / "cc-sleeps"), "@file": str(d / "tmpfile")}.get(value, value)
                return out

            def prepare(d: Path, a: Path, argv_of: Callable = argv_of) -> list[str]:
                write(d, "tmpfile", "not a folder")
                _script(d, "cc-garbage", "printf 'error: \\377\\376 broken\\n' >&2; exit 1")  # compilers that fail
                _script(d, "cc-sleeps", "sleep 60")
                return argv_of(d, a)
            h6.process_case(f"env-{label}-{cmd}", "env", prepare, expect, env, outs, timeout=150)

    def omp_refusal(d: Path, a: Path) -> Spec:  # the package's line is the last and only one of its own
        argv = refused_eval(d, a)

        def run_it(folder: Path) -> list[str]:
            status, err = h6._berth(folder, argv, {"OMP_NUM_THREADS": "abc"})
            own = [line for line in _lines(err) if not line.startswith(("libgomp:", "OMP:"))]
            problem = _status_problem(status, err.encode())
            return [problem] if problem else [] if status == 2 and len(own) == 1 else [f"wrong exit: {status}: {own[:3]}"]
        return Spec(custom=run_it)
    case("env-omp-garbage-refusal-own-line", "env", omp_refusal, 90)

    def human_render(d: Path, a: Path) -> Spec:  # a DISPLAY that names no server: the env warns once and shows nothing
        code = ("import gymnasium as gym, numpy as np, rlfd\n"
                "env = gym.make('USVBerthing-v0', backend='twin', render_mode='human')\n"
                "env.reset(seed=0)\n"
                "for _ in range(3): env.step(np.zeros(2, dtype=np.float32))\n"
                "env.close()\n")

        def run_it(folder: Path) -> list[str]:
            p = _spawn(folder, [], env={"DISPLAY": ":987", "MPLBACKEND": None}, python=["-c", code])
            status, _, err = _finish(p, 60)
            problem = _status_problem(status, err)
            return [problem] if problem else [] if status == 0 else [f"wrong exit: {status}: {_lines(err)[-2:]}"]
        return Spec(custom=run_it)
    case("env-display-no-server-render-human", "env", human_render, 90)


# -- 6. checkpoints that execute code or explode; symbolic links out of a run or an output -------------------------

EVIL_MARK = "PWNED"


def _no_mark(folder: Path, status: int) -> list[str]:
    marks = [str(p) for p in (folder, folder.parent.parent) if (p / EVIL_MARK).exists()]
    return [f"file outside --out: the checkpoint's pickle ran code ({marks})"] if marks else []


def _evil_checkpoint(path: Path, kind: str) -> None:
    """A file at ``path`` that would run code, explode or allocate absurdly if loaded without care."""
    import torch

    class Evil:
        def __reduce__(self) -> tuple:
            return (os.system, (f"touch {EVIL_MARK}",))
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "exec-torch":
        torch.save({"format": "x", "actor": Evil()}, path)
    elif kind == "exec-plain-pickle":
        path.write_bytes(pickle.dumps({"actor": Evil()}, protocol=2))
    elif kind == "exec-eval-builtin":
        path.write_bytes(b"cbuiltins\neval\n(V__import__('os').system('touch " + EVIL_MARK.encode() + b"')\ntR.")
    elif kind == "numpy-global":
        import numpy as np
        torch.save({"actor": np.zeros(3)}, path)
    elif kind == "zip-bomb":  # a torch zip whose pickle inflates to 512 MiB of zeros
        torch.save({"a": 1}, path)
        with zipfile.ZipFile(path) as z:
            members = {i.filename: z.read(i.filename) for i in z.infolist()}
        pkl = next(n for n in members if n.endswith("data.pkl"))
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
            for name, data in members.items():
                if name == pkl:
                    with z.open(name, "w", force_zip64=True) as f:
                        chunk = b"\0" * (1 << 20)
                        for _ in range(512):
                            f.write(chunk)
                else:
                    z.writestr(name, data)
    elif kind == "huge-storage":  # a tensor that declares 2**40 floats
        torch.save({"w": torch.zeros(4)}, path)
        with zipfile.ZipFile(path) as z:
            members = {i.filename: z.read(i.filename) for i in z.infolist()}
        pkl = next(n for n in members if n.endswith("data.pkl"))
        data = members[pkl]
        assert b"K\x04\x85" in data  # the size tuple (4,): BININT1 4, TUPLE1
        members[pkl] = data.replace(b"K\x04\x85", b"\x8a\x06" + (1 << 40).to_bytes(6, "little") + b"\x85", 1)
        with zipfile.ZipFile(path, "w") as z:
            for name, d in members.items():
                z.writestr(name, d)
    elif kind == "gzip":
        path.write_bytes(gzip.compress(b"\0" * (64 << 20)))
    else:
        raise ValueError(kind)


def _checkpoints() -> None:
    kinds = ("exec-torch", "exec-plain-pickle", "exec-eval-builtin", "numpy-global", "zip-bomb", "huge-storage", "gzip")
    slots: dict[str, tuple[str, Callable[[Path], list[str]]]] = {
        "export": ("run/checkpoints/last.pt", lambda d: ["export", "run", "--out", "o.fmu"]),
        "resume": ("run/checkpoints/last.pt", lambda d: ["train", "--algo", "td3", "--case", "1", "--out", "run", "--resume",
                                                         *TINY[2:], "--episodes", "3"]),
        "eval-snapshot": ("run/checkpoints/actor_ep00002.pt", lambda d: ["eval", "run", "--quiet"]),
        "robustness": ("run/checkpoints/last.pt", lambda d: ["robustness", "run", "--out", "o", "--cases", "1", "--speeds", "0",
                                                             "--directions", "1", "--quiet"]),
    }
    for slot, (rel, argv_of) in slots.items():
        for kind in kinds:
            if slot in ("robustness", "eval-snapshot") and kind not in ("exec-torch", "exec-eval-builtin", "zip-bomb"):
                continue

            def setup(d: Path, a: Path, rel: str = rel, argv_of: Callable = argv_of, kind: str = kind, slot: str = slot) -> list[str]:
                copy(a, "tiny", d, "run")
                if slot == "eval-snapshot":  # a slim run: the newest actor snapshot is what eval reads
                    (d / "run/checkpoints/last.pt").unlink()
                    for p in (d / "run/checkpoints").glob("actor_ep*.pt"):
                        p.unlink()
                _evil_checkpoint(d / rel, kind)
                return argv_of(d)
            _inproc_case(f"ckpt-{slot}-{kind}", "checkpoints", setup, "refuse", RUN_OUTPUTS, keep=[rel], after=_no_mark, timeout=120)

    def model(kind: str, as_zip: bool) -> Callable[[Path, Path], Spec]:
        def setup(d: Path, a: Path) -> Spec:
            from fmu.errors import UserError
            from rlfd.api import Model

            copy(a, "tiny", d, "run")
            _evil_checkpoint(d / "run/checkpoints/last.pt", kind)
            target = d / "run"
            if as_zip:
                with zipfile.ZipFile(d / "m.zip", "w") as z:
                    z.write(d / "run/config.json", "config.json")
                    z.write(d / "run/checkpoints/last.pt", "checkpoints/last.pt")
                shutil.rmtree(d / "run")
                target = d / "m.zip"
            def run_it(folder: Path) -> list[str]:
                try:
                    Model.load(target)
                except UserError:
                    return _no_mark(folder, 2)
                return _no_mark(folder, 0) or ["wrong result: accepted"]
            return Spec(custom=run_it)
        return setup
    for kind in ("exec-torch", "exec-eval-builtin", "zip-bomb", "huge-storage"):
        case(f"ckpt-model-load-{kind}", "checkpoints", model(kind, False), 120)
        case(f"ckpt-model-load-zip-{kind}", "checkpoints", model(kind, True), 120)

    def lying_zip(d: Path, a: Path) -> Spec:  # a member that says 1 KiB and inflates to 2 GiB
        from fmu.errors import UserError
        from rlfd.api import Model

        import zlib
        raw = zlib.compressobj(9, zlib.DEFLATED, -15)
        body = b"".join(raw.compress(b"\0" * (1 << 24)) for _ in range(128)) + raw.flush()
        with zipfile.ZipFile(d / "m.zip", "w") as z:
            z.writestr("config.json", (a / "tiny/config.json").read_bytes())
            info = zipfile.ZipInfo("checkpoints/last.pt")
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, b"\0" * 1024)
        data = bytearray((d / "m.zip").read_bytes())
        # swap the tiny member's deflate stream for the 2 GiB one (headers still say 1 KiB)
        with zipfile.ZipFile(io.BytesIO(bytes(data))) as z:
            info = z.getinfo("checkpoints/last.pt")
        start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
        new = bytes(data[:start]) + body
        (d / "m.zip").write_bytes(new)  # (the central directory is gone: the reader must refuse either way)
        return Spec(call=lambda: Model.load(d / "m.zip"), errors=(UserError,))
    case("ckpt-model-load-zip-lying-sizes", "checkpoints", lying_zip, 120)

    # symbolic links from a run directory or an output to a file outside it: the file must not change
    victim = "victim.txt"

    def linked(rel: str, text_of: Callable[[Path], bytes] | None = None) -> Callable[[Path], None]:
        def make(d: Path) -> None:
            path = d / rel
            data = text_of(d) if text_of else (path.read_bytes() if path.is_file() else b"the victim's own text\n")
            write(d, victim, data)
            if path.exists() or path.is_symlink():
                path.unlink()
            path.parent.mkdir(parents=True, exist_ok=True)
            path.symlink_to(os.path.relpath(d / victim, path.parent))
        return make
    resume = ["train", "--algo", "td3", "--case", "1", "--out", "run", "--resume", *TINY[2:], "--episodes", "4"]
    links: dict[str, tuple[Callable[[Path, Path], Any], Callable[[Path], None], list[str], list[str]]] = {
        # name: (prepare, make the link, argv, outputs)
        "resume-metrics": (lambda d, a: copy(a, "tiny", d, "run"), linked("run/metrics.csv"), resume, ["run"]),
        "resume-evaluations": (lambda d, a: copy(a, "tiny", d, "run"), linked("run/evaluations.csv"), resume, ["run"]),
        "resume-config": (lambda d, a: copy(a, "tiny", d, "run"), linked("run/config.json"), resume, ["run"]),
        "resume-provenance": (lambda d, a: copy(a, "tiny", d, "run"), linked("run/provenance.json"), resume, ["run"]),
        "resume-last-pt": (lambda d, a: copy(a, "tiny", d, "run"), linked("run/checkpoints/last.pt"), resume, ["run"]),
        "resume-final-test": (lambda d, a: copy(a, "tiny", d, "run"), linked("run/final_test.json"), resume, ["run"]),
        "resume-lock": (lambda d, a: copy(a, "tiny", d, "run"), linked("run/.lock"), resume, ["run"]),
        "train-fresh-lock": (lambda d, a: (d / "r").mkdir(), linked("r/.lock"),
                             ["train", "--algo", "td3", "--case", "1", "--out", "r", *TINY], ["r"]),
        "sweep-lock": (lambda d, a: copy(a, "s.toml", d), linked("o/.sweep/.lock"),
                       ["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"], ["o"]),
        "sweep-run-lock": (lambda d, a: copy(a, "s.toml", d), linked("o/td3-case1-seed0/.lock"),
                           ["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"], ["o"]),
        "eval-traj-out-sidecar": (lambda d, a: copy(a, "tiny", d, "run"), linked("o/case1_episode000.json"),
                                  ["eval", "run", "--quiet", "--traj-out", "o"], ["o"]),
        "simulate-sidecar": (lambda d, a: None, linked("o.json"), ["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"],
                             ["o.csv", "o.json"]),
        "view-html": (lambda d, a: traj(d, a), linked("o.html"), ["view", "t.csv", "--html", "o.html"], ["o.html"]),
        "plot-figure": (lambda d, a: traj(d, a), linked("o/harbor_plane.png"), ["plot", "t.csv", "--out", "o"], ["o"]),
        "robustness-cells": (lambda d, a: copy(a, "tiny", d, "run"), linked("o/cells.csv"),
                             ["robustness", "run", "--out", "o", "--cases", "1", "--speeds", "0", "--directions", "1", "--quiet"], ["o"]),
        "export-system-component": (lambda d, a: copy(a, "sys", d, "s"), linked("o/vessel.fmu"),
                                    ["export-system", "s/closed_loop_fmus.ssd", "--out", "o"], ["o"]),
        "fmu-build": (lambda d, a: None, linked("o/vessel.fmu"), ["fmu", "build", "--out", "o"], ["o"]),
        "report-figure": (lambda d, a: (copy(a, "s.toml", d), copy(a, "sweep_out", d, "so")), linked("figures/learning_curves.png"),
                          ["sweep", "s.toml", "--report", "so", "--out", "o.md"], ["o.md", "figures"]),
        "eval-map": (lambda d, a: copy(a, "tiny", d, "run"), linked("m.png"), ["eval", "run", "--quiet", "--starts", "2", "--map", "m.png"],
                     ["m.png"]),
    }
    failing_run = {"sweep-run-lock"}  # the sweep goes on and ends with exit 1 listing the run (docs/scaling.md)
    for name, (prepare, make, argv, outputs) in links.items():
        def setup(d: Path, a: Path, prepare: Callable = prepare, make: Callable = make, argv: list[str] = argv,
                  outputs: list[str] = outputs, expect: str = "run-failed" if name in failing_run else "either") -> Spec:
            prepare(d, a)
            make(d)
            return Spec(argv, expect=expect, keep=[victim], outputs=outputs)
        case(f"link-{name}-to-outside", "checkpoints", setup, 120)

    def config_passwd(d: Path, a: Path) -> Spec:  # a config.json that is a link to a system file: read, refused, untouched
        copy(a, "tiny", d, "run")
        (d / "run/config.json").unlink()
        (d / "run/config.json").symlink_to("/etc/passwd")
        return Spec(["eval", "run", "--quiet"], outputs=[])
    case("link-eval-config-to-etc-passwd", "checkpoints", config_passwd, 60)


# -- 7. the Python surfaces with wrong types and calls out of order --------------------------------------------------

def _api_errors() -> tuple[type, ...]:
    import gymnasium.error

    from fmu.errors import FMUError, UserError
    return (UserError, FMUError, ValueError, TypeError, gymnasium.error.Error)


def _env(backend: str = "twin", **kwargs: Any) -> Any:
    import gymnasium

    import rlfd  # noqa: F401 (registers the env)
    return gymnasium.make("USVBerthing-v0", backend=backend, **kwargs)


def _first_step(action: Any, backend: str = "twin", seed: int = 0) -> tuple[Any, float]:
    env = _env(backend)
    try:
        env.reset(seed=seed)
        obs, reward, *_ = env.step(action)
        return obs, float(reward)
    finally:
        env.close()


def _same_step_as(reference: Any, backend: str = "twin") -> Callable[[Any], None]:
    """A call that steps ``action`` and must give the step of the float32 ``reference`` (when it is accepted)."""
    def check(action: Any) -> None:
        import numpy as np
        obs, reward = _first_step(action, backend)
        want_obs, want_reward = _first_step(np.asarray(reference, dtype=np.float32), backend)
        if not (np.array_equal(obs, want_obs) and reward == want_reward):
            raise Wrong(f"the step of {action!r} is not that of {reference}: obs {obs} vs {want_obs}")
    return check


def _api() -> None:
    import numpy as np

    def api(name: str, call: Callable[[Path], Any], expect: str = "either", errors: tuple[type, ...] | None = None,
            timeout: float = 60) -> None:
        def setup(d: Path, a: Path) -> Spec:
            return Spec(call=lambda: call(d), expect=expect, errors=errors if errors is not None else _api_errors())
        case(f"api-{name}", "api", setup, timeout)

    ref = [0.5, -0.25]  # exactly representable in float16
    actions: dict[str, tuple[Callable[[], Any], str]] = {
        "float16": (lambda: np.array(ref, dtype=np.float16), "same"),
        "float64": (lambda: np.array(ref, dtype=np.float64), "same"),
        "list": (lambda: list(ref), "same"),
        "tuple": (lambda: tuple(ref), "same"),
        "numpy-scalars": (lambda: [np.float32(0.5), np.float64(-0.25)], "same"),
        "row-1x2": (lambda: np.array([ref], dtype=np.float32), "same-or-refuse"),
        "int-array": (lambda: np.array([1, 0]), "same-as-1-0"),
        "bool-array": (lambda: np.array([True, False]), "same-as-1-0-or-refuse"),
        "object-array": (lambda: np.array(ref, dtype=object), "same-or-refuse"),
        "torch-tensor": (lambda: __import__("torch").tensor(ref), "same"),
        "numpy-scalar": (lambda: np.float32(0.5), "refuse"),
        "zero-d-array": (lambda: np.array(0.5), "refuse"),
        "none": (lambda: None, "refuse"),
        "string": (lambda: "0.5,-0.25", "refuse"),
        "strings": (lambda: ["0.5", "-0.25"], "same-or-refuse"),
        "complex": (lambda: np.array([0.5 + 1j, -0.25]), "refuse"),
        "dict": (lambda: {"tau_u": 0.5, "tau_r": -0.25}, "refuse"),
        "huge-array": (lambda: np.zeros(50_000_000, dtype=np.float32), "refuse"),
        "three": (lambda: np.zeros(3, dtype=np.float32), "refuse"),
        "empty": (lambda: np.zeros(0, dtype=np.float32), "refuse"),
        "nested-ragged": (lambda: [[0.5], [-0.25, 0.0]], "refuse"),
        "object-with-none": (lambda: np.array([0.5, None], dtype=object), "refuse"),
        "torch-requires-grad": (lambda: __import__("torch").tensor(ref, requires_grad=True), "same-or-refuse"),
        "masked": (lambda: np.ma.masked_array(ref, mask=[True, False]), "same-or-refuse"),
        "float128": (lambda: np.array(ref, dtype=np.longdouble), "same"),
        "generator": (lambda: (x for x in ref), "refuse"),
    }
    for backend in ("twin", "fmu"):
        for name, (make, want) in actions.items():
            if backend == "fmu" and name not in ("float16", "int-array", "bool-array", "object-array", "torch-tensor", "complex",
                                                 "huge-array", "strings"):
                continue

            def call(d: Path, make: Callable = make, want: str = want, backend: str = backend) -> None:
                action = make()
                if want == "refuse":
                    _first_step(action, backend)
                    raise Wrong(f"a step with {type(action).__name__} {str(action)[:60]} was accepted")
                _same_step_as([1.0, 0.0] if "1-0" in want else ref, backend)(action)
            api(f"gym-{backend}-action-{name}", call, expect={"refuse": "refuse", "same": "ok"}.get(want, "either"),
                errors=(*_api_errors(), RuntimeError) if name.startswith("torch") else None)

    # reset's seed and options of other types
    def reset_with(**kwargs: Any) -> Callable[[Path], None]:
        def call(d: Path) -> None:
            env = _env()
            try:
                env.reset(**kwargs)
                env.step(np.zeros(2, dtype=np.float32))
            finally:
                env.close()
        return call
    for name, kwargs, expect in [
        ("seed-numpy-int", {"seed": np.int64(3)}, "either"), ("seed-bool", {"seed": True}, "either"),
        ("seed-float", {"seed": 1.5}, "refuse"), ("seed-string", {"seed": "1"}, "refuse"), ("seed-negative", {"seed": -5}, "refuse"),
        ("options-string", {"options": "case"}, "refuse"), ("options-list", {"options": [1]}, "either"),
        ("options-case-string", {"options": {"case": "1"}}, "refuse"), ("options-case-99", {"options": {"case": 99}}, "refuse"),
        ("options-case-bool", {"options": {"case": True}}, "refuse"), ("options-case-float", {"options": {"case": 1.0}}, "refuse"),
        ("options-case-numpy", {"options": {"case": np.int64(2)}}, "either"),
        ("options-start-string", {"options": {"start_state": "x"}}, "refuse"),
        ("options-start-nan", {"options": {"start_state": [float("nan")] * 6}}, "refuse"),
        ("options-start-short", {"options": {"start_state": [0.0] * 5}}, "refuse"),
        ("options-start-huge", {"options": {"start_state": [0, 0, 0, 1e300, 1e300, 0]}}, "refuse"),
        ("options-start-object", {"options": {"start_state": np.array([0, 0, 0, 8, 4, 3.1], dtype=object)}}, "either"),
        ("options-unknown", {"options": {"nope": 1}}, "either"),
        ("options-reach-numpy", {"options": {"reach": np.float32(0.5)}}, "either"),
    ]:
        api(f"gym-reset-{name}", reset_with(**kwargs), expect)

    # calls out of order, copies and pickles
    def order(body: Callable[[Any], Any], backend: str = "twin") -> Callable[[Path], None]:
        def call(d: Path) -> None:
            import gymnasium

            env = _env(backend)
            body(env)
            with contextlib.suppress(*_api_errors(), RuntimeError, gymnasium.error.Error):
                env.close()
        return call
    zero = lambda: np.zeros(2, dtype=np.float32)
    for backend in ("twin", "fmu"):
        bodies: dict[str, tuple[Callable[[Any], Any], str]] = {
            "close-twice": (lambda e: (e.reset(seed=0), e.close(), e.close()), "ok"),
            "step-after-close": (lambda e: (e.reset(seed=0), e.close(), e.step(zero())), "either"),
            "reset-after-close": (lambda e: (e.reset(seed=0), e.close(), e.reset(seed=0), e.step(zero())), "either"),
            "render-after-close": (lambda e: (e.reset(seed=0), e.close(), e.render()), "either"),
            "steps-after-termination": (lambda e: (e.reset(seed=0), [_finite_step(e, np.array([1.0, 1.0], dtype=np.float32))
                                                                      for _ in range(400)]), "either"),
            "reset-reset-step": (lambda e: (e.reset(seed=0), e.reset(seed=1), e.step(zero())), "ok"),
            "close-before-reset": (lambda e: e.close(), "ok"),
            "unwrapped-step-before-reset": (lambda e: e.unwrapped.step(zero()), "either"),  # AssertionError: gymnasium's own envs' way
            "shallow-copy-closed": (lambda e: (e.reset(seed=0), copying.copy(e.unwrapped).close(), e.step(zero())), "either"),
            "deepcopy-independent": (lambda e, b=backend: _copy_independent(e, copying.deepcopy, b), "either"),
            "pickle-independent": (lambda e, b=backend: _copy_independent(e, lambda x: pickle.loads(pickle.dumps(x)), b), "either"),
        }
        for name, (body, expect) in bodies.items():
            errors = None
            if "copy" in name or "pickle" in name:  # what copy and pickle raise for what they cannot copy
                errors = (*_api_errors(), RuntimeError, pickle.PicklingError, AttributeError)
            elif name == "unwrapped-step-before-reset":
                errors = (*_api_errors(), AssertionError, RuntimeError)
            else:  # a closed co-simulation master says so: RuntimeError("master is closed")
                errors = (*_api_errors(), RuntimeError)
            api(f"gym-{backend}-{name}", order(body, backend), expect, errors=errors)

    # the batched env
    def batched(actions: Callable[[], Any], want: str) -> Callable[[Path], None]:
        def call(d: Path) -> None:
            from rlfd.envs.batched import BatchedBerthingEnv
            env = BatchedBerthingEnv(2)
            env.reset()
            got = env.step(actions())[0]
            if want == "refuse":
                raise Wrong("accepted")
            env2 = BatchedBerthingEnv(2)
            env2.reset()
            if not np.array_equal(got, env2.step(np.array([ref, ref], dtype=np.float32))[0]):
                raise Wrong("another result than float32 actions")
        return call
    for name, make, want in [("float16", lambda: np.array([ref, ref], dtype=np.float16), "same"),
                             ("flat-4", lambda: np.array(ref + ref), "same"),
                             ("one-row", lambda: np.array([ref]), "refuse"), ("three-rows", lambda: np.zeros((3, 2)), "refuse"),
                             ("nan", lambda: np.full((2, 2), np.nan), "refuse"), ("object", lambda: np.array([ref, ref], dtype=object), "same"),
                             ("scalar", lambda: np.float32(0.5), "refuse")]:
        api(f"batched-action-{name}", batched(make, want), "refuse" if want == "refuse" else "either")
    for name, kwargs, expect in [("num-envs-numpy", {"num_envs": np.int32(2)}, "either"), ("num-envs-float", {"num_envs": 2.0}, "refuse"),
                                 ("num-envs-bool", {"num_envs": True}, "refuse"), ("disturbance-short", {"num_envs": 2, "disturbance": [0, 1]}, "refuse"),
                                 ("disturbance-string", {"num_envs": 2, "disturbance": "x"}, "refuse"),
                                 ("disturbance-nan", {"num_envs": 2, "disturbance": [float("nan")] * 3}, "refuse")]:
        def make_batched(d: Path, kwargs: dict = kwargs) -> None:
            from rlfd.envs.batched import BatchedBerthingEnv
            env = BatchedBerthingEnv(**kwargs)
            env.reset()
            obs = env.step(np.zeros((env.num_envs, 2)))[0]
            if not np.all(np.isfinite(obs)):
                raise Wrong(f"non-finite observation {obs}")
        api(f"batched-{name}", make_batched, expect)

    # rlfd.api.Model
    def model_call(body: Callable[[Any], Any]) -> Callable[[Path], None]:
        def call(d: Path) -> None:
            from rlfd.api import Model
            body(Model.load(d.parent.parent / "assets" / "tiny"))
        return call
    obs9 = lambda: np.zeros(9, dtype=np.float32)

    def predict_same(make: Callable[[], Any]) -> Callable[[Any], None]:
        def body(m: Any) -> None:
            got = m.predict(make())[0]
            want = m.predict(obs9())[0]
            if got.shape[-1] != 2 or not np.array_equal(got.reshape(-1)[:2], want):
                raise Wrong(f"predict of {type(make()).__name__} gave {got}, of float32 zeros {want}")
        return body
    for name, body, expect in [
        ("predict-float16", predict_same(lambda: np.zeros(9, dtype=np.float16)), "either"),
        ("predict-list", predict_same(lambda: [0.0] * 9), "either"),
        ("predict-torch", predict_same(lambda: __import__("torch").zeros(9)), "either"),
        ("predict-int", predict_same(lambda: np.zeros(9, dtype=np.int64)), "either"),
        ("predict-batch", predict_same(lambda: np.zeros((3, 9), dtype=np.float32)), "either"),
        ("predict-short", lambda m: m.predict(np.zeros(5, dtype=np.float32)), "refuse"),
        ("predict-zero-d", lambda m: m.predict(np.float32(0)), "refuse"),
        ("predict-strings", lambda m: m.predict(["a"] * 9), "refuse"),
        ("predict-none", lambda m: m.predict(None), "refuse"),
        ("predict-3d", lambda m: m.predict(np.zeros((2, 2, 9), dtype=np.float32)), "either"),
        ("evaluate-numpy-int", lambda m: m.evaluate(np.int64(1)), "either"),
        ("evaluate-bool", lambda m: m.evaluate(True), "refuse"),
        ("evaluate-float", lambda m: m.evaluate(1.5), "refuse"),
        ("evaluate-string", lambda m: m.evaluate("1"), "refuse"),
        ("learn-numpy-int", lambda m: m.learn(np.int64(1)), "either"),
        ("learn-float", lambda m: m.learn(1.5), "refuse"),
        ("learn-huge", lambda m: m.learn(2 ** 64), "refuse"),
        ("learn-timesteps-huge", lambda m: m.learn(total_timesteps=10 ** 30), "refuse"),
        ("save-bytes-path", lambda m: m.save(b"m.zip"), "either"),
        ("save-int-path", lambda m: m.save(5), "refuse"),
    ]:
        api(f"model-{name}", model_call(body), expect, timeout=30 if "huge" in name else 60)

    # the FMU runtime and the co-simulation master
    def instance(body: Callable[[Any], Any], version: int = 2) -> Callable[[Path], None]:
        def call(d: Path) -> None:
            from fmu.fmi.instance import FMU
            if version == 2:
                from fmu.fmi.runtime import FMUInstance as Instance
            else:
                from fmu.fmi.runtime3 import FMU3Instance as Instance
            fmu = FMU(d.parent.parent / "assets" / ("vessel.fmu" if version == 2 else "vessel3.fmu"))
            i = Instance(fmu)
            i.setup()
            try:
                body(i)
            finally:
                i.free()
        return call
    from decimal import Decimal
    from fractions import Fraction
    for version in (2, 3):
        for name, body, expect in [
            ("step-numpy-float", lambda i: i.do_step(np.float32(0), np.float32(1)), "either"),
            ("step-0d-array", lambda i: i.do_step(np.array(0.0), np.array(1.0)), "either"),
            ("step-decimal", lambda i: i.do_step(Decimal(0), Decimal(1)), "either"),
            ("step-fraction", lambda i: i.do_step(Fraction(0), Fraction(1, 3)), "either"),
            ("step-bool", lambda i: i.do_step(False, True), "either"),
            ("step-string", lambda i: i.do_step("0", "1"), "refuse"),
            ("step-array", lambda i: i.do_step(np.zeros(2), 1.0), "refuse"),
            ("inputs-float16", lambda i: i.set_inputs(np.array([0.5, 0.25], dtype=np.float16)), "either"),
            ("inputs-bool", lambda i: i.set_inputs(np.array([True, False])), "either"),
            ("inputs-torch", lambda i: i.set_inputs(__import__("torch").tensor([0.5, 0.25])), "either"),
            ("inputs-huge", lambda i: i.set_inputs(np.zeros(50_000_000)), "refuse"),
            ("inputs-none", lambda i: i.set_inputs(None), "refuse"),
            ("value-numpy", lambda i: i.set_value("m11", np.float64(30.0)), "either"),
            ("value-array", lambda i: i.set_value("m11", np.array([1.0, 2.0])), "refuse"),
            ("value-none", lambda i: i.set_value("m11", None), "refuse"),
            ("value-bytes-name", lambda i: i.set_value(b"m11", 1.0), "refuse"),
        ]:
            api(f"runtime{version}-{name}", instance(body, version), expect, errors=(*_api_errors(), __import__("ctypes").ArgumentError))

    def master(body: Callable[[Any], Any]) -> Callable[[Path], None]:
        def call(d: Path) -> None:
            from fmu.cosim.ssp import load_system
            m = load_system(ROOT / "examples" / "systems" / "vessel_harbor.ssd")
            try:
                body(m)
            finally:
                m.close()
        return call

    def handle(m: Any) -> Any:
        return m.external_handle(list(m.external_names)[:1])
    for name, body, expect in [
        ("step-before-initialize", lambda m: m.step(), "refuse"),
        ("close-twice-then-step", lambda m: (m.initialize(), m.close(), m.close(), m.step()), "refuse"),
        ("reset-after-close", lambda m: (m.initialize(), m.close(), m.reset(), m.step()), "either"),
        ("run-negative-steps", lambda m: m.run(steps=-1), "either"),
        ("run-float-steps", lambda m: m.run(steps=2.5), "either"),
        ("run-huge-steps", lambda m: m.run(steps=10 ** 12), "refuse"),
        ("run-stop-inf", lambda m: m.run(stop_time=float("inf")), "refuse"),
        ("run-stop-nan", lambda m: m.run(stop_time=float("nan")), "refuse"),
        ("initialize-start-nan", lambda m: (m.initialize(start_time=float("nan")), m.step()), "refuse"),
        ("initialize-start-string", lambda m: m.initialize(start_time="0"), "either"),
        ("initialize-unknown-component", lambda m: m.initialize(parameters={"nope": {"a": 1.0}}), "refuse"),
        ("initialize-parameter-string", lambda m: m.initialize(parameters={"vessel": {"m11": "heavy"}}), "refuse"),
        ("initialize-parameter-array", lambda m: m.initialize(parameters={"vessel": {"m11": np.ones(3)}}), "refuse"),
        ("external-string", lambda m: (m.initialize(), m.set_external(handle(m), "abc")), "refuse"),
        ("external-too-long", lambda m: (m.initialize(), m.set_external(handle(m), np.zeros(5))), "refuse"),
        ("external-nan-then-step", lambda m: (m.initialize(), m.set_external(handle(m), float("nan")), m.step()), "either"),
        ("output-handle-unknown", lambda m: m.output_handle("nope.x"), "refuse"),
        ("output-handle-int", lambda m: m.output_handle(5), "refuse"),
    ]:
        api(f"master-{name}", master(body), expect, errors=(*_api_errors(), RuntimeError, OverflowError),
            timeout=30 if "huge" in name else 60)


def _finite_step(env: Any, action: Any) -> None:
    import numpy as np
    obs, reward, terminated, truncated, info = env.step(action)
    if not (np.all(np.isfinite(obs)) and np.isfinite(reward)):
        raise Wrong(f"a non-finite step after the episode ended: {obs}, {reward}")


def _copy_independent(env: Any, duplicate: Callable[[Any], Any], backend: str) -> None:
    """A copy of a stepped env steps on its own: the original's next step is what it would be without the copy."""
    import numpy as np
    zero = np.zeros(2, dtype=np.float32)
    push = np.array([1.0, 0.5], dtype=np.float32)
    env.reset(seed=0)
    env.step(zero)
    twin = duplicate(env)
    for _ in range(5):
        twin.step(push)
    got = env.step(zero)[0]
    with contextlib.suppress(Exception):
        twin.close()
    fresh = _env(backend)
    fresh.reset(seed=0)
    fresh.step(zero)
    want = fresh.step(zero)[0]
    fresh.close()
    if not np.array_equal(got, want):
        raise Wrong(f"stepping a copy moved the original: {got} instead of {want}")


# -- 8. the viewer's server ---------------------------------------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _server(folder: Path, extra: list[str] | None = None, close: tuple[int, ...] = ()) -> Any:
    """``berth view t.csv --serve`` on a free port: yields (process, port) once it answers; killed after."""
    port = _free_port()
    err = open(folder / "server.err", "wb")  # a file, not a pipe: a chatty server must not block on a full pipe
    p = _spawn(folder, ["view", "t.csv", "--serve", "--port", str(port), *(extra or [])], close=close,
               stdout=subprocess.DEVNULL, stderr=err)
    err.close()
    try:
        deadline = time.time() + 60
        while time.time() < deadline and p.poll() is None:
            with contextlib.suppress(OSError):
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            time.sleep(0.3)
        yield p, port
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def _request(port: int, raw: bytes, timeout: float = 10) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        s.sendall(raw)
        chunks = []
        with contextlib.suppress(socket.timeout, ConnectionResetError):
            while True:
                chunk = s.recv(65536)
                if not chunk:
                    break
                chunks.append(chunk)
                if sum(map(len, chunks)) > 4 << 20:
                    break
        return b"".join(chunks)


def _get(port: int, path: str, timeout: float = 10) -> bytes:
    return _request(port, f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode("latin-1"), timeout)


def _answers(port: int, seconds: float = 5) -> str | None:
    """None when the page is served within ``seconds``, else what went wrong."""
    start = time.time()
    try:
        reply = _get(port, "/static/", seconds)
    except OSError as exc:
        return f"the page is not served ({exc})"
    if not reply.startswith(b"HTTP/1.1 200") or b"<html" not in reply.lower():
        return f"the page is not served: {reply[:80]!r}"
    if time.time() - start > seconds:
        return f"the page took {time.time() - start:.1f} s"
    return None


def _server_err(folder: Path) -> bytes:
    return (folder / "server.err").read_bytes() if (folder / "server.err").exists() else b""


def _server_end(p: subprocess.Popen, folder: Path) -> list[str]:
    """The server still runs; Ctrl-C ends it with 0; its stderr holds no traceback nor a line per request."""
    if p.poll() is not None:
        return [f"wrong exit: the server died ({p.returncode}): {_lines(_server_err(folder))[-2:]}"]
    os.killpg(p.pid, signal.SIGINT)
    status, _, _ = _finish(p, 30)
    err = _server_err(folder)
    problem = _status_problem(status, err)
    if problem:
        return [problem]
    noise = [line for line in _lines(err) if not line.startswith(("  #", "playing "))]
    if noise:
        return [f"more than one stderr line: the server said {noise[:3]}"]
    return [] if status == 0 else [f"wrong exit: {status} after Ctrl-C"]


def _serve_cases() -> None:
    def served(name: str, attack: Callable[[int], list[str]], extra: list[str] | None = None, timeout: float = 120) -> None:
        def setup(d: Path, a: Path) -> Spec:
            traj(d, a)

            def run_it(folder: Path) -> list[str]:
                with _server(folder, extra) as (p, port):
                    problem = _answers(port, 20)
                    if problem:
                        return [f"wrong exit: the server did not start: {problem} {_lines(_server_err(folder))[-2:]}"]
                    problems = attack(port)
                    if not problems:
                        problem = _answers(port)
                        problems = [f"hang: after the attack {problem}"] if problem else []
                    return problems or _server_end(p, folder)
            return Spec(custom=run_it)
        case(f"serve-{name}", "serve", setup, timeout)

    def traversal(port: int) -> list[str]:
        leaked, failed = [], []
        for path in ["/static/../../../../etc/passwd", "/static/..%2f..%2f..%2f..%2fetc%2fpasswd",
                     "/static/%2e%2e/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd", "/static//etc/passwd", "/static/%2fetc%2fpasswd",
                     "/static/....//....//....//etc/passwd", "/static/..\\..\\..\\etc\\passwd", "/static/%00", "/static/x%00.js",
                     "//etc/passwd", "/../../etc/passwd", "/static/" + "%2e%2e%2f" * 12 + "etc/passwd", "/static/\u2025/etc/passwd",
                     "/static/%c0%ae%c0%ae/%c0%ae%c0%ae/etc/passwd", "/static/" + "a/" * 2000 + "x", "/static/" + "x" * 100_000]:
            reply = _get(port, path.encode("utf-8").decode("latin-1"))
            if b"root:" in reply:
                leaked.append(path[:60])
            elif reply.startswith(b"HTTP/1.1 5"):
                failed.append(path[:40])
        return [f"file outside --out: served {leaked}"] if leaked else [f"traceback: 5xx for {failed}"] if failed else []
    served("path-traversal", traversal)

    def huge_header(port: int) -> list[str]:
        with contextlib.suppress(OSError):
            _request(port, b"GET /static/ HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * (8 << 20) + b"\r\n\r\n", 20)
        with contextlib.suppress(OSError):
            _request(port, b"GET /static/ HTTP/1.1\r\n" + b"X-H: a\r\n" * 200_000 + b"\r\n", 20)
        with contextlib.suppress(OSError):
            _request(port, b"GET /" + b"a" * (4 << 20) + b" HTTP/1.1\r\n\r\n", 20)
        return []
    served("huge-header", huge_header)

    def huge_body(port: int) -> list[str]:
        with contextlib.suppress(OSError):
            with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
                s.sendall(b"POST /static/ HTTP/1.1\r\nHost: x\r\nContent-Length: 10000000000\r\n\r\n")
                chunk = b"\0" * (1 << 20)
                for _ in range(200):
                    s.sendall(chunk)
        with contextlib.suppress(OSError):
            _request(port, b"POST / HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n\r\n" + b"100000\r\n" + b"a" * 0x100000 + b"\r\n" * 50, 10)
        return []
    served("huge-body", huge_body, timeout=150)

    def many(port: int) -> list[str]:
        socks = []
        try:
            for _ in range(200):
                s = socket.create_connection(("127.0.0.1", port), timeout=10)
                s.sendall(b"GET /static/ HTTP/1.1\r\nHost: x\r\n\r\n")
                socks.append(s)
            problem = _answers(port, 10)
            return [f"hang: with 200 connections open {problem}"] if problem else []
        finally:
            for s in socks:
                s.close()
    served("200-connections", many)

    def websockets(port: int) -> list[str]:
        import base64
        socks = []
        try:
            for i in range(60):
                s = socket.create_connection(("127.0.0.1", port), timeout=10)
                key = base64.b64encode(os.urandom(16)).decode()
                s.sendall(f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                          f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\nOrigin: http://127.0.0.1:{port}\r\n\r\n".encode())
                socks.append(s)  # never read: the scene's commands pile up in the server
            time.sleep(2)
            problem = _answers(port, 10)
            return [f"hang: with 60 WebSockets that never read {problem}"] if problem else []
        finally:
            for s in socks:
                s.close()
    served("60-websockets-never-read", websockets)

    def slowloris(port: int) -> list[str]:
        socks = []
        try:
            for _ in range(50):
                s = socket.create_connection(("127.0.0.1", port), timeout=10)
                s.sendall(b"GET /static/ HTTP/1.1\r\nHost: x\r\n")
                socks.append(s)
            for second in range(8):
                for s in socks:
                    with contextlib.suppress(OSError):
                        s.sendall(b"X-a: b\r\n")
                problem = _answers(port, 3)
                if problem:
                    return [f"hang: under a slowloris of 50 connections ({second} s) {problem}"]
                time.sleep(1)
            return []
        finally:
            for s in socks:
                s.close()
    served("slowloris-50", slowloris, timeout=150)

    def garbage(port: int) -> list[str]:
        for raw in [os.urandom(4096), b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03" + os.urandom(500), b"\r\n" * 10000,
                    b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n\r\n",
                    b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: x\r\n"
                    b"Sec-WebSocket-Version: 13\r\n\r\n" + os.urandom(2000), b"GET /static/ HTTP/9.9\r\n\r\n", b"\0" * 100_000]:
            with contextlib.suppress(OSError):
                _request(port, raw, 5)
        return []
    served("garbage-bytes", garbage)

    def port_case(name: str, argv_of: Callable[[Path, int], list[str]], hold: bool) -> None:
        def setup(d: Path, a: Path) -> Spec:
            traj(d, a)

            def run_it(folder: Path) -> list[str]:
                port = _free_port()
                holder = socket.socket()
                if hold:
                    holder.bind(("127.0.0.1", port))
                    holder.listen(1)
                try:
                    status, err = h6._berth(folder, argv_of(folder, port), timeout=60)
                finally:
                    holder.close()
                return h6._verdict(status, err, "refuse", {}, {}, [])
            return Spec(custom=run_it)
        case(f"serve-{name}", "serve", setup, 90)
    port_case("port-0", lambda f, port: ["view", "t.csv", "--serve", "--port", "0"], False)
    port_case("port-in-use", lambda f, port: ["view", "t.csv", "--serve", "--port", str(port)], True)

    def stopped(signum: int) -> Callable[[Path, Path], Spec]:
        def setup(d: Path, a: Path) -> Spec:
            traj(d, a)

            def run_it(folder: Path) -> list[str]:
                with _server(folder) as (p, port):
                    problem = _answers(port, 20)
                    if problem:
                        return [f"wrong exit: the server did not start: {problem}"]
                    os.killpg(p.pid, signum) if signum == signal.SIGHUP else p.send_signal(signum)
                    status, _, _ = _finish(p, 30)
                err = _server_err(folder)
                problem = _status_problem(status if status != -signum else 0, err)
                if problem:
                    return [problem]
                return [] if status in (0, -signum, 128 + signum) else [f"wrong exit: {status} after {signal.Signals(signum).name}"]
            return Spec(custom=run_it)
        return setup
    case("serve-sigterm", "serve", stopped(signal.SIGTERM), 90)
    case("serve-sighup", "serve", stopped(signal.SIGHUP), 90)

    def closed_stdout(d: Path, a: Path) -> Spec:
        traj(d, a)

        def run_it(folder: Path) -> list[str]:
            with _server(folder, close=(1,)) as (p, port):
                problem = _answers(port, 20)
                if problem:
                    return [f"wrong exit: with stdout closed the server did not serve: {problem} {_lines(_server_err(folder))[-2:]}"]
                return _server_end(p, folder)
        return Spec(custom=run_it)
    case("serve-stdout-closed", "serve", closed_stdout, 90)


_fds()
_signals()
_concurrent()
_files()
_environment()
_checkpoints()
_api()
_serve_cases()


# ---- the driver: the fourth pass's runner, with groups and reusable assets ----------------------------------------

def run_pass(name: str, script: str, description: str) -> int:
    """The command line of a pass on the fourth pass's runner (this pass's and the later ones'): ``name`` names its
    scratch folders and its default output, ``script`` is its file (run again as the workers and for the assets)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", default=f"{name}.failures.json", help="the failing cases (JSON)")
    parser.add_argument("--group", action="append", default=[], help="run this group only (repeatable; --list shows them)")
    parser.add_argument("--only", action="append", default=[], help="cases whose name holds this (repeatable)")
    parser.add_argument("--list", action="store_true", help="list the cases (and the groups) and exit")
    parser.add_argument("--base", help="the scratch folder: its assets are made once and reused (kept afterwards)")
    parser.add_argument("--code", default=str(ROOT), help="the checkout of the package to test (default: this one)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--assets", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        h4.worker(Path(args.worker))
        return 0
    if args.assets:
        h4.make_assets(Path(args.assets))
        return 0
    names = [n for n, c in h4.CASES.items() if (not args.group or c.group in args.group)
             and (not args.only or any(o in n for o in args.only))]
    if args.list:
        print("\n".join(names))
        groups: dict[str, int] = {}
        for n in names:
            groups[h4.CASES[n].group] = groups.get(h4.CASES[n].group, 0) + 1
        print(f"{len(names)} cases: " + ", ".join(f"{g} {k}" for g, k in groups.items()), file=sys.stderr)
        return 0
    base = Path(args.base).resolve() if args.base else Path(tempfile.mkdtemp(prefix=f"{name}-"))
    base.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(Path(args.code).resolve()), "USV_BERTHING_CACHE": str(base / "cache"),
           "MPLBACKEND": "Agg", "PYTHONHASHSEED": "0"}
    env.pop("DISPLAY", None)
    started = time.time()
    if not (base / "assets" / "sweep_out").is_dir():
        shutil.rmtree(base / "assets", ignore_errors=True)
        subprocess.run([sys.executable, script, "--assets", str(base)], env=env, cwd=base, check=True, stdout=subprocess.DEVNULL)
    results = h4.drive(names, base, env, sys.stdout, script)
    failing = h4.summarise(results, args.out, started)
    if not args.base:
        shutil.rmtree(base, ignore_errors=True)
    else:
        shutil.rmtree(base / "cases", ignore_errors=True)
    return 1 if failing else 0



def main() -> int:
    return run_pass("hostile_pass_7", __file__, __doc__.splitlines()[0])

if __name__ == "__main__":
    sys.exit(main())
