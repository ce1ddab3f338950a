"""``berth train`` as a function: a learner trained into a run directory, resumable.

The loop itself is :class:`rlfd.training.trainer.Trainer`; this module owns the run directory around it
(docs/reliability.md): ``config.json``, ``metrics.csv`` (one row per training episode),
``evaluations.csv`` (one row per evaluation, same header: return/success/final_distance are the
test episodes' means), ``checkpoints/last.pt`` and ``checkpoints/actor_epNNNNN.pt`` at evaluations,
written by the callbacks of ``rlfd.training.callbacks``; ``provenance.json`` (``rlfd.runs.provenance``: the machine
and versions of each start and resume); the directory's lock; and resume. Every mistake
(config, harbor, case, the run directory, a resume that does not fit) is refused before the run
directory is created or its ``config.json`` rewritten.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
from pathlib import Path
from typing import Any

from fmu.errors import UserError, note
from fmu.files import DirectoryLock, check_no_link_inside, make_folder, remove_stale_temporaries
from fmu.names import bounded_name
from rlfd.algos import make_learner
from rlfd.training.callbacks import (
    FINAL_TEST,
    METRICS_HEADER,
    Checkpoint,
    DamagedTable,
    Evaluation,
    FinalTest,
    MetricsCSV,
    ProgressBar,
    TensorBoard,
    rows_up_to,
    write_rows,
)
from rlfd.runs.checkpoint import (LAST, check_actor_widths, check_not_inside_a_run, check_trained_config, has_checkpoint,
                                  load_checkpoint, shown_settings)
from rlfd.config import TrainConfig, check_harbor, harbor_digest, recorded_harbor_digest
from rlfd.mpbe.dynamics import KnownModel
from rlfd.envs.factory import make_env
from rlfd.mpbe.mpbe import harbor_rule
from rlfd.runs.faults import check_fault_hook
from rlfd.runs.provenance import record_start
from rlfd.training.fork import Fork, check_fork, write_fork
from rlfd.training.trainer import Trainer, seeded

__all__ = ["METRICS_HEADER", "check_run_dir", "resume_config", "train"]

RUN_FILES = ("metrics.csv", "evaluations.csv")


def _is_empty_dir(run_dir: Path) -> bool:
    """No entries but the lock file (fmu.files.DirectoryLock), which a dead run may leave behind."""
    return all(entry.name == DirectoryLock.NAME for entry in run_dir.iterdir())


def check_run_dir(run_dir: Path, cfg: TrainConfig, resume: bool) -> tuple[TrainConfig, bool]:
    """Refuse a bad run directory or resume without writing anything.

    Returns the config to run and whether the run starts from episode 0: a fresh run, or a resumed
    one that died before its first checkpoint (it has its ``config.json`` but no ``last.pt``).
    """
    if run_dir.exists() and not run_dir.is_dir():
        raise UserError(f"{run_dir}: exists and is not a directory", field="out")
    if not resume:
        check_not_inside_a_run(run_dir, "train", field="out")
        if run_dir.exists() and not _is_empty_dir(run_dir):
            raise UserError(f"{run_dir}: exists and is not empty (resume it, or train into a new run directory)", field="out")
        return cfg, True
    check_no_link_inside(run_dir / "checkpoints", [run_dir], field="resume")  # its snapshots would go where it points
    config_path = run_dir / "config.json"
    if not config_path.is_file():
        raise UserError(f"{config_path} does not exist (nothing to resume; start the run afresh)", field="resume")
    saved = TrainConfig.load(config_path)
    differ = cfg.differing(saved)  # another learner's run (--algo sgac on a td3 run) differs in its settings
    if differ:
        shown = shown_settings(differ, cfg, saved, ("given", "the run's"))
        raise UserError(f"{config_path} differs in {shown}; resume with the run's own settings", field="resume")
    check_harbor(config_path, saved, field="harbor")  # the same path, another harbour: refused, never mixed
    saved.episodes = cfg.episodes  # resuming may extend a run (never shorten it: checked against the checkpoint)
    return saved, not has_checkpoint(run_dir / LAST)


def resume_config(run_dir: Path, episodes: int, overrides: dict[str, Any]) -> TrainConfig:
    """The config saved in ``run_dir`` for a resume (or a fork of it): ``episodes`` may extend the run; every
    setting in ``overrides`` must agree with the saved one (``check_run_dir`` and ``rlfd.training.fork.check_fork``
    name those that do not); a harbour given by another name of the run's (:func:`fmu.harbor.harbor.same_harbor`)
    keeps the run's."""
    from fmu.harbor.harbor import same_harbor

    saved = TrainConfig.load(Path(run_dir) / "config.json").to_dict()
    given = {k: v for k, v in overrides.items() if k != "harbor" or not same_harbor(v, saved["harbor"])}
    return TrainConfig.from_dict({**saved, **given, "episodes": episodes}, str(Path(run_dir) / "config.json"))


