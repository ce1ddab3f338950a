"""The second check of ``scripts/fuzz_fmi.py``: N instantiate/free cycles of an FMU's normal (unsanitized)
binary through ctypes, FMI 2.0 or 3.0 (initialize, step, FMU states, serialization, an error, reset), and the
growth of this process's resident memory. ``scripts/fuzz_fmi.py --rss-cycles N`` runs it after the fuzzing;
``tests/test_fuzz_fmi.py`` with 10,000 cycles."""

from __future__ import annotations

import contextlib
import ctypes
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterator, Sequence
from ctypes import CFUNCTYPE, POINTER, byref, c_bool, c_char, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

RSS_LIMIT_KIB = 5 * 1024  # growth over the cycles that fails the check


_LOGGER = CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p)


class _Callbacks(ctypes.Structure):
    _fields_ = [("logger", _LOGGER), ("allocateMemory", c_void_p), ("freeMemory", c_void_p),
                ("stepFinished", c_void_p), ("componentEnvironment", c_void_p)]


def rss_kib() -> int:
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmRSS"))


@dataclass
class _Io:
    """The value references and values a cycle sets and gets: the model's real inputs and outputs, and one
    unknown value reference (an error)."""

    in_vr: Any
    in_values: Any
    n_in: int
    out_vr: Any
    out_values: Any
    n_out: int
    bad_vr: Any = field(default_factory=lambda: (c_uint * 1)(99999))
    bad_value: Any = field(default_factory=lambda: (c_double * 1)(1.0))


@dataclass
class _States:
    """FMU states of a cycle: three left to the free of the instance, one serialized and restored."""

    kept: list = field(default_factory=lambda: [c_void_p() for _ in range(3)])
    temporary: Any = field(default_factory=c_void_p)
    restored: Any = field(default_factory=c_void_p)
    size: Any = field(default_factory=c_size_t)
    buffer: Any = field(default_factory=lambda: (c_char * 65536)())


def _io(md: Any, real: str) -> _Io:
    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input" and v.type == real]
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == real]
    n_in, n_out = len(inputs), len(outputs)
    return _Io((c_uint * n_in)(*inputs), (c_double * n_in)(*([0.1] * n_in)), n_in,
               (c_uint * n_out)(*outputs), (c_double * n_out)(), n_out)


@contextlib.contextmanager
def _binary(fmu_path: Path, fmi_version: int, signatures: Sequence[tuple[str, Any, list]]) -> Iterator[tuple[Any, Any]]:
    """(model description, the FMU's normal binary loaded with ``signatures`` bound), extracted to a
    temporary folder that goes when the block ends."""
    import fmpy
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path))
    work = Path(tempfile.mkdtemp(prefix=f"fuzz-rss{'3' if fmi_version == 3 else ''}-"))
    try:
        with zipfile.ZipFile(fmu_path) as archive:
            archive.extractall(work)
        platform = fmpy.platform_tuple if fmi_version == 3 else fmpy.platform
        lib = ctypes.CDLL(str(work / "binaries" / platform / (md.coSimulation.modelIdentifier + fmpy.sharedLibraryExtension)))
        for name, restype, argtypes in signatures:
            function = getattr(lib, name)
            function.restype, function.argtypes = restype, argtypes
        yield md, lib
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _growth(cycle: Callable[[], None], cycles: int, warmup: int) -> int:
    """RSS growth (KiB) over ``cycles`` cycles after ``warmup`` (allocator pools and lazily loaded code)."""
    for _ in range(warmup):
        cycle()
    before = rss_kib()
    for _ in range(cycles):
        cycle()
    return rss_kib() - before


