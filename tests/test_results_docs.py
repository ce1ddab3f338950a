"""The results pages are what their shipped runs say: rebuilding each from its runs gives the same tables."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = {  # page -> the notes file whose rebuild command makes it (results.md: the notes of the grid)
    "docs/results.md": "docs/results/notes.md",
    "docs/results-3seeds.md": "docs/results/notes-3seeds.md",
    "docs/results/hp_sgac_case2.md": "docs/results/hp_case2_notes.md",
    "docs/results/hp_sgac_horizon.md": "docs/results/hp_horizon_notes.md",
    "docs/results/hp_limits.md": "docs/results/hp_limits_notes.md",
    "docs/results/hp_levers.md": "docs/results/hp_levers_notes.md",
    "docs/results/hp_sigma.md": "docs/results/hp_sigma_notes.md",
    "docs/results/faster-tuning.md": "docs/results/faster_notes.md",
    "docs/results/faster-experts.md": "docs/results/faster-experts_notes.md",
    "docs/results/harbour-tuning.md": "docs/results/harbour_notes.md",
}


def rebuild_command(notes: Path) -> list[str]:
    """The rebuild command quoted in a notes file: ``python scripts/run_results.py ... --report-only``
    or ``berth sweep FILE --report DIR --out PAGE ...`` (run as ``python -m rlfd.cli``)."""
    text = notes.read_text()
    found = re.search(r"python (scripts/run_results\.py [^\n`]*--report-only[^\n`]*)", text)
    if found:
        return shlex.split(found.group(1))
    found = re.search(r"berth (sweep [^\n`]*--report [^\n`]*)", text)
    assert found, f"{notes} quotes no rebuild command"
    return ["-m", "rlfd.cli", *shlex.split(found.group(1))]


def table_rows(text: str) -> list[str]:
    """The table rows of a markdown text, also those indented under a list item."""
    return [line.strip() for line in text.splitlines() if line.lstrip().startswith("|")]


@pytest.mark.parametrize("page", sorted(PAGES))
def test_page_tables_rebuild_from_the_shipped_runs(page: str, tmp_path: Path) -> None:
    cmd = rebuild_command(ROOT / PAGES[page])
    cmd[cmd.index("--out") + 1] = str(tmp_path / Path(page).name)
    subprocess.run([sys.executable, *cmd], cwd=ROOT, check=True, capture_output=True, text=True)
    rebuilt = table_rows((tmp_path / Path(page).name).read_text())
    assert rebuilt and rebuilt == table_rows((ROOT / page).read_text())
    assert not any("| 0 |" in row for row in rebuilt), "a row of the page has no finished runs"


# ---- docs/robustness.md: its tables from the shipped cells, the cells from the shipped actors -------


def robustness_text() -> str:
    """docs/robustness.md (the how-to and the result in short) and its evidence page, where the
    measurements are (docs/results/robustness-evidence.md)."""
    return "\n".join((ROOT / "docs" / name).read_text() for name in ("robustness.md", "results/robustness-evidence.md"))

ROBUSTNESS_CELLS = ("docs/results/robustness/cells.csv", "docs/results/robustness-wind/cells.csv",
                    "docs/results/robustness-h10/cells.csv", "docs/results/robustness-mooring/cells.csv",
                    "docs/results/robustness-drift/cells.csv", "docs/results/robustness-drift-current10/cells.csv",
                    "docs/results/robustness-drift-current10/wind/cells.csv", "docs/results/robustness-drift-known/cells.csv",
                    "docs/results/robustness-drift-known/wind/cells.csv", "docs/results/robustness-drift-known-confirm/cells.csv",
                    "docs/results/robustness-drift-known-10seeds/cells.csv", "docs/results/robustness-drift-known-10seeds/wind/cells.csv",
                    "docs/results/robustness-drift-known-10seeds/still-water/cells.csv")


def interval_text(cells) -> str:
    """How docs/robustness.md prints a success rate's 95 % interval (rlfd.evaluation.robustness.success_interval)."""
    from rlfd.evaluation.robustness import success_interval

    _, low, high = success_interval(cells)
    return f"{low:.2f}-{high:.2f}"


def at_speed(cells, percent: float) -> list:
    """The cells of one current speed (% of the top speed)."""
    return [c for c in cells if c.speed_percent == percent]


@pytest.mark.parametrize("cells", ROBUSTNESS_CELLS)
def test_the_robustness_tables_rebuild_from_the_shipped_cells(cells: str) -> None:
    from rlfd.evaluation.robustness import read_cells, summary_table

    page = table_rows(robustness_text())
    rows = summary_table(read_cells(ROOT / cells))[2:]
    assert rows and all(row in page for row in rows), f"{cells}: a row of its summary is not on the page"


