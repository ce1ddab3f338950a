"""The meshcat scene of one or more trajectories: harbor in 3D, berth zone, ships, paths, contacts, animation.

The scene is recorded as meshcat commands (msgpack bytes, the viewer's wire format) by
:class:`SceneRecorder`, so one recording feeds both the offline HTML file and a live meshcat server.
Layout of the scene tree (all under ``/meshcat/berthing``, moved so the harbor centre is the origin,
which is where meshcat's orbit controls look):

    harbor/water, harbor/walls/<i>, harbor/obstacles/<name>, harbor/zone, harbor/target, harbor/redundancy
    ships/<i>        group posed by the animation from (X, Y, psi); hull, deck (unlit, flat colour), bow
    paths/<i>        line through the reference point (bow) positions
    contacts/<i>/<k> red spheres where the trajectory records contact
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import meshcat.geometry as g
import numpy as np
import umsgpack
from meshcat.animation import Animation
from meshcat.commands import SetAnimation, SetObject, SetProperty, SetTransform
from meshcat.path import Path as MeshcatPath

from fmu.names import shown_text
from fmu.trajectory import Trajectory
from visualization.meshes import as_polygon, centroid, extrude, flat_mesh, pose_polygon, wall_segments
from visualization.layout import HarborLayout, bounds, hull_of, layout_of, redundancy_outlines, zone_polygon
from visualization.runs import config_of_trajectory, run_settings

ROOT = "/meshcat/berthing"
CAMERA = "/Cameras/default/rotated"

# Ship colours (deck), chosen apart from the harbor's blue, grey, green, the red contacts and the yellow bow.
SHIP_COLOURS: tuple[int, ...] = (0xFF7F0E, 0xD62FD6, 0x8C564B, 0x17BECF, 0x9467BD, 0xE377C2, 0x7F7F7F, 0xBCBD22)
WATER_COLOUR = 0x4A90D0
WALL_COLOUR = 0x8A8F98
ZONE_COLOUR = 0x2CA02C
CONTACT_COLOUR = 0xE41A1C
BOW_COLOUR = 0xFFE119
OBSTACLE_STYLE: dict[str, tuple[int, float]] = {  # kind -> colour, height (m)
    "quay": (0x9E9E9E, 0.30),
    "pier": (0xA47148, 0.20),
    "moored_ship": (0x37474F, 0.25),
    "breakwater": (0x6D6D6D, 0.35),
    "other": (0x8D8D8D, 0.20),
}
WALL_HEIGHT = 0.30
WALL_THICKNESS = 0.15
HULL_HEIGHT = 0.08
DECK_Z = HULL_HEIGHT + 0.002  # the flat-coloured deck lies just above the hull top
BOW_RADIUS = 0.03
CAMERA_HEIGHT = 30.0  # m above the water
FRAME_MARGIN = 0.5  # m of view around the harbor in the top-down frame


def lighter(colour: int, amount: float = 0.5) -> int:
    """Blend a 0xRRGGBB colour towards white (used for the path, so it never matches the deck colour)."""
    rgb = [(colour >> s) & 0xFF for s in (16, 8, 0)]
    out = [round(c + (255 - c) * amount) for c in rgb]
    return (out[0] << 16) | (out[1] << 8) | out[2]


def translation(x: float, y: float, z: float = 0.0) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, 3] = (x, y, z)
    return matrix


def yaw_pose(x: float, y: float, psi: float, z: float = 0.0) -> np.ndarray:
    """4x4 transform: rotation psi about the vertical axis, then translation."""
    c, s = np.cos(psi), np.sin(psi)
    matrix = translation(x, y, z)
    matrix[:2, :2] = [[c, -s], [s, c]]
    return matrix


class SceneRecorder:
    """Collects meshcat commands in order, as (type, path, msgpack bytes) triples."""

    def __init__(self) -> None:
        self.commands: list[tuple[str, str, bytes]] = []
        self.legend: list[Legend] = []  # legend rows of what the scene draws besides the ships (build_scene)

    def _add(self, command: Any) -> None:
        data = command.lower()
        self.commands.append((data["type"], data["path"], umsgpack.packb(data)))

    def set_object(self, path: str, geometry: Any, material: Any = None) -> None:
        self._add(SetObject(geometry, material, MeshcatPath(tuple(p for p in path.split("/") if p))))

    def set_transform(self, path: str, matrix: np.ndarray) -> None:
        self._add(SetTransform(matrix, MeshcatPath(tuple(p for p in path.split("/") if p))))

    def set_property(self, path: str, key: str, value: Any) -> None:
        self._add(SetProperty(key, value, MeshcatPath(tuple(p for p in path.split("/") if p))))

    def set_animation(self, animation: Animation, play: bool = True, repetitions: int = 1) -> None:
        self._add(SetAnimation(animation, play=play, repetitions=repetitions))


@dataclass(frozen=True)
class Legend:
    """One legend row: a ship (its trajectory's label, the time its run ended and why, if early) or a
    scene item (``current``, ``wind``, ``grid``, ``north``)."""

    label: str
    colour: int
    kind: str = "ship"
    end: float | None = None
    ended: str | None = None


def mesh(vertices: np.ndarray, faces: np.ndarray) -> g.TriangularMeshGeometry:
    return g.TriangularMeshGeometry(vertices, faces)


def _add_harbor(rec: SceneRecorder, layout: HarborLayout) -> None:
    rec.set_object(f"{ROOT}/harbor/water", mesh(*flat_mesh(layout.water, 0.0)), g.MeshLambertMaterial(color=WATER_COLOUR))
    for i, wall in enumerate(wall_segments(layout.water, WALL_THICKNESS)):
        rec.set_object(f"{ROOT}/harbor/walls/{i}", mesh(*extrude(wall, 0.0, WALL_HEIGHT)), g.MeshLambertMaterial(color=WALL_COLOUR))
    for i, obstacle in enumerate(layout.obstacles):
        colour, height = OBSTACLE_STYLE.get(obstacle.kind, OBSTACLE_STYLE["other"])
        name = f"{i}-{obstacle.name}".replace("/", "_")
        rec.set_object(f"{ROOT}/harbor/obstacles/{name}", mesh(*extrude(obstacle.polygon, 0.0, height)), g.MeshLambertMaterial(color=colour))
    rec.set_object(
        f"{ROOT}/harbor/zone",
        mesh(*flat_mesh(zone_polygon(layout), 0.004)),
        g.MeshBasicMaterial(color=ZONE_COLOUR, opacity=0.45, transparent=True),
    )
    zone = zone_polygon(layout)
    zone_loop = np.vstack([zone, zone[:1]])
    rec.set_object(f"{ROOT}/harbor/zone_outline", _line(zone_loop, 0.006, ZONE_COLOUR))
    loops = redundancy_outlines(layout)  # the redundancy rule's region (fmu.task), piers' margins included
    if loops:
        segments = np.vstack([np.stack([loop[:-1], loop[1:]], 1).reshape(-1, 2) for loop in loops])
        xyz = np.column_stack([segments, np.full(len(segments), 0.003)]).T.astype(np.float32)
        rec.set_object(f"{ROOT}/harbor/redundancy", g.LineSegments(g.PointsGeometry(xyz), g.LineBasicMaterial(color=0xB0C4DE)))


def _line(points: np.ndarray, z: float, colour: int) -> g.Line:
    xyz = np.column_stack([points, np.full(len(points), z)]).T.astype(np.float32)
    return g.Line(g.PointsGeometry(xyz), g.LineBasicMaterial(color=colour))


def arrow_points(start: np.ndarray, direction: float, length: float, z: float) -> np.ndarray:
    """Segment pairs (6, 3) of an arrow: the shaft and two barbs."""
    tip = start + length * np.array([np.cos(direction), np.sin(direction)])
    barbs = [tip - 0.3 * length * np.array([np.cos(direction + a), np.sin(direction + a)]) for a in (0.5, -0.5)]
    pairs = [start, tip, tip, barbs[0], tip, barbs[1]]
    return np.array([[p[0], p[1], z] for p in pairs])


CURRENT_COLOUR = 0x111111  # near-black on the blue water: the current of the trajectories (one weather)
WIND_COLOUR = 0xF2F2F2  # near-white: the wind
ARROW_CLEARANCE = 0.2  # m: current and wind arrows keep this far from walls and obstacles (inside the water)
CURRENT_DRIFT = 40.0  # s: a current arrow is as long as 40 s of drift ...
WIND_SCALE = 0.4  # m per m/s: ... and a wind arrow 0.4 m per m/s, each at most ARROW_SPAN of the harbour
ARROW_SPAN = 0.15


@dataclass(frozen=True)
class Weather:
    """One disturbance record of a sidecar (``berth eval --disturbance``) and the trajectories that have it."""

    current_speed: float
    current_direction_deg: float
    wind_speed: float
    wind_direction_deg: float
    trajectories: tuple[int, ...]


def weathers(trajectories: list[Trajectory]) -> list[Weather]:
    """The distinct current-and-wind records of all trajectories, in first-seen order, with who has each."""
    found: dict[tuple[float, float, float, float], list[int]] = {}
    for i, traj in enumerate(trajectories):
        record = traj.sidecar.get("disturbance")
        if not isinstance(record, dict):
            continue
        values = tuple(_finite(record.get(key)) for key in ("current_speed", "current_direction_deg", "wind_speed", "wind_direction_deg"))
        if values[0] > 0 or values[2] > 0:
            found.setdefault(values, []).append(i)
    return [Weather(*values, trajectories=tuple(who)) for values, who in found.items()]


def _finite(value: Any) -> float:
    try:
        number = float(value or 0.0)
    except (TypeError, ValueError):
        return 0.0
    return number if np.isfinite(number) else 0.0


def weather_text(speed: float, direction_deg: float, what: str) -> str:
    """``current 0.025 m/s towards 135 deg (from 315 deg)``: the sidecar's directions are those it flows or
    blows towards, counter-clockwise from +X (fmu.environment.environment)."""
    towards = direction_deg % 360.0
    return f"{what} {speed:.3g} m/s towards {towards:.0f}\u00b0 (from {(towards + 180.0) % 360.0:.0f}\u00b0)"


def arrows_inside(layout: HarborLayout, starts: np.ndarray, direction: float, length: float) -> np.ndarray:
    """The starts (k, 2) whose arrow of ``length`` towards ``direction`` lies in the water, at least
    :data:`ARROW_CLEARANCE` from walls and obstacles along its shaft and at its barbs."""
    step = np.array([np.cos(direction), np.sin(direction)])
    keep = np.ones(len(starts), dtype=bool)
    for fraction in np.linspace(0.0, 1.0, 6):
        keep &= layout.reference_clearance(starts + fraction * length * step) >= ARROW_CLEARANCE
    return starts[keep]


def _arrow_set(layout: HarborLayout, direction: float, length: float, rows: int, row: int, shift: float = 0.0) -> np.ndarray:
    """Segment points (3, n) of arrows on a grid over the harbour (grid row ``row`` of ``rows``, columns
    moved by ``shift`` of the harbour's width: the wind's between the current's), kept inside."""
    xmin, ymin, xmax, ymax = bounds(layout)
    fx = np.linspace(0.2, 0.8, 4) + shift
    fy = np.linspace(0.25, 0.75, 2 * rows)[row::rows]
    starts = np.array([[xmin + (xmax - xmin) * a, ymin + (ymax - ymin) * b] for a in fx for b in fy])
    centred = starts - 0.5 * length * np.array([np.cos(direction), np.sin(direction)])  # arrows centred on the grid
    kept = arrows_inside(layout, centred, direction, length)
    if not len(kept):
        return np.zeros((3, 0), dtype=np.float32)
    return np.vstack([arrow_points(start, direction, length, 0.02) for start in kept]).T.astype(np.float32)


def _add_weather(rec: SceneRecorder, layout: HarborLayout, trajectories: list[Trajectory]) -> list[Legend]:
    """The current (arrows over the water, as long as 40 s of drift) and the wind (a longer arrow,
    0.4 m per m/s) of every trajectory whose sidecar records them, inside the water, in colours
    that stand out on it; one legend entry each with speed, direction and the convention."""
    found = weathers(trajectories)
    xmin, ymin, xmax, ymax = bounds(layout)
    span = ARROW_SPAN * min(xmax - xmin, ymax - ymin)
    legend = []
    for k, weather in enumerate(found):
        alone = len(found) == 1
        current_colour = CURRENT_COLOUR if alone else SHIP_COLOURS[weather.trajectories[0] % len(SHIP_COLOURS)]
        wind_colour = WIND_COLOUR if alone else lighter(current_colour, 0.6)
        whose = "" if alone and len(weather.trajectories) == len(trajectories) else \
            f" (ship{'s' if len(weather.trajectories) > 1 else ''} {', '.join(str(i + 1) for i in weather.trajectories)})"
        if weather.current_speed > 0:
            direction = np.radians(weather.current_direction_deg)
            points = _arrow_set(layout, direction, min(CURRENT_DRIFT * weather.current_speed, span), len(found), k)
            rec.set_object(f"{ROOT}/weather/{k}/current", g.LineSegments(g.PointsGeometry(points), g.LineBasicMaterial(color=current_colour)))
            legend.append(Legend(weather_text(weather.current_speed, weather.current_direction_deg, "current") + whose,
                                 current_colour, "current"))
        if weather.wind_speed > 0:
            direction = np.radians(weather.wind_direction_deg)
            length = min(WIND_SCALE * weather.wind_speed, 1.5 * span)
            points = _arrow_set(layout, direction, length, len(found), k, shift=0.1)[:, :6]  # one arrow
            rec.set_object(f"{ROOT}/weather/{k}/wind", g.LineSegments(g.PointsGeometry(points), g.LineBasicMaterial(color=wind_colour)))
            legend.append(Legend(weather_text(weather.wind_speed, weather.wind_direction_deg, "wind") + whose, wind_colour, "wind"))
    return legend


GRID_COLOUR = 0x7FB2E5  # the scale grid: a lighter blue than the water
MARKER_COLOUR = 0xFFFFFF  # the north arrow


def grid_step(layout: HarborLayout) -> float:
    """The scale grid's spacing: 1, 2 or 5 times a power of ten, about a tenth of the harbour's longer side."""
    xmin, ymin, xmax, ymax = bounds(layout)
    raw = max(xmax - xmin, ymax - ymin) / 10.0
    power = 10.0 ** np.floor(np.log10(raw))
    return float(next(m * power for m in (1.0, 2.0, 5.0, 10.0) if m * power >= raw * 0.99))


def _add_grid_and_north(rec: SceneRecorder, layout: HarborLayout) -> list[Legend]:
    """A scale grid over the harbour (lines every :func:`grid_step` m, on whole multiples) and a north
    arrow (+Y) in the frame's margin beside the harbour's top-right corner."""
    xmin, ymin, xmax, ymax = bounds(layout)
    step = grid_step(layout)
    xs = np.arange(np.ceil(xmin / step) * step, xmax + 1e-9, step)
    ys = np.arange(np.ceil(ymin / step) * step, ymax + 1e-9, step)
    pairs = [((x, ymin), (x, ymax)) for x in xs] + [((xmin, y), (xmax, y)) for y in ys]
    xyz = np.array([[px, py, 0.001] for pair in pairs for px, py in pair]).T.astype(np.float32)
    rec.set_object(f"{ROOT}/scale/grid", g.LineSegments(g.PointsGeometry(xyz), g.LineBasicMaterial(color=GRID_COLOUR)))
    length = 0.8 * FRAME_MARGIN
    north = arrow_points(np.array([xmax + 0.5 * FRAME_MARGIN, ymax - length]), np.pi / 2, length, WALL_HEIGHT + 0.01)
    rec.set_object(f"{ROOT}/scale/north", g.LineSegments(g.PointsGeometry(north.T.astype(np.float32)),
                                                         g.LineBasicMaterial(color=MARKER_COLOUR)))
    return [Legend(f"grid {step:g} m", GRID_COLOUR, "grid"), Legend("north arrow: +Y", MARKER_COLOUR, "north")]


def _circle(centre: np.ndarray, radius: float, z: float, sides: int = 24) -> np.ndarray:
    angles = np.linspace(0.0, 2 * np.pi, sides + 1)
    return np.column_stack([centre[0] + radius * np.cos(angles), centre[1] + radius * np.sin(angles)])


def _add_markers(rec: SceneRecorder, index: int, traj: Trajectory, colour: int) -> None:
    """Start (a circle) and end (a square; red when the run ended early: :func:`run_end`) of a path."""
    start = np.array([traj["X"][0], traj["Y"][0]])
    end = np.array([traj["X"][-1], traj["Y"][-1]])
    rec.set_object(f"{ROOT}/markers/{index}/start", _line(_circle(start, 0.12, 0.0), 0.015, colour))
    square = end + 0.11 * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1], [1, 1]])
    rec.set_object(f"{ROOT}/markers/{index}/end", _line(square, 0.015, CONTACT_COLOUR if run_end(traj) else colour))


