"""Probe: do the harbour-wide students fail from the same held-out poses, seed after seed?
(docs/harbour-wide.md, "Where the students fail"; read from the shipped tests, no training.)

Every held-out test of the NMPC-taught SGAC runs (nmpc-cap10, its 2 x 256 actor, that actor with DAgger)
lists the outcome of each of the same 200 poses. A pose every test fails from is hard for the task's
learners; failures spread over many poses, each failed by few tests, are the actors' own errors.

    .venv/bin/python experiments/harbour_failure_overlap.py
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

TESTS = Path(__file__).resolve().parent.parent / "docs" / "results" / "harbour" / "tests"
VARIANTS = {"nmpc-cap10": (10, 11, 12, 13), "nmpc-cap10-actor256x2": (10, 11, 12, 13),
            "nmpc-cap10-actor256x2-dagger": (11, 12, 13)}


def main() -> None:
    tests = [json.loads((TESTS / f"{v}-seed{s}.json").read_text()) for v, seeds in VARIANTS.items() for s in seeds]
    failed = Counter(i for t in tests for i, r in enumerate(t["results"]) if not r["success"])
    poses = tests[0]["results"]
    print(f"{sum(failed.values())} failures over {len(tests)} tests of {len(poses)} poses: {len(failed)} poses fail at least once")
    for times, count in sorted(Counter(failed.values()).items()):
        print(f"  {count} pose{'s fail' if count > 1 else ' fails'} in {times} of the {len(tests)} tests")
    print("the poses most tests fail from (X m, Y m, psi deg):")
    for i, times in failed.most_common(5):
        print(f"  {poses[i]['X']:.2f}, {poses[i]['Y']:.2f}, {poses[i]['psi_deg']:.0f}: {times} of {len(tests)}")


if __name__ == "__main__":
    main()
