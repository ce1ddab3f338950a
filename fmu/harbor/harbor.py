"""Harbor models: water area, obstacles, berth and start poses, read from JSON files (docs/harbor-format.md).

:class:`Harbor` is validated on construction from a dict (``Harbor.from_dict``), so every harbor in
memory is drivable: simple polygons, obstacles inside the water and not crossing each other, a
reachable berth and start poses where the hull (fmu.vessel.PAPER_HULL) is free. The numpy
``reference_clearance`` is the redundancy rule of docs/conventions.md §2 for batches of points.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fmu.harbor import geometry as geo
from fmu.harbor.approach import ApproachRegion, check_region, parse_region
from fmu.environment.environment_fmu import Environment, parse_environment
from fmu.errors import UserError
from fmu.files import read_text
from fmu.parsing import parse_json
from fmu.harbor.harbors import FOLDER as SHIPPED, shipped_harbors
from fmu.limits import OperatingLimits, violates_redundancy
from fmu.vessel import PAPER_HULL, START_CASES, Hull

FORMAT = "usv-berthing-harbor"
VERSION = 3  # 2 added the optional `limits` and `environment`, 3 `approach`; older files still read (docs/harbor-format.md)
VERSIONS = (1, 2, 3)
UNITS = "m, deg"
KINDS = ("quay", "pier", "moored_ship", "breakwater", "other")
WATER_BOUNDARY = "water boundary"  # the name of the water area's edges in nearest-obstacle reports
# Limits of a harbor file (docs/reliability.md): what validation and the collision layer are sized for.
MAX_FILE_BYTES = 32 * 1024 * 1024  # a 100,000-vertex harbor is about 4 MB of JSON
MAX_VERTICES = 200_000  # all polygons of a file together
MAX_COORDINATE = 100_000.0  # m: |x|, |y| of every vertex, pose and zone centre (100 km)
MAX_LENGTH = 10_000.0  # m: redundancy distance, berth zone length and width
MAX_SPEED_LIMIT = 10.0  # m/s: an operating limit above the divergence guard (fmu.task) could never bind
MAX_YAW_LIMIT_DEG = 286.0  # deg/s: likewise, 5 rad/s
CASE_KEY = re.compile(r"[1-9][0-9]{0,5}")  # start case keys: ASCII digits, no leading zero

Pose = tuple[float, float, float]  # (X, Y, psi rad)


@dataclass(frozen=True, eq=False)
class Obstacle:
    name: str
    kind: str
    polygon: np.ndarray  # (N, 2), m


@dataclass(frozen=True)
class BerthZone:
    """Rectangle ``length`` along its axis and ``width`` across, axis at ``angle`` (rad) from +X."""

    center: tuple[float, float]
    length: float
    width: float
    angle: float

    def polygon(self) -> np.ndarray:
        return geo.rectangle(self.center, self.length, self.width, self.angle)


@dataclass(frozen=True, eq=False)
class Harbor:
    """A validated harbor; build it with :meth:`from_dict`, :func:`load_harbor` or :func:`paper_harbor`."""

    name: str
    description: str
    water: np.ndarray  # (N, 2) outer boundary of the water area, m
    obstacles: tuple[Obstacle, ...]
    redundancy_distance: float  # delta, m (docs/harbor-format.md)
    target: Pose
    zone: BerthZone
    starts: dict[int, Pose]
    source: str = "<harbor>"
    limits: OperatingLimits = field(default_factory=OperatingLimits)  # the operating limits (fmu.task)
    environment: Environment | None = None  # its current and wind, or a disturbance FMU (fmu.environment.environment_fmu), if it names them
    approach: ApproachRegion | None = None  # where ships arrive: start poses to train and test from (fmu.harbor.approach)
    # all edges (water first, then each obstacle): starts (E, 2), vectors (E, 2), owner index (E,)
    _edge_starts: np.ndarray = field(init=False, repr=False)
    _edge_vectors: np.ndarray = field(init=False, repr=False)
    _edge_owner: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        rings = [self.water] + [o.polygon for o in self.obstacles]
        for ring in rings:
            ring.setflags(write=False)
        starts, vectors = zip(*(geo.edges(r) for r in rings))
        owner = np.concatenate([np.full(len(r), k) for k, r in enumerate(rings)])
        object.__setattr__(self, "_edge_starts", np.concatenate(starts))
        object.__setattr__(self, "_edge_vectors", np.concatenate(vectors))
        object.__setattr__(self, "_edge_owner", owner)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Harbor) and self.to_dict() == other.to_dict()

    def sha256(self) -> str:
        """The SHA-256 of what the harbour describes: :meth:`to_dict` as JSON with sorted keys, so that a file
        indented or ordered otherwise gives the same digest, and any other value another one."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    __hash__ = None  # type: ignore[assignment]

    # ----- names and edges -------------------------------------------------------------------
    @property
    def obstacle_names(self) -> tuple[str, ...]:
        """Index 0 is the water boundary, then the obstacles in file order."""
        return (WATER_BOUNDARY,) + tuple(o.name for o in self.obstacles)

    @property
    def edge_starts(self) -> np.ndarray:
        return self._edge_starts

    @property
    def edge_vectors(self) -> np.ndarray:
        return self._edge_vectors

    @property
    def edge_owner(self) -> np.ndarray:
        """Per edge, its index into :attr:`obstacle_names`."""
        return self._edge_owner

    # ----- geometry --------------------------------------------------------------------------
    def reference_clearance(self, points: np.ndarray) -> np.ndarray:
        """(N,) distance of each point (N, 2) to the nearest wall or obstacle edge; negative if the
        point is outside the water or inside an obstacle. Redundancy rule: ``< redundancy_distance``."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        dist = geo.point_segments_distance(pts, self._edge_starts, self._edge_vectors).min(1)
        crossed = geo.crossings(pts, self._edge_starts, self._edge_vectors)
        parity = np.add.reduceat(crossed, self._ring_offsets(), axis=1) % 2 == 1
        free = parity[:, 0] & ~parity[:, 1:].any(1)
        return np.where(free, dist, -dist)

    def boundary_violation(self, points: np.ndarray) -> np.ndarray:
        """(N,) booleans: the redundancy rule (fmu.task) for reference points (N, 2)."""
        return violates_redundancy(self.reference_clearance(points), self.redundancy_distance)

    def _ring_offsets(self) -> np.ndarray:
        return np.flatnonzero(np.r_[True, self._edge_owner[1:] != self._edge_owner[:-1]])

    def hull_obstruction(self, X: float, Y: float, psi: float, hull: Hull = PAPER_HULL) -> str | None:
        """Why the hull posed at (X, Y, psi) is not free (leaves the water, overlaps or touches an
        obstacle), or None. Exact polygon tests; meant for validation, not for stepping."""
        ring = geo.posed(np.array(hull.polygon()), X, Y, psi)
        if not geo.ring_within(ring, self.water):
            return "the hull leaves the water area"
        for i, obstacle in enumerate(self.obstacles):
            if geo.interiors_overlap(ring, obstacle.polygon):
                return f"the hull overlaps obstacles[{i}] {obstacle.name!r}"
        gap = min(_rings_gap(ring, r) for r in [self.water] + [o.polygon for o in self.obstacles])
        if gap <= geo.EPS:
            return "the hull touches a wall or obstacle"
        return None

    # ----- poses -----------------------------------------------------------------------------
    def start_pose(self, case: int) -> Pose:
        if case not in self.starts:
            available = ", ".join(str(k) for k in sorted(self.starts))
            raise UserError(f"case {case}: harbor {self.name!r} ({self.source}) has no start case {case}; available: {available}",
                            field="case")
        return self.starts[case]

    def start_state(self, case: int) -> np.ndarray:
        """[u, v, r, X, Y, psi] at rest at start ``case``."""
        return np.array([0.0, 0.0, 0.0, *self.start_pose(case)])

    def target_state(self) -> tuple[float, ...]:
        """s_F = [0, 0, 0, X, Y, psi] at the berth target."""
        return (0.0, 0.0, 0.0, *self.target)

    def berth_task_fields(self) -> dict[str, object]:
        """Keyword arguments for ``rlfd.task.BerthTask``: target and zone of this harbor."""
        return {
            "target": self.target_state(),
            "zone_center": self.zone.center,
            "zone_length": self.zone.length,
            "zone_width": self.zone.width,
            "zone_angle": self.zone.angle,
            "limits": self.limits,
        }

    # ----- dict form -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The file's dict (inverse of :meth:`from_dict`); trajectory sidecars embed it inline."""
        return {
            "format": FORMAT,
            "version": VERSION if self.approach is not None else 2,  # the lowest version that holds it
            "name": self.name,
            "description": self.description,
            "units": UNITS,
            "water": self.water.tolist(),
            "obstacles": [{"name": o.name, "kind": o.kind, "polygon": o.polygon.tolist()} for o in self.obstacles],
            "redundancy_distance": self.redundancy_distance,
            "berth": {
                "target": _pose_dict(self.target),
                "zone": {
                    "center": list(self.zone.center),
                    "length": self.zone.length,
                    "width": self.zone.width,
                    "angle_deg": _degrees(self.zone.angle),
                },
            },
            "starts": {str(k): _pose_dict(p) for k, p in sorted(self.starts.items())},
            "limits": {"yaw_rate_deg_s": _degrees(self.limits.yaw_rate), "surge_speed": self.limits.surge,
                       "sway_speed": self.limits.sway},
            **({"environment": self.environment.to_dict()} if self.environment is not None else {}),
            **({"approach": self.approach.to_dict()} if self.approach is not None else {}),
        }

    @classmethod
    def from_dict(cls, d: object, source: str = "<harbor>", hull: Hull = PAPER_HULL, base: Path | None = None) -> Harbor:
        """Parse and validate; every problem is a one-line UserError naming ``source`` and the element.
        ``base``: the folder relative paths in it (an environment FMU) start from."""
        r = _Reader(source)
        top = r.mapping(d, "harbor", required={"format", "version", "name", "water", "redundancy_distance", "berth", "starts"},
                        optional={"description", "units", "obstacles", "limits", "environment", "approach"})
        if top["format"] != FORMAT:
            r.fail("format", f"must be {FORMAT!r}, got {top['format']!r}")
        if type(top["version"]) is not int or top["version"] not in VERSIONS:  # not True, not 1.0
            r.fail("version", f"must be one of {', '.join(map(str, VERSIONS))}, got {top['version']!r}")
        for key, since in (("limits", 2), ("environment", 2), ("approach", 3)):
            if key in top and top["version"] < since:
                r.fail(key, f"needs version {since} (the key came with it)")
        if top.get("units", UNITS) != UNITS:
            r.fail("units", f"must be {UNITS!r}, got {top['units']!r}")
        name = r.string(top["name"], "name")
        description = r.string(top.get("description", ""), "description")
        water = r.ring(top["water"], "water")
        obstacles = tuple(r.obstacle(o, i) for i, o in enumerate(r.sequence(top.get("obstacles", []), "obstacles")))
        names = [o.name for o in obstacles]
        for i, n in enumerate(names):
            if n == WATER_BOUNDARY or n in names[:i]:
                r.fail(f"obstacles[{i}] {n!r}", "name is used twice" if n in names[:i] else f"name {WATER_BOUNDARY!r} is reserved")
        vertices = len(water) + sum(len(o.polygon) for o in obstacles)
        if vertices > MAX_VERTICES:
            r.fail("harbor", f"has {vertices:,} vertices, more than the limit of {MAX_VERTICES:,}")
        delta = r.number(top["redundancy_distance"], "redundancy_distance", minimum=0.0, maximum=MAX_LENGTH)
        berth = r.mapping(top["berth"], "berth", required={"target", "zone"})
        target = r.pose(berth["target"], "berth.target")
        zone_d = r.mapping(berth["zone"], "berth.zone", required={"center", "length", "width", "angle_deg"})
        center = r.point(zone_d["center"], "berth.zone.center")
        zone = BerthZone(
            center=center,
            length=r.number(zone_d["length"], "berth.zone.length", positive=True, maximum=MAX_LENGTH),
            width=r.number(zone_d["width"], "berth.zone.width", positive=True, maximum=MAX_LENGTH),
            angle=math.radians(r.number(zone_d["angle_deg"], "berth.zone.angle_deg")),
        )
        starts_d = r.mapping(top["starts"], "starts")
        if not starts_d:
            r.fail("starts", "needs at least one start pose")
        starts = {}
        for key, pose in starts_d.items():
            if not (isinstance(key, str) and CASE_KEY.fullmatch(key)):
                r.fail(f"starts[{key!r}]", "keys must be case numbers written 1, 2, ... (ASCII digits, no leading zero)")
            starts[int(key)] = r.pose(pose, f"starts[{key!r}]")
        limits = r.limits(top.get("limits", {}), "limits")
        environment = parse_environment(top["environment"], f"{source}: environment", base) if "environment" in top else None
        approach = parse_region(top["approach"], r) if "approach" in top else None
        harbor = cls(name, description, water, obstacles, delta, target, zone, starts, source, limits, environment, approach)
        _check_layout(harbor, r, hull)
        if approach is not None:
            check_region(harbor, approach, r, hull)
        return harbor


