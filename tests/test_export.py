"""Export of the actor as the BerthingController FMU and as ONNX: equivalence with the torch actor,
the FMI contract (no feedthrough by default, the feedthrough variant, internal previous action,
saturation, provenance), bad input. The variants in Jacobi order: test_controller_variants.py."""

from __future__ import annotations

import hashlib
import io
import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from fmu.fmi.annotations import read_provenance
from fmu.fmi.runtime import FMUInstance
from fmu.vessel import PAPER_VESSEL, STATE_NAMES
from rlfd.cli import main
from fmu.task import DIVERGED_SPEED, DIVERGED_YAW_RATE, OBS_BOUND, BerthTask, observation
from rlfd.export.export import actor_to_fmu, export_fmu
from rlfd.export.onnx_graph import actor_to_onnx
from rlfd.export.policy import PolicyWeights, as_policy, load_run, policy_numpy
from rlfd.networks.nets import make_actor

TOL = 1e-5
N_STATES = 10_000
CUSTOM_TASK = BerthTask(target=(0.0, 0.0, 0.0, 2.5, 4.0, math.pi / 2))  # a moved berth: the constants must follow


def random_states(n: int, rng: np.random.Generator) -> np.ndarray:
    """States over the bounds the environment allows (speeds, yaw rate, harbor, several turns of psi):
    half of them at berthing speeds (where the actor is not saturated), a tenth far outside so that
    the observation clip at +-OBS_BOUND is exercised too."""
    low = np.array([-DIVERGED_SPEED, -DIVERGED_SPEED, -DIVERGED_YAW_RATE, 0.0, 0.0, -4 * math.pi])
    high = np.array([DIVERGED_SPEED, DIVERGED_SPEED, DIVERGED_YAW_RATE, 10.0, 6.0, 4 * math.pi])
    states = rng.uniform(low, high, size=(n, 6))
    slow = rng.random(n) < 0.5
    states[slow, :3] *= np.array([0.05, 0.02, 0.06])  # |u| <= 0.5 m/s, |v| <= 0.2 m/s, |r| <= 0.3 rad/s
    far = ~slow & (rng.random(n) < 0.2)
    states[far, :3] *= 8.0  # |u| / 0.5 up to 160: clipped at 100
    return states


def torch_actions(actor: torch.nn.Module, task: BerthTask, states: np.ndarray, prev: np.ndarray) -> np.ndarray:
    """The Python path: env observation (float64, clipped, cast to float32) into the torch actor."""
    obs = np.clip(observation(states, prev, task), -OBS_BOUND, OBS_BOUND).astype(np.float32)
    with torch.no_grad():
        return actor(torch.from_numpy(obs)).numpy().astype(np.float64)


def controller(path: Path) -> FMUInstance:
    instance = FMUInstance(path, "controller", inputs=STATE_NAMES, outputs=("tau_u", "tau_r"))
    instance.setup()
    return instance


def fmu_actions_fresh(instance: FMUInstance, states: np.ndarray, prev: np.ndarray) -> np.ndarray:
    """One fresh initialisation per state, with the previous action as the initial internal state and
    the state as the inputs' start values: the output after initialization is mu(s, prev) in both variants."""
    out = np.empty((len(states), 2))
    for i, (s, p) in enumerate(zip(states, prev)):
        instance.reset()
        instance.setup(start_values={"prev_tau_u": p[0], "prev_tau_r": p[1], **dict(zip(STATE_NAMES, s))})
        out[i] = instance.get_outputs()
    return out


def fmu_actions_stepped(instance: FMUInstance, states: np.ndarray) -> np.ndarray:
    """One instance stepped through the states, Gauss-Seidel (set inputs, read outputs, doStep): for
    the feedthrough variant, mu(s_k, a_{k-1}) with the previous action advancing inside the FMU."""
    out = np.empty((len(states), 2))
    for k, s in enumerate(states):
        instance.set_inputs(s)
        out[k] = instance.get_outputs()
        instance.do_step(instance.time, 1.0)
    return out


def torch_actions_stepped(actor: torch.nn.Module, task: BerthTask, states: np.ndarray) -> np.ndarray:
    prev, out = np.zeros(2), np.empty((len(states), 2))
    for k, s in enumerate(states):
        out[k] = torch_actions(actor, task, s[None], prev[None])[0]
        prev = out[k]
    return out


