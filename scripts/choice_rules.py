"""Apply the choice rules that were written down before their sweeps trained, to the runs and tests as
they are, and print the tally behind each decision (docs/training.md, "MPBE's optimiser"; docs/harbour-wide.md).

    python scripts/choice_rules.py faster [--tuning DIR] [--experts DIR]   # the new default MPBE variant
    python scripts/choice_rules.py width [--tests DIR]                    # whether the 2 x 256 actor is taken
    python scripts/choice_rules.py dagger --dagger DIR [--tests DIR]      # whether the DAgger phase is taken
    python scripts/choice_rules.py width-dagger [--tests DIR]             # DAgger on the 2 x 256 actor
    python scripts/choice_rules.py report [--tests DIR]                   # the still-water report's variant

``faster``: the rule of examples/sweeps/faster-experts.toml, for it and faster-tuning.toml together. Among
the variants that learn their model and need no extra, the default becomes the one with the most
successful final tests (episode 300) pooled over its 30 runs; within 2 runs of the best, the lowest
median "holds from" episode decides (a run that never holds counts as later than any that does); the
paper's setting stays if it is within 2 runs of the best and not later to hold than that choice. The
NMPC expert gets its own report row if it has at least 5 more successful final tests than the default.

``width``: the rule of examples/sweeps/harbour-width.toml: the wider actor is taken if its failures pooled
over the held-out poses of seeds 10-13 are at most half of nmpc-cap10's and it is not worse on 3 of the 4.

``width-dagger``: the rule of examples/sweeps/harbour-width-dagger.toml, on seeds 11-13: the 2 x 256 actor with
the DAgger phase is taken over the plain 2 x 256 runs if its pooled failures are at most half of theirs and it is
not worse on 2 of the 3 seeds; the later stages then train it if the width rule takes the 2 x 256 actor, and
otherwise only if it passes the same terms against nmpc-cap10.

``report``: both rules together name the variant of examples/sweeps/harbour-report.toml that the report seeds
train: the 2 x 256 actor with DAgger if the width-dagger rule takes it (and the width rule the 2 x 256 actor, or
the phase passes the same terms against nmpc-cap10); otherwise the 2 x 256 actor if the width rule takes it,
and nmpc-cap10 if not.

``dagger``: the rule of docs/harbour-wide.md ("A DAgger phase after SGAC"), written down before it ran: the
protocol's held-out tests (``experiments/harbour_dagger_probe.py RUN --from-episode 700 ... --json``, one
``nmpc-cap10-seed<N>.json`` per seed in ``--dagger``) against the same runs' own 1000-episode actors
(``nmpc-cap10-seed<N>.json`` in ``--tests``): taken on the width rule's terms, pooled failures at most half
and not worse on 3 of the 4 seeds.

Either rule decides only on every run of its protocol: with runs missing it prints the tally so far,
says that nothing is decided, and exits 1.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.errors import UserError  # noqa: E402

SWEEPS = ROOT / "examples" / "sweeps"
PAPER = "shooting-m10"  # the paper's setting: random shooting, M = 10, the learned f_hat
CANDIDATES = ("shooting-m10", "shooting-m30", "cem-3x10", "mppi-3x10", "greybox-m10")  # learn their model, no extra
BOUNDS = ("known-m10", "nmpc-cap10")  # the vessel's own model: bounds and alternatives, never the default
WITHIN = 2  # runs of the best that still count as tied
NMPC_ROW_MARGIN = 5  # more successes than the default that give the NMPC expert its own report row
WIDTH_SEEDS = (10, 11, 12, 13)
WIDE, BASE = "nmpc-cap10-actor256x2", "nmpc-cap10"
TESTS = ROOT / "docs" / "results" / "harbour" / "tests"  # the held-out tests (scripts/harbour_pose_tests.py)


@dataclass(frozen=True)
class RunResult:
    success: bool  # the final test (episode 300) within the limits
    holds_from: int | None  # the episode of the first test a streak of 3 successes in 4 starts at


@dataclass(frozen=True)
class Tally:
    variant: str
    runs: int
    successes: int
    median_holds: float  # math.inf when more than half never hold


def tally(variant: str, results: list[RunResult]) -> Tally:
    holds = [math.inf if r.holds_from is None else float(r.holds_from) for r in results]
    return Tally(variant, len(results), sum(r.success for r in results),
                 statistics.median(holds) if holds else math.inf)


@dataclass(frozen=True)
class FasterChoice:
    default: str
    nmpc_row: bool | None  # None when the NMPC expert's runs are not all in
    reason: str


def choose_default(tallies: dict[str, Tally], nmpc: Tally | None = None) -> FasterChoice:
    """The rule (module docstring) on complete tallies of the candidates."""
    best = max(t.successes for t in tallies.values())
    near = [t for t in tallies.values() if t.successes >= best - WITHIN]
    pick = min(near, key=lambda t: (t.median_holds, -t.successes, t.variant != PAPER))
    paper = tallies.get(PAPER)
    if paper is not None and paper in near and paper.median_holds <= pick.median_holds:
        pick = paper
    reason = (f"most successes {best}; within {WITHIN}: " + ", ".join(f"{t.variant} ({t.successes})" for t in near)
              + f"; earliest median holds-from among them: {pick.variant} ({_episode(pick.median_holds)})")
    row = None if nmpc is None else nmpc.successes >= pick.successes + NMPC_ROW_MARGIN
    return FasterChoice(pick.variant, row, reason)


def _episode(value: float) -> str:
    return "never" if math.isinf(value) else f"{value:.0f}"


def read_runs(sweep_file: Path, runs_dir: Path) -> tuple[dict[str, list[RunResult]], dict[str, int]]:
    """Each variant's finished runs (final test written) and how many runs its protocol has."""
    from rlfd.sweep.sweep import load_sweep
    from rlfd.sweep.sweep_report import summarise

    found: dict[str, list[RunResult]] = {}
    planned: dict[str, int] = {}
    for run in load_sweep(sweep_file).runs:
        planned[run.variant] = planned.get(run.variant, 0) + 1
        summary = summarise(runs_dir / run.run_dir)
        if summary is None or summary.final is None:
            continue
        holds = summary.holds_from
        found.setdefault(run.variant, []).append(
            RunResult(summary.final["success_rate"] >= 0.5, None if holds is None else holds.episode))
    return found, planned


