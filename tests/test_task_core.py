"""The task core (fmu/task.py) is the one home of every berthing rule: every runtime equals it.

On 10,000 random states each: the observation in C (the controller's observation.h, compiled with
the header rlfd.export.export generates), in the ONNX graph (onnxruntime) and in torch equals
``fmu.task.observe``; the divergence guard and the redundancy rule of MPBE's torch mirror equal
the home; the reward of the batched env and of MPBE equals the home. And the home imports no torch.
"""

from __future__ import annotations

import ctypes
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from fmu import limits as lim
from fmu import task as core
from fmu.fmi.compiler import c_flags, find_compiler
from fmu.harbor.harbor import load_harbor, paper_harbor
from fmu.twin import euler_step
from rlfd.mpbe.dynamics import KnownModel, LearnedModel
from rlfd.envs.batched import BatchedBerthingEnv
from rlfd.export.export import CONTROLLER_DIR, CONTROLLER_SOURCES, weights_header
from rlfd.export.onnx_graph import actor_to_onnx, onnx_graph_module
from rlfd.export.policy import as_policy
from rlfd.mpbe.mpbe import MPBE, diverged, harbor_rule
from rlfd.networks.nets import make_actor
from rlfd import task as mirror

ROOT = Path(__file__).resolve().parents[1]
HARBORS = ROOT / "examples" / "harbors"
N = 10_000
PAPER = core.BerthTask()
MOVED = core.BerthTask(target=(0.0, 0.0, 0.0, 2.5, 4.0, math.pi / 2))  # a moved berth: the constants must follow
SLIP = load_harbor(HARBORS / "slip.json")
TASKS = {"paper": PAPER, "moved": MOVED, "slip": core.task_from_harbor(SLIP)}


def random_states(n: int, seed: int, nonfinite: bool = False) -> np.ndarray:
    """States over and beyond what the env allows: berthing speeds, absurd speeds (the clip at
    +-OBS_BOUND and the divergence guard), positions in and around the harbors, several turns of psi."""
    rng = np.random.default_rng(seed)
    low = np.array([-2 * core.DIVERGED_SPEED, -2 * core.DIVERGED_SPEED, -2 * core.DIVERGED_YAW_RATE, -1.0, -1.0, -4 * math.pi])
    high = -low + np.array([0, 0, 0, 13.0, 8.0, 0])
    states = rng.uniform(low, high, size=(n, 6))
    slow = rng.random(n) < 0.5
    states[slow, :3] *= np.array([0.02, 0.01, 0.03])
    if nonfinite:
        bad = rng.random((n, 6)) < 0.005
        states[bad] = rng.choice([np.nan, np.inf, -np.inf], size=int(bad.sum()))
    return states


def random_prev(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 2))


# ---------------------------------------------------------------- the home imports numpy and fmu only


