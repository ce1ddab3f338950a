"""Do the exported controller FMUs fly as ``berth eval`` does under a current?
Each run's actor from its own case at a fixed current from 8 directions, three ways:

- ``eval``: the torch actor in the env (``berth eval --disturbance``);
- ``feedthrough``: ``berth export --feedthrough`` in ``berth simulate`` (FMUs only);
- ``predictive``: the default ``berth export`` in ``berth simulate``.

All three with the run's own governor estimate and task unless ``--governor-estimate`` /
``--no-governor-estimate`` or ``--moor`` / ``--no-moor`` say otherwise (the mooring task ends a
``berth simulate`` run at its first berthed state, as ``berth simulate --moor``). Prints and writes
one CSV row per (run, direction, way): success, limit violations, largest yaw rate, final position
error.

    python experiments/controller_variants_under_current.py docs/results/robustness/runs/randomised/td3_case1_seed0_ep700 \\
        docs/results/robustness/runs/randomised/sgac_case2_seed1_ep700 --governor-estimate \\
        --out docs/results/robustness/controller_variants.csv
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.errors import UserError  # noqa: E402
from fmu.files import write_csv  # noqa: E402
from rlfd.evaluation.robustness import TOP_SPEED, cell_probe_parser, weather_spec  # noqa: E402


def main() -> int:
    parser = cell_probe_parser(__doc__.split("\n\n")[0], "run directories with an actor snapshot")
    parser.add_argument("--governor-estimate", action=argparse.BooleanOptionalAction, default=None,
                        help="the governor adds its yaw-moment estimate (default: the run's own setting)")
    parser.add_argument("--moor", action=argparse.BooleanOptionalAction, default=None,
                        help="test on the mooring task (default: the task the run was trained on)")
    args = parser.parse_args()
    from fmu.environment.environment_fmu import read_environment
    from fmu.cosim.simulate import simulate_case
    from rlfd.config import TrainConfig
    from rlfd.evaluation.evaluate import evaluate_run
    from rlfd.envs.factory import governor_estimate_of
    from rlfd.export.export import export_fmu

    rows = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for run_dir in args.runs:
                cfg = TrainConfig.load(run_dir / "config.json")
                estimate = governor_estimate_of(cfg, args.governor_estimate, str(run_dir))
                moor = cfg.moor_at_berth if args.moor is None else args.moor
                fmus = {way: export_fmu(run_dir, Path(tmp) / f"{run_dir.name}-{way}.fmu", feedthrough=way == "feedthrough",
                                        governor_estimate=estimate) for way in ("feedthrough", "predictive")}
                for k in range(args.directions):
                    direction = k * 360.0 / args.directions
                    spec = weather_spec(TOP_SPEED * args.speed / 100, direction)
                    result = evaluate_run(run_dir, progress=False, disturbance=spec, governor_estimate=estimate, moor=moor)
                    outcomes = {"eval": (result["success_rate"] == 1.0, result["limit_violations"], result["max_yaw_rate"],
                                         result["final_position_error"])}
                    for way, fmu in fmus.items():
                        sim = simulate_case(cfg.case, controller_fmu=fmu, environment=read_environment(spec), moor=moor)
                        outcome = sim.task_outcome()
                        outcomes[way] = (bool(outcome["success"]), outcome["limit_violations"], outcome["max_yaw_rate"],
                                         float(outcome["final_position_error"]))
                    for way, (success, violations, yaw_rate, error) in outcomes.items():
                        rows.append({"run": str(run_dir), "algo": cfg.algo, "seed": cfg.seed, "case": cfg.case,
                                     "speed_percent": args.speed, "direction_deg": direction, "way": way,
                                     "success": success, "limit_violations": int(violations),
                                     "max_yaw_rate": float(yaw_rate), "final_position_error": float(error)})
                    print(f"{run_dir.name} {direction:5.1f} deg: " + " | ".join(
                        f"{way} success {int(s)}, {v} violations, {e:.3f} m" for way, (s, v, _, e) in outcomes.items()),
                        flush=True)
    except UserError as exc:
        print(f"controller_variants_under_current: error: {exc}", file=sys.stderr)
        return 2
    for way in ("eval", "feedthrough", "predictive"):
        mine = [r for r in rows if r["way"] == way]
        print(f"{way:11s}: success in {sum(r['success'] for r in mine)} of {len(mine)}, limit broken in "
              f"{sum(r['limit_violations'] > 0 for r in mine)}, largest {max(r['max_yaw_rate'] for r in mine):.2f} deg/s")
    same = sum(math.isclose(a["final_position_error"], b["final_position_error"], abs_tol=1e-3)
               and a["success"] == b["success"] and a["limit_violations"] == b["limit_violations"]
               for a, b in zip((r for r in rows if r["way"] == "eval"), (r for r in rows if r["way"] == "feedthrough")))
    print(f"feedthrough FMU = eval (success, violations, final error within 1 mm) in {same} of {len(rows) // 3} cells")
    if args.out is not None and rows:
        write_csv(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
