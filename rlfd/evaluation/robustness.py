"""Robustness of trained controllers to a current (docs/robustness.md): each run's deterministic
actor from each start case, under a uniform current of several speeds from several directions
(and, with ``wind_speed``, a steady wind blowing the same way, reported apart).

A cell is (run, case, speed, direction). With no sway thrust a steady ship moves through the water
along its heading only, so a current at an angle alpha to the berth axis leaves a ground drift of at
least V_c sin(alpha - 15 deg) (the ship may point up to 15 deg off the berth heading; none within
15 deg of the axis); where that bound exceeds the success speed (0.05 m/s) berthing cannot succeed:
such cells are listed as infeasible and left out of every rate. No cell is left out for any other
reason. Where the drift is not zero the ship cannot stay in the berth zone either: it crosses it in
at most ``dwell_bound`` seconds, so success needs it to be there at the episode's last step.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from fmu.errors import UserError
from fmu.files import TEMP_SUFFIX, atomic_write, check_no_link_inside, check_not_an_input, new_folder, write_csv
from fmu.parsing import float_flag, int_flag
from rlfd.config import MAX_TEST_EPISODES

TOP_SPEED = 0.25  # m/s: tau_u / d11 at full thrust, the hull's speed through the water
SPEEDS_PERCENT = (0.0, 5.0, 10.0, 20.0)  # of TOP_SPEED
DIRECTIONS = 8  # equally spaced from 0 deg
HEADING_TOLERANCE = math.radians(15.0)  # success's heading error
MAX_CELLS = MAX_TEST_EPISODES  # test episodes of one call: about 3 h on one core (SECONDS_PER_CELL)
SECONDS_PER_CELL = 0.1  # a 150-step episode on the fmu backend, measured on one core (the twin's is ~0.04 s)


@dataclass(frozen=True)
class Cell:
    run: str
    algo: str
    trained_disturbance: bool  # trained with a disturbance (config.json's disturbance)
    seed: int
    case: int
    speed_percent: float
    direction_deg: float
    feasible: bool
    success: bool
    berthed: bool
    final_position_error: float
    max_yaw_rate: float
    wind_speed: float = 0.0  # m/s, blowing towards direction_deg like the current
    trained_moored: bool = False  # trained on the mooring task (config.json's moor_at_berth)
    moored_test: bool = False  # tested on the mooring task (the lines hold the ship at its first berthed state)
    moored_at: float = math.nan  # the step the lines were made fast; nan: never (or not the mooring task)
    observes_drift: bool = False  # the controller observes the drift (config.json's observe_drift)
    expert_model: str = ""  # what MPBE planned with in training (config.json's model), "" for TD3
    governor_estimate: bool = False  # the test's rate governor added its one-step yaw-moment estimate
    start_X: float = math.nan  # the start pose of a pose grid (``--starts``; case 0), m, m, deg; nan: the case's
    start_Y: float = math.nan
    start_psi_deg: float = math.nan


def drift_bound(speed: float, direction: float, berth_heading: float) -> float:
    """The least ground drift (m/s) a current of ``speed`` towards ``direction`` (rad) leaves a steady
    ship whose heading is within the heading tolerance of ``berth_heading``.

    At zero yaw rate the sway equation (eq. 4, no sway force) damps the sway through the water to
    zero, so the ship's ground velocity is u_r (cos psi, sin psi) + V_c: the thrust cancels the
    current's component along the heading, and the component across it, V_c |sin(direction - psi)|,
    remains. Its least value over |psi - psi_F| <= 15 deg is V_c sin(max(0, alpha - 15 deg)), alpha
    the angle between the current and the berth axis (0 to 90 deg)."""
    alpha = math.asin(min(1.0, abs(math.sin(direction - berth_heading))))
    return speed * math.sin(max(0.0, alpha - HEADING_TOLERANCE))


def dwell_bound(speed: float, direction: float, berth_heading: float, zone_length: float, zone_width: float,
                samples: int = 301) -> float:
    """The longest time (s) a steady ship with its heading within the heading tolerance can stay in a
    berth zone ``zone_length`` along and ``zone_width`` across the berth axis under the current;
    infinite where it can keep station (``drift_bound`` zero).

    Its ground velocity is g = a e_psi + p n_psi: any speed a along the heading, and the current's
    fixed component p across it. It crosses the zone in min(L / |g_x|, W / |g_y|) in the zone's axes,
    so the bound is the largest 1 / max(|g_x| / L, |g_y| / W) over a (the best a makes the two terms
    equal or one of them zero) and over headings (sampled)."""
    if drift_bound(speed, direction, berth_heading) <= 1e-12:
        return math.inf
    current = direction - berth_heading  # in the zone's axes: x along the berth axis
    best = 0.0
    for k in range(samples):
        offset = HEADING_TOLERANCE * (2.0 * k / (samples - 1) - 1.0)  # heading minus the berth heading
        e = (math.cos(offset), math.sin(offset))
        n = (-e[1], e[0])
        p = speed * (math.cos(current) * n[0] + math.sin(current) * n[1])
        # g / (L, W) = c + a d; the least max(|.|, |.|) over a lies where a term is zero or both are equal
        c, d = (p * n[0] / zone_length, p * n[1] / zone_width), (e[0] / zone_length, e[1] / zone_width)
        candidates = [-c[i] / d[i] for i in (0, 1) if abs(d[i]) > 1e-15]
        candidates += [-(c[0] - sign * c[1]) / (d[0] - sign * d[1]) for sign in (1.0, -1.0)
                       if abs(d[0] - sign * d[1]) > 1e-15]
        rate = min(max(abs(c[0] + a * d[0]), abs(c[1] + a * d[1])) for a in candidates)
        best = max(best, 1.0 / rate)
    return best


def weather_spec(current_speed: float, direction_deg: float, wind_speed: float = 0.0) -> str:
    """The disturbance spec (JSON text) of a cell: a steady current, and with ``wind_speed`` > 0 a wind
    blowing the same way (docs/cosimulation.md, the disturbance spec)."""
    return json.dumps({"current": {"speed": current_speed, "direction_deg": direction_deg},
                       **({"wind": {"speed": wind_speed, "direction_deg": direction_deg}} if wind_speed > 0 else {})})


def cell_probe_parser(description: str, runs_help: str, out_required: bool = False) -> argparse.ArgumentParser:
    """The command line the cell probes of ``scripts/`` share: run directories, one current speed (%% of
    the top speed) from ``--directions`` equally spaced directions, and a CSV of the rows."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("runs", type=Path, nargs="+", help=runs_help)
    parser.add_argument("--speed", type=float_flag, default=10.0, help="current speed, %% of the top speed (default 10)")
    parser.add_argument("--directions", type=int_flag, default=DIRECTIONS, help=f"directions (default {DIRECTIONS})")
    parser.add_argument("--out", type=Path, required=out_required, default=None, help="CSV of the rows")
    return parser


