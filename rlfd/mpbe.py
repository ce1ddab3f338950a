"""MPBE, the model predictive based expert (Algorithm 1, eq. 21-23), as one batched tensor rollout.

For N query states all N * M candidate sequences advance together through H model steps. A
predicted termination (boundary violation, or a non-finite/absurd state: divergence) pays the
termination penalty instead of the step reward, exactly as the environment does, and masks every
later reward and the terminal value; diverged states are held at their last finite value and
counted in ``invalid_count``. With a ``governor`` (a run that trains with the rate governor,
``fmu.task.govern``) every proposed action passes it before the model and the reward, so MPBE
plans with, and labels, the actions the vessel will be given.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn

from fmu.harbor import Harbor, paper_harbor
from fmu.twin import array_module
from rlfd.nets import EnsembleCritic, numpy_critic, numpy_mlp
from rlfd.task import BerthTask, Rule, clipped_observation, diverged, redundancy_rule, reward


def harbor_rule(harbor: Harbor) -> Rule:
    """MPBE's termination test of predicted states: the harbor's redundancy rule, numpy or torch
    (``rlfd.task.redundancy_rule``, the torch mirror of ``fmu.task.redundancy_rule``)."""
    return redundancy_rule(harbor)


def _numpy(module: nn.Module, fast, kind: type):
    """A numpy-in, numpy-out version of ``module``: zero-copy views for our networks, a torch round trip otherwise."""
    if type(module) is kind:
        return fast(module)
    return lambda *xs: module(*(torch.from_numpy(np.ascontiguousarray(x)) for x in xs)).numpy()


class MPBE:
    """Expert labels a^E for batches of states by random shooting around the current actor.

    ``label`` runs in torch for tensor input and in numpy for numpy input (the per-step query of one
    state: numpy's small-array overhead is a fraction of torch's), with the task core's formulas
    (``fmu.task`` through its torch mirror ``rlfd.task``), ``fmu.twin`` and the networks evaluated
    on live views of their weights. ``terminates`` defaults to the paper harbor's redundancy rule.
    """

    def __init__(
        self,
        actor: nn.Module,
        critic_target: EnsembleCritic,
        model,
        task: BerthTask,
        gamma: float,
        sigma: float,
        sequences: int = 10,
        horizon: int = 3,
        include_actor: bool = False,
        terminates: Rule | None = None,
        seed: int = 0,
        governor: Callable[[Any, Any], Any] | None = None,
    ):
        self.task, self.gamma, self.sigma, self.M, self.H = task, gamma, sigma, sequences, horizon
        self.include_actor = include_actor
        self.governor = governor  # (state, action) -> the action the vessel is given
        self.terminates = terminates if terminates is not None else harbor_rule(paper_harbor())
        self.generator = torch.Generator().manual_seed(seed)  # torch path
        self.rng = np.random.default_rng(seed)  # numpy path
        numpy_model = model.numpy_forward() if hasattr(model, "numpy_forward") else model
        self.nets = {
            torch: (actor, critic_target, model),
            np: (_numpy(actor, numpy_mlp, nn.Sequential), _numpy(critic_target, numpy_critic, EnsembleCritic), numpy_model),
        }
        self.invalid_count = 0  # predicted states that diverged (non-finite or absurd)
        self.queries = 0

    def noise(self, xp, shape: tuple[int, ...]):
        if xp is np:
            return self.rng.standard_normal(shape) * self.sigma
        return torch.randn(shape, generator=self.generator) * self.sigma

    @torch.no_grad()
    def label(self, states, prev_actions, return_scores: bool = False):
        """Expert actions (N, 2) for raw states (N, 6) with previous actions (N, 2); optionally the scores (N, M).

        numpy in -> numpy out, tensors in -> tensors out."""
        xp = array_module(states)
        actor, critic, model = self.nets[xp]
        n, m, h = states.shape[0], self.M, self.H
        z = self.noise(xp, (h, n * m, prev_actions.shape[-1]))
        if self.include_actor:
            z.reshape(h, n, m, -1)[:, :, 0] = 0.0  # candidate 0: the noise-free actor sequence
        repeat = np.repeat if xp is np else torch.repeat_interleave
        s, prev = repeat(states, m, 0), repeat(prev_actions, m, 0)
        score = xp.zeros(n * m, dtype=s.dtype)
        alive = xp.ones(n * m, dtype=bool if xp is np else torch.bool)
        first = prev
        discount = 1.0
        for l in range(h):
            a = xp.clip(actor(self.observe(s, prev)) + z[l], -1.0, 1.0)  # eq. (21)
            if self.governor is not None:
                a = self.governor(s, a)
            if l == 0:
                first = a
            s_next = model(s, a)  # eq. (22)
            bad = diverged(s_next)
            end = bad | self.terminates(s_next)
            self.invalid_count += int((bad & alive).sum())
            r = xp.where(end, self.task.termination_penalty, reward(s, a, prev, self.task))
            score += discount * alive * r  # eq. (23): discounted model rewards, masked after a termination
            alive &= ~end
            s = xp.where(bad[:, None], s, s_next)
            prev = a
            discount *= self.gamma
        obs = self.observe(s, prev)
        tail = xp.amin(critic(obs, actor(obs)), 0)
        score += discount * alive * tail  # eq. (23): gamma^H min_j Q_target_j(s_H, mu(s_H))
        scores = score.reshape(n, m)
        best = scores.argmax(1)
        self.queries += n
        expert = first.reshape(n, m, -1)[xp.arange(n), best]  # Algorithm 1 step 11-12
        return (expert, scores) if return_scores else expert

    def observe(self, state, prev_action):
        """The environment's observation (same fixed scales and clip, in the states' dtype) of predicted states."""
        return clipped_observation(state, prev_action, self.task)

    def state_dict(self) -> dict:
        return {"generator": self.generator.get_state(), "rng": self.rng.bit_generator.state,
                "invalid_count": self.invalid_count, "queries": self.queries}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])
        self.rng.bit_generator.state = state["rng"]
        self.invalid_count, self.queries = int(state["invalid_count"]), int(state["queries"])
