"""Stepping FMI 3.0 Co-Simulation FMUs fast, over fmpy's low-level ``FMU3Slave``.

:class:`FMU3Instance` is the FMI 3.0 twin of :class:`fmu.fmi.runtime.FMUInstance`, with the same
interface (``setup``, ``set_inputs`` / ``do_step`` / ``get_outputs`` on preallocated buffers,
``get_value`` / ``set_value``, FMU state get/set/free/serialize/deserialize, ``reset``,
``terminate``, ``free``), so :class:`fmu.fmi.fmu_component.FMUComponent`, the master and the SSP reader take
either version (``FMUComponent`` picks the class from the model description's ``fmiVersion``).

Differences from FMI 2.0 handled here: no fmi3SetupExperiment (the start time goes to
fmi3EnterInitializationMode), fmi3DoStep's four out-arguments (preallocated), the nValues
argument of every get/set, and the FMI 3.0 logger (no instance name; the message is plain text).
An fmi3Error or fmi3Fatal raises :class:`fmu.errors.FMUError` naming the instance, the time and
the message the FMU logged, as for FMI 2.0.
"""

from __future__ import annotations

import ctypes
import weakref
from collections import deque
from collections.abc import Mapping, Sequence
from ctypes import POINTER, byref, c_bool, c_double, c_int32, c_uint, c_uint8
from typing import Any

import numpy as np
from fmpy.fmi3 import FMU3Slave, fmi3IntermediateUpdateCallback, fmi3LogMessageCallback

from fmu.errors import UserError
from fmu.fmi.instance import FMU, FMUInstanceBase, _one_line, integer_value

STATUS_NAMES3 = ("fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal")
_WARNING = 1
TYPE_OF = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}  # FMI 3.0 type -> the 2.0 name used here
_CTYPES = {"Real": c_double, "Integer": c_int32, "Boolean": c_bool}
_DTYPES = {"Real": np.float64, "Integer": np.int32, "Boolean": np.bool_}
_SETTERS = {"Real": "fmi3SetFloat64", "Integer": "fmi3SetInt32", "Boolean": "fmi3SetBoolean"}
_GETTERS = {"Real": "fmi3GetFloat64", "Integer": "fmi3GetInt32", "Boolean": "fmi3GetBoolean"}


def _logger3(log: deque) -> Any:
    """An fmi3 logMessage callback keeping (status, category, message) in ``log``."""

    def on_message(env: Any, status: int, category: bytes, message: bytes) -> None:
        log.append((int(status), (category or b"").decode("utf-8", "replace"), (message or b"").decode("utf-8", "replace")))

    return fmi3LogMessageCallback(on_message)


def _release3(slave: FMU3Slave, box: list, callbacks: Any) -> None:
    del callbacks  # kept alive until here: the FMU may log until it is freed
    if box[0]:
        slave.dll.fmi3FreeInstance(box[0])
        box[0] = None
    slave.freeLibrary()


class _Group3:
    """Value references and a value buffer of one FMI 3.0 type for a fixed list of variables."""

    def __init__(self, type_: str, vrs: Sequence[int], positions: Sequence[int]) -> None:
        self.type = type_
        self.n = len(vrs)
        self.positions = np.asarray(positions, dtype=np.intp)
        self.vr = (c_uint * max(1, self.n))(*vrs)
        self.values = np.zeros(self.n, dtype=_DTYPES[type_])
        self.pointer = self.values.ctypes.data_as(POINTER(_CTYPES[type_]))


def _groups3(fmu: Any, names: Sequence[str], causality: str) -> list[_Group3]:
    variables = [fmu.variable(n, causality) for n in names]
    by_type: dict[str, list[int]] = {}
    for i, v in enumerate(variables):
        type_ = TYPE_OF.get(v.type)
        if type_ is None or v.dimensions:
            raise UserError(f"{fmu.path.name}: {causality} {v.name!r} is a {v.type}"
                            f"{' array' if v.dimensions else ''}: only scalar Float64, Int32 and Boolean can be stepped")
        by_type.setdefault(type_, []).append(i)
    return [_Group3(t, [variables[i].valueReference for i in idx], idx) for t, idx in by_type.items()]


