"""Probe: MPBE's C rollout with its products in blocks of named sums against an older rollout source:
are the plans bit-identical, and how much faster is a plan? (docs/benchmarks.md, "MPBE's label: the
products in registers")

    git show dac3f07:rlfd/c/mpbe_rollout.c > /tmp/old_rollout.c
    OMP_NUM_THREADS=1 python experiments/mpbe_product_blocks.py /tmp/old_rollout.c

Trains a short SGAC run (twin backend, learned f_hat, rate governor, H = 10, CEM) so the networks are
real, builds both sources with the package's flags, plans 200 visited states with each (the same
noise) and compares first actions and scores as bits, then times one plan of M = 10 rows each way
in alternated blocks (the best of each)."""

from __future__ import annotations

import argparse
import ctypes
import sys
import timeit
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.bench_learners import Keep  # noqa: E402
from fmu.files import scratch_folder  # noqa: E402
from fmu.fmi.build import cached_library  # noqa: E402
from rlfd.config import make_config  # noqa: E402
from rlfd.mpbe import mpbe_kernel  # noqa: E402
from rlfd.training.train import train  # noqa: E402


def load(name: str, source: Path):
    lib = cached_library(f"mpbe_rollout_probe_{name}", source, f"MPBE's rollout ({name})",
                         (*mpbe_kernel.KERNEL_FLAGS, "-I", str(mpbe_kernel.INCLUDE)), [mpbe_kernel.INCLUDE / "governor.h"])
    p, i = ctypes.c_void_p, ctypes.c_int
    lib.mpbe_rollout.restype = ctypes.c_long
    lib.mpbe_rollout.argtypes = [i, i, p, p, p, p, i, p, p, p, i, p, p, p, i, i, p, p, p, p, p]
    return lib


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path, help="an older rlfd/c/mpbe_rollout.c")
    parser.add_argument("--rounds", type=int, default=9)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = make_config("sgac", drop_foreign=True, backend="twin", episodes=3, seed=0, warmup_steps=256, model="learned",
                      horizon=10, limit_handling="governor", eval_every=10**6, checkpoint_every=10**6, mpbe_optimizer="cem")
    keep = Keep()
    with scratch_folder() as tmp:
        train(cfg, Path(tmp) / "run", progress=False, callbacks=[keep])
    kernel = keep.trainer.learner.mpbe.kernel
    rows = next(iter(keep.trainer.learner.buffers.values())).all()
    states, prev = rows.state[-200:].double().numpy(), rows.prev_act[-200:].double().numpy()
    libs = {"older source": load("old", args.old), "this checkout": load("new", mpbe_kernel.SOURCE)}
    plans = {}
    for name, lib in libs.items():
        kernel.lib = lib
        plans[name] = [kernel(states[k:k + 1], prev[k:k + 1], np.random.default_rng(k).normal(size=(10, 10, 2)) * 0.3)[:2]
                       for k in range(len(states))]
    same = all(a.tobytes() == b.tobytes() for pa, pb in zip(*plans.values()) for a, b in zip(pa, pb))
    z = np.random.default_rng(1).normal(size=(10, 10, 2)) * 0.3
    best = dict.fromkeys(libs, float("inf"))
    for _ in range(args.rounds):
        for name, lib in libs.items():
            kernel.lib = lib
            best[name] = min(best[name], min(timeit.repeat(lambda: kernel(states[:1], prev[:1], z), number=300, repeat=1)) / 300)
    print(f"f_hat {kernel.model.sizes.tolist()}, critic head {kernel.critic[0].sizes.tolist()}, M = 10, H = 10")
    for name, seconds in best.items():
        print(f"  {name:14s}: {seconds * 1e6:6.0f} us a plan (best of {args.rounds} blocks of 300)")
    print(f"  older / this: {best['older source'] / best['this checkout']:.2f}x; 200 plans bit-identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
