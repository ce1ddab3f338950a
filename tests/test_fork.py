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


# ---- a source (or a resumed run) that does not fit its checkpoint: refused as the fork's or the resume's ----

ROOT = Path(__file__).resolve().parent.parent
PAPER_FILE = ROOT / "fmu" / "harbor" / "harbors" / "paper.json"


@pytest.fixture(scope="module")
def plain(tmp_path_factory) -> Path:
    """A source of 3 episodes in the default harbour (config.json: harbor null), its end off the evaluation grid."""
    run = tmp_path_factory.mktemp("plain") / "source"
    train(make_config(**BASE, episodes=3), run, progress=False)
    return run


def _go(how: str, run: Path, tmp_path: Path, extra: list[str] = ()) -> int:
    """``berth train`` forking ``run`` into tmp_path/fork, or resuming it: to 4 episodes, one past its checkpoint,
    so that both write a checkpoint and a config of their own."""
    where = ["--fork-from", str(run), "--out", str(tmp_path / "fork")] if how == "fork" else ["--out", str(run), "--resume"]
    where = ["--episodes", "4", *where]
    return main([*FLAGS, *where, *extra])


def _copy(plain: Path, tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(plain, tmp_path / "copy", ignore=shutil.ignore_patterns(".lock")))


def _cut_in_row_2(text: str) -> str:
    """head -c: episode 3's row gone, episode 2's cut inside its last value (what remains parses as a row)."""
    return text[:text.index("\r\n3,") - 2]


def _rows_1_2(text: str) -> str:
    return text[:text.index("\r\n3,") + 2]


@pytest.mark.parametrize("how", ["fork", "resume"])
@pytest.mark.parametrize("table, damage, says", [
    ("metrics.csv", _cut_in_row_2, "cut short: line 3 (episode 2) has no line end, though it was written whole before "
     "the checkpoint of episode 3"),
    ("evaluations.csv", lambda text: text[:-5], "cut short: line 3 (episode 3) has no line end"),
    ("metrics.csv", _rows_1_2, "cut short: its rows end at episode 2, though they reached episode 3 before the checkpoint"),
    ("metrics.csv", None, "missing, though its rows reached episode 3 before the checkpoint of episode 3"),
    ("evaluations.csv", lambda text: text.splitlines(keepends=True)[0],
     "cut short: its rows end at episode 0, though they reached episode 2 before the checkpoint of episode 3"),
], ids=["a row cut inside", "the checkpoint's evaluation cut", "rows lost whole", "no file", "evaluations lost"])
def test_a_table_cut_short_before_the_checkpoint_is_refused_before_anything_is_written(
        plain: Path, tmp_path: Path, capsys, how: str, table: str, damage, says: str) -> None:
    """The fork (and a resume) kept the rows up to the checkpoint that were left: metrics.csv held episodes 1, 2, 4,
    5, episode 2's clock cut, and the next resume of it was refused."""
    run = _copy(plain, tmp_path)
    if damage is None:
        (run / table).unlink()
    else:
        (run / table).write_bytes(damage((run / table).read_bytes().decode()).encode())
    before = digests(run)
    line = assert_one_line(_go(how, run, tmp_path), capsys.readouterr().err, f"{run / table}: {says}",
                           unchanged=not (tmp_path / "fork").exists() and digests(run) == before)
    advice = "the source's table is damaged, so it cannot be forked" if how == "fork" else "restore it from a copy"
    assert advice in line and ("--fork-from: " in line) == (how == "fork")


@pytest.mark.parametrize("how", ["fork", "resume"])
def test_a_row_cut_after_the_checkpoint_is_left_behind_as_before(plain: Path, tmp_path: Path, capsys, how: str) -> None:
    run = _copy(plain, tmp_path)
    with (run / "metrics.csv").open("ab") as handle:
        handle.write(b"4,2")  # a kill inside the next episode's row
    assert _go(how, run, tmp_path) == 0, capsys.readouterr().err
    episodes = [r[0] for r in rows((tmp_path / "fork" if how == "fork" else run) / "metrics.csv")[1:]]
    assert episodes == ["1", "2", "3", "4"]


@pytest.mark.parametrize("damage", [lambda text: text.replace("\r\n2,", "\r\n2\0,"), lambda text: "a,b\r\n1,2\r\n", None],
                         ids=["a NUL in a row", "another header", "a link to nothing"])
def test_a_damaged_table_of_a_source_is_the_sources_and_not_to_be_moved(plain: Path, tmp_path: Path, capsys,
                                                                         damage) -> None:
    """The source is read, never written: "move the file away" was advice about a folder the fork may not touch."""
    run = _copy(plain, tmp_path)
    if damage is None:
        (run / "metrics.csv").unlink()
        (run / "metrics.csv").symlink_to("../gone.csv")
    else:
        (run / "metrics.csv").write_bytes(damage((run / "metrics.csv").read_bytes().decode()).encode())
    line = assert_one_line(_go("fork", run, tmp_path), capsys.readouterr().err,
                           "the source's table is damaged, so it cannot be forked", unchanged=not (tmp_path / "fork").exists())
    assert f"{run / 'metrics.csv'}: " in line and "move" not in line and "remove" not in line


