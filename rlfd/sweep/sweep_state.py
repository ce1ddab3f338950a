"""The state of a sweep's runs on disk: finished, running (its lock is held), failed (with the
recorded reason), interrupted or missing; and the failure records under ``DIR/.sweep`` (docs/scaling.md).

This module imports neither torch nor Ray: ``berth sweep --status`` is cheap.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

from fmu.errors import UserError
from fmu.files import DirectoryLock, atomic_write
from rlfd.sweep.sweep import STATE_DIR, Run, Sweep


def _complete_rows(path: Path) -> list[list[str]]:
    try:
        with path.open(newline="") as handle:
            rows = list(csv.reader(handle))
    except (OSError, csv.Error, UnicodeDecodeError):
        return []
    if not rows:
        return []
    width = len(rows[0])
    good = []
    for row in rows[1:]:
        if len(row) != width:
            break
        try:
            int(row[0])
        except ValueError:
            break
        good.append(row)
    return good


def episodes_done(run_dir: Path) -> int:
    return len(_complete_rows(run_dir / "metrics.csv"))


def finished(run_dir: str | os.PathLike, episodes: int) -> bool:
    """All ``episodes`` rows in ``metrics.csv`` and the final evaluation in ``evaluations.csv``,
    whether or not the run keeps ``checkpoints/last.pt`` (slim shipped runs count)."""
    run_dir = Path(run_dir)
    if episodes_done(run_dir) != episodes:
        return False
    evals = _complete_rows(run_dir / "evaluations.csv")
    return bool(evals) and int(evals[-1][0]) == episodes


def config_conflict(run_dir: Path, run: Run) -> str | None:
    """Why ``run_dir/config.json`` is not this run's (the sweep file changed since), or None."""
    from rlfd.config import TrainConfig, check_harbor

    path = run_dir / "config.json"
    if not path.is_file():
        return None
    try:
        config = TrainConfig.load(path)
        saved, mine = config.to_dict(), run.config().to_dict()
        differ = [k for k in mine if k != "episodes" and saved.get(k) != mine[k]]
        if differ:
            return f"{path}: differs from the sweep in {', '.join(differ)} (the sweep file changed? move the run away)"
        check_harbor(path, config)  # the same harbour file, edited since the run started
    except UserError as exc:
        return str(exc)
    return None


def failure_path(out: str | os.PathLike, run: Run) -> Path:
    return Path(out) / STATE_DIR / "failures" / f"{run.run_dir}.txt"


def log_path(out: str | os.PathLike, run: Run) -> Path:
    return Path(out) / STATE_DIR / "logs" / f"{run.run_dir}.log"


def record_failure(out: str | os.PathLike, run: Run, reason: str, details: str = "") -> None:
    """Keep why ``run`` failed: the first line is the reason ``--status`` shows."""
    path = failure_path(out, run)
    path.parent.mkdir(parents=True, exist_ok=True)
    line = " ".join(reason.split()) or "failed"
    atomic_write(path, line + "\n" + (details.rstrip() + "\n" if details else ""), fsync=False)


def clear_failure(out: str | os.PathLike, run: Run) -> None:
    failure_path(out, run).unlink(missing_ok=True)


def failure_reason(out: str | os.PathLike, run: Run) -> str | None:
    try:
        return failure_path(out, run).read_text(errors="replace").splitlines()[0]
    except (OSError, IndexError):
        return None


def is_locked(run_dir: Path) -> bool:
    """A run whose directory lock is held by a live process (nothing is written to ask)."""
    return DirectoryLock(run_dir).held()


def run_state(out: str | os.PathLike, run: Run) -> tuple[str, str]:
    """(status, detail) of one run: done, running, failed, interrupted or missing."""
    run_dir = Path(out) / run.run_dir
    if is_locked(run_dir):
        return "running", f"{episodes_done(run_dir)}/{run.episodes} episodes"
    if finished(run_dir, run.episodes):
        conflict = config_conflict(run_dir, run)
        return ("failed", conflict) if conflict else ("done", "")
    reason = failure_reason(out, run)
    if reason is not None:
        return "failed", reason
    if run_dir.is_dir() and any(e.name != DirectoryLock.NAME for e in run_dir.iterdir()):
        checkpoint = " (no checkpoint: starts again)" if not (run_dir / "checkpoints" / "last.pt").is_file() else ""
        return "interrupted", f"{episodes_done(run_dir)}/{run.episodes} episodes{checkpoint}"
    return "missing", ""


def status_rows(sweep: Sweep, out: str | os.PathLike) -> list[tuple[Run, str, str]]:
    return [(run, *run_state(out, run)) for run in sweep.runs]


def status_table(sweep: Sweep, out: str | os.PathLike) -> str:
    """The markdown table of ``--status``, with a count of each status below it."""
    rows = status_rows(sweep, out)
    lines = ["| run | variant | algo | case | seed | episodes | status | detail |", "|---|---|---|---|---|---|---|---|"]
    for run, status, detail in rows:
        lines.append(f"| {run.run_dir} | {run.variant} | {run.algo} | {run.case} | {run.seed} | {run.episodes} "
                     f"| {status} | {detail.replace('|', '/')} |")
    counts = {s: sum(1 for _, st, _ in rows if st == s) for s in ("done", "running", "failed", "interrupted", "missing")}
    lines += ["", f"{len(rows)} runs: " + ", ".join(f"{n} {s}" for s, n in counts.items())]
    return "\n".join(lines)
