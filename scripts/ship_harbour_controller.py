"""Ship the harbour-wide controller: the best report seed of a harbour-wide sweep variant, slim, as
``examples/pretrained/sgac-harbour`` (config, metrics, evaluations, provenance, the final actor and the run's
held-out pose test as ``pose_test.json``), with a README that says where it came from and a COMMAND that
trains it again (docs/harbour-wide.md).

"Best", fixed on 2026-12-25 before any report seed trained: the most successes of the 200 held-out poses
(``berth eval RUN --starts 200``, operating limits included), then the smaller median final position
error, then the lower seed. A run counts when it has finished and its test is in ``--tests``.

    python scripts/ship_harbour_controller.py examples/sweeps/harbour-report.toml runs/harbour-report \
        --variant report-nmpc-cap10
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
from fmu.files import scratch_folder  # noqa: E402
from harbour_pose_tests import TESTS, test_name  # noqa: E402
from rlfd.config import TrainConfig  # noqa: E402
from rlfd.evaluation.pose_test_json import held_out, read_pose_test, successes  # noqa: E402
from rlfd.runs.checkpoint import newest_snapshot  # noqa: E402
from rlfd.sweep.sweep import load_sweep  # noqa: E402
from rlfd.sweep.sweep_state import finished  # noqa: E402
from ship_runs import SLIM, copy_slim  # noqa: E402

NAME = "sgac-harbour"
TEST_FILE = "pose_test.json"
EXAMPLE = {*SLIM, "checkpoints", "COMMAND", "README.md", TEST_FILE}  # what a shipped example holds, at most
README = """# SGAC from the whole harbour: one controller for every start pose of the {harbor} harbour

The actor of the best report seed of `{sweep}`, variant `{variant}` (run `{run_dir}`): {label}; trained
{episodes} episodes on the {backend} backend, {starts}. "Best", fixed before any report seed trained: the
most successes of the held-out poses, then the smaller median final position error, then the lower seed.

Of the {n} report seeds tested, seed {seed} succeeds from {successes} of the {poses} held-out poses
({rate:.1f} %, Wilson 95 % interval {low:.1f}-{high:.1f} %, operating limits included) with a median final
position error of {error:.3f} m; `pose_test.json` is that test (`berth eval RUN --starts {poses}`), pose by
pose. The report seeds' successes: {all_seeds}.

Slim: config, metrics, evaluations, provenance, the final actor and the test (no replay buffer). `COMMAND`
trains it again (on one machine a run is deterministic; across machines it is not: docs/results.md).
Exported, it runs with FMUs only from any pose of the region:

