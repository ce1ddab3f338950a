"""Guarantees of docs/reliability.md that the bad-input catalogue does not show: atomic writes,
the run-directory lock, full disks, divergence reported as such, one divergence rule."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from fmu.errors import UserError
from fmu.files import DirectoryLock, atomic_output, atomic_write
from fmu.task import DIVERGED_SPEED, DIVERGED_YAW_RATE, diverged_mask
from rlfd.config import make_config
from rlfd.training.train import train

ROOT = Path(__file__).resolve().parent.parent
TINY = dict(algo="td3", case=1, episodes=3, seed=0, backend="twin", warmup_steps=50, batch_size=16,
            checkpoint_every=1, eval_every=3)


def _no_space(*args: object, **kwargs: object) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


# ---- the atomic writers ---------------------------------------------------------------------------

def test_a_failed_atomic_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "a.txt"
    atomic_write(target, "old")

    def half_then_full(handle) -> None:
        handle.write(b"new, half of it")
        _no_space()

    with pytest.raises(OSError):
        atomic_write(target, half_then_full)
    with pytest.raises(OSError), atomic_output(target) as partial:
        partial.write_text("also half")
        _no_space()
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_a_trajectory_is_written_whole_or_not_at_all(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from fmu import trajectory

    columns = {name: np.zeros(3) for name in trajectory.TRAJECTORY_COLUMNS}
    real_write = Path.write_text

    def full_at_the_sidecar(self: Path, *args: object, **kwargs: object) -> int:
        if self.name.startswith(".t.json."):  # the CSV's temporary is complete, the sidecar's is not
            real_write(self, "{half")
            _no_space()
        return real_write(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full_at_the_sidecar)
    with pytest.raises(UserError, match="cannot write"):
        trajectory.write_trajectory(tmp_path / "t.csv", columns, {})
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(Path, "write_text", real_write)
    trajectory.write_trajectory(tmp_path / "t.csv", columns, {"x": float("nan")})  # NaN is stored as null
    assert trajectory.read_trajectory(tmp_path / "t.csv").sidecar["x"] is None


def test_a_full_disk_during_export_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import rlfd.export.export

    def write_half(spec, sources, out_path, **kwargs) -> None:
        Path(out_path).write_bytes(b"PK half an archive")
        _no_space()

    monkeypatch.setattr(rlfd.export.export, "build_fmu", write_half)  # where the export calls it
    with pytest.raises(UserError, match="No space left"):
        rlfd.export.export.export_fmu(ROOT / "examples" / "pretrained" / "sgac-case1", tmp_path / "c.fmu")
    assert list(tmp_path.iterdir()) == []


# ---- training runs --------------------------------------------------------------------------------

def test_a_full_disk_during_training_is_one_error_and_the_run_resumes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import rlfd.runs.checkpoint

    real = rlfd.runs.checkpoint.save_checkpoint
    calls = []

    def full_on_second(path, payload) -> None:
        calls.append(path)
        if len(calls) == 2:
            _no_space()
        real(path, payload)

    monkeypatch.setattr(rlfd.runs.checkpoint, "save_checkpoint", full_on_second)
    with pytest.raises(UserError, match="resume it"):
        train(make_config(**TINY), tmp_path / "run", progress=False)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["episodes"] == 3
    monkeypatch.setattr(rlfd.runs.checkpoint, "save_checkpoint", real)
    train(make_config(**TINY), tmp_path / "run", resume=True, progress=False)
    reference = train(make_config(**TINY), tmp_path / "reference", progress=False)
    strip = lambda p: [line.rsplit(",", 1)[0] for line in p.read_text().splitlines()]  # noqa: E731 (drop wall_time)
    assert strip(tmp_path / "run" / "metrics.csv") == strip(reference / "metrics.csv")


def test_the_lock_file_alone_does_not_make_a_directory_look_used(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    DirectoryLock(run).acquire().release()  # what a run killed right after taking the lock leaves
    train(make_config(**TINY), run, progress=False)
    assert (run / "checkpoints" / "last.pt").is_file()


def test_a_second_train_on_a_running_directory_is_refused_and_nothing_is_doubled(tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = [sys.executable, "-m", "rlfd.cli", "train", "--algo", "sgac", "--case", "1", "--episodes", "400", "--seed", "0",
            "--backend", "twin", "--quiet", "--out", str(run)]
    first = subprocess.Popen(args, stderr=subprocess.PIPE, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        deadline = time.monotonic() + 120
        while not (run / "metrics.csv").is_file() and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert first.poll() is None, first.stderr.read()
        second = subprocess.run(args + ["--resume"], capture_output=True, text=True, timeout=120)
        third = subprocess.run(args, capture_output=True, text=True, timeout=120)
    finally:
        first.kill()
        first.wait()
    assert second.returncode == 2 and "another process" in second.stderr, second.stderr
    assert third.returncode == 2 and len(third.stderr.strip().splitlines()) == 1, third.stderr
    episodes = [line.split(",")[0] for line in (run / "metrics.csv").read_text().splitlines()[1:]]
    assert len(episodes) == len(set(episodes))


def test_non_finite_training_stops_with_one_error(tmp_path: Path) -> None:
    cfg = make_config(**{**TINY, "lr": 1e30})
    with pytest.raises(UserError, match="diverged"):
        train(cfg, tmp_path / "run", progress=False)


# ---- divergence ----------------------------------------------------------------------------------

def test_a_diverging_simulation_is_reported_as_diverged_not_as_contact(tmp_path: Path) -> None:
    from fmu.cosim.simulate import simulate_case
    from fmu.trajectory import read_trajectory
    from rlfd.cli import main

    harbor = json.loads((ROOT / "examples" / "harbors" / "paper.json").read_text())
    harbor["water"] = [[0, 0], [1000, 0], [1000, 1000], [0, 1000]]  # wide: the walls do not stop it first
    harbor["starts"] = {"1": {"X": 500, "Y": 500, "psi_deg": 0}}
    (tmp_path / "big.json").write_text(json.dumps(harbor))
    (tmp_path / "full.csv").write_text("tau_u,tau_r\n" + "1,1\n" * 300)  # sustained full thrust and rudder
    sim = simulate_case(1, harbor_path=tmp_path / "big.json", actions=np.ones((300, 2)), steps=300)
    assert sim.status == "diverged" and sim.diverged and not sim.crashed
    assert diverged_mask(sim.final_state)
    assert not diverged_mask(np.array([sim.columns[n][-2] for n in ("u", "v", "r", "X", "Y", "psi")]))
    assert main(["simulate", "--case", "1", "--harbor", str(tmp_path / "big.json"), "--actions", str(tmp_path / "full.csv"),
                 "--steps", "300", "--out", str(tmp_path / "d.csv")]) == 0
    outcome = read_trajectory(tmp_path / "d.csv").sidecar["outcome"]
    assert outcome["status"] == "diverged" and outcome["diverged"] and not outcome["crashed"] and not outcome["success"]


def test_mpbe_and_the_batched_env_use_the_task_cores_divergence_rule() -> None:
    from rlfd.mpbe.mpbe import diverged

    rng = np.random.default_rng(0)
    scale = np.array([DIVERGED_SPEED, DIVERGED_SPEED, DIVERGED_YAW_RATE, 10, 10, 10]) * 1.5
    states = rng.uniform(-1, 1, (10_000, 6)) * scale
    states[rng.random(10_000) < 0.05, rng.integers(0, 6)] = np.nan
    home = diverged_mask(states)
    assert 0.2 < home.mean() < 0.9
    assert np.array_equal(diverged(torch.from_numpy(states)).numpy(), home)
    assert np.array_equal(diverged(states), home)
