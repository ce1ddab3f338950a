"""The eighth hostile pass of issue 31 (docs/reliability.md, the passes and what they guarantee): new angles
on ``berth`` and the package's Python surfaces, run and judged by the fourth pass's runner
(``experiments/hostile_pass_4.py``), with the sixth and seventh passes' process helpers (``hostile_pass_6.py``,
``hostile_pass_7.py``).

    .venv/bin/python experiments/hostile_pass_8.py [--group NAME]... [--only SUBSTRING]... [--list]
                     [--base DIR] [--out failures.json] [--code CHECKOUT]

The options are the seventh pass's: ``--group`` runs one group (repeatable; ``--list`` shows the groups and
their counts), ``--base DIR`` keeps the assets (a tiny run, FMUs, a sweep, the reference runs this pass
compares with) in DIR for the next call, ``--code CHECKOUT`` tests another checkout. The page that rests on
it is docs/reliability.md. The whole pass is 425 cases in eight groups, about 15 minutes on a 2-core machine
training two runs at the same time (interp 65 cases 2.5 min, limits 54 6.7 min, resume 31 3 min, sweep 28 1.6 min,
numbers 87 10 s, geometry 31 10 s, fmi 70 10 s, gym 59 16 s), e.g. one group at a time:

    for g in interp limits resume sweep numbers geometry fmi gym; do
        .venv/bin/python experiments/hostile_pass_8.py --base /tmp/hp8 --group $g --out hp8-$g.json; done

The angles the first seven passes did not take:

- ``interp``: the interpreter's own switches: ``-O``, ``-OO`` and ``PYTHONOPTIMIZE`` (an ``assert`` that
  validated would vanish; help text built from docstrings would), ``-W error``, ``-X dev``, ``-B``,
  ``PYTHONHASHSEED`` values, another working folder and absolute paths: simulate, eval and a tiny train
  (td3, sgac) must give byte-identical results (docs/training.md, "Reproducing a run"; docs/conventions.md
  §7), ``fmu build`` the same FMU, and a hostile input the same one-line refusal;
- ``limits``: resource limits: RLIMIT_FSIZE (a write past it fails with EFBIG; gcc dies of SIGXFSZ),
  RLIMIT_NOFILE, RLIMIT_AS and RLIMIT_CPU (SIGXCPU) for every writing command, and a working folder removed
  before ``berth`` starts (RLIMIT_NPROC is not enforced for root, the user these passes run as);
- ``resume``: ``train --resume`` with other flags (episodes, seed, learner, case, starts, backend, a setting,
  the bookkeeping), a run's harbour or disturbance file edited before the resume, two resumes at once;
- ``sweep``: a sweep whose training process is killed with SIGKILL (reported in one line, resumed by the
  next sweep to the unbroken result), seeds that TOML writes alike (``-0``, ``0x1``, ``1_000``), grids of
  10,000 and 100,001 seeds, odd variant names and empty variants;
- ``numbers``: Unicode digits, ``1_000``, ``0x10``, ``1e309``, ``-0`` and subnormals in ``--set``, sweep TOML,
  harbour and disturbance JSON, ``--start X,Y,PSI`` and integer flags;
- ``geometry``: one harbour written differently (clockwise, another first vertex, collinear vertices, a
  closing vertex, 10,000 vertices, moved 90 km, scaled) must simulate alike; headings written modulo 360;
  approach regions in either orientation draw the same poses;
- ``fmi``: the FMUs the package builds in fmpy (FMI 2.0 and 3.0) with hostile step sizes and calls out of
  order (the status, never a silent NaN or a crash), an FMU instance and the gym env used from two threads,
  ``os.fork`` after an FMU is loaded;
- ``gym``: ``gymnasium.utils.env_checker.check_env`` over the env's options, observations inside
  ``observation_space``, ``reset(seed=s)`` twice, gymnasium's wrappers and vector envs (Sync, Async with fork
  and spawn) of USVBerthing-v0.

Each case's expectation cites the docs page it rests on; where the docs are silent the case says
"undocumented" and expects what a user of the field would. Verdicts as in the seventh pass (ok, traceback,
hang, wrong exit, more than one stderr line, output folder changed, input destroyed, file outside --out,
wrong result).
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hostile_pass_4 as h4  # noqa: E402 (the runner, the judge and the shared assets)
import hostile_pass_6 as h6  # noqa: E402 (berth as a process and its judgement)
import hostile_pass_7 as h7  # noqa: E402 (processes with other descriptors, snapshots, in-process berth)
from hostile_pass_4 import ROOT, TINY, Spec, copy, traj, write  # noqa: E402

h4.CASES.clear()  # this pass's cases only (importing the sixth and seventh passes registered theirs)
case = h4.case
OUTS = h6.RUN_OUTPUTS
ACTIONS = "tau_u,tau_r\n" + "".join(f"{0.3 + 0.2 * ((k * 7) % 5) / 4:.3f},{((k * 3) % 7 - 3) / 6:.3f}\n" for k in range(80))
SWEEP6 = ('title = "six"\nalgos = ["td3"]\ncases = [1]\nseeds = [0, 1]\nepisodes = 6\nbackend = "twin"\n'
          'run_dir = "{algo}-case{case}-seed{seed}"\n'
          '[settings]\nwarmup_steps = 50\nbatch_size = 16\ncheckpoint_every = 1\neval_every = 2\n')


def _tiny(**changes: str) -> list[str]:
    """The fourth pass's tiny training flags with some values changed (``episodes="4"``, ``seed="1"``)."""
    flags = list(TINY)
    for key, value in changes.items():
        flag = "--" + key.replace("_", "-")
        if flag in flags:
            flags[flags.index(flag) + 1] = value
        else:
            flags += [flag, value]
    return flags


def _train(out: str, algo: str = "td3", **changes: str) -> list[str]:
    return ["train", "--algo", algo, "--case", "1", "--out", out, *_tiny(**changes)]


def _python(folder: Path, args: list[str], *, env: dict[str, str | None] | None = None,
            limits: tuple[tuple[int, int], ...] = (), remove_cwd: bool = False, timeout: float = 150,
            stdin: Any = subprocess.DEVNULL) -> tuple[int | str, str, str]:
    """``python ARGS`` in ``folder`` with ``env`` changes, resource ``limits`` ((RLIMIT, value), soft = hard) and
    optionally its working folder removed before Python starts: (status or "hang", stdout, stderr)."""
    full = h6.changed_environment(env)
    where = str(folder)

    def prepare() -> None:
        for which, value in limits:
            resource.setrlimit(which, (value, value))
        if remove_cwd:
            os.rmdir(where)

    p = subprocess.Popen([sys.executable, *args], cwd=folder, stdin=stdin, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=full, start_new_session=True,
                         preexec_fn=prepare if limits or remove_cwd else None)
    status, out, err = h7._finish(p, timeout)
    return status, (out or b"").decode("utf-8", "replace"), (err or b"").decode("utf-8", "replace")


def _berth(folder: Path, argv: list[str], flags: tuple[str, ...] = (), **kw: Any) -> tuple[int | str, str, str]:
    return _python(folder, [*flags, "-m", "rlfd.cli", *argv], **kw)


def _reference(a: Path, key: str, build: Callable[[Path], None]) -> Path:
    """A reference result of this pass, made once in the assets (``--base`` keeps it for the next group)."""
    folder = a / "p8" / key
    if not (folder / ".done").is_file():
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        build(folder)
        (folder / ".done").write_text("")
    return folder


def _berth_ok(folder: Path, argv: list[str], env: dict[str, str | None] | None = None) -> None:
    status, _, err = _berth(folder, argv, env=env, timeout=300)
    assert status == 0, f"reference {argv}: exit {status}: {err[-400:]}"


def _ref_run(a: Path, episodes: int) -> Path:
    return _reference(a, f"train{episodes}", lambda f: _berth_ok(f, _train("r", episodes=str(episodes)))) / "r"


# ---- comparing results --------------------------------------------------------------------------------------

def _table(path: Path) -> list[list[str]]:
    """A run's CSV table without its wall_time column (the one column a rerun may change: docs/training.md)."""
    rows = [line.split(",") for line in path.read_text().splitlines()]
    drop = rows[0].index("wall_time") if rows and "wall_time" in rows[0] else None
    return [[c for i, c in enumerate(r) if i != drop] for r in rows]


def _tensors(value: Any, prefix: str = "") -> dict[str, Any]:
    """Every tensor and number of a checkpoint, by its path (time-like entries left out)."""
    import torch

    found: dict[str, Any] = {}
    if isinstance(value, dict):
        for k, v in value.items():
            if "time" not in str(k):
                found.update(_tensors(v, f"{prefix}/{k}"))
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            found.update(_tensors(v, f"{prefix}/{i}"))
    elif isinstance(value, torch.Tensor):
        found[prefix] = value
    elif isinstance(value, (int, float, str, bool)):
        found[prefix] = value
    return found


def _same_checkpoint(a: Path, b: Path) -> str | None:
    import torch

    x, y = (_tensors(torch.load(p, weights_only=True, map_location="cpu")) for p in (a, b))
    if set(x) != set(y):
        return f"entries {sorted(set(x) ^ set(y))[:3]}"
    for k in x:
        same = torch.equal(x[k], y[k]) if isinstance(x[k], torch.Tensor) and isinstance(y[k], torch.Tensor) else x[k] == y[k]
        if not same:
            return k
    return None


def _run_differs(run: Path, ref: Path, checkpoint: bool = True) -> list[str]:
    """How a training run differs from the reference (docs/reliability.md, "What resume promises")."""
    if not (run / "final_test.json").is_file():
        return [f"wrong result: {run.name} is not finished ({sorted(p.name for p in run.iterdir()) if run.is_dir() else 'missing'})"]
    problems = [f"wrong result: {name} differs from the reference run's" for name in ("metrics.csv", "evaluations.csv")
                if _table(run / name) != _table(ref / name)]
    if json.loads((run / "final_test.json").read_text()) != json.loads((ref / "final_test.json").read_text()):
        problems.append("wrong result: final_test.json differs from the reference run's")
    if checkpoint and (ref / "checkpoints" / "last.pt").is_file():
        bad = _same_checkpoint(run / "checkpoints" / "last.pt", ref / "checkpoints" / "last.pt")
        if bad:
            problems.append(f"wrong result: checkpoints/last.pt differs from the reference's in {bad}")
    return problems


def _sidecar(path: Path) -> dict:
    """A trajectory's sidecar without what names the files it came from (their paths may be spelled otherwise)."""
    data = json.loads(path.read_text())
    for key in ("controller", "run"):
        if isinstance(data.get(key), dict):
            data[key] = {k: v for k, v in data[key].items() if not k.endswith("_file") and k not in ("path", "run_dir")}
    data.pop("run_dir", None)
    return data


def _trajectories_differ(out: Path, ref: Path) -> list[str]:
    """CSV byte for byte, sidecars but for file names (docs/conventions.md §7: deterministic within a backend)."""
    names = sorted(p.name for p in ref.glob("*.csv"))
    got = sorted(p.name for p in out.glob("*.csv")) if out.is_dir() else []
    if got != names:
        return [f"wrong result: trajectories {got} instead of {names}"]
    for n in names:
        if (out / n).read_bytes() != (ref / n).read_bytes():
            return [f"wrong result: {n} differs from the reference's bytes"]
        side = n[:-4] + ".json"
        if (ref / side).is_file() and _sidecar(out / side) != _sidecar(ref / side):
            return [f"wrong result: {side} differs from the reference's"]
    return []


