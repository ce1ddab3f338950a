"""Testing a controller over many start poses (``berth eval --starts N|FILE``, docs/training.md).

A pose set is N poses drawn from the harbour's approach region with the held-out entropy
(``fmu.harbor.approach.held_out_poses``: disjoint from every training draw, the same on every machine), or
the rows of a CSV file with the header ``X,Y,psi_deg`` (m, m, deg; at rest). Each pose is one
deterministic test episode; the summary gives the success rate with its Wilson 95 % interval, the
berthed rate, the limit figures and the worst poses, each with the reason it failed.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fmu.harbor.approach import held_out_poses, pose_problem
from fmu.errors import UserError, counted
from fmu.files import read_text
from fmu.parsing import parse_number
from fmu.task import in_berth_zone
from rlfd.config import MAX_TEST_EPISODES

POSE_HEADER = ["X", "Y", "psi_deg"]
HELD_OUT_POSE = "held-out pose"  # the noun of a held-out test's description (``starts``), read back by pose_test_json
MAX_POSES = MAX_TEST_EPISODES
WORST = 10  # poses listed in the summary
REASONS = ("success", "limits", "contact", "boundary", "diverged", "not in the zone", "heading", "speed")


@dataclass
class PoseResult:
    X: float
    Y: float
    psi_deg: float
    success: bool
    berthed: bool
    reason: str  # one of REASONS
    final_position_error: float
    final_heading_error_deg: float
    final_speed: float
    max_yaw_rate_deg_s: float
    steps: int


def read_poses(path: str | Path, harbor: Any, hull: Any) -> np.ndarray:
    """The poses of a ``X,Y,psi_deg`` CSV as start states (N, 6), each checked against ``harbor``."""
    text = read_text(path, "pose file", max_bytes=16 * 1024 * 1024)
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:  # a field beyond csv's limit, a NUL in a quoted field
        raise UserError(f"{path}: not a CSV file of poses ({exc})") from None
    if not rows or [c.strip() for c in rows[0]] != POSE_HEADER:
        raise UserError(f"{path}: the header must be {','.join(POSE_HEADER)}")
    numbered = [(line, row) for line, row in enumerate(rows[1:], start=2) if row]
    if len(numbered) > MAX_POSES:  # refused before the poses are checked (about 1 ms each)
        raise UserError(f"{path}: more than {MAX_POSES:,} poses")
    if not numbered:
        raise UserError(f"{path}: no poses")
    return np.asarray([_pose_row(path, line, row, harbor, hull) for line, row in numbered])


def _pose_row(path: str | Path, line: int, row: list[str], harbor: Any, hull: Any) -> list[float]:
    """Line ``line`` of a pose file as a start state at rest, checked against ``harbor``."""
    if len(row) != 3:
        raise UserError(f"{path}: line {line}: expected 3 numbers, got {len(row)}")
    try:
        x, y, psi = (parse_number(v) for v in row)
    except ValueError:
        raise UserError(f"{path}: line {line}: not a number in {','.join(row)[:60]!r} (finite decimals: 1.5, -2e3)") from None
    if not all(math.isfinite(v) and abs(v) <= 1e5 for v in (x, y, psi)):
        raise UserError(f"{path}: line {line}: numbers must be finite and within 1e5")
    why = pose_problem(harbor, x, y, math.radians(psi), hull)
    if why:
        raise UserError(f"{path}: line {line}: pose ({x:g}, {y:g}, {psi:g} deg): {why}")
    return [0.0, 0.0, 0.0, x, y, math.radians(psi)]


def pose_count(spec: str) -> int | None:
    """The N of ``--starts N`` (known before any pose is drawn), or None for a pose file. A number that is
    no count (``-1``, ``1.5``, ``+3``) and no file either is refused as a count."""
    if re.fullmatch(r"[0-9]+", spec):
        return int(spec)
    try:
        parse_number(spec)
    except ValueError:
        return None
    if Path(spec).exists():
        return None
    raise _count_error(spec)


def _count_error(spec: str) -> UserError:
    return UserError(f"must be a pose count in [1, {MAX_POSES:,}] or a CSV file, got {spec}", field="starts")


def pose_set(spec: str, harbor: Any, hull: Any) -> tuple[np.ndarray, str]:
    """``--starts N`` (held-out poses of the approach region) or ``--starts FILE.csv``: (states, description)."""
    count = pose_count(spec)
    if count is not None:
        if not 1 <= count <= MAX_POSES:
            raise _count_error(spec)
        if harbor.approach is None:
            raise UserError(f"{harbor.source}: harbour {harbor.name!r} has no approach region to draw poses from "
                            "(docs/harbor-format.md); give the poses as a CSV file", field="starts")
        poses = held_out_poses(harbor, harbor.approach, count, hull)
        return poses, f"{counted(count, HELD_OUT_POSE)} of {harbor.name}'s approach region"
    return read_poses(spec, harbor, hull), str(spec)


def reason_of(episode: Any, final_state: np.ndarray, task: Any) -> str:
    """Why a test episode did not succeed ("success" if it did)."""
    if episode.success:
        return "success"
    if episode.berthed:
        return "limits"
    if episode.reason != "truncated":
        return {"contact": "contact", "boundary_violation": "boundary", "diverged": "diverged"}[episode.reason]
    if not bool(in_berth_zone(final_state, task)):
        return "not in the zone"
    if episode.final_heading_error >= task.success_heading:
        return "heading"
    return "speed"


def run_poses(env: Any, policy: Any, states: np.ndarray, progress: bool = False) -> list[PoseResult]:
    """One deterministic test episode of ``policy`` on ``env`` from each start state."""
    from tqdm import tqdm

    from rlfd.envs.episode import run_episode

    results = []
    for state in tqdm(states, desc="poses", disable=not progress, leave=False):
        ep = run_episode(env, policy, seed=0, start_state=state)
        results.append(PoseResult(float(state[3]), float(state[4]), round(math.degrees(state[5]), 6), ep.success,
                                  ep.berthed, reason_of(ep, np.asarray(env.state, dtype=float), env.task),
                                  ep.final_position_error, math.degrees(ep.final_heading_error), ep.final_speed,
                                  float(ep.limits.get("max_yaw_rate", math.nan)), ep.steps))
    return results


def summary(results: list[PoseResult], description: str) -> dict[str, Any]:
    """The pose test's JSON: rates with Wilson intervals, limit figures, reasons, the worst poses, every pose."""
    from rlfd.evaluation.stats import wilson

    n = len(results)
    wins = sum(r.success for r in results)
    low, high = wilson(wins, n)
    worst = sorted((r for r in results if not r.success), key=lambda r: -r.final_position_error)[:WORST]
    return {
        "starts": description,
        "poses": n,
        "success_rate": wins / n,
        "success_interval_95": [low, high],
        "berthed_rate": sum(r.berthed for r in results) / n,
        "median_final_position_error": float(np.median([r.final_position_error for r in results])),
        "max_yaw_rate_deg_s": float(max(r.max_yaw_rate_deg_s for r in results)),
        "reasons": {reason: sum(r.reason == reason for r in results) for reason in REASONS},
        "worst": [asdict(r) for r in worst],
        "results": [asdict(r) for r in results],
    }


