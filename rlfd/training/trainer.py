"""The one training loop for every learner (Algorithms 2 and 3 and TD3), with callbacks.

Per environment step: the learner's behaviour policy chooses (and MPBE labels where the learner
needs it), the env steps, the transition is stored, and — after the warm-up — exactly one gradient
update follows. Terminated transitions are stored with terminated = 1 (no bootstrap); reaching the
time limit T is truncation and bootstraps. The env is driven and reset by hand (no vector-env
autoreset). After every episode the callbacks run in order (``rlfd.training.callbacks``: the metrics CSV,
evaluation, checkpoints, the progress bar, TensorBoard, or a user's own); what the loop owns is
only the episode, the step counter and the random generators, which :meth:`Trainer.state` and
:meth:`Trainer.load_state` carry through a checkpoint.
"""

from __future__ import annotations

import random
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch

from fmu.errors import UserError
from rlfd.algos.base import Learner
from rlfd.runs.faults import fault_point

SUCCESS_WINDOW = 50


def seeded(seed: int) -> np.random.Generator:
    """Seed torch (one thread), ``random`` and numpy's global generator; the loop's own generator.
    Call it before building the learner: the learner's initial weights come from torch's generator."""
    torch.set_num_threads(1)
    random.seed(seed)
    np.random.seed(seed)
    return np.random.default_rng(seed)


@dataclass
class EpisodeResult:
    """What one training episode gave (``episode`` counts episodes done, from 1)."""

    episode: int
    total_steps: int
    ret: float
    steps: int
    success: bool
    final_distance: float
    imitation_weight: float
    info: dict[str, Any] = field(default_factory=dict)


class Callback(Protocol):
    """Hooks of :meth:`Trainer.run`; every method is optional (see :class:`rlfd.training.callbacks.BaseCallback`)."""

    def on_train_start(self, trainer: Trainer) -> None: ...
    def on_episode_end(self, trainer: Trainer, result: EpisodeResult) -> bool | None: ...
    def on_train_end(self, trainer: Trainer) -> None: ...


