"""Machinery every learner shares: networks and their targets, fused Adam, clipped target noise,
soft target updates (``torch._foreach_lerp_``), the behaviour policy, buffers, MPBE and checkpoints.

A learner subclass defines only what differs: who acts and where the transition goes
(``behaviour``), and its ``update`` read beside the paper. The train loop calls, per environment
step, ``behaviour`` -> env.step -> ``store`` -> ``update`` (once, for every learner), and
``end_episode`` after each episode (the dynamics model's training, Algorithm 2 step 19 / 3 step 14).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from fmu.task import DRIFT_SCALE, OBS_DIM
from fmu.vessel import PAPER_VESSEL
from rlfd.config import TrainConfig
from rlfd.mpbe.dynamics import KnownModel, LearnedModel, make_dynamics
from rlfd.mpbe.governor import PlanGovernor
from rlfd.mpbe.mpbe import MPBE, Rule
from rlfd.networks.buffers import ReplayBuffer
from rlfd.networks.nets import EnsembleCritic, actor_forward, actor_grads, make_actor, mean_grad, numpy_mlp, q1_action_grad, td_grads
from rlfd.networks.optim import FusedAdam
from rlfd.task import BerthTask

MAIN = "main"


@dataclass
class Decision:
    """What the behaviour policy chose at one step: the action to execute, the expert label, the buffer."""

    action: np.ndarray  # (2,) float64, in [-1, 1]
    label: np.ndarray | None = None  # MPBE's a^E at this state, if computed
    buffer: str = MAIN


@torch.no_grad()
def soft_update(target: list[torch.Tensor], source: list[torch.Tensor], tau: float) -> None:
    """theta_bar <- tau theta + (1 - tau) theta_bar, eq. (20) / (40); outside autograd (no history kept)."""
    torch._foreach_lerp_(target, source, tau)


def adam(params, lr: float) -> FusedAdam:
    return FusedAdam(params, lr=lr)


def nmpc_expert(cfg: TrainConfig, task: BerthTask, harbor: Any, vessel: Any) -> Any:
    """MPBE's nmpc optimiser: the NMPC baseline (rlfd.mpbe.nmpc) with the vessel's own hull, its yaw-rate cap
    the rate governor's (so that the vessel is given what it plans), over ``cfg.nmpc_horizon`` steps, at most
    ``cfg.nmpc_max_iter`` IPOPT iterations a label; with ``cfg.nmpc_drift`` it plans with the observed drift."""
    from dataclasses import replace

    from fmu.errors import UserError
    from rlfd.mpbe.nmpc import NMPC, YAW_MARGIN, harbour_boxes

    if harbor is None:
        raise UserError("MPBE's nmpc optimiser needs the harbour's geometry (train through berth train or rlfd.api)",
                        field="mpbe_optimizer")
    water, box = harbour_boxes(harbor)
    limits = task.limits
    if cfg.limit_handling == "governor":
        limits = replace(limits, yaw_rate=cfg.governor_margin * limits.yaw_rate + YAW_MARGIN)
    return NMPC(task, water, box, vessel=vessel, horizon=cfg.nmpc_horizon, limits=limits, max_iter=cfg.nmpc_max_iter,
                estimate_drift=cfg.nmpc_drift, harbor=harbor)


class Learner:
    """Actor mu_theta, n critics Q_omega_j, their targets, optimisers, replay buffers and (optionally) MPBE."""

    name = "base"
    critics = 2
    uses_mpbe = False
    expert_column = False  # store a^E with every transition
    buffer_names: tuple[str, ...] = (MAIN,)
    # the hand-derived gradients of rlfd.networks.nets (bit-identical to autograd's, 1.2-1.6x faster per update,
    # docs/benchmarks.md); False, or a critic_step/actor_step/critic.q1 replaced on the instance, runs autograd
    fused = True

    def is_finite(self) -> bool:
        """Every weight of the actor and the critics is finite (a diverged update makes them NaN)."""
        return all(bool(torch.isfinite(p).all()) for p in self._sources)

    def __init__(self, cfg: TrainConfig, task: BerthTask, terminates: Rule | None = None, known_model: KnownModel | None = None,
                 harbor: Any = None):
        self.cfg, self.task = cfg, task
        torch.manual_seed(cfg.seed)
        # 9 inputs, 12 with the drift (BerthTask.observe_drift); the hidden widths of actor_hidden (the paper's 30)
        self.actor = make_actor(task.obs_dim, hidden=cfg.actor_hidden)
        self.critic = EnsembleCritic(self.critics, obs_dim=task.obs_dim)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = adam(self.actor.parameters(), cfg.lr)
        self.critic_opt = adam(self.critic.parameters(), cfg.lr)
        self._targets = list(self.actor_target.parameters()) + list(self.critic_target.parameters())
        self._sources = list(self.actor.parameters()) + list(self.critic.parameters())
        self.generator = torch.Generator().manual_seed(cfg.seed + 1)  # target noise
        self.buffers = {
            name: ReplayBuffer(cfg.buffer_size, cfg.batch_size, self.expert_column,
                               torch.Generator().manual_seed(cfg.seed + 10 + i), task.obs_dim)
            for i, name in enumerate(self.buffer_names)
        }
        self.updates = 0
        # the weight of the imitation term in the actor loss, metrics.csv's `lambda`: SGAC's dual variable
        # lambda (eq. 36; in its fixed-weight ablation the equivalent weight of D), MP-DDPG SM & BC's lambda_BC
        # (eq. 31), 0 for TD3 and plain MP-DDPG
        self.imitation_weight = 0.0
        self.model: LearnedModel | KnownModel | None = None
        self.mpbe: MPBE | None = None
        if self.uses_mpbe:
            cap = cfg.governor_margin * task.limits.yaw_rate if cfg.limit_handling == "governor" else None
            self.model = make_dynamics(cfg.model, task, known_model or KnownModel(), cfg.lr, cap, cfg.ensemble_size)
            vessel = known_model.params if known_model is not None else PAPER_VESSEL
            governor = (PlanGovernor(task.limits, vessel, cfg.governor_margin)
                        if cfg.limit_handling == "governor" else None)
            self.mpbe = MPBE(self.actor, self.critic_target, self.model, task, cfg.gamma, cfg.sigma, cfg.sequences,
                             cfg.horizon, cfg.include_actor, terminates, seed=cfg.seed + 2, governor=governor,
                             optimizer=cfg.mpbe_optimizer, iterations=cfg.cem_iterations, elites=cfg.cem_elites,
                             temperature=cfg.mppi_temperature, warm_start=cfg.mpbe_warm_start,
                             nmpc=nmpc_expert(cfg, task, harbor, vessel) if cfg.mpbe_optimizer == "nmpc" else None)
        self._mu = numpy_mlp(self.actor)  # acting: numpy on live views of the actor's weights

    # ---- acting -------------------------------------------------------------------------------
    def policy(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic mu_theta(s) of one observation (9,)."""
        return self._mu(obs).astype(np.float64)

    def explore(self, obs: np.ndarray, rng: np.random.Generator, warmup: bool) -> np.ndarray:
        """The agent's behaviour pi_theta = mu_theta(s) + Z, Z ~ N(0, sigma^2 I), clipped (eq. 17); uniform in warm-up."""
        if warmup:
            return rng.uniform(-1.0, 1.0, 2)
        return np.clip(self.policy(obs) + rng.normal(0.0, self.cfg.sigma, 2), -1.0, 1.0)

    def see_yaw_disturbance(self, estimate: float | None) -> None:
        """The env's current one-step estimate of tau_d_r (``BerthingEnv.yaw_disturbance``), for MPBE's governor."""
        if self.mpbe is not None and isinstance(self.mpbe.governor, PlanGovernor):
            self.mpbe.governor.yaw_disturbance = estimate

    def expert(self, state: np.ndarray, prev_action: np.ndarray, obs: np.ndarray | None = None) -> np.ndarray:
        """MPBE's a^E at one visited state (Algorithm 1), raw SI state (6,) and previous action (2,); with the
        drift observed (``observe_drift``) ``obs``, the state's observation, gives MPBE the drift it plans with."""
        assert self.mpbe is not None
        return self.mpbe.label(state[None], prev_action[None], drift=drift_of(obs, self.task))[0]

    def behaviour(self, k: int, obs: np.ndarray, state: np.ndarray, prev_action: np.ndarray,
                  rng: np.random.Generator, warmup: bool) -> Decision:
        """Default (TD3): the agent acts into the one buffer."""
        return Decision(self.explore(obs, rng, warmup))

    # ---- learning -----------------------------------------------------------------------------
    def store(self, d: Decision, obs, next_obs, reward: float, terminated: bool, state, prev_action, next_state) -> None:
        self.buffers[d.buffer].add(obs, d.action, reward, next_obs, terminated, state, prev_action, next_state, d.label)

    def ready(self) -> bool:
        return all(len(b) > 0 for b in self.buffers.values())

    def update(self) -> None:
        raise NotImplementedError

    def end_episode(self) -> None:
        if self.mpbe is not None:
            self.mpbe.reset_plan()  # the next episode starts elsewhere: no warm start across it
        if self.model is not None:
            self.model.fit(list(self.buffers.values()), self.cfg.model_updates, self.cfg.model_batch)

    # ---- shared pieces of the updates ---------------------------------------------------------
    @torch.no_grad()
    def smoothed_target(self, rew: torch.Tensor, next_obs: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
        """y = r + gamma (1 - terminated) min_j Q_bar_j(s', clip(mu_bar(s') + Z_c)), Z_c clipped at c: eq. (39).

        A truncated transition (time limit) is stored with terminated = 0 and bootstraps."""
        cfg = self.cfg
        noise = torch.randn(next_obs.shape[0], 2, generator=self.generator).mul_(cfg.target_noise)
        if type(self.actor_target) is nn.Sequential and type(self.critic_target) is EnsembleCritic:
            # the same operations in place (bit-identical; docs/benchmarks.md)
            a_next = actor_forward(self.actor_target, next_obs)[1].add_(noise.clamp_(-cfg.noise_clip, cfg.noise_clip))
            q_next = self.critic_target.values(next_obs, a_next.clamp_(-1.0, 1.0)).amin(0)
            return torch.rsub(terminated, 1.0).mul_(cfg.gamma).mul_(q_next).add_(rew)
        a_next = (self.actor_target(next_obs) + noise.clamp(-cfg.noise_clip, cfg.noise_clip)).clamp(-1.0, 1.0)
        q_next = self.critic_target(next_obs, a_next).min(0).values
        return rew + cfg.gamma * (1.0 - terminated) * q_next

    @torch.no_grad()
    def ddpg_target(self, rew: torch.Tensor, next_obs: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
        """y = r + gamma (1 - terminated) Q_bar(s', mu_bar(s')): eq. (19) / (25)."""
        q_next = self.critic_target(next_obs, self.actor_target(next_obs)).min(0).values
        return rew + self.cfg.gamma * (1.0 - terminated) * q_next

    def critic_step(self, loss: torch.Tensor) -> None:
        self.critic_opt.zero_grad()
        loss.backward()
        self.critic_opt.step()

    def actor_step(self, loss: torch.Tensor) -> None:
        self.actor_opt.zero_grad()
        loss.backward()
        self.actor_opt.step()

    def stock(self) -> bool:
        """The fused path applies: enabled, and the learner's own steps and Q_1 in place (tests replace them)."""
        return self.fused and "critic_step" not in vars(self) and "actor_step" not in vars(self) \
            and "q1" not in vars(self.critic) and type(self.critic) is EnsembleCritic and type(self.actor) is nn.Sequential

    def fused_critic_step(self, obs: torch.Tensor, act: torch.Tensor, y: torch.Tensor, count: int | None = None) -> None:
        """``critic_step(q_loss(critic(obs, act), y))`` with the gradients of ``rlfd.networks.nets.td_grads``: eq. (19) / (25) / (38)."""
        with torch.no_grad():
            self.critic_opt.step_grads(td_grads(self.critic, obs, act, y, count))

    def fused_actor_step(self, obs: torch.Tensor) -> None:
        """``actor_step(-critic.q1(obs, actor(obs)).mean())`` by hand: eq. (18)."""
        with torch.no_grad():
            hidden, mu = actor_forward(self.actor, obs)
            g_q = torch.full((obs.shape[0],), -mean_grad(obs.shape[0]))  # d(-mean Q_1)/dQ_1
            self.actor_opt.step_grads(actor_grads(self.actor, obs, hidden, mu, q1_action_grad(self.critic, obs, mu, g_q)))

    def update_targets(self) -> None:
        soft_update(self._targets, self._sources, self.cfg.tau)  # eq. (20) / (40)

    def actor_due(self) -> bool:
        """Count one critic update; True when the actor (and targets) update too (policy delay)."""
        self.updates += 1
        return self.updates % self.cfg.actor_delay == 0

    # ---- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(), "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "generator": self.generator.get_state(), "updates": self.updates, "lambda": self.imitation_weight,
            "buffers": {name: b.state_dict() for name, b in self.buffers.items()},
            "model": self.model.full_state() if self.model is not None else None,
            "mpbe": self.mpbe.state_dict() if self.mpbe is not None else None,
        }

    def load_state_dict(self, state: dict) -> None:
        for name in ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt"):
            getattr(self, name).load_state_dict(state[name])
        self.generator.set_state(state["generator"])
        self.updates, self.imitation_weight = int(state["updates"]), float(state["lambda"])
        for name, b in self.buffers.items():
            b.load_state_dict(state["buffers"][name])
        if self.model is not None:
            self.model.load_full_state(state["model"])
        if self.mpbe is not None:
            self.mpbe.load_state_dict(state["mpbe"])


def drift_of(obs: np.ndarray | None, task: BerthTask) -> np.ndarray | None:
    """The disturbance estimate (1, DRIFT_DIM) an observation carries (``observe_drift``), unscaled and in
    float64 for MPBE's plan; None without it."""
    if obs is None or not task.observe_drift:
        return None
    return np.asarray(obs, dtype=np.float64)[None, OBS_DIM:] * np.asarray(DRIFT_SCALE)


def q_loss(q: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Sum over heads of the mean squared TD error: eq. (19) / (38)."""
    return ((q - y) ** 2).mean(-1).sum()