def _custom(run: Callable[[Path], list[str]]) -> Spec:
    """A custom case whose own output (a library's, an FMU logger's) is caught: the worker answers on stdout."""
    def quiet(folder: Path) -> list[str]:
        with h4.captured(folder):
            return run(folder)
    return Spec(custom=quiet)


def _judged(status: int | str, err: str, expect: str, before: dict, after: dict, outputs: list[str]) -> list[str]:
    return h6._verdict(status, err, expect, before, after, outputs)


# -- 1. the interpreter's switches, hash seeds, working folders, path spellings --------------------------------------

INTERP = {  # name: (python flags, environment changes); "cwd-parent" and "absolute" spell the paths otherwise
    "O": (["-O"], {}), "OO": (["-OO"], {}), "PYTHONOPTIMIZE-2": ([], {"PYTHONOPTIMIZE": "2"}),
    "W-error": (["-W", "error"], {}), "PYTHONWARNINGS-error": ([], {"PYTHONWARNINGS": "error"}),
    "X-dev": (["-X", "dev"], {}), "B": (["-B"], {}), "hashseed-1": ([], {"PYTHONHASHSEED": "1"}),
    "hashseed-random": ([], {"PYTHONHASHSEED": "random"}), "hashseed-max": ([], {"PYTHONHASHSEED": "4294967295"}),
    "cwd-parent": ([], {}), "absolute": ([], {}), "plain": ([], {}),  # plain: the reference's own call again
}


def _spelled(mode: str, d: Path, argv: list[str], paths: tuple[str, ...]) -> tuple[Path, list[str]]:
    """(working folder, argv) of ``mode``: the inputs and outputs live in ``d/w``; ``cwd-parent`` runs from ``d``
    with ``w/NAME``, ``absolute`` from ``d/w`` with absolute paths, the rest from ``d/w`` with bare names."""
    w = d / "w"
    if mode == "cwd-parent":
        return d, [f"w/{x}" if x in paths else x for x in argv]
    if mode == "absolute":
        return w, [str(w / x) if x in paths else x for x in argv]
    return w, argv


def _interp() -> None:
    commands: dict[str, tuple[Callable[[Path, Path], None], list[str], tuple[str, ...], Callable[[Path, Path], list[str]]]] = {
        # name: (prepare d/w, argv, the arguments that are paths, compare(w, reference w))
        "simulate": (lambda w, a: write(w, "act.csv", ACTIONS),
                     ["simulate", "--case", "1", "--steps", "80", "--actions", "act.csv", "--out", "o.csv"], ("act.csv", "o.csv"),
                     lambda w, r: _trajectories_differ(w, r)),
        "simulate-slip-current": (lambda w, a: (write(w, "act.csv", ACTIONS),
                                                write(w, "c.json", '{"current": {"speed": 0.05, "direction_deg": 30}}')),
                                  ["simulate", "--harbor", "slip", "--case", "1", "--steps", "80", "--actions", "act.csv",
                                   "--disturbance", "c.json", "--out", "o.csv"], ("act.csv", "c.json", "o.csv"),
                                  lambda w, r: _trajectories_differ(w, r)),
        "eval": (lambda w, a: copy(a, "tiny", w, "run"), ["eval", "run", "--quiet", "--episodes", "3", "--traj-out", "o"],
                        ("run", "o"), lambda w, r: _trajectories_differ(w / "o", r / "o")),
        "train-td3": (lambda w, a: None, _train("r"), ("r",), lambda w, r: _run_differs(w / "r", r / "r")),
    }
    sgac = (lambda w, a: None, _train("r", "sgac"), ("r",), lambda w, r: _run_differs(w / "r", r / "r"))
    build = (lambda w, a: None, ["fmu", "build", "--no-cache", "--out", "o"], ("o",),
             lambda w, r: [] if (w / "o" / "vessel.fmu").read_bytes() == (r / "o" / "vessel.fmu").read_bytes()
             else ["wrong result: vessel.fmu differs from the reference build's bytes"])
    report = (lambda w, a: (copy(a, "s.toml", w), copy(a, "sweep_out", w, "so")),
              ["sweep", "s.toml", "--report", "so", "--out", "page.md"], ("s.toml", "so", "page.md"),
              lambda w, r: [] if _page(w) == _page(r) else ["wrong result: page.md differs from the reference's"])
    few = ("O", "OO", "PYTHONOPTIMIZE-2", "W-error", "X-dev", "hashseed-1", "hashseed-random", "absolute")
    plan = [(name, mode) for name in commands for mode in (INTERP if name == "simulate" else few)]
    plan += [("train-sgac", m) for m in ("O", "hashseed-random", "absolute")]
    plan += [("fmu-build", m) for m in ("plain", "O", "hashseed-1")]
    plan += [("sweep-report", m) for m in ("O", "hashseed-1", "hashseed-random", "cwd-parent")]
    every = {**commands, "train-sgac": sgac, "fmu-build": build, "sweep-report": report}
    for name, mode in plan:
        def setup(d: Path, a: Path, name: str = name, mode: str = mode) -> Spec:
            prepare, argv, paths, compare = every[name]
            env_extra = {"SOURCE_DATE_EPOCH": "0"}
            ref = _reference(a, f"interp-{name}", lambda f: ((f / "w").mkdir(), prepare(f / "w", a),
                                                             _berth_ok(f / "w", argv, env_extra))) / "w"
            (d / "w").mkdir()
            prepare(d / "w", a)
            cwd, spelled = _spelled(mode, d, argv, paths)
            flags, env = INTERP[mode]

            def run(folder: Path) -> list[str]:
                before = h7._snap(folder)
                status, _, err = _berth(cwd, spelled, tuple(flags), env={**env_extra, **env}, timeout=240)
                problems = _judged(status, err, "ok", before, h7._snap(folder), ["w/" + p for p in paths] + [h6.NEW])
                return problems or compare(d / "w", ref)
            return _custom(run)
        timeout = 300 if name in ("train-sgac", "fmu-build") else 200
        case(f"interp-{name}-{mode}", "interp", setup, timeout)

    refusals: dict[str, Callable[[Path, Path], list[str]]] = {  # each refused in one line (docs/reliability.md)
        "harbor-zero-area-obstacle": lambda d, a: (write(d, "h.json", json.dumps(h4.harbor(**{"obstacles.0.polygon": [[1, 1], [2, 1], [3, 1]]}))),
                                                   ["simulate", "--case", "1", "--steps", "3", "--harbor", "h.json", "--out", "o.csv"])[1],
        "train-gamma-nan": lambda d, a: _train("o", gamma="nan"),
        "eval-config-batch-2.5": lambda d, a: (copy(a, "tiny", d, "run"), _edit_config(d / "run", batch_size=2.5), ["eval", "run", "--quiet"])[2],
        "resume-buffer-smaller-than-checkpoint": lambda d, a: (copy(a, "tiny", d, "o"), _edit_config(d / "o", buffer_size=16),
                                                               _train("o", episodes="4") + ["--resume"])[2],
        "resume-config-other-learner": lambda d, a: (copy(a, "tiny", d, "o"), _edit_config(d / "o", algo="mpddpg"),
                                                     ["train", "--algo", "mpddpg", "--case", "1", "--out", "o", *_tiny(episodes="4"), "--resume"])[2],
        "sweep-empty-seeds": lambda d, a: (write(d, "s.toml", SWEEP6.replace("seeds = [0, 1]", "seeds = []")),
                                           ["sweep", "s.toml", "--out", "o", "--quiet"])[1],
        "view-trajectory-without-psi": lambda d, a: (_drop_column(d, a, "psi"), ["view", "t.csv", "--html", "o.html"])[1],
    }
    for name, prepare in refusals.items():
        for mode in ("O", "OO"):
            def setup(d: Path, a: Path, prepare: Callable = prepare, mode: str = mode) -> Spec:
                argv = prepare(d, a)

                def run(folder: Path) -> list[str]:
                    before = h7._snap(folder)
                    status, _, err = _berth(folder, argv, tuple(INTERP[mode][0]))
                    return _judged(status, err, "refuse", before, h7._snap(folder), OUTS)
                return _custom(run)
            case(f"interp-refused-{name}-{mode}", "interp", setup, 120)

    for argv in (["--help"], ["train", "--help"], ["simulate", "--help"], ["sweep", "--help"]):
        def setup(d: Path, a: Path, argv: list[str] = argv) -> Spec:
            def run(folder: Path) -> list[str]:  # help text is no docstring: -OO keeps it (undocumented)
                plain = _berth(folder, argv)
                stripped = _berth(folder, argv, ("-OO",))
                if stripped[0] != 0 or stripped[1] != plain[1]:
                    return [f"wrong result: -OO {' '.join(argv)}: exit {stripped[0]}, stdout {len(stripped[1])} characters "
                            f"instead of {len(plain[1])}: {h7._lines(stripped[2])[-1:]}"]
                return []
            return _custom(run)
        case(f"interp-help-OO-{'-'.join(a.strip('-') for a in argv)}", "interp", setup, 60)


def _page(w: Path) -> str:
    """A results page with its folder's spellings (``w/``, absolute) taken out: it quotes the commands as given."""
    return (w / "page.md").read_text().replace(str(w) + "/", "").replace("w/", "")


def _edit_config(run: Path, **changes: Any) -> None:
    data = json.loads((run / "config.json").read_text())
    data.update(changes)
    (run / "config.json").write_text(json.dumps(data, indent=2))


def _drop_column(d: Path, a: Path, column: str) -> None:
    traj(d, a)
    rows = [line.split(",") for line in (d / "t.csv").read_text().splitlines()]
    i = rows[0].index(column)
    (d / "t.csv").write_text("".join(",".join(r[:i] + r[i + 1:]) + "\n" for r in rows))


# -- 2. resource limits; a working folder removed ------------------------------------------------------------------

