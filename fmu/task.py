"""The berthing task core: every rule of the task in one place, numpy only (imports numpy and fmu).

This module is the bottom of the stack. The gymnasium env, the batched env, MPBE (``rlfd``), the
exported controller (its C observation constants are written from here by ``rlfd.export.export``, its ONNX
graph calls :func:`state_features`) and the viewer (``visualization.layout`` draws
:func:`redundancy_margin`'s zero line) all take the task from here, so each rule has one home:

- the task constants (observation scales and clip, observation dtype, T, reward weights, the
  termination penalty, the success thresholds) and :class:`BerthTask`, which carries them per harbor;
- the observation (README.md "The model and the task"; docs/export.md, the policy mu(s, a_prev));
- the reward, eq. (45) of the paper with the sign fixed (README.md);
- success: the berthed criteria at the final step, and the marked place of the operating limits;
- mooring (``BerthTask.moor_at_berth``, off by default): the lines are made fast at the first
  berthed state, and the ship is held there (:func:`moored`) until T (docs/robustness.md);
- the drift in the observation (``BerthTask.observe_drift``, off by default): the disturbance that
  explains the last step (:func:`disturbance_estimate`), three more observation numbers;
- the divergence guard (docs/reliability.md);
- the redundancy rule (docs/harbor-format.md, "Geometry the simulation uses").

Like ``fmu.twin`` the formulas are array-generic: numpy arrays, and torch tensors through
``fmu.twin.array_module`` without importing torch here. ``rlfd.task`` is the torch side: it
re-exports these and holds the torch mirrors of the two numpy-only rules (divergence guard,
redundancy rule), tested equal to them in tests/test_task_core.py. Shapes: (..., 6) for states
[u, v, r, X, Y, psi], (..., 2) for actions [tau_u, tau_r].
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from fmu.limits import OperatingLimits, violates_redundancy
from fmu.twin import Array, array_module
from fmu.vessel import TARGET_STATE

if TYPE_CHECKING:  # fmu.harbor.harbor may import this module; the rules take a harbor by duck typing
    from fmu.harbor.harbor import Harbor

# ================================================================ task constants

STATE_DIM = 6
ACT_DIM = 2
OBS_DIM = 9  # see observation(); a task with observe_drift adds DRIFT_DIM (BerthTask.obs_dim)
DRIFT_DIM = 3  # the disturbance estimate [tau_d_u, tau_d_v, tau_d_r] (disturbance_estimate)
DRIFT_SCALE = (0.2, 0.5, 0.1)  # N, N, N m: a current of 10 % of the top speed gives about 0.5, 0.5 and up to 1

# Observation: fixed scales (no running statistics), obs = value / scale (README.md).
SCALE_U = 0.5  # m/s
SCALE_V = 0.25  # m/s
SCALE_R = 0.2  # rad/s
SCALE_POSITION = 5.0  # m, for X - X_F and Y - Y_F
OBS_BOUND = 100.0  # every observation entry is clipped to [-OBS_BOUND, OBS_BOUND]
OBS_DTYPE = np.float32  # the env's observations (and so the actor's inputs) are float32

MAX_STEPS = 150  # T: reaching it truncates the episode (bootstrap through it)
MAX_SEED = 2**32 - 1  # a seed of a run or a simulation: np.random.seed's range, and one a sidecar's JSON can hold

# Reward, eq. (45): R = -(d + log(d + DISTANCE_LOG_OFFSET)) - ACTION_CHANGE_WEIGHT ||a_k - a_{k-1}||
REWARD_WEIGHTS = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)  # diagonal of W, SI units
ACTION_CHANGE_WEIGHT = 0.1
DISTANCE_LOG_OFFSET = 0.001
# A one-off reward for a contact, boundary violation or divergence, large enough that crashing
# never beats staying out: at most -(worst per-step cost) / (1 - gamma), about -131 here.
TERMINATION_PENALTY = -150.0

# Berthed at the final step (defaults): in the berth zone, slower than this, heading error below this.
SUCCESS_SPEED = 0.05  # m/s, sqrt(u^2 + v^2)
SUCCESS_HEADING = math.radians(15.0)  # rad, |wrapped heading error|


@dataclass(frozen=True)
class ObservationScale:
    """Fixed scales of the observation (no running statistics): obs = value / scale.

    Positions are taken relative to the berth target, so one policy input means the same thing
    in every harbor.
    """

    u: float = SCALE_U
    v: float = SCALE_V
    r: float = SCALE_R
    position: float = SCALE_POSITION


@dataclass(frozen=True)
class BerthTask:
    """Target, berth zone, reward weights, termination penalty, T and success thresholds of one harbor."""

    target: tuple[float, ...] = TARGET_STATE
    zone_center: tuple[float, float] = (0.65, 1.0)
    zone_length: float = 1.0  # along X (before rotation by zone_angle)
    zone_width: float = 0.5  # along Y
    zone_angle: float = 0.0  # rad
    weights: tuple[float, ...] = REWARD_WEIGHTS  # diagonal of W in eq. (45)
    action_change_weight: float = ACTION_CHANGE_WEIGHT  # eq. (45)
    termination_penalty: float = TERMINATION_PENALTY
    max_steps: int = MAX_STEPS  # T
    success_speed: float = SUCCESS_SPEED  # m/s
    success_heading: float = SUCCESS_HEADING  # rad
    scale: ObservationScale = field(default_factory=ObservationScale)
    limits: OperatingLimits = field(default_factory=OperatingLimits)
    # Mooring: at the first berthed state the lines are made fast and the ship is held there, at rest,
    # until T (success is still judged at the final step). Off: the paper's task, in which the ship
    # must still be berthed at T under its own control (docs/robustness.md, "Mooring").
    moor_at_berth: bool = False
    # The drift in the observation: the last step's disturbance estimate (disturbance_estimate), scaled by
    # DRIFT_SCALE, after the 9 numbers of still water. Off: the paper's observation (docs/robustness.md, "The drift").
    observe_drift: bool = False

    @property
    def obs_dim(self) -> int:
        """The observation's length: OBS_DIM, plus DRIFT_DIM with ``observe_drift``."""
        return OBS_DIM + (DRIFT_DIM if self.observe_drift else 0)

    def to_dict(self) -> dict:
        return asdict(self)


