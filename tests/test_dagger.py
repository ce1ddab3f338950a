"""SGAC's DAgger phase (docs/training.md, "A DAgger phase"): after ``dagger_after`` episodes the deterministic
actor acts, every visited state's expert label is kept, the actor is fitted to all labels at the end of each
iteration, and nothing else learns; off by default, where SGAC is what it was."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch

from fmu.task import OBS_DIM
from rlfd.algos.dagger import DaggerPhase
from rlfd.cli import main
from rlfd.config import ConfigError, make_config
from rlfd.networks.nets import make_actor
from rlfd.runs.checkpoint import LAST, load_checkpoint
from rlfd.training.callbacks import BaseCallback
from rlfd.training.train import train
from refusals import assert_one_line


def tiny(**kw):
    base = dict(algo="sgac", backend="twin", episodes=5, warmup_steps=100, batch_size=32, eval_every=2,
                checkpoint_every=1, model_updates=5, seed=3, dagger_after=3, dagger_episodes=1, dagger_steps=40)
    base.update(kw)
    return make_config(**base)


def rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as handle:
        return [r[:-1] for r in csv.reader(handle)]  # without wall_time


class Watch(BaseCallback):
    """The learner's counters and the actor's weights after every episode."""

    def __init__(self) -> None:
        self.seen: list[tuple[int, int, int, int, list[torch.Tensor]]] = []

    def on_episode_end(self, trainer, result) -> None:
        learner = trainer.learner
        self.seen.append((result.steps, len(learner.buffers["main"]), learner.updates, len(learner.dagger.labels),
                          [p.detach().clone() for p in learner.actor.parameters()]))


def test_after_dagger_after_episodes_only_the_labels_grow_and_the_actor_moves_only_at_its_fits(tmp_path: Path) -> None:
    watch = Watch()
    train(tiny(), tmp_path / "run", progress=False, callbacks=[watch])
    (steps3, replay3, updates3, labels3, actor3), (steps4, replay4, updates4, labels4, actor4), (steps5, _, updates5, labels5, _) = watch.seen[2:]
    assert labels3 == 0 and updates3 > 0  # SGAC's three episodes: replay and updates, no labels kept
    assert (replay4, updates4, labels4) == (replay3, updates3, steps4)  # a DAgger episode: its labels alone
    assert updates5 == updates3 and labels5 == steps4 + steps5
    assert any(not torch.equal(a, b) for a, b in zip(actor3, actor4))  # the fit after DAgger's episode 1
    ckpt = load_checkpoint(tmp_path / "run" / LAST)["learner"]["dagger"]
    assert ckpt["episodes_done"] == 5 and ckpt["fits"] == 2 and len(ckpt["labels"]) == labels5
    assert ckpt["observations"].shape == (labels5, OBS_DIM)


def test_the_fit_lowers_the_squared_error_on_the_labels() -> None:
    torch.manual_seed(0)
    actor = make_actor(OBS_DIM)
    phase = DaggerPhase(after=0, episodes=1, steps=300, lr=1e-3, batch_size=64, seed=0)
    rng = np.random.default_rng(0)
    observations = rng.normal(size=(200, OBS_DIM)).astype(np.float32)
    labels = np.tanh(observations[:, :2] * 0.5)  # a mapping the actor can learn
    for o, a in zip(observations, labels):
        phase.add(o, a)

    def error() -> float:
        with torch.no_grad():
            return float(((actor(torch.as_tensor(observations)) - torch.as_tensor(labels)) ** 2).mean())

    before = error()
    phase.fit(actor)
    assert error() < 0.5 * before and phase.fits == 1


def test_a_run_interrupted_in_its_dagger_phase_resumes_to_the_same_numbers(tmp_path: Path) -> None:
    class Stop(Exception):
        pass

    class StopAfter(BaseCallback):
        def on_episode_end(self, trainer, result) -> None:
            if result.episode == 4:
                raise Stop

    cfg = tiny(episodes=6, dagger_episodes=2)
    train(cfg, tmp_path / "whole", progress=False)
    with pytest.raises(Stop):
        train(tiny(episodes=6, dagger_episodes=2), tmp_path / "broken", progress=False, callbacks=[StopAfter()])
    train(tiny(episodes=6, dagger_episodes=2), tmp_path / "broken", resume=True, progress=False)
    for name in ("metrics.csv", "evaluations.csv"):
        assert rows(tmp_path / "whole" / name) == rows(tmp_path / "broken" / name)
    whole, broken = (load_checkpoint(tmp_path / r / LAST)["learner"] for r in ("whole", "broken"))
    assert all(torch.equal(whole["actor"][k], broken["actor"][k]) for k in whole["actor"])
    assert torch.equal(whole["dagger"]["labels"], broken["dagger"]["labels"])


def test_without_a_dagger_phase_the_checkpoint_and_the_numbers_are_sgacs(tmp_path: Path) -> None:
    train(tiny(dagger_after=0, episodes=3), tmp_path / "off", progress=False)
    train(make_config(algo="sgac", backend="twin", episodes=3, warmup_steps=100, batch_size=32, eval_every=2,
                      checkpoint_every=1, model_updates=5, seed=3), tmp_path / "plain", progress=False)
    assert rows(tmp_path / "off" / "metrics.csv") == rows(tmp_path / "plain" / "metrics.csv")
    assert "dagger" not in load_checkpoint(tmp_path / "off" / LAST)["learner"]


@pytest.mark.parametrize("setting, value", [("dagger_after", -1), ("dagger_episodes", 0), ("dagger_steps", 0),
                                            ("dagger_lr", 0.0)])
def test_a_bad_dagger_setting_is_refused_naming_it(setting: str, value) -> None:
    with pytest.raises(ConfigError, match=setting):
        tiny(**{setting: value})


def test_the_cli_refuses_a_bad_dagger_setting_in_one_line(tmp_path: Path, capsys) -> None:
    status = main(["train", "--algo", "sgac", "--case", "1", "--seed", "0", "--backend", "twin", "--episodes", "2",
                   "--dagger-episodes", "0", "--out", str(tmp_path / "run")])
    assert_one_line(status, capsys.readouterr().err, "--dagger-episodes", not (tmp_path / "run").exists())
