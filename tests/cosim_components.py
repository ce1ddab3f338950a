"""Small Python components for the master and SSP tests (importable from tests: pytest puts tests/ on sys.path)."""

from __future__ import annotations

import numpy as np

from fmu.component import Component, Variable
from fmu.errors import FMUError


class Integrator(Component):
    """x_{k+1} = x_k + h * u_k; output x has no direct feedthrough."""

    def __init__(self, name: str = "plant", required: bool = False) -> None:
        super().__init__(
            name,
            inputs=(Variable("u", "input", required=required),),
            outputs=(Variable("x", "output"),),
            parameters=(Variable("gain", "parameter", start=1.0),),
        )
        self.u = np.zeros(1)
        self.x = np.zeros(1)
        self.calls: list[str] = []

    def setup(self, start_time, parameters, start_values):
        self.gain = float(parameters.get("gain", 1.0))
        self.x0 = float(start_values.get("x", 0.0))
        self.x[:] = self.x0
        self.calls.append("setup")

    def set_inputs(self, values):
        self.u[:] = values
        self.calls.append("set")

    def get_outputs(self):
        self.calls.append("get")
        return self.x

    def do_step(self, time, step_size):
        self.x += step_size * self.gain * self.u
        self.calls.append("step")

    def reset(self, parameters=None, start_values=None):
        self.x[:] = (start_values or {}).get("x", self.x0)
        self.calls.append("reset")


class Gain(Component):
    """y = k x. With ``feedthrough`` y follows x at once; without, y is k x as of the last do_step."""

    def __init__(self, name: str = "controller", k: float = -0.5, feedthrough: bool = True, type: str = "Real") -> None:
        super().__init__(
            name,
            inputs=(Variable("x", "input", type=type),),
            outputs=(Variable("y", "output", type=type),),
            feedthrough={"y": ("x",)} if feedthrough else {},
        )
        self.k = k
        self.direct = feedthrough
        self.x = np.zeros(1)
        self.y = np.zeros(1)

    def setup(self, start_time, parameters, start_values):
        self.y[:] = 0.0

    def set_inputs(self, values):
        self.x[:] = values
        if self.direct:
            self.y[:] = self.k * self.x

    def get_outputs(self):
        return self.y

    def do_step(self, time, step_size):
        if not self.direct:
            self.y[:] = self.k * self.x

    def reset(self, parameters=None, start_values=None):
        self.y[:] = 0.0


class Failing(Integrator):
    """An integrator whose model fails (as an FMU returning fmi2Error) when stepping from ``fail_at``."""

    def __init__(self, name: str = "plant", fail_at: float = 3.0) -> None:
        super().__init__(name)
        self.fail_at = fail_at

    def do_step(self, time, step_size):
        if time >= self.fail_at:
            raise FMUError(self.name, time, "fmi2Error: the model blew up")
        super().do_step(time, step_size)