def _limits() -> None:
    run = lambda d, a: str(copy(a, "tiny", d, "run"))
    writers: dict[str, Callable[[Path, Path], list[str]]] = {
        "simulate-long": lambda d, a: ["simulate", "--case", "1", "--steps", "3000", "--out", "o.csv"],
        "train": lambda d, a: _train("o"),
        "eval-traj-out": lambda d, a: ["eval", run(d, a), "--quiet", "--episodes", "3", "--traj-out", "o"],
        "export-fmu": lambda d, a: ["export", run(d, a), "--out", "o.fmu"],
        "export-onnx": lambda d, a: ["export", run(d, a), "--out", "o.onnx"],
        "fmu-build": lambda d, a: ["fmu", "build", "--no-cache", "--out", "o"],
        "view-html": lambda d, a: ["view", traj(d, a), "--html", "o.html"],
        "plot": lambda d, a: ["plot", traj(d, a), "--out", "o"],
        "robustness": lambda d, a: ["robustness", run(d, a), "--out", "o", "--cases", "1", "--speeds", "0", "--directions", "2",
                                    "--quiet"],
        "export-system-ssp": lambda d, a: ["export-system", str(copy(a, "sys", d, "s") / "closed_loop_fmus.ssd"), "--format", "ssp",
                                           "--out", "o"],
        "sweep": lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--out", "o", "--quiet", "--workers", "1"],
    }
    sizes = {"16KiB": 16 << 10, "256KiB": 256 << 10}
    for name, argv_of in writers.items():
        for label, size in sizes.items():
            # EFBIG is a full file system for one file: one line, exit 2, the folder as before (undocumented;
            # docs/reliability.md promises it for ENOSPC and EDQUOT). A sweep's failed runs are its exit 1.
            def setup(d: Path, a: Path, argv_of: Callable = argv_of, size: int = size, name: str = name) -> Spec:
                argv = argv_of(d, a)

                def run_it(folder: Path) -> list[str]:
                    before = h7._snap(folder)
                    status, _, err = _berth(folder, argv, limits=((resource.RLIMIT_FSIZE, size),), timeout=200)
                    if name == "sweep" and status == 1:
                        return h7._whole(folder, h7._changed(before, h7._snap(folder)))
                    problems = _judged(status, err, "either", before, h7._snap(folder), OUTS)
                    return problems or (h7._whole(folder, h7._changed(before, h7._snap(folder))) if status == 0 else [])
                return _custom(run_it)
            case(f"limit-fsize-{label}-{name}", "limits", setup, 240)
    for name in ("simulate-long", "train", "eval-traj-out", "export-fmu", "fmu-build", "view-html", "sweep", "plot"):
        for n in (12, 24):
            # too few descriptors: the command works, or says so in one line with the folder as before (undocumented)
            def setup(d: Path, a: Path, name: str = name, n: int = n) -> Spec:
                argv = writers[name](d, a)

                def run_it(folder: Path) -> list[str]:
                    before = h7._snap(folder)
                    status, _, err = _berth(folder, argv, limits=((resource.RLIMIT_NOFILE, n),), timeout=200)
                    if name == "sweep" and status == 1:
                        return h7._whole(folder, h7._changed(before, h7._snap(folder)))
                    return _judged(status, err, "either", before, h7._snap(folder), OUTS)
                return _custom(run_it)
            case(f"limit-nofile-{n}-{name}", "limits", setup, 240)
    for name, gib in (("simulate-long", 0.5), ("train", 1.0), ("train", 2.0), ("eval-traj-out", 1.0), ("export-onnx", 1.5)):
        # little address space: a MemoryError or a library that cannot map is one line, nothing half written (undocumented)
        def setup(d: Path, a: Path, name: str = name, gib: float = gib) -> Spec:
            argv = writers[name](d, a)

            def run_it(folder: Path) -> list[str]:
                before = h7._snap(folder)
                status, _, err = _berth(folder, argv, limits=((resource.RLIMIT_AS, int(gib * (1 << 30))),), timeout=200)
                return _judged(status, err, "either", before, h7._snap(folder), OUTS)
            return _custom(run_it)
        case(f"limit-as-{gib}GiB-{name}", "limits", setup, 240)

    def cpu_train(d: Path, a: Path) -> Spec:
        ref = _ref_run(a, 8)
        argv = _train("o", episodes="8")

        def run_it(folder: Path) -> list[str]:
            # SIGXCPU: a batch system's CPU limit (LSF, ulimit -t). The run must resume to the unbroken result
            # (docs/reliability.md, "What resume promises"); "only a kill -9 can leave a temporary".
            status, _, err = _berth(folder, argv, limits=((resource.RLIMIT_CPU, 3),), timeout=200)
            left = [str(p.relative_to(folder)) for p in folder.rglob("*.tmp")]
            if status == 0:
                return _run_differs(folder / "o", ref)
            again = _berth(folder, [*argv, "--resume"] if (folder / "o" / "config.json").is_file() else argv, timeout=200)
            if again[0] != 0:
                return [f"wrong exit: the run stopped by SIGXCPU (exit {status}) does not resume: {again[0]}: {h7._lines(again[2])[-1:]}"]
            problems = _run_differs(folder / "o", ref)
            if not problems and left:
                problems = [f"output folder changed: SIGXCPU (exit {status}) left temporaries {left[:3]}; the resume cleared them"]
            return problems
        return _custom(run_it)
    case("limit-cpu-3s-train", "limits", cpu_train, 400)

    def cpu_simulate(d: Path, a: Path) -> Spec:
        write(d, "act.csv", "tau_u,tau_r\n" + "0.5,0.1\n" * 200_000)
        copy(a, "sim.csv", d, "o.csv")
        copy(a, "sim.json", d, "o.json")
        argv = ["simulate", "--harbor", "paper", "--case", "1", "--steps", "200000", "--actions", "act.csv", "--out", "o.csv"]

        def run_it(folder: Path) -> list[str]:
            before = h7._snap(folder)
            status, _, err = _berth(folder, argv, limits=((resource.RLIMIT_CPU, 2),), timeout=200)
            after = h7._snap(folder)
            changed = h7._changed(before, after)
            if status == 0:
                return h7._whole(folder, changed)
            temporaries = h7._temporaries(before, after)
            if temporaries:
                return [f"output folder changed: SIGXCPU (exit {status}) left {temporaries[:3]} (undocumented: as SIGTERM)"]
            return [f"output folder changed: {changed[:3]} (exit {status})"] if changed else []
        return _custom(run_it)
    case("limit-cpu-2s-simulate-long", "limits", cpu_simulate, 240)

    removed: dict[str, tuple[Callable[[Path, Path], list[str]], bool]] = {
        # name: (argv from the kept folder, by the console script); the working folder is gone: every command is
        # the one line "the current folder no longer exists" (docs/reliability.md; the pass first expected the
        # commands with absolute paths to run, the fix of its finding refuses them all alike)
        "help": (lambda k, a: ["--help"], False),
        "simulate-absolute": (lambda k, a: ["simulate", "--case", "1", "--steps", "3", "--out", str(k / "o.csv")], False),
        "simulate-absolute-script": (lambda k, a: ["simulate", "--case", "1", "--steps", "3", "--out", str(k / "o.csv")], True),
        "simulate-relative": (lambda k, a: ["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"], False),
        "simulate-relative-script": (lambda k, a: ["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"], True),
        "train-absolute": (lambda k, a: _train(str(k / "o")), False),
        "eval-absolute": (lambda k, a: ["eval", str(copy(a, "tiny", k, "run")), "--quiet"], False),
        "plot-absolute": (lambda k, a: ["plot", str(k / traj(k, a)), "--out", str(k / "o")], False),
        "harbor-by-name": (lambda k, a: ["simulate", "--harbor", "slip", "--case", "1", "--steps", "3", "--out", str(k / "o.csv")],
                           True),
    }
    for name, (argv_of, script) in removed.items():
        def setup(d: Path, a: Path, argv_of: Callable = argv_of, script: bool = script) -> Spec:
            keep = d / "k"
            keep.mkdir()
            argv = argv_of(keep, a)

            def run_it(folder: Path) -> list[str]:
                gone = folder / "gone"
                gone.mkdir()
                before = h7._snap(keep)
                if script:
                    status, _, err = _python(gone, [str(Path(sys.executable).parent / "berth"), *argv], remove_cwd=True)
                else:
                    status, _, err = _berth(gone, argv, remove_cwd=True)
                problems = _judged(status, err, "refuse", before, h7._snap(keep), OUTS)
                return problems or ([] if "the current folder no longer exists" in err else
                                    [f"wrong result: the refusal does not say the folder is gone: {h7._lines(err)[:1]}"])
            return _custom(run_it)
        case(f"limit-cwd-removed-{name}", "limits", setup, 150)


# -- 3. train --resume with other flags, edited inputs, twice at once ------------------------------------------------

def _resume() -> None:
    refused = {  # docs/reliability.md: "--resume with another learner is the one 'config.json differs in algo' line"
        "seed": dict(seed="1"), "gamma": dict(gamma="0.5"), "backend": dict(backend="fmu"), "batch-size": dict(batch_size="32"),
        "warmup": dict(warmup_steps="60"), "eval-every": dict(eval_every="1"), "checkpoint-every": dict(checkpoint_every="2"),
        "buffer-size": dict(buffer_size="1000"), "limit-handling": dict(limit_handling="none"),
        "sigma": dict(sigma="0.31"), "eval-episodes": dict(eval_episodes="2"), "shorter": dict(episodes="1"),
        "starts": dict(starts="approach"), "harbor": dict(harbor="slip"), "termination-penalty": dict(termination_penalty="-5"),
    }
    for name, changes in refused.items():
        def setup(d: Path, a: Path, changes: dict = changes) -> Spec:
            copy(a, "tiny", d, "run")
            return Spec(_train("run", **changes) + ["--resume"], keep=["run/metrics.csv", "run/checkpoints/last.pt"])
        case(f"resume-other-{name}", "resume", setup, 120)
    for name, argv in {"algo": ["train", "--algo", "sgac", "--case", "1", "--out", "run", *TINY, "--resume"],
                       "case": ["train", "--algo", "td3", "--case", "2", "--out", "run", *TINY, "--resume"],
                       "disturbance": [*_train("run"), "--disturbance", "w.json", "--resume"],
                       "observe-drift": [*_train("run"), "--observe-drift", "--resume"]}.items():
        def setup(d: Path, a: Path, argv: list[str] = argv) -> Spec:
            copy(a, "tiny", d, "run")
            write(d, "w.json", '{"current": {"speed": 0.01, "direction_deg": 90}}')
            return Spec(argv, keep=["run/metrics.csv", "run/checkpoints/last.pt"])
        case(f"resume-other-{name}", "resume", setup, 120)

    same = {  # the run's own values written otherwise: the same run, resumed (docs/cli.md: --resume keeps the run's)
        "gamma-default-explicit": dict(gamma="0.9"), "gamma-exponent": dict(gamma="9e-1"), "seed-00": dict(seed="00"),
        "lr-trailing-zeros": dict(lr="0.0010000"),
    }
    for name, changes in same.items():
        def setup(d: Path, a: Path, changes: dict = changes) -> Spec:
            ref = _ref_run(a, 4)
            copy(a, "tiny", d, "run")
            argv = _train("run", **{**changes, "episodes": "4"}) + ["--resume"]

            def run_it(folder: Path) -> list[str]:
                before = h7._snap(folder)
                status, _, err = _berth(folder, argv)
                return _judged(status, err, "ok", before, h7._snap(folder), ["run"]) or _run_differs(folder / "run", ref)
            return _custom(run_it)
        case(f"resume-same-{name}", "resume", setup, 150)

    def extend(d: Path, a: Path, first: int, then: int) -> Spec:
        ref = _ref_run(a, then)

        def run_it(folder: Path) -> list[str]:
            # "resuming may extend a run" (rlfd/training/train.py); undocumented: the extended run is the one
            # trained that long from the start, else the user cannot tell the two apart
            for argv in (_train("run", episodes=str(first)), _train("run", episodes=str(then)) + ["--resume"]):
                status, _, err = _berth(folder, argv)
                if status != 0:
                    return [f"wrong exit: {status}: {h7._lines(err)[-1:]}"]
            return _run_differs(folder / "run", ref)
        return _custom(run_it)
    case("resume-extend-2-to-4", "resume", lambda d, a: extend(d, a, 2, 4), 150)
    case("resume-extend-3-to-4", "resume", lambda d, a: extend(d, a, 3, 4), 150)
    case("resume-extend-4-to-8", "resume", lambda d, a: extend(d, a, 4, 8), 200)

    def finished_again(d: Path, a: Path) -> Spec:
        copy(a, "tiny", d, "run")

        def run_it(folder: Path) -> list[str]:
            before = h7._snap(folder)
            status, _, err = _berth(folder, _train("run") + ["--resume"])
            after = h7._snap(folder)
            changed = [k for k in h7._changed(before, after) if k not in ("run/provenance.json", "run/.lock")]
            problems = _judged(status, err, "either", before, after, ["run"])
            return problems or ([f"wrong result: resuming a finished run changed {changed[:4]}"] if changed else [])
        return _custom(run_it)
    case("resume-finished-run-same-flags", "resume", finished_again, 120)

    for what, body in {"harbor": '"redundancy_distance": 0.4', "disturbance": '"speed": 0.03'}.items():
        def setup(d: Path, a: Path, what: str = what, body: str = body) -> Spec:
            if what == "harbor":
                shutil.copy(h4.PAPER, d / "in.json")
                extra = ["--harbor", "in.json"]
                old, new = '"redundancy_distance": 0.5', body
            else:
                write(d, "in.json", '{"current": {"speed": 0.01, "direction_deg": 90}}')
                extra = ["--disturbance", "in.json"]
                old, new = '"speed": 0.01', body

            def run_it(folder: Path) -> list[str]:
                # undocumented: a run whose input file changed under it is refused or warned about, never continued
                # silently in another task (the user asked for "never a silent mix")
                status, _, err = _berth(folder, [*_train("run"), *extra])
                if status != 0:
                    return [f"wrong exit: the first run failed: {status}: {h7._lines(err)[-1:]}"]
                text = (folder / "in.json").read_text()
                assert old in text, (old, text[:200])
                (folder / "in.json").write_text(text.replace(old, new))
                status, _, err = _berth(folder, [*_train("run", episodes="4"), *extra, "--resume"])
                lines = h7._lines(err)
                if status == 0 and not any("warn" in x.lower() or "changed" in x.lower() for x in lines):
                    return [f"wrong result: resumed silently in the edited {what} file (exit 0, stderr {lines[-1:]})"]
                return _judged(status, err, "either", {}, {}, []) if status not in (0, 2) else []
            return _custom(run_it)
        case(f"resume-after-{what}-file-edited", "resume", setup, 150)

    def twice(d: Path, a: Path) -> Spec:
        ref = _ref_run(a, 4)
        copy(a, "tiny", d, "run")

        def run_it(folder: Path) -> list[str]:
            # docs/reliability.md, "A run directory is locked": the second gets "another process is using this
            # run directory" and exit 2; the run ends as the unbroken one
            results, problems = h7._together(folder, [_train("run", episodes="4") + ["--resume"]] * 2)
            if problems:
                return problems
            statuses = sorted(s for s, _ in results)
            if statuses not in ([0, 2], [0, 0]):
                return [f"wrong exit: {statuses}"]
            if statuses == [0, 2] and not any("another process" in e for s, e in results if s == 2):
                return [f"wrong result: the refused resume said {[e for s, e in results if s == 2]}"]
            return _run_differs(folder / "run", ref)
        return _custom(run_it)
    case("resume-twice-at-once", "resume", twice, 200)

    def resume_other_spelling(d: Path, a: Path) -> Spec:
        ref = _ref_run(a, 4)
        copy(a, "tiny", d, "run")
        (d / "L").symlink_to(".")

        def run_it(folder: Path) -> list[str]:
            results, problems = h7._together(folder, [_train("run", episodes="4") + ["--resume"],
                                                      _train(str(folder / "L" / "run"), episodes="4") + ["--resume"]])
            return problems or _run_differs(folder / "run", ref)
        return _custom(run_it)
    case("resume-twice-at-once-via-link", "resume", resume_other_spelling, 200)


