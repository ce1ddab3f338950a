"""``berth nmpc``: the nonlinear MPC baseline (CasADi/IPOPT, the known model) from a start case."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    from rlfd.nmpc import DEFAULT_HORIZON

    sub = subparsers.add_parser(
        "nmpc",
        help="berth with the nonlinear MPC baseline and write a trajectory",
        description="Berth from a start case with nonlinear MPC (CasADi with IPOPT; the nmpc extra): eq. (5) with the "
        "paper's hull as the model, the operating limits and the harbour's redundancy region as constraints, eq. (45)'s "
        "distance and action change as the cost, warm-started, receding horizon (docs/nmpc.md). Writes the trajectory "
        "CSV and its sidecar like berth simulate; the outcome holds the per-step solve times.",
    )
    sub.add_argument("--case", type=int, required=True, metavar="N", help="start case of the harbour (paper: 1, 2, 3)")
    sub.add_argument("--harbor", metavar="FILE", help="harbour file (default: the paper's; its water a rectangle without obstacles)")
    sub.add_argument("--disturbance", metavar="SPEC",
                     help="a current and wind as JSON text or a .json file (docs/cosimulation.md); NMPC does not model it")
    sub.add_argument("--seed", type=int, default=0, metavar="N", help="draws the disturbance spec's ranges (default 0)")
    sub.add_argument("--horizon", type=int, default=DEFAULT_HORIZON, metavar="N",
                     help=f"prediction horizon in steps of 1 s (default {DEFAULT_HORIZON})")
    sub.add_argument("--hull-error", type=float, default=0.0, metavar="F",
                     help="the vessel off the model: its masses times (1 + F), its damping times (1 - F); NMPC keeps the "
                     "paper's hull (default 0)")
    sub.add_argument("--out", required=True, metavar="FILE.csv", help="trajectory CSV; the sidecar FILE.json goes beside it")
    sub.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import json
    import math
    import sys

    from fmu.errors import UserError
    from fmu.harbor import resolve_harbor
    from fmu.trajectory import check_trajectory_path, write_trajectory
    from rlfd.config import disturbance_text
    from rlfd.envs.berthing import BerthingEnv
    from rlfd.evaluate import episode_sidecar
    from rlfd.nmpc import casadi_module, harbour_boxes, off_model_hull, run_nmpc

    check_trajectory_path(args.out, [args.harbor, args.disturbance])
    if not math.isfinite(args.hull_error):
        raise UserError(f"must be a finite number, got {args.hull_error}", field="hull_error")
    vessel = off_model_hull(args.hull_error)
    casadi_module()
    harbor = resolve_harbor(args.harbor)
    harbour_boxes(harbor)  # refused before the run
    environment = json.loads(disturbance_text(args.disturbance)) if args.disturbance is not None else None
    if args.seed < 0:
        raise UserError(f"must be >= 0, got {args.seed}", field="seed")
    env = BerthingEnv(case=args.case, harbor=harbor, backend="fmu", environment=environment, vessel=vessel)
    episode, controller = run_nmpc(env, horizon=args.horizon, seed=args.seed)
    provenance = {"kind": "nmpc", "solver": "casadi/ipopt", "casadi": casadi_module().__version__,
                  "horizon": args.horizon, "model": "eq. (5), the paper's hull", "hull_error": args.hull_error}
    sidecar = episode_sidecar(env, episode, provenance)
    sidecar["outcome"].update(controller.record.summary())
    env.close()
    path = write_trajectory(args.out, episode.rows, sidecar)
    o = sidecar["outcome"]
    verdict = "succeeded" if o["success"] else "berthed, a limit broken" if o["berthed"] else f"failed ({o['terminated_reason']})"
    print(f"berth nmpc: case {args.case}: {verdict}, final error {o['final_position_error']:.3f} m, solve "
          f"{o['solve_ms_median']:.1f} ms median, {o['solve_ms_max']:.0f} ms max", file=sys.stderr)
    print(path)
    return 0
