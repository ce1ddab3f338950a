"""Run the results grid (or a hyper-parameter comparison) with ``berth train`` and write a markdown report
from the measured metrics. Resumable (finished runs are skipped, interrupted ones resumed with
``--resume``) and parallel (``--jobs``, default 2 processes, one torch thread each).

    # the grid of docs/results.md: 4 learners x cases 1-3 x seeds 0-2 x 700 episodes, TD3 also 2000 on case 1
    python scripts/run_results.py grid --runs runs/results --out docs/results.md
    # a short comparison of settings (docs/hyperparameters.md): NAME=FLAGS ...
    python scripts/run_results.py compare --runs runs/hp --out docs/hp_sigma.md --algo sgac --episodes 200 \\
        --seeds 0 1 --backend twin --variant "sigma 0.3=--sigma 0.3" --variant "sigma 1.0=--sigma 1.0"
    # (a variant's own --episodes N trains that variant longer, e.g. --variant "longer=--episodes 1500")
    # only rebuild a report from existing runs
    python scripts/run_results.py grid --runs runs/results --out docs/results.md --report-only
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ALGOS = ("td3", "mpddpg", "mpddpg-smbc", "sgac")
NAMES = {"td3": "TD3", "mpddpg": "MP-DDPG (plain)", "mpddpg-smbc": "MP-DDPG (SM & BC)", "sgac": "SGAC"}
LAST_EVALS = 4  # success and distance are also reported over the last few evaluation checkpoints


@dataclass
class Job:
    label: str  # row of the report (learner or variant)
    algo: str
    case: int
    seed: int
    episodes: int
    backend: str
    run_dir: Path
    extra: list[str] = field(default_factory=list)

    def command(self, resume: bool) -> list[str]:
        cmd = ["berth", "train", "--algo", self.algo, "--case", str(self.case), "--episodes", str(self.episodes),
               "--seed", str(self.seed), "--out", str(self.run_dir), "--backend", self.backend, "--quiet", *self.extra]
        return cmd + (["--resume"] if resume else [])

    def done_episodes(self) -> int:
        metrics = self.run_dir / "metrics.csv"
        if not metrics.is_file():
            return 0
        with metrics.open() as handle:
            return max(0, sum(1 for _ in handle) - 1)


def berth_exe() -> str:
    exe = Path(sys.executable).with_name("berth")
    return str(exe) if exe.exists() else "berth"


def run_job(job: Job, log) -> str:
    """Train (or resume, or skip) one run; returns a one-line status."""
    if job.done_episodes() >= job.episodes and (job.run_dir / "evaluations.csv").is_file():
        return f"skip  {job.run_dir}"
    resume = (job.run_dir / "checkpoints" / "last.pt").is_file()
    if job.run_dir.exists() and not resume:
        for leftover in sorted(job.run_dir.rglob("*"), reverse=True):  # a run killed before its first checkpoint
            leftover.unlink() if leftover.is_file() else leftover.rmdir()
    cmd = job.command(resume)
    cmd[0] = berth_exe()
    start = time.time()
    print(f"start {shlex.join(cmd)}", file=log, flush=True)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    status = "ok" if proc.returncode == 0 else f"FAILED ({proc.returncode}: {proc.stderr.strip().splitlines()[-1:]})"
    return f"{status} {job.run_dir} in {time.time() - start:.0f} s"


def run_all(jobs: list[Job], processes: int) -> None:
    with ThreadPoolExecutor(max_workers=processes) as pool:
        for line in pool.map(lambda j: run_job(j, sys.stderr), jobs):
            print(line, file=sys.stderr, flush=True)


# ---- reading runs -----------------------------------------------------------------------------

def read_csv(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    with path.open(newline="") as handle:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(handle)]


@dataclass
class RunSummary:
    train_max: float  # best training-episode return
    test_return: float  # final evaluation (deterministic actor)
    success: float  # final evaluation success (0/1)
    final_error: float  # final evaluation position error, m
    late_success: float  # fraction of the last LAST_EVALS evaluations that berth
    late_error: float  # median final error over them
    lam: float
    steps_per_s: float
    curve: list[tuple[float, float]]  # (episode, training return)


def summarise(run_dir: Path) -> RunSummary | None:
    metrics, evals = read_csv(run_dir / "metrics.csv"), read_csv(run_dir / "evaluations.csv")
    if not metrics or not evals:
        return None
    last = evals[-LAST_EVALS:]
    wall = metrics[-1]["wall_time"] or float("nan")
    return RunSummary(
        train_max=max(m["return"] for m in metrics),
        test_return=evals[-1]["return"],
        success=evals[-1]["success"],
        final_error=evals[-1]["final_distance"],
        late_success=statistics.fmean(e["success"] for e in last),
        late_error=statistics.median(e["final_distance"] for e in last),
        lam=evals[-1]["lambda"],
        steps_per_s=metrics[-1]["steps"] / wall,
        curve=[(m["episode"], m["return"]) for m in metrics],
    )


def mean_sd(values: list[float], digits: int = 2) -> str:
    if not values:
        return "-"
    if len(values) == 1:
        return f"{values[0]:.{digits}f}"
    return f"{statistics.fmean(values):.{digits}f} ± {statistics.stdev(values):.{digits}f}"


def table(groups: dict[str, list[RunSummary]], title: str) -> list[str]:
    lines = [f"### {title}", "",
             "| | runs | training max return | test return | success (final test) | final position error (m) "
             f"| success over last {LAST_EVALS} tests | median error over last {LAST_EVALS} tests (m) | lambda | steps/s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for label, runs in groups.items():
        if not runs:
            lines.append(f"| {label} | 0 | | | | | | | | |")
            continue
        lines.append(
            f"| {label} | {len(runs)} | {mean_sd([r.train_max for r in runs], 1)} | {mean_sd([r.test_return for r in runs], 1)} "
            f"| {sum(r.success for r in runs):.0f}/{len(runs)} | {mean_sd([r.final_error for r in runs])} "
            f"| {mean_sd([r.late_success for r in runs])} | {mean_sd([r.late_error for r in runs])} "
            f"| {mean_sd([r.lam for r in runs])} | {mean_sd([r.steps_per_s for r in runs], 0)} |")
    return lines + [""]


def plot_curves(groups: dict[str, list[RunSummary]], path: Path, title: str, window: int = 20) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 4))
    for label, runs in groups.items():
        if not runs:
            continue
        n = min(len(r.curve) for r in runs)
        returns = np.array([[c[1] for c in r.curve[:n]] for r in runs])
        kernel = np.ones(window) / window
        smooth = np.array([np.convolve(row, kernel, mode="valid") for row in returns]) if n >= window else returns
        x = np.arange(smooth.shape[1]) + (window if n >= window else 1)
        mean, sd = smooth.mean(0), smooth.std(0)
        ax.plot(x, mean, label=f"{label} ({len(runs)} seeds)")
        ax.fill_between(x, mean - sd, mean + sd, alpha=0.2)
    ax.set_xlabel("episode")
    ax.set_ylabel(f"training return (mean of {window} episodes)")
    ax.set_title(title)
    ax.set_ylim(bottom=-1500)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def provenance(jobs: list[Job]) -> list[str]:
    import platform

    import torch

    cfg = {}
    for job in jobs:
        config = job.run_dir / "config.json"
        if config.is_file():
            cfg = json.loads(config.read_text())
            break
    return ["## How these numbers were made", "",
            f"Machine: {platform.machine()}, {platform.python_version()}, torch {torch.__version__}, one torch thread per run.",
            "Every run is one `berth train` command (below); `metrics.csv` holds one row per training episode, "
            "`evaluations.csv` one row per test of the deterministic actor (every 50 episodes and at the end). "
            "'test' = the final evaluation; 'last tests' = the last evaluation checkpoints (success can flip "
            "between checkpoints, CONVENTIONS §7). Mean ± standard deviation over seeds.", "",
            "Defaults of the runs (config.json of the first run): ", "", "```json", json.dumps(cfg, indent=1), "```", "",
            "Commands:", "", "```"] + [shlex.join(j.command(False)) for j in jobs] + ["```", ""]


# ---- the two modes ----------------------------------------------------------------------------

def grid_jobs(args) -> list[Job]:
    jobs = []
    for algo in args.algos:
        for case in args.cases:
            for seed in args.seeds:
                jobs.append(Job(NAMES.get(algo, algo), algo, case, seed, args.episodes, args.backend,
                                args.runs / f"{algo}_case{case}_seed{seed}_ep{args.episodes}"))
    if args.td3_long:
        for seed in args.seeds:
            jobs.append(Job(f"TD3, {args.td3_long} episodes", "td3", 1, seed, args.td3_long, args.backend,
                            args.runs / f"td3_case1_seed{seed}_ep{args.td3_long}"))
    return jobs


def variant_episodes(flags: list[str], default: int) -> tuple[list[str], int]:
    """A variant may train longer: its ``--episodes N`` replaces the comparison's episode count."""
    flags = [part for flag in flags for part in (flag.split("=", 1) if flag.startswith("--episodes=") else [flag])]
    if "--episodes" not in flags:
        return flags, default
    at = flags.index("--episodes")
    try:
        episodes = int(flags[at + 1])
    except (IndexError, ValueError):
        raise SystemExit(f"variant flags {shlex.join(flags)!r}: --episodes needs a whole number") from None
    return flags[:at] + flags[at + 2:], episodes


