"""The held-out tests of docs/harbour-wide.md: one row per shipped pose test (docs/results/harbour/tests/*.json,
each the JSON of ``berth eval RUN --starts 200`` or ``berth nmpc --starts 200``), written between the
page's harbour-table markers, and the by-controller summary between the harbour-summary markers of
docs/results/notes.md (the notes of docs/results.md: rebuild that page after it).

    python scripts/harbour_results.py            # rewrites the tables of docs/harbour-wide.md and docs/results/notes.md
    python scripts/harbour_results.py --check    # exit 1 if a page's table differs
    python scripts/harbour_results.py --time     # measure the exported FMU's doStep per actor width first
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from fmu.files import atomic_write  # noqa: E402
from harbour_pose_tests import TESTS  # noqa: E402
PAGE = ROOT / "docs" / "harbour-wide.md"
COMPUTE = ROOT / "docs" / "results" / "harbour" / "compute.json"  # the exported FMU's doStep per actor width (--time)
BEGIN, END = "<!-- harbour-table -->", "<!-- /harbour-table -->"
NOTES = ROOT / "docs" / "results" / "notes.md"  # docs/results.md's notes: the by-controller summary, between its markers
SUMMARY_BEGIN, SUMMARY_END = "<!-- harbour-summary -->", "<!-- /harbour-summary -->"
SWEEPS = ROOT / "examples" / "sweeps"
LEVERS = {SWEEPS / "harbour-levers.toml": "grey-box model, ", SWEEPS / "harbour-nmpc-expert.toml": "",
          SWEEPS / "harbour-nmpc-cap.toml": "", SWEEPS / "harbour-width.toml": "",
          SWEEPS / "harbour-width-dagger.toml": "", SWEEPS / "harbour-report.toml": ""}  # file: label prefix


def labels() -> dict[str, str]:
    """Each test kind (the file name without ``-seedN``) and its row's name, in the rows' order."""
    from rlfd.sweep.sweep import load_sweep

    levers = {run.variant: f"SGAC from the region, {prefix}{run.label}"
              for path, prefix in LEVERS.items() for run in load_sweep(path).runs}
    return {"specialist": "SGAC, the shipped case-1 specialist (trained from case 1 only)",
            "learned": "SGAC from the region, learned f_hat", "known": "SGAC from the region, the vessel's own model",
            "greybox": "SGAC from the region, grey-box model", **levers, "td3": "TD3 from the region",
            "report-td3": "TD3 from the region, the report seeds",
            "nmpc": "NMPC (CasADi/IPOPT, known model)"}


def kind_of(stem: str) -> tuple[str, str | None]:
    """(kind, seed or None) of a test file's stem, e.g. ("mppi-h20", "10") of ``mppi-h20-seed10``."""
    kind, _, seed = stem.rpartition("-seed")
    return (kind, seed) if kind else (stem.split("-")[0], None)


def tests() -> list[tuple[str, str | None, dict]]:
    """Every shipped test as (kind, seed, JSON), in the rows' order."""
    order = list(labels())
    from rlfd.evaluation.pose_test_json import read_pose_test

    found = [(*kind_of(p.stem), read_pose_test(p)) for p in TESTS.glob("*.json")]
    return sorted(found, key=lambda t: (order.index(t[0]), int(t[1] or 0)))


def shipped_run(d: dict) -> Path | None:
    """The tested run's folder in this checkout: its ``run_dir`` as the test names it, or a run tested where it
    trained (``.../runs/SWEEP/VARIANT/RUN``) as shipped slim (``docs/results/SWEEP/runs/VARIANT/RUN``); None
    when neither is here."""
    if "run_dir" not in d:
        return None
    named = Path(d["run_dir"])
    if (ROOT / named).is_dir():
        return ROOT / named
    parts = named.parts
    last = max((i for i, part in enumerate(parts) if part == "runs"), default=None)
    if last is None or len(parts) - last < 3:  # no SWEEP and RUN after the last "runs"
        return None
    slim = ROOT / "docs" / "results" / parts[last + 1] / "runs" / Path(*parts[last + 2:])
    return slim if slim.is_dir() else None


def actor_width(d: dict) -> str:
    """The tested run's actor widths as ``30`` or ``256,256``: its config.json's ``actor_hidden``, the paper's 30
    for a run whose folder is not in this checkout (every such run trained before the setting existed)."""
    run = shipped_run(d)
    config = None if run is None else run / "config.json"
    hidden = json.loads(config.read_text()).get("actor_hidden", [30]) if config and config.is_file() else [30]
    return ",".join(str(w) for w in hidden)


def compute(d: dict, timings: dict) -> str:
    """NMPC's median solve, or the exported FMU's doStep for the run's actor as ``--time`` measured it."""
    if "solve_ms_median" in d:
        return f"{d['solve_ms_median'] * 1e3:,.0f}"
    us = timings.get(actor_width(d))
    return "-" if us is None else f"{us:.1f} (the exported FMU)"


def measure(found: list[tuple[str, str | None, dict]]) -> dict:
    """``--time``: the exported controller FMU's doStep (rlfd.export.timing) for each actor width among the
    tests, one run of each exported, all in this one run; written to COMPUTE."""
    import platform

    from fmu.files import scratch_folder
    from rlfd.export.export import export_fmu
    from rlfd.export.timing import fmu_step_us

    runs: dict[str, Path] = {}
    for _, _, d in found:
        run = shipped_run(d)
        if "solve_ms_median" not in d and run is not None and (run / "config.json").is_file():
            runs.setdefault(actor_width(d), run)
    timings = {}
    with scratch_folder("berth-timing-") as tmp:
        for width, run in sorted(runs.items()):
            timings[width] = fmu_step_us(export_fmu(run, tmp / f"controller-{width.replace(',', 'x')}.fmu", feedthrough=True))
    data = {"us_per_step": timings, "runs": {w: str(r.relative_to(ROOT)) for w, r in sorted(runs.items())},
            "machine": platform.processor() or platform.machine(), "command": "python scripts/harbour_results.py --time"}
    atomic_write(COMPUTE, json.dumps(data, indent=1) + "\n")
    return timings


