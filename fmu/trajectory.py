"""Trajectory files (docs/conventions.md §6): a CSV of signals, one row per communication point, and a JSON sidecar.

The CSV starts with the columns ``time,u,v,r,X,Y,psi,tau_u,tau_r,contact,clearance``; more may follow.
Row k holds the state at time t_k and the action applied from t_k. The sidecar ``NAME.json`` beside
``NAME.csv`` carries the harbor (inline), hull, step size, case, controller provenance and outcome.
One format serves ``berth simulate``, ``berth eval``, ``berth view`` and ``berth plot``.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fmu.errors import UserError, counted
from fmu.files import atomic_outputs, check_not_an_input, read_json, read_text

TRAJECTORY_COLUMNS: tuple[str, ...] = (
    "time", "u", "v", "r", "X", "Y", "psi", "tau_u", "tau_r", "contact", "clearance",
)
POSE_COLUMNS: tuple[str, ...] = ("X", "Y", "psi")
SIDECAR_FORMAT = "usv-berthing-trajectory"
SIDECAR_VERSION = 1


@dataclass
class Trajectory:
    """A trajectory read back: columns by name (float arrays of equal length) and the sidecar dict."""

    path: Path
    columns: dict[str, np.ndarray]
    sidecar: dict[str, Any]

    def __len__(self) -> int:
        return len(self.columns["time"])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


def sidecar_path(csv_path: str | os.PathLike) -> Path:
    """``runs/a.csv`` -> ``runs/a.json``."""
    return Path(csv_path).with_suffix(".json")


def _nulls_for_nonfinite(value: Any) -> Any:
    """JSON has no NaN or infinity: such numbers are stored as null (the readers refuse NaN)."""
    if isinstance(value, float) or isinstance(value, np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: _nulls_for_nonfinite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_nulls_for_nonfinite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _nulls_for_nonfinite(value.tolist())
    return value


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _measure(value: Any, unit: str) -> str:
    return f"{value:.3f} {unit}" if isinstance(value, (int, float)) and math.isfinite(value) else "n/a"


def outcome_line(outcome: Mapping[str, Any]) -> str:
    """The one-line verdict of a run (a sidecar's ``outcome``), worded as examples/demo.py prints it:
    berthed or not after how many steps, why a run stopped early, the final errors and the operating
    limits (docs/conventions.md §2)."""
    steps = counted(outcome.get("steps"), "step")
    reason = outcome.get("reason") or outcome.get("terminated_reason")
    if "berthed" not in outcome:  # no harbour layer: no task to judge by
        return f"ran {steps}" + (f" ({reason})" if reason else "") + "; no harbour layer, so no berthing verdict"
    errors = (f"final position error {_measure(outcome.get('final_position_error'), 'm')}, heading error "
              f"{_measure(outcome.get('final_heading_error'), 'rad')}, speed {_measure(outcome.get('final_speed'), 'm/s')}")
    if not outcome["berthed"]:
        why = f" ({reason})" if reason and reason != "truncated" else ""
        return f"did NOT berth after {steps}{why}; {errors}"
    if outcome.get("success"):
        return f"berthed after {steps}; {errors}; within the operating limits"
    return (f"berthed after {steps}; {errors}; but broke the operating limits at "
            f"{counted(outcome.get('limit_violations'), 'step')} (max yaw rate {_measure(outcome.get('max_yaw_rate'), 'deg/s')})")


def is_sidecar(data: Any) -> bool:
    """Whether ``data`` (a JSON file read) is a trajectory sidecar: an object of this format."""
    return isinstance(data, dict) and data.get("format") == SIDECAR_FORMAT


def _check_replaceable_sidecar(sidecar_file: Path, path: Path, field: str) -> None:
    """Refuse a ``sidecar_file`` that exists and is not a trajectory sidecar: the trajectory ``path`` is
    the user's to replace, its sidecar beside it is only ours (``--out slip.csv`` replaced the harbour
    ``slip.json``); an earlier trajectory's sidecar is replaced."""
    if not os.path.lexists(sidecar_file):
        return
    try:
        ours = is_sidecar(read_json(sidecar_file, "trajectory sidecar"))
    except UserError:  # not JSON, not UTF-8, too big, unreadable: not one of ours either
        ours = False
    if not ours:
        raise UserError(f"{path}: its sidecar {sidecar_file} would replace a file that is not a trajectory sidecar: "
                        "choose another name", field=field)