# -- 4. sweeps: a killed training process, seeds TOML writes alike, big grids, odd variants ------------------------------

def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                if int(fields[1]) == pid and b"spawn_main" in (entry / "cmdline").read_bytes():
                    found.append(int(entry.name))
            except (OSError, IndexError, ValueError):
                pass
    return found


def _sweep() -> None:
    def reference(a: Path) -> Path:
        return _reference(a, "sweep6", lambda f: (write(f, "s.toml", SWEEP6), _berth_ok(f, ["sweep", "s.toml", "--out", "o", "--quiet"]))) / "o"

    for kills, rows in ((1, 1), (1, 4), (2, 2)):
        def setup(d: Path, a: Path, kills: int = kills, rows: int = rows) -> Spec:
            ref = reference(a)
            write(d, "s.toml", SWEEP6)
            argv = ["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"]

            def run_it(folder: Path) -> list[str]:
                # docs/scaling.md: a run killed by a signal is "the training process died (killed by signal 9 (SIGKILL))",
                # exit 1 listing it; the next sweep resumes it, and the result is the unbroken one
                for _ in range(kills):
                    p = h7._spawn(folder, argv)
                    deadline, killed = time.time() + 120, None
                    while time.time() < deadline and p.poll() is None and killed is None:
                        metrics = list((folder / "o").glob("*/metrics.csv"))
                        if metrics and max(len(m.read_text().splitlines()) for m in metrics) > rows:
                            for child in _children(p.pid):
                                os.kill(child, signal.SIGKILL)
                                killed = child
                        time.sleep(0.05)
                    status, _, err = h7._finish(p, 150)
                    lines = h7._lines(err)
                    if killed is None:
                        return [f"wrong result: no training process to kill (sweep exit {status})"]
                    problem = None if status == 1 and b"Traceback" not in (err or b"") else h7._status_problem(status, err)
                    if problem:
                        return [problem]
                    if status != 1 or not any("killed by signal 9" in x for x in lines):
                        return [f"wrong exit: {status} after its training process was killed: {lines[-3:]}"]
                    if len(lines) != 2:
                        return [f"more than one stderr line: --quiet with one failed run printed {lines[:4]}"]
                status, out, err = _berth(folder, ["sweep", "s.toml", "--status", "o"])
                if status != 0 or "failed" not in out:
                    return [f"wrong result: --status after the kill: exit {status}: {out[-300:]!r}"]
                status, _, err = _berth(folder, argv, timeout=200)
                if status != 0:
                    return [f"wrong exit: the next sweep: {status}: {h7._lines(err)[-2:]}"]
                return [p for run in ("td3-case1-seed0", "td3-case1-seed1")
                        for p in _run_differs(folder / "o" / run, ref / run, checkpoint=False)]
            return _custom(run_it)
        case(f"sweep-worker-killed-{kills}x-after-{rows}-rows", "sweep", setup, 400)

    def status_of(toml: str, expect: str, seconds: float = 60, rows: int | None = None) -> Callable[[Path, Path], Spec]:
        def setup(d: Path, a: Path) -> Spec:
            write(d, "s.toml", toml)
            (d / "o").mkdir()

            def run_it(folder: Path) -> list[str]:
                before = h7._snap(folder)
                start = time.time()
                status, out, err = _berth(folder, ["sweep", "s.toml", "--status", "o"], timeout=seconds + 30)
                took = time.time() - start
                problems = _judged(status, err, expect, before, h7._snap(folder), [])
                if not problems and took > seconds:
                    problems = [f"hang: --status took {took:.0f} s"]
                if not problems and rows is not None and status == 0 and out.count("| missing |") != rows:
                    problems = [f"wrong result: --status lists {out.count('| missing |')} missing runs, expected {rows}"]
                return problems
            return _custom(run_it)
        return setup

    def seeded(seeds: str) -> str:
        return SWEEP6.replace("seeds = [0, 1]", f"seeds = {seeds}")
    for name, seeds in {"minus-zero": "[0, -0]", "plus-zero": "[0, +0]", "hex": "[1, 0x1]", "underscore": "[1000, 1_000]",
                        "octal": "[8, 0o10]", "binary": "[2, 0b10]"}.items():
        # docs/scaling.md: "lists must be non-empty and without repeats": TOML's spellings of one integer repeat it
        case(f"sweep-seeds-repeat-{name}", "sweep", status_of(seeded(seeds), "refuse"), 90)
    case("sweep-seeds-10000-status", "sweep",
         status_of(seeded("[" + ", ".join(map(str, range(10_000))) + "]"), "ok", 60, 10_000), 120)
    case("sweep-seeds-10000-range-status", "sweep", status_of(seeded("{start = 0, stop = 10000}"), "ok", 60, 10_000), 120)
    case("sweep-seeds-100001-refused", "sweep",  # rlfd.sweep.sweep.MAX_RUNS (100,000), within a few seconds
         status_of(seeded("[" + ", ".join(map(str, range(100_001))) + "]"), "refuse", 30), 90)
    case("sweep-seeds-range-2**63", "sweep", status_of(seeded("{start = 0, stop = 9223372036854775807}"), "refuse", 20), 60)
    case("sweep-seeds-range-step-huge", "sweep",
         status_of(seeded("{start = 0, stop = 9223372036854775807, step = 92233720368547758}"), "either", 20), 60)
    case("sweep-seeds-2**32", "sweep", status_of(seeded("[4294967296]"), "either", 20), 60)
    variants = {
        "empty-table": ("[variants]\n", "either"),
        "one-empty-variant": ("[variants.a]\n", "ok"),
        "two-empty-variants": ("[variants.a]\n[variants.b]\n", "ok"),
        "slash": ('[variants."a/b"]\n', "refuse"), "dotdot": ('[variants.".."]\n', "refuse"),
        "empty-name": ('[variants.""]\n', "refuse"), "nul-escape": ('[variants."a\\u0000b"]\n', "refuse"),
        "newline": ('[variants."a\\nb"]\n', "refuse"), "long-300": (f'[variants.{"v" * 300}]\n', "refuse"),
        "nfc-nfd-twins": ('[variants."caf\\u00e9"]\n[variants."cafe\\u0301"]\n', "either"),
        "case-twins": ("[variants.A]\n[variants.a]\n", "either"),
        "variants-array": ("variants = []\n", "refuse"),
        "variant-not-table": ("variants = {a = 1}\n", "refuse"),
    }
    for name, (toml, expect) in variants.items():
        full = ('title = "v"\nalgos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
                "settings = {warmup_steps = 50, batch_size = 16}\n" + toml)
        case(f"sweep-variant-{name}", "sweep", status_of(full, expect), 90)


# -- 5. numbers written oddly ----------------------------------------------------------------------------------------