def test_the_shipped_robustness_cells_are_what_the_shipped_actors_do() -> None:
    """Two shipped controllers (one trained with the disturbance, one in still water) tested again at
    10 % from all 8 directions: the cells of docs/results/robustness/cells.csv."""
    from rlfd.evaluation.robustness import evaluate_cells, read_cells

    shipped = read_cells(ROOT / ROBUSTNESS_CELLS[0])
    picks = [next(c.run for c in shipped if c.trained_disturbance == trained and c.algo == algo)
             for trained, algo in ((True, "sgac"), (False, "td3"))]
    for run in picks:
        again = evaluate_cells([ROOT / run], speeds_percent=(10.0,), progress=False, own_case=True)
        mine = [c for c in shipped if c.run == run and c.speed_percent == 10.0]
        assert [(c.direction_deg, c.success, c.berthed) for c in again] == [(c.direction_deg, c.success, c.berthed) for c in mine]
        assert [c.final_position_error for c in again] == pytest.approx([c.final_position_error for c in mine], abs=1e-9)


@pytest.mark.parametrize("folder, cells_file, runs", [("robustness", ROBUSTNESS_CELLS[0], 56),
                                                      ("robustness-h10", ROBUSTNESS_CELLS[2], 30)])
def test_the_first_berth_rows_agree_with_the_robustness_cells_and_the_page(folder: str, cells_file: str,
                                                                           runs: int) -> None:
    """first_berth.csv (experiments/first_berth_probe.py) judges success at T as `berth robustness` does,
    every success at T was berthed at some step, and docs/robustness.md prints its totals."""
    import csv

    from rlfd.evaluation.robustness import read_cells

    rows = list(csv.DictReader((ROOT / "docs" / "results" / folder / "first_berth.csv").open()))
    cells = {(c.run, c.direction_deg): c for c in read_cells(ROOT / cells_file) if c.speed_percent == 10.0}
    assert len(rows) == 8 * runs
    for row in rows:
        assert (row["success"] == "True") == cells[(row["run"], float(row["direction_deg"]))].success
        assert row["success"] == "False" or row["berthed_some_step"] == "True"
    page = robustness_text()
    groups = {(r["algo"], r["trained_disturbance"], r["station_keeping_possible"]) for r in rows}
    for algo, trained, keeps in groups:
        mine = [r for r in rows if (r["algo"], r["trained_disturbance"], r["station_keeping_possible"])
                == (algo, trained, keeps)]
        learner = f"{algo} ({'trained with disturbance' if trained == 'True' else 'still water'})"
        kind = "station keeping possible" if keeps == "True" else "drifting"
        line = (f"{learner:34s} {kind:25s}: {len(mine):3d} cells, success at T in "
                f"{sum(r['success'] == 'True' for r in mine):3d}, berthed at some step in "
                f"{sum(r['berthed_some_step'] == 'True' for r in mine):3d}")
        assert line in page


# ---- docs/results/notes.md: the MP-DDPG findings from the shipped training curves -------------------
def test_the_plain_mpddpg_expert_findings_are_its_shipped_training_episodes() -> None:
    """Plain MP-DDPG's behaviour policy is MPBE, so its training successes are the expert's: in how
    many runs it berths in at least half of some 50 episodes in a row, and in how many at the end."""
    import csv

    runs = sorted((ROOT / "docs/results/grid/paper-mpddpg").glob("mpddpg_case*_seed*_ep700"))
    assert len(runs) == 15
    wins = {}
    for run in runs:
        with (run / "metrics.csv").open() as handle:
            wins[run.name] = [float(row["success"]) for row in csv.DictReader(handle)]
    best = {name: max(sum(s[i:i + 50]) for i in range(len(s) - 49)) for name, s in wins.items()}
    late = {name: sum(s[-50:]) for name, s in wins.items()}
    seed2 = wins["mpddpg_case1_seed2_ep700"]
    assert sum(b >= 25 for b in best.values()) == 4 and [n for n, v in late.items() if v >= 25] == ["mpddpg_case3_seed4_ep700"]
    assert sum(seed2) == 445 and all(sum(seed2[a:a + 50]) == 50 for a in (250, 400, 550)) and sum(seed2[-50:]) == 0
    notes = (ROOT / "docs/results/notes.md").read_text()
    assert "in 4 of the 15 runs the expert berths in at least half" in " ".join(notes.split())