def _pose_dict(pose: Pose) -> dict[str, float]:
    return {"X": pose[0], "Y": pose[1], "psi_deg": _degrees(pose[2])}


def _degrees(angle: float) -> float:
    """Degrees rounded to 1e-10 so that files written from radians read back unchanged."""
    return round(math.degrees(angle), 10) + 0.0


def _rings_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest vertex-to-edge distance between two rings (their distance when they do not cross)."""
    return float(min(geo.point_segments_distance(a, *geo.edges(b)).min(), geo.point_segments_distance(b, *geo.edges(a)).min()))


def _check_layout(h: Harbor, r: _Reader, hull: Hull) -> None:
    """Geometry across elements: containment, overlaps, a reachable berth, free start poses."""
    for i, o in enumerate(h.obstacles):
        if not geo.ring_within(o.polygon, h.water):
            r.fail(f"obstacles[{i}] {o.name!r}", "is not inside the water area (touching its boundary is fine, crossing it is not)")
        for j in range(i):
            if geo.interiors_overlap(o.polygon, h.obstacles[j].polygon):
                r.fail(f"obstacles[{i}] {o.name!r}", f"overlaps obstacles[{j}] {h.obstacles[j].name!r} (touching is fine)")
    zone = h.zone.polygon()
    if not geo.ring_within(zone, h.water):
        r.fail("berth.zone", "is not inside the water area")
    for i, o in enumerate(h.obstacles):
        if geo.interiors_overlap(zone, o.polygon):
            r.fail("berth.zone", f"overlaps obstacles[{i}] {o.name!r}")
    _check_pose(h, r, h.target, "berth.target", hull)
    target = np.array([h.target[:2]])
    if not (geo.inside(target, zone) | geo.near_boundary(target, zone))[0]:  # a berth no run could reach
        r.fail("berth.target", f"reference point ({h.target[0]:g}, {h.target[1]:g}) is outside berth.zone: "
               "holding the target would never count as berthed")
    for case, pose in sorted(h.starts.items()):
        _check_pose(h, r, pose, f"starts['{case}']", hull)


def _check_pose(h: Harbor, r: _Reader, pose: Pose, element: str, hull: Hull) -> None:
    X, Y, psi = pose
    clearance = float(h.reference_clearance(np.array([[X, Y]]))[0])
    if clearance < 0:
        r.fail(element, f"reference point ({X}, {Y}) is outside the water or inside an obstacle")
    if violates_redundancy(clearance, h.redundancy_distance):
        r.fail(element, f"reference point ({X}, {Y}) is {clearance:.3g} m from the nearest wall, closer than redundancy_distance {h.redundancy_distance}")
    why = h.hull_obstruction(X, Y, psi, hull)
    if why is not None:
        r.fail(element, f"{why} at this pose")


@dataclass
class _Reader:
    """Typed access to the parsed JSON with one-line errors ``source: element: reason``."""

    source: str

    def fail(self, element: str, reason: str) -> None:
        raise UserError(f"{self.source}: {element}: {reason}")

    def mapping(self, value: object, element: str, required: set[str] = frozenset(), optional: set[str] = frozenset()) -> dict:
        if not isinstance(value, dict):
            self.fail(element, f"must be an object, got {type(value).__name__}")
        missing = sorted(required - value.keys())
        if missing:
            self.fail(element, f"missing key {missing[0]!r}")
        if required or optional:
            unknown = sorted(set(value) - required - optional)
            if unknown:
                self.fail(element, f"unknown key {unknown[0]!r}")
        return value

    def sequence(self, value: object, element: str) -> list:
        if not isinstance(value, list):
            self.fail(element, f"must be a list, got {type(value).__name__}")
        return value

    def string(self, value: object, element: str) -> str:
        if not isinstance(value, str):
            self.fail(element, f"must be a string, got {type(value).__name__}")
        return value

    def number(self, value: object, element: str, minimum: float | None = None, positive: bool = False,
               maximum: float = MAX_COORDINATE) -> float:
        if not geo._is_number(value) or not math.isfinite(value):
            self.fail(element, f"must be a finite number, got {value!r}")
        if (minimum is not None and value < minimum) or (positive and value <= 0):
            self.fail(element, f"must be {'> 0' if positive else f'>= {minimum}'}, got {value!r}")
        if abs(value) > maximum:
            self.fail(element, f"{value!r} is beyond the limit of {maximum:g} in magnitude")
        return float(value)

    def point(self, value: object, element: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            self.fail(element, "must be a pair [x, y]")
        return (self.number(value[0], element), self.number(value[1], element))

    def pose(self, value: object, element: str) -> Pose:
        d = self.mapping(value, element, required={"X", "Y", "psi_deg"})
        return (self.number(d["X"], f"{element}.X"), self.number(d["Y"], f"{element}.Y"), math.radians(self.number(d["psi_deg"], f"{element}.psi_deg")))

    def limits(self, value: object, element: str) -> OperatingLimits:
        """``{"yaw_rate_deg_s", "surge_speed", "sway_speed"}``, each optional (the paper's by default),
        positive and below the divergence guard (fmu.task)."""
        d = self.mapping(value, element, optional={"yaw_rate_deg_s", "surge_speed", "sway_speed"})
        default = OperatingLimits()
        yaw = d.get("yaw_rate_deg_s", math.degrees(default.yaw_rate))
        return OperatingLimits(
            yaw_rate=math.radians(self.number(yaw, f"{element}.yaw_rate_deg_s", positive=True, maximum=MAX_YAW_LIMIT_DEG)),
            surge=self.number(d.get("surge_speed", default.surge), f"{element}.surge_speed", positive=True,
                              maximum=MAX_SPEED_LIMIT),
            sway=self.number(d.get("sway_speed", default.sway), f"{element}.sway_speed", positive=True,
                             maximum=MAX_SPEED_LIMIT),
        )

    def ring(self, value: object, element: str) -> np.ndarray:
        if isinstance(value, list) and len(value) > MAX_VERTICES:
            self.fail(element, f"polygon has {len(value):,} vertices, more than the limit of {MAX_VERTICES:,}")
        try:
            coords = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            coords = None  # malformed: as_ring says how
        if coords is not None and coords.size and np.nanmax(np.abs(np.where(np.isfinite(coords), coords, 0))) > MAX_COORDINATE:
            self.fail(element, f"polygon has a coordinate beyond the limit of {MAX_COORDINATE:g} m in magnitude")
        try:
            return geo.as_ring(value)
        except geo.GeometryError as e:
            self.fail(element, f"polygon {e}")
            raise  # unreachable

    def obstacle(self, value: object, i: int) -> Obstacle:
        d = self.mapping(value, f"obstacles[{i}]", required={"name", "kind", "polygon"})
        name = self.string(d["name"], f"obstacles[{i}].name")
        label = f"obstacles[{i}] {name!r}"
        if d["kind"] not in KINDS:
            self.fail(label, f"kind must be one of {', '.join(KINDS)}, got {d['kind']!r}")
        return Obstacle(name, d["kind"], self.ring(d["polygon"], label))


def load_harbor(path: str | Path, hull: Hull = PAPER_HULL) -> Harbor:
    """Read and validate a harbor file (size, UTF-8 and number limits: fmu.files and docs/reliability.md)."""
    path = Path(path)
    text = read_text(path, "harbor file", max_bytes=MAX_FILE_BYTES)
    return Harbor.from_dict(parse_json(text, path.name), source=path.name, hull=hull, base=path.resolve().parent)


# every bow position at least 0.3 m inside the redundancy margin, every heading, at rest (docs/harbor-format.md)
PAPER_APPROACH = ApproachRegion(np.array([[0.8, 0.8], [9.2, 0.8], [9.2, 5.2], [0.8, 5.2]]), (0.0, 2 * math.pi))


@functools.lru_cache(maxsize=1)
def paper_harbor() -> Harbor:
    """The paper's harbor (docs/conventions.md §2): open water [0, 10] x [0, 6] m, no obstacles (validated)."""
    starts = {case: (s[3], s[4], s[5]) for case, s in START_CASES.items()}
    built = Harbor(
        name="paper",
        description="The paper's open harbor: water area [0, 10] x [0, 6] m, no obstacles (docs/conventions.md §2).",
        water=np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]]),
        obstacles=(),
        redundancy_distance=0.5,
        target=(0.65, 1.0, math.pi),
        zone=BerthZone(center=(0.65, 1.0), length=1.0, width=0.5, angle=0.0),
        starts=starts,
        source="paper harbor",
        approach=PAPER_APPROACH,
    )
    return Harbor.from_dict(built.to_dict(), source=built.source)


