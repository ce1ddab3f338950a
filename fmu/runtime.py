"""Stepping FMI 2.0 Co-Simulation FMUs fast, over fmpy's low-level ``FMU2Slave`` (FMI 3.0: the
twin :class:`fmu.runtime3.FMU3Instance`, over ``FMU3Slave``).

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
import numbers
import shutil
import tempfile
import weakref
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from ctypes import POINTER, byref, c_char, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, platform, platform_tuple, read_model_description, sharedLibraryExtension
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CoSimulation

from fmu.component import Component, Variable
from fmu.errors import FMUError, UserError

STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
_WARNING = 1
_NUMERIC = {"Real": c_double, "Integer": c_int, "Enumeration": c_int, "Boolean": c_int}


class FMU:
    """An FMI 2.0 or 3.0 Co-Simulation ``.fmu``: model description read and archive extracted once."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise UserError(f"{self.path}: no such FMU file")
        try:
            self.model_description = read_model_description(str(self.path))
        except Exception as exc:  # fmpy raises plain Exceptions for bad archives and XML
            raise UserError(f"{self.path}: not a valid FMU: {_one_line(exc)}") from exc
        md = self.model_description
        if md.fmiVersion not in ("2.0", "3.0") or md.coSimulation is None:
            raise UserError(f"{self.path}: not an FMI 2.0 Co-Simulation FMU nor an FMI 3.0 one (fmiVersion {md.fmiVersion})")
        self.fmi_version: int = 3 if md.fmiVersion == "3.0" else 2
        self.model_identifier: str = md.coSimulation.modelIdentifier
        unzip_dir = tempfile.mkdtemp(prefix="usv-berthing-fmu-")
        try:
            self.unzip_dir = Path(extract(str(self.path), unzipdir=unzip_dir))
        except Exception as exc:  # a damaged member, an illegal path (fmpy: plain Exception), a compression zipfile lacks
            shutil.rmtree(unzip_dir, ignore_errors=True)
            raise UserError(f"{self.path}: not a valid FMU: {_one_line(exc)}") from exc
        self._cleanup = weakref.finalize(self, shutil.rmtree, str(self.unzip_dir), True)
        self.variables = {v.name: v for v in md.modelVariables}

    def variable(self, name: str, what: str = "variable") -> Any:
        """The model variable ``name`` (fmpy ScalarVariable); a UserError naming the FMU if absent."""
        try:
            return self.variables[name]
        except KeyError:
            raise UserError(f"{self.path.name}: no {what} named {name!r}") from None

    @property
    def binary(self) -> Path:
        """The shared library of this platform inside the extracted FMU (it may be missing)."""
        folder = platform_tuple if self.fmi_version == 3 else platform  # FMI 3.0: binaries/x86_64-linux
        return self.unzip_dir / "binaries" / folder / f"{self.model_identifier}{sharedLibraryExtension}"

    def require_binary(self) -> None:
        """A UserError naming the FMU if it has no binary for this platform (fmpy would fail later, unclearly)."""
        if not self.binary.is_file():
            folder = self.binary.parent.name
            raise UserError(f"{self.path}: the FMU has no binary for {folder} (binaries/{folder}/{self.binary.name}); "
                            "compile its sources for this platform first")

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.model_description.modelVariables if v.causality == causality]

    def close(self) -> None:
        """Remove the extracted files (instances must be freed first)."""
        self._cleanup()


INT32_RANGE = (-(2**31), 2**31 - 1)  # FMI 2.0 Integer (fmi2Integer is a C int) and FMI 3.0 Int32
INTEGER_TYPES = ("Integer", "Enumeration", "Int32")  # the model-description types of INT32_RANGE


def integer_value(value: Any, label: str, type_name: str = "Integer") -> int:
    """``value`` as an FMI integer (:data:`INT32_RANGE`); a one-line UserError ``label: ...`` if it is
    not a whole number or does not fit in 32 bits (ctypes would wrap it: 4294967296 became 0)."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        whole = int(value)
    else:
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = float("nan")
        if not number.is_integer():
            raise UserError(f"{label} is {type_name}, got {value!r}")
        whole = int(number)
    low, high = INT32_RANGE
    if not low <= whole <= high:
        raise UserError(f"{label} is {type_name} (32 bits): {whole} is outside [{low}, {high}]")
    return whole


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line (fmpy's validation errors span several)."""
    return " ".join(str(exc).split()) or type(exc).__name__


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


class _FreedLibrary:
    """What a freed instance calls instead of its unloaded library: every function raises an
    FMUError, so nothing reaches the freed instance or the unloaded code (docs/reliability.md)."""

    def __init__(self, instance: str) -> None:
        self.instance = instance

    def __getattr__(self, function: str) -> Any:
        def refuse(*args: Any) -> int:
            raise FMUError(self.instance, None, f"{function} after free(): the instance is freed (make a new one)")

        return refuse


