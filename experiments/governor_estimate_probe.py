"""Does the rate governor need an estimate of the disturbance to keep the yaw-rate limit under a
current? Each run's shipped actor from its own start case under a fixed current from 8 directions,
with the run's governor two ways:

- as trained: the one-step prediction of eq. (5) in still water (``fmu.limits.govern``);
- with a one-step estimate (``governor_estimate``, as ``berth eval --governor-estimate`` runs it): the
  yaw moment that explains the last step (``fmu.limits.yaw_disturbance_estimate``, the residual of
  eq. (5) from the previous state and the applied tau_r) is added to the prediction
  (``govern(..., yaw_disturbance=...)``); none on the first step.

The actor, the env and the current are the same for both; only the governor differs. Prints the
per-variant totals (cells above the 5 deg/s limit, the largest yaw rate, successes) and writes one
CSV row per (run, direction, variant).

    python experiments/governor_estimate_probe.py docs/results/robustness/runs/randomised/td3_* \\
        --speed 10 --out docs/results/robustness/governor_estimate.csv
"""

from __future__ import annotations

import math
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.errors import UserError  # noqa: E402
from fmu.files import write_csv  # noqa: E402
from rlfd.evaluation.robustness import TOP_SPEED, cell_probe_parser, load_runs, weather_spec  # noqa: E402


def main() -> int:
    args = cell_probe_parser(__doc__.split("\n\n")[0], "governed run directories with an actor snapshot").parse_args()
    import torch

    from rlfd.envs.factory import make_env
    from rlfd.envs.episode import run_episode

    torch.set_num_threads(1)
    rows = []
    try:
        runs = load_runs(args.runs)
        for run_dir, cfg, _ in runs:
            if cfg.limit_handling != "governor":
                raise UserError(f"{run_dir}: trained with limit_handling {cfg.limit_handling!r}, not the governor")
        for run_dir, cfg, actor in runs:
            for k in range(args.directions):
                direction = k * 360.0 / args.directions
                spec = weather_spec(TOP_SPEED * args.speed / 100, direction)
                for estimate in (False, True):
                    env = make_env(cfg, None, spec, governor_estimate=estimate)
                    episode = run_episode(env, actor, seed=cfg.seed + 1000)
                    env.close()
                    rows.append({"run": str(run_dir), "algo": cfg.algo, "seed": cfg.seed, "case": cfg.case,
                                 "speed_percent": args.speed, "direction_deg": direction, "estimate": estimate,
                                 "success": episode.success, "berthed": episode.berthed,
                                 "max_yaw_rate": float(episode.limits.get("max_yaw_rate", math.nan)),
                                 "limit_violations": int(episode.limits.get("limit_violations", 0))})
    except UserError as exc:
        print(f"governor_estimate_probe: error: {exc}", file=sys.stderr)
        return 2
    for estimate in (False, True):
        mine = [r for r in rows if r["estimate"] is estimate]
        above = sum(r["max_yaw_rate"] > 5.0 for r in mine)
        print(f"{'with the estimate' if estimate else 'as trained':18s}: {above} of {len(mine)} cells above 5 deg/s, "
              f"largest {max(r['max_yaw_rate'] for r in mine):.2f} deg/s; success in {sum(r['success'] for r in mine)}, "
              f"berthed in {sum(r['berthed'] for r in mine)}")
    if args.out is not None and rows:
        write_csv(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
