"""The one training loop for every learner (Algorithms 2 and 3 and TD3): episodes over one berthing env.

Per environment step: the learner's behaviour policy chooses (and MPBE labels where the learner
needs it), the env steps, the transition is stored, and — after the warm-up — exactly one gradient
update follows. Terminated transitions are stored with terminated = 1 (no bootstrap); reaching the
time limit T is truncation and bootstraps. The env is driven and reset by hand (no vector-env
autoreset). Every ``eval_every`` episodes the deterministic actor is tested on a separate env.

Run directory (CONVENTIONS §6): ``config.json``, ``metrics.csv`` (one row per training episode),
``evaluations.csv`` (one row per evaluation, same header: return/success/final_distance are the
test episodes' means), ``checkpoints/last.pt`` and ``checkpoints/actor_epNNNNN.pt`` at evaluations.
Every user mistake (config, harbor, case, ``--out``, a resume that does not fit) is refused before the
run directory is created or its ``config.json`` rewritten.
"""

from __future__ import annotations

import csv
import os
import random
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np
import torch

from fmu.errors import UserError
from rlfd.algos import make_learner
from rlfd.checkpoint import LAST, load_checkpoint, save_checkpoint
from rlfd.config import TrainConfig
from rlfd.dynamics import KnownModel
from rlfd.evaluate import make_env, run_episode
from rlfd.mpbe import harbor_rule

METRICS_HEADER = ("episode", "steps", "return", "success", "final_distance", "lambda", "wall_time")
SUCCESS_WINDOW = 50


class Interrupt(Exception):
    """Raised by ``train(stop_after=...)``: simulates a kill after that many episodes (tests)."""


def check_run_dir(run_dir: Path, cfg: TrainConfig, resume: bool) -> TrainConfig:
    """Refuse a bad ``--out``/``--resume`` without writing anything; returns the config to run."""
    if not resume:
        if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
            raise UserError(f"--out {run_dir}: exists and is not empty (use --resume to continue it, or a new --out)")
        return cfg
    if not (run_dir / LAST).is_file():
        raise UserError(f"--resume: {run_dir / LAST} does not exist (nothing to resume)")
    config_path = run_dir / "config.json"
    saved = TrainConfig.load(config_path)
    mine, theirs = cfg.to_dict(), saved.to_dict()
    differ = [k for k in mine if k != "episodes" and mine[k] != theirs[k]]
    if differ:
        raise UserError(f"--resume: {config_path} differs in {', '.join(differ)}; resume with the run's own settings")
    saved.episodes = cfg.episodes  # resuming may extend a run (never shorten it: checked against the checkpoint)
    return saved


def write_run_dir(run_dir: Path, cfg: TrainConfig, resume: bool) -> None:
    """Create the run directory (fresh run) and write ``config.json``: only after every check passed."""
    try:
        if not resume:
            (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        cfg.save(run_dir / "config.json")
    except OSError as exc:
        raise UserError(f"--out {run_dir}: cannot write ({exc.strerror})") from None


def restore(learner, path: Path, cfg: TrainConfig, rng: np.random.Generator, env) -> tuple[int, int, float, list]:
    """Load ``last.pt`` into the learner and the generators; (episode, total_steps, wall_time, recent successes)."""
    ckpt = load_checkpoint(path)
    try:
        episode = int(ckpt["episode"])
        if cfg.episodes < episode:
            raise UserError(f"--episodes {cfg.episodes}: {path} already holds {episode} episodes; "
                            f"resume with --episodes >= {episode}")
        learner.load_state_dict(ckpt["learner"])
        states = ckpt["rng"]
        torch.set_rng_state(states["torch"])
        rng.bit_generator.state = states["numpy"]
        random.setstate(states["python"])
        env.unwrapped.np_random.bit_generator.state = states["env"]
        return episode, int(ckpt["total_steps"]), float(ckpt["wall_time"]), list(ckpt["recent_success"])
    except (KeyError, RuntimeError, ValueError, TypeError, AssertionError) as exc:
        raise UserError(f"{path}: checkpoint does not match this run ({type(exc).__name__}: {exc})") from None


def _keep_rows(path: Path, episodes: int) -> None:
    """Drop rows after ``episodes`` (written after the checkpoint we resume from); atomic rewrite."""
    if not path.is_file():
        return
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    kept = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= episodes]
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as handle:
        csv.writer(handle).writerows(kept)
    os.replace(tmp, path)


def _open_csv(path: Path):
    new = not path.is_file()
    handle = path.open("a", newline="")
    writer = csv.writer(handle)
    if new:
        writer.writerow(METRICS_HEADER)
    return handle, writer