def faster(tuning: Path, experts: Path) -> int:
    found, planned = read_runs(SWEEPS / "faster-tuning.toml", tuning)
    more, more_planned = read_runs(SWEEPS / "faster-experts.toml", experts)
    found.update(more)
    planned.update(more_planned)
    tallies = {v: tally(v, found.get(v, [])) for v in (*CANDIDATES, *BOUNDS)}
    print("| variant | finished runs | successful final tests | median holds from (episode) |")
    print("|---|---|---|---|")
    for v, t in tallies.items():
        kind = " (bound)" if v in BOUNDS else ""
        print(f"| {v}{kind} | {t.runs}/{planned.get(v, 0)} | {t.successes} | {_episode(t.median_holds)} |")
    missing = [v for v in CANDIDATES if tallies[v].runs < planned.get(v, 0) or not planned.get(v)]
    if missing:
        print(f"\nnothing decided: runs missing for {', '.join(missing)} (the rule decides on all 30 runs of each)")
        return 1
    nmpc = tallies["nmpc-cap10"]
    complete = nmpc.runs == planned.get("nmpc-cap10", -1)
    choice = choose_default({v: tallies[v] for v in CANDIDATES}, nmpc if complete else None)
    print(f"\ndefault: {choice.default} ({choice.reason})")
    if choice.nmpc_row is None:
        print(f"NMPC expert's report row: not decided ({nmpc.runs} of {planned.get('nmpc-cap10', 0)} runs finished)")
    else:
        print(f"NMPC expert's report row: {'yes' if choice.nmpc_row else 'no'} "
              f"({nmpc.successes} successes against the default's {tallies[choice.default].successes}; "
              f"it needs {NMPC_ROW_MARGIN} more)")
    return 0


def failed_poses(test: dict) -> int:
    """The poses a checked pose test did not succeed from."""
    from rlfd.evaluation.pose_test_json import successes

    return int(test["poses"]) - successes(test)


def failures(path: Path) -> int:
    from rlfd.evaluation.pose_test_json import read_pose_test

    return failed_poses(read_pose_test(path))  # a damaged or wrong file is one UserError line, not a traceback


def halved(after: dict[int, int], base: dict[int, int], not_worse_needed: int) -> tuple[bool, str]:
    """Failures per seed ``after`` against ``base``: taken if the pooled ones are at most half of the base's and
    not worse on ``not_worse_needed`` seeds."""
    not_worse = sum(after[s] <= base[s] for s in base)
    pooled_after, pooled_base = sum(after.values()), sum(base.values())
    taken = pooled_after <= pooled_base / 2 and not_worse >= not_worse_needed
    return taken, (f"pooled failures {pooled_after} against {pooled_base} (at most {pooled_base / 2:g} needed), "
                   f"not worse on {not_worse} of {len(base)} seeds ({not_worse_needed} needed)")


