"""Time a run's controller on this machine, one run at a time: train RUN again from its own config.json
(its seed and every setting) up to the test its "holds from" milestone names, and report the wall time
at that test beside the run's own clock (docs/training.md, "Time to a controller").

The goal of the issue on getting faster to a controller is stated for one run at a time on an idle
machine, and sweeps train two or three at a time, so their clocks are not that figure. A run trains
the same on one machine whatever else runs (bit for bit), so the first episodes trained again are the
run's own: the script checks that (metrics.csv, every column but wall_time) and says when they are not.
It prints the load average first: on a machine that is not idle the times are not the idle machine's.

    python scripts/time_to_controller.py docs/results/faster/runs/known-m10/sgac-case1-seed1* --json t.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.errors import UserError  # noqa: E402
from fmu.files import atomic_write, scratch_folder  # noqa: E402
from rlfd.config import TrainConfig, load_run_config  # noqa: E402
from rlfd.evaluation.time_to_controller import holds_from, read_trials  # noqa: E402
from rlfd.sweep.sweep_report import EVALUATIONS_COLUMNS, read_csv  # noqa: E402  (a damaged CSV: one line)

IDLE_LOAD = 0.5  # a one-minute load average above this: the machine is not idle


def _same_metrics(a: list[dict[str, float]], b: list[dict[str, float]]) -> bool:
    """Whether two metrics.csv tables agree in every column but the clock."""
    def strip(rows: list[dict[str, float]]) -> list[dict[str, float]]:
        return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]

    return len(a) == len(b) and strip(a) == strip(b)


def retime(run: Path, scratch: Path) -> dict:
    """The run's "holds from" test, its own clock there, and the clock of the run trained again alone to it."""
    from rlfd.training.train import train

    cfg = load_run_config(run)  # a folder that is not a run: one line
    milestone = holds_from(read_trials(read_csv(run / "evaluations.csv", EVALUATIONS_COLUMNS)))
    out: dict = {"run": str(run), "holds_from_episode": None if milestone is None else milestone.episode}
    if milestone is None:
        return {**out, "note": "never holds: nothing to time"}
    again = TrainConfig.from_dict({**cfg.to_dict(), "episodes": milestone.episode}, str(run / "config.json"))
    target = scratch / "run"
    train(again, target, progress=False)
    timed = {t.episode: t.wall_time for t in read_trials(read_csv(target / "evaluations.csv", EVALUATIONS_COLUMNS))}
    return {**out, "own_clock_s": milestone.wall_time, "alone_s": timed.get(milestone.episode),
            "same_metrics": _same_metrics(read_csv(run / "metrics.csv")[:milestone.episode], read_csv(target / "metrics.csv"))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (config.json, metrics.csv, evaluations.csv)")
    parser.add_argument("--json", type=Path, help="also write the results as JSON")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    print(f"load average {load:.2f}" + ("" if load <= IDLE_LOAD else f" (above {IDLE_LOAD}: not an idle machine)"),
          file=sys.stderr)
    results = []
    try:
        for run in args.runs:
            with scratch_folder("berth-retime-") as scratch:
                result = retime(run, scratch)
            results.append(result)
            print(json.dumps(result), flush=True)
    except UserError as exc:
        print(f"time_to_controller: error: {exc}", file=sys.stderr)
        return 2
    if args.json is not None:
        atomic_write(args.json, json.dumps({"load_average": load, "results": results}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
