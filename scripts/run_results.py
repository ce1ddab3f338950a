"""Run the results grid (or a hyper-parameter comparison) as a sweep and write a markdown report
from the measured metrics. The grid is the sweep file ``examples/sweeps/results.toml``; running it
is ``berth sweep`` (rlfd.sweep.sweep_run: resumable, finished runs skipped, ``--jobs`` local processes
with one torch thread each); the page is rlfd.sweep.sweep_report.

    # the grid of docs/results.md (examples/sweeps/results.toml: 10 seeds, within the operating limits)
    python scripts/run_results.py grid --runs runs/results --out docs/results.md
    # the same: berth sweep examples/sweeps/results.toml --out runs/results
    #           berth sweep examples/sweeps/results.toml --report runs/results --out docs/results.md
    # a short comparison of settings (docs/hyperparameters.md): NAME=FLAGS ...
    python scripts/run_results.py compare --runs runs/hp --out docs/results/hp_sigma.md --algo sgac --episodes 200 \\
        --seeds 0 1 --backend twin --variant "sigma 0.3=--sigma 0.3" --variant "sigma 1.0=--sigma 1.0"
    # (a variant's own --episodes N trains that variant longer, e.g. --variant "longer=--episodes 1500")
    # only rebuild a report from existing runs (docs/results-3seeds.md: --sweep examples/sweeps/results-3seeds.toml)
    python scripts/run_results.py grid --runs runs/results --out docs/results.md --report-only
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.errors import UserError  # noqa: E402
from rlfd.sweep.sweep import Run, Sweep, load_sweep, parse_override  # noqa: E402
from rlfd.sweep.sweep_report import entries, report  # noqa: E402

ALGOS = ("td3", "mpddpg", "mpddpg-smbc", "sgac")
RESULTS_SWEEP = ROOT / "examples" / "sweeps" / "results.toml"
RESULTS_TITLE = "Results: SGAC, MP-DDPG and TD3 on the berthing task"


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


def flag_settings(algo: str, flags: list[str]) -> dict:
    """The settings that ``berth train`` flags (``--horizon 5 --include-actor``) stand for."""
    from rlfd.cli import build_parser
    from rlfd.config import override_fields

    args = build_parser().parse_args(["train", "--algo", algo, "--case", "1", "--episodes", "1", "--seed", "0",
                                      "--out", "-", *flags])
    return {f.name: getattr(args, f.name) for f in override_fields() if getattr(args, f.name) is not None}


def compare_sweep(args) -> Sweep:
    runs = []
    for spec in args.variant:
        name, _, flags = spec.partition("=")
        slug = "".join(c if c.isalnum() else "_" for c in name.strip()).strip("_")
        extra, episodes = variant_episodes(shlex.split(flags), args.episodes)
        settings = flag_settings(args.algo, extra)
        for case in args.case:
            where = f"_case{case}" if len(args.case) > 1 else ""  # one case: the older names, without it
            for seed in args.seeds:
                runs.append(Run(variant=slug, label=name.strip(), algo=args.algo, case=case, harbor=None,
                                harbor_name="paper", seed=seed, episodes=episodes, backend=args.backend,
                                settings=settings, run_dir=f"{slug}{where}_seed{seed}"))
    return Sweep(source="compare", title=args.title, runs=tuple(runs))


def grid_sweep(args) -> Sweep:
    overrides = dict(parse_override(item) for item in args.set)
    if args.seeds is not None:
        overrides["seeds"] = args.seeds
    if args.backend is not None:
        overrides["backend"] = args.backend
    return load_sweep(args.sweep, overrides)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    for mode in ("grid", "compare"):
        p = sub.add_parser(mode)
        p.add_argument("--runs", type=Path, required=True, help="folder of the run directories")
        p.add_argument("--out", type=Path, required=True, help="markdown report to write")
        p.add_argument("--seeds", type=int, nargs="+", default=None if mode == "grid" else [0, 1, 2])
        p.add_argument("--backend", default=None if mode == "grid" else "fmu", choices=("fmu", "twin"))
        p.add_argument("--jobs", type=int, default=2, help="parallel training processes")
        p.add_argument("--report-only", action="store_true")
        p.add_argument("--notes", type=Path, default=None, help="markdown file inserted under the title")
    g = sub.choices["grid"]
    g.add_argument("--sweep", type=Path, default=RESULTS_SWEEP, help="the grid's sweep file (default: %(default)s)")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of the sweep file (TOML value), e.g. episodes=50 or variants.td3-2000.episodes=80")
    c = sub.choices["compare"]
    c.add_argument("--algo", default="sgac", choices=ALGOS)
    c.add_argument("--case", type=int, nargs="+", default=[1], help="one or more start cases (a table each)")
    c.add_argument("--episodes", type=int, default=200)
    c.add_argument("--variant", action="append", required=True, help="'NAME=FLAGS', e.g. 'sigma 1=--sigma 1.0'")
    c.add_argument("--title", default="Hyper-parameter comparison")
    args = parser.parse_args()
    if args.mode == "compare":
        args.case = list(dict.fromkeys(args.case))  # a case given twice is one set of runs
    try:
        sweep = grid_sweep(args) if args.mode == "grid" else compare_sweep(args)
        if not args.report_only:
            from rlfd.sweep.sweep_run import run_sweep

            outcomes = run_sweep(sweep, args.runs, workers=args.jobs)
            failed = [o for o in outcomes if o.status == "failed"]
            for o in failed:
                print(f"FAILED {o.run.run_dir}: {o.reason}", file=sys.stderr)
        title = RESULTS_TITLE if args.mode == "grid" else args.title
        per_case = args.mode == "grid" or len(args.case) > 1
        print(report(entries(sweep, args.runs), args.out, title, per_case=per_case, notes=args.notes))
    except UserError as exc:
        print(f"run_results.py: error: {exc}", file=sys.stderr)
        return 2
    return 1 if not args.report_only and failed else 0


if __name__ == "__main__":
    sys.exit(main())
