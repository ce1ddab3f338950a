"""Plain polygon geometry for harbor files and the collision layer (numpy; no pymunk).

Polygons are rings: (N, 2) float arrays of vertices, not repeated-closed, either orientation.
Validation helpers raise :class:`GeometryError` with a short reason; :mod:`fmu.harbor.harbor` prefixes
it with the file and element. ``EPS`` (m) is the tolerance for "touching".

Scale (docs/benchmarks.md): every check over a whole polygon is near-linear in its vertex count.
Pairs of edges (self-intersection, splitting one ring at another's edges, points near a boundary)
come from :func:`fmu.harbor.spatial.close_pairs`, a uniform grid over edge pieces refined where it is crowded;
point-in-polygon tests use :class:`fmu.harbor.spatial.RowIndex`, edges bucketed in horizontal rows. ``MAX_COORD``
bounds coordinates so that no squared distance overflows and ``EPS`` stays above rounding.
"""

from __future__ import annotations

import math

import numpy as np

from fmu.harbor.spatial import RowIndex, close_pairs

EPS = 1e-9  # m: closer than this counts as touching
MAX_COORD = 1e6  # m: largest |coordinate| accepted; at 1e6 one ulp is 1.2e-10 m, below EPS


class GeometryError(ValueError):
    """A polygon is malformed; the message is the reason only (no file or element)."""


def as_ring(points: object) -> np.ndarray:
    """Validate a list of [x, y] pairs as a simple polygon and return it as an (N, 2) array.

    A repeated closing point is dropped. Refused: not a list of number pairs, fewer than 3
    vertices, non-finite numbers, repeated vertices, zero area, self-intersection.
    """
    if not isinstance(points, (list, tuple)) or not all(
        isinstance(p, (list, tuple)) and len(p) == 2 and all(_is_number(c) for c in p) for p in points
    ):
        raise GeometryError("must be a list of [x, y] number pairs")
    ring = np.array(points, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(ring)):
        raise GeometryError("has a non-finite coordinate")
    check_magnitude(ring)
    if len(ring) > 3 and np.array_equal(ring[0], ring[-1]):
        ring = ring[:-1]
    if len(ring) < 3:
        raise GeometryError(f"needs at least 3 vertices, got {len(ring)}")
    edge_lengths = np.hypot(*(np.roll(ring, -1, 0) - ring).T)
    if np.any(edge_lengths <= EPS):
        i = int(np.argmax(edge_lengths <= EPS))
        raise GeometryError(f"repeats vertex {i} {ring[i].tolist()}")
    if abs(signed_area(ring)) <= EPS * EPS:
        raise GeometryError("has zero area")
    crossing = self_intersection(ring)
    if crossing is not None:
        raise GeometryError(f"intersects itself (edges {crossing[0]} and {crossing[1]})")
    return ring


def check_magnitude(points: np.ndarray, limit: float = MAX_COORD, what: str = "coordinate") -> None:
    """Refuse non-finite values and any |value| above ``limit`` (GeometryError)."""
    if not np.all(np.isfinite(points)):
        raise GeometryError(f"has a non-finite {what}")
    if points.size and float(np.abs(points).max()) > limit:
        raise GeometryError(f"has a {what} beyond +-{limit:g} m (|value| {float(np.abs(points).max()):.3g})")


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def signed_area(ring: np.ndarray) -> float:
    """Shoelace area: positive for counter-clockwise rings."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def edges(ring: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge start points and edge vectors of a ring, both (N, 2)."""
    return ring, np.roll(ring, -1, 0) - ring


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    t = min(1.0, max(0.0, float(np.dot(p - a, d)) / float(np.dot(d, d))))
    return float(np.hypot(*(p - a - t * d)))


