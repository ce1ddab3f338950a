"""Would ``torch.compile`` (inductor's CPU backend) speed up the critic update? One TD3 critic
gradient (eq. 38-39: target with smoothing noise, twin critics, MSE, gradients) at batch 256 timed
three ways in one process, alternated: autograd, the shipped hand-derived gradients
(``rlfd.networks.nets.td_grads``) and autograd compiled by ``torch.compile(dynamic=False)``.

    OMP_NUM_THREADS=1 python benchmarks/bench_compile.py

Prints the compile time and each path's best block time (2 rounds of 7 blocks of 200 calls) and
the ratio compiled / hand-derived. The optimiser step is not included (the same fused Adam follows
all three).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from rlfd.networks.nets import EnsembleCritic, make_actor, td_grads  # noqa: E402

BATCH = 256


def main() -> int:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    critic, critic_target, actor_target = EnsembleCritic(2), EnsembleCritic(2), make_actor()
    params = list(critic.parameters())
    batch = (torch.randn(BATCH, 9), torch.rand(BATCH, 2) * 2 - 1, torch.randn(BATCH), torch.randn(BATCH, 9),
             torch.zeros(BATCH))

    def target(rew, next_obs, terminated):
        noise = (torch.randn(BATCH, 2) * 0.2).clamp(-0.5, 0.5)
        a_next = (actor_target(next_obs) + noise).clamp(-1.0, 1.0)
        return rew + 0.9 * (1.0 - terminated) * critic_target(next_obs, a_next).min(0).values  # eq. (39)

    def autograd(obs, act, rew, next_obs, terminated):
        with torch.no_grad():
            y = target(rew, next_obs, terminated)
        loss = ((critic(obs, act) - y) ** 2).mean(-1).sum()  # eq. (38)
        return torch.autograd.grad(loss, params)

    def hand(obs, act, rew, next_obs, terminated):
        with torch.no_grad():
            return td_grads(critic, obs, act, target(rew, next_obs, terminated))

    start = time.perf_counter()
    compiled = torch.compile(autograd, dynamic=False)
    compiled(*batch)
    compile_seconds = time.perf_counter() - start

    def best_us(fn) -> float:
        for _ in range(50):
            fn(*batch)
        best = float("inf")
        for _ in range(7):
            t = time.perf_counter()
            for _ in range(200):
                fn(*batch)
            best = min(best, (time.perf_counter() - t) / 200)
        return best * 1e6

    times: dict[str, float] = {}
    for _ in range(2):  # alternated rounds: the load of a shared machine changes between them
        for name, fn in (("autograd", autograd), ("hand-derived (shipped)", hand), ("torch.compile", compiled)):
            times[name] = min(times.get(name, float("inf")), best_us(fn))
    print(f"torch {torch.__version__}, 1 thread, batch {BATCH}; torch.compile took {compile_seconds:.1f} s")
    for name, us in times.items():
        print(f"  {name:24s} {us:8.0f} us")
    print(f"compiled / hand-derived: {times['torch.compile'] / times['hand-derived (shipped)']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
