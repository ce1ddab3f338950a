"""What the viewer and the plots draw of a harbor and a hull, read from a trajectory sidecar.

The sidecar's inline harbor dict is parsed and validated by ``fmu.harbor.Harbor.from_dict`` (one parser
for the whole project); a sidecar without a harbor means the paper's harbor, one without a hull the paper
hull. Here only the drawing helpers: bounds, the berth-zone polygon, the redundancy box.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from fmu.errors import UserError
from fmu.harbor import Harbor, paper_harbor
from fmu.vessel import PAPER_HULL, Hull
from visualization.geometry import Polygon

HarborLayout = Harbor  # the name the drawing code uses


def bounds(harbor: Harbor) -> tuple[float, float, float, float]:
    """xmin, ymin, xmax, ymax of the water and everything in it."""
    points = np.vstack([harbor.water] + [o.polygon for o in harbor.obstacles])
    return (float(points[:, 0].min()), float(points[:, 1].min()), float(points[:, 0].max()), float(points[:, 1].max()))


def zone_polygon(harbor: Harbor) -> Polygon:
    return np.asarray(harbor.zone.polygon(), dtype=float)


def redundancy_box(harbor: Harbor) -> Polygon | None:
    """The rectangle the reference point must stay in (water bounding box inset by delta), if any."""
    d = harbor.redundancy_distance
    xmin, ymin = harbor.water.min(axis=0)
    xmax, ymax = harbor.water.max(axis=0)
    if d <= 0 or xmax - xmin <= 2 * d or ymax - ymin <= 2 * d:
        return None
    return np.array([[xmin + d, ymin + d], [xmax - d, ymin + d], [xmax - d, ymax - d], [xmin + d, ymax - d]])


def _number(mapping: dict[str, Any], key: str, where: str, default: float) -> float:
    try:
        number = float(mapping.get(key, default))
    except (TypeError, ValueError):
        raise UserError(f"{where}: {key} must be a number") from None
    if not math.isfinite(number):
        raise UserError(f"{where}: {key} must be finite")
    return number


def hull_from_sidecar(sidecar: dict[str, Any], source: str = "sidecar") -> Hull:
    """The sidecar's hull, or the paper hull when the key is absent."""
    hull = sidecar.get("hull")
    if hull is None:
        return PAPER_HULL
    if not isinstance(hull, dict):
        raise UserError(f"{source}: hull must be a JSON object")
    where = f"{source}: hull"
    length = _number(hull, "length", where, PAPER_HULL.length)
    beam = _number(hull, "beam", where, PAPER_HULL.beam)
    if length <= 0 or beam <= 0:
        raise UserError(f"{where}: length and beam must be positive")
    return Hull(length=length, beam=beam, bow_offset=_number(hull, "bow_offset", where, 0.0))


def layout_of(sidecar: dict[str, Any], path: Path | str) -> Harbor:
    """The harbor of a trajectory's sidecar (validated), or the paper's harbor when it has none."""
    source = str(Path(path).with_suffix(".json"))
    harbor = sidecar.get("harbor")
    if harbor is None:
        return paper_harbor()
    return Harbor.from_dict(harbor, source=f"{source}: harbor", hull=hull_from_sidecar(sidecar, source))