def check_grid_size(cells: int, max_cells: int) -> None:
    """Refuse a grid of more than ``max_cells`` cells (one test episode each), naming its count and
    the time it would take at about ``SECONDS_PER_CELL``."""
    if cells > max_cells:
        hours = cells * SECONDS_PER_CELL / 3600
        raise UserError(f"{cells:,} {'cell' if cells == 1 else 'cells'} (runs x cases x speeds x directions, about "
                        f"{hours:,.1f} h at {SECONDS_PER_CELL:g} s each) {'is' if cells == 1 else 'are'} more than "
                        f"{max_cells:,}: test fewer, or raise it",
                        field="max_cells")


def load_runs(run_dirs: Sequence[str | Path]) -> list[tuple[Path, Any, Any]]:
    """(run directory, its TrainConfig, its final actor) of each run, all loaded before any cell runs;
    a UserError for a folder that is not a run directory."""
    from rlfd.runs.checkpoint import load_actor
    from rlfd.config import load_run_config

    runs = []
    for run_dir in map(Path, run_dirs):
        if not run_dir.is_dir():
            raise UserError(f"{run_dir}: no such run directory")
        cfg = load_run_config(run_dir)
        runs.append((run_dir, cfg, load_actor(run_dir, cfg)[0]))
    return runs


