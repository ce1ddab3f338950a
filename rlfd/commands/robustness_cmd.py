"""``berth robustness RUN_DIR... --out DIR``: success under a current of several speeds and directions."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from fmu.parsing import float_flag, int_flag


def register(subparsers: argparse._SubParsersAction) -> None:
    from rlfd.evaluation.robustness import MAX_CELLS

    sub = subparsers.add_parser(
        "robustness",
        help="test trained runs under a current from several directions and speeds; table and polar plots",
        description="Each run's deterministic actor from each start case under a uniform current (docs/robustness.md): "
        "DIR/cells.csv (every cell), DIR/summary.md (success, limits included, per learner and speed, seeds' spread, a 95 % interval with whole runs resampled) "
        "and DIR/polar_<learner>.png. Cells where the cross-current drift bound exceeds 0.05 m/s are infeasible "
        "and left out of the rates.",
    )
    sub.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    sub.add_argument("--out", required=True, metavar="DIR", help="folder for the table and the plots (created)")
    sub.add_argument("--cases", default="1,2,3", metavar="N,N", help="start cases (default 1,2,3)")
    sub.add_argument("--speeds", default="0,5,10,20", metavar="P,P",
                     help="current speeds in %% of the top speed through the water, 0.25 m/s (default 0,5,10,20)")
    sub.add_argument("--starts", metavar="N|FILE.csv", default=None,
                     help="test from start poses instead of --cases: N held-out poses of the harbour's approach region, "
                     "or a pose file with the header X,Y,psi_deg (as berth eval --starts); poses x speeds x directions")
    sub.add_argument("--directions", type=int_flag, default=8, metavar="K", help="directions, equally spaced (default 8)")
    sub.add_argument("--wind", type=float_flag, default=0.0, metavar="M/S",
                     help="also a steady wind of this speed, blowing the same way as each cell's current (default 0: "
                     "none; the goal of docs/robustness.md is judged without)")
    sub.add_argument("--own-case", action="store_true",
                     help="test each run from the case it was trained on only (per-case controllers; a run trained from the "
                     "approach region has none), not from --cases")
    sub.add_argument("--governor-estimate", action=argparse.BooleanOptionalAction, default=None,
                     help="the rate governor adds its one-step estimate of the yaw moment (a current's or wind's tau_d_r), for a run trained with the governor without it (docs/robustness.md); default: the run's own setting")
    sub.add_argument("--moor", action=argparse.BooleanOptionalAction, default=None,
                     help="test under the mooring task (the lines hold the ship at its first berthed state until T; "
                     "docs/robustness.md, \"Mooring\"); default: each run's own setting (moor_at_berth)")
    sub.add_argument("--max-cells", type=int_flag, default=MAX_CELLS, metavar="N",
                     help=f"refuse a grid of more than N cells, one test episode each (default {MAX_CELLS:,}, about 3 h)")
    sub.add_argument("--quiet", action="store_true", help="no progress bar")
    sub.set_defaults(handler=run)


def _numbers(text: str, field: str, kind: Callable[[str], Any]) -> list:
    from fmu.errors import UserError
    from fmu.parsing import parse_number

    try:
        values = [parse_number(x, kind) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UserError(f"{text!r}: expected comma-separated numbers", field=field) from None
    if not values:
        raise UserError("needs at least one value", field=field)
    return values


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fmu.files import check_no_link_inside
    from rlfd.evaluation.robustness import by_learner, evaluate_cells, write_outputs

    check_no_link_inside(args.out, args.run_dirs, field="out")  # before the cells run; write_outputs checks again
    from visualization.plots import write_polar_success

    cells = evaluate_cells(args.run_dirs, cases=_numbers(args.cases, "cases", int),
                           speeds_percent=_numbers(args.speeds, "speeds", float), directions=args.directions,
                           progress=not args.quiet, own_case=args.own_case, wind_speed=args.wind,
                           governor_estimate=args.governor_estimate, moor=args.moor, max_cells=args.max_cells,
                           starts=args.starts)
    def draw(folder: Path) -> list[Path]:
        wind = f", wind {args.wind:g} m/s the same way" if args.wind > 0 else ""
        return [write_polar_success(mine, folder / f"{stem}.png", title=label + wind)
                for label, (stem, mine) in by_learner(cells).items()]

    for path in write_outputs(cells, args.out, draw, inputs=[args.starts] if args.starts is not None else []):
        print(path)
    return 0
