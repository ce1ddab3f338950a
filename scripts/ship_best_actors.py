"""Ship, per start case, the actor of the best report seed of a results grid as an example run:
``examples/pretrained/sgac-governor-caseN`` (slim: config, metrics, evaluations, final_test.json,
provenance and the final actor snapshot), with a README that says where it came from and a COMMAND
that trains it again.

"Best" is fixed before looking: success (operating limits included) in the final test, then the most
successes over the last 4 tests, then the smallest final position error. A case where no seed
succeeds in its final test gets no example (its old one is removed) and the script says so.

    python scripts/ship_best_actors.py examples/sweeps/results.toml docs/results/grid --variant paper
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing
sys.path.insert(0, str(ROOT / "scripts"))

from fmu.errors import UserError  # noqa: E402
from rlfd.runs.checkpoint import newest_snapshot  # noqa: E402
from rlfd.sweep.sweep import load_sweep  # noqa: E402
from rlfd.sweep.sweep_report import LAST_EVALS, summarise  # noqa: E402
from rlfd.sweep.sweep_state import finished  # noqa: E402
from ship_runs import copy_slim  # noqa: E402

README = """# {learner}, case {case}, within the operating limits

The {learner} actor of the best report seed on start case {case} of the results grid
(`{sweep}`, run `{run_dir}`): trained {episodes} episodes on the vessel FMU backend with the grid's
settings{settings}. "Best", fixed before looking: success in the final test (operating limits
included), then the most successes over the last {last} tests, then the smallest final position
error. Of the {n} finished report seeds, {k} succeed in their final test; seed {seed} berths in
{late} of its last {last} tests and ends {error:.3f} m from the target, with a largest yaw rate
of {yaw:.2f} deg/s.

Slim: config, metrics, evaluations, `final_test.json`, `provenance.json` and the final actor (no
replay buffer). `COMMAND` trains it again (on one machine a run is deterministic; across machines it
is not: docs/results.md). Exported, it berths within the limits from case {case} with FMUs only
(tests/test_limit_handling.py):

```bash
berth export {out} --out ctrl.fmu
berth simulate --case {case} --controller ctrl.fmu --out berth.csv     # outcome in berth.json
```
"""

def rank(summary) -> tuple[float, float, float]:
    """The sort key of "best": final success, late successes, then the smaller final error."""
    return (summary.success, summary.late_success, -summary.final_error)


def ship_case(sweep_file: Path, grid: Path, variant: str, algo: str, case: int, examples: Path) -> str:
    """Copy the best finished run of (variant, algo, case) into ``examples``; a line saying what was done."""
    sweep = load_sweep(sweep_file)
    runs = [r for r in sweep.runs if r.variant == variant and r.algo == algo and r.case == case]
    if not runs:
        raise UserError(f"the sweep has no {algo} runs of variant {variant!r} on case {case}")
    done = [(r, summarise(grid / r.run_dir)) for r in runs if finished(grid / r.run_dir, r.episodes)]
    done = [(r, s) for r, s in done if s is not None and newest_snapshot(grid / r.run_dir) is not None]
    target = examples / f"{algo}-governor-case{case}"
    winners = [(r, s) for r, s in done if s.success == 1.0]
    if not winners:
        if target.exists():
            shutil.rmtree(target)
        return f"case {case}: no finished seed of {len(done)} succeeds in its final test; no example shipped"
    run, best = max(winners, key=lambda rs: rank(rs[1]))
    src = grid / run.run_dir
    if target.exists():
        shutil.rmtree(target)
    copy_slim(src, target)
    out = target.relative_to(ROOT) if target.is_relative_to(ROOT) else target
    command = run.command(Path("."))
    command[command.index("--out") + 1] = str(out)
    (target / "COMMAND").write_text(shlex.join(command) + "\n")
    settings = ", ".join(f"`{k} = {v!r}`" for k, v in sorted(run.settings.items()))
    final = best.final or {}
    (target / "README.md").write_text(README.format(
        learner=run.label, case=case, sweep=sweep_file.relative_to(ROOT) if sweep_file.is_relative_to(ROOT)
        else sweep_file, run_dir=run.run_dir, episodes=run.episodes,
        settings=f" ({settings})" if settings else "", last=LAST_EVALS, n=len(done), k=len(winners),
        seed=run.seed, late=round(best.late_success * LAST_EVALS), error=best.final_error,
        yaw=final.get("max_yaw_rate", float("nan")), out=out))
    return f"case {case}: seed {run.seed} of {len(done)} finished ({len(winners)} succeed) -> {out}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", type=Path, help="the sweep file, e.g. examples/sweeps/results.toml")
    parser.add_argument("grid", type=Path, help="its finished runs, e.g. docs/results/grid")
    parser.add_argument("--variant", default="paper", help="the sweep variant whose seeds compete")
    parser.add_argument("--algo", default="sgac")
    parser.add_argument("--cases", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--examples", type=Path, default=ROOT / "examples" / "pretrained")
    args = parser.parse_args()
    try:
        for case in args.cases:
            print(ship_case(args.sweep.resolve(), args.grid, args.variant, args.algo, case, args.examples.resolve()))
    except UserError as exc:
        print(f"ship_best_actors: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
