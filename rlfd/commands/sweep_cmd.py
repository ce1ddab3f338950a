"""``berth sweep``: run a grid of training runs from a sweep file, show its state, or build its results page."""

from __future__ import annotations

from fmu.parsing import int_flag


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep", help="train a grid of runs from a sweep file (local processes or a Ray cluster)",
        description="Train every unfinished run of the sweep FILE into DIR (finished runs are skipped, interrupted "
                    "ones resumed); or show the state of its runs (--status DIR); or write its results page "
                    "(--report DIR --out PAGE.md). Format of FILE: docs/scaling.md.")
    p.add_argument("file", metavar="FILE", help="sweep file (TOML), e.g. examples/sweeps/results.toml")
    p.add_argument("--out", metavar="DIR", default=None, help="folder of the run directories (with --report: the page)")
    p.add_argument("--status", metavar="DIR", default=None, help="print the table of runs in DIR and exit")
    p.add_argument("--report", metavar="DIR", default=None, help="write the results page of the runs in DIR to --out")
    p.add_argument("--notes", metavar="FILE", default=None, help="with --report: markdown inserted under the title")
    p.add_argument("--workers", type=int_flag, default=None, help="parallel runs (default: one per core)")
    p.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run on a Ray cluster: auto, a head's HOST:PORT, or local (a one-machine Ray on 127.0.0.1)")
    p.add_argument("--storage", metavar="PATH", default=None,
                   help="with --ray, when the nodes do not share DIR: a folder every node mounts; runs train on "
                        "their node's disk and are copied there at each checkpoint, then into DIR")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of FILE with a TOML value (repeatable): episodes=20, seeds=[0], "
                        "settings.warmup_steps=50, variants.NAME.episodes=40")
    p.add_argument("--variant", action="append", default=[], metavar="NAME",
                   help="only the runs of the variant NAME (repeatable; with --status and --report too)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)


def run(args) -> int:
    from pathlib import Path

    from fmu.errors import UserError, counted, note
    from rlfd.sweep.sweep import load_sweep, parse_override
    from rlfd.sweep.sweep_state import status_table

    if args.status is not None and args.report is not None:
        raise UserError("give one of --status and --report", field="status")
    if args.status is None and args.out is None:
        raise UserError("is required (the folder of the run directories, or with --report the page)", field="out")
    for name in ("workers", "ray", "storage"):
        if getattr(args, name) is not None and (args.status is not None or args.report is not None):
            raise UserError("is for running a sweep, not with --status or --report", field=name)
    if args.storage is not None and args.ray is None:
        raise UserError("needs --ray (local runs write into DIR itself)", field="storage")
    if args.notes is not None and args.report is None:
        raise UserError("goes with --report", field="notes")
    overrides = dict(parse_override(item) for item in args.set)
    sweep = load_sweep(args.file, overrides).only(args.variant)
    if args.status is not None:
        if not Path(args.status).is_dir():
            raise UserError(f"{args.status}: no such folder", field="status")
        print(status_table(sweep, args.status))
        return 0
    if args.report is not None:
        from visualization.mplbackend import check_matplotlib_backend

        check_matplotlib_backend()  # before the report's figures import matplotlib
        from rlfd.sweep.sweep_report import entries, report

        if not Path(args.report).is_dir():
            raise UserError(f"{args.report}: no such folder", field="report")
        notes = Path(args.notes) if args.notes else None
        if notes is not None and not notes.is_file():
            raise UserError(f"{notes}: no such file", field="notes")
        page = report(entries(sweep, args.report), Path(args.out), sweep.title, per_case=len(sweep.cases) > 1,
                      notes=notes, generator=f"`{report_command(args)}`", sources=[Path(args.file)])
        print(page)
        return 0
    from rlfd.sweep.sweep_run import run_sweep

    outcomes = run_sweep(sweep, args.out, workers=args.workers, ray_address=args.ray, storage=args.storage,
                         progress=not args.quiet)
    failed = [o for o in outcomes if o.status == "failed"]
    trained = sum(o.status == "done" for o in outcomes)
    skipped = sum(o.status == "skipped" for o in outcomes)
    note(f"berth sweep: {counted(len(outcomes), 'run')}: {trained} trained, {skipped} already done, {len(failed)} failed")
    for o in failed:
        note(f"berth sweep: failed: {o.run.run_dir}: {o.reason}")
    return 1 if failed else 0


def report_command(args) -> str:
    """The ``berth sweep`` line that writes this page again: the file with its --set and --variant."""
    import shlex

    picks = [f"--set={item}" for item in args.set] + [f"--variant={name}" for name in args.variant]
    return shlex.join(["berth", "sweep", args.file, *picks, "--report"])