def test_importing_the_task_core_imports_only_numpy_and_fmu() -> None:
    code = ("import sys; before = set(sys.modules); import fmu.task; "
            "new = {m.split('.')[0] for m in set(sys.modules) - before}; "
            "print(' '.join(sorted(new - set(sys.stdlib_module_names))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT).stdout.split()
    assert "torch" not in out
    assert set(out) <= {"fmu", "numpy"}, out


def test_rlfd_task_and_the_export_code_generation_import_no_torch() -> None:
    code = "import sys, rlfd.task, rlfd.export.export, visualization.layout; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    assert out.strip() == "False"


def test_the_task_constants_have_one_home() -> None:
    import rlfd.envs.berthing as env_module

    assert env_module.OBS_BOUND is core.OBS_BOUND and mirror.OBS_BOUND is core.OBS_BOUND
    assert mirror.BerthTask is core.BerthTask and mirror.observation is core.observation and mirror.reward is core.reward
    assert (PAPER.max_steps, PAPER.termination_penalty, PAPER.scale.position) == (core.MAX_STEPS, core.TERMINATION_PENALTY, 5.0)
    offset, scale = core.observation_constants(MOVED)
    assert offset == (0.0, 0.0, 0.0, 2.5, 4.0) and scale == (0.5, 0.25, 0.2, 5.0, 5.0)
    model = LearnedModel(MOVED)  # f_hat's input scaling is the observation's
    assert model.in_offset.tolist() == list(offset) and model.in_scale.tolist() == pytest.approx(scale)


def test_success_is_berthed_and_no_limit_violation() -> None:
    states = random_states(N, 7)
    states[: N // 2, 3:5] = np.random.default_rng(8).uniform([0.1, 0.7], [1.2, 1.3], (N // 2, 2))  # around the zone
    states[: N // 2, :3] *= 0.01
    crashed = np.random.default_rng(9).random(N) < 0.1
    violations = np.random.default_rng(10).integers(0, 3, N) * (np.random.default_rng(11).random(N) < 0.5)
    berthed = core.is_berthed(states, PAPER, crashed)
    np.testing.assert_array_equal(core.is_success(states, PAPER, crashed, violations), berthed & (violations == 0))
    np.testing.assert_array_equal(core.is_success(states, PAPER, crashed), berthed)  # no violations given
    assert (berthed & (violations == 0)).sum() > 10 and (berthed & (violations > 0)).sum() > 10


def test_the_operating_limits_per_state_and_over_an_episode() -> None:
    limits = core.OperatingLimits()
    assert limits.yaw_rate == pytest.approx(np.radians(5.0)) and limits.surge == limits.sway == 1.0
    states = np.zeros((5, 6))
    states[1, 2] = np.radians(4.9)  # within
    states[2, 2] = -np.radians(5.1)  # beyond, by yaw rate (either sign)
    states[3, 1] = 1.2  # beyond, by sway
    states[4, 0], states[4, 5] = float("nan"), 0.0
    np.testing.assert_array_equal(lim.exceeds_limits(states, limits), [False, False, True, True, True])
    track = np.zeros((4, 6))
    track[:, 5] = [0.0, 0.5, 0.2, 1.0]  # heading change 0.5 + 0.3 + 0.8 rad
    track[:, 0], track[:, 1], track[:, 2] = [0.0, 0.3, 0.4, 0.0], [0.0, 0.4, 0.0, 0.0], [0.0, 0.1, -0.2, 0.0]
    summary = lim.limit_summary(track, limits)
    assert summary["max_yaw_rate"] == pytest.approx(np.degrees(0.2)) and summary["max_speed"] == pytest.approx(0.5)
    assert summary["limit_violations"] == 2 and summary["heading_change"] == pytest.approx(np.degrees(1.6))
    monitor = lim.LimitMonitor(limits)
    monitor.reset(track[0])
    for state in track[1:]:
        monitor.update(state)
    assert monitor.summary() == pytest.approx(summary)


# ---------------------------------------------------------------- the observation: C, ONNX, torch


@pytest.fixture(scope="module")
def c_observe(tmp_path_factory: pytest.TempPathFactory):
    """fmu/c/controller/observation.h compiled with the policy_weights.h that rlfd.export.export generates for a task."""
    actor = make_actor()
    policy = as_policy(actor)
    compiled = {}

    def observe(task: core.BerthTask, states: np.ndarray, prev: np.ndarray, drift: np.ndarray | None = None) -> np.ndarray:
        key = repr(task)
        if key not in compiled:
            build = tmp_path_factory.mktemp("observation")
            weights = policy if not task.observe_drift else as_policy(make_actor(task.obs_dim), task)
            (build / "policy_weights.h").write_text(weights_header(weights, task, weights.sha256()))
            (build / "observation.h").write_bytes((CONTROLLER_DIR / "observation.h").read_bytes())
            (build / "snippet.c").write_text(
                "enum { ACTIVATION_IDENTITY = 0, ACTIVATION_RELU = 1, ACTIVATION_TANH = 2 }; /* config.h */\n"
                '#include "policy_weights.h"\n#include "observation.h"\n'
                "void observe_many(const double *s, const double *prev, const double *drift, double *obs, long n) {\n"
                "    for (long k = 0; k < n; k++) observe(s + 6 * k, prev + 2 * k, drift ? drift + 3 * k : 0, obs + OBS_DIM * k);\n}\n")
            library = build / "observation.so"
            subprocess.run([find_compiler(), *c_flags(), "-I", str(build), "-o", str(library), str(build / "snippet.c"), "-lm"],
                           check=True, capture_output=True)
            lib = ctypes.CDLL(str(library))
            lib.observe_many.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long]
            compiled[key] = lib
        s, p = np.ascontiguousarray(states, dtype=np.float64), np.ascontiguousarray(prev, dtype=np.float64)
        d = None if drift is None else np.ascontiguousarray(drift, dtype=np.float64)
        out = np.empty((len(s), task.obs_dim))
        compiled[key].observe_many(s.ctypes.data, p.ctypes.data, None if d is None else d.ctypes.data, out.ctypes.data, len(s))
        return out

    return observe


def test_the_controller_fmu_compiles_the_tested_observation() -> None:
    assert CONTROLLER_DIR / "observation.h" in CONTROLLER_SOURCES
    model_c = (CONTROLLER_DIR / "model.c").read_text()
    assert '#include "observation.h"' in model_c and "OBS_SCALE_" not in model_c and "sin(" not in model_c


@pytest.mark.parametrize("which", sorted(TASKS))
def test_c_observation_equals_the_home(c_observe, which: str) -> None:
    task = TASKS[which]
    states, prev = random_states(N, 1, nonfinite=True), random_prev(N, 2)
    with np.errstate(invalid="ignore"):  # sin and cos of an infinite heading: NaN, in C too
        home = core.observe(states, prev, task)
    got = c_observe(task, states, prev)
    assert got.shape == home.shape == (N, core.OBS_DIM)
    np.testing.assert_array_equal(got, home.astype(np.float64))  # bit for bit, NaN where the home has NaN
    assert np.abs(home[np.isfinite(home)]).max() == core.OBS_BOUND  # the clip is exercised


def test_c_observation_with_the_drift_equals_the_home(c_observe) -> None:
    """A run that observes the drift: the 9 numbers, then the estimate over DRIFT_SCALE, clipped and rounded
    like the rest; zeros when there is none yet (NULL), as at the env's reset."""
    task = core.BerthTask(observe_drift=True)
    states, prev = random_states(N, 5), random_prev(N, 6)
    drift = np.random.default_rng(7).uniform(-15.0, 15.0, size=(N, core.DRIFT_DIM))  # beyond the clip (100) in part
    home = core.observe(states, prev, task, drift)
    got = c_observe(task, states, prev, drift)
    assert got.shape == home.shape == (N, core.OBS_DIM + core.DRIFT_DIM)
    np.testing.assert_array_equal(got, home.astype(np.float64))
    assert np.abs(home[:, core.OBS_DIM:]).max() == core.OBS_BOUND
    np.testing.assert_array_equal(c_observe(task, states, prev), core.observe(states, prev, task).astype(np.float64))


def _onnx_observation_session(path: Path):
    """The exported graph with its observation (the input of the first matrix product) as an extra output."""
    import onnx
    import onnxruntime

    model = onnx.load(str(path))
    first = next(node for node in model.graph.node if node.op_type in ("Gemm", "MatMul"))
    model.graph.output.append(onnx.helper.make_tensor_value_info(first.input[0], onnx.TensorProto.FLOAT, None))
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = 1
    return onnxruntime.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])


