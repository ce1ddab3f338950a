"""SGAC (section 4, Algorithm 3): the agent acts, MPBE labels every visited state, the actor ascends Q
under a dual-weighted KL to the expert (eq. 33-37); the critics are TD3's (eq. 38-40). With ``dagger_after``
a DAgger phase follows that many episodes (``rlfd.algos.dagger``)."""

from __future__ import annotations

import torch
from torch import nn

from rlfd.algos.base import Decision, Learner, q_loss
from rlfd.algos.dagger import DAGGER, DaggerPhase
from rlfd.networks.nets import actor_forward, actor_grads, mean_grad, q1_action_grad


class SGAC(Learner):
    name = "sgac"
    uses_mpbe = True
    expert_column = True  # the augmented transition (s, a, a^E, r, s'), Algorithm 3 step 7

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.imitation_weight = self.cfg.lambda_init
        cfg = self.cfg
        self.dagger = DaggerPhase.from_config(cfg, self.task.obs_dim) if cfg.dagger_after else None
        self.episodes_done = 0  # counted for the DAgger phase (in the checkpoint only with one)

    def in_dagger(self) -> bool:
        return self.dagger is not None and self.dagger.active(self.episodes_done)

    def behaviour(self, k, obs, state, prev_action, rng, warmup) -> Decision:
        label = self.expert(state, prev_action, obs)  # Algorithm 3 step 4: a^E as a label
        if self.in_dagger():  # DAgger: the deterministic actor acts, its state's label is kept
            return Decision(self.policy(obs), label, DAGGER)
        return Decision(self.explore(obs, rng, warmup), label)  # step 5: the agent acts, mu(s) + Z

    def store(self, d: Decision, obs, next_obs, reward, terminated, state, prev_action, next_state) -> None:
        if d.buffer == DAGGER:
            assert self.dagger is not None and d.label is not None
            self.dagger.add(obs, d.label)
            return
        super().store(d, obs, next_obs, reward, terminated, state, prev_action, next_state)

    def end_episode(self) -> None:
        dagger = self.in_dagger()
        if not dagger:
            super().end_episode()
        else:
            assert self.mpbe is not None
            self.mpbe.reset_plan()  # the critics, targets and f_hat stay as SGAC left them
        self.episodes_done += 1
        if dagger and self.dagger.fit_due(self.episodes_done):
            self.dagger.fit(self.actor)

    def state_dict(self) -> dict:
        state = super().state_dict()
        if self.dagger is not None:
            state["dagger"] = {**self.dagger.state_dict(), "episodes_done": self.episodes_done}
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        if self.dagger is not None:
            self.dagger.load_state_dict(state["dagger"])
            self.episodes_done = int(state["dagger"]["episodes_done"])

    def kl(self, mu: torch.Tensor, a_expert: torch.Tensor) -> torch.Tensor:
        """D = ||mu(s) - a^E||^2 / (2 sigma^2): eq. (24) for equal covariances, per sample."""
        return ((mu - a_expert) ** 2).sum(-1) / (2.0 * self.cfg.sigma ** 2)

    @torch.no_grad()
    def dual_step(self, obs: torch.Tensor, a_expert: torch.Tensor, mask: torch.Tensor | None) -> None:
        """lambda <- max(0, lambda + zeta (mean D(theta') - epsilon)), D under the updated actor: eq. (36)-(37);
        held at most ``lambda_max`` when that is set (0, the default, is the paper's unbounded dual)."""
        d_new = self.kl(actor_forward(self.actor, obs)[1] if type(self.actor) is nn.Sequential else self.actor(obs), a_expert)
        if mask is not None:
            d_new = d_new * mask
        step = max(0.0, self.imitation_weight + self.cfg.zeta * (float(d_new.mean()) - self.cfg.epsilon))
        self.imitation_weight = min(step, self.cfg.lambda_max) if self.cfg.lambda_max > 0 else step

    @torch.no_grad()
    def fused_actor_step_kl(self, obs: torch.Tensor, a_expert: torch.Tensor) -> None:
        """``actor_step((-Q_1(s, mu) + lambda D).mean())`` (eq. 35) with hand-derived gradients, in autograd's order:
        dL/dmu = dL/dQ_1 (-1/B) through the critic, plus (lambda / B) / (2 sigma^2) * 2 (mu - a^E) from D (eq. 24)."""
        n = obs.shape[0]
        hidden, mu = actor_forward(self.actor, obs)
        g_mean = torch.full((n,), mean_grad(n))
        g_q = q1_action_grad(self.critic, obs, mu, torch.neg(g_mean))
        g_d = torch.mul(g_mean, self.imitation_weight).div_(2.0 * self.cfg.sigma ** 2).unsqueeze(-1)
        g_mu = torch.sub(mu, a_expert).mul_(2.0).mul_(g_d).add_(g_q)
        self.actor_opt.step_grads(actor_grads(self.actor, obs, hidden, mu, g_mu))

    def update(self) -> None:
        if self.in_dagger():  # the phase fits the actor at the end of its iterations (end_episode)
            return
        cfg = self.cfg
        b = self.buffers["main"].sample()
        y = self.smoothed_target(b.rew, b.next_obs, b.terminated)  # eq. (39)
        if self.stock() and not cfg.q_filter and cfg.lambda_mode == "dual":  # hand-derived gradients (rlfd.networks.nets)
            self.fused_critic_step(b.obs, b.act, y)  # eq. (38), j = 1, 2
            if self.actor_due():
                self.fused_actor_step_kl(b.obs, b.act_expert)  # eq. (34)-(35)
                self.dual_step(b.obs, b.act_expert, None)  # eq. (36)-(37)
                self.update_targets()  # eq. (40)
            return
        self.critic_step(q_loss(self.critic(b.obs, b.act), y))  # eq. (38), j = 1, 2
        if not self.actor_due():
            return
        mu = self.actor(b.obs)
        q = self.critic.q1(b.obs, mu)
        d = self.kl(mu, b.act_expert)
        mask = None
        if cfg.q_filter:  # ablation: imitate only where the expert's action looks better
            with torch.no_grad():
                mask = (self.critic.q1(b.obs, b.act_expert) > q).float()
            d = d * mask
        if cfg.lambda_mode == "dual":
            self.actor_step((-q + self.imitation_weight * d).mean())  # eq. (34)-(35): ascend Q - lambda D
            self.dual_step(b.obs, b.act_expert, mask)  # eq. (36)-(37)
        else:  # ablation: a fixed weight normalised by |Q| (TD3+BC); lambda shown = its equivalent D weight
            scale = cfg.bc_alpha / q.abs().mean().detach()
            self.actor_step(-scale * q.mean() + d.mean())
            self.imitation_weight = float(1.0 / scale)
        self.update_targets()  # eq. (40)
