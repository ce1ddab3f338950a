"""``USVBerthing-v0``: the berthing task as a gymnasium environment over the co-simulation.

One step (README.md "The model and the task", docs/cosimulation.md): the action a_k (clipped to
[-1, 1]) drives the vessel from s_k to s_{k+1}; the harbor layer poses the hull at s_{k+1} and
reports contact and clearance; the reward is R(s_k, a_k) of eq. (45), replaced by the termination
penalty when the step ends in a contact, a boundary violation or a diverged state. Reaching T steps
truncates (bootstrap through it).

``limit_handling`` (docs/conventions.md §2): ``"governor"`` passes the clipped action through the
rate governor (``fmu.limits.govern``) before the vessel; the governed action is the one applied,
rewarded and observed as the previous action, and ``info["governed_actions"]`` counts the steps it
changed. ``"terminate"`` ends the episode with the termination penalty at the first state beyond an
operating limit (``info["limit_violation"]``), as a boundary violation is handled. With
``governor_estimate`` the governor also adds the yaw moment that explains the last step
(``fmu.limits.yaw_disturbance_estimate``: a one-step estimate of a current's or wind's tau_d_r;
none at the first step), as the exported controller does. With the task's ``moor_at_berth`` the
first berthed state moors the ship: it is held there at rest (``fmu.task.moored``) and the vessel
is not stepped again until T (``info["moored"]``; ``info["moored_at"]`` on the last step). Every
rule of the task (observation, reward, success, divergence guard, the constants) comes from the
task core, ``fmu/task.py``; the redundancy rule is applied by the harbor layer of the backend.

``render_mode`` ``"rgb_array"``: ``render()`` returns the harbour-plane frame
(:mod:`visualization.frame`); ``"human"``: the frames in a matplotlib window (docs/viewer.md,
"Rendering the environment"). The last step's ``info`` has ``is_success`` beside ``success``
(stable-baselines3's name); ``gymnasium.make`` wraps the env in TimeLimit at T = 150, where it
truncates on its own (give ``max_episode_steps`` with another ``max_steps``).

Backends: ``fmu`` steps the vessel FMU and the pymunk harbor layer through :class:`fmu.cosim.master.Master`;
``twin`` steps the numpy twin and the same harbor layer in-process (faster, same semantics; runs
agree step by step, see tests).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from fmu.arrays import finite_array, real_array, shown
from fmu.harbor.approach import draw_pose
from fmu.harbor.collision import CheckResult
from fmu.environment.environment import DisturbanceProcess, DisturbanceSpec
from fmu.environment.environment_fmu import EnvironmentFMU, FMUDisturbance, parse_environment
from fmu.errors import UserError
from fmu.harbor.harbor import Harbor, resolve_harbor
from fmu.task import DRIFT_DIM, OBS_BOUND, OBS_DTYPE, BerthTask, distance, final_errors, in_berth_zone, is_berthed, is_sane, is_success, moored, observe, reward_from_distance, task_from_harbor
from fmu.limits import GOVERNOR_MARGIN, LimitMonitor, disturbance_estimate, exceeds_limits, govern, yaw_disturbance_estimate
from fmu.cosim.stepper import MAX_STEPS as MAX_EPISODE_STEPS  # a simulation's bound on its steps (docs/reliability.md)
from fmu.vessel import ACTION_HIGH, ACTION_LOW, PAPER_HULL, PAPER_VESSEL, Hull, VesselParams
from rlfd.envs.backends import Backend, make_backend

RENDER_MODES = ("rgb_array", "human")  # human: a matplotlib window of the rgb_array frames
RENDER_FPS = 10  # frames (steps of 1 s) per second of video: ten times real time


class BerthingEnv(gym.Env):
    """Berth the paper's USV (or a custom hull) in a harbor; observations and rewards of ``fmu.task``."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(
        self,
        case: int = 1,
        harbor: str | Path | Harbor | None = None,
        backend: str = "fmu",
        start_state: Any = None,
        disturbance: Any = None,
        environment: Any = None,
        task: BerthTask | None = None,
        vessel: VesselParams = PAPER_VESSEL,
        hull: Hull = PAPER_HULL,
        max_steps: int | None = None,
        limit_handling: str = "none",
        governor_margin: float = GOVERNOR_MARGIN,
        governor_estimate: bool = False,
        starts: str = "case",
        render_mode: str | None = None,
    ) -> None:
        check_settings(case=case, backend=backend, limit_handling=limit_handling, governor_margin=governor_margin,
                       governor_estimate=governor_estimate)
        if max_steps is not None:
            check_max_steps(max_steps)
        self.limit_handling, self.governor_margin = limit_handling, float(governor_margin)
        self.governor_estimate = bool(governor_estimate)
        self._last_step: tuple[np.ndarray, np.ndarray] | None = None  # (s_{k-1}, applied action) for the estimates
        self.harbor = resolve_harbor(harbor)
        self.harbor_file = str(Path(harbor).resolve()) if isinstance(harbor, (str, Path)) else None  # for a run's config
        self.case = case
        self.starts = _starts(starts, self.harbor, harbor)  # "case": every episode from ``case``; "approach": drawn per episode
        self.task = task if task is not None else task_from_harbor(self.harbor)
        if max_steps is not None:
            self.task = replace(self.task, max_steps=int(max_steps))
        self._start = self._start_state(case, start_state)
        self.disturbance = finite_array(disturbance, "disturbance", (3,)) if disturbance is not None else np.zeros(3)
        # a current and a wind (fmu.environment.environment's spec, drawn per episode) or a disturbance FMU
        # (fmu.environment.environment_fmu); the harbor's own by default
        spec = environment if environment is not None else self.harbor.environment
        if spec is not None and not isinstance(spec, (DisturbanceSpec, EnvironmentFMU)):
            spec = parse_environment(spec, "environment")
        self.environment = spec
        self._weather: DisturbanceProcess | FMUDisturbance | None = (
            None if spec is None else FMUDisturbance(spec) if isinstance(spec, EnvironmentFMU) else DisturbanceProcess(spec, vessel))
        self.hull = hull
        self.vessel = vessel
        self.backend_name = backend
        self._backend: Backend = make_backend(backend, self.harbor, hull, vessel)
        self.action_space = gym.spaces.Box(ACTION_LOW, ACTION_HIGH, shape=(2,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(self.task.obs_dim,), dtype=OBS_DTYPE)
        self.drift = np.zeros(DRIFT_DIM)  # the last step's disturbance estimate, observed with observe_drift
        self.state = self._start.copy()
        self.prev_action = np.zeros(2)
        self._distance = float(distance(self.state, self.task))
        self.steps = 0
        self.clipped_actions = 0
        self.governed_actions = 0
        self.limits = LimitMonitor(self.task.limits)  # the episode's record of the operating limits
        self.moored_at: int | None = None  # the step at which the lines were made fast (moor_at_berth)
        self._held: CheckResult | None = None  # the harbour check of the moored pose
        self._init_render(render_mode)

    # -- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        options = check_reset_options(options)
        start = self._start
        if "case" in options or "start_state" in options:
            start = self._start_state(options.get("case", self.case), options.get("start_state"))
        elif self.starts == "approach":  # a pose of the harbour's approach region, from the env's seeded generator
            # (options "reach" < 1: a curriculum's nearer poses, docs/harbor-format.md "A curriculum")
            start = draw_pose(self.harbor, self.harbor.approach, self.np_random, self.hull,
                              reach=_reach(options.get("reach", 1.0)))
        tau_d = self.disturbance
        if self._weather is not None:  # this episode's current and wind, from the env's seeded generator
            self._weather.reset(self.np_random)
            tau_d = self.disturbance + self._weather.forces(start)
        check = self._backend.reset(start, tau_d)
        if check.contact or check.boundary_violation:
            raise UserError(
                f"start pose {start[3:].tolist()} is not free in harbor {self.harbor.name!r}"
                f" ({'contact with ' + str(check.obstacle) if check.contact else 'inside the redundancy distance'})"
            )
        self.state = start.copy()
        self.prev_action = np.zeros(2)  # a_{-1} = 0, eq. (45)
        self._distance = float(distance(self.state, self.task))
        self.steps = 0
        self.clipped_actions = 0
        self.governed_actions = 0
        self.limits.reset(self.state)
        self._last_step = None
        self.drift = np.zeros(DRIFT_DIM)  # no step to explain yet
        self.moored_at, self._held = None, None
        info = {
            "state": self.state.tolist(),
            "prev_action": [0.0, 0.0],
            "distance": self._distance,
            "clearance": float(check.clearance),
            "contact": False,
            "boundary_violation": False,
            "in_berth_zone": bool(in_berth_zone(self.state, self.task)),
        }
        self._record_pose()
        return self._observe(self.state), info

    def applied_action(self, action: Any) -> np.ndarray:
        """The action the vessel would be given at the current state: clipped to [-1, 1] and, with
        the rate governor, governed (``step`` applies exactly this)."""
        return self._govern(np.clip(real_array(action, "action").reshape(2), ACTION_LOW, ACTION_HIGH))

    def _govern(self, action: np.ndarray) -> np.ndarray:
        """``action`` (within [-1, 1]) through the rate governor at the current state, if the env has it."""
        if self.limit_handling != "governor":
            return action
        return govern(self.state, action, self.task.limits, self.vessel, self.governor_margin,
                      yaw_disturbance=self.yaw_disturbance)

    @property
    def yaw_disturbance(self) -> float | None:
        """The governor's estimate of tau_d_r (N m) over the last step (``governor_estimate``), else None
        (also before the first step of an episode)."""
        if not self.governor_estimate or self._last_step is None:
            return None
        before, applied = self._last_step
        return float(yaw_disturbance_estimate(before, applied[1], self.state, self.vessel))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = real_array(action, "action").reshape(-1)  # complex, strings, None: refused (fmu.arrays)
        if a.shape != (2,):
            raise ValueError(f"action must have 2 numbers (tau_u, tau_r), got shape {np.shape(action)}")
        tau_u, tau_r = a.tolist()
        if not (math.isfinite(tau_u) and math.isfinite(tau_r)):
            raise ValueError(f"action must be finite, got {[tau_u, tau_r]}")
        if not (ACTION_LOW <= tau_u <= ACTION_HIGH and ACTION_LOW <= tau_r <= ACTION_HIGH):
            self.clipped_actions += 1
            tau_u, tau_r = min(max(tau_u, ACTION_LOW), ACTION_HIGH), min(max(tau_r, ACTION_LOW), ACTION_HIGH)
        clipped = np.array((tau_u, tau_r))
        governed = self._govern(clipped)  # the controller's rate governor (fmu.limits.govern), if any
        if governed[1] != tau_r:
            self.governed_actions += 1
            clipped, tau_r = governed, float(governed[1])
        r = float(reward_from_distance(self._distance, clipped, self.prev_action, self.task))  # R(s_k, a_k), eq. (45)
        before, drift = self.state, None
        if self._held is not None:  # moored: the lines hold the ship where it berthed (its last drift estimate stands)
            new_state, check = self.state.copy(), self._held
        else:
            if self._weather is not None:  # tau_d of s_k over the step, as the environment FMU gives it in the master
                self._backend.set_disturbance(self.disturbance + self._weather.forces(self.state))
            new_state, check = self._backend.step(clipped)
            if self._weather is not None:
                self._weather.advance(1.0)
            if self.task.observe_drift:  # what explains this step, before any mooring holds the ship
                drift = disturbance_estimate(before, clipped, new_state, self.vessel)
        self.steps += 1
        diverged = not is_sane(new_state.tolist())
        beyond = (self.limit_handling == "terminate" and not diverged
                  and bool(exceeds_limits(new_state, self.task.limits)))  # a limit ends training episodes
        crashed = bool(check.contact or check.boundary_violation or diverged or beyond)
        if (self.task.moor_at_berth and self._held is None and not crashed
                and bool(is_berthed(new_state, self.task, False))):  # the lines are made fast
            new_state, self._held, self.moored_at = moored(new_state), check, self.steps
        state_list = new_state.tolist()
        if crashed:
            r = self.task.termination_penalty  # a crash never pays (fmu.task.TERMINATION_PENALTY)
        terminated = crashed
        truncated = (not terminated) and self.steps >= self.task.max_steps
        self.prev_action = clipped
        if not diverged:
            self.state = new_state
            self._distance = float(distance(new_state, self.task))
            self.limits.update(new_state)
            self._last_step = (before, clipped)
            if drift is not None:
                self.drift = drift
        info: dict[str, Any] = {
            "state": state_list,
            "prev_action": [tau_u, tau_r],
            "distance": self._distance,
            "clearance": float(check.clearance),
            "contact": bool(check.contact),
            "boundary_violation": bool(check.boundary_violation),
            "diverged": diverged,
            "in_berth_zone": bool(in_berth_zone(self.state, self.task)),
            "clipped_actions": self.clipped_actions,
            "governed_actions": self.governed_actions,
            "limit_violation": beyond,
            "moored": self._held is not None,
        }
        if check.contact:
            info["obstacle"] = check.obstacle
            info["contact_point"] = list(check.contact_point)
        if terminated or truncated:
            position, heading, speed = final_errors(self.state, self.task)
            info["berthed"] = bool(is_berthed(self.state, self.task, crashed))
            info["success"] = bool(is_success(self.state, self.task, crashed, self.limits.violations))
            info.update(self.limits.summary())
            info["final_position_error"] = float(position)
            info["final_heading_error"] = float(heading)
            info["final_speed"] = float(speed)
            info["moored_at"] = self.moored_at
            info["is_success"] = info["success"]  # the name stable-baselines3's EvalCallback reads
        self._record_pose()
        return self._observe(self.state), r, terminated, truncated, info

    def weather_record(self) -> dict[str, Any]:
        """This episode's current and wind (or disturbance FMU parameters), for a trajectory sidecar."""
        if self._weather is None:
            raise RuntimeError("weather_record: the env has no environment")
        return self._weather.record()

    # -- rendering (docs/viewer.md, "Rendering the environment") ---------------------------------
    def _init_render(self, render_mode: str | None) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise UserError(f"render_mode must be one of {', '.join(RENDER_MODES)} or None, got {render_mode!r}",
                            field="render_mode")
        self.render_mode = render_mode
        self.track: list[tuple[float, float, float]] = []  # the episode's poses (X, Y, psi), drawn as its track
        self._renderer: Any = None
        self._window: Any = None
        if render_mode == "human":
            from visualization.frame import display_problem

            problem = display_problem()
            if problem is not None:  # said once, here; gymnasium's env checker also builds a human env
                gym.logger.warn(problem)

    def _record_pose(self) -> None:
        """Extend the track by the current pose (a new one at reset); in human mode show the frame."""
        if self.steps == 0:
            self.track = []
        self.track.append((float(self.state[3]), float(self.state[4]), float(self.state[5])))
        if self.render_mode == "human":
            self.render()

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the harbour-plane frame, (480, 640, 3) uint8; ``human``: show it in a window; None: nothing."""
        if self.render_mode is None:
            return None
        from visualization.frame import FrameRenderer, FrameWindow

        if self._renderer is None:
            self._renderer = FrameRenderer(self.harbor, self.hull)
        frame = self._renderer.frame(np.array(self.track or [tuple(self.state[3:6])]), self.steps)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = FrameWindow()
        self._window.show(frame)
        return None

    def close(self) -> None:
        self._backend.close()
        if self._window is not None:
            self._window.close()
            self._window = None
        if isinstance(self._weather, FMUDisturbance):
            self._weather.close()

    # -- helpers ---------------------------------------------------------------------------------
    def observe(self, state: np.ndarray, prev_action: np.ndarray, drift: np.ndarray | None = None) -> np.ndarray:
        """The observation of any (state, previous action[, drift estimate]), clipped to the observation space
        (``fmu.task.observe``)."""
        return observe(state, prev_action, self.task, drift)

    def _observe(self, state: np.ndarray) -> np.ndarray:
        return self.observe(state, self.prev_action, self.drift)

    def _start_state(self, case: int, start_state: Any) -> np.ndarray:
        if start_state is not None:
            return finite_array(start_state, "start_state", (6,))
        return np.asarray(self.harbor.start_state(case), dtype=float)


def check_settings(**settings: Any) -> None:
    """Check env settings that are also run settings (``case``, ``backend``, ``limit_handling``,
    ``governor_margin``, ``governor_estimate``) by the run configuration's own rules (``rlfd.config``:
    type, finiteness, range): a :class:`rlfd.config.ConfigError` (a UserError) names the setting."""
    from rlfd.config import make_config

    make_config("td3", **settings)  # TD3's config holds exactly the shared settings


def check_max_steps(max_steps: Any) -> None:
    """``max_steps`` (T) must be an integer in [1, ``fmu.cosim.stepper.MAX_STEPS``]; ConfigError naming it."""
    from rlfd.config import ConfigError

    if not (isinstance(max_steps, (int, np.integer)) and not isinstance(max_steps, (bool, np.bool_))
            and 1 <= max_steps <= MAX_EPISODE_STEPS):
        raise ConfigError("max_steps", f"must be an integer in [1, {MAX_EPISODE_STEPS:,}], got {max_steps!r}")


RESET_OPTIONS = ("case", "start_state", "reach")  # what reset(options=...) reads; other keys are ignored


def check_reset_options(options: Any) -> Mapping[str, Any]:
    """``reset``'s ``options``: None or a dict; its ``case`` checked as the constructor checks it
    (:func:`check_settings`), ``start_state`` and ``reach`` where they are read. A UserError names the option."""
    from rlfd.config import ConfigError

    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise UserError(f"reset options: must be a dict ({', '.join(RESET_OPTIONS)}) or None, got {shown(options)}")
    if "case" in options:
        try:
            check_settings(case=options["case"])
        except ConfigError as exc:
            raise UserError(f"reset option {exc}") from None
    return options


STARTS = ("case", "approach")


def _starts(starts: Any, harbor: Harbor, given: Any = None) -> str:
    """``starts`` checked: one of :data:`STARTS`, and "approach" only in a harbour that has one (named by
    the file or name ``given`` for it, else by its source)."""
    if starts not in STARTS:
        raise UserError(f"starts must be one of {', '.join(STARTS)}, got {starts!r}")
    if starts == "approach" and harbor.approach is None:
        where = given if isinstance(given, (str, Path)) else harbor.source
        raise UserError(f"{where}: harbour {harbor.name!r} has no approach region (docs/harbor-format.md, \"approach\")")
    return starts


def _reach(value: Any) -> float:
    """The reset option ``reach`` (a curriculum's, docs/harbor-format.md "A curriculum"): a number in [0, 1]."""
    import numbers

    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0.0 <= float(value) <= 1.0:
        raise UserError(f"reset option reach: must be a number in [0, 1], got {value!r}")
    return float(value)
