"""The harbour as the NMPC baseline's constraints (docs/nmpc.md): a rectangle of water, its redundancy box,
and convex obstacles (piers, moored ships), each as expressions of one predicted state that are >= 0 when held.

"Outside a convex polygon" is the largest of its edges' signed distances, smoothed by a log-sum-exp of
sharpness :data:`SHARPNESS` so that IPOPT sees a twice-differentiable constraint. The smoothing is above the
largest distance by at most log(edges) / SHARPNESS, and that bound is taken off (:func:`_outside`), so the
constraint holds only where the largest edge distance is at least its clearance; the largest edge distance
is at most the Euclidean one, so the constraint never asks for less than the rule.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from fmu.errors import UserError
from fmu.harbor import geometry as geo
from fmu.vessel import Hull

BOX_MARGIN = 0.01  # m: the reference point kept this far inside the redundancy box (and beyond an obstacle's)
HULL_MARGIN = 0.05  # m: every corner of the hull polygon kept this far inside the water and outside obstacles
SHARPNESS = 40.0  # 1/m: the log-sum-exp's; it is at most log(5) / 40 = 0.04 m above the largest edge distance

Rect = tuple[float, float, float, float]  # (x_min, x_max, y_min, y_max)
HalfPlanes = tuple[np.ndarray, np.ndarray]  # (outward unit normals (E, 2), offsets (E,)): n . p - c > 0 outside an edge


def wall_clearances(ca: Any, state: Any, hull: Hull, water: Rect, box: Rect,
                    obstacles: Sequence[HalfPlanes] = (), redundancy: float = 0.0,
                    vertices: Sequence[np.ndarray] = ()) -> list[Any]:
    """The harbour constraints of one predicted ``state``: the reference point (the bow) ``BOX_MARGIN`` inside
    the redundancy box, every corner of ``hull.polygon()`` (the contact hull of fmu.harbor.collision)
    ``HULL_MARGIN`` inside the water. A corner nearer the reference point than the box's distance from the
    water, less the margins, is inside whenever the reference point is: left out. With ``obstacles`` (the
    half-planes of convex polygons, their ``vertices`` beside them): the reference point ``redundancy`` +
    ``BOX_MARGIN`` beyond each, every hull corner ``HULL_MARGIN`` outside each, and each obstacle's vertices
    ``HULL_MARGIN`` outside the hull."""
    x, y, psi = state[3], state[4], state[5]
    c, s = ca.cos(psi), ca.sin(psi)
    out = _inside(x, y, box, BOX_MARGIN)
    implied = min(box[0] - water[0], water[1] - box[1], box[2] - water[2], water[3] - box[3]) + BOX_MARGIN - HULL_MARGIN
    corners = [(x + c * px - s * py, y + s * px + c * py) for px, py in hull.polygon()]  # eq. (1)'s rotation
    for (px, py), (cx, cy) in zip(hull.polygon(), corners):
        if math.hypot(px, py) > implied:
            out += _inside(cx, cy, water, HULL_MARGIN)
    if not obstacles:
        return out
    hull_planes = half_planes(np.asarray(hull.polygon(), dtype=float))
    for planes, points in zip(obstacles, vertices):
        out.append(_outside(ca, x, y, planes) - redundancy - BOX_MARGIN)
        out += [_outside(ca, cx, cy, planes) - HULL_MARGIN for cx, cy in corners]
        for qx, qy in points:  # the obstacle's vertex in the body frame: R(psi)^T (q - p)
            bx, by = c * (qx - x) + s * (qy - y), -s * (qx - x) + c * (qy - y)
            out.append(_outside(ca, bx, by, hull_planes) - HULL_MARGIN)
    return out


def _inside(x: Any, y: Any, rect: Rect, margin: float) -> list[Any]:
    """(x, y) at least ``margin`` inside ``rect`` = (x_min, x_max, y_min, y_max): four expressions >= 0."""
    x_min, x_max, y_min, y_max = rect
    return [x - x_min - margin, x_max - margin - x, y - y_min - margin, y_max - margin - y]


def _outside(ca: Any, x: Any, y: Any, planes: HalfPlanes) -> Any:
    """A smooth lower bound of the largest signed distance of (x, y) beyond the edges of a convex polygon (> 0
    outside): the log-sum-exp less its largest excess, log(edges) / SHARPNESS, shifted by the largest distance so
    that no exponential overflows far from the polygon (the shift cancels in the value and its derivatives)."""
    normals, offsets = planes
    distances = ca.vertcat(*[n[0] * x + n[1] * y - o for n, o in zip(normals, offsets)])
    top = ca.mmax(distances)
    return top + (ca.log(ca.sum1(ca.exp(SHARPNESS * (distances - top)))) - math.log(len(offsets))) / SHARPNESS


def _counter_clockwise(polygon: np.ndarray) -> np.ndarray:
    polygon = np.asarray(polygon, dtype=float)
    return polygon if geo.signed_area(polygon) > 0 else polygon[::-1]


def half_planes(polygon: np.ndarray) -> HalfPlanes:
    """The outward unit normals and offsets of a convex polygon's edges (either orientation; a harbour's
    polygons and the hull's have no repeated vertex, fmu.harbor.geometry.as_ring)."""
    polygon = _counter_clockwise(polygon)
    _, vectors = geo.edges(polygon)
    normals = np.column_stack([vectors[:, 1], -vectors[:, 0]])  # right of a counter-clockwise edge: outward
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    return normals, np.einsum("ij,ij->i", normals, polygon)


