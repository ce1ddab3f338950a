"""``berth train --fork-from``: a new run from another run's last checkpoint, with more episodes and a DAgger phase
not begun by then, is bit for bit the run trained with the fork's settings from episode 0 (docs/training.md,
"Forking a run"); anything else is refused in one line, the source never written."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from rlfd.cli import main
from rlfd.config import make_config
from rlfd.runs.checkpoint import LAST, load_checkpoint
from rlfd.training.fork import FORK_NOTE
from rlfd.training.train import train
from refusals import assert_one_line

BASE = dict(algo="sgac", backend="twin", warmup_steps=100, batch_size=32, eval_every=2, checkpoint_every=1,
            model_updates=5, seed=3)
FLAGS = ["train", "--algo", "sgac", "--case", "1", "--seed", "3", "--backend", "twin", "--warmup-steps", "100",
         "--batch-size", "32", "--eval-every", "2", "--checkpoint-every", "1", "--model-updates", "5", "--quiet"]
TD3 = {k: v for k, v in BASE.items() if k != "model_updates"} | {"algo": "td3"}  # TD3 has no model to update
TD3_FLAGS = [*FLAGS[:2], "td3", *FLAGS[3:FLAGS.index("--model-updates")], "--quiet"]


def rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as handle:
        return [r[:-1] for r in csv.reader(handle)]  # without wall_time


def digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".lock"}


def equal(x, y) -> bool:
    """Nested checkpoint values equal, tensors and arrays bit for bit."""
    if isinstance(x, dict):
        return isinstance(y, dict) and x.keys() == y.keys() and all(equal(x[k], y[k]) for k in x)
    if isinstance(x, (list, tuple)):
        return type(x) is type(y) and len(x) == len(y) and all(equal(a, b) for a, b in zip(x, y))
    if isinstance(x, torch.Tensor):
        return isinstance(y, torch.Tensor) and x.dtype == y.dtype and torch.equal(x, y)
    if isinstance(x, np.ndarray):
        return isinstance(y, np.ndarray) and np.array_equal(x, y)
    return x == y


def same_run(a: Path, b: Path) -> None:
    """Every row but the clock, every value of the last checkpoint but the clock, every snapshot's bytes, the
    final test."""
    for name in ("metrics.csv", "evaluations.csv"):
        assert rows(a / name) == rows(b / name), name
    ours, theirs = (load_checkpoint(r / LAST) for r in (a, b))
    for key in ours.keys() | theirs.keys():
        if key != "wall_time":
            assert equal(ours.get(key), theirs.get(key)), key
    snapshots = [{k: v for k, v in digests(r / "checkpoints").items() if k != Path(LAST).name} for r in (a, b)]
    assert snapshots[0] == snapshots[1]
    assert json.loads((a / "final_test.json").read_text())["actor"] == json.loads((b / "final_test.json").read_text())["actor"]


@pytest.mark.parametrize("dagger", [True, False], ids=["a DAgger phase after the checkpoint", "more episodes only"])
def test_a_fork_is_the_run_its_settings_train_from_episode_0_and_the_source_is_left_as_it_was(
        tmp_path: Path, capsys, dagger: bool) -> None:
    """The source ends at episode 3, off the evaluation grid (every 2): the fork drops that end's evaluation, as
    a run trained to 5 from the start never made it."""
    phase = dict(dagger_after=3, dagger_episodes=1, dagger_steps=40) if dagger else {}
    train(make_config(**BASE, episodes=5, **phase), tmp_path / "whole", progress=False)
    train(make_config(**BASE, episodes=3), tmp_path / "source", progress=False)
    before = digests(tmp_path / "source")
    extra = ["--dagger-after", "3", "--dagger-episodes", "1", "--dagger-steps", "40"] if dagger else []
    status = main([*FLAGS, "--episodes", "5", *extra, "--fork-from", str(tmp_path / "source"), "--out", str(tmp_path / "fork")])
    assert status == 0, capsys.readouterr().err
    same_run(tmp_path / "whole", tmp_path / "fork")
    fork = load_checkpoint(tmp_path / "fork" / LAST)["learner"]
    if dagger:
        whole = load_checkpoint(tmp_path / "whole" / LAST)["learner"]["dagger"]
        assert fork["dagger"]["fits"] == whole["fits"] == 2
        assert torch.equal(fork["dagger"]["labels"], whole["labels"])
    else:
        assert "dagger" not in fork
    assert digests(tmp_path / "source") == before
    note = json.loads((tmp_path / "fork" / FORK_NOTE).read_text())
    assert note["episode"] == 3 and note["settings"]["episodes"] == 5
    assert len(json.loads((tmp_path / "fork" / "provenance.json").read_text())) == 2  # the source's start, the fork's


def test_any_learner_forks_into_more_episodes(tmp_path: Path, capsys) -> None:
    train(make_config(**TD3, episodes=4), tmp_path / "whole", progress=False)
    train(make_config(**TD3, episodes=2), tmp_path / "source", progress=False)
    status = main([*TD3_FLAGS, "--episodes", "4", "--fork-from", str(tmp_path / "source"), "--out", str(tmp_path / "fork")])
    assert status == 0, capsys.readouterr().err
    same_run(tmp_path / "whole", tmp_path / "fork")


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("fork") / "source"
    train(make_config(**BASE, episodes=4, dagger_after=2, dagger_episodes=1, dagger_steps=10), run, progress=False)
    return run


@pytest.mark.parametrize("flags, says", [
    (["--episodes", "6", "--lr", "0.01"], "differs in lr"),
    (["--episodes", "4"], "already holds 4 episodes"),
    (["--episodes", "6", "--dagger-steps", "20"], "DAgger phase began after episode 2"),
], ids=["another setting", "no more episodes", "a phase already begun"])
def test_what_a_fork_cannot_change_is_refused_in_one_line_before_anything_is_written(
        source: Path, tmp_path: Path, capsys, flags: list[str], says: str) -> None:
    before = digests(source)
    status = main([*FLAGS, "--dagger-after", "2", "--dagger-episodes", "1", *flags, "--fork-from", str(source),
                   "--out", str(tmp_path / "fork")])
    assert_one_line(status, capsys.readouterr().err, says, unchanged=not (tmp_path / "fork").exists())
    assert digests(source) == before


def test_a_run_whose_phase_has_begun_forks_into_more_episodes_of_it(tmp_path: Path, capsys) -> None:
    """The same DAgger settings, the phase begun before the checkpoint: its labels, fits and generator go on."""
    phase = dict(dagger_after=2, dagger_episodes=1, dagger_steps=10)
    train(make_config(**BASE, episodes=6, **phase), tmp_path / "whole", progress=False)
    train(make_config(**BASE, episodes=4, **phase), tmp_path / "source", progress=False)
    status = main([*FLAGS, "--episodes", "6", "--dagger-after", "2", "--dagger-episodes", "1", "--dagger-steps", "10",
                   "--fork-from", str(tmp_path / "source"), "--out", str(tmp_path / "fork")])
    assert status == 0, capsys.readouterr().err
    same_run(tmp_path / "whole", tmp_path / "fork")
    assert load_checkpoint(tmp_path / "fork" / LAST)["learner"]["dagger"]["fits"] == 4


def test_another_learner_is_refused_by_name(source: Path, tmp_path: Path, capsys) -> None:
    flags = [*TD3_FLAGS, "--episodes", "6", "--fork-from", str(source), "--out", str(tmp_path / "fork")]
    assert_one_line(main(flags), capsys.readouterr().err, "is a sgac run", unchanged=not (tmp_path / "fork").exists())


def test_a_phase_that_would_have_begun_before_the_checkpoint_is_refused(tmp_path: Path, capsys) -> None:
    train(make_config(**BASE, episodes=4), tmp_path / "source", progress=False)
    status = main([*FLAGS, "--episodes", "6", "--dagger-after", "2", "--dagger-episodes", "1",
                   "--fork-from", str(tmp_path / "source"), "--out", str(tmp_path / "fork")])
    assert_one_line(status, capsys.readouterr().err, "would begin before the checkpoint's episode 4",
                    unchanged=not (tmp_path / "fork").exists())


def test_a_fork_goes_into_a_new_folder_from_a_run_with_a_checkpoint(source: Path, tmp_path: Path, capsys) -> None:
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    (tmp_path / "unstarted").mkdir()  # a run that died before its first checkpoint
    (tmp_path / "unstarted" / "config.json").write_bytes((source / "config.json").read_bytes())
    cases = [(["--fork-from", str(source), "--out", str(tmp_path / "full")], "not empty"),
             (["--fork-from", str(tmp_path / "nowhere"), "--out", str(tmp_path / "fork")], "no such file"),
             (["--fork-from", str(source), "--resume", "--out", str(tmp_path / "fork")], "give one of them"),
             (["--fork-from", str(source), "--out", str(source / "inside")], "inside the run directory"),
             (["--fork-from", str(source), "--out", str(tmp_path / "fork"), "--tensorboard", str(source / "config.json" / "tb")],
              "is not a directory"),
             (["--fork-from", str(tmp_path / "unstarted"), "--out", str(tmp_path / "fork")], "no checkpoint to fork from")]
    before = digests(source)
    for flags, says in cases:
        status = main([*FLAGS, "--episodes", "6", "--dagger-after", "2", "--dagger-episodes", "1", *flags])
        assert_one_line(status, capsys.readouterr().err, says,
                        unchanged=not (tmp_path / "fork").exists() and not (source / "inside").exists())
    assert digests(source) == before
    assert (tmp_path / "full" / "notes.txt").read_text() == "mine" and sorted(p.name for p in (tmp_path / "full").iterdir()) == ["notes.txt"]


def test_a_fork_logs_to_a_tensorboard_subfolder_of_its_own(source: Path, tmp_path: Path, monkeypatch) -> None:
    """A fork often shares the source's folder name (runs/a/sgac-seed10, runs/b/sgac-seed10): as a new run it
    takes the next RUNNAME_N, never the source's log."""
    import rlfd.training.train as training
    from rlfd.training.callbacks import BaseCallback

    (tmp_path / "tb" / "fork_1").mkdir(parents=True)  # the source's log, had it been named so
    chosen: list[Path] = []
    monkeypatch.setattr(training, "TensorBoard", lambda folder, evaluation: chosen.append(folder) or BaseCallback())
    cfg = make_config(**BASE, episodes=5, dagger_after=2, dagger_episodes=1, dagger_steps=10)
    train(cfg, tmp_path / "fork", progress=False, tensorboard=tmp_path / "tb", fork_from=source)
    assert chosen == [tmp_path / "tb" / "fork_2"]


def test_a_fork_that_cannot_be_written_leaves_nothing(source: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    import errno

    import rlfd.training.fork as fork

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(fork, "save_checkpoint", full)  # the last file the fork writes
    before = digests(source)
    status = main([*FLAGS, "--episodes", "6", "--dagger-after", "2", "--dagger-episodes", "1", "--dagger-steps", "10",
                   "--fork-from", str(source), "--out", str(tmp_path / "fork")])
    assert_one_line(status, capsys.readouterr().err, "cannot write the fork (No space left on device)",
                    unchanged=not (tmp_path / "fork").exists())
    assert digests(source) == before
