"""The pymunk harbor layer: hull contact, clearance and the redundancy rule for a posed hull.

The hull polygon (fmu.vessel.Hull: reference point at the bow, hull aft) is a kinematic pymunk body
posed at (X, Y, psi); the water boundary is static segments, obstacles static convex polygons
(non-convex ones ear-clipped into triangles). Per check:

1. numpy, exact: distances from every hull vertex to every wall edge and from every wall vertex
   to every hull edge, the reference point's distance and side (crossing number).
2. Broad phase (sound): if the reference point is in free water and a disc around the hull's
   centre that contains the whole hull touches no edge, no contact is possible; pymunk is skipped.
3. Otherwise ``space.shape_query(hull)`` decides contact. A hull wholly outside the water (moved
   across the boundary in one step) touches no segment; with the reference point outside free
   water and no pymunk hit that is also a contact.

``clearance`` is 0 in contact, else the minimum vertex-to-edge distance of step 1: exact to
floating-point rounding (about 1e-12 m) because edges cannot cross when there is no contact.
pymunk 7 notes: ``shape_query``'s contact distance is negative for polygon pairs and positive for
segment pairs (and 0 in degenerate crossings), and ``space.on_collision`` arbiters use the opposite
sign, so ``depth`` below is our own estimate rather than one of those numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

from fmu import geometry as geo
from fmu.component import Component, Variable
from fmu.harbor import Harbor
from fmu.vessel import PAPER_HULL, Hull

POSE_INPUTS = ("X", "Y", "psi")
OUTPUT_NAMES = ("contact", "contact_x", "contact_y", "depth", "clearance", "obstacle", "boundary_violation", "reference_clearance")
_OUTPUT_DOC = {
    "contact": ("", "1 if the hull touches or overlaps a wall or obstacle"),
    "contact_x": ("m", "contact point X (NaN without contact)"),
    "contact_y": ("m", "contact point Y (NaN without contact)"),
    "depth": ("m", "penetration depth estimate (0 without contact)"),
    "clearance": ("m", "minimum distance from the hull to any wall or obstacle (0 in contact)"),
    "obstacle": ("", "index into HarborLayer.obstacle_names of the contacted or nearest obstacle (-1: none)"),
    "boundary_violation": ("", "1 if the reference point breaks the redundancy rule (CONVENTIONS §2)"),
    "reference_clearance": ("m", "signed distance of the reference point to the nearest wall (< 0 outside free water)"),
}


@dataclass(frozen=True)
class CheckResult:
    """The harbor layer's verdict on one hull pose."""

    contact: bool
    contact_point: tuple[float, float]  # (nan, nan) without contact
    depth: float  # m, 0 without contact
    clearance: float  # m, 0 in contact
    obstacle: str  # contacted (in contact) or nearest obstacle; "" when unknown
    obstacle_index: int  # index into obstacle_names, -1 when unknown
    boundary_violation: bool
    reference_clearance: float  # m, signed

    @classmethod
    def diverged(cls) -> CheckResult:
        """For a non-finite pose: no geometry, but a boundary violation (the episode must end)."""
        return cls(False, (math.nan, math.nan), 0.0, math.nan, "", -1, True, math.nan)