def _add_target(rec: SceneRecorder, layout: HarborLayout, hull_polygon: np.ndarray) -> None:
    x, y, psi = layout.target
    outline = pose_polygon(hull_polygon, x, y, psi)
    rec.set_object(f"{ROOT}/harbor/target", _line(np.vstack([outline, outline[:1]]), 0.008, 0xFFFFFF))


def _add_ship(rec: SceneRecorder, index: int, hull_polygon: np.ndarray, colour: int) -> None:
    base = f"{ROOT}/ships/{index}"
    rec.set_object(f"{base}/hull", mesh(*extrude(hull_polygon, 0.0, HULL_HEIGHT)), g.MeshLambertMaterial(color=colour))
    rec.set_object(f"{base}/deck", mesh(*flat_mesh(hull_polygon, DECK_Z)), g.MeshBasicMaterial(color=colour))
    bow = hull_polygon[int(np.argmax(hull_polygon[:, 0]))]
    rec.set_object(f"{base}/bow", g.Sphere(BOW_RADIUS), g.MeshBasicMaterial(color=BOW_COLOUR))
    rec.set_transform(f"{base}/bow", translation(bow[0] + BOW_RADIUS, bow[1], DECK_Z))


def contact_points(traj: Trajectory) -> np.ndarray:
    """(k, 2) positions of the recorded contacts: contact_x/contact_y when present, else the bow."""
    rows = np.flatnonzero(traj["contact"] > 0)
    if "contact_x" in traj.columns and "contact_y" in traj.columns:
        xy = np.column_stack([traj["contact_x"][rows], traj["contact_y"][rows]])
        rows_ok = np.all(np.isfinite(xy), axis=1)
        fallback = np.column_stack([traj["X"][rows], traj["Y"][rows]])
        xy[~rows_ok] = fallback[~rows_ok]
    else:
        xy = np.column_stack([traj["X"][rows], traj["Y"][rows]])
    if not len(xy):
        return xy
    _, first = np.unique(np.round(xy, 3), axis=0, return_index=True)  # one marker per place
    return xy[np.sort(first)]


