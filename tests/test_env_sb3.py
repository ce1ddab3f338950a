"""stable-baselines3 (a test-only dependency) trains on USVBerthing-v0 through the FMU backend."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import rlfd  # noqa: F401

sb3 = pytest.importorskip("stable_baselines3")


def test_sb3_td3_trains_a_few_thousand_steps(vessel_fmu_path):
    import torch

    torch.set_num_threads(1)
    env = gymnasium.make("USVBerthing-v0", case=1)  # default backend: the vessel FMU in the master
    model = sb3.TD3("MlpPolicy", env, learning_starts=500, batch_size=64, gamma=0.9, seed=0,
                    policy_kwargs={"net_arch": {"pi": [30], "qf": [100, 100]}}, verbose=0)
    model.learn(total_timesteps=2000)
    assert model.num_timesteps == 2000
    assert model.replay_buffer.size() == 2000
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    env.close()
