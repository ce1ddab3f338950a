"""MPBE's per-step label (one visited state, numpy path) on float64 copies of the weights against the
live float32 views: the same labels bit for bit, the cast made once per plan instead of on every product.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/bench_mpbe.py --horizon 10

Trains a short SGAC run (twin backend, learned model, rate governor, the given horizon) so that the
networks and f_hat are real, then times ``learner.expert`` on its last visited state both ways in
alternated blocks (``--rounds`` of 200 calls each, the best of each way) and prints the ratio and
whether the labels agree bit for bit.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import timeit
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.bench_learners import Keep  # noqa: E402
from rlfd.config import make_config  # noqa: E402
from rlfd.train import train  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=3, help="training episodes before timing")
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = make_config("sgac", drop_foreign=True, backend="twin", episodes=args.episodes, seed=0, warmup_steps=256,
                      model="learned", horizon=args.horizon, limit_handling="governor", eval_every=10**6,
                      checkpoint_every=10**6)
    keep = Keep()
    with tempfile.TemporaryDirectory() as tmp:
        train(cfg, Path(tmp) / "run", progress=False, callbacks=[keep])
    learner = keep.trainer.learner
    mpbe = learner.mpbe
    rows = next(iter(learner.buffers.values())).all()
    state, prev = rows.state[-1].double().numpy(), rows.prev_act[-1].double().numpy()
    ways = {"float64 copies": mpbe.nets[np.float64], "float32 views": mpbe.nets[np.float32]}
    best = dict.fromkeys(ways, float("inf"))
    labels = {}
    start = mpbe.rng.bit_generator.state
    for _ in range(args.rounds):
        for name, nets in ways.items():
            mpbe.nets[np.float64] = nets
            mpbe.rng.bit_generator.state = start  # both ways label under the same noise
            labels[name] = learner.expert(state, prev)
            best[name] = min(best[name], min(timeit.repeat(lambda: learner.expert(state, prev), number=200, repeat=1)) / 200)
    mpbe.nets[np.float64] = ways["float64 copies"]
    print(f"torch {torch.__version__}, numpy {np.__version__}, SGAC, learned model, governor, H = {args.horizon}, "
          f"M = {mpbe.M}, {args.episodes} training episodes")
    for name, seconds in best.items():
        print(f"  MPBE label on {name}: {seconds * 1e6:7.0f} us per step (best of {args.rounds} blocks of 200)")
    same = np.array_equal(*labels.values())
    print(f"  views / copies: {best['float32 views'] / best['float64 copies']:.2f}x; labels bit-identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