def seed_failures(folder: Path, name: str, seeds: tuple[int, ...], read=None) -> dict[int, int]:
    """The failures of each of ``seeds`` whose test ``folder/<name>-seed<N>.json`` is there (``read``: how a
    file gives them, a pose test's by default); a folder that is not there is an error, not a rule that waits."""
    if not folder.is_dir():
        raise UserError(f"{folder}: no such folder of tests")
    read = read or failures
    return {s: read(p) for s in seeds if (p := folder / f"{name}-seed{s}.json").is_file()}


def width_taken(wide: dict[int, int], base: dict[int, int]) -> tuple[bool, str]:
    """The width rule on failures per seed (module docstring)."""
    return halved(wide, base, 3)


def failures_rule(columns: tuple[str, str], lever: str, after: dict[int, int], base: dict[int, int]) -> int:
    """The table of failures per seed (``columns``: the baseline's, the lever's) and the rule's verdict on the
    ``lever`` once every seed of both is in (:func:`width_taken`); exit 1 while some are missing."""
    print(f"| seed | {columns[0]} | {columns[1]} |")
    print("|---|---|---|")
    for s in WIDTH_SEEDS:
        print(f"| {s} | {base.get(s, '-')} | {after.get(s, '-')} |")
    if len(after) < len(WIDTH_SEEDS) or len(base) < len(WIDTH_SEEDS):
        print(f"\nnothing decided: {len(after)} of {len(WIDTH_SEEDS)} seeds of {lever} tested")
        return 1
    taken, reason = width_taken(after, base)
    print(f"\n{lever} is {'taken' if taken else 'not taken'}: {reason}")
    return 0


def width_failures(tests: Path) -> tuple[dict[int, int], dict[int, int]]:
    """The width rule's inputs: the 2 x 256 runs' and nmpc-cap10's failures on seeds 10-13 (those tested)."""
    return seed_failures(tests, WIDE, WIDTH_SEEDS), seed_failures(tests, BASE, WIDTH_SEEDS)


def width(tests: Path) -> int:
    wide, base = width_failures(tests)
    return failures_rule(("nmpc-cap10 failures", "2 x 256 failures"), "the 2 x 256 actor", wide, base)


def dagger_failures(path: Path) -> int:
    """The failures of a DAgger protocol's held-out test (the probe's JSON: its ``final`` pose test)."""
    from fmu.files import read_json
    from rlfd.evaluation.pose_test_json import check_pose_test

    data = read_json(path, "DAgger test")
    final = data.get("final") if isinstance(data, dict) else None
    if not isinstance(final, dict):
        raise UserError(f"{path}: no held-out test after the last iteration (\"final\")")
    return failed_poses(check_pose_test(final, f"{path}: final"))


def dagger(runs: Path, tests: Path) -> int:
    after = seed_failures(runs, BASE, WIDTH_SEEDS, read=dagger_failures)
    base = seed_failures(tests, BASE, WIDTH_SEEDS)
    return failures_rule(("nmpc-cap10 failures (1000 SGAC episodes)", "after 700 SGAC + 300 DAgger episodes"),
                         "the DAgger phase", after, base)


WIDE_DAGGER = "nmpc-cap10-actor256x2-dagger"
WIDE_DAGGER_SEEDS = (11, 12, 13)  # seed 10's 2 x 256 actor was probed with DAgger and looked at


def width_dagger_failures(tests: Path) -> dict[str, dict[int, int]]:
    """The width-dagger rule's inputs: nmpc-cap10's, the 2 x 256 runs' and the DAgger runs' failures on seeds 11-13
    (those tested)."""
    return {name: seed_failures(tests, name, WIDE_DAGGER_SEEDS) for name in (BASE, WIDE, WIDE_DAGGER)}


def dagger_verdict(tests: Path, found: dict[str, dict[int, int]]) -> tuple[bool, str | None, list[str]]:
    """The width-dagger rule on its complete runs ``found`` (:func:`width_dagger_failures`): (whether it takes the
    phase; the variant the later stages train, None while the width rule waits; the lines saying why), as the
    module docstring has it."""
    taken, reason = halved(found[WIDE_DAGGER], found[WIDE], 2)
    lines = [f"1. DAgger on the 2 x 256 actor is {'taken' if taken else 'not taken'}: {reason}"]
    wide, base = width_failures(tests)
    if len(wide) < len(WIDTH_SEEDS) or len(base) < len(WIDTH_SEEDS):
        return taken, None, lines + [f"{'2' if taken else '3'}. waits for the width rule (its seeds 10-13)"]
    wide_taken = width_taken(wide, base)[0]
    if not taken:
        return taken, WIDE if wide_taken else BASE, lines + ["3. the width rule's choice stands"]
    if wide_taken:
        return taken, WIDE_DAGGER, lines + ["2. the width rule takes the 2 x 256 actor: the later stages train it with DAgger"]
    on_base, reason = halved(found[WIDE_DAGGER], found[BASE], 2)
    return taken, WIDE_DAGGER if on_base else BASE, lines + [
        f"2. the width rule keeps the 1 x 30 actor; the 2 x 256 actor with DAgger against nmpc-cap10 on seeds 11-13: "
        f"{reason}: the later stages train {'it' if on_base else 'nmpc-cap10'}"]


