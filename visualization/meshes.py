"""Plane polygons to 3D triangle meshes for meshcat, on top of ``fmu.harbor.geometry`` (ear clipping, posing).

meshcat 0.3.2 has no polygon-extrusion primitive, so harbor outlines and the hull become triangle meshes
built here (``TriangularMeshGeometry`` takes the vertex and face arrays). Non-convex outlines are
triangulated by ``fmu.harbor.geometry.triangulate`` (ear clipping).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fmu.harbor.geometry import posed, signed_area, triangulate

Polygon = np.ndarray  # (n, 2) float, vertices in order, not closed


def as_polygon(points: Sequence[Sequence[float]]) -> Polygon:
    """(n, 2) float array with the closing vertex dropped if the outline repeats its first point."""
    poly = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(poly) > 1 and np.allclose(poly[0], poly[-1]):
        poly = poly[:-1]
    return poly


def counter_clockwise(poly: Polygon) -> Polygon:
    return poly if signed_area(poly) >= 0 else poly[::-1].copy()


def centroid(poly: Polygon) -> np.ndarray:
    """Area centroid of a simple polygon."""
    x, y = poly[:, 0], poly[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = 0.5 * cross.sum()
    assert abs(area) > 1e-15, "degenerate polygon"
    return np.array([np.sum((x + np.roll(x, -1)) * cross), np.sum((y + np.roll(y, -1)) * cross)]) / (6.0 * area)


def pose_polygon(body: Polygon, x: float, y: float, psi: float) -> Polygon:
    """Body-frame outline rotated by psi and moved to (x, y): the rotation of eq. (1)-(2)."""
    return posed(np.asarray(body, dtype=float), x, y, psi)


def flat_mesh(poly: Polygon, z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A polygon as a flat triangle mesh at height z: (vertices (3m, 3), faces (m, 3)), counter-clockwise."""
    triangles = np.vstack(triangulate(np.asarray(poly, dtype=float)))
    vertices = np.column_stack([triangles, np.full(len(triangles), z)])
    return vertices, np.arange(len(vertices), dtype=np.uint32).reshape(-1, 3)


def extrude(poly: Polygon, bottom: float, top: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed prism over the polygon from z = bottom to z = top, faces outward; caps and sides keep
    their own vertices so the viewer's computed normals stay sharp at the edges."""
    poly = counter_clockwise(np.asarray(poly, dtype=float))
    top_v, cap = flat_mesh(poly, top)
    bottom_v = top_v.copy()
    bottom_v[:, 2] = bottom
    parts_v, parts_f = [top_v, bottom_v], [cap, cap[:, ::-1] + len(top_v)]
    offset = 2 * len(top_v)
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        parts_v.append(np.array([[a[0], a[1], bottom], [b[0], b[1], bottom], [b[0], b[1], top], [a[0], a[1], top]]))
        parts_f.append(np.array([[0, 1, 2], [0, 2, 3]]) + offset)
        offset += 4
    return np.vstack(parts_v), np.vstack(parts_f).astype(np.uint32)


def wall_segments(boundary: Polygon, thickness: float) -> list[Polygon]:
    """Rectangles lying outside each edge of the water boundary, lengthened to close the corners."""
    boundary = counter_clockwise(np.asarray(boundary, dtype=float))
    walls = []
    for i in range(len(boundary)):
        a, b = boundary[i], boundary[(i + 1) % len(boundary)]
        length = float(np.hypot(*(b - a)))
        if length < 1e-12:
            continue
        t = (b - a) / length
        outward = np.array([t[1], -t[0]])  # right of a counter-clockwise edge is outside
        a2, b2 = a - t * thickness, b + t * thickness
        walls.append(np.array([a2, b2, b2 + outward * thickness, a2 + outward * thickness]))
    return walls
