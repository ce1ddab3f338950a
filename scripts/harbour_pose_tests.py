"""The held-out pose tests of the harbour-wide sweeps (docs/harbour-wide.md): for every finished run
of a sweep that has no test yet, ``berth eval RUN --starts 200`` into
``docs/results/harbour/tests/<variant>-seed<N>.json`` (a sweep without variants: ``<algo>-seed<N>``).
Resumable: a test already written is kept, and each is written whole.

    python scripts/harbour_pose_tests.py examples/sweeps/harbour-levers.toml runs/harbour-levers
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.files import atomic_write  # noqa: E402
from rlfd.sweep.sweep import load_sweep  # noqa: E402
from rlfd.sweep.sweep_state import finished  # noqa: E402

TESTS = ROOT / "docs" / "results" / "harbour" / "tests"
POSES = 200  # the held-out set: 200 poses drawn with the held-out seed


def test_name(run) -> str:
    """The test file's stem: the variant (or, without variants, the learner) and the seed."""
    kind = run.variant if run.variant != "default" else run.algo
    return f"{kind}-seed{run.seed}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, help="the sweep file")
    parser.add_argument("runs", type=Path, help="the folder of its run directories")
    args = parser.parse_args(argv)
    sweep = load_sweep(args.sweep)
    for run in sweep.runs:
        target = TESTS / f"{test_name(run)}.json"
        if target.exists() or not finished(args.runs / run.run_dir, run.episodes):
            continue
        done = subprocess.run([sys.executable, "-m", "rlfd.cli", "eval", str(args.runs / run.run_dir),
                               "--starts", str(POSES), "--quiet"], capture_output=True, text=True, cwd=ROOT)
        if done.returncode != 0:
            print(f"{run.run_dir}: {done.stderr.strip()}", file=sys.stderr)
            return 1
        atomic_write(target, done.stdout)
        print(target.relative_to(ROOT))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
