"""scripts/choice_rules.py: the pre-registered choice rules, on made-up tallies and on the shipped runs."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("choice_rules", ROOT / "scripts" / "choice_rules.py")
rules = importlib.util.module_from_spec(_spec)
sys.modules["choice_rules"] = rules  # dataclasses look their module up
_spec.loader.exec_module(rules)


def pose_test(failed: int, poses: int = 200) -> dict:
    """A held-out pose test's figures (as berth eval --starts writes them) with ``failed`` of ``poses`` failing."""
    return {"starts": f"{poses} held-out poses of paper's approach region", "poses": poses,
            "success_rate": (poses - failed) / poses, "success_interval_95": [0.0, 1.0], "median_final_position_error": 0.03}


def _t(variant: str, successes: int, holds: float) -> "rules.Tally":
    return rules.Tally(variant, 30, successes, holds)


def test_tally_counts_never_as_later_than_any():
    runs = [rules.RunResult(True, 100), rules.RunResult(False, None), rules.RunResult(True, None)]
    t = rules.tally("x", runs)
    assert (t.runs, t.successes, t.median_holds) == (3, 2, math.inf)
    assert rules.tally("x", runs[:2] + [rules.RunResult(True, 200)]).median_holds == 200


def test_most_successes_wins_when_nothing_is_within_two():
    c = rules.choose_default({"shooting-m10": _t("shooting-m10", 13, 260), "cem-3x10": _t("cem-3x10", 25, 300),
                              "mppi-3x10": _t("mppi-3x10", 22, 100)})
    assert c.default == "cem-3x10" and c.nmpc_row is None


def test_within_two_the_earliest_to_hold_decides():
    c = rules.choose_default({"cem-3x10": _t("cem-3x10", 25, 300), "mppi-3x10": _t("mppi-3x10", 23, 200),
                              "shooting-m30": _t("shooting-m30", 22, 100)})
    assert c.default == "mppi-3x10"  # shooting-m30 is 3 runs behind: out of the tie


def test_the_papers_setting_stays_when_tied_and_not_later():
    tied = {"shooting-m10": _t("shooting-m10", 24, 200), "cem-3x10": _t("cem-3x10", 25, 200)}
    assert rules.choose_default(tied).default == "shooting-m10"
    later = {"shooting-m10": _t("shooting-m10", 24, 210), "cem-3x10": _t("cem-3x10", 25, 200)}
    assert rules.choose_default(later).default == "cem-3x10"


def test_the_nmpc_row_needs_five_more_successes():
    cands = {"cem-3x10": _t("cem-3x10", 22, 200)}
    assert rules.choose_default(cands, _t("nmpc-cap10", 27, 50)).nmpc_row is True
    assert rules.choose_default(cands, _t("nmpc-cap10", 26, 50)).nmpc_row is False


def test_width_rule():
    base = {10: 14, 11: 9, 12: 23, 13: 6}  # 52 pooled
    assert rules.width_taken({10: 9, 11: 5, 12: 10, 13: 2}, base)[0]  # 26 pooled, better on all
    assert not rules.width_taken({10: 9, 11: 5, 12: 10, 13: 3}, base)[0]  # 27 pooled: more than half
    assert not rules.width_taken({10: 15, 11: 10, 12: 0, 13: 1}, base)[0]  # 26 pooled, worse on 2 seeds


def test_width_cli_decides_only_on_all_four_seeds(tmp_path, capsys):
    def write(name: str, seed: int, failed: int) -> None:
        (tmp_path / f"{name}-seed{seed}.json").write_text(json.dumps(pose_test(failed)))

    for seed, failed in {10: 14, 11: 9, 12: 23, 13: 6}.items():
        write(rules.BASE, seed, failed)
    for seed, failed in {10: 9, 11: 5, 12: 10}.items():
        write(rules.WIDE, seed, failed)
    assert rules.main(["width", "--tests", str(tmp_path)]) == 1
    assert "nothing decided" in capsys.readouterr().out
    write(rules.WIDE, 13, 2)
    assert rules.main(["width", "--tests", str(tmp_path)]) == 0
    assert "is taken: pooled failures 26 against 52" in capsys.readouterr().out


