"""MPBE's optimisers beyond the paper's random shooting (docs/training.md, "MPBE's optimiser"):
the cross-entropy method and MPPI, each warm-started from the previous step's plan shifted by one."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fmu.harbor.harbor import paper_harbor
from rlfd.config import make_config
from rlfd.mpbe.dynamics import KnownModel
from rlfd.mpbe.mpbe import MPBE, harbor_rule
from rlfd.networks.nets import EnsembleCritic, make_actor
from rlfd.task import BerthTask


def expert(optimizer: str, warm_start: bool = False, iterations: int = 3, temperature: float = 0.5,
           seed: int = 5, horizon: int = 4) -> MPBE:
    torch.manual_seed(0)
    return MPBE(make_actor(), EnsembleCritic(2), KnownModel(), BerthTask(), 0.9, 0.3, sequences=10, horizon=horizon,
                terminates=harbor_rule(paper_harbor()), seed=seed, optimizer=optimizer, iterations=iterations,
                warm_start=warm_start, temperature=temperature)


def inside(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    states = np.zeros((n, 6))
    states[:, 3:5] = rng.uniform([2, 1.5], [8, 4.5], (n, 2))
    states[:, 5] = rng.uniform(0, 2 * np.pi, n)
    return states, np.zeros((n, 2))


@pytest.mark.parametrize("torch_path", [False, True])
def test_mppi_with_one_round_is_the_score_weighted_mean_of_random_shootings_draw(torch_path: bool) -> None:
    states, prev = inside(16)
    shoot, mppi = expert("shooting"), expert("mppi", iterations=1)
    if torch_path:
        states, prev = torch.from_numpy(states), torch.from_numpy(prev)
        for e in (shoot, mppi):
            e.nets[torch][0].double(), e.nets[torch][1].double()
    labels, _, scores = mppi.plan(states, prev)
    z = shoot.noise(np if not torch_path else torch, (4, 160, 2))  # the same first draw (same seed)
    with torch.no_grad():
        first, score = shoot.rollout(states, prev, z)
    scores_ref = np.asarray(score).reshape(16, 10)
    np.testing.assert_allclose(np.asarray(scores), scores_ref, rtol=1e-12, atol=1e-9)
    w = np.exp((scores_ref - scores_ref.max(1, keepdims=True)) / (0.5 * scores_ref.std(1, keepdims=True) + 1e-9))
    w /= w.sum(1, keepdims=True)
    np.testing.assert_allclose(np.asarray(labels), (np.asarray(first).reshape(16, 10, 2) * w[:, :, None]).sum(1),
                               rtol=1e-9, atol=1e-12)


def test_mppi_at_a_low_temperature_picks_random_shootings_best() -> None:
    states, prev = inside(16)
    shooting = expert("shooting").label(states, prev)
    cold = expert("mppi", iterations=1, temperature=1e-6).label(states, prev)
    np.testing.assert_allclose(cold, shooting, atol=1e-9)


def test_later_mppi_rounds_score_at_least_as_well() -> None:
    states, prev = inside(32)
    _, one, _ = expert("mppi", iterations=1).plan(states, prev)
    _, four, _ = expert("mppi", iterations=4).plan(states, prev)
    assert np.all(four >= one) and (four > one + 1e-9).mean() > 0.5


@pytest.mark.parametrize("optimizer", ["cem", "mppi"])
def test_a_warm_start_samples_around_the_last_plan_shifted_by_one_and_forgets_it_at_an_episode_end(optimizer: str) -> None:
    states, prev = inside(1)
    warm = expert(optimizer, warm_start=True)
    warm.label(states, prev)
    plan = warm.warm.copy()
    assert plan.shape == (4, 1, 1, 2) and np.abs(plan).max() > 0
    shifted = warm.shifted_plan(np, 1)
    np.testing.assert_array_equal(shifted[:-1], plan[1:])
    np.testing.assert_array_equal(shifted[-1], 0.0)
    assert warm.shifted_plan(np, 2) is None  # a batch of other states is not warmed by it
    # the next step's first draw is the same noise as a cold expert's, moved by the shifted plan
    cold = expert(optimizer, warm_start=False)
    cold.label(states, prev)
    z_warm = warm.noise(np, (4, 10, 2)) + shifted.reshape(4, 1, 2)
    z_cold = cold.noise(np, (4, 10, 2))
    np.testing.assert_allclose(z_warm - z_cold, np.broadcast_to(shifted.reshape(4, 1, 2), (4, 10, 2)))
    warm.reset_plan()
    assert warm.warm is None and warm.shifted_plan(np, 1) is None


def test_random_shooting_is_never_warmed() -> None:
    states, prev = inside(1)
    shoot = expert("shooting", warm_start=True)
    assert not shoot.warm_start
    a = [shoot.label(states, prev) for _ in range(3)]
    b = expert("shooting").label(states, prev)
    np.testing.assert_array_equal(a[0], b)
    assert shoot.warm is None


def test_the_settings_reach_mpbe_and_an_episode_end_resets_its_plan() -> None:
    from rlfd.algos import make_learner

    cfg = make_config("sgac", mpbe_optimizer="mppi", mppi_temperature=0.25, cem_iterations=2, model="known")
    learner = make_learner(cfg, BerthTask(), harbor_rule(paper_harbor()), KnownModel())
    assert (learner.mpbe.optimizer, learner.mpbe.temperature, learner.mpbe.iterations) == ("mppi", 0.25, 2)
    assert learner.mpbe.warm_start
    learner.expert(np.array([0, 0, 0, 8.0, 4.0, 4.7]), np.zeros(2))
    assert learner.mpbe.warm is not None
    learner.end_episode()
    assert learner.mpbe.warm is None


def test_an_older_config_reads_and_a_zero_temperature_is_refused() -> None:
    from rlfd.config import TrainConfig

    old = TrainConfig.from_dict({"algo": "sgac", "limit_handling": "governor"})  # before the new settings
    assert old.mpbe_optimizer == "shooting" and old.mpbe_warm_start  # warm starts do not touch random shooting
    with pytest.raises(Exception, match="mppi_temperature"):
        make_config("sgac", mppi_temperature=0.0)
