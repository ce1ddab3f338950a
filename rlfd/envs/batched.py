"""A batched numpy twin of ``USVBerthing-v0`` for fast rollouts of many ships at once.

Same dynamics (eq. 5), reward (eq. 45), termination penalty, boundary rule, divergence guard and
success test as :class:`rlfd.envs.berthing.BerthingEnv`, all from the task core ``fmu/task.py``;
hull-polygon contact is left to the FMU environment (the redundancy rule on the reference point
still applies). Finished ships stay frozen (reward 0) until :meth:`reset`. With
``limit_handling="governor"`` every action passes the rate governor (``fmu.limits.govern``) first, as
in a governed run's env, but without the governor's one-step estimate (``governor_estimate`` of
BerthingEnv: these ships see a constant disturbance at most); ``terminate`` is for training envs
only and is not offered here. With the task's ``moor_at_berth`` a ship's first berthed state moors it,
as in BerthingEnv: held there at rest (``fmu.task.moored``) and no longer integrated, its reward still
paid from the held state until T (``info["moored"]``, ``info["moored_at"]``: the step, NaN if none).
With ``observe_drift`` each ship observes its last step's disturbance estimate, as in BerthingEnv.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fmu.arrays import finite_array, real_array
from fmu.harbor.harbor import Harbor, resolve_harbor
from rlfd.config import ConfigError
from rlfd.envs.berthing import check_settings
from fmu.task import DRIFT_DIM, BerthTask, diverged_mask, distance, final_errors, in_berth_zone, is_berthed, is_success, moored, observe, reward, task_from_harbor
from fmu.limits import GOVERNOR_MARGIN, disturbance_estimate, exceeds_limits, govern, violates_redundancy
from fmu.twin import integrate
from fmu.vessel import ACTION_HIGH, ACTION_LOW, EULER, PAPER_VESSEL, VesselParams

MAX_ENVS = 10_000_000  # ships: about 1 GB of state and bookkeeping arrays


class BatchedBerthingEnv:
    """``num_envs`` independent berthing episodes stepped as one array computation."""

    def __init__(
        self,
        num_envs: int,
        harbor: str | Path | Harbor | None = None,
        task: BerthTask | None = None,
        vessel: VesselParams = PAPER_VESSEL,
        disturbance: Any = None,
        limit_handling: str = "none",
        governor_margin: float = GOVERNOR_MARGIN,
    ) -> None:
        check_settings(limit_handling=limit_handling, governor_margin=governor_margin)
        if limit_handling not in ("none", "governor"):
            raise ConfigError("limit_handling", "must be none or governor here (terminate ends training episodes of "
                              f"BerthingEnv), got {limit_handling!r}")
        if not (isinstance(num_envs, (int, np.integer)) and not isinstance(num_envs, (bool, np.bool_))
                and 1 <= num_envs <= MAX_ENVS):
            raise ConfigError("num_envs", f"must be an integer in [1, {MAX_ENVS:,}], got {num_envs!r}")
        self.limit_handling, self.governor_margin = limit_handling, float(governor_margin)
        self.num_envs = int(num_envs)
        self.harbor = resolve_harbor(harbor)
        self.task = task if task is not None else task_from_harbor(self.harbor)
        self.vessel = vessel
        self.disturbance = None if disturbance is None else finite_array(disturbance, "disturbance", (self.num_envs, 3),
                                                                         broadcast=True)  # BerthingEnv's check, per ship
        self.state = np.zeros((self.num_envs, 6))
        self.prev_action = np.zeros((self.num_envs, 2))
        self.done = np.zeros(self.num_envs, dtype=bool)
        self.crashed = np.zeros(self.num_envs, dtype=bool)
        self.limit_violations = np.zeros(self.num_envs, dtype=np.int64)
        self.moored_at = np.full(self.num_envs, np.nan)  # the step at which each ship's lines were made fast
        self.drift = np.zeros((self.num_envs, DRIFT_DIM))  # each ship's last disturbance estimate (observe_drift)
        self.steps = 0

    def reset(self, states: Any = None, case: int = 1) -> np.ndarray:
        """Start every ship at ``states`` (N, 6; or one state (6,) for all) or, by default, at the harbor's start
        ``case``; states that are not finite real numbers of that shape are a UserError naming ``states``."""
        if states is None:
            states = np.asarray(self.harbor.start_state(case), dtype=float)
        self.state = np.array(finite_array(states, "states", (self.num_envs, 6), broadcast=True))  # NaN ran NaN episodes
        self.prev_action = np.zeros((self.num_envs, 2))
        self.done[:] = False
        self.crashed[:] = False
        self.limit_violations = exceeds_limits(self.state, self.task.limits).astype(np.int64)  # the start state counts
        self.moored_at = np.full(self.num_envs, np.nan)
        self.drift = np.zeros((self.num_envs, DRIFT_DIM))
        self.steps = 0
        return self.observe()

    def observe(self) -> np.ndarray:
        return observe(self.state, self.prev_action, self.task, self.drift)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        a = np.clip(real_array(actions, "actions").reshape(self.num_envs, 2), ACTION_LOW, ACTION_HIGH)
        if not np.all(np.isfinite(a)):
            raise ValueError("actions must be finite")
        if self.limit_handling == "governor":  # the controller's rate governor, as BerthingEnv applies it
            a = govern(self.state, a, self.task.limits, self.vessel, self.governor_margin)
        active = ~self.done
        r = reward(self.state, a, self.prev_action, self.task)  # eq. (45)
        new_state = integrate(self.state, a, integrator=EULER, params=self.vessel, disturbance=self.disturbance)
        held = ~np.isnan(self.moored_at)
        new_state[held] = self.state[held]  # moored: the lines hold the ship where it berthed
        sane = ~diverged_mask(new_state)  # the divergence guard (fmu.task)
        clearance = np.full(self.num_envs, -np.inf)
        clearance[sane] = self.harbor.reference_clearance(new_state[sane, 3:5])
        violation = violates_redundancy(clearance, self.harbor.redundancy_distance)  # the redundancy rule (fmu.task)
        terminated = active & (violation | ~sane)
        r = np.where(terminated, self.task.termination_penalty, r)  # a crash never pays
        r = np.where(active, r, 0.0)
        self.steps += 1
        truncated = active & ~terminated & (self.steps >= self.task.max_steps)
        if self.task.observe_drift:  # what explains the step of each ship that moved (before any mooring holds it)
            moved = active & sane & ~held
            self.drift[moved] = disturbance_estimate(self.state[moved], a[moved], new_state[moved], self.vessel)
        if self.task.moor_at_berth:  # the lines are made fast at the first berthed state
            berths = active & ~terminated & ~held & is_berthed(new_state, self.task, False)
            new_state[berths] = moored(new_state[berths])
            self.moored_at[berths] = self.steps
        keep = active & sane
        self.state[keep] = new_state[keep]
        self.prev_action[active] = a[active]
        self.crashed |= terminated
        self.limit_violations += keep & exceeds_limits(self.state, self.task.limits)  # operating limits (fmu.task)
        self.done |= terminated | truncated
        position, heading, speed = final_errors(self.state, self.task)
        info = {
            "state": self.state.copy(),
            "distance": distance(self.state, self.task),
            "boundary_violation": active & violation,
            "diverged": active & ~sane,
            "in_berth_zone": in_berth_zone(self.state, self.task),
            "berthed": is_berthed(self.state, self.task, self.crashed),
            "success": is_success(self.state, self.task, self.crashed, self.limit_violations),
            "limit_violations": self.limit_violations.copy(),
            "final_position_error": position,
            "final_heading_error": heading,
            "final_speed": speed,
            "moored": ~np.isnan(self.moored_at),
            "moored_at": self.moored_at.copy(),
        }
        return self.observe(), r, terminated, truncated, info
