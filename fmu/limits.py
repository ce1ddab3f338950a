"""The limits a harbour sets on a berthing, below the task core (:mod:`fmu.task`) and the harbour
(:mod:`fmu.harbor.harbor`), which both read them: the operating limits (docs/harbor-format.md
``limits``; counted, reported, and they deny success), keeping them in training (the rate governor
and the disturbance estimate, docs/training.md), and the redundancy rule on clearances
(docs/harbor-format.md, "Geometry the simulation uses"). numpy and array-generic like the task core."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fmu.twin import Array, array_module
from fmu.vessel import ACTION_HIGH, ACTION_LOW, PAPER_VESSEL, VesselParams


@dataclass(frozen=True)
class OperatingLimits:
    """The operating limits of a harbor (docs/harbor-format.md ``limits``): the paper's s_max by default."""

    yaw_rate: float = math.radians(5.0)  # rad/s, |r|
    surge: float = 1.0  # m/s, |u|
    sway: float = 1.0  # m/s, |v|


# ---------------------------------------------------------------- operating limits
# The paper's operating limits (section 5.1, s_min/s_max): |r| <= 5 deg/s, |u| <= 1 m/s, |v| <= 1 m/s
# over the whole episode (docs/conventions.md §2; the lower bound 0 of u and v read as a magnitude
# bound: sway changes sign with the turn, and astern thrust is allowed). A harbor file may override
# them. A state beyond a limit is a limit violation: counted, reported, and it denies success.
OPERATING_LIMIT_YAW_RATE = OperatingLimits.yaw_rate  # rad/s, |r|: 5 deg/s


OPERATING_LIMIT_SPEED = OperatingLimits.surge  # m/s, |u| and |v|


def exceeds_limits(state: Array, limits: OperatingLimits) -> Array:
    """Per state (..., 6): beyond an operating limit (|r|, |u| or |v|). NaN counts as beyond."""
    xp = array_module(state)
    within = ((xp.abs(state[..., 2]) <= limits.yaw_rate) & (xp.abs(state[..., 0]) <= limits.surge)
              & (xp.abs(state[..., 1]) <= limits.sway))
    return ~within


class LimitMonitor:
    """An episode's record of the operating limits, state by state (the start state included):
    ``max_yaw_rate`` (deg/s), ``max_speed`` (m/s, sqrt(u^2 + v^2)), ``limit_violations`` (states
    beyond a limit) and ``heading_change`` (deg, the total |delta psi|, psi not wrapped)."""

    def __init__(self, limits: OperatingLimits) -> None:
        self.limits = limits
        self.reset(None)

    def reset(self, state: np.ndarray | None) -> None:
        self.max_yaw_rate, self.max_speed, self.violations, self.heading_change = 0.0, 0.0, 0, 0.0
        self._psi: float | None = None
        if state is not None:
            self.update(state)

    def update(self, state: np.ndarray) -> None:
        u, v, r, psi = float(state[0]), float(state[1]), float(state[2]), float(state[5])
        self.max_yaw_rate = max(self.max_yaw_rate, abs(r))
        self.max_speed = max(self.max_speed, math.hypot(u, v))
        self.violations += bool(exceeds_limits(np.asarray(state, dtype=float), self.limits))
        if self._psi is not None:
            self.heading_change += abs(psi - self._psi)
        self._psi = psi

    def summary(self) -> dict[str, float | int]:
        return {"max_yaw_rate": math.degrees(self.max_yaw_rate), "max_speed": self.max_speed,
                "limit_violations": int(self.violations), "heading_change": math.degrees(self.heading_change)}


def limit_summary(states: np.ndarray, limits: OperatingLimits) -> dict[str, float | int]:
    """:class:`LimitMonitor`'s summary of a whole trajectory (T + 1, 6) at once."""
    states = np.asarray(states, dtype=float)
    if not len(states):
        return {"max_yaw_rate": 0.0, "max_speed": 0.0, "limit_violations": 0, "heading_change": 0.0}
    with np.errstate(invalid="ignore"):
        return {"max_yaw_rate": math.degrees(float(np.max(np.abs(states[:, 2])))),
                "max_speed": float(np.max(np.hypot(states[:, 0], states[:, 1]))),
                "limit_violations": int(exceeds_limits(states, limits).sum()),
                "heading_change": math.degrees(float(np.sum(np.abs(np.diff(states[:, 5])))))}


