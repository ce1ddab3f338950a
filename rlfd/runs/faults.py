"""One documented fault-injection hook for the reliability tests (docs/reliability.md).

``USV_BERTHING_FAULT=POINT=N`` makes the process kill itself with SIGKILL, as ``kill -9`` would,
the N-th time (counted from 1, in this process) that it passes ``POINT``:

- ``step``: after an environment step of training (N counts steps of this process);
- ``checkpoint``: in the middle of writing ``checkpoints/last.pt``, after the temporary file holds
  the checkpoint and before it is synced and renamed over the old one.

Unset (the normal case), :func:`fault_point` costs one dictionary lookup.
"""

from __future__ import annotations

import os
import signal

ENV_VAR = "USV_BERTHING_FAULT"
POINTS = ("step", "checkpoint")
_passed: dict[str, int] = {}


def _armed() -> tuple[str, int] | None:
    spec = os.environ.get(ENV_VAR)
    if not spec:
        return None
    point, _, count = spec.partition("=")
    if point not in POINTS or not count.isdigit() or int(count) < 1:
        raise ValueError(f"{ENV_VAR}={spec!r}: expected POINT=N with POINT one of {', '.join(POINTS)} and N >= 1")
    return point, int(count)


def fault_point(point: str) -> None:
    """Count a pass through ``point``; SIGKILL this process if the hook is armed for this pass."""
    armed = _armed()
    if armed is None or armed[0] != point:
        return
    _passed[point] = _passed.get(point, 0) + 1
    if _passed[point] == armed[1]:
        os.kill(os.getpid(), signal.SIGKILL)
