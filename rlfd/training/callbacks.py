"""Callbacks of :class:`rlfd.training.trainer.Trainer`: what a run does after each episode besides learning.

``berth train`` runs, in this order: :class:`MetricsCSV` (``metrics.csv``), :class:`Evaluation`
(``evaluations.csv`` and actor snapshots), :class:`Checkpoint` (``checkpoints/last.pt``),
:class:`FinalTest` (``final_test.json``), :class:`ProgressBar`, and :class:`TensorBoard` with
``--tensorboard``. A user's own callback is any
object with some of ``on_train_start(trainer)``, ``on_episode_end(trainer, result)`` (return False to
stop) and ``on_train_end(trainer)``; subclass :class:`BaseCallback` for the empty defaults.
"""

from __future__ import annotations

import csv
import io
import os
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from fmu.errors import UserError
from fmu.files import atomic_write, open_in_place, read_text
from fmu.names import shown_text
from rlfd.training.trainer import EpisodeResult, Trainer

METRICS_HEADER = ("episode", "steps", "return", "success", "final_distance", "lambda", "wall_time")
FINAL_TEST = "final_test.json"  # FinalTest's file in the run directory


class BaseCallback:
    """No-op hooks to override."""

    def on_train_start(self, trainer: Trainer) -> None:
        pass

    def on_episode_end(self, trainer: Trainer, result: EpisodeResult) -> bool | None:
        return None

    def on_train_end(self, trainer: Trainer) -> None:
        pass


def due(result: EpisodeResult, trainer: Trainer, every: int) -> bool:
    """Every ``every`` episodes, and after the last one."""
    return result.episode % every == 0 or result.episode == trainer.episodes


