"""The scripts no other test runs, run once in a small form to their end: the harbour-wide check with FMUs
only (docs/harbour-wide.md) and the results page's figures (docs/results.md, Fig. 5 and Figs. 6-11)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HARBOUR_RUN = ROOT / "docs/results/harbour-nmpc-cap/runs/nmpc-cap10/sgac-seed13"  # a shipped harbour-wide run


def run(*argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *argv], cwd=cwd, capture_output=True, text=True, timeout=600)


def test_the_harbour_check_with_fmus_only_counts_its_poses(tmp_path: Path) -> None:
    done = run(str(ROOT / "scripts/harbour_fmu_check.py"), str(HARBOUR_RUN), "--poses", "3", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().endswith("poses succeed with FMUs only"), done.stdout
    assert "/3 poses" in done.stdout


def test_the_results_figures_are_drawn_from_the_shipped_controllers(tmp_path: Path) -> None:
    done = run(str(ROOT / "scripts/results_figures.py"), "--out", str(tmp_path / "fig"), "--work", str(tmp_path / "work"),
               cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    names = sorted(p.name for p in (tmp_path / "fig").iterdir())
    assert names == ["results_fig5.png", *(f"results_fig6-11_case{c}.png" for c in (1, 2, 3))]
    assert all((tmp_path / "fig" / n).stat().st_size > 10_000 for n in names)