def segments_distance(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> float:
    """Distance between segments p1p2 and q1q2 (0 if they cross or touch)."""
    r, s = p2 - p1, q2 - q1
    d1, d2 = _cross(r, q1 - p1), _cross(r, q2 - p1)
    d3, d4 = _cross(s, p1 - q1), _cross(s, p2 - q1)
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return 0.0
    return min(
        point_segment_distance(p1, q1, q2),
        point_segment_distance(p2, q1, q2),
        point_segment_distance(q1, p1, p2),
        point_segment_distance(q2, p1, p2),
    )


def self_intersection(ring: np.ndarray) -> tuple[int, int] | None:
    """First pair (i < j, lexicographic) of edges that cross or touch, other than neighbours at their
    shared vertex; neighbours count only if one folds back along the other. Near-linear."""
    n = len(ring)
    a, d = edges(ring)
    found: list[tuple[int, int]] = []
    # neighbours k, k + 1 meet at one vertex; refuse only a fold back along the same line
    after = np.roll(d, -1, 0)
    length = np.hypot(d[:, 0], d[:, 1])
    cross = d[:, 0] * after[:, 1] - d[:, 1] * after[:, 0]
    fold = np.flatnonzero((np.abs(cross) <= EPS * length * np.roll(length, -1)) & ((d * after).sum(1) < 0))
    found += [(int(k), int(k) + 1) if k < n - 1 else (0, n - 1) for k in fold[:1].tolist() + fold[-1:].tolist()]
    i, j = close_pairs(a, d, a, d, EPS)
    keep = (i < j) & (j != i + 1) & ~((i == 0) & (j == n - 1))
    i, j = i[keep], j[keep]
    hit = np.flatnonzero(_segments_distances(a[i], a[i] + d[i], a[j], a[j] + d[j]) <= EPS)
    if len(hit):
        found.append((int(i[hit[0]]), int(j[hit[0]])))  # close_pairs returns pairs sorted by (i, j)
    return min(found) if found else None


def _segments_distances(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """:func:`segments_distance` for K pairs of segments at once, (K, 2) arrays -> (K,)."""
    def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

    def point_segment(p: np.ndarray, s: np.ndarray, e: np.ndarray) -> np.ndarray:
        v, w = e - s, p - s
        t = np.clip((w * v).sum(1) / (v * v).sum(1), 0.0, 1.0)
        return np.hypot(w[:, 0] - t * v[:, 0], w[:, 1] - t * v[:, 1])

    r, s = p2 - p1, q2 - q1
    d1, d2, d3, d4 = cross(r, q1 - p1), cross(r, q2 - p1), cross(s, p1 - q1), cross(s, p2 - q1)
    proper = (((d1 > 0) & (d2 < 0)) | ((d1 < 0) & (d2 > 0))) & (((d3 > 0) & (d4 < 0)) | ((d3 < 0) & (d4 > 0)))
    gap = np.minimum.reduce([point_segment(p1, q1, q2), point_segment(p2, q1, q2), point_segment(q1, p1, p2), point_segment(q2, p1, p2)])
    return np.where(proper, 0.0, gap)


def is_convex(ring: np.ndarray) -> bool:
    _, d = edges(ring)
    turns = d[:, 0] * np.roll(d, -1, 0)[:, 1] - d[:, 1] * np.roll(d, -1, 0)[:, 0]
    return bool(np.all(turns >= -EPS) or np.all(turns <= EPS))


def point_segments_distance(points: np.ndarray, starts: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """(N, E) distances from each point (N, 2) to each segment ``starts + t vectors`` (E, 2)."""
    dx = points[:, None, 0] - starts[None, :, 0]
    dy = points[:, None, 1] - starts[None, :, 1]
    t = np.clip((dx * vectors[:, 0] + dy * vectors[:, 1]) / (vectors * vectors).sum(1), 0.0, 1.0)
    return np.hypot(dx - t * vectors[:, 0], dy - t * vectors[:, 1])


def crossings(points: np.ndarray, starts: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """(N, E) booleans: does the ray from each point towards +x cross each edge (crossing-number test)."""
    ax, ay = starts[None, :, 0], starts[None, :, 1]
    bx, by = ax + vectors[None, :, 0], ay + vectors[None, :, 1]
    px, py = points[:, None, 0], points[:, None, 1]
    straddles = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = ax + (py - ay) * (bx - ax) / (by - ay)
    return straddles & (px < x_cross)


def inside(points: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """(N,) booleans: strictly-or-on inside by the crossing number (boundary points: either answer)."""
    return RowIndex(*edges(ring)).parity(np.asarray(points, dtype=float).reshape(-1, 2))[:, 0]


def boundary_distance(points: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """(N,) distance from each point to the ring's boundary (dense: N x edges)."""
    return point_segments_distance(points, *edges(ring)).min(1)


def near_boundary(points: np.ndarray, ring: np.ndarray, tol: float = EPS) -> np.ndarray:
    """(N,) booleans: ``boundary_distance(points, ring) <= tol``, but near-linear."""
    a, d = edges(ring)
    pi, ej = close_pairs(points, np.zeros_like(points), a, d, tol)
    dx, dy = points[pi, 0] - a[ej, 0], points[pi, 1] - a[ej, 1]
    t = np.clip((dx * d[ej, 0] + dy * d[ej, 1]) / (d[ej] * d[ej]).sum(1), 0.0, 1.0)
    near = np.hypot(dx - t * d[ej, 0], dy - t * d[ej, 1]) <= tol
    return np.bincount(pi[near], minlength=len(points)) > 0


def _split_midpoints(ring: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Vertices of ``ring`` plus midpoints of its edges split wherever they meet ``other``'s edges.

    Between two consecutive meeting points an edge piece lies wholly inside or wholly outside
    ``other``, so testing these points decides containment exactly. Only edge pairs closer than
    EPS times their length can meet (parameters within [-EPS, 1 + EPS]), so :func:`close_pairs`
    with that pad finds them all.
    """
    a_all, d_all = edges(ring)
    q_all, s_all = edges(other)
    longest = float(max(np.hypot(*d_all.T).max(), np.hypot(*s_all.T).max()))
    i, j = close_pairs(a_all, d_all, q_all, s_all, 2 * EPS * (1.0 + longest))
    r, s, qp = d_all[i], s_all[j], q_all[j] - a_all[i]
    rr, ss = (r * r).sum(1), (s * s).sum(1)
    denom = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
    crossing = np.abs(denom) > EPS * np.sqrt(rr * ss)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / denom
        u = (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / denom
    meet = crossing & (-EPS <= u) & (u <= 1 + EPS) & (-EPS <= t) & (t <= 1 + EPS)
    collinear = ~crossing & (np.abs(qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) <= EPS * np.sqrt(rr))
    ends = [(qp * r).sum(1) / rr, ((qp + s) * r).sum(1) / rr]
    n = len(ring)
    edge = np.concatenate([np.arange(n), np.arange(n), i[meet], i[collinear], i[collinear]])
    param = np.clip(np.concatenate([np.zeros(n), np.ones(n), t[meet], ends[0][collinear], ends[1][collinear]]), 0.0, 1.0)
    order = np.lexsort((param, edge))
    edge, param = edge[order], param[order]
    fresh = np.r_[True, (edge[1:] != edge[:-1]) | (param[1:] != param[:-1])]
    edge, param = edge[fresh], param[fresh]
    same = edge[1:] == edge[:-1]
    mids, owner = 0.5 * (param[1:] + param[:-1])[same], edge[1:][same]
    return np.concatenate([ring, a_all[owner] + mids[:, None] * d_all[owner]])


def ring_within(inner: np.ndarray, outer: np.ndarray) -> bool:
    """Is polygon ``inner`` inside the closed polygon ``outer`` (touching the boundary allowed)?"""
    pts = _split_midpoints(inner, outer)
    return bool(np.all(inside(pts, outer) | near_boundary(pts, outer)))


def interiors_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Do the interiors of polygons ``a`` and ``b`` overlap (touching edges or vertices allowed)?"""
    if np.any(a.min(0) > b.max(0) + EPS) or np.any(b.min(0) > a.max(0) + EPS):
        return False  # bounding boxes apart
    for ring, other in ((a, b), (b, a)):
        pts = np.concatenate([_split_midpoints(ring, other), interior_point(ring)[None]])
        if np.any(inside(pts, other) & ~near_boundary(pts, other)):
            return True
    return False


def interior_point(ring: np.ndarray) -> np.ndarray:
    """A point strictly inside the polygon, in O(n log n): on the horizontal line midway across the
    widest gap between vertex heights (it meets no vertex), the middle of the widest inside stretch."""
    ys = np.unique(ring[:, 1])
    k = int(np.argmax(np.diff(ys)))
    y = 0.5 * (ys[k] + ys[k + 1])
    a, d = edges(ring)
    b = a + d
    straddle = (a[:, 1] > y) != (b[:, 1] > y)
    a, d = a[straddle], d[straddle]
    xs = np.sort(a[:, 0] + (y - a[:, 1]) * d[:, 0] / d[:, 1])
    stretch = xs[1::2] - xs[0::2]  # even-odd: [x0, x1], [x2, x3], ... are inside
    w = int(np.argmax(stretch))
    return np.array([0.5 * (xs[2 * w] + xs[2 * w + 1]), y])


def triangulate(ring: np.ndarray) -> list[np.ndarray]:
    """Ear clipping of a simple polygon into counter-clockwise triangles (each (3, 2))."""
    pts = ring if signed_area(ring) > 0 else ring[::-1]
    idx = list(range(len(pts)))
    triangles: list[np.ndarray] = []
    while len(idx) > 3:
        for k in range(len(idx)):
            i, j, l = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            a, b, c = pts[i], pts[j], pts[l]
            if _cross(b - a, c - b) <= EPS * EPS:  # reflex or flat vertex: not an ear
                continue
            others = [pts[m] for m in idx if m not in (i, j, l)]
            if others and np.any(_in_triangle(np.array(others), a, b, c)):
                continue
            triangles.append(np.array([a, b, c]))
            del idx[k]
            break
        else:  # only flat vertices remain (numerical corner case): drop one
            del idx[0]
    triangles.append(pts[idx])
    return triangles


def _in_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    def side(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return (v[0] - u[0]) * (p[:, 1] - u[1]) - (v[1] - u[1]) * (p[:, 0] - u[0])

    return (side(a, b) >= -EPS) & (side(b, c) >= -EPS) & (side(c, a) >= -EPS)


def convex_pieces(ring: np.ndarray) -> list[np.ndarray]:
    """The polygon itself if convex, else its ear-clipping triangles (O(n^3): small rings only)."""
    return [ring] if is_convex(ring) else triangulate(ring)


def rectangle(center: tuple[float, float], length: float, width: float, angle: float) -> np.ndarray:
    """Counter-clockwise corners of a rectangle ``length`` along its axis at ``angle`` (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [0.5 * length, 0.5 * width]
    return np.asarray(center, dtype=float) + half @ np.array([[c, s], [-s, c]])


def posed(local: np.ndarray, x: float, y: float, psi: float) -> np.ndarray:
    """Body-frame points (N, 2) rotated by ``psi`` and moved to (x, y)."""
    c, s = math.cos(psi), math.sin(psi)
    return local @ np.array([[c, s], [-s, c]]) + [x, y]
