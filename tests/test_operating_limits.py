"""The paper's operating limits in the task (docs/conventions.md §2): every test episode and every
simulation reports max_yaw_rate, max_speed, limit_violations, heading_change and berthed, and success
needs zero violations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rlfd.cli import main
from rlfd.envs import BerthingEnv

ROOT = Path(__file__).resolve().parent.parent
KEYS = ("max_yaw_rate", "max_speed", "limit_violations", "heading_change", "berthed", "success")


def test_a_scripted_full_rudder_run_breaks_the_yaw_limit_and_does_not_succeed(tmp_path: Path) -> None:
    actions = tmp_path / "rudder.csv"
    actions.write_text("tau_u,tau_r\n" + "0,1\n" * 20)  # full yaw moment from rest: r_1 = 1/4.2 rad/s = 13.6 deg/s
    out = tmp_path / "rudder.csv.out.csv"
    assert main(["simulate", "--case", "1", "--actions", str(actions), "--steps", "20", "--out", str(out)]) == 0
    outcome = json.loads(out.with_suffix(".json").read_text())["outcome"]
    assert all(key in outcome for key in KEYS)
    assert outcome["max_yaw_rate"] > 5.0 and outcome["limit_violations"] > 0
    assert outcome["success"] is False and outcome["heading_change"] > 10.0


def test_zero_thrust_breaks_no_limit(tmp_path: Path) -> None:
    out = tmp_path / "zero.csv"
    assert main(["simulate", "--case", "1", "--steps", "10", "--out", str(out)]) == 0
    outcome = json.loads(out.with_suffix(".json").read_text())["outcome"]
    assert outcome["limit_violations"] == 0 and outcome["max_yaw_rate"] == 0.0 and outcome["heading_change"] == 0.0


def test_the_env_reports_the_limits_at_the_last_step_and_success_needs_them() -> None:
    env = BerthingEnv(case=1, backend="twin", max_steps=12)
    env.reset(seed=0)
    info = {}
    for _ in range(12):
        _, _, terminated, truncated, info = env.step(np.array([0.0, 1.0]))
        if terminated or truncated:
            break
    assert all(key in info for key in KEYS)
    assert info["limit_violations"] > 0 and info["success"] is False
    assert info["max_yaw_rate"] > 5.0


def test_berth_eval_reports_the_limits_over_its_episodes(capsys) -> None:
    assert main(["eval", str(ROOT / "examples" / "pretrained" / "sgac-case1"), "--case", "3", "--episodes", "1"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("berthed_rate", "max_yaw_rate", "max_speed", "limit_violations", "heading_change"):
        assert key in result
    assert result["max_yaw_rate"] > 5.0  # the shipped case-1 actor spins from case 3 (docs/results-3seeds.md)
