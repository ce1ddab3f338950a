"""Checkpoints of a run: ``checkpoints/last.pt`` (everything to resume, written atomically) and the
actor alone for evaluation and export.

``last.pt`` is a dict: ``format``, ``version``, ``config`` (TrainConfig dict), ``episode`` (episodes
done), ``total_steps``, ``wall_time``, ``learner`` (``Learner.state_dict()``: actor, critic, targets,
optimisers, lambda, update count, replay buffers, dynamics model, MPBE generator), ``rng`` (torch,
numpy, python and env generator states) and ``recent_success``.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import warnings
from pathlib import Path
from typing import IO, Any

import torch
from torch import nn

from fmu.errors import UserError
from fmu.files import atomic_write
from fmu.task import OBS_DIM, BerthTask
from rlfd.config import ACTOR_HIDDEN, TrainConfig
from rlfd.runs.faults import fault_point
from rlfd.networks.nets import actor_widths, make_actor

FORMAT = "usv-berthing-checkpoint"
VERSION = 1
LAST = Path("checkpoints") / "last.pt"
SNAPSHOT = re.compile(r"actor_ep(\d+)\.pt")  # checkpoints/actor_epNNNNN.pt, written at each evaluation


def is_run_dir(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` is a run directory: ``config.json`` and ``checkpoints/`` (berth train, Model.save)."""
    folder = Path(folder)
    return (folder / "config.json").is_file() and (folder / "checkpoints").is_dir()