@pytest.mark.parametrize("which", ["paper", "moved"])
def test_onnx_observation_equals_the_home(tmp_path: Path, which: str) -> None:
    pytest.importorskip("onnxruntime")
    task = TASKS[which]
    path = actor_to_onnx(make_actor(), task, tmp_path / "policy.onnx")
    session = _onnx_observation_session(path)
    states = random_states(N, 3).astype(np.float32)  # the graph's inputs are float32: the home sees the same numbers
    prev = random_prev(N, 4).astype(np.float32)
    _, obs = session.run(None, {"state": states, "prev_action": prev})
    home = core.observe(states.astype(np.float64), prev.astype(np.float64), task)
    assert obs.shape == home.shape == (N, core.OBS_DIM)
    # the graph computes in float32, the home in float64 then rounds: 1 float32 rounding of ~1e2 at most
    np.testing.assert_allclose(obs, home, rtol=2e-6, atol=2e-6)
    assert np.array_equal(obs[:, 7:], home[:, 7:]) and np.array_equal(obs[:, :2], home[:, :2])  # exact: x / 0.5, x / 0.25, a


@pytest.mark.parametrize("which", sorted(TASKS))
def test_torch_observation_equals_the_home(which: str) -> None:
    task = TASKS[which]
    states, prev = random_states(N, 5), random_prev(N, 6)
    home = core.observe(states, prev, task)
    t64 = mirror.clipped_observation(torch.from_numpy(states), torch.from_numpy(prev), task)
    assert t64.dtype == torch.float64
    # measured bit for bit; torch's and numpy's float64 sin/cos may differ in the last bit on other
    # machines, which the float32 rounding hides but for the rare number next to a rounding boundary
    np.testing.assert_allclose(t64.float().numpy(), home, rtol=2e-7, atol=2e-7)
    assert (t64.float().numpy() != home).mean() < 1e-3
    # the graph the ONNX export traces (float32 buffers) and MPBE's torch path (float32 states)
    module = onnx_graph_module(as_policy(make_actor()), task)
    feats = core.state_features(torch.from_numpy(states).float(), torch.from_numpy(prev).float(), module.offset, module.scale)
    np.testing.assert_allclose(feats.clamp(-core.OBS_BOUND, core.OBS_BOUND).numpy(), home, rtol=2e-6, atol=2e-6)


