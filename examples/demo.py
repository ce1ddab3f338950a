"""The berthing demo: a controller this project trained, exported as an FMU, berths the vessel FMU.

    python examples/demo.py [--out DIR] [--run RUN_DIR] [--case N | --start X,Y,PSI_DEG]

1. builds the vessel FMU (C sources compiled here, cached),
2. exports the trained actor of RUN_DIR (default: the shipped SGAC actor of the start case,
   examples/pretrained/sgac-governor-caseN, trained on that case within the operating limits by the
   command in its COMMAND file) as the native controller FMU ``BerthingController.fmu``,
3. runs the closed loop with FMUs only (vessel FMU + controller FMU + pymunk harbor layer in our
   co-simulation master; no torch on this path) and writes the trajectory CSV and its sidecar,
4. writes an offline ``berth.html`` (meshcat playback) and the paper's figures.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fmu.fmi.models import build_vessel_fmu
from fmu.trajectory import outcome_line
from rlfd.cli import main as berth

HERE = Path(__file__).resolve().parent
PRETRAINED = HERE / "pretrained"


HARBOUR_WIDE = PRETRAINED / "sgac-harbour"  # one controller for every start pose of the approach region, once shipped


def shipped_actor(case: int | None) -> Path:
    """The shipped per-case SGAC run of ``case`` (the 10-seed grid's best seed); case 1's when that
    case ships none (docs/results.md says why). For a start pose (``case`` None) the harbour-wide
    controller when it is shipped, else case 1's (trained from case 1 only: it berths from poses near it)."""
    if case is None:
        return HARBOUR_WIDE if HARBOUR_WIDE.is_dir() else PRETRAINED / "sgac-governor-case1"
    own = PRETRAINED / f"sgac-governor-case{case}"
    return own if own.is_dir() else PRETRAINED / "sgac-governor-case1"


def run(out: Path, run_dir: Path, case: int | None, start: str | None = None) -> int:
    out.mkdir(parents=True, exist_ok=True)
    vessel = build_vessel_fmu(out)
    print(vessel)
    controller = out / "BerthingController.fmu"
    if berth(["export", str(run_dir), "--out", str(controller)]) != 0:
        return 2
    trajectory = out / (f"berth_case{case}.csv" if start is None else "berth_start.csv")
    where = ["--case", str(case)] if start is None else ["--start", start]
    if berth(["simulate", "--controller", str(controller), *where, "--out", str(trajectory)]) != 0:
        return 2
    outcome = json.loads(trajectory.with_suffix(".json").read_text())["outcome"]
    if berth(["view", str(trajectory), "--html", str(out / "berth.html")]) != 0:
        return 2
    if berth(["plot", str(trajectory), str(run_dir), "--out", str(out / "figures")]) != 0:
        return 2
    print(f"{f'case {case}' if start is None else f'start {start}'}: {outcome_line(outcome)}")
    print(f"open {out / 'berth.html'} in a browser (works offline)")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("demo-out"), help="output folder (default demo-out)")
    parser.add_argument("--run", type=Path, default=None,
                        help="trained run directory to export (default: the shipped actor of --case)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--case", type=int, default=None, choices=(1, 2, 3), help="start case 1-3 (default 1)")
    where.add_argument("--start", metavar="X,Y,PSI_DEG", default=None,
                       help="start from this pose of the paper harbour instead (m, m, deg; at rest)")
    args = parser.parse_args()
    case = None if args.start is not None else (args.case or 1)
    return run(args.out, args.run or shipped_actor(case), case, args.start)


if __name__ == "__main__":
    sys.exit(main())
