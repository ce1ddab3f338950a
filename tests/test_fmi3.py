"""FMI 3.0 beside FMI 2.0 (docs/export.md): the vessel and the controller built from the same model
code with the FMI 3.0 face (fmu/c/common/fmi3_wrapper.c). They validate (fmpy validate, the FMI 3.0
schema), keep names, units and value references, carry buildDescription.xml, sources and provenance;
fmpy's FMI 3.0 simulation equals the FMI 2.0 one bit for bit; the feedthrough controller answers a
get right after a set; closed loops in ``berth simulate --system`` are the same with FMI 2.0, FMI 3.0
and mixed FMUs; bad and out-of-order calls return fmi3Error with a message."""

from __future__ import annotations

import ctypes
import math
import os
import shutil
import zipfile
from ctypes import byref, c_bool, c_double, c_int32, c_size_t, c_uint, c_uint8, c_void_p
from pathlib import Path

import numpy as np
import pytest
import torch

from fmu.fmi.models import build_vessel_fmu
from fmu.fmi.runtime import FMUInstance
from fmu.fmi.runtime3 import FMU3Instance
from fmu.trajectory import TRAJECTORY_COLUMNS, read_trajectory
from fmu.vessel import STATE_NAMES
from rlfd.cli import main
from rlfd.export.export import actor_to_fmu
from rlfd.networks.nets import make_actor
from rlfd.task import BerthTask

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "systems" / "closed_loop.ssd"
N_STATES = 10_000
TASK = BerthTask(target=(0.0, 0.0, 0.0, 2.5, 4.0, math.pi / 2))


@pytest.fixture(scope="module")
def actor() -> torch.nn.Module:
    torch.manual_seed(11)
    return make_actor().eval()