def evaluate_cells(run_dirs: Sequence[str | Path], cases: Sequence[int] = (1, 2, 3),
                   speeds_percent: Sequence[float] = SPEEDS_PERCENT, directions: int = DIRECTIONS,
                   progress: bool = True, own_case: bool = False, wind_speed: float = 0.0,
                   governor_estimate: bool | None = None, moor: bool | None = None,
                   max_cells: int = MAX_CELLS, starts: str | None = None) -> list[Cell]:
    """Every (run, case, speed, direction) cell: one deterministic test episode under a fixed current
    (plus a steady wind of ``wind_speed`` m/s towards the same direction). With ``own_case`` each
    run is tested from the case it was trained on only (per-case controllers); ``governor_estimate``
    and ``moor`` (the mooring task) replace the runs' own settings (``rlfd.envs.factory.make_env``).
    A grid of more than ``max_cells`` cells is refused before any runs, with its count and time. With
    ``starts`` (``berth eval --starts``'s N or pose file) the cells are poses x speeds x directions
    instead of cases: case 0, the pose in ``start_X``, ``start_Y``, ``start_psi_deg``."""
    import torch
    from tqdm import tqdm

    from fmu.task import SUCCESS_SPEED
    from rlfd.envs.factory import governor_estimate_of, make_env
    from rlfd.envs.episode import run_episode

    if directions < 1:
        raise UserError(f"must be >= 1, got {directions}", field="directions")
    if any(not (0 <= s <= 800) for s in speeds_percent):
        raise UserError("speeds must be in [0, 800] % of the top speed (at most 2 m/s)", field="speeds")
    if not (math.isfinite(wind_speed) and 0 <= wind_speed <= 30):
        raise UserError(f"must be in [0, 30] m/s, got {wind_speed:g}", field="wind")
    runs = load_runs(run_dirs)
    if own_case and starts is None:
        region = [str(run_dir) for run_dir, cfg, _ in runs if cfg.starts == "approach"]
        if region:  # its config's case is only where its evaluations would start without --starts
            raise UserError(f"{region[0]}: trained from its harbour's approach region, not from one case: test it "
                            "from --cases or from --starts poses", field="own_case")
    poses = None
    if starts is not None:
        from rlfd.evaluation.pose_test import pose_count, pose_set

        count = pose_count(starts)
        if count is not None:  # refused at once, before 100,000 poses are drawn (about 2 minutes)
            check_grid_size(len(run_dirs) * count * len(speeds_percent) * directions, max_cells)
        env = make_env(runs[0][1])
        poses, _ = pose_set(starts, env.harbor, env.hull)
        env.close()
    places = len(poses) if poses is not None else 1 if own_case else len(cases)
    check_grid_size(len(run_dirs) * places * len(speeds_percent) * directions, max_cells)
    estimates = {run_dir: governor_estimate_of(cfg, governor_estimate, str(run_dir))  # checked before the first cell
                 for run_dir, cfg, _ in runs}
    torch.set_num_threads(1)
    where = [(c, None) for c in cases] if poses is None else [(0, p) for p in poses]
    grid = [(r, c, p, s, k * 360.0 / directions) for r in runs
            for c, p in (((r[1].case, None),) if own_case and poses is None else where)
            for s in speeds_percent for k in range(directions)]
    cells = []
    for (run_dir, cfg, actor), case, pose, percent, direction in tqdm(grid, desc="robustness", disable=not progress):
        speed = TOP_SPEED * percent / 100.0
        spec = weather_spec(speed, direction, wind_speed)
        env = make_env(cfg, cfg.case if pose is not None else case, spec, governor_estimate=estimates[run_dir], moor=moor)
        psi_f = env.task.target[5]
        feasible = drift_bound(speed, math.radians(direction), psi_f) <= SUCCESS_SPEED
        episode = run_episode(env, actor, seed=cfg.seed + 1000, start_state=pose)
        env.close()
        at = {} if pose is None else {"start_X": float(pose[3]), "start_Y": float(pose[4]),
                                      "start_psi_deg": round(math.degrees(pose[5]), 6)}
        cells.append(Cell(str(run_dir), cfg.algo, cfg.disturbance is not None, cfg.seed, case, percent, direction,
                          feasible, episode.success, episode.berthed, episode.final_position_error,
                          float(episode.limits.get("max_yaw_rate", math.nan)), wind_speed,
                          trained_moored=cfg.moor_at_berth, moored_test=env.task.moor_at_berth,
                          moored_at=math.nan if episode.moored_at is None else float(episode.moored_at),
                          observes_drift=cfg.observe_drift, expert_model="" if cfg.algo == "td3" else cfg.model,
                          governor_estimate=estimates[run_dir], **at))
    return cells


