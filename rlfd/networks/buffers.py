"""Preallocated ring replay buffer: (s, a, [a_E], r, s', terminated) plus the raw states and previous action.

All columns live in one float32 tensor (capacity, width); ``add`` writes a row through a numpy
view of it and ``sample`` gathers a minibatch with one ``index_select`` into a preallocated
batch tensor, so neither allocates per step. The raw SI state, the previous action and the raw
next state are what MPBE relabelling and the dynamics model f_hat need.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from rlfd.task import ACT_DIM, OBS_DIM

STATE_DIM = 6


@dataclass
class Batch:
    """Views into the buffer's batch tensor: valid until the next ``sample`` of the same buffer."""

    obs: torch.Tensor
    act: torch.Tensor
    act_expert: torch.Tensor | None
    rew: torch.Tensor  # (B,)
    next_obs: torch.Tensor
    terminated: torch.Tensor  # (B,) 1.0 where the transition ended in a termination (no bootstrap)
    state: torch.Tensor
    prev_act: torch.Tensor
    next_state: torch.Tensor


class ReplayBuffer:
    """Ring buffer of transitions; ``with_expert`` adds the expert-label column a_E (SGAC)."""

    def __init__(self, capacity: int, batch_size: int, with_expert: bool = False, generator: torch.Generator | None = None,
                 obs_dim: int = OBS_DIM):
        widths = [("obs", obs_dim), ("act", ACT_DIM)]
        if with_expert:
            widths.append(("act_expert", ACT_DIM))
        widths += [("rew", 1), ("next_obs", obs_dim), ("terminated", 1), ("state", STATE_DIM),
                   ("prev_act", ACT_DIM), ("next_state", STATE_DIM)]
        self.slices: dict[str, slice] = {}
        start = 0
        for name, width in widths:
            self.slices[name] = slice(start, start + width)
            start += width
        self.width = start
        self.capacity = capacity
        self.with_expert = with_expert
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)
        self.data = torch.zeros(capacity, self.width)
        self._rows = self.data.numpy()  # shares memory with self.data
        self.ptr = 0
        self.size = 0
        self._batch = torch.empty(batch_size, self.width)
        self._idx = torch.empty(batch_size, dtype=torch.long)
        self._views = self.view(self._batch)  # the default batch's column views, made once

    def __len__(self) -> int:
        return self.size

    def add(self, obs, act, rew: float, next_obs, terminated: bool, state, prev_act, next_state, act_expert=None) -> None:
        row = self._rows[self.ptr]
        s = self.slices
        row[s["obs"]] = obs
        row[s["act"]] = act
        if self.with_expert:
            assert act_expert is not None, "this buffer stores the expert label a_E"
            row[s["act_expert"]] = act_expert
        row[s["rew"]] = rew
        row[s["next_obs"]] = next_obs
        row[s["terminated"]] = float(terminated)
        row[s["state"]] = state
        row[s["prev_act"]] = prev_act
        row[s["next_state"]] = next_state
        self.ptr = (self.ptr + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int | None = None) -> Batch:
        """Uniform minibatch (with replacement) drawn with the buffer's own torch generator."""
        assert self.size > 0, "sampling an empty buffer"
        if batch_size is None or batch_size == len(self._idx):
            torch.randint(0, self.size, self._idx.shape, generator=self.generator, out=self._idx)
            torch.index_select(self.data, 0, self._idx, out=self._batch)
            return self._views
        idx, out = torch.empty(batch_size, dtype=torch.long), torch.empty(batch_size, self.width)
        torch.randint(0, self.size, idx.shape, generator=self.generator, out=idx)
        torch.index_select(self.data, 0, idx, out=out)
        return self.view(out)

    def view(self, rows: torch.Tensor) -> Batch:
        s = self.slices
        return Batch(
            obs=rows[:, s["obs"]],
            act=rows[:, s["act"]],
            act_expert=rows[:, s["act_expert"]] if self.with_expert else None,
            rew=rows[:, s["rew"]].squeeze(-1),
            next_obs=rows[:, s["next_obs"]],
            terminated=rows[:, s["terminated"]].squeeze(-1),
            state=rows[:, s["state"]],
            prev_act=rows[:, s["prev_act"]],
            next_state=rows[:, s["next_state"]],
        )

    def all(self) -> Batch:
        """Every stored transition (in storage order), as views."""
        return self.view(self.data[: self.size])

    def state_dict(self) -> dict:
        return {"data": self.data[: self.size].clone(), "ptr": self.ptr, "size": self.size,
                "generator": self.generator.get_state(), "with_expert": self.with_expert}

    def load_state_dict(self, state: dict) -> None:
        assert state["with_expert"] == self.with_expert, "buffer layout differs from the checkpoint"
        size = int(state["size"])
        assert size <= self.capacity, "checkpoint buffer larger than the configured capacity"
        self.data[:size] = state["data"]
        self.ptr, self.size = int(state["ptr"]), size
        self.generator.set_state(state["generator"])