class FMUInstanceBase:
    """What both FMI faces' instances share: calling a function of the FMU and turning an error
    status into an :class:`FMUError` with what the FMU logged, saving, restoring and serializing
    its FMU state, and freeing. The face gives its status names (:attr:`STATUS_NAMES`), its state
    functions' names (:attr:`STATE_FUNCTIONS`), byte type and the functions the fast path keeps
    (:attr:`FAST_FUNCTIONS`, bound by :meth:`_bind`); the instance gives ``_dll``, ``_c``,
    ``_release``, ``log``, ``name`` and ``time``.

    After :meth:`free` every call raises an FMUError instead of reaching the freed library (it
    used to end the process with a segmentation fault); a second ``free`` does nothing."""

    STATUS_NAMES: tuple[str, ...] = STATUS_NAMES
    STATE_FUNCTIONS = {"get": "fmi2GetFMUstate", "set": "fmi2SetFMUstate", "free": "fmi2FreeFMUstate",
                       "size": "fmi2SerializedFMUstateSize", "serialize": "fmi2SerializeFMUstate",
                       "deserialize": "fmi2DeSerializeFMUstate"}
    STATE_BYTE: Any = c_char
    FAST_FUNCTIONS: Mapping[str, str] = {
        "_setReal": "fmi2SetReal", "_getReal": "fmi2GetReal", "_setInteger": "fmi2SetInteger",
        "_getInteger": "fmi2GetInteger", "_setBoolean": "fmi2SetBoolean", "_getBoolean": "fmi2GetBoolean",
        "_doStep": "fmi2DoStep"}
    _dll: Any
    _c: Any
    _release: Any
    log: deque
    name: str
    time: float

    def _bind(self, dll: Any) -> None:
        """Call the functions of ``dll`` from now on (the library, or :class:`_FreedLibrary`)."""
        self._dll = dll
        for attribute, function in self.FAST_FUNCTIONS.items():
            setattr(self, attribute, getattr(dll, function))

    def free(self) -> None:
        """Free the FMI instance and unload the library; later calls raise an FMUError (idempotent)."""
        self._release()
        self._c = None
        self._bind(_FreedLibrary(self.name))

    def _fail(self, function: str, status: int, time: float | None = None) -> None:
        errors = [m for s, _, m in self.log if s >= 3] or [m for _, _, m in self.log]
        self.log.clear()
        detail = "; ".join(errors) if errors else "no message logged"
        names = self.STATUS_NAMES
        label = names[status] if 0 <= status < len(names) else str(status)
        raise FMUError(self.name, self.time if time is None else time, f"{function} returned {label}: {detail}")

    def _call(self, function: str, *args: Any) -> None:
        status = getattr(self._dll, function)(self._c, *args)
        if status > _WARNING:
            self._fail(function, status)

    def get_state(self, reuse: FMUState | None = None) -> FMUState:
        """A new saved state, or ``reuse`` overwritten; free it with :meth:`free_state`."""
        state = reuse if reuse is not None else FMUState(c_void_p(), None)
        self._call(self.STATE_FUNCTIONS["get"], byref(state.handle))
        state.time = self.time
        return state

    def set_state(self, state: FMUState) -> None:
        """Back to ``state`` (allowed after an error, too)."""
        self._call(self.STATE_FUNCTIONS["set"], state.handle)
        if state.time is not None:
            self.time = state.time

    def free_state(self, state: FMUState) -> None:
        self._call(self.STATE_FUNCTIONS["free"], byref(state.handle))

    def serialize(self, state: FMUState) -> bytes:
        """The FMU's own serialization of ``state``."""
        size = c_size_t()
        self._call(self.STATE_FUNCTIONS["size"], state.handle, byref(size))
        buffer = (self.STATE_BYTE * size.value)()
        self._call(self.STATE_FUNCTIONS["serialize"], state.handle, buffer, size)
        return bytes(buffer)

    def deserialize(self, data: bytes) -> FMUState:
        """A new saved state from :meth:`serialize`'s bytes (free it with :meth:`free_state`)."""
        state = FMUState(c_void_p(), None)
        buffer = (self.STATE_BYTE * max(1, len(data))).from_buffer_copy(data) if data else (self.STATE_BYTE * 1)()
        self._call(self.STATE_FUNCTIONS["deserialize"], buffer, len(data), byref(state.handle))
        return state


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
        """All inputs at once, in the order of ``input_names`` (copied)."""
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



@dataclass
class FMUState:
    """A saved FMU state (the FMU's pointer) and the time it was saved at (None: unknown)."""

    handle: c_void_p
    time: float | None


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
        self.instance: Any = None  # FMUInstance (FMI 2.0) or fmu.runtime3.FMU3Instance (FMI 3.0)
        self._setup: tuple[float, dict, dict] = (0.0, {}, {})

    def setup(self, start_time: float, parameters: Mapping[str, Any], start_values: Mapping[str, Any]) -> None:
        if self.instance is None:
            instance_class: Any = FMUInstance
            if self.fmu.fmi_version == 3:
                from fmu.runtime3 import FMU3Instance as instance_class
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