# ---------------------------------------------------------------- divergence guard and redundancy rule in MPBE's mirror


def test_divergence_guard_of_the_torch_mirror_equals_the_home() -> None:
    states = random_states(N, 11, nonfinite=True)
    home = core.diverged_mask(states)
    assert 0.1 < home.mean() < 0.9
    np.testing.assert_array_equal(diverged(torch.from_numpy(states)).numpy(), home)
    np.testing.assert_array_equal(diverged(torch.from_numpy(states).float()).numpy(), core.diverged_mask(states.astype(np.float32)))
    np.testing.assert_array_equal(diverged(states), home)
    np.testing.assert_array_equal([not core.is_sane(s) for s in states.tolist()], home)


HARBOR_FILES = ["paper.json", "slip.json", "quay_moored.json"]


@pytest.mark.parametrize("name", HARBOR_FILES)
def test_redundancy_rule_of_the_torch_mirror_equals_the_home(name: str) -> None:
    harbor = load_harbor(HARBORS / name)
    states = random_states(N, 12)
    lo, hi = harbor.water.min(0) - 0.3, harbor.water.max(0) + 0.3
    states[:, 3:5] = np.random.default_rng(13).uniform(lo, hi, (N, 2))
    home_rule = core.redundancy_rule(harbor)
    home = home_rule(states)
    exact = core.boundary_violation(harbor, states[:, 3:5])
    np.testing.assert_array_equal(home, exact)  # the box fast path (paper) is the exact rule
    np.testing.assert_array_equal(harbor.boundary_violation(states[:, 3:5]), exact)  # Harbor's copy (fmu/harbor/harbor.py), until it delegates
    assert 0.05 < home.mean() < 0.95
    rule = harbor_rule(harbor)  # MPBE's
    np.testing.assert_array_equal(rule(torch.from_numpy(states)).numpy(), home)
    np.testing.assert_array_equal(rule(states), home)
    as32 = states.astype(np.float32)
    np.testing.assert_array_equal(rule(torch.from_numpy(as32)).numpy(), home_rule(as32.astype(np.float64)))
    np.testing.assert_array_equal(lim.violates_redundancy(harbor.reference_clearance(states[:, 3:5]), harbor.redundancy_distance), exact)


# ---------------------------------------------------------------- the reward in the batched env and in MPBE


@pytest.mark.parametrize("name", ["paper.json", "slip.json"])
def test_batched_env_reward_and_termination_equal_the_home(name: str) -> None:
    harbor = load_harbor(HARBORS / name)
    task = core.task_from_harbor(harbor)
    rng = np.random.default_rng(21)
    lo, hi = harbor.water.min(0) + 0.6, harbor.water.max(0) - 0.6
    starts = np.column_stack([rng.uniform(-0.5, 0.5, (N, 2)), rng.uniform(-0.2, 0.2, N), rng.uniform(lo, hi, (N, 2)),
                              rng.uniform(-2 * math.pi, 2 * math.pi, N)])
    starts = starts[~core.redundancy_rule(harbor)(starts)]
    env = BatchedBerthingEnv(len(starts), harbor=harbor)
    obs = env.reset(starts)
    np.testing.assert_array_equal(obs, core.observe(starts, np.zeros((len(starts), 2)), task))
    for step in range(3):
        state, prev, active = env.state.copy(), env.prev_action.copy(), ~env.done
        action = rng.uniform(-1.0, 1.0, (len(starts), 2))
        obs, r, terminated, _, _ = env.step(action)
        nxt = euler_step(state, action)
        ended = core.diverged_mask(nxt) | core.redundancy_rule(harbor)(nxt)
        np.testing.assert_array_equal(terminated, active & ended)
        expected = np.where(ended, task.termination_penalty, core.reward(state, action, prev, task))
        np.testing.assert_array_equal(r[active], expected[active])  # bit for bit
        np.testing.assert_array_equal(obs, core.observe(env.state, env.prev_action, task))
    assert terminated.sum() + env.done.sum() > 0


