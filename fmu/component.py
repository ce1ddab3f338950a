"""The small interface every co-simulation component offers the master: FMUs and Python components alike.

Values cross the interface as float64 numpy arrays in the order of ``inputs`` and ``outputs``
(Integer and Boolean values too, as 0.0/1.0 or whole numbers), so the master's hot loop does no
name lookups and no allocation.

Contract the master relies on (``fmu.cosim.master``):

- ``set_inputs(values)`` copies ``values``: the array belongs to the master (it may be a view of
  the master's signal vector) and changes after the call.
- Inputs hold their values until set again, across ``do_step`` (as FMI 2.0 inputs do), so the
  master skips ``set_inputs`` when a component's inputs cannot have changed.
- ``get_outputs()`` may return an internal buffer; the master copies it at once.
- ``feedthrough`` lists, per output, the inputs it depends on without delay (FMI ModelStructure
  ``dependencies``). An output missing from it has no direct feedthrough: its value after
  ``do_step`` does not change when inputs are set (the vessel's outputs are like that).
- ``initial_feedthrough`` lists, per output, the inputs its value *after setup* depends on when
  those inputs are set *before* setup (FMI ``InitialUnknowns``: an FMU computes such outputs in
  fmi2ExitInitializationMode, e.g. the predictive controller's first action mu(s_0)). The master
  sets such a component up after the components driving those inputs, passing their values as
  the inputs' start values. Python components set their inputs after setup: they leave it empty.
- Errors of the simulated model (FMI status fmi2Error/fmi2Fatal) raise ``fmu.errors.FMUError``;
  the master stops the run there and keeps the recording.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

CAUSALITIES = ("input", "output", "parameter")
TYPES = ("Real", "Integer", "Boolean", "String")


@dataclass(frozen=True)
class Variable:
    """One input, output or parameter of a component."""

    name: str
    causality: str  # "input" | "output" | "parameter"
    type: str = "Real"  # "Real" | "Integer" | "Boolean" (| "String" for parameters)
    start: float | None = None
    required: bool = False  # inputs only: must be connected (or set externally) before the run
    unit: str = ""
    description: str = ""


@dataclass
class Component(ABC):
    """A co-simulation component. Subclasses fill ``inputs``/``outputs`` and the array buffers."""

    name: str
    inputs: tuple[Variable, ...] = ()
    outputs: tuple[Variable, ...] = ()
    parameters: tuple[Variable, ...] = ()
    # output name -> input names it depends on without delay (direct feedthrough); missing = none.
    feedthrough: dict[str, tuple[str, ...]] = field(default_factory=dict)
    # output name -> input names its value after setup depends on (set as start values before setup).
    initial_feedthrough: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def input_index(self, name: str) -> int:
        return [v.name for v in self.inputs].index(name)

    def output_index(self, name: str) -> int:
        return [v.name for v in self.outputs].index(name)

    def variable(self, name: str) -> Variable | None:
        """The input, output or parameter called ``name``, or None."""
        for group in (self.inputs, self.outputs, self.parameters):
            for var in group:
                if var.name == name:
                    return var
        return None

    @abstractmethod
    def setup(self, start_time: float, parameters: dict[str, float], start_values: dict[str, float]) -> None:
        """Instantiate and initialise (FMI: instantiate, setup experiment, set starts, enter/exit init)."""

    @abstractmethod
    def set_inputs(self, values: np.ndarray) -> None:
        """Set all inputs at once, in the order of ``inputs`` (copy them: the array is the caller's)."""

    @abstractmethod
    def get_outputs(self) -> np.ndarray:
        """All outputs, in the order of ``outputs`` (may return an internal buffer: copy to keep)."""

    @abstractmethod
    def do_step(self, time: float, step_size: float) -> None:
        """Advance from ``time`` to ``time + step_size``."""

    def reset(self, parameters: dict[str, float] | None = None, start_values: dict[str, float] | None = None) -> None:
        """Back to the state after ``setup`` (FMI: fmi2Reset then initialise again).

        ``parameters``/``start_values``, when given, override those passed to ``setup`` for this
        reset only (e.g. a new start pose per episode). The master passes them only when the
        caller of ``Master.reset`` gave overrides for this component, so a subclass that never
        takes overrides may define ``reset(self)``.
        """
        raise NotImplementedError(f"{type(self).__name__} cannot reset")

    def terminate(self) -> None:
        """Release resources; the component is unusable afterwards."""