def test_the_td3_2000_findings_are_its_shipped_evaluations() -> None:
    import csv

    firsts, flipping = [], 0
    for run in sorted((ROOT / "docs/results/grid/td3-2000").glob("td3_case1_seed*_ep2000")):
        with (run / "evaluations.csv").open() as handle:
            tests = [(float(r["episode"]), float(r["success"])) for r in csv.DictReader(handle)]
        firsts.append(min(e for e, s in tests if s))
        late = [s for e, s in tests if e > 1500]
        flipping += any(a != b for a, b in zip(late, late[1:]))
        assert tests[-1] == (2000.0, 1.0)
    assert len(firsts) == 5 and (min(firsts), max(firsts)) == (450.0, 1200.0) and flipping == 3
    assert "its first successful test comes at episode 450-1200" in " ".join((ROOT / "docs/results/notes.md").read_text().split())


def test_the_mooring_findings_are_the_shipped_cells() -> None:
    """docs/robustness.md, "Mooring": the per-direction successes of the mooring-trained runs at 10 %,
    and the runs that berth in still water, counted from the shipped cells."""
    from collections import Counter

    from rlfd.evaluation.robustness import read_cells

    cells = [c for c in read_cells(ROOT / ROBUSTNESS_CELLS[3]) if c.trained_moored and c.algo == "sgac"]
    assert len(cells) == 15 * 4 * 8 and all(c.moored_test and c.trained_disturbance for c in cells)
    at10 = Counter(c.direction_deg for c in cells if c.speed_percent == 10.0 and c.success)
    assert [at10[d] for d in (225.0, 270.0, 315.0, 0.0, 180.0, 45.0, 90.0, 135.0)] == [13, 10, 12, 6, 9, 1, 1, 1]
    still = {(c.case, c.seed) for c in cells if c.speed_percent == 0.0 and c.success}
    assert len(still) == 8 and [sum(k[0] == case for k in still) for case in (1, 2, 3)] == [3, 2, 3]
    page = " ".join(robustness_text().split())
    assert "mooring-trained runs succeed in 13, 10 and 12 of 15 cells" in page and "in 1 of 15 each" in page
    assert "only 8 of the 15 mooring-trained runs berth (3, 2 and 3 of 5" in page


def test_the_td3_mooring_findings_are_the_shipped_cells() -> None:
    """docs/robustness.md, "Mooring": TD3 trained on the mooring task at 10 %, as tested and with the
    governor's estimate at test (docs/results/robustness-mooring/governor-estimate/cells.csv)."""
    from rlfd.evaluation.robustness import read_cells

    def at10(path: Path, algo: str) -> list:
        return [c for c in read_cells(path) if c.trained_moored and c.algo == algo and c.speed_percent == 10.0]

    td3 = at10(ROOT / ROBUSTNESS_CELLS[3], "td3")
    assert len(td3) == 120 and sum(c.berthed for c in td3) == 40 and sum(c.success for c in td3) == 11
    assert all(c.max_yaw_rate > 5.0 for c in td3 if c.berthed and not c.success)  # deg/s
    estimate = ROOT / "docs/results/robustness-mooring/governor-estimate/cells.csv"
    with_estimate = {algo: at10(estimate, algo) for algo in ("td3", "sgac")}
    assert [sum(c.success for c in with_estimate[a]) for a in ("td3", "sgac")] == [43, 53]
    assert max(c.max_yaw_rate for a in with_estimate for c in with_estimate[a]) <= 5.0
    still = {(c.case, c.seed) for c in read_cells(ROOT / ROBUSTNESS_CELLS[3])
             if c.trained_moored and c.algo == "td3" and c.speed_percent == 0.0 and c.success}
    assert len(still) == 6
    page = " ".join(robustness_text().split())
    assert "runs berth in 40 of the 120 cells at 10 % but succeed in 11: in the other 29" in page
    assert "succeed in 43 of 120 (0.36, no cell above 5 deg/s), and SGAC's in 53 of 120 (0.44, unchanged)" in page
    assert "In still water 6 of its 15 runs berth" in page


