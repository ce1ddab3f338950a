"""The networks of section 5: actor 1x30 ReLU + tanh, fused twin critics 2x100 ReLU, dynamics model 2x100 ReLU.

The actor is a plain ``nn.Sequential`` (state_dict keys ``0.weight`` (30, 9), ``0.bias`` (30,),
``2.weight`` (2, 30), ``2.bias`` (2,)) over the 9-number observation of ``rlfd.task.observation``;
the observation scaling lives there, not in the network. The critics hold all heads in stacked
weight tensors and evaluate them in one ``torch.baddbmm`` per layer.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from rlfd.task import ACT_DIM, OBS_DIM

ACTOR_HIDDEN = 30
CRITIC_HIDDEN = 100
MODEL_HIDDEN = 100


def make_actor(obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM, hidden: int = ACTOR_HIDDEN) -> nn.Sequential:
    """mu_theta(s): Linear -> ReLU -> Linear -> tanh (paper section 5)."""
    return nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU(), nn.Linear(hidden, act_dim), nn.Tanh())


class EnsembleCritic(nn.Module):
    """n critics Q_j(s, a), 2 hidden layers each, computed together: forward returns (n, B)."""

    def __init__(self, n: int = 2, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM, hidden: int = CRITIC_HIDDEN):
        super().__init__()
        sizes = [obs_dim + act_dim, hidden, hidden, 1]
        self.n = n
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(fan_in)  # nn.Linear's default initialisation
            self.weights.append(nn.Parameter(torch.empty(n, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, act], -1).expand(self.n, -1, -1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = torch.relu(x)
        return x.squeeze(-1)

    def q1(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """The first head alone, (B,): what the actor ascends (eq. 18, 35)."""
        x = torch.cat([obs, act], -1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.addmm(b[0], x, w[0])
            if i < last:
                x = torch.relu(x)
        return x.squeeze(-1)


def make_model(in_dim: int, out_dim: int, hidden: int = MODEL_HIDDEN) -> nn.Sequential:
    """f_hat's network: 2 x 100 ReLU (paper section 5)."""
    return nn.Sequential(
        nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, out_dim)
    )
