"""Finding what to draw: trajectory files given directly or inside run directories, and training metrics.

A run directory (docs/conventions.md §6) holds ``config.json``, ``metrics.csv`` and ``eval/`` with the
trajectories ``berth eval --traj-out`` wrote (CSV + JSON sidecar pairs).
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fmu.errors import UserError
from fmu.files import read_json
from fmu.trajectory import Trajectory, is_sidecar, read_trajectory, sidecar_path

METRICS_COLUMNS: tuple[str, ...] = ("episode", "steps", "return", "success", "final_distance", "lambda", "wall_time")
PLOT_LIMIT = 1e12  # largest magnitude of a number drawn (docs/reliability.md); NaN and infinity are gaps
DRAWN_COLUMNS: tuple[str, ...] = ("time", "u", "v", "r", "X", "Y", "psi", "tau_u", "tau_r")  # what the viewer and plots draw


def invalid_text(value: Any, where: str) -> str | None:
    """The element (``where.harbor.name``) of the first string, key or value, in parsed JSON that
    is not valid Unicode (a lone surrogate, written ``\\udc80``: no text can be drawn or written
    with it), or None."""
    try:
        json.dumps(value, ensure_ascii=False).encode("utf-8")  # the fast path: all valid
        return None
    except UnicodeEncodeError:
        pass
    if isinstance(value, str):
        return where
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        if isinstance(key, str) and invalid_text(key, where):
            return f"{where}.{key!r}".lstrip(".")
        element = f"{where}[{key}]" if isinstance(key, int) else f"{where}.{key}".lstrip(".")
        found = invalid_text(item, element)
        if found:
            return found
    return None


def check_text(value: Any, source: str) -> None:
    """UserError ``source: ELEMENT: ...`` if parsed JSON holds a string that is not valid Unicode."""
    element = invalid_text(value, "")
    if element is not None:
        raise UserError(f"{source}: {element or 'the value'}: is not valid Unicode (a lone surrogate)")


def check_plottable(values: np.ndarray, source: str, column: str) -> None:
    """UserError naming ``source``, column and row of a finite number beyond :data:`PLOT_LIMIT`."""
    big = np.flatnonzero(np.isfinite(values) & (np.abs(values) > PLOT_LIMIT))
    if big.size:
        row = int(big[0])
        raise UserError(f"{source}: column {column} at row {row + 1}: {float(values[row])!r} is beyond the plotting limit "
                        f"of {PLOT_LIMIT:g} in magnitude")


def read_drawable(path: str | os.PathLike) -> Trajectory:
    """``read_trajectory`` for the viewer, the video and the plots alike: the sidecar's texts (drawn
    too) valid Unicode, every drawn number (:data:`DRAWN_COLUMNS`) within :data:`PLOT_LIMIT`, and the
    time increasing from row to row (one row per communication point: a video of a time that jumps
    back had no frames, docs/reliability.md)."""
    traj = read_trajectory(path)
    check_text(traj.sidecar, str(sidecar_path(traj.path)))
    for name in DRAWN_COLUMNS:
        check_plottable(traj[name], str(traj.path), name)
    back = np.flatnonzero(np.diff(traj["time"]) <= 0)
    if back.size:
        row = int(back[0]) + 2
        raise UserError(f"{traj.path}: column time at row {row}: {float(traj['time'][row - 1])!r} does not come after "
                        f"{float(traj['time'][row - 2])!r} (the time must increase from row to row)")
    return traj


def input_files(trajectories: Iterable[Trajectory], runs: Iterable["Run"] = ()) -> list[Path]:
    """The files a drawing command read: each trajectory's CSV and sidecar, each run's metrics.csv
    and config.json (its outputs must not replace them: ``visualization.output.write_files``)."""
    files = [p for t in trajectories for p in (t.path, sidecar_path(t.path))]
    return files + [r.path / name for r in runs for name in ("metrics.csv", "config.json")]


def trajectories_in(directory: Path) -> list[Path]:
    """Trajectory CSVs (those with a sidecar) in a run directory's eval/ folder, or in the folder itself."""
    for folder in (directory / "eval", directory):
        if folder.is_dir():
            found = sorted(p for p in folder.glob("*.csv") if p.name != "metrics.csv" and sidecar_path(p).is_file())
            if found:
                return found
    return []


