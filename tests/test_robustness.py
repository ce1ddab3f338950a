"""``berth robustness``: every (run, case, speed, direction) cell under a fixed current, infeasible
cells listed and left out, a table and a polar plot per learner (docs/robustness.md)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from fmu.errors import UserError
from rlfd.cli import main
from rlfd.evaluation.robustness import Cell, drift_bound, dwell_bound, summary

ROOT = Path(__file__).resolve().parent.parent
PRETRAINED = ROOT / "examples" / "pretrained" / "sgac-case1"


def test_the_drift_bound_is_the_least_cross_component_within_the_heading_tolerance() -> None:
    assert drift_bound(0.1, 0.0, math.pi) == pytest.approx(0.0, abs=1e-15)  # along the berth heading
    assert drift_bound(0.1, math.pi / 2, math.pi) == pytest.approx(0.1 * math.cos(math.radians(15)))
    assert drift_bound(0.05, math.pi / 2, math.pi) < 0.05  # the 20 % cells are all feasible
    headings = math.pi + np.radians(np.linspace(-15.0, 15.0, 30001))
    for direction in np.radians([10.0, 30.0, 45.0, 100.0, 135.0, 200.0, 290.0]):
        brute = float(np.min(0.1 * np.abs(np.sin(direction - headings))))  # the cross component, every heading
        assert drift_bound(0.1, direction, math.pi) == pytest.approx(brute, abs=1e-8)


@pytest.mark.parametrize("direction_deg", [45.0, 90.0, 120.0])
def test_a_steady_ship_drifts_across_its_heading_at_the_currents_cross_component(direction_deg: float) -> None:
    """The vessel's kinetics under the current (eq. 1-5 with the environment's tau_d): heading held by
    the yaw moment (the one that keeps r at zero one step ahead), any thrust; after the transient the ground velocity across the heading is the
    current's component across it, whatever the thrust, so no thrust keeps station in a cross current."""
    from fmu.environment.environment import Environment, current_force
    from fmu.twin import derivatives, euler_step
    from fmu.vessel import PAPER_VESSEL

    speed, direction, heading = 0.025, math.radians(direction_deg), math.pi + math.radians(15.0)
    env = Environment(current_speed=speed, current_direction=direction)
    for tau_u in (-0.5, 0.0, 0.6):
        state = np.array([0.0, 0.0, 0.0, 5.0, 3.0, heading])
        for _ in range(400):
            tau_d = current_force(state, env)
            free = derivatives(state, np.array([tau_u, 0.0]), PAPER_VESSEL, tau_d)  # eq. (5) with tau_r = 0
            tau_r = -PAPER_VESSEL.m33 * (state[2] + free[2])
            state = euler_step(state, np.array([tau_u, tau_r]), disturbance=tau_d)
        u, v, r, psi = state[0], state[1], state[2], state[5]
        ground = np.array([u * math.cos(psi) - v * math.sin(psi), u * math.sin(psi) + v * math.cos(psi)])
        across = float(ground @ np.array([-math.sin(psi), math.cos(psi)]))
        assert abs(r) < 1e-12 and abs(psi - heading) < 1e-12 and abs(tau_r) < 0.2
        assert across == pytest.approx(speed * math.sin(direction - heading), abs=1e-9)


