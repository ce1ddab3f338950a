"""``berth nmpc``: the nonlinear MPC baseline (CasADi/IPOPT, the known model) from a start case."""

from __future__ import annotations

import argparse

from fmu.parsing import float_flag, int_flag


def register(subparsers: argparse._SubParsersAction) -> None:
    from fmu.harbor.harbors import shipped_harbors

    from rlfd.mpbe.nmpc import DEFAULT_HORIZON, MAX_ITER

    sub = subparsers.add_parser(
        "nmpc",
        help="berth with the nonlinear MPC baseline and write a trajectory",
        description="Berth from a start case with nonlinear MPC (CasADi with IPOPT; the nmpc extra): eq. (5) with the "
        "paper's hull as the model, the operating limits and the harbour's redundancy region as constraints, eq. (45)'s "
        "distance and action change as the cost, warm-started, receding horizon (docs/nmpc.md). Writes the trajectory "
        "CSV and its sidecar like berth simulate; the outcome holds the per-step solve times.",
    )
    where = sub.add_mutually_exclusive_group(required=True)
    where.add_argument("--case", type=int_flag, metavar="N", help="start case of the harbour (paper: 1, 2, 3)")
    where.add_argument("--start", metavar="X,Y,PSI_DEG", help="start from this pose (m, m, deg; at rest)")
    where.add_argument("--starts", metavar="N|FILE.csv",
                       help="test from many poses, as berth eval --starts: N held-out poses of the harbour's approach "
                       "region or a pose file (header X,Y,psi_deg); prints the JSON (with the solve times) on stdout")
    sub.add_argument("--map", metavar="FILE.png", help="with --starts: the success map, as berth eval --map")
    sub.add_argument("--quiet", action="store_true", help="with --starts: no progress bar")
    sub.add_argument("--harbor", metavar="FILE|NAME",
                     help=f"harbour file, or the name of a shipped one ({', '.join(shipped_harbors())}); default: paper; "
                     "its water an axis-aligned rectangle, its obstacles convex (docs/nmpc.md, \"Obstacles\")")
    sub.add_argument("--disturbance", metavar="SPEC",
                     help="a current and wind as JSON text or a .json file (docs/cosimulation.md); NMPC does not model it "
                     "unless --estimate-drift")
    sub.add_argument("--estimate-drift", action="store_true",
                     help="plan with the disturbance that explains the last step, read as a uniform current held over the "
                     "plan (offset-free against a current; docs/nmpc.md, \"A drift estimate\")")
    sub.add_argument("--moor", action="store_true",
                     help="the mooring task: the lines are made fast at the first berthed state (docs/robustness.md, "
                     "\"Mooring\"); default: the paper's task")
    sub.add_argument("--seed", type=int_flag, default=0, metavar="N", help="draws the disturbance spec's ranges (default 0)")
    sub.add_argument("--horizon", type=int_flag, default=DEFAULT_HORIZON, metavar="N",
                     help=f"prediction horizon in steps of 1 s (default {DEFAULT_HORIZON})")
    sub.add_argument("--max-iter", type=int_flag, default=MAX_ITER, metavar="N",
                     help=f"IPOPT's iteration cap per solve, 1-10000; a capped solve acts on its last iterate (default {MAX_ITER})")
    sub.add_argument("--hull-error", type=float_flag, default=0.0, metavar="F",
                     help="the vessel off the model: its masses times (1 + F), its damping times (1 - F); NMPC keeps the "
                     "paper's hull (default 0)")
    sub.add_argument("--out", metavar="FILE.csv",
                     help="trajectory CSV (with --case or --start; ends in .csv, its folder must exist); the sidecar "
                     "FILE.json goes beside it")
    sub.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import json
    import math
    from dataclasses import replace

    from fmu.harbor.approach import parse_start, pose_problem
    from fmu.vessel import PAPER_HULL
    from fmu.errors import UserError, note
    from fmu.harbor.harbor import resolve_harbor
    from fmu.files import check_output_file
    from fmu.trajectory import check_trajectory_path, outcome_line, write_trajectory
    from rlfd.config import disturbance_text
    from rlfd.envs.berthing import BerthingEnv
    from rlfd.evaluation.evaluate import episode_sidecar
    from rlfd.mpbe.nmpc import casadi_module, harbour_boxes, off_model_hull, run_nmpc
    from rlfd.task import task_from_harbor

    if args.starts is None and args.out is None:
        raise UserError("the trajectory goes to --out FILE.csv (with --case or --start)")
    if args.starts is not None and args.out is not None:
        raise UserError("--starts prints the pose test's JSON: no --out (use --map for the figure)")
    if args.map is not None and args.starts is None:
        raise UserError("--map draws the poses of --starts: give --starts N or a pose file")
    if args.out is not None:
        check_trajectory_path(args.out, [args.harbor, args.disturbance])
        check_output_file(args.out)
    if args.map is not None:
        from rlfd.commands.eval_cmd import check_map_path

        check_map_path(args.map, [args.starts, args.harbor, args.disturbance])
    if not math.isfinite(args.hull_error):
        raise UserError(f"must be a finite number, got {args.hull_error}", field="hull_error")
    if not 1 <= args.max_iter <= 10_000:
        raise UserError(f"must be in [1, 10000], got {args.max_iter}", field="max_iter")
    vessel = off_model_hull(args.hull_error)
    casadi_module()
    harbor = resolve_harbor(args.harbor)
    harbour_boxes(harbor)  # refused before the run
    environment = json.loads(disturbance_text(args.disturbance)) if args.disturbance is not None else None
    if args.seed < 0:
        raise UserError(f"must be >= 0, got {args.seed}", field="seed")
    start = None
    if args.start is not None:
        x, y, psi = parse_start(args.start)
        why = pose_problem(harbor, x, y, psi, PAPER_HULL)
        if why:
            raise UserError(f"start pose ({args.start}) in harbour {harbor.name!r}: {why}", field="start")
        start = [0.0, 0.0, 0.0, x, y, psi]
    task = replace(task_from_harbor(harbor), moor_at_berth=args.moor)
    env = BerthingEnv(case=args.case or 1, harbor=harbor, backend="fmu", environment=environment, vessel=vessel, task=task)
    provenance = {"kind": "nmpc", "solver": "casadi/ipopt", "casadi": casadi_module().__version__,
                  "horizon": args.horizon, "model": "eq. (5), the paper's hull", "hull_error": args.hull_error,
                  "max_iter": args.max_iter}
    if args.estimate_drift:
        provenance["estimate_drift"] = True
    if args.moor:
        provenance["moor_at_berth"] = True
    if args.starts is not None:
        return _pose_test(args, env, provenance)
    episode, controller = run_nmpc(env, horizon=args.horizon, seed=args.seed, start_state=start, max_iter=args.max_iter,
                                   estimate_drift=args.estimate_drift)
    sidecar = episode_sidecar(env, episode, provenance, env.case if start is None else None)
    sidecar["outcome"].update(controller.record.summary())
    env.close()
    path = write_trajectory(args.out, episode.rows, sidecar)
    o = sidecar["outcome"]
    where = f"case {args.case}" if start is None else f"start {args.start}"
    # the verdict in berth simulate's words (fmu.trajectory.outcome_line), then the solver's compute
    note(f"berth nmpc: {where}: {outcome_line(o)}; solve {o['solve_ms_median']:.1f} ms median, "
         f"{o['solve_ms_max']:.0f} ms max")
    print(path)
    return 0


def _pose_test(args: argparse.Namespace, env, provenance: dict) -> int:
    """``berth nmpc --starts``: NMPC from every pose of the set, the pose test's JSON with the solve times."""
    from rlfd.commands.eval_cmd import MAP_PATHS, print_pose_test
    from rlfd.evaluation.pose_test import map_choice, pose_set, record_paths, run_poses, summary
    from rlfd.mpbe.nmpc import nmpc_policy

    states, description = pose_set(args.starts, env.harbor, env.hull)
    act, controller = nmpc_policy(env, args.horizon, max_iter=args.max_iter, estimate_drift=args.estimate_drift)
    results = run_poses(env, act, states, progress=not args.quiet)
    result = {"controller": provenance, "algo": "nmpc", "run_dir": "nmpc", "harbor": env.harbor.name,
              **summary(results, description), **controller.record.summary()}
    paths = record_paths(env, act, states, map_choice(results, MAP_PATHS)) if args.map is not None else []
    env.close()
    print_pose_test(result, args.map, env.harbor, paths)
    return 0
