"""A controller that observes the drift, exported (docs/robustness.md, "The drift"; docs/export.md): the
controller FMU computes the disturbance that explains its last step (fmu/c/controller/estimate.h,
``fmu.limits.disturbance_estimate``) and observes it like the env; the ONNX graph takes it as an input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from fmu.fmi.annotations import read_provenance
from fmu.errors import UserError
from fmu.limits import GOVERNOR_MARGIN, OperatingLimits, disturbance_estimate
from fmu.twin import euler_step
from rlfd.cli import main
from rlfd.export.export import actor_to_fmu
from rlfd.export.onnx_graph import actor_to_onnx
from rlfd.export.policy import as_policy, policy_numpy
from rlfd.networks.nets import make_actor
from rlfd.task import BerthTask
from tests.test_controller_variants import jacobi_run, slow_states

CAP = GOVERNOR_MARGIN * OperatingLimits().yaw_rate
DRIFT_TASK = BerthTask(observe_drift=True)
SHIPPED_DRIFT = Path(__file__).resolve().parents[1] / "docs/results/robustness/runs/mooring-drift/sgac_case2_seed1_ep700"


def drift_actor(seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    return make_actor(DRIFT_TASK.obs_dim).eval()


def last_step_drifts(states: np.ndarray, applied: np.ndarray) -> np.ndarray:
    """fmu.limits.disturbance_estimate over each step into states[k], with the action applied over it (0 for the first)."""
    drifts = np.zeros((len(states), 3))
    drifts[1:] = disturbance_estimate(states[:-1], applied[:-1], states[1:])
    return drifts


@pytest.fixture(scope="module")
def drift_fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[torch.nn.Module, dict[tuple[str, bool], Path]]:
    folder = tmp_path_factory.mktemp("drift")
    actor = drift_actor(21)
    fmus = {}
    for variant in ("predictive", "feedthrough"):
        for estimate in (False, True):
            fmus[variant, estimate] = actor_to_fmu(
                actor, DRIFT_TASK, folder / f"{variant}_{estimate}.fmu", {"algorithm": "random"},
                feedthrough=variant == "feedthrough", governor=CAP if estimate else None, governor_estimate=estimate)
    return actor, fmus


@pytest.mark.parametrize("estimate", [False, True], ids=["ungoverned", "governed-with-estimate"])
@pytest.mark.parametrize("variant", ["feedthrough", "predictive"])
def test_the_fmu_observes_the_documented_drift(drift_fmus, variant: str, estimate: bool) -> None:
    """Driven in the Jacobi order, the FMU's action is the task core's policy on the observation that ends in
    fmu.limits.disturbance_estimate: the feedthrough variant's over the step into its inputs s_k (as the env
    observes it); the predictive one's over the step into s_k too, added in full to its eq. (5) prediction
    of s_k+1. With the governor's estimate, the governor adds the drift's yaw entry."""
    actor, fmus = drift_fmus
    path = fmus[variant, estimate]
    provenance = read_provenance(path)
    assert provenance["observe_drift"] is True and provenance["governor_estimate"] is estimate
    states = slow_states(60, 31)  # random states: no still-water step explains them, so every step has a drift
    outputs, previous = jacobi_run(path, states)
    policy = as_policy(actor, DRIFT_TASK)
    governor = CAP if estimate else None
    if variant == "feedthrough":
        prev = np.vstack([np.zeros(2), outputs[:-1]])
        drifts = last_step_drifts(states, outputs)
        at = states
    else:
        prev = previous
        drifts = last_step_drifts(states, previous)
        at = euler_step(states, previous, disturbance=drifts)
    expected = policy_numpy(policy, DRIFT_TASK, at, prev, governor, drifts[:, 2] if estimate else None, drifts)
    assert np.abs(drifts[1:]).max(axis=1).min() > 1e-3  # every step but the first has a drift to explain
    np.testing.assert_allclose(outputs, expected, rtol=0, atol=1e-12)
    blind = policy_numpy(policy, DRIFT_TASK, at, prev, governor, drifts[:, 2] if estimate else None)
    assert (np.abs(blind[1:, 0] - expected[1:, 0]) > 1e-6).all()  # the drift entries move the thrust (tau_r saturates often)


def test_the_onnx_graph_takes_the_drift_as_its_third_input(tmp_path: Path) -> None:
    onnxruntime = pytest.importorskip("onnxruntime")
    actor = drift_actor(22)
    path = actor_to_onnx(actor, DRIFT_TASK, tmp_path / "drift.onnx", {"algorithm": "random"}, governor=CAP,
                         governor_estimate=True)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["state", "prev_action", "drift"]
    rng = np.random.default_rng(23)
    states = slow_states(300, 24).astype(np.float32)
    prev = rng.uniform(-1, 1, size=(300, 2)).astype(np.float32)
    drift = rng.uniform(-0.3, 0.3, size=(300, 3)).astype(np.float32)  # beyond the clip in part
    (got,) = session.run(None, {"state": states, "prev_action": prev, "drift": drift})
    s64, p64, d64 = (x.astype(np.float64) for x in (states, prev, drift))
    expected = policy_numpy(as_policy(actor, DRIFT_TASK), DRIFT_TASK, s64, p64, CAP, d64[:, 2], d64)
    np.testing.assert_allclose(got, expected, rtol=0, atol=2e-5)  # float32 graph against float64
    import onnx

    model = onnx.load(str(path))
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["observe_drift"] == "True" and "drift = [tau_d_u" in model.doc_string


def test_an_actor_that_does_not_fit_the_tasks_observation_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="expected 12 observations"):
        actor_to_fmu(make_actor(), DRIFT_TASK, tmp_path / "c.fmu")
    with pytest.raises(UserError, match="expected 9 observations"):
        actor_to_onnx(drift_actor(1), BerthTask(), tmp_path / "c.onnx")


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_a_shipped_drift_run_exports_and_its_feedthrough_fmu_flies_as_berth_eval_under_a_current(
        tmp_path: Path, capsys, fmi_version: str) -> None:
    """A shipped SGAC run that observes the drift, under a 10 % current across its berth: berth simulate with its
    exported feedthrough controller (FMUs only, either FMI face) follows berth eval's trajectory (torch actor,
    the env's drift), on the paper's task (no mooring: the harbour's act, not the controller's)."""
    from fmu.trajectory import read_trajectory
    from rlfd.evaluation.robustness import TOP_SPEED, weather_spec

    spec = weather_spec(0.1 * TOP_SPEED, 135.0)
    fmu = tmp_path / "c.fmu"
    assert main(["export", str(SHIPPED_DRIFT), "--out", str(fmu), "--feedthrough", "--fmi-version", fmi_version]) == 0
    assert read_provenance(fmu)["observe_drift"] is True
    assert main(["eval", str(SHIPPED_DRIFT), "--disturbance", spec, "--no-moor", "--quiet",
                 "--traj-out", str(tmp_path / "eval")]) == 0
    assert main(["simulate", "--case", "2", "--controller", str(fmu), "--disturbance", spec,
                 "--out", str(tmp_path / "fmu.csv")]) == 0
    capsys.readouterr()
    ours, theirs = read_trajectory(next((tmp_path / "eval").glob("*.csv"))), read_trajectory(tmp_path / "fmu.csv")
    n = min(len(ours), len(theirs))
    assert n > 100
    # the torch actor's float32 against the FMU's double
    for name in ("u", "v", "r", "X", "Y", "psi", "tau_u", "tau_r"):
        np.testing.assert_allclose(theirs[name][:n], ours[name][:n], atol=1e-3, err_msg=name)
    outcome = json.loads((tmp_path / "fmu.json").read_text())["outcome"]
    assert outcome["limit_violations"] == 0


def test_the_exported_drift_controller_moors_in_co_simulation_as_in_the_robustness_table(tmp_path: Path) -> None:
    """FMUs only (the feedthrough controller, the vessel, the harbour's current as the environment), with the
    harbour making the lines fast at the first berthed state (simulate --moor): each of the 8 directions at
    10 % current gives the success, the mooring step and the final error of the shipped robustness cells of
    the same run (docs/results/robustness-drift/cells.csv: 6 successes, 2 failures off the quay)."""
    from fmu.environment.environment_fmu import read_environment
    from fmu.cosim.simulate import simulate_case
    from rlfd.export.export import export
    from rlfd.evaluation.robustness import TOP_SPEED, read_cells, weather_spec

    cells = [c for c in read_cells(Path(__file__).resolve().parents[1] / "docs/results/robustness-drift/cells.csv")
             if c.run.endswith(SHIPPED_DRIFT.name) and c.speed_percent == 10.0]
    assert len(cells) == 8 and sum(c.success for c in cells) == 6
    fmu = export(SHIPPED_DRIFT, tmp_path / "c.fmu", feedthrough=True)
    for cell in cells:
        environment = read_environment(weather_spec(0.1 * TOP_SPEED, cell.direction_deg))
        sim = simulate_case(2, controller_fmu=fmu, environment=environment, moor=True)
        outcome = sim.task_outcome()
        assert outcome["success"] is cell.success and outcome["berthed"] is cell.berthed, cell.direction_deg
        if cell.success:
            assert sim.status == "moored" and len(sim) - 1 == cell.moored_at
        else:
            assert sim.status == "completed" and len(sim) - 1 == 150
        assert outcome["final_position_error"] == pytest.approx(cell.final_position_error, abs=1e-3)


def test_simulate_moor_on_the_command_line_and_in_a_system(tmp_path: Path, capsys) -> None:
    """berth simulate --moor: the sidecar says moored, at the first berthed row, on the same path as without it;
    an SSP system (examples/systems/closed_loop.ssd, the shipped still-water controller) moors the same way."""
    import shutil

    from fmu.task import is_berthed, task_from_harbor
    from fmu.harbor.harbor import paper_harbor
    from fmu.trajectory import read_trajectory
    from fmu.vessel import STATE_NAMES
    from rlfd.evaluation.robustness import TOP_SPEED, weather_spec

    fmu = tmp_path / "c.fmu"
    assert main(["export", str(SHIPPED_DRIFT), "--out", str(fmu), "--feedthrough"]) == 0
    spec = weather_spec(0.1 * TOP_SPEED, 270.0)
    for flag in ([], ["--moor"]):
        out = tmp_path / f"run{len(flag)}.csv"
        assert main(["simulate", "--case", "2", "--controller", str(fmu), "--disturbance", spec, *flag, "--out", str(out)]) == 0
    free, moored = (read_trajectory(tmp_path / f"run{i}.csv") for i in (0, 1))
    status = moored.sidecar["outcome"]
    assert status["status"] == "moored" and status["success"] and "lines are made fast" in status["reason"]
    assert free.sidecar["outcome"]["status"] != "moored" and len(free) > len(moored)
    for name in STATE_NAMES:  # the same run up to the lines
        np.testing.assert_array_equal(moored[name], free[name][:len(moored)])
    task = task_from_harbor(paper_harbor())
    states = np.column_stack([free[n] for n in STATE_NAMES])
    assert np.flatnonzero(is_berthed(states, task, False))[0] == len(moored) - 1  # the first berthed row

    system = Path(__file__).resolve().parents[1] / "examples/systems/closed_loop.ssd"
    shutil.copy(system, tmp_path / "closed_loop.ssd")
    pretrained = Path(__file__).resolve().parents[1] / "examples/pretrained/sgac-case1"
    assert main(["export", str(pretrained), "--out", str(tmp_path / "controller.fmu")]) == 0
    assert main(["simulate", "--system", str(tmp_path / "closed_loop.ssd"), "--moor", "--out", str(tmp_path / "s.csv")]) == 0
    capsys.readouterr()
    outcome = read_trajectory(tmp_path / "s.csv").sidecar["outcome"]
    assert outcome["status"] == "moored" and outcome["berthed"] and outcome["steps"] < 150
    assert outcome["success"] is (outcome["limit_violations"] == 0)  # this ungoverned actor passes 5 deg/s on the way
