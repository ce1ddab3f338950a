"""The berthing task as functions of states: reward, observation, berth zone and success.

CONVENTIONS §2-3. Like ``fmu.twin`` these work on numpy arrays and torch tensors alike, so the
environment, its batched twin and MPBE share one home for each formula. Shapes (..., 6) for
states and (..., 2) for actions.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from fmu.twin import Array, array_module
from fmu.vessel import TARGET_STATE

OBS_DIM = 9
ACT_DIM = 2


@dataclass(frozen=True)
class ObservationScale:
    """Fixed scales of the observation (no running statistics): obs = value / scale.

    Positions are taken relative to the berth target, so one policy input means the same thing
    in every harbor.
    """

    u: float = 0.5  # m/s
    v: float = 0.25  # m/s
    r: float = 0.2  # rad/s
    position: float = 5.0  # m


@dataclass(frozen=True)
class BerthTask:
    """Target, berth zone, reward weights and success thresholds (CONVENTIONS §2-3 *defaults*)."""

    target: tuple[float, ...] = TARGET_STATE
    zone_center: tuple[float, float] = (0.65, 1.0)
    zone_length: float = 1.0  # along X (before rotation by zone_angle)
    zone_width: float = 0.5  # along Y
    zone_angle: float = 0.0  # rad
    weights: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)  # diagonal of W in eq. (45)
    action_change_weight: float = 0.1  # eq. (45)
    termination_penalty: float = -150.0  # CONVENTIONS §3
    max_steps: int = 150  # T
    success_speed: float = 0.05  # m/s
    success_heading: float = math.radians(15.0)  # rad
    scale: ObservationScale = field(default_factory=ObservationScale)

    def to_dict(self) -> dict:
        return asdict(self)


def wrap_angle(angle: Array) -> Array:
    """Wrap to (-pi, pi]."""
    return math.pi - (math.pi - angle) % (2.0 * math.pi)


def state_error(state: Array, task: BerthTask) -> Array:
    """s - s_F with the heading error wrapped (CONVENTIONS §3)."""
    xp = array_module(state)
    err = state - _like(task.target, state)
    return xp.concatenate([err[..., :5], wrap_angle(err[..., 5:6])], -1)


def distance(state: Array, task: BerthTask) -> Array:
    """d_k = ||W (s_k - s_F)||_2 of eq. (45), the heading error wrapped."""
    xp = array_module(state)
    weighted = state_error(state, task) * _like(task.weights, state)
    return xp.sqrt((weighted * weighted).sum(-1))


def reward_from_distance(d: Array, action: Array, prev_action: Array, task: BerthTask) -> Array:
    """R(s_k, a_k) = -(d_k + log(d_k + 0.001)) - 0.1 ||a_k - a_{k-1}||, eq. (45) with the sign fixed."""
    xp = array_module(d)
    change = action - prev_action
    return -(d + xp.log(d + 0.001)) - task.action_change_weight * xp.sqrt((change * change).sum(-1))  # eq. (45)


def reward(state: Array, action: Array, prev_action: Array, task: BerthTask) -> Array:
    """Eq. (45) of a state and action (see :func:`reward_from_distance`)."""
    return reward_from_distance(distance(state, task), action, prev_action, task)


def observation(state: Array, prev_action: Array, task: BerthTask) -> Array:
    """Normalised state, psi as (sin, cos), plus the previous action: 9 numbers (CONVENTIONS §3).

    [u / s_u, v / s_v, r / s_r, (X - X_F) / s_p, (Y - Y_F) / s_p, sin psi, cos psi, tau_u_prev, tau_r_prev]
    """
    xp = array_module(state)
    sc = task.scale
    offset = _like((0.0, 0.0, 0.0, task.target[3], task.target[4]), state)
    scale = _like((sc.u, sc.v, sc.r, sc.position, sc.position), state)
    psi = state[..., 5:6]
    return xp.concatenate([(state[..., :5] - offset) / scale, xp.sin(psi), xp.cos(psi), prev_action], -1)


def in_berth_zone(state: Array, task: BerthTask) -> Array:
    """Reference point inside the (possibly rotated) berth rectangle."""
    xp = array_module(state)
    dx = state[..., 3] - task.zone_center[0]
    dy = state[..., 4] - task.zone_center[1]
    c, s = math.cos(task.zone_angle), math.sin(task.zone_angle)
    along = c * dx + s * dy
    across = -s * dx + c * dy
    return (xp.abs(along) <= 0.5 * task.zone_length) & (xp.abs(across) <= 0.5 * task.zone_width)


def final_errors(state: Array, task: BerthTask) -> tuple[Array, Array, Array]:
    """(position error m, |heading error| rad, speed m/s) of a final state."""
    xp = array_module(state)
    err = state_error(state, task)
    position = xp.sqrt(err[..., 3] ** 2 + err[..., 4] ** 2)
    speed = xp.sqrt(state[..., 0] ** 2 + state[..., 1] ** 2)
    return position, xp.abs(err[..., 5]), speed


def is_success(state: Array, task: BerthTask, crashed: Array | bool) -> Array:
    """Success at the final step: in the zone, slow, aligned, and never crashed (CONVENTIONS §2)."""
    xp = array_module(state)
    _, heading, speed = final_errors(state, task)
    ok = in_berth_zone(state, task) & (speed < task.success_speed) & (heading < task.success_heading)
    return ok & ~xp.asarray(crashed)


_CONSTANTS: dict[tuple, np.ndarray] = {}


def _like(values: tuple[float, ...], ref: Array) -> Array:
    """A constant vector with the dtype and device of ``ref``.

    numpy constants are made once and kept (read-only); tensors are made per call, so that a
    cached tensor can never leak out of a torch trace or export.
    """
    if not isinstance(ref, np.ndarray):
        return array_module(ref).asarray(values, dtype=ref.dtype, device=ref.device)
    key = (values, ref.dtype)
    const = _CONSTANTS.get(key)
    if const is None:
        const = _CONSTANTS[key] = np.asarray(values, dtype=ref.dtype)
        const.flags.writeable = False
    return const


def task_from_harbor(harbor: object, **overrides: object) -> BerthTask:
    """The task of a harbor (:class:`fmu.harbor.Harbor`): its target and berth zone, other fields default."""
    return BerthTask(**{**harbor.berth_task_fields(), **overrides})  # type: ignore[attr-defined]
