"""How often do controllers under a current reach a berthed state at some step, and lose it before
the last one? Each run's shipped actor from its own start case under a fixed current from 8
directions: the trajectory's states are checked step by step with the task's own berthed test
(``fmu.task.is_berthed``: zone, speed, heading) and its operating limits.

- ``success``: the task's criterion, berthed at the last step and no limit violation (as ``berth
  robustness`` counts it);
- ``berthed_some_step``: berthed at some step, with no limit violation up to it and no contact or
  boundary violation (what a ship would count if its lines were made fast at the first berthed
  state); ``first_berthed_s`` is that step's time.

Each direction is also marked by whether a steady ship can keep station in the berth zone at all
(``rlfd.evaluation.robustness.drift_bound`` zero: the current within the heading tolerance of the berth axis).
Prints the totals per learner and per kind of direction, and writes one CSV row per (run, direction).

    python experiments/first_berth_probe.py docs/results/robustness/runs/still-water/sgac_* \\
        --speed 10 --out docs/results/robustness/first_berth.csv
"""

from __future__ import annotations

import math
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.errors import UserError  # noqa: E402
from fmu.files import write_csv  # noqa: E402
from rlfd.evaluation.robustness import TOP_SPEED, cell_probe_parser, drift_bound, load_runs, weather_spec  # noqa: E402

STATE = ("u", "v", "r", "X", "Y", "psi")


def first_berthed(rows: dict[str, list[float]], task, terminated_early: bool) -> float | None:
    """The time of the first recorded state that is berthed with no limit violation up to it; None if
    none is. A contact or boundary violation ends the episode, so every recorded state before the
    last is free of them, and the last one only if the episode ran to T."""
    import numpy as np

    from fmu.task import is_berthed
    from fmu.limits import exceeds_limits

    states = np.column_stack([rows[name] for name in STATE])
    clean = np.cumsum(exceeds_limits(states, task.limits)) == 0
    berthed = is_berthed(states, task, False) & clean
    if terminated_early:
        berthed[-1] = False
    hits = np.flatnonzero(berthed)
    return float(rows["time"][hits[0]]) if hits.size else None


def main() -> int:
    args = cell_probe_parser(__doc__.split("\n\n")[0], "run directories with an actor snapshot").parse_args()
    import torch

    from rlfd.envs.factory import make_env
    from rlfd.envs.episode import run_episode

    torch.set_num_threads(1)
    rows = []
    try:
        speed = TOP_SPEED * args.speed / 100
        for run_dir, cfg, actor in load_runs(args.runs):
            for k in range(args.directions):
                direction = k * 360.0 / args.directions
                env = make_env(cfg, None, weather_spec(speed, direction))
                episode = run_episode(env, actor, seed=cfg.seed + 1000, record=True)
                first = first_berthed(episode.rows, env.task, episode.reason != "truncated")
                keeps_station = drift_bound(speed, math.radians(direction), env.task.target[5]) <= 1e-12
                env.close()
                rows.append({"run": str(run_dir), "algo": cfg.algo, "trained_disturbance": cfg.disturbance is not None,
                             "seed": cfg.seed, "case": cfg.case, "speed_percent": args.speed,
                             "direction_deg": direction, "station_keeping_possible": keeps_station,
                             "success": episode.success, "berthed_some_step": first is not None,
                             "first_berthed_s": first if first is not None else math.nan})
    except UserError as exc:
        print(f"first_berth_probe: error: {exc}", file=sys.stderr)
        return 2
    groups: dict[tuple[str, bool], list[dict]] = defaultdict(list)
    for row in rows:
        learner = f"{row['algo']} ({'trained with disturbance' if row['trained_disturbance'] else 'still water'})"
        groups[(learner, row["station_keeping_possible"])].append(row)
    for (learner, keeps), mine in sorted(groups.items()):
        kind = "station keeping possible" if keeps else "drifting"
        print(f"{learner:34s} {kind:25s}: {len(mine):3d} cells, success at T in {sum(r['success'] for r in mine):3d}, "
              f"berthed at some step in {sum(r['berthed_some_step'] for r in mine):3d}")
    if args.out is not None and rows:
        write_csv(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
