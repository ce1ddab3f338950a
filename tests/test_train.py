"""The training loop end to end on the twin backend: stored flags, determinism, kill-and-resume, the CLI."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from rlfd.algos.base import Learner
from rlfd.runs.checkpoint import LAST, load_checkpoint
from fmu.errors import UserError
from rlfd.config import MAX_SEED, TrainConfig, make_config
from rlfd.training.callbacks import BaseCallback
from rlfd.training.train import METRICS_HEADER, train

BERTH = [sys.executable, "-m", "rlfd.cli"]


def tiny(algo: str = "sgac", **kw) -> TrainConfig:
    base = dict(algo=algo, backend="twin", episodes=4, warmup_steps=100, batch_size=32, eval_every=2,
                checkpoint_every=2, model_updates=5, seed=3)
    base.update(kw)
    return make_config(drop_foreign=True, **base)


def rows(path: Path, drop_wall_time: bool = True) -> list[list[str]]:
    with path.open(newline="") as handle:
        table = list(csv.reader(handle))
    return [r[:-1] for r in table] if drop_wall_time else table


def test_truncation_is_stored_as_bootstrap_and_a_crash_pays_the_penalty(tmp_path, monkeypatch):
    """Zero thrust: the ship rests until T = 150 (truncated, terminated = 0 everywhere).
    Full surge from case 1 (heading south): it hits the Y = 0.5 redundancy line (terminated = 1, reward -150)."""
    monkeypatch.setattr(Learner, "explore", lambda self, obs, rng, warmup: np.zeros(2))
    train(tiny("td3", episodes=1, warmup_steps=10_000), tmp_path / "rest", progress=False)
    buf = load_checkpoint(tmp_path / "rest" / LAST)["learner"]["buffers"]["main"]
    assert buf["size"] == 150
    term = buf["data"][:, 9 + 2 + 1 + 9]  # obs, act, rew, next_obs, terminated
    assert float(term.sum()) == 0.0

    monkeypatch.setattr(Learner, "explore", lambda self, obs, rng, warmup: np.array([1.0, 0.0]))
    train(tiny("td3", episodes=1, warmup_steps=10_000), tmp_path / "crash", progress=False)
    data = load_checkpoint(tmp_path / "crash" / LAST)["learner"]["buffers"]["main"]
    n = data["size"]
    term, rew = data["data"][:n, 9 + 2 + 1 + 9], data["data"][:n, 11]
    assert n < 150 and term[-1] == 1.0 and float(term[:-1].sum()) == 0.0
    assert rew[-1] == -150.0 and bool((rew[:-1] > -20).all())
    metrics = rows(tmp_path / "crash" / "metrics.csv")
    assert metrics[0] == list(METRICS_HEADER[:-1]) and metrics[1][3] == "0"


@pytest.mark.parametrize("algo", ["sgac", "td3", "mpddpg", "mpddpg-smbc"])
def test_same_seed_same_metrics(tmp_path, algo):
    cfg = tiny(algo, episodes=3)
    train(cfg, tmp_path / "a", progress=False)
    train(tiny(algo, episodes=3), tmp_path / "b", progress=False)
    assert rows(tmp_path / "a" / "metrics.csv") == rows(tmp_path / "b" / "metrics.csv")
    header = rows(tmp_path / "a" / "metrics.csv", drop_wall_time=False)[0]
    assert header == list(METRICS_HEADER)
    assert json.loads((tmp_path / "a" / "config.json").read_text())["algo"] == algo


class Interrupt(Exception):
    pass


class InterruptAfter(BaseCallback):
    """Raise after ``n`` episodes (after the run's own callbacks: the row is written): a crash."""

    def __init__(self, n: int) -> None:
        self.n = n

    def on_episode_end(self, trainer, result) -> None:
        if result.episode >= self.n:
            raise Interrupt


@pytest.mark.parametrize("algo", ["sgac", "mpddpg-smbc"])
def test_interrupted_then_resumed_equals_unbroken(tmp_path, algo):
    train(tiny(algo, episodes=5), tmp_path / "whole", progress=False)
    with pytest.raises(Interrupt):  # checkpoint at 2, row 3 extra
        train(tiny(algo, episodes=5), tmp_path / "broken", progress=False, callbacks=[InterruptAfter(3)])
    assert len(rows(tmp_path / "broken" / "metrics.csv")) == 4
    train(tiny(algo, episodes=5), tmp_path / "broken", resume=True, progress=False)
    for name in ("metrics.csv", "evaluations.csv"):
        assert rows(tmp_path / "whole" / name) == rows(tmp_path / "broken" / name)
    whole = load_checkpoint(tmp_path / "whole" / LAST)["learner"]["actor"]
    resumed = load_checkpoint(tmp_path / "broken" / LAST)["learner"]["actor"]
    assert all(torch.equal(whole[k], resumed[k]) for k in whole)


def test_a_finished_run_extended_by_resume_equals_a_longer_run(tmp_path):
    """``--resume --episodes N`` on a finished run (how docs/results/hp_sgac_case2.md got its 1500 episodes)."""
    train(tiny("sgac", episodes=6), tmp_path / "long", progress=False)
    train(tiny("sgac", episodes=4), tmp_path / "extended", progress=False)
    train(tiny("sgac", episodes=6), tmp_path / "extended", resume=True, progress=False)
    for name in ("metrics.csv", "evaluations.csv"):
        assert rows(tmp_path / "long" / name) == rows(tmp_path / "extended" / name)
    assert json.loads((tmp_path / "extended" / "config.json").read_text())["episodes"] == 6


@pytest.mark.parametrize("seed", [-1, 2**32, 2**40])
def test_bad_seed_is_refused_before_the_run_dir_exists(tmp_path, seed):
    with pytest.raises(UserError, match="^seed: "):
        tiny(seed=seed)
    cfg = tiny()
    cfg.seed = seed  # edited after construction: train validates again
    with pytest.raises(UserError, match="^seed: "):
        train(cfg, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_largest_seed_trains(tmp_path):
    train(tiny("td3", episodes=1, seed=MAX_SEED), tmp_path / "run", progress=False)
    assert len(rows(tmp_path / "run" / "metrics.csv")) == 2


@pytest.mark.parametrize("bad", [{"case": 99}, {"harbor": "no-such-harbor.json"}, {"lr": -1.0}])
def test_user_errors_leave_no_half_made_run_dir(tmp_path, bad):
    cfg = tiny("td3")
    for key, value in bad.items():
        setattr(cfg, key, value)
    with pytest.raises(UserError):
        train(cfg, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_resume_refuses_fewer_episodes_than_done_and_changes_nothing(tmp_path):
    run = tmp_path / "run"
    train(tiny("td3", episodes=3, checkpoint_every=1), run, progress=False)
    config, metrics = (run / "config.json").read_bytes(), (run / "metrics.csv").read_bytes()
    with pytest.raises(UserError, match="^2: .*3 episodes") as err:
        train(tiny("td3", episodes=2, checkpoint_every=1), run, resume=True, progress=False)
    assert "\n" not in str(err.value)
    assert (run / "config.json").read_bytes() == config and (run / "metrics.csv").read_bytes() == metrics
    train(tiny("td3", episodes=3, checkpoint_every=1), run, resume=True, progress=False)  # as many as done: a no-op
    assert rows(run / "metrics.csv") == [r[:-1] for r in csv.reader(metrics.decode().splitlines())]


def load_learner_benchmark():
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_learners.py"
    spec = importlib.util.spec_from_file_location("bench_learners", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_learner_benchmark_extends_a_run_too_short_to_measure():
    """One episode (at most 150 steps) cannot give 300 steps after the warm-up: the benchmark resumes the run
    with more episodes instead of failing, and does not count the first episode after a resume."""
    bench = load_learner_benchmark()
    rate, steps = bench.ours("td3", 1, "twin", "known", 16, warmup=20, min_steps=300)
    assert steps >= 300 and rate > 0
    runs = [(1, 30, 1.0), (2, 60, 2.0), (3, 100, 9.0), (4, 110, 9.5)]
    table = [{"episode": e, "steps": s, "wall_time": w} for e, s, w in runs]
    assert bench.measured(table, 40, resumed={2}) == (10, 0.5)  # episode 3 (after the resume at 2) skipped
    assert bench.measured(table, 0, resumed=set()) == (80, 8.5)


def test_learner_benchmark_counts_the_multiply_adds_of_an_update():
    """The bench's arithmetic of one update (its MMAC and matmul-limit columns) from the networks' widths:
    TD3 at batch 256 with the paper's 1 x 30 actor is 25.4 million multiply-adds (docs/benchmarks.md), and
    the actor's products follow its hidden widths (ACTOR_HIDDEN became a tuple; the bench had kept an int)."""
    bench = load_learner_benchmark()
    assert bench.ACTOR_WIDTHS == (9, 30, 2)
    assert round(bench.multiply_adds(bench.update_matmuls("td3", 256, 2)) / 1e6, 1) == 25.4
    assert bench.actor_forward(4) == [(4, 9, 30, 1), (4, 30, 2, 1)]
    assert bench.actor_backward(4) == [(2, 4, 30, 1), (4, 2, 30, 1), (30, 4, 9, 1)]


def test_learner_benchmark_times_the_training_env_step_alone():
    """The SGAC ceiling's environment share: a real step of the training env, resetting across episode ends."""
    bench = load_learner_benchmark()
    seconds = bench.env_step_time("twin", steps=160, repeats=1)  # more steps than an episode's T
    assert 1e-6 < seconds < 0.05


def test_learner_benchmark_times_label_env_step_and_update_in_the_loops_order():
    """The ceiling's pieces again, alternating as in training (label, env step, update), on a trained SGAC
    learner, with MPBE's optimiser as chosen."""
    bench = load_learner_benchmark()
    keep = bench.Keep()
    bench.ours("sgac", 1, "twin", "known", 16, warmup=20, min_steps=40, keep=keep, optimizer="mppi")
    learner = keep.trainer.learner
    assert learner.cfg.mpbe_optimizer == "mppi"
    updates = learner.updates
    label, env, update = bench.interleaved_times(learner, "twin", steps=20, repeats=2)
    assert all(1e-7 < t < 0.5 for t in (label, env, update)) and learner.updates == updates + 40


def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(BERTH + list(args), capture_output=True, text=True, timeout=300, **kw)


def test_killed_subprocess_resumes_to_the_same_metrics(tmp_path):
    common = ["--algo", "sgac", "--case", "1", "--seed", "1", "--backend", "twin", "--warmup-steps", "100",
              "--batch-size", "32", "--checkpoint-every", "1", "--eval-every", "2", "--model-updates", "5", "--quiet"]
    assert cli("train", "--episodes", "10", "--out", str(tmp_path / "whole"), *common).returncode == 0
    run = tmp_path / "killed"
    proc = subprocess.Popen(BERTH + ["train", "--episodes", "10", "--out", str(run), *common], stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if (run / "metrics.csv").is_file() and len(rows(run / "metrics.csv")) >= 3:  # header + 2 episodes
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(rows(run / "metrics.csv")) < 11
    done = cli("train", "--episodes", "10", "--out", str(run), "--resume", *common)
    assert done.returncode == 0, done.stderr
    assert rows(tmp_path / "whole" / "metrics.csv") == rows(run / "metrics.csv")


def test_cli_train_then_eval_prints_one_json_object(tmp_path):
    run = tmp_path / "run"
    out = cli("train", "--algo", "td3", "--case", "1", "--episodes", "2", "--seed", "0", "--out", str(run),
              "--backend", "twin", "--warmup-steps", "50", "--batch-size", "16", "--sigma", "0.4")
    assert out.returncode == 0, out.stderr
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["sigma"] == 0.4 and cfg["episodes"] == 2
    ev = cli("eval", str(run), "--episodes", "2", "--traj-out", str(tmp_path / "traj"), "--case", "2")
    assert ev.returncode == 0, ev.stderr
    result = json.loads(ev.stdout)  # stdout holds the JSON object alone
    assert set(result) >= {"episodes", "mean_return", "success_rate", "final_position_error", "final_heading_error",
                           "final_speed", "berthed_rate", "max_yaw_rate", "max_speed", "limit_violations", "heading_change"}
    assert result["format_version"] == 2  # with the unit-suffixed names (tests/test_user_cli.py)
    assert result["episodes"] == 2
    from fmu.trajectory import read_trajectory

    traj = read_trajectory(tmp_path / "traj" / "case2_episode000.csv")
    assert traj["X"][0] == 9.0 and traj["psi"][0] == pytest.approx(np.pi)
    assert traj.sidecar["controller"]["algo"] == "td3" and traj.sidecar["case"] == 2
    assert traj.sidecar["outcome"]["steps"] == len(traj) - 1
    assert "harbor" in traj.sidecar and traj.sidecar["step_size"] == 1.0


def test_cli_user_errors_are_one_line(tmp_path):
    run = tmp_path / "run"
    common = ["--algo", "td3", "--case", "1", "--episodes", "1", "--seed", "0", "--backend", "twin", "--quiet"]
    missing = cli("train", *common, "--out", str(run), "--resume")
    assert missing.returncode == 2 and "--resume" in missing.stderr and len(missing.stderr.strip().splitlines()) == 1
    assert cli("train", *common, "--out", str(run), "--warmup-steps", "20").returncode == 0
    again = cli("train", *common, "--out", str(run))
    assert again.returncode == 2 and "not empty" in again.stderr  # never overwrite work
    bad = cli("train", *common, "--out", str(tmp_path / "x"), "--batch-size", "0")
    assert bad.returncode == 2 and "--batch-size" in bad.stderr
    negative = cli("train", "--algo", "td3", "--case", "1", "--episodes", "1", "--seed", "-1", "--backend", "twin",
                   "--out", str(tmp_path / "x"))
    assert negative.returncode == 2 and "--seed" in negative.stderr and "Traceback" not in negative.stderr
    assert len(negative.stderr.strip().splitlines()) == 1 and not (tmp_path / "x").exists()
    (run / "checkpoints" / "last.pt").write_bytes(b"not a checkpoint")
    corrupt = cli("eval", str(run))
    assert corrupt.returncode == 2 and "corrupt or unreadable checkpoint" in corrupt.stderr
    assert "Traceback" not in corrupt.stderr
    nodir = cli("eval", str(tmp_path / "nowhere"))
    assert nodir.returncode == 2 and "nowhere" in nodir.stderr


@pytest.mark.slow
def test_short_sgac_run_lowers_its_final_distance(tmp_path):
    """40 episodes on case 1, seeds 0-2: the deterministic actor, tested every 10 episodes, gets
    closer to the berth than its ~9.2 m start by at least 2.5 m in the median seed, from its second
    test on. A single seed can stall for a while, and which one does depends on the machine's
    floating point, so the median of three is judged. With MPBE's horizon 10 (the default) the gains
    on 2026-12-22 were 8.6, 7.5 and 8.9 m; with the paper's H = 3 this test needed 60 episodes (3.2,
    4.0 and 1.3 m on 2026-12-21)."""
    import statistics

    gains = []
    for seed in (0, 1, 2):
        cfg = make_config(algo="sgac", backend="twin", episodes=40, seed=seed, eval_every=10, model="known")
        train(cfg, tmp_path / f"run{seed}", progress=False)
        start = float(next(csv.DictReader((tmp_path / f"run{seed}" / "metrics.csv").open()))["final_distance"])
        evaluations = [float(r["final_distance"]) for r in csv.DictReader((tmp_path / f"run{seed}" / "evaluations.csv").open())]
        assert len(evaluations) == 4
        gains.append(start - min(evaluations[1:]))
    assert statistics.median(gains) > 2.5, gains


@pytest.mark.parametrize("algo", ["sgac", "td3"])
def test_a_run_that_observes_the_drift_trains_resumes_and_evaluates(algo, tmp_path):
    """observe_drift end to end: 12 observations in the actor, the critics, the buffers and (SGAC) f_hat
    and MPBE's C rollout; a killed-and-resumed run gives the same metrics; eval reads the 12-input
    actor; it exports with the 12 inputs (tests/test_drift_export.py flies the FMU)."""
    from rlfd.runs.checkpoint import load_actor
    from rlfd.evaluation.evaluate import evaluate_run
    from rlfd.export.export import export

    current = '{"current": {"speed": [0.0, 0.025], "direction_deg": [0.0, 360.0]}}'
    cfg = tiny(algo, observe_drift=True, disturbance=current, episodes=4)
    whole = train(cfg, tmp_path / "whole", progress=False)
    keep = {}

    class Keep:
        def on_train_end(self, trainer):
            keep["learner"] = trainer.learner

    part = tmp_path / "part"
    train(tiny(algo, observe_drift=True, disturbance=current, episodes=2), part, progress=False)
    train(cfg, part, resume=True, progress=False, callbacks=[Keep()])
    assert rows(whole / "metrics.csv") == rows(part / "metrics.csv")
    learner = keep["learner"]
    assert learner.actor[0].in_features == 12 and learner.critic.weights[0].shape[1] == 14
    assert learner.buffers["main"].slices["obs"] == slice(0, 12)
    if algo == "sgac":
        assert learner.model.net[0].in_features == 12 and learner.mpbe.kernel is not None
    actor, _ = load_actor(whole)
    assert actor[0].in_features == 12
    assert evaluate_run(whole, episodes=1)["episodes"] == 1
    export(whole, tmp_path / "c.onnx")
    from fmu.fmi.annotations import read_provenance

    provenance = read_provenance(export(whole, tmp_path / "c.fmu"))
    assert provenance["observe_drift"] is True and provenance["network"].startswith("12-")
