"""Stepping FMI 2.0 Co-Simulation FMUs fast, over fmpy's low-level ``FMU2Slave`` (FMI 3.0: the
twin :class:`fmu.fmi.runtime3.FMU3Instance`, over ``FMU3Slave``).

- :class:`FMU`: an FMI 2.0 or 3.0 ``.fmu`` file, read and extracted once; instances share the extraction.
- :class:`FMUInstance`: one FMI instance with a fast path: value-reference arrays and value
  buffers are made once, and ``set_inputs`` / ``do_step`` / ``get_outputs`` call the raw fmi2
  functions on them (no name lookups, no lists, no allocation per step). Also FMU state
  get/set/serialize, reset, terminate and free.
- :class:`FMUComponent`: any FMI 2.0 or 3.0 CS FMU as a :class:`fmu.component.Component` for the
  co-simulation master (inputs, outputs, parameters and feedthrough from the model description;
  the instance class from its ``fmiVersion``, so a system may mix both versions).

An fmi2Error or fmi2Fatal raises :class:`fmu.errors.FMUError` naming the instance, the time and
the message the FMU logged. After it the FMU is in FMI's error state: ``reset``, ``set_state``
(to a state saved before), the getters and ``free`` are what remain allowed.
"""

from __future__ import annotations

import ctypes
import weakref
from collections import deque
from collections.abc import Mapping, Sequence
from ctypes import POINTER, byref, c_double, c_int, c_uint
from pathlib import Path
from typing import Any

import numpy as np
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CoSimulation

from fmu.errors import UserError
from fmu.fmi.instance import _WARNING, FMU, FMUInstanceBase, _one_line, integer_value

_NUMERIC = {"Real": c_double, "Integer": c_int, "Enumeration": c_int, "Boolean": c_int}


