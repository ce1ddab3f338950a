"""Time to a controller (docs/training.md, "Time to a controller"): read from a run's tests.

A run tests its deterministic actor every ``eval_every`` episodes (``evaluations.csv``: episode,
success within the operating limits, wall time). Two milestones:

- the **first success**: the first test that succeeds;
- **holds from**: the first test that starts a streak, i.e. it succeeds and at least
  :data:`STREAK_SUCCESSES` of it and the :data:`STREAK_WINDOW` - 1 tests after it succeed. Near the
  end of a run, where fewer tests follow, every remaining test must succeed and there must be at
  least :data:`STREAK_SUCCESSES` of them.

Both give the episode and the wall time of that test, or None when the run never reached it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

STREAK_SUCCESSES = 3
STREAK_WINDOW = 4


@dataclass(frozen=True)
class Milestone:
    episode: int
    wall_time: float  # seconds of training (the run's own clock) when the test was written


@dataclass(frozen=True)
class Trial:
    episode: int
    success: bool
    wall_time: float


def first_success(tests: Sequence[Trial]) -> Milestone | None:
    """The first successful test."""
    for t in tests:
        if t.success:
            return Milestone(t.episode, t.wall_time)
    return None


def holds_from(tests: Sequence[Trial]) -> Milestone | None:
    """The first test that starts a streak of at least 3 successes in 4 tests (module docstring)."""
    for i, t in enumerate(tests):
        if not t.success:
            continue
        window = tests[i:i + STREAK_WINDOW]
        wins = sum(w.success for w in window)
        full = len(window) == STREAK_WINDOW
        if (full and wins >= STREAK_SUCCESSES) or (not full and wins == len(window) >= STREAK_SUCCESSES):
            return Milestone(t.episode, t.wall_time)
    return None


def read_trials(rows: Sequence[dict[str, float]]) -> list[Trial]:
    """``evaluations.csv`` rows (episode, success, wall_time columns) as tests, in episode order."""
    return sorted((Trial(int(r["episode"]), float(r["success"]) >= 0.5, float(r["wall_time"])) for r in rows),
                  key=lambda t: t.episode)