@pytest.fixture(scope="module")
def fmus(actor: torch.nn.Module, vessel_fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Vessel and both controller variants, FMI 2.0 and FMI 3.0, from the current sources."""
    folder = tmp_path_factory.mktemp("fmi3")
    found = {"vessel2": vessel_fmu_path, "vessel3": build_vessel_fmu(folder / "v3", use_cache=False, fmi_version=3)}
    for version in (2, 3):
        for variant, feedthrough in (("predictive", False), ("feedthrough", True)):
            found[f"{variant}{version}"] = actor_to_fmu(actor, TASK, folder / f"{variant}{version}.fmu",
                                                        {"algorithm": "random"}, feedthrough=feedthrough, fmi_version=version)
    return found


def description(path: Path):
    from fmpy import read_model_description

    return read_model_description(str(path))


# ---------------------------------------------------------------- the archive


@pytest.mark.parametrize("kind", ["vessel", "predictive", "feedthrough"])
def test_fmi3_fmu_validates_and_keeps_the_fmi2_variables(fmus: dict[str, Path], kind: str) -> None:
    import fmpy
    import lxml.etree as etree
    from fmpy.validation import validate_fmu

    path = fmus[f"{kind}3"]
    assert validate_fmu(str(path)) == []  # what `fmpy validate` runs
    md2, md3 = description(fmus[f"{kind}2"]), description(path)
    assert md3.fmiVersion == "3.0" and md2.fmiVersion == "2.0"
    own = [v for v in md3.modelVariables if v.causality != "independent"]
    assert [(v.name, v.valueReference, v.causality, v.unit) for v in own] == \
           [(v.name, v.valueReference, v.causality, v.unit) for v in md2.modelVariables]
    assert [v.start for v in own] == [v.start for v in md2.modelVariables]
    assert {"Real": "Float64", "Integer": "Int32"}.keys() >= {v.type for v in md2.modelVariables}
    assert [v.type for v in own] == [{"Real": "Float64", "Integer": "Int32"}[v.type] for v in md2.modelVariables]
    assert [(v.name, v.valueReference) for v in md3.modelVariables if v.causality == "independent"] == [("time", 0)]
    deps2 = {u.variable.name: [d.name for d in u.dependencies] for u in md2.outputs}
    deps3 = {u.variable.name: [d.name for d in u.dependencies] for u in md3.outputs}
    assert deps3 == deps2
    if kind == "feedthrough":
        assert all(d == list(STATE_NAMES) for d in deps3.values())
    else:
        assert all(d == [] for d in deps3.values())  # vessel and predictive controller: no direct feedthrough
    schema_dir = Path(fmpy.__file__).parent / "schema" / "fmi3"
    with zipfile.ZipFile(path) as archive:
        names = set(archive.namelist())
        build = etree.fromstring(archive.read("sources/buildDescription.xml"))
    assert etree.XMLSchema(etree.parse(str(schema_dir / "fmi3BuildDescription.xsd"))).validate(build)
    listed = {e.get("name") for e in build.iter("SourceFile")}
    assert listed == {"fmi3_wrapper.c", "cosim_core.c", "model.c", "variables.c"} and all(f"sources/{n}" in names for n in listed)
    assert f"binaries/{fmpy.platform_tuple}/{md3.coSimulation.modelIdentifier}{fmpy.sharedLibraryExtension}" in names
    if kind != "vessel":
        from fmu.fmi.annotations import read_provenance

        same = lambda p: {k: v for k, v in read_provenance(p).items() if k != "generation_date"}  # noqa: E731
        assert same(path) == same(fmus[f"{kind}2"]) and read_provenance(path)["variant"] == kind


def test_sources_rebuild_from_the_build_description(fmus: dict[str, Path], tmp_path: Path) -> None:
    """An importer's rebuild: compile what buildDescription.xml lists with its definitions; the result steps
    bit for bit like the shipped binary."""
    import subprocess

    import fmpy
    import lxml.etree as etree
    from fmu.fmi.compiler import find_compiler

    unzip = tmp_path / "fmu"
    with zipfile.ZipFile(fmus["vessel3"]) as archive:
        archive.extractall(unzip)
    build = etree.parse(str(unzip / "sources" / "buildDescription.xml"))
    files = [str(unzip / "sources" / e.get("name")) for e in build.iter("SourceFile")]
    defines = [f"-D{e.get('name')}={e.get('value')}" for e in build.iter("PreprocessorDefinition")]
    library = unzip / "binaries" / fmpy.platform_tuple / "Vessel.so"
    library.unlink()
    subprocess.run([find_compiler(), "-O2", "-shared", "-fPIC", "-std=c99", "-ffp-contract=off", *defines,
                    "-I", str(unzip / "sources"), "-o", str(library), *files, "-lm"], check=True)
    rebuilt = tmp_path / "rebuilt.fmu"
    shutil.make_archive(str(rebuilt.with_suffix("")), "zip", unzip)
    rebuilt.with_suffix(".zip").rename(rebuilt)
    a, b = FMU3Instance(fmus["vessel3"]), FMU3Instance(rebuilt)
    for instance in (a, b):
        instance.setup(start_values={"u": 0.2, "psi": 1.0})
        instance.set_inputs(np.array([0.3, -0.1, 0.0, 0.0, 0.0]))
        for k in range(20):
            instance.do_step(float(k), 1.0)
    assert np.array_equal(a.get_outputs(), b.get_outputs())


# ---------------------------------------------------------------- fmpy's simulation, FMI 2.0 vs 3.0


def scripted_actions(n: int) -> np.ndarray:
    rng = np.random.default_rng(5)
    signal = np.zeros(n, dtype=[("time", np.float64), ("tau_u", np.float64), ("tau_r", np.float64)])
    signal["time"] = np.arange(n)
    signal["tau_u"], signal["tau_r"] = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    return signal


@pytest.mark.parametrize("integrator", [0, 1])
def test_fmpy_simulates_the_fmi3_vessel_like_the_fmi2_one(fmus: dict[str, Path], integrator: int) -> None:
    from fmpy import simulate_fmu

    results = [simulate_fmu(str(fmus[k]), stop_time=150.0, output_interval=1.0, input=scripted_actions(151),
                            start_values={"integrator": integrator, "h": 0.25, "X": 3.0, "psi": 0.4},
                            output=list(STATE_NAMES)) for k in ("vessel2", "vessel3")]
    assert len(results[0]) == len(results[1]) == 151
    for name in ("time", *STATE_NAMES):
        assert np.array_equal(results[0][name], results[1][name]), name  # same arithmetic: bitwise
    assert np.ptp(results[1]["X"]) > 1.0


def random_states(n: int, rng: np.random.Generator) -> np.ndarray:
    scale = np.array([0.5, 0.2, 0.3, 10.0, 6.0, 4 * math.pi])
    return rng.uniform(-1.0, 1.0, size=(n, 6)) * scale + np.array([0, 0, 0, 5.0, 3.0, 0])


@pytest.mark.parametrize("variant", ["predictive", "feedthrough"])
def test_controller_open_loop_on_10000_states_equals_fmi2(fmus: dict[str, Path], variant: str) -> None:
    """fmpy's simulate_fmu of each controller on 10,000 scripted states (one per communication point),
    then our runtime on the same states with a fresh initialisation each: FMI 3.0 == FMI 2.0 bitwise."""
    from fmpy import simulate_fmu

    states = random_states(N_STATES, np.random.default_rng(21))
    signal = np.zeros(N_STATES, dtype=[("time", np.float64)] + [(n, np.float64) for n in STATE_NAMES])
    signal["time"] = np.arange(N_STATES)
    for i, name in enumerate(STATE_NAMES):
        signal[name] = states[:, i]
    results = [simulate_fmu(str(fmus[f"{variant}{v}"]), stop_time=N_STATES - 1.0, output_interval=1.0, input=signal,
                            output=["tau_u", "tau_r"]) for v in (2, 3)]
    for name in ("time", "tau_u", "tau_r"):
        assert np.array_equal(results[0][name], results[1][name]), name
    assert np.ptp(results[1]["tau_u"]) > 1e-3
    outputs = []
    for cls, version in ((FMUInstance, 2), (FMU3Instance, 3)):
        instance = cls(fmus[f"{variant}{version}"], inputs=STATE_NAMES, outputs=("tau_u", "tau_r"))
        out = np.empty((1000, 2))
        for k, s in enumerate(states[:1000]):
            instance.reset()
            instance.setup(start_values=dict(zip(STATE_NAMES, s)))
            out[k] = instance.get_outputs()
        outputs.append(out)
        instance.free()
    assert np.array_equal(outputs[0], outputs[1])


def test_feedthrough_get_right_after_set_without_a_step(fmus: dict[str, Path], actor: torch.nn.Module) -> None:
    """Step Mode: fmi3GetFloat64 after fmi3SetFloat64 of the inputs returns mu(s) of the new inputs, as
    the FMI 2.0 controller does; the predictive one keeps its output until fmi3DoStep."""
    states = random_states(5, np.random.default_rng(7))
    pair = [FMUInstance(fmus["feedthrough2"], inputs=STATE_NAMES, outputs=("tau_u", "tau_r")),
            FMU3Instance(fmus["feedthrough3"], inputs=STATE_NAMES, outputs=("tau_u", "tau_r"))]
    for instance in pair:
        instance.setup()
    for s in states:
        got = [i.set_inputs(s) or i.get_outputs().copy() for i in pair]
        assert np.array_equal(got[0], got[1])
    from rlfd.envs.berthing import OBS_BOUND
    from rlfd.task import observation

    obs = np.clip(observation(states[-1:], np.zeros((1, 2)), TASK), -OBS_BOUND, OBS_BOUND).astype(np.float32)
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs)).numpy()[0]
    assert np.abs(got[1] - expected).max() < 1e-5
    predictive = FMU3Instance(fmus["predictive3"], inputs=STATE_NAMES, outputs=("tau_u", "tau_r"))
    predictive.setup(start_values=dict(zip(STATE_NAMES, states[0])))
    first = predictive.get_outputs().copy()
    predictive.set_inputs(states[1])
    assert np.array_equal(predictive.get_outputs(), first)


def test_fmu_state_and_serialization_round_trip(fmus: dict[str, Path]) -> None:
    a = FMU3Instance(fmus["vessel3"])
    a.setup(start_values={"u": 0.3})
    a.set_inputs(np.array([0.5, 0.1, 0.0, 0.0, 0.0]))
    a.do_step(0.0, 1.0)
    saved = a.deserialize(a.serialize(a.get_state()))
    a.do_step(1.0, 1.0)
    after = a.get_outputs().copy()
    a.set_state(saved)
    a.do_step(1.0, 1.0)
    assert np.array_equal(a.get_outputs(), after)
    b = FMUInstance(fmus["vessel2"])
    b.setup()
    from fmu.errors import FMUError

    with pytest.raises(FMUError, match="not a serialized state of this wrapper"):
        a.deserialize(b.serialize(b.get_state()))


# ---------------------------------------------------------------- bad and out-of-order calls


def test_bad_and_out_of_order_calls_return_fmi3error_with_a_message(fmus: dict[str, Path]) -> None:
    import fmpy
    from fmpy.fmi3 import fmi3LogMessageCallback

    unzip = Path(fmpy.extract(str(fmus["predictive3"])))
    md = description(fmus["predictive3"])
    lib = ctypes.CDLL(str(unzip / "binaries" / fmpy.platform_tuple / f"BerthingController{fmpy.sharedLibraryExtension}"))
    log: list[tuple[int, str]] = []
    callback = fmi3LogMessageCallback(lambda env, status, category, message: log.append((status, message.decode())))
    lib.fmi3InstantiateCoSimulation.restype = c_void_p
    lib.fmi3InstantiateCoSimulation.argtypes = [ctypes.c_char_p] * 3 + [c_bool] * 4 + [c_void_p, c_size_t, c_void_p,
                                                                                          fmi3LogMessageCallback, c_void_p]

    def instantiate(token: bytes = md.guid.encode()) -> int:
        return lib.fmi3InstantiateCoSimulation(b"c", token, b"", False, False, False, False, None, 0, None, callback, None)

    assert not instantiate(b"{wrong}") and "does not match" in log[-1][1]
    c = c_void_p(instantiate())
    vr, value, flags, last = (c_uint * 1)(7), (c_double * 1)(0.5), [c_bool() for _ in range(3)], c_double()
    do_step = lambda t: lib.fmi3DoStep(c, c_double(t), c_double(1.0), True, *map(byref, flags), byref(last))  # noqa: E731
    calls = {
        "fmi3DoStep: not allowed in state Instantiated": lambda: do_step(0.0),
        "fmi3GetFloat64: not allowed in state Instantiated": lambda: lib.fmi3GetFloat64(c, vr, 1, value, 1),
        "unknown value reference 999": lambda: lib.fmi3SetFloat64(c, (c_uint * 1)(999), 1, value, 1),
        "nValues = 2 differs": lambda: lib.fmi3SetFloat64(c, vr, 1, value, 2),
        "tau_u cannot be set in state Instantiated": lambda: lib.fmi3SetFloat64(c, vr, 1, value, 1),
        "has no variables of this type": lambda: lib.fmi3SetBoolean(c, vr, 1, (c_bool * 1)(True), 1),
        "fmi3EnterStepMode: not allowed": lambda: lib.fmi3EnterStepMode(c),
        "is not a live FMU state": lambda: lib.fmi3SetFMUState(c, c_void_p(12345)),
        "not a serialized state": lambda: lib.fmi3DeserializeFMUState(c, (c_uint8 * 200)(), c_size_t(200), byref(c_void_p())),
        "fmi3GetDirectionalDerivative: not allowed": lambda: lib.fmi3GetDirectionalDerivative(c, None, 0, None, 0, None, 0,
                                                                                              None, 0),
        "fmi3EnterContinuousTimeMode: not allowed": lambda: lib.fmi3EnterContinuousTimeMode(c),
    }
    for message, call in calls.items():
        assert lib.fmi3Reset(c) == 0
        log.clear()
        assert call() == 3, message  # fmi3Error
        assert log and log[-1][0] == 3 and message.split(": ")[-1] in log[-1][1], (message, log)
    assert lib.fmi3Reset(c) == 0
    lib.fmi3EnterInitializationMode.argtypes = [c_void_p, c_bool, c_double, c_double, c_bool, c_double]
    assert lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == 0
    assert lib.fmi3ExitInitializationMode(c) == 0
    assert do_step(5.0) == 3 and "differs from the FMU time" in log[-1][1]
    assert lib.fmi3GetInt32(c, (c_uint * 1)(9), 1, (c_int32 * 1)(), 1) == 3 and "not of this type" in log[-1][1]
    assert lib.fmi3GetFloat64(c, vr, 1, value, 1) == 0  # allowed in the error state
    lib.fmi3FreeInstance.argtypes = [c_void_p]
    lib.fmi3FreeInstance(c)


# ---------------------------------------------------------------- closed loops, FMI 2.0, 3.0 and mixed


@pytest.fixture(scope="module")
def paper_controllers(actor: torch.nn.Module, tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    from rlfd.envs.berthing import BerthingEnv

    task = BerthingEnv().task  # the closed loop runs in the paper harbor
    folder = tmp_path_factory.mktemp("fmi3_loop")
    return {v: actor_to_fmu(actor, task, folder / f"controller{v}.fmu", {"algorithm": "random"}, fmi_version=v) for v in (2, 3)}


def system(folder: Path, vessel: Path | None, controller: Path) -> Path:
    """closed_loop.ssd with controller.fmu beside it and, given ``vessel``, vessel.fmu instead of the built one."""
    folder.mkdir()
    text = EXAMPLE.read_text()
    if vessel is not None:
        text = text.replace('source="usv-berthing:vessel"', 'source="vessel.fmu"')
        shutil.copy(vessel, folder / "vessel.fmu")
    (folder / "closed_loop.ssd").write_text(text)
    shutil.copy(controller, folder / "controller.fmu")
    return folder / "closed_loop.ssd"


def test_closed_loops_fmi3_and_mixed_equal_fmi2(fmus: dict[str, Path], paper_controllers: dict[int, Path], tmp_path: Path) -> None:
    """berth simulate --system: vessel and controller FMI 2.0, both 3.0, and the two mixes: the same trajectory."""
    combos = {"2+2": (fmus["vessel2"], 2), "3+3": (fmus["vessel3"], 3), "2+3": (fmus["vessel2"], 3), "3+2": (fmus["vessel3"], 2),
              "built+3": (None, 3)}
    trajectories = {}
    for label, (vessel, version) in combos.items():
        ssd = system(tmp_path / label, vessel, paper_controllers[version])
        out = tmp_path / f"{label}.csv"
        assert main(["simulate", "--system", str(ssd), "--steps", "60", "--out", str(out)]) == 0
        trajectories[label] = read_trajectory(out)
    reference = trajectories["2+2"]
    assert len(reference) > 5 and np.ptp(reference["tau_u"]) > 1e-3  # the random actor hits the quay after a few steps
    for label, trajectory in trajectories.items():
        assert len(trajectory) == len(reference), label
        for name in TRAJECTORY_COLUMNS:
            np.testing.assert_array_equal(trajectory[name], reference[name], err_msg=f"{label}: {name}")


def test_cli_builds_fmi3_and_refuses_other_versions(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["fmu", "build", "--out", str(tmp_path), "--fmi-version", "3"]) == 0
    assert description(tmp_path / "vessel.fmu").fmiVersion == "3.0"
    assert main(["fmu", "build", "--out", str(tmp_path / "two")]) == 0
    assert description(tmp_path / "two" / "vessel.fmu").fmiVersion == "2.0"  # the default stays 2.0
    with pytest.raises(SystemExit):
        main(["fmu", "build", "--out", str(tmp_path), "--fmi-version", "1"])
    assert os.path.exists(tmp_path / "vessel.fmu")


def test_berth_export_fmi_version_3_from_a_run(tmp_path: Path) -> None:
    """berth export RUN --out FILE.fmu --fmi-version 3 on a tiny run; the same file name, the version inside."""
    from fmpy.validation import validate_fmu

    from fmu.fmi.annotations import read_provenance
    from rlfd.config import make_config
    from rlfd.training.train import train

    cfg = make_config(algo="td3", backend="twin", episodes=2, seed=3, warmup_steps=50, batch_size=16, eval_every=2,
                      checkpoint_every=2)
    run_dir = train(cfg, tmp_path / "run", progress=False)
    out = tmp_path / "ctrl.fmu"
    assert main(["export", str(run_dir), "--out", str(out), "--fmi-version", "3"]) == 0
    assert description(out).fmiVersion == "3.0" and validate_fmu(str(out)) == []
    assert read_provenance(out)["variant"] == "predictive"
    assert main(["export", str(run_dir), "--out", str(tmp_path / "ft.fmu"), "--fmi-version", "3", "--feedthrough"]) == 0
    assert read_provenance(tmp_path / "ft.fmu")["variant"] == "feedthrough"
    assert main(["export", str(run_dir), "--out", str(tmp_path / "a.onnx"), "--fmi-version", "3"]) != 0


def test_fmpys_own_fmu3slave_sees_the_feedthrough(fmus: dict[str, Path]) -> None:
    """The standard importer path (fmpy.fmi3.FMU3Slave, no code of ours): set inputs in Step Mode, get
    the outputs at once: the FMI 2.0 controller's values."""
    import fmpy
    from fmpy.fmi3 import FMU3Slave

    md = description(fmus["feedthrough3"])
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU3Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(fmus["feedthrough3"])),
                      modelIdentifier="BerthingController", instanceName="c")
    slave.instantiate()
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    reference = FMUInstance(fmus["feedthrough2"], inputs=STATE_NAMES, outputs=("tau_u", "tau_r"))
    reference.setup()
    for s in random_states(4, np.random.default_rng(9)):
        slave.setFloat64([vr[n] for n in STATE_NAMES], list(s))
        reference.set_inputs(s)
        assert slave.getFloat64([vr["tau_u"], vr["tau_r"]]) == list(reference.get_outputs())
    slave.terminate()
    slave.freeInstance()


