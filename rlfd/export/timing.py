"""The compute of an exported controller: microseconds per FMU doStep, as a master pays it."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np


def fmu_step_us(controller: Path, steps: int = 20000) -> float:
    """Microseconds per doStep of an exported controller FMU (inputs set, step, outputs read; best of 3)."""
    from fmu.fmi.instance import FMU
    from fmu.fmi.runtime import FMUInstance
    from fmu.vessel import START_CASES, STATE_NAMES

    fmu = FMU(controller)
    inst = FMUInstance(fmu, "timing", inputs=STATE_NAMES, outputs=("tau_u", "tau_r"))
    inst.setup(0.0)
    state = np.asarray(START_CASES[1], dtype=float)
    best, t = math.inf, 0.0
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(steps):
            inst.set_inputs(state)
            inst.do_step(t, 1.0)
            inst.get_outputs()
            t += 1.0
        best = min(best, (time.perf_counter() - start) / steps * 1e6)
    inst.free()
    return best