def check_trajectory_path(path: str | os.PathLike, inputs: Iterable[str | os.PathLike | None] = (),
                          field: str = "out") -> Path:
    """Refuse an output path whose CSV or sidecar could not be written as two files, would replace one of
    the command's ``inputs`` (its actions, harbour ...) or a file that is not a trajectory's sidecar; returns
    the sidecar's path. Callers check before a long simulation, so that a bad ``--out`` costs nothing;
    ``field`` is the flag the message names."""
    path = Path(path)
    if path.name in ("", ".."):  # ".", "/", "..": a folder, and no name for a sidecar
        raise UserError(f"{path}: is a directory, expected a trajectory file (NAME.csv)", field=field)
    sidecar_file = sidecar_path(path)
    sources = [source for source in inputs if source is not None]
    for target in (path, sidecar_file):
        check_not_an_input(target, sources, field=field)
    if path.suffix.lower() != ".csv":  # the sidecar is NAME.json: z.txt would write z.json, another run's sidecar
        raise UserError(f"{path}: a trajectory file ends in .csv (its sidecar NAME.json is written beside it; "
                        f"use {path.stem}.csv)")
    for target in (path, sidecar_file):
        if target.is_dir():
            raise UserError(f"{target}: is a directory (the trajectory needs {path.name} and {sidecar_file.name})")
    if path.parent.exists() and not path.parent.is_dir():
        raise UserError(f"{path}: {path.parent} is not a directory")
    _check_replaceable_sidecar(sidecar_file, path, field)
    return sidecar_file


def write_trajectory(path: str | os.PathLike, columns: Mapping[str, Any], sidecar: Mapping[str, Any],
                     stage: Callable[[str | os.PathLike], Path] | None = None) -> Path:
    """Write ``path`` (CSV) and its sidecar; returns the CSV path. Both writes are atomic; with
    ``stage`` (an enclosing ``fmu.files.atomic_outputs`` group's) they join that group instead, and
    reach their names with the rest of it.

    ``columns`` must hold every name of TRAJECTORY_COLUMNS (in any order; they are written first,
    in the contract's order) and may hold more, all of one length.
    """
    path = Path(path)
    missing = [name for name in TRAJECTORY_COLUMNS if name not in columns]
    assert not missing, f"trajectory is missing columns {missing}"
    names = list(TRAJECTORY_COLUMNS) + [name for name in columns if name not in TRAJECTORY_COLUMNS]
    data = [np.asarray(columns[name], dtype=float).reshape(-1) for name in names]
    lengths = {len(col) for col in data}
    assert len(lengths) == 1, f"trajectory columns differ in length: {sorted(lengths)}"
    sidecar_file = check_trajectory_path(path)
    if not path.parent.exists():
        try:
            path.parent.mkdir(parents=True)
        except OSError as exc:
            raise UserError(f"{path}: cannot create the output folder ({exc.strerror})") from None
    lines = [",".join(names)]
    lines += [",".join(repr(float(x)) for x in row) for row in zip(*data)]
    meta = {"format": SIDECAR_FORMAT, "version": SIDECAR_VERSION, "csv": path.name, **dict(sidecar)}
    meta_text = json.dumps(_nulls_for_nonfinite(meta), indent=2, default=_json_default, allow_nan=False) + "\n"
    try:  # both files or neither: the renames come after both temporaries are complete and synced
        with atomic_outputs() if stage is None else contextlib.nullcontext(stage) as staged:
            staged(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
            staged(sidecar_file).write_text(meta_text, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{path}: cannot write the trajectory ({exc.strerror})") from None
    return path


def read_trajectory(path: str | os.PathLike, require_sidecar: bool = True) -> Trajectory:
    """Read a trajectory CSV and its sidecar, refusing files the viewer or plots would misdraw."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such trajectory file")
    try:
        rows = list(csv.reader(read_text(path, "trajectory file").splitlines()))
    except csv.Error as exc:
        raise UserError(f"{path}: cannot read the trajectory ({exc})") from None
    if not rows:
        raise UserError(f"{path}: empty file, expected a header {','.join(TRAJECTORY_COLUMNS)}")
    header = [name.strip() for name in rows[0]]
    missing = [name for name in TRAJECTORY_COLUMNS if name not in header]
    if missing:
        raise UserError(f"{path}: missing column(s) {', '.join(missing)}")
    body = [row for row in rows[1:] if row]
    if not body:
        raise UserError(f"{path}: no rows after the header")
    try:
        table = np.array([[float(x) for x in row] for row in body], dtype=float)
    except ValueError as exc:
        raise UserError(f"{path}: a value is not a number ({exc})") from None
    if table.ndim != 2 or table.shape[1] != len(header):
        raise UserError(f"{path}: rows do not all have {len(header)} values")
    columns = {name: table[:, i] for i, name in enumerate(header)}
    for name in POSE_COLUMNS + ("time",):
        bad = np.flatnonzero(~np.isfinite(columns[name]))
        if bad.size:
            raise UserError(f"{path}: column {name} is not finite at row {int(bad[0]) + 1}")
    sidecar: dict[str, Any] = {}
    meta_path = sidecar_path(path)
    if meta_path.is_file():
        sidecar = read_json(meta_path, "trajectory sidecar")
        if not is_sidecar(sidecar):
            raise UserError(f"{meta_path}: not a usv-berthing trajectory sidecar (format must be {SIDECAR_FORMAT!r})")
    elif require_sidecar:
        raise UserError(f"{path}: its sidecar {meta_path.name} is missing")
    return Trajectory(path=path, columns=columns, sidecar=sidecar)


def finite_or_none(value: float) -> float | None:
    """JSON has no NaN: store non-finite numbers as null."""
    return value if math.isfinite(value) else None