def test_the_drift_findings_are_the_shipped_cells() -> None:
    """docs/robustness.md, "The drift": the runs that observe the drift against the same seeds without it
    at 10 %, run by run and by direction, and the runs that berth in still water."""
    from collections import Counter

    from rlfd.evaluation.robustness import read_cells

    cells = read_cells(ROOT / ROBUSTNESS_CELLS[4])
    drift = at_speed(cells, 10.0)
    assert len(drift) == 120 and all(c.observes_drift and c.trained_moored and c.moored_test for c in drift)
    plain = [c for c in at_speed(read_cells(ROOT / ROBUSTNESS_CELLS[3]), 10.0) if c.algo == "sgac" and c.trained_moored]
    wins = lambda cells: Counter((c.case, c.seed) for c in cells if c.success)  # noqa: E731
    diff = [wins(drift)[k] - wins(plain)[k] for k in {(c.case, c.seed) for c in plain}]
    assert (sum(d > 0 for d in diff), sum(d < 0 for d in diff), sum(d == 0 for d in diff)) == (12, 1, 2)
    assert round(sum(diff) / len(diff), 1) == 2.1
    by_direction = Counter(c.direction_deg for c in drift if c.success)
    assert [by_direction[d] for d in (225.0, 270.0, 315.0, 0.0, 180.0, 45.0, 90.0, 135.0)] == [15, 14, 14, 12, 11, 7, 5, 7]
    still = {(c.case, c.seed) for c in at_speed(cells, 0.0) if c.success}
    assert [sum(k[0] == case for k in still) for case in (1, 2, 3)] == [2, 5, 5]
    assert max(c.max_yaw_rate for p in (0.0, 5.0, 10.0) for c in at_speed(cells, p)) <= 5.0
    fast = [c for c in at_speed(cells, 20.0) if c.max_yaw_rate > 5.0]
    assert len(fast) == 5 and sum(c.berthed for c in fast) == 3 and round(max(c.max_yaw_rate for c in fast), 1) == 5.9
    page = " ".join(robustness_text().split())
    assert "12 of the 15 do better, 1 worse, 2 the same: on average 2.1 more of its 8 directions" in page
    assert "15, 14 and 14 onto the quay side (225, 270, 315 deg), 12 and 11 along the berth axis (0, 180 deg), and 7, 5 and 7 off the quay" in page
    assert "In still water 12 of the 15 runs berth (2, 5 and 5 of 5 on cases 1-3), against 8 without the drift" in page
    assert "Up to 10 % no cell passes the yaw-rate limit; at 20 % five do (at most 5.9 deg/s), three of them berthed" in page


def test_the_goal_range_findings_are_the_shipped_cells() -> None:
    """docs/robustness.md, "Trained on the goal's range": the drift runs trained under a current of up to 10 %
    against the same seeds trained under the wider range, by run, direction and speed, and with the wind."""
    from collections import Counter

    from rlfd.evaluation.robustness import read_cells

    cells = read_cells(ROOT / ROBUSTNESS_CELLS[5])
    wide = read_cells(ROOT / ROBUSTNESS_CELLS[4])
    wins = lambda group, p: Counter((c.case, c.seed) for c in at_speed(group, p) if c.success)  # noqa: E731
    assert len(at_speed(cells, 10.0)) == 120 and all(c.observes_drift and c.trained_moored and c.moored_test for c in cells)
    assert sum(wins(cells, 10.0).values()) == 106
    page = " ".join(robustness_text().split())
    assert f"(106 of 120, spread over seeds 0.09; 95 % interval {interval_text(at_speed(cells, 10.0))})" in page
    diff = [wins(cells, 10.0)[k] - wins(wide, 10.0)[k] for k in {(c.case, c.seed) for c in wide}]
    assert (sum(d > 0 for d in diff), sum(d < 0 for d in diff), sum(d == 0 for d in diff)) == (9, 2, 4)
    assert sum(v == 8 for v in wins(cells, 10.0).values()) == 8 and wins(cells, 10.0)[(2, 0)] == 3
    lost = [c.final_position_error for c in at_speed(cells, 10.0) if (c.case, c.seed) == (2, 0) and not c.success]
    assert round(min(lost), 1) == 2.4 and round(max(lost), 1) == 3.3
    by_direction = Counter(c.direction_deg for c in at_speed(cells, 10.0) if c.success)
    assert [by_direction[45.0 * k] for k in range(8)] == [15, 14, 13, 13, 12, 14, 13, 12]
    assert sum(c.success for c in at_speed(cells, 0.0)) == 120 and sum(c.success for c in at_speed(cells, 5.0)) == 118
    fast = [c for c in at_speed(cells, 20.0) if c.max_yaw_rate > 5.0]
    assert len(fast) == 11 and round(max(c.max_yaw_rate for c in fast), 1) == 6.8
    assert round(max(c.max_yaw_rate for p in (0.0, 5.0, 10.0) for c in at_speed(cells, p)), 1) == 4.8
    windy = read_cells(ROOT / ROBUSTNESS_CELLS[6])
    assert all(c.wind_speed == 1.0 for c in windy) and sum(c.success for c in at_speed(windy, 10.0)) == 105
    assert round(max(c.max_yaw_rate for c in at_speed(windy, 10.0)), 4) == 5.0008
    assert "Run by run 9 of the 15 do better than the same case and seed trained under the wider range, 2 worse, 4 the same; 8 of the 15 succeed in all 8 directions" in page
    assert "case 2 seed 0 succeeds in 3 of 8 and ends 2.4-3.3 m from the berth" in page
    assert "15, 14, 13, 13, 12, 14, 13, 12 towards 0, 45, ..., 315 deg" in page
    assert "11 cells pass 5 deg/s (at most 6.8 deg/s). Up to 10 % no cell passes the yaw-rate limit (at most 4.8 deg/s)" in page
    assert "0.88 at 10 % (105 of 120; one cell reaches 5.0008 deg/s)" in page


