"""Sweep throughput on the local pool: the same fixed small sweep with 1 and with 2 workers (docs/scaling.md).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_sweep.py            # 6 SGAC runs x 40 episodes, FMU
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_sweep.py --runs 4 --episodes 20 --workers 1 2

Each measurement is one ``berth sweep FILE --out DIR --workers N --quiet`` into a fresh folder (runs
per hour = runs / wall time), so the per-run process start-up (spawn, import torch) is included. The
script also checks that the runs of every worker count are identical (all columns but wall_time),
prints the load average before and after (other work on the machine slows both), and the ratio
of the largest worker count's throughput to one worker's.
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.files import scratch_folder  # noqa: E402

SWEEP = """# benchmarks/bench_sweep.py: a fixed small sweep
algos = ["sgac"]
cases = [1]
seeds = {{start = 0, stop = {runs}}}
episodes = {episodes}
backend = "{backend}"
run_dir = "{{algo}}-seed{{seed}}"
[settings]
warmup_steps = 300
"""


def berth() -> str:
    exe = Path(sys.executable).with_name("berth")
    return str(exe) if exe.exists() else "berth"


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader(handle)]


def start_up_seconds() -> float:
    """What a fresh worker process costs before it trains: the interpreter, torch and rlfd.training.train."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import torch, rlfd.training.train; torch.set_num_threads(1)"], check=True)
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=6)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--backend", default="fmu", choices=("fmu", "twin"))
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    with scratch_folder(prefix="bench-sweep-") as tmp:
        sweep = Path(tmp) / "bench.toml"
        sweep.write_text(SWEEP.format(runs=args.runs, episodes=args.episodes, backend=args.backend))
        subprocess.run([berth(), "fmu", "build", "--out", str(Path(tmp) / "fmu")], check=True, capture_output=True)
        print(f"machine: {os.cpu_count()} cores, load average before {os.getloadavg()[0]:.2f}; "
              f"worker start-up (python + torch + rlfd.training.train) {start_up_seconds():.1f} s")
        print(f"sweep: {args.runs} SGAC runs x {args.episodes} episodes, case 1, backend {args.backend}, warmup 300")
        results = {}
        for workers in args.workers:
            out = Path(tmp) / f"w{workers}"
            cmd = [berth(), "sweep", str(sweep), "--out", str(out), "--workers", str(workers), "--quiet"]
            load = os.getloadavg()[0]
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            subprocess.run(cmd, check=True, env=env, capture_output=True)
            seconds = time.perf_counter() - start
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
            results[workers] = (seconds, out)
            # cores obtained = CPU seconds of the sweep and its workers / wall time: below the worker count
            # when other work on the machine takes the cores
            print(f"  {workers} worker(s): {seconds:6.1f} s, {args.runs / seconds * 3600:6.0f} runs/hour, "
                  f"{cpu:6.1f} CPU s, {cpu / seconds:.2f} cores obtained (load average at start {load:.2f})")
            print(f"      {shlex.join(['berth', *cmd[1:]])}")
        first = results[args.workers[0]][1]
        for workers, (_, out) in results.items():
            for run in sorted(p.name for p in first.iterdir() if not p.name.startswith(".")):
                if rows(first / run / "metrics.csv") != rows(out / run / "metrics.csv"):
                    print(f"  runs differ: {run} with {args.workers[0]} and {workers} workers")
                    return 1
        print("  identical runs for every worker count (all columns but wall_time)")
        base = results[args.workers[0]][0]
        most = max(args.workers)
        print(f"ratio {most} workers / {args.workers[0]}: {base / results[most][0]:.2f}x throughput; "
              f"load average after {os.getloadavg()[0]:.2f}")
        print(f"command: OMP_NUM_THREADS=1 {Path(sys.executable).name} benchmarks/bench_sweep.py "
              + " ".join(sys.argv[1:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
