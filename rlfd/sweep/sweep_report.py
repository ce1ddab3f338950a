"""The results page of a sweep: tables (per start case), learning curves and the paper's claims
from its runs' files.

Reads only ``metrics.csv``, ``evaluations.csv``, ``final_test.json`` and ``config.json`` of each run
directory, so the slim shipped runs of ``docs/results/runs/`` rebuild ``docs/results.md``
(tests/test_results_docs.py). ``berth sweep FILE --report DIR --out PAGE.md`` and
``scripts/run_results.py`` both write it.

Runs with ``final_test.json`` (made since the operating limits entered the task) get the full table:
success (limits included) and berthed with Wilson 95 % intervals over seeds, errors, the largest yaw
rate, and a row for MPBE acting alone at the end of training. Older runs keep the table they were
published with (their ``success`` is berthing alone).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import shlex
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from fmu.errors import UserError
from fmu.files import atomic_outputs, check_not_an_input, new_folder, read_json, read_text
from fmu.names import bounded_name, shown_text
from fmu.parsing import finite_float
from rlfd.evaluation.stats import TOLERANCE, WINDOW, convergence_episode, flips_after, mean_sd, moving_mean, proportion, worst_drawdown
from rlfd.evaluation.time_to_controller import Milestone
from rlfd.sweep.time_report import milestones, time_table

LAST_EVALS = 4  # success and distance are also reported over the last few evaluation checkpoints


@dataclass
class Entry:
    """One run of a report: its row label, grid position and the command that trains it."""

    label: str
    algo: str
    case: int
    seed: int
    episodes: int
    backend: str
    run_dir: Path
    cmd: list[str] = field(default_factory=list)
    variant: str = ""
    starts: str = "case"  # where its episodes start: its case, or poses drawn from the approach region

    def command(self, resume: bool = False) -> list[str]:
        return list(self.cmd)

    def done_episodes(self) -> int:
        from rlfd.sweep.sweep_state import episodes_done

        return episodes_done(self.run_dir)


def entries(sweep, runs_dir: str | Path) -> list[Entry]:
    """The report entries of a sweep's runs below ``runs_dir``."""
    runs_dir = Path(runs_dir)
    return [Entry(r.label, r.algo, r.case, r.seed, r.episodes, r.backend, runs_dir / r.run_dir,
                  r.command(runs_dir), r.variant, r.settings.get("starts", "case")) for r in sweep.runs]


METRICS_COLUMNS = ("episode", "steps", "return", "success", "wall_time")  # what the page reads of metrics.csv
EVALUATIONS_COLUMNS = ("episode", "return", "success", "final_distance", "lambda", "wall_time")  # and of evaluations.csv
FINAL_FIELDS = ("success_rate", "berthed_rate", "final_position_error", "final_heading_error", "max_yaw_rate",
                "mean_return")  # what it reads of each result of final_test.json


def read_csv(path: Path, columns: tuple[str, ...] = ()) -> list[dict[str, float]]:
    """A run's CSV as rows of numbers ([] when there is none). A damaged file (not UTF-8, a row of
    another width, a value that is not a number, one of ``columns`` missing) is one UserError naming
    the file and the line (docs/reliability.md)."""
    if not path.is_file():
        return []
    reader = csv.reader(io.StringIO(read_text(path, "run's CSV file"), newline=""))
    try:
        header = next(reader, None)
        if header is None:
            return []
        missing = [c for c in columns if c not in header]
        if missing:
            raise UserError(f"{path}: no column {missing[0]!r} in the header (expected {', '.join(columns)})")
        rows = []
        for row in reader:
            if not row:  # a blank line, as csv.DictReader skips it
                continue
            if len(row) != len(header):
                raise UserError(f"{path}: line {reader.line_num}: {len(row)} values, the header names {len(header)}")
            rows.append({k: _number(v, path, reader.line_num, k) for k, v in zip(header, row)})
    except csv.Error as exc:
        raise UserError(f"{path}: line {reader.line_num}: not a CSV row ({exc})") from None
    return rows


def _number(text: str, path: Path, line: int, column: str) -> float:
    """A finite number: training writes nothing else, and the page's means, moving means and axis
    limits have no answer for NaN or infinity (an ``inf`` return failed matplotlib's ylim, a
    ``nan`` test episode its int())."""
    return finite_float(text, f"{path}: line {line}: {column}", shown=20)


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
    tests: list[tuple[float, float]] = field(default_factory=list)  # (episode, success) of every evaluation
    late_train_success: float = float("nan")  # success over the last WINDOW training episodes (its behaviour policy)
    final: dict | None = None  # final_test.json's "actor": the final test in full
    expert: dict | None = None  # final_test.json's "mpbe": MPBE alone at the end of training
    first_success: Milestone | None = None  # the first successful test (rlfd.evaluation.time_to_controller)
    holds_from: Milestone | None = None  # the first test a streak of 3 successes in 4 tests starts at
    test_interval: int = 0  # episodes between tests