def test_the_dwell_bound_is_the_longest_steady_crossing_of_the_berth_zone() -> None:
    """Brute force over headings within the tolerance and speeds along them: the longest time a steady
    ship stays in a 1.0 x 0.5 m zone, against dwell_bound; infinite only along the berth axis."""
    assert dwell_bound(0.025, 0.0, math.pi, 1.0, 0.5) == dwell_bound(0.025, math.pi, math.pi, 1.0, 0.5) == math.inf
    along = np.linspace(-0.3, 0.3, 4001)
    for direction_deg in (45.0, 90.0, 135.0):
        direction, best = math.radians(direction_deg), 0.0
        for offset in np.radians(np.linspace(-15.0, 15.0, 121)):
            e, n = np.array([math.cos(offset), math.sin(offset)]), np.array([-math.sin(offset), math.cos(offset)])
            p = 0.025 * np.array([math.cos(direction), math.sin(direction)]) @ n
            g = along[:, None] * e + p * n  # ground velocities in the zone's axes
            best = max(best, float(np.max(1.0 / np.maximum(np.abs(g[:, 0]) / 1.0, np.abs(g[:, 1]) / 0.5))))
        bound = dwell_bound(0.025, direction, math.pi, 1.0, 0.5)
        assert best <= bound * (1 + 1e-9) and best == pytest.approx(bound, rel=2e-3)
    assert dwell_bound(0.025, math.pi / 2, math.pi, 1.0, 0.5) < 31.0  # 10 % across: a 31 s window of 150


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
    from rlfd.evaluation.robustness import evaluate_cells

    cells = evaluate_cells([PRETRAINED], cases=(1, 2, 3), speeds_percent=(0.0,), directions=2, progress=False,
                           own_case=True)
    assert [c.case for c in cells] == [1, 1]  # the shipped actor was trained on case 1


def test_a_wind_blows_the_same_way_as_each_cells_current_and_is_reported_apart(tmp_path: Path) -> None:
    from rlfd.evaluation.robustness import evaluate_cells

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


def test_the_dwell_table_of_the_robustness_page_is_dwell_bound() -> None:
    """docs/results/robustness-evidence.md's table of crossing times: its rows are dwell_bound of the paper's zone."""
    import re

    page = (ROOT / "docs" / "results" / "robustness-evidence.md").read_text()
    rows = re.findall(r"^  \| (\d+) \| (\d+) s \| (\d+) s \|$", page, flags=re.M)
    assert [int(r[0]) for r in rows] == [5, 10, 20]
    for percent, oblique, across in rows:
        speed = 0.25 * int(percent) / 100
        assert round(dwell_bound(speed, math.radians(45.0), math.pi, 1.0, 0.5)) == int(oblique)
        assert round(dwell_bound(speed, math.radians(90.0), math.pi, 1.0, 0.5)) == int(across)