def train(cfg: TrainConfig, run_dir: str | os.PathLike, resume: bool = False, progress: bool = True,
          stop_after: int | None = None) -> Path:
    """Train ``cfg`` into ``run_dir`` (or continue it with ``resume``); returns the run directory."""
    from tqdm import tqdm

    run_dir = Path(run_dir)
    cfg.validate()  # a config edited after construction (every UserError comes before run_dir is touched)
    env, eval_env = make_env(cfg), make_env(cfg)  # bad harbor or case
    try:
        cfg = check_run_dir(run_dir, cfg, resume)
        torch.set_num_threads(1)
        random.seed(cfg.seed)
        np.random.seed(cfg.seed)
        rng = np.random.default_rng(cfg.seed)  # exploration noise and warm-up actions
        learner = make_learner(cfg, env.task, harbor_rule(env.harbor), KnownModel(env.vessel))
        env.reset(seed=cfg.seed)
        episode, total_steps, wall_offset = 0, 0, 0.0
        recent = deque(maxlen=SUCCESS_WINDOW)
        if resume:
            episode, total_steps, wall_offset, done = restore(learner, run_dir / LAST, cfg, rng, env)
            recent.extend(done)
        write_run_dir(run_dir, cfg, resume)
    except BaseException:
        env.close()
        eval_env.close()
        raise
    if resume:
        for name in ("metrics.csv", "evaluations.csv"):
            _keep_rows(run_dir / name, episode)

    metrics_file, metrics = _open_csv(run_dir / "metrics.csv")
    start = time.perf_counter()

    def wall() -> float:
        return wall_offset + time.perf_counter() - start

    def checkpoint() -> None:
        save_checkpoint(run_dir / LAST, {
            "config": cfg.to_dict(), "episode": episode, "total_steps": total_steps, "wall_time": wall(),
            "learner": learner.state_dict(), "recent_success": list(recent),
            "rng": {"torch": torch.get_rng_state(), "numpy": rng.bit_generator.state, "python": random.getstate(),
                    "env": env.unwrapped.np_random.bit_generator.state},
        })

    def evaluate() -> None:
        eps = [run_episode(eval_env, learner.actor, seed=cfg.seed + 1000 + i) for i in range(cfg.eval_episodes)]
        handle, writer = _open_csv(run_dir / "evaluations.csv")
        with handle:
            writer.writerow([episode, total_steps, np.mean([e.ret for e in eps]), np.mean([e.success for e in eps]),
                             np.mean([e.final_position_error for e in eps]), learner.lam, round(wall(), 3)])
        torch.save(learner.actor.state_dict(), run_dir / "checkpoints" / f"actor_ep{episode:05d}.pt")

    bar = tqdm(total=cfg.episodes, initial=episode, desc=cfg.algo, unit="ep", file=sys.stderr, disable=not progress,
               dynamic_ncols=True)
    steps_at_start = total_steps
    try:
        while episode < cfg.episodes:
            obs, info = env.reset()
            state = np.asarray(info["state"], dtype=float)
            prev = np.zeros(2)
            ret, k = 0.0, 0
            while True:
                warmup = total_steps < cfg.warmup_steps
                decision = learner.behaviour(k, obs, state, prev, rng, warmup)
                next_obs, r, terminated, truncated, info = env.step(decision.action)
                next_state = np.asarray(info["state"], dtype=float)
                if not np.isfinite(next_state).all():  # diverged: keep the env's last sane state
                    next_state = np.asarray(env.state, dtype=float)
                learner.store(decision, obs, next_obs, r, terminated, state, prev, next_state)  # truncation bootstraps
                total_steps += 1
                k += 1
                ret += r
                if not warmup and learner.ready():
                    learner.update()  # one gradient update per environment step
                obs, state, prev = next_obs, next_state, np.asarray(info["prev_action"], dtype=float)
                if terminated or truncated:
                    break
            learner.end_episode()  # f_hat training (Algorithm 2 step 19, Algorithm 3 step 14)
            episode += 1
            recent.append(bool(info["success"]))
            metrics.writerow([episode, total_steps, ret, int(info["success"]), info["final_position_error"],
                              learner.lam, round(wall(), 3)])
            metrics_file.flush()
            if episode % cfg.eval_every == 0 or episode == cfg.episodes:
                evaluate()
            if episode % cfg.checkpoint_every == 0 or episode == cfg.episodes:
                checkpoint()
            rate = (total_steps - steps_at_start) / max(1e-9, wall() - wall_offset)
            bar.update(1)
            bar.set_postfix(ret=f"{ret:.1f}", succ=f"{np.mean(recent):.2f}", sps=f"{rate:.0f}", lam=f"{learner.lam:.2f}")
            if stop_after is not None and episode >= stop_after and episode < cfg.episodes:
                raise Interrupt(f"stopped after {episode} episodes")
    finally:
        bar.close()
        metrics_file.close()
        env.close()
        eval_env.close()
    return run_dir
