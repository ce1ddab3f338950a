"""Plane polygons: orientation, centroid, posing, ear-clipping triangulation and extrusion to a 3D mesh.

Pure numpy. meshcat 0.3.2 has no polygon-extrusion primitive, so harbor outlines and the hull become
triangle meshes built here (``TriangularMeshGeometry`` takes the vertex and face arrays).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Polygon = np.ndarray  # (n, 2) float, vertices in order, not closed


def as_polygon(points: Sequence[Sequence[float]]) -> Polygon:
    """(n, 2) float array with the closing vertex dropped if the outline repeats its first point."""
    poly = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(poly) > 1 and np.allclose(poly[0], poly[-1]):
        poly = poly[:-1]
    return poly


def signed_area(poly: Polygon) -> float:
    """Shoelace formula: positive for counter-clockwise outlines."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def counter_clockwise(poly: Polygon) -> Polygon:
    return poly if signed_area(poly) >= 0 else poly[::-1].copy()


def centroid(poly: Polygon) -> np.ndarray:
    """Area centroid of a simple polygon."""
    x, y = poly[:, 0], poly[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = 0.5 * cross.sum()
    assert abs(area) > 1e-15, "degenerate polygon"
    cx = np.sum((x + np.roll(x, -1)) * cross) / (6.0 * area)
    cy = np.sum((y + np.roll(y, -1)) * cross) / (6.0 * area)
    return np.array([cx, cy])


def pose_polygon(body: Polygon, x: float, y: float, psi: float) -> Polygon:
    """Body-frame outline rotated by psi and moved to (x, y): eq. (1)-(2)'s rotation."""
    c, s = np.cos(psi), np.sin(psi)
    rot = np.array([[c, -s], [s, c]])
    return body @ rot.T + np.array([x, y])


def rectangle(center: Sequence[float], length: float, width: float, angle: float = 0.0) -> Polygon:
    """Rectangle ``length`` along its own x axis (rotated by ``angle`` rad), counter-clockwise."""
    hl, hw = 0.5 * length, 0.5 * width
    body = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])
    return pose_polygon(body, center[0], center[1], angle)


def _point_in_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
    def cross(o: np.ndarray, u: np.ndarray, v: np.ndarray) -> float:
        return (u[0] - o[0]) * (v[1] - o[1]) - (u[1] - o[1]) * (v[0] - o[0])

    return cross(a, b, p) >= -1e-12 and cross(b, c, p) >= -1e-12 and cross(c, a, p) >= -1e-12


def triangulate(poly: Polygon) -> np.ndarray:
    """Ear clipping of a simple polygon (convex or not): (n - 2, 3) vertex indices, counter-clockwise."""
    n = len(poly)
    assert n >= 3, "a polygon needs three vertices"
    order = list(range(n)) if signed_area(poly) >= 0 else list(range(n - 1, -1, -1))
    triangles: list[tuple[int, int, int]] = []
    guard = 0
    while len(order) > 3:
        m = len(order)
        for k in range(m):
            i, j, l = order[k - 1], order[k], order[(k + 1) % m]
            a, b, c = poly[i], poly[j], poly[l]
            if (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) <= 1e-12:
                continue  # reflex or degenerate corner: not an ear
            others = (poly[q] for q in order if q not in (i, j, l))
            if any(_point_in_triangle(p, a, b, c) for p in others):
                continue
            triangles.append((i, j, l))
            del order[k]
            break
        else:
            guard += 1
            assert guard < 2, "ear clipping found no ear: the polygon intersects itself"
            # collinear leftovers: drop the flattest corner and go on
            del order[0]
    triangles.append((order[0], order[1], order[2]))
    return np.array(triangles, dtype=np.uint32)


def flat_mesh(poly: Polygon, z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A polygon as a flat triangle mesh at height z: (vertices (n, 3), faces (m, 3))."""
    vertices = np.column_stack([poly, np.full(len(poly), z)])
    return vertices, triangulate(poly)


def extrude(poly: Polygon, bottom: float, top: float) -> tuple[np.ndarray, np.ndarray]:
    """A prism over the polygon from z = bottom to z = top; faces of the caps and sides keep their own
    vertices so the viewer's computed normals stay sharp at the edges."""
    poly = counter_clockwise(poly)
    n = len(poly)
    cap = triangulate(poly)
    parts_v = [np.column_stack([poly, np.full(n, top)]), np.column_stack([poly, np.full(n, bottom)])]
    parts_f = [cap, cap[:, ::-1] + n]
    offset = 2 * n
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        quad = np.array([[a[0], a[1], bottom], [b[0], b[1], bottom], [b[0], b[1], top], [a[0], a[1], top]])
        parts_v.append(quad)
        parts_f.append(np.array([[0, 1, 2], [0, 2, 3]]) + offset)
        offset += 4
    return np.vstack(parts_v), np.vstack(parts_f).astype(np.uint32)


def wall_segments(boundary: Polygon, thickness: float) -> list[Polygon]:
    """Rectangles lying outside each edge of the water boundary, lengthened to close the corners."""
    boundary = counter_clockwise(boundary)
    walls = []
    for i in range(len(boundary)):
        a, b = boundary[i], boundary[(i + 1) % len(boundary)]
        edge = b - a
        length = float(np.hypot(*edge))
        if length < 1e-12:
            continue
        t = edge / length
        outward = np.array([t[1], -t[0]])  # right of a counter-clockwise edge is outside
        a2, b2 = a - t * thickness, b + t * thickness
        walls.append(np.array([a2, b2, b2 + outward * thickness, a2 + outward * thickness]))
    return walls
