"""scripts/ship_harbour_controller.py: the best tested seed of a harbour-wide variant, shipped slim with its test."""

from __future__ import annotations

import importlib.util
import json
import shlex
from pathlib import Path

import pytest

from rlfd.cli import build_parser
from rlfd.commands.train_cmd import config_from_args
from rlfd.config import TrainConfig

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("ship_harbour_controller", ROOT / "scripts" / "ship_harbour_controller.py")
ship = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ship)
SWEEP = ROOT / "examples" / "sweeps" / "harbour-nmpc-cap.toml"
RUNS = ROOT / "docs" / "results" / "harbour-nmpc-cap" / "runs"
TESTS = ROOT / "docs" / "results" / "harbour" / "tests"


def test_the_best_tested_seed_is_shipped_with_its_test_and_command(tmp_path: Path) -> None:
    """On the shipped nmpc-cap10 tuning runs: the seed with the most successes (then the smaller median
    error, then the lower seed), read here from the tests themselves, copied slim with a COMMAND that gives
    its config."""
    tests = {s: json.loads((TESTS / f"nmpc-cap10-seed{s}.json").read_text()) for s in (10, 11, 12, 13)}
    best = max(tests, key=lambda s: (round(tests[s]["success_rate"] * 200), -tests[s]["median_final_position_error"], -s))
    out = tmp_path / "sgac-harbour"
    line = ship.ship(SWEEP, RUNS, "nmpc-cap10", TESTS, out)
    assert line.startswith(f"seed {best} of 4 tested ({round(tests[best]['success_rate'] * 200)}/200)")
    src = RUNS / "nmpc-cap10" / f"sgac-seed{best}"
    assert (out / "metrics.csv").read_bytes() == (src / "metrics.csv").read_bytes()
    assert (out / "pose_test.json").read_bytes() == (TESTS / f"nmpc-cap10-seed{best}.json").read_bytes()
    assert [p.name for p in (out / "checkpoints").iterdir()] == ["actor_ep01000.pt"]
    readme = (out / "README.md").read_text()
    assert f"seed {best} succeeds from {round(tests[best]['success_rate'] * 200)} of the 200" in readme
    argv = shlex.split((out / "COMMAND").read_text())
    assert argv[:2] == ["berth", "train"] and argv[argv.index("--out") + 1] == str(out)
    made = config_from_args(build_parser().parse_args(argv[1:]))
    assert made.differing(TrainConfig.load(out / "config.json"), allowed=()) == []


def test_a_variant_without_tested_runs_is_one_line(tmp_path: Path, capsys) -> None:
    assert ship.main([str(SWEEP), str(RUNS), "--variant", "nope", "--out", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err == "ship_harbour_controller: error: harbour-nmpc-cap.toml has no runs of the variant 'nope'\n"
    assert ship.main([str(SWEEP), str(RUNS), "--variant", "nmpc-cap10", "--tests", str(tmp_path), "--out", str(tmp_path / "x")]) == 2
    assert "no finished run of nmpc-cap10" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_best_is_successes_then_the_smaller_median_error_then_the_lower_seed() -> None:
    def t(rate: float, error: float) -> dict:
        return {"poses": 200, "success_rate": rate, "median_final_position_error": error}

    tests = {3: t(0.99, 0.02), 1: t(0.99, 0.01), 2: t(0.99, 0.01), 0: t(0.985, 0.001)}
    assert max(tests, key=lambda s: ship.rank(tests[s], s)) == 1