# ---------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny TD3 run on the twin backend (3 episodes, about 100 gradient updates): a run directory
    with a real checkpoint and evaluation row, not a good controller."""
    from rlfd.config import make_config
    from rlfd.training.train import train

    run_dir = tmp_path_factory.mktemp("export") / "run"
    cfg = make_config(algo="td3", backend="twin", episodes=3, seed=3, warmup_steps=100, batch_size=32,
                      eval_every=3, checkpoint_every=3, limit_handling="none")  # the bare network (governed: test_limit_handling)
    return train(cfg, run_dir, progress=False)


@pytest.fixture(scope="module")
def trained_fmu(trained_run: Path) -> Path:
    return export_fmu(trained_run, trained_run.parent / "trained.fmu")


@pytest.fixture(scope="module")
def random_actor() -> torch.nn.Module:
    torch.manual_seed(11)
    return make_actor().eval()


@pytest.fixture(scope="module")
def random_fmu(random_actor: torch.nn.Module, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export") / "random.fmu"
    return actor_to_fmu(random_actor, CUSTOM_TASK, out, {"algorithm": "random"})


@pytest.fixture(scope="module")
def feedthrough_fmus(trained_run: Path, random_actor: torch.nn.Module, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("export_feedthrough")
    return {"trained": export_fmu(trained_run, folder / "trained.fmu", feedthrough=True),
            "random": actor_to_fmu(random_actor, CUSTOM_TASK, folder / "random.fmu", {"algorithm": "random"}, feedthrough=True)}


def trained_actor(run_dir: Path) -> torch.nn.Module:
    actor = make_actor()
    actor.load_state_dict(torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)["learner"]["actor"])
    return actor.eval()


def actor_and_fmu(request: pytest.FixtureRequest, which: str) -> tuple[torch.nn.Module, BerthTask, Path]:
    if which == "trained":
        run_dir = request.getfixturevalue("trained_run")
        return trained_actor(run_dir), load_run(run_dir).task, request.getfixturevalue("trained_fmu")
    return request.getfixturevalue("random_actor"), CUSTOM_TASK, request.getfixturevalue("random_fmu")


# ---------------------------------------------------------------- open-loop equivalence


@pytest.mark.parametrize("which", ["trained", "random"])
def test_fmu_actions_equal_torch_actor_with_random_previous_actions(request: pytest.FixtureRequest, which: str) -> None:
    actor, task, path = actor_and_fmu(request, which)
    rng = np.random.default_rng(5)
    states = random_states(N_STATES, rng)
    prev = rng.uniform(-1.0, 1.0, size=(N_STATES, 2))
    expected = torch_actions(actor, task, states, prev)
    got = fmu_actions_fresh(controller(path), states, prev)
    assert np.abs(got - expected).max() < TOL
    assert (np.abs(expected) < 0.9).mean() > 0.1  # many unsaturated actions: the comparison can fail
    assert np.abs(got - policy_numpy(as_policy(actor), task, states, prev)).max() < 1e-12  # the documented arithmetic


@pytest.mark.parametrize("which", ["trained", "random"])
def test_previous_action_advances_in_do_step(request: pytest.FixtureRequest, feedthrough_fmus: dict[str, Path], which: str) -> None:
    actor, task, _ = actor_and_fmu(request, which)
    path = feedthrough_fmus[which]
    states = random_states(2000, np.random.default_rng(6))
    instance = controller(path)
    got = fmu_actions_stepped(instance, states)
    assert np.abs(got - torch_actions_stepped(actor, task, states)).max() < TOL
    assert instance.get_value("prev_tau_u") == got[-1, 0] and instance.get_value("prev_tau_r") == got[-1, 1]
    # the internal state matters: at rest, the action depends on the previous action
    rest = np.array([[0.0, 0.0, 0.0, 9.0, 5.0, math.pi]])
    zero = fmu_actions_fresh(controller(path), rest, np.zeros((1, 2)))
    assert np.abs(zero - fmu_actions_fresh(controller(path), rest, np.array([[1.0, -1.0]]))).max() > 1e-3


def test_outputs_follow_inputs_without_a_step(feedthrough_fmus: dict[str, Path], random_actor: torch.nn.Module) -> None:
    """Direct feedthrough (--feedthrough): fmi2GetReal after fmi2SetReal gives mu(s) of the new inputs."""
    instance = controller(feedthrough_fmus["random"])
    states = random_states(3, np.random.default_rng(7))
    for s in states:
        instance.set_inputs(s)
        expected = torch_actions(random_actor, CUSTOM_TASK, s[None], np.zeros((1, 2)))[0]
        assert np.abs(instance.get_outputs() - expected).max() < TOL


def test_predictive_outputs_ignore_inputs_until_the_step(random_fmu: Path, random_actor: torch.nn.Module) -> None:
    """No feedthrough (the default): after initialization the outputs change in doStep only."""
    instance = controller(random_fmu)
    assert not instance.get_outputs().any()  # no state given before initialization: zero thrust
    start = random_states(1, np.random.default_rng(6))[0]
    instance.reset()
    instance.setup(start_values=dict(zip(STATE_NAMES, start)))
    first = instance.get_outputs().copy()
    assert np.abs(first - torch_actions(random_actor, CUSTOM_TASK, start[None], np.zeros((1, 2)))[0]).max() < TOL
    for s in random_states(3, np.random.default_rng(7)):
        instance.set_inputs(s)
        assert np.array_equal(instance.get_outputs(), first)
    instance.do_step(0.0, 1.0)
    assert not np.array_equal(instance.get_outputs(), first)


def test_saturation_clips_the_outputs_and_the_previous_action(feedthrough_fmus: dict[str, Path], random_actor: torch.nn.Module) -> None:
    states = random_states(400, np.random.default_rng(8))
    policy = as_policy(random_actor)
    instance = FMUInstance(feedthrough_fmus["random"], "controller", inputs=STATE_NAMES, outputs=("tau_u", "tau_r"))
    instance.setup(parameters={"tau_u_max": 0.05, "tau_r_max": 0.02})
    got = fmu_actions_stepped(instance, states)
    assert np.abs(got[:, 0]).max() == pytest.approx(0.05) and np.abs(got[:, 1]).max() == pytest.approx(0.02)
    prev = np.vstack([np.zeros(2), got[:-1]])
    expected = np.clip(policy_numpy(policy, CUSTOM_TASK, states, prev), [-0.05, -0.02], [0.05, 0.02])
    assert np.abs(got - expected).max() < 1e-12


def test_fmu_state_restores_the_previous_action(trained_fmu: Path) -> None:
    instance = controller(trained_fmu)
    states = random_states(6, np.random.default_rng(9))
    fmu_actions_stepped(instance, states[:3])
    saved = instance.get_state()
    after = fmu_actions_stepped(instance, states[3:])
    instance.set_state(saved)
    assert np.array_equal(fmu_actions_stepped(instance, states[3:]), after)


# ---------------------------------------------------------------- closed loop


def closed_loop_fmus(vessel_fmu: Path, controller_fmu: Path, case: int):
    """vessel.fmu + controller FMU + harbor layer through the master (docs/export.md), until contact."""
    from fmu.harbor.collision import HarborLayer
    from fmu.harbor.harbor import paper_harbor
    from fmu.cosim.master import Connection, Master
    from fmu.fmi.fmu_component import FMUComponent
    from fmu.vessel import ACTION_NAMES, PAPER_HULL

    harbor = paper_harbor()
    vessel, ctrl = FMUComponent(vessel_fmu, name="vessel"), FMUComponent(controller_fmu, name="controller")
    layer = HarborLayer(harbor, hull=PAPER_HULL, name="harbor")
    connections = [Connection("vessel", n, "controller", n) for n in STATE_NAMES]
    connections += [Connection("controller", n, "vessel", n) for n in ACTION_NAMES]
    connections += [Connection("vessel", n, "harbor", n) for n in ("X", "Y", "psi")]
    master = Master([vessel, ctrl, layer], connections)
    master.initialize(start_values={"vessel": dict(zip(STATE_NAMES, map(float, harbor.start_state(case))))})
    stops = [master.output_handle(("harbor", n)).index.start for n in ("contact", "boundary_violation")]
    for _ in range(150):
        if any(master.signals[s] for s in stops):
            break
        master.step()
    recording = master.recording
    master.close()
    return recording


@pytest.mark.parametrize("which", ["trained", "random"])
@pytest.mark.parametrize("case", [1, 2, 3])
def test_closed_loop_fmu_trajectory_equals_python_loop(request: pytest.FixtureRequest, vessel_fmu_path: Path,
                                                       which: str, case: int) -> None:
    """FMU controller + vessel FMU through the master vs the torch actor in the Python env (fmu
    backend), over all 150 steps or until the first contact/boundary violation."""
    from rlfd.envs.berthing import BerthingEnv
    from rlfd.envs.episode import run_episode

    actor, task, path = actor_and_fmu(request, which)
    if which == "random":
        task = BerthingEnv().task  # the closed loop runs in the paper harbor: export for its target
        path = actor_to_fmu(actor, task, path.with_name("random_paper.fmu"))
    recording = closed_loop_fmus(vessel_fmu_path, path, case)
    env = BerthingEnv(case=case, backend="fmu", task=task)
    episode = run_episode(env, actor, record=True)
    env.close()
    assert len(recording) == len(episode.rows["time"]) == episode.steps + 1
    for name in STATE_NAMES:
        assert np.abs(recording[f"vessel.{name}"] - np.array(episode.rows[name])).max() < 1e-4, name
    for name in ("tau_u", "tau_r"):
        assert np.abs(recording[f"controller.{name}"] - np.array(episode.rows[name])).max() < 1e-4, name


# ---------------------------------------------------------------- the archive and its description


def test_exported_fmu_validates_with_sources_and_provenance(trained_run: Path, trained_fmu: Path) -> None:
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(trained_fmu)) == []
    names = zipfile.ZipFile(trained_fmu).namelist()
    for source in ("sources/model.c", "sources/config.h", "sources/policy_weights.h", "sources/fmi2_wrapper.c"):
        assert source in names
    assert any(n.startswith("binaries/") and "BerthingController" in n for n in names)

    md = read_model_description(str(trained_fmu))
    assert md.coSimulation.modelIdentifier == "BerthingController"
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    assert inputs == set(STATE_NAMES)
    for output in md.outputs:  # the default: no feedthrough (the predictive controller)
        assert output.variable.name in ("tau_u", "tau_r") and output.dependencies == []
    hull = {*PAPER_VESSEL.as_dict(), "h", "integrator"}
    assert {v.name for v in md.modelVariables if v.causality == "parameter"} == {"tau_u_max", "tau_r_max", *hull}

    info = read_provenance(trained_fmu)
    config = json.loads((trained_run / "config.json").read_text())
    assert (info["algorithm"], info["case"], info["seed"], info["episodes"]) == ("td3", 1, 3, 3)
    assert info["variant"] == "predictive"
    assert config["algo"] == info["algorithm"] and config["seed"] == info["seed"]
    last_eval = (trained_run / "evaluations.csv").read_text().splitlines()[-1].split(",")
    assert info["test_return"] == pytest.approx(float(last_eval[2]))
    state_dict = torch.load(trained_run / "checkpoints" / "last.pt", weights_only=True)["learner"]["actor"]
    digest = hashlib.sha256(b"".join(state_dict[k].numpy().astype("<f4").tobytes() for k in
                                     ("0.weight", "0.bias", "2.weight", "2.bias"))).hexdigest()
    assert info["weights_sha256"] == digest
    assert md.generationDateAndTime and md.description.startswith("Berthing controller")


def test_export_is_reproducible(trained_run: Path, trained_fmu: Path, tmp_path: Path) -> None:
    again = export_fmu(trained_run, tmp_path / "again.fmu")
    assert read_provenance(again)["weights_sha256"] == read_provenance(trained_fmu)["weights_sha256"]
    header = "sources/policy_weights.h"
    assert zipfile.ZipFile(again).read(header) == zipfile.ZipFile(trained_fmu).read(header)


def test_provenance_reader_imports_no_torch(trained_fmu: Path) -> None:
    code = ("import sys; from fmu.fmi.annotations import read_provenance; "
            f"print(read_provenance({str(trained_fmu)!r})['algorithm']); assert 'torch' not in sys.modules")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "td3"


# ---------------------------------------------------------------- ONNX


@pytest.mark.parametrize("which", ["trained", "random"])
def test_onnx_equals_torch_actor(request: pytest.FixtureRequest, which: str, tmp_path: Path) -> None:
    import onnx
    import onnxruntime

    actor, task, _ = actor_and_fmu(request, which)
    if which == "trained":
        out = tmp_path / "trained.onnx"
        assert main(["export", str(request.getfixturevalue("trained_run")), "--format", "onnx", "--out", str(out)]) == 0
    else:
        out = actor_to_onnx(actor, task, tmp_path / "random.onnx")
    rng = np.random.default_rng(10)
    states, prev = random_states(N_STATES, rng), rng.uniform(-1.0, 1.0, size=(N_STATES, 2))
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["state", "prev_action"]
    (got,) = session.run(["action"], {"state": states.astype(np.float32), "prev_action": prev.astype(np.float32)})
    assert np.abs(got - torch_actions(actor, task, states, prev)).max() < TOL
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert meta["weights_sha256"] == as_policy(actor).sha256()


# ---------------------------------------------------------------- bad input


def run_cli(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str]:
    status = main(["export", *args])
    err = capsys.readouterr().err
    return status, err


def assert_one_line_error(status: int, err: str, *needles: str) -> None:
    assert status == 2
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, err


def copy_run(run_dir: Path, target: Path) -> Path:
    (target / "checkpoints").mkdir(parents=True)
    for name in ("config.json", "evaluations.csv"):
        (target / name).write_bytes((run_dir / name).read_bytes())
    return target


def checkpoint_with_actor(run_dir: Path, actor_state: object | None) -> bytes:
    """The run's checkpoint with another actor state_dict (None: without one)."""
    data = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)
    learner = {k: v for k, v in data["learner"].items() if k != "actor"}
    data["learner"] = learner if actor_state is None else {**learner, "actor": actor_state}
    buffer = io.BytesIO()
    torch.save(data, buffer)
    return buffer.getvalue()