def test_the_known_model_findings_are_the_shipped_cells() -> None:
    """docs/robustness.md, "MPBE with the vessel's own model": against the learned model's runs of the goal's
    range, the limit failures, still water, the wind, and the exploratory test with the governor's estimate."""
    from collections import Counter

    from rlfd.evaluation.robustness import read_cells

    cells, learned = read_cells(ROOT / ROBUSTNESS_CELLS[7]), read_cells(ROOT / ROBUSTNESS_CELLS[5])
    wins = lambda group, p: Counter((c.case, c.seed) for c in at_speed(group, p) if c.success)  # noqa: E731
    assert all(c.expert_model == "known" and c.observes_drift for c in cells)
    ten = at_speed(cells, 10.0)
    assert (sum(c.success for c in ten), sum(c.berthed for c in ten)) == (105, 108)
    diff = [wins(cells, 10.0)[k] - wins(learned, 10.0)[k] for k in {(c.case, c.seed) for c in learned}]
    assert (sum(d > 0 for d in diff), sum(d < 0 for d in diff), sum(d == 0 for d in diff)) == (4, 6, 5)
    by_direction = Counter(c.direction_deg for c in ten if c.success)
    assert [by_direction[45.0 * k] for k in range(8)] == [15, 14, 10, 9, 13, 14, 15, 15]
    broke = sorted(round(c.max_yaw_rate, 2) for c in ten if c.berthed and not c.success)
    assert broke == [5.02, 5.29, 5.33]
    assert sorted(wins(cells, 0.0)) == sorted(k for k in {(c.case, c.seed) for c in cells} if k != (1, 2))
    windy = read_cells(ROOT / ROBUSTNESS_CELLS[8])
    assert sum(c.success for c in at_speed(windy, 10.0)) == 104
    estimate = at_speed(read_cells(ROOT / "docs/results/robustness-drift-known/governor-estimate/cells.csv"), 10.0)
    assert len(estimate) == 120 and sum(c.success for c in estimate) == 108
    assert round(max(c.max_yaw_rate for c in estimate), 2) == 4.65
    page = " ".join(robustness_text().split())
    assert f"At 10 % current **0.88** again (105 of 120, spread over seeds 0.07; 95 % interval {interval_text(ten)})" in page
    assert "4 better, 6 worse, 5 the same" in page and "15, 14, 10, 9, 13, 14, 15, 15" in page
    assert "108 of the 120 cells berth, but 3 of them pass the yaw-rate limit on the way (5.02-5.33 deg/s)" in page
    assert "In still water 14 of the 15 runs berth (case 1 seed 2 does not). With a 1 m/s wind: 0.94 and 0.87 (104 of 120)" in page
    assert f"succeed in **108 of 120 (0.90; 95 % interval {interval_text(estimate)})** at 10 %, no cell above 4.65 deg/s, and 0.93 in still water" in page