def harbor_path(harbor: str | Path, base: Path | None = None) -> Path:
    """A harbour argument as a file: an existing path (relative to ``base`` when given) keeps
    priority, else the bare name of a shipped harbour (``slip``) is its file in the package, from any
    folder; anything else is one line that lists the shipped names."""
    path = Path(harbor) if base is None else Path(base) / harbor
    if path.exists():
        return path
    if str(harbor) in shipped_harbors():
        return SHIPPED / f"{harbor}.json"
    raise UserError(f"{path}: no such harbour file, nor a shipped harbour ({', '.join(shipped_harbors())})")


def same_harbor(a: str | os.PathLike | None, b: str | os.PathLike | None) -> bool:
    """Whether two harbour settings name one harbour: the same text, or the same file once resolved
    (:func:`harbor_path`; None, the paper's harbour, is the shipped ``paper.json``, which holds it)."""
    if a == b:
        return True
    file = _harbor_file(a)
    return file is not None and file == _harbor_file(b)


def _harbor_file(harbor: str | os.PathLike | None) -> Path | None:
    """The file a harbour setting resolves to, None when it names none."""
    if harbor is None:
        return (SHIPPED / "paper.json").resolve()
    try:
        return harbor_path(harbor).resolve()
    except (UserError, OSError, TypeError, ValueError):  # no such harbour (or no path at all): only the same text is it
        return None


def resolve_harbor(harbor: str | Path | Harbor | None, hull: Hull = PAPER_HULL) -> Harbor:
    """The one harbour resolver: a Harbor as it is; a file path or a shipped harbour's name
    (:func:`harbor_path`), validated for ``hull``; the paper's harbor for None."""
    if harbor is None:
        return paper_harbor()
    if isinstance(harbor, Harbor):
        return harbor
    if not isinstance(harbor, (str, os.PathLike)):  # a gym kwarg, say: checked like a flag (docs/reliability.md)
        raise UserError(f"harbor: must be a harbour file, a shipped harbour's name or a Harbor, got {type(harbor).__name__}")
    return load_harbor(harbor_path(harbor), hull=hull)


def resolve_start(harbor: str | Path | Harbor | None, case: int) -> tuple[Harbor, np.ndarray]:
    """``--harbor FILE`` (or the paper's) and ``--case N`` -> (harbor, start state at rest)."""
    h = resolve_harbor(harbor)
    return h, h.start_state(case)
