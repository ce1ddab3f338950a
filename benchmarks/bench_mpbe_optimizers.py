"""MPBE's optimisers and models at equal compute: label time and the score of the label's plan.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/bench_mpbe_optimizers.py

Trains a short SGAC run (twin backend, rate governor, H = 10) so that the actor, the critic and
f_hat are real, then labels the same 64 visited states of its replay buffer with each set-up, in
order, one state at a time as training does (warm starts follow the states' order): random shooting
with M = 10 and M = 30, CEM and MPPI with 3 rounds of M = 10 (30 rollouts of H steps per label, as
shooting with M = 30), and random shooting with M = 10 through each dynamics model. Prints per set-up
the rollouts per label, the microseconds per label (best of --rounds) and the mean best score of the
plans (the discounted model return plus the critic's tail, eq. 23: higher is a better plan; models
differ in what they predict, so compare scores within one model only).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.bench_learners import Keep  # noqa: E402
from fmu.files import scratch_folder  # noqa: E402
from rlfd.config import make_config  # noqa: E402
from rlfd.training.train import train  # noqa: E402

SETUPS = (  # label, optimizer, model, sequences, iterations
    ("shooting, M = 10", "shooting", "learned", 10, 1),
    ("shooting, M = 30", "shooting", "learned", 30, 1),
    ("CEM, 3 x 10, warm", "cem", "learned", 10, 3),
    ("MPPI, 3 x 10, warm", "mppi", "learned", 10, 3),
    ("shooting, M = 10, known model", "shooting", "known", 10, 1),
    ("shooting, M = 10, grey-box model", "shooting", "greybox", 10, 1),
    ("shooting, M = 10, ensemble of 5", "shooting", "ensemble", 10, 1),
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=4, help="training episodes before timing")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("command: OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/bench_mpbe_optimizers.py "
          f"--episodes {args.episodes} --rounds {args.rounds}")
    from rlfd.mpbe.dynamics import EnsembleModel, GreyBoxModel, KnownModel
    from rlfd.mpbe.mpbe import MPBE

    cfg = make_config("sgac", drop_foreign=True, backend="twin", episodes=args.episodes, seed=0, warmup_steps=256,
                      limit_handling="governor", eval_every=10**6, checkpoint_every=10**6)
    keep = Keep()
    with scratch_folder() as tmp:
        train(cfg, Path(tmp) / "run", progress=False, callbacks=[keep])
    learner = keep.trainer.learner
    batch = learner.buffers["main"].all() if "main" in learner.buffers else next(iter(learner.buffers.values())).all()
    states = batch.state.numpy().astype(np.float64)[-64:]
    prev = batch.prev_act.numpy().astype(np.float64)[-64:]
    buffers = list(learner.buffers.values())
    models = {"learned": learner.model, "known": KnownModel()}
    grey = GreyBoxModel(cfg.governor_margin * learner.task.limits.yaw_rate)
    grey.fit(buffers, 0, 0)
    models["greybox"] = grey
    ensemble = EnsembleModel(learner.task, cfg.lr, 5)
    ensemble.fit(buffers, 200, 256)
    models["ensemble"] = ensemble
    print(f"| set-up | rollouts of H = {cfg.horizon} per label | us per label | mean best score |")
    print("|---|---|---|---|")
    for label, optimizer, model, sequences, iterations in SETUPS:
        expert = MPBE(learner.actor, learner.critic_target, models[model], learner.task, cfg.gamma, cfg.sigma,
                      sequences, cfg.horizon, terminates=learner.mpbe.terminates, seed=5,
                      governor=learner.mpbe.governor, optimizer=optimizer, iterations=iterations, elites=3,
                      warm_start=optimizer != "shooting")
        best_time, scores = float("inf"), []
        for _ in range(args.rounds):
            expert.reset_plan()
            expert.rng = np.random.default_rng(5)
            scores = []
            start = time.perf_counter()
            for s, p in zip(states, prev):
                _, best, _ = expert.plan(s[None], p[None])
                scores.append(float(best[0]))
            best_time = min(best_time, (time.perf_counter() - start) / len(states))
        print(f"| {label} | {sequences * iterations} | {best_time * 1e6:,.0f} | {np.mean(scores):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
