"""Any FMI 2.0 or 3.0 Co-Simulation FMU as a co-simulation component (:class:`FMUComponent`): inputs,
outputs, parameters and feedthrough from the model description, the instance class from its
``fmiVersion``, so a system may mix both versions."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fmu.component import Component, Variable
from fmu.errors import FMUError
from fmu.fmi.instance import FMU
from fmu.fmi.runtime import FMUInstance
from fmu.fmi.runtime3 import FMU3Instance

_FMI3_TYPES = {"Float64": "Real", "Float32": "Real", "Int32": "Integer", "Int8": "Integer", "Int16": "Integer",
               "UInt8": "Integer", "UInt16": "Integer", "UInt32": "Integer", "Int64": "Integer", "UInt64": "Integer"}


def _component_variable(v: Any) -> Variable:
    type_ = "Integer" if v.type == "Enumeration" else _FMI3_TYPES.get(v.type, v.type)
    start = v.start
    if start is not None and type_ != "String":
        start = float(start) if type_ == "Real" else float(start in ("true", "1", True, 1)) if type_ == "Boolean" else float(int(start))
    return Variable(v.name, v.causality, type=type_, start=start, unit=v.unit or "", description=v.description or "")


def _dependencies(unknowns: Sequence[Any], inputs: set[str], outputs: set[str]) -> dict[str, tuple[str, ...]]:
    """Output name -> the inputs it depends on, from ModelStructure ``Unknown`` elements (no
    ``dependencies`` attribute: on every input)."""
    found: dict[str, tuple[str, ...]] = {}
    for unknown in unknowns:
        if unknown.variable.name not in outputs:
            continue
        deps = [v.name for v in unknown.dependencies] if unknown.dependencies is not None else sorted(inputs)
        deps = [d for d in deps if d in inputs]
        if deps:
            found[unknown.variable.name] = tuple(deps)
    return found


class FMUComponent(Component):
    """Any FMI 2.0 or 3.0 Co-Simulation FMU as a co-simulation component (see :mod:`fmu.component`)."""

    def __init__(self, fmu: FMU | str | Path, name: str | None = None, *, logging_on: bool = False) -> None:
        loaded = fmu if isinstance(fmu, FMU) else FMU(fmu)
        md = loaded.model_description
        by_causality = {c: tuple(_component_variable(v) for v in md.modelVariables if v.causality == c) for c in ("input", "output", "parameter")}
        # FMI 3.0 (fmpy): outputs, initialUnknowns as in 2.0; no dependencies attribute still means "all inputs"
        input_names = {v.name for v in by_causality["input"]}
        output_names = {v.name for v in by_causality["output"]}
        feedthrough, initial = (_dependencies(unknowns, input_names, output_names) for unknowns in (md.outputs, md.initialUnknowns))
        super().__init__(
            name=name or md.modelName,
            inputs=by_causality["input"],
            outputs=by_causality["output"],
            parameters=by_causality["parameter"],
            feedthrough=feedthrough,
            initial_feedthrough=initial,
        )
        self.fmu = loaded
        self._logging_on = logging_on
        self.instance: Any = None  # FMUInstance (FMI 2.0) or fmu.fmi.runtime3.FMU3Instance (FMI 3.0)
        self._setup: tuple[float, dict, dict] = (0.0, {}, {})

    def setup(self, start_time: float, parameters: Mapping[str, Any], start_values: Mapping[str, Any]) -> None:
        if self.instance is None:
            instance_class: Any = FMUInstance
            if self.fmu.fmi_version == 3:
                instance_class = FMU3Instance
            self.instance = instance_class(
                self.fmu, self.name, [v.name for v in self.inputs], [v.name for v in self.outputs], self._logging_on
            )
        else:
            self.instance.reset()
        self._setup = (float(start_time), dict(parameters), dict(start_values))
        self.instance.setup(start_time, parameters, start_values)

    def reset(self, parameters: Mapping[str, Any] | None = None, start_values: Mapping[str, Any] | None = None) -> None:
        """fmi2Reset, then initialise again with setup's values updated by these overrides (this reset only)."""
        if self.instance is None:
            raise RuntimeError(f"{self.name}: reset before setup")
        start_time, p, s = self._setup
        self.instance.reset()
        self.instance.setup(start_time, {**p, **(parameters or {})}, {**s, **(start_values or {})})

    def set_inputs(self, values: np.ndarray) -> None:
        self.instance.set_inputs(values)  # type: ignore[union-attr]

    def get_outputs(self) -> np.ndarray:
        return self.instance.get_outputs()  # type: ignore[union-attr]

    def do_step(self, time: float, step_size: float) -> None:
        self.instance.do_step(time, step_size)  # type: ignore[union-attr]

    def terminate(self) -> None:
        """fmi2Terminate (when the FMU allows it) and free the instance."""
        if self.instance is None:
            return
        try:
            self.instance.terminate()
        except FMUError:
            pass  # e.g. in the error state: freeing is still allowed
        self.instance.free()
        self.instance = None
