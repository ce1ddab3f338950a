"""Probe: does the mean action of several harbour-wide students fail less than each of them?
(docs/harbour-wide.md, "Where the students fail"; the tuning seeds' shipped actors, no training: a probe,
not a result.)

The NMPC-taught students fail mostly from poses that other seeds' actors berth from
(experiments/harbour_failure_overlap.py). If their errors are that independent, the mean of their actions
should fail less often than any one of them. This tests that on the 200 held-out poses: every actor
alone, their mean, and each mean that leaves one actor out. With ``--snapshots K``, for each run instead: the
mean of its own last K actor snapshots (``checkpoints/actor_epNNNNN.pt``, a full run's; one run, no more
training), beside its final actor.

    .venv/bin/python experiments/harbour_ensemble_probe.py docs/results/harbour-nmpc-cap/runs/nmpc-cap10/sgac-seed1{0,1,2,3}
    .venv/bin/python experiments/harbour_ensemble_probe.py runs/harbour-width/nmpc-cap10-actor256x2/sgac-seed1{1,2,3} --snapshots 4
"""

from __future__ import annotations

import argparse
import sys
from itertools import combinations
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rlfd.config import load_run_config  # noqa: E402
from rlfd.envs.factory import make_env  # noqa: E402
from rlfd.evaluation.pose_test import pose_set, run_poses  # noqa: E402
from rlfd.networks.nets import make_actor  # noqa: E402
from rlfd.runs.checkpoint import fit_actor, load_actor  # noqa: E402


def mean_policy(actors: list[torch.nn.Module]):
    """observation -> the mean of the actors' deterministic actions."""
    def act(observation: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            obs = torch.as_tensor(observation, dtype=torch.float32)
            return torch.stack([a(obs) for a in actors]).mean(0).numpy().astype(np.float64)
    return act


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="runs of one variant, different seeds")
    parser.add_argument("--poses", default="200", help="berth eval --starts's N or pose file (default 200)")
    parser.add_argument("--snapshots", type=int, default=0, help="each run's own last K snapshots instead")
    args = parser.parse_args()
    torch.set_num_threads(1)
    configs = [load_run_config(r) for r in args.runs]
    actors = [load_actor(r, c)[0] for r, c in zip(args.runs, configs)]
    env = make_env(configs[0])
    states, description = pose_set(args.poses, env.harbor, env.hull)
    print(f"{description}; the env of {args.runs[0]}")

    def wins(policy) -> int:
        return sum(r.success for r in run_poses(env, policy, states))

    if args.snapshots:
        for run, cfg, actor in zip(args.runs, configs, actors):
            files = sorted((run / "checkpoints").glob("actor_ep*.pt"))[-args.snapshots:]
            snapshots = []
            for file in files:
                snapshot = make_actor(actor[0].in_features, hidden=cfg.actor_hidden)
                fit_actor(snapshot, torch.load(file, map_location="cpu", weights_only=True), file)
                snapshots.append(snapshot.eval())
            names = ", ".join(f.stem.removeprefix("actor_ep").lstrip("0") for f in files)
            print(f"  seed {cfg.seed}: alone {wins(actor)}, the mean of its snapshots of episodes {names}: "
                  f"{wins(mean_policy(snapshots))}")
        env.close()
        return

    for run, actor in zip(args.runs, actors):
        print(f"  alone, seed {load_run_config(run).seed}: {wins(actor)}")
    everyone = range(len(actors))
    print(f"  the mean of all {len(actors)}: {wins(mean_policy(actors))}")
    if len(actors) > 2:
        for kept in combinations(everyone, len(actors) - 1):
            seeds = ", ".join(str(configs[i].seed) for i in kept)
            print(f"  the mean of seeds {seeds}: {wins(mean_policy([actors[i] for i in kept]))}")
    env.close()


if __name__ == "__main__":
    main()
