"""The vessel FMU: archive, model description, equations, FMU state, reset, bad calls, leaks, CLI."""

from __future__ import annotations

import ctypes
import math
import os
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from ctypes import CFUNCTYPE, byref, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from fmu.fmi import build, description, models
from fmu.fmi.annotations import read_annotations, read_provenance
from fmu_files import corrupt_member, rewrite_fmu
from fmu.errors import FMUError, UserError
from fmu.fmi.runtime import FMUInstance
from fmu.fmi.fmu_component import FMUComponent
from fmu.fmi.instance import FMU
from fmu.twin import integrate
from fmu.vessel import DISTURBANCE_NAMES, EULER, PAPER_VESSEL, RK4, STATE_NAMES

INPUTS = ("tau_u", "tau_r") + DISTURBANCE_NAMES
OK, ERROR = 0, 3


def eq5(s: list[float], a: list[float], d: list[float], p=PAPER_VESSEL) -> list[float]:
    """The paper's discrete model, eq. (5), written out by hand (independent of fmu/twin.py)."""
    u, v, r, X, Y, psi = s
    return [
        u + (p.m22 * v * r - p.d11 * u + a[0] + d[0]) / p.m11,
        v + (-p.m11 * u * r - p.d22 * v + d[1]) / p.m22,
        r + ((p.m11 - p.m22) * u * v - p.d33 * r + a[1] + d[2]) / p.m33,
        X + math.cos(psi) * u - math.sin(psi) * v,
        Y + math.sin(psi) * u + math.cos(psi) * v,
        psi + r,
    ]


@pytest.fixture(scope="module")
def vessel(vessel_fmu_path: Path) -> FMU:
    return FMU(vessel_fmu_path)


def instance(vessel: FMU, parameters=None, start_values=None, **kwargs) -> FMUInstance:
    inst = FMUInstance(vessel, inputs=INPUTS, outputs=STATE_NAMES, **kwargs)
    inst.setup(0.0, parameters or {}, start_values or {})
    return inst


# ---------------------------------------------------------------- archive and model description


def source_files(md) -> list[str]:
    return md.buildConfigurations[0].sourceFileSets[0].sourceFiles


def test_archive_has_binary_sources_and_source_list(vessel_fmu_path: Path) -> None:
    names = set(zipfile.ZipFile(vessel_fmu_path).namelist())
    assert {"modelDescription.xml", "binaries/linux64/Vessel.so", "sources/model.c", "sources/fmi2_wrapper.c"} <= names
    md = read_model_description(str(vessel_fmu_path))
    listed = {f"sources/{f}" for f in source_files(md)}
    assert listed == {n for n in names if n.startswith("sources/") and n.endswith(".c")}


def test_sources_alone_compile_to_a_working_binary(vessel_fmu_path: Path, tmp_path: Path) -> None:
    """Another platform's view: only sources/ and the <SourceFiles> list, no fmpy headers."""
    unzipped = Path(extract(str(vessel_fmu_path), str(tmp_path / "fmu")))
    md = read_model_description(str(vessel_fmu_path))
    library = unzipped / "binaries" / "linux64" / "Vessel.so"
    library.unlink()
    sources = [str(unzipped / "sources" / f) for f in source_files(md)]
    subprocess.run(["gcc", "-shared", "-fPIC", "-I", str(unzipped / "sources"), *sources, "-o", str(library), "-lm"], check=True)
    result = simulate_fmu(str(unzipped), start_values={"tau_u": 1.0}, stop_time=1.0, output=["u"])
    assert result["u"][-1] == pytest.approx(1 / 19, rel=1e-15)


def test_fmpy_validates_and_simulates(vessel_fmu_path: Path) -> None:
    assert validate_fmu(str(vessel_fmu_path)) == []
    result = simulate_fmu(str(vessel_fmu_path), start_values={"tau_u": 1.0, "X": 9.0}, stop_time=3.0)
    assert len(result) == 4 and result["u"][1] == pytest.approx(1 / 19, rel=1e-15) and result["X"][1] == 9.0


def test_model_description_variables(vessel_fmu_path: Path) -> None:
    md = read_model_description(str(vessel_fmu_path))
    by_name = {v.name: v for v in md.modelVariables}
    assert md.coSimulation.modelIdentifier == "Vessel"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert [n for n, v in by_name.items() if v.causality == "input"] == list(INPUTS)
    assert [n for n, v in by_name.items() if v.causality == "output"] == list(STATE_NAMES)
    pose = [f"{n}0" for n in STATE_NAMES]
    assert [n for n, v in by_name.items() if v.causality == "parameter"] == [*PAPER_VESSEL.as_dict(), "h", "integrator", *pose]
    assert all(by_name[n].variability == "fixed" and float(by_name[n].start) == 0.0 for n in pose)
    assert all(by_name[n].initial == "exact" for n in STATE_NAMES)
    assert all(float(by_name[n].start) == 0.0 for n in INPUTS)
    assert {n: float(by_name[n].start) for n in PAPER_VESSEL.as_dict()} == PAPER_VESSEL.as_dict()
    assert float(by_name["h"].start) == 1.0 and by_name["integrator"].type == "Integer"
    assert {by_name[n].unit for n in ("u", "v", "X", "psi", "r", "tau_u", "tau_r")} == {"m/s", "m", "rad", "rad/s", "N", "N.m"}
    assert all(u.dependencies == [] for u in md.outputs) and len(md.outputs) == 6
    assert FMUComponent(vessel_fmu_path).feedthrough == {}