# ---------------------------------------------------------------- keeping the limits in training
# How a run keeps the operating limits (docs/conventions.md §2, chosen by measurement in
# docs/results/hp_limits.md): "none" only reports them; "terminate" ends a training episode at the first
# state beyond a limit with the termination penalty, as a boundary violation is handled; "governor"
# puts the rate governor below in the controller's action path, in training, in evaluation and in
# the exported controller (FMU and ONNX).
LIMIT_HANDLING = ("none", "terminate", "governor")


GOVERNOR_MARGIN = 0.9  # the governor holds the next |r| within this fraction of the yaw-rate limit


def govern(state: Array, action: Array, limits: OperatingLimits, params: VesselParams = PAPER_VESSEL,
           margin: float = GOVERNOR_MARGIN, step: float = 1.0, yaw_disturbance: Array | None = None) -> Array:
    """The rate governor: ``action`` (..., 2), within [-1, 1], with tau_r capped so that the yaw rate
    eq. (5) predicts one ``step`` ahead of ``state`` (..., 6) stays within ``margin`` times the
    yaw-rate limit; then saturated at [-1, 1] again (when the actuator cannot hold the cap it
    brakes the turn as hard as it can). The thrust passes unchanged: with this hull the speed
    limits never bind. Array-generic (numpy or torch); exact for the vessel's own Euler step of
    ``step`` seconds with no disturbance, or with the yaw moment ``yaw_disturbance`` (N m, tau_d_r of
    eq. (4); for example :func:`yaw_disturbance_estimate`) when it is given."""
    xp = array_module(action)
    p = params
    u, v, r = state[..., 0], state[..., 1], state[..., 2]
    cap = margin * limits.yaw_rate
    free = (p.m11 - p.m22) * u * v - p.d33 * r  # the yaw moment without tau_r, eq. (4)
    if yaw_disturbance is not None:
        free = free + yaw_disturbance
    # eq. (5): r' = r + step (free + tau_r) / m33, so |r'| <= cap  <=>  lo <= tau_r <= hi
    lo = p.m33 * (-cap - r) / step - free
    hi = p.m33 * (cap - r) / step - free
    tau_r = xp.clip(xp.minimum(xp.maximum(action[..., 1], lo), hi), ACTION_LOW, ACTION_HIGH)
    return xp.stack([action[..., 0], tau_r], -1)


def disturbance_estimate(prev_state: Array, prev_action: Array, state: Array, params: VesselParams = PAPER_VESSEL,
                         step: float = 1.0) -> Array:
    """The disturbance tau_d = [tau_d_u, tau_d_v, tau_d_r] (N, N, N m, body frame) that explains the last
    step: the residual of eq. (5) from s_{k-1} with the applied action to s_k, M (nu_k - nu_{k-1}) / step
    minus the still-water forces of eq. (3)-(4) at s_{k-1}. Exact (to rounding) for the vessel's own
    Euler step under a disturbance held over the step, as the environment FMU gives it; 0 up to rounding
    in still water. Its yaw entry is :func:`yaw_disturbance_estimate`'s. Array-generic."""
    xp = array_module(state)
    p = params
    u, v, r = prev_state[..., 0], prev_state[..., 1], prev_state[..., 2]
    return xp.stack([p.m11 * (state[..., 0] - u) / step - (p.m22 * v * r - p.d11 * u + prev_action[..., 0]),
                     p.m22 * (state[..., 1] - v) / step - (-p.m11 * u * r - p.d22 * v),
                     yaw_disturbance_estimate(prev_state, prev_action[..., 1], state, params, step)], -1)


def yaw_disturbance_estimate(prev_state: Array, prev_tau_r: Array, state: Array, params: VesselParams = PAPER_VESSEL,
                             step: float = 1.0) -> Array:
    """The yaw moment tau_d_r (N m) that explains the last step: m33 (r_k - r_{k-1}) / step minus the
    still-water yaw moment of eq. (4) at s_{k-1} with the applied tau_r (the residual of eq. (5); 0 up
    to rounding in still water). A one-step estimate for :func:`govern` under a slowly varying disturbance."""
    p = params
    u, v, r = prev_state[..., 0], prev_state[..., 1], prev_state[..., 2]
    return p.m33 * (state[..., 2] - r) / step - ((p.m11 - p.m22) * u * v - p.d33 * r + prev_tau_r)


def violates_redundancy(clearance: Array, redundancy_distance: float) -> Array:
    """The redundancy rule on reference clearances (signed, m): clearance < delta."""
    return clearance < redundancy_distance