def shown_stem(path: Path) -> str:
    """A file's stem as text that can be drawn and written: a byte of a name that is not UTF-8
    (which Python holds as a lone surrogate) shows as U+FFFD."""
    return shown_text(path.stem)


LIMIT_HANDLING_SHOWN = {"governor": "governed", "none": "ungoverned"}  # rlfd.config's limit_handling
END_REASONS = {"boundary_violation": "boundary", "truncated": None, "none": None}  # outcome reasons as shown


def run_end(traj: Trajectory) -> str | None:
    """Why a run ended before its time limit (``contact``, ``boundary``, ``diverged``, ...), or None when
    it ran to the end: from the sidecar's outcome as ``berth eval`` (terminated_reason), ``berth
    simulate`` (status and reason) or older files (terminated) write it."""
    outcome = traj.sidecar.get("outcome")
    if not isinstance(outcome, dict):
        return None
    for key in ("terminated_reason", "terminated"):
        if isinstance(outcome.get(key), str):
            return END_REASONS.get(outcome[key], outcome[key])
    status, reason = outcome.get("status"), str(outcome.get("reason") or "")
    if status == "stopped":
        return next((word for word in ("contact", "boundary") if word in reason), "stopped")
    return status if status in ("diverged", "error") else None


def _controller_parts(traj: Trajectory) -> list[str]:
    """What names the run: algorithm, trained case, seed, governed or not (the sidecar's controller
    record, else the config.json of the run the file lies in); a controller that is no training run
    (scripted actions, an FMU) is named by the file's stem and its name."""
    controller = traj.sidecar.get("controller")
    controller = controller if isinstance(controller, dict) else {}
    algo = controller.get("algo")
    if not algo:
        name = controller.get("name") or controller.get("kind")
        return [shown_stem(traj.path)] + ([str(name)] if name else [])
    config = config_of_trajectory(traj.path)
    parts = [str(algo)]
    case, trained = traj.sidecar.get("case"), controller.get("case")
    if trained is not None and case is not None and str(trained) != str(case):
        parts.append(f"trained on case {trained}")
    elif controller.get("starts") == "approach":
        parts.append("trained from the approach region")
    seed = controller.get("seed", config.get("seed"))
    if seed is not None:
        parts.append(f"seed {seed}")
    handling = controller.get("limit_handling", run_settings(config).get("limit_handling") if config else None)
    if handling is not None:
        parts.append(LIMIT_HANDLING_SHOWN.get(str(handling), f"limits by {handling}"))
    return parts