@pytest.mark.parametrize("how", ["fork", "resume"])
@pytest.mark.parametrize("harbor", ["paper", str(PAPER_FILE), "fmu/harbor/harbors/paper.json"],
                         ids=["its name", "its file", "its file, relative"])
def test_the_default_harbour_by_another_name_is_the_same_setting(plain: Path, tmp_path: Path, capsys, monkeypatch,
                                                                   how: str, harbor: str) -> None:
    """config.json's null, "paper" and the shipped paper.json are one harbour; the run keeps its own spelling."""
    monkeypatch.chdir(ROOT)
    run = _copy(plain, tmp_path) if how == "resume" else plain
    assert _go(how, run, tmp_path, ["--harbor", harbor]) == 0, capsys.readouterr().err
    out = tmp_path / "fork" if how == "fork" else run
    assert json.loads((out / "config.json").read_text())["harbor"] is None
    assert load_checkpoint(out / LAST)["config"]["harbor"] is None


@pytest.mark.parametrize("how", ["fork", "resume"])
def test_another_harbour_is_refused_naming_both(plain: Path, tmp_path: Path, capsys, how: str) -> None:
    run = _copy(plain, tmp_path) if how == "resume" else plain
    before = digests(run)
    whose = "the source's" if how == "fork" else "the run's"
    assert_one_line(_go(how, run, tmp_path, ["--harbor", "slip"]), capsys.readouterr().err,
                    f"differs in harbor (given slip, {whose} null)",
                    unchanged=not (tmp_path / "fork").exists() and digests(run) == before)


@pytest.mark.parametrize("how", ["fork", "resume"])
def test_a_config_edited_after_training_is_refused_as_not_the_checkpoints(plain: Path, tmp_path: Path, capsys,
                                                                          how: str) -> None:
    """gamma 0.9 -> 0.95 by hand: last.pt was trained with 0.9, and the fork (or resume) went on with 0.95."""
    run = _copy(plain, tmp_path)
    text = (run / "config.json").read_text()
    assert '"gamma": 0.9,' in text
    (run / "config.json").write_text(text.replace('"gamma": 0.9,', '"gamma": 0.95,'))
    before = digests(run)
    line = assert_one_line(_go(how, run, tmp_path), capsys.readouterr().err,
                           f"{run / 'config.json'}: differs from the settings of {run / LAST} in gamma (now 0.95, trained with 0.9)",
                           unchanged=not (tmp_path / "fork").exists() and digests(run) == before)
    assert line.startswith(f"berth train: error: --{'fork-from' if how == 'fork' else 'resume'}: ")


def test_fork_and_resume_together_name_the_flag_once(plain: Path, tmp_path: Path, capsys) -> None:
    status = main([*FLAGS, "--episodes", "4", "--fork-from", str(plain), "--resume", "--out", str(tmp_path / "fork")])
    line = assert_one_line(status, capsys.readouterr().err, "give one of them", unchanged=not (tmp_path / "fork").exists())
    assert line == "berth train: error: --fork-from: starts a new run directory, and a resume continues one: give one of them"


@pytest.mark.parametrize("iteration", [20, 7], ids=["the default's", "the source's"])
def test_a_phase_before_the_checkpoint_is_the_reason_given_first_with_advice_a_fork_can_follow(
        plain: Path, tmp_path: Path, capsys, iteration: int) -> None:
    """--dagger-after 2 from episode 3: an iteration's episodes (the default 20 of the command line, or the 7 the
    source keeps) do not divide the phase's, but no --dagger-episodes would do; the advice was to fork from an
    earlier checkpoint, which a fork cannot."""
    from rlfd.runs.checkpoint import save_checkpoint

    source, episodes = plain, "5"
    if iteration != 20:  # a source trained with another (unused) dagger_episodes: 22 - 2 episodes are 20, not 7s
        source, episodes = _copy(plain, tmp_path), "22"
        config = {**json.loads((source / "config.json").read_text()), "dagger_episodes": iteration}
        (source / "config.json").write_text(json.dumps(config))
        ckpt = load_checkpoint(source / LAST)
        save_checkpoint(source / LAST, {**ckpt, "config": {**ckpt["config"], "dagger_episodes": iteration}})
    status = main([*FLAGS, "--episodes", episodes, "--dagger-after", "2", "--fork-from", str(source),
                   "--out", str(tmp_path / "fork")])
    line = assert_one_line(status, capsys.readouterr().err, "--dagger-after: 2: the phase would begin before the "
                           "checkpoint's episode 3", unchanged=not (tmp_path / "fork").exists())
    assert "give 3 or more" in line and "at or before" not in line