class CSVLog(BaseCallback):
    """Appends rows with METRICS_HEADER to ``path`` (header written when the file is new)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._handle: Any = None
        self._writer: Any = None

    def _open(self) -> None:
        new = not self.path.is_file()
        fd = open_in_place(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT)  # never through a link out of the run
        self._handle = os.fdopen(fd, "a", newline="")
        self._writer = csv.writer(self._handle)
        if new:
            self._writer.writerow(METRICS_HEADER)

    def write(self, row: list[Any]) -> None:
        if self._handle is None:
            self._open()
        self._writer.writerow(row)
        self._handle.flush()

    def on_train_end(self, trainer: Trainer) -> None:
        if self._handle is not None:
            try:
                self._handle.close()
            except OSError:  # a full disk: the train loop reports it
                pass
            self._handle = None


class MetricsCSV(CSVLog):
    """One row per training episode: ``metrics.csv``."""

    def on_train_start(self, trainer: Trainer) -> None:
        self._open()

    def on_episode_end(self, trainer: Trainer, result: EpisodeResult) -> None:
        self.write([result.episode, result.total_steps, result.ret, int(result.success), result.final_distance,
                    result.imitation_weight, round(trainer.wall(), 3)])


class Evaluation(CSVLog):
    """Every ``every`` episodes (and after the last), ``episodes`` deterministic test episodes of the
    actor on ``env`` (seeds ``seed + 1000 + i``): a row of means in ``evaluations.csv`` (same header as
    metrics.csv) and, with ``snapshots``, the actor as ``snapshots/actor_epNNNNN.pt``. The last
    result is kept in :attr:`last` for the callbacks after it."""

    def __init__(self, env: Any, path: Path, every: int, episodes: int, seed: int, snapshots: Path | None = None) -> None:
        super().__init__(path)
        self.env, self.every, self.episodes, self.seed, self.snapshots = env, every, episodes, seed, snapshots
        self.last: dict[str, float] | None = None

    def on_episode_end(self, trainer: Trainer, result: EpisodeResult) -> None:
        from rlfd.runs.checkpoint import save_actor
        from rlfd.envs.episode import run_episode

        if not due(result, trainer, self.every):
            return
        eps = [run_episode(self.env, trainer.learner.actor, seed=self.seed + 1000 + i) for i in range(self.episodes)]
        self.last = {"return": float(np.mean([e.ret for e in eps])), "success": float(np.mean([e.success for e in eps])),
                     "final_distance": float(np.mean([e.final_position_error for e in eps]))}
        self.write([result.episode, result.total_steps, self.last["return"], self.last["success"],
                    self.last["final_distance"], trainer.learner.imitation_weight, round(trainer.wall(), 3)])
        if self.snapshots is not None:
            save_actor(self.snapshots / f"actor_ep{result.episode:05d}.pt", trainer.learner.actor)


class FinalTest(BaseCallback):
    """After the last episode, ``final_test.json``: the final test episodes in full (success and
    berthed, errors, the operating limits' record) and, for the learners that consult MPBE, the same
    for MPBE acting alone with the critic, the model and the actor of the end of training ("MPBE
    alone": a fresh expert seeded ``seed + 3``, so the learner's own state is untouched). Slim runs
    keep no checkpoint, so this is stored when training ends; a run killed after its last checkpoint
    writes it when resumed."""

    def __init__(self, env: Any, path: Path, episodes: int, seed: int) -> None:
        self.env, self.path, self.episodes, self.seed = env, Path(path), episodes, seed

    def on_train_start(self, trainer: Trainer) -> None:
        if trainer.episode >= trainer.episodes and not self.path.is_file():
            self.write(trainer)

    def on_episode_end(self, trainer: Trainer, result: EpisodeResult) -> None:
        if result.episode == trainer.episodes:
            self.write(trainer)

    def write(self, trainer: Trainer) -> None:
        import json

        from rlfd.evaluation.evaluate import expert_policy, summarise
        from rlfd.envs.episode import run_episode

        learner = trainer.learner
        seeds = [self.seed + 1000 + i for i in range(self.episodes)]
        report: dict[str, Any] = {"episode": trainer.episode, "seeds": seeds,
                                  "actor": summarise([run_episode(self.env, learner.actor, seed=s) for s in seeds])}
        if learner.mpbe is not None:
            act = expert_policy(learner, self.env, self.seed + 3)
            report["mpbe"] = summarise([run_episode(self.env, act, seed=s) for s in seeds])
        atomic_write(self.path, json.dumps(report, indent=2) + "\n")


class Checkpoint(BaseCallback):
    """``path`` (``checkpoints/last.pt``) every ``every`` episodes and after the last, atomically."""

    def __init__(self, path: Path, every: int, config: dict[str, Any]) -> None:
        self.path, self.every, self.config = Path(path), every, config

    def on_episode_end(self, trainer: Trainer, result: EpisodeResult) -> None:
        from rlfd.runs.checkpoint import save_checkpoint

        if due(result, trainer, self.every):
            save_checkpoint(self.path, {"config": self.config, **trainer.state()})


class ProgressBar(BaseCallback):
    """A tqdm bar over episodes on stderr: return, recent success rate, steps/s, lambda."""

    def __init__(self, desc: str) -> None:
        self.desc = desc
        self.bar: Any = None

    def on_train_start(self, trainer: Trainer) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=trainer.episodes, initial=trainer.episode, desc=self.desc, unit="ep", file=sys.stderr,
                        dynamic_ncols=True)

    def on_episode_end(self, trainer: Trainer, result: EpisodeResult) -> None:
        elapsed = max(1e-9, trainer.wall() - trainer.wall_offset)
        rate = (trainer.total_steps - trainer.steps_at_start) / elapsed
        self.bar.update(1)
        self.bar.set_postfix(ret=f"{result.ret:.1f}", succ=f"{np.mean(trainer.recent):.2f}", sps=f"{rate:.0f}",
                             lam=f"{result.imitation_weight:.2f}")

    def on_train_end(self, trainer: Trainer) -> None:
        if self.bar is not None:
            self.bar.close()


class TensorBoard(BaseCallback):
    """Scalars for TensorBoard in ``log_dir``: per episode ``train/return``, ``train/success``,
    ``train/final_distance``, ``train/lambda``; per evaluation (of an :class:`Evaluation` before it in
    the list) ``eval/return``, ``eval/success``, ``eval/final_distance``. Needs the ``tensorboard`` package."""

    def __init__(self, log_dir: Path, evaluation: Evaluation | None = None) -> None:
        self.log_dir, self.evaluation = Path(log_dir), evaluation
        self.writer: Any = None
        self._seen: dict[str, float] | None = None

    def on_train_start(self, trainer: Trainer) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise UserError("TensorBoard logging needs the tensorboard package: pip install tensorboard") from None
        self.writer = SummaryWriter(log_dir=str(self.log_dir), purge_step=trainer.episode + 1)

    def on_episode_end(self, trainer: Trainer, result: EpisodeResult) -> None:
        n = result.episode
        for name, value in (("return", result.ret), ("success", float(result.success)),
                            ("final_distance", result.final_distance), ("lambda", result.imitation_weight)):
            self.writer.add_scalar(f"train/{name}", value, n)
        last = self.evaluation.last if self.evaluation is not None else None
        if last is not None and last is not self._seen:
            for name, value in last.items():
                self.writer.add_scalar(f"eval/{name}", value, n)
            self._seen = last
        self.writer.flush()

    def on_train_end(self, trainer: Trainer) -> None:
        if self.writer is not None:
            self.writer.close()


def read_rows(path: Path) -> list[list[str]]:
    """The rows of a run's table (``metrics.csv``, ``evaluations.csv``: METRICS_HEADER) after its
    header, none for a missing or empty file (docs/reliability.md, "One reader for a run's tables").

    The table is read as the run writes it (``csv.writer``: ASCII numbers, one line end throughout):
    every line holds seven numbers, the episodes of ``metrics.csv`` are 1, 2, 3, ... and those of
    ``evaluations.csv`` rise. A last line without its line end is a row cut short by a kill or a full
    disk and is left out unless it is whole. Anything else (not UTF-8, another header, a NUL, a BOM or a
    carriage return inside a line, mixed line ends, a blank line, a value that is not a number, an
    episode twice or out of order) is a :class:`DamagedTable` naming the file and the line."""
    return _read_table(path)[0]


def _read_table(path: Path) -> tuple[list[list[str]], tuple[int, int] | None]:
    """:func:`read_rows`'s rows, and the line number and episode of a last line without its line end (a row the
    run was writing when it stopped, kept when whole) where its episode is whole, else None."""
    if not os.path.lexists(path):
        return [], None
    if not path.exists():  # a link to nothing: the run would append through it, outside the run
        raise DamagedTable(f"{path}: is a symbolic link to nothing", "a run's table is a file of its own; remove the link")
    text = read_text(path, "run table (METRICS_HEADER rows)")
    if not text:
        return [], None
    end = "\r\n" if "\r\n" in text[:text.find("\n") + 1] else "\n"  # the header's line end, csv.writer's is \r\n
    *lines, rest = text.split(end)
    header = ",".join(METRICS_HEADER)
    if not lines and header.startswith(rest.removesuffix("\r")):  # a header cut short: no rows yet
        return [], None
    if not lines or lines[0] != header:
        raise DamagedTable(f"{path}: not a table of this run (its header is not {','.join(METRICS_HEADER)})",
                           "move it out of the way")
    consecutive = path.name == "metrics.csv"
    rows: list[list[str]] = []
    for number, line in enumerate(lines[1:], start=2):
        problem = _row_problem(line, rows, consecutive)
        if problem:
            raise _damaged(path, number, problem)
        rows.append(line.split(","))
    tail = rest.removesuffix("\r") if end == "\r\n" else rest  # cut between the \r and the \n
    if tail and _row_problem(tail, rows, consecutive) is None:
        rows.append(tail.split(","))  # whole, only its line end is missing
    elif not _ROW_START.fullmatch(tail):  # a kill cuts a row short, it writes no other bytes
        raise _damaged(path, len(lines) + 1, _row_problem(tail, rows, consecutive) or "not a row")
    episode, comma, _ = tail.partition(",")
    return rows, (len(lines) + 1, int(episode)) if comma and _EPISODE.fullmatch(episode) else None


_EPISODE = re.compile(r"[1-9][0-9]{0,9}")
_NUMBER = re.compile(r"-?(?:[0-9]+(?:\.[0-9]+)?(?:e[-+][0-9]+)?|inf)|nan")  # what str() gives of an int or float
_ROW_START = re.compile(r"[0-9a-z.+-]*(?:,[0-9a-z.+-]*){0,6}")  # the start of a row (the text a kill leaves)
_STRAY = {"\0": "a NUL byte", "\ufeff": "a byte order mark", "\r": "a carriage return",
          "\n": "a line end of another kind (mixed line ends)"}


def _row_problem(line: str, rows: list[list[str]], consecutive: bool) -> str | None:
    """Why ``line`` is not the row after ``rows`` (episodes 1, 2, 3, ... when ``consecutive``, else rising), or None."""
    stray = next((what for char, what in _STRAY.items() if char in line), None)
    if stray:
        return f"{stray} in the row"
    if not line:
        return "a blank line"
    values = line.split(",")
    if len(values) != len(METRICS_HEADER):
        return f"{len(values)} values, the header names {len(METRICS_HEADER)}"
    if not _EPISODE.fullmatch(values[0]) or not values[1].isascii() or not values[1].isdigit():
        return f"the episode and the steps must be whole numbers, got {shown_text(values[0])[:20]!r}, {shown_text(values[1])[:20]!r}"
    bad = next((v for v in values[2:] if not _NUMBER.fullmatch(v)), None)
    if bad is not None:
        return f"{shown_text(bad)[:20]!r} is not a number"
    episode, last = int(values[0]), int(rows[-1][0]) if rows else 0
    if (episode != last + 1) if consecutive else (episode <= last):
        return f"episode {episode} after episode {last} (the episodes must {'follow one another' if consecutive else 'rise'})"
    return None


class DamagedTable(UserError):
    """A run's table that is not as the run wrote it: ``problem`` says where and what, the message adds ``advice``."""

    def __init__(self, problem: str, advice: str) -> None:
        super().__init__(f"{problem} ({advice})")
        self.problem = problem


def _damaged(path: Path, line: int, problem: str) -> DamagedTable:
    return DamagedTable(f"{path}: line {line}: {problem}", "a damaged table: repair or remove that line, or move the file away")


def rows_up_to(path: Path, episodes: int, reach: int = 0) -> list[list[str]] | None:
    """The complete rows of ``path`` up to ``episodes``, the checkpoint's (later ones were written after the
    checkpoint a run resumes from); None when there is no file and ``reach`` is 0. The rows up to the
    checkpoint were whole when it was written, so the table is damaged too (:class:`DamagedTable`) when one of
    them has no line end (only a row after it may be cut short) or when they end before episode ``reach`` (or
    there is no file)."""
    exists = os.path.lexists(path)
    if not exists and not reach:
        return None
    rows, open_row = _read_table(path)
    kept = [r for r in rows if int(r[0]) <= episodes]
    last = int(kept[-1][0]) if kept else 0
    before = f"before the checkpoint of episode {episodes}"
    if open_row is not None and open_row[1] <= episodes:
        problem = f"cut short: line {open_row[0]} (episode {open_row[1]}) has no line end, though it was written whole {before}"
    elif last < reach:
        problem = f"{f'cut short: its rows end at episode {last}, though they' if exists else 'missing, though its rows'} reached episode {reach} {before}"
    else:
        return kept
    raise DamagedTable(f"{path}: {problem}", "restore it from a copy, or train the run afresh")


def write_rows(path: Path, rows: list[list[str]] | None) -> None:
    """``rows`` under METRICS_HEADER as ``path``, atomically (nothing for None: no file to cut back)."""
    if rows is None:
        return
    lines = io.StringIO()
    csv.writer(lines).writerows([list(METRICS_HEADER)] + rows)
    atomic_write(path, lines.getvalue())


def keep_rows(path: Path, episodes: int) -> None:
    """Keep the complete rows of ``path`` up to ``episodes`` (:func:`rows_up_to`); atomic."""
    write_rows(path, rows_up_to(path, episodes))