def _outcome_part(traj: Trajectory) -> str | None:
    outcome = traj.sidecar.get("outcome")
    if not isinstance(outcome, dict):
        return None
    if outcome.get("success"):
        return "berthed"
    if outcome.get("berthed"):
        return "berthed, limits broken"
    end = run_end(traj)
    if end is not None:
        return f"ended: {end} at t = {float(traj['time'][-1]):.1f} s"
    return "not berthed" if "success" in outcome else None


def trajectory_label(traj: Trajectory) -> str:
    """The run and its episode, e.g. ``sgac · seed 9 · governed · case 1 · berthed`` (a training
    run's trajectory) or ``eval_case1 · scripted · case 1 · berthed`` (any other controller)."""
    parts = _controller_parts(traj)
    if traj.sidecar.get("case") is not None:
        parts.append(f"case {traj.sidecar['case']}")
    outcome = _outcome_part(traj)
    return " · ".join(parts + ([outcome] if outcome else []))


def trajectory_labels(trajectories: list[Trajectory]) -> list[str]:
    """:func:`trajectory_label` of each, the file's stem added to those that would read alike."""
    labels = [trajectory_label(t) for t in trajectories]
    counts = {label: labels.count(label) for label in labels}
    return [label if counts[label] == 1 or label.startswith(shown_stem(t.path)) else f"{label} · {shown_stem(t.path)}"
            for label, t in zip(labels, trajectories)]