FMI2_SIGNATURES = (
    ("fmi2Instantiate", c_void_p, [c_char_p, c_int, c_char_p, c_char_p, POINTER(_Callbacks), c_int, c_int]),
    ("fmi2FreeInstance", None, [c_void_p]),
    ("fmi2SetupExperiment", c_int, [c_void_p, c_int, c_double, c_double, c_int, c_double]),
    ("fmi2EnterInitializationMode", c_int, [c_void_p]),
    ("fmi2ExitInitializationMode", c_int, [c_void_p]),
    ("fmi2SetReal", c_int, [c_void_p, c_void_p, c_size_t, c_void_p]),
    ("fmi2GetReal", c_int, [c_void_p, c_void_p, c_size_t, c_void_p]),
    ("fmi2DoStep", c_int, [c_void_p, c_double, c_double, c_int]),
    ("fmi2GetFMUstate", c_int, [c_void_p, c_void_p]),
    ("fmi2FreeFMUstate", c_int, [c_void_p, c_void_p]),
    ("fmi2SerializedFMUstateSize", c_int, [c_void_p, c_void_p, c_void_p]),
    ("fmi2SerializeFMUstate", c_int, [c_void_p, c_void_p, c_void_p, c_size_t]),
    ("fmi2DeSerializeFMUstate", c_int, [c_void_p, c_void_p, c_size_t, c_void_p]),
    ("fmi2Reset", c_int, [c_void_p]),
)


def instantiate_free_cycles(fmu_path: Path, cycles: int, warmup: int = 500) -> tuple[int, int]:
    """``cycles`` instantiate/free cycles of the normal FMU binary through ctypes: (RSS growth KiB, errors seen).

    Each cycle: instantiate, initialize, set inputs, two steps, read the outputs, five FMU states (two
    freed, three left to fmi2FreeInstance), serialize and deserialize one, an erroneous
    call (unknown value reference), reset, a NULL-argument call, free. The growth is measured after
    ``warmup`` cycles, so allocator pools and lazily loaded code do not count."""
    with _binary(fmu_path, 2, FMI2_SIGNATURES) as (md, lib):
        io, st, messages = _io(md, "Real"), _States(), [0]

        @_LOGGER
        def logger(env, name, status, category, message):  # noqa: ARG001
            messages[0] += 1

        callbacks = _Callbacks(logger, None, None, None, None)
        guid, name = md.guid.encode(), b"rss"

        def cycle() -> None:
            c = lib.fmi2Instantiate(name, 1, guid, b"", byref(callbacks), 0, 0)
            assert c, "fmi2Instantiate failed"
            lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0)
            lib.fmi2EnterInitializationMode(c)
            lib.fmi2ExitInitializationMode(c)
            lib.fmi2SetReal(c, io.in_vr, io.n_in, io.in_values)
            lib.fmi2DoStep(c, 0.0, 0.5, 1)
            lib.fmi2DoStep(c, 0.5, 0.5, 1)
            lib.fmi2GetReal(c, io.out_vr, io.n_out, io.out_values)
            st.temporary.value = st.restored.value = None
            for state in st.kept:  # left to fmi2FreeInstance
                state.value = None
                lib.fmi2GetFMUstate(c, byref(state))
            lib.fmi2GetFMUstate(c, byref(st.temporary))
            lib.fmi2SerializedFMUstateSize(c, st.temporary, byref(st.size))
            lib.fmi2SerializeFMUstate(c, st.temporary, st.buffer, st.size.value)
            lib.fmi2DeSerializeFMUstate(c, st.buffer, st.size.value, byref(st.restored))
            lib.fmi2FreeFMUstate(c, byref(st.temporary))
            lib.fmi2FreeFMUstate(c, byref(st.restored))
            lib.fmi2SetReal(c, io.bad_vr, 1, io.bad_value)  # an error: unknown value reference
            lib.fmi2Reset(c)
            lib.fmi2GetReal(c, None, 1, io.out_values)  # an error: NULL vr with nvr = 1
            lib.fmi2FreeInstance(c)

        return _growth(cycle, cycles, warmup), messages[0]


