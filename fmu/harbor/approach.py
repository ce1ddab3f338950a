"""A harbour's approach region: where ships arrive, as start poses to train and test from.

The ``approach`` key of a harbour file (docs/harbor-format.md, version 3) holds a polygon for the
bow position, a heading interval and optionally a range of initial surge speed:

    "approach": {"polygon": [[0.8, 0.8], [9.2, 0.8], [9.2, 5.2], [0.8, 5.2]],
                 "heading_deg": [0, 360], "surge_speed": [0, 0]}

A pose is drawn uniformly: the bow uniformly in the polygon, the heading uniformly in the interval,
the surge speed uniformly in its range (sway and yaw rate zero); a draw whose hull does not fit the
water (it touches a wall or an obstacle) is drawn again. The region is validated against the
harbour by :func:`check_region`; draws are reproducible from a numpy Generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fmu.harbor import geometry as geo
from fmu.errors import UserError
from fmu.parsing import parse_number

MAX_REDRAWS = 1000  # draws of one pose before the region is called too tight for the hull
# a curriculum's nearest starts (reach 0, docs/harbor-format.md "A curriculum"): the bow within this
# distance of the berth target and the heading within this angle of the target's; at reach 1 the whole region
NEAR_DISTANCE, NEAR_HEADING = 1.0, math.radians(30.0)
MAX_NEAR_DRAWS, NEAR_BATCH = 1_048_576, 1024  # candidates of one pose near the berth (drawn a batch at a time)
# before the region is called too far from the berth
MIN_FILL = 1e-3  # the polygon's share of its bounding box at least: a bow position is drawn in the box until
# it falls inside, about 1 / fill draws (a 4e-6 m^2 sliver across the paper's basin drew for ever)
# a pose set drawn with this entropy word beside the index is disjoint from every training draw: a
# run's env draws from its own seed (one word, at most 2**32 - 1), this from two words
HELD_OUT_ENTROPY = 0x5EED_B127


@dataclass(frozen=True, eq=False)
class ApproachRegion:
    """Bow positions (``polygon``, (N, 2) m), headings in [``heading[0]``, ``heading[1]``] (rad) and
    initial surge speeds in [``surge[0]``, ``surge[1]``] (m/s)."""

    polygon: np.ndarray
    heading: tuple[float, float]
    surge: tuple[float, float] = (0.0, 0.0)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ApproachRegion) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def to_dict(self) -> dict:
        return {"polygon": self.polygon.tolist(),
                "heading_deg": [_degrees(self.heading[0]), _degrees(self.heading[1])],
                "surge_speed": [self.surge[0], self.surge[1]]}

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) booleans: bow positions (N, 2) inside the polygon."""
        return geo.inside(np.asarray(points, dtype=float).reshape(-1, 2), self.polygon)

    def draw_raw(self, rng: np.random.Generator) -> np.ndarray:
        """One candidate state [u, 0, 0, X, Y, psi] (not yet checked against the harbour)."""
        lo, hi = self.polygon.min(0), self.polygon.max(0)
        while True:
            point = rng.uniform(lo, hi)
            if self.contains(point[None])[0]:
                break
        psi = rng.uniform(*self.heading) if self.heading[1] > self.heading[0] else self.heading[0]
        u = rng.uniform(*self.surge) if self.surge[1] > self.surge[0] else self.surge[0]
        return np.array([u, 0.0, 0.0, point[0], point[1], psi])


def parse_region(value: object, reader, element: str = "approach") -> ApproachRegion:
    """The ``approach`` object through the harbour file's reader (``fmu.harbor.harbor._Reader``)."""
    d = reader.mapping(value, element, required={"polygon", "heading_deg"}, optional={"surge_speed"})
    polygon = reader.ring(d["polygon"], f"{element}.polygon")
    box = np.prod(polygon.max(0) - polygon.min(0))
    fill = abs(geo.signed_area(polygon)) / box if box > 0 else 0.0
    if fill < MIN_FILL:
        reader.fail(f"{element}.polygon", f"fills {fill:.2g} of its bounding box, less than {MIN_FILL:g}: too thin "
                                          "to draw start poses from")
    heading = _interval(reader, d["heading_deg"], f"{element}.heading_deg")
    if heading[1] - heading[0] > 360.0:
        reader.fail(f"{element}.heading_deg", f"spans {heading[1] - heading[0]:g} deg, more than a full turn")
    surge = _interval(reader, d.get("surge_speed", [0.0, 0.0]), f"{element}.surge_speed")
    return ApproachRegion(polygon, (math.radians(heading[0]), math.radians(heading[1])), surge)