def test_spec_generates_feedthrough_initial_unknowns_and_annotations() -> None:
    """What a second model (the controller) needs from the same generator."""
    spec = description.ModelSpec(
        "Ctrl",
        "test",
        (
            description.VariableSpec("x", "input", start=0.0),
            description.VariableSpec("y", "output", initial="calculated", depends_on=("x",)),
            description.VariableSpec("limit", "parameter", start=1.0),
        ),
        annotations={"checkpoint": "run/last.pt"},
        attributes={"author": "me"},
    )
    xml = description.model_description_xml(spec, "{g}", ["model.c"])
    assert '<Unknown index="2" dependencies="1" />' in xml and "<InitialUnknowns>" in xml
    tool = ET.fromstring(xml.encode()).find("./VendorAnnotations/Tool")
    assert [child.tag for child in tool] == ["Annotations"] and 'author="me"' in xml  # FMI: one element in Tool
    assert tool.find("./Annotations/Property").attrib == {"name": "checkpoint", "value": "run/last.pt"}
    assert "offsetof(ModelVariables, y), 0," in description.variables_source(spec)  # a calculated output is never settable


# ---------------------------------------------------------------- building and the cache


def test_cached_build_is_reused_until_a_source_changes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(build.CACHE_ENV, str(tmp_path / "cache"))
    model = tmp_path / "model.c"
    shutil.copy(models.VESSEL_SOURCES[0], model)
    sources = (model, models.VESSEL_SOURCES[1])
    first = build.build_fmu(models.VESSEL_SPEC, sources, tmp_path / "a" / "vessel.fmu")
    compiled: list[str] = []
    real_compile = build.compile_library
    monkeypatch.setattr(build, "compile_library", lambda *a: compiled.append(a[-1]) or real_compile(*a))
    build.build_fmu(models.VESSEL_SPEC, sources, tmp_path / "b" / "vessel.fmu")
    assert compiled == []
    model.write_text(model.read_text() + "\n/* changed */\n")
    changed = build.build_fmu(models.VESSEL_SPEC, sources, tmp_path / "c" / "vessel.fmu")
    assert compiled == ["Vessel"]
    assert read_model_description(str(changed)).guid != read_model_description(str(first)).guid


