"""Deterministic test episodes of a trained actor (mu_theta without noise), the eval JSON and trajectories.

``run_episode`` is shared by the training loop's periodic evaluation and ``berth eval``.
"""

from __future__ import annotations

import contextlib
import math
import re
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fmu.errors import UserError, counted
from fmu.files import TEMP_SUFFIX, atomic_outputs, check_no_link_inside, new_folder
from fmu.trajectory import check_trajectory_path, write_trajectory
from rlfd.config import MAX_TEST_EPISODES, TrainConfig, load_run_config
from rlfd.envs.episode import Episode, run_episode
from rlfd.envs.factory import make_env, trained_from

RESULT_FORMAT_VERSION = 2  # 2: the unit-suffixed names beside the old ones (docs/conventions.md §6)
UNIT_NAMES = {  # eval JSON name with its unit -> (the old name it repeats, factor from the old name's unit)
    "final_position_error_m": ("final_position_error", 1.0),
    "final_heading_error_deg": ("final_heading_error", math.degrees(1.0)),  # the old name is in rad
    "final_speed_m_s": ("final_speed", 1.0),
    "max_yaw_rate_deg_s": ("max_yaw_rate", 1.0),
    "max_speed_m_s": ("max_speed", 1.0),
    "heading_change_deg": ("heading_change", 1.0),
}
RESULT_KEYS = ("format_version", "episodes", "mean_return", "success_rate", "berthed_rate", "limit_violations",
               *UNIT_NAMES, "final_position_error", "final_heading_error", "final_speed", "max_yaw_rate", "max_speed",
               "heading_change")  # the last six: the old names, kept for format version 2