def build_scene(trajectories: list[Trajectory], speed: float = 1.0) -> tuple[SceneRecorder, HarborLayout, list[Legend], float]:
    """Record the scene and its animation; returns (recorder, harbor layout, legend, duration in trajectory seconds).

    Animation time = trajectory time / speed, so speed 1 plays one 1 s step per second.
    The harbor of the first trajectory is drawn (all of them are expected to share it).
    """
    assert trajectories and speed > 0
    layout = layout_of(trajectories[0].sidecar, trajectories[0].path)
    rec = SceneRecorder()
    xmin, ymin, xmax, ymax = bounds(layout)
    rec.set_transform(ROOT, translation(-(xmin + xmax) / 2, -(ymin + ymax) / 2))
    rec.set_property("/Grid", "visible", False)
    rec.set_property("/Axes", "visible", False)
    _add_harbor(rec, layout)
    first_hull = as_polygon(hull_of(trajectories[0]).polygon())
    _add_target(rec, layout, first_hull)
    labels = trajectory_labels(trajectories)
    scene_legend = _add_weather(rec, layout, trajectories) + _add_grid_and_north(rec, layout)
    animation = Animation(default_framerate=1)
    legend = []
    duration = 0.0
    for i, traj in enumerate(trajectories):
        colour = SHIP_COLOURS[i % len(SHIP_COLOURS)]
        hull_polygon = as_polygon(hull_of(traj).polygon())
        _add_ship(rec, i, hull_polygon, colour)
        xy = np.column_stack([traj["X"], traj["Y"]])
        rec.set_object(f"{ROOT}/paths/{i}", _line(xy, 0.012 + 0.001 * i, lighter(colour)))
        _add_markers(rec, i, traj, lighter(colour))
        for k, (cx, cy) in enumerate(contact_points(traj)):
            rec.set_object(f"{ROOT}/contacts/{i}/{k}", g.Sphere(0.06), g.MeshBasicMaterial(color=CONTACT_COLOUR))
            rec.set_transform(f"{ROOT}/contacts/{i}/{k}", translation(cx, cy, 0.05))
        time = traj["time"] - traj["time"][0]
        rec.set_transform(f"{ROOT}/ships/{i}", yaw_pose(traj["X"][0], traj["Y"][0], traj["psi"][0]))
        for t, x, y, psi in zip(time, traj["X"], traj["Y"], traj["psi"]):
            with animation.at_frame(_ShipPath(i), float(t) / speed) as frame:
                frame.set_transform(yaw_pose(x, y, psi))
        duration = max(duration, float(time[-1]))
        legend.append(Legend(labels[i], colour, "ship", end=float(time[-1]), ended=run_end(traj)))
    rec.set_animation(animation, play=True, repetitions=1)
    _add_camera(rec, layout)
    rec.legend = scene_legend
    return rec, layout, legend, duration