def test_the_drift_runs_exported_fmus_fly_their_robustness_cells() -> None:
    """docs/robustness.md, "The exported FMUs in closed loop": the eval rows of
    experiments/controller_variants_under_current.py are the shipped robustness cells at 10 %, the feedthrough
    FMU's rows equal them, and the predictive FMU's counts are the page's."""
    import csv
    import math

    from rlfd.evaluation.robustness import read_cells

    page = " ".join(robustness_text().split())
    expected = {"docs/results/robustness-drift-current10": (ROBUSTNESS_CELLS[5], 104, 1, 5.10),
                "docs/results/robustness-drift-known/governor-estimate": (
                    "docs/results/robustness-drift-known/governor-estimate/cells.csv", 108, 0, 4.86),
                "docs/results/robustness-drift-known-confirm": (ROBUSTNESS_CELLS[9], 114, 0, 4.86)}
    for folder, (cells_file, predictive_successes, predictive_broken, predictive_peak) in expected.items():
        with (ROOT / folder / "controller_variants.csv").open(newline="") as handle:
            rows = list(csv.DictReader(handle))
        way = {w: {(r["run"], float(r["direction_deg"])): r for r in rows if r["way"] == w}
               for w in ("eval", "feedthrough", "predictive")}
        cells = {(c.run, c.direction_deg): c for c in read_cells(ROOT / cells_file) if c.speed_percent == 10.0}
        assert len(way["eval"]) == len(cells) == 120
        for key, cell in cells.items():
            ev, ft = way["eval"][key], way["feedthrough"][key]
            assert (ev["success"] == "True") == cell.success
            assert math.isclose(float(ev["final_position_error"]), cell.final_position_error, abs_tol=1e-9)
            assert (ft["success"], ft["limit_violations"]) == (ev["success"], ev["limit_violations"])
            assert math.isclose(float(ft["final_position_error"]), float(ev["final_position_error"]), abs_tol=1e-3)
        predictive = list(way["predictive"].values())
        assert sum(r["success"] == "True" for r in predictive) == predictive_successes
        assert sum(int(r["limit_violations"]) > 0 for r in predictive) == predictive_broken
        assert round(max(float(r["max_yaw_rate"]) for r in predictive), 2) == predictive_peak
    assert "in all 240 cells, so it succeeds where the robustness cells do (106 and 108 of 120)" in page
    assert "succeeds in 104 of 120 (the learned-model runs; one cell at 5.10 deg/s) and 108 of 120" in page
    assert "at most 4.86 deg/s" in page


def test_the_goal_is_met_on_the_unseen_seeds_and_over_ten() -> None:
    """docs/robustness.md, "Confirmed on the unseen seeds 5-9": the pre-registered test's cells, the 10-seed
    cells (the same test on seeds 0-4 gives the exploratory cells again), the plain test of seeds 5-9, the
    still-water controllers beside them, and one shipped actor flying its cells again."""
    from collections import Counter

    from rlfd.evaluation.robustness import evaluate_cells, read_cells

    confirm, ten, windy, still = (read_cells(ROOT / ROBUSTNESS_CELLS[k]) for k in (9, 10, 11, 12))
    assert {c.seed for c in confirm} == set(range(5, 10)) and {c.seed for c in ten} == set(range(10))
    assert all(c.governor_estimate and c.expert_model == "known" and c.observes_drift and c.feasible for c in ten)
    explored = {(c.run, c.speed_percent, c.direction_deg): c.success for c in
                read_cells(ROOT / "docs/results/robustness-drift-known/governor-estimate/cells.csv")}
    assert explored == {(c.run, c.speed_percent, c.direction_deg): c.success for c in ten if c.seed < 5 and c.speed_percent in (0, 10)}
    assert [(sum(c.success for c in at_speed(g, 10.0)), len(at_speed(g, 10.0))) for g in (confirm, ten, windy, still)] == [
        (114, 120), (222, 240), (219, 240), (64, 240)]
    assert not any(c.berthed and not c.success for c in at_speed(ten, 10.0)) and round(max(c.max_yaw_rate for c in at_speed(ten, 10.0)), 2) == 4.65
    runs = Counter((c.case, c.seed) for c in at_speed(ten, 10.0) if c.success)
    assert sum(runs[k] == 8 for k in {(c.case, c.seed) for c in ten}) == 23
    assert {k for k in {(c.case, c.seed) for c in ten} if runs[k] < 8} <= {(1, s) for s in range(10)} | {(2, s) for s in range(10)}
    by_direction = Counter(c.direction_deg for c in at_speed(ten, 10.0) if c.success)
    assert [by_direction[45.0 * k] for k in range(8)] == [29, 28, 24, 24, 28, 29, 30, 30]
    assert sorted(k for k in {(c.case, c.seed) for c in ten} if not any(c.success for c in at_speed(ten, 0.0) if (c.case, c.seed) == k)) == [(1, 2), (1, 8)]
    plain = at_speed(read_cells(ROOT / "docs/results/robustness-drift-known-confirm/plain-governor/cells.csv"), 10.0)
    assert [(c.run, c.direction_deg) for c in plain if c.success] == [(c.run, c.direction_deg) for c in at_speed(confirm, 10.0) if c.success]
    assert [round(c.max_yaw_rate, 2) for c in plain if c.max_yaw_rate > 5] == [5.09]
    run = next(c.run for c in confirm if (c.case, c.seed) == (1, 8))
    again = evaluate_cells([ROOT / run], speeds_percent=(10.0,), progress=False, own_case=True, moor=True, governor_estimate=True)
    assert [(c.direction_deg, c.success, c.berthed) for c in again] == [(c.direction_deg, c.success, c.berthed) for c in at_speed(confirm, 10.0) if c.run == run]
    assert [c.final_position_error for c in again] == pytest.approx([c.final_position_error for c in at_speed(confirm, 10.0) if c.run == run], abs=1e-9)
    page = " ".join(robustness_text().split())
    assert f"**114 of 120 cells at 10 % current (0.95; 95 % interval {interval_text(at_speed(confirm, 10.0))})**" in page
    assert f"in **222 of 240 (0.93; 95 % interval {interval_text(at_speed(ten, 10.0))})**" in page
    assert f"(95 % interval {interval_text(at_speed(still, 10.0))})" in page and sum(not c.success for c in at_speed(ten, 0.0)) == 16
    assert "on the mooring test (its governor without the estimate): 64 of 240 (0.27)" in page and "219 of 240 at 10 % (0.91)" in page
    assert "29, 28, 24, 24, 28, 29, 30, 30" in page and "(23 succeed in all 8)" in page
    assert "in all 120 cells of seeds 5-9 and succeeds in the same 114" in page
    assert "the predictive FMU also succeeds in 114, at most 4.86 deg/s" in page
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert f"(222 of 240: 3 cases x 8 directions; 95 % interval {interval_text(at_speed(ten, 10.0))})" in readme