def test_the_mooring_test_is_its_own_learner_row_and_old_cells_files_still_read(tmp_path: Path) -> None:
    """``--moor`` tests a still-water run on the mooring task: its cells say so, record when the lines
    were made fast, and are summarised apart; a cells.csv from before these columns reads as not moored."""
    from rlfd.evaluation.robustness import evaluate_cells, learner_label, read_cells, write_outputs

    plain, moored = (evaluate_cells([PRETRAINED], speeds_percent=(0.0,), directions=1, progress=False, own_case=True,
                                    moor=m) for m in (None, True))
    assert not plain[0].moored_test and math.isnan(plain[0].moored_at)
    assert moored[0].moored_test and 0 < moored[0].moored_at < 150 and moored[0].berthed  # berths in still water
    assert learner_label(moored[0]) == "sgac (still water), moored test" != learner_label(plain[0])
    assert [r["learner"] for r in summary(plain + moored)] == ["sgac (still water)", "sgac (still water), moored test"]
    write_outputs(plain + moored, tmp_path)
    back = read_cells(tmp_path / "cells.csv")
    assert [(c.moored_test, c.moored_at) for c in back[1:]] == [(True, moored[0].moored_at)] and not back[0].moored_test
    old = tmp_path / "old.csv"
    with (tmp_path / "cells.csv").open() as src:
        rows = list(csv.DictReader(src))
    keep = [k for k in rows[0] if k not in ("trained_moored", "moored_test", "moored_at")]
    with old.open("w", newline="") as dst:
        writer = csv.DictWriter(dst, keep, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    assert [c.moored_test for c in read_cells(old)] == [False, False]


def test_the_experts_model_is_recorded_and_a_known_model_is_its_own_learner_row(tmp_path: Path) -> None:
    """MPBE's model (config.json's model) goes into each cell; a run whose expert planned with the vessel's
    own model is its own learner row; cells files from before the column read as the learned model's."""
    from dataclasses import replace

    from rlfd.evaluation.robustness import evaluate_cells, learner_label, read_cells, write_outputs

    (cell,) = evaluate_cells([PRETRAINED], speeds_percent=(0.0,), directions=1, progress=False, own_case=True)
    assert cell.expert_model == "learned" and learner_label(cell) == "sgac (still water)"
    known = replace(cell, expert_model="known")
    assert learner_label(known) == "sgac (still water, known model)"
    assert learner_label(replace(cell, algo="td3", expert_model="")) == "td3 (still water)"
    write_outputs([cell, known], tmp_path)
    assert [c.expert_model for c in read_cells(tmp_path / "cells.csv")] == ["learned", "known"]
    lines = (tmp_path / "cells.csv").read_text().splitlines()
    column = lines[0].split(",").index("expert_model")
    old = "\n".join(",".join(v for i, v in enumerate(line.split(",")) if i != column) for line in lines)
    (tmp_path / "old.csv").write_text(old + "\n")
    assert [learner_label(c) for c in read_cells(tmp_path / "old.csv")] == ["sgac (still water)"] * 2


def test_the_governors_estimate_at_test_is_recorded_and_is_its_own_learner_row(tmp_path: Path) -> None:
    """``--governor-estimate`` on a governed run trained without it: its cells say so and are summarised
    apart (and their polar plot's file name stays plain); cells files from before the column read as without."""
    from rlfd.evaluation.robustness import by_learner, evaluate_cells, learner_label, read_cells, write_outputs

    governed = ROOT / "docs/results/robustness/runs/mooring-drift-known/sgac_case1_seed0_ep700"
    plain, estimating = (evaluate_cells([governed], speeds_percent=(10.0,), directions=1, progress=False,
                                        own_case=True, moor=True, governor_estimate=e)[0] for e in (None, True))
    assert not plain.governor_estimate and estimating.governor_estimate
    assert learner_label(estimating) == learner_label(plain) + ", governor's estimate"
    assert [r["learner"] for r in summary([plain, estimating])] == [learner_label(plain), learner_label(estimating)]
    assert all("'" not in stem for stem, _ in by_learner([plain, estimating]).values())
    write_outputs([plain, estimating], tmp_path)
    assert [c.governor_estimate for c in read_cells(tmp_path / "cells.csv")] == [False, True]
    lines = (tmp_path / "cells.csv").read_text().splitlines()
    assert lines[0].endswith(",governor_estimate")
    (tmp_path / "old.csv").write_text("\n".join(line.rsplit(",", 1)[0] for line in lines) + "\n")
    assert [c.governor_estimate for c in read_cells(tmp_path / "old.csv")] == [False, False]


def test_the_success_interval_resamples_whole_runs() -> None:
    """The bootstrap interval is the rate's where every run succeeds alike, widens when the runs differ
    (cells of one run are not independent), leaves out infeasible cells, and is seeded."""
    from rlfd.evaluation.robustness import success_interval

    def cells(wins_per_run: list[int], per_run: int = 8) -> list[Cell]:
        return [Cell(f"run{r}", "sgac", True, r, 1, 10.0, 45.0 * k, True, k < wins, k < wins, 0.1, 1.0)
                for r, wins in enumerate(wins_per_run) for k in range(per_run)]

    assert success_interval(cells([8] * 10)) == (1.0, 1.0, 1.0)
    even, uneven = success_interval(cells([6] * 10)), success_interval(cells([8] * 7 + [0] * 3))
    assert even == (0.75, 0.75, 0.75) and uneven[0] == 0.7 and uneven[1] < 0.5 < 0.9 < uneven[2]
    infeasible = [Cell("x", "sgac", True, 0, 1, 10.0, 0.0, False, False, False, 1.0, 1.0)]
    assert success_interval(cells([8, 0]) + infeasible)[0] == 0.5
    assert success_interval(cells([8, 4, 0])) == success_interval(cells([8, 4, 0]))
    assert all(math.isnan(v) for v in success_interval(infeasible))
    (row,) = summary(cells([8, 4, 0]))
    assert row["success_interval"] == success_interval(cells([8, 4, 0]))[1:]
