"""Plain polygon geometry for harbor files and the collision layer (numpy; no pymunk).

Polygons are rings: (N, 2) float arrays of vertices, not repeated-closed, either orientation.
Validation helpers raise :class:`GeometryError` with a short reason; :mod:`fmu.harbor` prefixes
it with the file and element. ``EPS`` (m) is the tolerance for "touching".
"""

from __future__ import annotations

import math

import numpy as np

EPS = 1e-9  # m: closer than this counts as touching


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
    """First pair of edges that cross or touch (other than neighbours at their shared vertex)."""
    n = len(ring)
    nxt = np.roll(ring, -1, 0)
    for i in range(n):
        for j in range(i + 1, n):
            adjacent = j == i + 1 or (i == 0 and j == n - 1)
            if adjacent:
                # neighbours meet at one vertex; refuse only a fold back along the same line
                first, second = (i, j) if j == i + 1 else (j, i)
                r, s = nxt[first] - ring[first], nxt[second] - ring[second]
                if abs(_cross(r, s)) <= EPS * np.hypot(*r) * np.hypot(*s) and np.dot(r, s) < 0:
                    return (i, j)
                continue
            if segments_distance(ring[i], nxt[i], ring[j], nxt[j]) <= EPS:
                return (i, j)
    return None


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
    return crossings(points, *edges(ring)).sum(1) % 2 == 1


def boundary_distance(points: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """(N,) distance from each point to the ring's boundary."""
    return point_segments_distance(points, *edges(ring)).min(1)


def _split_midpoints(ring: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Vertices of ``ring`` plus midpoints of its edges split wherever they meet ``other``'s edges.

    Between two consecutive meeting points an edge piece lies wholly inside or wholly outside
    ``other``, so testing these points decides containment exactly.
    """
    out = [ring]
    a_all, d_all = edges(ring)
    q_all, s_all = edges(other)
    for p, r in zip(a_all, d_all):
        rr = float(np.dot(r, r))
        params = [0.0, 1.0]
        for q, s in zip(q_all, s_all):
            denom = _cross(r, s)
            qp = q - p
            if abs(denom) > EPS * math.sqrt(rr * float(np.dot(s, s))):
                t, u = _cross(qp, s) / denom, _cross(qp, r) / denom
                if -EPS <= u <= 1 + EPS and -EPS <= t <= 1 + EPS:
                    params.append(t)
            elif abs(_cross(qp, r)) <= EPS * math.sqrt(rr):  # collinear: overlap ends
                params += [float(np.dot(qp, r)) / rr, float(np.dot(qp + s, r)) / rr]
        ts = np.unique(np.clip(params, 0.0, 1.0))
        mids = 0.5 * (ts[1:] + ts[:-1])
        out.append(p + mids[:, None] * r)
    return np.concatenate(out)


def ring_within(inner: np.ndarray, outer: np.ndarray) -> bool:
    """Is polygon ``inner`` inside the closed polygon ``outer`` (touching the boundary allowed)?"""
    pts = _split_midpoints(inner, outer)
    return bool(np.all(inside(pts, outer) | (boundary_distance(pts, outer) <= EPS)))


def interiors_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Do the interiors of polygons ``a`` and ``b`` overlap (touching edges or vertices allowed)?"""
    for ring, other in ((a, b), (b, a)):
        pts = np.concatenate([_split_midpoints(ring, other), interior_point(ring)[None]])
        if np.any(inside(pts, other) & (boundary_distance(pts, other) > EPS)):
            return True
    return False


def interior_point(ring: np.ndarray) -> np.ndarray:
    """A point strictly inside the polygon: the centroid of its first ear."""
    return triangulate(ring)[0].mean(0)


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
    """The polygon itself if convex, else its ear-clipping triangles."""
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
