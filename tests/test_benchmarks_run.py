"""Every benchmark still runs to its end in its smallest form (exit 0): a benchmark is only run by hand, so a
change elsewhere (a constant that became a tuple, a harbour check, a new default) broke three of them
unnoticed. bench_learners.py has tests of its own (tests/test_train.py); bench_compile.py (about a minute of
torch.compile) is left to its own runs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SMALLEST = {  # the benchmark and the flags that make it short (each about 1-12 s here)
    "bench_collision.py": ["--poses", "50", "--vertices", "500", "--diameter", "1000"],
    "bench_env.py": ["--steps", "100", "--repeat", "2"],
    "bench_fmu.py": ["--steps", "500", "--repeat", "2"],
    "bench_master.py": ["--steps", "100", "--repeats", "2"],
    "bench_masters.py": [],
    "bench_mpbe.py": ["--horizon", "10", "--episodes", "2", "--rounds", "1"],
    "bench_mpbe_optimizers.py": ["--episodes", "3", "--rounds", "1"],
    "bench_sweep.py": ["--runs", "1", "--episodes", "2", "--backend", "twin", "--workers", "1"],
}


def test_every_benchmark_is_in_the_list_or_has_tests_of_its_own() -> None:
    shipped = {p.name for p in (ROOT / "benchmarks").glob("bench_*.py")}
    assert shipped == set(SMALLEST) | {"bench_learners.py", "bench_compile.py"}


@pytest.mark.parametrize("script", sorted(SMALLEST))
def test_the_benchmark_runs_to_its_end(script: str, tmp_path: Path) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "TMPDIR": str(tmp_path)}
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), *SMALLEST[script]], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, (done.stdout[-2000:], done.stderr[-3000:])
    assert "Traceback" not in done.stderr and "nan us" not in done.stdout