# ---------------------------------------------------------------- the harbor environment FMU


@pytest.fixture(scope="module")
def environments(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    from fmu.environment.model import build_environment_fmu

    folder = tmp_path_factory.mktemp("environment3")
    return {v: build_environment_fmu(folder / f"v{v}", use_cache=False, fmi_version=v) for v in (2, 3)}


def test_the_fmi3_environment_validates_and_keeps_the_fmi2_variables(environments: dict[int, Path]) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(environments[3])) == []
    two, three = description(environments[2]), description(environments[3])
    assert three.fmiVersion == "3.0"
    named = {v.name: (v.valueReference, v.causality) for v in two.modelVariables}
    assert {v.name: (v.valueReference, v.causality) for v in three.modelVariables if v.name != "time"} == named
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in three.outputs}
    assert deps["tau_d_u"] == ["psi", "r", "u", "v"] and deps["wind"] == []


def test_the_fmi3_environment_equals_the_fmi2_one_on_scripted_poses(environments: dict[int, Path]) -> None:
    """The same poses, current, wind and seeded gusts through both faces: equal bit for bit."""
    parameters = {"current_speed": 0.04, "current_direction": 2.2, "wind_speed": 1.5, "wind_direction": -0.7,
                  "gust_std": 0.3, "gust_time": 4.0, "seed": 9, "relative_wind": 1}
    states = random_states(500, np.random.default_rng(5))
    outputs = []
    for cls, version in ((FMUInstance, 2), (FMU3Instance, 3)):
        instance = cls(environments[version], inputs=STATE_NAMES, outputs=("tau_d_u", "tau_d_v", "tau_d_r", "wind"))
        instance.setup(parameters=parameters)
        out = np.empty((len(states), 4))
        for k, s in enumerate(states):
            instance.set_inputs(s)
            out[k] = instance.get_outputs()
            instance.do_step(float(k), 1.0)
        outputs.append(out)
        instance.free()
    assert np.array_equal(outputs[0], outputs[1])
    assert np.ptp(outputs[1][:, 3]) > 0.1  # the gusts were on
