"""A DAgger phase after SGAC's episodes (docs/training.md, "A DAgger phase"): the deterministic actor acts,
the run's own expert labels every state it visits, the labels are aggregated, and after every
``dagger_episodes`` episodes the actor is fitted to all of them by least squares.

SGAC's actor learns its expert's labels only through the imitation term of eq. (35), beside the critic's
gradient and from the states its noisy behaviour visited. The students of the harbour-wide runs fail from
hard starts their teacher berths from (docs/harbour-wide.md): DAgger (Ross et al., 2011) labels the states
the student itself reaches and fits it to them, with no critic in the loss.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

DAGGER = "dagger"  # the Decision.buffer of a DAgger step: its label goes to the label set, not to the replay


class DaggerPhase:
    """The aggregated (observation, label) pairs of the phase, and the fit of the actor to them."""

    def __init__(self, after: int, episodes: int, steps: int, lr: float, batch_size: int, seed: int, obs_dim: int) -> None:
        self.after, self.episodes, self.steps, self.lr, self.batch_size = after, episodes, steps, lr, batch_size
        self.obs_dim = obs_dim
        self.observations: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.generator = torch.Generator().manual_seed(seed + 20)  # the fit's minibatches
        self.fits = 0

    @classmethod
    def from_config(cls, cfg, obs_dim: int) -> DaggerPhase:
        """The phase of an SGAC config with ``dagger_after`` set (its minibatches as SGAC's ``batch_size``)."""
        return cls(cfg.dagger_after, cfg.dagger_episodes, cfg.dagger_steps, cfg.dagger_lr, cfg.batch_size, cfg.seed,
                   obs_dim)

    def active(self, episodes_done: int) -> bool:
        """Whether the episode after ``episodes_done`` ones is a DAgger episode."""
        return episodes_done >= self.after

    def add(self, observation: np.ndarray, label: np.ndarray) -> None:
        self.observations.append(np.asarray(observation, dtype=np.float32).copy())
        self.labels.append(np.asarray(label, dtype=np.float32).copy())

    def fit_due(self, episodes_done: int) -> bool:
        """After the last episode of an iteration (``episodes`` DAgger episodes since the last fit)."""
        return episodes_done > self.after and (episodes_done - self.after) % self.episodes == 0

    def fit(self, actor: nn.Module) -> float:
        """``steps`` Adam steps (a fresh Adam each iteration) of the mean squared error between the actor's
        action and the label over minibatches of the whole set; the last minibatch's loss (nan without labels)."""
        if not self.labels:
            return float("nan")
        obs, labels = torch.as_tensor(np.stack(self.observations)), torch.as_tensor(np.stack(self.labels))
        optimiser = torch.optim.Adam(actor.parameters(), lr=self.lr)
        loss = torch.full((), float("nan"))
        for _ in range(self.steps):
            batch = torch.randint(len(obs), (min(self.batch_size, len(obs)),), generator=self.generator)
            loss = ((actor(obs[batch]) - labels[batch]) ** 2).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        self.fits += 1
        return float(loss.detach())

    def state_dict(self) -> dict:
        return {"observations": _table(self.observations, self.obs_dim), "labels": _table(self.labels, 2),
                "generator": self.generator.get_state(), "fits": self.fits}

    def load_state_dict(self, state: dict) -> None:
        self.observations = [row.copy() for row in state["observations"].numpy()]
        self.labels = [row.copy() for row in state["labels"].numpy()]
        self.generator.set_state(state["generator"])
        self.fits = int(state["fits"])


def _table(rows: list[np.ndarray], width: int) -> torch.Tensor:
    """The rows as one (n, width) float32 tensor, also when there are none yet."""
    return torch.as_tensor(np.stack(rows) if rows else np.zeros((0, width), np.float32))
