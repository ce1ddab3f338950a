"""``berth train --fork-from SOURCE``: a new run that starts from another run's last checkpoint (docs/training.md,
"Forking a run").

A fork is a resume into a new run directory with settings that take effect only after the checkpoint: more
episodes, and a DAgger phase (``dagger_*``) that has not begun by then. Everything else must be the source's, so
that the fork is, bit for bit, the run that would have trained with its settings from episode 0 (the source's
first episodes are that run's first episodes), at the cost of its remaining episodes only. The source is read and
never written: its rows up to the checkpoint, its actor snapshots up to it and the checkpoint itself are copied,
the checkpoint's config and the DAgger phase's state made the fork's.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from fmu.errors import UserError
from fmu.files import DirectoryLock, atomic_write, check_no_link_inside, make_folder
from rlfd.config import TrainConfig, check_harbor, recorded_harbor_digest
from rlfd.runs.checkpoint import LAST, check_not_inside_a_run, has_checkpoint, load_checkpoint, save_checkpoint
from rlfd.runs.provenance import PROVENANCE
from rlfd.training.callbacks import rows_up_to, write_rows
from rlfd.training.train import RUN_FILES

__all__ = ["FORKABLE", "fork_config", "fork_run"]

# the settings a fork may change: each takes effect only after the source's checkpoint (checked in fork_run)
DAGGER_SETTINGS = ("dagger_after", "dagger_episodes", "dagger_steps", "dagger_lr")
FORKABLE = ("episodes", *DAGGER_SETTINGS)
FORK_NOTE = "forked_from.json"  # where the fork came from: the source, its episode, the changed settings


def fork_config(source: Path, episodes: int, overrides: dict[str, Any]) -> TrainConfig:
    """The source's config with ``overrides`` and ``episodes`` over it (as a resume's, from another folder)."""
    path = Path(source) / "config.json"
    if not path.is_file():
        raise UserError(f"{path} does not exist (--fork-from takes a run directory)", field="fork_from")
    saved = TrainConfig.load(path).to_dict()
    return TrainConfig.from_dict({**saved, **overrides, "episodes": episodes}, str(path))


def _phase_begun(after: int, episode: int) -> bool:
    """Whether a DAgger phase after ``after`` episodes has played an episode by ``episode`` (0: no phase)."""
    return bool(after) and episode > after


def check_fork(source: Path, cfg: TrainConfig) -> dict[str, Any]:
    """The source's checkpoint, once ``cfg`` is known to differ from the source's config only in settings that
    take effect after it; a one-line UserError otherwise."""
    saved = TrainConfig.load(source / "config.json")
    mine, theirs = cfg.to_dict(), saved.to_dict()
    differ = [k for k in mine if k not in FORKABLE and mine[k] != theirs.get(k)]
    if differ:
        raise UserError(f"{source / 'config.json'} differs in {', '.join(differ)}; a fork may change only "
                        f"{', '.join(FORKABLE)} (the settings that act after the checkpoint)", field="fork_from")
    check_harbor(source / "config.json", saved, field="harbor")  # its harbour changed since: refused, never mixed
    if not has_checkpoint(source / LAST):
        raise UserError(f"{source / LAST}: no checkpoint to fork from", field="fork_from")
    ckpt = load_checkpoint(source / LAST)
    episode = int(ckpt["episode"])
    if cfg.episodes <= episode:
        raise UserError(f"{cfg.episodes}: {source / LAST} already holds {episode} episodes; a fork needs more",
                        field="episodes")
    dagger_changed = any(mine.get(k) != theirs.get(k) for k in DAGGER_SETTINGS)  # SGAC's settings alone
    if dagger_changed and _phase_begun(getattr(saved, "dagger_after", 0), episode):
        raise UserError(f"{source}: its DAgger phase began after episode {saved.dagger_after}, before the checkpoint's "
                        f"{episode}; a fork cannot change it", field="dagger_after")
    if dagger_changed and _phase_begun(getattr(cfg, "dagger_after", 0), episode):
        raise UserError(f"{cfg.dagger_after}: the phase would begin before the checkpoint's episode {episode} "
                        f"(fork from a checkpoint at or before it)", field="dagger_after")
    return ckpt


def _forked_learner(learner: dict[str, Any], cfg: TrainConfig, episode: int) -> dict[str, Any]:
    """The learner's state as the fork's config holds it: a DAgger phase that has not begun is a fresh one (its
    labels none, its generator unused) that has counted ``episode`` episodes; none without a phase."""
    from rlfd.algos.dagger import DaggerPhase

    state = {k: v for k, v in learner.items() if k != "dagger"}
    if getattr(cfg, "dagger_after", 0):  # SGAC's alone
        obs_dim = int(learner["actor"]["0.weight"].shape[1])  # the actor's input: the observation
        phase = DaggerPhase(cfg.dagger_after, cfg.dagger_episodes, cfg.dagger_steps, cfg.dagger_lr, cfg.batch_size,
                            cfg.seed, obs_dim)
        state["dagger"] = {**phase.state_dict(), "episodes_done": episode}
    return state


def _on_grid(snapshot: Path, episode: int, every: int) -> bool:
    """An actor snapshot the fork keeps: of an evaluation up to ``episode`` on the ``every`` grid (the source's own
    end off that grid is not one the fork's run makes)."""
    number = snapshot.stem.removeprefix("actor_ep")
    return number.isdigit() and int(number) <= episode and int(number) % every == 0


def fork_run(source: str | Path, run_dir: str | Path, cfg: TrainConfig) -> int:
    """Make ``run_dir`` the fork of ``source`` under ``cfg``, ready for ``train(cfg, run_dir, resume=True)``;
    returns the checkpoint's episode. Every refusal comes before ``run_dir`` is created; a failed write removes
    what this call made."""
    source, run_dir = Path(source), Path(run_dir)
    cfg.validate()
    if not (source / "config.json").is_file():
        raise UserError(f"{source / 'config.json'} does not exist (--fork-from takes a run directory)", field="fork_from")
    if run_dir.exists() and source.resolve() == run_dir.resolve():
        raise UserError(f"{run_dir}: is the run forked from (continue it with --resume)", field="out")
    check_not_inside_a_run(run_dir, "train", field="out")
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        raise UserError(f"{run_dir}: exists and is not empty (a fork goes into a new run directory)", field="out")
    check_no_link_inside(source / "checkpoints", [source], field="fork_from")
    if DirectoryLock(source).held():
        raise UserError(f"{source}: is training (another process holds its lock); fork it when it stops",
                        field="fork_from")
    ckpt = check_fork(source, cfg)
    episode = int(ckpt["episode"])
    rows = {name: rows_up_to(source / name, episode) for name in RUN_FILES}
    snapshots = [s for s in sorted((source / "checkpoints").glob("actor_ep*.pt")) if _on_grid(s, episode, cfg.eval_every)]
    try:
        made = make_folder(run_dir / "checkpoints", exist_ok=True, field="out")
    except OSError as exc:
        raise UserError(f"{run_dir}: cannot create the run directory ({exc.strerror})") from None
    try:
        for name, kept in rows.items():
            write_rows(run_dir / name, kept)
        for snapshot in snapshots:
            shutil.copyfile(snapshot, run_dir / "checkpoints" / snapshot.name)
        if (source / PROVENANCE).is_file():  # the machines of the source's episodes; train appends the fork's
            shutil.copyfile(source / PROVENANCE, run_dir / PROVENANCE)
        cfg.save(run_dir / "config.json", harbor_sha256=recorded_harbor_digest(source / "config.json"))
        note = {"source": str(source.resolve()), "episode": episode, "settings": {k: v for k, v in cfg.to_dict().items() if k in FORKABLE}}
        atomic_write(run_dir / FORK_NOTE, json.dumps(note, indent=2) + "\n")
        save_checkpoint(run_dir / LAST, {**ckpt, "config": cfg.to_dict(),
                                         "learner": _forked_learner(ckpt["learner"], cfg, episode)})
    except OSError as exc:
        shutil.rmtree(made if made is not None else run_dir / "checkpoints", ignore_errors=True)
        for name in (*RUN_FILES, PROVENANCE, "config.json", FORK_NOTE):
            (run_dir / name).unlink(missing_ok=True)
        raise UserError(f"{run_dir}: cannot write ({exc.strerror})") from None
    return episode