def _logger(log: deque) -> Any:
    """An fmi2 logger callback that keeps (status, category, message) in ``log`` (no reference to the instance)."""

    def on_message(env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
        text = (message or b"").decode("utf-8", "replace").replace("%%", "%")
        log.append((int(status), (category or b"").decode("utf-8", "replace"), text))

    return fmi2CallbackLoggerTYPE(on_message)


def _release(slave: FMU2Slave, box: list, callbacks: Any) -> None:
    """Free the instance (if any) and unload the library; runs once (weakref.finalize)."""
    del callbacks  # kept alive until here: the FMU may log until it is freed
    if box[0]:
        slave.dll.fmi2FreeInstance(box[0])
        box[0] = None
    slave.freeLibrary()


class _Group:
    """Value references and a value buffer of one type for a fixed list of variables."""

    def __init__(self, variables: Sequence[Any], positions: Sequence[int]) -> None:
        self.type = variables[0].type if variables else "Real"
        ctype = _NUMERIC[self.type]
        self.n = len(variables)
        self.positions = np.asarray(positions, dtype=np.intp)  # where they sit in the caller's array
        self.vr = (c_uint * max(1, self.n))(*[v.valueReference for v in variables])
        self.values = np.zeros(self.n, dtype=np.float64 if ctype is c_double else np.int32)
        self.pointer = self.values.ctypes.data_as(POINTER(ctype))


def _groups(fmu: FMU, names: Sequence[str], causality: str) -> list[_Group]:
    variables = [fmu.variable(n, causality) for n in names]
    for v in variables:
        if v.type not in _NUMERIC:
            raise UserError(f"{fmu.path.name}: {causality} {v.name!r} is a {v.type}: only numbers can be stepped")
    by_type: dict[str, list[int]] = {}
    for i, v in enumerate(variables):
        by_type.setdefault("Integer" if v.type == "Enumeration" else v.type, []).append(i)
    return [_Group([variables[i] for i in idx], idx) for idx in by_type.values()]


class FMUInstance(FMUInstanceBase):
    """One instance of an FMU with preallocated buffers for stepping.

    ``inputs``/``outputs`` (names, default: all of the FMU's inputs/outputs in model-description
    order) fix the order of the arrays of :meth:`set_inputs` and :meth:`get_outputs`.
    """

    def __init__(
        self,
        fmu: FMU | str | Path,
        instance_name: str | None = None,
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        logging_on: bool = False,
    ) -> None:
        self.fmu = fmu if isinstance(fmu, FMU) else FMU(fmu)
        md = self.fmu.model_description
        self.name = instance_name or self.fmu.model_identifier
        self.input_names = tuple(self.fmu.names("input") if inputs is None else inputs)
        self.output_names = tuple(self.fmu.names("output") if outputs is None else outputs)
        self.time: float = 0.0
        self.log: deque = deque(maxlen=200)  # (status, category, message) as logged by the FMU
        self.fmu.require_binary()
        try:  # loads the shared library: a damaged or foreign binary fails here (OSError, or fmpy's AttributeError)
            self._slave = FMU2Slave(
                guid=md.guid, unzipDirectory=str(self.fmu.unzip_dir), modelIdentifier=self.fmu.model_identifier,
                instanceName=self.name)
        except Exception as exc:
            raise UserError(f"{self.fmu.path}: cannot load its binary {self.fmu.binary.name} "
                            f"({_one_line(exc)})") from None
        self._bind(self._slave.dll)  # fmpy has set argtypes/restype on these function objects
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _logger(self.log)
        self._callbacks.componentEnvironment = None
        self._box: list = [None]
        self._release = weakref.finalize(self, _release, self._slave, self._box, self._callbacks)
        self._in = _groups(self.fmu, self.input_names, "input")
        self._out = _groups(self.fmu, self.output_names, "output")
        self._in_real = self._in[0] if len(self._in) == 1 and self._in[0].type == "Real" else None
        self._out_real = self._out[0] if len(self._out) == 1 and self._out[0].type == "Real" else None
        self._outputs = np.zeros(len(self.output_names))
        self._instantiate(logging_on)

    # ---- life cycle

    def _instantiate(self, logging_on: bool) -> None:
        resources = (self.fmu.unzip_dir / "resources").as_uri().encode()
        md = self.fmu.model_description
        c = self._dll.fmi2Instantiate(
            self.name.encode(), fmi2CoSimulation, md.guid.encode(), resources, byref(self._callbacks), 0, int(logging_on)
        )
        if not c:
            self._fail("fmi2Instantiate", 3)
        self._c = c
        self._box[0] = c

    def setup(
        self, start_time: float = 0.0, parameters: Mapping[str, Any] | None = None, start_values: Mapping[str, Any] | None = None
    ) -> None:
        """fmi2SetupExperiment, set parameters and start values by name, enter and exit initialization."""
        settings = (("parameter", parameters or {}), ("start value", start_values or {}))
        for what, values in settings:  # every name checked before the FMU is touched
            for name in values:
                self.fmu.variable(name, what)
        self.time = float(start_time)
        self._call("fmi2SetupExperiment", 0, 0.0, self.time, 0, 0.0)
        for what, values in settings:
            for name, value in values.items():
                self.set_value(name, value, what)
        self._call("fmi2EnterInitializationMode")
        self._call("fmi2ExitInitializationMode")

    def reset(self) -> None:
        """fmi2Reset: back to the instantiated state with the FMU's start values (call ``setup`` next)."""
        self._call("fmi2Reset")
        self.time = 0.0

    def terminate(self) -> None:
        self._call("fmi2Terminate")

    # ---- values by name (slow path: setup, tests)

    def set_value(self, name: str, value: Any, what: str = "variable") -> None:
        v = self.fmu.variable(name, what)
        vr = (c_uint * 1)(v.valueReference)
        if v.type == "Real":
            self._call("fmi2SetReal", vr, 1, (c_double * 1)(float(value)))
        elif v.type in ("Integer", "Enumeration", "Boolean"):
            whole = integer_value(value, f"{self.name}: {what} {name!r}", v.type)
            setter = "fmi2SetBoolean" if v.type == "Boolean" else "fmi2SetInteger"
            self._call(setter, vr, 1, (c_int * 1)(whole))
        else:
            self._call("fmi2SetString", vr, 1, (ctypes.c_char_p * 1)(str(value).encode()))

    def get_value(self, name: str) -> float | int:
        v = self.fmu.variable(name)
        vr = (c_uint * 1)(v.valueReference)
        if v.type == "Real":
            out = (c_double * 1)()
            self._call("fmi2GetReal", vr, 1, out)
            return out[0]
        out_i = (c_int * 1)()
        self._call("fmi2GetBoolean" if v.type == "Boolean" else "fmi2GetInteger", vr, 1, out_i)
        return out_i[0]

    # ---- the fast path

    def set_inputs(self, values: np.ndarray) -> None:
        """All inputs at once, in the order of ``input_names`` (copied; one value per input)."""
        self._check_inputs(values)
        g = self._in_real
        if g is not None:
            np.copyto(g.values, values)
            status = self._setReal(self._c, g.vr, g.n, g.pointer)
            if status > _WARNING:
                self._fail("fmi2SetReal", status)
            return
        for g in self._in:
            g.values[:] = np.take(values, g.positions)
            setter = self._setReal if g.type == "Real" else self._setBoolean if g.type == "Boolean" else self._setInteger
            status = setter(self._c, g.vr, g.n, g.pointer)
            if status > _WARNING:
                self._fail("fmi2Set" + g.type, status)

    def do_step(self, time: float, step_size: float) -> None:
        """fmi2DoStep from ``time`` to ``time + step_size``."""
        status = self._doStep(self._c, time, step_size, 1)
        if status > _WARNING:
            self._fail("fmi2DoStep", status, time)
        self.time = time + step_size

    def get_outputs(self) -> np.ndarray:
        """All outputs in the order of ``output_names``: an internal buffer, copy to keep."""
        g = self._out_real
        if g is not None:
            status = self._getReal(self._c, g.vr, g.n, g.pointer)
            if status > _WARNING:
                self._fail("fmi2GetReal", status)
            return g.values
        for g in self._out:
            getter = self._getReal if g.type == "Real" else self._getBoolean if g.type == "Boolean" else self._getInteger
            status = getter(self._c, g.vr, g.n, g.pointer)
            if status > _WARNING:
                self._fail("fmi2Get" + g.type, status)
            self._outputs[g.positions] = g.values
        return self._outputs


