"""One documented fault-injection hook for the reliability tests (docs/reliability.md).

``USV_BERTHING_FAULT=POINT=N`` makes the process kill itself with SIGKILL, as ``kill -9`` would,
the N-th time (counted from 1, in this process) that it passes ``POINT``:

- ``step``: after an environment step of training (N counts steps of this process);
- ``checkpoint``: in the middle of writing ``checkpoints/last.pt``, after the temporary file holds
  the checkpoint and before it is synced and renamed over the old one.

Unset (the normal case), :func:`fault_point` costs one dictionary lookup. Set to anything but
``POINT=N`` it is a UserError naming the variable, which ``berth train`` reports before it writes anything
(:func:`check_fault_hook`).
"""

from __future__ import annotations

import os
import re
import signal

from fmu.errors import UserError

ENV_VAR = "USV_BERTHING_FAULT"
POINTS = ("step", "checkpoint")
_passed: dict[str, int] = {}


def _armed() -> tuple[str, int] | None:
    spec = os.environ.get(ENV_VAR)
    if not spec:
        return None
    point, _, count = spec.partition("=")
    if point not in POINTS or not re.fullmatch(r"[1-9][0-9]{0,999}", count):  # (a huge N is never reached)
        raise UserError(f"{ENV_VAR}={spec[:40]!r}: expected POINT=N with POINT one of {', '.join(POINTS)} and N "
                        "a whole number >= 1 (a test hook of docs/reliability.md; unset it)")
    return point, int(count)


def check_fault_hook() -> None:
    """UserError when ``USV_BERTHING_FAULT`` is set to anything but ``POINT=N`` (called before a run writes)."""
    _armed()


def fault_point(point: str) -> None:
    """Count a pass through ``point``; SIGKILL this process if the hook is armed for this pass."""
    armed = _armed()
    if armed is None or armed[0] != point:
        return
    _passed[point] = _passed.get(point, 0) + 1
    if _passed[point] == armed[1]:
        os.kill(os.getpid(), signal.SIGKILL)
