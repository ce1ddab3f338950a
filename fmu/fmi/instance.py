"""What both FMI faces share (docs/architecture.md): :class:`FMU`, an FMI 2.0 or 3.0 ``.fmu`` file read
and extracted once, and :class:`FMUInstanceBase`, the instance life cycle over either face's functions
(:class:`fmu.fmi.runtime.FMUInstance`, :class:`fmu.fmi.runtime3.FMU3Instance`)."""

from __future__ import annotations

import numbers
import os
import tempfile
import weakref
from collections import deque
from collections.abc import Mapping
from ctypes import byref, c_char, c_size_t, c_void_p
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, platform, platform_tuple, read_model_description, sharedLibraryExtension

from fmu.errors import FMUError, UserError
from fmu.files import remove_own_folder


STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")


_WARNING = 1


class FMU:
    """An FMI 2.0 or 3.0 Co-Simulation ``.fmu``: model description read and archive extracted once."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise UserError(f"{self.path}: is a folder, not an FMU file")
        if not self.path.is_file():
            raise UserError(f"{self.path}: no such FMU file")
        unzip_dir = tempfile.mkdtemp(prefix="usv-berthing-fmu-")
        # at exit too, and Ctrl-C does not stop it; by this process only (a forked child's exit leaves it)
        self._cleanup = weakref.finalize(self, remove_own_folder, unzip_dir, os.getpid())
        try:  # the archive is read once: the model description is that of the binaries extracted with it, even
            # when the file is replaced meanwhile (another process handing out another build to the same path)
            self.unzip_dir = Path(extract(str(self.path), unzipdir=unzip_dir))
            self.model_description = self._read_description()
        except UserError:
            self._cleanup()
            raise
        except Exception as exc:  # a damaged member, an illegal path (fmpy: plain Exception), a compression zipfile lacks
            self._cleanup()
            raise UserError(f"{self.path}: not a valid FMU: {_one_line(exc)}") from exc
        md = self.model_description
        self.fmi_version: int = 3 if md.fmiVersion == "3.0" else 2
        self.model_identifier: str = md.coSimulation.modelIdentifier
        self.variables = {v.name: v for v in md.modelVariables}

    def _read_description(self) -> Any:
        """The extracted model description (fmpy's), of FMI 2.0 or 3.0 Co-Simulation (else a UserError)."""
        if not (self.unzip_dir / "modelDescription.xml").is_file():
            raise UserError(f"{self.path}: not a valid FMU: it has no modelDescription.xml")
        md = read_model_description(str(self.unzip_dir))
        if md.fmiVersion not in ("2.0", "3.0") or md.coSimulation is None:
            raise UserError(f"{self.path}: not an FMI 2.0 Co-Simulation FMU nor an FMI 3.0 one (fmiVersion {md.fmiVersion})")
        return md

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
    input_names: tuple[str, ...]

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

    def _check_inputs(self, values: Any) -> None:
        """Refuse ``values`` for ``set_inputs`` that are not one number per input: numpy would broadcast
        one value to every input (or ``np.take`` drop the extra ones) without a word."""
        if np.shape(values) != (len(self.input_names),):
            raise UserError(f"{self.name}: set_inputs takes {len(self.input_names)} values, one per input "
                            f"({', '.join(self.input_names)}), got an array of shape {np.shape(values)}")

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


@dataclass
class FMUState:
    """A saved FMU state (the FMU's pointer) and the time it was saved at (None: unknown)."""

    handle: c_void_p
    time: float | None


INT32_RANGE = (-(2**31), 2**31 - 1)  # FMI 2.0 Integer (fmi2Integer is a C int) and FMI 3.0 Int32