class _ShipPath:
    """Just enough of a Visualizer for ``Animation.at_frame``: the ship group's path."""

    def __init__(self, index: int) -> None:
        self.path = MeshcatPath(tuple(p for p in f"{ROOT}/ships/{index}".split("/") if p))


def _add_camera(rec: SceneRecorder, layout: HarborLayout) -> None:
    """Orthographic camera straight above the harbor centre (the scene origin), north (+Y) up.

    The camera sits under meshcat's ``rotated`` frame (x, y, z) -> world (x, -z, y); a tiny -Y offset
    keeps the orbit controls away from their singular straight-down pose, so screen-up is +Y.
    """
    xmin, ymin, xmax, ymax = bounds(layout)
    half_w = 0.5 * (xmax - xmin) + FRAME_MARGIN
    half_h = 0.5 * (ymax - ymin) + FRAME_MARGIN
    rec.set_object(CAMERA, g.OrthographicCamera(-half_w, half_w, half_h, -half_h, 0.1, 3.0 * CAMERA_HEIGHT))
    rec.set_property(f"{CAMERA}/<object>", "position", [0.0, CAMERA_HEIGHT, 1e-3 * CAMERA_HEIGHT])


def ship_reference_centroid(traj: Trajectory) -> np.ndarray:
    """Body-frame area centroid of the deck (what a top-down screenshot shows in the ship colour)."""
    return centroid(as_polygon(hull_of(traj).polygon()))


def scene_json(layout: HarborLayout) -> dict[str, Any]:
    """Numbers the HTML page needs to frame the top-down view (same margin as the camera)."""
    xmin, ymin, xmax, ymax = bounds(layout)
    return {"bounds": [xmin, ymin, xmax, ymax], "margin": FRAME_MARGIN, "height": CAMERA_HEIGHT}
