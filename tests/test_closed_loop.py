"""The closed loop with FMUs only: vessel FMU + exported controller FMU + harbor layer through the
master (``berth simulate --controller`` and ``--system closed_loop.ssd``), against the Python loop
with the torch actor, without torch, and with bad controller files."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from fmu_files import corrupt_member, rewrite_fmu

from fmu.fmi.annotations import read_provenance
from fmu.cosim.simulate import simulate_case
from fmu.trajectory import TRAJECTORY_COLUMNS, read_trajectory
from fmu.vessel import ACTION_NAMES, STATE_NAMES
from rlfd.cli import main

TOL = 1e-4
EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "systems" / "closed_loop.ssd"
PRETRAINED = Path(__file__).resolve().parent.parent / "examples" / "pretrained"

# Run ``berth`` with every import of torch failing (a meta-path finder ahead of the real ones).
NO_TORCH = """
import importlib.abc, sys
class NoTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError(f"torch is not available here ({name})")
sys.meta_path.insert(0, NoTorch())
from rlfd.cli import main
sys.exit(main(sys.argv[1:]))
"""


# ---------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """examples/pretrained/<run> when the repository ships one, else a tiny TD3 run on the twin
    (3 episodes: a real checkpoint, not a good controller; with this seed it lasts from a few
    dozen steps to most of the episode, depending on the case)."""
    shipped = sorted(p.parent.parent for p in PRETRAINED.glob("*/checkpoints/last.pt"))
    if shipped:
        return shipped[0]
    from rlfd.config import make_config
    from rlfd.training.train import train

    cfg = make_config(algo="td3", backend="twin", episodes=3, seed=1, warmup_steps=100, batch_size=32,
                      eval_every=3, checkpoint_every=3)
    return train(cfg, tmp_path_factory.mktemp("closed_loop") / "run", progress=False)


@pytest.fixture(scope="module")
def controller_fmu(trained_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rlfd.export.export import export_fmu

    return export_fmu(trained_run, tmp_path_factory.mktemp("closed_loop") / "ctrl.fmu")


@pytest.fixture(scope="module")
def feedthrough_fmu(trained_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rlfd.export.export import export_fmu

    return export_fmu(trained_run, tmp_path_factory.mktemp("closed_loop") / "ctrl_ft.fmu", feedthrough=True)


@pytest.fixture
def system_dir(controller_fmu: Path, tmp_path: Path) -> Path:
    """closed_loop.ssd copied with the exported controller beside it as controller.fmu (as documented)."""
    shutil.copy(EXAMPLE, tmp_path / "closed_loop.ssd")
    shutil.copy(EXAMPLE.with_name("closed_loop_environment.ssd"), tmp_path / "closed_loop_environment.ssd")
    shutil.copy(controller_fmu, tmp_path / "controller.fmu")
    return tmp_path


def torch_actor(run_dir: Path) -> torch.nn.Module:
    from rlfd.networks.nets import make_actor

    actor = make_actor()
    actor.load_state_dict(torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)["learner"]["actor"])
    return actor.eval()


def simulate(*args: str) -> Path:
    out = Path(args[args.index("--out") + 1])
    assert main(["simulate", *args]) == 0
    return out


# ---------------------------------------------------------------- equivalence


@pytest.mark.parametrize("variant", ["predictive", "feedthrough"])
@pytest.mark.parametrize("case", [1, 2, 3])
def test_controller_fmu_trajectory_equals_python_loop(request: pytest.FixtureRequest, trained_run: Path, tmp_path: Path,
                                                      case: int, variant: str) -> None:
    """berth simulate --controller vs the torch actor on BerthingEnv(backend="fmu"): every row, all
    150 steps or up to the first contact / boundary violation; the default (predictive) controller and
    the --feedthrough one alike in our Gauss-Seidel master."""
    controller_fmu = request.getfixturevalue("controller_fmu" if variant == "predictive" else "feedthrough_fmu")
    from rlfd.envs.berthing import BerthingEnv
    from rlfd.envs.episode import run_episode
    from rlfd.export.policy import load_run

    out = simulate("--controller", str(controller_fmu), "--case", str(case), "--out", str(tmp_path / "fmu.csv"))
    traj = read_trajectory(out)
    from rlfd.config import TrainConfig

    cfg = TrainConfig.load(trained_run / "config.json")  # the run's limit handling: the controller's governor, if any
    env = BerthingEnv(case=case, backend="fmu", task=load_run(trained_run).task, limit_handling=cfg.limit_handling,
                      governor_margin=cfg.governor_margin)
    episode = run_episode(env, torch_actor(trained_run), record=True)
    env.close()

    assert len(traj) == len(episode.rows["time"]) == episode.steps + 1
    assert episode.steps >= 10  # enough of a trajectory for the comparison to mean something
    for name in STATE_NAMES + ACTION_NAMES:
        assert np.abs(traj[name] - np.array(episode.rows[name])).max() < TOL, name
    assert np.array_equal(traj["contact"], episode.rows["contact"])
    assert np.ptp(traj["tau_u"]) > 1e-3 or np.ptp(traj["tau_r"]) > 1e-3  # the controller acts, not a constant
    crashed = episode.reason in ("contact", "boundary_violation")
    outcome = traj.sidecar["outcome"]
    assert outcome["crashed"] is crashed and outcome["status"] == ("stopped" if crashed else "completed")
    assert outcome["success"] is episode.success
    assert outcome["final_position_error"] == pytest.approx(episode.final_position_error, abs=TOL)


def test_sidecar_names_the_controller_and_its_provenance(controller_fmu: Path, tmp_path: Path) -> None:
    out = simulate("--case", "1", "--controller", str(controller_fmu), "--steps", "5", "--out", str(tmp_path / "t.csv"))
    sidecar = read_trajectory(out).sidecar
    controller = sidecar["controller"]
    assert controller["kind"] == "fmu" and controller["path"] == str(controller_fmu)
    provenance = read_provenance(controller_fmu)
    assert provenance["weights_sha256"] and {k: controller[k] for k in provenance} == provenance
    assert sidecar["case"] == 1 and sidecar["harbor"]["name"] == "paper" and len(read_trajectory(out)) == 6
    from_python = simulate_case(1, controller_fmu=controller_fmu, steps=5).sidecar()["controller"]
    assert {k: from_python[k] for k in provenance} == provenance  # the Python API records it too, not only the CLI


def test_system_gives_the_same_trajectory_as_controller(controller_fmu: Path, system_dir: Path) -> None:
    by_flag = read_trajectory(simulate("--case", "1", "--controller", str(controller_fmu), "--out", str(system_dir / "a.csv")))
    by_system = read_trajectory(simulate("--system", str(system_dir / "closed_loop.ssd"), "--out", str(system_dir / "b.csv")))
    assert len(by_system) == len(by_flag)
    for name in TRAJECTORY_COLUMNS:
        np.testing.assert_array_equal(by_system[name], by_flag[name], err_msg=name)
    controller = by_system.sidecar["controller"]
    assert controller["kind"] == "fmu" and Path(controller["path"]).name == "controller.fmu"
    assert controller["system"].endswith("closed_loop.ssd")
    assert controller["weights_sha256"] == by_flag.sidecar["controller"]["weights_sha256"]
    assert by_system.sidecar["outcome"] == by_flag.sidecar["outcome"]


def test_constant_controller_equals_its_actions_and_stops_at_the_violation(tmp_path: Path) -> None:
    """A network that outputs full ahead whatever the state: the closed loop must give the open-loop
    trajectory of those actions exactly, stop at the boundary violation and keep that row."""
    from rlfd.export.export import actor_to_fmu
    from rlfd.networks.nets import make_actor
    from rlfd.task import BerthTask

    actor = make_actor()
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
        actor[-2].bias.copy_(torch.tensor([10.0, 0.0]))
    path = actor_to_fmu(actor, BerthTask(), tmp_path / "ahead.fmu")
    closed = simulate_case(1, controller_fmu=path)
    opened = simulate_case(1, actions=np.tile([math.tanh(10.0), 0.0], (150, 1)))
    assert closed.status == opened.status == "stopped" and "boundary_violation" in closed.reason
    assert len(closed) == len(opened) < 151
    for name in TRAJECTORY_COLUMNS:
        np.testing.assert_array_equal(closed[name], opened[name], err_msg=name)
    assert closed["boundary_violation"][-1] == 1 and not closed["boundary_violation"][:-1].any()


# ---------------------------------------------------------------- no torch


def run_without_torch(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", NO_TORCH, *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def test_torch_is_really_blocked_in_the_subprocess() -> None:
    code = NO_TORCH.replace("from rlfd.cli import main", "import torch.nn")
    blocked = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert blocked.returncode != 0 and "torch is not available here" in blocked.stderr


@pytest.mark.parametrize("variant", ["controller", "system", "environment"])
def test_closed_loop_runs_without_torch(controller_fmu: Path, system_dir: Path, variant: str) -> None:
    """The controller FMU with the vessel FMU (and, in closed_loop_environment.ssd, the harbor
    environment FMU driving the vessel's tau_d): FMUs only, torch unimportable."""
    if variant == "controller":
        args = ("--case", "2", "--controller", str(controller_fmu))
    elif variant == "system":
        args = ("--system", "closed_loop.ssd", "--steps", "40")
    else:
        args = ("--system", "closed_loop_environment.ssd", "--steps", "40")
    out = system_dir / "out" / f"{variant}.csv"
    out.parent.mkdir(exist_ok=True)  # berth simulate refuses an --out in a missing folder
    result = run_without_torch("simulate", *args, "--out", str(out), cwd=system_dir)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == str(out)
    traj = read_trajectory(out)
    assert len(traj) > 1 and traj.sidecar["controller"]["weights_sha256"]
    assert "success" in traj.sidecar["outcome"]
    assert json.loads(out.with_suffix(".json").read_text())["controller"]["kind"] == "fmu"
    if variant == "environment":  # the current and the wind reach the vessel
        assert abs(traj["tau_d_v"]).max() > 0.01 and abs(traj["tau_d_u"]).max() > 0.01


# ---------------------------------------------------------------- bad controllers and flags


def model_exchange_only(name: str, data: bytes) -> bytes:
    if name != "modelDescription.xml":
        return data
    text = data.decode()
    start = text.index("<CoSimulation")
    end = text.index("</CoSimulation>") + len("</CoSimulation>")
    return (text[:start] + '<ModelExchange modelIdentifier="BerthingController"/>' + text[end:]).encode()


def without_output(name: str, data: bytes) -> bytes:
    """tau_r renamed: the FMU stays valid, the interface does not fit."""
    return data.replace(b'name="tau_r"', b'name="yaw_moment"') if name == "modelDescription.xml" else data


def bad_controllers(good: Path, folder: Path, vessel: Path) -> dict[str, tuple[Path, str]]:
    binary = "binaries/linux64/BerthingController.so"
    (folder / "text.fmu").write_text("not an FMU")
    (folder / "truncated.fmu").write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    return {
        "missing": (folder / "nope.fmu", "no such FMU file"),
        "text": (folder / "text.fmu", "not a valid FMU"),
        "truncated": (folder / "truncated.fmu", "not a valid FMU"),
        "crc": (corrupt_member(good, folder / "crc.fmu", binary), "not a valid FMU"),
        "no_binary": (rewrite_fmu(good, folder / "nobin.fmu", lambda n, d: None if n.startswith("binaries/linux64/") else d), "no binary for linux64"),
        "model_exchange": (rewrite_fmu(good, folder / "me.fmu", model_exchange_only), "not an FMI 2.0 Co-Simulation FMU"),
        "no_tau_r": (rewrite_fmu(good, folder / "no_tau_r.fmu", without_output), "no Real outputs tau_r"),
        "vessel": (vessel, "not a berthing controller FMU"),
    }


BAD = ["missing", "text", "truncated", "crc", "no_binary", "model_exchange", "no_tau_r", "vessel"]


@pytest.mark.parametrize("which", BAD)
def test_bad_controller_is_one_line_error_naming_the_file(controller_fmu: Path, vessel_fmu_path: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture, which: str) -> None:
    path, needle = bad_controllers(controller_fmu, tmp_path, vessel_fmu_path)[which]
    out = tmp_path / "out" / "t.csv"
    out.parent.mkdir()  # a missing --out folder is refused first (tests/test_user_cli.py)
    assert main(["simulate", "--case", "1", "--controller", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert str(path) in err and needle in err, err
    assert not out.exists()


def test_system_with_a_bad_or_missing_controller(controller_fmu: Path, vessel_fmu_path: Path, system_dir: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    ssd, out = system_dir / "closed_loop.ssd", system_dir / "out.csv"
    (system_dir / "controller.fmu").unlink()
    assert main(["simulate", "--system", str(ssd), "--out", str(out)]) == 2
    assert "'controller.fmu' not found" in capsys.readouterr().err
    rewrite_fmu(controller_fmu, system_dir / "controller.fmu", lambda n, d: None if n.startswith("binaries/linux64/") else d)
    assert main(["simulate", "--system", str(ssd), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "controller.fmu: the FMU has no binary" in err and len(err.strip().splitlines()) == 1
    assert "closed_loop.ssd" in err and "'controller'" in err
    corrupt_member(controller_fmu, system_dir / "controller.fmu", "binaries/linux64/BerthingController.so")
    assert main(["simulate", "--system", str(ssd), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "closed_loop.ssd" in err and "'controller'" in err and "not a valid FMU" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("extra, needle", [
    (("--system", "{ssd}"), "--controller goes with --case"),
    (("--case", "1", "--actions", "{actions}"), "--actions and --controller exclude each other"),
])
def test_controller_flag_conflicts(controller_fmu: Path, system_dir: Path, capsys: pytest.CaptureFixture,
                                   extra: tuple[str, ...], needle: str) -> None:
    (system_dir / "a.csv").write_text("tau_u,tau_r\n1,0\n")
    names = {"ssd": system_dir / "closed_loop.ssd", "actions": system_dir / "a.csv"}
    args = [a.format(**names) for a in extra]
    assert main(["simulate", *args, "--controller", str(controller_fmu), "--out", str(system_dir / "o.csv")]) == 2
    assert needle in capsys.readouterr().err


def test_help_describes_the_controller_flag(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "not yet supported" not in text
    assert "--controller FILE.fmu" in text and "berth export" in text and "tau_u" in text
