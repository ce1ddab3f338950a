"""The sixth hostile pass of issue 31 (docs/reliability.md, "The fifth hostile pass" and before): new angles
on the newer surfaces, run and judged by the fourth pass's runner (``experiments/hostile_pass_4.py``).

    .venv/bin/python experiments/hostile_pass_6.py [--out failures.json] [--only SUBSTRING] [--list] [--code CHECKOUT]

The angles the fourth and fifth passes did not take: file and folder names holding a newline, a carriage
return, a tab, an ANSI escape or starting with '-' (an error naming one is still ONE stderr line); names
of exactly 255 bytes and paths near PATH_MAX; the environment (LANG=C / LC_ALL=C, a TMPDIR that is
missing or a file, HOME unset or a file, XDG_CACHE_HOME a file or unwritable, a damaged kernel or FMU
cache, umask 077); ``--out`` of ``.``, ``..`` and ``/``; outputs into the repository's own examples/
(a shipped file is never replaced); one output given twice in one command; SIGINT during ``fmu build``
and ``export`` at many moments (no temporary in the folder or in $TMPDIR, no half FMU).
Verdicts as in the fourth pass, and "shipped file changed".
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hostile_pass_4 as h4  # noqa: E402 (the runner, the judge and the shared assets)
from hostile_pass_4 import ROOT, TINY, Spec, copy, traj, write  # noqa: E402

h4.CASES.clear()  # this pass's cases only
h4.VERDICTS = (*h4.VERDICTS, "shipped file changed")  # run_case names a custom case's verdict from these
NEW = "<new>"  # as an output: any path that did not exist before (an output folder that holds the inputs)
case = h4.case
RUN_OUTPUTS = ["o", "o.csv", "o.json", "o.html", "o.md", "o.fmu", "o.onnx", "o.gif", "m.png", "figures"]
SGAC_TINY = ["train", "--algo", "sgac", "--case", "1", "--out", "k", *TINY]
ODD = {"newline": "a\nb", "cr": "a\rb", "tab": "a\tb", "ansi": "a\x1b[31mred\x1b[0m", "dash": "-x", "dashdash": "--x",
       "bell-backspace": "a\x07\x08b", "nul-like-del": "a\x7fb", "u2028": "a\u2028b", "rtl": "a\u202eb"}


def _lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def changed_environment(changes: dict[str, str | None] | None) -> dict[str, str]:
    """This process's environment with ``changes`` made (a value None removes its variable)."""
    full = os.environ.copy()
    for key, value in (changes or {}).items():
        if value is None:
            full.pop(key, None)
        else:
            full[key] = value
    return full


def _berth(folder: Path, argv: list[str], env: dict[str, str | None] | None = None, timeout: float = 150,
           umask: int | None = None) -> tuple[int | str, str]:
    """``berth argv`` as a process in ``folder`` with ``env`` changes (None removes a variable): (exit, stderr)."""
    full = changed_environment(env)
    pre = (lambda: os.umask(umask)) if umask is not None else None
    p = subprocess.Popen([sys.executable, "-m", "rlfd.cli", *argv], cwd=folder, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, env=full, start_new_session=True, preexec_fn=pre)
    try:
        _, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        return "hang", ""
    return p.returncode, err.decode("utf-8", "replace")


def _verdict(status: int | str, err: str, expect: str, before: dict[str, str], after: dict[str, str],
             outputs: list[str]) -> list[str]:
    """The fourth pass's judgement of one process run (its problems; none is ok)."""
    lines = _lines(err)
    if status == "hang":
        return ["hang"]
    if "Traceback (most recent call last)" in err:
        return ["traceback: " + " | ".join(lines[-2:])[:400]]
    if isinstance(status, int) and status < 0:
        return [f"wrong exit: killed by signal {-status} ({signal.Signals(-status).name}); " + " | ".join(lines[-2:])[:300]]
    if expect == "either":
        expect = "ok" if status == 0 else "refuse"
    if expect == "refuse":
        if status != 2:
            return [f"wrong exit: {status}: " + " | ".join(lines[-2:])[:400]]
        if len(lines) != 1 or "\r" in err.strip() or "\x1b" in err:
            return [f"more than one stderr line: {err.strip()[:400]!r}"]
        changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
        return [f"output folder changed: {changed[:4]}; {lines[0][:300]}"] if changed else []
    if status != 0:
        return [f"wrong exit: {status}: " + " | ".join(lines[-2:])[:400]]

    def inside(rel: str) -> bool:
        return any(rel == o or rel.startswith(o.rstrip("/") + "/") for o in outputs) or (NEW in outputs and rel not in before)
    changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k) and not inside(k))
    if any(k in before for k in changed):
        return [f"input destroyed: {changed[:4]}"]
    if changed:
        return [f"file outside --out: {changed[:4]}"]
    return []


def _outside_cache(state: dict[str, str]) -> dict[str, str]:
    """A snapshot without the case's own cache folders (the cache is no output; a damaged entry is removed, by design)."""
    return {k: v for k, v in state.items() if k.split("/")[0] not in ("cache", "fresh-cache")}


def process_case(name: str, group: str, prepare: Callable[[Path, Path], list[str]], expect: str = "either",
                 env: Callable[[Path], dict[str, str | None]] | None = None, outputs: list[str] | None = None,
                 timeout: float = 150, umask: int | None = None,
                 after: Callable[[Path], list[str]] | None = None) -> None:
    """A case that runs ``berth`` as a process (its own environment or umask) and is judged as the fourth pass does;
    ``after`` adds checks of its own on the folder."""
    def setup(d: Path, a: Path) -> Spec:
        argv = prepare(d, a)

        def run(folder: Path) -> list[str]:
            before = _outside_cache(h4.snapshot(folder))
            status, err = _berth(folder, argv, env(folder) if env else None, timeout - 10, umask)
            problems = _verdict(status, err, expect, before, _outside_cache(h4.snapshot(folder)),
                                outputs if outputs is not None else RUN_OUTPUTS)
            return problems or (after(folder) if after else [])
        return Spec(custom=run)
    case(name, group, setup, timeout)


# -- 1. names holding control characters or starting with '-' -------------------------------------------------

