"""The small interface every co-simulation component offers the master: FMUs and Python components alike.

Values cross the interface as preallocated float64 numpy arrays in the order of ``inputs`` and
``outputs``, so the master's hot loop does no name lookups and no allocation.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Variable:
    """One input, output or parameter of a component."""

    name: str
    causality: str  # "input" | "output" | "parameter"
    type: str = "Real"  # "Real" | "Integer" | "Boolean"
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

    def input_index(self, name: str) -> int:
        return [v.name for v in self.inputs].index(name)

    def output_index(self, name: str) -> int:
        return [v.name for v in self.outputs].index(name)

    @abstractmethod
    def setup(self, start_time: float, parameters: dict[str, float], start_values: dict[str, float]) -> None:
        """Instantiate and initialise (FMI: instantiate, setup experiment, set starts, enter/exit init)."""

    @abstractmethod
    def set_inputs(self, values: np.ndarray) -> None:
        """Set all inputs at once, in the order of ``inputs``."""

    @abstractmethod
    def get_outputs(self) -> np.ndarray:
        """All outputs, in the order of ``outputs`` (may return an internal buffer: copy to keep)."""

    @abstractmethod
    def do_step(self, time: float, step_size: float) -> None:
        """Advance from ``time`` to ``time + step_size``."""

    def reset(self) -> None:
        """Back to the state after ``setup`` (FMI: fmi2Reset then initialise again)."""
        raise NotImplementedError(f"{type(self).__name__} cannot reset")

    def terminate(self) -> None:
        """Release resources; the component is unusable afterwards."""