def test_missing_compiler_is_a_user_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(build.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(UserError, match="C compiler .* not found"):
        models.build_vessel_fmu(tmp_path / "out")
    monkeypatch.delenv("CC")
    monkeypatch.setenv("PATH", str(tmp_path))  # no cc, gcc or clang
    with pytest.raises(UserError, match="no C compiler found"):
        models.build_vessel_fmu(tmp_path / "out")


def test_cli_build_prints_the_path(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from rlfd.cli import main

    assert main(["fmu", "build", "--out", str(tmp_path / "dir")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out == [str(tmp_path / "dir" / "vessel.fmu")] and validate_fmu(out[0]) == []


@pytest.mark.parametrize("problem", ["unwritable", "no-compiler"])
def test_cli_build_user_errors(problem: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    env = {**os.environ, build.CACHE_ENV: str(tmp_path / "cache")}
    out = tmp_path / "dir"
    if problem == "unwritable":
        (tmp_path / "file").write_text("")
        out = tmp_path / "file" / "dir"  # cannot be created, even by root
    else:
        env["CC"] = str(tmp_path / "no-such-cc")
    berth = Path(sys.executable).parent / "berth"
    result = subprocess.run([str(berth), "fmu", "build", "--out", str(out)], capture_output=True, text=True, env=env)
    assert result.returncode == 2 and result.stdout == ""
    assert len(result.stderr.splitlines()) == 1 and ("--out" in result.stderr or "C compiler" in result.stderr)


# ---------------------------------------------------------------- equations


def test_hand_check_from_rest(vessel: FMU) -> None:
    inst = instance(vessel, start_values={"X": 9.0, "Y": 5.0, "psi": 3 * math.pi / 2})
    inst.set_inputs(np.array([1.0, 0, 0, 0, 0]))
    inst.do_step(0.0, 1.0)
    u, v, r, X, Y, psi = inst.get_outputs()
    assert u == pytest.approx(1 / 19, rel=1e-15) and (v, r) == (0.0, 0.0)
    assert (X, Y, psi) == (9.0, 5.0, 3 * math.pi / 2)  # positions from u_0 = 0; psi unchanged, not wrapped
    inst.free()


def test_euler_h1_equals_eq5_for_any_inputs(vessel: FMU) -> None:
    rng = np.random.default_rng(5)
    inst = FMUInstance(vessel, inputs=INPUTS, outputs=STATE_NAMES)
    for trial in range(40):
        s0 = list(rng.normal(0, [1, 1, 1, 10, 10, 5]))
        a, d = list(rng.normal(0, 3, 2)), list(rng.normal(0, 3, 3))
        inst.reset() if trial else None
        inst.setup(0.0, {}, dict(zip(STATE_NAMES, s0)))
        inst.set_inputs(np.array(a + d))
        inst.do_step(0.0, 1.0)
        np.testing.assert_allclose(inst.get_outputs(), eq5(s0, a, d), rtol=1e-12, atol=1e-14)
    inst.free()


def test_psi_is_not_wrapped(vessel: FMU) -> None:
    inst = instance(vessel, start_values={"psi": 6.0, "r": 0.5})
    inst.do_step(0.0, 1.0)
    assert inst.get_outputs()[5] == pytest.approx(6.5, rel=1e-15)
    inst.free()


@pytest.mark.parametrize("integrator", [EULER, RK4])
def test_substeps_match_the_twin(vessel: FMU, integrator: int) -> None:
    """dt = 2.5 with h = 1: 3 internal steps of 2.5/3 (as fmu/twin.py integrate())."""
    s0 = np.array([0.2, 0.05, 0.1, 5.0, 3.0, 1.0])
    a, d = np.array([0.7, -0.4]), np.array([0.1, -0.2, 0.05])
    inst = instance(vessel, {"integrator": integrator}, dict(zip(STATE_NAMES, s0)), logging_on=True)
    inst.set_inputs(np.concatenate([a, d]))
    inst.do_step(0.0, 2.5)
    expected = integrate(s0, a, dt=2.5, h=1.0, integrator=integrator, disturbance=d)
    np.testing.assert_allclose(inst.get_outputs(), expected, rtol=1e-13, atol=1e-15)
    for n in (2, 4):  # and it is not another count of substeps
        other = integrate(s0, a, dt=2.5, h=2.5 / n, integrator=integrator, disturbance=d)
        assert np.abs(other - expected).max() > 1e-8
    assert any("3 internal steps" in m for _, _, m in inst.log)
    inst.free()


# ---------------------------------------------------------------- FMU state and reset


def run(inst: FMUInstance, actions: np.ndarray, t0: float) -> np.ndarray:
    out = []
    for k, a in enumerate(actions):
        inst.set_inputs(np.concatenate([a, np.zeros(3)]))
        inst.do_step(t0 + k, 1.0)
        out.append(inst.get_outputs().copy())
    return np.array(out)


def test_state_save_restore_branches(vessel: FMU) -> None:
    rng = np.random.default_rng(1)
    inst = instance(vessel, start_values={"X": 9.0, "Y": 5.0})
    run(inst, rng.uniform(-1, 1, (5, 2)), 0.0)
    saved = inst.get_state()
    branch_a, branch_b = rng.uniform(-1, 1, (10, 2)), rng.uniform(-1, 1, (10, 2))
    first = run(inst, branch_a, 5.0)
    inst.set_state(saved)
    assert inst.time == 5.0
    other = run(inst, branch_b, 5.0)
    inst.set_state(saved)
    again = run(inst, branch_a, 5.0)
    assert np.array_equal(first, again) and not np.allclose(first, other)
    inst.get_state(reuse=saved)  # overwrite in place at t = 15
    inst.set_state(saved)
    assert inst.time == 15.0 and np.array_equal(inst.get_outputs(), again[-1])
    inst.free_state(saved)
    inst.free()


def test_serialized_state_restores_in_another_instance(vessel: FMU) -> None:
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1, 1, (8, 2))
    a = instance(vessel, {"integrator": RK4}, {"X": 9.0, "Y": 1.0, "psi": math.pi})
    run(a, actions[:3], 0.0)
    state = a.get_state()
    data = a.serialize(state)
    expected = run(a, actions[3:], 3.0)
    b = FMUInstance(vessel, inputs=INPUTS, outputs=STATE_NAMES)  # fresh: only instantiated
    restored = b.deserialize(data)
    b.set_state(restored)
    assert np.array_equal(run(b, actions[3:], 3.0), expected)  # parameters (RK4) came with the state
    for s in (state,):
        a.free_state(s)
    b.free_state(restored)
    a.free()
    b.free()


@pytest.mark.parametrize("corruption", ["truncated", "empty", "magic", "foreign", "longer"])
def test_bad_serialized_state_is_rejected(vessel: FMU, corruption: str) -> None:
    inst = instance(vessel)
    state = inst.get_state()
    data = bytearray(inst.serialize(state))
    if corruption == "truncated":
        data = data[: len(data) // 2]
    elif corruption == "empty":
        data = bytearray()
    elif corruption == "magic":
        data[0] ^= 0xFF
    elif corruption == "foreign":  # the instantiation token of another FMU
        data[17] = ord("0") if data[17] != ord("0") else ord("1")
    else:
        data += b"\0" * 8
    with pytest.raises(FMUError, match="fmi2DeSerializeFMUstate"):
        inst.deserialize(bytes(data))
    inst.set_state(state)  # allowed in the error state, and it brings the instance back
    inst.do_step(0.0, 1.0)
    inst.free_state(state)
    inst.free()


def test_reset_returns_to_start_values(vessel: FMU) -> None:
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (6, 2))
    inst = instance(vessel, start_values={"X": 9.0, "Y": 5.0, "psi": 1.0})
    first = run(inst, actions, 0.0)
    inst.reset()
    inst.setup(0.0, {}, {})
    assert np.array_equal(inst.get_outputs(), np.zeros(6))  # the FMU's own start values again
    inst.reset()
    inst.setup(0.0, {}, {"X": 9.0, "Y": 5.0, "psi": 1.0})
    assert np.array_equal(run(inst, actions, 0.0), first)
    inst.free()


def test_component_reset_with_overrides(vessel_fmu_path: Path) -> None:
    comp = FMUComponent(vessel_fmu_path, name="vessel")
    comp.setup(0.0, {"integrator": EULER}, {"X": 9.0})
    comp.reset(start_values={"X": 2.0})
    assert comp.get_outputs()[3] == 2.0
    comp.reset()  # overrides were for one reset only
    assert comp.get_outputs()[3] == 9.0
    with pytest.raises(UserError, match="no parameter named 'mass'"):
        comp.reset(parameters={"mass": 1.0})
    comp.terminate()


# ---------------------------------------------------------------- bad calls and the state machine (raw fmi2)

Logger = CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p)


class Callbacks(ctypes.Structure):
    _fields_ = [("logger", Logger), ("allocateMemory", c_void_p), ("freeMemory", c_void_p), ("stepFinished", c_void_p), ("env", c_void_p)]


class Raw:
    """The FMU's C functions called directly, null pointers and all; messages collected."""

    def __init__(self, fmu: FMU) -> None:
        self.lib = ctypes.CDLL(str(fmu.unzip_dir / "binaries" / "linux64" / "Vessel.so"))
        self.guid = fmu.model_description.guid.encode()
        self.messages: list[tuple[int, str]] = []
        self.callbacks = Callbacks(Logger(lambda env, name, status, cat, msg: self.messages.append((status, msg.decode()))))
        L = self.lib
        L.fmi2Instantiate.restype = c_void_p
        L.fmi2Instantiate.argtypes = [c_char_p, c_int, c_char_p, c_char_p, c_void_p, c_int, c_int]
        for f in ("SetupExperiment",):
            getattr(L, "fmi2" + f).argtypes = [c_void_p, c_int, c_double, c_double, c_int, c_double]
        for f in ("EnterInitializationMode", "ExitInitializationMode", "Terminate", "Reset", "CancelStep"):
            getattr(L, "fmi2" + f).argtypes = [c_void_p]
        for f, t in (("Real", c_double), ("Integer", c_int), ("Boolean", c_int)):
            getattr(L, "fmi2Get" + f).argtypes = [c_void_p, c_void_p, c_size_t, c_void_p]
            getattr(L, "fmi2Set" + f).argtypes = [c_void_p, c_void_p, c_size_t, c_void_p]
        L.fmi2DoStep.argtypes = [c_void_p, c_double, c_double, c_int]
        L.fmi2GetFMUstate.argtypes = [c_void_p, c_void_p]
        L.fmi2SetFMUstate.argtypes = [c_void_p, c_void_p]
        L.fmi2FreeFMUstate.argtypes = [c_void_p, c_void_p]
        L.fmi2FreeInstance.argtypes = [c_void_p]
        self.c = self.instantiate()

    def instantiate(self, guid: bytes | None = None, kind: int = 1, name: bytes | None = b"raw", callbacks=True) -> int | None:
        cb = byref(self.callbacks) if callbacks else None
        return self.lib.fmi2Instantiate(name, kind, guid or self.guid, b"", cb, 0, 0)

    def __getattr__(self, name: str):
        function = getattr(self.lib, "fmi2" + name)
        return lambda *args: function(self.c, *args)

    def init(self) -> None:
        assert self.SetupExperiment(0, 0.0, 0.0, 0, 0.0) == OK
        assert self.EnterInitializationMode() == OK and self.ExitInitializationMode() == OK

    def set_real(self, vr: int, value: float) -> int:
        return self.SetReal((c_uint * 1)(vr), 1, (c_double * 1)(value))

    def get_real(self, vr: int) -> tuple[int, float]:
        out = (c_double * 1)(-7.0)
        return self.GetReal((c_uint * 1)(vr), 1, out), out[0]

    def last_error(self) -> str:
        return next(m for s, m in reversed(self.messages) if s == ERROR)

    def in_error_state(self) -> bool:
        """Probe without leaving it: doStep refused, getters and reset allowed (FMI 2.0 state table)."""
        refused = self.DoStep(0.0, 1.0, 1) == ERROR and "not allowed in state Error" in self.last_error()
        return refused and self.get_real(1)[0] == OK

    def free(self) -> None:
        self.lib.fmi2FreeInstance(self.c)


VR = {name: models.VESSEL_SPEC.value_reference(name) for name in (*STATE_NAMES, *INPUTS, "m11", "h", "integrator")}
NAN, INF = float("nan"), float("inf")

BAD_CALLS = {
    # name: (setup before the call: "init" or "instantiated", the call, expected message fragment)
    "unknown vr get": ("init", lambda r: r.get_real(999)[0], "unknown value reference 999"),
    "unknown vr set": ("init", lambda r: r.set_real(0, 1.0), "unknown value reference 0"),
    "integer vr as real": ("init", lambda r: r.get_real(VR["integrator"])[0], "is not of this type"),
    "boolean vr": ("init", lambda r: r.GetBoolean((c_uint * 1)(1), 1, (c_int * 1)()), "no variables of this type"),
    "nan input": ("init", lambda r: r.set_real(VR["tau_u"], NAN), "tau_u = nan is not finite"),
    "inf input": ("init", lambda r: r.set_real(VR["tau_r"], -INF), "tau_r = -inf is not finite"),
    "nan parameter": ("instantiated", lambda r: r.set_real(VR["m11"], NAN), "m11 = nan is not finite"),
    "inf start value": ("instantiated", lambda r: r.set_real(VR["X"], INF), "X = inf is not finite"),
    "integrator out of range": ("instantiated", lambda r: r.SetInteger((c_uint * 1)(VR["integrator"]), 1, (c_int * 1)(2)), "outside [0, 1]"),
    "parameter after init": ("init", lambda r: r.set_real(VR["m11"], 20.0), "m11 cannot be set in state StepComplete"),
    "output after init": ("init", lambda r: r.set_real(VR["u"], 1.0), "u cannot be set in state StepComplete"),
    "doStep before init": ("instantiated", lambda r: r.DoStep(0.0, 1.0, 1), "fmi2DoStep: not allowed in state Instantiated"),
    "doStep zero step": ("init", lambda r: r.DoStep(0.0, 0.0, 1), "must be positive and finite"),
    "doStep negative step": ("init", lambda r: r.DoStep(0.0, -1.0, 1), "must be positive and finite"),
    "doStep nan step": ("init", lambda r: r.DoStep(0.0, NAN, 1), "must be positive and finite"),
    "doStep inf step": ("init", lambda r: r.DoStep(0.0, INF, 1), "must be positive and finite"),
    "doStep wrong time": ("init", lambda r: r.DoStep(3.0, 1.0, 1), "differs from the FMU time"),
    "doStep too many substeps": ("init", lambda r: r.DoStep(0.0, 1e12, 1), "internal steps"),
    "null vr": ("init", lambda r: r.GetReal(None, 2, (c_double * 2)()), "argument vr[] is NULL"),
    "null value": ("init", lambda r: r.SetReal((c_uint * 1)(VR["tau_u"]), 1, None), "argument value[] is NULL"),
    "null FMU state": ("init", lambda r: r.SetFMUstate(None), "argument FMUstate is NULL"),
    "setupExperiment after init": ("init", lambda r: r.SetupExperiment(0, 0.0, 0.0, 0, 0.0), "not allowed in state StepComplete"),
    "terminate before init": ("instantiated", lambda r: r.Terminate(), "fmi2Terminate: not allowed in state Instantiated"),
    "exit init twice": ("init", lambda r: r.ExitInitializationMode(), "not allowed in state StepComplete"),
    "cancelStep": ("init", lambda r: r.CancelStep(), "fmi2CancelStep: not allowed"),
}


@pytest.mark.parametrize("case", sorted(BAD_CALLS))
def test_bad_call_returns_error_logs_and_enters_error_state(vessel: FMU, case: str) -> None:
    setup, call, fragment = BAD_CALLS[case]
    raw = Raw(vessel)
    if setup == "init":
        raw.init()
    before = raw.get_real(VR["u"])[1] if setup == "init" else None
    assert call(raw) == ERROR
    assert fragment in raw.last_error()
    assert raw.in_error_state()
    if before is not None:
        assert raw.get_real(VR["u"])[1] == before  # nothing was written
    assert raw.Reset() == OK  # fmi2Reset leaves the error state
    raw.init()
    assert raw.DoStep(0.0, 1.0, 1) == OK
    raw.free()


def test_set_is_atomic(vessel: FMU) -> None:
    """A rejected fmi2SetReal writes none of its values, not even the valid ones before the bad one."""
    raw = Raw(vessel)
    raw.init()
    vrs = (c_uint * 2)(VR["tau_u"], VR["tau_r"])
    assert raw.SetReal(vrs, 2, (c_double * 2)(0.5, NAN)) == ERROR
    assert raw.get_real(VR["tau_u"]) == (OK, 0.0)
    raw.free()


def test_bad_parameters_fail_at_exit_initialization(vessel: FMU) -> None:
    raw = Raw(vessel)
    assert raw.set_real(VR["m11"], 0.0) == OK and raw.EnterInitializationMode() == OK
    assert raw.ExitInitializationMode() == ERROR and "m11 = 0 must be positive" in raw.last_error()
    assert raw.in_error_state()
    raw.Reset()
    assert raw.set_real(VR["h"], -1.0) == OK and raw.EnterInitializationMode() == OK
    assert raw.ExitInitializationMode() == ERROR and "h = -1 must be positive" in raw.last_error()
    raw.free()


def test_null_component_and_bad_instantiation(vessel: FMU) -> None:
    raw = Raw(vessel)
    L = raw.lib
    assert L.fmi2DoStep(None, 0.0, 1.0, 1) == ERROR
    assert L.fmi2GetReal(None, (c_uint * 1)(1), 1, (c_double * 1)()) == ERROR
    assert L.fmi2Reset(None) == ERROR
    L.fmi2FreeInstance(None)  # a no-op
    assert raw.instantiate(guid=b"{not-the-guid}") is None and "does not match" in raw.last_error()
    assert raw.instantiate(kind=0) is None and "Co-Simulation only" in raw.last_error()
    assert raw.instantiate(name=b"") is None and "non-empty" in raw.last_error()
    assert raw.instantiate(callbacks=False) is None
    raw.free()


def test_damaged_archive_or_missing_binary_is_a_user_error(vessel_fmu_path: Path, tmp_path: Path) -> None:
    """The runtime itself names the file: a corrupt member fails at FMU(), a missing binary at instantiation."""
    binary = next(n for n in zipfile.ZipFile(vessel_fmu_path).namelist() if n.endswith(".so"))
    crc = corrupt_member(vessel_fmu_path, tmp_path / "crc.fmu", binary)
    with pytest.raises(UserError, match="crc.fmu: not a valid FMU"):
        FMU(crc)
    nobin = rewrite_fmu(vessel_fmu_path, tmp_path / "nobin.fmu", lambda name, data: None if name.startswith("binaries/") else data)
    loaded = FMU(nobin)  # the model description alone is readable
    assert loaded.model_identifier and not loaded.binary.exists()
    with pytest.raises(UserError, match="nobin.fmu: the FMU has no binary for"):
        FMUInstance(loaded)
    FMUInstance(vessel_fmu_path).free()  # the intact FMU instantiates


def test_illegal_member_path_is_a_user_error_and_leaves_no_extraction(vessel_fmu_path: Path, tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    bad = tmp_path / "backslash.fmu"
    with zipfile.ZipFile(vessel_fmu_path) as zin, zipfile.ZipFile(bad, "w") as zout:
        for name in zin.namelist():
            zout.writestr(name, zin.read(name))
        zout.writestr("documentation\\notes.txt", "fmpy refuses backslashes")
    temp = tmp_path / "temp"  # this test's own temporary folder: other test processes extract FMUs meanwhile
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    with pytest.raises(UserError, match="backslash.fmu: not a valid FMU: Illegal path"):
        FMU(bad)
    assert not any(temp.iterdir())


def test_annotations_of_the_old_layout_and_bad_provenance(tmp_path: Path) -> None:
    """FMUs exported before the <Annotations> wrapper keep their provenance; a non-object is refused."""
    def fmu_with(tool_body: str, name: str) -> Path:
        path = tmp_path / name
        with zipfile.ZipFile(path, "w") as archive:
            archive.writestr("modelDescription.xml", '<fmiModelDescription fmiVersion="2.0"><VendorAnnotations>'
                             f'<Tool name="usv-berthing">{tool_body}</Tool></VendorAnnotations></fmiModelDescription>')
        return path

    old = fmu_with('<Property name="provenance" value="{&quot;seed&quot;: 3}"/>', "old.fmu")
    assert read_provenance(old) == {"seed": 3}
    with pytest.raises(UserError, match="not a JSON object"):
        read_provenance(fmu_with('<Annotations><Property name="provenance" value="[1]"/></Annotations>', "list.fmu"))
    with pytest.raises(UserError, match="not JSON"):
        read_provenance(fmu_with('<Annotations><Property name="provenance" value="{"/></Annotations>', "broken.fmu"))
    assert read_provenance(fmu_with("", "none.fmu")) == {}


def test_state_machine_after_terminate_and_after_error(vessel: FMU) -> None:
    raw = Raw(vessel)
    raw.init()
    saved = c_void_p()
    assert raw.DoStep(0.0, 1.0, 1) == OK and raw.GetFMUstate(byref(saved)) == OK
    assert raw.Terminate() == OK
    assert raw.DoStep(1.0, 1.0, 1) == ERROR and raw.get_real(VR["u"])[0] == OK  # getters allowed when terminated
    assert raw.in_error_state()
    assert raw.set_real(VR["tau_u"], 1.0) == ERROR  # setters are not allowed in the error state
    assert raw.SetFMUstate(saved) == OK  # restoring a state saved before the error is allowed
    assert raw.DoStep(1.0, 1.0, 1) == OK  # ...and the instance is usable again (StepComplete at t = 1)
    assert raw.FreeFMUstate(byref(saved)) == OK and saved.value is None
    raw.free()


def test_output_start_values_settable_in_initialization_mode(vessel: FMU) -> None:
    raw = Raw(vessel)
    assert raw.set_real(VR["X"], 9.0) == OK and raw.EnterInitializationMode() == OK
    assert raw.set_real(VR["Y"], 5.0) == OK and raw.get_real(VR["X"]) == (OK, 9.0)
    assert raw.ExitInitializationMode() == OK and raw.get_real(VR["Y"]) == (OK, 5.0)
    raw.free()


@pytest.mark.parametrize("order", ["parameter", "output", "parameter_last"])
def test_start_pose_parameters_set_the_start_values(vessel: FMU, order: str) -> None:
    """X0 ... psi0 (what SSP parameter sets and libcosim can set) and the outputs' exact start values
    (what fmpy's start_values set) both give the start pose; the value set last wins."""
    pose = dict(zip(STATE_NAMES, (0.1, -0.02, 0.03, 9.0, 5.0, 4.712389)))
    params = {f"{n}0": x for n, x in pose.items()}
    inst = FMUInstance(vessel, "vessel", inputs=INPUTS, outputs=STATE_NAMES)
    if order == "parameter":
        inst.setup(parameters=params)
    elif order == "output":
        inst.setup(start_values=pose)
    else:
        inst.setup(parameters=params, start_values={"X": 1.0})  # parameters first, then start values
        assert inst.get_outputs()[3] == 1.0
        inst.reset()
        for name, value in {"X": 1.0, **params}.items():
            inst.set_value(name, value)
        inst._call("fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0)
        inst._call("fmi2EnterInitializationMode")
        inst._call("fmi2ExitInitializationMode")
    assert list(inst.get_outputs()) == list(pose.values())
    inst.do_step(0.0, 1.0)
    assert np.array_equal(inst.get_outputs(), integrate(np.array(list(pose.values())), np.zeros(2)))
    inst.reset()
    inst.setup()
    assert not inst.get_outputs().any()  # fmi2Reset: back to zero
    inst.free()


def test_fmu_error_names_component_time_and_message(vessel: FMU) -> None:
    inst = instance(vessel, instance_name="ship")
    inst.do_step(0.0, 1.0)
    with pytest.raises(FMUError) as info:
        inst.set_inputs(np.array([NAN, 0, 0, 0, 0]))
    assert (info.value.component, info.value.time) == ("ship", 1.0)
    assert "fmi2SetReal returned fmi2Error: fmi2SetReal: tau_u = nan is not finite" in info.value.message
    inst.reset()
    with pytest.raises(UserError, match="no start value named 'speed'"):
        inst.setup(0.0, {}, {"speed": 1.0})  # a bad name is caught before the FMU is called
    inst.setup(0.0)  # so the instance is still usable
    inst.free()


# ---------------------------------------------------------------- leaks


def rss_kib() -> int:
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmRSS"))


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
def test_instantiate_free_cycles_do_not_grow_memory(vessel: FMU) -> None:
    raw = Raw(vessel)
    raw.free()
    L = raw.lib
    L.fmi2SerializedFMUstateSize.argtypes = [c_void_p, c_void_p, c_void_p]

    def cycle() -> None:
        c = raw.instantiate()
        raw.c = c
        raw.init()
        state = c_void_p()
        raw.DoStep(0.0, 1.0, 1)
        raw.GetFMUstate(byref(state))
        raw.FreeFMUstate(byref(state))
        raw.set_real(999, 1.0)  # an error, too
        L.fmi2FreeInstance(c)
        raw.messages.clear()

    for _ in range(2000):
        cycle()
    before = rss_kib()
    for _ in range(20000):
        cycle()
    assert rss_kib() - before < 2048  # a 300-byte leak per cycle would be ~6 MiB


DRIVER = r"""
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include "fmi2Functions.h"
static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {}
int main(int argc, char **argv) {
    void *lib = dlopen(argv[1], RTLD_NOW);
    if (!lib) return 2;
#define F(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name)
    F(fmi2Instantiate); F(fmi2FreeInstance); F(fmi2SetupExperiment); F(fmi2EnterInitializationMode);
    F(fmi2ExitInitializationMode); F(fmi2DoStep); F(fmi2SetReal); F(fmi2GetReal); F(fmi2Reset);
    F(fmi2GetFMUstate); F(fmi2SetFMUstate); F(fmi2FreeFMUstate); F(fmi2SerializedFMUstateSize);
    F(fmi2SerializeFMUstate); F(fmi2DeSerializeFMUstate); F(fmi2Terminate);
    fmi2CallbackFunctions cb = {logger, NULL, NULL, NULL, NULL};
    int failures = 0;
    for (int k = 0; k < 30; k++) {
        if (fmi2Instantiate("x", fmi2CoSimulation, "{wrong}", "", &cb, 0, 0) != NULL) failures++;
        fmi2Component c = fmi2Instantiate("driver", fmi2CoSimulation, argv[2], "", &cb, 0, 1);
        if (!c) return 3;
        fmi2ValueReference vr[6] = {1, 2, 3, 4, 5, 6}, bad[2] = {7, 1000};
        fmi2Real x[6] = {0.1, 0, 0, 9, 5, 4.7}, y[6], nan2[2] = {1.0, NAN};
        failures += fmi2DoStep(c, 0, 1, 1) != fmi2Error;
        fmi2Reset(c);
        fmi2SetupExperiment(c, 0, 0, 0, 0, 0);
        fmi2SetReal(c, vr, 6, x);
        fmi2EnterInitializationMode(c);
        fmi2ExitInitializationMode(c);
        failures += fmi2SetReal(c, bad, 2, x) != fmi2Error;
        fmi2Reset(c); fmi2EnterInitializationMode(c); fmi2ExitInitializationMode(c);
        failures += fmi2SetReal(c, vr, 2, nan2) != fmi2Error;
        failures += fmi2GetReal(c, NULL, 6, y) != fmi2Error;
        fmi2Reset(c); fmi2EnterInitializationMode(c); fmi2ExitInitializationMode(c);
        fmi2FMUstate s = NULL, t = NULL;
        for (int i = 0; i < 5; i++) fmi2DoStep(c, i, 1, 1);
        fmi2GetFMUstate(c, &s);
        fmi2GetFMUstate(c, &s); /* re-use */
        size_t n = 0;
        fmi2SerializedFMUstateSize(c, s, &n);
        fmi2Byte buffer[4096];
        if (n > sizeof buffer) return 4;
        fmi2SerializeFMUstate(c, s, buffer, n);
        failures += fmi2SerializeFMUstate(c, s, buffer, n - 1) != fmi2Error;
        fmi2SetFMUstate(c, s);
        failures += fmi2DeSerializeFMUstate(c, buffer, n / 2, &t) != fmi2Error;
        fmi2SetFMUstate(c, s);
        fmi2DeSerializeFMUstate(c, buffer, n, &t);
        fmi2SetFMUstate(c, t);
        fmi2GetReal(c, vr, 6, y);
        fmi2DoStep(c, 5, 2.5, 1);
        fmi2FreeFMUstate(c, &s);
        fmi2FreeFMUstate(c, &t);
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    dlclose(lib);
    return failures;
}
"""


@pytest.mark.skipif(shutil.which("valgrind") is None or shutil.which("gcc") is None, reason="needs valgrind and gcc")
def test_valgrind_finds_no_leaks_or_bad_accesses(vessel: FMU, tmp_path: Path) -> None:
    (tmp_path / "driver.c").write_text(DRIVER)
    headers = Path(build.__file__).parent.parent / "c"  # any dir: the FMI headers come from the FMU's sources/
    sources = vessel.unzip_dir / "sources"
    subprocess.run(["gcc", "-g", "-I", str(sources), "-o", str(tmp_path / "driver"), str(tmp_path / "driver.c"), "-ldl"], check=True, cwd=headers)
    library = vessel.unzip_dir / "binaries" / "linux64" / "Vessel.so"
    command = ["valgrind", "--leak-check=full", "--errors-for-leak-kinds=definite,indirect", "--error-exitcode=99", "-q"]
    result = subprocess.run([*command, str(tmp_path / "driver"), str(library), vessel.model_description.guid], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]


# ---------------------------------------------------------------- a second model on the same wrapper

FEEDTHROUGH_CONFIG = """
#include "variables.h"
typedef struct { double previous; } ModelInternal;
"""

FEEDTHROUGH_MODEL = r"""
#include "model.h"
void model_reset(ModelInstance *comp) { comp->d.internal.previous = 0.0; }
void model_variables_set(ModelInstance *comp, const fmi2ValueReference vr[], size_t nvr) { (void)comp; (void)vr; (void)nvr; }
fmi2Status model_exit_initialization(ModelInstance *comp) { comp->d.internal.previous = 0.0; return fmi2OK; }
fmi2Status model_calculate_outputs(ModelInstance *comp) {
    ModelVariables *v = &comp->d.v;
    const double y = v->gain * v->x + v->previous_weight * comp->d.internal.previous;
    v->y = y > v->limit ? v->limit : y < -v->limit ? -v->limit : y;
    v->calls += 1;
    return fmi2OK;
}
fmi2Status model_do_step(ModelInstance *comp, double t, double dt) {
    (void)t; (void)dt;
    comp->d.internal.previous = comp->d.v.y;  /* outputs are fresh here: the wrapper calculated them */
    return fmi2OK;
}
"""


def test_wrapper_serves_a_feedthrough_model(tmp_path: Path) -> None:
    """What the controller FMU needs: outputs computed on demand from inputs, internal state advanced
    in doStep, Real and Integer parameters, extra sources, provenance annotations."""
    (tmp_path / "config.h").write_text(FEEDTHROUGH_CONFIG)
    (tmp_path / "model.c").write_text(FEEDTHROUGH_MODEL)
    spec = description.ModelSpec(
        "Gain",
        "y = clip(gain x + w y_prev)",
        (
            description.VariableSpec("x", "input", start=0.0),
            description.VariableSpec("y", "output", initial="calculated", depends_on=("x",)),
            description.VariableSpec("gain", "parameter", start=2.0),
            description.VariableSpec("previous_weight", "parameter", start=0.5),
            description.VariableSpec("limit", "parameter", start=10.0),
            description.VariableSpec("calls", "local", type="Integer", variability="discrete", initial="exact", start=0),
        ),
        annotations={"checkpoint": "runs/x/last.pt", "seed": "3"},
    )
    path = build.build_fmu(spec, [tmp_path / "model.c", tmp_path / "config.h"], tmp_path / "gain.fmu", use_cache=False)
    assert validate_fmu(str(path)) == []  # FMI allows one element in VendorAnnotations/Tool: both sit in one wrapper
    assert read_annotations(path) == {"checkpoint": "runs/x/last.pt", "seed": "3"}
    comp = FMUComponent(path, name="ctrl")
    assert comp.feedthrough == {"y": ("x",)}
    comp.setup(0.0, {"limit": 3.0}, {})
    inst = comp.instance
    comp.set_inputs(np.array([1.0]))
    assert comp.get_outputs()[0] == 2.0  # fresh after set, before any step
    comp.set_inputs(np.array([1.25]))
    assert comp.get_outputs()[0] == 2.5
    calls = inst.get_value("calls")
    comp.get_outputs()
    assert inst.get_value("calls") == calls  # lazy: no inputs changed, no recalculation
    comp.do_step(0.0, 1.0)  # previous := 2.5
    assert comp.get_outputs()[0] == 2.5 and inst.get_value("calls") == calls  # the step's output stands until an input is set
    comp.set_inputs(np.array([1.25]))
    assert comp.get_outputs()[0] == 3.0  # 2.5 + 0.5 * 2.5 = 3.75, clipped at limit 3
    comp.set_inputs(np.array([0.0]))
    assert comp.get_outputs()[0] == 1.25
    comp.terminate()
