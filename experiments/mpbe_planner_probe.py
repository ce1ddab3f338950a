"""Is a failing SGAC run's expert limited by its planner or by what it learned? MPBE acting alone
from the run's own start case with the run's own actor, target critic and dynamics model (from
``checkpoints/last.pt``), planned by several searches: the run's own (H = 3 steps, M = 10
sequences, random shooting), the cross-entropy method, and longer horizons and more sequences.

The env, the rate governor and the scoring (eq. 23: model rewards, then gamma^H times the target
critic) are the run's; only the search differs. A planner that berths where the run's own does not
shows that a better expert at training time could teach the actor what the default one cannot.
Prints and writes one CSV row per (run, planner): success (operating limits included), the final
position error and Y (the berth zone is 0.75 <= Y <= 1.25 m in the paper harbour).

    python experiments/mpbe_planner_probe.py runs/levers/defaults/sgac-case1-seed10 ... --out probe.csv
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.errors import UserError  # noqa: E402
from fmu.files import write_csv  # noqa: E402

# name: (horizon H, sequences M, optimizer)
PLANNERS = {
    "run's own (H 3, M 10)": (3, 10, "shooting"),
    "CEM (H 3, M 10, 3 rounds)": (3, 10, "cem"),
    "H 3, M 100": (3, 100, "shooting"),
    "H 10, M 10": (10, 10, "shooting"),
    "H 10, M 30": (10, 30, "shooting"),
    "H 6, M 100": (6, 100, "shooting"),
    "H 10, M 100": (10, 100, "shooting"),
}


def planner_policy(learner, env, horizon: int, sequences: int, optimizer: str, seed: int):
    """A fresh MPBE on the learner's actor, target critic and model, acting alone on ``env``."""
    from rlfd.mpbe.mpbe import MPBE

    own = learner.mpbe
    cfg = learner.cfg
    expert = MPBE(learner.actor, learner.critic_target, learner.model, learner.task, cfg.gamma, cfg.sigma,
                  sequences, horizon, cfg.include_actor, own.terminates, seed=seed, governor=own.governor,
                  optimizer=optimizer, iterations=cfg.cem_iterations, elites=cfg.cem_elites)

    def act(observation: np.ndarray) -> np.ndarray:
        state = np.asarray(env.state, dtype=float)[None]
        return expert.label(state, np.asarray(env.prev_action, dtype=float)[None])[0]

    return act


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path, nargs="+", help="SGAC run directories with checkpoints/last.pt")
    parser.add_argument("--out", type=Path, default=None, help="CSV of the rows")
    args = parser.parse_args()
    import torch

    from rlfd.config import TrainConfig
    from rlfd.evaluation.evaluate import load_learner
    from rlfd.envs.factory import make_env
    from rlfd.envs.episode import run_episode

    torch.set_num_threads(1)
    rows = []
    try:
        for run_dir in args.runs:
            cfg = TrainConfig.load(run_dir / "config.json")
            env = make_env(cfg)
            learner = load_learner(run_dir, cfg, env)
            if learner.mpbe is None:
                raise UserError(f"{run_dir}: {cfg.algo} has no MPBE")
            for name, (horizon, sequences, optimizer) in PLANNERS.items():
                act = planner_policy(learner, env, horizon, sequences, optimizer, cfg.seed + 3)
                episode = run_episode(env, act, seed=cfg.seed + 1000)
                row = {"run": str(run_dir), "seed": cfg.seed, "case": cfg.case, "planner": name,
                       "success": episode.success, "final_position_error": round(episode.final_position_error, 3),
                       "final_Y": round(float(env.state[4]), 3)}
                rows.append(row)
                print(", ".join(f"{k} {v}" for k, v in row.items()), flush=True)
    except UserError as exc:
        print(f"mpbe_planner_probe: error: {exc}", file=sys.stderr)
        return 2
    if args.out is not None and rows:
        write_csv(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