def _interval(reader, value: object, element: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        reader.fail(element, "must be a pair [low, high]")
    low, high = (reader.number(v, element) for v in value)
    if low > high:
        reader.fail(element, f"low {low:g} is above high {high:g}")
    return low, high


def check_region(harbor, region: ApproachRegion, reader, hull, element: str = "approach") -> None:
    """The region inside the water, clear of the walls and obstacles by the redundancy distance, the
    hull inside the water at every corner of the polygon with the interval's end headings, and its
    surge speeds within the harbour's limits."""
    ring = region.polygon
    if not geo.ring_within(ring, harbor.water):
        reader.fail(f"{element}.polygon", "is not inside the water area")
    delta = harbor.redundancy_distance
    for i, obstacle in enumerate(harbor.obstacles):
        if geo.interiors_overlap(ring, obstacle.polygon) or geo.inside(obstacle.polygon[:1], ring)[0]:
            reader.fail(f"{element}.polygon", f"overlaps obstacles[{i}] {obstacle.name!r}")
    clearance = _ring_clearance(harbor, ring)
    if clearance < delta - 1e-9:
        reader.fail(f"{element}.polygon", f"comes {clearance:.3g} m from a wall or obstacle, closer than "
                                          f"redundancy_distance {delta:g}")
    limit = harbor.limits.surge
    if max(abs(region.surge[0]), abs(region.surge[1])) > limit:
        reader.fail(f"{element}.surge_speed", f"must be within the surge limit of {limit:g} m/s")
    for x, y in ring:
        for psi in region.heading:
            why = harbor.hull_obstruction(float(x), float(y), psi, hull)
            if why is not None:
                reader.fail(element, f"{why} at the corner ({x:g}, {y:g}) with heading {_degrees(psi):g} deg")


def _ring_clearance(harbor, ring: np.ndarray) -> float:
    """The smallest distance from the polygon's edges to the water boundary and the obstacles."""
    others = [harbor.water] + [o.polygon for o in harbor.obstacles]
    gaps = []
    for other in others:
        gaps.append(geo.point_segments_distance(ring, *geo.edges(other)).min())
        gaps.append(geo.point_segments_distance(other, *geo.edges(ring)).min())
    return float(min(gaps))


def pose_problem(harbor, x: float, y: float, psi: float, hull) -> str | None:
    """Why a start pose is not free in ``harbor`` (the bow outside the water or on an obstacle, within the
    redundancy distance, the hull touching or outside the water), or None."""
    clearance = float(harbor.reference_clearance(np.array([[x, y]]))[0])
    if clearance < 0:  # the distance to the nearest edge, negated off the water: no distance to speak of
        return _bow_off_the_water(harbor, x, y)
    if clearance < harbor.redundancy_distance:
        return f"the bow is {clearance:.3g} m from a wall or obstacle, closer than the redundancy distance"
    return harbor.hull_obstruction(x, y, psi, hull)


def _bow_off_the_water(harbor, x: float, y: float) -> str:
    """Where a bow off the water is: outside the water area, or on which obstacle."""
    point = np.array([[x, y]])
    for i, obstacle in enumerate(harbor.obstacles):
        if geo.inside(point, obstacle.polygon)[0]:
            return f"the bow is on obstacles[{i}] {obstacle.name!r}, not in the water"
    return "the bow is outside the water area"


def parse_start(text: str) -> tuple[float, float, float]:
    """``X,Y,PSI_DEG`` (m, m, deg) -> (X, Y, psi rad), or a one-line error."""
    parts = text.split(",")
    try:
        x, y, psi = (parse_number(v) for v in parts)
    except ValueError:
        raise UserError(f"must be X,Y,PSI_DEG (three finite decimal numbers: m, m, deg), got {text[:60]!r}", field="start") from None
    if not all(math.isfinite(v) and abs(v) <= 1e5 for v in (x, y, psi)):
        raise UserError(f"numbers must be finite and within 1e5, got {text[:60]!r}", field="start")
    return x, y, math.radians(psi)


def draw_pose(harbor, region: ApproachRegion, rng: np.random.Generator, hull, reach: float = 1.0) -> np.ndarray:
    """A start state from the region whose hull fits the harbour (redrawn until it does). With
    ``reach`` < 1 (a curriculum), only poses within :func:`reach_bounds` of the berth target count;
    at 1 the whole region, drawn exactly as without a curriculum."""
    bounds = reach_bounds(harbor, region, reach) if reach < 1.0 else None
    for _ in range(MAX_REDRAWS):
        state = region.draw_raw(rng) if bounds is None else _draw_near(harbor, region, rng, *bounds)
        if harbor.hull_obstruction(state[3], state[4], state[5], hull) is None:
            return state
    raise UserError(f"harbour {harbor.name!r}: approach: no pose in {MAX_REDRAWS} draws fits the hull "
                    "(the region is too tight for it)")


def reach_bounds(harbor, region: ApproachRegion, reach: float) -> tuple[float, float]:
    """(distance, heading error) bounds of a curriculum's starts at ``reach`` in [0, 1]: from
    (:data:`NEAR_DISTANCE`, :data:`NEAR_HEADING`) at 0 linearly to the region's farthest corner and
    pi at 1."""
    reach = min(max(float(reach), 0.0), 1.0)
    far = float(np.hypot(*(region.polygon - np.asarray(harbor.target[:2])).T).max())
    return (NEAR_DISTANCE + reach * max(far - NEAR_DISTANCE, 0.0),
            NEAR_HEADING + reach * (math.pi - NEAR_HEADING))


def _draw_near(harbor, region: ApproachRegion, rng: np.random.Generator, distance: float, heading: float) -> np.ndarray:
    """A candidate of the region whose bow is within ``distance`` of the berth target and whose heading
    is within ``heading`` of the target's: candidates are drawn in the region's bounding box, a batch
    at a time, and the first that lies near enough and inside the polygon is taken."""
    x_f, y_f, psi_f = harbor.target
    lo, hi = region.polygon.min(0), region.polygon.max(0)
    for _ in range(MAX_NEAR_DRAWS // NEAR_BATCH):
        points = rng.uniform(lo, hi, size=(NEAR_BATCH, 2))
        psi = rng.uniform(*region.heading, size=NEAR_BATCH)
        u = rng.uniform(*region.surge, size=NEAR_BATCH)
        error = (psi - psi_f + math.pi) % (2 * math.pi) - math.pi
        near = (np.hypot(points[:, 0] - x_f, points[:, 1] - y_f) <= distance) & (np.abs(error) <= heading)
        near[near] = region.contains(points[near])
        if near.any():
            i = int(np.argmax(near))
            return np.array([u[i], 0.0, 0.0, points[i, 0], points[i, 1], psi[i]])
    raise UserError(f"harbour {harbor.name!r}: approach: no pose in {MAX_NEAR_DRAWS:,} draws lies within "
                    f"{distance:.3g} m and {math.degrees(heading):.3g} deg of the berth target (the curriculum's "
                    "nearest starts; the region is too far from the berth for a curriculum)")


def held_out_poses(harbor, region: ApproachRegion, count: int, hull, salt: int = 0) -> np.ndarray:
    """``count`` start states (count, 6) drawn with the held-out entropy (disjoint from every
    training draw), the same on every machine for the same harbour, count and ``salt``."""
    rng = np.random.default_rng([HELD_OUT_ENTROPY, salt])
    return np.stack([draw_pose(harbor, region, rng, hull) for _ in range(count)]) if count else np.zeros((0, 6))


def _degrees(angle: float) -> float:
    return round(math.degrees(angle), 10) + 0.0
