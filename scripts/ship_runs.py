"""Copy the finished runs of a sweep, slim, next to the page they make: config.json, metrics.csv,
evaluations.csv, final_test.json, provenance.json and the final actor snapshot (``checkpoints/actor_epNNNNN.pt``,
4 kB; no replay buffer), so ``berth eval``, ``robustness``, ``plot`` and ``export`` work on the
copies. A slim run counts as finished for ``berth sweep`` (rlfd.sweep.sweep_state.finished), so a sweep
resumed on the copies trains only what is missing.

    python scripts/ship_runs.py examples/sweeps/limits.toml runs/limits docs/results/limits
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.errors import UserError  # noqa: E402
from rlfd.runs.checkpoint import newest_snapshot  # noqa: E402
from rlfd.runs.provenance import PROVENANCE  # noqa: E402
from rlfd.sweep.sweep import load_sweep  # noqa: E402
from rlfd.sweep.sweep_state import finished  # noqa: E402

SLIM = ("config.json", "metrics.csv", "evaluations.csv", "final_test.json", PROVENANCE)


def ship(sweep_file: Path, source: Path, target: Path, overrides: dict | None = None) -> tuple[int, int]:
    """(runs copied, runs not finished) of ``sweep_file``'s grid (with ``berth sweep --set``-style
    ``overrides``) from ``source`` into ``target``."""
    sweep = load_sweep(sweep_file, overrides)
    copied = missing = 0
    for run in sweep.runs:
        src = source / run.run_dir
        if not finished(src, run.episodes):
            missing += 1
            continue
        copy_slim(src, target / run.run_dir)
        copied += 1
    return copied, missing


def copy_slim(src: Path, dst: Path) -> None:
    """Copy the slim files of the run directory ``src`` and its newest actor snapshot into ``dst``."""
    dst.mkdir(parents=True, exist_ok=True)
    for name in SLIM:
        if (src / name).is_file():
            shutil.copy2(src / name, dst / name)
    newest = newest_snapshot(src)
    if newest is not None:
        (dst / "checkpoints").mkdir(exist_ok=True)
        shutil.copy2(newest[1], dst / "checkpoints" / newest[1].name)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", type=Path, help="the sweep file")
    parser.add_argument("source", type=Path, help="the sweep's output folder")
    parser.add_argument("target", type=Path, help="where the slim copies go")
    args = parser.parse_args()
    try:
        copied, missing = ship(args.sweep, args.source, args.target)
    except UserError as exc:
        print(f"ship_runs: error: {exc}", file=sys.stderr)
        return 2
    print(f"{copied} finished runs copied to {args.target}; {missing} not finished")
    return 0


if __name__ == "__main__":
    sys.exit(main())