def summarise(run_dir: Path) -> RunSummary | None:
    metrics = read_csv(run_dir / "metrics.csv", METRICS_COLUMNS)
    evals = read_csv(run_dir / "evaluations.csv", EVALUATIONS_COLUMNS)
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
        tests=[(e["episode"], e["success"]) for e in evals],
        late_train_success=statistics.fmean(m["success"] for m in metrics[-WINDOW:]),
        **final_test(run_dir),
        **milestones(evals),
    )


def final_test(run_dir: Path) -> dict:
    """``final`` and ``expert`` of a run's ``final_test.json`` (rlfd.training.callbacks.FinalTest), if it has one."""
    from rlfd.training.callbacks import FINAL_TEST

    path = run_dir / FINAL_TEST
    if not path.is_file():
        return {}
    data = read_json(path, "final test file")
    if not isinstance(data, dict):
        raise UserError(f"{path}: must be a JSON object, got {type(data).__name__}")
    for key in ("actor", "mpbe"):
        result = data.get(key)
        if result is None:
            continue
        if not isinstance(result, dict):
            raise UserError(f"{path}: {key}: must be an object, got {type(result).__name__}")
        for name in FINAL_FIELDS:
            value = result.get(name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise UserError(f"{path}: {key}.{name}: must be a number, got {type(value).__name__}")
    return {"final": data.get("actor"), "expert": data.get("mpbe")}


def table(groups: dict[str, list[RunSummary]], title: str) -> list[str]:
    """The case's table: the full one when every run has its final test, else the pre-limits one."""
    runs = [r for group in groups.values() for r in group]
    if all(r.final is not None for r in runs):
        return limits_table(groups, title)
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


def limits_table(groups: dict[str, list[RunSummary]], title: str) -> list[str]:
    """Success (limits included) and berthed over seeds with Wilson intervals, the late tests, the
    final errors and the largest yaw rate of the final test; MPBE alone below each learner that has it."""
    lines = [f"### {title}", "",
             "| | runs | success [95 % CI] | berthed [95 % CI] | success over last "
             f"{LAST_EVALS} tests | final position error (m) | final heading error (deg) | max yaw rate (deg/s) "
             "| training max return | test return | lambda |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]

    def row(label: str, runs: list[RunSummary], results: list[dict], late: str, train: str, lam: str) -> str:
        n = len(results)
        return (f"| {label} | {n} | {proportion(sum(r['success_rate'] for r in results), n)} "
                f"| {proportion(sum(r['berthed_rate'] for r in results), n)} | {late} "
                f"| {mean_sd([r['final_position_error'] for r in results])} "
                f"| {mean_sd([math.degrees(r['final_heading_error']) for r in results], 1)} "
                f"| {max(r['max_yaw_rate'] for r in results):.1f} | {train} "
                f"| {mean_sd([r['mean_return'] for r in results], 1)} | {lam} |")

    for label, runs in groups.items():
        if not runs:
            continue
        lam = mean_sd([r.lam for r in runs]) if any(r.lam for r in runs) else "-"  # TD3 has no dual variable
        lines.append(row(label, runs, [r.final for r in runs if r.final], mean_sd([r.late_success for r in runs]),
                         mean_sd([r.train_max for r in runs], 1), lam))
        experts = [r.expert for r in runs if r.expert]
        if experts:
            lines.append(row(f"MPBE alone, end of {label}", runs, experts, "-", "-", "-"))
    missing = [label for label, runs in groups.items() if not runs]
    return lines + ([""] + [f"*No finished run yet: {', '.join(missing)}.*"] if missing else []) + [""]


# ---------------------------------------------------------------- the paper's claims, by stated rules


PAPER_TEST_ORDER = ("sgac", "td3", "mpddpg-smbc", "mpddpg")  # Table 1, testing performance
CLAIM_VARIANTS = ("paper", "paper-mpddpg", "td3-2000")  # the results sweep's variants the claims are judged on

def mean_curve(runs: list[RunSummary]) -> list[float]:
    """The seed-mean training return per episode over the episodes every run has."""
    n = min(len(r.curve) for r in runs)
    return [statistics.fmean(r.curve[i][1] for r in runs) for i in range(n)]


def claims(by_algo: dict[tuple[str, int, int], list[RunSummary]]) -> list[str]:
    """The paper's claims, each judged by the rule written beside it: (algo, case, episodes) -> runs."""
    from rlfd.sweep.sweep import NAMES

    def runs(algo: str, case: int = 1, episodes: int = 700) -> list[RunSummary]:
        return by_algo.get((algo, case, episodes), [])

    rows: list[tuple[str, str, str, str]] = []
    # Table 1: the order of the test returns on case 1
    means = {a: statistics.fmean(r.test_return for r in runs(a)) for a in PAPER_TEST_ORDER if runs(a)}
    if len(means) == len(PAPER_TEST_ORDER):
        order = tuple(sorted(means, key=means.get, reverse=True))
        verdict = "reproduced" if order == PAPER_TEST_ORDER else "partly" if order[0] == "sgac" else "not"
        rows.append(("Table 1: at test SGAC > TD3 > MP-DDPG SM & BC > MP-DDPG plain (case 1)",
                     "order of the mean test return over seeds",
                     " > ".join(f"{NAMES[a]} {means[a]:.0f}" for a in order), verdict))
    # Fig. 12: SGAC improves almost monotonically
    cases = [c for c in (1, 2, 3) if runs("sgac", c)]
    if cases:
        falls = {c: worst_drawdown(mean_curve(runs("sgac", c))) for c in cases}
        good = [c for c in cases if falls[c] <= TOLERANCE]
        verdict = "reproduced" if len(good) == len(cases) else "partly" if good else "not"
        rows.append(("Fig. 12: SGAC's learning improves almost monotonically",
                     f"the seed mean's {WINDOW}-episode moving mean never falls more than {TOLERANCE:.0%} of its range "
                     "below its running maximum", ", ".join(f"case {c}: {falls[c]:.0%}" for c in cases), verdict))
    # Fig. 13: plain MP-DDPG's expert converges after about 150 episodes
    if runs("mpddpg"):
        curve = mean_curve(runs("mpddpg"))
        episode = convergence_episode(curve)
        berths = statistics.fmean(r.late_train_success for r in runs("mpddpg"))  # the expert acts in training
        verdict = ("not measured" if episode is None else "not" if berths < 0.5
                   else "reproduced" if episode <= 200 else "partly" if episode <= 350 else "not")
        rows.append(("Fig. 13: plain MP-DDPG's expert converges after about 150 episodes (case 1)",
                     f"first episode after which the seed mean's {WINDOW}-episode moving mean of the training return stays "
                     f"within {TOLERANCE:.0%} of the curve's range of its final value; reproduced at <= 200, partly at <= 350, "
                     f"and not if the expert berths in fewer than half of its last {WINDOW} training episodes (a converged "
                     "failure is no convergence)",
                     f"episode {episode}, at a moving-mean return of {moving_mean(curve)[-1]:.0f}; the expert berths in "
                     f"{berths:.0%} of its last {WINDOW} training episodes", verdict))
        expert = [r for r in runs("mpddpg") if r.expert and r.final]
        if expert:
            agent = sum(r.final["success_rate"] for r in expert)
            mpbe = sum(r.expert["success_rate"] for r in expert)
            rows.append(("MP-DDPG plain: the agent tests at less than half its expert (case 1)",
                         "successes of the actor over seeds against those of MPBE alone at the end of training",
                         f"actor {agent:.0f}/{len(expert)}, MPBE alone {mpbe:.0f}/{len(expert)}",
                         "reproduced" if agent < 0.5 * mpbe else "not"))
    # Fig. 15: TD3 still oscillates after 1500 of 2000 episodes
    long = runs("td3", 1, 2000)
    if long:
        flipping = [flips_after(r.tests, 1500) for r in long]
        moving = sum(f > 0 for f in flipping)
        verdict = "reproduced" if moving * 2 > len(long) else "partly" if moving else "not"
        rows.append(("Fig. 15: TD3's learning oscillates even after 1500 of 2000 episodes",
                     "seeds whose test success changes between evaluations after episode 1500 (a majority: reproduced)",
                     f"{moving}/{len(long)} seeds", verdict))
    # Fig. 5: SGAC berths from all three cases
    if len(cases) == 3 and all(r.final for c in cases for r in runs("sgac", c)):
        wins = {c: sum(r.final["success_rate"] for r in runs("sgac", c)) for c in cases}
        sizes = {c: len(runs("sgac", c)) for c in cases}
        verdict = ("reproduced" if all(wins[c] >= 0.9 * sizes[c] for c in cases)
                   else "partly" if all(wins[c] > 0 for c in cases) else "not")
        rows.append(("Fig. 5: SGAC berths from all three cases (within the operating limits)",
                     "success in the final test in at least 9 of 10 seeds on each case (partly: some seed on each)",
                     ", ".join(f"case {c}: {wins[c]:.0f}/{sizes[c]}" for c in cases), verdict))
    if not rows:
        return []
    return ["## The paper's claims", "", "| claim | rule | measured | verdict |", "|---|---|---|---|",
            *(f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows), "",
            "The figures that show them: the learning-curve panels of each case above (Figs. 12-15: one panel "
            "per learner, the mean over seeds with a band of one standard deviation; TD3 for 2000 episodes in a "
            "panel of its own), and Fig. 5 for the berthing from each case.", ""]


def plot_curves(groups: dict[str, list[RunSummary]], path: Path, title: str, window: int = 20) -> None:
    """Figs. 12-15: one panel per row of the table, the seed mean of the ``window``-episode moving
    mean of the training return, and a band of one standard deviation over seeds; a PNG written to
    ``path`` whatever its name (the report hands it a temporary). Nothing without a finished run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    filled = {label: runs for label, runs in groups.items() if runs}
    if not filled:
        return
    columns = min(2, len(filled))
    rows_ = math.ceil(len(filled) / columns)
    fig, axes = plt.subplots(rows_, columns, figsize=(5.2 * columns, 3.2 * rows_), sharey=True, squeeze=False)
    for ax in axes.ravel()[len(filled):]:
        ax.set_visible(False)
    for i, (ax, (label, runs)) in enumerate(zip(axes.ravel(), filled.items())):
        n = min(len(r.curve) for r in runs)
        returns = np.array([[c[1] for c in r.curve[:n]] for r in runs])
        kernel = np.ones(window) / window
        smooth = np.array([np.convolve(row, kernel, mode="valid") for row in returns]) if n >= window else returns
        x = np.arange(smooth.shape[1]) + (window if n >= window else 1)
        mean, sd = smooth.mean(0), smooth.std(0)
        ax.plot(x, mean, color=f"C{i}", lw=1.3)
        ax.fill_between(x, mean - sd, mean + sd, color=f"C{i}", alpha=0.25, lw=0)
        ax.set_title(f"{label} ({len(runs)} seeds)", fontsize=9)
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
    top = max(float(np.max(line.get_ydata())) for ax in axes.ravel()[:len(filled)] for line in ax.get_lines())
    axes[0, 0].set_ylim(-1500, top + 0.05 * (top + 1500))  # shared by every panel, set once all are drawn
    for ax in axes[:, 0]:
        ax.set_ylabel(f"training return ({window}-episode mean)")
    fig.suptitle(f"{title}: mean over seeds, band = 1 sd", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def provenance(jobs: list[Entry], with_limits: bool = True) -> list[str]:
    import platform

    import torch

    configs = []
    for job in jobs:
        config = job.run_dir / "config.json"
        if config.is_file():
            configs.append(read_json(config, "run configuration"))
            if not isinstance(configs[-1], dict):
                raise UserError(f"{config}: must be a JSON object, got {type(configs[-1]).__name__}")
    cfg = configs[0] if configs else {}
    intervals = sorted({c.get("eval_every", 50) for c in configs} or {50})
    return ["## How these numbers were made", "",
            f"Machine: {platform.machine()}, {platform.python_version()}, torch {torch.__version__}, one torch thread per run.",
            "Every run is one `berth train` command (below); `metrics.csv` holds one row per training episode, "
            f"`evaluations.csv` one row per test of the deterministic actor ({_every(intervals)} and at the end)"
            + (", `final_test.json` the final test in full and MPBE acting alone with the critic and model of the end "
               "of training. Success includes the operating limits; berthed does not. Intervals are Wilson's 95 % "
               "score intervals over seeds. " if with_limits else
               ". These runs were made before the operating limits entered the task: their success is berthing "
               "alone. ") +
            "'test' = the final evaluation; 'last tests' = the last evaluation checkpoints (success can flip "
            "between checkpoints, docs/conventions.md §7). Mean ± standard deviation over seeds.", "",
            "Defaults of the runs (config.json of the first run): ", "", "```json", json.dumps(cfg, indent=1), "```", "",
            "Commands:", "", "```"] + [shlex.join(j.command(False)) for j in jobs] + ["```", ""]


def _every(intervals: list[int]) -> str:
    """The runs' test interval (their ``eval_every``): ``every 50 episodes``, or several as each run has its own."""
    if intervals == [1]:
        return "every episode"
    if len(intervals) == 1:
        return f"every {intervals[0]} episodes"
    return f"every {', '.join(map(str, intervals[:-1]))} or {intervals[-1]} episodes by each run's `eval_every`,"


def _page_target(out: Path) -> None:
    """Refuse an output page that cannot be one (before any file is read or written)."""
    if out.is_dir():
        raise UserError(f"{out}: is a directory, expected the page's file (PAGE.md)", field="out")
    if out.exists() and not os.access(out, os.W_OK):
        raise UserError(f"{out}: is read-only", field="out")


RUN_FILES = ("metrics.csv", "evaluations.csv", "final_test.json", "config.json")  # what the page reads of a run


def report(jobs: list[Entry], out: Path, title: str, per_case: bool, notes: Path | None = None,
           generator: str = "`scripts/run_results.py`", sources: Sequence[Path] = ()) -> Path:
    """Write the results page ``out`` and its figures (``out.parent/figures``); returns ``out``.

    All or nothing (docs/reliability.md): every run's files are read and every figure and the page
    are complete in temporaries before any is renamed over its file; a damaged file or a full disk
    is one UserError and leaves the old page and figures. A page that would replace a file it is
    made from (``sources``: the sweep file; the notes, a run's files) is refused first."""
    out = Path(out)
    _page_target(out)
    check_not_an_input(out, [*sources, *([notes] if notes is not None else []),
                             *(job.run_dir / name for job in jobs for name in RUN_FILES)], field="out")
    notes_text = read_text(notes, "notes file").strip() if notes is not None else None
    try:
        with new_folder(out.parent), contextlib.ExitStack() as folders, atomic_outputs() as stage:
            lines = _page(jobs, out, title, per_case, notes_text, generator, folders, stage)
            stage(out).write_text(shown_text("\n".join(lines) + "\n"))  # a folder name that is not UTF-8 shows as U+FFFD
    except OSError as exc:
        raise UserError(f"{out}: cannot write the results page ({exc.strerror or exc})", field="out") from None
    return out


def _page(jobs: list[Entry], out: Path, title: str, per_case: bool, notes: str | None, generator: str,
          folders: contextlib.ExitStack, stage: Callable[[Path], Path]) -> list[str]:
    """The page's lines; its figures are drawn into temporaries of ``stage`` (``fmu.files.atomic_outputs``),
    their folder made in ``folders`` (removed again when the page fails)."""
    lines = [f"# {title}", "", f"Generated by {generator} from the measured metrics of the runs below.", ""]
    banner_at = len(lines)  # where the "N of M runs finished" line goes, above the notes
    if notes is not None:  # hand-written findings survive regeneration
        lines += [notes, ""]
    figures = out.parent / "figures"
    keys = sorted({j.case for j in jobs}) if per_case else [None]
    by_algo: dict[tuple[str, int, int], list[RunSummary]] = {}
    complete = True  # every finished run has its final test: the claims can be judged
    finished = 0
    for case in keys:
        chosen = [j for j in jobs if case is None or j.case == case]
        groups: dict[str, list[RunSummary]] = {}
        for job in chosen:
            groups.setdefault(job.label, [])
            summary = summarise(job.run_dir)
            if summary is not None and job.done_episodes() >= job.episodes:
                groups[job.label].append(summary)
                finished += 1
                if job.variant in CLAIM_VARIANTS:
                    by_algo.setdefault((job.algo, job.case, job.episodes), []).append(summary)
                complete &= summary.final is not None
        where = "the approach region" if all(j.starts == "approach" for j in chosen) else f"case {chosen[0].case}"
        name = where if case is not None else f"{where}, {chosen[0].algo}"
        episodes = sorted({j.episodes for j in chosen})
        lines += table(groups, f"{name} ({'/'.join(map(str, episodes))} episodes, backend {chosen[0].backend})")
        if any(groups.values()):
            lines += time_table(groups, name)
        figure = figures / bounded_name(out.stem, f"_{'case' + str(case) if case is not None else 'curves'}.png")
        if any(groups.values()):  # plot_curves draws nothing without a finished run
            if not figures.is_dir():
                folders.enter_context(new_folder(figures))
            plot_curves(groups, stage(figure), name)
            lines += [f"![learning curves, {name}](figures/{figure.name})", ""]  # no figure, no link
    if 0 < finished < len(jobs):
        lines[banner_at:banner_at] = [f"**{finished} of {len(jobs)} runs of the sweep are finished.** A row counts "
                                      "the runs it names; the claims below are judged on the finished runs only.", ""]
    if complete and by_algo:
        lines += claims(by_algo)
    return lines + provenance(jobs, with_limits=complete)
