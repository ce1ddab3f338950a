"""One episode of a policy on a berthing env (:func:`run_episode`): the test episodes of evaluation,
the NMPC baseline and the training callbacks all drive an env through it (docs/training.md)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn


LIMIT_KEYS = ("max_yaw_rate", "max_speed", "limit_violations", "heading_change")  # per episode (fmu.limits.LimitMonitor)


@dataclass
class Episode:
    """One test episode; ``rows`` holds trajectory columns when recorded."""

    ret: float
    steps: int
    success: bool
    final_position_error: float
    final_heading_error: float
    final_speed: float
    reason: str  # "truncated" | "contact" | "boundary_violation" | "diverged"
    rows: dict[str, list[float]] = field(default_factory=dict)
    berthed: bool = False  # success before the operating limits (fmu.task.is_berthed)
    limits: dict[str, float | int] = field(default_factory=dict)  # max_yaw_rate, max_speed, limit_violations, heading_change
    moored_at: int | None = None  # the step the lines were made fast (the mooring task), else None


@torch.no_grad()
def run_episode(env, actor: nn.Module | Callable[[np.ndarray], np.ndarray], seed: int | None = None,
                record: bool = False, start_state: np.ndarray | None = None) -> Episode:
    """Drive ``env`` with the deterministic actor (or any policy: observation -> action) until
    termination or truncation, from ``start_state`` (6,) if given, else the env's own start. Recorded
    actions are the ones the vessel was given (after the env's clip and, in a governed run, its rate governor)."""
    if isinstance(actor, nn.Module):
        module = actor

        def act(observation: np.ndarray) -> np.ndarray:
            return module(torch.as_tensor(observation, dtype=torch.float32)).numpy().astype(np.float64)
    else:
        act = actor
    obs, info = env.reset(seed=seed, options=None if start_state is None else {"start_state": start_state})
    step_size = float(getattr(env, "step_size", 1.0))
    rows: dict[str, list[float]] = {name: [] for name in ("time", "u", "v", "r", "X", "Y", "psi", "tau_u", "tau_r",
                                                          "contact", "clearance")}

    def row(k: int, state: np.ndarray, action: np.ndarray, contact: bool, clearance: float) -> None:
        for name, value in zip(("u", "v", "r", "X", "Y", "psi"), state):
            rows[name].append(float(value))
        rows["time"].append(k * step_size)
        rows["tau_u"].append(float(action[0]))
        rows["tau_r"].append(float(action[1]))
        rows["contact"].append(float(contact))
        rows["clearance"].append(clearance)

    contact, clearance = False, float(info.get("clearance", math.nan))
    ret, k = 0.0, 0
    while True:
        action = act(obs)
        before = np.asarray(env.state, dtype=float) if record else None
        obs, r, terminated, truncated, info = env.step(action)
        if record:
            row(k, before, np.asarray(info["prev_action"], dtype=float), contact, clearance)
        ret += float(r)
        k += 1
        contact, clearance = bool(info["contact"]), float(info["clearance"])
        if terminated or truncated:
            break
    if record:  # the last row: the action the controller would apply at t_T
        row(k, np.asarray(env.state, dtype=float), env.applied_action(act(obs)), contact, clearance)
    if not terminated:
        reason = "truncated"
    elif info.get("diverged"):
        reason = "diverged"
    elif info["contact"]:
        reason = "contact"
    else:
        reason = "boundary_violation"
    limits = {key: info[key] for key in LIMIT_KEYS if key in info}
    return Episode(ret, k, bool(info["success"]), float(info["final_position_error"]), float(info["final_heading_error"]),
                   float(info["final_speed"]), reason, rows if record else {},
                   berthed=bool(info.get("berthed", info["success"])), limits=limits, moored_at=info.get("moored_at"))