def compare_jobs(args) -> list[Job]:
    jobs = []
    for spec in args.variant:
        name, _, flags = spec.partition("=")
        slug = "".join(c if c.isalnum() else "_" for c in name.strip()).strip("_")
        extra, episodes = variant_episodes(shlex.split(flags), args.episodes)
        for case in args.case:
            where = f"_case{case}" if len(args.case) > 1 else ""  # one case: the older names, without it
            for seed in args.seeds:
                jobs.append(Job(name.strip(), args.algo, case, seed, episodes, args.backend,
                                args.runs / f"{slug}{where}_seed{seed}", extra))
    return jobs


def report(jobs: list[Job], out: Path, title: str, per_case: bool, notes: Path | None = None) -> None:
    lines = [f"# {title}", "", "Generated by `scripts/run_results.py` from the measured metrics of the runs below.", ""]
    if notes is not None:  # hand-written findings survive regeneration
        lines += [notes.read_text().strip(), ""]
    figures = out.parent / "figures"
    keys = sorted({j.case for j in jobs}) if per_case else [None]
    for case in keys:
        chosen = [j for j in jobs if case is None or j.case == case]
        groups: dict[str, list[RunSummary]] = {}
        for job in chosen:
            groups.setdefault(job.label, [])
            summary = summarise(job.run_dir)
            if summary is not None and job.done_episodes() >= job.episodes:
                groups[job.label].append(summary)
        name = f"case {case}" if case is not None else f"case {chosen[0].case}, {chosen[0].algo}"
        episodes = sorted({j.episodes for j in chosen})
        lines += table(groups, f"{name} ({'/'.join(map(str, episodes))} episodes, backend {chosen[0].backend})")
        figure = figures / f"{out.stem}_{'case' + str(case) if case is not None else 'curves'}.png"
        plot_curves({k: v for k, v in groups.items()}, figure, name)
        lines += [f"![learning curves, {name}](figures/{figure.name})", ""]
    lines += provenance(jobs)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    for mode in ("grid", "compare"):
        p = sub.add_parser(mode)
        p.add_argument("--runs", type=Path, required=True, help="folder of the run directories")
        p.add_argument("--out", type=Path, required=True, help="markdown report to write")
        p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
        p.add_argument("--backend", default="fmu", choices=("fmu", "twin"))
        p.add_argument("--jobs", type=int, default=2, help="parallel training processes")
        p.add_argument("--report-only", action="store_true")
        p.add_argument("--notes", type=Path, default=None, help="markdown file inserted under the title")
    g = sub.choices["grid"]
    g.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    g.add_argument("--cases", type=int, nargs="+", default=[1, 2, 3])
    g.add_argument("--episodes", type=int, default=700)
    g.add_argument("--td3-long", type=int, default=2000, help="TD3 episodes on case 1 (0: none)")
    c = sub.choices["compare"]
    c.add_argument("--algo", default="sgac", choices=ALGOS)
    c.add_argument("--case", type=int, nargs="+", default=[1], help="one or more start cases (a table each)")
    c.add_argument("--episodes", type=int, default=200)
    c.add_argument("--variant", action="append", required=True, help="'NAME=FLAGS', e.g. 'sigma 1=--sigma 1.0'")
    c.add_argument("--title", default="Hyper-parameter comparison")
    args = parser.parse_args()
    if args.mode == "compare":
        args.case = list(dict.fromkeys(args.case))  # a case given twice is one set of runs
    jobs = grid_jobs(args) if args.mode == "grid" else compare_jobs(args)
    if not args.report_only:
        args.runs.mkdir(parents=True, exist_ok=True)
        run_all(jobs, args.jobs)
    title = "Results: SGAC, MP-DDPG and TD3 on the berthing task" if args.mode == "grid" else args.title
    per_case = args.mode == "grid" or len(args.case) > 1
    report(jobs, args.out, title, per_case=per_case, notes=args.notes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
