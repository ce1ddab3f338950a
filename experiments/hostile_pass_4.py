"""The fourth hostile pass of issue 31 (docs/reliability.md, "The fourth hostile pass"): generated cases
over the newer surfaces, each under a timeout, each given one verdict.

    .venv/bin/python experiments/hostile_pass_4.py [--out failures.json] [--only SUBSTRING] [--list] [--code CHECKOUT]

A case is ``berth ARGS`` (called in-process, ``rlfd.cli.main``) or a Python call (the FMU runtime, the
gymnasium env, ``rlfd.api.Model``) in a folder of its own, with what it must do: be refused (exit 2,
one stderr line, the folder byte for byte as before), succeed (exit 0, nothing changed outside its
outputs), or either; inputs it must never change; optionally a fault injected into ``os.fsync``,
``os.replace`` or ``os.mkdir`` (a full disk, ENOSPC, or Ctrl-C) after a first good run made the
outputs a failed run must keep. The cases run one after another in a worker process; a case that
kills its worker (a segmentation fault) or outlives its timeout is recorded and the worker restarted.
A few cases (two commands into one --out at once, ``view --serve``) start ``berth`` processes of
their own.

Verdicts: ok, traceback, hang, wrong exit, more than one stderr line, output folder changed, input
destroyed, file outside --out. The summary counts them; the failing cases go to the JSON (--out).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import hashlib
import io
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "harbors" / "paper.json"
SLIP = ROOT / "examples" / "harbors" / "slip.json"  # the shipped harbour with obstacles: the base of the geometry cases
TINY = ["--episodes", "2", "--seed", "0", "--backend", "twin", "--warmup-steps", "50", "--batch-size", "16",
        "--checkpoint-every", "1", "--eval-every", "2", "--quiet"]
VERDICTS = ("ok", "traceback", "hang", "wrong exit", "more than one stderr line", "output folder changed",
            "input destroyed", "file outside --out")


# ---- cases -----------------------------------------------------------------------------------------

@dataclass
class Spec:
    """What a case runs and what it must do."""

    argv: list[str] | None = None  # berth ARGV in-process
    call: Callable[[], Any] | None = None  # or a Python call
    expect: str = "refuse"  # refuse | ok | either | run-failed (a sweep whose run failed: exit 1)
    outputs: list[str] = field(default_factory=list)  # paths (relative to the case folder) an ok run may change
    keep: list[str] = field(default_factory=list)  # paths that must stay byte for byte, whatever the outcome
    fault: tuple[str, int, str] | None = None  # (os function, n-th call, "ENOSPC" | "interrupt")
    errors: tuple[type, ...] = ()  # exceptions a Python call may raise as its refusal
    custom: Callable[[Path], list[str]] | None = None  # runs itself; returns its problems


@dataclass
class Case:
    name: str
    group: str
    setup: Callable[[Path, Path], Spec]  # (case folder, assets folder) -> Spec
    timeout: float = 90.0


CASES: dict[str, Case] = {}


def case(name: str, group: str, setup: Callable[[Path, Path], Spec], timeout: float = 90.0) -> None:
    assert name not in CASES, name
    CASES[name] = Case(name, group, setup, timeout)


def copy(assets: Path, name: str, d: Path, as_: str | None = None) -> Path:
    source, target = assets / name, d / (as_ or name)
    target.parent.mkdir(parents=True, exist_ok=True)
    if source.is_dir():
        shutil.copytree(source, target, symlinks=True)
    else:
        shutil.copy(source, target)
    return target


def traj(d: Path, assets: Path, name: str = "t") -> str:
    """A trajectory CSV and its sidecar, copied as NAME.csv/NAME.json; returns the CSV's name."""
    copy(assets, "sim.csv", d, f"{name}.csv")
    copy(assets, "sim.json", d, f"{name}.json")
    return f"{name}.csv"


def write(d: Path, name: str, content: str | bytes) -> str:
    path = d / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(content.encode("utf-8", "surrogatepass") if isinstance(content, str) else content)
    return name


def harbor(**changes: Any) -> dict:
    data = json.loads(SLIP.read_text())
    for key, value in changes.items():
        node = data
        *path, last = key.split(".")
        for part in path:
            node = node[int(part)] if isinstance(node, list) else node[part]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return data


# -- 1. outputs that are inputs under other names ----------------------------------------------------

def _aliases() -> None:
    spellings = {  # how a case may spell the file NAME of its folder
        "same": lambda n: n, "dot": lambda n: f"./{n}", "updown": lambda n: f"sub/../{n}",
        "dirlink": lambda n: f"L/{n}", "absolute": None,
    }

    def spell(d: Path, how: str, name: str) -> str:
        (d / "sub").mkdir(exist_ok=True)
        if not (d / "L").exists():
            (d / "L").symlink_to(".")
        return str(d / name) if how == "absolute" else spellings[how](name)

    for how in spellings:
        # simulate: the sidecar of --out over the harbour, the disturbance, the actions; the CSV over the actions
        def sim_harbor(d: Path, a: Path, how: str = how) -> Spec:
            copy(a, "paper.json", d, "h.json")
            return Spec(["simulate", "--case", "1", "--steps", "3", "--harbor", "h.json", "--out", spell(d, how, "h.csv")],
                        keep=["h.json"])
        case(f"alias-simulate-sidecar-over-harbor-{how}", "alias", sim_harbor)

        def sim_dist(d: Path, a: Path, how: str = how) -> Spec:
            write(d, "w.json", '{"current": {"speed": 0.01, "direction_deg": 90}}')
            return Spec(["simulate", "--case", "1", "--steps", "3", "--disturbance", "w.json", "--out", spell(d, how, "w.csv")],
                        keep=["w.json"])
        case(f"alias-simulate-sidecar-over-disturbance-{how}", "alias", sim_dist)

        def sim_actions(d: Path, a: Path, how: str = how) -> Spec:
            write(d, "act.csv", "tau_u,tau_r\n0.1,0\n0.1,0\n0.1,0\n")
            return Spec(["simulate", "--case", "1", "--steps", "3", "--actions", "act.csv", "--out", spell(d, how, "act.csv")],
                        keep=["act.csv"])
        case(f"alias-simulate-out-over-actions-{how}", "alias", sim_actions)

        def view_html(d: Path, a: Path, how: str = how) -> Spec:
            traj(d, a)
            return Spec(["view", "t.csv", "--html", spell(d, how, "t.json")], keep=["t.json", "t.csv"])
        case(f"alias-view-html-over-sidecar-{how}", "alias", view_html)

        def eval_map(d: Path, a: Path, how: str = how) -> Spec:
            copy(a, "tiny", d, "run")
            write(d, "p.csv", "X,Y,psi_deg\n10,5,180\n")
            return Spec(["eval", "run", "--quiet", "--starts", "p.csv", "--map", spell(d, how, "run/config.json")],
                        keep=["run/config.json"])
        case(f"alias-eval-map-over-run-config-{how}", "alias", eval_map)

        def export_config(d: Path, a: Path, how: str = how) -> Spec:
            copy(a, "tiny", d, "run")
            return Spec(["export", "run", "--format", "fmu", "--out", spell(d, how, "run/config.json")],
                        keep=["run/config.json"])
        case(f"alias-export-fmu-over-run-config-{how}", "alias", export_config)

        def export_ckpt(d: Path, a: Path, how: str = how) -> Spec:
            copy(a, "tiny", d, "run")
            return Spec(["export", "run", "--format", "onnx", "--out", spell(d, how, "run/checkpoints/last.pt")],
                        keep=["run/checkpoints/last.pt"])
        case(f"alias-export-onnx-over-checkpoint-{how}", "alias", export_ckpt)

        def view_run_config(d: Path, a: Path, how: str = how) -> Spec:
            copy(a, "tiny", d, "run")
            return Spec(["view", "run", "--html", spell(d, how, "run/config.json")], keep=["run/config.json"])
        case(f"alias-view-html-over-run-config-{how}", "alias", view_run_config)

        def fmu_field(d: Path, a: Path, how: str = how) -> Spec:
            copy(a, "field.json", d, "o/environment-field.fmu")  # the name of the FMU a field builds
            return Spec(["fmu", "build", "--model", "environment", "--current-field", spell(d, how, "o/environment-field.fmu"),
                         "--out", "o"], keep=["o/environment-field.fmu"])
        case(f"alias-fmu-build-over-current-field-{how}", "alias", fmu_field)

        def sweep_copy(d: Path, a: Path, how: str = how) -> Spec:
            copy(a, "sweep_out", d, "o")
            return Spec(["sweep", spell(d, how, "o/.sweep/sweep.toml"), "--out", "o", "--quiet", "--workers", "1",
                         "--set", "episodes=3"], expect="either", outputs=["o"], keep=["o/.sweep/sweep.toml"])
        case(f"alias-sweep-from-its-own-copy-{how}", "alias", sweep_copy, timeout=120)

        def robust_summary(d: Path, a: Path, how: str = how) -> Spec:
            copy(a, "tiny", d, "run")
            write(d, "o/summary.md", "my notes\n")
            return Spec(["robustness", "run", "--out", "o", "--starts", spell(d, how, "o/summary.md"), "--speeds", "0",
                         "--directions", "1", "--quiet"], keep=["o/summary.md"])
        case(f"alias-robustness-starts-is-summary-{how}", "alias", robust_summary)

        def plot_notes(d: Path, a: Path, how: str = how) -> Spec:
            copy(a, "sweep_out", d, "o")
            return Spec(["sweep", "s.toml", "--report", "o", "--out", spell(d, how, "s.toml")], keep=["s.toml"])

        def plot_notes_setup(d: Path, a: Path, how: str = how) -> Spec:
            copy(a, "s.toml", d)
            return plot_notes(d, a, how)
        case(f"alias-sweep-report-over-its-file-{how}", "alias", plot_notes_setup)

    # outputs beside inputs that are fine: another case of the name, a link replaced, not its file
    def case_variant(d: Path, a: Path) -> Spec:
        copy(a, "paper.json", d, "h.json")
        return Spec(["simulate", "--case", "1", "--steps", "3", "--harbor", "h.json", "--out", "H.csv"], expect="ok",
                    outputs=["H.csv", "H.json"], keep=["h.json"])
    case("alias-simulate-other-case-of-name", "alias", case_variant)

    def link_out(d: Path, a: Path) -> Spec:
        write(d, "act.csv", "tau_u,tau_r\n0.1,0\n0.1,0\n0.1,0\n")
        (d / "o.csv").symlink_to("act.csv")
        return Spec(["simulate", "--case", "1", "--steps", "3", "--actions", "act.csv", "--out", "o.csv"], expect="either",
                    outputs=["o.csv", "o.json"], keep=["act.csv"])
    case("alias-simulate-out-is-link-to-actions", "alias", link_out)

    def dangling(d: Path, a: Path) -> Spec:
        (d / "o.csv").symlink_to("/nonexistent/x.csv")
        return Spec(["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"], expect="either", outputs=["o.csv", "o.json"])
    case("alias-simulate-out-dangling-link", "alias", dangling)

    def sidecar_dir(d: Path, a: Path) -> Spec:
        (d / "o.json").mkdir()
        write(d, "o.json/keep.txt", "x")
        return Spec(["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"], keep=["o.json/keep.txt"])
    case("alias-simulate-sidecar-is-a-directory", "alias", sidecar_dir)

    def trailing(d: Path, a: Path) -> Spec:
        return Spec(["simulate", "--case", "1", "--steps", "3", "--out", "o.csv/"], expect="either", outputs=["o.csv", "o.json"])
    case("alias-simulate-out-trailing-slash", "alias", trailing)

    def outside(d: Path, a: Path) -> Spec:
        traj(d, a)
        return Spec(["plot", "t.csv", "--out", "../outside-plot"], expect="ok", outputs=[])
    case("alias-plot-out-relative-outside", "alias", outside)  # writes where it is told: counted as ok below

    def traj_out_run(d: Path, a: Path) -> Spec:
        copy(a, "tiny", d, "run")
        # refused: --traj-out is a new or empty folder, or an earlier --traj-out's (the sixth pass's rule, docs/reliability.md)
        return Spec(["eval", "run", "--quiet", "--traj-out", "run/checkpoints"], expect="refuse",
                    keep=["run/checkpoints/last.pt", "run/config.json", "run/metrics.csv"])
    case("alias-eval-traj-out-into-checkpoints", "alias", traj_out_run)

    def robust_run(d: Path, a: Path) -> Spec:
        copy(a, "tiny", d, "run")
        return Spec(["robustness", "run", "--out", "run", "--cases", "1", "--speeds", "0", "--directions", "1", "--quiet"],
                    expect="either", outputs=["run/cells.csv", "run/summary.md", "run/polar_td3_still_water.png"],
                    keep=["run/checkpoints/last.pt", "run/config.json", "run/metrics.csv"])
    case("alias-robustness-out-is-its-run", "alias", robust_run)

    def system_in_out(d: Path, a: Path) -> Spec:
        copy(a, "sys", d, "o")
        names = [str(p.relative_to(d)) for p in (d / "o").rglob("*") if p.is_file()]
        return Spec(["export-system", "o/closed_loop_fmus.ssd", "--format", "ssp", "--out", "o"], expect="either",
                    outputs=["o/closed_loop_fmus.ssp", "o/SystemStructure.ssd"], keep=names)
    case("alias-export-system-ssp-into-its-folder", "alias", system_in_out)

    def ssp_name_is_input(d: Path, a: Path) -> Spec:
        copy(a, "sys", d, "o")
        shutil.copy(d / "o" / "vessel.fmu", d / "o" / "closed_loop_fmus.ssp")
        text = (d / "o" / "closed_loop_fmus.ssd").read_text().replace('source="vessel.fmu"', 'source="closed_loop_fmus.ssp"')
        write(d, "o/closed_loop_fmus.ssd", text)
        return Spec(["export-system", "o/closed_loop_fmus.ssd", "--format", "ssp", "--out", "o"],
                    keep=["o/closed_loop_fmus.ssp"])
    case("alias-export-system-ssp-over-a-component", "alias", ssp_name_is_input)

    def video_over_csv(d: Path, a: Path) -> Spec:
        traj(d, a)
        os.link(d / "t.csv", d / "v.gif")
        return Spec(["view", "t.csv", "--video", "v.gif", "--speed", "20"], keep=["t.csv"])
    case("alias-view-video-hardlink-of-input", "alias", video_over_csv)

    def plot_into_run_eval(d: Path, a: Path) -> Spec:
        copy(a, "tiny", d, "run")
        return Spec(["plot", "run", "--out", "run"], expect="ok", outputs=["run/harbor_plane.png", "run/learning_curves.png",
                    "run/time_histories_case1.png"], keep=["run/metrics.csv", "run/config.json"])
    case("alias-plot-into-its-run", "alias", plot_into_run_eval)