class HarborLayer(Component):
    """Co-simulation component: inputs X, Y, psi (direct feedthrough), outputs ``OUTPUT_NAMES``; no state."""

    def __init__(self, harbor: Harbor, hull: Hull = PAPER_HULL, name: str = "harbor", broad_phase: bool = True) -> None:
        super().__init__(
            name=name,
            inputs=tuple(Variable(n, "input", required=True, unit="rad" if n == "psi" else "m") for n in POSE_INPUTS),
            outputs=tuple(Variable(n, "output", unit=_OUTPUT_DOC[n][0], description=_OUTPUT_DOC[n][1]) for n in OUTPUT_NAMES),
            feedthrough={n: POSE_INPUTS for n in OUTPUT_NAMES},
        )
        self.harbor = harbor
        self.hull = hull
        self.broad_phase = broad_phase
        self.obstacle_names = harbor.obstacle_names
        self._inputs = np.zeros(len(POSE_INPUTS))
        self._outputs = np.zeros(len(OUTPUT_NAMES))
        self.last_result: CheckResult = CheckResult.diverged()
        self.query_count = 0  # pymunk shape queries run (the broad phase skips the rest)
        self._prepare_geometry()
        self._prepare_space()

    # ----- construction ----------------------------------------------------------------------
    def _prepare_geometry(self) -> None:
        hull = np.array(self.hull.polygon(), dtype=float)
        center = 0.5 * (hull.min(0) + hull.max(0))
        n = self._n_hull = len(hull)
        # body-frame points: hull vertices, the reference point, the centre of the broad-phase disc
        self._local_points = np.vstack([hull, [0.0, 0.0], center])
        self._hull_edge_vectors = np.roll(hull, -1, 0) - hull
        self._disc_radius = float(np.hypot(*(hull - center).T).max())
        h = self.harbor
        self._starts, self._vectors, self._owner = h.edge_starts, h.edge_vectors, h.edge_owner
        self._ring_offsets = np.flatnonzero(np.r_[True, self._owner[1:] != self._owner[:-1]])
        # Fused distance kernel over (term, point, edge): term 0 = point i to wall edge j; term 1 =
        # wall vertex j to hull edge i, written as the same "e - t v" with e = point_i - vertex_j
        # and v = -(hull edge i). Rows n, n+1 (reference, disc centre) have no term 1 (v = 0).
        m, e = n + 2, len(self._starts)
        self._wall_x, self._wall_y = self._starts[:, 0].copy(), self._starts[:, 1].copy()
        self._vx, self._vy = np.zeros((2, m, e)), np.zeros((2, m, e))
        self._vx[0], self._vy[0] = self._vectors[:, 0], self._vectors[:, 1]
        self._inv_len2 = np.zeros((2, m, e))
        self._inv_len2[0] = 1.0 / (self._vectors**2).sum(1)
        self._inv_len2[1, :n] = (1.0 / (self._hull_edge_vectors**2).sum(1))[:, None]
        self._ex, self._ey = np.empty((m, e)), np.empty((m, e))
        self._t, self._tmp, self._d2 = np.empty((2, m, e)), np.empty((2, m, e)), np.empty((2, m, e))
        self._hull_d2 = self._d2[:, :n]
        self._prepare_side_grid()

    def _prepare_side_grid(self, cell: float = 0.1) -> None:
        """Cells whose centre is farther than half a diagonal from every edge lie wholly on one side:
        +1 free water, -1 outside the water or inside an obstacle, 0 near an edge (test exactly)."""
        lo, hi = self.harbor.water.min(0), self.harbor.water.max(0)
        shape = np.maximum(1, np.ceil((hi - lo) / cell).astype(int))
        xs, ys = (lo[k] + cell * (np.arange(shape[k]) + 0.5) for k in (0, 1))
        centers = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
        signed = self.harbor.reference_clearance(centers)
        half_diagonal = cell * math.sqrt(0.5) * (1 + 1e-9)
        side = np.where(signed > half_diagonal, 1, np.where(signed < -half_diagonal, -1, 0))
        self._grid_origin, self._grid_inv_cell, self._grid_shape = (float(lo[0]), float(lo[1])), 1.0 / cell, tuple(shape)
        self._grid_side = side.reshape(shape).tolist()

    def _reference_free(self, X: float, Y: float, ref_point: np.ndarray) -> bool:
        """Is the reference point in free water (inside the water, outside every obstacle)?"""
        i = int((X - self._grid_origin[0]) * self._grid_inv_cell) if X >= self._grid_origin[0] else -1
        j = int((Y - self._grid_origin[1]) * self._grid_inv_cell) if Y >= self._grid_origin[1] else -1
        if not (0 <= i < self._grid_shape[0] and 0 <= j < self._grid_shape[1]):
            return False
        side = self._grid_side[i][j]
        if side:
            return side > 0
        crossed = geo.crossings(ref_point, self._starts, self._vectors)[0]
        parity = np.add.reduceat(crossed, self._ring_offsets) % 2 == 1
        return bool(parity[0] and not parity[1:].any())

    def _distances(self, X: float, Y: float, c: float, s: float) -> np.ndarray:
        """Squared distances (2, n + 2, E) of the fused kernel for the hull posed at (X, Y, psi)."""
        n, mul, sub = self._n_hull, np.multiply, np.subtract
        rot = np.array([[c, s], [-s, c]])
        points = self._local_points @ rot
        sub(points[:, 0:1], self._wall_x - X, out=self._ex)
        sub(points[:, 1:2], self._wall_y - Y, out=self._ey)
        edge = self._hull_edge_vectors @ rot
        self._vx[1, :n] = -edge[:, 0:1]
        self._vy[1, :n] = -edge[:, 1:2]
        t, tmp, d2 = self._t, self._tmp, self._d2
        mul(self._ex, self._vx, out=t)
        mul(self._ey, self._vy, out=tmp)
        np.add(t, tmp, out=t)
        mul(t, self._inv_len2, out=t)
        np.maximum(t, 0.0, out=t)
        np.minimum(t, 1.0, out=t)
        sub(self._ex, mul(t, self._vx, out=tmp), out=tmp)
        mul(tmp, tmp, out=d2)
        sub(self._ey, mul(t, self._vy, out=tmp), out=tmp)
        mul(tmp, tmp, out=tmp)
        np.add(d2, tmp, out=d2)
        return d2

    def _prepare_space(self) -> None:
        space = pymunk.Space()
        self._body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self._hull_shape = pymunk.Poly(self._body, self.hull.polygon())
        space.add(self._body, self._hull_shape)
        statics: list[pymunk.Shape] = []
        water = self.harbor.water
        for a, b in zip(water, np.roll(water, -1, 0)):
            statics.append(pymunk.Segment(space.static_body, tuple(a), tuple(b), 0.0))
            statics[-1].collision_type = 0
        for k, obstacle in enumerate(self.harbor.obstacles, start=1):
            for piece in geo.convex_pieces(obstacle.polygon):
                statics.append(pymunk.Poly(space.static_body, [tuple(p) for p in piece]))
                statics[-1].collision_type = k  # index into obstacle_names
        space.add(*statics)
        self._space = space

    # ----- the check -------------------------------------------------------------------------
    def check(self, X: float, Y: float, psi: float) -> CheckResult:
        """Contact, clearance, nearest obstacle and redundancy rule for the hull posed at (X, Y, psi)."""
        if not (math.isfinite(X) and math.isfinite(Y) and math.isfinite(psi)):
            return CheckResult.diverged()
        n = self._n_hull
        d2 = self._distances(X, Y, math.cos(psi), math.sin(psi))
        ref_distance = math.sqrt(d2[0, n].min())
        ref_free = self._reference_free(X, Y, np.array([[X, Y]]))
        ref_clearance = ref_distance if ref_free else -ref_distance
        violation = ref_clearance < self.harbor.redundancy_distance

        if self.broad_phase and ref_free and math.sqrt(d2[0, n + 1].min()) > self._disc_radius + geo.EPS:
            hits = []
        else:
            self._body.position = (X, Y)
            self._body.angle = psi
            self._space.reindex_shapes_for_body(self._body)
            hits = self._space.shape_query(self._hull_shape)
            self.query_count += 1
        if not hits and ref_free:
            flat = int(self._hull_d2.argmin())
            edge = flat % d2.shape[2]
            clearance = math.sqrt(self._hull_d2.flat[flat])
            owner = int(self._owner[edge])
            return CheckResult(False, (math.nan, math.nan), 0.0, clearance, self.obstacle_names[owner], owner, violation, ref_clearance)
        return self._contact(hits, X, Y, psi, ref_clearance, violation, d2[0, n])

    def _contact(self, hits: list, X: float, Y: float, psi: float, ref_clearance: float,
                 violation: bool, ref_distances: np.ndarray) -> CheckResult:
        """In contact (rare: once per episode), so plain numpy. Depth: the larger of pymunk's contact
        distance and the deepest hull vertex beyond a wall; contact point: on the wall nearest that
        vertex, or pymunk's point when no vertex is beyond a wall (touching, or a wall across the hull)."""
        hull_points = geo.posed(self._local_points[: self._n_hull], X, Y, psi)
        signed = self.harbor.reference_clearance(hull_points)
        deepest = int(np.argmin(signed))
        vertex_depth = max(0.0, -float(signed[deepest]))
        if not hits:  # the hull left the water (or free water) without touching an edge
            owner = int(self._owner[int(np.argmin(ref_distances))])
            return CheckResult(True, (X, Y), max(vertex_depth, -ref_clearance), 0.0, self.obstacle_names[owner], owner, violation, ref_clearance)
        best, point, owner = -1.0, (X, Y), 0
        for hit in hits:
            for p in hit.contact_point_set.points:
                if abs(p.distance) > best:
                    best, owner = abs(p.distance), hit.shape.collision_type
                    point = (0.5 * (p.point_a.x + p.point_b.x), 0.5 * (p.point_a.y + p.point_b.y))
        if vertex_depth > 0.0:
            vertex = hull_points[deepest]
            parity = np.add.reduceat(geo.crossings(vertex[None], self._starts, self._vectors)[0], self._ring_offsets) % 2 == 1
            inside_obstacle = np.flatnonzero(parity[1:])
            wall = int(inside_obstacle[0]) + 1 if len(inside_obstacle) else 0  # the wall the vertex is beyond
            dist = geo.point_segments_distance(vertex[None], self._starts, self._vectors)[0]
            edge = int(np.argmin(np.where(self._owner == wall, dist, np.inf)))
            a, v = self._starts[edge], self._vectors[edge]
            t = min(1.0, max(0.0, float(np.dot(vertex - a, v) / np.dot(v, v))))
            point, owner = (float(a[0] + t * v[0]), float(a[1] + t * v[1])), int(self._owner[edge])
        return CheckResult(True, point, max(best, vertex_depth), 0.0, self.obstacle_names[owner], owner, violation, ref_clearance)

    # ----- Component interface ---------------------------------------------------------------
    def setup(self, start_time: float, parameters: dict[str, float], start_values: dict[str, float]) -> None:
        unknown = sorted(set(parameters) | (set(start_values) - set(POSE_INPUTS)))
        assert not unknown, f"{self.name}: unknown parameters or start values {unknown}"
        self.set_inputs(np.array([float(start_values.get(n, 0.0)) for n in POSE_INPUTS]))

    def set_inputs(self, values: np.ndarray) -> None:
        self._inputs[:] = values
        r = self.check(float(values[0]), float(values[1]), float(values[2]))
        self.last_result = r
        out = self._outputs
        out[0] = float(r.contact)
        out[1], out[2] = r.contact_point
        out[3] = r.depth
        out[4] = r.clearance
        out[5] = float(r.obstacle_index)
        out[6] = float(r.boundary_violation)
        out[7] = r.reference_clearance

    def get_outputs(self) -> np.ndarray:
        return self._outputs

    def do_step(self, time: float, step_size: float) -> None:
        """No state: the outputs follow the inputs (set_inputs) alone."""

    def reset(self) -> None:
        self.set_inputs(self._inputs.copy())
