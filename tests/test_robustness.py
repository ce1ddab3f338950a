"""``berth robustness``: every (run, case, speed, direction) cell under a fixed current, infeasible
cells listed and left out, a table and a polar plot per learner (docs/robustness.md)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from fmu.errors import UserError
from rlfd.cli import main
from rlfd.robustness import Cell, drift_bound, summary

ROOT = Path(__file__).resolve().parent.parent
PRETRAINED = ROOT / "examples" / "pretrained" / "sgac-case1"


def test_the_drift_bound_is_the_cross_component_less_the_heading_tolerance() -> None:
    assert drift_bound(0.1, 0.0, math.pi) == pytest.approx(0.0, abs=1e-15)  # along the berth heading
    assert drift_bound(0.1, math.pi / 2, math.pi) == pytest.approx(0.1 * math.cos(math.radians(15)))
    assert drift_bound(0.05, math.pi / 2, math.pi) < 0.05  # the 20 % cells are all feasible


def test_infeasible_cells_are_counted_and_left_out_of_the_rates() -> None:
    common = dict(run="r", algo="sgac", trained_disturbance=False, seed=0, case=1, speed_percent=40.0,
                  berthed=False, final_position_error=1.0, max_yaw_rate=3.0)
    cells = [Cell(direction_deg=0.0, feasible=True, success=True, **common),
             Cell(direction_deg=90.0, feasible=False, success=False, **common)]
    (row,) = summary(cells)
    assert row["cells"] == 1 and row["infeasible"] == 1 and row["success_rate"] == 1.0


def test_berth_robustness_writes_cells_table_and_polar_plot(tmp_path: Path, capsys) -> None:
    out = tmp_path / "rob"
    assert main(["robustness", str(PRETRAINED), "--out", str(out), "--cases", "1,3", "--speeds", "0,10",
                 "--directions", "4", "--quiet"]) == 0
    printed = capsys.readouterr().out.split()
    rows = list(csv.DictReader((out / "cells.csv").open()))
    assert len(rows) == 2 * 2 * 4 and {r["direction_deg"] for r in rows} == {"0.0", "90.0", "180.0", "270.0"}
    assert "sgac (still water)" in (out / "summary.md").read_text()
    assert (out / "polar_sgac_still_water.png").stat().st_size > 10_000 and len(printed) == 3
    still = [r for r in rows if r["speed_percent"] == "0.0"]
    assert all(r["berthed"] == "True" for r in still)  # in still water it berths from both cases (within limits or not)
    assert main(["robustness", str(PRETRAINED), "--out", str(out), "--speeds", "x"]) == 2


def test_own_case_tests_each_run_from_its_training_case_only(tmp_path: Path) -> None:
    from rlfd.robustness import evaluate_cells

    cells = evaluate_cells([PRETRAINED], cases=(1, 2, 3), speeds_percent=(0.0,), directions=2, progress=False,
                           own_case=True)
    assert [c.case for c in cells] == [1, 1]  # the shipped actor was trained on case 1


def test_a_wind_blows_the_same_way_as_each_cells_current_and_is_reported_apart(tmp_path: Path) -> None:
    from rlfd.robustness import evaluate_cells

    calm, windy = (evaluate_cells([PRETRAINED], speeds_percent=(10.0,), directions=2, progress=False, own_case=True,
                                  wind_speed=w) for w in (0.0, 2.0))
    assert [c.wind_speed for c in windy] == [2.0, 2.0] and [c.wind_speed for c in calm] == [0.0, 0.0]
    assert [c.final_position_error for c in calm] != [c.final_position_error for c in windy]  # the wind pushed it
    rows = summary(calm + windy)
    assert [(r["wind_speed"], r["cells"]) for r in rows] == [(0.0, 2), (2.0, 2)]
    with pytest.raises(UserError, match="must be in \\[0, 30\\] m/s"):
        evaluate_cells([PRETRAINED], wind_speed=-1.0, progress=False)


def test_success_and_berthed_are_averaged_alike_over_seeds() -> None:
    """Each seed weighs the same in both rates, so success (berthed and within the limits) never
    reads above berthed, however many cells each seed has."""
    def cell(seed: int, success: bool, berthed: bool) -> Cell:
        return Cell(run=f"r{seed}", algo="sgac", trained_disturbance=False, seed=seed, case=1, speed_percent=10.0,
                    direction_deg=0.0, feasible=True, success=success, berthed=berthed, final_position_error=0.1,
                    max_yaw_rate=4.0)

    cells = [cell(0, True, True), cell(0, False, False), cell(1, True, True), cell(1, False, True), cell(1, False, False),
             cell(1, False, False)]
    (row,) = summary(cells)
    assert row["success_rate"] == pytest.approx((1 / 2 + 1 / 4) / 2)
    assert row["berthed_rate"] == pytest.approx((1 / 2 + 2 / 4) / 2) and row["success_rate"] <= row["berthed_rate"]