_LOGGER3 = CFUNCTYPE(None, c_void_p, c_int, c_char_p, c_char_p)
FMI3_SIGNATURES = (
    ("fmi3InstantiateCoSimulation", c_void_p, [c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_bool, c_bool,
                                               c_void_p, c_size_t, c_void_p, _LOGGER3, c_void_p]),
    ("fmi3FreeInstance", None, [c_void_p]),
    ("fmi3EnterInitializationMode", c_int, [c_void_p, c_bool, c_double, c_double, c_bool, c_double]),
    ("fmi3ExitInitializationMode", c_int, [c_void_p]),
    ("fmi3SetFloat64", c_int, [c_void_p, c_void_p, c_size_t, c_void_p, c_size_t]),
    ("fmi3GetFloat64", c_int, [c_void_p, c_void_p, c_size_t, c_void_p, c_size_t]),
    ("fmi3DoStep", c_int, [c_void_p, c_double, c_double, c_bool, c_void_p, c_void_p, c_void_p, c_void_p]),
    ("fmi3GetFMUState", c_int, [c_void_p, c_void_p]),
    ("fmi3FreeFMUState", c_int, [c_void_p, c_void_p]),
    ("fmi3SerializedFMUStateSize", c_int, [c_void_p, c_void_p, c_void_p]),
    ("fmi3SerializeFMUState", c_int, [c_void_p, c_void_p, c_void_p, c_size_t]),
    ("fmi3DeserializeFMUState", c_int, [c_void_p, c_void_p, c_size_t, c_void_p]),
    ("fmi3Reset", c_int, [c_void_p]),
)


def instantiate_free_cycles3(fmu_path: Path, cycles: int, warmup: int = 500) -> tuple[int, int]:
    """:func:`instantiate_free_cycles` for an FMI 3.0 FMU (the same cycle through the fmi3 functions)."""
    with _binary(fmu_path, 3, FMI3_SIGNATURES) as (md, lib):
        io, st, messages = _io(md, "Float64"), _States(), [0]

        @_LOGGER3
        def logger(env, status, category, message):  # noqa: ARG001
            messages[0] += 1

        token, name = md.guid.encode(), b"rss"
        flags, last = [c_bool() for _ in range(3)], c_double()

        def cycle() -> None:
            c = lib.fmi3InstantiateCoSimulation(name, token, b"", False, False, False, False, None, 0, None, logger, None)
            assert c, "fmi3InstantiateCoSimulation failed"
            lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0)
            lib.fmi3ExitInitializationMode(c)
            lib.fmi3SetFloat64(c, io.in_vr, io.n_in, io.in_values, io.n_in)
            lib.fmi3DoStep(c, 0.0, 0.5, True, *(byref(f) for f in flags), byref(last))
            lib.fmi3DoStep(c, 0.5, 0.5, True, *(byref(f) for f in flags), byref(last))
            lib.fmi3GetFloat64(c, io.out_vr, io.n_out, io.out_values, io.n_out)
            st.temporary.value = st.restored.value = None
            for state in st.kept:  # left to fmi3FreeInstance
                state.value = None
                lib.fmi3GetFMUState(c, byref(state))
            lib.fmi3GetFMUState(c, byref(st.temporary))
            lib.fmi3SerializedFMUStateSize(c, st.temporary, byref(st.size))
            lib.fmi3SerializeFMUState(c, st.temporary, st.buffer, st.size.value)
            lib.fmi3DeserializeFMUState(c, st.buffer, st.size.value, byref(st.restored))
            lib.fmi3FreeFMUState(c, byref(st.temporary))
            lib.fmi3FreeFMUState(c, byref(st.restored))
            lib.fmi3SetFloat64(c, io.bad_vr, 1, io.bad_value, 1)  # an error: unknown value reference
            lib.fmi3Reset(c)
            lib.fmi3GetFloat64(c, None, 1, io.out_values, 1)  # an error: NULL valueReferences with nValueReferences = 1
            lib.fmi3FreeInstance(c)

        return _growth(cycle, cycles, warmup), messages[0]
