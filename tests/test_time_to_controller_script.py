"""scripts/time_to_controller.py: a run trained again alone to its "holds from" test is the run's own (the
same metrics but the clock), and the script reports that test's clock; a run whose metrics it does not
reproduce is said to be so."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from rlfd.cli import main

ROOT = Path(__file__).resolve().parent.parent


def _rewrite(path: Path, change) -> None:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        change(r)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("retime") / "run"
    assert main(["train", "--algo", "sgac", "--case", "3", "--episodes", "6", "--seed", "5", "--backend", "twin",
                 "--eval-every", "2", "--eval-episodes", "1", "--warmup-steps", "50", "--out", str(out), "--quiet"]) == 0
    _rewrite(out / "evaluations.csv", lambda r: r.update(success="1.0"))  # a milestone to time: holds from episode 2
    return out


def _retime(run: Path) -> dict:
    done = subprocess.run([sys.executable, "scripts/time_to_controller.py", str(run)], cwd=ROOT, capture_output=True,
                          text=True, check=True)
    assert "load average" in done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_run_trained_again_is_the_run_and_its_milestone_is_timed(run: Path) -> None:
    result = _retime(run)
    assert result["holds_from_episode"] == 2 and result["same_metrics"] is True
    assert result["alone_s"] > 0 and result["own_clock_s"] == pytest.approx(
        float(next(csv.DictReader((run / "evaluations.csv").open()))["wall_time"]))


def test_a_run_it_does_not_reproduce_is_said_to_be_so(run: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    _rewrite(copy / "metrics.csv", lambda r: r.update({"return": str(float(r["return"]) + 1.0)}))
    assert _retime(copy)["same_metrics"] is False
