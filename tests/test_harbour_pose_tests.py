"""scripts/harbour_pose_tests.py: a sweep's finished runs tested once each, the held-out test or the current's."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from rlfd.cli import main as berth

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("harbour_pose_tests", ROOT / "scripts" / "harbour_pose_tests.py")
tests_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tests_script)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> tuple[Path, Path]:
    """A two-run twin sweep from the region, one run finished and one not."""
    folder = tmp_path_factory.mktemp("sweep")
    file = folder / "s.toml"
    file.write_text('algos = ["td3"]\ncases = [1]\nseeds = [0, 1]\nepisodes = 2\nbackend = "twin"\n'
                    '[settings]\nwarmup_steps = 50\nbatch_size = 16\nstarts = "approach"\n')
    runs = folder / "runs"
    assert berth(["sweep", str(file), "--out", str(runs), "--set", "seeds=[0]", "--quiet"]) == 0
    return file, runs


def test_each_finished_run_gets_one_test_and_keeps_it(sweep, tmp_path, monkeypatch, capsys) -> None:
    file, runs = sweep
    monkeypatch.setattr(tests_script, "TESTS", tmp_path / "tests")
    monkeypatch.setattr(tests_script, "POSES", 3)
    (tmp_path / "tests").mkdir()
    assert tests_script.main([str(file), str(runs)]) == 0
    written = sorted(p.name for p in (tmp_path / "tests").iterdir())
    assert written == ["td3-seed0.json"]  # seed 1 has not trained
    test = json.loads((tmp_path / "tests" / "td3-seed0.json").read_text())
    assert test["poses"] == 3 and len(test["results"]) == 3
    before = (tmp_path / "tests" / "td3-seed0.json").read_bytes()
    assert tests_script.main([str(file), str(runs)]) == 0 and capsys.readouterr().out.count("seed0") == 1
    assert (tmp_path / "tests" / "td3-seed0.json").read_bytes() == before


def test_the_current_test_is_the_robustness_grid_moved_in_whole(sweep, tmp_path, monkeypatch) -> None:
    file, runs = sweep
    monkeypatch.setattr(tests_script, "CURRENT", tmp_path / "current")
    monkeypatch.setattr(tests_script, "CURRENT_ARGS", ["--starts", "2", "--speeds", "10", "--directions", "2",
                                                        "--wind", "1.0", "--moor"])
    assert tests_script.main([str(file), str(runs), "--current"]) == 0
    assert [p.name for p in (tmp_path / "current").iterdir()] == ["td3-seed0"]  # no scratch folder left
    cells = (tmp_path / "current" / "td3-seed0" / "cells.csv").read_text().splitlines()
    assert len(cells) == 1 + 2 * 2  # 2 poses x 2 directions at one speed


def test_a_test_of_another_harbour_under_the_name_is_refused_in_one_line(sweep, tmp_path, monkeypatch, capsys) -> None:
    file, runs = sweep
    monkeypatch.setattr(tests_script, "TESTS", tmp_path / "tests")
    (tmp_path / "tests").mkdir()
    other = tmp_path / "tests" / "td3-seed0.json"
    other.write_text(json.dumps({"algo": "td3", "harbor": "slip", "poses": 3}))
    assert tests_script.main([str(file), str(runs)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "is a test of td3 in harbour slip" in err and "name of its own" in err
    other.write_text("[1]")
    assert tests_script.main([str(file), str(runs)]) == 2
    assert "not a held-out test" in capsys.readouterr().err


def test_no_two_harbour_sweeps_write_one_test_name() -> None:
    """A held-out test is named <variant>-seed<N>: two sweeps' runs under one name must be the same run."""
    from rlfd.sweep.sweep import load_sweep

    seen: dict[str, tuple] = {}
    for file in sorted((ROOT / "examples" / "sweeps").glob("harbour-*.toml")):
        for run in load_sweep(file).runs:
            what = (run.algo, run.harbor_name, run.case, run.episodes, run.backend, sorted(run.settings.items(), key=str))
            name = tests_script.test_name(run)
            assert seen.setdefault(name, (file.name, what))[1] == what, f"{name}: {seen[name][0]} and {file.name}"