def _numbers() -> None:
    def inproc(name: str, prepare: Callable[[Path, Path], list[str]], expect: str, outputs: list[str] | None = None,
               after: Callable[[Path, int], list[str]] | None = None) -> None:
        h7._inproc_case(f"number-{name}", "numbers", prepare, expect, outputs if outputs is not None else OUTS, after=after)

    sim = ["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"]
    for label, value, expect in (("fullwidth", "\uff11\uff12", "refuse"), ("arabic-indic", "\u0661\u0662", "refuse"),
                                 ("underscore", "1_000", "refuse"), ("hex", "0x10", "refuse"), ("1e309", "1e309", "refuse"),
                                 ("minus-zero", "-0", "either"), ("subnormal", "5e-324", "either"), ("plus", "+9", "either"),
                                 ("thin-space", "9\u2009", "refuse"), ("nbsp", "\u00a09", "refuse"), ("long-decimal", "9." + "0" * 400, "either")):
        for slot in (0, 2):  # X and PSI_DEG of --start (docs/reliability.md: fmu.parsing.parse_number)
            start = ["9", "5", "270"]
            start[slot] = value
            inproc(f"start-{'X' if slot == 0 else 'psi'}-{label}",
                   lambda d, a, s=",".join(start): ["simulate", "--start", s, "--steps", "3", "--out", "o.csv"], expect)
    same_as = {"minus-zero-psi": ("9,5,-0", "9,5,0"), "psi-630": ("9,5,630", "9,5,270"), "psi-minus-90": ("9,5,-90", "9,5,270"),
               "subnormal-psi": ("9,5,5e-324", "9,5,0"), "exponent-X": ("9e0,5,270", "9,5,270")}
    for name, (odd, plain) in same_as.items():
        # a heading is an angle (docs/harbor-format.md: psi from +X counter-clockwise): the same pose, the same motion
        def after(folder: Path, status: int, plain: str = plain) -> list[str]:
            return _same_motion(folder, ["--start", plain], ["--start", folder.joinpath("odd").read_text()]) if status == 0 else []
        inproc(f"start-same-{name}", lambda d, a, odd=odd: (write(d, "odd", odd), write(d, "act.csv", ACTIONS),
                                                             ["simulate", "--start", odd, "--steps", "40", "--actions", "act.csv",
                                                              "--out", "o.csv"])[2], "ok", after=after)
    for label, value, expect in (("fullwidth", "\uff13", "refuse"), ("leading-zeros", "0003", "either"),
                                 ("minus-zero", "-0", "either"), ("plus", "+3", "either"), ("exponent", "3e0", "refuse")):
        inproc(f"flag-steps-{label}", lambda d, a, v=value: ["simulate", "--case", "1", "--steps", v, "--out", "o.csv"], expect)
    for label, value, expect in (("minus-zero", "-0", "either"), ("leading-zeros", "007", "either"), ("2**32", "4294967296", "refuse")):
        inproc(f"flag-simulate-seed-{label}", lambda d, a, v=value: [*sim, "--seed", v], expect)

    def set_case(name: str, assignment: str, expect: str, same_as: str | None = None) -> None:
        """``berth sweep --status`` under ``--set`` (docs/scaling.md: a TOML value): TOML's own spellings of a
        number are that number; what TOML cannot read, or a value out of the setting's range, is one line."""
        def setup(d: Path, a: Path) -> Spec:
            copy(a, "s.toml", d)
            (d / "o").mkdir()

            def run_it(folder: Path) -> list[str]:
                before = h7._snap(folder)
                status, out, err = h7._quiet_main(["sweep", "s.toml", "--status", "o", "--set", assignment])
                problems = _judged(status, err, expect, before, h7._snap(folder), [])
                if not problems and same_as is not None and status == 0:
                    plain = h7._quiet_main(["sweep", "s.toml", "--status", "o", "--set", same_as])
                    if plain[1] != out:
                        problems = [f"wrong result: --set {assignment} is not --set {same_as}"]
                return problems
            return _custom(run_it)
        case(f"number-set-{name}", "numbers", setup, 60)
    set_case("episodes-fullwidth", "episodes=\uff11\uff12", "refuse")
    set_case("episodes-arabic", "episodes=\u0661\u0662", "refuse")
    set_case("episodes-underscore", "episodes=1_000", "ok", "episodes=1000")
    set_case("episodes-hex", "episodes=0x10", "ok", "episodes=16")
    set_case("episodes-float", "episodes=16.0", "refuse")
    set_case("episodes-1e309", "episodes=1e309", "refuse")
    set_case("episodes-minus-zero", "episodes=-0", "refuse")
    set_case("episodes-2**63", "episodes=9223372036854775808", "refuse")
    set_case("gamma-1e309", "settings.gamma=1e309", "refuse")
    set_case("gamma-minus-zero", "settings.gamma=-0.0", "either")
    set_case("gamma-subnormal", "settings.gamma=5e-324", "either")
    set_case("gamma-nan", "settings.gamma=nan", "refuse")
    set_case("lr-inf", "settings.lr=inf", "refuse")
    set_case("lr-minus-inf", "settings.lr=-inf", "refuse")
    set_case("lr-1e-400", "settings.lr=1e-400", "refuse")  # TOML reads it as 0.0: lr must be > 0
    set_case("sigma-subnormal", "settings.sigma=5e-324", "either")
    set_case("seeds-unicode-list", "seeds=[\u0661]", "refuse")
    set_case("seeds-bool", "seeds=[true]", "refuse")
    set_case("batch-float-integral", "settings.batch_size=16.0", "refuse")

    harbour = {  # harbour JSON (docs/harbor-format.md, rule 1 and 2)
        "version-3.0": ("version", 3.0, "refuse"), "version-minus-zero": ("version", "RAW:-0", "refuse"),
        "version-exponent": ("version", "RAW:3e0", "refuse"), "version-bool": ("version", True, "refuse"),
        "redundancy-minus-zero": ("redundancy_distance", "RAW:-0.0", "either"),
        "redundancy-subnormal": ("redundancy_distance", "RAW:5e-324", "either"),
        "redundancy-underflow": ("redundancy_distance", "RAW:1e-400", "either"),
        "redundancy-1e309": ("redundancy_distance", "RAW:1e309", "refuse"),
        "redundancy-int-19-digits": ("redundancy_distance", "RAW:1000000000000000000", "refuse"),
        "zone-length-subnormal": ("berth.zone.length", "RAW:5e-324", "either"),  # > 0 (rule 2), the target on it (rule 5)
        "zone-length-underflow": ("berth.zone.length", "RAW:1e-400", "refuse"),
        "start-psi-minus-zero": ("starts.1.psi_deg", "RAW:-0", "ok"),
        "start-psi-huge-exponent": ("starts.1.psi_deg", "RAW:1e300", "refuse"),
        "start-X-string-digits": ("starts.1.X", "9", "refuse"),
        "start-X-fullwidth-string": ("starts.1.X", "\uff19", "refuse"),
        "limits-yaw-subnormal": ("limits", {"yaw_rate_deg_s": 5e-324}, "either"),
    }
    for name, (key, value, expect) in harbour.items():
        def prepare(d: Path, a: Path, key: str = key, value: Any = value) -> list[str]:
            data = h4.harbor()
            marker = "__RAW__"
            node = data
            parts = key.split(".")
            for part in parts[:-1]:
                node = node[part]
            node[parts[-1]] = marker if isinstance(value, str) and value.startswith("RAW:") else value
            text = json.dumps(data).replace(f'"{marker}"', value[4:] if isinstance(value, str) and value.startswith("RAW:") else "")
            write(d, "h.json", text)
            return ["simulate", "--harbor", "h.json", "--case", "1", "--steps", "3", "--out", "o.csv"]
        inproc(f"harbour-{name}", prepare, expect)
    disturbance = {  # the disturbance spec (docs/cosimulation.md)
        "speed-subnormal": ('{"current": {"speed": 5e-324, "direction_deg": 90}}', "either"),
        "speed-minus-zero": ('{"current": {"speed": -0.0, "direction_deg": 90}}', "either"),
        "direction-1e309": ('{"current": {"speed": 0.01, "direction_deg": 1e309}}', "refuse"),
        "direction-1e6": ('{"current": {"speed": 0.01, "direction_deg": 1e6}}', "refuse"),
        "speed-string": ('{"current": {"speed": "0.01", "direction_deg": 90}}', "refuse"),
        "speed-range-reversed": ('{"current": {"speed": [0.05, 0.01], "direction_deg": 90}}', "refuse"),
        "speed-range-subnormal": ('{"current": {"speed": [0, 5e-324], "direction_deg": 90}}', "either"),
    }
    for name, (text, expect) in disturbance.items():
        inproc(f"disturbance-{name}", lambda d, a, t=text: (write(d, "w.json", t), [*sim, "--disturbance", "w.json"])[1], expect)
    for name, text, expect in (("1_000", "tau_u,tau_r\n1_0,0\n", "refuse"), ("hex", "tau_u,tau_r\n0x1,0\n", "refuse"),
                               ("minus-zero", "tau_u,tau_r\n-0,-0\n", "ok"), ("subnormal", "tau_u,tau_r\n5e-324,0\n", "ok"),
                               ("plus", "tau_u,tau_r\n+0.5,0\n", "either"), ("1e309", "tau_u,tau_r\n1e309,0\n", "refuse")):
        inproc(f"actions-{name}", lambda d, a, t=text: (write(d, "act.csv", t), ["simulate", "--case", "1", "--steps", "1",
                                                                                 "--actions", "act.csv", "--out", "o.csv"])[1], expect)
    for name, text, expect in (("fullwidth", "X,Y,psi_deg\n\uff19,5,180\n", "refuse"), ("minus-zero", "X,Y,psi_deg\n9,5,-0\n", "ok"),
                               ("1e309", "X,Y,psi_deg\n9,5,1e309\n", "refuse"), ("hex", "X,Y,psi_deg\n0x9,5,180\n", "refuse")):
        inproc(f"poses-{name}", lambda d, a, t=text: (copy(a, "tiny", d, "run"), write(d, "p.csv", t),
                                                      ["eval", "run", "--quiet", "--starts", "p.csv"])[2], expect)


def _csv(path: Path) -> Any:
    import numpy as np

    return np.genfromtxt(path, delimiter=",", names=True)


def _same_motion(folder: Path, plain: list[str], odd: list[str]) -> list[str]:
    """The odd run (``o.csv``, already made) against the plain one run now: positions, speeds and the outcome."""
    import numpy as np

    status, _, err = h7._quiet_main(["simulate", *plain, "--steps", "40", "--actions", "act.csv", "--out", "plain.csv"])
    if status != 0:
        return [f"wrong exit: the plain run {plain}: {status}: {err[-200:]}"]
    x, y = _csv(folder / "o.csv"), _csv(folder / "plain.csv")
    for col in ("X", "Y", "u", "v", "r", "clearance", "contact"):
        if not np.allclose(x[col], y[col], atol=1e-9, equal_nan=True):
            return [f"wrong result: {col} differs from {' '.join(plain)}'s by {np.nanmax(np.abs(x[col] - y[col])):.3g}"]
    a, b = (json.loads((folder / n).read_text())["outcome"] for n in ("o.json", "plain.json"))
    for key in ("status", "success", "berthed", "steps"):
        if a.get(key) != b.get(key):
            return [f"wrong result: outcome {key} {a.get(key)!r} instead of {b.get(key)!r}"]
    for key in ("final_position_error", "final_heading_error"):
        if not np.isclose(a[key], b[key], atol=1e-9, rtol=0):
            return [f"wrong result: outcome {key} {a[key]!r} instead of {b[key]!r}"]
    return []


# -- 6. one harbour written differently ------------------------------------------------------------------------------

def _densified(ring: list[list[float]], per_edge: int) -> list[list[float]]:
    out = []
    for (x0, y0), (x1, y1) in zip(ring, ring[1:] + ring[:1]):
        out += [[x0 + (x1 - x0) * k / per_edge, y0 + (y1 - y0) * k / per_edge] for k in range(per_edge)]
    return out


def _moved(data: dict, dx: float, scale: float = 1.0) -> dict:
    """The harbour's every coordinate scaled by ``scale`` and moved by ``dx`` in X (lengths scaled too)."""
    def point(p: list[float]) -> list[float]:
        return [p[0] * scale + dx, p[1] * scale]
    out = json.loads(json.dumps(data))
    out["water"] = [point(p) for p in out["water"]]
    for o in out.get("obstacles", []):
        o["polygon"] = [point(p) for p in o["polygon"]]
    out["redundancy_distance"] *= scale
    t = out["berth"]["target"]
    t["X"], t["Y"] = point([t["X"], t["Y"]])
    z = out["berth"]["zone"]
    z["center"] = point(z["center"])
    z["length"] *= scale
    z["width"] *= scale
    for s in out["starts"].values():
        s["X"], s["Y"] = point([s["X"], s["Y"]])
    if "approach" in out:
        out["approach"]["polygon"] = [point(p) for p in out["approach"]["polygon"]]
    return out


