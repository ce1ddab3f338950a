"""Hardening of the run commands (issue 31): env settings, seeds, checkpoints, robustness, resume,
full disks and TensorBoard folders (docs/reliability.md). Each case is a user mistake or a damaged
file: one line, exit status 2, and the folder as it was (or, where a run is kept, resumable)."""

from __future__ import annotations

import errno
import io
import json
import math
import os
import shutil
from pathlib import Path

import gymnasium
import numpy as np
import pytest

from refusals import assert_one_line

import rlfd  # noqa: F401 (registers USVBerthing-v0)
from fmu.errors import UserError
from rlfd.cli import main
from rlfd.config import make_config
from rlfd.envs import BatchedBerthingEnv, BerthingEnv
from tests.test_bad_input import _snapshot

TINY = dict(algo="td3", case=1, episodes=2, seed=0, backend="twin", warmup_steps=50, batch_size=16,
            checkpoint_every=1, eval_every=2)
RANGE = '{"current": {"speed": [0, 0.025], "direction_deg": [0, 360]}}'
FIXED = '{"current": {"speed": 0.02, "direction_deg": 30}}'


def _no_space(*args: object, **kwargs: object) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _berth(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``berth argv`` in-process: (exit status, stderr)."""
    capsys.readouterr()
    try:
        status = main(argv)
    except SystemExit as exit_:
        status = exit_.code
    return status, capsys.readouterr().err


def _refused(argv: list[str], folder: Path, capsys: pytest.CaptureFixture[str], says: str) -> str:
    """``berth argv`` ends with exit 2, one line naming ``says``, and ``folder`` as it was."""
    before = _snapshot(folder)
    status, err = _berth(argv, capsys)
    return assert_one_line(status, err, says, _snapshot(folder) == before)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny td3 run and a tiny sgac run (twin backend, 2 episodes), trained once for the module."""
    from rlfd.training.train import train

    folder = tmp_path_factory.mktemp("runs")
    train(make_config(**TINY), folder / "td3", progress=False)
    train(make_config(**{**TINY, "algo": "sgac", "sequences": 2, "horizon": 2, "model_updates": 2, "cem_elites": 1}),
          folder / "sgac", progress=False)
    return folder


def _copy_run(runs: Path, name: str, into: Path) -> Path:
    return Path(shutil.copytree(runs / name, into / "run"))


# ---- 1. env settings are checked like flags ------------------------------------------------------

@pytest.mark.parametrize("settings, name", [
    (dict(governor_margin=math.nan, limit_handling="governor"), "governor_margin"),
    (dict(governor_margin=-2.0, limit_handling="governor"), "governor_margin"),
    (dict(governor_margin=math.inf), "governor_margin"),
    (dict(max_steps=-1), "max_steps"),
    (dict(max_steps=0), "max_steps"),
    (dict(max_steps=2.5), "max_steps"),
    (dict(limit_handling="sometimes"), "limit_handling"),
    (dict(governor_estimate="yes", limit_handling="governor"), "governor_estimate"),
    (dict(backend="warp"), "backend"),
])
def test_nonsense_env_settings_are_refused_naming_the_setting(settings: dict, name: str) -> None:
    settings = {"backend": "twin", **settings}
    for make in (lambda: gymnasium.make("USVBerthing-v0", **settings), lambda: BerthingEnv(**settings)):
        with pytest.raises(UserError, match=name) as caught:
            make()
        assert caught.value.field == name


@pytest.mark.parametrize("settings, name", [
    (dict(num_envs=2, governor_margin=math.nan, limit_handling="governor"), "governor_margin"),
    (dict(num_envs=2, governor_margin=-2.0, limit_handling="governor"), "governor_margin"),
    (dict(num_envs=0), "num_envs"),
    (dict(num_envs=2, limit_handling="terminate"), "limit_handling"),
])
def test_nonsense_batched_env_settings_are_refused_naming_the_setting(settings: dict, name: str) -> None:
    with pytest.raises(UserError, match=name):
        BatchedBerthingEnv(**settings)


def test_valid_env_settings_still_run() -> None:
    env = gymnasium.make("USVBerthing-v0", backend="twin", max_steps=2, limit_handling="governor", governor_margin=0.5)
    env.reset(seed=0)
    assert env.step([1.0, 1.0])[3] is False and env.step([1.0, 1.0])[3] is True
    assert np.isfinite(env.unwrapped.state).all()


# ---- 2. a negative seed with a disturbance spec ----------------------------------------------------

@pytest.mark.parametrize("spec", [RANGE, FIXED], ids=["range", "fixed"])
def test_a_negative_seed_with_a_disturbance_is_one_line(spec: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    _refused(["simulate", "--case", "1", "--disturbance", spec, "--seed", "-1", "--out", "o.csv"], tmp_path, capsys, "--seed")
    _refused(["train", "--algo", "td3", "--case", "1", "--episodes", "1", "--seed", "-1", "--backend", "twin", "--quiet",
              "--disturbance", spec, "--out", "r"], tmp_path, capsys, "--seed")


@pytest.mark.parametrize("spec", [RANGE, FIXED], ids=["range", "fixed"])
def test_eval_of_a_run_with_a_negative_seed_is_one_line(spec: str, runs: Path, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    run = _copy_run(runs, "td3", tmp_path)
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "seed": -1, "disturbance": spec}))
    _refused(["eval", "run", "--quiet"], tmp_path, capsys, "seed")
    _refused(["eval", "run", "--quiet", "--disturbance", spec], tmp_path, capsys, "seed")


