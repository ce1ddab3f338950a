"""Harbor geometry and the collision layer at real-harbor scale: near-linear validation, a spatial
index sized to the edges, bounded magnitudes (docs/benchmarks.md). Each test fails on the O(n^2)
validation / fixed 0.1 m side grid it replaced (a hang, a MemoryError or a NaN)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from fmu.harbor import geometry as geo
from fmu.harbor.collision import MAX_POSE, HarborLayer
from fmu.harbor.harbor import Harbor, load_harbor, paper_harbor
from fmu.vessel import PAPER_HULL, Hull

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples" / "harbors"  # the repository's example harbours (not in the wheel)
N = 100_000
HULL = np.array(PAPER_HULL.polygon())


def wavy_ring(n: int, diameter: float, center: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """A simple n-vertex outline about ``diameter`` across with two scales of wiggle."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = 0.5 * diameter * (0.97 + 0.02 * np.sin(37 * th) + 0.005 * np.sin(4001 * th))
    return (np.c_[r * np.cos(th), r * np.sin(th)] + center).round(6)


def big_harbor_dict(n: int = N, diameter: float = 1000.0) -> dict:
    """A 1 km harbor: an n-vertex water outline, a pier and a 2000-vertex non-convex breakwater."""
    k = 2000
    ph = np.linspace(0, 2 * np.pi, k, endpoint=False)
    rr = 40 + 10 * (np.arange(k) % 2)
    star = np.c_[150 + rr * np.cos(ph), rr * np.sin(ph)].round(6)
    return {
        "format": "usv-berthing-harbor", "version": 1, "name": "generated", "units": "m, deg",
        "water": wavy_ring(n, diameter).tolist(),
        "obstacles": [{"name": "pier", "kind": "pier", "polygon": [[-100, -5], [-20, -5], [-20, 5], [-100, 5]]},
                      {"name": "star", "kind": "breakwater", "polygon": star.tolist()}],
        "redundancy_distance": 0.5,
        "berth": {"target": {"X": -18.0, "Y": 0.0, "psi_deg": 180.0},
                  "zone": {"center": [-18.0, 0.0], "length": 1.0, "width": 0.5, "angle_deg": 0.0}},
        "starts": {"1": {"X": 0.0, "Y": 100.0, "psi_deg": 270.0}},
    }


@pytest.fixture(scope="module")
def big_harbor() -> Harbor:
    return Harbor.from_dict(big_harbor_dict(), source="generated")


@pytest.fixture(scope="module")
def big_layer(big_harbor: Harbor) -> HarborLayer:
    return HarborLayer(big_harbor)


# ----- validation ---------------------------------------------------------------------------------
def test_100k_vertex_polygon_validates_in_seconds() -> None:
    points = wavy_ring(N, 1000.0).tolist()
    start = time.perf_counter()
    ring = geo.as_ring(points)
    assert time.perf_counter() - start < 20.0  # about 1 s here; the old pairwise check took hours
    assert ring.shape == (N, 2)


