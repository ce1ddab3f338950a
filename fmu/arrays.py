"""Numbers handed in from Python (actions, observations, states, disturbances) checked once: real numbers,
of the expected shape, finite; anything else is one :class:`fmu.errors.UserError` whose message starts with
the argument's name (docs/reliability.md, "The Python API and the gymnasium env").

``np.asarray(value, dtype=float)`` alone takes too much: it drops the imaginary part of a complex array
(a ``ComplexWarning`` at most), reads strings as numbers and turns ``None`` into NaN.
"""

from __future__ import annotations

import reprlib
from typing import Any

import numpy as np

from fmu.errors import UserError

REAL_KINDS = "biuf"  # numpy's kinds of real numbers: bool, signed and unsigned integers, floating point


def shown(value: Any) -> str:
    """``value`` for a message, cut short (a list of a million numbers is not spelled out)."""
    return reprlib.repr(value)


def real_array(value: Any, name: str, dtype: Any = float) -> np.ndarray:
    """``value`` (an array, a list, a torch tensor, a number ...) as an array of ``dtype``, converted as
    ``np.asarray(value, dtype=dtype)`` converts it; a UserError naming ``name`` when it is not real numbers
    (complex, strings, None, other objects, a ragged list)."""
    try:
        arr = np.asarray(value)
        if arr.dtype == object:  # Python numbers of several kinds, or something that is not a number
            arr = np.asarray(arr.tolist())
    except (TypeError, ValueError):  # a ragged list
        arr = None
    if arr is None or arr.dtype.kind not in REAL_KINDS:
        kind = "not numbers" if arr is None else f"{arr.dtype} values"
        raise UserError(f"{name} must be real numbers, got {kind}: {shown(value)}")
    return arr.astype(dtype, copy=False)


def finite_array(value: Any, name: str, shape: tuple[int, ...], broadcast: bool = False) -> np.ndarray:
    """``value`` as float64 numbers of ``shape``, every one finite: its numbers in order (any nesting), or
    with ``broadcast`` numpy's broadcast of it to ``shape`` (one row for every row, one number for all of a
    single row: a read-only view); else a UserError naming ``name``."""
    arr = real_array(value, name)
    try:
        arr = np.broadcast_to(arr, shape) if broadcast else arr.reshape(shape)
    except ValueError:  # another number of numbers
        arr = None
    if arr is None or not np.all(np.isfinite(arr)):
        want = f"{shape[0]} finite numbers" if len(shape) == 1 else f"finite numbers of shape {shape}"
        if broadcast:
            want += f" (or {shape[-1]} for every row)" if len(shape) > 1 else " (or one for all)"
        raise UserError(f"{name} must be {want}, got {shown(value)}")
    return arr