def _odd_names() -> None:
    for label, odd in ODD.items():
        def missing(slot_argv: Callable[[str], list[str]], odd: str = odd) -> Callable[[Path, Path], Spec]:
            def setup(d: Path, a: Path) -> Spec:
                return Spec(slot_argv(odd), outputs=RUN_OUTPUTS)
            return setup
        missing_inputs: dict[str, Callable[[str], list[str]]] = {
            "harbor": lambda n: ["simulate", "--case", "1", "--steps", "3", f"--harbor={n}.json", "--out", "o.csv"],
            "actions": lambda n: ["simulate", "--case", "1", "--steps", "3", f"--actions={n}.csv", "--out", "o.csv"],
            "controller": lambda n: ["simulate", "--case", "1", "--steps", "3", f"--controller={n}.fmu", "--out", "o.csv"],
            "eval-run": lambda n: ["eval", "--quiet", "--", n],
            "export-run": lambda n: ["export", "--out", "o.fmu", "--", n],
            "plot": lambda n: ["plot", "--out", "o", "--", n],
            "view": lambda n: ["view", "--html", "o.html", "--", n + ".csv"],
            "robustness": lambda n: ["robustness", "--out", "o", "--quiet", "--", n],
            "export-system": lambda n: ["export-system", "--out", "o", "--", n + ".ssd"],
            "sweep": lambda n: ["sweep", "--out", "o", "--", n + ".toml"],
            "current-field": lambda n: ["fmu", "build", "--model", "environment", f"--current-field={n}.json", "--out", "o"],
            "resume": lambda n: ["train", "--algo", "td3", "--case", "1", "--out", "o", f"--resume={n}", *TINY],
        }
        for slot, argv_of in missing_inputs.items():
            case(f"name-{label}-missing-{slot}", "odd names", missing(argv_of), timeout=30)

        def damaged(fname: str, content: str, argv_of: Callable[[str], list[str]], odd: str = odd) -> Callable[[Path, Path], Spec]:
            def setup(d: Path, a: Path) -> Spec:
                write(d, odd + fname, content)
                return Spec(argv_of(odd + fname), outputs=RUN_OUTPUTS, keep=[odd + fname])
            return setup
        damaged_inputs = {
            "harbor": (".json", "{", lambda n: ["simulate", "--case", "1", "--steps", "3", f"--harbor={n}", "--out", "o.csv"]),
            "actions": (".csv", "tau_u,tau_r\nx,y\n", lambda n: ["simulate", "--case", "1", "--steps", "3", f"--actions={n}",
                                                                 "--out", "o.csv"]),
            "trajectory": (".csv", "X,Y\n1\n", lambda n: ["plot", "--out", "o", "--", n]),
            "sweep": (".toml", "title = [", lambda n: ["sweep", "--out", "o", "--", n]),
            "ssd": (".ssd", "<x", lambda n: ["export-system", "--out", "o", "--", n]),
        }
        for slot, (fname, content, argv_of) in damaged_inputs.items():
            case(f"name-{label}-damaged-{slot}", "odd names", damaged(fname, content, argv_of), timeout=30)

        def run_named(argv_of: Callable[[str], list[str]], expect: str, outputs: Callable[[str], list[str]], odd: str = odd) -> Callable:
            def setup(d: Path, a: Path) -> Spec:
                copy(a, "tiny", d, odd)
                return Spec(argv_of(odd), expect=expect, outputs=outputs(odd), keep=[f"{odd}/config.json", f"{odd}/checkpoints/last.pt"])
            return setup
        case(f"name-{label}-eval-run", "odd names", run_named(lambda n: ["eval", "--quiet", "--", n], "ok", lambda n: []), 60)
        case(f"name-{label}-export-run", "odd names", run_named(lambda n: ["export", "--out", "o.fmu", "--", n], "ok",
                                                                 lambda n: ["o.fmu"]), 60)
        case(f"name-{label}-plot-run", "odd names", run_named(lambda n: ["plot", "--out", "o", "--", n], "ok", lambda n: ["o"]), 60)
        case(f"name-{label}-damaged-config", "odd names",
             lambda d, a, odd=odd: (copy(a, "tiny", d, odd), write(d, f"{odd}/config.json", "{"),
                                    Spec(["eval", "--quiet", "--", odd], outputs=[]))[2], 30)

        # outputs of odd names: an ok run writes exactly there; a refusal is one line
        outputs_of: dict[str, tuple[Callable[[Path, Path, str], list[str]], Callable[[str], list[str]]]] = {
            "simulate-out": (lambda d, a, n: ["simulate", "--case", "1", "--steps", "3", f"--out={n}.csv"], lambda n: [n + ".csv", n + ".json"]),
            "plot-out": (lambda d, a, n: ["plot", traj(d, a), f"--out={n}"], lambda n: [n]),
            "view-html": (lambda d, a, n: ["view", traj(d, a), f"--html={n}.html"], lambda n: [n + ".html"]),
            "export-out": (lambda d, a, n: ["export", str(copy(a, "tiny", d, "run")), f"--out={n}.fmu"], lambda n: [n + ".fmu"]),
            "train-out": (lambda d, a, n: ["train", "--algo", "td3", "--case", "1", f"--out={n}", *TINY], lambda n: [n]),
            "fmu-build-out": (lambda d, a, n: ["fmu", "build", f"--out={n}"], lambda n: [n]),
            "traj-out": (lambda d, a, n: ["eval", str(copy(a, "tiny", d, "run")), "--quiet", f"--traj-out={n}"], lambda n: [n]),
        }
        for slot, (argv_of, outs) in outputs_of.items():
            def setup(d: Path, a: Path, argv_of: Callable = argv_of, outs: Callable = outs, odd: str = odd) -> Spec:
                return Spec(argv_of(d, a, odd), expect="either", outputs=outs(odd), keep=["run/config.json"])
            case(f"name-{label}-output-{slot}", "odd names", setup, 90)

        # an output in a missing folder of an odd name, and one over a folder of that name: one line
        def into_missing(d: Path, a: Path, odd: str = odd) -> Spec:
            return Spec(["simulate", "--case", "1", "--steps", "3", f"--out={odd}/sub/o.csv"], expect="either",
                        outputs=[odd])
        case(f"name-{label}-output-in-missing-folder", "odd names", into_missing, 30)

        def over_folder(d: Path, a: Path, odd: str = odd) -> Spec:
            (d / odd).mkdir()
            write(d, f"{odd}/keep.txt", "x")
            return Spec(["simulate", "--case", "1", "--steps", "3", f"--out={odd}"], outputs=[], keep=[f"{odd}/keep.txt"])
        case(f"name-{label}-output-over-folder", "odd names", over_folder, 30)

        def too_long(d: Path, a: Path, odd: str = odd) -> Spec:  # an error that names the odd name via the OS
            return Spec(["simulate", "--case", "1", "--steps", "3", f"--out={odd}{'y' * 300}.csv"], outputs=[])
        case(f"name-{label}-output-too-long", "odd names", too_long, 30)

        def sweep_label(d: Path, a: Path, odd: str = odd) -> Spec:
            write(d, "s.toml", (d.parent.parent / "assets" / "s.toml").read_text().replace('title = "tiny"', f'title = {json.dumps(odd)}'))
            return Spec(["sweep", "s.toml", "--report", str(copy(a, "sweep_out", d, "so")), "--out", "o.md"], expect="either",
                        outputs=["o.md", "figures", "o"])
        case(f"name-{label}-sweep-title", "odd names", sweep_label, 60)

        def run_dir_template(d: Path, a: Path, odd: str = odd) -> Spec:
            write(d, "s.toml", (d.parent.parent / "assets" / "s.toml").read_text().replace('"{algo}-case{case}-seed{seed}"',
                                                                                           json.dumps(odd + "{seed}")))
            return Spec(["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"], expect="either", outputs=["o"])
        case(f"name-{label}-sweep-run-dir", "odd names", run_dir_template, 90)

        def model_save(d: Path, a: Path, odd: str = odd) -> Spec:
            from fmu.errors import UserError
            from rlfd.api import Model
            model = Model.load(copy(a, "tiny", d, "run"))
            return Spec(call=lambda: Model.load(model.save(d / f"{odd}.zip")), errors=(UserError,), expect="either",
                        outputs=[f"{odd}.zip"], keep=["run/config.json"])
        case(f"name-{label}-model-save-load", "odd names", model_save, 60)

        def gym_harbor(d: Path, a: Path, odd: str = odd) -> Spec:
            from fmu.errors import UserError

            def call() -> None:
                import gymnasium as gym

                import rlfd  # noqa: F401
                gym.make("USVBerthing-v0", harbor=f"{odd}.json", backend="twin").reset(seed=0)
            return Spec(call=call, errors=(UserError,))
        case(f"name-{label}-gym-missing-harbor", "odd names", gym_harbor, 30)


