"""The bad-input catalogue (docs/reliability.md): every case is a user mistake or a damaged file.

Each case runs ``berth`` in-process on files it prepares in a fresh folder and asserts what a user
is promised: exit status 2, exactly one line on stderr naming what is wrong, no traceback, and the
folder exactly as it was before (nothing written, nothing half-written, nothing touched). Grouped by
the reader that refuses it: harbour, SSP, FMU, actions, config, checkpoint, CLI.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from fmu.files import DirectoryLock
from rlfd.cli import main

ROOT = Path(__file__).resolve().parent.parent
PAPER = json.loads((ROOT / "examples" / "harbors" / "paper.json").read_text())
SSD = (ROOT / "examples" / "systems" / "vessel_harbor.ssd").read_text()
PRETRAINED = ROOT / "examples" / "pretrained" / "sgac-case1"
TRAIN = ["train", "--algo", "td3", "--case", "1", "--episodes", "2", "--seed", "0", "--backend", "twin", "--quiet"]


@dataclass(frozen=True)
class Case:
    group: str
    name: str
    prepare: Callable[[Path], list[str]]  # writes its inputs into the folder, returns berth's argv
    says: str = ""  # a word the one line must contain


# ---- helpers that write inputs ------------------------------------------------------------------

def _harbor(**changes: object) -> dict:
    d = json.loads(json.dumps(PAPER))
    for key, value in changes.items():
        d[key] = value
    return d


def _write(folder: Path, name: str, content: str | bytes) -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


def harbor_case(name: str, content: str | bytes | dict, says: str = "", case: str = "1") -> Case:
    def prepare(folder: Path) -> list[str]:
        text = json.dumps(content) if isinstance(content, dict) else content
        _write(folder, "h.json", text)
        return ["simulate", "--case", case, "--harbor", "h.json", "--out", "o.csv"]
    return Case("harbour", name, prepare, says)


def ssd_case(name: str, content: str | bytes, says: str = "") -> Case:
    def prepare(folder: Path) -> list[str]:
        shutil.copy(ROOT / "examples" / "harbors" / "paper.json", folder / "paper.json")
        _write(folder, "s.ssd", content)
        return ["simulate", "--system", "s.ssd", "--out", "o.csv"]
    return Case("ssp", name, prepare, says)


def actions_case(name: str, content: str | bytes, says: str = "") -> Case:
    def prepare(folder: Path) -> list[str]:
        _write(folder, "a.csv", content)
        return ["simulate", "--case", "1", "--actions", "a.csv", "--out", "o.csv"]
    return Case("actions", name, prepare, says)


def _run_dir(folder: Path, config: dict | str | bytes | None = None, last: bytes | None = None) -> Path:
    run = folder / "run"
    (run / "checkpoints").mkdir(parents=True)
    if config is None:
        config = json.loads((PRETRAINED / "config.json").read_text())
    _write(run, "config.json", json.dumps(config) if isinstance(config, dict) else config)
    if last is not None:
        _write(run, "checkpoints/last.pt", last)
    return run


def config_case(name: str, change: dict | str | bytes, says: str = "") -> Case:
    def prepare(folder: Path) -> list[str]:
        config = json.loads((PRETRAINED / "config.json").read_text())
        if isinstance(change, dict):
            config.update(change)
            _run_dir(folder, config)
        else:
            _run_dir(folder, change)
        return ["eval", "run", "--episodes", "1"]
    return Case("config", name, prepare, says)


def checkpoint_case(name: str, last: bytes | Callable[[Path], None], says: str = "", command: str = "eval") -> Case:
    def prepare(folder: Path) -> list[str]:
        run = _run_dir(folder, last=last if isinstance(last, bytes) else None)
        if callable(last):
            last(run)
        return ["eval", "run", "--episodes", "1"] if command == "eval" else ["export", "run", "--out", "c.fmu"]
    return Case("checkpoint", name, prepare, says)


def cli_case(name: str, argv: list[str], says: str = "", prepare_folder: Callable[[Path], None] | None = None) -> Case:
    def prepare(folder: Path) -> list[str]:
        if prepare_folder is not None:
            prepare_folder(folder)
        return argv
    return Case("cli", name, prepare, says)


def _torch_bytes(obj: object) -> bytes:
    import io

    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def _pickle_bytes() -> bytes:
    import pickle

    return pickle.dumps({"format": "usv-berthing-checkpoint", "x": [1, 2, 3]})


def _fmu_case(name: str, make: Callable[[Path, Path], None], says: str = "") -> Case:
    """A damaged copy of the vessel FMU as the vessel of a system (or, as it is, given as a controller)."""
    def prepare(folder: Path) -> list[str]:
        from fmu.fmi.models import build_vessel_fmu

        make(Path(build_vessel_fmu()), folder / "c.fmu")
        if name == "vessel-as-controller":
            return ["simulate", "--case", "1", "--controller", "c.fmu", "--out", "o.csv"]
        _write(folder, "s.ssd", SSD.replace('source="usv-berthing:vessel"', 'source="c.fmu"'))
        return ["simulate", "--system", "s.ssd", "--out", "o.csv"]
    return Case("fmu", name, prepare, says)


def _rezip(source: Path, target: Path, change: Callable[[str, bytes], bytes | None]) -> None:
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w") as zout:
        for item in zin.infolist():
            data = change(item.filename, zin.read(item.filename))
            if data is not None:
                zout.writestr(item.filename, data)


def _deep(n: int) -> str:
    return "[" * n + "]" * n


SQUARE = [[0, 0], [10, 0], [10, 6], [0, 6]]
MANY = [[10 * (i / 200_001), 0.0] for i in range(200_001)] + [[5.0, 6.0]]

CASES: list[Case] = [
    # ---- harbour files
    harbor_case("non-utf8", b'{"name": "caf\xe9"}', "UTF-8"),
    harbor_case("not-json", "{ this is not json", "not JSON"),
    harbor_case("a-list", "[1, 2, 3]", "object"),
    harbor_case("nan-literal", json.dumps(PAPER).replace('"redundancy_distance": 0.5', '"redundancy_distance": NaN'), "NaN"),
    harbor_case("infinity-literal", json.dumps(PAPER).replace('"redundancy_distance": 0.5', '"redundancy_distance": Infinity'), "Infinity"),
    harbor_case("float-overflow", json.dumps(PAPER).replace('"redundancy_distance": 0.5', '"redundancy_distance": 1e400'), "overflow"),
    harbor_case("huge-integer", json.dumps(PAPER).replace('"redundancy_distance": 0.5', '"redundancy_distance": 1' + "0" * 400), "digits"),
    harbor_case("deep-nesting", '{"water": ' + _deep(100_000) + "}", "nested"),
    harbor_case("version-true", _harbor(version=True), "version"),
    harbor_case("version-float", _harbor(version=1.0), "version"),
    harbor_case("version-4", _harbor(version=4), "version"),
    harbor_case("approach-in-version-2", _harbor(version=2), "version 3"),
    harbor_case("limits-in-version-1", _harbor(version=1, limits={"yaw_rate_deg_s": 5}), "version 2"),
    harbor_case("limit-zero", _harbor(limits={"yaw_rate_deg_s": 0}), "limits.yaw_rate_deg_s"),
    harbor_case("environment-bad-key", _harbor(environment={"current": {"knots": 1}}), "current.knots"),
    harbor_case("wrong-format", _harbor(format="something-else"), "format"),
    harbor_case("start-key-leading-zeros", _harbor(starts={"00001": {"X": 9, "Y": 5, "psi_deg": 270}}), "starts"),
    harbor_case("start-key-arabic-indic-digit", _harbor(starts={"\u0663": {"X": 9, "Y": 5, "psi_deg": 270}}), "starts"),
    harbor_case("start-key-zero", _harbor(starts={"0": {"X": 9, "Y": 5, "psi_deg": 270}}), "starts"),
    harbor_case("coordinate-1e308", _harbor(water=[[0, 0], [1e308, 0], [1e308, 6], [0, 6]]), "limit"),
    harbor_case("too-many-vertices", _harbor(water=MANY), "vertices"),
    harbor_case("two-vertices", _harbor(water=[[0, 0], [10, 0]]), "vertices"),
    harbor_case("self-intersecting", _harbor(water=[[0, 0], [10, 0], [10, 6], [6, -2], [0, 6]]), "itself"),
    harbor_case("obstacle-outside", _harbor(obstacles=[{"name": "x", "kind": "pier", "polygon": [[20, 20], [21, 20], [21, 21]]}]), "inside"),
    harbor_case("duplicate-obstacle", _harbor(obstacles=[
        {"name": "a", "kind": "pier", "polygon": [[4, 2], [5, 2], [5, 3]]},
        {"name": "a", "kind": "pier", "polygon": [[6, 2], [7, 2], [7, 3]]}]), "twice"),
    harbor_case("unknown-key", _harbor(colour="blue"), "unknown key"),
    harbor_case("negative-redundancy", _harbor(redundancy_distance=-1), "redundancy_distance"),
    harbor_case("no-such-case", PAPER, "case 4", case="4"),
    harbor_case("start-outside-water", _harbor(starts={"1": {"X": 50, "Y": 5, "psi_deg": 270}}), "outside"),
    Case("harbour", "directory", lambda f: ((f / "h.json").mkdir(), ["simulate", "--case", "1", "--harbor", "h.json", "--out", "o.csv"])[1], "directory"),
    Case("harbour", "missing", lambda f: ["simulate", "--case", "1", "--harbor", "none.json", "--out", "o.csv"], "no such"),

    # ---- SSP systems
    ssd_case("non-utf8", SSD.encode().replace(b'name="', b'name="\xe9', 1), "XML"),
    ssd_case("not-xml", "this is not <xml", "XML"),
    ssd_case("tiny-step", SSD.replace('stepSize="1.0"', 'stepSize="5e-324"'), "stepSize"),
    ssd_case("huge-stop-time", SSD.replace('stopTime="150"', 'stopTime="1e308"'), "stopTime"),
    ssd_case("nan-stop-time", SSD.replace('stopTime="150"', 'stopTime="NaN"'), "stopTime"),
    ssd_case("huge-hull", SSD.replace('kind="harbor-layer"', 'kind="harbor-layer" length="1e300"'), "length"),
    ssd_case("xxe", '<?xml version="1.0"?><!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/passwd">]>'
             '<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
             'version="1.0" name="&e;"><ssd:System name="s"/></ssd:SystemStructureDescription>', ""),
    ssd_case("missing-fmu", SSD.replace('source="usv-berthing:vessel"', 'source="nothere.fmu"'), "not found"),
    ssd_case("wrong-root", "<a/>", "root element"),
    Case("ssp", "missing", lambda f: ["simulate", "--system", "none.ssd", "--out", "o.csv"], "no such"),

    # ---- FMUs
    _fmu_case("not-a-zip", lambda src, dst: dst.write_bytes(b"not a zip at all"), "c.fmu"),
    _fmu_case("damaged-binary", lambda src, dst: _rezip(src, dst, lambda n, d: b"\x7fELF garbage" if n.endswith(".so") else d), "binary"),
    _fmu_case("no-binary", lambda src, dst: _rezip(src, dst, lambda n, d: None if n.endswith(".so") else d), "binary"),
    _fmu_case("no-model-description", lambda src, dst: _rezip(src, dst, lambda n, d: None if n == "modelDescription.xml" else d), "c.fmu"),
    _fmu_case("vessel-as-controller", lambda src, dst: shutil.copy(src, dst), "controller"),
    Case("fmu", "missing", lambda f: ["simulate", "--case", "1", "--controller", "none.fmu", "--out", "o.csv"], "none.fmu"),

    # ---- action files
    actions_case("non-utf8", b"tau_u,tau_r\n0.5,\xff\n", "a.csv"),
    actions_case("wrong-header", "thrust,rudder\n0.5,0.1\n", "header"),
    actions_case("nan", "tau_u,tau_r\nnan,0.1\n", "within"),
    actions_case("out-of-range", "tau_u,tau_r\n2.0,0.1\n", "within"),
    actions_case("three-columns", "tau_u,tau_r\n0.5,0.1,0.2\n", "2 values"),
    actions_case("empty", "", "header"),
    actions_case("no-rows", "tau_u,tau_r\n", "no action rows"),

    # ---- config.json of a run
    config_case("lr-infinity-literal", '{"lr": Infinity}', "Infinity"),
    config_case("lr-overflow", '{"lr": 1e400}', "overflow"),
    config_case("batch-size-float", {"batch_size": 2.5}, "batch_size"),
    config_case("harbor-number", {"harbor": 5}, "harbor"),
    config_case("case-string", {"case": "1"}, "case"),
    config_case("unknown-field", {"colour": "blue"}, "colour"),
    config_case("non-utf8", b'{"lr": "\xff"}', "UTF-8"),
    config_case("a-list", "[1, 2]", "object"),
    config_case("deep-nesting", '{"lr": ' + _deep(100_000) + "}", "nested"),
    config_case("termination-penalty-nan", '{"termination_penalty": NaN}', "NaN"),

    # ---- checkpoints
    checkpoint_case("garbage", b"this is not a checkpoint", "corrupt"),
    checkpoint_case("plain-pickle", _pickle_bytes(), "corrupt"),
    checkpoint_case("a-list", _torch_bytes([1, 2, 3]), "dict"),
    checkpoint_case("no-format-tag", _torch_bytes({"learner": {}}), "format"),
    checkpoint_case("snapshot-garbage", lambda run: _write(run, "checkpoints/actor_ep00050.pt", b"garbage"), "corrupt"),
    checkpoint_case("no-checkpoint", lambda run: None, "checkpoint"),
    checkpoint_case("export-garbage", b"garbage", "corrupt", command="export"),
    Case("checkpoint", "no-run-dir", lambda f: ["eval", "nothere", "--episodes", "1"], "nothere"),

    # ---- command line
    cli_case("lr-inf", TRAIN + ["--lr", "inf", "--out", "r"], "--lr"),
    cli_case("termination-penalty-nan", TRAIN + ["--termination-penalty", "nan", "--out", "r"], "--termination-penalty"),
    cli_case("target-noise-nan", TRAIN + ["--target-noise", "nan", "--out", "r"], "--target-noise"),
    cli_case("seed-negative", TRAIN + ["--seed", "-1", "--out", "r"], "--seed"),
    cli_case("episodes-zero", TRAIN + ["--episodes", "0", "--out", "r"], "--episodes"),
    cli_case("disturbance-negative", TRAIN + ["--disturbance", '{"current": {"speed": -1}}', "--out", "r"], "--disturbance"),
    cli_case("disturbance-not-json", ["eval", "run", "--disturbance", "{current"], "--disturbance",
             lambda f: _run_dir(f, last=None)),
    cli_case("buffer-too-large", TRAIN + ["--buffer-size", str(10**12), "--out", "r"], "--buffer-size"),
    cli_case("unknown-algo", ["train", "--algo", "ppo", "--case", "1", "--episodes", "1", "--seed", "0", "--out", "r"], "--algo"),
    cli_case("out-not-empty", TRAIN + ["--out", "r"], "not empty", lambda f: _write(f, "r/notes.txt", "mine")),
    cli_case("out-is-a-file", TRAIN + ["--out", "r"], "not a directory", lambda f: _write(f, "r", "a file")),
    cli_case("resume-nothing", TRAIN + ["--out", "r", "--resume"], "nothing to resume"),
    cli_case("resume-other-settings", TRAIN + ["--out", "run", "--resume", "--gamma", "0.5"], "differs",
             lambda f: _run_dir(f, {**json.loads((PRETRAINED / "config.json").read_text()), "backend": "twin", "algo": "td3",
                                    "episodes": 2})),
    cli_case("run-locked", TRAIN + ["--out", "r", "--resume"], "another process",
             lambda f: (_run_dir(f, {**json.loads((PRETRAINED / "config.json").read_text()), "backend": "twin",
                                     "algo": "td3", "episodes": 2}).rename(f / "r"), _hold_lock(f / "r"))),
    cli_case("simulate-out-json", ["simulate", "--case", "1", "--out", "t.json"], "CSV"),
    cli_case("simulate-sidecar-is-dir", ["simulate", "--case", "1", "--out", "t.csv"], "directory", lambda f: (f / "t.json").mkdir()),
    cli_case("simulate-steps-huge", ["simulate", "--case", "1", "--steps", str(10**7), "--out", "t.csv"], "--steps"),
    cli_case("simulate-out-under-a-file", ["simulate", "--case", "1", "--out", "f/t.csv"], "not a directory", lambda f: _write(f, "f", "x")),
    cli_case("export-format", ["export", "run", "--out", "c.fmu", "--format", "zip"], "--format"),
    cli_case("unknown-command", ["fly"], "fly"),
]

_LOCKS: list[DirectoryLock] = []


def _hold_lock(folder: Path) -> None:
    _LOCKS.append(DirectoryLock(folder).acquire())


def _snapshot(folder: Path) -> dict[str, str]:
    state = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        state[rel] = "dir" if path.is_dir() else hashlib.sha256(path.read_bytes()).hexdigest()
    return state


@pytest.mark.parametrize("case", CASES, ids=[f"{c.group}-{c.name}" for c in CASES])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(case: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    argv = case.prepare(tmp_path)
    before = _snapshot(tmp_path)
    capsys.readouterr()
    try:
        status = main(argv)
    except SystemExit as exit_:  # argparse's usage errors
        status = exit_.code
    finally:
        while _LOCKS:
            _LOCKS.pop().release()
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert status == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert case.says.lower() in lines[0].lower(), lines[0]
    assert _snapshot(tmp_path) == before, "the folder changed"


def test_the_catalogue_covers_every_reader() -> None:
    groups = {c.group for c in CASES}
    assert groups == {"harbour", "ssp", "fmu", "actions", "config", "checkpoint", "cli"}
    assert len(CASES) >= 60
