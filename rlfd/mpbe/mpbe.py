"""MPBE, the model predictive based expert (Algorithm 1, eq. 21-23), as one batched tensor rollout.

For N query states all N * M candidate sequences advance together through H model steps. A
predicted termination (boundary violation, or a non-finite/absurd state: divergence) pays the
termination penalty instead of the step reward, exactly as the environment does, and masks every
later reward and the terminal value; diverged states are held at their last finite value and
counted in ``invalid_count``. With a ``governor`` (a run that trains with the rate governor,
``fmu.limits.govern``) every proposed action passes it before the model and the reward, so MPBE
plans with, and labels, the actions the vessel will be given.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn

from fmu.harbor.harbor import Harbor, paper_harbor
from fmu.twin import array_module
from rlfd.config import MPBE_OPTIMIZERS
from rlfd.mpbe.mpbe_kernel import RolloutKernel
from rlfd.networks.nets import EnsembleCritic, ParameterMirror, numpy_critic, numpy_mlp
from rlfd.task import BerthTask, Rule, clipped_observation, diverged, redundancy_rule, reward


OPTIMIZERS = MPBE_OPTIMIZERS  # random shooting (the paper's Algorithm 1), the cross-entropy method, MPPI


def _row_max(scores):
    """The best score per state (N, M) -> (N,), numpy or torch."""
    return scores.max(1) if isinstance(scores, np.ndarray) else scores.amax(1)


def harbor_rule(harbor: Harbor) -> Rule:
    """MPBE's termination test of predicted states: the harbor's redundancy rule, numpy or torch
    (``rlfd.task.redundancy_rule``, the torch mirror of ``fmu.task.redundancy_rule``)."""
    return redundancy_rule(harbor)


def _numpy(module: nn.Module, fast, kind: type, mirror: ParameterMirror | None = None):
    """A numpy-in, numpy-out version of ``module``: views of our networks' weights (or their float64
    copies in ``mirror``), a torch round trip otherwise."""
    if type(module) is kind:
        return fast(module) if mirror is None else fast(module, mirror)
    return lambda *xs: module(*(torch.from_numpy(np.ascontiguousarray(x)) for x in xs)).numpy()


def _numpy_model(model, mirror: ParameterMirror | None = None):
    return model.numpy_forward(mirror) if hasattr(model, "numpy_forward") else model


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
        optimizer: str = "shooting",
        iterations: int = 3,
        elites: int = 3,
        kernel: bool = True,
        temperature: float = 0.5,
        warm_start: bool = False,
        nmpc: Any = None,
    ):
        self.task, self.gamma, self.sigma, self.M, self.H = task, gamma, sigma, sequences, horizon
        self.include_actor = include_actor
        self.governor = governor  # (state, action) -> the action the vessel is given
        if optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {optimizer!r}")
        self.optimizer, self.iterations, self.elites = optimizer, iterations, elites
        self.temperature = temperature  # mppi: the softmax temperature, in units of each state's score spread
        # cem and mppi start from the previous step's plan shifted by one (the noise mean, relative to the
        # actor as eq. (21) samples), within one episode; random shooting stays the paper's, unwarmed
        self.warm_start = warm_start and optimizer != "shooting"
        self.warm = None  # (H, N, 1, 2): the last plan's noise mean, or None (an episode's first step)
        self.nmpc = nmpc  # the nmpc optimiser's controller (rlfd.mpbe.nmpc.NMPC): act(state, prev_action), reset()
        if (optimizer == "nmpc") != (nmpc is not None):
            raise ValueError("the nmpc optimiser takes an NMPC controller, and only it does")
        self.terminates = terminates if terminates is not None else harbor_rule(paper_harbor())
        self.generator = torch.Generator().manual_seed(seed)  # torch path
        self.rng = np.random.default_rng(seed)  # numpy path
        # float64 states (the per-step query) run the actor and f_hat, called at each of the H steps, on
        # float64 copies of their weights refreshed once per plan; the critic, called once, on its views.
        # Built also where the C rollout plans them (a fraction of a MB): the fallback, and bench_mpbe's reference
        self.mirror = ParameterMirror()
        critic_views = _numpy(critic_target, numpy_critic, EnsembleCritic)
        self.nets = {
            torch: (actor, critic_target, model),
            np.float32: (_numpy(actor, numpy_mlp, nn.Sequential), critic_views, _numpy_model(model)),
            np.float64: (_numpy(actor, numpy_mlp, nn.Sequential, self.mirror), critic_views,
                         _numpy_model(model, self.mirror)),
        }
        # float64 queries plan in C where the set-up allows (rlfd.mpbe.mpbe_kernel), else on the float64 copies
        self.kernel = RolloutKernel.of(actor, critic_target, model, task, gamma, self.terminates, governor) if kernel else None
        self.invalid_count = 0  # predicted states that diverged (non-finite or absurd)
        self.queries = 0

    def noise(self, xp, shape: tuple[int, ...]):
        if xp is np:
            return self.rng.standard_normal(shape) * self.sigma
        return torch.randn(shape, generator=self.generator) * self.sigma

    @torch.no_grad()
    def label(self, states, prev_actions, return_scores: bool = False, drift=None):
        """Expert actions (N, 2) for raw states (N, 6) with previous actions (N, 2); optionally the scores (N, M).
        ``drift`` (N, 3): each state's disturbance estimate, held over its plan (a task with
        ``observe_drift``: the actor and critic observe it, f_hat takes it as input, the known model as tau_d).

        numpy in -> numpy out, tensors in -> tensors out. ``optimizer`` "shooting" (the paper's
        random shooting, Algorithm 1) scores M noise sequences once; "cem" refits the noise's mean
        and spread to the best ``elites`` of M for ``iterations`` rounds (the cross-entropy method)
        and returns the best first action seen in any round."""
        expert, _, scores = self.plan(states, prev_actions, drift)
        return (expert, scores) if return_scores else expert

    @torch.no_grad()
    def plan(self, states, prev_actions, drift=None):
        """(expert actions (N, 2), the best score found (N,), the last round's scores (N, M))."""
        xp = array_module(states)
        if self.nmpc is not None:  # the NMPC baseline as the expert: its first action, state by state
            drifts = drift if self.task.observe_drift and drift is not None else [None] * len(states)
            assert len(drifts) == len(states), "one drift per state"
            expert = np.stack([self.nmpc.act(np.asarray(s, dtype=float), np.asarray(p, dtype=float),
                                             None if d is None else np.asarray(d, dtype=float))
                               for s, p, d in zip(states, prev_actions, drifts)])
            self.queries += states.shape[0]
            expert = expert if xp is np else torch.from_numpy(expert).to(states.dtype)
            return expert, xp.zeros(states.shape[0]), xp.zeros((states.shape[0], self.M))
        if self._nets_key(states) is np.float64:  # the weights changed since the last plan
            (self.kernel or self.mirror).refresh()
        n, m, h = states.shape[0], self.M, self.H
        z = self.noise(xp, (h, n * m, prev_actions.shape[-1]))
        mean = self.shifted_plan(xp, n)
        if mean is not None:  # warm start: around the previous plan, shifted by one step
            z = (z.reshape(h, n, m, -1) + mean).reshape(h, n * m, -1)
        if self.include_actor:
            z.reshape(h, n, m, -1)[:, :, 0] = 0.0 if mean is None else mean[:, :, 0]  # candidate 0: noise-free
        first, score = self.rollout(states, prev_actions, z, drift)
        scores = score.reshape(n, m)
        best = scores.argmax(1)
        expert = first.reshape(n, m, -1)[xp.arange(n), best]  # Algorithm 1 step 11-12
        best_score = _row_max(scores)
        if self.optimizer == "cem":
            expert, best_score, scores, mean = self.refine(states, prev_actions, z, scores, expert, best_score, drift)
        elif self.optimizer == "mppi":
            expert, best_score, scores, mean = self.mppi(states, prev_actions, z, first, scores, best_score, drift)
        if self.warm_start:
            self.warm = mean
        self.queries += n
        return expert, best_score, scores

    def shifted_plan(self, xp, n: int):
        """The warm start's noise mean (H, N, 1, 2): the previous plan's shifted by one step, zero at the
        end; None without a previous plan of as many states (an episode's first step, a batch query)."""
        warm = self.warm
        if not self.warm_start or warm is None or warm.shape[1] != n or array_module(warm) is not xp:
            return None
        shifted = xp.zeros_like(warm)
        shifted[:-1] = warm[1:]
        return shifted

    def reset_plan(self) -> None:
        """Forget the warm start's plan (an episode ended: the next state is a new start)."""
        self.warm = None
        if self.nmpc is not None:
            self.nmpc.reset()

    def rollout(self, states, prev_actions, z, drift=None):
        """Advance the N * M sequences of noise ``z`` (H, N * M, 2) through the model: (first actions, scores)."""
        xp = array_module(states)
        key = self._nets_key(states)
        if not self.task.observe_drift:
            drift = None  # a still-water task plans without it
        if key is np.float64 and self.kernel is not None:
            first, score, invalid = self.kernel(states, prev_actions, z, drift)
            self.invalid_count += invalid
            return first, score
        actor, critic, model = self.nets[key]
        m = z.shape[1] // states.shape[0]
        repeat = np.repeat if xp is np else torch.repeat_interleave
        s, prev = repeat(states, m, 0), repeat(prev_actions, m, 0)
        d = None if drift is None else repeat(drift, m, 0)  # held over the plan
        step = model if d is None else (lambda s_, a_: model(s_, a_, d))
        score = xp.zeros(s.shape[0], dtype=s.dtype)
        alive = xp.ones(s.shape[0], dtype=bool if xp is np else torch.bool)
        first = prev
        discount = 1.0
        for l in range(z.shape[0]):
            a = xp.clip(actor(self.observe(s, prev, d)) + z[l], -1.0, 1.0)  # eq. (21)
            if self.governor is not None:
                a = self.governor(s, a)
            if l == 0:
                first = a
            s_next = step(s, a)  # eq. (22)
            bad = diverged(s_next)
            end = bad | self.terminates(s_next)
            self.invalid_count += int((bad & alive).sum())
            r = xp.where(end, self.task.termination_penalty, reward(s, a, prev, self.task))
            score += discount * alive * r  # eq. (23): discounted model rewards, masked after a termination
            alive &= ~end
            s = xp.where(bad[:, None], s, s_next)
            prev = a
            discount *= self.gamma
        obs = self.observe(s, prev, d)
        tail = xp.amin(critic(obs, actor(obs)), 0)
        score += discount * alive * tail  # eq. (23): gamma^H min_j Q_target_j(s_H, mu(s_H))
        return first, score

    def refine(self, states, prev_actions, z, scores, expert, best_score, drift=None):
        """The cross-entropy method over the noise sequences: each round samples M sequences from a
        normal fitted to the previous round's ``elites`` best; the best first action of all rounds wins."""
        xp = array_module(states)
        n, m, h = states.shape[0], self.M, self.H
        k = min(self.elites, m)
        mean = None
        for round_ in range(self.iterations):
            order = xp.argsort(-scores, 1)[:, :k] if xp is np else torch.argsort(scores, 1, descending=True)[:, :k]
            chosen = z.reshape(h, n, m, -1)[:, xp.arange(n)[:, None], order]  # (H, N, k, 2)
            mean = chosen.mean(2, keepdims=True) if xp is np else chosen.mean(2, keepdim=True)
            if round_ == self.iterations - 1:
                break  # the last round's elite mean is the plan a warm start shifts
            spread = chosen.std(2, keepdims=True) if xp is np else chosen.std(2, keepdim=True, unbiased=False)
            spread = xp.maximum(spread, 0.1 * self.sigma) if xp is np else spread.clamp_min(0.1 * self.sigma)
            z = (mean + spread * self.noise(xp, (h, n, m, z.shape[-1])) / self.sigma).reshape(h, n * m, -1)
            first, score = self.rollout(states, prev_actions, z, drift)
            scores = score.reshape(n, m)
            top = scores.argmax(1)
            better = _row_max(scores) > best_score
            candidate = first.reshape(n, m, -1)[xp.arange(n), top]
            expert = xp.where(better[:, None], candidate, expert)
            best_score = xp.where(better, _row_max(scores), best_score)
        return expert, best_score, scores, mean

    def mppi(self, states, prev_actions, z, first, scores, best_score, drift=None):
        """Model predictive path integral control over the noise sequences: each round weighs the M
        sequences by exp(score / lambda), lambda = ``temperature`` times the state's score spread, and
        samples the next round's M around their weighted mean; the label is the last round's weighted
        mean of first actions. (expert, best score seen, last scores, the weighted noise mean (H, N, 1, 2))."""
        xp = array_module(states)
        n, m, h = states.shape[0], self.M, self.H
        for round_ in range(self.iterations):
            spread = scores.std(1, keepdims=True) if xp is np else scores.std(1, keepdim=True, unbiased=False)
            top = scores.max(1, keepdims=True) if xp is np else scores.amax(1, keepdim=True)
            w = xp.exp((scores - top) / (self.temperature * spread + 1e-9))
            w = w / w.sum(1, keepdims=True) if xp is np else w / w.sum(1, keepdim=True)  # (N, M)
            mean = (z.reshape(h, n, m, -1) * w[None, :, :, None]).sum(2)[:, :, None]  # (H, N, 1, 2)
            if round_ == self.iterations - 1:
                break
            z = (mean + self.noise(xp, (h, n, m, z.shape[-1]))).reshape(h, n * m, -1)
            first, score = self.rollout(states, prev_actions, z, drift)
            scores = score.reshape(n, m)
            best_score = xp.maximum(best_score, _row_max(scores))
        expert = (first.reshape(n, m, -1) * w[:, :, None]).sum(1)
        return expert, best_score, scores, mean

    @staticmethod
    def _nets_key(states) -> Any:
        """Which of ``self.nets`` plans ``states``: torch, or numpy on float64 copies or float32 views."""
        if array_module(states) is torch:
            return torch
        return np.float64 if states.dtype == np.float64 else np.float32

    def observe(self, state, prev_action, drift=None):
        """The environment's observation (same fixed scales and clip, in the states' dtype) of predicted states."""
        return clipped_observation(state, prev_action, self.task, drift)

    def state_dict(self) -> dict:
        return {"generator": self.generator.get_state(), "rng": self.rng.bit_generator.state,
                "invalid_count": self.invalid_count, "queries": self.queries}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])
        self.rng.bit_generator.state = state["rng"]
        self.invalid_count, self.queries = int(state["invalid_count"]), int(state["queries"])