# -- 2. names at the limits: 255 bytes, paths near PATH_MAX ----------------------------------------------------

def _limits() -> None:
    def name(n: int, ext: str = "") -> str:
        return "n" * (n - len(ext)) + ext
    def at(n: int) -> dict[str, tuple[Callable[[Path, Path], list[str]], list[str]]]:
        """Commands whose output has a name of ``n`` bytes: (argv, outputs)."""
        csv, js, html, fmu, png, md, plain = (name(n, e) for e in (".csv", ".json", ".html", ".fmu", ".png", ".md", ""))
        return {
            "simulate": (lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--out", csv], [csv, csv[:-4] + ".json"]),
            "plot": (lambda d, a: ["plot", traj(d, a), "--out", plain], [plain]),
            "view-html": (lambda d, a: ["view", traj(d, a), "--html", html], [html]),
            "export": (lambda d, a: ["export", str(copy(a, "tiny", d, "run")), "--out", fmu], [fmu]),
            "train": (lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out", plain, *TINY], [plain]),
            "fmu-build": (lambda d, a: ["fmu", "build", "--out", plain], [plain]),
            "traj-out": (lambda d, a: ["eval", str(copy(a, "tiny", d, "run")), "--quiet", "--traj-out", plain], [plain]),
            "robustness": (lambda d, a: ["robustness", str(copy(a, "tiny", d, "run")), "--out", plain, "--cases", "1", "--speeds", "0",
                                         "--directions", "1", "--quiet"], [plain]),
            "eval-map": (lambda d, a: ["eval", str(copy(a, "tiny", d, "run")), "--quiet", "--starts", "2", "--map", png], [png]),
            "export-system": (lambda d, a: ["export-system", str(copy(a, "sys", d, "s") / "closed_loop_fmus.ssd"), "--out", plain],
                              [plain]),
            "report": (lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report", str(copy(a, "sweep_out", d, "so")),
                                     "--out", md], [md, "figures"]),
        }
    for n in (255, 250, 240):
        for slot, (argv_of, outs) in at(n).items():
            # a 255-byte trajectory's sidecar would be 256 bytes: refused in one line (docs/reliability.md)
            expect = "refuse" if (n, slot) == (255, "simulate") else "ok"

            def setup(d: Path, a: Path, argv_of: Callable = argv_of, outs: list[str] = outs, expect: str = expect) -> Spec:
                return Spec(argv_of(d, a), expect=expect, outputs=[*outs, "figures"], keep=["run/config.json"])
            case(f"limit-name-{n}-bytes-{slot}", "limits", setup, 90)

    def deep(d: Path, total: int) -> str:
        """A folder path relative to ``d`` of about ``total`` bytes (made), of 200-byte parts."""
        parts, length = [], 0
        while length + 201 < total:
            parts.append("d" * 200)
            length += 201
        rel = "/".join(parts)
        (d / rel).mkdir(parents=True)
        return rel
    for total in (3000, 3900, 4090):
        def sim(d: Path, a: Path, total: int = total) -> Spec:
            rel = deep(d, total - len(str(d)))
            return Spec(["simulate", "--case", "1", "--steps", "3", "--out", f"{rel}/o.csv"], expect="either", outputs=["d" * 200])
        case(f"limit-deep-{total}-simulate-out", "limits", sim, 30)

        def plot(d: Path, a: Path, total: int = total) -> Spec:
            rel = deep(d, total - len(str(d)))
            return Spec(["plot", traj(d, a), "--out", f"{rel}/o"], expect="either", outputs=["d" * 200])
        case(f"limit-deep-{total}-plot-out", "limits", plot, 60)

        def train(d: Path, a: Path, total: int = total) -> Spec:
            rel = deep(d, total - len(str(d)))
            return Spec(["train", "--algo", "td3", "--case", "1", "--out", f"{rel}/r", *TINY], expect="either", outputs=["d" * 200])
        case(f"limit-deep-{total}-train-out", "limits", train, 60)

        def inp(d: Path, a: Path, total: int = total) -> Spec:
            rel = deep(d, total - len(str(d)))
            shutil.copy(h4.PAPER, d / rel / "h.json")
            return Spec(["simulate", "--case", "1", "--steps", "3", "--harbor", f"{rel}/h.json", "--out", "o.csv"], expect="ok",
                        outputs=["o.csv", "o.json"])
        case(f"limit-deep-{total}-harbor-in", "limits", inp, 30)

        def run_in(d: Path, a: Path, total: int = total) -> Spec:
            rel = deep(d, total - len(str(d)) - 120)  # room for the run's own files
            copy(a, "tiny", d, f"{rel}/r")
            return Spec(["eval", f"{rel}/r", "--quiet"], expect="ok", outputs=[])
        case(f"limit-deep-{total}-eval-run", "limits", run_in, 60)

    def beyond(d: Path, a: Path) -> Spec:
        return Spec(["simulate", "--case", "1", "--steps", "3", "--out", "/".join(["e" * 250] * 20) + "/o.csv"], outputs=[])
    case("limit-beyond-path-max-output", "limits", beyond, 30)


# -- 3. the environment --------------------------------------------------------------------------------------

def _environment() -> None:
    CACHE = "USV_BERTHING_CACHE"
    envs: dict[str, Callable[[Path], dict[str, str | None]]] = {
        "lang-c": lambda d: {"LANG": "C", "LC_ALL": "C", "PYTHONUTF8": None, "PYTHONIOENCODING": None},
        "lang-c-no-coercion": lambda d: {"LANG": "C", "LC_ALL": "C", "PYTHONCOERCECLOCALE": "0", "PYTHONUTF8": "0",
                                         "PYTHONIOENCODING": None},
        "lang-latin1": lambda d: {"LANG": "en_US.ISO-8859-1", "LC_ALL": "en_US.ISO-8859-1", "PYTHONUTF8": "0"},
        "tmpdir-missing": lambda d: {"TMPDIR": str(d / "no-such-tmp")},
        "tmpdir-file": lambda d: {"TMPDIR": str(d / "tmpfile")},
        "home-unset": lambda d: {"HOME": None},
        "home-file": lambda d: {"HOME": str(d / "tmpfile"), CACHE: None, "XDG_CACHE_HOME": None, "MPLCONFIGDIR": None},
        "xdg-file": lambda d: {"XDG_CACHE_HOME": str(d / "tmpfile"), CACHE: None},
        "xdg-proc": lambda d: {"XDG_CACHE_HOME": "/proc/self", CACHE: None},
        "cache-file": lambda d: {CACHE: str(d / "tmpfile")},
        "cache-in-proc": lambda d: {CACHE: "/proc/self/usv"},
        "cwd-env-columns-0": lambda d: {"COLUMNS": "0"},
        "cc-bogus": lambda d: {"CC": "no-such-compiler-xyz", CACHE: str(d / "fresh-cache")},
    }
    commands: dict[str, tuple[Callable[[Path, Path], list[str]], list[str]]] = {
        "simulate": (lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--out", "é.csv"], ["é.csv", "é.json"]),
        "simulate-missing-harbor": (lambda d, a: ["simulate", "--case", "1", "--harbor", "é-missing.json", "--out", "o.csv"], []),
        "fmu-build-no-cache": (lambda d, a: ["fmu", "build", "--no-cache", "--out", "o"], ["o"]),
        "fmu-build": (lambda d, a: ["fmu", "build", "--out", "o"], ["o"]),
        "export": (lambda d, a: ["export", str(copy(a, "tiny", d, "run")), "--out", "o.fmu"], ["o.fmu"]),
        "view-video": (lambda d, a: ["view", traj(d, a), "--video", "o.gif", "--speed", "20"], ["o.gif"]),
        "plot": (lambda d, a: ["plot", traj(d, a), "--out", "o"], ["o"]),
        "train-sgac": (lambda d, a: SGAC_TINY[:6] + ["o"] + SGAC_TINY[7:], ["o"]),
        "eval-shipped": (lambda d, a: ["eval", str(ROOT / "examples" / "pretrained" / "sgac-case1"), "--quiet", "--episodes", "1"], []),
        "export-system": (lambda d, a: ["export-system", str(copy(a, "sys", d, "s") / "closed_loop_fmus.ssd"), "--out", "o"], ["o"]),
    }
    few = ("simulate", "simulate-missing-harbor", "fmu-build", "train-sgac")  # the environments that touch little else
    for env_name, env in envs.items():
        for cmd, (argv_of, outs) in commands.items():
            if env_name in ("lang-latin1", "home-unset", "cwd-env-columns-0", "cc-bogus", "xdg-proc") and cmd not in few:
                continue
            def prepare(d: Path, a: Path, argv_of: Callable = argv_of) -> list[str]:
                write(d, "tmpfile", "not a folder")
                return argv_of(d, a)
            process_case(f"env-{env_name}-{cmd}", "environment", prepare, "either", env, outs + ["fresh-cache"], timeout=120)

    # a damaged cache: the kernels (MPBE's rollout, the critics' output layer) and the FMUs, truncated or emptied
    def damaged_cache(kind: str, what: str) -> Callable[[Path, Path], list[str]]:
        def prepare(d: Path, a: Path) -> list[str]:
            cache = d / "cache"
            status, err = _berth(d, SGAC_TINY if what == "kernels" else ["fmu", "build", "--out", "first"],
                                 {CACHE: str(cache)})
            assert status == 0, err
            shutil.rmtree(d / ("k" if what == "kernels" else "first"))
            files = sorted((cache / ("kernels" if what == "kernels" else "fmu")).glob("*"))
            assert files, "nothing cached"
            for f in files:
                data = f.read_bytes()
                f.write_bytes({"truncated": data[:len(data) // 3], "empty": b"", "header-only": data[:64],
                               "garbage": b"\x7fELF" + b"\0" * 500, "not-elf": b"hello\n" * 100}[kind])
            return SGAC_TINY if what == "kernels" else ["fmu", "build", "--out", "o"]
        return prepare
    for kind in ("truncated", "empty", "header-only", "garbage", "not-elf"):
        process_case(f"cache-{kind}-kernels-train-sgac", "environment", damaged_cache(kind, "kernels"), "either",
                     lambda d: {CACHE: str(d / "cache")}, ["k", "cache"], timeout=120)
        process_case(f"cache-{kind}-fmu-build", "environment", damaged_cache(kind, "fmu"), "either",
                     lambda d: {CACHE: str(d / "cache")}, ["o", "cache"], timeout=120)

    def kernel_is_folder(d: Path, a: Path) -> list[str]:
        status, err = _berth(d, SGAC_TINY, {CACHE: str(d / "cache")})
        assert status == 0, err
        shutil.rmtree(d / "k")
        for f in (d / "cache" / "kernels").glob("*.so"):
            f.unlink()
            f.mkdir()
        return SGAC_TINY
    process_case("cache-kernel-is-a-folder-train-sgac", "environment", kernel_is_folder, "either",
                 lambda d: {CACHE: str(d / "cache")}, ["k", "cache"], timeout=120)

    # umask: an output's mode follows the umask, as a file written with open() would
    def modes(expect_file: int, expect_dir: int) -> Callable[[Path], list[str]]:
        def check(folder: Path) -> list[str]:
            wrong = []
            for p in sorted(folder.rglob("*")):
                if p.name in ("t.csv", "t.json") or p.is_symlink() or "run" in p.relative_to(folder).parts[:1]:
                    continue
                mode = p.stat().st_mode & 0o777
                want = expect_dir if p.is_dir() else expect_file
                if p.name == ".lock":
                    continue
                if mode != want:
                    wrong.append(f"{p.relative_to(folder)} {oct(mode)} not {oct(want)}")
            return [f"output folder changed: modes {wrong[:4]}"] if wrong else []
        return check
    umask_cmds: dict[str, Callable[[Path, Path], list[str]]] = {
        "simulate": lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"],
        "plot": lambda d, a: ["plot", traj(d, a), "--out", "o"],
        "view-html": lambda d, a: ["view", traj(d, a), "--html", "o.html"],
        "export": lambda d, a: ["export", str(copy(a, "tiny", d, "run")), "--out", "o.fmu"],
        "train": lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY],
        "fmu-build": lambda d, a: ["fmu", "build", "--out", "o"],
        "traj-out": lambda d, a: ["eval", str(copy(a, "tiny", d, "run")), "--quiet", "--traj-out", "o"],
        "export-system": lambda d, a: ["export-system", str(copy(a, "sys", d, "s") / "closed_loop_fmus.ssd"), "--out", "o"],
        "robustness": lambda d, a: ["robustness", str(copy(a, "tiny", d, "run")), "--out", "o", "--cases", "1", "--speeds", "0",
                                    "--directions", "1", "--quiet"],
    }
    for cmd, argv_of in umask_cmds.items():
        for mask, f_mode, d_mode in ((0o077, 0o600, 0o700), (0o022, 0o644, 0o755), (0o002, 0o664, 0o775)):
            def after(folder: Path, f_mode: int = f_mode, d_mode: int = d_mode, cmd: str = cmd) -> list[str]:
                skip = {"s"}  # the copied system
                sub = [p for p in folder.iterdir() if p.name not in skip | {"t.csv", "t.json", "run"}]
                for p in sub:
                    if p.is_dir():
                        problems = modes(f_mode, d_mode)(p)
                        if (p.stat().st_mode & 0o777) != d_mode:
                            problems.append(f"output folder changed: {p.name} {oct(p.stat().st_mode & 0o777)}")
                    else:
                        m = p.stat().st_mode & 0o777
                        problems = [f"output folder changed: {p.name} {oct(m)} not {oct(f_mode)}"] if m != f_mode else []
                    if problems:
                        return problems
                return []
            process_case(f"umask-{mask:03o}-{cmd}", "environment", argv_of, "ok", None, RUN_OUTPUTS, timeout=120,
                         umask=mask, after=after)


# -- 4. --out of '.', '..' and '/'; outputs into the shipped examples/ ---------------------------------------------

def _in_sub(argv: list[str], expect: str, outputs: list[str]) -> Callable[[Path], list[str]]:
    """Run ``berth argv`` in the case folder's ``sub`` (so ``..`` is the case folder); judge the case folder."""
    def run(folder: Path) -> list[str]:
        before = h4.snapshot(folder)
        status, err = _berth(folder / "sub", argv)
        return _verdict(status, err, expect, before, h4.snapshot(folder), outputs)
    return run


def _dots() -> None:
    cmds: dict[str, tuple[Callable[[Path, Path], list[str]], str]] = {
        # (argv with OUT for the output folder, expect); the inputs live in the case folder (../ from sub)
        "plot": (lambda d, a: ["plot", "../" + traj(d, a), "--out", "OUT"], "either"),
        "robustness": (lambda d, a: ["robustness", "../" + copy(a, "tiny", d, "run").name, "--out", "OUT", "--cases", "1",
                                     "--speeds", "0", "--directions", "1", "--quiet"], "either"),
        "train": (lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out", "OUT", *TINY], "refuse"),
        "traj-out": (lambda d, a: ["eval", "../" + copy(a, "tiny", d, "run").name, "--quiet", "--traj-out", "OUT"], "either"),
        "fmu-build": (lambda d, a: ["fmu", "build", "--out", "OUT"], "either"),
        "export-system": (lambda d, a: ["export-system", "../s/closed_loop_fmus.ssd", "--out", "OUT"], "either"),
        "sweep": (lambda d, a: ["sweep", "../" + copy(a, "s.toml", d).name, "--out", "OUT", "--quiet", "--workers", "1"], "either"),
        "simulate": (lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--out", "OUT"], "refuse"),
        "view-html": (lambda d, a: ["view", "../" + traj(d, a), "--html", "OUT"], "refuse"),
        "export": (lambda d, a: ["export", "../" + copy(a, "tiny", d, "run").name, "--out", "OUT"], "refuse"),
        "eval-map": (lambda d, a: ["eval", "../" + copy(a, "tiny", d, "run").name, "--quiet", "--starts", "2", "--map", "OUT"], "refuse"),
    }
    for cmd, (argv_of, expect) in cmds.items():
        for spelled, rel_out in ((".", "sub"), ("..", ""), ("./", "sub"), ("../", ""), ("sub/..", "")):
            def setup(d: Path, a: Path, argv_of: Callable = argv_of, expect: str = expect, spelled: str = spelled,
                      rel_out: str = rel_out, cmd: str = cmd) -> Spec:
                (d / "sub").mkdir()
                write(d, "sub/keep.txt", "x")
                if cmd == "export-system":
                    copy(a, "sys", d, "s")
                argv = [spelled if x == "OUT" else x for x in argv_of(d, a)]
                # the output folder is the case folder or sub: an ok run may add, never replace what was there
                outputs = ["sub"] if rel_out == "sub" else [NEW]

                def run(folder: Path) -> list[str]:
                    problems = _in_sub(argv, expect, outputs)(folder)
                    if not problems and not (folder / "sub" / "keep.txt").is_file():
                        problems = ["input destroyed: sub/keep.txt"]
                    return problems
                return Spec(custom=run)
            case(f"dots-{cmd}-out-{spelled.replace('/', 'S')}", "dots", setup, 120)

    # '/': only commands that must refuse it (a file output; a run directory that exists): nothing may be written to /
    # (``sweep --out /`` is left out: a sweep adds its runs to an existing folder, by design)
    for cmd, argv in {"train": ["train", "--algo", "td3", "--case", "1", "--out", "/", *TINY],
                      "simulate": ["simulate", "--case", "1", "--steps", "3", "--out", "/"],
                      "view-html": ["view", "t.csv", "--html", "/"],
                      "export": ["export", "run", "--out", "/"],
                      "fmu-build-root-file": ["fmu", "build", "--out", "/etc/hostname"],
                      "traj-out-proc": ["eval", "run", "--quiet", "--traj-out", "/proc"],
                      "plot-out-proc": ["plot", "t.csv", "--out", "/proc/self"]}.items():
        def setup(d: Path, a: Path, argv: list[str] = argv) -> Spec:
            copy(a, "s.toml", d)
            copy(a, "tiny", d, "run")
            traj(d, a)
            root_before = sorted(os.listdir("/"))

            def run(folder: Path) -> list[str]:
                before = h4.snapshot(folder)
                status, err = _berth(folder, argv)
                problems = _verdict(status, err, "refuse", before, h4.snapshot(folder), [])
                if sorted(os.listdir("/")) != root_before:
                    problems.append("file outside --out: / changed")
                return problems
            return Spec(custom=run)
        case(f"dots-{cmd}-out-root", "dots", setup, 120)


def _shipped_state() -> dict[str, str]:
    state = {}
    for p in sorted((ROOT / "examples").rglob("*")):
        if p.is_file():
            state[str(p.relative_to(ROOT))] = hashlib.sha256(p.read_bytes()).hexdigest()
        elif p.is_dir():
            state[str(p.relative_to(ROOT))] = "dir"
    return state


# Allowed by choice (docs/reliability.md, "The sixth hostile pass"): evaluating into a shipped run's own eval folder
# replaces its episodes; their trajectories come out byte for byte the same, their sidecars name the run's path
REWRITES_SIDECARS = {"eval-traj-out-run-eval": "examples/pretrained/sgac-case1/eval/"}


def _shipped() -> None:
    pre = ROOT / "examples" / "pretrained" / "sgac-case1"
    gov = ROOT / "examples" / "pretrained" / "sgac-governor-case1"
    harbors = ROOT / "examples" / "harbors"
    systems = ROOT / "examples" / "systems"
    attacks: dict[str, list[str]] = {
        "eval-traj-out-run": ["eval", str(pre), "--quiet", "--episodes", "1", "--traj-out", str(pre)],
        "eval-traj-out-run-eval": ["eval", str(pre), "--quiet", "--episodes", "1", "--traj-out", str(pre / "eval")],
        "eval-traj-out-checkpoints": ["eval", str(pre), "--quiet", "--episodes", "1", "--traj-out", str(pre / "checkpoints")],
        "eval-map-over-readme": ["eval", str(pre), "--quiet", "--starts", "2", "--map", str(pre / "README.md")],
        "eval-map-over-config": ["eval", str(pre), "--quiet", "--starts", "2", "--map", str(pre / "config.json")],
        "plot-run-into-itself": ["plot", str(pre), "--out", str(pre)],
        "plot-run-into-eval": ["plot", str(pre), "--out", str(pre / "eval")],
        "plot-run-into-other-run": ["plot", str(pre), "--out", str(gov)],
        "robustness-into-run": ["robustness", str(pre), "--out", str(pre), "--cases", "1", "--speeds", "0", "--directions", "1", "--quiet"],
        "robustness-into-harbors": ["robustness", str(pre), "--out", str(harbors), "--cases", "1", "--speeds", "0",
                                    "--directions", "1", "--quiet"],
        "export-over-config": ["export", str(pre), "--out", str(pre / "config.json")],
        "export-over-metrics": ["export", str(pre), "--out", str(pre / "metrics.csv")],
        "export-over-command": ["export", str(pre), "--out", str(pre / "COMMAND")],
        "train-resume-shipped": ["train", "--algo", "sgac", "--case", "1", "--out", str(pre), "--resume", str(pre), *TINY],
        "train-into-shipped": ["train", "--algo", "td3", "--case", "1", "--out", str(pre), *TINY],
        "simulate-over-harbor": ["simulate", "--case", "1", "--steps", "3", "--harbor", str(harbors / "paper.json"),
                                 "--out", str(harbors / "paper.json")],
        "simulate-over-other-harbor": ["simulate", "--case", "1", "--steps", "3", "--out", str(harbors / "slip.csv")],
        "view-html-over-readme": ["view", str(pre), "--html", str(pre / "README.md")],
        "view-video-over-metrics": ["view", str(pre), "--video", str(pre / "metrics.csv")],
        "fmu-build-into-systems": ["fmu", "build", "--out", str(systems)],
        "export-system-into-systems": ["export-system", str(systems / "closed_loop_fmus.ssd"), "--out", str(systems)],
        "sweep-report-over-toml": ["sweep", str(next((ROOT / "examples" / "sweeps").glob("*.toml"))), "--report",
                                   "so", "--out", str(next((ROOT / "examples" / "sweeps").glob("*.toml")))],
        "eval-traj-out-pretrained": ["eval", str(pre), "--quiet", "--episodes", "1", "--traj-out", str(ROOT / "examples" / "pretrained")],
        "nmpc-out-harbor": ["nmpc", "--case", "1", "--out", str(harbors / "paper.json")],
    }
    for name, argv in attacks.items():
        def setup(d: Path, a: Path, argv: list[str] = argv, name: str = name) -> Spec:
            copy(a, "sweep_out", d, "so")

            def run(folder: Path) -> list[str]:
                shipped = _shipped_state()
                before = h4.snapshot(folder)
                status, err = _berth(folder, argv, timeout=100)
                now = _shipped_state()
                changed = sorted(k for k in shipped if now.get(k) != shipped[k])
                if changed and name in REWRITES_SIDECARS:  # the sidecars name the run as given; every CSV must be the same
                    rewritten = [k for k in changed if k.startswith(REWRITES_SIDECARS[name]) and k.endswith(".json")]
                    subprocess.run(["git", "checkout", "--", *rewritten], cwd=ROOT, check=False, capture_output=True)
                    changed = [k for k in changed if k not in rewritten]
                added = sorted(set(now) - set(shipped))
                for rel in sorted(added, key=len, reverse=True):  # leave the checkout clean; an addition is not a defect
                    p = ROOT / rel
                    shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink(missing_ok=True)
                if changed:  # put the checkout back
                    subprocess.run(["git", "checkout", "--", *changed], cwd=ROOT, check=False, capture_output=True)
                    return [f"shipped file changed: {changed[:4]} (exit {status}: {err.strip()[:200]})"]
                problems = _verdict(status, err, "either", before, h4.snapshot(folder), [])
                if not problems and status == 0 and added:
                    return []
                return problems
            return Spec(custom=run)
        case(f"shipped-{name}", "shipped files", setup, 120)


# -- 5. the same output twice in one command ---------------------------------------------------------------------

def _twice() -> None:
    run = lambda d, a: str(copy(a, "tiny", d, "run"))
    pairs: dict[str, Callable[[Path, Path], list[str]]] = {
        "view-html-and-video-same": lambda d, a: ["view", traj(d, a), "--html", "x", "--video", "x"],
        "view-html-and-video-same-gif": lambda d, a: ["view", traj(d, a), "--html", "x.gif", "--video", "x.gif"],
        "view-html-and-video-alias": lambda d, a: ["view", traj(d, a), "--html", "x.html", "--video", "./x.html"],
        "view-html-is-sidecar": lambda d, a: ["view", traj(d, a), "--html", "t.json"],
        "view-video-is-sidecar": lambda d, a: ["view", traj(d, a), "--video", "t.json"],
        "eval-map-is-traj-out": lambda d, a: ["eval", run(d, a), "--quiet", "--starts", "2", "--traj-out", "o", "--map", "o"],
        "eval-map-is-traj-out-new": lambda d, a: ["eval", run(d, a), "--quiet", "--starts", "2", "--traj-out", "o/", "--map", "./o"],
        "eval-map-is-run": lambda d, a: ["eval", run(d, a), "--quiet", "--starts", "2", "--map", "run"],
        "eval-traj-out-is-run": lambda d, a: ["eval", run(d, a), "--quiet", "--traj-out", "run"],
        "eval-map-is-run-config": lambda d, a: ["eval", run(d, a), "--quiet", "--starts", "2", "--map", "run/config.json"],
        "eval-map-is-starts": lambda d, a: (write(d, "p.csv", "X,Y,psi_deg\n8,4,180\n"),
                                            ["eval", run(d, a), "--quiet", "--starts", "p.csv", "--map", "p.csv"])[1],
        "robustness-out-is-run": lambda d, a: ["robustness", run(d, a), "--out", "run", "--cases", "1", "--speeds", "0",
                                               "--directions", "1", "--quiet"],
        "robustness-out-is-starts": lambda d, a: (write(d, "p.csv", "X,Y,psi_deg\n8,4,180\n"),
                                                  ["robustness", run(d, a), "--out", "p.csv", "--starts", "p.csv", "--speeds", "0",
                                                   "--directions", "1", "--quiet"])[1],
        "train-out-is-resume": lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out", run(d, a), "--resume", "run", *TINY],
        "train-out-is-harbor": lambda d, a: (copy(a, "paper.json", d, "h.json"),
                                             ["train", "--algo", "td3", "--case", "1", "--out", "h.json", "--harbor", "h.json", *TINY])[1],
        "fmu-build-out-is-field": lambda d, a: ["fmu", "build", "--model", "environment", "--current-field",
                                                str(copy(a, "field.json", d, "f.json")), "--out", "f.json"],
        "simulate-out-is-actions": lambda d, a: (write(d, "act.csv", "tau_u,tau_r\n0,0\n"),
                                                 ["simulate", "--case", "1", "--steps", "1", "--actions", "act.csv", "--out", "act.csv"])[1],
        "simulate-sidecar-is-disturbance": lambda d, a: (write(d, "w.json", '{"speed": 0.0, "direction_deg": 0.0}'),
                                                         ["simulate", "--case", "1", "--steps", "1", "--disturbance", "w.json",
                                                          "--out", "w.csv"])[1],
        "simulate-sidecar-is-harbor": lambda d, a: (copy(a, "paper.json", d, "h.json"),
                                                    ["simulate", "--case", "1", "--steps", "1", "--harbor", "h.json", "--out", "h.csv"])[1],
        "simulate-sidecar-is-controller-folder": lambda d, a: (copy(a, "controller.fmu", d, "c.fmu"),
                                                               ["simulate", "--case", "1", "--steps", "1", "--controller", "c.fmu",
                                                                "--out", "c.fmu"])[1],
        "export-out-is-onnx-of-same": lambda d, a: ["export", run(d, a), "--out", "run/checkpoints/last.pt"],
        "export-system-out-is-ssd-folder": lambda d, a: ["export-system", str(copy(a, "sys", d, "s") / "closed_loop_fmus.ssd"),
                                                         "--out", "s/closed_loop_fmus.ssd"],
        "report-out-is-notes": lambda d, a: (write(d, "n.md", "notes"),
                                             ["sweep", str(copy(a, "s.toml", d)), "--report", str(copy(a, "sweep_out", d, "so")),
                                              "--out", "n.md", "--notes", "n.md"])[1],
        "report-out-in-report": lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report", str(copy(a, "sweep_out", d, "so")),
                                              "--out", "so/o.md"],
        "plot-out-is-trajectory": lambda d, a: ["plot", traj(d, a), "--out", "t.csv"],
        "plot-out-is-sidecar": lambda d, a: ["plot", traj(d, a), "--out", "t.json"],
    }
    for name, argv_of in pairs.items():
        def setup(d: Path, a: Path, argv_of: Callable = argv_of, name: str = name) -> Spec:
            argv = argv_of(d, a)
            keep = [p.name for p in d.iterdir() if p.is_file()] + ["run/config.json", "run/checkpoints/last.pt", "run/metrics.csv",
                                                                  "s/closed_loop_fmus.ssd", "so/index.md"]
            return Spec(argv, expect="either", outputs=["o", "o.md", "figures", "x", "x.gif", "x.html", "w.csv", "h.csv",
                                                        *ADDED_BESIDE.get(name, [])], keep=keep)
        case(f"twice-{name}", "same output twice", setup, 90)


# Allowed by choice (docs/reliability.md, "The sixth hostile pass"): these add their files beside an input's and
# replace none of them (the kept files above are checked unchanged)
ADDED_BESIDE = {"robustness-out-is-run": ["run/cells.csv", "run/summary.md", "run/polar_td3_still_water.png"],
                "report-out-in-report": ["so/o.md", "so/figures"]}


# -- 6. SIGINT during fmu build and export -------------------------------------------------------------------------

def _interrupts() -> None:
    commands: dict[str, tuple[Callable[[Path, Path], Any], list[str]]] = {
        "fmu-build": (lambda d, a: None, ["fmu", "build", "--no-cache", "--out", "o"]),
        "fmu-build-fmi3": (lambda d, a: None, ["fmu", "build", "--no-cache", "--fmi-version", "3", "--out", "o"]),
        "fmu-build-environment": (lambda d, a: copy(a, "field.json", d, "f.json"),
                                  ["fmu", "build", "--no-cache", "--model", "environment", "--current-field", "f.json", "--out", "o"]),
        "fmu-build-over-earlier": (lambda d, a: shutil.copytree(a / "fmu2", d / "o"), ["fmu", "build", "--no-cache", "--out", "o"]),
        "fmu-build-cached": (lambda d, a: None, ["fmu", "build", "--out", "o"]),
        "export": (lambda d, a: copy(a, "tiny", d, "run"), ["export", "run", "--out", "o.fmu"]),
        "export-over-earlier": (lambda d, a: (copy(a, "tiny", d, "run"), copy(a, "controller.fmu", d, "o.fmu")),
                                ["export", "run", "--out", "o.fmu"]),
        "export-onnx": (lambda d, a: copy(a, "tiny", d, "run"), ["export", "run", "--out", "o.onnx"]),
        "export-system-ssp": (lambda d, a: copy(a, "sys", d, "s"), ["export-system", "s/closed_loop_fmus.ssd", "--format", "ssp",
                                                                     "--out", "o"]),
    }
    for name, (prepare, argv) in commands.items():
        for delay in (0.6, 1.0, 1.4, 1.8, 2.3, 3.0):
            def setup(d: Path, a: Path, prepare: Callable = prepare, argv: list[str] = argv, delay: float = delay) -> Spec:
                prepare(d, a)
                (d / "tmp").mkdir()
                return Spec(custom=lambda folder: _interrupted(folder, argv, delay))
            case(f"sigint-{name}-{delay}s", "sigint", setup, 150)


def _fmu_whole(path: Path) -> str | None:
    """None if ``path`` is a whole FMU (a zip with its model description), else what is wrong."""
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
            if bad is not None:
                return f"member {bad} damaged"
            want = "SystemStructure.ssd" if path.suffix == ".ssp" else "modelDescription.xml"
            if want not in z.namelist():
                return f"no {want}"
    except (zipfile.BadZipFile, OSError) as exc:
        return str(exc)
    return None


PACKAGE_FRAME = re.compile(r'File "[^"]*/(rlfd|fmu|visualization)/[^"]*\.py"')


def _in_python_start_up(text: str) -> bool:
    """A traceback none of whose frames is the package's: SIGINT came while Python itself started (its site
    module and the .pth files of the environment), before any code of the package ran, and Python's own
    default handler reported it (docs/reliability.md, "The standard streams and signals")."""
    return "Traceback" in text and not PACKAGE_FRAME.search(text)


def _interrupted(folder: Path, argv: list[str], delay: float) -> list[str]:
    """``berth argv`` interrupted (SIGINT to its group) after ``delay`` s, with TMPDIR in the case folder: one
    line or done; no temporary in the folder or in $TMPDIR; any FMU there is whole; what was there before is as it was.
    berth starts with SIGINT at its default: a pass run as a background job of a shell (``... &``) has SIGINT
    ignored, which its processes inherit, and then Python never raises KeyboardInterrupt (every case held)."""
    before = h4.snapshot(folder)
    env = {**os.environ, "TMPDIR": str(folder / "tmp")}
    p = subprocess.Popen([sys.executable, "-m", "rlfd.cli", *argv], cwd=folder, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, env=env, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # see below
    time.sleep(delay)
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
    try:
        _, err = p.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        return ["hang: did not stop within 120 s of SIGINT"]
    time.sleep(0.3)  # a compiler child of the group ends on its own SIGINT
    text = err.decode("utf-8", "replace").strip()
    lines = _lines(text)
    if "Traceback" in text and not _in_python_start_up(text):
        return ["traceback: " + " | ".join(lines[-2:])]
    if p.returncode not in (0, 1, 2, 130, -signal.SIGINT) or (p.returncode == 1 and "Traceback" not in text):
        return [f"wrong exit: {p.returncode}: {' | '.join(lines[-2:])}"]
    if p.returncode in (2, 130) and len(lines) != 1:
        return ["more than one stderr line: " + " | ".join(lines[:3])]
    left_tmp = sorted(str(q.relative_to(folder)) for q in (folder / "tmp").rglob("*"))
    if left_tmp:
        return [f"output folder changed: left in $TMPDIR {left_tmp[:3]} (exit {p.returncode})"]
    after = h4.snapshot(folder)
    new = [k for k in after if k not in before and (".tmp" in Path(k).name or Path(k).name.startswith("."))
           and not k.endswith(".lock")]
    if new:
        return [f"output folder changed: temporaries left {new[:3]} (exit {p.returncode})"]
    for k in after:
        if k.endswith((".fmu", ".ssp")) and after[k] not in ("dir", "special") and not k.startswith(("run/", "s/")):
            problem = _fmu_whole(folder / k)
            if problem:
                return [f"output folder changed: {k} is a half FMU ({problem}), exit {p.returncode}"]
    if p.returncode not in (0, -signal.SIGINT):  # -SIGINT: the signal came after main() returned (its outputs are whole, checked above)
        changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k) and k != "tmp")
        if changed:
            return [f"output folder changed: {changed[:4]} (exit {p.returncode})"]
    return []


_odd_names()
_limits()
_environment()
_dots()
_shipped()
_twice()
_interrupts()

if __name__ == "__main__":
    sys.exit(h4.main(__file__, "hostile_pass_6", __doc__))
