"""The harbour-wide curriculum (docs/harbor-format.md, "A curriculum"): starts widen from near the
berth to the whole approach region; off by default, where the draws are the region's own."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu.errors import UserError
from fmu.harbor.approach import NEAR_DISTANCE, NEAR_HEADING, draw_pose, pose_problem, reach_bounds
from fmu.harbor.harbor import paper_harbor
from fmu.vessel import PAPER_HULL
from rlfd.cli import main
from rlfd.config import ConfigError, make_config
from rlfd.envs.berthing import BerthingEnv
from rlfd.training.trainer import Trainer
from refusals import assert_one_line


def _errors(harbor, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x_f, y_f, psi_f = harbor.target
    distance = np.hypot(poses[:, 3] - x_f, poses[:, 4] - y_f)
    heading = np.abs((poses[:, 5] - psi_f + math.pi) % (2 * math.pi) - math.pi)
    return distance, heading


def test_reach_zero_draws_only_near_the_berth_and_inside_the_region() -> None:
    harbor = paper_harbor()
    rng = np.random.default_rng(3)
    poses = np.stack([draw_pose(harbor, harbor.approach, rng, PAPER_HULL, reach=0.0) for _ in range(30)])
    distance, heading = _errors(harbor, poses)
    assert distance.max() <= NEAR_DISTANCE and heading.max() <= NEAR_HEADING
    assert harbor.approach.contains(poses[:, 3:5]).all()
    assert all(pose_problem(harbor, *p[3:], PAPER_HULL) is None for p in poses)


def test_the_bounds_widen_linearly_to_the_whole_region() -> None:
    harbor = paper_harbor()
    d0, h0 = reach_bounds(harbor, harbor.approach, 0.0)
    d5, h5 = reach_bounds(harbor, harbor.approach, 0.5)
    d1, h1 = reach_bounds(harbor, harbor.approach, 1.0)
    far = np.hypot(*(harbor.approach.polygon - np.asarray(harbor.target[:2])).T).max()
    assert (d0, h0) == (NEAR_DISTANCE, NEAR_HEADING)
    assert d1 == pytest.approx(far) and h1 == pytest.approx(math.pi)
    assert d5 == pytest.approx((d0 + d1) / 2) and h5 == pytest.approx((h0 + h1) / 2)


def test_reach_one_is_the_region_drawn_without_a_curriculum() -> None:
    harbor = paper_harbor()
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    for _ in range(5):
        np.testing.assert_array_equal(draw_pose(harbor, harbor.approach, a, PAPER_HULL),
                                      draw_pose(harbor, harbor.approach, b, PAPER_HULL, reach=1.0))


def test_the_env_takes_the_reach_from_its_reset_options() -> None:
    env = BerthingEnv(starts="approach", backend="twin")
    env.reset(seed=0)
    starts = []
    for _ in range(10):
        _, info = env.reset(options={"reach": 0.0})
        starts.append(np.asarray(info["state"], dtype=float))
    distance, heading = _errors(env.harbor, np.stack(starts))
    assert distance.max() <= NEAR_DISTANCE and heading.max() <= NEAR_HEADING


def test_the_trainer_schedules_the_reach_by_its_episode_count() -> None:
    trainer = Trainer.__new__(Trainer)
    trainer.curriculum, trainer.episode = 4, 0
    reaches = []
    for episode in range(6):
        trainer.episode = episode
        reaches.append(trainer.reset_options()["reach"])
    assert reaches == [0.0, 0.25, 0.5, 0.75, 1.0, 1.0]
    trainer.curriculum = 0
    assert trainer.reset_options() is None  # no curriculum: the env's own starts, as before


def test_a_curriculum_needs_the_approach_starts_and_a_count() -> None:
    with pytest.raises(ConfigError, match="needs starts = approach"):
        make_config("sgac", curriculum=10)
    with pytest.raises(ConfigError, match=">= 0"):
        make_config("sgac", starts="approach", curriculum=-1)
    assert make_config("sgac", starts="approach", curriculum=50).curriculum == 50


def test_the_cli_refuses_a_curriculum_without_the_region_in_one_line(tmp_path, capsys) -> None:
    status = main(["train", "--algo", "sgac", "--case", "1", "--seed", "0", "--episodes", "1", "--curriculum", "5",
                   "--out", str(tmp_path / "run")])
    assert_one_line(status, capsys.readouterr().err, "curriculum", unchanged=not (tmp_path / "run").exists())


def test_a_region_far_from_the_berth_is_refused_for_a_curriculum_in_one_line() -> None:
    harbor = paper_harbor()
    from dataclasses import replace
    far = replace(harbor.approach, polygon=np.array([[7.0, 4.0], [9.0, 4.0], [9.0, 5.0], [7.0, 5.0]]))
    with pytest.raises(UserError, match="too far from the berth"):
        draw_pose(harbor, far, np.random.default_rng(0), PAPER_HULL, reach=0.0)