class Trainer:
    """A learner on an env for ``episodes`` episodes, seeded; ``run`` drives it with callbacks."""

    def __init__(self, learner: Learner, env: Any, episodes: int, seed: int, warmup_steps: int,
                 rng: np.random.Generator, callbacks: list[Any] | tuple[Any, ...] = (), curriculum: int = 0) -> None:
        """``rng`` is :func:`seeded`'s generator, made before the learner (the order fixes the numbers);
        ``curriculum`` > 0 widens the env's start poses over that many episodes (:meth:`reset_options`)."""
        self.learner, self.env = learner, env
        self.curriculum = curriculum
        self.episodes, self.seed, self.warmup_steps = episodes, seed, warmup_steps
        self.callbacks = list(callbacks)
        self.episode, self.total_steps, self.wall_offset = 0, 0, 0.0
        self.recent: deque[bool] = deque(maxlen=SUCCESS_WINDOW)
        self.rng = rng  # exploration noise and warm-up actions
        env.reset(seed=seed)
        self._start = time.perf_counter()
        self.steps_at_start = 0

    # ---- state that a checkpoint carries ---------------------------------------------------------
    def wall(self) -> float:
        """Seconds of training, across resumes."""
        return self.wall_offset + time.perf_counter() - self._start

    def state(self) -> dict[str, Any]:
        """Everything to continue this run bit for bit (the learner's own state included)."""
        return {
            "episode": self.episode, "total_steps": self.total_steps, "wall_time": self.wall(),
            "learner": self.learner.state_dict(), "recent_success": list(self.recent),
            "rng": {"torch": torch.get_rng_state(), "numpy": self.rng.bit_generator.state, "python": random.getstate(),
                    "env": self.env.unwrapped.np_random.bit_generator.state},
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        rngs = state["rng"]
        torch.set_rng_state(rngs["torch"])
        self.rng.bit_generator.state = rngs["numpy"]
        random.setstate(rngs["python"])
        self.env.unwrapped.np_random.bit_generator.state = rngs["env"]
        self.episode, self.total_steps = int(state["episode"]), int(state["total_steps"])
        self.wall_offset = float(state["wall_time"])
        self.recent.clear()
        self.recent.extend(bool(x) for x in state["recent_success"])

    # ---- the loop --------------------------------------------------------------------------------
    def run(self) -> Trainer:
        """Train until ``episodes`` episodes are done; callbacks after each (one returning False stops)."""
        self._start, self.steps_at_start = time.perf_counter(), self.total_steps
        for cb in self.callbacks:
            _call(cb, "on_train_start", self)
        # Subnormal floats flushed to zero while training: the Adam moments of dead ReLU units decay into the
        # subnormal range (a third of the critic's), where every update ran several times slower; a subnormal
        # moment moves no weight (its step is far below a float32 ulp), so the numbers stay those of
        # examples/pretrained (docs/benchmarks.md). Restored afterwards.
        flush = torch.set_flush_denormal(True)
        try:
            while self.episode < self.episodes:
                result = self._episode()
                if any(_call(cb, "on_episode_end", self, result) is False for cb in list(self.callbacks)):
                    break
        finally:
            if flush:
                torch.set_flush_denormal(False)
            for cb in self.callbacks:
                _call(cb, "on_train_end", self)
        return self

    def _episode(self) -> EpisodeResult:
        learner, env = self.learner, self.env
        obs, info = env.reset(options=self.reset_options())
        state = _state_of(info, env)
        prev = np.zeros(2)
        ret, k = 0.0, 0
        while True:
            warmup = self.total_steps < self.warmup_steps
            learner.see_yaw_disturbance(estimate(env))  # the governor's estimate, for MPBE's plans
            decision = learner.behaviour(k, obs, state, prev, self.rng, warmup)
            if not np.isfinite(decision.action).all():
                raise self._diverged("the behaviour action")
            next_obs, r, terminated, truncated, info = env.step(decision.action)
            fault_point("step")  # the documented kill -9 hook (rlfd.runs.faults)
            next_state = _state_of(info, env)
            if not np.isfinite(next_state).all():  # diverged: keep the env's last sane state
                next_state = np.asarray(getattr(env.unwrapped, "state", np.zeros(6)), dtype=float)
            learner.store(decision, obs, next_obs, r, terminated, state, prev, next_state)  # truncation bootstraps
            self.total_steps += 1
            k += 1
            ret += float(r)
            if not warmup and learner.ready():
                learner.update()  # one gradient update per environment step
            obs, state = next_obs, next_state
            prev = np.asarray(info.get("prev_action", decision.action), dtype=float)
            if terminated or truncated:
                break
        learner.end_episode()  # f_hat training (Algorithm 2 step 19, Algorithm 3 step 14)
        if not (np.isfinite(ret) and learner.is_finite()):
            raise self._diverged("the return or a network weight")
        self.episode += 1
        success = bool(info.get("success", False))
        self.recent.append(success)
        return EpisodeResult(self.episode, self.total_steps, ret, k, success,
                             float(info.get("final_position_error", np.nan)), learner.imitation_weight, info)

    def reset_options(self) -> dict[str, float] | None:
        """The next episode's reset options: a curriculum's reach, episodes done / ``curriculum``
        (docs/harbor-format.md, "A curriculum"); None without one (the env's own starts)."""
        return {"reach": min(self.episode / self.curriculum, 1.0)} if self.curriculum else None

    def _diverged(self, what: str) -> UserError:
        return UserError(f"training diverged in episode {self.episode + 1}: {what} is not finite "
                         "(a learning rate or another setting too large?)")


def _state_of(info: dict[str, Any], env: Any) -> np.ndarray:
    """The raw SI state [u, v, r, X, Y, psi] the env reports (zeros for an env that reports none:
    only the MPBE learners need it, and ``rlfd.protocol`` checks that their env gives it)."""
    state = info.get("state")
    return np.zeros(6) if state is None else np.asarray(state, dtype=float)


def estimate(env: Any) -> float | None:
    """The env's one-step estimate of tau_d_r for the rate governor (``BerthingEnv.yaw_disturbance``),
    None for an env without it."""
    return getattr(getattr(env, "unwrapped", env), "yaw_disturbance", None)


def _call(callback: Any, hook: str, *args: Any) -> Any:
    method = getattr(callback, hook, None)
    return None if method is None else method(*args)