# ---- docs/results.md: the NMPC rows from their shipped cells -----------------------------------------

def test_the_nmpc_table_and_its_sentences_are_the_shipped_cells(tmp_path: Path) -> None:
    import json

    notes = (ROOT / "docs" / "results" / "notes.md").read_text()
    copy = tmp_path / "notes.md"
    copy.write_text(notes.split("<!-- nmpc-table -->")[0] + "<!-- nmpc-table -->\n<!-- /nmpc-table -->\n")
    subprocess.run([sys.executable, "scripts/nmpc_results.py", "--out", "docs/results/nmpc", "--notes", str(copy),
                    "--table-only"], cwd=ROOT, check=True, capture_output=True)
    assert table_rows(copy.read_text()) == table_rows(notes.split("<!-- /nmpc-table -->")[0])
    cells = json.loads((ROOT / "docs" / "results" / "nmpc" / "cells.json").read_text())["cells"]

    def count(controller: str, condition: str, key: str = "success") -> str:
        label = {"NMPC": "NMPC (CasADi/IPOPT, known model)",
                 "NMPC-drift": "NMPC with a drift estimate (CasADi/IPOPT, known model)"}.get(controller)
        group = [c for c in cells if (c["controller"] == label if label else c["controller"].startswith(controller))
                 and condition in c["condition"]]
        return f"{sum(c[key] for c in group)} of {len(group)}"

    text = " ".join(notes.split())
    assert f"succeeds in {count('NMPC', 'hull')}" in text.replace("so it succeeds in", "succeeds in")
    assert f"berths in {count('NMPC', 'hull', 'berthed')} runs" in text
    assert f"SGAC succeeds in {count('SGAC', 'hull')} runs" in text
    assert f"NMPC succeeds in {count('NMPC', 'current')}" in text and f"SGAC in {count('SGAC', 'current')}" in text
    assert f"({count('TD3', 'still')}, {count('TD3', 'hull')}, {count('TD3', 'current')})" in text
    assert f"NMPC succeeds under the current in {count('NMPC-drift', 'current')}" in text  # the drift estimate's row
    assert f"NMPC then berths in {count('NMPC-drift', 'hull', 'berthed')}" in text
    assert f"{count('NMPC-drift', 'hull').split(' of ')[0]} of 6 succeed" in text


@pytest.mark.parametrize("page", sorted(p for p in PAGES if rebuild_command(ROOT / PAGES[p])[:3] == ["-m", "rlfd.cli", "sweep"]))
def test_the_sweep_files_still_describe_their_shipped_runs(page: str) -> None:
    """Every shipped run of a page's sweep has the settings its sweep file gives it now: a changed default
    that a sweep file leaves to the defaults would make the file name another run (and a resume refuse)."""
    from rlfd.sweep.sweep import load_sweep
    from rlfd.sweep.sweep_state import config_conflict

    cmd = rebuild_command(ROOT / PAGES[page])
    sweep_file, runs = cmd[cmd.index("sweep") + 1], ROOT / cmd[cmd.index("--report") + 1]
    conflicts = [c for run in load_sweep(ROOT / sweep_file).runs
                 if (c := config_conflict(runs / run.run_dir, run)) is not None]
    assert not conflicts, conflicts[:3]


