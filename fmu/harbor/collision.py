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

Scale (docs/benchmarks.md): harbors with more than ``INDEX_MIN_EDGES`` edges keep their edges in a
:class:`fmu.harbor.spatial.EdgeGrid` (memory O(edges)) and step 1 runs on the edges near the hull only:
every edge within ``d + 2 r`` of the disc centre, with d the centre's distance to some nearby edge
and r the disc radius, which holds every edge that can be nearest to a hull point, the reference
point or the disc centre, so the minima (and their first-index ties) equal the full ones bit for
bit. The reference point's side comes from a :class:`fmu.harbor.spatial.RowIndex`; pymunk uses a spatial
hash; obstacles with more than ``MAX_PIECES_VERTICES`` vertices are pymunk segments, not ear-clipped.
Inputs are bounded: harbor coordinates within ``geometry.MAX_COORD``, hull vertices within
``MAX_HULL_EXTENT`` of the reference point (else GeometryError); a pose beyond ``MAX_POSE`` counts
as diverged, like a non-finite one, so no distance overflows into NaN.

pymunk 7 notes: ``shape_query``'s contact distance is negative for polygon pairs and positive for
segment pairs (and 0 in degenerate crossings), and ``space.on_collision`` arbiters use the opposite
sign, so ``depth`` below is our own estimate rather than one of those numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

from fmu.harbor import geometry as geo
from fmu.component import Component, Variable
from fmu.harbor.harbor import Harbor
from fmu.harbor.spatial import EdgeGrid, RowIndex
from fmu.limits import violates_redundancy
from fmu.vessel import PAPER_HULL, Hull

