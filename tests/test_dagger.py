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
    """The learner's counters, the actor's and the critics' weights and lambda after every episode."""

    def __init__(self) -> None:
        self.seen: list[dict] = []

    def on_episode_end(self, trainer, result) -> None:
        learner = trainer.learner
        self.seen.append({"steps": result.steps, "replay": len(learner.buffers["main"]), "updates": learner.updates,
                          "labels": len(learner.dagger.labels), "lambda": learner.imitation_weight,
                          "actor": [p.detach().clone() for p in learner.actor.parameters()],
                          "others": [p.detach().clone() for net in (learner.critic, learner.critic_target, learner.actor_target)
                                     for p in net.parameters()]})


def moved(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return any(not torch.equal(x, y) for x, y in zip(a, b))


def test_after_dagger_after_episodes_the_actor_acts_alone_only_labels_grow_and_it_moves_only_at_its_fits(
        tmp_path: Path, monkeypatch) -> None:
    from rlfd.algos.sgac import SGAC

    explored: list[int] = []
    plain = SGAC.explore
    monkeypatch.setattr(SGAC, "explore", lambda self, *a: explored.append(self.episodes_done) or plain(self, *a))
    watch = Watch()
    train(tiny(episodes=7, dagger_episodes=2), tmp_path / "run", progress=False, callbacks=[watch])
    sgac, dagger = watch.seen[2], watch.seen[3:]  # after SGAC's 3 episodes; after DAgger's 4
    assert sgac["labels"] == 0 and sgac["updates"] > 0 and max(explored) == 2  # no noisy action after episode 3
    assert all((d["replay"], d["updates"], d["lambda"]) == (sgac["replay"], sgac["updates"], sgac["lambda"]) for d in dagger)
    assert not any(moved(d["others"], sgac["others"]) for d in dagger)  # the critics and the targets stay
    assert [d["labels"] for d in dagger] == list(np.cumsum([d["steps"] for d in dagger]))
    # the fits after DAgger's episodes 2 and 4 (episodes 5 and 7), and no change between them
    assert not moved(dagger[0]["actor"], sgac["actor"]) and moved(dagger[1]["actor"], dagger[0]["actor"])
    assert not moved(dagger[2]["actor"], dagger[1]["actor"]) and moved(dagger[3]["actor"], dagger[2]["actor"])
    ckpt = load_checkpoint(tmp_path / "run" / LAST)["learner"]["dagger"]
    assert ckpt["episodes_done"] == 7 and ckpt["fits"] == 2 and len(ckpt["labels"]) == dagger[-1]["labels"]
    assert ckpt["observations"].shape == (dagger[-1]["labels"], OBS_DIM)


def test_the_fit_lowers_the_squared_error_on_the_labels() -> None:
    torch.manual_seed(0)
    actor = make_actor(OBS_DIM)
    phase = DaggerPhase(after=0, episodes=1, steps=300, lr=1e-3, batch_size=64, seed=0, obs_dim=OBS_DIM)
    empty = phase.state_dict()  # a checkpoint before the phase: empty tables of the right widths
    assert empty["observations"].shape == (0, OBS_DIM) and empty["labels"].shape == (0, 2)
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
    """Stopped after episode 6, between the fits after episodes 5 and 7: the second fit needs the label set,
    the fit's generator and the counters from the checkpoint."""
    class Stop(Exception):
        pass

    class StopAfter(BaseCallback):
        def on_episode_end(self, trainer, result) -> None:
            if result.episode == 6:
                raise Stop

    train(tiny(episodes=7, dagger_episodes=2), tmp_path / "whole", progress=False)
    with pytest.raises(Stop):
        train(tiny(episodes=7, dagger_episodes=2), tmp_path / "broken", progress=False, callbacks=[StopAfter()])
    assert load_checkpoint(tmp_path / "broken" / LAST)["learner"]["dagger"]["fits"] == 1
    train(tiny(episodes=7, dagger_episodes=2), tmp_path / "broken", resume=True, progress=False)
    for name in ("metrics.csv", "evaluations.csv"):
        assert rows(tmp_path / "whole" / name) == rows(tmp_path / "broken" / name)
    whole, broken = (load_checkpoint(tmp_path / r / LAST)["learner"] for r in ("whole", "broken"))
    assert all(torch.equal(whole["actor"][k], broken["actor"][k]) for k in whole["actor"])
    assert torch.equal(whole["dagger"]["labels"], broken["dagger"]["labels"]) and broken["dagger"]["fits"] == 2


def test_with_the_phase_off_its_settings_change_nothing_and_the_checkpoint_has_no_phase(tmp_path: Path) -> None:
    """Off, the phase's own settings are not read and nothing is added (that the numbers are those of the runs
    trained before the phase existed: tests/test_pretrained.py, which trains shipped runs' first episodes again)."""
    train(tiny(dagger_after=0, episodes=3), tmp_path / "off", progress=False)
    train(make_config(algo="sgac", backend="twin", episodes=3, warmup_steps=100, batch_size=32, eval_every=2,
                      checkpoint_every=1, model_updates=5, seed=3), tmp_path / "plain", progress=False)
    assert rows(tmp_path / "off" / "metrics.csv") == rows(tmp_path / "plain" / "metrics.csv")
    assert "dagger" not in load_checkpoint(tmp_path / "off" / LAST)["learner"]


@pytest.mark.parametrize("setting, value", [("dagger_after", -1), ("dagger_episodes", 0), ("dagger_steps", 0),
                                            ("dagger_lr", 0.0), ("dagger_episodes", 3)])
def test_a_bad_dagger_setting_is_refused_naming_it(setting: str, value) -> None:
    with pytest.raises(ConfigError, match=setting):
        tiny(**{setting: value})


def test_the_cli_refuses_a_bad_dagger_setting_in_one_line(tmp_path: Path, capsys) -> None:
    status = main(["train", "--algo", "sgac", "--case", "1", "--seed", "0", "--backend", "twin", "--episodes", "2",
                   "--dagger-episodes", "0", "--out", str(tmp_path / "run")])
    assert_one_line(status, capsys.readouterr().err, "--dagger-episodes", not (tmp_path / "run").exists())