def test_dagger_cli_reads_the_protocols_final_tests_against_the_shipped_ones(tmp_path, capsys):
    """The DAgger rule: the probe's JSONs (their "final" held-out test) against the runs' own shipped tests
    (the nmpc-cap10 seeds 10-13 failed from 14, 9, 23 and 6 of 200 poses); a JSON without "final" is one line."""
    shipped = ROOT / "docs" / "results" / "harbour" / "tests"
    assert {s: rules.failures(shipped / f"nmpc-cap10-seed{s}.json") for s in rules.WIDTH_SEEDS} == {10: 14, 11: 9, 12: 23, 13: 6}

    def write(seed: int, failed: int | None) -> None:
        final = {} if failed is None else {"final": pose_test(failed)}
        (tmp_path / f"nmpc-cap10-seed{seed}.json").write_text(json.dumps({"tests": [], **final}))

    for seed, failed in {10: 2, 11: 3, 12: 12}.items():
        write(seed, failed)
    assert rules.main(["dagger", "--dagger", str(tmp_path)]) == 1
    assert "nothing decided: 3 of 4" in capsys.readouterr().out
    write(13, 9)  # 26 pooled, but worse than 6 on seed 13: still better on 3 of 4
    assert rules.main(["dagger", "--dagger", str(tmp_path)]) == 0
    assert "the DAgger phase is taken: pooled failures 26 against 52" in capsys.readouterr().out
    write(13, 10)  # 27 pooled: more than half
    assert rules.main(["dagger", "--dagger", str(tmp_path)]) == 0
    assert "is not taken" in capsys.readouterr().out
    write(13, None)
    assert rules.main(["dagger", "--dagger", str(tmp_path)]) == 2
    assert "no held-out test after the last iteration" in capsys.readouterr().err


def test_faster_reads_the_shipped_runs_final_tests():
    """The tally of the shipped faster-tuning runs is a count of their final_test.json files."""
    runs = ROOT / "docs" / "results" / "faster" / "runs"
    found, planned = rules.read_runs(ROOT / "examples" / "sweeps" / "faster-tuning.toml", runs)
    for variant, results in found.items():
        finals = [json.loads(p.read_text())["actor"]["success_rate"] for p in (runs / variant).glob("*/final_test.json")]
        assert len(results) == len(finals) > 0
        assert sum(r.success for r in results) == sum(f >= 0.5 for f in finals)
    assert planned == {v: 30 for v in ("shooting-m10", "shooting-m30", "cem-3x10", "mppi-3x10", "known-m10")}


@pytest.mark.parametrize("args", [["faster", "--tuning", "nowhere", "--experts", "nowhere"]])
def test_faster_with_no_runs_decides_nothing(args, capsys):
    assert rules.main(args) == 1
    assert "nothing decided" in capsys.readouterr().out


