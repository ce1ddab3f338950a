"""TD3 (Fujimoto et al. 2018): clipped double Q, target policy smoothing, delayed actor and targets."""

from __future__ import annotations

from rlfd.algos.base import Learner, q_loss


class TD3(Learner):
    name = "td3"

    def update(self) -> None:
        b = self.buffers["main"].sample()
        y = self.smoothed_target(b.rew, b.next_obs, b.terminated)  # eq. (39): clipped double Q with smoothing noise
        if self.stock():  # the same update with hand-derived gradients (rlfd.networks.nets, bit-identical)
            self.fused_critic_step(b.obs, b.act, y)  # eq. (38)
            if self.actor_due():
                self.fused_actor_step(b.obs)  # eq. (18)
                self.update_targets()  # eq. (40)
            return
        self.critic_step(q_loss(self.critic(b.obs, b.act), y))  # eq. (38), j = 1, 2
        if self.actor_due():  # policy delay (default 2)
            self.actor_step(-self.critic.q1(b.obs, self.actor(b.obs)).mean())  # eq. (18): deterministic policy gradient on Q_1
            self.update_targets()  # eq. (40)
