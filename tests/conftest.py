"""Shared fixtures: the vessel FMU, compiled once per test session from the current sources."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# every C build of the tests (FMUs, MPBE's rollout, the fuzz drivers) fails on a warning (docs/architecture.md)
os.environ.setdefault("USV_BERTHING_WERROR", "1")


@pytest.fixture(scope="session")
def vessel_fmu_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``vessel.fmu`` built without the cache (so the sources under test are the ones compiled)."""
    from fmu.fmi.models import build_vessel_fmu

    return build_vessel_fmu(tmp_path_factory.mktemp("vessel_fmu"), use_cache=False)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny td3 run (twin backend, 2 episodes, a checkpoint after each), trained once for each module that asks."""
    from rlfd.config import make_config
    from rlfd.training.train import train

    folder = tmp_path_factory.mktemp("runs") / "td3"
    train(make_config(algo="td3", case=1, episodes=2, seed=0, backend="twin", warmup_steps=50, batch_size=16,
                      checkpoint_every=1, eval_every=2), folder, progress=False)
    return folder