# ---- 3.-5. checkpoints that are not this run's final actor ------------------------------------------

READERS = {"eval": ["eval", "run", "--quiet"], "export": ["export", "run", "--out", "c.onnx"],
           "robustness": ["robustness", "run", "--out", "rob", "--cases", "1", "--speeds", "0", "--directions", "1", "--quiet"]}


def _nan_weights(run: Path, runs: Path) -> None:
    import torch

    data = torch.load(run / "checkpoints" / "last.pt", weights_only=True)
    data["learner"]["actor"]["0.weight"][0, 0] = math.nan
    torch.save(data, run / "checkpoints" / "last.pt")


def _last_is_a_directory(run: Path, runs: Path | None = None) -> None:
    (run / "checkpoints" / "last.pt").unlink()
    (run / "checkpoints" / "last.pt").mkdir()


def _config_of(**changes: object):
    def change(run: Path, runs: Path) -> None:
        config = json.loads((run / "config.json").read_text())
        (run / "config.json").write_text(json.dumps({**config, **changes}))
    return change


DAMAGE = {  # damage: (the run it is done to, what is done, a word of the line)
    "last-pt-a-directory": ("td3", _last_is_a_directory, "not a file"),
    "nan-weights": ("td3", _nan_weights, "not finite"),
    "td3-checkpoint-in-an-sgac-run": ("sgac", lambda run, runs: shutil.copy(runs / "td3" / "checkpoints" / "last.pt",
                                                                            run / "checkpoints" / "last.pt"), "td3"),
    "config-says-td3": ("sgac", _config_of(algo="td3"), "td3"),
    "config-observes-the-drift": ("td3", _config_of(observe_drift=True), "observations"),
}


