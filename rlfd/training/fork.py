"""Forks (``berth train --fork-from SOURCE``, ``train(..., fork_from=SOURCE)``): a new run that starts from another
run's last checkpoint (docs/training.md, "Forking a run").

A fork is a resume into a new run directory with settings that act only after the checkpoint: more episodes,
and a DAgger phase (``dagger_*``) that has not begun by then. Everything else must be the source's, so that the
fork is, bit for bit, the run its settings train from episode 0 (the source's episodes are that run's first
ones), at the cost of the episodes after the checkpoint. The source is read, never written. ``check_fork``
refuses before anything is made; ``write_fork`` fills the new, locked run directory (``rlfd.training.train``).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmu.errors import UserError
from fmu.files import DirectoryLock, atomic_write, check_no_link_inside
from rlfd.config import TrainConfig, check_harbor, recorded_harbor_digest
from rlfd.runs.checkpoint import (LAST, SNAPSHOT, check_trained_config, has_checkpoint, load_checkpoint,
                                  save_checkpoint, shown_settings)
from rlfd.runs.provenance import PROVENANCE

__all__ = ["FORKABLE", "FORK_NOTE", "Fork", "check_fork", "check_phase_first", "read_source", "write_fork"]

# the settings a fork may change: each acts only after the source's checkpoint (checked in check_fork)
DAGGER_SETTINGS = ("dagger_after", "dagger_episodes", "dagger_steps", "dagger_lr")  # SGAC's alone
FORKABLE = ("episodes", *DAGGER_SETTINGS)
FORK_NOTE = "forked_from.json"  # where the fork came from: the source, its episode, the fork's settings


@dataclass(frozen=True)
class Fork:
    """A checked source: its folder, its config and its last checkpoint, of ``episode`` episodes."""

    source: Path
    saved: TrainConfig
    checkpoint: dict[str, Any]
    episode: int


def _phase_begun(after: int, episode: int) -> bool:
    """Whether a DAgger phase after ``after`` episodes (0: no phase) has played an episode by ``episode``."""
    return bool(after) and episode > after


def read_source(source: Path) -> Fork:
    """The source as read, its checkpoint trained with its ``config.json``; a one-line UserError otherwise. Reads only."""
    if DirectoryLock(source).held():
        raise UserError(f"{source}: is training (another process holds its lock); fork it when it stops",
                        field="fork_from")
    check_no_link_inside(source / "checkpoints", [source], field="fork_from")
    saved = TrainConfig.load(source / "config.json")
    if not has_checkpoint(source / LAST):
        raise UserError(f"{source / LAST}: no checkpoint to fork from", field="fork_from")
    ckpt = load_checkpoint(source / LAST)
    try:
        episode = int(ckpt["episode"])
        ckpt["learner"]["actor"]
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{source / LAST}: not a training checkpoint ({type(exc).__name__}: {exc})",
                        field="fork_from") from None
    check_trained_config(ckpt, saved, source / LAST, source / "config.json", field="fork_from")
    return Fork(source, saved, ckpt, episode)


def check_fork(source: Path, cfg: TrainConfig) -> Fork:
    """The source as read (:func:`read_source`), once ``cfg`` is known to differ from the source's config only in
    settings that act after its checkpoint; a one-line UserError otherwise. Reads the source only."""
    fork = read_source(source)
    saved, episode = fork.saved, fork.episode
    if saved.algo != cfg.algo:
        raise UserError(f"{source}: is a {saved.algo} run; a fork is of the same learner (--algo {saved.algo})",
                        field="fork_from")
    differ = cfg.differing(saved, allowed=FORKABLE)
    if differ:
        shown = shown_settings(differ, cfg, saved, ("given", "the source's"))
        raise UserError(f"{source / 'config.json'} differs in {shown}; a fork may change only {', '.join(FORKABLE)} "
                        "(the settings that act after the checkpoint)", field="fork_from")
    check_harbor(source / "config.json", saved, field="harbor")  # its harbour changed since: refused, never mixed
    if cfg.episodes <= episode:
        raise UserError(f"{cfg.episodes}: {source / LAST} already holds {episode} episodes; a fork needs more",
                        field="episodes")
    if any(getattr(cfg, k, None) != getattr(saved, k, None) for k in DAGGER_SETTINGS):
        _check_phase(fork, cfg.dagger_after)
    return fork


def _check_phase(fork: Fork, after: int) -> None:
    """Refuse a fork that changes the DAgger settings when the source's phase has begun by its checkpoint, or
    when the fork's, after ``after`` episodes, would begin before it."""
    saved, episode = fork.saved, fork.episode
    if _phase_begun(saved.dagger_after, episode):
        raise UserError(f"{fork.source}: its DAgger phase began after episode {saved.dagger_after}, before the "
                        f"checkpoint's {episode}; a fork cannot change it", field="dagger_after")
    if _phase_begun(after, episode):
        raise UserError(f"{after}: the phase would begin before the checkpoint's episode {episode}, where a fork of "
                        f"{fork.source} starts (its last checkpoint): give {episode} or more, or train a run with the "
                        "phase from episode 0", field="dagger_after")


