"""The Python API (rlfd.api): the README's example runs as written, the API trains what
``train()`` trains, save/load continues bit for bit, and envs that break the protocol are refused."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from fmu.errors import UserError
from rlfd.api import SGAC, TD3, Model
from rlfd.config import make_config
from rlfd.envs import BerthingEnv
from rlfd.training.train import train

ROOT = Path(__file__).resolve().parent.parent
TINY = dict(warmup_steps=100, batch_size=32, model_updates=5)


def test_the_readme_example_runs(tmp_path, monkeypatch, capsys):
    block = re.search(r"<!-- api-example -->\n```python\n(.*?)```\n<!-- /api-example -->",
                      (ROOT / "README.md").read_text(), re.S).group(1)
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 8 and out[0].startswith("episode 1: return")  # the callback stopped it after 8
    assert namespace["model"].episodes_done == 8
    action = namespace["action"]
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)
    assert (tmp_path / "runs" / "sgac-api" / "checkpoints" / "last.pt").is_file()


def _weights(model_or_learner) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model_or_learner.actor.state_dict().items()}


def test_the_api_trains_what_train_trains(tmp_path):
    run = train(make_config("sgac", backend="twin", episodes=4, seed=5, **TINY), tmp_path / "run", progress=False)
    # the same env as berth train's (its default limit handling, the rate governor) and the same settings
    model = SGAC(BerthingEnv(case=1, backend="twin", limit_handling="governor"), seed=5, **TINY).learn(4)
    saved = torch.load(run / "checkpoints" / "last.pt", weights_only=True)["learner"]["actor"]
    ours = _weights(model.learner)
    assert all(torch.equal(saved[k], ours[k]) for k in saved)


def test_save_load_then_learn_equals_learning_on(tmp_path):
    env = BerthingEnv(case=1, backend="twin")
    whole = TD3(env, seed=1, **{k: v for k, v in TINY.items() if k != "model_updates"}).learn(5)
    part = TD3(BerthingEnv(case=1, backend="twin"), seed=1, warmup_steps=100, batch_size=32).learn(3)
    part.save(tmp_path / "m")
    resumed = TD3.load(tmp_path / "m", env=BerthingEnv(case=1, backend="twin")).learn(2)
    a, b = _weights(whole.learner), _weights(resumed.learner)
    assert resumed.episodes_done == 5 and all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(UserError, match="holds a td3 run"):
        SGAC.load(tmp_path / "m")
    assert isinstance(Model.load(tmp_path / "m"), TD3)  # without an env: the one its config describes


class NoState(gym.Wrapper):
    """A berthing env that hides info['state'] (fine for TD3, not for the MPBE learners)."""

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        return obs, {k: v for k, v in info.items() if k != "state"}

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return obs, r, term, trunc, {k: v for k, v in info.items() if k != "state"}


def test_envs_that_break_the_protocol_are_refused_with_one_line():
    with pytest.raises(UserError, match=r"info\['state'\]") as err:
        SGAC(NoState(BerthingEnv(case=1, backend="twin")))
    assert "\n" not in str(err.value)
    TD3(NoState(BerthingEnv(case=1, backend="twin")), warmup_steps=10, batch_size=8).learn(1)  # TD3 needs only gymnasium
    with pytest.raises(UserError, match=r"shape \(9,\)"):
        TD3(gym.make("Pendulum-v1"))
    with pytest.raises(UserError, match="is a setting of sgac"):
        TD3(BerthingEnv(case=1, backend="twin"), horizon=5)