def check_not_json_results(path: Path) -> None:
    """Refuse a JSON file of ours given as a trajectory (it was read as a CSV: ``missing column(s) time, u,
    ...``): a pose test's (``berth eval --starts``), whose success map the test itself draws, or a
    trajectory's sidecar, whose CSV is the trajectory."""
    if path.suffix.lower() != ".json" or not path.is_file():
        return
    try:
        data = read_json(path, "JSON file")
    except UserError:
        return  # not JSON of ours: read as a trajectory, which says what it lacks
    if isinstance(data, dict) and {"poses", "success_rate", "results"} <= data.keys():
        raise UserError(f"{path}: a pose test (berth eval --starts), not a trajectory; its success map is drawn as the "
                        "test runs: `berth eval RUN --starts N --map map.png` (NMPC: `berth nmpc --starts N --map "
                        "map.png`; docs/training.md)")
    if is_sidecar(data):
        raise UserError(f"{path}: a trajectory's sidecar, not a trajectory: give its CSV, {path.with_suffix('.csv')}")


def resolve_inputs(inputs: Iterable[str | os.PathLike], with_runs: bool = False) -> tuple[list["Run"], list[Path]]:
    """Split CSV paths and run directories into (runs read from metrics.csv, trajectory files).

    Without ``with_runs`` every directory must hold trajectories; with it, metrics.csv is enough.
    """
    runs: list[Run] = []
    paths: list[Path] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = trajectories_in(path)
            has_metrics = with_runs and (path / "metrics.csv").is_file()
            if has_metrics:
                runs.append(read_run(path))
            if not found and not has_metrics:
                what = "neither metrics.csv nor trajectories" if with_runs else "no trajectories"
                raise UserError(f"{path}: {what} in {path / 'eval'} (write them with `berth eval {path} --traj-out {path / 'eval'}`)")
            paths.extend(found)
        elif path.exists():
            check_not_json_results(path)
            paths.append(path)
        else:
            raise UserError(f"{path}: no such trajectory file or run directory")
    if not runs and not paths:
        raise UserError("no trajectory or run directory given")
    return runs, paths


def resolve_trajectory_paths(inputs: Iterable[str | os.PathLike]) -> list[Path]:
    """Trajectory files from a mix of CSV paths and run directories; a directory without any is a UserError."""
    return resolve_inputs(inputs)[1]


def load_trajectories(inputs: Iterable[str | os.PathLike]) -> list[Trajectory]:
    return [read_drawable(p) for p in resolve_trajectory_paths(inputs)]


@dataclass
class Run:
    """A training run: its directory, config.json and metrics.csv columns (floats; NaN where empty)."""

    path: Path
    config: dict[str, Any]
    metrics: dict[str, np.ndarray]

    @property
    def algo(self) -> str:
        return str(self.config.get("algo", "unknown"))

    @property
    def case(self) -> str:
        return str(self.config.get("case", "?"))

    @property
    def seed(self) -> str:
        return str(self.config.get("seed", "?"))

    @property
    def starts(self) -> str:
        """Where its episodes started: ``case N``, or ``the approach region`` (``berth train --starts approach``)."""
        return "the approach region" if self.config.get("starts") == "approach" else f"case {self.case}"


def _float(text: str) -> float:
    text = text.strip()
    if text == "" or text.lower() in ("none", "null", "nan"):
        return math.nan
    if text.lower() in ("true", "false"):
        return float(text.lower() == "true")
    return float(text)


