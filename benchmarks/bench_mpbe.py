"""MPBE's per-step label (one visited state) three ways: the C rollout (rlfd.mpbe.mpbe_kernel, the default),
numpy on float64 copies of the weights, numpy on the live float32 views (the same labels bit for bit).

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/bench_mpbe.py --horizon 10 [--mpbe-optimizer cem]

Trains a short SGAC run (twin backend, learned model, rate governor, the given horizon) so that the
networks and f_hat are real, then times ``learner.expert`` on its last visited state each way in
alternated blocks (``--rounds`` of 200 calls each, the best of each way) and prints the ratios, whether
the numpy labels agree bit for bit and the C label's largest difference from them. Every label starts
from no warm start (``reset_plan``), so that CEM's and MPPI's labels do not depend on the way before.
"""

from __future__ import annotations

import argparse
import sys
import timeit
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.bench_learners import Keep  # noqa: E402
from fmu.files import scratch_folder  # noqa: E402
from rlfd.config import MPBE_OPTIMIZERS, field_default, make_config  # noqa: E402
from rlfd.training.train import train  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=3, help="training episodes before timing")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--mpbe-optimizer", default=field_default("mpbe_optimizer"),
                        choices=[o for o in MPBE_OPTIMIZERS if o != "nmpc"], help="MPBE's optimiser (default: the package's)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = make_config("sgac", drop_foreign=True, backend="twin", episodes=args.episodes, seed=0, warmup_steps=256,
                      model="learned", horizon=args.horizon, limit_handling="governor", eval_every=10**6,
                      mpbe_optimizer=args.mpbe_optimizer,
                      checkpoint_every=10**6)
    keep = Keep()
    with scratch_folder() as tmp:
        train(cfg, Path(tmp) / "run", progress=False, callbacks=[keep])
    learner = keep.trainer.learner
    mpbe = learner.mpbe
    rows = next(iter(learner.buffers.values())).all()
    state, prev = rows.state[-1].double().numpy(), rows.prev_act[-1].double().numpy()
    kernel, copies, views = mpbe.kernel, mpbe.nets[np.float64], mpbe.nets[np.float32]
    assert kernel is not None, "the C rollout does not take this set-up"
    ways = {"C rollout": (kernel, copies), "float64 copies": (None, copies), "float32 views": (None, views)}
    best = dict.fromkeys(ways, float("inf"))
    labels = {}
    start = mpbe.rng.bit_generator.state
    for _ in range(args.rounds):
        for name, (way_kernel, nets) in ways.items():
            mpbe.kernel, mpbe.nets[np.float64] = way_kernel, nets
            mpbe.rng.bit_generator.state = start  # every way labels under the same noise
            mpbe.reset_plan()
            labels[name] = learner.expert(state, prev)

            def label() -> None:
                mpbe.reset_plan()  # each label from no warm start, as the first step of an episode
                learner.expert(state, prev)

            best[name] = min(best[name], min(timeit.repeat(label, number=200, repeat=1)) / 200)
    mpbe.kernel, mpbe.nets[np.float64] = kernel, copies
    print(f"torch {torch.__version__}, numpy {np.__version__}, SGAC, learned model, governor, H = {args.horizon}, "
          f"M = {mpbe.M}, optimiser {args.mpbe_optimizer}, {args.episodes} training episodes")
    for name, seconds in best.items():
        print(f"  MPBE label, {name:14s}: {seconds * 1e6:7.0f} us per step (best of {args.rounds} blocks of 200)")
    same = np.array_equal(labels["float64 copies"], labels["float32 views"])
    gap = float(np.max(np.abs(labels["C rollout"] - labels["float64 copies"])))
    print(f"  float64 copies / C rollout: {best['float64 copies'] / best['C rollout']:.2f}x; "
          f"float32 views / float64 copies: {best['float32 views'] / best['float64 copies']:.2f}x")
    print(f"  numpy labels bit-identical: {same}; C label - numpy label: {gap:.1e} at most")
    return 0 if same and gap < 1e-9 else 1


if __name__ == "__main__":
    raise SystemExit(main())