```bash
berth export {out} --out ctrl.fmu
berth simulate --start 5.0,3.0,90 --controller ctrl.fmu --out berth.csv   # X,Y in m, heading in deg
python scripts/harbour_fmu_check.py {out} --poses {poses} --eval {out}/pose_test.json  # every held-out pose
```
"""
BACKENDS = {"fmu": "vessel FMU", "twin": "Python twin"}


def rank(test: dict, seed: int) -> tuple[float, float, int]:
    """The sort key of "best": successes, then the smaller median final position error, then the lower seed."""
    return (successes(test), -float(test["median_final_position_error"]), -seed)


def run_test(path: Path, run_dir: str) -> dict:
    """The held-out test of the run ``run_dir`` (the sweep's folder of it), checked to be that run's."""
    test = read_pose_test(path)
    tested = test.get("run_dir")
    if not isinstance(tested, str) or Path(tested).parts[-len(Path(run_dir).parts):] != Path(run_dir).parts:
        raise UserError(f"{path}: is the test of {tested!r}, not of the run {run_dir}")
    if not held_out(test):
        raise UserError(f"{path}: is a test of {test['starts']}, not of the held-out poses (berth eval RUN --starts N)")
    return test


def check_target(target: Path, keep: list[Path]) -> None:
    """Refuse a ``target`` that holds, or is inside, what the script reads, or that is a folder other than an
    earlier shipped example (which it replaces)."""
    for path in keep:
        path = path.resolve()
        if target == path or target in path.parents or path in target.parents:
            raise UserError(f"{target}: holds or is inside {path}, which this reads; give another folder", field="out")
    if target.exists():
        if not target.is_dir() or not (target / "COMMAND").is_file() or not (target / TEST_FILE).is_file() \
                or any(entry.name not in EXAMPLE for entry in target.iterdir()):
            raise UserError(f"{target}: exists and is not a shipped example (COMMAND, {TEST_FILE}, the slim run); "
                            f"give a new folder or remove it", field="out")


def what_it_trained_on(cfg: TrainConfig) -> str:
    if cfg.starts == "approach":
        return "each episode from a start pose drawn from the harbour's approach region"
    return f"from start case {cfg.case}"


def ship(sweep_file: Path, runs_dir: Path, variant: str, tests: Path, target: Path) -> str:
    """Copy the best tested run of ``variant`` into ``target``; a line saying what was done."""
    runs = [r for r in load_sweep(sweep_file).runs if r.variant == variant]
    if not runs:
        raise UserError(f"{sweep_file.name} has no runs of the variant {variant!r}", field="variant")
    check_target(target, [sweep_file, runs_dir, tests])
    tested = []
    for run in runs:
        path = tests / f"{test_name(run)}.json"
        if path.is_file() and finished(runs_dir / run.run_dir, run.episodes) and newest_snapshot(runs_dir / run.run_dir):
            tested.append((run, run_test(path, run.run_dir), path))  # every test checked before anything is written
    if not tested:
        raise UserError(f"no finished run of {variant} in {runs_dir} has its held-out test in {tests}")
    run, test, test_path = max(tested, key=lambda t: rank(t[1], t[0].seed))
    cfg = TrainConfig.load(runs_dir / run.run_dir / "config.json")
    out = target.relative_to(ROOT) if target.is_relative_to(ROOT) else target
    target.parent.mkdir(parents=True, exist_ok=True)
    with scratch_folder(f".{target.name}-", dir=target.parent) as tmp:  # built whole beside it, then swapped in
        new = tmp / "example"
        copy_slim(runs_dir / run.run_dir, new)
        shutil.copy2(test_path, new / TEST_FILE)
        command = run.command(Path("."))
        command[command.index("--out") + 1] = str(out)
        (new / "COMMAND").write_text(shlex.join(command) + "\n")
        poses = int(test["poses"])
        low, high = (100 * float(x) for x in test["success_interval_95"])
        all_seeds = ", ".join(f"seed {r.seed} {successes(t)}" for r, t, _ in sorted(tested, key=lambda t: t[0].seed))
        (new / "README.md").write_text(README.format(
            harbor=run.harbor_name, sweep=sweep_file.relative_to(ROOT) if sweep_file.is_relative_to(ROOT) else sweep_file,
            variant=variant, run_dir=run.run_dir, label=run.label, episodes=run.episodes,
            backend=BACKENDS.get(cfg.backend, cfg.backend), starts=what_it_trained_on(cfg), n=len(tested),
            seed=run.seed, successes=successes(test), poses=poses, rate=100 * successes(test) / poses, low=low,
            high=high, error=float(test["median_final_position_error"]), all_seeds=all_seeds, out=out))
        if target.exists():
            target.rename(tmp / "old")  # removed with the scratch folder
        new.rename(target)
    return f"seed {run.seed} of {len(tested)} tested ({successes(test)}/{test['poses']}) -> {out}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", type=Path, help="the sweep file, e.g. examples/sweeps/harbour-report.toml")
    parser.add_argument("runs", type=Path, help="its run directories, e.g. runs/harbour-report")
    parser.add_argument("--variant", required=True, help="the variant whose report seeds compete")
    parser.add_argument("--tests", type=Path, default=TESTS, help="the held-out tests, <variant>-seed<N>.json")
    parser.add_argument("--out", type=Path, default=ROOT / "examples" / "pretrained" / NAME, help="the example's folder")
    args = parser.parse_args(argv)
    try:
        print(ship(args.sweep.resolve(), args.runs, args.variant, args.tests, args.out.resolve()))
    except UserError as exc:
        print(f"ship_harbour_controller: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
