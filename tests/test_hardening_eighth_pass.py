"""Regression tests of the eighth hostile pass (experiments/hostile_pass_8.py): FMU builds that were not
byte-reproducible, a removed working folder misreported, a forked child removing its parent's FMU extraction,
a resume in an edited harbour file and an extended run's extra evaluation row (docs/reliability.md)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from fmu.files import scratch_folder
from rlfd.cli import main
from test_hardening_second import _berth, _refused

TINY = ["--algo", "td3", "--case", "1", "--seed", "0", "--backend", "twin", "--warmup-steps", "50", "--batch-size", "16",
        "--checkpoint-every", "1", "--eval-every", "2", "--quiet"]
HARBOR = Path(__file__).resolve().parent.parent / "fmu" / "harbor" / "harbors" / "paper.json"
FIRST_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the first date a zip member can carry
GONE = "the current folder no longer exists: cd into one that does"


def _ok(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    status, err = _berth(argv, capsys)
    assert status == 0, err
    return err


# -- 1. FMU builds: the same sources give the same bytes ----------------------------------------------------------

def _dates(path: Path) -> set[tuple[int, ...]]:
    with zipfile.ZipFile(path) as archive:
        return {info.date_time for info in archive.infolist()}


@pytest.mark.parametrize("epoch", [None, "1700000000"])
@pytest.mark.parametrize("model", [["--model", "vessel"], ["--model", "environment", "--fmi-version", "3"]])
def test_fmu_build_twice_gives_the_same_bytes(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch,
                                              epoch: str | None, model: list[str]) -> None:
    """fmpy's zip stored each file's mtime and ld based the win64 DLL on a hash of its path in a random scratch
    folder: two builds differed. Now every member is dated $SOURCE_DATE_EPOCH, else 1980-01-01."""
    if epoch is None:
        monkeypatch.delenv("SOURCE_DATE_EPOCH", raising=False)
    else:
        monkeypatch.setenv("SOURCE_DATE_EPOCH", epoch)
    builds = []
    for name in ("a", "b"):
        time.sleep(2.1 if builds else 0)  # a zip's dates have two seconds' resolution
        _ok(["fmu", "build", "--no-cache", "--out", str(tmp_path / name), *model], capsys)
        builds.append(next((tmp_path / name).glob("*.fmu")))
    assert builds[0].read_bytes() == builds[1].read_bytes()
    expected = FIRST_ZIP_DATE if epoch is None else time.gmtime(int(epoch))[:6]
    assert _dates(builds[0]) == {tuple(expected)}


def test_a_controller_export_twice_gives_the_same_bytes(tiny_run: Path, tmp_path: Path, capsys,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")  # before 1980: the zip's first date
    for name in ("a.fmu", "b.fmu"):
        time.sleep(2.1 if name == "b.fmu" else 0)
        _ok(["export", str(tiny_run), "--out", str(tmp_path / name)], capsys)
    assert (tmp_path / "a.fmu").read_bytes() == (tmp_path / "b.fmu").read_bytes()
    assert _dates(tmp_path / "a.fmu") == {FIRST_ZIP_DATE}


def test_write_zip_takes_nothing_from_the_files_but_their_bytes(tmp_path: Path) -> None:
    """Names in order, one date, fixed modes: files made at other times with other modes zip alike."""
    from fmu.archives import write_zip

    archives = []
    for k, (mode, mtime) in enumerate([(0o600, 1e9), (0o755, 2e9)]):
        folder = tmp_path / f"f{k}"
        (folder / "sub").mkdir(parents=True)
        for name in (["b.txt", "sub/a.c"] if k else ["sub/a.c", "b.txt"]):
            (folder / name).write_text(f"the text of {name}\n")
            os.chmod(folder / name, mode)
            os.utime(folder / name, (mtime, mtime))
        archives.append(tmp_path / f"{k}.zip")
        write_zip(archives[-1], [(p.relative_to(folder).as_posix() + ("/" if p.is_dir() else ""), p)
                                 for p in folder.rglob("*")])
    assert archives[0].read_bytes() == archives[1].read_bytes()
    with zipfile.ZipFile(archives[0]) as archive:
        assert archive.namelist() == ["b.txt", "sub/", "sub/a.c"]
        assert archive.read("sub/a.c") == b"the text of sub/a.c\n"
        assert {i.external_attr >> 16 & 0o777 for i in archive.infolist() if not i.is_dir()} == {0o644}


# -- 2. a working folder removed before berth starts ----------------------------------------------------------------

@pytest.mark.parametrize("argv", [["--help"], ["simulate", "--case", "1", "--steps", "3", "--out", "OUT/o.csv"],
                                  ["train", "--out", "OUT/run", "--episodes", "1", *TINY]])
def test_a_removed_working_folder_is_one_line(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch,
                                              argv: list[str]) -> None:
    """fmpy's os.getcwd() made simulate blame a healthy cached FMU; torch's MKL aborted train in a line of its own."""
    keep = tmp_path / "keep"
    keep.mkdir()
    gone = tmp_path / "gone"
    gone.mkdir()
    monkeypatch.chdir(gone)
    gone.rmdir()
    status, err = _berth([a.replace("OUT", str(keep)) for a in argv], capsys)
    assert (status, err.strip().splitlines()) == (2, [f"berth: error: {GONE}"])
    assert not any(keep.iterdir())


@pytest.mark.parametrize("how", ["module", "script"])
def test_a_removed_working_folder_is_one_line_by_either_entry_point(tmp_path: Path, how: str) -> None:
    script = Path(sys.executable).parent / "berth"
    if how == "script" and not script.is_file():
        pytest.skip("no berth console script beside this interpreter")
    command = [sys.executable, "-m", "rlfd.cli"] if how == "module" else [sys.executable, str(script)]
    gone = tmp_path / "gone"
    gone.mkdir()
    done = subprocess.run([*command, "eval", str(tmp_path / "run"), "--quiet"], cwd=gone, capture_output=True,
                          text=True, timeout=120, preexec_fn=lambda: os.rmdir(gone))
    assert (done.returncode, done.stderr.strip().splitlines()) == (2, [f"berth: error: {GONE}"])


# -- 3. fork: only the process that made a folder removes it ----------------------------------------------------------

def _in_a_child(action) -> int:
    """Run ``action()`` in a forked child that then ends at once; its exit status."""
    pid = os.fork()
    if pid == 0:
        try:
            action()
        finally:
            os._exit(0)
    return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])


def test_a_forked_child_leaves_the_parents_fmu_extraction(vessel_fmu_path: Path) -> None:
    """The FMU's weakref.finalize ran at the child's exit and removed the extracted binary from under the parent."""
    from fmu.fmi.instance import FMU

    fmu = FMU(vessel_fmu_path)
    assert _in_a_child(fmu._cleanup) == 0  # what the child's exit runs
    assert fmu.binary.is_file()
    fmu._cleanup()
    assert not fmu.unzip_dir.exists()


def test_a_forked_child_leaving_a_scratch_block_leaves_the_folder(tmp_path: Path) -> None:
    block = scratch_folder("eighth-", dir=tmp_path)
    folder = block.__enter__()
    assert _in_a_child(lambda: block.__exit__(None, None, None)) == 0
    assert folder.is_dir()
    block.__exit__(None, None, None)
    assert not folder.exists()


def test_a_forked_child_that_ends_normally_leaves_the_parents_fmu_usable(vessel_fmu_path: Path, tmp_path: Path) -> None:
    script = tmp_path / "fork.py"
    script.write_text(
        "import os, sys, numpy as np\nfrom fmu.fmi.instance import FMU\nfrom fmu.fmi.runtime import FMUInstance\n"
        "fmu = FMU(sys.argv[1])\ninst = FMUInstance(fmu); inst.setup()\n"
        "pid = os.fork()\nif pid == 0:\n    inst.do_step(0.0, 1.0); sys.exit(0)\n"
        "os.waitpid(pid, 0)\nother = FMUInstance(fmu); other.setup(); other.do_step(0.0, 1.0); print('ok')\n")
    done = subprocess.run([sys.executable, str(script), str(vessel_fmu_path)], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "TMPDIR": str(tmp_path)})
    assert (done.returncode, done.stdout.strip()) == (0, "ok"), done.stderr[-600:]


# -- 4. a resume, an eval, an export in an edited harbour file ------------------------------------------------------------

def _run_in_harbor(tmp_path: Path, capsys, episodes: int = 2) -> tuple[Path, Path]:
    harbor = tmp_path / "h.json"
    shutil.copy(HARBOR, harbor)
    run = tmp_path / "run"
    _ok(["train", "--out", str(run), "--harbor", str(harbor), "--episodes", str(episodes), *TINY], capsys)
    return run, harbor


def _edit(harbor: Path) -> None:
    text = harbor.read_text()
    assert '"redundancy_distance": 0.5' in text
    harbor.write_text(text.replace('"redundancy_distance": 0.5', '"redundancy_distance": 0.4'))


def test_a_resume_in_an_edited_harbour_file_is_one_line(tmp_path: Path, capsys) -> None:
    """config.json kept only the harbour's path: the resume went on in another harbour without a word."""
    run, harbor = _run_in_harbor(tmp_path, capsys)
    _edit(harbor)
    line = _refused(["train", "--out", str(run), "--harbor", str(harbor), "--resume", "--episodes", "3", *TINY],
                    tmp_path, capsys, "--harbor: ")
    assert f"{harbor} changed since the run started (its content differs from the run's)" in line