POSE_INPUTS = ("X", "Y", "psi")
INDEX_MIN_EDGES = 256  # more edges: the spatial index; up to this: the full, preallocated kernel
MAX_PIECES_VERTICES = 64  # larger obstacles are pymunk segments (ear clipping is O(n^3))
MAX_HULL_EXTENT = 1e3  # m: largest |hull vertex| in the body frame
MAX_POSE = 1e9  # m: a pose farther out is a diverged simulation
_SIDE_GRID_CELLS = 1 << 16  # cells of the dense path's side grid at most
OUTPUT_NAMES = ("contact", "contact_x", "contact_y", "depth", "clearance", "obstacle", "boundary_violation", "reference_clearance")
_OUTPUT_DOC = {
    "contact": ("", "1 if the hull touches or overlaps a wall or obstacle"),
    "contact_x": ("m", "contact point X (NaN without contact)"),
    "contact_y": ("m", "contact point Y (NaN without contact)"),
    "depth": ("m", "penetration depth estimate (0 without contact)"),
    "clearance": ("m", "minimum distance from the hull to any wall or obstacle (0 in contact)"),
    "obstacle": ("", "index into HarborLayer.obstacle_names of the contacted or nearest obstacle (-1: none)"),
    "boundary_violation": ("", "1 if the reference point breaks the redundancy rule (docs/harbor-format.md)"),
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

    def __init__(self, harbor: Harbor, hull: Hull = PAPER_HULL, name: str = "harbor", broad_phase: bool = True,
                 index: bool | None = None) -> None:
        """``index``: use the spatial index (None: when the harbor has more than INDEX_MIN_EDGES edges)."""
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
        self.indexed = len(harbor.edge_starts) > INDEX_MIN_EDGES if index is None else bool(index)
        self._prepare_geometry()
        self._prepare_space()

    # ----- construction ----------------------------------------------------------------------
    def _prepare_geometry(self) -> None:
        hull = _checked_hull(self.hull)
        try:
            geo.check_magnitude(self.harbor.edge_starts)
        except geo.GeometryError as e:
            raise geo.GeometryError(f"harbor {self.harbor.name!r}: {e}") from None
        center = 0.5 * (hull.min(0) + hull.max(0))
        n = self._n_hull = len(hull)
        # body-frame points: hull vertices, the reference point, the centre of the broad-phase disc
        self._local_points = np.vstack([hull, [0.0, 0.0], center])
        self._hull_edge_vectors = np.roll(hull, -1, 0) - hull
        # the disc holds the hull and the reference point (for the paper's hull the bow is a vertex)
        self._disc_radius = float(max(np.hypot(*(hull - center).T).max(), np.hypot(*center)))
        origin = np.zeros((1, 2))
        self._ref_on_hull = bool(geo.inside(origin, hull)[0] or geo.near_boundary(origin, hull)[0])
        h = self.harbor
        self._starts, self._vectors, self._owner = h.edge_starts, h.edge_vectors, h.edge_owner
        self._ring_offsets = np.flatnonzero(np.r_[True, self._owner[1:] != self._owner[:-1]])
        self._edge_inv_len2 = 1.0 / (self._vectors**2).sum(1)
        self._hull_inv_len2 = 1.0 / (self._hull_edge_vectors**2).sum(1)
        if self.indexed:
            self._prepare_index()
            return
        # Fused distance kernel over (term, point, edge): term 0 = point i to wall edge j; term 1 =
        # wall vertex j to hull edge i, written as the same "e - t v" with e = point_i - vertex_j
        # and v = -(hull edge i). Rows n, n+1 (reference, disc centre) have no term 1 (v = 0).
        m, e = n + 2, len(self._starts)
        self._wall_x, self._wall_y = self._starts[:, 0].copy(), self._starts[:, 1].copy()
        self._vx, self._vy = np.zeros((2, m, e)), np.zeros((2, m, e))
        self._vx[0], self._vy[0] = self._vectors[:, 0], self._vectors[:, 1]
        self._inv_len2 = np.zeros((2, m, e))
        self._inv_len2[0] = self._edge_inv_len2
        self._inv_len2[1, :n] = self._hull_inv_len2[:, None]
        self._ex, self._ey = np.empty((m, e)), np.empty((m, e))
        self._t, self._tmp, self._d2 = np.empty((2, m, e)), np.empty((2, m, e)), np.empty((2, m, e))
        self._prepare_side_grid()

    def _prepare_index(self) -> None:
        """Edge grid for the nearby-edge queries and rows for the reference point's side."""
        lengths = np.hypot(*self._vectors.T)
        self._cell = max(float(lengths.mean()), 2.0 * self._disc_radius)
        self._grid = EdgeGrid(self._starts, self._vectors, self._cell)
        self._rows = RowIndex(self._starts, self._vectors, self._owner)
        self._start_level = 0
        self._all_edges = np.arange(len(self._starts))

    def _prepare_side_grid(self, cell: float = 0.1) -> None:
        """Cells whose centre is farther than half a diagonal from every edge lie wholly on one side:
        +1 free water, -1 outside the water or inside an obstacle, 0 near an edge (test exactly).
        At most _SIDE_GRID_CELLS cells and 2**24 cells x edges (larger cells for large harbors)."""
        lo, hi = self.harbor.water.min(0), self.harbor.water.max(0)
        most = max(1, min(_SIDE_GRID_CELLS, (1 << 24) // len(self._starts)))  # cells x edges bounded
        cell = max(cell, math.sqrt(float(np.prod(hi - lo)) / most))
        shape = np.maximum(1, np.ceil((hi - lo) / cell).astype(int))
        while int(np.prod(shape)) > 2 * most:  # a very thin harbor
            cell *= 2.0
            shape = np.maximum(1, np.ceil((hi - lo) / cell).astype(int))
        xs, ys = (lo[k] + cell * (np.arange(shape[k]) + 0.5) for k in (0, 1))
        centers = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
        batches = max(1, len(centers) * len(self._starts) // (1 << 22))
        signed = np.concatenate([self.harbor.reference_clearance(c) for c in np.array_split(centers, batches)])
        half_diagonal = cell * math.sqrt(0.5) * (1 + 1e-9)
        side = np.where(signed > half_diagonal, 1, np.where(signed < -half_diagonal, -1, 0))
        self._grid_origin, self._grid_inv_cell, self._grid_shape = (float(lo[0]), float(lo[1])), 1.0 / cell, tuple(shape)
        self._grid_side = side.reshape(shape).tolist()

    def _reference_free(self, X: float, Y: float) -> bool:
        """Is the reference point in free water (inside the water, outside every obstacle)?"""
        if self.indexed:
            return self._point_free(X, Y)
        i = int((X - self._grid_origin[0]) * self._grid_inv_cell) if X >= self._grid_origin[0] else -1
        j = int((Y - self._grid_origin[1]) * self._grid_inv_cell) if Y >= self._grid_origin[1] else -1
        if not (0 <= i < self._grid_shape[0] and 0 <= j < self._grid_shape[1]):
            return False
        side = self._grid_side[i][j]
        if side:
            return side > 0
        return self._point_free(X, Y)

    def _point_free(self, X: float, Y: float) -> bool:
        """Exact crossing-number test of one point against every ring."""
        parity = self._parity(np.array([[X, Y]]))[0]
        return bool(parity[0] and not parity[1:].any())

    def _parity(self, points: np.ndarray) -> np.ndarray:
        """(N, rings) crossing parities (odd: inside that ring)."""
        if self.indexed:
            return self._rows.parity(points)
        return np.add.reduceat(geo.crossings(points, self._starts, self._vectors), self._ring_offsets, axis=1) % 2 == 1

    def _candidates(self, cx: float, cy: float) -> np.ndarray:
        """Sorted ids of every edge within d + 2 r of the disc centre (module docstring)."""
        grid = self._grid
        for level in range(self._start_level, len(grid.cells)):
            ids = grid.near(cx, cy, grid.cells[level], level)
            if len(ids):
                break
        else:
            return self._all_edges  # far outside the harbor
        self._start_level = max(0, level - 1)  # poses move little between checks
        center = np.array([[cx, cy]])
        reach = self._reach(float(geo.point_segments_distance(center, self._starts[ids], self._vectors[ids]).min()))
        if reach > grid.cells[level]:
            ids = grid.near(cx, cy, reach)
        if len(ids) > 64:  # far from the walls: keep the edges within reach of the (now exact) nearest
            dist = geo.point_segments_distance(center, self._starts[ids], self._vectors[ids])[0]
            ids = ids[dist <= self._reach(float(dist.min()))]
        return ids

    def _reach(self, d: float) -> float:
        """Distance from the disc centre within which every edge that can be nearest to a point of the
        disc lies, given an edge at distance ``d``; padded for rounding."""
        return (d + 2.0 * self._disc_radius) * (1.0 + 1e-9) + 1e-9

    def _distances(self, X: float, Y: float, c: float, s: float, edges: np.ndarray | None = None) -> np.ndarray:
        """Squared distances (2, n + 2, E) of the fused kernel for the hull posed at (X, Y, psi), over
        all edges (preallocated) or over ``edges`` (sorted ids; the same arithmetic)."""
        n, mul, sub = self._n_hull, np.multiply, np.subtract
        rot = np.array([[c, s], [-s, c]])
        points = self._local_points @ rot
        edge = self._hull_edge_vectors @ rot
        if edges is None:
            ex, ey, vx, vy, inv_len2 = self._ex, self._ey, self._vx, self._vy, self._inv_len2
            t, tmp, d2 = self._t, self._tmp, self._d2
            wall_x, wall_y = self._wall_x, self._wall_y
        else:
            m, k = n + 2, len(edges)
            ex, ey, t, tmp, d2 = np.empty((m, k)), np.empty((m, k)), np.empty((2, m, k)), np.empty((2, m, k)), np.empty((2, m, k))
            vx, vy, inv_len2 = np.zeros((2, m, k)), np.zeros((2, m, k)), np.zeros((2, m, k))
            vx[0], vy[0] = self._vectors[edges, 0], self._vectors[edges, 1]
            inv_len2[0] = self._edge_inv_len2[edges]
            inv_len2[1, :n] = self._hull_inv_len2[:, None]
            wall_x, wall_y = self._starts[edges, 0], self._starts[edges, 1]
        sub(points[:, 0:1], wall_x - X, out=ex)
        sub(points[:, 1:2], wall_y - Y, out=ey)
        vx[1, :n] = -edge[:, 0:1]
        vy[1, :n] = -edge[:, 1:2]
        mul(ex, vx, out=t)
        mul(ey, vy, out=tmp)
        np.add(t, tmp, out=t)
        mul(t, inv_len2, out=t)
        np.maximum(t, 0.0, out=t)
        np.minimum(t, 1.0, out=t)
        sub(ex, mul(t, vx, out=tmp), out=tmp)
        mul(tmp, tmp, out=d2)
        sub(ey, mul(t, vy, out=tmp), out=tmp)
        mul(tmp, tmp, out=tmp)
        np.add(d2, tmp, out=d2)
        return d2

    def _prepare_space(self) -> None:
        space = pymunk.Space()
        if len(self._starts) > INDEX_MIN_EDGES:  # pymunk's default bounding-box tree inserts static shapes slowly at scale
            lengths = np.hypot(*self._vectors.T)
            space.use_spatial_hash(max(float(lengths.mean()), 2.0 * self._disc_radius), max(1000, 2 * len(self._starts)))
        self._body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self._hull_shape = pymunk.Poly(self._body, self.hull.polygon())
        space.add(self._body, self._hull_shape)
        statics: list[pymunk.Shape] = []
        for k, ring in enumerate([self.harbor.water] + [o.polygon for o in self.harbor.obstacles]):
            if k == 0 or len(ring) > MAX_PIECES_VERTICES:  # boundary segments
                for a, b in zip(ring.tolist(), np.roll(ring, -1, 0).tolist()):
                    statics.append(pymunk.Segment(space.static_body, tuple(a), tuple(b), 0.0))
                    statics[-1].collision_type = k
                continue
            for piece in geo.convex_pieces(ring):
                statics.append(pymunk.Poly(space.static_body, [tuple(p) for p in piece]))
                statics[-1].collision_type = k  # index into obstacle_names
        space.add(*statics)
        self._space = space

    # ----- the check -------------------------------------------------------------------------
    def check(self, X: float, Y: float, psi: float) -> CheckResult:
        """Contact, clearance, nearest obstacle and redundancy rule for the hull posed at (X, Y, psi)."""
        if not (math.isfinite(X) and math.isfinite(Y) and math.isfinite(psi)) or max(abs(X), abs(Y)) > MAX_POSE:
            return CheckResult.diverged()
        n = self._n_hull
        c, s = math.cos(psi), math.sin(psi)
        edges = None
        if self.indexed:
            cx, cy = self._local_points[n + 1]
            edges = self._candidates(X + c * cx - s * cy, Y + s * cx + c * cy)
        d2 = self._distances(X, Y, c, s, edges)
        hull_d2 = d2[:, :n]
        ref_distance = math.sqrt(d2[0, n].min())
        ref_free = self._reference_free(X, Y)
        ref_clearance = ref_distance if ref_free else -ref_distance
        violation = bool(violates_redundancy(ref_clearance, self.harbor.redundancy_distance))  # fmu.task

        if self.broad_phase and ref_free and math.sqrt(d2[0, n + 1].min()) > self._disc_radius + geo.EPS:
            hits = []
        else:
            self._body.position = (X, Y)
            self._body.angle = psi
            self._space.reindex_shapes_for_body(self._body)
            hits = self._space.shape_query(self._hull_shape)
            self.query_count += 1
        # no hit: the hull lies wholly in one region, the reference point's if it is on the hull
        if not hits and ref_free and (self._ref_on_hull or self._point_free(*geo.posed(self._local_points[:1], X, Y, psi)[0])):
            flat = int(hull_d2.argmin())
            edge = flat % d2.shape[2]
            clearance = math.sqrt(hull_d2.flat[flat])
            owner = int(self._owner[edge if edges is None else edges[edge]])
            return CheckResult(False, (math.nan, math.nan), 0.0, clearance, self.obstacle_names[owner], owner, violation, ref_clearance)
        return self._contact(hits, X, Y, psi, ref_clearance, violation, d2[0, n], edges)

    def _contact(self, hits: list, X: float, Y: float, psi: float, ref_clearance: float,
                 violation: bool, ref_distances: np.ndarray, edges: np.ndarray | None) -> CheckResult:
        """In contact (rare: once per episode), so plain numpy. Depth: the larger of pymunk's contact
        distance and the deepest hull vertex beyond a wall; contact point: on the wall nearest that
        vertex, or pymunk's point when no vertex is beyond a wall (touching, or a wall across the hull).
        With the index, only the candidate ``edges`` are used: they hold every hull vertex's nearest
        edge, which is also the nearest edge of the ring the vertex is beyond."""
        ids = self._all_edges if edges is None and self.indexed else edges
        starts, vectors, owners = (self._starts, self._vectors, self._owner) if ids is None else (self._starts[ids], self._vectors[ids], self._owner[ids])
        hull_points = geo.posed(self._local_points[: self._n_hull], X, Y, psi)
        signed = self._signed_clearance(hull_points, starts, vectors)
        deepest = int(np.argmin(signed))
        vertex_depth = max(0.0, -float(signed[deepest]))
        if not hits:  # the hull left the water (or free water) without touching an edge
            owner = int(owners[int(np.argmin(ref_distances))])
            return CheckResult(True, (X, Y), max(vertex_depth, -ref_clearance), 0.0, self.obstacle_names[owner], owner, violation, ref_clearance)
        best, point, owner = -1.0, (X, Y), 0
        for hit in hits:
            for p in hit.contact_point_set.points:
                if abs(p.distance) > best:
                    best, owner = abs(p.distance), hit.shape.collision_type
                    point = (0.5 * (p.point_a.x + p.point_b.x), 0.5 * (p.point_a.y + p.point_b.y))
        if vertex_depth > 0.0:
            vertex = hull_points[deepest]
            parity = self._parity(vertex[None])[0]
            inside_obstacle = np.flatnonzero(parity[1:])
            wall = int(inside_obstacle[0]) + 1 if len(inside_obstacle) else 0  # the wall the vertex is beyond
            dist = geo.point_segments_distance(vertex[None], starts, vectors)[0]
            edge = int(np.argmin(np.where(owners == wall, dist, np.inf)))
            a, v = starts[edge], vectors[edge]
            t = min(1.0, max(0.0, float(np.dot(vertex - a, v) / np.dot(v, v))))
            point, owner = (float(a[0] + t * v[0]), float(a[1] + t * v[1])), int(owners[edge])
        return CheckResult(True, point, max(best, vertex_depth), 0.0, self.obstacle_names[owner], owner, violation, ref_clearance)

    def _signed_clearance(self, points: np.ndarray, starts: np.ndarray, vectors: np.ndarray) -> np.ndarray:
        """Harbor.reference_clearance of hull points, over the given (candidate) edges with the index."""
        if not self.indexed:
            return self.harbor.reference_clearance(points)
        dist = geo.point_segments_distance(points, starts, vectors).min(1)
        parity = self._parity(points)
        return np.where(parity[:, 0] & ~parity[:, 1:].any(1), dist, -dist)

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


def _checked_hull(hull: Hull) -> np.ndarray:
    """The hull polygon as a validated ring within MAX_HULL_EXTENT (GeometryError otherwise)."""
    try:
        ring = geo.as_ring([list(p) for p in hull.polygon()])
        geo.check_magnitude(ring, MAX_HULL_EXTENT, "hull vertex")
    except geo.GeometryError as e:
        raise geo.GeometryError(f"hull {hull}: polygon {e}") from None
    return ring
