"""``berth plot RUN_DIR... --out DIR``: the paper's figures as PNG files."""

from __future__ import annotations

import argparse

from fmu.parsing import int_flag


def register(subparsers: argparse._SubParsersAction) -> None:
    sub = subparsers.add_parser(
        "plot",
        help="write the paper's figures (harbor plane, time histories, learning curves) as PNG",
        description="Figures from run directories (metrics.csv, eval/ trajectories) or trajectory files: "
        "harbor_plane.png (Fig. 5), time_histories_case<N>.png (Figs. 6-11; time_histories_start.png for the "
        "trajectories from start poses, berth simulate --start), learning_curves.png (Figs. 12-15, "
        "runs of the same algo and case with different seeds are averaged). Prints each file written. "
        "A pose test's JSON is no trajectory: its success map comes from berth eval RUN --starts N --map map.png.",
    )
    sub.add_argument("inputs", nargs="+", metavar="RUN_DIR|TRAJ.csv", help="run directories and/or trajectory files")
    sub.add_argument("--out", required=True, metavar="DIR", help="folder for the PNG files (created)")
    sub.add_argument("--hull-every", type=int_flag, default=10, metavar="N", help="draw the hull outline every N steps (default 10)")
    sub.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from visualization.plots import write_figures

    for path in write_figures(args.inputs, args.out, hull_every=args.hull_every):
        print(path)
    return 0