def harbour_boxes(harbor: Any) -> tuple[Rect, Rect]:
    """(water rectangle, redundancy box) of a harbour NMPC can plan in, else one line saying why not: its water
    an axis-aligned rectangle, its obstacles convex (:func:`harbour_obstacles`)."""
    water = np.asarray(harbor.water, dtype=float)
    xs, ys = np.unique(water[:, 0]), np.unique(water[:, 1])
    if len(water) != 4 or len(xs) != 2 or len(ys) != 2:
        raise UserError(f"harbour {harbor.name!r}: the NMPC baseline plans in a harbour whose water is an axis-aligned "
                        "rectangle (as the paper harbour's and the slip's)")
    harbour_obstacles(harbor)
    d = harbor.redundancy_distance
    return (xs[0], xs[1], ys[0], ys[1]), (xs[0] + d, xs[1] - d, ys[0] + d, ys[1] - d)


def harbour_obstacles(harbor: Any) -> tuple[list[HalfPlanes], list[np.ndarray]]:
    """(the half-planes, the vertices) of the harbour's obstacles, each convex, else one line naming the first
    that is not."""
    planes, vertices = [], []
    for obstacle in harbor.obstacles:
        polygon = np.asarray(obstacle.polygon, dtype=float)
        if not geo.is_convex(polygon):
            raise UserError(f"harbour {harbor.name!r}: obstacle {obstacle.name!r} is not convex; the NMPC baseline "
                            "plans around convex obstacles (split it into convex parts in the harbour file)")
        planes.append(half_planes(polygon))
        vertices.append(polygon)
    return planes, vertices


ROUTE_CLEARANCE = 0.1  # m: a route's corners this far beyond the redundancy distance from an obstacle's corner
ROUTE_SLACK = 0.05  # m: sight lines are blocked by the obstacles grown by the redundancy distance less this, so
# that a bow the plan holds legally (and the route's own corners) is never inside a blocking polygon

class Route:
    """The next waypoint of the shortest route for the bow to the berth around a harbour's obstacles: a
    visibility graph on the obstacles' corners pushed out beyond the redundancy distance, shortest paths to
    the target by Dijkstra once; from a position, the visible node (or the target itself) with the least
    straight distance plus path length. NMPC's distance cost aims at it (docs/nmpc.md, "Obstacles"):
    a local plan cannot see round a pier, the route can."""

    def __init__(self, harbor: Any, target: np.ndarray, box: Rect) -> None:
        import heapq

        d = harbor.redundancy_distance + ROUTE_CLEARANCE
        self.box = box
        self.blocking = [half_planes(_pushed(o.polygon, harbor.redundancy_distance - ROUTE_SLACK))
                         for o in harbor.obstacles]  # computed once: every step asks what is in sight
        nodes = [np.asarray(target[:2], dtype=float)]
        for o in harbor.obstacles:
            for q in _pushed(o.polygon, d):
                if self._free(q):
                    nodes.append(q)
        self.nodes = np.array(nodes)
        n = len(nodes)
        self.cost = np.full(n, np.inf)
        self.cost[0] = 0.0
        queue = [(0.0, 0)]
        while queue:
            c, i = heapq.heappop(queue)
            if c > self.cost[i]:
                continue
            for j in range(n):
                if j != i and self.visible(self.nodes[i], self.nodes[j]):
                    cj = c + float(np.linalg.norm(self.nodes[i] - self.nodes[j]))
                    if cj < self.cost[j]:
                        self.cost[j] = cj
                        heapq.heappush(queue, (cj, j))

    def _free(self, q: np.ndarray) -> bool:
        x_min, x_max, y_min, y_max = self.box
        return x_min <= q[0] <= x_max and y_min <= q[1] <= y_max and not any(_crosses(q, q, p) for p in self.blocking)

    def visible(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the segment a-b stays clear of every obstacle grown by the redundancy distance (less ROUTE_SLACK)."""
        return not any(_crosses(a, b, p) for p in self.blocking)

    def waypoint(self, position: np.ndarray) -> np.ndarray:
        """The node to aim at from ``position``: the target when it is in sight, else the visible node with
        the least straight distance plus path length (the target when no node is in sight)."""
        position = np.asarray(position, dtype=float)
        best, choice = np.inf, self.nodes[0]
        for node, rest in zip(self.nodes, self.cost):
            if np.isfinite(rest) and self.visible(position, node):
                total = float(np.linalg.norm(node - position)) + rest
                if total < best:
                    best, choice = total, node
        return choice


def _pushed(polygon: np.ndarray, distance: float) -> np.ndarray:
    """A convex polygon's corners moved ``distance`` out along each corner's bisector, so that every edge
    moves out by ``distance``: a polygon that holds the polygon grown by ``distance``."""
    polygon = _counter_clockwise(polygon)
    normals, _ = half_planes(polygon)
    before, after = np.roll(normals, 1, axis=0), normals  # the edges into and out of each corner
    bisector = before + after
    scale = distance / np.maximum(np.einsum("ij,ij->i", bisector, after), 1e-9)
    return polygon + bisector * scale[:, None]


def _crosses(a: np.ndarray, b: np.ndarray, planes: HalfPlanes) -> bool:
    """Whether the segment a-b (a point when a = b) enters the interior of the convex polygon of ``planes``
    (Cyrus-Beck clipping)."""
    normals, offsets = planes
    low, high = 0.0, 1.0
    direction = b - a
    for n, o in zip(normals, offsets):
        start, rate = float(n @ a - o), float(n @ direction)  # > 0: outside this edge
        if abs(rate) < 1e-12:
            if start >= -1e-9:
                return False
            continue
        t = -start / rate
        if rate < 0:
            low = max(low, t)
        else:
            high = min(high, t)
        if low >= high - 1e-9:
            return False
    return True
