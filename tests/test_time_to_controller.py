"""Time to a controller: the first successful test and the first test a streak holds from."""

from __future__ import annotations

from rlfd.evaluation.time_to_controller import Milestone, Trial, first_success, holds_from, read_trials


def run(outcomes: str, every: int = 10) -> list[Trial]:
    return [Trial(every * (i + 1), c == "1", 2.0 * (i + 1)) for i, c in enumerate(outcomes)]


def test_the_first_success_is_the_first_successful_test() -> None:
    assert first_success(run("0010111")) == Milestone(30, 6.0)
    assert first_success(run("0000")) is None


def test_a_streak_is_three_successes_in_four_tests_starting_with_a_success() -> None:
    assert holds_from(run("0100110111")) == Milestone(50, 10.0)  # 1,0,0,1 holds two; 1,1,0,1 three
    assert holds_from(run("0101101111")) == Milestone(20, 4.0)  # 1,0,1,1: three in four
    assert holds_from(run("01100110")) is None  # 1,1,0,0 and 1,0,0,1 hold two; the last three miss one
    assert holds_from(run("1100")) is None
    assert holds_from(run("00111")) == Milestone(30, 6.0)  # three at the end, all successes
    assert holds_from(run("0011")) is None  # two at the end are not enough


def test_the_rows_of_evaluations_csv_are_read_in_episode_order() -> None:
    rows = [{"episode": 20.0, "success": 1.0, "wall_time": 5.0}, {"episode": 10.0, "success": 0.0, "wall_time": 2.5}]
    assert read_trials(rows) == [Trial(10, False, 2.5), Trial(20, True, 5.0)]


def test_the_time_table_counts_successes_at_the_goals_tests_among_the_runs_that_have_them() -> None:
    from types import SimpleNamespace

    from rlfd.sweep.time_report import time_table

    def summary(outcomes: str, every: int) -> SimpleNamespace:
        trials = run(outcomes, every)
        return SimpleNamespace(first_success=first_success(trials), holds_from=holds_from(trials), test_interval=every,
                               tests=[(float(t.episode), float(t.success)) for t in trials])

    every_50 = summary("001011", 50)  # tests at 50 ... 300: 150 succeeds, 300 succeeds
    every_10 = summary("0" * 14 + "0" + "1" * 15, 10)  # 150 fails, 300 succeeds
    short = summary("0001", 50)  # no test at 300
    lines = time_table({"a": [every_50, every_10, short], "none": []}, "case 1")
    header = next(line for line in lines if line.startswith("| | runs"))
    assert header.endswith("| success at the test of episode 150 | success at the test of episode 300 |")
    row = next(line for line in lines if line.startswith("| a |"))
    assert row.endswith("| 1/3 | 2/2 |"), row
    assert not any(line.startswith("| none |") for line in lines)
    assert "tests every 10/50 episodes" in " ".join(lines)
