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
    label: str
    colour: int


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


def _add_weather(rec: SceneRecorder, layout: HarborLayout, sidecar: dict[str, Any]) -> None:
    """The current (blue arrows over the water, as long as 40 s of drift) and the wind (a grey arrow,
    0.4 m per m/s) of a trajectory whose sidecar records its disturbance (``berth eval``)."""
    weather = sidecar.get("disturbance")
    if not isinstance(weather, dict):
        return
    xmin, ymin, xmax, ymax = bounds(layout)
    current, wind = float(weather.get("current_speed") or 0.0), float(weather.get("wind_speed") or 0.0)
    if current > 0:
        direction = np.radians(float(weather.get("current_direction_deg", 0.0)))
        starts = [np.array([xmin + (xmax - xmin) * fx, ymin + (ymax - ymin) * fy]) for fx in (0.25, 0.5, 0.75)
                  for fy in (0.3, 0.7)]
        points = np.vstack([arrow_points(s, direction, 40.0 * current, 0.02) for s in starts])
        rec.set_object(f"{ROOT}/weather/current", g.LineSegments(g.PointsGeometry(points.T.astype(np.float32)), g.LineBasicMaterial(color=0x1E64C8)))
    if wind > 0:
        direction = np.radians(float(weather.get("wind_direction_deg", 0.0)))
        start = np.array([xmin + 0.08 * (xmax - xmin), ymax - 0.12 * (ymax - ymin)])
        points = arrow_points(start, direction, 0.4 * wind, 0.3)
        rec.set_object(f"{ROOT}/weather/wind", g.LineSegments(g.PointsGeometry(points.T.astype(np.float32)), g.LineBasicMaterial(color=0x707070)))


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
    return "".join("\ufffd" if 0xD800 <= ord(c) <= 0xDFFF else c for c in path.stem)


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
    _add_weather(rec, layout, trajectories[0].sidecar)
    animation = Animation(default_framerate=1)
    legend = []
    duration = 0.0
    labels = trajectory_labels(trajectories)
    for i, traj in enumerate(trajectories):
        colour = SHIP_COLOURS[i % len(SHIP_COLOURS)]
        hull_polygon = as_polygon(hull_of(traj).polygon())
        _add_ship(rec, i, hull_polygon, colour)
        xy = np.column_stack([traj["X"], traj["Y"]])
        rec.set_object(f"{ROOT}/paths/{i}", _line(xy, 0.012 + 0.001 * i, lighter(colour)))
        for k, (cx, cy) in enumerate(contact_points(traj)):
            rec.set_object(f"{ROOT}/contacts/{i}/{k}", g.Sphere(0.06), g.MeshBasicMaterial(color=CONTACT_COLOUR))
            rec.set_transform(f"{ROOT}/contacts/{i}/{k}", translation(cx, cy, 0.05))
        time = traj["time"] - traj["time"][0]
        rec.set_transform(f"{ROOT}/ships/{i}", yaw_pose(traj["X"][0], traj["Y"][0], traj["psi"][0]))
        for t, x, y, psi in zip(time, traj["X"], traj["Y"], traj["psi"]):
            with animation.at_frame(_ShipPath(i), float(t) / speed) as frame:
                frame.set_transform(yaw_pose(x, y, psi))
        duration = max(duration, float(time[-1]))
        legend.append(Legend(labels[i], colour))
    rec.set_animation(animation, play=True, repetitions=1)
    _add_camera(rec, layout)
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