def test_the_help_of_backend_says_a_fork_keeps_the_sources(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    assert "--resume keeps the run's, --fork-from the source's" in " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("how", ["fork", "resume"])
def test_a_folder_model_save_wrote_is_sent_to_model_load(tmp_path: Path, capsys, how: str) -> None:
    """Model.save writes a config and a checkpoint, no tables: berth train cannot resume or fork it as its own run
    (it would begin the tables after the checkpoint, and the next resume would refuse them)."""
    from rlfd.api import SGAC
    from rlfd.envs.berthing import BerthingEnv

    run = tmp_path / "saved"
    settings = {k: v for k, v in BASE.items() if k not in ("algo", "backend")}
    SGAC(BerthingEnv(case=1, backend="twin", limit_handling="governor"), **settings).learn(3).save(run)
    before = digests(run)
    assert_one_line(_go(how, run, tmp_path), capsys.readouterr().err, "as Model.save writes a folder",
                    unchanged=not (tmp_path / "fork").exists() and digests(run) == before)


def test_a_phase_flag_is_checked_beside_the_sources_other_phase_settings(plain: Path, tmp_path: Path, capsys) -> None:
    """--dagger-after 3 to 7 episodes: 4 DAgger episodes, which the source's 2 a round divide and the command
    line's default 20 would not (the fork was refused by a default it never uses)."""
    from rlfd.runs.checkpoint import save_checkpoint

    source = _copy(plain, tmp_path)
    phase = {"dagger_episodes": 2, "dagger_steps": 5}
    (source / "config.json").write_text(json.dumps({**json.loads((source / "config.json").read_text()), **phase}))
    ckpt = load_checkpoint(source / LAST)
    save_checkpoint(source / LAST, {**ckpt, "config": {**ckpt["config"], **phase}})
    status = main([*FLAGS, "--episodes", "7", "--dagger-after", "3", "--fork-from", str(source), "--out", str(tmp_path / "fork")])
    assert status == 0, capsys.readouterr().err
    capsys.readouterr()
    config = json.loads((tmp_path / "fork" / "config.json").read_text())
    assert (config["dagger_after"], config["dagger_episodes"], config["dagger_steps"], config["episodes"]) == (3, 2, 5, 7)
    status = main([*FLAGS, "--episodes", "8", "--dagger-after", "3", "--fork-from", str(source),
                   "--out", str(tmp_path / "fork8")])  # 5 episodes: the source's 2 do not divide them either
    assert_one_line(status, capsys.readouterr().err, "the source's dagger_episodes (2): must divide the DAgger phase's 5 episodes",
                    unchanged=not (tmp_path / "fork8").exists())


def test_a_config_edited_after_training_loads_to_predict_but_not_to_learn(plain: Path, tmp_path: Path) -> None:
    """Model.load of that run predicts and evaluates; its learn() is refused as berth train --resume is."""
    from fmu.errors import UserError
    from rlfd.api import Model

    run = _copy(plain, tmp_path)
    text = (run / "config.json").read_text()
    (run / "config.json").write_text(text.replace('"gamma": 0.9,', '"gamma": 0.95,'))
    before = digests(run)
    model = Model.load(run)
    action, _ = model.predict(np.zeros(model.learner.task.obs_dim, dtype=np.float32))
    assert action.shape == (2,)
    with pytest.raises(UserError, match=r"differs from the settings of .* in gamma \(now 0.95, trained with 0.9\)"):
        model.learn(1)
    with pytest.raises(UserError, match=r"cannot save: .*differs from the settings of"):  # a copy would train on
        model.save(tmp_path / "saved")
    assert digests(run) == before and not (tmp_path / "saved").exists()
    import shutil

    unedited = Path(shutil.copytree(plain, tmp_path / "unedited", ignore=shutil.ignore_patterns(".lock")))
    assert Model.load(unedited).learn(1).trainer.episode == 4  # the run as trained goes on


def test_a_fault_of_the_sources_own_setting_is_named_as_the_sources_not_as_a_flag(plain: Path, tmp_path: Path,
                                                                                   capsys) -> None:
    """To 6 episodes with --dagger-after 3, the source's 2 DAgger episodes a round do not divide 3: the line says so of
    the source's setting, which the command line did not give."""
    from rlfd.runs.checkpoint import save_checkpoint

    source = _copy(plain, tmp_path)
    phase = {"dagger_episodes": 2}
    (source / "config.json").write_text(json.dumps({**json.loads((source / "config.json").read_text()), **phase}))
    ckpt = load_checkpoint(source / LAST)
    save_checkpoint(source / LAST, {**ckpt, "config": {**ckpt["config"], **phase}})
    status = main([*FLAGS, "--episodes", "6", "--dagger-after", "3", "--fork-from", str(source), "--out", str(tmp_path / "f")])
    line = assert_one_line(status, capsys.readouterr().err, "the source's dagger_episodes (2): must divide the DAgger "
                           "phase's 3 episodes", unchanged=not (tmp_path / "f").exists())
    assert "--dagger-episodes" not in line


def test_a_resume_of_nothing_says_so_without_asking_for_a_case(tmp_path: Path, capsys) -> None:
    at = FLAGS.index("--case")
    flags = FLAGS[:at] + FLAGS[at + 2:]
    status = main([*flags, "--episodes", "2", "--resume", "--out", str(tmp_path / "none")])
    assert_one_line(status, capsys.readouterr().err, "nothing to resume", unchanged=not (tmp_path / "none").exists())
