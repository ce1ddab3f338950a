"""The recorder: one row of signals per communication point, preallocated, returned as a :class:`Recording`.

Row k holds t_k and the recorded signals as evaluated at t_k, with the externals applied from t_k
(docs/cosimulation.md, "Step order", 2). The stepper writes each row once, before the point's
``do_step``; the current point, evaluated but not yet stepped from, is appended when a
:class:`Recording` is taken.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass
class Recording:
    """Signals per communication point: ``columns['time']`` then ``"component.variable"`` columns.

    ``status`` is ``"completed"`` (ran to the stop time), ``"stopped"`` (a stop signal or a step hook
    stopped the run; ``reason`` says which and when; its row is the last), ``"error"`` (a model error;
    ``reason`` is the message; rows up to the last complete communication point) or ``"running"``.
    """

    columns: dict[str, np.ndarray]
    step_size: float
    status: str = "running"
    reason: str = ""

    def __len__(self) -> int:
        return len(self.columns["time"])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


class Recorder:
    """Rows of ``[time, signals[index]...]``; ``names`` are the columns after ``time``.

    A recorder without columns records nothing (its recordings hold an empty ``time`` column).
    """

    def __init__(self, index: Sequence[int], names: Sequence[str], step_size: float) -> None:
        self.index = np.asarray(index, dtype=np.intp)
        self.names = tuple(names)
        self.step_size = float(step_size)
        self.active = bool(self.names)
        self._times = np.zeros(0)
        self._values = np.zeros((0, len(self.index)))
        self._capacity = 0
        self.count = 0  # rows written

    def clear(self) -> None:
        """Forget the rows (the buffers stay allocated)."""
        self.count = 0

    def reserve(self, rows: int) -> None:
        """Room for ``rows`` rows in all, so writing them allocates nothing."""
        if rows > self._capacity and self.active:
            self._grow(rows)

    def _grow(self, rows: int) -> None:
        times, values = np.zeros(rows), np.zeros((rows, len(self.index)))
        times[: self._capacity] = self._times
        values[: self._capacity] = self._values
        self._times, self._values, self._capacity = times, values, rows

    def write(self, k: int, time: float, signals: np.ndarray) -> None:
        """Row ``k``: ``time`` and the recorded signals (rows after ``k`` are dropped)."""
        if k >= self._capacity:
            self._grow(max(2 * self._capacity, 64))
        self._times[k] = time
        np.take(signals, self.index, out=self._values[k])
        self.count = k + 1

    def recording(self, status: str = "running", reason: str = "", current: tuple[float, np.ndarray] | None = None) -> Recording:
        """A copy of the rows, plus ``current`` = (time, signals) as a last row when given."""
        n = self.count
        times, values = self._times[:n], self._values[:n]
        if current is not None and self.active:
            times = np.append(times, current[0])
            values = np.vstack([values, np.take(current[1], self.index)[None, :]])
        columns = {"time": times.copy()}
        for j, name in enumerate(self.names):
            columns[name] = values[:, j].copy()
        return Recording(columns, self.step_size, status, reason)