def read_run(directory: str | os.PathLike) -> Run:
    """Read config.json and metrics.csv of a run directory, refusing a wrong header."""
    directory = Path(directory)
    if not directory.is_dir():
        raise UserError(f"{directory}: no such run directory")
    config = read_config(directory)
    metrics_file = directory / "metrics.csv"
    if not metrics_file.is_file():
        raise UserError(f"{metrics_file}: missing (is {directory} a run directory written by `berth train`?)")
    try:
        with metrics_file.open(newline="") as handle:
            rows = [row for row in csv.reader(handle) if row]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"{metrics_file}: cannot read ({exc})") from None
    if not rows or tuple(name.strip() for name in rows[0]) != METRICS_COLUMNS:
        raise UserError(f"{metrics_file}: header must be exactly {','.join(METRICS_COLUMNS)}")
    try:
        table = np.array([[_float(x) for x in row] for row in rows[1:]], dtype=float).reshape(-1, len(METRICS_COLUMNS))
    except ValueError as exc:
        raise UserError(f"{metrics_file}: a value is not a number or rows differ in length ({exc})") from None
    metrics = {name: table[:, i] for i, name in enumerate(METRICS_COLUMNS)}
    for name, values in metrics.items():
        check_plottable(values, str(metrics_file), name)
    return Run(path=directory, config=config, metrics=metrics)


def read_config(directory: Path) -> dict[str, Any]:
    """A run directory's config.json as a dict ({} when there is none); a damaged one is a UserError naming it."""
    config_file = directory / "config.json"
    if not config_file.is_file():
        return {}
    config = read_json(config_file, "run configuration", max_bytes=1024 * 1024)
    if not isinstance(config, dict):
        raise UserError(f"{config_file}: must hold a JSON object")
    check_text(config, str(config_file))
    return config


# What a run's settings are for grouping and labels: config.json less its bookkeeping. A config.json
# written before limit handling existed means "none" (rlfd.config.LEGACY_DEFAULTS, docs/training.md).
BOOKKEEPING = frozenset({"seed", "eval_every", "eval_episodes", "checkpoint_every", "harbor_sha256"})  # (the last: rlfd.config.HARBOR_DIGEST, a record)
LEGACY_SETTINGS: dict[str, Any] = {"limit_handling": "none"}


def run_settings(config: dict[str, Any]) -> dict[str, Any]:
    """The settings that make runs comparable: every config key but the seed and the bookkeeping."""
    return {key: value for key, value in {**LEGACY_SETTINGS, **config}.items() if key not in BOOKKEEPING}


def settings_agree(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Two runs' settings agree on every key both record (a key only one records is unknown to the other)."""
    return all(a[key] == b[key] for key in a.keys() & b.keys())


def differing_settings(settings: list[dict[str, Any]]) -> list[str]:
    """The keys, in first-seen order, whose recorded values are not all the same."""
    keys = list(dict.fromkeys(key for one in settings for key in one))
    return [key for key in keys if len({json.dumps(one[key], sort_keys=True) for one in settings if key in one}) > 1]


def group_runs(runs: Iterable[Run]) -> list[list[Run]]:
    """Runs that differ only in their seed (and bookkeeping: :func:`run_settings`) grouped
    together, in first-seen order: a governed and an ungoverned run, or two MPBE horizons, stay apart."""
    groups: list[list[Run]] = []
    for run in runs:
        mine = run_settings(run.config)
        for group in groups:
            if settings_agree(run_settings(group[0].config), mine):
                group.append(run)
                break
        else:
            groups.append([run])
    return groups


def group_labels(groups: list[list[Run]]) -> list[str]:
    """``algo, case N`` (``algo, the approach region``) of each group, with the settings that tell it from the
    other groups of the same algo and case (``limit_handling governor, horizon 10``), and the seed count."""
    labels = []
    for group in groups:
        head = group[0]
        alike = [run_settings(g[0].config) for g in groups if (g[0].algo, g[0].case) == (head.algo, head.case)]
        mine = run_settings(head.config)
        parts = [f"{head.algo}, {head.starts}"]
        parts += [f"{key} {_shown(mine[key])}" for key in differing_settings(alike) if key in mine and key != "starts"]
        seeds = len(group)
        labels.append(f"{', '.join(parts)} ({seeds} seed{'s' if seeds > 1 else ''})")
    return labels


def config_of_trajectory(path: Path) -> dict[str, Any]:
    """The config.json of the run a trajectory file lies in (``RUN/eval/x.csv`` or ``RUN/x.csv``), or {}."""
    for folder in ((path.parent.parent,) if path.parent.name == "eval" else ()) + (path.parent,):
        if (folder / "metrics.csv").is_file():
            return read_config(folder)
    return {}


def _shown(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value)
