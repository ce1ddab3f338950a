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
    from rlfd.evaluation.evaluate import evaluate_run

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
def test_the_pretrained_command_reproduces_its_first_episodes(tmp_path):
    """The shipped run's settings, trained again on today's code: the warm-up episodes (random
    actions, no update) give the same metrics.csv rows exactly, and the first four episodes with
    updates the same steps, with returns within 0.1 and lambda within 1e-4. Exact equality after the
    warm-up held on the machines of 2026-12-13 to 12-20, not on the AMD EPYC (AVX-512) of 2026-12-21:
    there the first updated episode already differs by 7e-3 in return and 7e-6 in lambda, and the
    runs part after about 5 updated episodes (docs/results.md, "Reproducing a run"). A refactoring
    that changes a formula moves these numbers by far more."""
    import csv

    from rlfd.training.train import train

    cfg = TrainConfig.load(PRETRAINED / "config.json")
    shipped = list(csv.DictReader((PRETRAINED / "metrics.csv").open()))
    warmup = sum(int(r["steps"]) <= cfg.warmup_steps for r in shipped)
    cfg.episodes = warmup + 4
    train(cfg, tmp_path / "run", progress=False)
    ours = list(csv.DictReader((tmp_path / "run" / "metrics.csv").open()))
    drop = lambda row: {k: v for k, v in row.items() if k != "wall_time"}  # noqa: E731
    assert warmup >= 10 and [drop(r) for r in ours[:warmup]] == [drop(r) for r in shipped[:warmup]]
    for mine, theirs in zip(ours[warmup:], shipped[warmup:cfg.episodes]):
        assert mine["steps"] == theirs["steps"] and mine["success"] == theirs["success"], mine
        assert abs(float(mine["return"]) - float(theirs["return"])) < 0.1, (mine, theirs)
        assert abs(float(mine["lambda"]) - float(theirs["lambda"])) < 1e-4, (mine, theirs)