def check_not_inside_a_run(path: str | os.PathLike, what: str, field: str | None = None) -> None:
    """Refuse an output ``path`` below an existing run directory (any folder above it, through links and
    ``..``): a run written into another one mixes their files, and ``berth eval``, ``view`` and the
    sweeps would read one for the other (docs/reliability.md). ``what`` names the output ("train")."""
    for folder in Path(path).resolve().parents:
        if is_run_dir(folder):
            raise UserError(f"{path}: is inside the run directory {folder}: {what} into a folder of its own", field=field)


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """torch.save to a temporary file beside ``path``, fsync, then rename over it (fmu.files.atomic_write)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def write(handle: IO[bytes]) -> None:
        try:
            torch.save({"format": FORMAT, "version": VERSION, **payload}, handle)
        except RuntimeError as exc:  # torch's zip writer reports a failed write (a full disk) as "unexpected pos"
            if isinstance(exc.__context__, OSError):
                raise exc.__context__ from None  # the OSError it hides, which the caller reports (docs/reliability.md)
            raise
        fault_point("checkpoint")  # the documented kill -9 hook (rlfd.runs.faults)

    atomic_write(path, write)


def save_actor(path: str | os.PathLike, actor: nn.Module) -> None:
    """An actor snapshot (``checkpoints/actor_epNNNNN.pt``), atomically."""
    atomic_write(path, lambda handle: torch.save(actor.state_dict(), handle))


def has_checkpoint(path: str | os.PathLike) -> bool:
    """Whether ``path`` (a run's ``last.pt``) is there: True for a file, False when nothing is; a
    UserError for anything else (a directory), which no reader may pass over."""
    path = Path(path)
    if path.is_file():
        return True
    if path.exists() or path.is_symlink():
        raise UserError(f"{path}: is not a file (a checkpoint is one file; move it out of the way)")
    return False


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    path = Path(path)
    if not has_checkpoint(path):
        raise UserError(f"{path}: no checkpoint (nothing to resume or evaluate)")
    data = _load_dict(path, "checkpoint")
    if data.get("format") != FORMAT:
        raise UserError(f"{path}: not a usv-berthing checkpoint (no format tag {FORMAT!r})")
    if data.get("version") != VERSION:
        raise UserError(f"{path}: checkpoint version {data.get('version')} is not {VERSION}")
    return data


def final_actor_state(run_dir: str | os.PathLike, cfg: TrainConfig | None = None) -> tuple[Path, dict[str, Any], int]:
    """(file, actor state_dict, episodes trained) of a run's final actor, whose weights are all finite.

    From ``checkpoints/last.pt``; a run kept without it (e.g. the shipped example, whose replay
    buffer would weigh 15 MB) falls back to its newest ``checkpoints/actor_epNNNNN.pt`` snapshot.
    With ``cfg`` (the run's ``config.json``), a ``last.pt`` of another learner, and an actor whose hidden
    layers are not the config's ``actor_hidden``, are refused.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"{run_dir}: not a run directory (no such directory)")
    last = run_dir / LAST
    if has_checkpoint(last):
        data = load_checkpoint(last)
        learner = data.get("learner")
        if not isinstance(learner, dict) or "actor" not in learner:
            raise UserError(f"{last}: no actor weights in the checkpoint (learner.actor missing)")
        algo = data.get("config", {}).get("algo") if isinstance(data.get("config"), dict) else None
        if cfg is not None and algo is not None and algo != cfg.algo:
            raise UserError(f"{last}: a checkpoint of a {algo} run, but {run_dir / 'config.json'} is of {cfg.algo}")
        path, state, episode = last, learner["actor"], int(data.get("episode", 0))
    else:
        newest = newest_snapshot(run_dir)
        if newest is None:
            raise UserError(f"{last}: no checkpoint (train the run first)")
        episode, path = newest
        state = _load_dict(path, "actor snapshot")
    _check_finite(path, state)
    if cfg is not None:
        check_actor_widths(state, cfg, path, run_dir / "config.json")
    return path, state, episode


def check_actor_widths(state: dict[str, Any], cfg: TrainConfig, path: str | os.PathLike,
                       config: str | os.PathLike) -> None:
    """UserError naming ``path`` when the actor weights ``state`` have other hidden layers than ``cfg.actor_hidden``
    (of the file ``config``); weights of no actor's layout are left to :func:`fit_actor`'s refusal."""
    widths = actor_widths(state)
    if widths is not None and widths != cfg.actor_hidden:
        raise UserError(f"{path}: the actor's hidden layers are {_widths(widths)} wide, but {config} gives "
                        f"actor_hidden {_widths(cfg.actor_hidden)}")


def shown_settings(names: list[str], ours: TrainConfig, theirs: TrainConfig, whose: tuple[str, str]) -> str:
    """``names`` (of :meth:`TrainConfig.differing`), each with its two values where both configs have it, as
    ``config.json`` writes them: ``lr (given 0.01, the run's 0.001)`` for ``whose`` ("given", "the run's")."""
    mine, other = ours.to_dict(), theirs.to_dict()
    return ", ".join(f"{k} ({whose[0]} {_shown(mine[k])}, {whose[1]} {_shown(other[k])})" if k in other else k
                     for k in names)


def _shown(value: Any) -> str:
    text = value if isinstance(value, str) else json.dumps(value)
    return text if len(text) <= 80 else text[:77] + "..."


def check_trained_config(ckpt: dict[str, Any], cfg: TrainConfig, path: str | os.PathLike,
                         config: str | os.PathLike, field: str | None = None) -> None:
    """UserError (naming ``field``) when the settings that ``ckpt`` (``last.pt``, read from ``path``) was trained
    with are not ``cfg``'s (the file ``config``), but its episodes, which a resume may extend: ``config.json`` was
    edited after training (or the checkpoint is another run's), and going on would train one run under two
    configs. A checkpoint without its settings is not checked."""
    stored = ckpt.get("config")
    if not isinstance(stored, dict):
        return
    trained = TrainConfig.from_dict(stored, f"{path}: its config")
    differ = cfg.differing(trained)
    if differ:
        shown = shown_settings(differ, cfg, trained, ("now", "trained with"))
        raise UserError(f"{config}: differs from the settings of {path} in {shown}: edited after training, or the "
                        "checkpoint is another run's; put the run's own back, or train a new run", field=field)


def _widths(widths: tuple[int, ...]) -> str:
    return ",".join(map(str, widths))


def _check_finite(path: Path, state: dict[str, Any]) -> None:
    """Every tensor of an actor's state_dict is finite (a NaN weight makes every action NaN)."""
    for name, value in state.items():
        if isinstance(value, torch.Tensor) and value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise UserError(f"{path}: actor weight {name} is not finite (a run that diverged?)")


def newest_snapshot(run_dir: str | os.PathLike) -> tuple[int, Path] | None:
    """(episode, file) of a run's newest ``checkpoints/actor_epNNNNN.pt``, or None."""
    found = [(int(m.group(1)), p) for p in (Path(run_dir) / "checkpoints").glob("actor_ep*.pt")
             if (m := SNAPSHOT.fullmatch(p.name))]
    return max(found) if found else None


def load_actor(run_dir: str | os.PathLike, cfg: TrainConfig | None = None) -> tuple[nn.Module, int]:
    """The trained actor of a run (see :func:`final_actor_state`) and the episodes it trained; with
    ``cfg`` (the run's ``config.json``) it must be that learner's and take that run's observation."""
    path, state, episode = final_actor_state(run_dir, cfg)
    inputs = _obs_dim(state)
    if cfg is not None and inputs != BerthTask(observe_drift=cfg.observe_drift).obs_dim:
        raise UserError(f"{path}: the actor takes {inputs} observations, but {Path(run_dir) / 'config.json'} "
                        f"gives {BerthTask(observe_drift=cfg.observe_drift).obs_dim} (observe_drift {cfg.observe_drift})")
    actor = make_actor(inputs, hidden=cfg.actor_hidden if cfg is not None else actor_widths(state) or ACTOR_HIDDEN)
    fit_actor(actor, state, path)
    return actor.eval(), episode


def fit_actor(actor: nn.Module, state: dict[str, Any], path: str | os.PathLike) -> None:
    """Load the saved actor weights ``state`` (of file ``path``) into ``actor``; UserError naming it if they do not fit."""
    try:
        actor.load_state_dict(state)
    except (KeyError, RuntimeError) as exc:
        raise UserError(f"{path}: actor weights do not fit ({str(exc).splitlines()[0][:120]})") from None


def _obs_dim(actor_state: dict[str, Any]) -> int:
    """The observation length an actor's saved weights take (9, or 12 for a run that observes the drift)."""
    weight = actor_state.get("0.weight")
    return int(weight.shape[1]) if hasattr(weight, "shape") and len(weight.shape) == 2 else OBS_DIM


def _load_dict(path: Path, what: str) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` of a file that must hold a dict; UserError naming it otherwise."""
    try:
        with warnings.catch_warnings():  # torch warns about some foreign files before it fails: one line is ours
            warnings.simplefilter("ignore")
            data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:  # torch's refusal: its text (terminal escapes, how to load unsafely) is not ours
        if "GLOBAL" in str(exc):  # a global a safe load does not allow: a class, a function, code
            raise UserError(f"{path}: not {_article(what)} {what} this package wrote "
                            "(it holds code or objects a safe load refuses)") from None
        raise UserError(f"{path}: corrupt or unreadable {what} (not in the format torch.save writes)") from None
    except Exception as exc:  # torch raises many types for a damaged file
        raise UserError(f"{path}: corrupt or unreadable {what} ({_first_line(exc)})") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: not a usv-berthing {what} (a {type(data).__name__}, expected a dict)")
    return data


def _article(noun: str) -> str:
    return "an" if noun[:1] in "aeiou" else "a"


def _first_line(exc: BaseException) -> str:
    """``Type: first line of the message`` (torch's load errors run over many lines)."""
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0][:120] if lines else ''}"
