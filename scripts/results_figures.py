"""The paper's Fig. 5 and Figs. 6-11 for docs/results.md: each shipped governed SGAC actor
(examples/pretrained/sgac-governor-caseN, the results grid's settings) exported as a controller FMU
and co-simulated from its own start case with FMUs only, then drawn by ``berth plot``.

    python scripts/results_figures.py [--out docs/figures] [--work DIR]

Writes OUT/results_fig5.png (the three trajectories in the harbour plane) and
OUT/results_fig6-11_caseN.png (time histories of states and actions per case), and prints each
case's outcome. Deterministic: the FMUs have no randomness and the export is fixed by the actor.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fmu.files import scratch_folder  # noqa: E402
from rlfd.cli import main as berth  # noqa: E402

CASES = (1, 2, 3)


def run(out: Path, work: Path) -> int:
    trajectories = []
    for case in CASES:
        actor = ROOT / "examples" / "pretrained" / f"sgac-governor-case{case}"
        fmu, csv = work / f"ctrl_case{case}.fmu", work / f"case{case}.csv"
        if berth(["export", str(actor), "--out", str(fmu)]) != 0:
            return 2
        if berth(["simulate", "--case", str(case), "--controller", str(fmu), "--out", str(csv)]) != 0:
            return 2
        outcome = json.loads(csv.with_suffix(".json").read_text())["outcome"]
        print(f"case {case}: success {outcome['success']}, {outcome['steps']} steps, final position error "
              f"{outcome['final_position_error']:.3f} m, max yaw rate {outcome['max_yaw_rate']:.2f} deg/s, "
              f"limit violations {outcome['limit_violations']}")
        trajectories.append(str(csv))
    figures = work / "figures"
    if berth(["plot", *trajectories, "--out", str(figures)]) != 0:
        return 2
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy2(figures / "harbor_plane.png", out / "results_fig5.png")
    for case in CASES:
        shutil.copy2(figures / f"time_histories_case{case}.png", out / f"results_fig6-11_case{case}.png")
    print(f"wrote {out}/results_fig5.png and results_fig6-11_case{{{','.join(map(str, CASES))}}}.png")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures", help="folder for the PNGs")
    parser.add_argument("--work", type=Path, default=None, help="keep the FMUs and trajectories here")
    args = parser.parse_args()
    if args.work is not None:
        args.work.mkdir(parents=True, exist_ok=True)
        return run(args.out, args.work)
    with scratch_folder() as work:
        return run(args.out, Path(work))


if __name__ == "__main__":
    sys.exit(main())
