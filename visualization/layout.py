"""What the viewer and the plots draw of a harbor and a hull, read from a trajectory sidecar.

The sidecar's inline harbor dict is parsed and validated by ``fmu.harbor.harbor.Harbor.from_dict`` (one parser
for the whole project); a sidecar without a harbor means the paper's harbor, one without a hull the paper
hull. Here only the drawing helpers: bounds, the berth-zone polygon, and the outline of the region the
reference point must stay in, drawn from the task core's redundancy rule (``fmu.task``,
docs/harbor-format.md): the zero line of ``fmu.task.redundancy_margin``, so that a harbor's
obstacles (the piers of examples/harbors/slip.json) carve their margins out of it too.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from fmu.errors import UserError
from fmu import task
from fmu.harbor.harbor import Harbor, paper_harbor
from fmu.trajectory import Trajectory, sidecar_path
from fmu.vessel import PAPER_HULL, Hull
from visualization.meshes import Polygon

HarborLayout = Harbor  # the name the drawing code uses


def bounds(harbor: Harbor) -> tuple[float, float, float, float]:
    """xmin, ymin, xmax, ymax of the water and everything in it."""
    points = np.vstack([harbor.water] + [o.polygon for o in harbor.obstacles])
    return (float(points[:, 0].min()), float(points[:, 1].min()), float(points[:, 0].max()), float(points[:, 1].max()))


def zone_polygon(harbor: Harbor) -> Polygon:
    return np.asarray(harbor.zone.polygon(), dtype=float)


REDUNDANCY_RESOLUTION = 400  # grid cells along the longer side of the water for the outline


def redundancy_outlines(harbor: Harbor, resolution: int = REDUNDANCY_RESOLUTION) -> list[Polygon]:
    """The boundary of the region where the redundancy rule holds (``fmu.task``): closed loops
    (first vertex repeated at the end), outer boundary and holes alike; empty if there is no such region.

    A box rule (an obstacle-free rectangle: ``fmu.task.redundancy_bounds``) gives its exact
    rectangle. Otherwise the loops are the zero line of ``fmu.task.redundancy_margin`` (clearance
    minus delta) on a grid of ``resolution`` cells along the longer side, linearly interpolated
    between grid points (exact along straight margins, where the margin is linear; a corner is cut
    by at most one cell), with collinear vertices dropped.
    """
    bounds = task.redundancy_bounds(harbor)
    if bounds is not None:
        x_min, x_max, y_min, y_max = (float(b) for b in bounds)
        if x_max <= x_min or y_max <= y_min:
            return []
        return [np.array([[x_min, y_min], [x_max, y_min], [x_max, y_max], [x_min, y_max], [x_min, y_min]])]
    from contourpy import contour_generator  # matplotlib's contouring library

    lo, hi = harbor.water.min(axis=0), harbor.water.max(axis=0)
    cell = float((hi - lo).max()) / resolution
    xs = np.arange(lo[0] - cell, hi[0] + 1.5 * cell, cell)
    ys = np.arange(lo[1] - cell, hi[1] + 1.5 * cell, cell)
    gx, gy = np.meshgrid(xs, ys)
    margin = task.redundancy_margin(harbor, np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    loops = []
    for line in contour_generator(xs, ys, margin).lines(0.0):
        loop = _drop_collinear(np.asarray(line, dtype=float), 1e-9 * cell)
        if len(loop) >= 4:
            loops.append(loop)
    return loops


def _drop_collinear(loop: Polygon, tolerance: float) -> Polygon:
    """A closed loop without the vertices that lie on the segment of their neighbours (within ``tolerance`` m)."""
    points = loop[:-1] if len(loop) > 1 and np.array_equal(loop[0], loop[-1]) else loop
    keep = list(points)
    changed = True
    while changed and len(keep) > 3:
        changed = False
        out = []
        n = len(keep)
        for i in range(n):
            a, p, b = out[-1] if out else keep[i - 1], keep[i], keep[(i + 1) % n]
            ab = b - a
            length = math.hypot(*ab)
            if length > 0 and abs(ab[0] * (p[1] - a[1]) - ab[1] * (p[0] - a[0])) / length <= tolerance \
                    and np.dot(p - a, ab) >= 0 and np.dot(p - b, -ab) >= 0:
                changed = True
                continue
            out.append(p)
        keep = out
    points = np.array(keep)
    return np.vstack([points, points[:1]])


def redundancy_box(harbor: Harbor) -> Polygon | None:
    """:func:`redundancy_outlines` as one polyline for the plots: the loop (not closed) when there
    is one, the closed loops separated by rows of NaN (a break in a matplotlib line) when there
    are several, None when there is none. The name is historical: it is the rule's real outline."""
    loops = redundancy_outlines(harbor)
    if not loops:
        return None
    if len(loops) == 1:
        return loops[0][:-1]
    gap = np.full((1, 2), np.nan)
    return np.vstack([part for loop in loops for part in (loop, gap)])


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
    try:
        return Hull(length=length, beam=beam, bow_offset=_number(hull, "bow_offset", where, 0.0))
    except UserError as exc:  # Hull's own limits (fmu.vessel.HULL_SIZE_RANGE), said of this file
        raise UserError(f"{source}: {exc}") from None


def hull_of(traj: Trajectory) -> Hull:
    """The hull of a trajectory, errors naming its sidecar."""
    return hull_from_sidecar(traj.sidecar, str(sidecar_path(traj.path)))


def layout_of(sidecar: dict[str, Any], path: Path | str) -> Harbor:
    """The harbor of a trajectory's sidecar (validated), or the paper's harbor when it has none."""
    source = str(Path(path).with_suffix(".json"))
    harbor = sidecar.get("harbor")
    if harbor is None:
        return paper_harbor()
    return Harbor.from_dict(harbor, source=f"{source}: harbor", hull=hull_from_sidecar(sidecar, source))
