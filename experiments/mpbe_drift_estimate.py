"""Does MPBE need an estimate of the disturbance? MPBE acting alone (the run's own actor, target
critic and dynamics model, from ``checkpoints/last.pt``) under a fixed current from the run's start
case, from 8 directions, planned two ways:

- as trained: the model predicts still water, or the average of the disturbances it was fitted on;
- with a one-step disturbance estimate: the model's error on the last transition (observed state
  minus the model's prediction of it from the previous state and the action applied), smoothed
  exponentially, is added to every predicted step of the rollouts.

The env (and its rate governor) is the run's own; only MPBE's planning differs. Prints and writes
one CSV row per (run, direction, variant): success (operating limits included), berthed, the final
position error and the largest yaw rate.

    python experiments/mpbe_drift_estimate.py runs/robustness/randomised/sgac_case1_seed0_ep700 ... \\
        --speed 10 --out docs/results/robustness/mpbe_drift.csv
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.errors import UserError  # noqa: E402
from fmu.files import write_csv  # noqa: E402
from rlfd.evaluation.robustness import TOP_SPEED, cell_probe_parser, weather_spec  # noqa: E402

SMOOTHING = 0.5  # weight of the newest one-step error in the estimate


def mpbe_policy(learner, env, seed: int, estimate: bool):
    """MPBE alone on ``env`` (observation -> action), optionally with the disturbance estimate."""
    expert = copy.copy(learner.mpbe)
    expert.nets = dict(expert.nets)
    expert.rng = np.random.default_rng(seed)
    actor, critic, model = expert.nets[np]
    offset = np.zeros(6)
    last: list[np.ndarray] = []

    if estimate:
        expert.nets[np] = (actor, critic, lambda s, a: model(s, a) + offset)

    def act(observation: np.ndarray) -> np.ndarray:
        nonlocal offset
        state = np.asarray(env.state, dtype=float)
        prev = np.asarray(env.prev_action, dtype=float)
        if estimate and last:  # the model's error on the transition just made
            error = state - model(last[0][None], prev[None])[0]
            offset[:] = (1 - SMOOTHING) * offset + SMOOTHING * error
        last[:] = [state]
        return expert.label(state[None], prev[None])[0]

    return act


def main() -> int:
    args = cell_probe_parser(__doc__.split("\n\n")[0], "run directories with checkpoints/last.pt",
                             out_required=True).parse_args()

    import torch

    from rlfd.config import TrainConfig
    from rlfd.evaluation.evaluate import load_learner
    from rlfd.envs.factory import make_env
    from rlfd.envs.episode import run_episode

    torch.set_num_threads(1)
    rows = []
    for run_dir in args.runs:
        cfg = TrainConfig.load(run_dir / "config.json")
        learner = None  # loaded once per run, with its first env (the task and harbor do not change)
        for k in range(args.directions):
            direction = k * 360.0 / args.directions
            spec = weather_spec(TOP_SPEED * args.speed / 100, direction)
            env = make_env(cfg, None, spec)
            learner = learner or load_learner(run_dir, cfg, env)
            if learner.mpbe is None:
                raise UserError(f"{run_dir}: {cfg.algo} has no MPBE")
            for estimate in (False, True):
                episode = run_episode(env, mpbe_policy(learner, env, cfg.seed + 3, estimate), seed=cfg.seed + 1000)
                rows.append({"run": str(run_dir), "algo": cfg.algo, "trained_disturbance": cfg.disturbance is not None,
                             "seed": cfg.seed, "case": cfg.case, "speed_percent": args.speed, "direction_deg": direction,
                             "estimate": estimate, "success": episode.success, "berthed": episode.berthed,
                             "final_position_error": episode.final_position_error,
                             "max_yaw_rate": float(episode.limits.get("max_yaw_rate", float("nan")))})
                print(json.dumps(rows[-1]), flush=True)
            env.close()
    write_csv(args.out, rows)
    for trained in sorted({r["trained_disturbance"] for r in rows}):
        for estimate in (False, True):
            mine = [r for r in rows if r["trained_disturbance"] == trained and r["estimate"] == estimate]
            print(f"trained {'with disturbance' if trained else 'in still water'}, estimate {estimate}: "
                  f"success {sum(r['success'] for r in mine)}/{len(mine)}, berthed {sum(r['berthed'] for r in mine)}/{len(mine)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
