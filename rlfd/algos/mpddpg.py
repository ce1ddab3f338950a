"""MP-DDPG (section 3): DDPG whose data come from MPBE. Plain: MPBE acts every step. With SM & BC
(Algorithm 2): the expert acts on odd steps into RB_E, the agent on even steps into RB_theta."""

from __future__ import annotations

import torch

from rlfd.algos.base import Decision, Learner, q_loss


class MPDDPG(Learner):
    """Plain MP-DDPG: a single critic (DDPG, eq. 19), trained on the expert's transitions."""

    name = "mpddpg"
    critics = 1
    uses_mpbe = True

    def behaviour(self, k, obs, state, prev_action, rng, warmup) -> Decision:
        a_e = self.expert(state, prev_action, obs)
        return Decision(a_e, a_e)  # MPBE acts (its own sampling noise explores, eq. 21)

    def update(self) -> None:
        b = self.buffers["main"].sample()
        y = self.ddpg_target(b.rew, b.next_obs, b.terminated)
        if self.stock():  # the same update with hand-derived gradients (rlfd.networks.nets, bit-identical)
            self.fused_critic_step(b.obs, b.act, y)  # eq. (25)
            if self.actor_due():
                self.fused_actor_step(b.obs)  # eq. (18)
                self.update_targets()  # eq. (20)
            return
        self.critic_step(q_loss(self.critic(b.obs, b.act), y))  # eq. (25)
        if self.actor_due():
            self.actor_step(-self.critic.q1(b.obs, self.actor(b.obs)).mean())  # eq. (18)
            self.update_targets()  # eq. (20)


class MPDDPGSMBC(MPDDPG):
    """MP-DDPG with stochastic mixing and behaviour cloning (Algorithm 2, eq. 30-31)."""

    name = "mpddpg-smbc"
    buffer_names = ("expert", "agent")  # RB_E, RB_theta

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.imitation_weight = self.cfg.lambda_bc

    def behaviour(self, k, obs, state, prev_action, rng, warmup) -> Decision:
        if k % 2 == 1:  # Algorithm 2 step 4-8: odd steps, the expert acts into RB_E
            a_e = self.expert(state, prev_action, obs)
            return Decision(a_e, a_e, "expert")
        return Decision(self.explore(obs, rng, warmup), None, "agent")  # step 9-12: the agent, into RB_theta

    def update(self) -> None:
        e, g = self.buffers["expert"].sample(), self.buffers["agent"].sample()
        obs, act = torch.cat([e.obs, g.obs]), torch.cat([e.act, g.act])
        y = self.ddpg_target(torch.cat([e.rew, g.rew]), torch.cat([e.next_obs, g.next_obs]),
                             torch.cat([e.terminated, g.terminated]))
        n = e.obs.shape[0]
        if self.stock() and n == g.obs.shape[0]:  # by hand (rlfd.networks.nets): each half's mean over its own n samples
            self.fused_critic_step(obs, act, y, count=n)  # eq. (30)
        else:
            q = self.critic(obs, act)
            self.critic_step(q_loss(q[:, :n], y[:n]) + q_loss(q[:, n:], y[n:]))  # eq. (30): RB_E term + RB_theta term
        if self.actor_due():
            bc = torch.linalg.vector_norm(self.actor(e.obs) - e.act, dim=-1).mean()
            self.actor_step(-self.critic.q1(g.obs, self.actor(g.obs)).mean() + self.cfg.lambda_bc * bc)  # eq. (31)
            self.update_targets()  # eq. (20)
