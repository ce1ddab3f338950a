"""The harbour-wide check with FMUs only (docs/harbour-wide.md): export a run's controller as an FMU,
run ``berth simulate --start POSE --controller FMU`` from every held-out pose (the vessel FMU through
the co-simulation master, no torch in the loop), count the successes, and compare them pose by pose
with the run's ``berth eval RUN --starts N`` JSON when one is given.

    python scripts/harbour_fmu_check.py RUN --poses 200 [--eval docs/results/harbour/tests/NAME.json]

Prints one line: successes with FMUs only, the eval's count, and whether every pose agrees; exit 1
when they disagree.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from tqdm import tqdm  # noqa: E402

from fmu.files import scratch_folder  # noqa: E402
from fmu.harbor.approach import held_out_poses  # noqa: E402
from fmu.vessel import PAPER_HULL  # noqa: E402
from rlfd.cli import main as berth  # noqa: E402
from rlfd.config import TrainConfig  # noqa: E402


def quiet(argv: list[str]) -> int:
    """``berth argv`` with its stdout and stderr kept (raised on failure)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = berth(argv)
    if status != 0:
        raise SystemExit(f"berth {' '.join(argv[:2])}: {err.getvalue().strip()}")
    return status


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a run directory trained with --starts approach")
    parser.add_argument("--poses", type=int, default=200, help="held-out poses (default 200, the issue's set)")
    parser.add_argument("--eval", type=Path, default=None, help="the run's berth eval --starts JSON to compare with")
    args = parser.parse_args(argv)
    from fmu.harbor.harbor import resolve_harbor

    cfg = TrainConfig.load(args.run / "config.json")
    harbor = resolve_harbor(cfg.harbor)
    poses = held_out_poses(harbor, harbor.approach, args.poses, PAPER_HULL)
    with scratch_folder() as tmp:
        fmu = Path(tmp) / "controller.fmu"
        quiet(["export", str(args.run), "--out", str(fmu), "--feedthrough"])
        outcomes = []
        for i, pose in enumerate(tqdm(poses, desc="poses", unit="pose")):
            out = Path(tmp) / f"pose{i}.csv"
            start = f"{float(pose[3])!r},{float(pose[4])!r},{math.degrees(float(pose[5]))!r}"
            quiet(["simulate", "--start", start, "--controller", str(fmu), "--out", str(out)]
                  + (["--harbor", str(cfg.harbor)] if cfg.harbor else []))
            outcomes.append(bool(json.loads(out.with_suffix(".json").read_text())["outcome"]["success"]))
    wins = sum(outcomes)
    line = f"{args.run}: {wins}/{len(poses)} poses succeed with FMUs only"
    if args.eval is None:
        print(line)
        return 0
    results = json.loads(args.eval.read_text())["results"]
    agree = len(results) == len(outcomes) and all(r["success"] == o for r, o in zip(results, outcomes))
    print(f"{line}; berth eval: {sum(r['success'] for r in results)}/{len(results)}; "
          f"every pose agrees: {'yes' if agree else 'no'}")
    return 0 if agree else 1


if __name__ == "__main__":
    raise SystemExit(main())
