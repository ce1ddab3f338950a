"""kill -9 during training, at 20 seeded points, resumes to the unbroken run (docs/reliability.md).

One run is killed 20 times in a row through the documented hook ``USV_BERTHING_FAULT``
(rlfd.runs.faults): after a seeded number of environment steps, or in the middle of writing
``checkpoints/last.pt``; each kill is followed by ``berth train --resume``. Several kills fall
before the run's first checkpoint, where ``--resume`` starts the run again from episode 0. The
finished run's metrics.csv (every column but wall_time), evaluations.csv and final checkpoint equal
those of the same run trained without interruption, and no temporary file is left.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from rlfd.runs.faults import ENV_VAR

ARGS = ["--algo", "sgac", "--case", "1", "--episodes", "16", "--seed", "3", "--backend", "twin", "--quiet",
        "--warmup-steps", "100", "--batch-size", "32", "--checkpoint-every", "2", "--eval-every", "3",
        "--model-updates", "5", "--buffer-size", "5000"]
KILLS = 20


def _train(out: Path, resume: bool, fault: str | None) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop(ENV_VAR, None)
    if fault:
        env[ENV_VAR] = fault
    command = [sys.executable, "-m", "rlfd.cli", "train", *ARGS, "--out", str(out)] + (["--resume"] if resume else [])
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)


def _rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    wall = rows[0].index("wall_time")
    return [row[:wall] + row[wall + 1:] for row in rows]


def _faults(rng: np.random.Generator, total_steps: int) -> list[str]:
    """20 kill points: mostly after a random number of steps (at most a 15th of the run, so that 20
    of them do not finish it), some in the middle of a checkpoint write."""
    faults = [f"step={int(n)}" for n in rng.integers(1, max(2, total_steps // 15), KILLS)]
    for i in rng.choice(KILLS, 4, replace=False):
        faults[i] = "checkpoint=1"
    faults[0] = "step=50"  # the first kill comes before any checkpoint
    return faults


@pytest.mark.slow
def test_kill_9_at_20_points_resumes_to_the_unbroken_run(tmp_path: Path) -> None:
    reference, broken = tmp_path / "reference", tmp_path / "broken"
    done = _train(reference, resume=False, fault=None)
    assert done.returncode == 0, done.stderr

    kills, restarts = 0, 0
    total_steps = int(_rows(reference / "metrics.csv")[-1][1])
    for i, fault in enumerate(_faults(np.random.default_rng(20261215), total_steps)):
        result = _train(broken, resume=i > 0, fault=fault)
        if result.returncode == 0:  # the kill point lay beyond the run's end: it finished
            break
        assert result.returncode == -signal.SIGKILL, result.stderr
        kills += 1
        restarts += "starting it again from episode 0" in result.stderr
    final = _train(broken, resume=True, fault=None)
    assert final.returncode == 0, final.stderr

    assert kills == KILLS, f"only {kills} of the {KILLS} kill points were reached"
    assert restarts >= 1, "no kill fell before the first checkpoint"
    for name in ("metrics.csv", "evaluations.csv"):
        assert _rows(broken / name) == _rows(reference / name), name
    ours = torch.load(broken / "checkpoints" / "last.pt", weights_only=True)["learner"]["actor"]
    theirs = torch.load(reference / "checkpoints" / "last.pt", weights_only=True)["learner"]["actor"]
    assert all(torch.equal(ours[k], theirs[k]) for k in theirs)
    leftovers = [p.name for p in broken.rglob(".*") if p.name != ".lock"]
    assert not leftovers, leftovers