def test_width_dagger_cli_takes_it_on_seeds_11_to_13_then_asks_the_width_rule(tmp_path, capsys):
    def write(name: str, seed: int, failed: int) -> None:
        (tmp_path / f"{name}-seed{seed}.json").write_text(json.dumps(pose_test(failed)))

    for seed, failed in {10: 14, 11: 9, 12: 23, 13: 6}.items():
        write(rules.BASE, seed, failed)
    for seed, failed in {11: 8, 12: 10, 13: 4}.items():  # 22 on seeds 11-13
        write(rules.WIDE, seed, failed)
    for seed, failed in {11: 2, 12: 3}.items():
        write(rules.WIDE_DAGGER, seed, failed)
    assert rules.main(["width-dagger", "--tests", str(tmp_path)]) == 1
    assert "nothing decided: 2 of 3" in capsys.readouterr().out
    write(rules.WIDE_DAGGER, 13, 6)  # 11 pooled: half of 22, worse on seed 13 only
    assert rules.main(["width-dagger", "--tests", str(tmp_path)]) == 1  # the width rule lacks seed 10
    out = capsys.readouterr().out
    assert "is taken: pooled failures 11 against 22" in out and "waits for the width rule" in out
    write(rules.WIDE, 10, 9)  # the width rule: 31 against 52, more than half: the 1 x 30 actor stays
    assert rules.main(["width-dagger", "--tests", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "keeps the 1 x 30 actor" in out and "pooled failures 11 against 38" in out and "the later stages train it" in out
    write(rules.WIDE_DAGGER, 13, 7)  # 12 pooled: more than half of 22
    assert rules.main(["width-dagger", "--tests", str(tmp_path)]) == 0
    assert "not taken" in capsys.readouterr().out



@pytest.mark.parametrize("wide, dagger, chosen", [
    ({10: 9, 11: 5, 12: 10, 13: 2}, {11: 5, 12: 10, 13: 2}, rules.WIDE),  # width taken, DAgger no better
    ({10: 9, 11: 5, 12: 10, 13: 2}, {11: 2, 12: 5, 13: 1}, rules.WIDE_DAGGER),  # both taken
    ({10: 9, 11: 8, 12: 10, 13: 4}, {11: 2, 12: 3, 13: 6}, rules.WIDE_DAGGER),  # 1 x 30 kept; DAgger passes it too
    ({10: 9, 11: 8, 12: 10, 13: 4}, {11: 4, 12: 5, 13: 7}, rules.BASE),  # 1 x 30 kept; DAgger not taken (16 > 22 / 2)
    ({10: 9, 11: 20, 12: 10, 13: 20}, {11: 10, 12: 0, 13: 8}, rules.BASE),  # DAgger taken, worse than 1 x 30 on 2 seeds
    ({10: 9, 11: 8, 12: 10, 13: 4}, {11: 8, 12: 10, 13: 4}, rules.BASE),  # neither
])
def test_the_report_trains_the_variant_both_rules_name(tmp_path, capsys, wide, dagger, chosen):
    def write(name: str, seed: int, failed: int) -> None:
        (tmp_path / f"{name}-seed{seed}.json").write_text(json.dumps(pose_test(failed)))

    for seed, failed in {10: 14, 11: 9, 12: 23, 13: 6}.items():
        write(rules.BASE, seed, failed)
    for seed, failed in wide.items():
        write(rules.WIDE, seed, failed)
    for seed, failed in list(dagger.items())[:2]:
        write(rules.WIDE_DAGGER, seed, failed)
    assert rules.still_water_choice(tmp_path) is None
    assert rules.main(["report", "--tests", str(tmp_path)]) == 1
    assert "the report waits" in capsys.readouterr().out
    write(rules.WIDE_DAGGER, 13, dagger[13])
    assert rules.still_water_choice(tmp_path) == chosen
    assert rules.main(["report", "--tests", str(tmp_path)]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"variant: report-{chosen}"


def test_each_report_variant_has_its_tuning_runs_settings():
    from rlfd.sweep.sweep import load_sweep

    report = {r.variant: r for r in load_sweep(ROOT / "examples/sweeps/harbour-report.toml").runs}
    for name, sweep in ((rules.BASE, "harbour-nmpc-cap"), (rules.WIDE, "harbour-width"),
                        (rules.WIDE_DAGGER, "harbour-width-dagger")):
        tuned = next(r for r in load_sweep(ROOT / f"examples/sweeps/{sweep}.toml").runs if r.variant == name)
        run = report[rules.REPORT_PREFIX + name]
        assert (run.settings, run.algo, run.case, run.harbor, run.episodes, run.backend) == (
            tuned.settings, tuned.algo, tuned.case, tuned.harbor, tuned.episodes, tuned.backend)
    assert sorted({r.seed for r in report.values()}) == [9]  # the dict keeps each variant's last run: seed 9
    assert sorted(r.seed for r in load_sweep(ROOT / "examples/sweeps/harbour-report.toml").runs) == sorted(list(range(10)) * 3)


@pytest.mark.parametrize("content, message", [
    ("[1]", "not a pose test (a JSON object from berth eval --starts), got list"),
    ('{"poses": 200}', "success_rate: must be a number in [0, 1], got None"),
    (json.dumps({**pose_test(0), "success_rate": 1.7}), "success_rate: must be a number in [0, 1], got 1.7"),
    (json.dumps({**pose_test(0), "success_rate": 0.1234}), "success_rate: 0.1234 is no whole count of its 200 poses"),
    (json.dumps({**pose_test(0), "poses": 0}), "poses: must be a whole number >= 1, got 0"),
])
def test_a_wrong_test_file_is_one_line_not_a_count(tmp_path, capsys, content, message):
    (tmp_path / f"{rules.BASE}-seed10.json").write_text(content)
    assert rules.main(["width", "--tests", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("choice_rules: error: ") and message in err and err.count("\n") == 1


def test_a_tests_folder_that_is_not_there_is_an_error_not_a_wait(tmp_path, capsys):
    assert rules.main(["report", "--tests", str(tmp_path / "nope")]) == 2
    assert "no such folder of tests" in capsys.readouterr().err


@pytest.mark.parametrize("sweep, base", [("harbour-current", "nmpc-drift"), ("harbour-slip", "slip-nmpc-cap10")])
def test_each_stage_has_a_variant_for_each_report_variant_with_its_extra_settings(sweep, base):
    """The current and slip stages train the variant that matches the report's (report-nmpc-cap10<X>: <base><X>),
    each with exactly what the report's variant adds to nmpc-cap10."""
    from rlfd.sweep.sweep import load_sweep

    report = {r.variant: r for r in load_sweep(ROOT / "examples/sweeps/harbour-report.toml").runs}
    stage = {r.variant: r for r in load_sweep(ROOT / f"examples/sweeps/{sweep}.toml").runs}
    plain = report[rules.REPORT_PREFIX + rules.BASE].settings
    assert len(stage) == len(report) == 3
    for name, run in report.items():
        extra = name.removeprefix(rules.REPORT_PREFIX + rules.BASE)
        added = {k: v for k, v in run.settings.items() if plain.get(k) != v}
        assert stage[base + extra].settings == {**stage[base].settings, **added}


def test_the_ensembles_runs_are_the_width_sweeps_variant_on_new_seeds():
    """harbour-ensemble.toml trains harbour-width.toml's 2 x 256 runs, setting for setting, on the seeds 14-17 that
    no rule or probe has seen."""
    from rlfd.sweep.sweep import load_sweep

    wide = next(r for r in load_sweep(ROOT / "examples/sweeps/harbour-width.toml").runs if r.variant == rules.WIDE)
    runs = load_sweep(ROOT / "examples/sweeps/harbour-ensemble.toml").runs
    assert sorted(r.seed for r in runs) == [14, 15, 16, 17]
    for run in runs:
        assert (run.variant, run.settings, run.algo, run.case, run.harbor, run.episodes, run.backend) == (
            wide.variant, wide.settings, wide.algo, wide.case, wide.harbor, wide.episodes, wide.backend)