def write_run_dir(run_dir: Path, cfg: TrainConfig, from_scratch: bool) -> None:
    """Write ``config.json`` (with the digest of the harbour a run starting at episode 0 starts in; a resumed
    run keeps what it records, none for a run from before the digest) and, for a run starting at episode 0,
    clear what a run that died before its first checkpoint left (its rows and snapshots would otherwise be doubled)."""
    config_path = run_dir / "config.json"
    digest = harbor_digest(cfg.harbor) if from_scratch else recorded_harbor_digest(config_path)
    try:
        (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        for folder in (run_dir, run_dir / "checkpoints"):  # temporaries of a process killed mid-write
            remove_stale_temporaries(folder)
        if from_scratch:
            for name in (*RUN_FILES, FINAL_TEST):
                (run_dir / name).unlink(missing_ok=True)
            for snapshot in (run_dir / "checkpoints").glob("actor_ep*.pt"):
                snapshot.unlink()
        cfg.save(config_path, harbor_sha256=digest)
    except OSError as exc:
        raise UserError(f"{run_dir}: cannot write ({exc.strerror})") from None


def resumed_rows(run_dir: Path, cfg: TrainConfig, episode: int) -> dict[str, list[list[str]] | None]:
    """The rows of the run's tables a resume from ``episode`` keeps: those up to it (later ones were written after
    the checkpoint), less the evaluation at ``episode`` when that was an earlier end off the ``eval_every`` grid
    and ``cfg`` extends the run beyond it. The extended run then has the rows of one trained that long from the
    start (docs/training.md, "Resuming"); its earlier end's actor stays as ``checkpoints/actor_epNNNNN.pt``.
    A table cut short before the checkpoint (its rows of every episode, of every evaluation on the grid, were
    written before it) is a :class:`rlfd.training.callbacks.DamagedTable`."""
    if not any(os.path.lexists(run_dir / name) for name in RUN_FILES):
        raise UserError(f"{run_dir}: holds a checkpoint but neither of its tables ({' nor '.join(RUN_FILES)}), as "
                        f"Model.save writes a folder: berth train resumes and forks only runs it trained; continue this "
                        f"one in Python, Model.load('{run_dir}').learn(N) (docs/training.md)")
    reach = {"metrics.csv": episode, "evaluations.csv": episode - episode % cfg.eval_every}
    kept = {name: rows_up_to(run_dir / name, episode, reach[name]) for name in RUN_FILES}
    evaluations = kept["evaluations.csv"]
    if evaluations and episode < cfg.episodes and episode % cfg.eval_every:
        kept["evaluations.csv"] = [row for row in evaluations if int(row[0]) != episode]
    return kept


def fork_rows(fork: Fork, cfg: TrainConfig) -> dict[str, list[list[str]] | None]:
    """The rows of the source's tables that the fork ``cfg`` keeps (:func:`resumed_rows`); a damaged table is
    refused as the source's (a source is read, never repaired)."""
    try:
        return resumed_rows(fork.source, cfg, fork.episode)
    except DamagedTable as exc:
        raise UserError(f"{exc.problem}: the source's table is damaged, so it cannot be forked", field="fork_from") from None


_MISMATCH = (KeyError, RuntimeError, ValueError, TypeError, AssertionError)  # what a checkpoint of another run raises


def _mismatch(path: Path, exc: BaseException) -> UserError:
    """The one line of a checkpoint that is not this run's (torch's size mismatches span lines)."""
    reason = " ".join(f"{type(exc).__name__}: {exc}".split())
    return UserError(f"{path}: checkpoint does not match this run ({reason[:400]})")


def load_trainer_state(trainer: Trainer, ckpt: dict, path: Path) -> None:
    """``ckpt`` (read from ``path``) into the trainer; one of another run is one UserError naming ``path``
    (an actor of other widths than the run's ``actor_hidden``: :func:`rlfd.runs.checkpoint.check_actor_widths`)."""
    learner = ckpt.get("learner")
    if isinstance(learner, dict) and isinstance(learner.get("actor"), dict):
        check_actor_widths(learner["actor"], trainer.learner.cfg, path, Path(path).parent.parent / "config.json")
    try:
        trainer.load_state(ckpt)
    except _MISMATCH as exc:
        raise _mismatch(path, exc) from None


def restore(trainer: Trainer, path: Path, cfg: TrainConfig) -> None:
    """Load ``last.pt`` into the trainer (learner, generators, counters), once it is known to be trained with
    ``cfg``, the run's ``config.json`` (but its episodes)."""
    ckpt = load_checkpoint(path)
    try:
        done = int(ckpt["episode"])
    except _MISMATCH as exc:
        raise _mismatch(path, exc) from None
    check_trained_config(ckpt, cfg, path, path.parent.parent / "config.json", field="resume")
    if cfg.episodes < done:
        raise UserError(f"{cfg.episodes}: {path} already holds {done} episodes; resume with at least {done}", field="episodes")
    load_trainer_state(trainer, ckpt, path)


def train(cfg: TrainConfig, run_dir: str | os.PathLike, resume: bool = False, progress: bool = True,
          tensorboard: str | os.PathLike | None = None, callbacks: list[Any] | tuple[Any, ...] = (),
          fork_from: str | os.PathLike | None = None) -> Path:
    """Train ``cfg`` into ``run_dir`` (or continue it with ``resume``, or start it as a fork of the run
    ``fork_from``: ``rlfd.training.fork``); returns the run directory.

    The run's own callbacks (metrics, evaluation, checkpoints, progress, TensorBoard with
    ``tensorboard``) come first, then ``callbacks``."""
    run_dir = Path(run_dir)
    if fork_from is not None and resume:
        raise UserError("starts a new run directory, and a resume continues one: give one of them", field="fork_from")
    cfg.validate()  # a config edited after construction (every UserError comes before run_dir is touched)
    check_fault_hook()
    if tensorboard is not None:
        check_log_dir(Path(tensorboard))
    env, eval_env = make_env(cfg, training=True), make_env(cfg)  # bad harbor or case
    lock = DirectoryLock(run_dir)
    before = set(run_dir.iterdir()) if run_dir.is_dir() else None  # what the run directory held before this call
    made = None  # the outermost folder this call made (the run directory or a parent of it)
    locked = False
    source = Path(fork_from) if fork_from is not None else None
    try:
        cfg, from_scratch = check_run_dir(run_dir, cfg, resume)
        forked = check_fork(source, cfg) if source is not None else None  # the source, checked
        source_rows = fork_rows(forked, cfg) if forked is not None else {}  # and its tables, before anything is made
        if not run_dir.exists():  # every check has passed: only now is anything created
            try:
                made = make_folder(run_dir, exist_ok=False, field="out")  # what it made is removed again if that fails
            except OSError as exc:
                raise UserError(f"{run_dir}: cannot create the run directory ({exc.strerror})") from None
        lock.acquire()  # released by the OS however this process ends, kill -9 included
        locked = True
        cfg, from_scratch = check_run_dir(run_dir, cfg, resume)  # again: another run may have finished meanwhile
        if forked is not None:
            try:
                write_fork(forked, run_dir, cfg, source_rows, env.task.obs_dim)
            except OSError as exc:
                raise UserError(f"{run_dir}: cannot write the fork ({exc.strerror or exc})") from None
            from_scratch = False
            note(f"{run_dir}: forked from {forked.source} at episode {forked.episode}")
        if resume and from_scratch:
            note(f"{run_dir}: no checkpoint yet (the run stopped before its first one); starting it again from episode 0")
        rng = seeded(cfg.seed)
        learner = make_learner(cfg, env.task, harbor_rule(env.harbor), KnownModel(env.vessel), env.harbor)
        evaluation = Evaluation(eval_env, run_dir / "evaluations.csv", cfg.eval_every, cfg.eval_episodes, cfg.seed,
                                snapshots=run_dir / "checkpoints")
        own = [MetricsCSV(run_dir / "metrics.csv"), evaluation, Checkpoint(run_dir / LAST, cfg.checkpoint_every, cfg.to_dict()),
               FinalTest(eval_env, run_dir / FINAL_TEST, cfg.eval_episodes, cfg.seed)]
        if progress:
            own.append(ProgressBar(cfg.algo))
        if tensorboard is not None:
            own.append(TensorBoard(tensorboard_run(Path(tensorboard), run_dir, resume), evaluation))
        trainer = Trainer(learner, env, cfg.episodes, cfg.seed, cfg.warmup_steps, rng, own + list(callbacks),
                          curriculum=cfg.curriculum)
        kept = {}
        if not from_scratch:
            restore(trainer, run_dir / LAST, cfg)
            kept = resumed_rows(run_dir, cfg, trainer.episode)  # damaged: refused here
        write_run_dir(run_dir, cfg, from_scratch)
        try:
            for name, rows in kept.items():
                write_rows(run_dir / name, rows)
            record_start(run_dir, trainer.episode)  # where the numbers were made (rlfd.runs.provenance)
        except OSError as exc:
            raise UserError(f"{run_dir}: cannot write ({exc.strerror})") from None
    except BaseException:
        env.close()
        eval_env.close()
        # failed before training (a full disk, Ctrl-C, a refusal): nothing to keep (a fork's checkpoint is the source's)
        if (locked or made is not None) and (source is not None or not has_checkpoint(run_dir / LAST)):
            _remove_created(run_dir, before, lock, made)
        lock.release()
        raise
    try:
        trainer.run()
    except OSError as exc:  # a full disk, a removed folder
        kept = _kept(run_dir, before, lock, made, disk_full=exc.errno in DISK_FULL)
        raise UserError(f"{run_dir}: cannot write ({exc.strerror or exc}); {kept}") from None
    except UserError as exc:  # training diverged, no tensorboard package, an FMU that fails
        raise UserError(f"{exc}; {_kept(run_dir, before, lock, made, disk_full=False)}", field=exc.field) from None
    finally:
        env.close()
        eval_env.close()
        lock.release()
    return run_dir


_NUMBERED = re.compile(r".*_(\d+)", re.DOTALL)  # a TensorBoard subfolder: a run name, then _N


def tensorboard_run(log_root: Path, run_dir: Path, resume: bool) -> Path:
    """The run's own subfolder of a TensorBoard folder, as stable-baselines3 names them (``TD3_1``):
    ``RUNNAME_N`` with N one more than the highest of that run name already there, so that runs
    logged to one folder stay apart in TensorBoard; a resumed run continues its latest one. A run name
    too long for the ``_N`` is cut (:func:`fmu.names.bounded_name`), so the subfolder is at most 255 bytes."""
    name = run_dir.resolve().name
    taken = [int(m.group(1)) for entry in (log_root.iterdir() if log_root.is_dir() else ())
             if (m := _NUMBERED.fullmatch(entry.name)) and entry.name == bounded_name(name, f"_{m.group(1)}")]
    latest = max(taken, default=0)
    return log_root / bounded_name(name, f"_{latest if resume and latest else latest + 1}")


def check_log_dir(log_dir: Path) -> None:
    """A TensorBoard folder that exists as a writable folder or can be made in one; refused (naming
    ``tensorboard``) before the run directory is created."""
    existing = log_dir
    while not existing.exists() and existing.parent != existing:
        existing = existing.parent
    if not existing.is_dir():
        raise UserError(f"{existing}: is not a directory (a TensorBoard folder is made in one)", field="tensorboard")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UserError(f"{existing}: is not writable", field="tensorboard")


DISK_FULL = (errno.ENOSPC, errno.EDQUOT)  # the errors whose cure is free space


def _kept(run_dir: Path, before: set[Path] | None, lock: DirectoryLock, made: Path | None, disk_full: bool) -> str:
    """What a failed run leaves: itself up to its last checkpoint, which ``--resume`` continues (after
    freeing space if ``disk_full``, the advice for that alone); or, without one, nothing: what this call
    created in ``run_dir`` (``before``: what it held) is removed."""
    if has_checkpoint(run_dir / LAST):
        advice = "free the space and resume it" if disk_full else "resume it (berth train --resume, or run the sweep again)"
        return f"the run is kept up to its last checkpoint: {advice}"
    _remove_created(run_dir, before, lock, made)
    return "nothing was checkpointed, so nothing is kept"


def _remove_created(run_dir: Path, before: set[Path] | None, lock: DirectoryLock, made: Path | None) -> None:
    """Remove what this call created in ``run_dir`` (``before``: what it held; None: the call made it, and
    ``made``, the outermost folder it made with it, goes too)."""
    lock.release()
    if before is None:
        shutil.rmtree(made or run_dir, ignore_errors=True)
    else:
        for entry in set(run_dir.iterdir()) - before:
            if entry.is_dir():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
