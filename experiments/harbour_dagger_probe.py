"""Probe: does a DAgger phase after SGAC close the last few per cent of the harbour-wide test?
(docs/harbour-wide.md, "What was tried"; a probe on a tuning seed, not a result.)

The harbour-wide SGAC students of the capped NMPC expert fail from 3-12 % of the held-out poses, nearly
all by crossing the redundancy line from hard starts near a wall, while the expert itself berths from
all 200. SGAC's actor learns from the expert's labels only through the imitation term of its loss,
weighed by the dual variable, beside the critic's gradient. This probe takes a finished run's actor and
runs DAgger on it: episodes of the actor from start poses drawn from the region (a probe seed, never the
held-out entropy), every visited state labelled by the run's own NMPC expert (N = 30, 10 iterations; or
another iteration cap, ``--label-iters``),
the labels aggregated, the actor fitted to them by least squares; then the 200 held-out poses.

    .venv/bin/python experiments/harbour_dagger_probe.py RUN [--iterations 8] [--episodes 20] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fmu.harbor.approach import draw_pose  # noqa: E402
from rlfd.config import load_run_config  # noqa: E402
from rlfd.envs.episode import run_episode  # noqa: E402
from rlfd.envs.factory import make_env  # noqa: E402
from rlfd.evaluation.pose_test import pose_set, run_poses, summary  # noqa: E402
from rlfd.mpbe.nmpc import NMPC  # noqa: E402
from rlfd.mpbe.nmpc_harbour import harbour_boxes  # noqa: E402
from rlfd.networks.nets import make_actor  # noqa: E402
from rlfd.runs.checkpoint import _load_dict, fit_actor, load_actor  # noqa: E402

PROBE_SEED = 777_000  # the probe's start poses: a generator of their own (with the run's seed), disjoint from the held-out entropy


def snapshot_actor(run: Path, cfg, episode: int):
    """The run's actor as its snapshot ``checkpoints/actor_epNNNNN.pt`` of ``episode`` holds it."""
    path = run / "checkpoints" / f"actor_ep{episode:05d}.pt"
    actor = make_actor(9 if not cfg.observe_drift else 12, hidden=cfg.actor_hidden)
    fit_actor(actor, _load_dict(path, "actor snapshot"), path)
    return actor.eval()


def labelled_episode(env, actor, expert: NMPC, start: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], bool]:
    """One episode of the actor from ``start``; every visited observation with the expert's action there."""
    observations, labels = [], []

    def act(observation: np.ndarray) -> np.ndarray:
        if env.steps == 0:
            expert.reset()
        observations.append(np.asarray(observation, dtype=np.float32).copy())
        labels.append(np.asarray(expert.act(env.state, env.prev_action), dtype=np.float32))
        with torch.no_grad():
            return actor(torch.as_tensor(observation, dtype=torch.float32)).numpy().astype(np.float64)

    episode = run_episode(env, act, seed=0, start_state=start)
    return observations, labels, bool(episode.success)


def fit(actor, observations: np.ndarray, labels: np.ndarray, steps: int, lr: float, rng: np.random.Generator) -> float:
    """Least squares of the actor's output on the labels (Adam, batches of 256); the last batch's loss."""
    actor.train()
    optimiser = torch.optim.Adam(actor.parameters(), lr=lr)
    obs, lab = torch.as_tensor(observations), torch.as_tensor(labels)
    loss = torch.zeros(())
    for _ in range(steps):
        batch = torch.as_tensor(rng.integers(0, len(obs), size=min(256, len(obs))))
        loss = ((actor(obs[batch]) - lab[batch]) ** 2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    actor.eval()
    return float(loss.detach())


def held_out(env, actor, states: np.ndarray, description: str) -> dict:
    with torch.no_grad():
        return summary(run_poses(env, actor, states), description)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=20, help="labelled episodes per iteration")
    parser.add_argument("--steps", type=int, default=500, help="gradient steps per iteration")
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--poses", default="200", help="the held-out test (berth eval --starts)")
    parser.add_argument("--test-every", type=int, default=4, help="iterations between held-out tests")
    parser.add_argument("--from-episode", type=int, default=None,
                        help="start from the run's actor snapshot of this episode (default: its final actor)")
    parser.add_argument("--pose-seed", choices=("fixed", "run"), default="fixed",
                        help="the start poses' generator: PROBE_SEED alone (the first probe's) or with the run's seed")
    parser.add_argument("--test-first", action=argparse.BooleanOptionalAction, default=True,
                        help="test the starting actor on the held-out poses too")
    parser.add_argument("--label-iters", type=int, default=None,
                        help="IPOPT's cap for the labels (default: the run's expert's, nmpc_max_iter)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = load_run_config(args.run)
    env = make_env(cfg, None, None)
    if args.from_episode is None:
        actor, trained = load_actor(args.run, cfg)
    else:
        actor, trained = snapshot_actor(args.run, cfg, args.from_episode), args.from_episode
    water, box = harbour_boxes(env.harbor)
    expert = NMPC(env.task, water, box, hull=env.hull, horizon=cfg.nmpc_horizon,
                  max_iter=args.label_iters or cfg.nmpc_max_iter,
                  harbor=env.harbor)
    states, description = pose_set(args.poses, env.harbor, env.hull)
    rng = np.random.default_rng(PROBE_SEED if args.pose_seed == "fixed" else [PROBE_SEED, cfg.seed])
    log: dict = {"run": str(args.run), "trained_episodes": trained, "args": {k: str(v) for k, v in vars(args).items()},
                 "tests": []}
    start = time.perf_counter()
    if args.test_first:
        test = held_out(env, actor, states, description)
        log["tests"].append({"iteration": 0, "success_rate": test["success_rate"], "reasons": test["reasons"],
                             "median_final_position_error": test["median_final_position_error"]})
        print(f"iteration 0 (the run's actor): held-out {test['success_rate']:.3f} {test['reasons']}", flush=True)
    observations: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    for iteration in range(1, args.iterations + 1):
        wins = 0
        for _ in range(args.episodes):
            o, a, won = labelled_episode(env, actor, expert, draw_pose(env.harbor, env.harbor.approach, rng, env.hull))
            observations += o
            labels += a
            wins += won
        loss = fit(actor, np.stack(observations), np.stack(labels), args.steps, args.lr, rng)
        line = (f"iteration {iteration}: {wins}/{args.episodes} labelled episodes succeeded, {len(labels)} labels, "
                f"loss {loss:.2e}, {time.perf_counter() - start:.0f} s")
        if (args.test_every and iteration % args.test_every == 0) or iteration == args.iterations:
            test = held_out(env, actor, states, description)
            log["final"] = test
            log["tests"].append({"iteration": iteration, "labels": len(labels), "success_rate": test["success_rate"],
                                 "reasons": test["reasons"],
                                 "median_final_position_error": test["median_final_position_error"],
                                 "seconds": time.perf_counter() - start})
            line += f"; held-out {test['success_rate']:.3f} {test['reasons']}"
        print(line, flush=True)
    env.close()
    if args.json is not None:
        args.json.write_text(json.dumps(log, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
