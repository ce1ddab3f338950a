"""MPBE, the model predictive based expert (Algorithm 1, eq. 21-23), as one batched tensor rollout.

For N query states all N * M candidate sequences advance together through H model steps. A
predicted termination (boundary violation, or a non-finite/absurd state: divergence) pays the
termination penalty instead of the step reward, exactly as the environment does, and masks every
later reward and the terminal value; diverged states are held at their last finite value and
counted in ``invalid_count``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from fmu.harbor import Harbor
from rlfd.envs.berthing import OBS_BOUND, SPEED_LIMIT, YAW_RATE_LIMIT
from rlfd.task import BerthTask, observation, reward

PAPER_BOUNDS = (0.5, 9.5, 0.5, 5.5)  # X and Y limits of the redundancy rule, CONVENTIONS §2

Rule = Callable[[torch.Tensor], torch.Tensor]  # states (..., 6) -> bool (...)


def box_rule(bounds: tuple[float, float, float, float] = PAPER_BOUNDS) -> Rule:
    """Boundary violation: the reference point outside [x_min, x_max] x [y_min, y_max]."""
    x_min, x_max, y_min, y_max = bounds

    def violates(state: torch.Tensor) -> torch.Tensor:
        x, y = state[..., 3], state[..., 4]
        return (x < x_min) | (x > x_max) | (y < y_min) | (y > y_max)

    return violates


def harbor_rule(harbor: Harbor) -> Rule:
    """The harbor's own redundancy rule: a box test for an obstacle-free rectangle, else its exact
    (numpy, vectorised) ``boundary_violation`` on the predicted reference points."""
    water = np.asarray(harbor.water, dtype=float)
    xs, ys = np.unique(water[:, 0]), np.unique(water[:, 1])
    if not harbor.obstacles and len(water) == 4 and len(xs) == 2 and len(ys) == 2:
        d = harbor.redundancy_distance
        return box_rule((xs[0] + d, xs[1] - d, ys[0] + d, ys[1] - d))

    def violates(state: torch.Tensor) -> torch.Tensor:
        points = state[..., 3:5].reshape(-1, 2).double().numpy()
        flags = np.ones(len(points), dtype=bool)  # non-finite points count as violations
        ok = np.isfinite(points).all(1)
        flags[ok] = harbor.boundary_violation(points[ok])
        return torch.from_numpy(flags).reshape(state.shape[:-1])

    return violates


def diverged(state: torch.Tensor) -> torch.Tensor:
    """Non-finite or absurd states (a learned model can blow up; CONVENTIONS §7)."""
    finite = torch.isfinite(state).all(-1)
    absurd = (state[..., 0].abs() > SPEED_LIMIT) | (state[..., 1].abs() > SPEED_LIMIT) | (state[..., 2].abs() > YAW_RATE_LIMIT)
    return ~finite | absurd  # the environment's divergence rule


class MPBE:
    """Expert labels a^E for batches of states by random shooting around the current actor."""

    def __init__(
        self,
        actor: nn.Module,
        critic_target: nn.Module,
        model: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        task: BerthTask,
        gamma: float,
        sigma: float,
        sequences: int = 10,
        horizon: int = 3,
        include_actor: bool = False,
        terminates: Rule | None = None,
        generator: torch.Generator | None = None,
    ):
        self.actor, self.critic_target, self.model, self.task = actor, critic_target, model, task
        self.gamma, self.sigma, self.M, self.H = gamma, sigma, sequences, horizon
        self.include_actor = include_actor
        self.terminates = terminates if terminates is not None else box_rule()
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)
        self.invalid_count = 0  # predicted states that diverged (non-finite or absurd)
        self.queries = 0

    @torch.no_grad()
    def label(self, states: torch.Tensor, prev_actions: torch.Tensor, return_scores: bool = False):
        """Expert actions (N, 2) for raw states (N, 6) with previous actions (N, 2); optionally the scores (N, M)."""
        n, m, h = states.shape[0], self.M, self.H
        noise = torch.randn(h, n * m, prev_actions.shape[-1], generator=self.generator) * self.sigma
        if self.include_actor:
            noise.view(h, n, m, -1)[:, :, 0] = 0.0  # candidate 0: the noise-free actor sequence
        s = states.repeat_interleave(m, 0)
        prev = prev_actions.repeat_interleave(m, 0)
        score = torch.zeros(n * m)
        alive = torch.ones(n * m, dtype=torch.bool)
        first = prev
        discount = 1.0
        for l in range(h):
            a = (self.actor(self.observe(s, prev)) + noise[l]).clamp(-1.0, 1.0)  # eq. (21)
            if l == 0:
                first = a
            s_next = self.model(s, a)  # eq. (22)
            bad = diverged(s_next)
            end = bad | self.terminates(s_next)
            self.invalid_count += int(bad.sum())
            r = torch.where(end, self.task.termination_penalty, reward(s, a, prev, self.task))
            score += discount * alive * r  # eq. (23): discounted model rewards
            alive &= ~end
            s = torch.where(bad.unsqueeze(-1), s, s_next)
            prev = a
            discount *= self.gamma
        obs = self.observe(s, prev)
        tail = self.critic_target(obs, self.actor(obs)).min(0).values
        score += discount * alive * tail  # eq. (23): gamma^H min_j Q_target_j(s_H, mu(s_H))
        scores = score.view(n, m)
        best = scores.argmax(1)
        self.queries += n
        expert = first.view(n, m, -1)[torch.arange(n), best]  # Algorithm 1 step 11-12
        return (expert, scores) if return_scores else expert

    def observe(self, state: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
        """The environment's observation (same fixed scales and clip) of predicted states."""
        return observation(state, prev_action, self.task).clamp(-OBS_BOUND, OBS_BOUND)

    def state_dict(self) -> dict:
        return {"generator": self.generator.get_state(), "invalid_count": self.invalid_count, "queries": self.queries}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])
        self.invalid_count, self.queries = int(state["invalid_count"]), int(state["queries"])
