"""The pymunk harbor layer against an independent geometric computation written here in plain Python."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fmu.harbor.collision import OUTPUT_NAMES, HarborLayer
from fmu.harbor.harbor import Harbor, load_harbor, paper_harbor
from fmu.vessel import PAPER_HULL

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples" / "harbors"  # the repository's example harbours (not in the wheel)
HARBORS = {p.stem: load_harbor(p) for p in sorted(EXAMPLES_DIR.glob("*.json"))}
HULL = np.array(PAPER_HULL.polygon())


# ----- independent geometry (plain Python, closed polygons) --------------------------------------
def _orient(a, b, c) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _on_segment(a, b, p) -> bool:
    return min(a[0], b[0]) - 1e-12 <= p[0] <= max(a[0], b[0]) + 1e-12 and min(a[1], b[1]) - 1e-12 <= p[1] <= max(a[1], b[1]) + 1e-12


def _segments_meet(p1, p2, q1, q2) -> bool:
    d1, d2, d3, d4 = _orient(q1, q2, p1), _orient(q1, q2, p2), _orient(p1, p2, q1), _orient(p1, p2, q2)
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return True
    return any(abs(d) < 1e-15 and _on_segment(a, b, p) for d, a, b, p in ((d1, q1, q2, p1), (d2, q1, q2, p2), (d3, p1, p2, q1), (d4, p1, p2, q2)))


def _strictly_inside(p, ring) -> bool:
    hit = False
    for a, b in zip(ring, np.roll(ring, -1, 0)):
        if (a[1] > p[1]) != (b[1] > p[1]) and p[0] < a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]):
            hit = not hit
    return hit


def _pairs(ring):
    return list(zip(ring, np.roll(ring, -1, 0)))


def _point_segment(p, a, b) -> float:
    ab = (b[0] - a[0], b[1] - a[1])
    t = ((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / (ab[0] ** 2 + ab[1] ** 2)
    t = min(1.0, max(0.0, t))
    return math.hypot(p[0] - a[0] - t * ab[0], p[1] - a[1] - t * ab[1])


def independent(harbor: Harbor, X: float, Y: float, psi: float) -> tuple[bool, float]:
    """(contact, clearance) by brute force over all edge pairs and vertex containment."""
    c, s = math.cos(psi), math.sin(psi)
    hull = [(X + c * x - s * y, Y + s * x + c * y) for x, y in HULL]
    rings = [harbor.water] + [o.polygon for o in harbor.obstacles]
    contact = any(not _strictly_inside(p, harbor.water) for p in hull)
    for k, ring in enumerate(rings):
        if k and (any(_strictly_inside(p, ring) for p in hull) or any(_strictly_inside(q, np.array(hull)) for q in ring)):
            contact = True
    gap = math.inf
    for a, b in _pairs(np.array(hull)):
        for ring in rings:
            for q1, q2 in _pairs(ring):
                if _segments_meet(a, b, q1, q2):
                    contact = True
                gap = min(gap, _point_segment(a, q1, q2), _point_segment(b, q1, q2), _point_segment(q1, a, b), _point_segment(q2, a, b))
    return contact, 0.0 if contact else gap


def _near_wall_poses(harbor: Harbor, count: int, seed: int) -> np.ndarray:
    """Reference points within 0.8 m of random wall edges, random headings; plus uniform ones."""
    rng = np.random.default_rng(seed)
    starts, vectors = harbor.edge_starts, harbor.edge_vectors
    edge = rng.integers(0, len(starts), count)
    along = starts[edge] + rng.uniform(0, 1, (count, 1)) * vectors[edge]
    offset = rng.uniform(-0.8, 0.8, (count, 2))
    lo, hi = harbor.water.min(0), harbor.water.max(0)
    uniform = rng.uniform(lo - 0.5, hi + 0.5, (count // 4, 2))
    pts = np.concatenate([along + offset, uniform])
    return np.column_stack([pts, rng.uniform(-math.pi, 3 * math.pi, len(pts))])


# ----- tests --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(HARBORS))
def test_contact_and_clearance_match_independent_geometry(name: str) -> None:
    harbor = HARBORS[name]
    layer = HarborLayer(harbor)
    exact = HarborLayer(harbor, broad_phase=False)
    for X, Y, psi in _near_wall_poses(harbor, 1600, seed=len(name)):
        result, reference = layer.check(X, Y, psi), exact.check(X, Y, psi)
        contact, clearance = independent(harbor, X, Y, psi)
        if not contact and clearance < 1e-9:
            continue  # touching within rounding: either answer is right
        assert result.contact == contact == reference.contact, (X, Y, psi)
        assert result.clearance == pytest.approx(clearance, abs=1e-9), (X, Y, psi)
        assert result.clearance == reference.clearance and result.obstacle == reference.obstacle
        assert result.boundary_violation == (result.reference_clearance < harbor.redundancy_distance)
    assert layer.query_count < exact.query_count  # the broad phase did skip queries, soundly


@pytest.mark.parametrize("name", sorted(HARBORS))
def test_bow_into_every_wall_hand_poses(name: str) -> None:
    """Bow 1 cm short of / 1 cm into the midpoint of every edge, heading straight at it."""
    harbor = HARBORS[name]
    layer = HarborLayer(harbor)
    tested = 0
    for a, v, owner in zip(harbor.edge_starts, harbor.edge_vectors, harbor.edge_owner):
        mid = a + 0.5 * v
        normal = np.array([-v[1], v[0]]) / np.hypot(*v)  # left normal; pick the side of free water
        if harbor.reference_clearance((mid + 0.02 * normal)[None])[0] <= 0:
            normal = -normal
        psi = math.atan2(-normal[1], -normal[0])
        short, into = mid + 0.01 * normal, mid - 0.01 * normal
        free, _ = independent(harbor, *short, psi)
        if free:
            continue  # no room for the hull here (e.g. an edge under a quay)
        tested += 1
        ok = layer.check(*short, psi)
        hit = layer.check(*into, psi)
        assert not ok.contact and ok.clearance == pytest.approx(0.01, abs=1e-9)
        assert hit.contact and hit.obstacle == harbor.obstacle_names[owner]
        assert hit.depth == pytest.approx(0.01, abs=1e-9)
        assert np.hypot(*(np.array(hit.contact_point) - mid)) < 0.011
    assert tested >= 4


def test_hull_wholly_outside_the_water_or_inside_an_obstacle_is_contact() -> None:
    assert HarborLayer(paper_harbor()).check(-5.0, 3.0, 0.0).contact
    layer = HarborLayer(HARBORS["quay_moored"])
    r = layer.check(7.0, 0.2, 0.0)  # inside the 0.4 m quay
    assert r.contact and r.obstacle == "quay_south" and r.boundary_violation


def test_paper_boundary_signal_is_the_rectangle_rule() -> None:
    layer = HarborLayer(paper_harbor())
    rng = np.random.default_rng(1)
    for X, Y, psi in np.column_stack([rng.uniform(-0.5, 10.5, 500), rng.uniform(-0.5, 6.5, 500), rng.uniform(0, 7, 500)]):
        assert layer.check(X, Y, psi).boundary_violation == (not (0.5 <= X <= 9.5 and 0.5 <= Y <= 5.5))
    assert not layer.check(0.5, 3.0, math.pi).boundary_violation and layer.check(0.5 - 1e-12, 3.0, math.pi).boundary_violation


def test_non_finite_pose_is_a_violation_without_geometry() -> None:
    r = HarborLayer(paper_harbor()).check(math.nan, 3.0, 0.0)
    assert r.boundary_violation and not r.contact and r.obstacle_index == -1 and math.isnan(r.clearance)


def test_component_interface() -> None:
    harbor = HARBORS["slip"]
    layer = HarborLayer(harbor)
    assert layer.name == "harbor"
    assert [v.name for v in layer.inputs] == ["X", "Y", "psi"] and all(v.required for v in layer.inputs)
    assert [v.name for v in layer.outputs] == list(OUTPUT_NAMES)
    assert all(layer.feedthrough[o] == ("X", "Y", "psi") for o in OUTPUT_NAMES)
    layer.setup(0.0, {}, {"X": 10.0, "Y": 5.5, "psi": math.pi})
    out = dict(zip(OUTPUT_NAMES, layer.get_outputs()))
    assert out["contact"] == 0 and math.isnan(out["contact_x"]) and out["clearance"] == pytest.approx(1.4)  # stern at X = 10.6, east wall at 12
    assert layer.obstacle_names[int(out["obstacle"])] == "water boundary"
    layer.set_inputs(np.array([4.05, 1.6, 0.0]))  # hull across the tip of pier_south
    layer.do_step(0.0, 1.0)
    out = dict(zip(OUTPUT_NAMES, layer.get_outputs()))
    assert out["contact"] == 1 and layer.obstacle_names[int(out["obstacle"])] == "pier_south"
    assert out["clearance"] == 0 and out["depth"] > 0 and layer.last_result.contact
    assert out["reference_clearance"] == pytest.approx(0.55) and out["boundary_violation"] == 0
