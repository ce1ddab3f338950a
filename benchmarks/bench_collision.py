"""Harbor-layer budgets: build time, memory and microseconds per check, shipped and generated harbors.

    python benchmarks/bench_collision.py [--poses 4000] [--vertices 100000] [--diameter 1000]

Per harbor: edges; build = HarborLayer construction (s); traced = tracemalloc peak during it (MB,
numpy and Python objects); rss = resident-set growth (MB, includes pymunk's C shapes); then us per
call. Poses are random reference points over each harbor's water area with random headings, split
into contact-free poses (every step of an episode but its last) and poses in contact (at most one
per episode); the same poses for every variant. "near wall": free poses with the bow within 2 m of
an edge. "skipped": share of free poses where the broad phase proved no contact and pymunk was not
asked. "no broad" and "query" (pymunk's shape_query alone) are measured for the shipped harbors.
The generated harbor: a wavy water outline of --vertices vertices, --diameter m across, a pier and a
2000-vertex non-convex breakwater. The figures belong in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

from fmu.harbor.collision import HarborLayer
from fmu.harbor.harbor import Harbor, load_harbor

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples" / "harbors"  # the repository's example harbours (not in the wheel)


def generated_harbor(vertices: int, diameter: float) -> dict:
    th = np.linspace(0, 2 * np.pi, vertices, endpoint=False)
    r = 0.5 * diameter * (0.97 + 0.02 * np.sin(37 * th) + 0.005 * np.sin(4001 * th))
    k = 2000
    ph = np.linspace(0, 2 * np.pi, k, endpoint=False)
    rr = 0.04 * diameter + 0.01 * diameter * (np.arange(k) % 2)
    star = np.c_[0.15 * diameter + rr * np.cos(ph), rr * np.sin(ph)]
    pier = [[-0.1 * diameter, -5.0], [-20.0, -5.0], [-20.0, 5.0], [-0.1 * diameter, 5.0]]
    return {
        "format": "usv-berthing-harbor", "version": 1, "name": "generated", "units": "m, deg",
        "water": np.c_[r * np.cos(th), r * np.sin(th)].round(6).tolist(),
        "obstacles": [{"name": "pier", "kind": "pier", "polygon": pier},
                      {"name": "star", "kind": "breakwater", "polygon": star.round(6).tolist()}],
        "redundancy_distance": 0.5,
        "berth": {"target": {"X": -19.0, "Y": 0.0, "psi_deg": 180.0},
                  "zone": {"center": [-19.0, 0.0], "length": 1.0, "width": 0.5, "angle_deg": 0.0}},
        "starts": {"1": {"X": 0.0, "Y": 0.1 * diameter, "psi_deg": 270.0}},
    }


def _rss_mb() -> float:
    try:
        return int(Path("/proc/self/statm").read_text().split()[1]) * 4096 / 1e6
    except OSError:
        return float("nan")


def _per_call_us(fn, poses: list, repeats: int = 3) -> float:
    if not poses:
        return float("nan")
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for X, Y, psi in poses:
            fn(X, Y, psi)
        best = min(best, (time.perf_counter() - start) / len(poses))
    return best * 1e6


def _build(harbor: Harbor, **kwargs: object) -> tuple[HarborLayer, float, float, float]:
    rss = _rss_mb()
    tracemalloc.start()
    start = time.perf_counter()
    layer = HarborLayer(harbor, **kwargs)
    seconds = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return layer, seconds, peak, _rss_mb() - rss


def _row(harbor: Harbor, poses_n: int, rng: np.random.Generator, small: bool, validate_s: float) -> str:
    layer, build_s, traced, rss = _build(harbor)
    lo, hi = harbor.water.min(0), harbor.water.max(0)
    pts = rng.uniform(lo, hi, (poses_n, 2))
    poses = np.column_stack([pts, rng.uniform(0, 2 * np.pi, poses_n)]).tolist()
    results = [layer.check(*p) for p in poses]
    free = [p for p, r in zip(poses, results) if not r.contact]
    hit = [p for p, r in zip(poses, results) if r.contact]
    near = [p for p, r in zip(poses, results) if not r.contact and r.reference_clearance < 2.0]
    if len(near) < 50:  # a large basin: add poses beside random edges
        e = rng.integers(0, len(harbor.edge_starts), poses_n)
        along = harbor.edge_starts[e] + rng.uniform(0, 1, (poses_n, 1)) * harbor.edge_vectors[e] + rng.uniform(-1.5, 1.5, (poses_n, 2))
        extra = np.column_stack([along, rng.uniform(0, 2 * np.pi, poses_n)]).tolist()
        near += [p for p in extra if (lambda r: not r.contact and r.reference_clearance < 2.0)(layer.check(*p))]
    check = _per_call_us(layer.check, free)
    layer.query_count = 0
    for X, Y, psi in free:
        layer.check(X, Y, psi)
    skipped = 1 - layer.query_count / max(1, len(free))
    no_broad = query = float("nan")
    if small:
        exact = HarborLayer(harbor, broad_phase=False)
        body, space, shape = exact._body, exact._space, exact._hull_shape

        def query_alone(X: float, Y: float, psi: float) -> object:
            body.position = (X, Y)
            body.angle = psi
            space.reindex_shapes_for_body(body)
            return space.shape_query(shape)

        no_broad, query = _per_call_us(exact.check, free), _per_call_us(query_alone, free)
    return (f"{harbor.name:<10} {len(harbor.edge_starts):>7} {'index' if layer.indexed else 'full':>5} {validate_s:>8.2f} "
            f"{build_s:>6.2f} {traced:>7.1f} {rss:>6.1f} {check:>7.1f} {_per_call_us(layer.check, near[:poses_n]):>9.1f} "
            f"{no_broad:>8.1f} {query:>6.1f} {skipped:>7.0%} {_per_call_us(layer.check, hit, 1):>8.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=4000)
    parser.add_argument("--vertices", type=int, default=100_000)
    parser.add_argument("--diameter", type=float, default=1000.0)
    args = parser.parse_args()
    print("command: python benchmarks/bench_collision.py " + " ".join(sys.argv[1:]))
    rng = np.random.default_rng(0)
    print(f"{'harbor':<10} {'edges':>7} {'path':>5} {'valid s':>8} {'build':>6} {'traced':>7} {'rss':>6} "
          f"{'check':>7} {'near wall':>9} {'no broad':>8} {'query':>6} {'skipped':>7} {'contact':>8}   (s, MB, us per call)")
    if not EXAMPLES_DIR.is_dir():
        sys.exit(f"bench_collision: no example harbours at {EXAMPLES_DIR}: run it from a checkout of the repository")
    for path in sorted(EXAMPLES_DIR.glob("*.json")):
        start = time.perf_counter()
        harbor = load_harbor(path)
        print(_row(harbor, args.poses, rng, True, time.perf_counter() - start), flush=True)
    d = generated_harbor(args.vertices, args.diameter)
    start = time.perf_counter()
    harbor = Harbor.from_dict(d, source="generated")
    print(_row(harbor, min(args.poses, 1000), rng, False, time.perf_counter() - start), flush=True)


if __name__ == "__main__":
    main()