@pytest.mark.parametrize("where", [0.25, 0.5, 0.999])
def test_a_crossing_is_found_in_a_large_polygon(where: float) -> None:
    ring = wavy_ring(N, 1000.0)
    m = int(where * N)
    bad = ring.copy()
    bad[m] = 1.05 * ring[m + N // 4 - N]  # a spike across the basin, out through the far wall
    found = geo.self_intersection(bad)
    assert found is not None
    i, j = found
    a, d = geo.edges(bad)
    assert geo.segments_distance(a[i], a[i] + d[i], a[j], a[j] + d[j]) <= geo.EPS
    with pytest.raises(geo.GeometryError, match="intersects itself"):
        geo.as_ring(bad.tolist())


def test_self_intersection_is_the_first_pair_of_the_pairwise_check() -> None:
    rng = np.random.default_rng(3)
    for _ in range(300):
        ring = rng.integers(0, 5, (int(rng.integers(4, 12)), 2)).astype(float)
        if np.any(np.hypot(*(np.roll(ring, -1, 0) - ring).T) <= geo.EPS):
            continue
        assert geo.self_intersection(ring) == _pairwise_first(ring)


def _pairwise_first(ring: np.ndarray) -> tuple[int, int] | None:
    n, nxt = len(ring), np.roll(ring, -1, 0)
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                first, second = (i, j) if j == i + 1 else (j, i)
                r, s = nxt[first] - ring[first], nxt[second] - ring[second]
                if abs(r[0] * s[1] - r[1] * s[0]) <= geo.EPS * np.hypot(*r) * np.hypot(*s) and np.dot(r, s) < 0:
                    return (i, j)
            elif geo.segments_distance(ring[i], nxt[i], ring[j], nxt[j]) <= geo.EPS:
                return (i, j)
    return None


def test_containment_of_large_rings_is_near_linear() -> None:
    outer = wavy_ring(N, 1000.0)
    start = time.perf_counter()
    assert geo.ring_within(outer * 0.9, outer)
    assert not geo.ring_within(outer * 1.01, outer)
    assert geo.interiors_overlap(outer * 0.5, outer) and not geo.interiors_overlap(outer * 0.5, outer * 0.3 + 600)
    assert time.perf_counter() - start < 30.0
    inner = outer[: N // 2].copy()  # half the outline closed by a chord: inside, touching it
    assert geo.ring_within(inner, outer)
    assert geo.inside(np.array([[0.0, 0.0], [600.0, 0.0]]), outer).tolist() == [True, False]


def test_100k_vertex_harbor_validates(big_harbor: Harbor) -> None:
    start = time.perf_counter()
    again = Harbor.from_dict(big_harbor_dict(), source="again")
    assert time.perf_counter() - start < 20.0
    assert len(again.edge_starts) == N + 4 + 2000


# ----- the collision layer ------------------------------------------------------------------------
def test_1km_harbor_builds_a_layer_sized_to_its_edges(big_layer: HarborLayer) -> None:
    assert big_layer.indexed
    assert big_layer._grid.entries < 20 * len(big_layer._starts)  # O(edges), not cells x edges


def test_1km_harbor_check_agrees_with_brute_force(big_harbor: Harbor, big_layer: HarborLayer) -> None:
    rng = np.random.default_rng(7)
    starts, vectors = big_harbor.edge_starts, big_harbor.edge_vectors
    edge = rng.integers(0, len(starts), 30)
    near = starts[edge] + rng.uniform(0, 1, (30, 1)) * vectors[edge] + rng.uniform(-0.8, 0.8, (30, 2))
    poses = np.column_stack([np.concatenate([near, rng.uniform(-520, 520, (20, 2))]), rng.uniform(-4, 4, 50)])
    contacts = 0
    for X, Y, psi in poses:
        result = big_layer.check(X, Y, psi)
        contact, clearance, ref = brute_force(big_harbor, X, Y, psi)
        assert result.reference_clearance == pytest.approx(ref, abs=1e-9)
        if not contact and clearance < 1e-9:
            continue  # touching within rounding: either answer is right
        assert result.contact == contact, (X, Y, psi)
        assert result.clearance == pytest.approx(clearance, abs=1e-9), (X, Y, psi)
        contacts += contact
    assert 5 < contacts < 45


def brute_force(harbor: Harbor, X: float, Y: float, psi: float) -> tuple[bool, float, float]:
    """(contact, clearance, reference clearance) over every edge with plain numpy (no index)."""
    hull = geo.posed(HULL, X, Y, psi)
    h0, hd = geo.edges(hull)
    starts, vectors = harbor.edge_starts, harbor.edge_vectors
    rings = [harbor.water] + [o.polygon for o in harbor.obstacles]
    ii, jj = np.divmod(np.arange(len(hull) * len(starts)), len(starts))
    crossing = geo._segments_distances(h0[ii], h0[ii] + hd[ii], starts[jj], starts[jj] + vectors[jj]) <= 0.0
    parity = np.stack([geo.crossings(hull, *geo.edges(r)).sum(1) % 2 == 1 for r in rings], 1)
    contact = bool(crossing.any() or not parity[:, 0].all() or parity[:, 1:].any()
                   or any(geo.crossings(r, h0, hd).sum(1).__mod__(2).any() for r in rings[1:]))
    gap = min(geo.point_segments_distance(hull, starts, vectors).min(), geo.point_segments_distance(starts, h0, hd).min())
    ref = float(geo.point_segments_distance(np.array([[X, Y]]), starts, vectors).min())
    ref_parity = [geo.crossings(np.array([[X, Y]]), *geo.edges(r)).sum() % 2 == 1 for r in rings]
    free = ref_parity[0] and not any(ref_parity[1:])
    return contact, 0.0 if contact else float(gap), ref if free else -ref


def test_index_is_bit_identical_to_the_full_kernel_on_shipped_harbors() -> None:
    for path in sorted(EXAMPLES_DIR.glob("*.json")):
        harbor = load_harbor(path)
        full, indexed = HarborLayer(harbor, index=False), HarborLayer(harbor, index=True)
        rng = np.random.default_rng(len(path.stem))
        lo, hi = harbor.water.min(0) - 1, harbor.water.max(0) + 1
        for X, Y, psi in np.column_stack([rng.uniform(lo, hi, (3000, 2)), rng.uniform(-4, 4, 3000)]):
            a, b = full.check(X, Y, psi), indexed.check(X, Y, psi)
            assert (a.contact, a.clearance, a.obstacle, a.depth, a.reference_clearance, a.boundary_violation) == (
                b.contact, b.clearance, b.obstacle, b.depth, b.reference_clearance, b.boundary_violation), (path.stem, X, Y, psi)
            assert np.array_equal(a.contact_point, b.contact_point, equal_nan=True)


def test_large_side_grid_stays_small() -> None:
    """The full-kernel path's side grid is capped (it was cells of 0.1 m: 1e8 cells for 1 km)."""
    d = paper_harbor().to_dict()
    d["water"] = [[0.0, 0.0], [1000.0, 0.0], [1000.0, 600.0], [0.0, 600.0]]
    layer = HarborLayer(Harbor.from_dict(d))
    assert np.prod(layer._grid_shape) <= 2 * 65536
    assert layer.check(500.0, 300.0, 0.0).clearance == pytest.approx(299.9)


# ----- magnitudes ---------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [1e308, -1e300, 2e6])
def test_absurd_coordinates_raise(value: float) -> None:
    with pytest.raises(geo.GeometryError, match="beyond"):
        geo.as_ring([[0.0, 0.0], [value, 0.0], [value, value], [0.0, value]])
    built = Harbor("huge", "", np.array([[0.0, 0.0], [value, 0.0], [value, abs(value)], [0.0, abs(value)]]), (), 0.5,
                   (1.0, 1.0, 0.0), paper_harbor().zone, {1: (1.0, 1.0, 0.0)})  # not through the reader
    with pytest.raises(geo.GeometryError, match="beyond"):
        HarborLayer(built)


class RawHull(Hull):
    """A hull outline that skips fmu.vessel's own bounds, as a caller's custom hull could."""

    def __init__(self, length: float, beam: float) -> None:
        object.__setattr__(self, "length", length)
        object.__setattr__(self, "beam", beam)
        object.__setattr__(self, "bow_offset", 0.0)


@pytest.mark.parametrize("size", [(1e300, 1e299), (math.inf, 0.2), (1e-300, 1e-300), (2e3, 0.2)])
def test_absurd_hulls_raise(size: tuple[float, float]) -> None:
    with pytest.raises(geo.GeometryError, match="hull"):
        HarborLayer(paper_harbor(), hull=RawHull(*size))


def test_far_poses_are_diverged_not_nan() -> None:
    layer = HarborLayer(paper_harbor())
    for X in (MAX_POSE * 2, 1e300, -1e308):
        r = layer.check(X, 3.0, 0.0)
        assert r.boundary_violation and not r.contact and r.obstacle_index == -1
    r = layer.check(1e8, 3.0, 0.3)  # far, but bounded: plain geometry, no NaN
    assert r.contact and r.boundary_violation and not math.isnan(r.clearance) and not math.isnan(r.depth)