def task_from_harbor(harbor: Harbor, **overrides: object) -> BerthTask:
    """The task of a harbor (:class:`fmu.harbor.harbor.Harbor`): its target and berth zone, other fields default."""
    return BerthTask(**{**harbor.berth_task_fields(), **overrides})  # type: ignore[arg-type]


# ================================================================ observation

# obs = [u / s_u, v / s_v, r / s_r, (X - X_F) / s_p, (Y - Y_F) / s_p, sin psi, cos psi, tau_u_prev, tau_r_prev]:
# OBS_AFFINE entries (state[i] - offset[i]) / scale[i], then sin and cos of state[OBS_HEADING], then the
# previous action (the reward depends on it, so the observation carries it). The C controller and the
# ONNX graph use exactly this layout with the constants of observation_constants().
OBS_AFFINE = 5
OBS_HEADING = 5


def observation_constants(task: BerthTask) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(offset, scale) of the first OBS_AFFINE entries: obs_i = (s_i - offset_i) / scale_i."""
    sc = task.scale
    return (0.0, 0.0, 0.0, task.target[3], task.target[4]), (sc.u, sc.v, sc.r, sc.position, sc.position)


def state_features(state: Array, extra: Array, offset: Array, scale: Array) -> Array:
    """(s[:5] - offset) / scale, sin psi, cos psi, then ``extra``: the observation's layout (numpy or torch).

    With ``extra`` the previous action this is the observation; the learned dynamics model feeds
    it the action instead (rlfd.mpbe.dynamics)."""
    xp = array_module(state)
    psi = state[..., OBS_HEADING:OBS_HEADING + 1]
    return xp.concatenate([(state[..., :OBS_AFFINE] - offset) / scale, xp.sin(psi), xp.cos(psi), extra], -1)


def drift_features(drift: Array) -> Array:
    """The observation's drift entries: a disturbance estimate (..., 3) divided by DRIFT_SCALE and clipped to
    [-OBS_BOUND, OBS_BOUND] like every entry (numpy or torch; what f_hat and MPBE's C rollout take too)."""
    return array_module(drift).clip(drift / _like(DRIFT_SCALE, drift), -OBS_BOUND, OBS_BOUND)


def observation(state: Array, prev_action: Array, task: BerthTask, drift: Array | None = None) -> Array:
    """The task's observation numbers before the clip, in the dtype of ``state`` (numpy or torch): the 9
    of still water, then with ``observe_drift`` :func:`drift_features` of ``drift`` (..., 3; zero when None)."""
    offset, scale = observation_constants(task)
    extra = prev_action
    if task.observe_drift:
        xp = array_module(state)
        features = (xp.zeros_like(state[..., :DRIFT_DIM]) if drift is None
                    else drift_features(xp.broadcast_to(xp.asarray(drift, dtype=state.dtype), state.shape[:-1] + (DRIFT_DIM,))))
        extra = xp.concatenate([prev_action, features], -1)
    return state_features(state, extra, _like(offset, state), _like(scale, state))


def clipped_observation(state: Array, prev_action: Array, task: BerthTask, drift: Array | None = None) -> Array:
    """:func:`observation` clipped to [-OBS_BOUND, OBS_BOUND], in the dtype of ``state`` (what MPBE's actor sees)."""
    return array_module(state).clip(observation(state, prev_action, task, drift), -OBS_BOUND, OBS_BOUND)


def observe(state: np.ndarray, prev_action: np.ndarray, task: BerthTask, drift: np.ndarray | None = None) -> np.ndarray:
    """The environment's observation: :func:`observation` in float64, clipped, cast to OBS_DTYPE."""
    obs = observation(np.asarray(state, dtype=float), np.asarray(prev_action, dtype=float), task,
                      None if drift is None else np.asarray(drift, dtype=float))
    return np.clip(obs, -OBS_BOUND, OBS_BOUND, out=obs).astype(OBS_DTYPE)


def observation_c_defines(task: BerthTask) -> list[str]:
    """The observation's constants as C (for the controller FMU's generated header, fmu/c/controller/observation.h).

    Doubles are written with ``repr``, which round-trips, so C divides by the same numbers."""
    offset, scale = observation_constants(task)

    def numbers(values: tuple[float, ...]) -> str:
        return ", ".join(repr(float(x)) for x in values)

    drift = DRIFT_DIM if task.observe_drift else 0
    return [
        f"#define OBS_DIM {task.obs_dim}",
        f"#define OBS_AFFINE {OBS_AFFINE}",
        f"#define OBS_HEADING {OBS_HEADING}",
        f"static const double OBS_OFFSET[OBS_AFFINE] = {{{numbers(offset)}}};",
        f"static const double OBS_SCALE[OBS_AFFINE] = {{{numbers(scale)}}};",
        f"#define OBS_DRIFT {drift}",  # the drift entries after the previous action (drift_features), or none
        *([f"static const double OBS_DRIFT_SCALE[OBS_DRIFT] = {{{numbers(DRIFT_SCALE)}}};"] if drift else []),
        f"#define OBS_BOUND {float(OBS_BOUND)!r}",
        f"#define OBS_ROUND_TO_FLOAT32 {int(np.dtype(OBS_DTYPE) == np.float32)}",
    ]


# ================================================================ reward, eq. (45)


def wrap_angle(angle: Array) -> Array:
    """Wrap to (-pi, pi]."""
    return math.pi - (math.pi - angle) % (2.0 * math.pi)


def state_error(state: Array, task: BerthTask) -> Array:
    """s - s_F with the heading error wrapped (psi itself is never wrapped)."""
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
    return -(d + xp.log(d + DISTANCE_LOG_OFFSET)) - task.action_change_weight * xp.sqrt((change * change).sum(-1))


def reward(state: Array, action: Array, prev_action: Array, task: BerthTask) -> Array:
    """Eq. (45) of a state and action (see :func:`reward_from_distance`); a crash pays
    ``task.termination_penalty`` instead (the env, the batched env and MPBE apply it)."""
    return reward_from_distance(distance(state, task), action, prev_action, task)


# ================================================================ success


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


def is_berthed(state: Array, task: BerthTask, crashed: Array | bool) -> Array:
    """Berthed at the final step: in the zone, slow, aligned, and no contact, boundary violation or
    divergence during the episode (``crashed``)."""
    xp = array_module(state)
    _, heading, speed = final_errors(state, task)
    ok = in_berth_zone(state, task) & (speed < task.success_speed) & (heading < task.success_heading)
    return ok & ~xp.asarray(crashed)


def moored(state: Array) -> Array:
    """The state of a ship held by its lines: the pose of ``state``, at rest (u = v = r = 0)."""
    xp = array_module(state)
    return xp.concatenate([xp.zeros_like(state[..., :3]), state[..., 3:]], -1)


def is_success(state: Array, task: BerthTask, crashed: Array | bool, limit_violations: Array | int = 0) -> Array:
    """Success: :func:`is_berthed` and no limit violation during the episode."""
    xp = array_module(state)
    return is_berthed(state, task, crashed) & (xp.asarray(limit_violations) == 0)


# ================================================================ divergence guard
# Not the operating limits of the task: these are far beyond them. A state beyond them, or a
# non-finite one, is "diverged": the env terminates with the crash penalty, MPBE masks the
# sequence, and ``berth simulate`` stops and reports ``diverged`` (docs/reliability.md).
DIVERGED_SPEED = 10.0  # m/s, |u| and |v|
DIVERGED_YAW_RATE = 5.0  # rad/s, |r|


def is_sane(state: list[float] | tuple[float, ...]) -> bool:
    """One state [u, v, r, X, Y, psi]: finite and inside the divergence guard (NaN fails every comparison)."""
    u, v, r, x, y, psi = state
    return (abs(u) <= DIVERGED_SPEED and abs(v) <= DIVERGED_SPEED and abs(r) <= DIVERGED_YAW_RATE
            and all(map(math.isfinite, (x, y, psi))))


_GUARD = np.array([DIVERGED_SPEED, DIVERGED_SPEED, DIVERGED_YAW_RATE])  # |u|, |v|, |r|


def diverged_mask(states: np.ndarray) -> np.ndarray:
    """Per state of an (..., 6) array: non-finite or beyond the divergence guard. (A NaN or infinite
    u, v or r fails its ``<=`` test, so only X, Y and psi need the finiteness test; MPBE calls this
    at every planned step, so it is written in few operations.)"""
    states = np.asarray(states, dtype=float)
    sane = (np.abs(states[..., :3]) <= _GUARD).all(-1) & np.isfinite(states[..., 3:]).all(-1)
    return ~sane


# ================================================================ redundancy rule
# The reference point (the bow) closer than the harbor's redundancy distance delta to any wall or
# obstacle edge, or outside free water, is a boundary violation (docs/harbor-format.md). The
# geometry (signed clearance of points) is Harbor.reference_clearance; the rule is here.

Rule = Callable  # states (..., 6) -> bool (...)


def redundancy_margin(harbor: Harbor, points: np.ndarray) -> np.ndarray:
    """(N,) reference clearance minus delta of points (N, 2): a violation where it is negative.
    Its zero line is the edge of the region the reference point must stay in (the viewer draws it)."""
    return harbor.reference_clearance(points) - harbor.redundancy_distance


def boundary_violation(harbor: Harbor, points: np.ndarray) -> np.ndarray:
    """(N,) booleans: the redundancy rule for reference points (N, 2)."""
    return violates_redundancy(harbor.reference_clearance(points), harbor.redundancy_distance)


def redundancy_bounds(harbor: Harbor) -> tuple[float, float, float, float] | None:
    """(x_min, x_max, y_min, y_max) when the rule is a box test (an obstacle-free axis-aligned
    rectangle of water, like the paper's: X in [0.5, 9.5], Y in [0.5, 5.5]), else None."""
    water = np.asarray(harbor.water, dtype=float)
    xs, ys = np.unique(water[:, 0]), np.unique(water[:, 1])
    if harbor.obstacles or len(water) != 4 or len(xs) != 2 or len(ys) != 2:
        return None
    d = harbor.redundancy_distance
    return (xs[0] + d, xs[1] - d, ys[0] + d, ys[1] - d)


def box_rule(bounds: tuple[float, float, float, float]) -> Rule:
    """The rule of :func:`redundancy_bounds`: the reference point outside [x_min, x_max] x [y_min, y_max]
    (numpy or torch; a non-finite point is not flagged here, the divergence guard catches it)."""
    x_min, x_max, y_min, y_max = bounds

    def violates(state):
        x, y = state[..., 3], state[..., 4]
        return (x < x_min) | (x > x_max) | (y < y_min) | (y > y_max)

    violates.array_generic = True  # type: ignore[attr-defined]
    violates.bounds = bounds  # type: ignore[attr-defined]  (MPBE's C rollout tests the same box)
    return violates


def point_violation(harbor: Harbor, points: np.ndarray) -> np.ndarray:
    """(...) booleans for reference points (..., 2): :func:`boundary_violation`, with non-finite
    points counted as violations."""
    points = np.asarray(points, dtype=float)
    flat = points.reshape(-1, 2)
    flags = np.ones(len(flat), dtype=bool)
    ok = np.isfinite(flat).all(1)
    flags[ok] = boundary_violation(harbor, flat[ok])
    return flags.reshape(points.shape[:-1])


def redundancy_rule(harbor: Harbor) -> Rule:
    """The harbor's redundancy rule on states (..., 6) -> (...) booleans: the box test for an
    obstacle-free rectangle, else :func:`point_violation` of the reference points (numpy only).
    rlfd.task.redundancy_rule takes torch tensors too."""
    bounds = redundancy_bounds(harbor)
    if bounds is not None:
        return box_rule(bounds)

    def violates(state: np.ndarray) -> np.ndarray:
        return point_violation(harbor, state[..., 3:5])

    violates.array_generic = False  # type: ignore[attr-defined]
    return violates


# ================================================================ helpers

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
