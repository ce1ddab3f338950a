"""scripts/ship_harbour_controller.py: the best tested seed of a harbour-wide variant, shipped slim with its test."""

from __future__ import annotations

import importlib.util
import json
import shlex
import shutil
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
    (tmp_path / "tests").mkdir()
    assert ship.main([str(SWEEP), str(RUNS), "--variant", "nmpc-cap10", "--tests", str(tmp_path / "tests"),
                      "--out", str(tmp_path / "x")]) == 2
    assert "no finished run of nmpc-cap10" in capsys.readouterr().err and not (tmp_path / "x").exists()


def shipped_tests(tmp_path: Path) -> Path:
    """A copy of the nmpc-cap10 tuning runs' held-out tests."""
    folder = tmp_path / "tests"
    folder.mkdir()
    for s in (10, 11, 12, 13):
        shutil.copy2(TESTS / f"nmpc-cap10-seed{s}.json", folder)
    return folder


@pytest.mark.parametrize("where", ["runs", "tests", "inside-tests", "user-folder", "file"])
def test_an_out_it_reads_or_did_not_make_is_refused_and_left_alone(tmp_path: Path, capsys, where: str) -> None:
    tests = shipped_tests(tmp_path)
    runs = tmp_path / "runs"
    shutil.copytree(RUNS, runs)
    out = {"runs": runs, "tests": tests, "inside-tests": tests / "x", "user-folder": tmp_path / "mine",
           "file": tmp_path / "a.txt"}[where]
    if where == "user-folder":
        out.mkdir()
        (out / "notes.txt").write_text("mine\n")
    if where == "file":
        out.write_text("mine\n")
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    assert ship.main([str(SWEEP), str(runs), "--variant", "nmpc-cap10", "--tests", str(tests), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ship_harbour_controller: error: ") and err.count("\n") == 1
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before


def test_an_earlier_example_is_replaced_whole(tmp_path: Path) -> None:
    out = tmp_path / "sgac-harbour"
    tests = shipped_tests(tmp_path)
    ship.ship(SWEEP, RUNS, "nmpc-cap10", tests, out)
    (tests / "nmpc-cap10-seed13.json").unlink()  # the best seed's test gone: the next best is shipped over it
    line = ship.ship(SWEEP, RUNS, "nmpc-cap10", tests, out)
    assert line.startswith("seed 11 of 3 tested") and "seed 11" in (out / "README.md").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sgac-harbour", "tests"]  # no scratch folder left


@pytest.mark.parametrize("change, message", [
    (lambda d: [1, 2], "not a pose test"),
    (lambda d: {**d, "poses": 0}, "poses: must be a whole number >= 1"),
    (lambda d: {**d, "median_final_position_error": None}, "median_final_position_error: must be a number"),
    (lambda d: {**d, "run_dir": "docs/results/harbour-nmpc-cap/runs/nmpc-cap10/sgac-seed12"}, "is the test of"),
    (lambda d: {**d, "starts": "3 poses of poses.csv"}, "not of the held-out poses"),
])
def test_a_wrong_test_is_one_line_and_the_earlier_example_stays(tmp_path: Path, capsys, change, message) -> None:
    out = tmp_path / "sgac-harbour"
    tests = shipped_tests(tmp_path)
    ship.ship(SWEEP, RUNS, "nmpc-cap10", tests, out)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    bad = tests / "nmpc-cap10-seed10.json"
    bad.write_text(json.dumps(change(json.loads(bad.read_text()))))
    assert ship.main([str(SWEEP), str(RUNS), "--variant", "nmpc-cap10", "--tests", str(tests), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_best_is_successes_then_the_smaller_median_error_then_the_lower_seed() -> None:
    def t(rate: float, error: float) -> dict:
        return {"poses": 200, "success_rate": rate, "median_final_position_error": error}

    tests = {3: t(0.99, 0.02), 1: t(0.99, 0.01), 2: t(0.99, 0.01), 0: t(0.985, 0.001)}
    assert max(tests, key=lambda s: ship.rank(tests[s], s)) == 1


def test_every_shipped_held_out_test_reads_back_as_one() -> None:
    from rlfd.evaluation.pose_test_json import held_out, read_pose_test

    found = sorted(TESTS.glob("*.json"))
    assert len(found) > 30 and all(held_out(read_pose_test(p)) for p in found)


@pytest.mark.parametrize("count", ["1", "3"])
def test_a_held_out_draw_of_any_size_reads_as_held_out(count: str) -> None:
    from fmu.harbor.harbor import paper_harbor
    from fmu.vessel import PAPER_HULL
    from rlfd.evaluation.pose_test import pose_set
    from rlfd.evaluation.pose_test_json import held_out

    assert held_out({"starts": pose_set(count, paper_harbor(), PAPER_HULL)[1]})
    assert not held_out({"starts": "3 poses of poses.csv"})
