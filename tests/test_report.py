"""The results page's arithmetic (rlfd.sweep.sweep_report): Wilson intervals, the claims' rules, and the
full table of runs with a final test (success with the limits, berthed, MPBE alone)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rlfd.sweep.sweep_report import RunSummary, claims, limits_table, summarise
from rlfd.evaluation.stats import convergence_episode, flips_after, wilson, worst_drawdown

ROOT = Path(__file__).resolve().parent.parent


def test_wilson_interval_matches_the_formula_and_its_edges() -> None:
    low, high = wilson(9, 10)
    assert (round(low, 3), round(high, 3)) == (0.596, 0.982)  # the textbook values for 9/10
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == 1.0
    assert wilson(5, 10)[0] == pytest.approx(1 - wilson(5, 10)[1])
    assert all(math.isnan(x) for x in wilson(0, 0))


def test_convergence_is_the_first_episode_after_which_the_moving_mean_stays_near_its_end() -> None:
    rising = list(np.minimum(np.arange(700) / 3.0, 100.0))  # a ramp that levels at episode 300
    episode = convergence_episode(rising)
    # the 50-episode mean over episodes e-49..e is (e - 25.5) / 3: within 10 (of ~100) of the end from e ~ 295
    assert 290 <= episode <= 300
    flat = [5.0] * 700
    assert convergence_episode(flat) == 50  # at once: the first full window
    assert convergence_episode([1.0] * 10) is None


def test_drawdown_is_the_worst_fall_below_the_running_maximum() -> None:
    assert worst_drawdown(list(np.arange(700.0))) == 0.0
    curve = [0.0] * 100 + [100.0] * 200 + [50.0] * 200 + [100.0] * 200  # a plateau, a fall by half its range, back
    assert worst_drawdown(curve) == pytest.approx(0.5)


def test_flips_count_changes_of_the_test_success_after_an_episode() -> None:
    tests = [(e, s) for e, s in zip(range(1450, 2050, 50), [1, 0, 0, 1, 1, 1, 0, 1, 1, 1, 1, 1])]
    assert flips_after(tests, 1500) == 3 and flips_after(tests, 1900) == 0


def summary(success: float, berthed: float, ret: float = -100.0, curve: list[float] | None = None,
            expert: dict | None = None, tests: list | None = None, late_train_success: float = 1.0) -> RunSummary:
    final = {"success_rate": success, "berthed_rate": berthed, "final_position_error": 0.1,
             "final_heading_error": 0.05, "max_yaw_rate": 4.5, "mean_return": ret}
    curve = curve if curve is not None else [ret] * 700
    return RunSummary(train_max=max(curve), test_return=ret, success=success, final_error=0.1, late_success=success,
                      late_error=0.1, lam=3.0, steps_per_s=400.0, curve=list(enumerate(curve, 1)),
                      tests=tests or [(700, success)], late_train_success=late_train_success, final=final, expert=expert)


def test_the_full_table_counts_success_and_berthed_with_intervals_and_mpbe_alone() -> None:
    expert = {"success_rate": 1.0, "berthed_rate": 1.0, "final_position_error": 0.05, "final_heading_error": 0.01,
              "max_yaw_rate": 4.5, "mean_return": -50.0}
    runs = [summary(1.0, 1.0, expert=expert)] * 9 + [summary(0.0, 1.0, expert=expert)]
    lines = limits_table({"SGAC": runs}, "case 1")
    row = next(line for line in lines if line.startswith("| SGAC |"))
    assert "| 9/10 [0.60, 0.98] | 10/10 [0.72, 1.00] |" in row
    mpbe = next(line for line in lines if line.startswith("| MPBE alone, end of SGAC |"))
    assert "| 10/10 [0.72, 1.00] |" in mpbe and "-50.0" in mpbe


def test_claims_are_judged_by_their_rules() -> None:
    by = {("sgac", c, 700): [summary(1.0, 1.0, ret=-50.0)] * 10 for c in (1, 2, 3)}
    by[("td3", 1, 700)] = [summary(0.0, 0.0, ret=-120.0)] * 10
    by[("mpddpg-smbc", 1, 700)] = [summary(0.0, 0.0, ret=-100.0)] * 5  # above TD3: the paper has it below
    plain_curve = list(np.minimum(np.arange(700) / 1.5, 100.0))  # levels at episode 150
    by[("mpddpg", 1, 700)] = [summary(0.0, 0.0, ret=-200.0, curve=plain_curve,
                                      expert={"success_rate": 1.0, "berthed_rate": 1.0, "final_position_error": 0.0,
                                              "final_heading_error": 0.0, "max_yaw_rate": 1.0, "mean_return": 0.0})] * 5
    by[("td3", 1, 2000)] = [summary(1.0, 1.0, tests=[(1550, 1), (1600, 0), (1650, 1)])] * 3 + [summary(1.0, 1.0)] * 2
    text = "\n".join(claims(by))
    verdicts = {line.split(" | ")[0].lstrip("| "): line.rsplit(" | ", 1)[1].rstrip(" |") for line in text.splitlines()
                if line.startswith("| ") and "verdict" not in line}
    assert verdicts["Table 1: at test SGAC > TD3 > MP-DDPG SM & BC > MP-DDPG plain (case 1)"] == "partly"
    assert verdicts["Fig. 12: SGAC's learning improves almost monotonically"] == "reproduced"
    assert verdicts["Fig. 13: plain MP-DDPG's expert converges after about 150 episodes (case 1)"] == "reproduced"
    assert verdicts["MP-DDPG plain: the agent tests at less than half its expert (case 1)"] == "reproduced"
    assert verdicts["Fig. 15: TD3's learning oscillates even after 1500 of 2000 episodes"] == "reproduced"
    assert verdicts["Fig. 5: SGAC berths from all three cases (within the operating limits)"] == "reproduced"
    by[("sgac", 2, 700)] = [summary(0.0, 1.0)] * 10
    text = "\n".join(claims(by))
    assert "| case 1: 10/10, case 2: 0/10, case 3: 10/10 | not |" in text
    # a plain MP-DDPG whose expert levels off early at a failure has not converged in the paper's sense
    by[("mpddpg", 1, 700)] = [summary(0.0, 0.0, ret=-200.0, curve=plain_curve, late_train_success=0.2)] * 5
    line = next(x for x in claims(by) if x.startswith("| Fig. 13"))
    assert line.endswith("| not |") and "episode 166" in line and "the expert berths in 20% of its last 50" in line


def test_a_run_with_a_final_test_is_summarised_from_it(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    header = "episode,steps,return,success,final_distance,lambda,wall_time\n"
    (run / "metrics.csv").write_text(header + "".join(f"{e},{e * 150},-{500 - e},0,1.0,1.0,{e}\n" for e in range(1, 101)))
    (run / "evaluations.csv").write_text(header + "50,7500,-300,0,0.5,1.0,50\n100,15000,-200,1,0.1,1.0,100\n")
    final = {"success_rate": 1.0, "berthed_rate": 1.0, "final_position_error": 0.1, "final_heading_error": 0.0,
             "max_yaw_rate": 4.5, "mean_return": -200.0}
    (run / "final_test.json").write_text(json.dumps({"episode": 100, "seeds": [1000], "actor": final}))
    got = summarise(run)
    assert got.final == final and got.expert is None and got.tests == [(50.0, 0.0), (100.0, 1.0)]


def test_a_partly_finished_grid_says_how_far_it_is_and_lists_learners_without_runs(tmp_path: Path) -> None:
    """The 10-seed grid's page while it trains: the shipped runs only, no empty rows."""
    import subprocess
    import sys

    from rlfd.sweep.sweep import load_sweep

    grid = ROOT / "docs" / "results" / "grid"
    out = tmp_path / "results.md"
    subprocess.run([sys.executable, "-m", "rlfd.cli", "sweep", "examples/sweeps/results.toml", "--report", str(grid),
                    "--out", str(out)], cwd=ROOT, check=True, capture_output=True, text=True)
    text = out.read_text()
    shipped = sum(1 for p in grid.glob("*/*/final_test.json"))
    sweep = load_sweep(ROOT / "examples" / "sweeps" / "results.toml")
    total = len(sweep.runs)  # 95, the 25 H = 3 comparison runs and the 30 of the defaults chosen on 2026-12-25
    assert shipped > 0 and not any(" | 0 | " in line for line in text.splitlines() if line.startswith("|"))
    groups = {(r.case, r.label) for r in sweep.runs}  # a row of a case's table, or its 'no finished run' line
    empty = groups - {(r.case, r.label) for r in sweep.runs if (grid / r.run_dir / "final_test.json").is_file()}
    assert ("*No finished run yet: " in text) == bool(empty)
    if shipped < total:
        assert f"**{shipped} of {total} runs of the sweep are finished.**" in text
    else:
        assert "runs of the sweep are finished" not in text and "No finished run yet" not in text


def test_a_case_without_a_finished_run_links_no_figure(tmp_path: Path) -> None:
    """Every figure a page links exists: a case whose runs are all unfinished gets its 'no finished run'
    line and no learning-curve link (the page of a sweep in progress)."""
    import re
    import shutil
    import subprocess
    import sys

    run = "greybox-m10/sgac-case1-seed10"
    shutil.copytree(ROOT / "docs" / "results" / "faster-experts" / "runs" / run, tmp_path / "runs" / run)
    out = tmp_path / "page.md"
    subprocess.run([sys.executable, "-m", "rlfd.cli", "sweep", "examples/sweeps/faster-experts.toml", "--report",
                    str(tmp_path / "runs"), "--out", str(out)], cwd=ROOT, check=True, capture_output=True, text=True)
    links = re.findall(r"\]\((figures/[^)]+)\)", out.read_text())
    assert links == ["figures/page_case1.png"] and (tmp_path / links[0]).is_file()
