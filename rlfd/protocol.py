"""What an environment must offer each learner (docs/training.md), checked with one clear error.

Every learner: the gymnasium API (``reset(seed=...)`` -> ``(obs, info)``, ``step(a)`` -> the
5-tuple), an observation ``Box`` of shape (9,) (the actor's input) and an action ``Box`` of shape
(2,) within [-1, 1] (``[tau_u, tau_r]``). The metrics read ``info["success"]`` and
``info["final_position_error"]`` at an episode's last step when the env gives them.

The MPBE learners (SGAC, MP-DDPG plain and with SM & BC) also need what MPBE plans with: on the
unwrapped env a ``task`` (:class:`rlfd.task.BerthTask`: the target, reward and berth zone), a
``harbor`` (:class:`fmu.harbor.harbor.Harbor`: the redundancy rule) and a ``vessel``
(:class:`fmu.vessel.VesselParams`: the known model), and in ``info`` the raw SI state
``info["state"]`` (6 numbers) after reset and step and the previous action ``info["prev_action"]``
after step. TD3 needs only the gymnasium API.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fmu.errors import UserError

MPBE_ALGOS = ("sgac", "mpddpg", "mpddpg-smbc")
OBS_SHAPE = (9,)
ACTION_SHAPE = (2,)


def needs_mpbe(algo: str) -> bool:
    return algo in MPBE_ALGOS


def check_env(env: Any, algo: str) -> None:
    """Refuse an env that does not follow the protocol of ``algo``, naming what is missing. For the
    MPBE learners it resets the env and takes one zero-thrust step to see its ``info``; a trainer
    resets it again with its seed before learning."""
    name = type(env).__name__
    for attr in ("reset", "step", "observation_space", "action_space"):
        if not hasattr(env, attr):
            raise UserError(f"env {name}: not a gymnasium environment (no {attr})", field="env")
    obs_shape = getattr(env.observation_space, "shape", None)
    act_space = env.action_space
    if tuple(obs_shape or ()) != OBS_SHAPE:
        raise UserError(f"env {name}: observations must have shape {OBS_SHAPE} (the actor's input), got {obs_shape}",
                        field="env")
    if tuple(getattr(act_space, "shape", ()) or ()) != ACTION_SHAPE or not (
            np.all(np.asarray(getattr(act_space, "low", -1.0)) >= -1.0)
            and np.all(np.asarray(getattr(act_space, "high", 1.0)) <= 1.0)):
        raise UserError(f"env {name}: actions must be a Box of shape {ACTION_SHAPE} within [-1, 1] ([tau_u, tau_r])",
                        field="env")
    if not needs_mpbe(algo):
        return
    unwrapped = getattr(env, "unwrapped", env)
    missing = [attr for attr in ("task", "harbor", "vessel") if getattr(unwrapped, attr, None) is None]
    if missing:
        raise UserError(f"env {name}: {algo} plans with MPBE and needs env.unwrapped.{', '.join(missing)} "
                        "(the task, harbor and vessel; see docs/training.md)", field="env")
    _, info = env.reset()
    _require_state(info, "reset", name, algo)
    _, _, _, _, info = env.step(np.zeros(ACTION_SHAPE, dtype=np.float32))
    _require_state(info, "step", name, algo)
    if "prev_action" not in info:
        raise UserError(f"env {name}: {algo} needs info['prev_action'] after step (see docs/training.md)", field="env")


def _require_state(info: Any, where: str, name: str, algo: str) -> None:
    state = info.get("state") if isinstance(info, dict) else None
    if state is None or np.shape(state) != (6,) or not np.all(np.isfinite(np.asarray(state, dtype=float))):
        raise UserError(f"env {name}: {algo} needs info['state'], the raw state [u, v, r, X, Y, psi], after {where} "
                        "(see docs/training.md)", field="env")
