"""Learner benchmark: each learner's environment + update steps/s in the real training loop, one update's
achieved GFLOP/s against a same-run sgemm measurement of the same matrix shapes, and our TD3 against
stable-baselines3's TD3 on the same environment with matched sizes, batch, gamma and one update per step.

    python benchmarks/bench_learners.py [--episodes 100] [--min-steps 1000] [--backend twin|fmu] [--model known|learned|...]
        [--mpbe-optimizer shooting|cem|mppi] [--no-sb3] [--real-run]

Single torch thread, like training. Numbers depend on the machine and its load: run it on an idle machine.
``--real-run`` also times the shipped 700-episode SGAC run (examples/pretrained/sgac-case1/COMMAND: case 1,
FMU backend, learned model), a few minutes. docs/benchmarks.md explains every figure.
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from fmu.files import scratch_folder
from fmu.task import ACT_DIM, OBS_DIM
from rlfd.config import MODELS, MPBE_OPTIMIZERS, field_default, make_config
from rlfd.networks.nets import ACTOR_HIDDEN, CRITIC_HIDDEN

Matmul = tuple[int, int, int, float]  # (m, k, n, times per update): an (m, k) @ (k, n) product


class Keep:
    """A training callback that keeps the trainer (its learner, warmed up on real data, is timed afterwards)."""

    trainer = None

    def on_train_end(self, trainer) -> None:
        self.trainer = trainer


def ours(algo: str, episodes: int, backend: str, model: str, batch: int, warmup: int = 256,
         min_steps: int = 1000, keep: Keep | None = None, optimizer: str | None = None) -> tuple[float, int]:
    """Steady-state steps/s of ``rlfd.training.train.train`` for ``algo``: from metrics.csv's steps and wall_time,
    counted after twice the warm-up so start-up and warm-up do not count. When early episodes crash and
    ``episodes`` gives fewer than ``min_steps`` such steps, the run is resumed with twice the episodes
    until it has them (the first episode after each resume is not counted: it carries the final test).
    ``keep`` (a :class:`Keep`) receives the trainer, whose learner is then timed on its own; ``optimizer`` is
    MPBE's (the config's default when None; the learners without MPBE ignore it)."""
    from rlfd.training.train import train

    chosen = {} if optimizer is None else {"mpbe_optimizer": optimizer}
    cfg = make_config(algo, drop_foreign=True, backend=backend, episodes=episodes, seed=0, warmup_steps=warmup, model=model,
                      batch_size=batch, eval_every=10**6, checkpoint_every=10**6, **chosen)
    keep = keep if keep is not None else Keep()
    with scratch_folder() as tmp:
        run, resumed = Path(tmp) / "run", set()
        train(cfg, run, progress=False, callbacks=[keep])
        while True:
            table = list(csv.DictReader((run / "metrics.csv").open()))
            steps, seconds = measured(table, 2 * warmup, resumed)
            if steps >= min_steps:
                return steps / seconds, steps
            resumed.add(cfg.episodes)
            cfg.episodes *= 2
            train(cfg, run, resume=True, progress=False, callbacks=[keep])


def measured(table: list[dict], after_steps: int, resumed: set[int]) -> tuple[int, float]:
    """(steps, seconds) summed over episodes that start at or after ``after_steps`` total steps, skipping the
    first episode after each resume (``resumed`` holds the episode counts a run was resumed from)."""
    steps, seconds = 0, 0.0
    for prev, row in zip(table, table[1:]):
        if int(prev["steps"]) >= after_steps and int(prev["episode"]) not in resumed:
            steps += int(row["steps"]) - int(prev["steps"])
            seconds += float(row["wall_time"]) - float(prev["wall_time"])
    return steps, seconds


# ---- the arithmetic of one update ----------------------------------------------------------------
CRITIC_IN = OBS_DIM + ACT_DIM


def critic_forward(b: int, heads: int) -> list[Matmul]:
    return [(b, CRITIC_IN, CRITIC_HIDDEN, heads), (b, CRITIC_HIDDEN, CRITIC_HIDDEN, heads), (b, CRITIC_HIDDEN, 1, heads)]


def critic_backward(b: int, heads: int) -> list[Matmul]:
    """Weight gradients of the three layers and input gradients of the upper two (the input needs none)."""
    weights = [(CRITIC_IN, b, CRITIC_HIDDEN, heads), (CRITIC_HIDDEN, b, CRITIC_HIDDEN, heads), (CRITIC_HIDDEN, b, 1, heads)]
    return weights + [(b, 1, CRITIC_HIDDEN, heads), (b, CRITIC_HIDDEN, CRITIC_HIDDEN, heads)]


def q1_input_backward(b: int) -> list[Matmul]:
    """dQ_1/d(s, a) through the first head, its weights fixed (the actor's gradient)."""
    return [(b, 1, CRITIC_HIDDEN, 1), (b, CRITIC_HIDDEN, CRITIC_HIDDEN, 1), (b, CRITIC_HIDDEN, CRITIC_IN, 1)]


ACTOR_WIDTHS = (OBS_DIM, *ACTOR_HIDDEN, ACT_DIM)  # the actor's layers in to out (ACTOR_HIDDEN: its hidden widths)


def actor_forward(b: int) -> list[Matmul]:
    return [(b, i, o, 1) for i, o in zip(ACTOR_WIDTHS, ACTOR_WIDTHS[1:])]


def actor_backward(b: int) -> list[Matmul]:
    """Each layer's weight gradient, from the output down, and the gradient into each hidden layer below it."""
    layers = list(zip(ACTOR_WIDTHS, ACTOR_WIDTHS[1:]))[::-1]  # (in, out), the output layer first
    products = []
    for n, (i, o) in enumerate(layers):
        products.append((o, b, i, 1))  # the layer's weight gradient
        if n < len(layers) - 1:  # the gradient into its input; the actor's own input needs none
            products.append((b, o, i, 1))
    return products


def update_matmuls(algo: str, b: int, actor_delay: int) -> list[Matmul]:
    """Every matrix product of one update of ``algo`` at batch ``b``; the actor's share counts 1 / delay."""
    heads = 1 if algo.startswith("mpddpg") else 2
    n = 2 * b if algo == "mpddpg-smbc" else b  # SM & BC: a batch from each buffer
    critic = actor_forward(n) + critic_forward(n, heads) + critic_forward(n, heads) + critic_backward(n, heads)  # target, step
    q1_hidden = critic_forward(b, 1)[:2]  # Q_1's hidden layers: its gradient needs their ReLU masks, not Q_1 itself
    actor = actor_forward(b) + q1_hidden + q1_input_backward(b) + actor_backward(b)  # eq. (18) / (35)
    if algo == "sgac":
        actor += actor_forward(b)  # D under the updated actor, eq. (37)
    if algo == "mpddpg-smbc":
        actor += actor_forward(b) + actor_backward(b)  # the BC term on RB_E, eq. (31)
    return critic + [(m, k, o, times / actor_delay) for m, k, o, times in actor]


def multiply_adds(matmuls: list[Matmul]) -> float:
    return sum(m * k * o * times for m, k, o, times in matmuls)


def best_time(fn: Callable[[], object], calls: int, repeats: int) -> float:
    """Seconds per call: the fastest of ``repeats`` blocks of ``calls`` calls (the least disturbed by load)."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def sgemm_time(matmuls: list[Matmul], calls: int = 100, repeats: int = 1) -> float:
    """Seconds of the same products as single torch.mm calls on preallocated float32 operands (the limit)."""
    cache: dict[tuple[int, int, int], float] = {}
    for m, k, o, _ in matmuls:
        if (m, k, o) not in cache:
            a, w, out = torch.randn(m, k), torch.randn(k, o), torch.empty(m, o)
            cache[(m, k, o)] = best_time(lambda: torch.mm(a, w, out=out), calls, repeats)
    return sum(cache[(m, k, o)] * times for m, k, o, times in matmuls)


def update_and_limit(learner, matmuls: list[Matmul], rounds: int = 9) -> tuple[float, float]:
    """Seconds per ``learner.update()`` on its trained buffers (it goes on learning while timed) and of the
    same products as plain sgemm: blocks of 100 of each, alternated ``rounds`` times, the best of each (a
    shared machine's load then weighs on both alike)."""
    update, limit = float("inf"), float("inf")
    for _ in range(rounds):
        update = min(update, best_time(learner.update, 100, 1))
        limit = min(limit, sgemm_time(matmuls))
    return update, limit


def label_time(learner, calls: int = 300, repeats: int = 5) -> float:
    """Seconds per MPBE label of one visited state (the per-step query, numpy path)."""
    rows = next(iter(learner.buffers.values())).all()
    state, prev = rows.state[-1].double().numpy(), rows.prev_act[-1].double().numpy()
    return best_time(lambda: learner.expert(state, prev), calls, repeats)


def env_step_time(backend: str, steps: int = 200, repeats: int = 5) -> float:
    """Seconds per environment step of the training env (``rlfd.envs.factory.make_env``, SGAC's defaults),
    best of ``repeats`` blocks; an episode that ends is reset outside the timed calls' count."""
    from rlfd.envs.factory import make_env

    env = make_env(make_config("sgac", backend=backend))
    rng = np.random.default_rng(0)
    env.reset(seed=0)

    def step() -> None:
        *_, terminated, truncated, _ = env.step(rng.uniform(-1.0, 1.0, 2))
        if terminated or truncated:
            env.reset()

    return best_time(step, steps, repeats)


def interleaved_times(learner, backend: str, steps: int = 100, repeats: int = 5) -> tuple[float, float, float]:
    """Seconds per MPBE label, environment step and update when they alternate as in the training loop
    (label, env step, update; best of ``repeats`` blocks of ``steps``): each runs after the others have
    used the caches, unlike :func:`label_time`, :func:`env_step_time` and :func:`update_and_limit`."""
    from rlfd.envs.factory import make_env

    env = make_env(make_config("sgac", backend=backend))
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    rows = next(iter(learner.buffers.values())).all()
    state, prev = rows.state[-1].double().numpy(), rows.prev_act[-1].double().numpy()
    best = [float("inf")] * 3
    for _ in range(repeats):
        spent = [0.0] * 3
        for _ in range(steps):
            t0 = time.perf_counter()
            learner.expert(state, prev)
            t1 = time.perf_counter()
            *_, terminated, truncated, _ = env.step(rng.uniform(-1.0, 1.0, 2))
            t2 = time.perf_counter()
            if terminated or truncated:
                env.reset()
            t3 = time.perf_counter()
            learner.update()
            t4 = time.perf_counter()
            spent = [spent[0] + t1 - t0, spent[1] + t2 - t1, spent[2] + t4 - t3]
        best = [min(b, t / steps) for b, t in zip(best, spent)]
    return best[0], best[1], best[2]


def fit_time(learner, repeats: int = 3) -> float:
    """Seconds of f_hat's fit after one episode (``model_updates`` gradient steps)."""
    return best_time(learner.end_episode, 1, repeats)


def sb3_td3(steps: int, backend: str, batch: int) -> tuple[float, str]:
    import stable_baselines3
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    from rlfd.envs.factory import make_env

    cfg = make_config("td3", backend=backend, batch_size=batch)
    env = make_env(cfg)
    model = TD3("MlpPolicy", env, learning_rate=cfg.lr, buffer_size=cfg.buffer_size, learning_starts=256,
                batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma, train_freq=1, gradient_steps=1,
                action_noise=NormalActionNoise(np.zeros(2), cfg.sigma * np.ones(2)), policy_delay=2,
                target_policy_noise=cfg.target_noise, target_noise_clip=cfg.noise_clip,
                policy_kwargs={"net_arch": {"pi": [30], "qf": [100, 100]}}, device="cpu", seed=0, verbose=0)
    model.learn(total_timesteps=512)  # warm-up and start-up, not timed (as for ours)
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start), stable_baselines3.__version__


def real_run() -> float:
    """Wall time (s) of the shipped pretrained run's own command (examples/pretrained/sgac-case1/COMMAND)."""
    from rlfd.config import TrainConfig
    from rlfd.training.train import train

    cfg = TrainConfig.load(Path(__file__).resolve().parents[1] / "examples" / "pretrained" / "sgac-case1" / "config.json")
    with scratch_folder() as tmp:
        train(cfg, Path(tmp) / "run", progress=False)
        rows = list(csv.DictReader((Path(tmp) / "run" / "metrics.csv").open()))
    return float(rows[-1]["wall_time"])


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100, help="training episodes per learner")
    parser.add_argument("--backend", default="twin", choices=("twin", "fmu"))
    parser.add_argument("--model", default="known", choices=[m for m in MODELS], help="MPBE dynamics")
    parser.add_argument("--mpbe-optimizer", default=field_default("mpbe_optimizer"),
                        choices=[o for o in MPBE_OPTIMIZERS if o != "nmpc"], help="MPBE's optimiser")
    parser.add_argument("--batch-size", type=int, default=field_default("batch_size"))
    parser.add_argument("--algos", default="td3,sgac,mpddpg,mpddpg-smbc")
    parser.add_argument("--min-steps", type=int, default=1000,
                        help="measured steps per learner at least (more episodes if needed)")
    parser.add_argument("--no-sb3", action="store_true")
    parser.add_argument("--real-run", action="store_true", help="also time the 700-episode SGAC run (a few minutes)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    b = args.batch_size
    print("command: OMP_NUM_THREADS=" + os.environ.get("OMP_NUM_THREADS", "(unset)") + " python " + " ".join(sys.argv))
    from rlfd.networks.output_layer import in_use

    kernel = "C kernel" if in_use(2, b, CRITIC_HIDDEN) else "torch.baddbmm (the C kernel does not match it here)"
    print(f"torch {torch.__version__}, 1 thread, backend {args.backend}, MPBE model {args.model}, MPBE optimiser "
          f"{args.mpbe_optimizer}, {args.episodes} episodes each, batch {b}; the critics' output layer: {kernel}", flush=True)
    print("steps/s: environment + update steps per second of the training loop (MPBE labels included);\n"
          "update: one learner.update() on its trained buffers; limit: the same matrix products as single\n"
          "torch.mm calls; both best of 9 alternated blocks; ratio = update / limit (1.0 = nothing but sgemm);\n"
          "MMAC: multiply-adds of one update (the actor's share / policy delay); GFLOP/s = 2 MAC / time", flush=True)
    rates: dict[str, float] = {}
    td3_steps, td3_update_ratio = 0, float("nan")
    limits: dict[str, float] = {}  # seconds of one update's matrix products as plain sgemm
    labels: dict[str, float] = {}  # seconds of one MPBE label (0 without MPBE)
    sgac_learner = None  # SGAC's trained learner, timed in the loop's order for the ceiling
    header = f"{'learner':12s} {'steps/s':>8s} {'update':>9s} {'MMAC':>6s} {'GFLOP/s':>8s} {'limit':>9s} {'lim GF/s':>8s} {'ratio':>6s}"
    lines = []
    for algo in args.algos.split(","):
        keep = Keep()
        rate, steps = ours(algo, args.episodes, args.backend, args.model, b, min_steps=args.min_steps, keep=keep,
                           optimizer=args.mpbe_optimizer)
        learner = keep.trainer.learner
        if algo == "sgac":
            sgac_learner = learner
        rates[algo] = rate
        matmuls = update_matmuls(algo, b, learner.cfg.actor_delay)
        torch.set_flush_denormal(True)  # as rlfd.training.trainer.Trainer.run trains (subnormals flushed)
        macs = multiply_adds(matmuls)
        t_update, t_limit = update_and_limit(learner, matmuls)
        ratio = t_update / t_limit
        if algo == "td3":
            td3_steps, td3_update_ratio = steps, ratio
        extra = ""
        limits[algo], labels[algo] = t_limit, 0.0
        if learner.mpbe is not None:
            t_label = labels[algo] = label_time(learner)
            extra = f"  (MPBE label {t_label * 1e6:.0f} us/step"
            if learner.cfg.model == "learned":
                extra += f", f_hat fit {fit_time(learner) * 1e3:.1f} ms/episode"
            extra += ")"
        torch.set_flush_denormal(False)
        lines.append(f"{algo:12s} {rate:8.1f} {t_update * 1e3:7.3f}ms {macs / 1e6:6.1f} {2 * macs / t_update / 1e9:8.1f} "
                     f"{t_limit * 1e3:7.3f}ms {2 * macs / t_limit / 1e9:8.1f} {ratio:5.2f}x{extra}")
        if len(lines) == 1:
            print(header)
        print(lines[-1], flush=True)
    print("\ntargets (issue 29: ratios of this one run; judged on an idle machine):")
    print(f"  our TD3 update / same-run matmul limit: {td3_update_ratio:.2f}x (target <= 1.3x): "
          f"{verdict(td3_update_ratio <= 1.3)}")
    if "sgac" in rates:
        t_env = env_step_time(args.backend)
        t_limit, t_label = limits["sgac"], labels["sgac"]
        ceiling = 1.0 / (t_limit + t_label + t_env)
        share = rates["sgac"] / ceiling
        print(f"  SGAC env+update steps/s / same-run ceiling: {rates['sgac']:.0f} / {ceiling:.0f} = {share:.2f} "
              f"(target >= 0.85): {verdict(share >= 0.85)}")
        print(f"    ceiling: the update at its matmul limit {t_limit * 1e3:.3f} ms + MPBE label {t_label * 1e3:.3f} ms "
              f"(optimiser {args.mpbe_optimizer}, model {args.model}) + env step {t_env * 1e3:.3f} ms per step")
        torch.set_flush_denormal(True)
        i_label, i_env, i_update = interleaved_times(sgac_learner, args.backend)
        torch.set_flush_denormal(False)
        print(f"    interleaved as in the training loop: MPBE label {i_label * 1e3:.3f} ms + env step {i_env * 1e3:.3f} ms "
              f"+ update {i_update * 1e3:.3f} ms per step = {1.0 / (i_label + i_env + i_update):.0f} steps/s")
    if not args.no_sb3 and "td3" in rates:
        sb3_rate, version = sb3_td3(td3_steps, args.backend, b)
        print(f"  SB3 TD3 {version}: {sb3_rate:.1f} env+update steps/s ({td3_steps} steps); our TD3 / SB3 TD3: "
              f"{rates['td3'] / sb3_rate:.2f}x (target >= 3x): {verdict(rates['td3'] / sb3_rate >= 3)}")
    if args.real_run:
        seconds = real_run()
        print(f"  700-episode SGAC run (case 1, FMU backend, learned model; the pretrained run's COMMAND): "
              f"{seconds / 60:.2f} min (issue 12's target < 2.5 min): {verdict(seconds < 150)}")
    else:
        print("  700-episode SGAC run (case 1, FMU, learned model, issue 12's target < 2.5 min): not run; add --real-run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
