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
