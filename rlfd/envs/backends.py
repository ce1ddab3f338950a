"""What steps the ship for :class:`rlfd.envs.berthing.BerthingEnv`: the FMU co-simulation or the numpy twin.

Both backends answer ``reset(state, disturbance)`` and ``step(action)`` with the new state and the
harbor layer's check of the posed hull, so the environment above them is one piece of code.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from fmu.harbor.collision import CheckResult, HarborLayer
from fmu.errors import UserError
from fmu.harbor.harbor import Harbor
from fmu.twin import integrate
from fmu.vessel import ACTION_NAMES, DISTURBANCE_NAMES, EULER, STATE_NAMES, Hull, VesselParams

BACKENDS = ("fmu", "twin")


class Backend(Protocol):
    def reset(self, state: np.ndarray, disturbance: np.ndarray) -> CheckResult: ...
    def set_disturbance(self, disturbance: np.ndarray) -> None: ...
    def step(self, action: np.ndarray) -> tuple[np.ndarray, CheckResult]: ...
    def close(self) -> None: ...


class TwinBackend:
    """The numpy twin of the vessel (eq. 5) and the pymunk harbor layer, called directly."""

    def __init__(self, harbor: Harbor, hull: Hull, vessel: VesselParams, step_size: float = 1.0) -> None:
        self.layer = HarborLayer(harbor, hull=hull)
        self.vessel = vessel
        self.step_size = step_size
        self.state = np.zeros(6)
        self.disturbance = np.zeros(3)

    def reset(self, state: np.ndarray, disturbance: np.ndarray) -> CheckResult:
        self.state = np.array(state, dtype=float)
        self.disturbance = np.array(disturbance, dtype=float)
        return self.layer.check(self.state[3], self.state[4], self.state[5])

    def set_disturbance(self, disturbance: np.ndarray) -> None:
        """tau_d over the next step (body frame)."""
        self.disturbance = np.array(disturbance, dtype=float)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, CheckResult]:
        disturbance = self.disturbance if self.disturbance.any() else None
        self.state = integrate(self.state, action, dt=self.step_size, h=1.0, integrator=EULER, params=self.vessel, disturbance=disturbance)
        s = self.state
        if not np.all(np.isfinite(s[3:])):
            return s.copy(), CheckResult.diverged()
        return s.copy(), self.layer.check(s[3], s[4], s[5])

    def close(self) -> None:
        pass


class FMUBackend:
    """The vessel FMU and the harbor layer connected in the co-simulation master (docs/conventions.md §5)."""

    def __init__(self, harbor: Harbor, hull: Hull, vessel: VesselParams, step_size: float = 1.0) -> None:
        from fmu.fmi.models import build_vessel_fmu
        from fmu.cosim.master import Connection, Master
        from fmu.fmi.fmu_component import FMUComponent

        self.vessel_params = vessel
        self.layer = HarborLayer(harbor, hull=hull)
        self.fmu = FMUComponent(build_vessel_fmu(), name="vessel")
        connections = [Connection("vessel", name, "harbor", name) for name in ("X", "Y", "psi")]
        externals = [("vessel", name) for name in ACTION_NAMES + DISTURBANCE_NAMES]
        self.master = Master([self.fmu, self.layer], connections, step_size=step_size, external_inputs=externals, record=False)
        self._action = self.master.external_handle([("vessel", n) for n in ACTION_NAMES])
        self._disturbance = self.master.external_handle([("vessel", n) for n in DISTURBANCE_NAMES])
        self._state = self.master.output_handle([("vessel", n) for n in STATE_NAMES])
        self._initialized = False

    def reset(self, state: np.ndarray, disturbance: np.ndarray) -> CheckResult:
        starts = {"vessel": dict(zip(STATE_NAMES, map(float, state)))}
        params = {"vessel": {**self.vessel_params.as_dict(), "h": 1.0, "integrator": EULER}}
        self.master.initialize(start_time=0.0, parameters=params, start_values=starts)
        self._initialized = True
        self.master.set_external(self._disturbance, np.asarray(disturbance, dtype=float))
        self.master.set_external(self._action, np.zeros(2))
        return self.layer.last_result

    def set_disturbance(self, disturbance: np.ndarray) -> None:
        """tau_d over the next step (body frame): the vessel FMU's inputs tau_d_u, tau_d_v, tau_d_r."""
        self.master.set_external(self._disturbance, np.asarray(disturbance, dtype=float))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, CheckResult]:
        self.master.set_external(self._action, action)
        self.master.step()
        return self.master.output(self._state).copy(), self.layer.last_result

    def close(self) -> None:
        if self._initialized:
            self.master.close()
            self._initialized = False


def make_backend(name: str, harbor: Harbor, hull: Hull, vessel: VesselParams) -> Backend:
    if name == "twin":
        return TwinBackend(harbor, hull, vessel)
    if name == "fmu":
        return FMUBackend(harbor, hull, vessel)
    raise UserError(f"must be one of {', '.join(BACKENDS)}, got {name!r}", field="backend")
