"""Checkpoints of a run: ``checkpoints/last.pt`` (everything to resume, written atomically) and the
actor alone for evaluation and export.

``last.pt`` is a dict: ``format``, ``version``, ``config`` (TrainConfig dict), ``episode`` (episodes
done), ``total_steps``, ``wall_time``, ``learner`` (``Learner.state_dict()``: actor, critic, targets,
optimisers, lambda, update count, replay buffers, dynamics model, MPBE generator), ``rng`` (torch,
numpy, python and env generator states) and ``recent_success``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch
from torch import nn

from fmu.errors import UserError
from rlfd.nets import make_actor

FORMAT = "usv-berthing-checkpoint"
VERSION = 1
LAST = Path("checkpoints") / "last.pt"


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """torch.save to a temporary file beside ``path``, fsync, then rename over it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            torch.save({"format": FORMAT, "version": VERSION, **payload}, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no checkpoint (nothing to resume or evaluate)")
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for a damaged file
        raise UserError(f"{path}: corrupt checkpoint ({type(exc).__name__}: {str(exc).splitlines()[0][:120]})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise UserError(f"{path}: not a usv-berthing checkpoint")
    if data.get("version") != VERSION:
        raise UserError(f"{path}: checkpoint version {data.get('version')} is not {VERSION}")
    return data


def load_actor(run_dir: str | os.PathLike) -> tuple[nn.Module, int]:
    """The trained actor of a run (from ``checkpoints/last.pt``) and the episodes it trained."""
    data = load_checkpoint(Path(run_dir) / LAST)
    actor = make_actor()
    try:
        actor.load_state_dict(data["learner"]["actor"])
    except (KeyError, RuntimeError) as exc:
        raise UserError(f"{Path(run_dir) / LAST}: actor weights do not fit ({str(exc).splitlines()[0][:120]})") from None
    return actor.eval(), int(data["episode"])