def wall_minutes(d: dict) -> str:
    """The tested run's training wall time in minutes: ``wall_time`` of its metrics.csv's last row (on this
    machine, two runs at a time, pauses included); '-' for NMPC or a run whose folder is not in this checkout."""
    from rlfd.training.callbacks import read_rows

    run = shipped_run(d)
    rows = read_rows(run / "metrics.csv") if run is not None else []
    return f"{float(rows[-1][-1]) / 60:.0f}" if rows else "-"


def failures(reasons: dict) -> str:
    kept = {k: v for k, v in reasons.items() if k != "success" and v}
    return ", ".join(f"{k} {v}" for k, v in sorted(kept.items(), key=lambda kv: -kv[1])) or "-"


def row(name: str, d: dict, timings: dict) -> str:
    from rlfd.evaluation.pose_test_json import successes

    low, high = d["success_interval_95"]
    wins = successes(d)
    episodes = d.get("trained_episodes", "-")
    return (f"| {name} | {episodes} | {wall_minutes(d)} | {wins}/{d['poses']} ({100 * d['success_rate']:.0f} %) "
            f"| {100 * low:.0f}-{100 * high:.0f} % | {d['berthed_rate'] * d['poses']:.0f} "
            f"| {d['median_final_position_error']:.3f} | {d['max_yaw_rate_deg_s']:.2f} | {failures(d['reasons'])} "
            f"| {compute(d, timings)} |")


def summary(found: list[tuple[str, str | None, dict]]) -> str:
    """One row per controller: its seeds' success rates, their mean, the pooled count with Wilson's 95 %
    interval (the poses as independent draws) and the pooled rate's interval with whole seeds resampled."""
    from statistics import mean, median

    from rlfd.evaluation.pose_test_json import successes
    from rlfd.evaluation.stats import runs_bootstrap, wilson

    names = labels()
    lines = ["| controller | seeds | success per seed (%) | mean | pooled [95 % interval] | seeds resampled [95 % interval] "
             "| median final position error (m) | failures (pooled) |", "|---|---|---|---|---|---|---|---|"]
    for kind in names:
        group = [(seed, d) for k, seed, d in found if k == kind]
        if not group:
            continue
        rates = [d["success_rate"] for _, d in group]
        wins = sum(successes(d) for _, d in group)
        poses = sum(d["poses"] for _, d in group)
        low, high = wilson(wins, poses)
        pooled: dict[str, int] = {}
        for _, d in group:
            for reason, count in d["reasons"].items():
                pooled[reason] = pooled.get(reason, 0) + count
        seeds = ", ".join(seed for seed, _ in group if seed) or "-"
        resampled = "-"
        if len(group) > 1:  # the seeds' spread: whole seeds resampled (their poses share an actor)
            _, s_low, s_high = runs_bootstrap([successes(d) for _, d in group], [d["poses"] for _, d in group])
            resampled = f"{100 * s_low:.0f}-{100 * s_high:.0f} %"
        lines.append(f"| {names[kind]} | {seeds} | {', '.join(f'{100 * r:.0f}' for r in rates)} | {100 * mean(rates):.0f} % "
                     f"| {wins}/{poses} [{100 * low:.0f}-{100 * high:.0f} %] | {resampled} "
                     f"| {median(d['median_final_position_error'] for _, d in group):.3f} | {failures(pooled)} |")
    return "\n".join(lines)


def table(found: list[tuple[str, str | None, dict]], by_controller: str) -> str:
    """The page's tables: ``by_controller`` (:func:`summary`), then every held-out test of ``found``."""
    names = labels()
    timings = json.loads(COMPUTE.read_text())["us_per_step"] if COMPUTE.is_file() else {}
    lines = ["| controller | episodes | training wall time (min) | success | 95 % interval | berthed "
             "| median final position error (m) | max yaw rate (deg/s) | failures | compute per step (us) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for kind, seed, d in found:
        lines.append(row(names[kind] + (f", seed {seed}" if seed else ""), d, timings))
    return (f"By controller (each seed's 200 poses pooled):\n\n{by_controller}\n\n"
            f"Every held-out test:\n\n" + "\n".join(lines))


def between(text: str, begin: str, end: str, body: str) -> str:
    """``text`` with what lies between the markers ``begin`` and ``end`` replaced by ``body``."""
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{body}\n{end}{tail}"


def main() -> int:
    found = tests()  # every test read (and checked) once
    if "--time" in sys.argv[1:]:
        measure(found)
    by_controller = summary(found)  # on both pages, its seed bootstraps drawn once
    tables = table(found, by_controller)
    pages = {PAGE: between(PAGE.read_text(), BEGIN, END, tables),
             NOTES: between(NOTES.read_text(), SUMMARY_BEGIN, SUMMARY_END, by_controller)}
    if "--check" in sys.argv[1:]:  # exit 1 if a page's table is not what the shipped tests give
        return 0 if all(new == path.read_text() for path, new in pages.items()) else 1
    for path, new in pages.items():
        atomic_write(path, new)
    print(tables)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