def learner_label(cell: Cell) -> str:
    """``algo (how it was trained)``, then how it was tested: the mooring task, the governor's estimate."""
    trained = ("trained with disturbance" if cell.trained_disturbance else "still water") + (
        ", mooring" if cell.trained_moored else "") + (", drift observed" if cell.observes_drift else "") + (
        ", known model" if cell.expert_model == "known" else "") + (
        ", grey-box model" if cell.expert_model == "greybox" else "")
    return f"{cell.algo} ({trained})" + (", moored test" if cell.moored_test else "") + (
        ", governor's estimate" if cell.governor_estimate else "")


def summary(cells: Sequence[Cell]) -> list[dict[str, Any]]:
    """Per learner, wind and current speed: the success and berthed rates over the feasible cells
    (cases x directions) of each seed, averaged over seeds (each seed weighs the same), the success
    rate's spread over seeds and its 95 % interval (:func:`success_interval`: the pooled rate's, runs
    resampled), and the infeasible cells' count."""
    rows = []
    keys = sorted({(learner_label(c), c.wind_speed, c.speed_percent) for c in cells})
    for label, wind, percent in keys:
        group = [c for c in cells if learner_label(c) == label and c.speed_percent == percent and c.wind_speed == wind]
        feasible = [c for c in group if c.feasible]
        seeds = sorted({c.seed for c in feasible})
        per_seed, berthed = ([sum(getattr(c, key) for c in feasible if c.seed == s) / sum(c.seed == s for c in feasible)
                              for s in seeds] for key in ("success", "berthed"))
        mean = sum(per_seed) / len(per_seed) if per_seed else math.nan
        spread = (sum((p - mean) ** 2 for p in per_seed) / (len(per_seed) - 1)) ** 0.5 if len(per_seed) > 1 else 0.0
        rows.append({"learner": label, "speed_percent": percent, "wind_speed": wind, "cells": len(feasible),
                     "infeasible": len(group) - len(feasible), "seeds": len(seeds), "success_rate": mean,
                     "success_std_over_seeds": spread, "success_interval": success_interval(feasible)[1:],
                     "berthed_rate": sum(berthed) / len(berthed) if berthed else math.nan})
    return rows


def success_interval(cells: Sequence[Cell], level: float = 0.95, draws: int = 10_000,
                     seed: int = 0) -> tuple[float, float, float]:
    """(rate, low, high): the success rate over the feasible ``cells`` and its percentile bootstrap
    interval with whole runs resampled, because one run's cells share an actor and are not independent
    draws (a run: its directory; a run tested from several cases counts once per case)."""
    from collections import Counter

    from rlfd.evaluation.stats import runs_bootstrap

    feasible = [c for c in cells if c.feasible]
    if not feasible:
        return math.nan, math.nan, math.nan
    per_run, won = Counter((c.run, c.case) for c in feasible), Counter((c.run, c.case) for c in feasible if c.success)
    runs = sorted(per_run)
    return runs_bootstrap([won[r] for r in runs], [per_run[r] for r in runs], level, draws, seed)