def evaluate_run_on_poses(run_dir: str | Path, spec: str, disturbance: str | None = None,
                          governor_estimate: bool | None = None, moor: bool | None = None,
                          progress: bool = True, paths: int = 0) -> tuple[dict[str, Any], Any, list]:
    """``berth eval RUN --starts N|FILE``: the run's actor tested from every pose of the set. Returns
    (the JSON, the harbour, the (X, Y, succeeded) trajectories of up to ``paths`` poses: half the worst
    failures, the rest successes) for the success map."""
    import torch

    from rlfd.runs.checkpoint import load_actor
    from rlfd.config import load_run_config
    from rlfd.envs.factory import make_env

    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    env = make_env(cfg, None, disturbance, governor_estimate=governor_estimate, moor=moor)
    states, description = pose_set(spec, env.harbor, env.hull)
    actor, episodes = load_actor(run_dir, cfg)
    torch.set_num_threads(1)
    results = run_poses(env, actor, states, progress)
    result = {"run_dir": str(run_dir), "algo": cfg.algo, "trained_episodes": episodes, "harbor": env.harbor.name,
              **summary(results, description)}
    drawn = record_paths(env, actor, states, map_choice(results, paths))
    env.close()
    return result, env.harbor, drawn


def map_choice(results: list, paths: int) -> list[int]:
    """The poses whose trajectories the success map draws: up to ``paths``, half of them the worst
    failures (the largest final position error first), the rest successes."""
    failures = sorted((i for i, r in enumerate(results) if not r.success), key=lambda i: -results[i].final_position_error)
    successes = [i for i, r in enumerate(results) if r.success]
    return (failures[:paths // 2] + successes)[:paths] if paths else []


def record_paths(env: Any, policy: Any, states: np.ndarray, chosen: list[int]) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    """(X, Y, succeeded) of the test episodes from ``states[i]`` for each ``i`` of ``chosen``: the success map's paths."""
    from rlfd.envs.episode import run_episode

    paths = []
    for i in chosen:
        ep = run_episode(env, policy, seed=0, record=True, start_state=states[i])
        paths.append((np.asarray(ep.rows["X"]), np.asarray(ep.rows["Y"]), ep.success))
    return paths