class NotWeights:
    """A pickled object that weights_only=True refuses to load."""


def bad_checkpoints(run_dir: Path) -> dict[str, tuple[bytes | None, str]]:
    real = (run_dir / "checkpoints" / "last.pt").read_bytes()
    wide = make_actor(obs_dim=10).state_dict()
    deep = torch.nn.Sequential(torch.nn.Linear(9, 30), torch.nn.LayerNorm(30), torch.nn.Linear(30, 2)).state_dict()
    foreign = io.BytesIO()
    torch.save({"learner": {"actor": NotWeights()}}, foreign)
    return {
        "missing": (None, "no checkpoint"),
        "wrong_shapes": (checkpoint_with_actor(run_dir, wide), "10 inputs"),
        "wrong_keys": (checkpoint_with_actor(run_dir, deep), "not a Linear/ReLU"),
        "critic": (checkpoint_with_actor(run_dir, {"weights.0": torch.zeros(2, 11, 100)}), "not a Linear/ReLU"),
        "corrupt": (b"this is not a checkpoint" * 10, "corrupt or unreadable"),
        "truncated": (real[: len(real) // 2], "corrupt or unreadable"),
        "unsafe_pickle": (foreign.getvalue(), "not a checkpoint this package wrote"),
        "empty": (b"", "corrupt or unreadable"),
        "no_actor": (checkpoint_with_actor(run_dir, None), "learner.actor missing"),
    }


@pytest.mark.parametrize("case", ["missing", "wrong_shapes", "wrong_keys", "critic", "corrupt", "truncated",
                                  "unsafe_pickle", "empty", "no_actor"])
@pytest.mark.parametrize("fmt", ["fmu", "onnx"])
def test_bad_checkpoint_is_one_line_error_and_writes_nothing(trained_run: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture, case: str, fmt: str) -> None:
    content, needle = bad_checkpoints(trained_run)[case]
    run_dir = copy_run(trained_run, tmp_path / "run")
    if content is not None:
        (run_dir / "checkpoints" / "last.pt").write_bytes(content)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    status, err = run_cli(capsys, str(run_dir), "--out", str(out_dir / f"ctrl.{fmt}"), "--format", fmt)
    assert_one_line_error(status, err, needle, "last.pt")
    assert list(out_dir.iterdir()) == []


def test_no_run_directory(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    status, err = run_cli(capsys, str(tmp_path / "nope"), "--out", str(tmp_path / "c.fmu"))
    assert_one_line_error(status, err, "not a run directory")
    assert not (tmp_path / "c.fmu").exists()


@pytest.mark.parametrize("args, needle", [
    (("--out", "{tmp}/ctrl.onnx", "--format", "fmu"), "does not match the format fmu"),
    (("--out", "{tmp}/ctrl.fmu", "--format", "onnx"), "does not match the format onnx"),
    (("--out", "{tmp}/ctrl.txt"), "extension must be .fmu or .onnx"),
    (("--out", "{tmp}/a_file/ctrl.fmu"), "cannot write"),
    (("--out", "{tmp}/a_dir.fmu"), "is a directory"),
    (("--out", "{tmp}/a_file/ctrl.onnx", "--format", "onnx"), "cannot write"),
])
def test_bad_output_path_is_one_line_error(trained_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture,
                                           args: tuple[str, ...], needle: str) -> None:
    (tmp_path / "a_file").write_text("a file, not a directory")
    (tmp_path / "a_dir.fmu").mkdir()
    before = sorted(p.name for p in tmp_path.iterdir())
    status, err = run_cli(capsys, str(trained_run), *(a.format(tmp=tmp_path) for a in args))
    assert_one_line_error(status, err, needle, "--out")
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert (tmp_path / "a_file").read_text() == "a file, not a directory"


def test_cli_exports_fmu_and_prints_its_path(trained_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "sub" / "ctrl.fmu"
    out.parent.mkdir()  # the folder of --out is the user's to make (tests/test_user_cli.py)
    assert main(["export", str(trained_run), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip() == str(out)
    assert out.is_file() and read_provenance(out)["algorithm"] == "td3"
    assert [p.name for p in out.parent.iterdir()] == ["ctrl.fmu"]  # no temporary file left beside it
    assert oct(out.stat().st_mode & 0o777) != oct(0o600)


def test_deeper_actor_runs_through_the_generic_c_network(tmp_path: Path) -> None:
    torch.manual_seed(12)
    actor = torch.nn.Sequential(torch.nn.Linear(9, 16), torch.nn.ReLU(), torch.nn.Linear(16, 40), torch.nn.ReLU(),
                                torch.nn.Linear(40, 2), torch.nn.Tanh()).eval()
    path = actor_to_fmu(actor, CUSTOM_TASK, tmp_path / "deep.fmu", feedthrough=True)
    states = random_states(500, np.random.default_rng(13))
    assert np.abs(fmu_actions_stepped(controller(path), states) - torch_actions_stepped(actor, CUSTOM_TASK, states)).max() < TOL
    assert read_provenance(path)["network"] == "9-16-40-2 relu,relu,tanh"


def test_policy_weights_reject_other_dtypes() -> None:
    from fmu.errors import UserError

    state = make_actor().double().state_dict()
    with pytest.raises(UserError, match="float32"):
        as_policy(state)
    assert isinstance(as_policy(make_actor()), PolicyWeights)


def test_output_is_replaced_atomically_on_success(trained_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "ctrl.fmu"
    out.write_bytes(b"old")
    export_fmu(trained_run, out)
    assert zipfile.is_zipfile(out)


def test_cli_feedthrough_flag_is_in_the_model_description_and_provenance(trained_run: Path, tmp_path: Path,
                                                                          capsys: pytest.CaptureFixture) -> None:
    from fmpy import read_model_description

    out = tmp_path / "ft.fmu"
    assert main(["export", str(trained_run), "--out", str(out), "--feedthrough"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    md = read_model_description(str(out))
    assert all({v.name for v in o.dependencies} == set(STATE_NAMES) for o in md.outputs)
    assert read_provenance(out)["variant"] == "feedthrough" and "direct feedthrough" in md.description
    status, err = run_cli(capsys, str(trained_run), "--out", str(tmp_path / "c.onnx"), "--feedthrough")
    assert_one_line_error(status, err, "--feedthrough: goes with an FMU export")
    assert not (tmp_path / "c.onnx").exists()
