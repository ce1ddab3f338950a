"""Microseconds per harbor-layer check: with and without the broad phase, and pymunk's shape_query alone.

    /work/venv/bin/python benchmarks/bench_collision.py [--poses 4000]

Poses are random reference points over each harbor's water area with random headings, split into
contact-free poses (every step of an episode but its last) and poses in contact (at most one per
episode); the same poses for every variant. "skipped": share of free poses where the broad phase
proved no contact and pymunk was not asked.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fmu.collision import HarborLayer
from fmu.harbor import EXAMPLES_DIR, load_harbor


def _per_call_us(fn, poses: np.ndarray, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for X, Y, psi in poses:
            fn(X, Y, psi)
        best = min(best, (time.perf_counter() - start) / len(poses))
    return best * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=4000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'harbor':<12} {'edges':>5} {'check':>7} {'no broad':>9} {'query':>7} {'skipped':>8} {'contact':>8}   (us per call)")
    for path in sorted(EXAMPLES_DIR.glob("*.json")):
        harbor = load_harbor(path)
        lo, hi = harbor.water.min(0), harbor.water.max(0)
        pts = rng.uniform(lo, hi, (args.poses, 2))
        poses = np.column_stack([pts, rng.uniform(0, 2 * np.pi, args.poses)]).tolist()
        layer, exact = HarborLayer(harbor), HarborLayer(harbor, broad_phase=False)
        free = [p for p in poses if not exact.check(*p).contact]
        hit = [p for p in poses if exact.check(*p).contact]
        body, space, shape = exact._body, exact._space, exact._hull_shape

        def query_alone(X: float, Y: float, psi: float) -> object:
            body.position = (X, Y)
            body.angle = psi
            space.reindex_shapes_for_body(body)
            return space.shape_query(shape)

        with_bp = _per_call_us(layer.check, free)
        layer.query_count = 0
        for X, Y, psi in free:
            layer.check(X, Y, psi)
        skipped = 1 - layer.query_count / len(free)
        print(f"{harbor.name:<12} {len(harbor.edge_starts):>5} {with_bp:>7.1f} {_per_call_us(exact.check, free):>9.1f} "
              f"{_per_call_us(query_alone, free):>7.1f} {skipped:>8.0%} {_per_call_us(layer.check, hit):>8.1f}")


if __name__ == "__main__":
    main()