@pytest.mark.parametrize("command", ["eval", "export"])
def test_eval_and_export_refuse_a_run_whose_harbour_file_changed(tmp_path: Path, capsys, command: str) -> None:
    run, harbor = _run_in_harbor(tmp_path, capsys)
    _edit(harbor)
    argv = ["eval", str(run), "--quiet"] if command == "eval" else ["export", str(run), "--out", str(tmp_path / "c.fmu")]
    line = _refused(argv, tmp_path, capsys, "changed since the run started")
    assert line.startswith(f"berth {command}: error: {run / 'config.json'}: {harbor} changed"), line


def test_the_same_harbour_written_otherwise_resumes(tmp_path: Path, capsys) -> None:
    """The digest is of what the harbour describes, not of the file's bytes."""
    run, harbor = _run_in_harbor(tmp_path, capsys)
    harbor.write_text(json.dumps(json.loads(harbor.read_text()), indent=7, sort_keys=True))
    _ok(["train", "--out", str(run), "--harbor", str(harbor), "--resume", "--episodes", "3", *TINY], capsys)
    _ok(["eval", str(run), "--quiet"], capsys)


def test_a_run_from_before_the_digest_resumes_evaluates_and_exports_as_before(tmp_path: Path, capsys) -> None:
    run, harbor = _run_in_harbor(tmp_path, capsys)
    config = json.loads((run / "config.json").read_text())
    assert len(config.pop("harbor_sha256")) == 64
    (run / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    _edit(harbor)
    _ok(["eval", str(run), "--quiet"], capsys)
    _ok(["export", str(run), "--out", str(tmp_path / "c.onnx")], capsys)
    _ok(["train", "--out", str(run), "--harbor", str(harbor), "--resume", "--episodes", "3", *TINY], capsys)
    assert "harbor_sha256" not in json.loads((run / "config.json").read_text())  # an old run stays one


def test_a_sweeps_finished_run_in_an_edited_harbour_file_is_not_done(tmp_path: Path, capsys) -> None:
    shutil.copy(HARBOR, tmp_path / "h.json")
    (tmp_path / "s.toml").write_text(
        'algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\nharbors = ["h.json"]\n'
        'run_dir = "{algo}-seed{seed}"\n[settings]\nwarmup_steps = 50\nbatch_size = 16\ncheckpoint_every = 1\neval_every = 2\n')
    _ok(["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "out"), "--quiet", "--workers", "1"], capsys)
    _edit(tmp_path / "h.json")
    capsys.readouterr()
    assert main(["sweep", str(tmp_path / "s.toml"), "--status", str(tmp_path / "out")]) == 0
    table = capsys.readouterr().out
    assert "| failed |" in table and "changed since the run started" in table, table


# -- 5. an extended run has the rows of the unbroken one ---------------------------------------------------------------

def _table(path: Path) -> list[list[str]]:
    rows = [line.split(",") for line in path.read_text().splitlines()]
    return [row[:-1] for row in rows]  # less wall_time


def test_an_extended_run_has_the_evaluations_of_the_unbroken_one(tmp_path: Path, capsys) -> None:
    """Extending a 3-episode run to 4 kept episode 3's evaluation, off the eval_every grid: rows 2, 3, 4."""
    _ok(["train", "--out", str(tmp_path / "whole"), "--episodes", "4", *TINY], capsys)
    _ok(["train", "--out", str(tmp_path / "run"), "--episodes", "3", *TINY], capsys)
    _ok(["train", "--out", str(tmp_path / "run"), "--episodes", "4", "--resume", *TINY], capsys)
    for name in ("metrics.csv", "evaluations.csv"):
        assert _table(tmp_path / "run" / name) == _table(tmp_path / "whole" / name), name
    assert [r[0] for r in _table(tmp_path / "run" / "evaluations.csv")[1:]] == ["2", "4"]
    assert (tmp_path / "run" / "checkpoints" / "actor_ep00003.pt").is_file()  # the earlier end's actor stays
