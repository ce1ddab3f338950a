"""NMPC on the harbour-wide current test (docs/harbour-wide.md, the current stage): held-out poses x current
directions, a current of P % of the top speed and a wind blowing the same way, the grid of
``berth robustness RUN --starts N --speeds P --directions K --wind W --moor``, so that NMPC's row stands
beside the learned controllers' on the same cells (docs/nmpc.md, "A drift estimate").

    python scripts/nmpc_current_grid.py --starts 100 --directions 8 --speed 10 --wind 1.0 --estimate-drift \\
        --out docs/results/nmpc/current_grid_drift.json
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.errors import UserError  # noqa: E402
from fmu.files import atomic_write, check_output_file  # noqa: E402
from rlfd.evaluation.robustness import TOP_SPEED  # noqa: E402  (berth robustness --speeds are % of it)


def grid(starts: str, directions: int, speed: float, wind: float, moor: bool, estimate_drift: bool, max_iter: int,
         progress: bool) -> dict:
    """Every cell's pose test (rlfd.evaluation.pose_test) per direction, and the pooled success with its interval."""
    from fmu.harbor.harbor import paper_harbor
    from fmu.vessel import PAPER_HULL
    from rlfd.envs.berthing import BerthingEnv
    from rlfd.evaluation.pose_test import pose_set, run_poses, summary
    from rlfd.evaluation.stats import wilson
    from rlfd.mpbe.nmpc import casadi_module, nmpc_policy
    from rlfd.task import task_from_harbor

    casadi_module()
    harbor = paper_harbor()
    task = replace(task_from_harbor(harbor), moor_at_berth=moor)
    cells, wins, total, solves = [], 0, 0, []
    states, description = pose_set(starts, harbor, PAPER_HULL)  # the same held-out poses in every direction
    for k in range(directions):
        direction = k * 360.0 / directions
        environment = {"current": {"speed": TOP_SPEED * speed / 100.0, "direction_deg": direction}}
        if wind > 0:
            environment["wind"] = {"speed": wind, "direction_deg": direction}
        env = BerthingEnv(harbor=harbor, backend="fmu", environment=environment, task=task)
        act, controller = nmpc_policy(env, max_iter=max_iter, estimate_drift=estimate_drift)
        result = summary(run_poses(env, act, states, progress=progress), description)
        env.close()
        n = len(result["results"])
        wins += round(result["success_rate"] * n)
        total += n
        solves += controller.record.times
        cells.append({"direction_deg": direction, **{key: result[key] for key in
                      ("success_rate", "success_interval_95", "berthed_rate", "median_final_position_error",
                       "max_yaw_rate_deg_s", "reasons")}})
    low, high = wilson(wins, total)
    ms = sorted(1e3 * t for t in solves)
    return {"controller": {"kind": "nmpc", "estimate_drift": estimate_drift, "max_iter": max_iter, "moor_at_berth": moor},
            "starts": starts, "directions": directions, "current_percent": speed, "wind_m_s": wind,
            "success": wins, "cells": total, "success_rate": wins / total, "success_interval_95": [low, high],
            "solve_ms_median": ms[len(ms) // 2] if ms else None, "per_direction": cells}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--starts", default="100", help="N held-out poses of the approach region, or a pose CSV")
    parser.add_argument("--directions", type=int, default=8)
    parser.add_argument("--speed", type=float, default=10.0, help="the current in %% of the top speed (0.25 m/s)")
    parser.add_argument("--wind", type=float, default=1.0, help="m/s, blowing the same way as the current")
    parser.add_argument("--no-moor", dest="moor", action="store_false", help="the paper's task instead of mooring")
    parser.add_argument("--estimate-drift", action="store_true", help="NMPC with its drift estimate")
    parser.add_argument("--max-iter", type=int, default=10)
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--out", type=Path, required=True, help="the JSON")
    args = parser.parse_args()
    try:
        if not 1 <= args.directions <= 360 or not 0 <= args.speed <= 100 or not 0 <= args.wind <= 30:
            raise UserError("--directions 1-360, --speed 0-100 (%), --wind 0-30 (m/s)")
        check_output_file(args.out)
        data = grid(args.starts, args.directions, args.speed, args.wind, args.moor, args.estimate_drift,
                    args.max_iter, not args.quiet)
    except UserError as exc:
        print(f"nmpc_current_grid: error: {exc}", file=sys.stderr)
        return 2
    data["command"] = "python scripts/nmpc_current_grid.py " + " ".join(sys.argv[1:])
    atomic_write(args.out, json.dumps(data, indent=1) + "\n")
    print(f"{data['success']} of {data['cells']} cells succeed ({100 * data['success_rate']:.0f} %); {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