def _geometry() -> None:
    import copy as copying

    slip = json.loads(h4.SLIP.read_text())
    paper = json.loads(h4.PAPER.read_text())

    def variant(base: dict, change: Callable[[dict], None]) -> dict:
        data = copying.deepcopy(base)
        change(data)
        return data

    def reverse_obstacles(d: dict) -> None:
        for o in d["obstacles"]:
            o["polygon"].reverse()

    def collinear_obstacles(d: dict) -> None:
        for o in d["obstacles"]:
            o["polygon"] = _densified(o["polygon"], 2)

    def roll_obstacles(d: dict) -> None:
        for o in d["obstacles"]:
            o["polygon"] = o["polygon"][1:] + o["polygon"][:1]
    same = {  # docs/harbor-format.md: "a list of [x, y] vertices, at least 3, either orientation"; "a repeated
        # closing point is accepted and dropped": each must simulate as the harbour as shipped (undocumented: collinear,
        # another first vertex, integers for floats, 10,000 vertices, obstacles in another order)
        "slip-water-clockwise": (slip, lambda d: d["water"].reverse()),
        "slip-obstacles-clockwise": (slip, reverse_obstacles),
        "slip-all-clockwise": (slip, lambda d: (d["water"].reverse(), reverse_obstacles(d))),
        "slip-water-rolled": (slip, lambda d: d.__setitem__("water", d["water"][2:] + d["water"][:2])),
        "slip-obstacles-rolled": (slip, roll_obstacles),
        "slip-water-closed": (slip, lambda d: d["water"].append(list(d["water"][0]))),
        "slip-water-collinear": (slip, lambda d: d.__setitem__("water", _densified(d["water"], 2))),
        "slip-obstacles-collinear": (slip, collinear_obstacles),
        "slip-obstacles-reordered": (slip, lambda d: d["obstacles"].reverse()),
        "paper-water-10000-vertices": (paper, lambda d: d.__setitem__("water", _densified(d["water"], 2500))),
        "paper-water-floats-as-ints": (paper, lambda d: d.__setitem__("water", [[int(x), int(y)] for x, y in d["water"]])),
        "paper-water-clockwise": (paper, lambda d: d["water"].reverse()),
    }
    for name, (base, change) in same.items():
        def setup(d: Path, a: Path, base: dict = base, change: Callable = change, name: str = name) -> Spec:
            write(d, "hplain.json", json.dumps(base))
            write(d, "hodd.json", json.dumps(variant(base, change)))
            write(d, "act.csv", ACTIONS)

            def run_it(folder: Path) -> list[str]:
                start = time.time()
                problems = _harbours_alike(folder, "hplain.json", "hodd.json", atol=1e-9)
                if not problems and time.time() - start > 60:
                    problems = [f"hang: {time.time() - start:.0f} s for two 80-step runs"]
                return problems
            return _custom(run_it)
        case(f"geometry-same-{name}", "geometry", setup, 150)

    for name, dx, atol in (("moved-90km", 90_000.0, 1e-6), ("moved-99.9km", 99_900.0, 1e-6), ("moved-minus-90km", -90_000.0, 1e-6)):
        # docs/reliability.md: coordinates within 100 km keep the millimetres contact needs: moved, the same motion
        def setup(d: Path, a: Path, dx: float = dx, atol: float = atol) -> Spec:
            write(d, "hplain.json", json.dumps(slip))
            write(d, "hodd.json", json.dumps(_moved(slip, dx)))
            write(d, "act.csv", ACTIONS)
            return _custom(lambda folder: _harbours_alike(folder, "hplain.json", "hodd.json", atol=atol, dx=dx, tolerant=True))
        case(f"geometry-{name}", "geometry", setup, 120)
    refused = {  # docs/harbor-format.md, rules 1, 3, 6 and 7
        "moved-100.1km": _moved(slip, 100_100.0), "scaled-1e6": _moved(slip, 0.0, 1e6), "scaled-1e-6": _moved(slip, 0.0, 1e-6),
        "water-repeated-vertex": variant(slip, lambda d: d["water"].insert(1, list(d["water"][1]))),
        "water-bowtie": variant(paper, lambda d: d.__setitem__("water", [[0, 0], [10, 6], [10, 0], [0, 6]])),
        "water-collinear-only": variant(paper, lambda d: d.__setitem__("water", [[0, 0], [5, 0], [10, 0]])),
        "water-spike": variant(paper, lambda d: d.__setitem__("water", [[0, 0], [10, 0], [10, 6], [5, 6], [5, 9], [5, 6], [0, 6]])),
        "approach-bowtie": _with_region(paper, {"polygon": [[2, 2], [8, 4], [8, 2], [2, 4]], "heading_deg": [0, 360]}),
        "approach-zero-area": _with_region(paper, {"polygon": [[2, 2], [5, 2], [8, 2]], "heading_deg": [0, 360]}),
        "obstacle-10000-vertex-circle-crossing-water": variant(paper, lambda d: d.__setitem__("obstacles", [
            {"name": "rock", "kind": "other", "polygon": _circle(5.0, 6.0, 1.0, 10_000)}])),
    }
    for name, data in refused.items():
        def setup(d: Path, a: Path, data: dict = data) -> Spec:
            write(d, "h.json", json.dumps(data))
            return Spec(["simulate", "--harbor", "h.json", "--case", "1", "--steps", "3", "--out", "o.csv"])
        case(f"geometry-refused-{name}", "geometry", setup, 90)
    fine = {  # accepted: a big circle of 10,000 vertices, a harbour 1,000 times larger (undocumented: within the limits)
        "obstacle-10000-vertex-circle": variant(paper, lambda d: (d.pop("approach", None), d.__setitem__("obstacles", [
            {"name": "rock", "kind": "other", "polygon": _circle(5.0, 3.0, 0.8, 10_000)}]))),
        "scaled-1000": _moved(slip, 0.0, 1000.0),
    }
    for name, data in fine.items():
        def setup(d: Path, a: Path, data: dict = data) -> Spec:
            write(d, "h.json", json.dumps(data))
            return Spec(["simulate", "--harbor", "h.json", "--case", "1", "--steps", "20", "--out", "o.csv"], expect="ok",
                        outputs=["o.csv", "o.json"])
        case(f"geometry-accepted-{name}", "geometry", setup, 120)

    region = {"polygon": [[2, 1.5], [8.5, 1.5], [8.5, 4.5], [5, 5], [2, 4.5]], "heading_deg": [-10, 10], "surge_speed": [0, 0.1]}
    draws = {  # fmu.harbor.approach.draw_pose: the bow uniform in the polygon, whatever its orientation or first vertex
        "clockwise": lambda r: r["polygon"].reverse(),
        "rolled": lambda r: r.__setitem__("polygon", r["polygon"][2:] + r["polygon"][:2]),
        "collinear": lambda r: r.__setitem__("polygon", _densified(r["polygon"], 3)),
    }
    for name, change in draws.items():
        def setup(d: Path, a: Path, change: Callable = change) -> Spec:
            def call() -> None:
                other = copying.deepcopy(region)
                change(other)
                x, y = (_poses(_with_region(paper, r)) for r in (region, other))
                if x != y:
                    raise h7.Wrong(f"wrong result: other poses drawn: {x[:1]} vs {y[:1]}")
            return _custom(lambda folder: _called(call))
        case(f"geometry-approach-draws-{name}", "geometry", setup, 60)

    def headings_mod_360(d: Path, a: Path) -> Spec:
        def call() -> None:  # [-10, 10] and [350, 370] are one interval of headings (docs/harbor-format.md: psi in deg)
            import numpy as np
            x, y = (_poses(_with_region(paper, {**region, "heading_deg": r})) for r in ([-10, 10], [350, 370]))
            dpsi = (np.array([p[5] for p in x]) - np.array([p[5] for p in y]) + np.pi) % (2 * np.pi) - np.pi
            if np.abs(dpsi).max() > 1e-9 or [p[3:5] for p in x] != [p[3:5] for p in y]:
                raise h7.Wrong(f"wrong result: other poses: {x[:1]} vs {y[:1]}")
        return _custom(lambda folder: _called(call))
    case("geometry-approach-headings-mod-360", "geometry", headings_mod_360, 60)


def _with_region(harbour: dict, region: dict) -> dict:
    """``harbour`` with the approach region ``region`` (a version 3 file: docs/harbor-format.md)."""
    return {**json.loads(json.dumps(harbour)), "version": 3, "approach": json.loads(json.dumps(region))}


def _circle(cx: float, cy: float, radius: float, n: int) -> list[list[float]]:
    import math
    return [[cx + radius * math.cos(2 * math.pi * k / n), cy + radius * math.sin(2 * math.pi * k / n)] for k in range(n)]


def _poses(data: dict, n: int = 20) -> list[list[float]]:
    import numpy as np

    from fmu.harbor.approach import draw_pose
    from fmu.harbor.harbor import load_harbor
    from fmu.vessel import PAPER_HULL

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "h.json"
        path.write_text(json.dumps(data))
        harbor = load_harbor(path)
    rng = np.random.default_rng(7)
    return [np.asarray(draw_pose(harbor, harbor.approach, rng, PAPER_HULL)).round(12).tolist() for _ in range(n)]


def _called(call: Callable[[], None]) -> list[str]:
    try:
        call()
    except h7.Wrong as exc:
        return [str(exc)]
    return []


def _harbours_alike(folder: Path, plain: str, odd: str, atol: float, dx: float = 0.0, tolerant: bool = False) -> list[str]:
    """Two harbour files simulated with one actions file from case 1: the same motion and outcome."""
    import numpy as np

    runs = {}
    for name in (plain, odd):
        status, _, err = h7._quiet_main(["simulate", "--harbor", name, "--case", "1", "--steps", "80", "--actions", "act.csv",
                                         "--out", f"run-{name[:-5]}.csv"])
        if status != 0:
            return [f"wrong exit: {name}: {status}: {h7._lines(err)[-1:]}"]
        runs[name] = (_csv(folder / f"run-{name[:-5]}.csv"), json.loads((folder / f"run-{name[:-5]}.json").read_text())["outcome"])
    (x, ox), (y, oy) = runs[plain], runs[odd]
    if len(x) != len(y):
        return [f"wrong result: {len(y)} rows instead of {len(x)} ({oy.get('status')} vs {ox.get('status')})"]
    for col in ("X", "Y", "u", "v", "r", "psi", "contact", "clearance", "reference_clearance", "boundary_violation"):
        shift = dx if col == "X" else 0.0
        if not np.allclose(y[col] - shift, x[col], atol=atol, rtol=0, equal_nan=True):
            return [f"wrong result: {col} differs by {np.nanmax(np.abs(y[col] - shift - x[col])):.3g} (tolerance {atol:g})"]
    for key in ("status", "success", "berthed", "crashed", "steps"):
        if ox.get(key) != oy.get(key):
            return [f"wrong result: outcome {key} {oy.get(key)!r} instead of {ox.get(key)!r}"]
    if not np.isclose(ox["final_position_error"], oy["final_position_error"], atol=max(atol, 1e-12) if tolerant else atol, rtol=0):
        return [f"wrong result: final_position_error {oy['final_position_error']} instead of {ox['final_position_error']}"]
    return []


# -- 7. the package's FMUs in fmpy; threads; fork -----------------------------------------------------------------

def _fmpy_slave(path: Path, version: int) -> tuple[Any, Any]:
    from fmpy import extract, read_model_description

    md = read_model_description(str(path))
    unzip = extract(str(path))
    if version == 2:
        from fmpy.fmi2 import FMU2Slave
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="i")
    else:
        from fmpy.fmi3 import FMU3Slave
        slave = FMU3Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="i")
    slave._unzip = unzip
    return md, slave


