"""``berth eval``: deterministic test episodes of a trained run; one JSON object on stdout (docs/conventions.md §6)."""

from __future__ import annotations

import argparse

from fmu.parsing import int_flag


MAP_PATHS = 6  # trajectories drawn over a success map: half the worst failures, the rest successes

def register(subparsers) -> None:
    p = subparsers.add_parser("eval", help="test a trained run with its deterministic actor",
                              description="Print one JSON object (episodes, mean_return, success_rate, final errors).")
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--case", type=int_flag, default=None,
                   help="start case (default: the case it trained on; a run trained from the approach region (--starts "
                   "approach): a pose drawn from the region each episode, as its training tests, written as start_episodeNNN)")
    p.add_argument("--starts", metavar="N|FILE.csv", default=None,
                   help="test from many start poses instead of a case: N poses drawn from the harbour's approach region "
                   "with the held-out seed (the same set on every machine, disjoint from every training draw), or the "
                   "poses of a CSV file with the header X,Y,psi_deg; the JSON gives the success rate with its Wilson "
                   "95 %% interval, the reasons and the worst poses (docs/training.md)")
    p.add_argument("--map", metavar="FILE.png", default=None,
                   help="with --starts: draw the success map (each start pose as an arrow coloured by its outcome, "
                   "the approach region, a few trajectories) into FILE.png")
    p.add_argument("--episodes", type=int_flag, default=1, help="test episodes (default 1: the task is deterministic)")
    p.add_argument("--traj-out", default=None, metavar="DIR", help="write each episode's trajectory CSV + sidecar here: a new or empty folder, or one an earlier --traj-out wrote "
                   "(its episodes of these numbers are replaced)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--disturbance", metavar="SPEC", default=None,
                   help="evaluate under this current and wind instead of the run's: JSON text or a .json file "
                   "(docs/cosimulation.md, the disturbance spec)")
    p.add_argument("--governor-estimate", action=argparse.BooleanOptionalAction, default=None,
                   help="the rate governor adds its one-step estimate of the yaw moment (a current's or wind's tau_d_r), for a run trained with the governor without it (docs/robustness.md); default: the run's own setting")
    p.add_argument("--moor", action=argparse.BooleanOptionalAction, default=None,
                   help="the mooring task: the lines hold the ship at its first berthed state until T "
                   "(docs/robustness.md, \"Mooring\"); default: the run's own setting (moor_at_berth)")
    p.set_defaults(handler=run)


def check_map_path(path: str, inputs: list, runs: tuple[str, ...] = ()) -> None:
    """A success map is a .png whose folder exists and takes a new file, not one of the command's ``inputs``
    (its pose file, harbour, disturbance file; ``None`` for one not given), nor reached through a link inside
    one of the ``runs`` it tests (fmu.files.check_no_link_inside): all known before the test runs."""
    from pathlib import Path

    from fmu.errors import UserError
    from fmu.files import check_no_link_inside, check_not_an_input, check_suffix, check_writable_beside

    check_suffix(path, (".png",), "the success map", field="map")
    if Path(path).is_dir():
        raise UserError(f"{path}: is a directory, not a file for the success map", field="map")
    if not Path(path).resolve().parent.is_dir():
        raise UserError(f"{Path(path).parent}: no such folder for the success map", field="map")
    check_not_an_input(path, [source for source in inputs if source is not None], field="map")
    check_no_link_inside(Path(path).parent, runs, field="map")
    check_writable_beside(path, "success map", field="map")


def write_map(path: str, harbor, result: dict, paths: list) -> None:
    """The success map (``visualization.success_map``) of a pose test, written atomically; OSError propagates."""
    from pathlib import Path

    from fmu.files import atomic_output
    from visualization.success_map import map_title, plot_success_map

    figure = plot_success_map(harbor, result["results"], map_title(result, f"{result['algo']} ({Path(result['run_dir']).name})"),
                              paths)
    with atomic_output(path) as partial:
        figure.savefig(partial, format="png", dpi=120)


def print_pose_test(result: dict, map_path: str | None, harbor, paths: list) -> None:
    """Print a pose test's JSON, after drawing its success map into ``map_path`` if given. A map that
    cannot be written (a full disk) is refused after the JSON is printed: the test is never lost."""
    import json
    import sys

    from fmu.errors import UserError

    failed = None
    if map_path is not None:
        kept = "the pose test is on stdout"
        try:
            write_map(map_path, harbor, result, paths)
        except OSError as exc:
            failed = UserError(f"{map_path}: cannot write the success map ({exc.strerror or exc}); {kept}")
        except UserError as exc:  # the path made a FIFO or a device while the test ran
            failed = UserError(f"{exc}; {kept}", field=exc.field)
    print(json.dumps(result))
    if failed is not None:
        sys.stdout.flush()
        raise failed


def run(args) -> int:
    import json
    from pathlib import Path

    from fmu.errors import UserError
    from rlfd.evaluation.evaluate import evaluate_run

    if not Path(args.run_dir).is_dir():
        raise UserError(f"{args.run_dir}: no such run directory")
    from rlfd.config import disturbance_text

    disturbance = disturbance_text(args.disturbance) if args.disturbance is not None else None
    if args.map is not None and args.starts is None:
        raise UserError("--map draws the poses of --starts: give --starts N or a pose file")
    if args.starts is not None:
        from rlfd.evaluation.pose_test import evaluate_run_on_poses

        if args.case is not None or args.traj_out is not None or args.episodes != 1:
            raise UserError("--starts tests one episode from each pose: not with --case, --episodes or --traj-out")
        if args.map is not None:
            check_map_path(args.map, [args.starts, args.disturbance], (args.run_dir,))
        result, harbor, paths = evaluate_run_on_poses(args.run_dir, args.starts, disturbance, args.governor_estimate,
                                                      args.moor, progress=not args.quiet, paths=MAP_PATHS if args.map else 0)
        print_pose_test(result, args.map, harbor, paths)
        return 0
    result = evaluate_run(args.run_dir, case=args.case, episodes=args.episodes, traj_out=args.traj_out,
                          progress=not args.quiet, disturbance=disturbance, governor_estimate=args.governor_estimate, moor=args.moor,
                          inputs=[args.disturbance] if args.disturbance is not None else [])
    print(json.dumps(result))
    return 0
