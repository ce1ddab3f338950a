"""The fifth hostile pass of issue 31 (docs/reliability.md, "The fifth hostile pass"): new attacks on the
newer surfaces, run and judged by the fourth pass's runner (``experiments/hostile_pass_4.py``).

    .venv/bin/python experiments/hostile_pass_5.py [--out failures.json] [--only SUBSTRING] [--list] [--code CHECKOUT]

The angles the fourth pass did not take: special files (FIFOs, sockets, device nodes, /proc files,
symbolic-link loops) as inputs and outputs; two flags that are each fine alone; a second command over
the outputs of the first; run directories edited by hand (keys removed or added, values of another type,
a checkpoint of another shape, tables with other columns); harbours at the edges of each validation rule
(the approach region on the redundancy line, heading intervals of zero width or wrapping, surge ranges);
sweep files with variants and overrides combined; systems with twin names (duplicates, Unicode
normalisation twins, case-only twins); JSON with duplicate keys; long but valid inputs (a 100,000-row
actions file must run, and fast); SIGTERM and SIGINT while a command writes; ``--curriculum``.
Verdicts as in the fourth pass: ok, traceback, hang, wrong exit, more than one stderr line, output folder
changed, input destroyed, file outside --out.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import stat
import subprocess
import sys
import time
import unicodedata
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hostile_pass_4 as h4  # noqa: E402 (the runner, the judge and the shared assets)
from hostile_pass_4 import PAPER, TINY, Spec, copy, traj, write  # noqa: E402

h4.CASES.clear()  # this pass's cases only
case = h4.case
DRIFT_TRAIN = ["--episodes", "2", "--seed", "1", "--backend", "twin", "--warmup-steps", "50", "--batch-size", "16",
               "--checkpoint-every", "1", "--eval-every", "2", "--quiet"]
RUN_OUTPUTS = ["o", "o.csv", "o.json", "o.html", "o.md", "o.fmu", "o.onnx", "o.gif", "m.png", "figures"]


def paper(**changes: Any) -> dict:
    """The paper harbour with ``a.b.c`` keys replaced (``None`` removes one)."""
    data = json.loads(PAPER.read_text())
    for key, value in changes.items():
        node = data
        *path, last = key.split(".")
        for part in path:
            node = node[int(part)] if isinstance(node, list) else node[part]
        if value is None and not isinstance(node, list):
            node.pop(last, None)
        elif isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return data


# -- 1. special files as inputs and outputs -------------------------------------------------------------

def _special(d: Path, name: str, kind: str) -> None:
    """Make ``d/name`` a special file of ``kind`` (over whatever was there)."""
    path = d / name
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "socket":
        s = socket.socket(socket.AF_UNIX)
        s.bind(str(path))
        s.close()  # the socket file stays, nobody listens
    elif kind == "null-device":
        os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, 3))  # a node of /dev/null's device, in the case folder
    elif kind == "proc-file":
        path.symlink_to("/proc/self/status")
    elif kind == "proc-dir":
        path.symlink_to("/proc/self")
    elif kind == "loop":
        path.symlink_to(path.name)
    elif kind == "loop2":
        (path.parent / (path.name + ".b")).symlink_to(path.name)
        path.symlink_to(path.name + ".b")
    else:
        raise ValueError(kind)


SPECIAL_INPUTS = ("fifo", "socket", "null-device", "proc-file", "loop", "loop2")


def _special_files() -> None:
    inputs: dict[str, tuple[str, Callable[[Path, Path], list[str]]]] = {
        # slot: (the file made special, the command reading it)
        "harbor": ("h.json", lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--harbor", "h.json", "--out", "o.csv"]),
        "disturbance": ("w.json", lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--disturbance", "w.json", "--out", "o.csv"]),
        "actions": ("act.csv", lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--actions", "act.csv", "--out", "o.csv"]),
        "controller": ("c.fmu", lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--controller", "c.fmu", "--out", "o.csv"]),
        "poses": ("p.csv", lambda d, a: ["eval", str(copy(a, "tiny", d, "run")), "--quiet", "--starts", "p.csv"]),
        "trajectory": ("t.csv", lambda d, a: (traj(d, a), ["plot", "t.csv", "--out", "o"])[1]),
        "sidecar": ("t.json", lambda d, a: (traj(d, a), ["view", "t.csv", "--html", "o.html"])[1]),
        "run-config": ("run/config.json", lambda d, a: (copy(a, "tiny", d, "run"), ["eval", "run", "--quiet"])[1]),
        "run-metrics": ("run/metrics.csv", lambda d, a: (copy(a, "tiny", d, "run"), ["plot", "run", "--out", "o"])[1]),
        "checkpoint": ("run/checkpoints/last.pt", lambda d, a: (copy(a, "tiny", d, "run"), ["export", "run", "--out", "o.fmu"])[1]),
        "sweep-file": ("s.toml", lambda d, a: (Path(d / "e").mkdir(), ["sweep", "s.toml", "--status", "e"])[1]),
        "notes": ("n.md", lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report", str(copy(a, "sweep_out", d, "so")),
                                        "--out", "o.md", "--notes", "n.md"]),
        "system": ("s/closed_loop_fmus.ssd", lambda d, a: (copy(a, "sys", d, "s"), ["export-system", "s/closed_loop_fmus.ssd", "--out", "o"])[1]),
        "current-field": ("f.json", lambda d, a: ["fmu", "build", "--model", "environment", "--current-field", "f.json", "--out", "o"]),
        "robustness-poses": ("p.csv", lambda d, a: ["robustness", str(copy(a, "tiny", d, "run")), "--out", "o", "--starts", "p.csv",
                                                    "--speeds", "0", "--directions", "1", "--quiet"]),
    }
    for slot, (fname, argv_of) in inputs.items():
        for kind in SPECIAL_INPUTS:
            def setup(d: Path, a: Path, fname: str = fname, argv_of: Callable = argv_of, kind: str = kind, slot: str = slot) -> Spec:
                argv = argv_of(d, a)
                _special(d, fname, kind)
                readable = kind == "proc-file" and slot == "notes"  # notes are free text: /proc/self/status is some
                return Spec(argv, outputs=RUN_OUTPUTS, expect="either" if readable else "refuse")
            case(f"special-input-{slot}-{kind}", "special file", setup, timeout=10)

    def model_load(kind: str) -> Callable[[Path, Path], Spec]:
        def setup(d: Path, a: Path) -> Spec:
            from fmu.errors import UserError
            from rlfd.api import Model
            _special(d, "m.zip", kind)
            return Spec(call=lambda: Model.load(d / "m.zip"), errors=(UserError,))
        return setup
    for kind in SPECIAL_INPUTS:
        case(f"special-input-model-zip-{kind}", "special file", model_load(kind), timeout=10)

    # outputs that are special files: a file output replaces a FIFO or socket (it is no one's data) or
    # is refused; a device node is never replaced by a regular file (it is not ours to replace)
    file_outputs: dict[str, tuple[str, Callable[[Path, Path], list[str]]]] = {
        "simulate": ("o.csv", lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"]),
        "view-html": ("o.html", lambda d, a: ["view", traj(d, a), "--html", "o.html"]),
        "export-fmu": ("o.fmu", lambda d, a: ["export", str(copy(a, "tiny", d, "run")), "--out", "o.fmu"]),
        "eval-map": ("m.png", lambda d, a: ["eval", str(copy(a, "tiny", d, "run")), "--quiet", "--starts", "2", "--map", "m.png"]),
        "report": ("o.md", lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report", str(copy(a, "sweep_out", d, "so")),
                                         "--out", "o.md"]),
    }
    for slot, (fname, argv_of) in file_outputs.items():
        for kind in ("fifo", "socket", "null-device", "loop", "proc-dir"):
            def setup(d: Path, a: Path, fname: str = fname, argv_of: Callable = argv_of, kind: str = kind) -> Spec:
                argv = argv_of(d, a)
                _special(d, fname, kind)
                if kind == "null-device":  # must stay the device node whatever the outcome
                    return Spec(argv, expect="either", outputs=[])
                return Spec(argv, expect="either", outputs=[fname, fname.rsplit(".", 1)[0] + ".json", "figures"])
            case(f"special-output-{slot}-{kind}", "special file", setup, timeout=60)
    folder_outputs: dict[str, Callable[[Path, Path], list[str]]] = {
        "plot": lambda d, a: ["plot", traj(d, a), "--out", "o"],
        "robustness": lambda d, a: ["robustness", str(copy(a, "tiny", d, "run")), "--out", "o", "--cases", "1", "--speeds", "0",
                                    "--directions", "1", "--quiet"],
        "train": lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY],
        "traj-out": lambda d, a: ["eval", str(copy(a, "tiny", d, "run")), "--quiet", "--traj-out", "o"],
        "fmu-build": lambda d, a: ["fmu", "build", "--out", "o"],
        "export-system": lambda d, a: ["export-system", str(copy(a, "sys", d, "s") / "closed_loop_fmus.ssd"), "--out", "o"],
        "sweep": lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--out", "o", "--quiet", "--workers", "1"],
    }
    for slot, argv_of in folder_outputs.items():
        for kind in ("fifo", "socket", "null-device", "loop", "proc-file"):
            def setup(d: Path, a: Path, argv_of: Callable = argv_of, kind: str = kind) -> Spec:
                argv = argv_of(d, a)
                _special(d, "o", kind)
                return Spec(argv)
            case(f"special-output-folder-{slot}-{kind}", "special file", setup, timeout=90)


# -- 2. two flags, each fine alone ------------------------------------------------------------------------

def _combos() -> None:
    def combo(name: str, argv_of: Callable[[Path, Path], list[str]], expect: str = "either", timeout: float = 90,
              keep: list[str] | None = None) -> None:
        def setup(d: Path, a: Path) -> Spec:
            return Spec(argv_of(d, a), expect=expect, outputs=RUN_OUTPUTS, keep=keep or [])
        case(f"combo-{name}", "two flags", setup, timeout)

    run = lambda d, a: str(copy(a, "tiny", d, "run"))
    poses = lambda d: write(d, "p.csv", "X,Y,psi_deg\n8,4,180\n7,3,170\n")
    combo("view-serve-and-html", lambda d, a: ["view", traj(d, a), "--serve", "--port", "7399", "--html", "o.html"], timeout=30)
    combo("view-html-and-video", lambda d, a: ["view", traj(d, a), "--html", "o.html", "--video", "o.gif", "--speed", "20"])
    combo("view-video-speed-max", lambda d, a: ["view", traj(d, a), "--video", "o.gif", "--speed", "1e6"])
    combo("view-serve-speed", lambda d, a: ["view", traj(d, a), "--serve", "--port", "0", "--speed", "2"], expect="refuse")
    combo("view-two-trajectories-html", lambda d, a: ["view", traj(d, a), traj(d, a, "u"), "--html", "o.html"])
    combo("view-same-trajectory-twice", lambda d, a: ["view", traj(d, a), "t.csv", "--html", "o.html"])
    combo("view-run-and-its-trajectory", lambda d, a: ["view", run(d, a), traj(d, a), "--html", "o.html"])
    combo("plot-same-trajectory-twice", lambda d, a: ["plot", traj(d, a), "./t.csv", "--out", "o"])
    combo("plot-run-and-trajectory", lambda d, a: ["plot", run(d, a), traj(d, a), "--out", "o"])
    combo("plot-run-twice", lambda d, a: ["plot", run(d, a), "run/", "--out", "o"])
    combo("eval-starts-n-and-case", lambda d, a: ["eval", run(d, a), "--quiet", "--starts", "2", "--case", "2"])
    combo("eval-starts-file-and-episodes", lambda d, a: (poses(d), ["eval", run(d, a), "--quiet", "--starts", "p.csv", "--episodes", "5"])[1])
    combo("eval-map-without-starts", lambda d, a: ["eval", run(d, a), "--quiet", "--map", "m.png"])
    combo("eval-map-inside-traj-out", lambda d, a: ["eval", run(d, a), "--quiet", "--starts", "2", "--traj-out", "o", "--map", "o/m.png"])
    combo("eval-map-is-a-trajectory", lambda d, a: ["eval", run(d, a), "--quiet", "--starts", "2", "--traj-out", "o",
                                                    "--map", "o/pose000_episode000.csv"])
    combo("eval-disturbance-and-starts", lambda d, a: (write(d, "w.json", '{"current": {"speed": 0.05, "direction_deg": 90}}'),
                                                      ["eval", run(d, a), "--quiet", "--starts", "2", "--disturbance", "w.json"])[1],
          keep=["w.json"])
    combo("simulate-start-and-case", lambda d, a: ["simulate", "--start", "8,4,180", "--case", "1", "--steps", "3", "--out", "o.csv"],
          expect="refuse")
    combo("simulate-actions-and-controller", lambda d, a: (write(d, "act.csv", "tau_u,tau_r\n0.1,0\n"), copy(a, "controller.fmu", d),
          ["simulate", "--case", "1", "--steps", "3", "--actions", "act.csv", "--controller", "controller.fmu", "--out", "o.csv"])[2])
    combo("simulate-system-and-harbor", lambda d, a: (copy(a, "sys", d, "s"), ["simulate", "--system", "s/closed_loop_fmus.ssd",
                                                                              "--harbor", "slip", "--steps", "3", "--out", "o.csv"])[1])
    combo("simulate-system-and-disturbance", lambda d, a: (copy(a, "sys", d, "s"), ["simulate", "--system", "s/closed_loop_fmus.ssd",
          "--disturbance", '{"current": {"speed": 0.05, "direction_deg": 0}}', "--steps", "3", "--out", "o.csv"])[1])
    combo("simulate-start-slip-harbor", lambda d, a: ["simulate", "--start", "8,4,180", "--harbor", "slip", "--steps", "3", "--out", "o.csv"])
    combo("simulate-moor-controller", lambda d, a: (copy(a, "controller.fmu", d), ["simulate", "--case", "1", "--moor",
                                                                                  "--controller", "controller.fmu", "--steps", "5", "--out", "o.csv"])[1])
    combo("simulate-seed-and-drawn-weather", lambda d, a: ["simulate", "--case", "1", "--seed", "3", "--disturbance",
          '{"current": {"speed": [0.01, 0.05], "direction_deg": [0, 90]}}', "--steps", "3", "--out", "o.csv"])
    combo("nmpc-disturbance-and-map", lambda d, a: ["nmpc", "--start", "2.0,1.5,180", "--horizon", "2", "--disturbance",
          '{"current": {"speed": 0.02, "direction_deg": 0}}', "--map", "m.png", "--out", "o.csv"])
    combo("nmpc-case-and-start", lambda d, a: ["nmpc", "--case", "1", "--start", "2.0,1.5,180", "--horizon", "2", "--out", "o.csv"])
    combo("robustness-starts-n-and-cases", lambda d, a: ["robustness", run(d, a), "--out", "o", "--starts", "2", "--cases", "1",
                                                         "--speeds", "0", "--directions", "1", "--quiet"])
    combo("robustness-starts-file-and-wind", lambda d, a: (poses(d), ["robustness", run(d, a), "--out", "o", "--starts", "p.csv",
          "--wind", "1", "--speeds", "0", "--directions", "1", "--quiet"])[1])
    combo("robustness-same-run-twice", lambda d, a: ["robustness", run(d, a), "run", "--out", "o", "--cases", "1", "--speeds", "0",
                                                     "--directions", "1", "--quiet"])
    combo("export-onnx-fmi3", lambda d, a: ["export", run(d, a), "--format", "onnx", "--fmi-version", "3", "--out", "o.onnx"])
    combo("export-fmu-suffix-onnx", lambda d, a: ["export", run(d, a), "--format", "fmu", "--out", "o.onnx"])
    combo("export-feedthrough-fmu3", lambda d, a: ["export", run(d, a), "--feedthrough", "--fmi-version", "3", "--out", "o.fmu"])
    combo("fmu-build-field-fmi3", lambda d, a: (copy(a, "field.json", d, "f.json"), ["fmu", "build", "--model", "environment",
          "--current-field", "f.json", "--fmi-version", "3", "--out", "o"])[1])
    combo("fmu-build-field-for-vessel", lambda d, a: (copy(a, "field.json", d, "f.json"), ["fmu", "build", "--model", "vessel",
          "--current-field", "f.json", "--out", "o"])[1])
    combo("sweep-status-and-report", lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--status", str(copy(a, "sweep_out", d, "so")),
                                                   "--report", "so", "--out", "o.md"])
    combo("sweep-status-and-set", lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--status", str(copy(a, "sweep_out", d, "so")),
                                                "--set", "seeds=[0,1]"])
    combo("sweep-report-and-set", lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report", str(copy(a, "sweep_out", d, "so")),
                                                "--set", "episodes=3", "--out", "o.md"])
    combo("sweep-notes-without-report", lambda d, a: (write(d, "n.md", "x\n"), ["sweep", str(copy(a, "s.toml", d)), "--out", "o",
                                                      "--notes", "n.md", "--quiet", "--workers", "1"])[1], timeout=120)
    combo("sweep-storage-without-ray", lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--out", "o", "--storage", "st",
                                                     "--quiet", "--workers", "1"], timeout=120)
    combo("sweep-status-missing", lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--status", "nope"], expect="refuse")

    # the curriculum and its flags
    tr = lambda *extra: lambda d, a: ["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY, *extra]
    combo("curriculum-without-approach", tr("--curriculum", "3"), expect="refuse")
    combo("curriculum-with-approach", tr("--starts", "approach", "--curriculum", "3"), expect="ok", timeout=120)
    combo("curriculum-one", tr("--starts", "approach", "--curriculum", "1"), expect="ok", timeout=120)
    combo("curriculum-huge", tr("--starts", "approach", "--curriculum", str(2**62)), expect="ok", timeout=120)
    combo("curriculum-negative", tr("--starts", "approach", "--curriculum", "-1"), expect="refuse")
    combo("curriculum-float", tr("--starts", "approach", "--curriculum", "2.5"), expect="refuse")
    combo("curriculum-slip", tr("--starts", "approach", "--curriculum", "3", "--harbor", "slip"), expect="either", timeout=120)
    combo("curriculum-quay", tr("--starts", "approach", "--curriculum", "3", "--harbor", "quay_moored"), expect="either", timeout=120)
    for name, region in {
        "far": {"polygon": [[6, 3], [9, 3], [9, 5], [6, 5]], "heading_deg": [0, 360], "surge_speed": [0, 0]},
        "facing-away": {"polygon": [[1, 0.8], [3, 0.8], [3, 2], [1, 2]], "heading_deg": [-10, 10], "surge_speed": [0, 0]},
        "zero-width-heading": {"polygon": [[1, 0.8], [3, 0.8], [3, 2], [1, 2]], "heading_deg": [180, 180], "surge_speed": [0, 0]},
    }.items():
        def far(d: Path, a: Path, region: dict = region) -> Spec:
            write(d, "h.json", json.dumps(paper(approach=region)))
            return Spec(["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY, "--starts", "approach", "--curriculum", "5",
                         "--harbor", "h.json"], expect="either", outputs=["o"], keep=["h.json"])
        case(f"curriculum-region-{name}", "two flags", far, timeout=120)

    def resume(extra: list[str], expect: str) -> Callable[[Path, Path], Spec]:
        def setup(d: Path, a: Path) -> Spec:
            from rlfd.cli import main
            import contextlib
            import io
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                assert main(["train", "--algo", "td3", "--case", "1", "--out", "r", *TINY, "--starts", "approach",
                             "--curriculum", "4"]) == 0
            return Spec(["train", "--algo", "td3", "--case", "1", "--out", "r", *TINY[:0], "--episodes", "4", "--seed", "0",
                         "--backend", "twin", "--warmup-steps", "50", "--batch-size", "16", "--checkpoint-every", "1",
                         "--eval-every", "2", "--quiet", "--resume", *extra], expect=expect, outputs=["r"],
                        keep=["r/config.json"] if expect == "refuse" else [])
        return setup
    case("curriculum-resume-same", "two flags", resume(["--starts", "approach", "--curriculum", "4"], "either"), timeout=180)
    case("curriculum-resume-other", "two flags", resume(["--starts", "approach", "--curriculum", "9"], "refuse"), timeout=180)
    case("curriculum-resume-dropped", "two flags", resume(["--starts", "case"], "refuse"), timeout=180)


# -- 3. a second command over the outputs of the first --------------------------------------------------

def _quiet(*argvs: list[str]) -> None:
    import contextlib
    import io

    from rlfd.cli import main
    for argv in argvs:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
            status = main(list(argv))
        assert status == 0, (argv, err.getvalue()[-300:])


def _chains() -> None:
    def chain(name: str, prepare: Callable[[Path, Path], Any], first: list[list[str]], argv: list[str], expect: str = "either",
              outputs: list[str] | None = None, keep: list[str] | None = None, timeout: float = 120) -> None:
        def setup(d: Path, a: Path) -> Spec:
            prepare(d, a)
            _quiet(*first)
            return Spec(argv, expect=expect, outputs=outputs if outputs is not None else RUN_OUTPUTS, keep=keep or [])
        case(f"chain-{name}", "second command", setup, timeout)

    run = lambda d, a: copy(a, "tiny", d, "run")
    ev = ["eval", "run", "--quiet", "--traj-out", "o"]
    chain("plot-into-eval-traj-out", run, [ev], ["plot", "o/case1_episode000.csv", "--out", "o"], expect="ok", outputs=["o"])
    # --traj-out writes into a new or empty folder, or an earlier --traj-out's (the sixth pass's choice,
    # docs/reliability.md): a folder holding a plot is refused before any work
    chain("eval-traj-out-into-plot-out", lambda d, a: (run(d, a), traj(d, a)), [["plot", "t.csv", "--out", "o"]], ev,
          expect="refuse", keep=["o/harbor_plane.png"])
    chain("eval-again-over-plot-of-eval", run, [ev, ["plot", "o/case1_episode000.csv", "--out", "o"]], ev, expect="refuse",
          keep=["o/case1_episode000.csv", "o/harbor_plane.png"])
    chain("view-html-into-traj-out", run, [ev], ["view", "o/case1_episode000.csv", "--html", "o/case1_episode000.json"],
          expect="refuse", keep=["o/case1_episode000.json"])
    chain("view-html-over-traj-csv", run, [ev], ["view", "o/case1_episode000.csv", "--html", "o/case1_episode001.csv"],
          expect="either")
    chain("export-over-view-html", lambda d, a: (run(d, a), traj(d, a)), [["view", "t.csv", "--html", "v.html"]],
          ["export", "run", "--out", "v.html"], expect="either", outputs=["v.html"])
    chain("export-onnx-over-view-html", lambda d, a: (run(d, a), traj(d, a)), [["view", "t.csv", "--html", "v.html"]],
          ["export", "run", "--format", "onnx", "--out", "v.html"], expect="either", outputs=["v.html"])
    chain("simulate-trajectory-as-actions", lambda d, a: None, [["simulate", "--case", "1", "--steps", "5", "--out", "t.csv"]],
          ["simulate", "--case", "1", "--steps", "5", "--actions", "t.csv", "--out", "u.csv"], outputs=["u.csv", "u.json"],
          keep=["t.csv", "t.json"])
    chain("simulate-sidecar-as-harbor", lambda d, a: None, [["simulate", "--case", "1", "--steps", "5", "--out", "t.csv"]],
          ["simulate", "--case", "1", "--steps", "5", "--harbor", "t.json", "--out", "u.csv"], expect="refuse", keep=["t.json"])
    chain("simulate-sidecar-as-disturbance", lambda d, a: None, [["simulate", "--case", "1", "--steps", "5", "--out", "t.csv"]],
          ["simulate", "--case", "1", "--steps", "5", "--disturbance", "t.json", "--out", "u.csv"], expect="refuse", keep=["t.json"])
    chain("plot-cells-csv", run, [["robustness", "run", "--out", "o", "--cases", "1", "--speeds", "0", "--directions", "1", "--quiet"]],
          ["plot", "o/cells.csv", "--out", "p"], expect="refuse", outputs=["p"])
    chain("view-cells-csv", run, [["robustness", "run", "--out", "o", "--cases", "1", "--speeds", "0", "--directions", "1", "--quiet"]],
          ["view", "o/cells.csv", "--html", "v.html"], expect="refuse")
    chain("robustness-starts-cells-csv", run, [["robustness", "run", "--out", "o", "--cases", "1", "--speeds", "0", "--directions",
                                                "1", "--quiet"]],
          ["robustness", "run", "--out", "o2", "--starts", "o/cells.csv", "--speeds", "0", "--directions", "1", "--quiet"],
          expect="either", outputs=["o2"])
    chain("eval-starts-trajectory-csv", run, [ev], ["eval", "run", "--quiet", "--starts", "o/case1_episode000.csv"], expect="either")
    chain("report-into-sweep-folder-then-continue", lambda d, a: (copy(a, "s.toml", d), copy(a, "sweep_out", d, "so")),
          [["sweep", "s.toml", "--report", "so", "--out", "so/report.md"]],
          ["sweep", "s.toml", "--out", "so", "--quiet", "--workers", "1"], expect="either", outputs=["so"], timeout=180)
    chain("status-after-report-in-folder", lambda d, a: (copy(a, "s.toml", d), copy(a, "sweep_out", d, "so")),
          [["sweep", "s.toml", "--report", "so", "--out", "so/report.md"]], ["sweep", "s.toml", "--status", "so"], expect="ok",
          outputs=[])
    chain("report-over-report-figures", lambda d, a: (copy(a, "s.toml", d), copy(a, "sweep_out", d, "so")),
          [["sweep", "s.toml", "--report", "so", "--out", "r.md"]], ["sweep", "s.toml", "--report", "so", "--out", "figures/r.md"],
          expect="either", outputs=["figures", "r.md"])
    chain("eval-traj-out-into-run", run, [], ["eval", "run", "--quiet", "--traj-out", "run"], expect="refuse",
          keep=["run/config.json"])  # a run directory is not a --traj-out folder (the sixth pass's choice)
    chain("resume-after-plot-into-run", run, [["plot", "run", "--out", "run"]],
          ["train", "--algo", "td3", "--case", "1", "--out", "run", "--episodes", "3", *TINY[2:], "--resume"], expect="ok",
          outputs=["run"], timeout=180)
    chain("resume-after-robustness-into-run", run, [["robustness", "run", "--out", "run", "--cases", "1", "--speeds", "0",
                                                     "--directions", "1", "--quiet"]],
          ["train", "--algo", "td3", "--case", "1", "--out", "run", "--episodes", "3", *TINY[2:], "--resume"], expect="ok",
          outputs=["run"], timeout=180)
    chain("eval-after-resume", run, [["train", "--algo", "td3", "--case", "1", "--out", "run", "--episodes", "3", *TINY[2:],
                                      "--resume"]], ev, expect="ok", outputs=["o"], timeout=180)
    chain("export-system-of-its-export", lambda d, a: copy(a, "sys", d, "s"),
          [["export-system", "s/closed_loop_fmus.ssd", "--out", "o"]], ["export-system", "o/SystemStructure.ssd", "--out", "o"],
          expect="either", outputs=["o"])
    chain("export-system-of-its-export-elsewhere", lambda d, a: copy(a, "sys", d, "s"),
          [["export-system", "s/closed_loop_fmus.ssd", "--out", "o"]], ["export-system", "o/SystemStructure.ssd", "--out", "o2",
                                                                        "--format", "ssp"], expect="either", outputs=["o2"])
    chain("simulate-exported-system", lambda d, a: copy(a, "sys", d, "s"),
          [["export-system", "s/closed_loop_fmus.ssd", "--out", "o"]], ["simulate", "--system", "o/SystemStructure.ssd", "--steps",
                                                                        "3", "--out", "x.csv"], expect="either", outputs=["x.csv", "x.json"])
    chain("simulate-exported-ssp", lambda d, a: copy(a, "sys", d, "s"),
          [["export-system", "s/closed_loop_fmus.ssd", "--out", "o", "--format", "ssp"]],
          ["simulate", "--system", "o/closed_loop_fmus.ssp", "--steps", "3", "--out", "x.csv"], expect="either",
          outputs=["x.csv", "x.json"])
    chain("plot-video", lambda d, a: traj(d, a), [["view", "t.csv", "--video", "v.gif", "--speed", "20"]],
          ["plot", "v.gif", "--out", "p"], expect="refuse")
    chain("view-nmpc-output", lambda d, a: None, [["nmpc", "--start", "2.0,1.5,180", "--horizon", "2", "--out", "n.csv"],
                                                 ["view", "n.csv", "--video", "m.gif", "--speed", "20"]],
          ["view", "n.csv", "--html", "n.html"], expect="ok", outputs=["n.html"])
    chain("plot-nmpc-and-its-map", lambda d, a: None, [["nmpc", "--start", "2.0,1.5,180", "--horizon", "2", "--out", "n.csv"],
                                                      ["view", "n.csv", "--video", "m.gif", "--speed", "20"]],
          ["plot", "n.csv", "m.gif", "--out", "p"], expect="refuse")
    chain("eval-of-eval-folder", run, [ev], ["eval", "o", "--quiet"], expect="refuse")
    chain("export-of-plot-folder", lambda d, a: traj(d, a), [["plot", "t.csv", "--out", "o"]], ["export", "o", "--out", "c.fmu"],
          expect="refuse")
    chain("train-into-plot-folder", lambda d, a: traj(d, a), [["plot", "t.csv", "--out", "o"]],
          ["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY], expect="either", outputs=["o"])
    chain("train-into-traj-out-of-run", run, [ev], ["train", "--algo", "td3", "--case", "1", "--out", "run/eval2", *TINY],
          expect="refuse")
    chain("fmu-build-into-export-system", lambda d, a: copy(a, "sys", d, "s"), [["export-system", "s/closed_loop_fmus.ssd", "--out", "o"]],
          ["fmu", "build", "--out", "o"], expect="either", outputs=["o"])

    def model_over(d: Path, a: Path) -> Spec:
        from fmu.errors import UserError
        from rlfd.api import Model
        run(d, a)
        _quiet(ev)
        return Spec(call=lambda: Model.load(d / "run").save(d / "o"), errors=(UserError,), keep=["o/case1_episode000.csv"])
    case("chain-model-save-over-traj-out", "second command", model_over, timeout=90)

    def model_of_saved(d: Path, a: Path) -> Spec:
        from fmu.errors import UserError
        from rlfd.api import Model
        run(d, a)
        Model.load(d / "run").save(d / "m")
        return Spec(["eval", "m", "--quiet", "--traj-out", "o"], expect="ok", outputs=["o"])
    case("chain-eval-of-saved-model", "second command", model_of_saved, timeout=90)

    def resume_saved(d: Path, a: Path) -> Spec:
        from rlfd.api import Model
        run(d, a)
        Model.load(d / "run").save(d / "m")
        return Spec(["train", "--algo", "td3", "--case", "1", "--out", "m", "--episodes", "3", *TINY[2:], "--resume"], expect="either",
                    outputs=["m"])
    case("chain-resume-saved-model", "second command", resume_saved, timeout=180)


# -- 4. run directories edited by hand --------------------------------------------------------------------

CONFIG_KEYS = ['algo', 'case', 'harbor', 'episodes', 'seed', 'backend', 'disturbance', 'starts', 'gamma', 'lr', 'batch_size', 'tau',
               'sigma', 'warmup_steps', 'buffer_size', 'termination_penalty', 'limit_handling', 'governor_margin', 'governor_estimate',
               'moor_at_berth', 'observe_drift', 'policy_delay', 'target_noise', 'noise_clip', 'eval_every', 'eval_episodes',
               'checkpoint_every']


def _edited_runs() -> None:
    def edited(name: str, edit: Callable[[Path, Path], Any], argv: list[str], expect: str = "either", keep: list[str] | None = None,
               outputs: list[str] | None = None, timeout: float = 90) -> None:
        def setup(d: Path, a: Path) -> Spec:
            copy(a, "tiny", d, "run")
            edit(d, a)
            resumed = argv[0] == "train"  # a resumed run writes its config.json (its defaults filled in) and last.pt again
            return Spec(list(argv), expect=expect, keep=keep if keep is not None else
                        ([] if resumed else ["run/config.json", "run/checkpoints/last.pt"]),
                        outputs=outputs if outputs is not None else RUN_OUTPUTS)
        case(f"edited-{name}", "edited run", setup, timeout)

    def config_edit(change: Callable[[dict], Any]) -> Callable[[Path, Path], None]:
        def edit(d: Path, a: Path) -> None:
            data = json.loads((d / "run/config.json").read_text())
            change(data)
            write(d, "run/config.json", json.dumps(data, indent=2))
        return edit

    commands = {"eval": ["eval", "run", "--quiet", "--traj-out", "o"], "export": ["export", "run", "--out", "o.fmu"],
                "robustness": ["robustness", "run", "--out", "o", "--cases", "1", "--speeds", "0", "--directions", "1", "--quiet"],
                "plot": ["plot", "run", "--out", "o"], "view": ["view", "run", "--html", "o.html"],
                "resume": ["train", "--algo", "td3", "--case", "1", "--out", "run", "--episodes", "3", *TINY[2:], "--resume"]}
    for key in CONFIG_KEYS:  # a key removed: its default, or one line; never a traceback
        edited(f"config-without-{key}-eval", config_edit(lambda c, key=key: c.pop(key, None)), commands["eval"])
    for key in ("algo", "harbor", "observe_drift", "disturbance", "starts", "case"):
        for command in ("export", "robustness", "plot", "view", "resume"):
            edited(f"config-without-{key}-{command}", config_edit(lambda c, key=key: c.pop(key, None)), commands[command],
                   outputs=RUN_OUTPUTS + (["run"] if command == "resume" else []), timeout=150)
    odd_values = {"algo": [5, None, ["td3"]], "case": ["1", 1.0, None], "episodes": ["2", 2.0, [2]], "seed": ["0", 0.5, None],
                  "backend": [None, 1], "disturbance": [5, [], {"current": {"speed": 0.01, "direction_deg": 0}}, '{"current": 1}'],
                  "starts": ["APPROACH", None, 1, "approach"], "gamma": ["0.9", None, [0.9], True], "batch_size": [16.0, "16", True],
                  "observe_drift": [1, 0, "false", None], "governor_estimate": [1, "true"], "moor_at_berth": ["yes", 2],
                  "harbor": [{"name": "paper"}, ["paper"], "slip", "PAPER"], "curriculum": [3, -1, "3", 1.5, None],
                  "eval_episodes": [0, 10**7, "5"], "limit_handling": ["GOVERNOR", None]}
    for key, values in odd_values.items():
        for value in values:
            tag = json.dumps(value)[:14].replace("/", "_")
            for command in (("eval", "resume") if key in ("curriculum", "eval_episodes") else
                            ("eval", "export") if key in ("algo", "observe_drift", "harbor", "starts") else ("eval",)):
                edited(f"config-{key}-{tag}-{command}", config_edit(lambda c, key=key, value=value: c.__setitem__(key, value)),
                       commands[command], outputs=RUN_OUTPUTS + (["run"] if command == "resume" else []), timeout=150)
    for command in ("eval", "export", "resume"):
        edited(f"config-list-{command}", lambda d, a: write(d, "run/config.json", "[]"), commands[command])
        edited(f"config-duplicate-key-{command}", lambda d, a: write(d, "run/config.json", (d / "run/config.json").read_text()
                                                                     .replace('"algo": "td3"', '"algo": "td3", "algo": "sgac"')),
               commands[command], expect="refuse", keep=["run/config.json"])
        edited(f"config-extra-key-{command}", config_edit(lambda c: c.__setitem__("my_note", "trained on Tuesday")), commands[command],
               outputs=RUN_OUTPUTS + ["run"])

    # a checkpoint of another shape (a run with the drift in its observation: a wider actor)
    def drift_ckpt(name: str) -> Callable[[Path, Path], None]:
        def edit(d: Path, a: Path) -> None:
            shutil.copy(a / "drift/checkpoints" / name, d / "run/checkpoints" / name)
        return edit
    for command in ("eval", "export", "robustness", "view", "resume"):
        edited(f"checkpoint-other-shape-{command}", drift_ckpt("last.pt"), commands[command], expect="refuse",
               keep=["run/config.json", "run/checkpoints/last.pt"], outputs=RUN_OUTPUTS + ["run"], timeout=150)

    def slim_other(d: Path, a: Path) -> None:
        (d / "run/checkpoints/last.pt").unlink()
        for p in (d / "run/checkpoints").glob("actor_ep*.pt"):
            shutil.copy(next((a / "drift/checkpoints").glob("actor_ep*.pt")), p)
    for command in ("eval", "export"):
        edited(f"slim-actor-other-shape-{command}", slim_other, commands[command], expect="refuse", keep=[])

    def model_other(d: Path, a: Path) -> Spec:
        from fmu.errors import UserError
        from rlfd.api import Model
        copy(a, "tiny", d, "run")
        drift_ckpt("last.pt")(d, a)
        return Spec(call=lambda: Model.load(d / "run").predict([0.0] * 8), errors=(UserError,))
    case("edited-checkpoint-other-shape-model-load", "edited run", model_other)

    def swapped_config(d: Path, a: Path) -> None:  # the drift run's config with the tiny run's checkpoint
        shutil.copy(a / "drift/config.json", d / "run/config.json")
    for command in ("eval", "export", "resume"):
        edited(f"config-of-other-run-{command}", swapped_config, commands[command], expect="refuse", keep=["run/checkpoints/last.pt"],
               outputs=RUN_OUTPUTS + ["run"], timeout=150)

    # tables with other columns
    def table_edit(name: str, change: Callable[[list[str]], list[str]]) -> Callable[[Path, Path], None]:
        def edit(d: Path, a: Path) -> None:
            lines = (d / "run" / name).read_text().splitlines()
            write(d, f"run/{name}", "\n".join(change(lines)) + "\n")
        return edit
    table_changes = {
        "extra-column": lambda ls: [ls[0] + ",note"] + [line + ",x" for line in ls[1:]],
        "extra-column-header-only": lambda ls: [ls[0] + ",note"] + ls[1:],
        "columns-reordered": lambda ls: [",".join(reversed(line.split(","))) for line in ls],
        "header-only": lambda ls: ls[:1],
        "duplicated-rows": lambda ls: ls + ls[1:],
        "row-of-another-width": lambda ls: ls + [ls[-1] + ",1"],
        "header-twice": lambda ls: ls + ls[:1],
        "blank-lines": lambda ls: [ls[0], ""] + ls[1:] + [""],
        "quoted-numbers": lambda ls: [ls[0]] + [",".join(f'"{v}"' for v in line.split(",")) for line in ls[1:]],
    }
    for table in ("evaluations.csv", "metrics.csv"):
        for tname, change in table_changes.items():
            for command in ("plot", "export") + (("resume",) if tname in ("extra-column", "columns-reordered", "header-only") else ()):
                edited(f"table-{table.split('.')[0]}-{tname}-{command}", table_edit(table, change), commands[command],
                       keep=[] if command == "resume" else ["run/config.json", "run/checkpoints/last.pt"], outputs=RUN_OUTPUTS + ["run"], timeout=150)
    for change, value in {"final-actor-missing": None, "final-extra": {"x": 1}}.items():
        def final(d: Path, a: Path, value: Any = value) -> None:
            data = json.loads((d / "run/final_test.json").read_text())
            if value is None:
                data.pop("actor", None)
            else:
                data.update(value)
            write(d, "run/final_test.json", json.dumps(data))
        edited(f"{change}-export", final, commands["export"])
        edited(f"{change}-plot", final, commands["plot"])


# -- 5. harbours at the edges of each rule -----------------------------------------------------------------

def _harbour_edges() -> None:
    def region(**kw: Any) -> dict:
        base = {"polygon": [[0.8, 0.8], [9.2, 0.8], [9.2, 5.2], [0.8, 5.2]], "heading_deg": [0.0, 360.0], "surge_speed": [0.0, 0.0]}
        base.update(kw)
        return base
    harbours: dict[str, dict] = {
        "region-on-redundancy-line": paper(approach=region(polygon=[[2, 0.5], [9.5, 0.5], [9.5, 5.5], [2, 5.5]], heading_deg=[170, 190])),
        "region-just-inside-redundancy": paper(approach=region(polygon=[[2, 0.5 - 1e-12], [9.5, 0.5], [9.5, 5.5], [2, 5.5]],
                                                               heading_deg=[170, 190])),
        "region-beyond-redundancy": paper(approach=region(polygon=[[2, 0.45], [9.5, 0.5], [9.5, 5.5], [2, 5.5]], heading_deg=[170, 190])),
        "heading-zero-width": paper(approach=region(heading_deg=[180.0, 180.0])),
        "heading-wrapping": paper(approach=region(heading_deg=[350.0, 10.0])),
        "heading-over-360": paper(approach=region(heading_deg=[350.0, 370.0])),
        "heading-negative": paper(approach=region(heading_deg=[-10.0, 10.0])),
        "heading-full-plus": paper(approach=region(heading_deg=[0.0, 360.0001])),
        "heading-720": paper(approach=region(heading_deg=[-360.0, 360.0])),
        "heading-huge": paper(approach=region(heading_deg=[1e6, 1e6 + 10])),
        "heading-one-value": paper(approach=region(heading_deg=[180.0])),
        "heading-three-values": paper(approach=region(heading_deg=[0, 90, 180])),
        "heading-strings": paper(approach=region(heading_deg=["0", "360"])),
        "surge-zero-width": paper(approach=region(surge_speed=[0.3, 0.3])),
        "surge-reversed": paper(approach=region(surge_speed=[0.5, 0.2])),
        "surge-negative": paper(approach=region(surge_speed=[-0.5, 0.0])),
        "surge-at-limit": paper(approach=region(surge_speed=[0.0, 1.0])),
        "surge-over-limit": paper(approach=region(surge_speed=[0.0, 1.0000001])),
        "surge-bool": paper(approach=region(surge_speed=[False, True])),
        "surge-missing": paper(approach={"polygon": region()["polygon"], "heading_deg": [0, 360]}),
        "region-extra-key": paper(approach={**region(), "weight": 1}),
        "region-tiny": paper(approach=region(polygon=[[5, 3], [5.001, 3], [5.001, 3.001], [5, 3.001]])),
        "region-triangle-sliver": paper(approach=region(polygon=[[1, 1], [9, 1], [9, 1.01]])),
        "region-clockwise": paper(approach=region(polygon=[[0.8, 0.8], [0.8, 5.2], [9.2, 5.2], [9.2, 0.8]])),
        "region-repeated-first-vertex": paper(approach=region(polygon=[[0.8, 0.8], [9.2, 0.8], [9.2, 5.2], [0.8, 5.2], [0.8, 0.8]])),
        "region-around-target": paper(approach=region(polygon=[[0.55, 0.55], [2, 0.55], [2, 2], [0.55, 2]])),
        "target-on-zone-corner": paper(**{"berth.target.X": 1.15, "berth.target.Y": 1.25}),
        "target-on-redundancy-line": paper(**{"berth.target.X": 0.5, "berth.target.Y": 1.0, "berth.zone.center": [0.75, 1.0]}),
        "start-on-redundancy-line": paper(**{"starts.1.X": 9.5, "starts.1.Y": 3.0, "starts.1.psi_deg": 90.0}),
        "redundancy-zero": paper(redundancy_distance=0.0),
        "redundancy-negative": paper(redundancy_distance=-0.1),
        "redundancy-huge": paper(redundancy_distance=3.0),
        "zone-zero-length": paper(**{"berth.zone.length": 0.0}),
        "zone-angle-360": paper(**{"berth.zone.angle_deg": 360.0}),
        "zone-angle-huge": paper(**{"berth.zone.angle_deg": 1e300}),
        "target-psi-huge": paper(**{"berth.target.psi_deg": 1e300}),
        "target-psi-540": paper(**{"berth.target.psi_deg": 540.0}),
        "limits-zero-yaw": paper(**{"limits.yaw_rate_deg_s": 0.0}),
        "limits-negative-surge": paper(**{"limits.surge_speed": -1.0}),
        "starts-key-zero": paper(starts={"0": {"X": 9.0, "Y": 5.0, "psi_deg": 270.0}}),
        "starts-key-word": paper(starts={"one": {"X": 9.0, "Y": 5.0, "psi_deg": 270.0}}),
        "starts-key-huge": paper(starts={str(10**30): {"X": 9.0, "Y": 5.0, "psi_deg": 270.0}}),
        "starts-key-padded": paper(starts={"01": {"X": 9.0, "Y": 5.0, "psi_deg": 270.0}}),
        "starts-empty": paper(starts={}),
        "version-2-with-approach": paper(version=2),
        "version-huge": paper(version=10**30),
        "name-with-slash": paper(name="../evil"),
        "name-empty": paper(name=""),
        "name-surrogate": paper(name="\udc80"),
        "duplicate-key-water": None,  # written below as text
        "duplicate-key-approach": None,
    }
    texts = {
        "duplicate-key-water": json.dumps(paper())[:-1] + ', "water": [[0, 0], [1, 0], [1, 1], [0, 1]]}',
        "duplicate-key-approach": json.dumps(paper())[:-1] + ', "approach": ' + json.dumps(region(heading_deg=[0, 10])) + "}",
    }
    expected_refusals = {"region-beyond-redundancy", "heading-wrapping", "heading-one-value", "heading-three-values", "heading-strings",
                         "surge-reversed", "surge-over-limit", "surge-bool",
                         "redundancy-negative", "redundancy-huge", "zone-zero-length", "zone-angle-huge", "target-psi-huge",
                         "limits-zero-yaw", "limits-negative-surge", "version-huge", "name-surrogate",
                         "heading-full-plus", "heading-720", "duplicate-key-water", "duplicate-key-approach", "region-extra-key"}
    for name, data in harbours.items():
        text = texts.get(name) or json.dumps(data, ensure_ascii=False)
        expect = "refuse" if name in expected_refusals else "either"

        def sim(d: Path, a: Path, text: str = text, expect: str = expect) -> Spec:
            write(d, "h.json", text)
            return Spec(["simulate", "--case", "1", "--steps", "3", "--harbor", "h.json", "--out", "o.csv"], expect=expect,
                        outputs=["o.csv", "o.json"], keep=["h.json"])
        case(f"harbour-{name}-simulate", "harbour edge", sim, timeout=40)

        def gym(d: Path, a: Path, text: str = text, expect: str = expect) -> Spec:
            from fmu.errors import UserError
            write(d, "h.json", text)

            def call() -> None:
                import gymnasium
                import numpy as np

                import rlfd  # noqa: F401
                env = gymnasium.make("USVBerthing-v0", harbor=str(d / "h.json"), backend="twin", starts="approach")
                for seed in range(3):
                    for reach in (0.0, 0.5, 1.0):
                        obs, _ = env.reset(seed=seed, options={"reach": reach})
                        if not np.all(np.isfinite(obs)):
                            raise RuntimeError(f"non-finite observation {obs}")
                env.close()
            return Spec(call=call, expect=expect, errors=(UserError,), keep=["h.json"])
        case(f"harbour-{name}-gym-approach", "harbour edge", gym, timeout=40)

    for name in ("region-on-redundancy-line", "heading-zero-width", "surge-zero-width", "region-around-target", "heading-over-360",
                 "heading-negative", "start-on-redundancy-line"):
        text = json.dumps(harbours[name])

        def train(d: Path, a: Path, text: str = text) -> Spec:
            write(d, "h.json", text)
            return Spec(["train", "--algo", "td3", "--case", "1", "--out", "o", *TINY, "--starts", "approach", "--harbor", "h.json",
                         "--curriculum", "2"], expect="either", outputs=["o"], keep=["h.json"])
        case(f"harbour-{name}-train-curriculum", "harbour edge", train, timeout=120)

        def evals(d: Path, a: Path, text: str = text) -> Spec:
            write(d, "h.json", text)
            copy(a, "tiny", d, "run")
            data = json.loads((d / "run/config.json").read_text())
            data["harbor"] = str(d / "h.json")
            write(d, "run/config.json", json.dumps(data))
            return Spec(["eval", "run", "--quiet", "--starts", "3", "--map", "m.png"], expect="either", outputs=["m.png"], keep=["h.json"])
        case(f"harbour-{name}-eval-starts", "harbour edge", evals, timeout=90)

    # the reach of a curriculum, from the gym env's reset options
    for reach in (float("nan"), -1.0, 2.0, "0.5", None, 1e308, True):
        def gym_reach(d: Path, a: Path, reach: Any = reach) -> Spec:
            from fmu.errors import UserError

            def call() -> None:
                import gymnasium

                import rlfd  # noqa: F401
                env = gymnasium.make("USVBerthing-v0", backend="twin", starts="approach")
                env.reset(seed=0, options={"reach": reach})
                env.close()
            return Spec(call=call, expect="refuse", errors=(UserError,))  # a curriculum's reach is a number in [0, 1]
        case(f"gym-reset-reach-{reach!r}"[:40], "gymnasium env", gym_reach, timeout=40)
    for options in ({"case": 99}, {"case": "1"}, {"start_state": [0, 0, 0, float("nan"), 1, 0]}, {"start_state": "x"},
                    {"case": 1, "reach": 0.5}, {"start_state": [0, 0, 0, 5, 3]}):
        def gym_options(d: Path, a: Path, options: dict = options) -> Spec:
            from fmu.errors import UserError

            def call() -> None:
                import gymnasium

                import rlfd  # noqa: F401
                env = gymnasium.make("USVBerthing-v0", backend="twin")
                env.reset(seed=0, options=options)
                env.close()
            return Spec(call=call, expect="either", errors=(UserError,))
        case(f"gym-reset-options-{json.dumps(options)[:40]}", "gymnasium env", gym_options, timeout=40)
    for kwargs in ({"starts": "approach", "harbor": "slip"}, {"starts": "APPROACH"}, {"starts": "approach", "case": 3},
                   {"starts": ["approach"]}, {"max_steps": 1, "starts": "approach"}):
        def gym_kwargs(d: Path, a: Path, kwargs: dict = kwargs) -> Spec:
            from fmu.errors import UserError

            def call() -> None:
                import gymnasium

                import rlfd  # noqa: F401
                env = gymnasium.make("USVBerthing-v0", backend="twin", **kwargs)
                env.reset(seed=0)
                env.close()
            return Spec(call=call, expect="either", errors=(UserError,))
        case(f"gym-kwargs-{json.dumps(kwargs)[:40]}", "gymnasium env", gym_kwargs, timeout=40)


# -- 6. sweep files: variants and overrides combined ----------------------------------------------------

SWEEP_BASE = ('title = "t"\nalgos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
              'run_dir = "{variant}/{algo}-case{case}-seed{seed}"\n[settings]\nwarmup_steps = 50\nbatch_size = 16\n')


def _sweeps() -> None:
    overrides = {
        "algos": '["td3", "sgac"]', "cases": "[1, 2]", "seeds": "{start = 0, stop = 2}", "episodes": "3", "harbors": '["slip"]',
        "settings": "{warmup_steps = 10}", "run_dir": '"x/{seed}"', "backend": '"fmu"', "label": '"{algo} {seed}"', "title": '"v"',
        "disturbance": '{current = {speed = 0.01, direction_deg = 0}}', "nope": "1", "variants": "{}", "settings.nope": "1",
    }
    for key, value in overrides.items():
        for where in ("variant", "set-top", "set-variant"):
            if where == "variant":
                text = SWEEP_BASE + f'[variants.a]\nlabel = "a"\n' + (f"{key} = {value}\n" if key != "label" else "") + \
                       '[variants.b]\nlabel = "b"\n'
                sets: list[str] = []
            elif where == "set-top":
                text, sets = SWEEP_BASE + '[variants.a]\nlabel = "a"\n', ["--set", f"{key}={value}"]
            else:
                text, sets = SWEEP_BASE + '[variants.a]\nlabel = "a"\n', ["--set", f"variants.a.{key}={value}"]

            def setup(d: Path, a: Path, text: str = text, sets: list[str] = sets) -> Spec:
                write(d, "s.toml", text)
                (d / "e").mkdir()
                return Spec(["sweep", "s.toml", "--status", "e", *sets], expect="either", outputs=[], keep=["s.toml"])
            case(f"sweep-{where}-{key}", "sweep file", setup, timeout=40)
    texts = {
        "duplicate-key": SWEEP_BASE + "episodes = 3\n",
        "duplicate-table": SWEEP_BASE + "[settings]\nlr = 0.1\n",
        "duplicate-variant": SWEEP_BASE + '[variants.a]\nlabel = "a"\n[variants.a]\nlabel = "b"\n',
        "variant-nfc-nfd-twins": SWEEP_BASE + f'[variants."{unicodedata.normalize("NFC", "é")}"]\nlabel = "x"\n'
                                 f'[variants."{unicodedata.normalize("NFD", "é")}"]\nlabel = "y"\n',
        "variant-case-twins": SWEEP_BASE + '[variants.a]\nlabel = "x"\n[variants.A]\nlabel = "y"\n',
        "variant-same-label": SWEEP_BASE + '[variants.a]\nlabel = "x"\n[variants.b]\nlabel = "x"\n',
        "variant-label-nfc-nfd": SWEEP_BASE + f'[variants.a]\nlabel = "{unicodedata.normalize("NFC", "café")}"\n'
                                 f'[variants.b]\nlabel = "{unicodedata.normalize("NFD", "café")}"\n',
        "variant-empty-name": SWEEP_BASE + '[variants.""]\nlabel = "x"\n',
        "variant-slash-name": SWEEP_BASE + '[variants."a/b"]\nlabel = "x"\n',
        "variant-same-run-dir": SWEEP_BASE.replace('"{variant}/', '"') + '[variants.a]\nlabel = "x"\n[variants.b]\nlabel = "y"\n',
        "variant-dir-is-other-run-dir": SWEEP_BASE.replace('run_dir = "{variant}/{algo}-case{case}-seed{seed}"',
                                                           'run_dir = "{variant}"') + '[variants.a]\nlabel = "x"\n'
                                        '[variants.b]\nlabel = "y"\nrun_dir = "a/b"\n',
        "seeds-step-range": SWEEP_BASE.replace("seeds = [0]", "seeds = {start = 0, stop = 1000000, step = 1}"),
        "seeds-duplicates-in-range-and-variant": SWEEP_BASE + '[variants.a]\nlabel = "x"\nseeds = [0, 0]\n',
        "cases-bool": SWEEP_BASE.replace("cases = [1]", "cases = [true]"),
        "episodes-float-whole": SWEEP_BASE.replace("episodes = 2", "episodes = 2.0"),
        "settings-curriculum-no-approach": SWEEP_BASE + "curriculum = 3\n",
        "settings-curriculum": SWEEP_BASE.replace("[settings]\n", '[settings]\nstarts = "approach"\ncurriculum = 3\n'),
        "inline-and-dotted": SWEEP_BASE + 'variants.a.label = "x"\n',
        "crlf": SWEEP_BASE.replace("\n", "\r\n"),
        "run-dir-nfd": SWEEP_BASE.replace('"{variant}/', f'"{unicodedata.normalize("NFD", "é")}/'),
        "run-dir-trailing-slash": SWEEP_BASE.replace('seed{seed}"', 'seed{seed}/"'),
        "run-dir-double-slash": SWEEP_BASE.replace('"{variant}/', '"{variant}//'),
        "run-dir-sweep-state": SWEEP_BASE.replace('"{variant}/', '".sweep/'),
        "very-long-seeds": SWEEP_BASE.replace("seeds = [0]", "seeds = [" + ", ".join(map(str, range(5000))) + "]"),
    }
    for name, text in texts.items():
        def setup(d: Path, a: Path, text: str = text) -> Spec:
            write(d, "s.toml", text)
            (d / "e").mkdir()
            return Spec(["sweep", "s.toml", "--status", "e"], expect="either", outputs=[], keep=["s.toml"])
        case(f"sweep-file-{name}", "sweep file", setup, timeout=40)
    for name in ("variant-nfc-nfd-twins", "variant-case-twins", "variant-same-run-dir", "variant-dir-is-other-run-dir", "run-dir-nfd",
                 "settings-curriculum"):
        def train(d: Path, a: Path, text: str = texts[name]) -> Spec:
            write(d, "s.toml", text)
            return Spec(["sweep", "s.toml", "--out", "o", "--quiet", "--workers", "1"], expect="either", outputs=["o"], keep=["s.toml"])
        case(f"sweep-run-{name}", "sweep file", train, timeout=240)


# -- 7. systems with twin names -------------------------------------------------------------------------------

def _ssd_names() -> None:
    def ssd(name: str, change: Callable[[str], str], extra: Callable[[Path], Any] | None = None, expect: str = "either") -> None:
        for fmt in ("fmu", "ssp"):
            def setup(d: Path, a: Path, fmt: str = fmt) -> Spec:
                copy(a, "sys", d, "s")
                path = d / "s/closed_loop_fmus.ssd"
                path.write_text(change(path.read_text()), encoding="utf-8")
                if extra is not None:
                    extra(d / "s")
                keep = [str(p.relative_to(d)) for p in (d / "s").rglob("*") if p.is_file()]
                return Spec(["export-system", "s/closed_loop_fmus.ssd", "--format", fmt, "--out", "o"], expect=expect, outputs=["o"],
                            keep=keep)
            case(f"ssd-{name}-{fmt}", "system names", setup, timeout=60)

        def sim(d: Path, a: Path) -> Spec:
            copy(a, "sys", d, "s")
            path = d / "s/closed_loop_fmus.ssd"
            path.write_text(change(path.read_text()), encoding="utf-8")
            if extra is not None:
                extra(d / "s")
            return Spec(["simulate", "--system", "s/closed_loop_fmus.ssd", "--steps", "3", "--out", "o.csv"], expect=expect,
                        outputs=["o.csv", "o.json"])
        case(f"ssd-{name}-simulate", "system names", sim, timeout=60)

    nfc, nfd = unicodedata.normalize("NFC", "véssel"), unicodedata.normalize("NFD", "véssel")

    def rename_component(old: str, new: str) -> Callable[[str], str]:
        return lambda t: t.replace(f'name="{old}"', f'name="{new}"').replace(f'startElement="{old}"', f'startElement="{new}"') \
            .replace(f'endElement="{old}"', f'endElement="{new}"')

    def both(first: Callable[[str], str], second: Callable[[str], str]) -> Callable[[str], str]:
        return lambda t: second(first(t))
    ssd("rename-vessel-unicode", rename_component("vessel", nfc))
    ssd("rename-vessel-nfd", rename_component("vessel", nfd))
    ssd("controller-named-vessel-nfd", both(rename_component("vessel", nfc), rename_component("controller", nfd)))
    ssd("controller-named-Vessel", rename_component("controller", "Vessel"))
    ssd("controller-named-vessel", rename_component("controller", "vessel"), expect="refuse")
    ssd("source-nfd-file", lambda t: t.replace('source="vessel.fmu"', f'source="{nfd}.fmu"'),
        extra=lambda s: shutil.copy(s / "vessel.fmu", s / f"{nfd}.fmu"))
    ssd("source-nfd-missing", lambda t: t.replace('source="vessel.fmu"', f'source="{nfd}.fmu"'),
        extra=lambda s: shutil.copy(s / "vessel.fmu", s / f"{nfc}.fmu"), expect="refuse")
    ssd("source-case-twin", lambda t: t.replace('source="vessel.fmu"', 'source="VESSEL.fmu"'), expect="refuse")
    ssd("two-components-one-source", lambda t: t.replace('source="controller.fmu"', 'source="vessel.fmu"'))
    ssd("duplicate-connection", lambda t: t.replace("</Connections>", _first_connection(t) + "</Connections>"))
    ssd("connection-to-itself", lambda t: t.replace("</Connections>", '<Connection startElement="vessel" startConnector="X" '
                                                     'endElement="vessel" endConnector="X"/></Connections>'))
    ssd("connection-two-into-one", lambda t: t.replace("</Connections>", _retargeted_connection(t) + "</Connections>"))
    ssd("connector-duplicated", lambda t: t.replace("</ssd:Connectors>", _first_connector(t) + "</ssd:Connectors>", 1))
    ssd("system-name-nfd", lambda t: t.replace('<ssd:System name="', f'<ssd:System name="{nfd}', 1))
    ssd("system-name-long-valid", lambda t: t.replace('<ssd:System name="', '<ssd:System name="' + "é" * 99, 1))
    ssd("component-name-200-bytes", rename_component("controller", "é" * 100))
    ssd("component-name-201-bytes", rename_component("controller", "é" * 100 + "x"), expect="refuse")
    ssd("attribute-entity-name", rename_component("controller", "c&#47;x"), expect="refuse")
    ssd("attribute-entity-dots", rename_component("controller", "&#46;&#46;"), expect="refuse")
    ssd("doctype-entity", lambda t: t.replace("?>", '?><!DOCTYPE x [<!ENTITY a "aaaaaaaaaa">]>', 1))
    ssd("billion-laughs", lambda t: t.replace("?>", '?><!DOCTYPE x [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">'
                                              '<!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;"><!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">'
                                              '<!ENTITY e "&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;"><!ENTITY f "&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;">'
                                              '<!ENTITY g "&f;&f;&f;&f;&f;&f;&f;&f;&f;&f;">]>', 1)
                             .replace('<ssd:System name="', '<ssd:System name="&g;', 1), expect="refuse")
    ssd("external-entity", lambda t: t.replace("?>", '?><!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/hostname">]>', 1)
        .replace('<ssd:System name="', '<ssd:System name="&e;', 1), expect="refuse")


def _first_connection(text: str) -> str:
    start = text.index("<ssd:Connection ") if "<ssd:Connection " in text else text.index("<Connection ")
    end = text.index("/>", start) + 2
    return text[start:end]


def _retargeted_connection(text: str) -> str:
    c = _first_connection(text)
    import re
    m = re.search(r'startConnector="([^"]*)"', c)
    other = re.findall(r'startConnector="([^"]*)"', text)
    alt = next((o for o in other if o != m.group(1)), m.group(1))
    return c.replace(f'startConnector="{m.group(1)}"', f'startConnector="{alt}"')


def _first_connector(text: str) -> str:
    start = text.index("<ssd:Connector ")
    end = text.index("</ssd:Connector>", start) + len("</ssd:Connector>")
    if text.find("/>", start) < end and text.find("/>", start) < text.find(">", start) + 1:
        end = text.index("/>", start) + 2
    return text[start:end]


# -- 8. JSON with duplicate keys ----------------------------------------------------------------------------

def _duplicate_keys() -> None:
    def dup(name: str, fname: str, make: Callable[[Path, Path], str], argv_of: Callable[[Path, Path], list[str]]) -> None:
        def setup(d: Path, a: Path) -> Spec:
            argv = argv_of(d, a)
            write(d, fname, make(d, a))
            return Spec(argv, expect="refuse", keep=[fname], outputs=RUN_OUTPUTS)
        case(f"duplicate-key-{name}", "duplicate keys", setup, timeout=60)

    def doubled(text: str, key: str, value: str) -> str:
        """``text`` (a JSON object) with ``"key": value`` added again at its end."""
        return text.rstrip().rstrip("}") + f', "{key}": {value}}}\n'
    dup("harbor-name", "h.json", lambda d, a: doubled(PAPER.read_text(), "name", '"other"'),
        lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--harbor", "h.json", "--out", "o.csv"])
    dup("harbor-redundancy", "h.json", lambda d, a: doubled(PAPER.read_text(), "redundancy_distance", "0.1"),
        lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--harbor", "h.json", "--out", "o.csv"])
    dup("disturbance-speed", "w.json", lambda d, a: '{"current": {"speed": 0.01, "direction_deg": 0, "speed": 0.02}}',
        lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--disturbance", "w.json", "--out", "o.csv"])
    dup("disturbance-current", "w.json", lambda d, a: '{"current": {"speed": 0.01, "direction_deg": 0}, "current": {"speed": 0.02, '
                                                      '"direction_deg": 90}}',
        lambda d, a: ["simulate", "--case", "1", "--steps", "3", "--disturbance", "w.json", "--out", "o.csv"])
    dup("sidecar-case", "t.json", lambda d, a: (traj(d, a), doubled((d / "t.json").read_text(), "case", "2"))[1],
        lambda d, a: ["plot", "t.csv", "--out", "o"])
    dup("config-seed", "run/config.json", lambda d, a: (copy(a, "tiny", d, "run"), doubled((d / "run/config.json").read_text(), "seed", "7"))[1],
        lambda d, a: ["eval", "run", "--quiet"])
    dup("final-test", "so/td3-case1-seed0/final_test.json",  # the report reads it (export does not)
        lambda d, a: doubled((a / "sweep_out/td3-case1-seed0/final_test.json").read_text(), "actor", "{}"),
        lambda d, a: ["sweep", str(copy(a, "s.toml", d)), "--report", str(copy(a, "sweep_out", d, "so")), "--out", "o.md"])
    dup("current-field", "f.json", lambda d, a: doubled((a / "field.json").read_text(), "x0", "1.0"),
        lambda d, a: ["fmu", "build", "--model", "environment", "--current-field", "f.json", "--out", "o"])

    def inline(d: Path, a: Path) -> Spec:
        return Spec(["simulate", "--case", "1", "--steps", "3", "--out", "o.csv", "--disturbance",
                     '{"current": {"speed": 0.01, "direction_deg": 0, "direction_deg": 180}}'], expect="refuse")
    case("duplicate-key-disturbance-flag-text", "duplicate keys", inline)

    def gym(d: Path, a: Path) -> Spec:
        from fmu.errors import UserError

        def call() -> None:
            import gymnasium

            import rlfd  # noqa: F401
            gymnasium.make("USVBerthing-v0", backend="twin", disturbance='{"current": {"speed": 0.01, "speed": 0.5, "direction_deg": 0}}')
        return Spec(call=call, expect="refuse", errors=(UserError,))
    case("duplicate-key-gym-disturbance", "duplicate keys", gym)

    def model_zip(d: Path, a: Path) -> Spec:
        import zipfile

        from fmu.errors import UserError
        from rlfd.api import Model
        config = doubled((a / "tiny/config.json").read_text(), "algo", '"sgac"')
        with zipfile.ZipFile(d / "m.zip", "w") as z:
            z.writestr("config.json", config)
            z.writestr("checkpoints/last.pt", (a / "tiny/checkpoints/last.pt").read_bytes())
        return Spec(call=lambda: Model.load(d / "m.zip"), expect="refuse", errors=(UserError,))
    case("duplicate-key-model-zip-config", "duplicate keys", model_zip)


# -- 9. long but valid inputs ----------------------------------------------------------------------------------

def _long_inputs() -> None:
    def long_case(name: str, make: Callable[[Path, Path], list[str]], outputs: list[str], seconds: float) -> None:
        def setup(d: Path, a: Path) -> Spec:
            argv = make(d, a)

            def timed(folder: Path) -> list[str]:
                from rlfd.cli import main
                import contextlib
                import io
                start = time.time()
                with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
                    status = main(list(argv))
                took = time.time() - start
                if status != 0:
                    return [f"wrong exit: {status}: {err.getvalue().strip()[-300:]}"]
                if took > seconds:
                    return [f"hang: took {took:.0f} s, more than {seconds:.0f} s"]
                return []
            return Spec(custom=timed)
        case(f"long-{name}", "long input", setup, timeout=seconds * 3)

    zero = "tau_u,tau_r\n" + "0,0\n" * 100_000
    small = "tau_u,tau_r\n" + "\n".join(f"{0.01 * ((i % 7) - 3):.3f},{0.02 * ((i % 5) - 2):.3f}" for i in range(100_000)) + "\n"
    long_case("actions-100k-rows-at-rest", lambda d, a: (write(d, "act.csv", zero), ["simulate", "--case", "1", "--steps", "100000",
                                                                                     "--actions", "act.csv", "--out", "o.csv"])[1],
              ["o.csv", "o.json"], 120)
    long_case("actions-100k-rows-dithering", lambda d, a: (write(d, "act.csv", small), ["simulate", "--case", "1", "--steps", "100000",
                                                                                        "--actions", "act.csv", "--out", "o.csv"])[1],
              ["o.csv", "o.json"], 120)
    long_case("actions-100k-rows-crlf", lambda d, a: (write(d, "act.csv", zero.replace("\n", "\r\n")),
                                                      ["simulate", "--case", "1", "--steps", "100000", "--actions", "act.csv",
                                                       "--out", "o.csv"])[1], ["o.csv", "o.json"], 120)

    def long_traj(d: Path, a: Path) -> None:
        _quiet(["simulate", "--case", "1", "--steps", "20000", "--actions", write(d, "act.csv", "tau_u,tau_r\n" + "0,0\n" * 20000),
                "--out", "t.csv"])
    long_case("plot-20k-row-trajectory", lambda d, a: (long_traj(d, a), ["plot", "t.csv", "--out", "o"])[1], ["o"], 120)
    long_case("view-html-20k-row-trajectory", lambda d, a: (long_traj(d, a), ["view", "t.csv", "--html", "o.html"])[1], ["o.html"], 120)
    long_case("view-video-20k-rows-fast", lambda d, a: (long_traj(d, a), ["view", "t.csv", "--video", "o.gif", "--speed", "2000"])[1],
              ["o.gif"], 120)

    def big_water(d: Path, a: Path) -> list[str]:
        import math
        n = 4000
        water = [[5 + 7 * math.cos(2 * math.pi * i / n), 3 + 4.5 * math.sin(2 * math.pi * i / n)] for i in range(n)]  # holds the berth
        data = paper(water=water)
        data.pop("approach")
        data["version"] = 2
        data["starts"] = {"1": {"X": 7.0, "Y": 3.0, "psi_deg": 180.0}}
        write(d, "h.json", json.dumps(data))
        return ["simulate", "--case", "1", "--steps", "200", "--harbor", "h.json", "--out", "o.csv"]
    long_case("harbour-4000-vertex-water", big_water, ["o.csv", "o.json"], 120)
    long_case("poses-file-2000-rows-status", lambda d, a: (write(d, "p.csv", "X,Y,psi_deg\n" + "8,4,180\n" * 2000),
                                                           ["robustness", str(copy(a, "tiny", d, "run")), "--out", "o", "--starts", "p.csv",
                                                            "--speeds", "0", "--directions", "1", "--quiet"])[1], ["o"], 240)
    long_case("sweep-status-5000-seeds", lambda d, a: (write(d, "s.toml", SWEEP_BASE.replace("seeds = [0]", "seeds = {start = 0, stop = 5000}")),
                                                       (d / "e").mkdir(), ["sweep", "s.toml", "--status", "e"])[2], [], 60)


# -- 10. SIGTERM and SIGINT while a command writes ---------------------------------------------------------------

def _signals() -> None:
    commands: dict[str, tuple[Callable[[Path, Path], Any], list[str], list[str]]] = {
        # name: (prepare, argv, the outputs that must be whole or absent)
        "simulate-long": (lambda d, a: write(d, "act.csv", "tau_u,tau_r\n" + "0,0\n" * 100_000),
                          ["simulate", "--case", "1", "--steps", "100000", "--actions", "act.csv", "--out", "o.csv"], ["o.csv", "o.json"]),
        "train": (lambda d, a: None, ["train", "--algo", "td3", "--case", "1", "--out", "r", *TINY[2:], "--episodes", "4"], ["r"]),
        "fmu-build": (lambda d, a: None, ["fmu", "build", "--no-cache", "--out", "o"], ["o"]),
        "export-system-ssp": (lambda d, a: copy(a, "sys", d, "s"), ["export-system", "s/closed_loop_fmus.ssd", "--format", "ssp", "--out", "o"],
                              ["o"]),
        "view-video": (lambda d, a: traj(d, a), ["view", "t.csv", "--video", "o.gif", "--speed", "2"], ["o.gif"]),
        "robustness": (lambda d, a: copy(a, "tiny", d, "run"), ["robustness", "run", "--out", "o", "--cases", "1,2,3", "--speeds", "0,0.1",
                                                                "--directions", "4", "--quiet"], ["o"]),
        "eval-traj": (lambda d, a: copy(a, "tiny", d, "run"), ["eval", "run", "--quiet", "--episodes", "20", "--traj-out", "o"], ["o"]),
        "sweep-report": (lambda d, a: (copy(a, "s.toml", d), copy(a, "sweep_out", d, "so")), ["sweep", "s.toml", "--report", "so",
                                                                                                "--out", "o.md"], ["o.md"]),
    }
    for name, (prepare, argv, outputs) in commands.items():
        for signum in (signal.SIGTERM, signal.SIGINT):
            for delay in (1.5, 4.0):
                def setup(d: Path, a: Path, prepare: Callable = prepare, argv: list[str] = argv, signum: int = signum,
                          delay: float = delay) -> Spec:
                    prepare(d, a)
                    return Spec(custom=lambda folder: _signalled(folder, argv, signum, delay))
                case(f"signal-{name}-{signal.Signals(signum).name}-{delay}s", "signal", setup, timeout=200)


def _signalled(folder: Path, argv: list[str], signum: int, delay: float) -> list[str]:
    """``berth argv`` sent ``signum`` after ``delay`` s: it ends 0 (done before the signal) or with one line
    (exit 130 or 2); it leaves no temporary, and what it made is whole or gone."""
    before = h4.snapshot(folder)
    p = h4._berth_process(argv, folder)
    time.sleep(delay)
    if p.poll() is None:
        os.killpg(p.pid, signum) if signum == signal.SIGINT else p.send_signal(signum)
    try:
        out, err = p.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        return ["hang: the command did not stop within 120 s of the signal"]
    text = err.decode("utf-8", "replace").strip()
    lines = [line for line in text.splitlines() if line.strip()]
    if "Traceback" in text:
        return ["traceback: " + " | ".join(lines[-2:])]
    # -SIGNUM: the signal came before main() installed its handler or after it returned (the interpreter's
    # start or shutdown, where Python restores the default action): the checks below still hold
    if p.returncode not in (0, 2, 130, -signum):
        return [f"wrong exit: {p.returncode}: {' | '.join(lines[-2:])}"]
    if p.returncode in (2, 130) and len(lines) != 1:
        return ["more than one stderr line: " + " | ".join(lines[:3])]
    after = h4.snapshot(folder)
    left = [k for k in after if (".tmp" in Path(k).name or Path(k).name.startswith(".")) and k not in before
            and not k.endswith((".lock", ".sweep")) and "/.sweep/" not in k]
    if left:
        return [f"output folder changed: temporaries left {left[:3]}"]
    if p.returncode != 0:
        changed = [k for k in set(before) | set(after) if before.get(k) != after.get(k)]
        if changed and not argv[0] == "train":  # a stopped training run keeps its last checkpoint (docs/reliability.md)
            return [f"output folder changed: {sorted(changed)[:4]}"]
    return []


# -- the assets: the fourth pass's, and a run whose actor is of another shape -------------------------------------

_FOURTH_ASSETS = h4.make_assets


def make_assets(base: Path) -> None:
    _FOURTH_ASSETS(base)
    from rlfd.cli import main
    a = base / "assets"
    os.chdir(a)
    assert main(["train", "--algo", "td3", "--case", "1", "--out", "drift", *DRIFT_TRAIN, "--observe-drift"]) == 0


_special_files()
_combos()
_chains()
_edited_runs()
_harbour_edges()
_sweeps()
_ssd_names()
_duplicate_keys()
_long_inputs()
_signals()
h4.make_assets = make_assets  # the workers and the asset step of h4.main use this pass's assets

if __name__ == "__main__":
    sys.exit(h4.main(__file__, "hostile_pass_5", __doc__))
