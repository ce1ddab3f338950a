"""Microseconds per environment step: FMU env, twin env, batched numpy twin, and the parts they are made of.

Run: python benchmarks/bench_env.py [--steps N] [--repeat R]. One run prints, best of R blocks of N
steps each: the FMU environment (vessel FMU + harbor layer through the master), the twin-backend
environment, the batched numpy twin at batch 1 and 64 (per ship and per call), raw fmi2 stepping on
preallocated ctypes arrays, one pymunk shape query, one full harbor-layer check (query + exact
clearance), and the master's own share; then the ratios the issue asks for.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_fmu import raw_fmi2  # noqa: E402

from fmu.fmi.models import build_vessel_fmu  # noqa: E402
from fmu.fmi.instance import FMU  # noqa: E402
from rlfd.envs.berthing import BerthingEnv  # noqa: E402
from rlfd.envs.batched import BatchedBerthingEnv  # noqa: E402

ACTION = np.array([0.1, 0.0])  # slow ahead from mid-harbor: clear of the walls for a whole block
START = [0.0, 0.0, 0.0, 5.0, 3.0, 0.0]


def best_us(run: Callable[[int], None], steps: int, repeat: int, prepare: Callable[[], object] | None = None) -> float:
    """Best time per step over ``repeat`` blocks; ``prepare`` (an episode reset) runs untimed before each."""
    best = float("inf")
    for _ in range(repeat):
        if prepare is not None:
            prepare()
        start = time.perf_counter()
        run(steps)
        best = min(best, time.perf_counter() - start)
    return best / steps * 1e6


def env_runner(env: BerthingEnv) -> Callable[[int], None]:
    def run(steps: int) -> None:
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(ACTION)
            assert not (terminated or truncated), "the benchmark manoeuvre must stay clear for a block"

    return run


def batched_runner(n: int) -> Callable[[int], None]:
    env = BatchedBerthingEnv(n)
    actions = np.tile(ACTION, (n, 1))

    def run(steps: int) -> None:
        env.reset(START)
        for _ in range(steps):
            env.step(actions)

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100, help="steps per block (an episode is at most 150)")
    parser.add_argument("--repeat", type=int, default=30)
    args = parser.parse_args()
    print(f"command: python benchmarks/bench_env.py --steps {args.steps} --repeat {args.repeat}")

    fmu_env = BerthingEnv(start_state=START, backend="fmu")
    twin_env = BerthingEnv(start_state=START, backend="twin")
    layer = twin_env._backend.layer
    pose = (5.0, 3.0, 1.0)

    def query(steps: int) -> None:
        layer._body.position = pose[:2]
        for _ in range(steps):
            layer._body.angle = pose[2]
            layer._space.reindex_shapes_for_body(layer._body)
            layer._space.shape_query(layer._hull_shape)

    def check(steps: int) -> None:
        for _ in range(steps):
            layer.check(*pose)

    master = fmu_env._backend.master
    handle = fmu_env._backend._action
    vessel, harbor = fmu_env._backend.fmu, fmu_env._backend.layer
    inputs = np.zeros(len(vessel.inputs))
    inputs[:2] = ACTION

    def bare_components(steps: int) -> None:  # what the master calls, without the master
        t = master.time
        for _ in range(steps):
            vessel.set_inputs(inputs)
            vessel.do_step(t, 1.0)
            harbor.set_inputs(vessel.get_outputs()[3:6])
            harbor.get_outputs()
            t += 1.0

    def master_step(steps: int) -> None:
        for _ in range(steps):
            master.set_external(handle, ACTION)
            master.step()

    rows = {
        "FMU env step (vessel FMU + harbor layer via master)": best_us(env_runner(fmu_env), args.steps, args.repeat, fmu_env.reset),
        "twin env step (numpy twin + harbor layer)": best_us(env_runner(twin_env), args.steps, args.repeat, twin_env.reset),
        "batched numpy twin, batch 1 (per call)": best_us(batched_runner(1), args.steps, args.repeat),
        "batched numpy twin, batch 64 (per call)": best_us(batched_runner(64), args.steps, args.repeat),
        "raw fmi2 set/doStep/get (preallocated ctypes)": best_us(raw_fmi2(FMU(build_vessel_fmu())), args.steps * 10, args.repeat),
        "pymunk shape_query (pose + reindex + query)": best_us(query, args.steps * 10, args.repeat),
        "harbor layer check (query + exact clearance)": best_us(check, args.steps * 10, args.repeat),
        "master step (set_external + step, vessel + harbor)": best_us(master_step, args.steps, args.repeat, fmu_env.reset),
        "the same component calls without the master": best_us(bare_components, args.steps, args.repeat, fmu_env.reset),
        "env reset (FMU backend: fmi2Reset + initialise)": best_us(lambda n: [fmu_env.reset() for _ in range(n)], 20, args.repeat),
    }
    width = max(map(len, rows))
    for name, us in rows.items():
        print(f"{name:<{width}}  {us:8.2f} us")
    batch64 = rows["batched numpy twin, batch 64 (per call)"] / 64
    print(f"{'batched numpy twin, batch 64 (per ship)':<{width}}  {batch64:8.2f} us")
    env_us = rows["FMU env step (vessel FMU + harbor layer via master)"]
    raw, q, full = (rows[k] for k in ("raw fmi2 set/doStep/get (preallocated ctypes)", "pymunk shape_query (pose + reindex + query)", "harbor layer check (query + exact clearance)"))
    parts = rows["master step (set_external + step, vessel + harbor)"]
    print(f"ratio FMU env / (raw fmi2 + pymunk query)        = {env_us / (raw + q):.2f}  (issue target <= 1.5)")
    print(f"ratio FMU env / (raw fmi2 + harbor layer check)  = {env_us / (raw + full):.2f}")
    bare = rows["the same component calls without the master"]
    print(f"master's own share of a master step              = {parts - bare:.2f} us of {parts:.2f} us")
    print(f"env layer (reward, observation, info) per step   = {env_us - parts:.2f} us")


if __name__ == "__main__":
    main()