def check_phase_first(source: Path, algo: str, after: int) -> None:
    """:func:`check_fork`'s refusal of a DAgger phase after ``after`` episodes that the source's checkpoint rules
    out whatever the fork's other settings, for ``berth train`` to give before those settings' own refusals;
    nothing when the source cannot be read, is of another learner or keeps its ``dagger_after`` (check_fork says)."""
    try:
        fork = read_source(source)
    except UserError:
        return
    if fork.saved.algo == algo and getattr(fork.saved, "dagger_after", after) != after:
        _check_phase(fork, after)


def _forked_learner(learner: dict[str, Any], saved: TrainConfig, cfg: TrainConfig, episode: int,
                    obs_dim: int) -> dict[str, Any]:
    """The learner's state under the fork's config: the source's DAgger phase as it is when the fork keeps its
    settings (begun or not); otherwise a fresh phase (check_fork: not begun) that has counted ``episode``
    episodes, or none without a phase."""
    from rlfd.algos.dagger import DaggerPhase

    if "dagger" in learner and all(getattr(saved, k) == getattr(cfg, k) for k in DAGGER_SETTINGS):
        return learner
    state = {k: v for k, v in learner.items() if k != "dagger"}
    if getattr(cfg, "dagger_after", 0):
        state["dagger"] = {**DaggerPhase.from_config(cfg, obs_dim).state_dict(), "episodes_done": episode}
    return state


def _on_grid(snapshot: Path, episode: int, every: int) -> bool:
    """An actor snapshot the fork keeps: of an evaluation up to ``episode`` on the ``every`` grid (the source's
    own end off that grid is not one the fork's run makes)."""
    m = SNAPSHOT.fullmatch(snapshot.name)
    return m is not None and int(m.group(1)) <= episode and int(m.group(1)) % every == 0


def write_fork(fork: Fork, run_dir: Path, cfg: TrainConfig, rows: dict[str, Any], obs_dim: int) -> None:
    """Fill the empty, locked ``run_dir`` as ``fork`` under ``cfg`` (``rows``: the source's tables' rows that a
    resume from its checkpoint keeps): those rows, the snapshots up to the checkpoint, ``provenance.json``,
    ``config.json`` (with the source's harbour digest), ``forked_from.json`` and ``last.pt`` under the fork's
    config. OSError on a failed write (the caller removes what was made)."""
    from rlfd.training.callbacks import write_rows

    source, episode = fork.source, fork.episode
    for name, kept in rows.items():
        write_rows(run_dir / name, kept)
    (run_dir / "checkpoints").mkdir(exist_ok=True)
    for snapshot in sorted((source / "checkpoints").glob("actor_ep*.pt")):
        if _on_grid(snapshot, episode, cfg.eval_every):
            shutil.copyfile(snapshot, run_dir / "checkpoints" / snapshot.name)
    if (source / PROVENANCE).is_file():  # the machines of the source's episodes; train appends the fork's
        shutil.copyfile(source / PROVENANCE, run_dir / PROVENANCE)
    cfg.save(run_dir / "config.json", harbor_sha256=recorded_harbor_digest(source / "config.json"))
    note = {"source": str(source.resolve()), "episode": episode,
            "settings": {k: v for k, v in cfg.to_dict().items() if k in FORKABLE}}
    atomic_write(run_dir / FORK_NOTE, json.dumps(note, indent=2) + "\n")
    learner = _forked_learner(fork.checkpoint["learner"], fork.saved, cfg, episode, obs_dim)
    save_checkpoint(run_dir / LAST, {**fork.checkpoint, "config": cfg.to_dict(), "learner": learner})
