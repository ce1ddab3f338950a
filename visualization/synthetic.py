"""A synthetic, berthing-like trajectory made with the numpy twin (no learner needed).

A scripted waypoint follower (proportional surge and heading control, saturated to the action bounds)
drives the paper's hull from a start case towards the berth; the actions it chooses are integrated with
``fmu.twin.euler_step`` (eq. 5) and written with ``write_trajectory``. It feeds the viewer's tests, the
README screenshot and demos; it is not a trained controller.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from fmu.trajectory import write_trajectory
from fmu.twin import euler_step
from fmu.vessel import ACTION_HIGH, ACTION_LOW, PAPER_HULL, START_CASES, TARGET_STATE
from visualization.meshes import as_polygon, pose_polygon
from fmu.harbor.harbor import paper_harbor

# Waypoints per start case (m): swing round to the west along Y = 1 and stop in the berth zone.
WAYPOINTS: dict[int, tuple[tuple[float, float], ...]] = {
    1: ((8.6, 2.6), (6.0, 1.2), (2.6, 1.0), (TARGET_STATE[3], TARGET_STATE[4])),
    2: ((6.0, 4.0), (3.0, 1.6), (1.8, 1.0), (TARGET_STATE[3], TARGET_STATE[4])),
    3: ((6.0, 1.0), (2.6, 1.0), (TARGET_STATE[3], TARGET_STATE[4])),
}


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def scripted_action(state: np.ndarray, waypoint: tuple[float, float], last: bool) -> np.ndarray:
    """Head for the waypoint; on the last leg slow down with the distance to go."""
    u, v, r, x, y, psi = state
    dx, dy = waypoint[0] - x, waypoint[1] - y
    distance = math.hypot(dx, dy)
    if last and distance < 0.4:  # final approach: hold the berth heading, creep to the target
        heading_error = _wrap(TARGET_STATE[5] - psi)
        ahead = dx * math.cos(psi) + dy * math.sin(psi)
        tau_u = 6.0 * (0.25 * ahead - u)
    else:
        heading_error = _wrap(math.atan2(dy, dx) - psi)
        speed_goal = (0.22 if not last else min(0.22, 0.25 * distance)) * max(0.0, math.cos(heading_error))
        tau_u = 8.0 * (speed_goal - u) + 4.0 * speed_goal  # d11 u balances tau_u at steady speed
    tau_r = 2.5 * heading_error - 4.0 * r
    return np.clip([tau_u, tau_r], ACTION_LOW, ACTION_HIGH)


def _clearance(hull_world: np.ndarray, water: np.ndarray) -> float:
    """Smallest distance from the hull's vertices to the (rectangular) water boundary."""
    xmin, ymin = water.min(axis=0)
    xmax, ymax = water.max(axis=0)
    gaps = np.concatenate([hull_world[:, 0] - xmin, xmax - hull_world[:, 0], hull_world[:, 1] - ymin, ymax - hull_world[:, 1]])
    return float(gaps.min())


def synthetic_columns(case: int = 1, steps: int = 150) -> dict[str, np.ndarray]:
    """Trajectory columns (docs/conventions.md §6) of the scripted run: row k = state s_k and action a_k."""
    state = np.array(START_CASES[case], dtype=float)
    waypoints = list(WAYPOINTS[case])
    hull = as_polygon(PAPER_HULL.polygon())
    water = paper_harbor().water
    rows = []
    for k in range(steps + 1):
        while len(waypoints) > 1 and math.hypot(waypoints[0][0] - state[3], waypoints[0][1] - state[4]) < 0.6:
            waypoints.pop(0)
        action = scripted_action(state, waypoints[0], len(waypoints) == 1) if k < steps else np.zeros(2)
        clearance = _clearance(pose_polygon(hull, state[3], state[4], state[5]), water)
        rows.append([float(k), *state, *action, float(clearance <= 0.0), clearance])
        state = euler_step(state, action)  # eq. (5)
    table = np.array(rows)
    names = ("time", "u", "v", "r", "X", "Y", "psi", "tau_u", "tau_r", "contact", "clearance")
    return {name: table[:, i] for i, name in enumerate(names)}


def write_synthetic_trajectory(path: str | os.PathLike, case: int = 1, steps: int = 150) -> Path:
    """Write the scripted trajectory and its sidecar (paper harbor and hull) to ``path``."""
    columns = synthetic_columns(case, steps)
    u, v, x, y, psi = (columns[n][-1] for n in ("u", "v", "X", "Y", "psi"))
    heading_error = abs(_wrap(psi - TARGET_STATE[5]))
    position_error = math.hypot(x - TARGET_STATE[3], y - TARGET_STATE[4])
    speed = math.hypot(u, v)
    in_zone = abs(x - 0.65) <= 0.5 and abs(y - 1.0) <= 0.25
    sidecar = {
        "harbor": paper_harbor().to_dict(),
        "hull": {"length": PAPER_HULL.length, "beam": PAPER_HULL.beam, "bow_offset": PAPER_HULL.bow_offset},
        "step_size": 1.0,
        "case": case,
        "controller": {"kind": "actions", "name": "scripted", "source": "visualization.synthetic waypoint follower"},
        "outcome": {
            "success": bool(in_zone and speed < 0.05 and heading_error < math.radians(15) and not columns["contact"].any()),
            "final_position_error": position_error,
            "final_heading_error": heading_error,
            "final_speed": speed,
            "terminated": "none",
            "steps": steps,
        },
    }
    return write_trajectory(path, columns, sidecar)
