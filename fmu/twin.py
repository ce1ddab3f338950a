"""Numpy twin of the vessel FMU: the same equations, for one state or a batch.

The functions work on numpy arrays and, unchanged, on torch tensors (MPBE's known model), because
they only use operations both libraries name alike. Shapes: state (..., 6), action (..., 2),
disturbance (..., 3) or None.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from fmu.vessel import EULER, PAPER_VESSEL, RK4, VesselParams

Array = Any  # numpy.ndarray or torch.Tensor


def array_module(x: Array) -> Any:
    """numpy for numpy input, torch for tensors (without importing torch here)."""
    if isinstance(x, np.ndarray) or np.isscalar(x):
        return np
    return sys.modules["torch"]


def derivatives(
    state: Array, action: Array, params: VesselParams = PAPER_VESSEL, disturbance: Array | None = None
) -> Array:
    """Right-hand side of the continuous model, eq. (1)-(4)."""
    xp = array_module(state)
    u, v, r, psi = state[..., 0], state[..., 1], state[..., 2], state[..., 5]
    tau_u, tau_r = action[..., 0], action[..., 1]
    if disturbance is None:
        d_u = d_v = d_r = 0.0
    else:
        d_u, d_v, d_r = disturbance[..., 0], disturbance[..., 1], disturbance[..., 2]
    p = params
    c, s = xp.cos(psi), xp.sin(psi)
    return xp.stack(
        [
            (p.m22 * v * r - p.d11 * u + tau_u + d_u) / p.m11,  # eq. (3), (4): surge
            (-p.m11 * u * r - p.d22 * v + d_v) / p.m22,  # sway
            ((p.m11 - p.m22) * u * v - p.d33 * r + tau_r + d_r) / p.m33,  # yaw
            c * u - s * v,  # eq. (1), (2)
            s * u + c * v,
            r,
        ],
        -1,
    )


def integrate(
    state: Array,
    action: Array,
    dt: float = 1.0,
    h: float = 1.0,
    integrator: int = EULER,
    params: VesselParams = PAPER_VESSEL,
    disturbance: Array | None = None,
) -> Array:
    """Advance by ``dt`` in steps of at most ``h`` (the FMU's doStep). Euler, h = dt = 1 is eq. (5)."""
    if integrator not in (EULER, RK4):
        raise ValueError(f"integrator must be {EULER} (Euler) or {RK4} (RK4), got {integrator}")
    n = max(1, int(np.ceil(dt / h - 1e-12)))
    step = dt / n
    x = state
    for _ in range(n):
        k1 = derivatives(x, action, params, disturbance)
        if integrator == EULER:
            x = x + step * k1  # eq. (5) when step = 1
            continue
        k2 = derivatives(x + 0.5 * step * k1, action, params, disturbance)
        k3 = derivatives(x + 0.5 * step * k2, action, params, disturbance)
        k4 = derivatives(x + step * k3, action, params, disturbance)
        x = x + (step / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def euler_step(state: Array, action: Array, params: VesselParams = PAPER_VESSEL, disturbance: Array | None = None) -> Array:
    """One step of the paper's discrete model, eq. (5)."""
    return state + derivatives(state, action, params, disturbance)