def _ready(slave: Any, version: int) -> Any:
    slave.instantiate()
    if version == 2:
        slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    return slave


def _outputs(md: Any, slave: Any, version: int) -> list[float]:
    refs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type in ("Real", "Float64")]
    return list(slave.getReal(refs) if version == 2 else slave.getFloat64(refs))


def _vr(md: Any, causality: str) -> int:
    """The first Real variable of ``causality`` (a parameter: a fixed one, which no step may change)."""
    return next(v.valueReference for v in md.modelVariables if v.causality == causality and v.type in ("Real", "Float64")
                and (causality != "parameter" or v.variability == "fixed"))


def _fmi() -> None:
    import math

    def step(slave: Any, version: int, t: float, h: float) -> Any:
        return slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def setreal(slave: Any, version: int, refs: list[int], values: list[float]) -> Any:
        return slave.setReal(refs, values) if version == 2 else slave.setFloat64(refs, values)

    def getreal(slave: Any, version: int, refs: list[int]) -> Any:
        return slave.getReal(refs) if version == 2 else slave.getFloat64(refs)

    bodies: dict[str, tuple[Callable[[Any, Any, int], Any], str]] = {
        # name: (calls, what the FMU must do): "refuse" = an error status (fmpy raises), the outputs finite and the
        # instance usable or refusing; "ok" = OK and finite outputs; "either" = either. FMI 2.0 / 3.0: the
        # communication step size is > 0, calls follow the state machine, an unknown value reference is an error
        **{f"step-{label}": ((lambda md, s, v, h=h: step(_ready(s, v), v, 0.0, h)), expect)
           for label, h, expect in (("0", 0.0, "refuse"), ("negative", -1.0, "refuse"), ("nan", math.nan, "refuse"),
                                    ("inf", math.inf, "refuse"), ("1e-12", 1e-12, "ok"), ("subnormal", 5e-324, "either"),
                                    ("1e9", 1e9, "either"), ("1e300", 1e300, "either"))},
        "step-time-backwards": (lambda md, s, v: (step(_ready(s, v), v, 0.0, 1.0), step(s, v, 0.0, 1.0)), "either"),
        "step-time-nan": (lambda md, s, v: step(_ready(s, v), v, math.nan, 1.0), "refuse"),
        "step-in-initialization": (lambda md, s, v: (s.instantiate(), v == 2 and s.setupExperiment(startTime=0.0),
                                                     s.enterInitializationMode(), step(s, v, 0.0, 1.0)), "refuse"),
        "step-right-after-instantiate": (lambda md, s, v: (s.instantiate(), step(s, v, 0.0, 1.0)), "refuse"),
        "set-output": (lambda md, s, v: setreal(_ready(s, v), v, [_vr(md, "output")], [1.0]), "refuse"),
        "set-parameter-after-init": (lambda md, s, v: setreal(_ready(s, v), v, [_vr(md, "parameter")], [2.0]), "refuse"),
        "get-unknown-vr": (lambda md, s, v: getreal(_ready(s, v), v, [987654]), "refuse"),
        "set-unknown-vr": (lambda md, s, v: setreal(_ready(s, v), v, [987654], [1.0]), "refuse"),
        "reset-then-step": (lambda md, s, v: (_ready(s, v).reset(), step(s, v, 0.0, 1.0)), "refuse"),
        "reset-then-init-then-step": (lambda md, s, v: (_ready(s, v).reset(), v == 2 and s.setupExperiment(startTime=0.0),
                                                        s.enterInitializationMode(), s.exitInitializationMode(),
                                                        step(s, v, 0.0, 1.0)), "ok"),
        "terminate-then-get": (lambda md, s, v: (_ready(s, v).terminate(), getreal(s, v, [_vr(md, "output")])), "either"),
        "terminate-then-step": (lambda md, s, v: (_ready(s, v).terminate(), step(s, v, 0.0, 1.0)), "refuse"),
        "init-twice": (lambda md, s, v: (_ready(s, v).enterInitializationMode()), "refuse"),
        "input-nan-then-step": (lambda md, s, v: (setreal(_ready(s, v), v, [_vr(md, "input")], [math.nan]), step(s, v, 0.0, 1.0)),
                                "either"),
    }
    for fmu_name, version in (("vessel.fmu", 2), ("vessel3.fmu", 3), ("controller.fmu", 2)):
        for name, (body, expect) in bodies.items():
            if fmu_name == "controller.fmu" and name == "set-parameter-after-init":
                continue  # the controller's parameters are its weights' shapes; none is a fixed Real

            def setup(d: Path, a: Path, body: Callable = body, expect: str = expect, fmu_name: str = fmu_name,
                      version: int = version) -> Spec:
                return _custom(lambda folder: _fmpy_case(a / fmu_name, version, body, expect))
            case(f"fmi-fmpy-{fmu_name.split('.')[0]}-{name}", "fmi", setup, 60)

    def threads_independent(d: Path, a: Path) -> Spec:
        def run_it(folder: Path) -> list[str]:
            # FMI: instances are independent; two threads stepping two instances give what one thread gives
            from fmu.fmi.instance import FMU
            from fmu.fmi.runtime import FMUInstance
            import numpy as np

            fmu = FMU(a / "vessel.fmu")

            def trace(inst: Any, out: list) -> None:
                inst.setup()
                for k in range(300):
                    inst.set_inputs(np.array([0.5, 0.2 * ((k % 5) - 2), 0.0, 0.0, 0.0]))
                    inst.do_step(float(k), 1.0)
                    out.append(np.array(inst.get_outputs(), dtype=float))
            alone: list = []
            trace(FMUInstance(fmu), alone)
            results: list[list] = [[], []]
            threads = [threading.Thread(target=trace, args=(FMUInstance(fmu), results[i])) for i in range(2)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(60)
            bad = [i for i in range(2) if len(results[i]) != len(alone) or any(not np.array_equal(x, y) for x, y in zip(results[i], alone))]
            return [f"wrong result: thread {bad} stepped other values than one thread"] if bad else []
        return _custom(run_it)
    case("fmi-runtime-two-threads-two-instances", "fmi", threads_independent, 120)

    def threads_one(d: Path, a: Path) -> Spec:
        def run_it(folder: Path) -> list[str]:
            # undocumented: one instance from two threads may be refused or serialised, never a crash or NaN
            from fmu.errors import FMUError, UserError
            from fmu.fmi.instance import FMU
            from fmu.fmi.runtime import FMUInstance
            import numpy as np

            inst = FMUInstance(FMU(a / "vessel.fmu"))
            inst.setup()
            errors: list[str] = []

            def hammer(offset: int) -> None:
                try:
                    for k in range(500):
                        inst.set_inputs(np.array([0.5, 0.1, 0.0, 0.0, 0.0]))
                        inst.do_step(float(2 * k + offset), 1.0)
                        inst.get_outputs()
                except (FMUError, UserError):
                    pass
                except Exception as exc:  # noqa: BLE001 (what the case looks for)
                    errors.append(f"{type(exc).__name__}: {exc}")
            threads = [threading.Thread(target=hammer, args=(i,)) for i in range(2)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(60)
            outs = np.array(inst.get_outputs(), dtype=float)
            if errors:
                return [f"traceback: {errors[0]}"]
            return [] if np.all(np.isfinite(outs)) else [f"wrong result: outputs {outs} after two threads"]
        return _custom(run_it)
    case("fmi-runtime-one-instance-two-threads", "fmi", threads_one, 120)

    def gym_threads(d: Path, a: Path) -> Spec:
        def run_it(folder: Path) -> list[str]:
            import gymnasium
            import numpy as np
            import rlfd  # noqa: F401

            def episode(out: list) -> None:
                env = gymnasium.make("USVBerthing-v0", case=1, backend="fmu")
                obs, _ = env.reset(seed=3)
                out.append(obs)
                for k in range(60):
                    obs, reward, term, trunc, _ = env.step(np.array([0.6, 0.3 * ((k % 3) - 1)], dtype=np.float32))
                    out.append(np.append(obs, reward))
                    if term or trunc:
                        break
                env.close()
            alone: list = []
            episode(alone)
            results: list[list] = [[], []]
            threads = [threading.Thread(target=episode, args=(results[i],)) for i in range(2)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(90)
            bad = [i for i in range(2) if len(results[i]) != len(alone) or any(not np.array_equal(x, y) for x, y in zip(results[i], alone))]
            return [f"wrong result: the fmu-backend env in thread {bad} gave another episode"] if bad else []
        return _custom(run_it)
    case("fmi-gym-fmu-two-threads", "fmi", gym_threads, 150)

    fork_script = r'''
import os, sys, numpy as np
from fmu.fmi.instance import FMU
from fmu.fmi.runtime import FMUInstance
fmu = FMU(sys.argv[1])
inst = FMUInstance(fmu); inst.setup()
inst.set_inputs(np.array([0.5, 0.1, 0, 0, 0])); inst.do_step(0.0, 1.0)
pid = os.fork()
if pid == 0:
    inst.set_inputs(np.array([0.5, 0.1, 0, 0, 0])); inst.do_step(1.0, 1.0)
    sys.exit(0)  # an ordinary end: atexit handlers and finalizers run in the child
_, status = os.waitpid(pid, 0)
inst.do_step(1.0, 1.0)
other = FMUInstance(fmu); other.setup(); other.do_step(0.0, 1.0)
print(status, MODE)
'''
    for mode in ("instance", "gym"):
        def setup(d: Path, a: Path, mode: str = mode) -> Spec:
            if mode == "instance":
                body = fork_script.replace("MODE", "'ok'")
            else:
                body = r'''
import os, sys, numpy as np, gymnasium, rlfd
env = gymnasium.make("USVBerthing-v0", case=1, backend="fmu"); env.reset(seed=0)
env.step(np.array([0.5, 0.1], dtype=np.float32))
pid = os.fork()
if pid == 0:
    env.step(np.array([0.5, 0.1], dtype=np.float32)); sys.exit(0)
_, status = os.waitpid(pid, 0)
env.step(np.array([0.5, 0.1], dtype=np.float32)); env.reset(seed=1)
other = gymnasium.make("USVBerthing-v0", case=1, backend="fmu"); other.reset(seed=0); other.step(np.array([0.5, 0.1], dtype=np.float32))
print(status, 'ok')
'''
            write(d, "fork.py", body)

            def run_it(folder: Path) -> list[str]:
                # undocumented: a forked child that ends normally leaves the parent's FMU usable
                tmp = folder / "tmp"
                tmp.mkdir()
                status, out, err = _python(folder, ["fork.py", str(a / "vessel.fmu")], env={"TMPDIR": str(tmp)}, timeout=120)
                if status != 0 or not out.strip().endswith("ok"):
                    return [f"wrong result: after a forked child ended, the parent failed: exit {status}: {h7._lines(err)[-2:]}"]
                if not out.strip().startswith("0 "):
                    return [f"wrong exit: the forked child ended {out.split()[0]}: {h7._lines(err)[-2:]}"]
                return []
            return _custom(run_it)
        case(f"fmi-fork-{mode}", "fmi", setup, 150)


def _fmpy_case(path: Path, version: int, body: Callable[[Any, Any, int], Any], expect: str) -> list[str]:
    import math

    from fmpy.fmi1 import FMICallException

    md, slave = _fmpy_slave(path, version)
    try:
        try:
            body(md, slave, version)
            refused = None
        except FMICallException as exc:
            refused = str(exc)
        try:
            outs = _outputs(md, slave, version)
        except FMICallException:
            outs = None
        if expect == "refuse" and refused is None:
            return [f"wrong result: accepted (no error status); outputs {outs[:4] if outs else outs}"]
        if expect == "ok" and refused is not None:
            return [f"wrong result: refused: {refused}"]
        if refused is None and outs is not None and not all(math.isfinite(x) for x in outs):
            return [f"wrong result: an OK status with non-finite outputs {[x for x in outs if not math.isfinite(x)][:3]}"]
        return []
    finally:
        try:
            slave.freeInstance()
        except Exception:  # noqa: BLE001 (an instance never made)
            pass
        shutil.rmtree(slave._unzip, ignore_errors=True)


# -- 8. the gymnasium env: the checker, spaces, seeds, wrappers and vector envs --------------------------------------------

GYM_OPTIONS = {
    "twin": dict(backend="twin"), "fmu": dict(backend="fmu"),
    "twin-terminate": dict(backend="twin", limit_handling="terminate"),
    "twin-governor": dict(backend="twin", limit_handling="governor"),
    "twin-governor-estimate": dict(backend="twin", limit_handling="governor", governor_estimate=True),
    "fmu-governor": dict(backend="fmu", limit_handling="governor"),
    "twin-approach": dict(backend="twin", starts="approach"), "fmu-approach": dict(backend="fmu", starts="approach"),
    "twin-slip": dict(backend="twin", harbor="slip"), "twin-quay": dict(backend="twin", harbor="quay_moored", case=1),
    "twin-constant-disturbance": dict(backend="twin", disturbance=[0.01, 0.0, 0.002]),
    "twin-current": dict(backend="twin", environment={"current": {"speed": 0.05, "direction_deg": 90}}),
    "fmu-current-range": dict(backend="fmu", environment={"current": {"speed": [0.0, 0.05], "direction_deg": [0, 360]}}),
    "twin-case3": dict(backend="twin", case=3), "twin-max-steps-5": dict(backend="twin", max_steps=5),
}


def _make(options: dict, **more: Any) -> Any:
    import gymnasium
    import rlfd  # noqa: F401 (registers USVBerthing-v0)

    return gymnasium.make("USVBerthing-v0", **{"case": 1, **options, **more})


def _episode(env: Any, seed: int, steps: int = 200, actions_seed: int = 1) -> list[Any]:
    import numpy as np

    rng = np.random.default_rng(actions_seed)
    obs, info = env.reset(seed=seed)
    trace = [obs.copy()]
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, size=env.action_space.shape).astype(env.action_space.dtype))
        trace.append(np.append(obs, [reward, term, trunc]))
        if term or trunc:
            break
    return trace


def _gym() -> None:
    import numpy as np

    def gym_case(name: str, body: Callable[[], None], timeout: float = 90) -> None:
        def setup(d: Path, a: Path) -> Spec:
            return _custom(lambda folder: _called(body))
        case(f"gym-{name}", "gym", setup, timeout)

    for label, options in GYM_OPTIONS.items():
        def checker(options: dict = options) -> None:
            # docs/training.md: "USVBerthing-v0 and rlfd.envs.BerthingEnv follow the whole protocol" (gymnasium's);
            # gymnasium's own checker must pass without a warning
            import warnings

            from gymnasium.utils.env_checker import check_env
            env = _make(options)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                try:
                    check_env(env.unwrapped, skip_render_check=True)
                except AssertionError as exc:
                    raise h7.Wrong(f"wrong result: check_env: {exc}") from None
            ours = [str(w.message) for w in caught if "WARN" in str(w.message)]
            env.close()
            if ours:
                raise h7.Wrong(f"wrong result: check_env warns: {ours[0][:300]}")
        gym_case(f"check-env-{label}", checker)

        def in_space(options: dict = options) -> None:
            env = _make(options)
            for seed in (0, 1):
                obs, _ = env.reset(seed=seed)
                rng = np.random.default_rng(seed)
                for k in range(150):
                    if not env.observation_space.contains(obs):
                        raise h7.Wrong(f"wrong result: observation {obs} (dtype {obs.dtype}) outside observation_space "
                                       f"{env.observation_space} at step {k}")
                    obs, reward, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
                    if not np.isfinite(reward):
                        raise h7.Wrong(f"wrong result: reward {reward}")
                    if term or trunc:
                        break
            env.close()
        gym_case(f"space-contains-{label}", in_space)

        def seeded_twice(options: dict = options) -> None:
            # gymnasium: reset(seed=s) makes the episode reproducible; a fresh env with s gives it again
            env, fresh = _make(options), _make(options)
            first = _episode(env, 5)
            _episode(env, 9)
            again = _episode(env, 5)
            other = _episode(fresh, 5)
            for name, trace in (("again", again), ("a fresh env", other)):
                if len(trace) != len(first) or any(not np.array_equal(x, y) for x, y in zip(trace, first)):
                    raise h7.Wrong(f"wrong result: reset(seed=5) {name} gave another episode")
            env.close()
            fresh.close()
        gym_case(f"reset-seed-twice-{label}", seeded_twice, 120)

    def unseeded_continues() -> None:
        import gymnasium  # noqa: F401
        a, b = _make({"backend": "twin", "starts": "approach"}), _make({"backend": "twin", "starts": "approach"})
        a.reset(seed=3)
        b.reset(seed=3)
        x = [a.reset()[0] for _ in range(3)]
        y = [b.reset()[0] for _ in range(3)]
        if any(not np.array_equal(p, q) for p, q in zip(x, y)):
            raise h7.Wrong("wrong result: reset() after reset(seed=3) is not reproducible")
        if all(np.array_equal(x[0], p) for p in x[1:]):
            raise h7.Wrong("wrong result: reset() without a seed repeats the same approach start")
    gym_case("reset-unseeded-after-seeded-approach", unseeded_continues)

    def vector(kind: str, context: str | None = None) -> Callable[[], None]:
        def body() -> None:
            import gymnasium
            from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv
            import rlfd  # noqa: F401

            fns = [lambda: gymnasium.make("rlfd:USVBerthing-v0", case=1, backend="twin"),  # rlfd imported in a spawned worker
                   lambda: gymnasium.make("rlfd:USVBerthing-v0", case=2, backend="twin")]
            sync = SyncVectorEnv(fns)
            env = sync if kind == "sync" else AsyncVectorEnv(fns, context=context)
            try:
                obs, _ = env.reset(seed=[0, 1])
                ref, _ = sync.reset(seed=[0, 1]) if env is not sync else (obs, None)
                if not np.array_equal(obs, ref) or not env.observation_space.contains(obs):
                    raise h7.Wrong(f"wrong result: {kind} reset gave {obs} (sync {ref})")
                rng = np.random.default_rng(0)
                for _ in range(170):  # beyond an episode's end: the autoreset
                    action = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
                    out = env.step(action)
                    ref_out = sync.step(action) if env is not sync else out
                    if not np.array_equal(out[0], ref_out[0]) or not np.array_equal(out[1], ref_out[1]):
                        raise h7.Wrong(f"wrong result: {kind} step differs from SyncVectorEnv's")
                    if not np.all(np.isfinite(out[0])):
                        raise h7.Wrong(f"wrong result: non-finite observation {out[0]}")
            finally:
                env.close()
                if env is not sync:
                    sync.close()
        return body
    gym_case("vector-sync", vector("sync"), 120)
    gym_case("vector-async-fork", vector("async", "fork"), 150)
    gym_case("vector-async-spawn", vector("async", "spawn"), 200)
    gym_case("vector-async-forkserver", vector("async", "forkserver"), 200)

    def make_vec() -> None:
        import gymnasium
        import rlfd  # noqa: F401
        for mode in ("sync", "async"):
            env = gymnasium.make_vec("USVBerthing-v0", num_envs=2, vectorization_mode=mode, case=1, backend="twin")
            obs, _ = env.reset(seed=0)
            obs2, *_ = env.step(np.zeros((2, 2), dtype=np.float32))
            env.close()
            if obs.shape[0] != 2 or not np.all(np.isfinite(obs2)):
                raise h7.Wrong(f"wrong result: make_vec {mode}: {obs.shape}")
    gym_case("make-vec", make_vec, 150)

    def wrappers() -> None:
        from gymnasium.wrappers import (ClipAction, FlattenObservation, NormalizeObservation, RecordEpisodeStatistics,
                                        RescaleAction, TimeLimit)
        for wrap in (ClipAction, FlattenObservation, NormalizeObservation, RecordEpisodeStatistics,
                     lambda e: RescaleAction(e, -2.0, 2.0), lambda e: TimeLimit(e, 7)):
            env = wrap(_make({"backend": "twin"}))
            trace = _episode(env, 0, 30)
            if not all(np.all(np.isfinite(t)) for t in trace):
                raise h7.Wrong(f"wrong result: {wrap}: non-finite values")
            env.close()
    gym_case("wrappers", wrappers)

    def spec_roundtrip() -> None:
        import gymnasium
        env = _make({"backend": "twin", "limit_handling": "governor"})
        again = gymnasium.make(env.spec)
        x, y = _episode(env, 4), _episode(again, 4)
        if len(x) != len(y) or any(not np.array_equal(p, q) for p, q in zip(x, y)):
            raise h7.Wrong("wrong result: gymnasium.make(env.spec) is another env")
        import pickle
        pickle.loads(pickle.dumps(env.spec))
    gym_case("spec-roundtrip", spec_roundtrip)

    for label, action in (("low", [-1.0, -1.0]), ("high", [1.0, 1.0]), ("float64", None), ("sampled", "sample")):
        def bounds(action: Any = action, label: str = label) -> None:
            env = _make({"backend": "twin"})
            env.reset(seed=0)
            env.action_space.seed(0)
            for _ in range(20):
                a = env.action_space.sample() if action == "sample" else \
                    np.array([0.5, -0.5], dtype=np.float64) if action is None else np.array(action, dtype=np.float32)
                obs, reward, term, trunc, _ = env.step(a)
                if not env.observation_space.contains(obs) and not term:
                    raise h7.Wrong(f"wrong result: action {label}: observation {obs} outside the space")
                if term or trunc:
                    break
            env.close()
        gym_case(f"action-{label}", bounds)

    def rgb() -> None:
        env = _make({"backend": "twin"}, render_mode="rgb_array")
        env.reset(seed=0)
        frame = env.render()
        env.close()
        if not (isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8):
            raise h7.Wrong(f"wrong result: render() gave {type(frame).__name__} {getattr(frame, 'shape', '')} "
                           f"{getattr(frame, 'dtype', '')}, not an RGB array")
    gym_case("render-rgb-array", rgb)

    def passive_checker() -> None:
        import warnings
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            env = _make({"backend": "twin"})  # gymnasium.make wraps it in PassiveEnvChecker
            _episode(env, 0, 20)
            env.close()
        ours = [str(w.message) for w in caught if "WARN" in str(w.message)]
        if ours:
            raise h7.Wrong(f"wrong result: gymnasium's passive checker warns: {ours[0][:300]}")
    gym_case("passive-checker-silent", passive_checker)


_interp()
_limits()
_resume()
_sweep()
_numbers()
_geometry()
_fmi()
_gym()


# ---- the driver: the fourth pass's runner, with the seventh pass's groups and reusable assets -----------------------

def main() -> int:
    return h7.run_pass("hostile_pass_8", __file__, __doc__.splitlines()[0])

if __name__ == "__main__":
    sys.exit(main())
