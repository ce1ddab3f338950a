"""Adam through torch's fused CPU kernel, without ``torch.optim``'s per-call Python machinery.

At our network sizes an update is a few hundred microseconds, and ``torch.optim.Adam.step`` adds
roughly a hundred of them (grad-mode guards, profiler hooks, grouping by device and dtype) and
``zero_grad`` more. This class keeps the same state (exp_avg, exp_avg_sq, step per parameter) and
calls the same kernel, ``torch._fused_adam_``, as ``torch.optim.Adam(fused=True)``; a test checks
that both give identical parameters.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch


class FusedAdam:
    """Adam (no weight decay, no amsgrad) for one group of CPU float parameters."""

    def __init__(self, params: Iterable[torch.nn.Parameter], lr: float = 1e-3, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8):
        self.params = list(params)
        self.lr, self.betas, self.eps = lr, betas, eps
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        # one step counter shared by every parameter (they always step together): one add_ per step instead
        # of a per-tensor _foreach_add_; the kernel reads the same value for each, as with separate counters
        self._step = torch.zeros((), dtype=torch.float32)
        self.steps = [self._step] * len(self.params)

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    def step(self) -> None:
        grads = [p.grad for p in self.params]
        assert all(g is not None for g in grads), "FusedAdam.step without gradients"
        self.step_grads(grads)

    @torch.no_grad()
    def step_grads(self, grads: list[torch.Tensor]) -> None:
        """One Adam step with ``grads`` given in the order of ``params`` (the hand-derived gradients of
        ``rlfd.networks.nets``; ``.grad`` is neither read nor written)."""
        self._step.add_(1)
        torch._fused_adam_(self.params, grads, self.exp_avg, self.exp_avg_sq, [], self.steps, amsgrad=False,
                           lr=self.lr, beta1=self.betas[0], beta2=self.betas[1], weight_decay=0.0, eps=self.eps,
                           maximize=False, grad_scale=None, found_inf=None)

    def state_dict(self) -> dict:
        return {"exp_avg": [t.clone() for t in self.exp_avg], "exp_avg_sq": [t.clone() for t in self.exp_avg_sq],
                "steps": [t.clone() for t in self.steps], "lr": self.lr, "betas": self.betas, "eps": self.eps}

    def load_state_dict(self, state: dict) -> None:
        for name in ("exp_avg", "exp_avg_sq"):
            for mine, saved in zip(getattr(self, name), state[name], strict=True):
                mine.copy_(saved)
        assert len(state["steps"]) == len(self.params), "optimiser state of another network"
        self._step.copy_(state["steps"][0])
        self.lr, self.betas, self.eps = state["lr"], tuple(state["betas"]), state["eps"]
