"""The vessel FMU against the numpy twin (fmu/twin.py) and both against hand-computed values."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fmu.fmi.runtime import FMUInstance
from fmu.fmi.instance import FMU
from fmu.twin import euler_step, integrate
from fmu.vessel import DISTURBANCE_NAMES, RK4, START_CASES, STATE_NAMES

INPUTS = ("tau_u", "tau_r") + DISTURBANCE_NAMES
STEPS = 150


@pytest.fixture(scope="module")
def vessel(vessel_fmu_path: Path) -> FMU:
    return FMU(vessel_fmu_path)


def fmu_trajectory(vessel: FMU, start: np.ndarray, actions: np.ndarray, disturbances: np.ndarray, **parameters) -> np.ndarray:
    inst = FMUInstance(vessel, inputs=INPUTS, outputs=STATE_NAMES)
    inst.setup(0.0, parameters, dict(zip(STATE_NAMES, start)))
    states = [inst.get_outputs().copy()]
    for k, (a, d) in enumerate(zip(actions, disturbances)):
        inst.set_inputs(np.concatenate([a, d]))
        inst.do_step(float(k), 1.0)
        states.append(inst.get_outputs().copy())
    inst.free()
    return np.array(states)


def twin_trajectory(start: np.ndarray, actions: np.ndarray, disturbances: np.ndarray, **kwargs) -> np.ndarray:
    states = [np.array(start, dtype=float)]
    for a, d in zip(actions, disturbances):
        states.append(integrate(states[-1], a, disturbance=d, **kwargs))
    return np.array(states)


def assert_close_per_step(fmu_states: np.ndarray, twin_states: np.ndarray, tol: float = 1e-9) -> None:
    assert np.abs(fmu_states[:, :3]).max() < 2.0, "trajectory left the range where the comparison is meaningful"
    error = np.abs(fmu_states - twin_states) / np.maximum(1.0, np.abs(twin_states))
    assert error.max() < tol, f"step {int(error.max(axis=1).argmax())}: {error.max():.2e}"


@pytest.mark.parametrize("case", sorted(START_CASES))
@pytest.mark.parametrize("disturbed", [False, True])
def test_fmu_equals_twin_on_random_actions(vessel: FMU, case: int, disturbed: bool) -> None:
    rng = np.random.default_rng(10 * case + disturbed)
    actions = rng.uniform(-1.0, 1.0, (STEPS, 2))  # stays below 1 m/s here (checked in assert_close_per_step)
    disturbances = rng.uniform(-0.2, 0.2, (STEPS, 3)) if disturbed else np.zeros((STEPS, 3))
    start = np.array(START_CASES[case])
    fmu_states = fmu_trajectory(vessel, start, actions, disturbances)
    assert_close_per_step(fmu_states, twin_trajectory(start, actions, disturbances))
    # the single-step form of eq. (5) in the twin agrees too
    assert_close_per_step(fmu_states, np.array([start] + [euler_step(s, a, disturbance=d) for s, a, d in zip(fmu_states[:-1], actions, disturbances)]))


@pytest.mark.parametrize("case", sorted(START_CASES))
def test_fmu_equals_twin_with_rk4_substeps(vessel: FMU, case: int) -> None:
    rng = np.random.default_rng(100 + case)
    actions = rng.uniform(-1.0, 1.0, (STEPS, 2))
    disturbances = rng.uniform(-0.1, 0.1, (STEPS, 3))
    start = np.array(START_CASES[case])
    fmu_states = fmu_trajectory(vessel, start, actions, disturbances, integrator=RK4, h=0.4)
    assert_close_per_step(fmu_states, twin_trajectory(start, actions, disturbances, h=0.4, integrator=RK4))


def test_the_comparison_can_fail(vessel: FMU) -> None:
    """A model that differs by 0.1 % in one mass is caught by the per-step comparison."""
    rng = np.random.default_rng(7)
    actions, disturbances = rng.uniform(-1.0, 1.0, (STEPS, 2)), np.zeros((STEPS, 3))
    start = np.array(START_CASES[1])
    fmu_states = fmu_trajectory(vessel, start, actions, disturbances, m11=19.019)
    with pytest.raises(AssertionError):
        assert_close_per_step(fmu_states, twin_trajectory(start, actions, disturbances))


@pytest.mark.parametrize("case", sorted(START_CASES))
def test_both_match_the_hand_computed_step(vessel: FMU, case: int) -> None:
    """docs/conventions.md §1: from rest, tau_u = 1 for one step gives u_1 = 1/19 and X_1 = X_0 (and nothing else moves)."""
    start = np.array(START_CASES[case])
    by_hand = start.copy()
    by_hand[0] = 1.0 / 19.0
    action, no_disturbance = np.array([[1.0, 0.0]]), np.zeros((1, 3))
    twin = euler_step(start, action[0])
    fmu = fmu_trajectory(vessel, start, action, no_disturbance)[1]
    for result in (twin, fmu):
        assert result[0] == pytest.approx(1.0 / 19.0, rel=1e-15)
        assert np.array_equal(result[1:], by_hand[1:])
    # the second step moves the bow along the heading by u_1 (eq. (1), (2) with the old state)
    second = fmu_trajectory(vessel, start, np.array([[1.0, 0.0]] * 2), np.zeros((2, 3)))[2]
    psi = start[5]
    assert second[3] == pytest.approx(start[3] + math.cos(psi) / 19.0, abs=1e-15)
    assert second[4] == pytest.approx(start[4] + math.sin(psi) / 19.0, abs=1e-15)
    assert euler_step(twin, action[0])[3:5] == pytest.approx(second[3:5], abs=1e-15)