def write_outputs(cells: Sequence[Cell], out: str | Path, draw: Callable[[Path], list[Path]] | None = None,
                  inputs: Sequence[str | Path] = ()) -> list[Path]:
    """cells.csv (every cell), summary.md (the table) and what ``draw(folder)`` writes into ``folder``
    (the CLI's polar plots, ``visualization.plots.write_polar_success`` on :func:`by_learner`: rlfd
    does not draw), all or none (docs/reliability.md): each is written whole into a staging folder
    inside ``out``, then renamed into it, none over one of the command's ``inputs`` (its pose file).
    On a failure (a full disk) ``out`` is as it was: earlier results kept, a folder this call created
    removed."""
    out = Path(out)
    check_no_link_inside(out, {cell.run for cell in cells}, field="out")  # RUN/x -> /elsewhere: not written through
    try:
        with new_folder(out):  # a folder made here goes again on a failure (fmu.files.new_folder)
            staging = Path(tempfile.mkdtemp(dir=out, prefix=".robustness.", suffix=TEMP_SUFFIX))
            try:
                staged = [write_csv(staging / "cells.csv", *cell_rows(cells)),
                          atomic_write(staging / "summary.md", "\n".join(summary_table(cells)) + "\n")]
                staged += draw(staging) if draw is not None else []
                for path in staged:
                    check_not_an_input(out / path.name, inputs, field="out")
                for path in staged:
                    os.replace(path, out / path.name)
                return [out / path.name for path in staged]
            finally:
                shutil.rmtree(staging, ignore_errors=True)
    except OSError as exc:
        raise UserError(f"{out}: cannot write the results ({exc.strerror or exc}); the folder is as it was",
                        field="out") from None


def summary_table(cells: Sequence[Cell]) -> list[str]:
    """:func:`summary` as markdown table lines (summary.md, docs/robustness.md)."""
    table = ["| learner | current (% of 0.25 m/s) | wind (m/s) | feasible cells | infeasible | seeds | success | ± over seeds "
             "| 95 % interval | berthed |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in summary(cells):
        low, high = row["success_interval"]
        interval = f"{low:.2f}-{high:.2f}" if math.isfinite(low) else "-"
        table.append(f"| {row['learner']} | {row['speed_percent']:g} | {row['wind_speed']:g} | {row['cells']} | {row['infeasible']} | {row['seeds']} "
                     f"| {row['success_rate']:.2f} | {row['success_std_over_seeds']:.2f} | {interval} | {row['berthed_rate']:.2f} |")
    return table


POSE_COLUMNS = ("start_X", "start_Y", "start_psi_deg")


def cell_rows(cells: Sequence[Cell]) -> tuple[list[dict[str, Any]], list[str]]:
    """(rows, header) of cells.csv: the pose columns only for a pose grid, so a case grid's file is as before."""
    names = list(Cell.__dataclass_fields__)
    if not any(math.isfinite(c.start_X) for c in cells):
        names = [n for n in names if n not in POSE_COLUMNS]
    return [{n: getattr(c, n) for n in names} for c in cells], names


def read_cells(path: str | Path) -> list[Cell]:
    """The cells of a ``cells.csv`` written by :func:`write_outputs`."""
    flag = lambda v: v == "True"  # noqa: E731
    kinds = {"seed": int, "case": int, "trained_disturbance": flag, "feasible": flag, "success": flag, "berthed": flag,
             "trained_moored": flag, "moored_test": flag, "observes_drift": flag, "run": str, "algo": str,
             "expert_model": str, "governor_estimate": flag}
    with Path(path).open(newline="") as handle:
        return [Cell(**{k: kinds.get(k, float)(v) for k, v in row.items()}) for row in csv.DictReader(handle)]


def by_learner(cells: Sequence[Cell]) -> dict[str, tuple[str, list[dict[str, Any]]]]:
    """label -> (file stem, its cells as dicts) for the polar plots."""
    groups = {}
    for label in sorted({learner_label(c) for c in cells}):
        stem = "polar_" + label.replace(" ", "_").replace("(", "").replace(")", "").replace(",", "").replace("'", "")
        groups[label] = (stem, [asdict(c) for c in cells if learner_label(c) == label])
    return groups
