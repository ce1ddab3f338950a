"""``berth simulate``: run a start case or an .ssd system and write the trajectory CSV and its sidecar."""

from __future__ import annotations

import argparse

from fmu.parsing import int_flag


def register(subparsers: argparse._SubParsersAction) -> None:
    from fmu.harbor.harbors import shipped_harbors

    sub = subparsers.add_parser(
        "simulate",
        help="simulate the vessel in a harbor and write a trajectory",
        description="Simulate the vessel FMU and the harbor layer through the co-simulation master, from a start case "
        "(--case) or an SSP system (--system), and write the trajectory CSV (docs/conventions.md §6) and its JSON sidecar. "
        "The thrust comes from --actions, from an exported controller FMU (--controller: the closed loop with FMUs "
        "only, no torch), or from what the system connects to the vessel. "
        "The run stops at the first contact or boundary violation (that row is written), and with --moor at the "
        "first berthed state. Prints the trajectory's path on stdout and the outcome in one line on stderr (berthed or "
        "not, why it stopped, the final errors).",
    )
    what = sub.add_mutually_exclusive_group(required=True)
    what.add_argument("--system", metavar="FILE.ssd", help="an SSP 1.0 system (see docs/cosimulation.md)")
    what.add_argument("--case", type=int_flag, metavar="N", help="start case of the harbor (paper: 1, 2, 3)")
    what.add_argument("--start", metavar="X,Y,PSI_DEG",
                      help="start from this pose (m, m, deg; at rest) instead of a case; it must be free in the harbour "
                      "(the bow outside the redundancy distance, the hull in the water)")
    sub.add_argument("--harbor", metavar="FILE|NAME",
                     help=f"harbour file, or the name of a shipped one ({', '.join(shipped_harbors())}); default: paper"
                     + (" (with --case or --start)" if sub.prog.endswith("simulate") else ""))
    sub.add_argument("--actions", metavar="FILE.csv",
                     help="header tau_u,tau_r, one row per step, values in [-1, 1]; after the last row the thrust is zero "
                     "(default: zero thrust throughout)")
    sub.add_argument("--controller", metavar="FILE.fmu",
                     help="with --case or --start: a controller FMU (from berth export; inputs u, v, r, X, Y, psi, outputs tau_u, "
                     "tau_r) closing the loop with the vessel FMU; not with --actions. A system names its controller "
                     "as a component instead (examples/systems/closed_loop.ssd)")
    sub.add_argument("--disturbance", metavar="SPEC",
                     help="with --case or --start: a current and wind, or a disturbance FMU by path, as JSON text or a .json file "
                     "(docs/cosimulation.md, \"The disturbance spec\"); default: the harbor's own environment, if any")
    sub.add_argument("--seed", type=int_flag, default=0, metavar="N",
                     help="draws the spec's ranges and the environment FMU's gust seed (default 0)")
    sub.add_argument("--moor", action="store_true",
                     help="the harbour makes the lines fast at the first berthed state (in the zone, slower than 0.05 m/s, "
                     "heading within 15 deg, nothing hit): the run ends there, moored, with the outcome the mooring task "
                     "gives at T (docs/robustness.md, \"Mooring\")")
    sub.add_argument("--steps", type=int_flag, metavar="K",
                     help="communication steps of 1 s (default 150; with --system its DefaultExperiment if it has one)")
    sub.add_argument("--out", required=True, metavar="FILE.csv", help="trajectory CSV (ends in .csv; its folder must exist); the sidecar FILE.json goes beside it")
    sub.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from fmu.errors import UserError, note
    from fmu.cosim.simulate import read_actions, simulate_case, simulate_system

    from fmu.files import check_output_file
    from fmu.trajectory import check_trajectory_path, outcome_line, sidecar_path, write_trajectory

    from fmu.harbor.approach import parse_start

    start = parse_start(args.start) if args.start is not None else None
    if args.system is not None and args.harbor is not None:
        raise UserError("--harbor goes with --case; a system names its harbor in its harbor-layer component")
    if args.system is not None and args.controller is not None:
        raise UserError("--controller goes with --case; a system names its controller FMU as a component")
    if args.controller is not None and args.actions is not None:
        raise UserError("--actions and --controller exclude each other: the controller FMU sets the thrust")
    if args.system is not None and args.disturbance is not None:
        raise UserError("--disturbance goes with --case; a system connects its environment as a component")
    if args.steps is not None and args.steps < 0:
        raise UserError(f"--steps must be >= 0, got {args.steps}")
    check_trajectory_path(args.out, [args.actions, args.harbor, args.controller, args.disturbance, args.system])
    check_output_file(args.out)
    actions = read_actions(args.actions) if args.actions else None
    environment = None
    if args.disturbance is not None:
        from fmu.environment.environment_fmu import read_environment

        environment = read_environment(args.disturbance)
    if args.system is not None:
        sim = simulate_system(args.system, steps=args.steps, actions=actions, moor=args.moor)
    else:
        sim = simulate_case(args.case, harbor_path=args.harbor, actions=actions, controller_fmu=args.controller,
                            steps=150 if args.steps is None else args.steps, environment=environment, seed=args.seed,
                            moor=args.moor, start=start)
    if len(sim.columns["time"]) == 0:  # failed before the first communication point (e.g. a bad parameter)
        raise UserError(f"{sim.reason or 'the simulation recorded nothing'} (no trajectory written)")
    sidecar = sim.sidecar()
    if sidecar["controller"]["kind"] != "fmu":  # an FMU's source already carries its provenance
        sidecar["controller"]["actions_file"] = args.actions
    path = write_trajectory(args.out, sim.columns, sidecar)
    if sim.status == "error":
        raise UserError(f"{sim.reason} (trajectory up to then written to {path})")
    if sim.diverged:  # a result, not a user error: the controller or the actions drove the model out of range
        note(f"berth simulate: warning: {sim.reason}; outcome 'diverged' in {sidecar_path(path).name}")
    case = f"case {sim.case}: " if sim.case is not None else ""
    note(f"berth simulate: {case}{outcome_line(sidecar['outcome'])}")  # the path alone on stdout
    print(path)
    return 0

