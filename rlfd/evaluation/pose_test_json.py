"""Reading a pose test's JSON (``berth eval RUN --starts N|FILE``, :func:`rlfd.evaluation.pose_test.summary`)
back, checked: the scripts that decide and ship by these tests count on their figures."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from fmu.errors import UserError
from fmu.files import read_json


def _number(test: dict, key: str, path: str, low: float, high: float) -> float:
    value = test.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
        raise UserError(f"{path}: {key}: must be a number in [{low:g}, {high:g}], got {value!r} (not a pose test of "
                        f"berth eval --starts?)")
    return float(value)


def read_pose_test(path: str | Path) -> dict[str, Any]:
    """The test at ``path``, checked (:func:`check_pose_test`)."""
    return check_pose_test(read_json(Path(path), "pose test"), str(path))


def check_pose_test(test: Any, path: str) -> dict[str, Any]:
    """``test`` (read from ``path``, named in messages), its figures checked (``poses``, ``success_rate`` a whole
    count of them, the interval, ``median_final_position_error``, ``starts``); a one-line UserError otherwise."""
    if not isinstance(test, dict):
        raise UserError(f"{path}: not a pose test (a JSON object from berth eval --starts), got {type(test).__name__}")
    poses = test.get("poses")
    if isinstance(poses, bool) or not isinstance(poses, int) or poses < 1:
        raise UserError(f"{path}: poses: must be a whole number >= 1, got {poses!r} (not a pose test of berth eval --starts?)")
    rate = _number(test, "success_rate", path, 0.0, 1.0)
    if abs(rate * poses - round(rate * poses)) > 1e-6:
        raise UserError(f"{path}: success_rate: {rate!r} is no whole count of its {poses} poses")
    interval = test.get("success_interval_95")
    if not (isinstance(interval, list) and len(interval) == 2
            and all(not isinstance(x, bool) and isinstance(x, (int, float)) and 0 <= x <= 1 for x in interval)):
        raise UserError(f"{path}: success_interval_95: must be two numbers in [0, 1], got {interval!r}")
    _number(test, "median_final_position_error", path, 0.0, math.inf)
    if not isinstance(test.get("starts"), str):
        raise UserError(f"{path}: starts: must be the text saying which poses were tested, got {test.get('starts')!r}")
    return test


def successes(test: dict[str, Any]) -> int:
    """The poses a checked test succeeded from."""
    return round(float(test["success_rate"]) * int(test["poses"]))


def held_out(test: dict[str, Any]) -> bool:
    """Whether the test ran on the held-out draw of the approach region (not a pose file)."""
    from rlfd.evaluation.pose_test import HELD_OUT_POSE

    return f" {HELD_OUT_POSE}" in f" {test['starts']}"