@pytest.mark.parametrize("reader", list(READERS))
@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_checkpoint_that_is_not_the_runs_actor_is_one_line(damage: str, reader: str, runs: Path, tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    algo, change, says = DAMAGE[damage]
    monkeypatch.chdir(tmp_path)
    change(_copy_run(runs, algo, tmp_path), runs)
    _refused(READERS[reader], tmp_path, capsys, says)


def test_resume_refuses_a_last_pt_that_is_a_directory_and_keeps_the_rows(runs: Path, tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    _last_is_a_directory(_copy_run(runs, "td3", tmp_path))
    argv = ["train", "--algo", "td3", "--case", "1", "--episodes", "2", "--seed", "0", "--backend", "twin", "--quiet",
            "--out", "run", "--resume"]
    _refused(argv, tmp_path, capsys, "not a file")


# ---- 4. berth robustness: the grid's size, a full disk ---------------------------------------------

def test_a_huge_robustness_grid_is_refused_at_once_with_its_count(runs: Path, tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    import time

    import rlfd.evaluation.evaluate

    def no_cell(*args: object, **kwargs: object) -> None:
        raise AssertionError("a cell ran")

    monkeypatch.chdir(tmp_path)
    _copy_run(runs, "td3", tmp_path)
    start = time.perf_counter()
    with monkeypatch.context() as patched:
        patched.setattr(rlfd.evaluation.evaluate, "run_episode", no_cell)  # refused before the first cell
        line = _refused(READERS["robustness"][:-3] + ["--directions", "1000000", "--quiet"], tmp_path, capsys, "--max-cells")
    assert "1,000,000 cells" in line and " h " in line and time.perf_counter() - start < 5
    _refused(READERS["robustness"][:-3] + ["--directions", "2", "--max-cells", "1", "--quiet"], tmp_path, capsys, "2 cells")
    status, err = _berth(READERS["robustness"][:-3] + ["--directions", "2", "--max-cells", "2", "--quiet"], capsys)
    assert status == 0, err
    assert len((tmp_path / "rob" / "cells.csv").read_text().splitlines()) == 3


@pytest.mark.parametrize("before", ["missing", "empty", "earlier-results"])
@pytest.mark.parametrize("full_at", ["summary", "figure"])
def test_robustness_on_a_full_disk_is_one_line_and_keeps_the_folder(before: str, full_at: str, runs: Path,
                                                                     tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    import matplotlib.figure

    import rlfd.evaluation.robustness

    monkeypatch.chdir(tmp_path)
    _copy_run(runs, "td3", tmp_path)
    if before == "empty":
        (tmp_path / "rob").mkdir()
    if before == "earlier-results":
        assert _berth(READERS["robustness"][:-2] + ["2", "--quiet"], capsys)[0] == 0
        assert len(list((tmp_path / "rob").iterdir())) == 3
    if full_at == "summary":
        monkeypatch.setattr(rlfd.evaluation.robustness, "atomic_write", _no_space)
    else:
        monkeypatch.setattr(matplotlib.figure.Figure, "savefig", _no_space)
    _refused(READERS["robustness"], tmp_path, capsys, "rob")


# ---- 5.-6. damaged run tables ----------------------------------------------------------------------

HEADER = "episode,steps,return,success,final_distance,lambda,wall_time\n"
RESUME = ["train", "--algo", "td3", "--case", "1", "--episodes", "2", "--seed", "0", "--backend", "twin", "--quiet",
          "--out", "run", "--resume"]


def test_export_skips_a_short_row_of_evaluations_csv(runs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    from rlfd.export.policy import load_run

    monkeypatch.chdir(tmp_path)
    run = _copy_run(runs, "td3", tmp_path)
    whole = "1," + (run / "evaluations.csv").read_text().splitlines()[1].split(",", 1)[1]
    (run / "evaluations.csv").write_text(HEADER + whole + "\n2,163")  # the last row cut short (a kill: no line end)
    for argv in (["export", "run", "--out", "c.onnx"], ["eval", "run", "--quiet"]):
        status, err = _berth(argv, capsys)
        assert status == 0 and err == "", err
    provenance = load_run(run).provenance
    assert provenance["test_episode"] == 1 and provenance["test_return"] == float(whole.split(",")[2])


@pytest.mark.parametrize("content", [b"\xff\xfe garbage \x00\x81", b"a,b\n1,2\n"], ids=["binary", "other-header"])
def test_export_refuses_an_evaluations_csv_that_is_not_a_run_table(content: bytes, runs: Path, tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    (_copy_run(runs, "td3", tmp_path) / "evaluations.csv").write_bytes(content)
    _refused(["export", "run", "--out", "c.onnx"], tmp_path, capsys, "evaluations.csv")


@pytest.mark.parametrize("damage", ["binary", "other-header", "directory"])
def test_resume_on_a_damaged_metrics_csv_is_one_line_and_writes_nothing(damage: str, runs: Path, tmp_path: Path,
                                                                        monkeypatch: pytest.MonkeyPatch,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    run = _copy_run(runs, "td3", tmp_path)
    (run / "metrics.csv").unlink()
    if damage == "directory":
        (run / "metrics.csv").mkdir()
    else:
        (run / "metrics.csv").write_bytes(b"\xe8\x00\xff" * 100 if damage == "binary" else b"x,y\n1,2\n")
    _refused(RESUME, tmp_path, capsys, "metrics.csv")


# ---- 7. a full disk inside torch's checkpoint writer -----------------------------------------------

class _FullDisk(io.RawIOBase):
    """A binary handle whose writes fail with ENOSPC after ``room`` bytes, as a full disk's do."""

    def __init__(self, room: int) -> None:
        self.room = room

    def writable(self) -> bool:
        return True

    def write(self, data: bytes) -> int:
        self.room -= len(data)
        if self.room < 0:
            _no_space()
        return len(data)


def test_a_full_disk_in_torchs_checkpoint_writer_is_the_one_resume_line(tmp_path: Path,
                                                                        monkeypatch: pytest.MonkeyPatch,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    import rlfd.runs.checkpoint
    from rlfd.training.train import train

    real, calls = rlfd.runs.checkpoint.atomic_write, []

    def full_at_the_second(path, content):  # the second checkpoint's bytes run out inside torch.save
        calls.append(path)
        if len(calls) == 2:
            content(_FullDisk(4096))
        return real(path, content)

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(rlfd.runs.checkpoint, "atomic_write", full_at_the_second)
    argv = ["train", "--algo", "td3", "--case", "1", "--episodes", "3", "--seed", "0", "--backend", "twin", "--quiet",
            "--warmup-steps", "50", "--batch-size", "16", "--checkpoint-every", "1", "--eval-every", "3", "--out", "run"]
    status, err = _berth(argv, capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "No space left" in err and "resume it" in err
    monkeypatch.setattr(rlfd.runs.checkpoint, "atomic_write", real)
    assert _berth(argv + ["--resume"], capsys)[0] == 0
    reference = train(make_config(**{**TINY, "episodes": 3, "eval_every": 3}), tmp_path / "reference", progress=False)
    strip = lambda p: [line.rsplit(",", 1)[0] for line in p.read_text().splitlines()]  # noqa: E731 (drop wall_time)
    assert strip(tmp_path / "run" / "metrics.csv") == strip(reference / "metrics.csv")


def test_other_errors_of_torchs_writer_are_not_taken_for_a_full_disk(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    import torch

    import rlfd.runs.checkpoint

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("something else")

    monkeypatch.setattr(torch, "save", broken)
    with pytest.raises(RuntimeError, match="something else"):
        rlfd.runs.checkpoint.save_checkpoint(tmp_path / "last.pt", {})
    assert list(tmp_path.iterdir()) == []


# ---- 8. a TensorBoard folder that cannot be written; a run that fails before its first checkpoint ----

TRAIN = ["train", "--algo", "td3", "--case", "1", "--episodes", "2", "--seed", "0", "--backend", "twin", "--quiet",
         "--warmup-steps", "50", "--batch-size", "16", "--out", "run"]


def test_a_tensorboard_folder_under_a_file_is_refused_before_the_run_directory(tmp_path: Path,
                                                                               monkeypatch: pytest.MonkeyPatch,
                                                                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    _refused(TRAIN + ["--tensorboard", "afile/tb"], tmp_path, capsys, "--tensorboard")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_tensorboard_folder_is_refused_before_the_run_directory(tmp_path: Path,
                                                                            monkeypatch: pytest.MonkeyPatch,
                                                                            capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ro").mkdir(mode=0o555)
    _refused(TRAIN + ["--tensorboard", "ro/tb"], tmp_path, capsys, "not writable")


@pytest.mark.parametrize("lock_only", [False, True], ids=["new-run-dir", "run-dir-with-its-lock"])
def test_a_run_that_fails_before_its_first_checkpoint_leaves_nothing(lock_only: bool, tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    import rlfd.runs.checkpoint
    from fmu.files import DirectoryLock

    monkeypatch.chdir(tmp_path)
    if lock_only:
        (tmp_path / "run").mkdir()
        DirectoryLock(tmp_path / "run").acquire().release()
    monkeypatch.setattr(rlfd.runs.checkpoint, "save_checkpoint", _no_space)  # the first checkpoint finds the disk full
    line = _refused(TRAIN, tmp_path, capsys, "No space left")
    assert "nothing is kept" in line and "last checkpoint" not in line