# ---- docs/results/notes.md: the report of the defaults chosen on the tuning seeds (variant faster) ----------

def faster_counts(case: int, row: str = "faster") -> tuple[int, int, int, int]:
    """The shipped SGAC runs of ``case`` in the grid's ``row`` (faster: CEM; paper: the paper's random shooting):
    (runs, final tests that succeed, tests of episode 300 that do, of 150)."""
    import csv
    import json

    runs = sorted((ROOT / "docs" / "results" / "grid" / row).glob(f"sgac_case{case}_seed*_ep700"))
    final = at_300 = at_150 = 0
    for run in runs:
        final += json.loads((run / "final_test.json").read_text())["actor"]["success_rate"] >= 0.5
        with (run / "evaluations.csv").open(newline="") as handle:
            tests = {int(r["episode"]): float(r["success"]) >= 0.5 for r in csv.DictReader(handle)}
        at_300 += tests[300]
        at_150 += tests[150]
    return len(runs), final, at_300, at_150


@pytest.mark.parametrize("case", [1, 2, 3])
def test_the_faster_report_sentences_are_the_shipped_runs(case: int) -> None:
    runs, final, at_300, at_150 = faster_counts(case)
    text = " ".join((ROOT / "docs" / "results" / "notes.md").read_text().split())
    assert (f"Case {case}: the final test at episode 700 succeeds in {final}/{runs}, the test of episode 300 in "
            f"{at_300}/{runs} and that of episode 150 in {at_150}/{runs}") in text


def test_the_readme_gives_the_faster_report_as_shipped() -> None:
    counts = [faster_counts(case) for case in (1, 2, 3)]
    readme = " ".join((ROOT / "README.md").read_text().split())
    finals, at_300 = (", ".join(f"{c[i]}/{c[0]}" for c in counts[:2]) + f" and {counts[2][i]}/{counts[2][0]}" for i in (1, 2))
    assert f"succeeds in its final test in {finals} seeds, and at the test of episode 300 in {at_300}" in readme


def test_the_idle_time_to_a_controller_sentences_are_the_shipped_timings() -> None:
    """docs/results/notes.md, "Time to a controller, alone": the medians (the mean of each case's two middle runs)
    and the step rates are those of docs/results/timing/'s JSONs over the shipped runs' metrics.csv."""
    import csv
    import json
    import statistics

    def timings(row: str, case: int) -> list[dict]:
        return [json.loads(f.read_text())["results"][0] for f in sorted((ROOT / "docs/results/timing").glob(f"{row}-sgac_case{case}_*.json"))]

    medians, rates = {}, {}
    for row in ("faster", "paper"):
        for case in (1, 2, 3):
            runs = timings(row, case)
            assert len(runs) == 2 and all(r["same_metrics"] for r in runs)
            medians[row, case] = f"{statistics.mean(r['alone_s'] for r in runs):.0f} s"
            for r in runs:
                with (ROOT / r["run"] / "metrics.csv").open(newline="") as handle:
                    steps = int(list(csv.DictReader(handle))[r["holds_from_episode"] - 1]["steps"])
                rates.setdefault(row, []).append(steps / r["alone_s"])
    text = " ".join((ROOT / "docs" / "results" / "notes.md").read_text().split())
    for case in (1, 2, 3):
        assert f"case {case} {medians['faster', case]} with CEM against {medians['paper', case]}" in text or \
            f"case {case} {medians['faster', case]} against {medians['paper', case]}" in text
    low, high = (f"{min(rates[r]):.0f}-{max(rates[r]):.0f}" for r in ("faster", "paper"))
    assert f"it ran {low} environment steps a second, random shooting {high}" in text


def test_the_hyperparameter_page_gives_the_faster_report_as_shipped() -> None:
    counts = [faster_counts(case) for case in (1, 2, 3)]
    text = " ".join((ROOT / "docs" / "hyperparameters.md").read_text().split())
    paper = sum(faster_counts(case, "paper")[2] for case in (1, 2, 3))
    assert (f"final tests {sum(c[1] for c in counts)} of 30, tests of episode 300 {sum(c[2] for c in counts)} of 30 "
            f"against {paper} for the paper's random shooting") in text
