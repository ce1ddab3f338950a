"""A sweep page's "Time to a controller" table (docs/training.md, "Time to a controller"): per case and
row, the first successful test, the test a streak holds from (episode and the run's own wall time),
and how many runs succeed at the tests of episodes 150 and 300, where the goals of getting faster to
a controller are stated."""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence
from typing import Protocol

from rlfd.evaluation.time_to_controller import Milestone, first_success, holds_from, read_trials

GOAL_EPISODES = (150, 300)  # the tests the goals are stated at (docs/training.md, "Time to a controller")


class TimedRun(Protocol):
    """What the table reads of a run's summary (rlfd.sweep.sweep_report.RunSummary)."""

    first_success: Milestone | None
    holds_from: Milestone | None
    test_interval: int
    tests: list[tuple[float, float]]  # (episode, success) of every test


def milestones(evals: list[dict[str, float]]) -> dict:
    """The time-to-a-controller fields of a run's tests (rlfd.evaluation.time_to_controller)."""
    trials = read_trials(evals)
    interval = trials[0].episode if trials else 0
    return {"first_success": first_success(trials), "holds_from": holds_from(trials), "test_interval": interval}


def milestone_cell(marks: list[Milestone | None], wall: bool = False) -> str:
    """Median and range over seeds of a milestone's episode (or wall time), and how many never reach it."""
    reached = [(m.wall_time if wall else m.episode) for m in marks if m is not None]
    never = len(marks) - len(reached)
    if not reached:
        return f"never ({never})"
    unit = " s" if wall else ""
    text = f"{statistics.median(reached):.0f}{unit} ({min(reached):.0f}-{max(reached):.0f})"
    return text + (f", never in {never}" if never else "")


def success_cell(runs: Sequence[TimedRun], episode: int) -> str:
    """Successful tests of ``episode`` out of the runs that have one (``-``: none has)."""
    outcomes = [{int(e): s >= 0.5 for e, s in r.tests}.get(episode) for r in runs]
    tested = [o for o in outcomes if o is not None]
    return f"{sum(tested)}/{len(tested)}" if tested else "-"


def time_table(groups: Mapping[str, Sequence[TimedRun]], title: str) -> list[str]:
    """Time to a controller: the first successful test and the test a streak holds from, over seeds,
    and the successes at the goals' tests."""
    intervals = sorted({r.test_interval for runs in groups.values() for r in runs})
    at = " | ".join(f"success at the test of episode {e}" for e in GOAL_EPISODES)
    lines = [f"#### Time to a controller, {title}", "",
             f"Median (range) over seeds of the test's episode; tests every {'/'.join(map(str, intervals))} episodes. "
             "\"Holds from\": the first test that starts 3 successes in 4 tests. Wall times are each run's own "
             "clock (runs trained side by side share the cores). \"Success at the test of episode N\": successful tests of "
             "that episode over the runs that test there (-: none does).", "",
             f"| | runs | first successful test (episode) | holds from (episode) | holds from (wall time) | {at} |",
             "|---|---|---|---|---|" + "---|" * len(GOAL_EPISODES)]
    for label, runs in groups.items():
        if runs:
            cells = " | ".join(success_cell(runs, e) for e in GOAL_EPISODES)
            lines.append(f"| {label} | {len(runs)} | {milestone_cell([r.first_success for r in runs])} "
                         f"| {milestone_cell([r.holds_from for r in runs])} "
                         f"| {milestone_cell([r.holds_from for r in runs], wall=True)} | {cells} |")
    return lines + [""]