def expert_policy(learner: Any, env: Any, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """MPBE acting alone on ``env`` (observation -> action, reading the env's state and previous
    action): a fresh expert on the learner's actor, target critic and model, seeded ``seed``."""
    import copy

    from rlfd.algos.base import drift_of

    expert = copy.copy(learner.mpbe)
    expert.generator = torch.Generator().manual_seed(seed)
    expert.rng = np.random.default_rng(seed)

    def act(observation: np.ndarray) -> np.ndarray:
        if getattr(env, "steps", None) == 0:
            expert.reset_plan()  # a new episode: no warm start from the last one's plan
        return expert.label(np.asarray(env.state, dtype=float)[None], np.asarray(env.prev_action, dtype=float)[None],
                            drift=drift_of(observation, expert.task))[0]

    return act


def load_learner(run_dir: str | Path, cfg: TrainConfig, env: Any) -> Any:
    """``run_dir``'s whole learner at its last checkpoint (actor, critics, model, MPBE), for
    experiments on a trained run beyond its actor; one line when the run keeps no ``last.pt``."""
    from rlfd.algos import make_learner
    from rlfd.runs.checkpoint import LAST, has_checkpoint, load_checkpoint
    from rlfd.mpbe.dynamics import KnownModel
    from rlfd.mpbe.mpbe import harbor_rule

    path = Path(run_dir) / LAST
    if not has_checkpoint(path):
        raise UserError(f"{path}: no full checkpoint (a slim run keeps only its actor)")
    learner = make_learner(cfg, env.task, harbor_rule(env.harbor), KnownModel(env.vessel), env.harbor)
    learner.load_state_dict(load_checkpoint(path)["learner"])
    return learner


def summarise(episodes: list[Episode]) -> dict[str, Any]:
    """The eval JSON (docs/conventions.md §6): means over the test episodes, under the names with
    their unit (``final_heading_error_deg``) and, for format version 2, the old ones (``final_heading_error``, rad)."""
    old = _summary(episodes)
    units = {name: old[source] * factor for name, (source, factor) in UNIT_NAMES.items()}
    result = {"format_version": RESULT_FORMAT_VERSION, **old, **units}
    return {key: result[key] for key in RESULT_KEYS}


def _summary(episodes: list[Episode]) -> dict[str, Any]:
    return {
        "episodes": len(episodes),
        "mean_return": float(np.mean([e.ret for e in episodes])),
        "success_rate": float(np.mean([e.success for e in episodes])),
        "final_position_error": float(np.mean([e.final_position_error for e in episodes])),
        "final_heading_error": float(np.mean([e.final_heading_error for e in episodes])),
        "final_speed": float(np.mean([e.final_speed for e in episodes])),
        "berthed_rate": float(np.mean([e.berthed for e in episodes])),
        "max_yaw_rate": float(max(e.limits.get("max_yaw_rate", np.nan) for e in episodes)),
        "max_speed": float(max(e.limits.get("max_speed", np.nan) for e in episodes)),
        "limit_violations": int(sum(e.limits.get("limit_violations", 0) for e in episodes)),
        "heading_change": float(np.mean([e.limits.get("heading_change", np.nan) for e in episodes])),
    }


def result_line(result: dict[str, Any]) -> str:
    """One line of an eval JSON or a final test's result (:func:`summarise`): the rates and the mean
    final errors, the limits' record."""
    return (f"{counted(result['episodes'], 'episode')}: success rate {result['success_rate']:.2f} (berthed {result['berthed_rate']:.2f}); "
            f"final position error {result['final_position_error']:.3f} m, heading error "
            f"{result['final_heading_error']:.3f} rad, speed {result['final_speed']:.3f} m/s; "
            f"max yaw rate {result['max_yaw_rate']:.1f} deg/s, {counted(result['limit_violations'], 'limit violation')}")


def episode_sidecar(env: Any, ep: Episode, controller: dict[str, Any], case: int | None) -> dict[str, Any]:
    """The trajectory sidecar of a recorded test episode on ``env`` (harbour, hull, its start ``case``
    or None for an episode from a start pose, the ``controller``'s provenance, the weather if any, the
    outcome)."""
    return {
        "harbor": env.harbor.to_dict(),
        "hull": asdict(env.hull),
        "step_size": float(getattr(env, "step_size", 1.0)),
        "case": case,
        "controller": controller,
        **({"disturbance": env.weather_record()} if env.environment is not None else {}),
        "outcome": {"success": ep.success, "berthed": ep.berthed, **ep.limits,
                    "final_position_error": ep.final_position_error,
                    "final_heading_error": ep.final_heading_error, "final_speed": ep.final_speed,
                    "terminated_reason": ep.reason, "steps": ep.steps, "return": ep.ret,
                    **({"moored_at": ep.moored_at} if env.task.moor_at_berth else {})},
    }


def _trajectory_file(traj_out: str | Path, case: int | None, episode: int) -> Path:
    """The trajectory CSV of test ``episode`` from ``case`` in ``traj_out`` (:data:`TRAJ_OUT_FILE`);
    ``start_episode<N>.csv`` for an episode from a pose drawn from the approach region (case None)."""
    return Path(traj_out) / f"{'start' if case is None else f'case{case}'}_episode{episode:03d}.csv"


# what a traj_out folder holds: the episodes' trajectories and sidecars, and a killed writer's temporaries
_EPISODE_FILE = r"(?:case\d+|start)_episode\d{3,}\.(?:csv|json)"
TRAJ_OUT_FILE = re.compile(rf"{_EPISODE_FILE}|\.{_EPISODE_FILE}\.\w+{re.escape(TEMP_SUFFIX)}")


def check_traj_out(folder: str | Path) -> None:
    """Refuse a ``traj_out`` folder that holds anything but the files of an earlier evaluation's trajectories
    (:data:`TRAJ_OUT_FILE`), before any work: a new, empty or earlier one is written into (its episodes
    replaced); a run directory, its checkpoints or a folder of runs would be filled with episode files."""
    folder = Path(folder)
    if not folder.is_dir():
        return  # made for the trajectories; a file there is refused by check_trajectory_path
    try:
        foreign = next((entry.name for entry in folder.iterdir() if entry.is_symlink() or not entry.is_file()
                        or not TRAJ_OUT_FILE.fullmatch(entry.name)), None)
    except OSError as exc:
        raise UserError(f"{folder}: cannot read the folder for the trajectories ({exc.strerror})", field="traj_out") from None
    if foreign is not None:
        raise UserError(f"{folder}: holds {foreign}, which is not an evaluation's trajectory: write the trajectories "
                        "into a new or empty folder", field="traj_out")


def check_episodes(episodes: object) -> None:
    """Refuse a count of test episodes that is not a whole number in [1, MAX_TEST_EPISODES], before
    any work (``berth eval --episodes 100000000000`` would run for ever)."""
    if not isinstance(episodes, int) or isinstance(episodes, bool) or not 1 <= episodes <= MAX_TEST_EPISODES:
        raise UserError(f"must be a whole number from 1 to {MAX_TEST_EPISODES:,} (about 3 h on one core), "
                        f"got {episodes!r}", field="episodes")


def evaluate_run(run_dir: str | Path, case: int | None = None, episodes: int = 1, traj_out: str | Path | None = None,
                 progress: bool = True, disturbance: str | None = None,
                 governor_estimate: bool | None = None, moor: bool | None = None,
                 inputs: Sequence[str | Path] = ()) -> dict[str, Any]:
    """Load ``run_dir``'s actor, run ``episodes`` deterministic test episodes, optionally write trajectories,
    none over one of the command's ``inputs`` (its disturbance file; checked before the first episode)
    (``governor_estimate``, ``moor``: see :func:`make_env`)."""
    from tqdm import tqdm

    from rlfd.runs.checkpoint import load_actor

    run_dir = Path(run_dir)
    check_episodes(episodes)
    if traj_out is not None:
        check_no_link_inside(traj_out, [run_dir], field="traj_out")  # RUN/eval -> /tmp/x: not written through
        check_traj_out(traj_out)
    cfg = load_run_config(run_dir)
    actor, trained_episodes = load_actor(run_dir, cfg)
    env = make_env(cfg, case, disturbance, governor_estimate=governor_estimate, moor=moor)
    start_case = env.case if env.starts == "case" else None  # None: each episode from a pose drawn from the region
    for i in range(episodes if traj_out is not None else 0):
        check_trajectory_path(_trajectory_file(traj_out, start_case, i), inputs, field="traj_out")
    torch.set_num_threads(1)
    results = []
    controller = {"algo": cfg.algo, **trained_from(cfg), "seed": cfg.seed, "episodes": trained_episodes,
                  "limit_handling": cfg.limit_handling, "run_dir": str(run_dir.resolve()), "backend": cfg.backend}
    # every episode's trajectory and sidecar are one group: an interrupted or failed eval leaves
    # --traj-out as it was, never a mix of new and older episodes (docs/reliability.md)
    with _trajectory_group(traj_out) as stage:
        for i in tqdm(range(episodes), desc="eval", file=sys.stderr, disable=not progress):
            ep = run_episode(env, actor, seed=cfg.seed + 1000 + i, record=traj_out is not None)
            results.append(ep)
            if traj_out is not None:
                write_trajectory(_trajectory_file(traj_out, start_case, i), ep.rows,
                                 episode_sidecar(env, ep, controller, start_case), stage=stage)
    env.close()
    return summarise(results)


@contextlib.contextmanager
def _trajectory_group(traj_out: str | Path | None) -> Iterator[Callable[[str | Path], Path] | None]:
    """The staging of ``--traj-out``'s files as one ``fmu.files.atomic_outputs`` group in a folder made
    for it (``fmu.files.new_folder``: removed again on a failure); None without ``traj_out``."""
    if traj_out is None:
        yield None
        return
    try:
        with new_folder(traj_out), atomic_outputs() as stage:
            yield stage
    except OSError as exc:
        raise UserError(f"{traj_out}: cannot write the trajectories ({exc.strerror}); the folder is as it was",
                        field="traj_out") from None
