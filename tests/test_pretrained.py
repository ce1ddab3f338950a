"""The shipped pretrained run and the README's demo: a controller this project trained berths as an FMU."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from rlfd.config import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
PRETRAINED = ROOT / "examples" / "pretrained" / "sgac-case1"


def test_pretrained_run_is_what_its_command_says():
    command = (PRETRAINED / "COMMAND").read_text().strip()
    args = shlex.split(command)
    assert args[:2] == ["berth", "train"]
    flags = dict(zip(args[2::2], args[3::2]))
    cfg = TrainConfig.load(PRETRAINED / "config.json")
    assert (cfg.algo, cfg.case, cfg.seed, cfg.episodes, cfg.backend) == (
        flags["--algo"], int(flags["--case"]), int(flags["--seed"]), int(flags["--episodes"]), flags.get("--backend", "fmu"),
    )
    rows = (PRETRAINED / "metrics.csv").read_text().splitlines()
    assert rows[0] == "episode,steps,return,success,final_distance,lambda,wall_time"
    assert len(rows) - 1 == cfg.episodes


def test_pretrained_actor_berths_in_eval(tmp_path):
    from rlfd.evaluate import evaluate_run

    result = evaluate_run(PRETRAINED, case=1, episodes=1, traj_out=tmp_path, progress=False)
    assert result["berthed_rate"] == 1.0, result
    # trained before the operating limits were part of the task: it turns faster than 5 deg/s on the
    # way, so it berths but does not succeed (docs/results-3seeds.md); the next shipped actors must
    assert result["success_rate"] == 0.0 and result["max_yaw_rate"] > 5.0 and result["limit_violations"] > 0, result
    assert result["final_position_error"] < 0.5


@pytest.mark.slow
def test_readme_demo_runs_end_to_end(tmp_path, vessel_fmu_path):
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "demo.py"), "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "case 1: berthed" in proc.stdout and "within the operating limits" in proc.stdout, proc.stdout
    html = (out / "berth.html").read_text()
    assert "<script" in html and re.search(r"(src|href)\s*=\s*[\"']https?://", html) is None  # works offline
    assert {p.name for p in (out / "figures").iterdir()} >= {"harbor_plane.png", "time_histories_case1.png", "learning_curves.png"}
    sidecar = json.loads((out / "berth_case1.json").read_text())
    assert sidecar["controller"]["kind"] == "fmu" and sidecar["outcome"]["success"] is True
    assert sidecar["outcome"]["limit_violations"] == 0


@pytest.mark.slow
def test_the_pretrained_command_reproduces_its_first_30_episodes(tmp_path):
    """The shipped run's settings, trained again on today's code for 30 episodes (of its 700): the
    same metrics.csv rows, every column but wall_time. Refactoring must not change a learner's numbers."""
    from rlfd.train import train

    cfg = TrainConfig.load(PRETRAINED / "config.json")
    cfg.episodes = 30
    train(cfg, tmp_path / "run", progress=False)
    ours = [row.rsplit(",", 1)[0] for row in (tmp_path / "run" / "metrics.csv").read_text().splitlines()]
    shipped = [row.rsplit(",", 1)[0] for row in (PRETRAINED / "metrics.csv").read_text().splitlines()[:31]]
    assert ours == shipped