# -- 2. degenerate arguments -------------------------------------------------------------------------

ODD_INTS = ["0", "-1", "1e308", "nan", "1_0", "\u0661", "\uff13", " 2", "9" * 40, "2.0"]
ODD_FLOATS = ["nan", "inf", "1e308", "1_0", "\u0661", "5e-324", " 1 "]


def _degenerate() -> None:
    def flag_case(name: str, argv_of: Callable[[Path, Path, str], list[str]], values: list[str],
                  good: set[str] = frozenset(), timeout: float = 90.0) -> None:
        for i, value in enumerate(values):
            def setup(d: Path, a: Path, value: str = value) -> Spec:
                return Spec(argv_of(d, a, value), expect="either" if value in good else "refuse",
                            outputs=["o", "o.csv", "o.json", "o.html"])
            case(f"arg-{name}-{i:02d}-{value.strip()[:12].encode('unicode_escape').decode()}", "argument", setup, timeout)

    sim = lambda flag: lambda d, a, v: ["simulate", "--case", "1", "--steps", "3", "--out", "o.csv", flag, v]
    flag_case("simulate-steps", lambda d, a, v: ["simulate", "--case", "1", "--out", "o.csv", "--steps", v],
              ODD_INTS, good={"0", " 2"}, timeout=60)
    flag_case("simulate-seed", sim("--seed"), ["-1", "1e308", "9" * 40, "2147483648", "18446744073709551616", "\u0661", "1_0"],
              good={"2147483648"})
    flag_case("simulate-case", lambda d, a, v: ["simulate", "--steps", "3", "--out", "o.csv", "--case", v],
              ["0", "-1", "4", "9" * 40, "\u0661", "1_0", "01", "+1"], good={"01", "+1"})
    flag_case("simulate-start", lambda d, a, v: ["simulate", "--steps", "3", "--out", "o.csv", "--start", v],
              ["nan,5,180", "inf,5,180", "1e308,5,180", "10,5", "10,5,180,0", "10,,5", "10 ,5,180", "10,5,1e308", "10,5,nan",
               "-0,5,180", "10,5,180,", "", "   "], good={"10 ,5,180", "-0,5,180"})  # digits: a known leftover
    flag_case("view-speed", lambda d, a, v: ["view", traj(d, a), "--html", "o.html", "--speed", v], ODD_FLOATS + ["0", "-1"],
              good={" 1 "})
    flag_case("view-port", lambda d, a, v: ["view", traj(d, a), "--serve", "--port", v], ["0", "-1", "65536", "1e308", "nan",
              "9" * 40, "0x1f40"])
    flag_case("view-host", lambda d, a, v: ["view", traj(d, a), "--serve", "--port", "7391", "--host", v],
              ["203.0.113.7", "999.1.1.1", "::ffff:203.0.113.7", "127.0.0.1:80", "http://127.0.0.1", "1.2.3", "fe80::1%lo99",
               "example.invalid", "127.0.0.1 ", "\u0661\u0662\u0667.0.0.1", "[::1]", "::ffff:127.0.0.1"], timeout=30)
    flag_case("plot-hull-every", lambda d, a, v: ["plot", traj(d, a), "--out", "o", "--hull-every", v], ODD_INTS,
              good={" 2", "9" * 40})
    rob = lambda flag: lambda d, a, v: ["robustness", str(copy(a, "tiny", d, "run")), "--out", "o", "--cases", "1", "--speeds",
                                        "0", "--directions", "1", "--quiet", flag, v]
    flag_case("robustness-directions", rob("--directions"), ODD_INTS + ["100001"], good={" 2"})
    flag_case("robustness-speeds", rob("--speeds"), ["nan", "inf", "-5", "1e308", "0,0", "0,,1", ",", "1_0", "\u0661", "5e-324"],
              good={"0,0", "0,,1", "5e-324"})
    flag_case("robustness-cases", rob("--cases"), ["0", "-1", "4", "1,1", ",", "1,,2", "\u0661", "1_0", "1.0"], good={"1,1", "1,,2"})
    flag_case("robustness-wind", rob("--wind"), ODD_FLOATS + ["-1"], good={"5e-324", " 1 "})
    flag_case("robustness-max-cells", rob("--max-cells"), ["0", "-1", "nan", "1e308", "9" * 40], good={"9" * 40})
    flag_case("robustness-starts", rob("--starts"), ["0", "-1", "nan", "1e308", "\u0661", "1_0", "2.5"], good=set())
    ev = lambda flag: lambda d, a, v: ["eval", str(copy(a, "tiny", d, "run")), "--quiet", "--traj-out", "o", flag, v]
    flag_case("eval-case", ev("--case"), ["0", "-1", "4", "9" * 40, "\u0661", "1_0"])
    flag_case("eval-episodes", ev("--episodes"), ["0", "-1", "nan", "\u0661"])
    flag_case("eval-starts", ev("--starts"), ["0", "-1", "nan", "2.5", "\u0661"])
    flag_case("sweep-workers", lambda d, a, v: ["sweep", str(copy(a, "s.toml", d)), "--out", "o", "--quiet", "--workers", v],
              ["0", "-1", "nan", "9" * 40, "\u0661"], good={"9" * 40}, timeout=120)
    flag_case("sweep-set", lambda d, a, v: ["sweep", str(copy(a, "s.toml", d)), "--out", "o", "--quiet", "--workers", "1",
                                            "--set", v],
              ["episodes=0", "episodes=-1", "episodes=1e308", "episodes=inf", "episodes=nan", "seeds={start=0,stop=-5}",
               "seeds=[]", "cases=[]", "algos=[]", "=2", "episodes", "episodes=", "a.b.c.d=1", 'run_dir="{seed[0]}"',
               'run_dir="{seed.real}"', 'run_dir="{0}"', 'run_dir="{}"', 'run_dir="{seed!r:>300}"', 'run_dir="{algo:\\u0000}"',
               'title="\\u0000"', "settings.lr=1e400", "settings.gamma=nan", 'settings.nope=1', "episodes=2 ", " episodes=2",
               'run_dir="a/../b"', 'run_dir="/abs/{seed}"', 'run_dir="~/{seed}"', 'run_dir="{seed}\\n"', 'run_dir="C:{seed}"',
               "seeds={start=0,stop=1,step=0}", "seeds={start=0,stop=1,step=-1}", "seeds=[1e308]", "seeds=[-1]",
               "episodes=9223372036854775808"],
              good={"episodes=2 ", " episodes=2", 'run_dir="{seed.real}"', 'run_dir="C:{seed}"', 'run_dir="~/{seed}"',
                    'title="\\u0000"'},
              timeout=120)
    nm = lambda flag: lambda d, a, v: ["nmpc", "--start", "2.0,1.5,180", "--out", "o.csv", "--horizon", "2", flag, v]
    flag_case("nmpc-horizon", lambda d, a, v: ["nmpc", "--start", "2.0,1.5,180", "--out", "o.csv", "--horizon", v],
              ["0", "-1", "9" * 40, "1e308", "\u0661"])
    flag_case("nmpc-hull-error", nm("--hull-error"), ["-1", "-2", "nan", "inf", "1e308", "-0.9999999999"], good={"-0.9999999999"})
    tr = lambda flag: lambda d, a, v: ["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY, flag, v]
    for flag in ("--gamma", "--lr", "--tau", "--sigma", "--termination-penalty", "--governor-margin", "--target-noise",
                 "--noise-clip"):
        flag_case(f"train{flag}", tr(flag), ["nan", "1e308", "\u0661"], timeout=60)
    for flag in ("--batch-size", "--buffer-size", "--warmup-steps", "--eval-every", "--checkpoint-every", "--policy-delay"):
        flag_case(f"train{flag}", tr(flag), ["0", "-1", "1e308", "\u0661"], timeout=60,
                  good={"0"} if flag in ("--warmup-steps", "--policy-delay") else set())
    flag_case("train-seed", lambda d, a, v: ["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY[:2], *TINY[4:], "--seed", v],
              ["-1", "9" * 40, "2147483648", "18446744073709551616", "\u0661", "1_0"], good={"2147483648"}, timeout=60)
    flag_case("train-episodes", lambda d, a, v: ["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY[2:], "--episodes", v],
              ["0", "-1", "\u0661", "1_0", "9" * 40, str(2**63)], timeout=60)

    def duplicated(d: Path, a: Path) -> Spec:
        return Spec(["simulate", "--case", "1", "--case", "2", "--steps", "3", "--out", "o.csv", "--out", "p.csv"],
                    expect="either", outputs=["p.csv", "p.json", "o.csv", "o.json"])
    case("arg-simulate-duplicated-flags", "argument", duplicated)

    def dup_starts(d: Path, a: Path) -> Spec:
        return Spec(["simulate", "--start", "10,5,180", "--start", "nan,0,0", "--steps", "3", "--out", "o.csv"])
    case("arg-simulate-duplicated-start-last-bad", "argument", dup_starts)

    def surrogate_out(d: Path, a: Path) -> Spec:
        return Spec(["simulate", "--case", "1", "--steps", "3", "--out", "caf\udce9.csv"], expect="ok",
                    outputs=["caf\udce9.csv", "caf\udce9.json"])
    case("arg-simulate-out-not-utf8-name", "argument", surrogate_out)

    def surrogate_plot(d: Path, a: Path) -> Spec:
        traj(d, a)
        return Spec(["plot", "t.csv", "--out", "pl\udce9"], expect="ok", outputs=["pl\udce9"])
    case("arg-plot-out-not-utf8-name", "argument", surrogate_plot)

    def surrogate_missing(d: Path, a: Path) -> Spec:
        return Spec(["simulate", "--case", "1", "--steps", "3", "--harbor", "h\udce9.json", "--out", "o.csv"])
    case("arg-simulate-missing-harbor-not-utf8-name", "argument", surrogate_missing)

    def surrogate_train(d: Path, a: Path) -> Spec:
        return Spec(["train", "--algo", "td3", "--case", "1", "--out", "r\udce9", *TINY], expect="ok", outputs=["r\udce9"])
    case("arg-train-out-not-utf8-name", "argument", surrogate_train, timeout=60)

    def surrogate_export(d: Path, a: Path) -> Spec:
        copy(a, "tiny", d, "run")
        return Spec(["export", "run", "--out", "c\udce9.fmu"], expect="ok", outputs=["c\udce9.fmu"])
    case("arg-export-out-not-utf8-name", "argument", surrogate_export)

    def surrogate_eval(d: Path, a: Path) -> Spec:
        copy(a, "tiny", d, "r\udce9")
        return Spec(["eval", "r\udce9", "--quiet", "--traj-out", "o"], expect="ok", outputs=["o"])
    case("arg-eval-run-not-utf8-name", "argument", surrogate_eval)

    def surrogate_fmu(d: Path, a: Path) -> Spec:
        return Spec(["fmu", "build", "--out", "f\udce9"], expect="ok", outputs=["f\udce9"])
    case("arg-fmu-build-out-not-utf8-name", "argument", surrogate_fmu)

    def surrogate_sys(d: Path, a: Path) -> Spec:
        copy(a, "sys", d, "s\udce9")
        return Spec(["export-system", "s\udce9/closed_loop_fmus.ssd", "--out", "o\udce9"], expect="ok", outputs=["o\udce9"])
    case("arg-export-system-not-utf8-names", "argument", surrogate_sys)

    def surrogate_rob(d: Path, a: Path) -> Spec:
        copy(a, "tiny", d, "run")
        return Spec(["robustness", "run", "--out", "o\udce9", "--cases", "1", "--speeds", "0", "--directions", "1", "--quiet"],
                    expect="ok", outputs=["o\udce9"])
    case("arg-robustness-out-not-utf8-name", "argument", surrogate_rob)

    def surrogate_view(d: Path, a: Path) -> Spec:
        traj(d, a, "t\udce9")
        return Spec(["view", "t\udce9.csv", "--html", "v\udce9.html"], expect="ok", outputs=["v\udce9.html"])
    case("arg-view-not-utf8-names", "argument", surrogate_view)

    def surrogate_sweep(d: Path, a: Path) -> Spec:
        copy(a, "s.toml", d)
        return Spec(["sweep", "s.toml", "--out", "o\udce9", "--quiet", "--workers", "1"], expect="ok", outputs=["o\udce9"])
    case("arg-sweep-out-not-utf8-name", "argument", surrogate_sweep, timeout=120)

    def surrogate_status(d: Path, a: Path) -> Spec:
        copy(a, "s.toml", d)
        copy(a, "sweep_out", d, "o\udce9")
        return Spec(["sweep", "s.toml", "--status", "o\udce9"], expect="ok", outputs=[])
    case("arg-sweep-status-not-utf8-name", "argument", surrogate_status)

    def surrogate_report(d: Path, a: Path) -> Spec:
        copy(a, "s.toml", d)
        copy(a, "sweep_out", d, "o\udce9")
        return Spec(["sweep", "s.toml", "--report", "o\udce9", "--out", "p\udce9.md"], expect="ok",
                    outputs=["p\udce9.md", "figures"])
    case("arg-sweep-report-not-utf8-name", "argument", surrogate_report)


# -- 3. damaged files --------------------------------------------------------------------------------

def damages(text: bytes) -> dict[str, bytes]:
    """Ways a file is damaged (a binary file's "utf16" is its bytes byte-swapped)."""
    try:
        utf16 = text.decode("utf-8").encode("utf-16")
    except UnicodeDecodeError:
        utf16 = bytes(b for pair in zip(text[1::2], text[0::2]) for b in pair)
    return {
        "empty": b"", "truncated": text[: len(text) // 2], "non-utf8": text[:5] + b"\xff\xfe" + text[5:],
        "bom": b"\xef\xbb\xbf" + text, "crlf": text.replace(b"\r\n", b"\n").replace(b"\n", b"\r\n"),
        "utf16": utf16, "nul": text[:5] + b"\0" + text[5:], "cr-only": text.replace(b"\n", b"\r"),
    }


FINE_DAMAGES = {"bom", "crlf", "cr-only"}  # a reader may take these as the text they are


def _damaged() -> None:
    def file_case(name: str, fname: str, make: Callable[[Path, Path], bytes], argv_of: Callable[[Path, Path], list[str]],
                  fine: set[str] = FINE_DAMAGES, outputs: list[str] | None = None, timeout: float = 90.0) -> None:
        for how in [h for h in damages(b"x\n") if h != "cr-only"] + ["directory", "link-loop", "devzero", "pipe"]:
            def setup(d: Path, a: Path, how: str = how) -> Spec:
                good = make(d, a)
                path = d / fname
                path.parent.mkdir(parents=True, exist_ok=True)
                if path.exists() or path.is_symlink():
                    path.unlink()
                if how == "directory":
                    path.mkdir()
                elif how == "dangling-link":
                    path.symlink_to("nowhere.json")
                elif how == "link-loop":
                    path.symlink_to(path.name)
                elif how == "devzero":
                    path.symlink_to("/dev/zero")
                elif how == "pipe":
                    read, written = os.pipe()  # a process substitution, <(cat FILE): a pipe with the whole text in it
                    os.write(written, good[:60000])
                    os.close(written)
                    path.symlink_to(f"/dev/fd/{read}")
                else:
                    path.write_bytes(damages(good)[how])
                keep = [] if how in ("directory", "pipe", "devzero", "dangling-link", "link-loop") else [fname]
                return Spec(argv_of(d, a), expect="either" if how in fine | {"pipe"} else "refuse", keep=keep,
                            outputs=outputs if outputs is not None else ["o", "o.csv", "o.json", "o.html", "o.md"])
            case(f"file-{name}-{how}", "damaged file", setup, timeout)

    paper = lambda d, a: PAPER.read_bytes()
    file_case("harbor", "h.json", paper, lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--harbor", "h.json", "--out", "o.csv"])
    file_case("disturbance", "w.json", lambda d, a: b'{"current": {"speed": 0.01, "direction_deg": 90}}\n',
              lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--disturbance", "w.json", "--out", "o.csv"])
    file_case("actions", "act.csv", lambda d, a: b"tau_u,tau_r\n0.1,0\n0.1,0\n0.1,0\n",
              lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--actions", "act.csv", "--out", "o.csv"])
    file_case("poses", "p.csv", lambda d, a: b"X,Y,psi_deg\n8,4,180\n7,3,170\n",
              lambda d, a: ["eval", str(copy(a, "tiny", d, "run")), "--quiet", "--starts", "p.csv"])
    file_case("robustness-poses", "p.csv", lambda d, a: b"X,Y,psi_deg\n8,4,180\n",
              lambda d, a: ["robustness", str(copy(a, "tiny", d, "run")), "--out", "o", "--starts", "p.csv", "--speeds", "0",
                            "--directions", "1", "--quiet"])
    file_case("trajectory-csv", "t.csv", lambda d, a: (traj(d, a), (d / "t.csv").read_bytes())[1],
              lambda d, a: ["plot", "t.csv", "--out", "o"])
    file_case("trajectory-sidecar", "t.json", lambda d, a: (traj(d, a), (d / "t.json").read_bytes())[1],
              lambda d, a: ["view", "t.csv", "--html", "o.html"])
    file_case("run-config", "run/config.json", lambda d, a: (copy(a, "tiny", d, "run"), (d / "run/config.json").read_bytes())[1],
              lambda d, a: ["eval", "run", "--quiet"])
    file_case("run-metrics", "run/metrics.csv", lambda d, a: (copy(a, "tiny", d, "run"), (d / "run/metrics.csv").read_bytes())[1],
              lambda d, a: ["plot", "run", "--out", "o"])
    file_case("run-checkpoint", "run/checkpoints/last.pt",
              lambda d, a: (copy(a, "tiny", d, "run"), (d / "run/checkpoints/last.pt").read_bytes())[1],
              lambda d, a: ["export", "run", "--out", "o.fmu"], fine=set(), outputs=["o.fmu"])
    file_case("sweep-file", "s.toml", lambda d, a: (a / "s.toml").read_bytes(),
              lambda d, a: ["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"], timeout=120)
    file_case("sweep-notes", "n.md", lambda d, a: "# notes \u00e9\n\nsome text\n".encode(),
              lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report", str(copy(a, "sweep_out", d, "so")), "--out", "o.md",
                            "--notes", "n.md"], outputs=["o.md", "figures"],
              fine=FINE_DAMAGES | {"empty", "truncated", "nul"})  # notes are free markdown
    file_case("sweep-final-test", "so/td3-case1-seed0/final_test.json",
              lambda d, a: (copy(a, "sweep_out", d, "so"), (d / "so/td3-case1-seed0/final_test.json").read_bytes())[1],
              lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report", "so", "--out", "o.md"], outputs=["o.md", "figures"],
              fine=set(damages(b"x")) | {"directory", "dangling-link", "link-loop", "devzero"})  # a run without one: unfinished
    file_case("sweep-record", "so/.sweep/sweep.toml",
              lambda d, a: (copy(a, "sweep_out", d, "so"), (d / "so/.sweep/sweep.toml").read_bytes())[1],
              lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--status", "so"], outputs=[],
              fine=set(damages(b"x")) | {"directory", "dangling-link", "link-loop", "devzero"})  # --status reads the given file
    file_case("system", "s/closed_loop_fmus.ssd",
              lambda d, a: (copy(a, "sys", d, "s"), (d / "s/closed_loop_fmus.ssd").read_bytes())[1],
              lambda d, a: ["export-system", "s/closed_loop_fmus.ssd", "--out", "o"], fine=FINE_DAMAGES | {"utf16"})  # XML's own BOM
    file_case("controller-fmu", "c.fmu", lambda d, a: (a / "controller.fmu").read_bytes(),
              lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--controller", "c.fmu", "--out", "o.csv"],
              fine={"bom", "non-utf8", "nul"})  # bytes before a zip's central directory: zip readers skip them
    file_case("current-field", "f.json", lambda d, a: (a / "field.json").read_bytes(),
              lambda d, a: ["fmu", "build", "--model", "environment", "--current-field", "f.json", "--out", "o"])

    # wrong types inside good syntax
    def typed(name: str, fname: str, content: str, argv: Callable[[Path, Path], list[str]], expect: str = "refuse") -> None:
        def setup(d: Path, a: Path) -> Spec:
            write(d, fname, content)
            return Spec(argv(d, a), expect=expect, keep=[fname], outputs=["o", "o.csv", "o.json"])
        case(f"typed-{name}", "damaged file", setup)

    sim_h = lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--harbor", "h.json", "--out", "o.csv"]
    sim_w = lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--disturbance", "w.json", "--out", "o.csv"]
    for i, content in enumerate(["[]", '"x"', "1", "null", '{"current": []}', '{"current": {"speed": "1", "direction_deg": 0}}',
                                 '{"current": {"speed": true, "direction_deg": 0}}', '{"current": {"speed": 1e308, "direction_deg": 0}}',
                                 '{"current": {"speed": -1, "direction_deg": 0}}', '{"current": {"speed": 0.1, "direction_deg": 1e308}}',
                                 '{"wind": {"speed": [1, 0], "direction_deg": 0}}', '{"current": {"speed": [0.2, 0.1], "direction_deg": 0}}',
                                 '{"current": {"speed": 0.1, "direction_deg": [0, 1e308]}}', '{"current": {"speed": 0.01, "direction_deg": 0},'
                                 ' "current": {"speed": 5, "direction_deg": 0}}', '{"gust": {"std": -1}}', '{}',
                                 '{"current": {"speed": 0.01, "direction_deg": 0, "extra": 1}}']):
        typed(f"disturbance-{i:02d}", "w.json", content, sim_w, expect="either" if content == "{}" else "refuse")
    for i, content in enumerate(["tau_u,tau_r\nnan,0\n", "tau_u,tau_r\ninf,0\n", "tau_u,tau_r\n2,0\n", "tau_u,tau_r\n1e400,0\n",
                                 "tau_u,tau_r\n0.1\n", "tau_u,tau_r\n0.1,0,3\n", "tau_r,tau_u\n0.1,0\n", "tau_u\n0.1\n",
                                 "tau_u,tau_r\n", "tau_u,tau_r\n\n\n", "tau_u,tau_r\n\"0.1\",0\n", "tau_u,tau_r\n0x1,0\n",
                                 "tau_u,tau_r\n1_0,0\n", "tau_u,tau_r\n\u0661,0\n", "tau_u,tau_u\n0.1,0\n", " tau_u,tau_r\n0.1,0\n"]):
        def act(d: Path, a: Path) -> list[str]:
            return ["simulate", "--case", "1", "--steps", "3", "--actions", "act.csv", "--out", "o.csv"]
        typed(f"actions-{i:02d}", "act.csv", content, act, expect="either" if i in (10, 15) else "refuse")
    for i, content in enumerate(["X,Y,psi_deg\nnan,5,180\n", "X,Y,psi_deg\n8,4\n", "X,Y,psi_deg\n1e308,5,180\n",
                                 "X,Y,psi_deg\n", "X,Y\n8,4\n", "X,Y,psi_deg\n10,5,1e308\n", "X,Y,psi_deg\n-50,-50,0\n",
                                 "X,Y,psi_deg\n\u0661\u0660,5,180\n", "X,Y,psi_deg\n1_0,5,180\n", "psi_deg,Y,X\n180,4,8\n",
                                 "X,Y,psi_deg,extra\n8,4,180,1\n", "X,Y,psi_deg\n" + "8,4,180\n" * 3,
                                 "X,Y,psi_deg\n0.5,3.5,180\n"]):
        def poses(d: Path, a: Path) -> list[str]:
            return ["eval", str(copy(a, "tiny", d, "run")), "--quiet", "--starts", "p.csv"]
        typed(f"poses-{i:02d}", "p.csv", content, poses,
              expect="either" if i in (9, 10, 11, 12) else "refuse")
    for i, content in enumerate(['algos = ["td3"]', 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = "2"',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2.5',
                                 'algos = ["td3"]\ncases = [1, "a"]\nseeds = [0]\nepisodes = 2',
                                 'algos = "td3"\ncases = [1]\nseeds = [0]\nepisodes = 2',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n[variants]\nx = 1',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\nharbors = ["h.json"]',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\nharbors = ["paper", "paper"]',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0, 0]\nepisodes = 2\nbackend = "twin"',
                                 'algos = ["td3", "td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\nrun_dir = "x"\n'
                                 '[variants.a]\nlabel="a"\n[variants.b]\nlabel="b"',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
                                 '[variants.a]\nlabel="{learner}"\n[variants.b]\nlabel="{learner}"',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
                                 '[variants.a]\nlabel="{nope}"',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
                                 '[variants.a]\nlabel="{learner.__class__}"',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\nrun_dir = "{variant}"\n'
                                 '[variants."."]\nlabel="dot"',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\nrun_dir = "{variant}"\n'
                                 '[variants.".sweep"]\nlabel="state"',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\nrun_dir = "{variant}/x"\n'
                                 '[variants."a"]\nlabel="a"\n[variants."A"]\nlabel="A"',
                                 'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\nrun_dir = "x/{seed}"\n'
                                 '[variants.a]\nlabel="a"\nseeds=[0]\n[variants.b]\nlabel="b"\nseeds=[1]\nrun_dir="y"',
                                 ]):
        def sw(d: Path, a: Path) -> list[str]:
            copy(a, "paper.json", d, "h.json")
            return ["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1", "--set", "settings.warmup_steps=50",
                    "--set", "settings.batch_size=16"]
        typed(f"sweep-{i:02d}", "s.toml", content, sw, expect="either" if i in (6, 7, 9, 11, 16) else "refuse")

    # the notes and figure names of a report
    def bad_case_name(d: Path, a: Path) -> Spec:
        traj(d, a)
        data = json.loads((d / "t.json").read_text())
        data["case"] = "../../escape"
        write(d, "t.json", json.dumps(data))
        return Spec(["plot", "t.csv", "--out", "o"], keep=["t.json"])
    case("typed-sidecar-case-is-a-path", "damaged file", bad_case_name)

    for key, value in [("case", True), ("case", 1.5), ("case", 10**30), ("case", None), ("case", [1]), ("dt", 0), ("dt", -1),
                       ("dt", "1"), ("harbor", "paper"), ("harbor", None), ("harbor", 5), ("format_version", 99),
                       ("format_version", "2"), ("outcome", None), ("outcome", []), ("controller", {"a": "\udc80"})]:
        def side(d: Path, a: Path, key: str = key, value: Any = value) -> Spec:
            traj(d, a)
            data = json.loads((d / "t.json").read_text())
            data[key] = value
            write(d, "t.json", json.dumps(data))
            return Spec(["view", "t.csv", "--html", "o.html"], expect="either", keep=["t.json", "t.csv"], outputs=["o.html"])
        case(f"typed-sidecar-{key}-{str(value)[:10].encode('unicode_escape').decode()}", "damaged file", side)

    for key, value in [("episodes", 0), ("episodes", True), ("algo", "nope"), ("case", 0), ("backend", "gpu"), ("harbor", "/nope.json"),
                       ("harbor", "../../h.json"), ("seed", -1), ("seed", 2**63), ("disturbance", "{bad"), ("horizon", 0), ("lr", 0),
                       ("observe_drift", "yes"), ("unknown_key", 1)]:
        def cfg(d: Path, a: Path, key: str = key, value: Any = value) -> Spec:
            copy(a, "tiny", d, "run")
            data = json.loads((d / "run/config.json").read_text())
            data[key] = value
            write(d, "run/config.json", json.dumps(data))
            return Spec(["eval", "run", "--quiet", "--traj-out", "o"], keep=["run/config.json"], outputs=["o"],
                        expect="either" if key == "horizon" else "refuse")  # td3 has no horizon
        case(f"typed-config-{key}-{str(value)[:10]}", "damaged file", cfg)

        def cfg_view(d: Path, a: Path, key: str = key, value: Any = value) -> Spec:
            copy(a, "tiny", d, "run")
            traj(d, a, "run/eval/case1_episode000")
            data = json.loads((d / "run/config.json").read_text())
            data[key] = value
            write(d, "run/config.json", json.dumps(data))
            return Spec(["view", "run", "--html", "o.html"], expect="either", keep=["run/config.json"], outputs=["o.html"])
        if key in ("harbor", "disturbance", "unknown_key"):
            case(f"typed-config-view-{key}-{str(value)[:10]}", "damaged file", cfg_view)


# -- 4. degenerate geometry --------------------------------------------------------------------------

def _geometry() -> None:
    base = harbor()
    water = base["water"]
    obstacle0 = base["obstacles"][0]["polygon"]
    variants: dict[str, tuple[dict, str]] = {
        "zero-area-obstacle": (harbor(**{"obstacles.0.polygon": [[3, 3], [3, 3], [3, 3]]}), "refuse"),
        "collinear-obstacle": (harbor(**{"obstacles.0.polygon": [[3, 3], [4, 3], [5, 3]]}), "refuse"),
        "two-point-obstacle": (harbor(**{"obstacles.0.polygon": [[3, 3], [4, 3]]}), "refuse"),
        "bowtie-obstacle": (harbor(**{"obstacles.0.polygon": [[3, 3], [4, 4], [4, 3], [3, 4]]}), "refuse"),
        "bowtie-water": (harbor(water=[[0, 0], [12, 7], [12, 0], [0, 7]]), "refuse"),
        "repeated-vertex": (harbor(**{"obstacles.0.polygon": [obstacle0[0]] + obstacle0}), "either"),
        "zero-area-water": (harbor(water=[[0, 0], [12, 0], [24, 0]]), "refuse"),
        "clockwise-water": (harbor(water=list(reversed(water))), "either"),
        "huge-coordinates": (harbor(water=[[0, 0], [99999, 0], [99999, 99999], [0, 99999]]), "either"),
        "beyond-limit": (harbor(water=[[0, 0], [100001, 0], [100001, 7], [0, 7]]), "refuse"),
        "negative-zero": (harbor(**{"starts.1.X": -0.0}), "either"),
        "start-in-obstacle": (harbor(**{"starts.1": {"X": obstacle0[0][0] + 0.01, "Y": obstacle0[0][1] + 0.01, "psi_deg": 0}}), "either"),
        "start-outside-water": (harbor(**{"starts.1": {"X": -5, "Y": -5, "psi_deg": 0}}), "refuse"),
        "start-on-wall": (harbor(**{"starts.1": {"X": 0, "Y": 3, "psi_deg": 0}}), "either"),
        "obstacle-outside-water": (harbor(**{"obstacles.0.polygon": [[50, 50], [51, 50], [51, 51]]}), "either"),
        "obstacle-covers-target": (harbor(**{"obstacles.0.polygon": [[-1, -1], [30, -1], [30, 30], [-1, 30]]}), "either"),
        "duplicate-obstacle-names": (harbor(obstacles=base["obstacles"] + base["obstacles"]), "either"),
        "obstacle-name-path": (harbor(**{"obstacles.0.name": "../../x"}), "either"),
        "obstacle-name-control": (harbor(**{"obstacles.0.name": "a\u0007b"}), "either"),
        "huge-psi": (harbor(**{"starts.1.psi_deg": 1e300}), "refuse"),
        "zone-zero-size": (harbor(**{"berth.zone.length": 0, "berth.zone.width": 0}), "refuse"),
        "zone-touching-wall": (harbor(**{"berth.zone.center": [0.5, 2.5]}), "either"),
        "zone-huge-angle": (harbor(**{"berth.zone.angle_deg": 1e308}), "refuse"),
        "redundancy-zero": (harbor(redundancy_distance=0), "either"),
        "redundancy-negative": (harbor(redundancy_distance=-1), "refuse"),
        "redundancy-huge": (harbor(redundancy_distance=1e4), "either"),
        "limits-zero": (harbor(**{"limits.yaw_rate_deg_s": 0}), "refuse"),
        "limits-nan-string": (harbor(**{"limits.yaw_rate_deg_s": "NaN"}), "refuse"),
        "no-starts": (harbor(starts={}), "refuse"),
        "start-key-unicode": (harbor(starts={"\u0661": base["starts"]["1"]}), "refuse"),
        "obstacles-not-list": (harbor(obstacles={}), "refuse"),
        "tiny-harbour": (json.loads(json.dumps(base).replace("]", "]")), "either"),
    }
    tiny = variants["tiny-harbour"][0]

    def scale(node: Any, k: float) -> Any:  # every coordinate, length and distance times k
        if isinstance(node, list):
            return [scale(x, k) for x in node]
        if isinstance(node, dict):
            return {key: (scale(v, k) if key not in ("psi_deg", "angle_deg", "heading_deg", "version", "yaw_rate_deg_s",
                                                      "surge_speed", "sway_speed") else v) for key, v in node.items()}
        return node * k if isinstance(node, (int, float)) and not isinstance(node, bool) else node
    variants["tiny-harbour"] = (scale(tiny, 1e-3), "either")
    variants["approach-touching-wall"] = (harbor(**{"approach.polygon": [[0, 0], [12, 0], [12, 7], [0, 7]]}), "either")
    variants["approach-outside-water"] = (harbor(**{"approach.polygon": [[20, 20], [30, 20], [30, 30], [20, 30]]}), "refuse")
    variants["approach-in-obstacle"] = (harbor(**{"approach.polygon": obstacle0}), "refuse")
    variants["approach-heading-empty"] = (harbor(**{"approach.heading_deg": [10.0, 10.0]}), "either")
    variants["approach-heading-reversed"] = (harbor(**{"approach.heading_deg": [360.0, 0.0]}), "refuse")
    variants["approach-speed-huge"] = (harbor(**{"approach.surge_speed": [0.0, 1e308]}), "refuse")
    for name, (data, expect) in variants.items():
        text = json.dumps(data)

        def sim(d: Path, a: Path, text: str = text, expect: str = expect) -> Spec:
            write(d, "h.json", text)
            return Spec(["simulate", "--case", "1", "--steps", "5", "--harbor", "h.json", "--out", "o.csv"], expect=expect,
                        keep=["h.json"], outputs=["o.csv", "o.json"])
        case(f"geometry-simulate-{name}", "geometry", sim, timeout=60)

        def train(d: Path, a: Path, text: str = text, expect: str = expect) -> Spec:
            write(d, "h.json", text)
            return Spec(["train", "--algo", "td3", "--case", "1", "--harbor", "h.json", "--starts", "approach", "--out", "o",
                         *TINY], expect="either" if expect == "either" else "refuse", keep=["h.json"], outputs=["o"])
        if name.startswith("approach") or name in ("tiny-harbour", "huge-coordinates", "clockwise-water", "zone-touching-wall",
                                                   "obstacle-covers-target", "start-in-obstacle"):
            case(f"geometry-train-approach-{name}", "geometry", train, timeout=90)

        def plot(d: Path, a: Path, text: str = text) -> Spec:
            from rlfd.cli import main

            write(d, "h.json", text)
            made = main(["simulate", "--case", "1", "--steps", "5", "--harbor", "h.json", "--out", "o.csv"]) == 0
            return Spec(["plot", "o.csv", "--out", "pl"], expect="either" if made else "refuse", keep=["h.json", "o.csv"],
                        outputs=["pl"])
        case(f"geometry-plot-{name}", "geometry", plot, timeout=90)

        def view(d: Path, a: Path, text: str = text) -> Spec:
            spec = plot(d, a)
            return Spec(["view", "o.csv", "--html", "v.html"], expect=spec.expect, keep=spec.keep, outputs=["v.html"])
        if name.startswith(("tiny", "huge", "obstacle-name", "zone-touching")):
            case(f"geometry-view-{name}", "geometry", view, timeout=90)

    for name, argv in {
        "start-on-wall": ["--start", "0,3,0"], "start-far-outside": ["--start", "1e5,1e5,0"], "start-huge-psi": ["--start", "10,5,1e300"],
        "start-in-obstacle": ["--start", f"{obstacle0[0][0] + 0.01},{obstacle0[0][1] + 0.01},0"],
    }.items():
        def start(d: Path, a: Path, argv: list[str] = argv) -> Spec:
            return Spec(["simulate", *argv, "--steps", "3", "--out", "o.csv"], expect="either", outputs=["o.csv", "o.json"])
        case(f"geometry-simulate-{name}-flag", "geometry", start)

        def nmpc(d: Path, a: Path, argv: list[str] = argv) -> Spec:
            return Spec(["nmpc", *argv, "--horizon", "2", "--out", "o.csv"], expect="either", outputs=["o.csv", "o.json"])
        case(f"geometry-nmpc-{name}", "geometry", nmpc, timeout=120)

    for name, content in {"wall": "X,Y,psi_deg\n0,3,0\n", "outside": "X,Y,psi_deg\n-50,-50,0\n",
                          "obstacle": f"X,Y,psi_deg\n{obstacle0[0][0] + 0.01},{obstacle0[0][1] + 0.01},0\n",
                          "same-twice": "X,Y,psi_deg\n8,4,180\n8,4,180\n", "target": "X,Y,psi_deg\n"
                          f"{base['berth']['target']['X']},{base['berth']['target']['Y']},{base['berth']['target']['psi_deg']}\n"}.items():
        def pose(d: Path, a: Path, content: str = content) -> Spec:
            write(d, "p.csv", content)
            return Spec(["eval", str(copy(a, "tiny", d, "run")), "--quiet", "--starts", "p.csv", "--map", "m.png"],
                        expect="either", keep=["p.csv"], outputs=["m.png"])
        case(f"geometry-eval-pose-{name}", "geometry", pose)

        def rpose(d: Path, a: Path, content: str = content) -> Spec:
            write(d, "p.csv", content)
            return Spec(["robustness", str(copy(a, "tiny", d, "run")), "--out", "o", "--quiet", "--starts", "p.csv", "--speeds",
                         "0", "--directions", "1"], expect="either", keep=["p.csv"], outputs=["o"])
        case(f"geometry-robustness-pose-{name}", "geometry", rpose)


# -- 5. full disk and Ctrl-C in the middle of writing -------------------------------------------------

def _faults() -> None:
    commands: dict[str, tuple[Callable[[Path, Path], None], list[str], list[str], list[str]]] = {
        # name: (prepare, first argv (the outputs to keep), faulted argv, outputs)
        "simulate": (lambda d, a: None, ["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"],
                     ["simulate", "--case", "2", "--steps", "4", "--out", "o.csv"], []),
        "eval-traj": (lambda d, a: copy(a, "tiny", d, "run"), ["eval", "run", "--quiet", "--case", "1", "--traj-out", "o"],
                      ["eval", "run", "--quiet", "--case", "2", "--traj-out", "o"], []),
        "eval-map": (lambda d, a: (copy(a, "tiny", d, "run"), write(d, "p.csv", "X,Y,psi_deg\n8,4,180\n"),
                                   write(d, "q.csv", "X,Y,psi_deg\n7,3,180\n")),
                     ["eval", "run", "--quiet", "--starts", "p.csv", "--map", "m.png"],
                     ["eval", "run", "--quiet", "--starts", "q.csv", "--map", "m.png"], []),
        "plot": (lambda d, a: (traj(d, a), traj(d, a, "u")), ["plot", "t.csv", "--out", "o"], ["plot", "t.csv", "u.csv", "--out", "o"], []),
        "plot-run": (lambda d, a: copy(a, "tiny", d, "run"), ["plot", "run", "--out", "o", "--hull-every", "3"],
                     ["plot", "run", "--out", "o"], []),
        "view-html": (lambda d, a: traj(d, a), ["view", "t.csv", "--html", "o.html"], ["view", "t.csv", "--html", "o.html", "--speed", "2"], []),
        "view-video": (lambda d, a: traj(d, a), ["view", "t.csv", "--video", "o.gif", "--speed", "20"],
                       ["view", "t.csv", "--video", "o.gif", "--speed", "10"], []),
        "export-fmu": (lambda d, a: copy(a, "tiny", d, "run"), ["export", "run", "--out", "o.fmu"],
                       ["export", "run", "--out", "o.fmu", "--fmi-version", "3"], []),
        "export-onnx": (lambda d, a: copy(a, "tiny", d, "run"), ["export", "run", "--out", "o.onnx"],
                        ["export", "run", "--out", "o.onnx", "--feedthrough"], []),
        "export-system": (lambda d, a: copy(a, "sys", d, "s"), ["export-system", "s/closed_loop_fmus.ssd", "--out", "o"],
                          ["export-system", "s/closed_loop_fmus.ssd", "--out", "o", "--format", "ssp"], []),
        "fmu-build": (lambda d, a: None, ["fmu", "build", "--out", "o"], ["fmu", "build", "--out", "o", "--fmi-version", "3"], []),
        "fmu-build-env": (lambda d, a: None, ["fmu", "build", "--model", "environment", "--out", "o"],
                          ["fmu", "build", "--model", "environment", "--out", "o", "--fmi-version", "3"], []),
        "robustness": (lambda d, a: copy(a, "tiny", d, "run"),
                       ["robustness", "run", "--out", "o", "--cases", "1", "--speeds", "0", "--directions", "1", "--quiet"],
                       ["robustness", "run", "--out", "o", "--cases", "1,2", "--speeds", "0,5", "--directions", "2", "--quiet"], []),
        "sweep-report": (lambda d, a: (copy(a, "s.toml", d), copy(a, "sweep_out", d, "so"), write(d, "n.md", "notes\n")),
                         ["sweep", "s.toml", "--report", "so", "--out", "o.md"],
                         ["sweep", "s.toml", "--report", "so", "--out", "o.md", "--notes", "n.md"], []),
        "train-new": (lambda d, a: None, ["simulate", "--case", "1", "--steps", "3", "--out", "x.csv"],
                      ["train", "--algo", "td3", "--case", "1", "--out", "r", *TINY], []),
        "nmpc": (lambda d, a: None, ["nmpc", "--start", "2.0,1.5,180", "--horizon", "2", "--out", "o.csv"],
                 ["nmpc", "--start", "2.2,1.5,180", "--horizon", "2", "--out", "o.csv"], []),
    }
    for name, (prepare, first, argv, _) in commands.items():
        # (a rename that fails after another of its group succeeded cannot be undone: not injected)
        for function, nth, kind in [("fsync", 1, "ENOSPC"), ("fsync", 2, "ENOSPC"), ("fsync", 3, "ENOSPC"), ("mkdir", 1, "ENOSPC"),
                                    ("write", 1, "ENOSPC"), ("replace", 1, "interrupt")]:
            def setup(d: Path, a: Path, prepare=prepare, first=first, argv=argv, fault=(function, nth, kind)) -> Spec:
                from rlfd.cli import main

                prepare(d, a)
                with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                    assert main(list(first)) == 0, first
                return Spec(argv, fault=fault, expect="refuse-or-untouched")
            case(f"fault-{name}-{function}{nth}-{kind}", "full disk / interrupt", setup, timeout=120)


# -- 6. the FMU runtime, the gymnasium env, the Python API ---------------------------------------------

def _python() -> None:
    def runtime(name: str, body: Callable[[Any, Any], Any], version: int = 2, expect: str = "either") -> None:
        def setup(d: Path, a: Path) -> Spec:
            from fmu.errors import FMUError, UserError

            def call() -> None:
                if version == 2:
                    from fmu.fmi.runtime import FMUInstance as Instance
                else:
                    from fmu.fmi.runtime3 import FMU3Instance as Instance
                from fmu.fmi.instance import FMU
                fmu = FMU(a / ("vessel.fmu" if version == 2 else "vessel3.fmu"))
                body(fmu, Instance)
            return Spec(call=call, expect=expect, errors=(UserError, FMUError, ValueError, TypeError, OverflowError, IndexError))
        case(f"runtime{version}-{name}", "FMU runtime", setup, timeout=60)

    import numpy as np

    def ready(fmu: Any, Instance: Any) -> Any:
        i = Instance(fmu)
        i.setup()
        return i

    bodies: dict[str, Callable[[Any, Any], Any]] = {
        "set-state-after-free-state": lambda f, I: (lambda i: (lambda s: (i.free_state(s), i.set_state(s)))(i.get_state()))(ready(f, I)),
        "free-state-twice": lambda f, I: (lambda i: (lambda s: (i.free_state(s), i.free_state(s)))(i.get_state()))(ready(f, I)),
        "serialize-after-free-state": lambda f, I: (lambda i: (lambda s: (i.free_state(s), i.serialize(s)))(i.get_state()))(ready(f, I)),
        "state-of-freed-instance": lambda f, I: (lambda i, j: (lambda s: (i.free(), j.set_state(s), j.do_step(0.0, 1.0)))(i.get_state()))(
            ready(f, I), ready(f, I)),
        "state-of-other-instance": lambda f, I: (lambda i, j: (lambda s: (j.set_state(s), j.do_step(0.0, 1.0)))(i.get_state()))(
            ready(f, I), ready(f, I)),
        "deserialize-garbage": lambda f, I: ready(f, I).deserialize(b"\x01" * 64),
        "deserialize-empty": lambda f, I: ready(f, I).deserialize(b""),
        "deserialize-huge-random": lambda f, I: ready(f, I).deserialize(os.urandom(1 << 20)),
        "deserialize-truncated": lambda f, I: (lambda i: i.deserialize(i.serialize(i.get_state())[:-3]))(ready(f, I)),
        "deserialize-flipped": lambda f, I: (lambda i: (lambda b: i.set_state(i.deserialize(b[:8] + bytes([b[8] ^ 0xFF]) + b[9:])))(
            i.serialize(i.get_state())))(ready(f, I)),
        "step-nan": lambda f, I: ready(f, I).do_step(0.0, float("nan")),
        "step-negative": lambda f, I: ready(f, I).do_step(0.0, -1.0),
        "step-zero": lambda f, I: ready(f, I).do_step(0.0, 0.0),
        "step-inf": lambda f, I: ready(f, I).do_step(0.0, float("inf")),
        "step-huge": lambda f, I: ready(f, I).do_step(0.0, 1e308),
        "step-time-nan": lambda f, I: ready(f, I).do_step(float("nan"), 1.0),
        "step-before-setup": lambda f, I: I(f).do_step(0.0, 1.0),
        "outputs-before-setup": lambda f, I: I(f).get_outputs(),
        "setup-twice": lambda f, I: ready(f, I).setup(),
        "step-after-terminate": lambda f, I: (lambda i: (i.terminate(), i.do_step(0.0, 1.0)))(ready(f, I)),
        "reset-after-free": lambda f, I: (lambda i: (i.free(), i.reset()))(ready(f, I)),
        "state-after-free": lambda f, I: (lambda i: (i.free(), i.get_state()))(ready(f, I)),
        "inputs-nan": lambda f, I: (lambda i: (i.set_inputs(np.array([np.nan, np.nan])), i.do_step(0.0, 1.0)))(ready(f, I)),
        "inputs-inf": lambda f, I: (lambda i: (i.set_inputs(np.array([np.inf, -np.inf])), i.do_step(0.0, 1.0)))(ready(f, I)),
        "inputs-strings": lambda f, I: ready(f, I).set_inputs(np.array(["a", "b"])),
        "inputs-object": lambda f, I: ready(f, I).set_inputs(np.array([object(), object()])),
        "inputs-too-long": lambda f, I: ready(f, I).set_inputs(np.zeros(5)),
        "inputs-2d": lambda f, I: ready(f, I).set_inputs(np.zeros((2, 2))),
        "inputs-list": lambda f, I: ready(f, I).set_inputs([0.1, 0.0]),
        "inputs-int-array": lambda f, I: ready(f, I).set_inputs(np.array([1, 0])),
        "set-value-unknown": lambda f, I: ready(f, I).set_value("nope", 1.0),
        "set-value-string": lambda f, I: ready(f, I).set_value("m11", "abc"),
        "set-value-huge-int": lambda f, I: I(f).setup(parameters={"m11": 1e400}),
        "parameter-nan": lambda f, I: (lambda i: i.do_step(0.0, 1.0))((lambda i: (i.setup(parameters={"m11": float("nan")}), i)[1])(I(f))),
        "parameter-zero-mass": lambda f, I: (lambda i: [i.do_step(float(t), 1.0) for t in range(3)])(
            (lambda i: (i.setup(parameters={"m11": 0.0, "m22": 0.0, "m33": 0.0}), i)[1])(I(f))),
        "many-instances": lambda f, I: [i.free() for i in [ready(f, I) for _ in range(200)]],
        "close-then-step": lambda f, I: (lambda i: (f.close(), i.do_step(0.0, 1.0), i.free()))(ready(f, I)),
        "close-then-new": lambda f, I: (f.close(), I(f)),
        "instance-name-unicode": lambda f, I: I(f, instance_name="\u00e9\udc80"),
        "instance-name-nul": lambda f, I: I(f, instance_name="a\0b"),
        "unknown-input-names": lambda f, I: I(f, inputs=["nope"]),
        "outputs-as-inputs": lambda f, I: (lambda i: i.set_inputs(np.zeros(6)))(I(f, inputs=["u", "v", "r", "X", "Y", "psi"])),
        "duplicate-inputs": lambda f, I: (lambda i: (i.setup(), i.set_inputs(np.array([0.1, 0.2])), i.do_step(0.0, 1.0)))(
            I(f, inputs=["tau_u", "tau_u"])),
        "gc-with-state": lambda f, I: (lambda s: (__import__("gc").collect(), s.handle))(ready(f, I).get_state()),
    }
    for name, body in bodies.items():
        runtime(name, body, 2)
        runtime(name, body, 3)

    def gym_case(name: str, kwargs: dict[str, Any], after: Callable[[Any], Any] | None = None, expect: str = "refuse") -> None:
        def setup(d: Path, a: Path) -> Spec:
            from fmu.errors import UserError

            def call() -> None:
                import gymnasium

                import rlfd  # noqa: F401 (registers the env)
                env = gymnasium.make("USVBerthing-v0", **kwargs)
                if after is not None:
                    after(env)
                env.close()
            import gymnasium.error

            errors = (UserError,) if expect == "refuse" else (UserError, ValueError, TypeError, AssertionError,
                                                              gymnasium.error.Error)  # gymnasium's own refusals
            return Spec(call=call, expect=expect, errors=errors)
        case(f"gym-{name}", "gymnasium env", setup, timeout=60)

    for key, values in {"case": [True, "1", 1.5, 0, 99, None, float("nan")], "max_steps": [True, 0, 1.5, "10", -1, 10**30],
                        "backend": ["FMU", "", None, 1], "limit_handling": [None, "GOVERNOR", 1], "governor_margin": [True, float("nan"), -1, "0.1"],
                        "harbor": ["/nonexistent.json", "", 5, "paper\0"], "disturbance": ["{bad", '{"current": {"speed": NaN}}', 5, [1, 2]],
                        "starts": ["nope", None, 1], "render_mode": ["nope"]}.items():
        for value in values:
            gym_case(f"kwarg-{key}-{str(value)[:10]!s}".replace("\0", "NUL"), {key: value, "backend": "twin"} if key != "backend" else {key: value})
    gym_case("reset-seed-negative", {"backend": "twin"}, lambda e: e.reset(seed=-1), expect="either")
    gym_case("reset-seed-huge", {"backend": "twin"}, lambda e: e.reset(seed=2**70), expect="either")
    gym_case("step-nan-action", {"backend": "twin"}, lambda e: (e.reset(seed=0), _check_step(e, np.array([np.nan, np.nan], dtype=np.float32))),
             expect="either")
    gym_case("step-wrong-shape", {"backend": "twin"}, lambda e: (e.reset(seed=0), e.step(np.zeros(5, dtype=np.float32))), expect="either")
    gym_case("step-before-reset", {"backend": "twin"}, lambda e: e.step(np.zeros(2, dtype=np.float32)), expect="either")
    gym_case("step-huge-action", {"backend": "twin"}, lambda e: (e.reset(seed=0), _check_step(e, np.array([1e30, -1e30], dtype=np.float32))),
             expect="either")

    def model_case(name: str, prepare: Callable[[Path, Path], Any], body: Callable[[Path], Any], expect: str = "refuse",
                   keep: list[str] | None = None, outputs: list[str] | None = None) -> None:
        """``prepare(folder, assets)`` before the snapshot, then ``body(folder)``: a UserError or ValueError is its refusal."""
        def setup(d: Path, a: Path) -> Spec:
            from fmu.errors import UserError

            copy(a, "tiny", d, "run")
            prepare(d, a)
            return Spec(call=lambda: body(d), expect=expect, errors=(UserError, ValueError), keep=keep or [],
                        outputs=outputs or [])
        case(f"model-{name}", "rlfd.api.Model", setup, timeout=90)

    def model() -> Any:
        from rlfd.api import Model
        return Model

    def zip_of(d: Path, members: dict[str, bytes], name: str = "m.zip") -> Path:
        import zipfile
        with zipfile.ZipFile(d / name, "w") as z:
            for member, data in members.items():
                z.writestr(member, data)
        return d / name

    def config_of(a: Path) -> bytes:
        return (a / "tiny/config.json").read_bytes()

    nothing = lambda d, a: None
    save = lambda target: lambda d: model().load(d / "run").save(target)
    load = lambda target: lambda d: model().load(target)
    model_case("save-zip-over-its-folder", lambda d, a: write(d, "m.zip/x", "keep"), save("m.zip"), keep=["m.zip/x"])
    model_case("save-over-a-plain-file", lambda d, a: write(d, "m", "my file"), save("m"), keep=["m"])
    model_case("save-dir-with-user-files", lambda d, a: write(d, "m/notes.txt", "mine"), save("m"), expect="either",
               keep=["m/notes.txt"], outputs=["m"])
    model_case("save-into-checkpoints-file", lambda d, a: write(d, "m/checkpoints", "a file"), save("m"), keep=["m/checkpoints"])
    model_case("save-over-its-own-run", nothing, save("run"), expect="either", outputs=["run"], keep=["run/metrics.csv"])
    model_case("save-surrogate-name", nothing, save("m\udce9.zip"), expect="ok", outputs=["m\udce9.zip"])
    model_case("save-nul-name", nothing, save("m\0.zip"))
    model_case("save-trailing-slash-zip", nothing, save("m.zip/"), expect="either", outputs=["m.zip"])
    model_case("save-zip-in-missing-folder", nothing, save("no/m.zip"), expect="either", outputs=["no"])
    model_case("save-zip-over-the-harbour", lambda d, a: copy(a, "paper.json", d, "h.zip"), save("h.zip"), expect="either",
               outputs=["h.zip"])
    model_case("load-nul-name", nothing, load("m\0"))
    model_case("load-empty", nothing, load(""))
    model_case("load-missing", nothing, load("nope"))
    model_case("load-a-file", lambda d, a: write(d, "f", "x"), load("f"))
    model_case("load-zip-symlink-member", lambda d, a: _zip_with_symlink(d, config_of(a)), load("m.zip"))
    model_case("load-zip-dir-member", lambda d, a: zip_of(d, {"config.json": config_of(a), "checkpoints/": b""}), load("m.zip"))
    model_case("load-zip-config-only", lambda d, a: zip_of(d, {"config.json": config_of(a)}), load("m.zip"))
    model_case("load-zip-config-bom", lambda d, a: zip_of(d, {"config.json": b"\xef\xbb\xbf" + config_of(a),
                                                             "checkpoints/last.pt": (a / "tiny/checkpoints/last.pt").read_bytes()}),
               load("m.zip"), expect="either")
    model_case("load-zip-checkpoint-garbage", lambda d, a: zip_of(d, {"config.json": config_of(a), "checkpoints/last.pt": b"garbage"}),
               load("m.zip"))
    model_case("load-zip-config-garbage", lambda d, a: zip_of(d, {"config.json": b"\xff\xfe"}), load("m.zip"))
    model_case("load-zip-empty-file", lambda d, a: write(d, "m.zip", b""), load("m.zip"))
    model_case("load-zip-is-directory", lambda d, a: (d / "m.zip").mkdir(), load("m.zip"))
    model_case("load-zip-uppercase-suffix", lambda d, a: (model().load(d / "run").save(d / "k.zip"), os.rename(d / "k.zip", d / "K.ZIP")),
               load("K.ZIP"), expect="either")
    model_case("load-checkpoint-devzero", lambda d, a: ((d / "run/checkpoints/last.pt").unlink(),
                                                        (d / "run/checkpoints/last.pt").symlink_to("/dev/zero")), load("run"))
    model_case("load-checkpoint-directory", lambda d, a: ((d / "run/checkpoints/last.pt").unlink(),
                                                          (d / "run/checkpoints/last.pt").mkdir()), load("run"))
    model_case("load-config-pipe", lambda d, a: _pipe_over(d / "run/config.json"), load("run"), expect="either")


def _check_step(env: Any, action: Any) -> None:
    """A step with a non-finite or huge action must not report a finite, ordinary-looking state silently."""
    import numpy as np

    obs, reward, terminated, truncated, info = env.step(action)
    if not np.all(np.isfinite(obs)) and not terminated:
        raise RuntimeError(f"non-finite observation {obs} and the episode goes on")
    if not np.isfinite(reward):
        raise RuntimeError(f"non-finite reward {reward}")


def _zip_with_symlink(d: Path, config: bytes) -> None:
    import stat
    import zipfile

    with zipfile.ZipFile(d / "m.zip", "w") as z:
        z.writestr("config.json", config)
        info = zipfile.ZipInfo("checkpoints/last.pt")
        info.external_attr = (stat.S_IFLNK | 0o777) << 16
        z.writestr(info, "/etc/passwd")


def _pipe_over(path: Path) -> None:
    data = path.read_bytes()
    path.unlink()
    read, written = os.pipe()
    os.write(written, data)
    os.close(written)
    path.symlink_to(f"/dev/fd/{read}")


# -- 7. two commands into one --out at once; the server ------------------------------------------------

def _concurrent() -> None:
    pairs = {
        "plot": lambda d, a: (traj(d, a), ["plot", "t.csv", "--out", "o"]),
        "export-system": lambda d, a: (copy(a, "sys", d, "s"), ["export-system", "s/closed_loop_fmus.ssd", "--out", "o"]),
        "robustness": lambda d, a: (copy(a, "tiny", d, "run"), ["robustness", "run", "--out", "o", "--cases", "1", "--speeds", "0",
                                                                 "--directions", "1", "--quiet"]),
        "fmu-build": lambda d, a: (None, ["fmu", "build", "--no-cache", "--out", "o"]),
        "sweep": lambda d, a: (copy(a, "s.toml", d), ["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"]),
        "eval-traj": lambda d, a: (copy(a, "tiny", d, "run"), ["eval", "run", "--quiet", "--traj-out", "o"]),
        "simulate": lambda d, a: (None, ["simulate", "--case", "1", "--steps", "20", "--out", "o.csv"]),
        "sweep-report": lambda d, a: (copy(a, "s.toml", d), copy(a, "sweep_out", d, "so"),
                                      ["sweep", "s.toml", "--report", "so", "--out", "o.md"]),
        "view-html": lambda d, a: (traj(d, a), ["view", "t.csv", "--html", "o.html"]),
        "train-same-out": lambda d, a: (None, ["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY]),
    }
    for name, prepare in pairs.items():
        def setup(d: Path, a: Path, prepare=prepare) -> Spec:
            argv = prepare(d, a)[-1]
            return Spec(custom=lambda folder: _two_at_once(folder, argv))
        case(f"concurrent-{name}", "concurrent", setup, timeout=240)

    for host, expect in {"127.0.0.1": "127.0.0.1", "::1": "::1", "localhost": "127.0.0.1", "127.0.0.2": "127.0.0.2",
                         "0:0:0:0:0:0:0:1": "::1"}.items():
        def serve(d: Path, a: Path, host: str = host, expect: str = expect) -> Spec:
            name = traj(d, a)
            return Spec(custom=lambda folder: _serve(folder, name, host, expect))
        case(f"serve-listens-only-on-{host}", "view --serve", serve, timeout=60)


def _berth_process(argv: list[str], folder: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rlfd.cli", *argv], cwd=folder, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=os.environ.copy(), start_new_session=True)


def _two_at_once(folder: Path, argv: list[str]) -> list[str]:
    """Two ``berth argv`` at once into one output: each ends 0, or 2 with one line; no temporary is left."""
    problems = []
    procs = [_berth_process(argv, folder) for _ in range(2)]
    for p in procs:
        try:
            out, err = p.communicate(timeout=200)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            problems.append("hang")
            continue
        text = err.decode("utf-8", "replace")
        if "Traceback" in text:
            problems.append("traceback: " + text.strip().splitlines()[-1])
        elif p.returncode == 2 and len(text.strip().splitlines()) != 1:
            problems.append("more than one stderr line: " + " | ".join(text.strip().splitlines()[:3]))
        elif p.returncode not in (0, 2):
            problems.append(f"wrong exit: {p.returncode}: " + " | ".join(text.strip().splitlines()[-2:]))
    left = [str(p.relative_to(folder)) for p in folder.rglob("*.tmp")]
    if left:
        problems.append(f"output folder changed: temporaries left {left[:3]}")
    return problems


def _serve(folder: Path, name: str, host: str, expect: str) -> list[str]:
    """``berth view --serve --host HOST`` listens on that one address only."""
    import socket

    port = 20000 + (os.getpid() * 7 + sum(map(ord, host))) % 20000  # two harnesses at once do not collide
    p = _berth_process(["view", name, "--serve", "--host", host, "--port", str(port)], folder)
    try:
        deadline = time.time() + 40
        addresses: set[str] = set()
        while time.time() < deadline and p.poll() is None:
            addresses = _listening(p.pid)
            if addresses:
                time.sleep(1.0)
                addresses = _listening(p.pid)
                break
            time.sleep(0.5)
        if p.poll() is not None:
            err = p.stderr.read().decode("utf-8", "replace")
            return [f"wrong exit: {p.returncode}: {err.strip()[:200]}"]
        want = {socket.inet_ntop(socket.AF_INET6 if ":" in expect else socket.AF_INET,
                                 socket.inet_pton(socket.AF_INET6 if ":" in expect else socket.AF_INET, expect))}
        if addresses != {f"{w}:{port}" for w in want}:
            return [f"file outside --out: listens on {sorted(addresses)}, asked {host}"]
        return []
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def _listening(pid: int) -> set[str]:
    """The TCP addresses (``ADDR:PORT``) the process ``pid`` and its children listen on."""
    import socket

    inodes = set()
    for proc in [pid] + _children(pid):
        with contextlib.suppress(OSError):
            for fd in os.listdir(f"/proc/{proc}/fd"):
                with contextlib.suppress(OSError):
                    target = os.readlink(f"/proc/{proc}/fd/{fd}")
                    if target.startswith("socket:["):
                        inodes.add(target[8:-1])
    found = set()
    for table, family in (("tcp", socket.AF_INET), ("tcp6", socket.AF_INET6)):
        with contextlib.suppress(OSError):
            for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
                parts = line.split()
                if parts[3] != "0A" or parts[9] not in inodes:
                    continue
                hex_addr, hex_port = parts[1].split(":")
                raw = bytes.fromhex(hex_addr)
                raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
                found.add(f"{socket.inet_ntop(family, raw)}:{int(hex_port, 16)}")
    return found


def _children(pid: int) -> list[int]:
    out = []
    with contextlib.suppress(OSError):
        for task in os.listdir(f"/proc/{pid}/task"):
            with contextlib.suppress(OSError):
                out += [int(c) for c in Path(f"/proc/{pid}/task/{task}/children").read_text().split()]
    return out + [g for c in out for g in _children(c)]


_aliases()
_degenerate()
_damaged()
_geometry()
_faults()
_python()
_concurrent()


# ---- the worker: runs cases in-process ----------------------------------------------------------------

class Hang(BaseException):
    """The case outlived its timeout (raised by SIGALRM)."""


def summarise(results: list[dict], out: str, started: float) -> list[dict]:
    """Print the verdicts' counts, write the failing cases to ``out`` (JSON) and return them."""
    counts: dict[str, int] = {}
    for r in results:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    failing = [r for r in results if r["verdict"] != "ok"]
    Path(out).write_text(json.dumps(failing, indent=1, ensure_ascii=False) + "\n", encoding="utf-8", errors="backslashreplace")
    print(f"\n{len(results)} cases in {time.time() - started:.0f} s: " + ", ".join(f"{v} {counts[v]}" for v in sorted(counts)))
    print(f"{len(failing)} failing, written to {out}")
    return failing


def snapshot(folder: Path) -> dict[str, str]:
    state = {}
    for path in sorted(folder.rglob("*")):
        rel = os.fsdecode(os.fsencode(path.relative_to(folder)))
        if path.is_symlink():
            state[rel] = "link:" + os.readlink(path)
        elif path.name == ".lock" and path.is_file():  # a folder's lock (fmu.files.DirectoryLock): its holder's pid
            state[rel] = "lock"
        elif path.is_dir():
            state[rel] = "dir"
        elif path.is_file():
            state[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            state[rel] = "special"
    return state


@contextlib.contextmanager
def injected(fault: tuple[str, int, str] | None) -> Iterator[None]:
    """os.FUNCTION raises (ENOSPC or KeyboardInterrupt) on its n-th call inside the block. ``write``
    is a file object's write through :func:`os.write` and the io layer: patched as os.write and as the
    write of files opened with ``open`` for writing."""
    if fault is None:
        yield
        return
    function, nth, kind = fault
    calls = [0]

    def fail() -> None:
        calls[0] += 1
        if calls[0] == nth:
            if kind == "interrupt":
                raise KeyboardInterrupt
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    if function == "write":
        import builtins
        real_open = builtins.open
        real_fdopen = os.fdopen

        class Failing:
            def __init__(self, handle: Any) -> None:
                object.__setattr__(self, "_h", handle)

            def write(self, data: Any) -> Any:
                fail()
                return self._h.write(data)

            def __getattr__(self, name: str) -> Any:
                return getattr(self._h, name)

            def __enter__(self) -> Any:
                self._h.__enter__()
                return self

            def __exit__(self, *exc: Any) -> Any:
                return self._h.__exit__(*exc)

            def __iter__(self) -> Any:
                return iter(self._h)

        def wrap(opener: Callable) -> Callable:
            def opened(file: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
                handle = opener(file, mode, *args, **kwargs)
                return Failing(handle) if any(c in mode for c in "wax+") else handle
            return opened
        builtins.open, os.fdopen = wrap(real_open), wrap(real_fdopen)
        try:
            yield
        finally:
            builtins.open, os.fdopen = real_open, real_fdopen
        return
    real = getattr(os, function)

    def patched(*args: Any, **kwargs: Any) -> Any:
        fail()
        return real(*args, **kwargs)
    setattr(os, function, patched)
    try:
        yield
    finally:
        setattr(os, function, real)


@contextlib.contextmanager
def captured(folder: Path) -> Iterator[dict[str, str]]:
    """stdout and stderr (the file descriptors, so C libraries are caught too) of the block."""
    result: dict[str, str] = {}
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    files = tempfile.TemporaryFile(), tempfile.TemporaryFile()
    os.dup2(files[0].fileno(), 1)
    os.dup2(files[1].fileno(), 2)
    try:
        yield result
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        with contextlib.suppress(Exception):
            sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)
        for key, handle in zip(("out", "err"), files):
            handle.seek(0)
            result[key] = handle.read().decode("utf-8", "replace")
            handle.close()


def judge(spec: Spec, status: Any, err: str, escaped: str | None, before: dict[str, str], after: dict[str, str],
          kept: dict[str, str | None], base_before: set[str], base_after: set[str]) -> tuple[str, str]:
    """(verdict, detail) of one case."""
    lines = [line for line in err.splitlines() if line.strip()]
    detail = " | ".join(lines[:4])[:600]
    if escaped == "hang":
        return "hang", detail
    if escaped is not None:
        return "traceback", escaped[:600]
    if "Traceback (most recent call last)" in err:
        return "traceback", " | ".join(lines[-3:])[:600]
    for rel, digest in kept.items():
        now = after.get(rel)
        if digest is not None and now != digest:
            return "input destroyed", f"{rel} changed; {detail}"
    temporaries = [p for p in after if p.endswith(".tmp") and p not in before]
    outside = sorted(base_after - base_before)
    if outside:
        return "file outside --out", f"made {outside[:3]} beside the case folder; {detail}"
    expect = spec.expect
    if expect == "refuse-or-untouched":  # a fault: a failed run keeps the folder; a run the fault missed may succeed
        if status == 0:
            return ("output folder changed", f"temporaries left: {temporaries[:3]}") if temporaries else ("ok", "")
        expect = "refuse"
    if expect == "run-failed":  # docs/scaling.md, "Progress": exit status 1 if any run failed, listing them
        if status != 1 or not any(line.startswith("berth sweep: failed: ") for line in lines):
            return "wrong exit", f"exit {status} (expected 1 and the failed run listed): {detail}"
        status, expect = 0, "ok"  # then judged as a finished sweep: its outputs inside --out, whole
    if expect == "either":
        expect = "ok" if status == 0 else "refuse"
    if expect == "refuse":
        if status not in (2, 130) or (status == 130 and (spec.fault is None or spec.fault[2] != "interrupt")):
            return "wrong exit", f"exit {status}: {detail}"
        if len(lines) != 1 and spec.call is None:  # the Python API raises; its warnings are not the command line's
            return "more than one stderr line", detail
        if after != before:
            changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
            return "output folder changed", f"{changed[:4]}; {detail}"
        return "ok", ""
    if status != 0:
        return "wrong exit", f"exit {status}: {detail}"
    if temporaries:
        return "output folder changed", f"temporaries left: {temporaries[:3]}"
    allowed = tuple(spec.outputs)

    def inside(rel: str) -> bool:
        return any(rel == o or rel.startswith(o.rstrip("/") + "/") for o in allowed)
    changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k) and not inside(k))
    if any(k in before for k in changed):
        return "input destroyed", f"{changed[:4]}"
    if changed:
        return "file outside --out", f"{changed[:4]}"
    return "ok", ""


def run_case(name: str, base: Path, assets: Path) -> dict[str, Any]:
    spec_case = CASES[name]
    folder = base / "cases" / hashlib.sha1(name.encode()).hexdigest()[:12]
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    os.chdir(folder)
    started = time.time()
    result: dict[str, Any] = {"case": name, "group": spec_case.group}
    base_before = {p.name for p in base.iterdir()}

    def alarm(signum: int, frame: Any) -> None:
        raise Hang

    signal.signal(signal.SIGALRM, alarm)
    setup_out: dict[str, str] = {}
    try:
        signal.setitimer(signal.ITIMER_REAL, spec_case.timeout)
        with captured(folder) as setup_out:
            spec = spec_case.setup(folder, assets)
        signal.setitimer(signal.ITIMER_REAL, 0)
    except BaseException as exc:
        signal.setitimer(signal.ITIMER_REAL, 0)
        os.chdir(base)
        return {**result, "verdict": "setup failed",
                "detail": f"{type(exc).__name__}: {exc} {setup_out.get('err', '')[-300:]}"[:700]}
    os.chdir(folder)
    if spec.custom is not None:
        try:
            signal.setitimer(signal.ITIMER_REAL, spec_case.timeout)
            problems = spec.custom(folder)
        except Hang:
            problems = ["hang"]
        except BaseException as exc:
            problems = [f"traceback: {type(exc).__name__}: {exc}"]
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        verdict = next((v for v in VERDICTS if problems and problems[0].startswith(v)), "traceback") if problems else "ok"
        os.chdir(base)
        return {**result, "verdict": verdict, "detail": "; ".join(problems)[:600], "seconds": round(time.time() - started, 2)}
    before = snapshot(folder)
    kept = {rel: before.get(rel) for rel in spec.keep}
    escaped = None
    status: Any = None
    with captured(folder) as out:
        try:
            signal.setitimer(signal.ITIMER_REAL, spec_case.timeout)
            with injected(spec.fault):
                if spec.argv is not None:
                    from rlfd.cli import main
                    try:
                        status = main(list(spec.argv))
                    except SystemExit as exit_:
                        status = exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
                else:
                    try:
                        spec.call()
                        status = 0
                    except spec.errors as exc:
                        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
                        status = 2
        except Hang:
            escaped = "hang"
        except BaseException as exc:
            escaped = "".join(traceback.format_exception_only(type(exc), exc)).strip() + " at " + \
                " <- ".join(f"{Path(f.filename).name}:{f.lineno}" for f in traceback.extract_tb(exc.__traceback__)[-3:])
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
    os.chdir(base)
    import gc
    gc.collect()
    after = snapshot(folder)
    base_after = {p.name for p in base.iterdir()}
    verdict, detail = judge(spec, status, out.get("err", ""), escaped, before, after, kept, base_before, base_after)
    return {**result, "verdict": verdict, "detail": detail, "exit": status, "seconds": round(time.time() - started, 2)}


def worker(base: Path) -> None:
    """Read case names from stdin, one a line; answer each with one JSON line on the original stdout."""
    import resource

    limit = 10 << 30  # 10 GiB of address space: a case that reads an endless file fails alone, not the machine
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    reply = os.fdopen(os.dup(1), "w", buffering=1)
    os.environ["COLUMNS"] = "200"
    assets = base / "assets"
    for line in sys.stdin:
        name = line.rstrip("\n")
        if not name:
            continue
        reply.write(json.dumps(run_case(name, base, assets)) + "\n")


# ---- assets and the driver -------------------------------------------------------------------------

def make_assets(base: Path) -> None:
    """What the cases copy: a trajectory, a tiny run, FMUs, a system, a tiny sweep and its output."""
    from rlfd.cli import main

    a = base / "assets"
    a.mkdir(parents=True)
    os.chdir(a)
    shutil.copy(PAPER, a / "paper.json")

    def berth(*argv: str) -> None:
        assert main(list(argv)) == 0, argv
    berth("simulate", "--case", "1", "--steps", "30", "--out", "sim.csv")
    berth("train", "--algo", "td3", "--case", "1", "--out", "tiny", *TINY)
    berth("fmu", "build", "--out", "fmu2")
    berth("fmu", "build", "--out", "fmu3", "--fmi-version", "3")
    shutil.copy(a / "fmu2" / "vessel.fmu", a / "vessel.fmu")
    shutil.copy(a / "fmu3" / "vessel.fmu", a / "vessel3.fmu")
    berth("export", "tiny", "--out", "controller.fmu")
    (a / "sys").mkdir()
    shutil.copy(ROOT / "examples" / "systems" / "closed_loop_fmus.ssd", a / "sys")
    shutil.copy(a / "vessel.fmu", a / "sys")
    shutil.copy(a / "controller.fmu", a / "sys")
    (a / "field.json").write_text(json.dumps(_field()))
    (a / "s.toml").write_text('title = "tiny"\nalgos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
                              'run_dir = "{algo}-case{case}-seed{seed}"\n'
                              '[settings]\nwarmup_steps = 50\nbatch_size = 16\ncheckpoint_every = 1\neval_every = 2\n')
    berth("sweep", "s.toml", "--out", "sweep_out", "--quiet", "--workers", "1")


def _field() -> dict:
    """A small current field (docs/cosimulation.md, "A current field") for ``fmu build --current-field``."""
    from fmu.environment.environment import CurrentField

    return CurrentField(0.0, 0.0, 1.5, 1.25, tuple(tuple(0.01 * (i + j) for i in range(9)) for j in range(6)),
                        tuple(tuple(-0.01 * j for i in range(9)) for j in range(6))).to_dict()


def drive(names: list[str], base: Path, env: dict[str, str], log: Any, script: str = __file__) -> list[dict[str, Any]]:
    """Run the cases ``names`` in worker processes (``script --worker BASE``, one at a time, restarted
    after a case that kills its worker); one result per case, printed to ``log`` as it comes."""
    results: list[dict[str, Any]] = []
    queue = list(names)
    proc = None
    while queue:
        if proc is None or proc.poll() is not None:
            proc = subprocess.Popen([sys.executable, script, "--worker", str(base)], stdin=subprocess.PIPE,
                                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, cwd=base, text=True,
                                    start_new_session=True)
        name = queue.pop(0)
        proc.stdin.write(name + "\n")
        proc.stdin.flush()
        limit = CASES[name].timeout + 30
        ready, _, _ = select.select([proc.stdout], [], [], limit)
        line = proc.stdout.readline() if ready else ""
        if line:
            result = json.loads(line)
        else:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                result = {"case": name, "group": CASES[name].group, "verdict": "hang", "detail": f"no answer in {limit:.0f} s"}
            else:
                result = {"case": name, "group": CASES[name].group, "verdict": "wrong exit",
                          "detail": f"the process died: exit {proc.returncode}"}
            proc = None
        results.append(result)
        mark = "." if result["verdict"] == "ok" else "F"
        print(f"{mark} {result['verdict']:<26} {name}  {result.get('detail', '')[:160]}", file=log, flush=True)
    if proc is not None:
        proc.stdin.close()
        proc.wait(timeout=60)
    return results


def main(script: str = __file__, name: str = "hostile_pass_4", description: str = __doc__) -> int:
    """The command line of a pass whose cases are in :data:`CASES`: ``script`` is the file the workers
    run (a later pass imports this module, registers its own cases and calls ``main`` with its file)."""
    parser = argparse.ArgumentParser(description=description.splitlines()[0])
    parser.add_argument("--out", default=f"{name}.failures.json", help="the failing cases (JSON)")
    parser.add_argument("--only", action="append", default=[], help="cases whose name holds this (repeatable)")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    parser.add_argument("--keep", action="store_true", help="keep the scratch folder")
    parser.add_argument("--code", default=str(ROOT), help="the checkout of the package to test (default: this one)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--assets", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(Path(args.worker))
        return 0
    if args.assets:
        make_assets(Path(args.assets))
        return 0
    names = [n for n in CASES if not args.only or any(o in n for o in args.only)]
    if args.list:
        print("\n".join(names))
        print(f"{len(names)} cases", file=sys.stderr)
        return 0
    base = Path(tempfile.mkdtemp(prefix=f"{name}-"))
    env = {**os.environ, "PYTHONPATH": str(Path(args.code).resolve()),
           "USV_BERTHING_CACHE": str(base / "cache"), "MPLBACKEND": "Agg", "PYTHONHASHSEED": "0"}
    env.pop("DISPLAY", None)
    started = time.time()
    subprocess.run([sys.executable, script, "--assets", str(base)], env=env, cwd=base, check=True,
                   stdout=subprocess.DEVNULL)
    results = drive(names, base, env, sys.stdout, script)
    failing = summarise(results, args.out, started)
    if not args.keep:
        shutil.rmtree(base, ignore_errors=True)
    return 1 if failing else 0


if __name__ == "__main__":
    sys.exit(main())