class FMU3Instance(FMUInstanceBase):
    """One instance of an FMI 3.0 Co-Simulation FMU with preallocated buffers for stepping (see
    :class:`fmu.fmi.runtime.FMUInstance`: same constructor, same methods)."""

    STATE_FUNCTIONS = {"get": "fmi3GetFMUState", "set": "fmi3SetFMUState", "free": "fmi3FreeFMUState",
                       "size": "fmi3SerializedFMUStateSize", "serialize": "fmi3SerializeFMUState",
                       "deserialize": "fmi3DeserializeFMUState"}
    STATE_BYTE = c_uint8
    STATUS_NAMES = STATUS_NAMES3
    FAST_FUNCTIONS = {"_setFloat64": "fmi3SetFloat64", "_getFloat64": "fmi3GetFloat64", "_doStep": "fmi3DoStep"}

    def __init__(
        self,
        fmu: Any,
        instance_name: str | None = None,
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        logging_on: bool = False,
    ) -> None:
        self.fmu = fmu if isinstance(fmu, FMU) else FMU(fmu)
        md = self.fmu.model_description
        if md.fmiVersion != "3.0":
            raise UserError(f"{self.fmu.path}: FMU3Instance needs an FMI 3.0 FMU (fmiVersion {md.fmiVersion})")
        self.name = instance_name or self.fmu.model_identifier
        self.input_names = tuple(self.fmu.names("input") if inputs is None else inputs)
        self.output_names = tuple(self.fmu.names("output") if outputs is None else outputs)
        self.time: float = 0.0
        self.log: deque = deque(maxlen=200)
        self.fmu.require_binary()
        try:
            self._slave = FMU3Slave(guid=md.guid, unzipDirectory=str(self.fmu.unzip_dir),
                                    modelIdentifier=self.fmu.model_identifier, instanceName=self.name)
        except Exception as exc:
            raise UserError(f"{self.fmu.path}: cannot load its binary {self.fmu.binary.name} ({_one_line(exc)})") from None
        self._bind(self._slave.dll)  # fmpy has set argtypes/restype on every fmi3 function
        self._log_callback = _logger3(self.log)
        self._intermediate = fmi3IntermediateUpdateCallback()
        self._box: list = [None]
        self._release = weakref.finalize(self, _release3, self._slave, self._box, (self._log_callback, self._intermediate))
        self._in = _groups3(self.fmu, self.input_names, "input")
        self._out = _groups3(self.fmu, self.output_names, "output")
        self._in_real = self._in[0] if len(self._in) == 1 and self._in[0].type == "Real" else None
        self._out_real = self._out[0] if len(self._out) == 1 and self._out[0].type == "Real" else None
        self._outputs = np.zeros(len(self.output_names))
        # fmi3DoStep's out-arguments, made once
        self._flags = (c_bool(), c_bool(), c_bool())
        self._last_time = c_double()
        self._step_refs = (*(byref(f) for f in self._flags), byref(self._last_time))
        self._instantiate(logging_on)

    # ---- life cycle

    def _instantiate(self, logging_on: bool) -> None:
        resources = str(self.fmu.unzip_dir / "resources") + "/"
        c = self._dll.fmi3InstantiateCoSimulation(
            self.name.encode(), self.fmu.model_description.guid.encode(), resources.encode(), False, bool(logging_on),
            False, False, (c_uint * 1)(), 0, None, self._log_callback, self._intermediate)
        if not c:
            self._fail("fmi3InstantiateCoSimulation", 3)
        self._c = c
        self._box[0] = c

    def setup(
        self, start_time: float = 0.0, parameters: Mapping[str, Any] | None = None, start_values: Mapping[str, Any] | None = None
    ) -> None:
        """Set parameters and start values by name (Instantiated), fmi3EnterInitializationMode at
        ``start_time``, fmi3ExitInitializationMode (into Step Mode)."""
        settings = (("parameter", parameters or {}), ("start value", start_values or {}))
        for what, values in settings:
            for name in values:
                self.fmu.variable(name, what)
        self.time = float(start_time)
        for what, values in settings:
            for name, value in values.items():
                self.set_value(name, value, what)
        self._call("fmi3EnterInitializationMode", False, 0.0, self.time, False, 0.0)
        self._call("fmi3ExitInitializationMode")

    def reset(self) -> None:
        self._call("fmi3Reset")
        self.time = 0.0

    def terminate(self) -> None:
        self._call("fmi3Terminate")

    # ---- values by name (slow path)

    def set_value(self, name: str, value: Any, what: str = "variable") -> None:
        v = self.fmu.variable(name, what)
        vr = (c_uint * 1)(v.valueReference)
        type_ = TYPE_OF.get(v.type)
        if type_ == "Real":
            self._call("fmi3SetFloat64", vr, 1, (c_double * 1)(float(value)), 1)
        elif type_ in ("Integer", "Boolean"):
            whole = integer_value(value, f"{self.name}: {what} {name!r}", v.type)
            self._call(_SETTERS[type_], vr, 1, (_CTYPES[type_] * 1)(whole), 1)
        elif v.type == "String":
            self._call("fmi3SetString", vr, 1, (ctypes.c_char_p * 1)(str(value).encode()), 1)
        else:
            raise UserError(f"{self.name}: {what} {name!r} is a {v.type}: not settable by name here")

    def get_value(self, name: str) -> float | int:
        v = self.fmu.variable(name)
        vr = (c_uint * 1)(v.valueReference)
        type_ = TYPE_OF.get(v.type)
        if type_ is None:
            raise UserError(f"{self.name}: {name!r} is a {v.type}: not readable by name here")
        out = (_CTYPES[type_] * 1)()
        self._call(_GETTERS[type_], vr, 1, out, 1)
        return out[0] if type_ != "Boolean" else int(out[0])

    # ---- the fast path

    def set_inputs(self, values: np.ndarray) -> None:
        """All inputs at once, in the order of ``input_names`` (copied; one value per input)."""
        self._check_inputs(values)
        g = self._in_real
        if g is not None:
            np.copyto(g.values, values)
            status = self._setFloat64(self._c, g.vr, g.n, g.pointer, g.n)
            if status > _WARNING:
                self._fail("fmi3SetFloat64", status)
            return
        for g in self._in:
            g.values[:] = np.take(values, g.positions)
            status = getattr(self._dll, _SETTERS[g.type])(self._c, g.vr, g.n, g.pointer, g.n)
            if status > _WARNING:
                self._fail(_SETTERS[g.type], status)

    def do_step(self, time: float, step_size: float) -> None:
        """fmi3DoStep from ``time`` to ``time + step_size``."""
        status = self._doStep(self._c, time, step_size, True, *self._step_refs)
        if status > _WARNING:
            self._fail("fmi3DoStep", status, time)
        self.time = time + step_size

    def get_outputs(self) -> np.ndarray:
        """All outputs in the order of ``output_names``: an internal buffer, copy to keep."""
        g = self._out_real
        if g is not None:
            status = self._getFloat64(self._c, g.vr, g.n, g.pointer, g.n)
            if status > _WARNING:
                self._fail("fmi3GetFloat64", status)
            return g.values
        for g in self._out:
            status = getattr(self._dll, _GETTERS[g.type])(self._c, g.vr, g.n, g.pointer, g.n)
            if status > _WARNING:
                self._fail(_GETTERS[g.type], status)
            self._outputs[g.positions] = g.values
        return self._outputs


__all__ = ["FMU3Instance", "STATUS_NAMES3", "TYPE_OF"]