class FixedActor(nn.Module):
    """mu(obs) = given actions (one per query state): MPBE's sequences are then known exactly."""

    def __init__(self, actions: np.ndarray) -> None:
        super().__init__()
        self.actions = torch.from_numpy(actions)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actions.to(obs.dtype)


class ZeroCritic(nn.Module):
    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return torch.zeros(2, obs.shape[0], dtype=obs.dtype)


@pytest.mark.parametrize("name", ["paper.json", "slip.json"])
def test_mpbe_reward_and_termination_equal_the_home(name: str) -> None:
    """MPBE with one noise-free sequence of one step and a zero critic: its score is the step's
    reward, or the penalty where the predicted state ends the episode."""
    harbor = load_harbor(HARBORS / name)
    task = core.task_from_harbor(harbor)
    rng = np.random.default_rng(31)
    states = random_states(N, 32)
    states[:, 3:5] = rng.uniform(harbor.water.min(0), harbor.water.max(0), (N, 2))
    prev, actions = random_prev(N, 33), random_prev(N, 34)
    nxt = euler_step(states, actions)
    ended = core.diverged_mask(nxt) | core.redundancy_rule(harbor)(nxt)
    expected = np.where(ended, task.termination_penalty, core.reward(states, actions, prev, task))
    assert 0.05 < ended.mean() < 0.95
    expert = MPBE(FixedActor(actions), ZeroCritic(), KnownModel(), task, 0.9, 0.0, sequences=1, horizon=1,
                  terminates=harbor_rule(harbor))
    labels, scores = expert.label(states, prev, return_scores=True)
    np.testing.assert_array_equal(scores[:, 0], expected)  # numpy path: bit for bit
    np.testing.assert_array_equal(labels, actions)
    labels_t, scores_t = expert.label(torch.from_numpy(states), torch.from_numpy(prev), return_scores=True)
    np.testing.assert_array_equal(scores_t[:, 0].numpy() == task.termination_penalty, ended)
    np.testing.assert_allclose(scores_t[:, 0].numpy(), expected, rtol=1e-12, atol=1e-12)  # torch's log, last bits


def test_mpbe_defaults_to_the_paper_harbors_redundancy_rule() -> None:
    expert = MPBE(FixedActor(np.zeros((1, 2))), ZeroCritic(), KnownModel(), PAPER, 0.9, 0.0)
    states = random_states(N, 41)
    np.testing.assert_array_equal(expert.terminates(states), core.redundancy_rule(paper_harbor())(states))
    assert core.redundancy_bounds(paper_harbor()) == (0.5, 9.5, 0.5, 5.5)


# ---------------------------------------------------------------- the viewer draws the rule's region


@pytest.mark.parametrize("name", HARBOR_FILES)
def test_viewer_outline_is_the_redundancy_rules_boundary(name: str) -> None:
    from visualization.layout import REDUNDANCY_RESOLUTION, redundancy_box, redundancy_outlines

    harbor = load_harbor(HARBORS / name)
    loops = redundancy_outlines(harbor)
    assert loops and all(np.array_equal(loop[0], loop[-1]) for loop in loops)
    cell = float((harbor.water.max(0) - harbor.water.min(0)).max()) / REDUNDANCY_RESOLUTION
    vertices = np.vstack(loops)
    margin = core.redundancy_margin(harbor, vertices)
    assert np.abs(margin).max() < 0.5 * cell  # every vertex on the rule's boundary (a cell's interpolation error)
    # points just inside the outline keep the rule, points just outside break it
    edges = np.vstack([np.stack([loop[:-1], loop[1:]], 1) for loop in loops])
    mid = edges.mean(1)
    normal = (edges[:, 1] - edges[:, 0])[:, ::-1] * np.array([1.0, -1.0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    offset = 2 * cell
    side = core.boundary_violation(harbor, mid + offset * normal)
    other = core.boundary_violation(harbor, mid - offset * normal)
    assert np.mean(side != other) > 0.95  # the outline separates allowed from violating points
    box = redundancy_box(harbor)
    assert box is not None and (len(loops) > 1 or len(box) == len(loops[0]) - 1)
    if name == "slip.json":  # the piers' margins are part of the outline: the slip between them is drawn
        inside_slip = np.array([[2.0, 2.5]])
        assert not core.boundary_violation(harbor, inside_slip)[0]
        assert np.abs(vertices[:, 1] - 2.3).min() < 1e-9 and np.abs(vertices[:, 1] - 2.7).min() < 1e-9
