"""What the viewer and the plots draw of a harbor and a hull, read from a trajectory sidecar.

Works on the inline harbor dict of the sidecar (format ``usv-berthing-harbor``, CONVENTIONS §2, §6);
missing optional parts fall back to the paper's harbor and hull. A malformed harbor is a UserError
naming the sidecar and the element.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fmu.errors import UserError
from fmu.vessel import PAPER_HULL, TARGET_STATE, Hull
from visualization.geometry import Polygon, as_polygon, rectangle, signed_area

PAPER_HARBOR: dict[str, Any] = {
    "format": "usv-berthing-harbor",
    "version": 1,
    "name": "paper",
    "description": "The paper's harbor: open water [0, 10] x [0, 6] m, no obstacles.",
    "water": [[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]],
    "obstacles": [],
    "redundancy_distance": 0.5,
    "berth": {
        "target": {"X": 0.65, "Y": 1.0, "psi_deg": 180.0},
        "zone": {"center": [0.65, 1.0], "length": 1.0, "width": 0.5, "angle_deg": 0.0},
    },
    "starts": {
        "1": {"X": 9.0, "Y": 5.0, "psi_deg": 270.0},
        "2": {"X": 9.0, "Y": 5.0, "psi_deg": 180.0},
        "3": {"X": 9.0, "Y": 1.0, "psi_deg": 180.0},
    },
}


@dataclass(frozen=True)
class Obstacle:
    name: str
    kind: str
    polygon: Polygon


@dataclass(frozen=True)
class HarborLayout:
    """Plane geometry of a harbor (m, earth frame)."""

    name: str
    water: Polygon
    obstacles: tuple[Obstacle, ...]
    zone: Polygon
    target: tuple[float, float, float]  # X, Y, psi (rad)
    redundancy_distance: float
    starts: dict[str, tuple[float, float, float]] = field(default_factory=dict)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """xmin, ymin, xmax, ymax of the water and everything in it."""
        points = np.vstack([self.water] + [o.polygon for o in self.obstacles])
        return (float(points[:, 0].min()), float(points[:, 1].min()), float(points[:, 0].max()), float(points[:, 1].max()))

    def redundancy_box(self) -> Polygon | None:
        """The rectangle the reference point must stay in (water bounding box inset by delta), if any."""
        d = self.redundancy_distance
        xmin, ymin = self.water.min(axis=0)
        xmax, ymax = self.water.max(axis=0)
        if d <= 0 or xmax - xmin <= 2 * d or ymax - ymin <= 2 * d:
            return None
        return np.array([[xmin + d, ymin + d], [xmax - d, ymin + d], [xmax - d, ymax - d], [xmin + d, ymax - d]])


def _polygon(value: Any, where: str) -> Polygon:
    try:
        poly = as_polygon(value)
    except (TypeError, ValueError):
        raise UserError(f"{where}: polygon must be a list of [x, y] pairs") from None
    if len(poly) < 3 or not np.all(np.isfinite(poly)) or abs(signed_area(poly)) < 1e-12:
        raise UserError(f"{where}: polygon needs at least three finite, non-collinear [x, y] points")
    return poly


def _number(mapping: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    value = mapping.get(key, default)
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise UserError(f"{where}: {key} must be a number") from None
    if not math.isfinite(number):
        raise UserError(f"{where}: {key} must be finite")
    return number


def harbor_layout(harbor: dict[str, Any] | None, source: str = "harbor") -> HarborLayout:
    """Layout from a harbor dict (the sidecar's ``harbor``); ``None`` means the paper's harbor."""
    if harbor is None:
        harbor = PAPER_HARBOR
    if not isinstance(harbor, dict):
        raise UserError(f"{source}: harbor must be a JSON object")
    water = _polygon(harbor.get("water", PAPER_HARBOR["water"]), f"{source}: harbor water")
    obstacles = []
    for i, item in enumerate(harbor.get("obstacles") or []):
        if not isinstance(item, dict):
            raise UserError(f"{source}: harbor obstacle {i} must be a JSON object")
        name = str(item.get("name", f"obstacle {i}"))
        obstacles.append(Obstacle(name, str(item.get("kind", "other")), _polygon(item.get("polygon"), f"{source}: obstacle {name!r}")))
    berth = harbor.get("berth") or PAPER_HARBOR["berth"]
    target = berth.get("target") or PAPER_HARBOR["berth"]["target"]
    zone = berth.get("zone") or PAPER_HARBOR["berth"]["zone"]
    where = f"{source}: berth"
    center = zone.get("center", [TARGET_STATE[3], TARGET_STATE[4]])
    if not isinstance(center, (list, tuple)) or len(center) != 2:
        raise UserError(f"{where}: zone center must be [x, y]")
    zone_poly = rectangle(
        [float(center[0]), float(center[1])],
        _number(zone, "length", f"{where} zone"),
        _number(zone, "width", f"{where} zone"),
        math.radians(_number(zone, "angle_deg", f"{where} zone", 0.0)),
    )
    target_pose = (
        _number(target, "X", f"{where} target"),
        _number(target, "Y", f"{where} target"),
        math.radians(_number(target, "psi_deg", f"{where} target")),
    )
    starts = {}
    for key, start in (harbor.get("starts") or {}).items():
        if isinstance(start, dict):
            w = f"{source}: start {key}"
            starts[str(key)] = (_number(start, "X", w), _number(start, "Y", w), math.radians(_number(start, "psi_deg", w)))
    return HarborLayout(
        name=str(harbor.get("name", "harbor")),
        water=water,
        obstacles=tuple(obstacles),
        zone=zone_poly,
        target=target_pose,
        redundancy_distance=_number(harbor, "redundancy_distance", source, 0.5),
        starts=starts,
    )


def hull_from_sidecar(sidecar: dict[str, Any], source: str = "sidecar") -> Hull:
    """The sidecar's hull, or the paper hull when the key is absent."""
    hull = sidecar.get("hull")
    if hull is None:
        return PAPER_HULL
    if not isinstance(hull, dict):
        raise UserError(f"{source}: hull must be a JSON object")
    length = _number(hull, "length", f"{source}: hull", PAPER_HULL.length)
    beam = _number(hull, "beam", f"{source}: hull", PAPER_HULL.beam)
    if length <= 0 or beam <= 0:
        raise UserError(f"{source}: hull length and beam must be positive")
    return Hull(length=length, beam=beam, bow_offset=_number(hull, "bow_offset", f"{source}: hull", 0.0))


def layout_of(sidecar: dict[str, Any], path: Path | str) -> HarborLayout:
    return harbor_layout(sidecar.get("harbor"), f"{Path(path).with_suffix('.json')}")