def width_dagger_complete(found: dict[str, dict[int, int]], show: bool = True) -> bool:
    """Whether every run the width-dagger rule compares has its test in ``found`` (with ``show``, its table and
    what is missing)."""
    complete = all(len(found[n]) == len(WIDE_DAGGER_SEEDS) for n in found)
    if not show:
        return complete
    print("| seed | nmpc-cap10 failures | 2 x 256 failures | 2 x 256 + DAgger failures |")
    print("|---|---|---|---|")
    for s in WIDE_DAGGER_SEEDS:
        print(f"| {s} | {' | '.join(str(found[n].get(s, '-')) for n in (BASE, WIDE, WIDE_DAGGER))} |")
    if not complete:
        print(f"\nnothing decided: {len(found[WIDE_DAGGER])} of {len(WIDE_DAGGER_SEEDS)} seeds of the 2 x 256 actor "
              f"with DAgger tested, {len(found[WIDE])} of the plain 2 x 256 runs")
        return False
    return True


def width_dagger(tests: Path) -> int:
    """The rule of examples/sweeps/harbour-width-dagger.toml (module docstring); exit 1 while it or the width rule waits."""
    found = width_dagger_failures(tests)
    if not width_dagger_complete(found):
        return 1
    taken, choice, lines = dagger_verdict(tests, found)
    print("\n" + "\n".join(lines))
    return 1 if taken and choice is None else 0


def still_water_choice(tests: Path) -> str | None:
    """The variant the still-water report trains, by the width rule and the width-dagger rule together (module
    docstring); None while either has runs missing."""
    found = width_dagger_failures(tests)
    return dagger_verdict(tests, found)[1] if width_dagger_complete(found, show=False) else None


def report(tests: Path) -> int:
    """Both rules' tallies, then the variant of examples/sweeps/harbour-report.toml that trains (its last line,
    ``variant: report-<name>``, is for scripts); exit 1 while a rule waits."""
    width(tests)
    print()
    choice, found = None, width_dagger_failures(tests)
    if width_dagger_complete(found):
        _, choice, lines = dagger_verdict(tests, found)
        print("\n" + "\n".join(lines))
    if choice is None:
        print("\nthe report waits: a rule has runs missing")
        return 1
    print(f"\nthe still-water report seeds 0-9 train {choice}'s settings (examples/sweeps/harbour-report.toml)")
    print(f"variant: {REPORT_PREFIX}{choice}")
    return 0


REPORT_PREFIX = "report-"  # harbour-report.toml's variant of each candidate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="rule", required=True)
    f = sub.add_parser("faster", help="the default MPBE variant (faster-tuning.toml and faster-experts.toml)")
    f.add_argument("--tuning", type=Path, default=ROOT / "docs/results/faster/runs", help="faster-tuning's runs")
    f.add_argument("--experts", type=Path, default=ROOT / "docs/results/faster-experts/runs",
                   help="faster-experts' runs")
    w = sub.add_parser("width", help="the 2 x 256 actor (harbour-width.toml)")
    w.add_argument("--tests", type=Path, default=TESTS, help="the pose tests' JSONs")
    d = sub.add_parser("dagger", help="the DAgger phase (docs/harbour-wide.md)")
    d.add_argument("--dagger", type=Path, required=True, help="the protocol's JSONs, nmpc-cap10-seed<N>.json")
    d.add_argument("--tests", type=Path, default=TESTS, help="the runs' own pose tests")
    wd = sub.add_parser("width-dagger", help="DAgger on the 2 x 256 actor (harbour-width-dagger.toml)")
    wd.add_argument("--tests", type=Path, default=TESTS, help="the pose tests' JSONs")
    r = sub.add_parser("report", help="the variant the still-water report trains (harbour-report.toml)")
    r.add_argument("--tests", type=Path, default=TESTS, help="the pose tests' JSONs")
    args = parser.parse_args(argv)
    try:
        rule = {"faster": lambda: faster(args.tuning, args.experts), "width": lambda: width(args.tests),
                "dagger": lambda: dagger(args.dagger, args.tests), "width-dagger": lambda: width_dagger(args.tests),
                "report": lambda: report(args.tests)}[args.rule]
        return rule()
    except UserError as exc:
        print(f"choice_rules: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
