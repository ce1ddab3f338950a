"""The held-out pose tests of the harbour-wide sweeps (docs/harbour-wide.md): for every finished run
of a sweep that has no test yet, ``berth eval RUN --starts 200`` into
``docs/results/harbour/tests/<variant>-seed<N>.json`` (a sweep without variants: ``<algo>-seed<N>``).
With ``--current``, the current stage's test instead (harbour-current.toml): ``berth robustness RUN
--starts 100 --speeds 10 --directions 8 --wind 1.0 --moor`` into ``docs/results/harbour/current/<name>/``.
Resumable: a test already written is kept, and each is written whole. A held-out test (``berth eval
--starts``) already there of another learner or harbour (two sweeps' variants of one name) is refused in one
line, not taken for written; the current stage's tests are named by that stage's own variants.

    python scripts/harbour_pose_tests.py examples/sweeps/harbour-levers.toml runs/harbour-levers
    python scripts/harbour_pose_tests.py examples/sweeps/harbour-current.toml runs/harbour-current --current
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.errors import UserError  # noqa: E402
from fmu.files import atomic_write, scratch_folder  # noqa: E402
from fmu.harbor.harbor import resolve_harbor  # noqa: E402
from rlfd.sweep.sweep import Run, load_sweep  # noqa: E402
from rlfd.sweep.sweep_state import finished  # noqa: E402

TESTS = ROOT / "docs" / "results" / "harbour" / "tests"
POSES = 200  # the held-out set: 200 poses drawn with the held-out seed
CURRENT = TESTS.parent / "current"
# the current test: 100 held-out poses x 8 directions of a 10 % current, a 1 m/s wind the same way
CURRENT_ARGS = ["--starts", "100", "--speeds", "10", "--directions", "8", "--wind", "1.0", "--moor"]


def test_name(run) -> str:
    """The test file's stem: the variant (or, without variants, the learner) and the seed."""
    kind = run.variant if run.variant != "default" else run.algo
    return f"{kind}-seed{run.seed}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, help="the sweep file")
    parser.add_argument("runs", type=Path, help="the folder of its run directories")
    parser.add_argument("--current", action="store_true", help="the current stage's test (berth robustness)")
    args = parser.parse_args(argv)
    try:
        targets = [(run, (CURRENT / test_name(run)) if args.current else TESTS / f"{test_name(run)}.json")
                   for run in load_sweep(args.sweep).runs]
        for run, target in targets:  # every clash refused before the first test runs
            if not args.current and target.exists():
                check_same_run(target, run)
        for run, target in targets:
            if target.exists() or not finished(args.runs / run.run_dir, run.episodes):
                continue
            if not (robustness_test if args.current else eval_test)(str(args.runs / run.run_dir), target):
                return 1
            print(target.relative_to(ROOT) if target.is_relative_to(ROOT) else target)
    except UserError as exc:
        print(f"harbour_pose_tests: {exc}", file=sys.stderr)
        return 2
    return 0


def check_same_run(target: Path, run: Run) -> None:
    """Refuse a held-out test already at ``target`` that another learner or harbour wrote: two sweeps
    whose variants share a name would otherwise have the later one's runs never tested."""
    try:
        test = json.loads(target.read_text())
        found = (test["algo"], test["harbor"])
    except (OSError, ValueError, KeyError, TypeError):
        raise UserError(f"{target}: not a held-out test (berth eval --starts); move it away to test {run.run_dir}") from None
    want = (run.algo, resolve_harbor(run.harbor).name)
    if found != want:
        raise UserError(f"{target} is a test of {found[0]} in harbour {found[1]}, not of this sweep's {run.variant} "
                        f"({want[0]} in harbour {want[1]}): give the variant a name of its own")


def berth(argv: list[str]) -> subprocess.CompletedProcess:
    """``berth argv`` in a fresh process; its error line goes to stderr when it fails."""
    done = subprocess.run([sys.executable, "-m", "rlfd.cli", *argv, "--quiet"], capture_output=True, text=True, cwd=ROOT)
    if done.returncode != 0:
        print(f"{argv[1]}: {done.stderr.strip()}", file=sys.stderr)
    return done


def eval_test(run_dir: str, target: Path) -> bool:
    done = berth(["eval", run_dir, "--starts", str(POSES)])
    if done.returncode == 0:
        atomic_write(target, done.stdout)
    return done.returncode == 0


def robustness_test(run_dir: str, target: Path) -> bool:
    """The current test into a scratch folder, moved to ``target`` whole when it has finished."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with scratch_folder("berth-current-", dir=target.parent) as tmp:
        done = berth(["robustness", run_dir, *CURRENT_ARGS, "--out", str(tmp / "test")])
        if done.returncode == 0:
            shutil.move(str(tmp / "test"), str(target))
    return done.returncode == 0


if __name__ == "__main__":
    raise SystemExit(main())
