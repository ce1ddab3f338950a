"""The two BerthingController variants (docs/export.md): the previous action is always the action
output, in the Jacobi call order of libcosim and fmpy's simulate_ssp (set inputs, doStep, read
outputs); the predictive variant has no feedthrough and predicts with the vessel's eq. (5)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from fmu.fmi.annotations import read_provenance
from fmu.twin import integrate
from fmu.vessel import PAPER_VESSEL, STATE_NAMES, VesselParams
from rlfd.export.export import actor_to_fmu
from rlfd.export.policy import as_policy, policy_numpy
from rlfd.networks.nets import make_actor
from rlfd.task import BerthTask

TASK = BerthTask()


@pytest.fixture(scope="module")
def actor() -> torch.nn.Module:
    torch.manual_seed(21)
    return make_actor().eval()


@pytest.fixture(scope="module", params=["predictive", "feedthrough"])
def variant_fmu(request: pytest.FixtureRequest, actor: torch.nn.Module, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    out = tmp_path_factory.mktemp("variants") / f"{request.param}.fmu"
    return request.param, actor_to_fmu(actor, TASK, out, feedthrough=request.param == "feedthrough")


@pytest.fixture(scope="module")
def predictive_fmu(actor: torch.nn.Module, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return actor_to_fmu(actor, TASK, tmp_path_factory.mktemp("variants") / "default.fmu")


def slow_states(n: int, seed: int) -> np.ndarray:
    """States at berthing speeds in the harbor, where the actor is not saturated."""
    rng = np.random.default_rng(seed)
    low, high = np.array([-0.2, -0.05, -0.1, 1.0, 1.0, -2 * math.pi]), np.array([0.3, 0.05, 0.1, 9.0, 5.0, 2 * math.pi])
    return rng.uniform(low, high, size=(n, 6))


def jacobi_run(path: Path, states: np.ndarray, parameters: dict[str, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Drive the FMU with fmpy in the Jacobi order: per step set the inputs, doStep, then read the
    outputs and the previous action. Returns (outputs, previous actions), one row per step."""
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=_extracted(path), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="controller")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    for name, value in (parameters or {}).items():
        fmu.setReal([vr[name]], [value])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    outputs, previous = np.empty((len(states), 2)), np.empty((len(states), 2))
    for k, s in enumerate(states):
        fmu.setReal([vr[n] for n in STATE_NAMES], list(s))
        fmu.doStep(currentCommunicationPoint=float(k), communicationStepSize=1.0)
        outputs[k] = fmu.getReal([vr["tau_u"], vr["tau_r"]])
        previous[k] = fmu.getReal([vr["prev_tau_u"], vr["prev_tau_r"]])
    fmu.terminate()
    fmu.freeInstance()
    return outputs, previous


_EXTRACTED: dict[Path, str] = {}


def _extracted(path: Path) -> str:
    from fmpy import extract

    if path not in _EXTRACTED:
        _EXTRACTED[path] = extract(str(path))
    return _EXTRACTED[path]


def test_previous_action_is_the_action_output_in_jacobi_order(variant_fmu: tuple[str, Path]) -> None:
    """The bug of issue 16: the old FMU stored prev := tau in doStep and recomputed its outputs with that
    new previous action, so the action a Jacobi master read was not the one the FMU kept."""
    variant, path = variant_fmu
    assert read_provenance(path)["variant"] == variant
    outputs, previous = jacobi_run(path, slow_states(60, 1))
    assert np.ptp(outputs, axis=0).min() > 1e-3  # the actions change: the comparison can fail
    if variant == "feedthrough":  # its next output uses the action it output last
        np.testing.assert_array_equal(previous, outputs)
    else:  # the output at t_k is computed at the end of the step into t_k, with a_{k-1} as previous
        np.testing.assert_array_equal(previous[1:], outputs[:-1])


def test_outputs_follow_the_documented_arithmetic_in_jacobi_order(variant_fmu: tuple[str, Path], actor: torch.nn.Module) -> None:
    """feedthrough: o_k = mu(s_k, o_{k-1}); predictive: o_k = mu(s_hat, o_{k-1}) with s_hat the eq. (5)
    step of the input s_k under the action o_{k-1} it output for that step (o_{-1} = 0: the
    predictive FMU outputs zero thrust until it is given a state)."""
    variant, path = variant_fmu
    states = slow_states(40, 2)
    outputs, _ = jacobi_run(path, states)
    policy = as_policy(actor)
    applied = np.vstack([np.zeros(2), outputs[:-1]])  # no inputs before initialization: zero thrust first
    seen = states if variant == "feedthrough" else integrate(states, applied)
    np.testing.assert_allclose(outputs, policy_numpy(policy, TASK, seen, applied), rtol=0, atol=1e-12)


def test_model_description_declares_the_variant(variant_fmu: tuple[str, Path]) -> None:
    variant, path = variant_fmu
    md = read_model_description(str(path))
    for output in md.outputs:
        deps = {v.name for v in output.dependencies}
        assert deps == (set(STATE_NAMES) if variant == "feedthrough" else set()), output.variable.name
    parameters = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    if variant == "predictive":
        assert {k: parameters[k] for k in PAPER_VESSEL.as_dict()} == PAPER_VESSEL.as_dict()
        assert parameters["h"] == 1.0 and parameters["integrator"] == 0.0
        assert "no feedthrough" in md.description
    else:
        assert set(parameters) == {"tau_u_max", "tau_r_max"} and "direct feedthrough" in md.description


def test_predictive_start_without_a_state_is_zero_thrust(predictive_fmu: Path, actor: torch.nn.Module) -> None:
    """fmpy's simulate_ssp: no inputs before initialization, all-zero inputs at the first step. The
    predictive FMU outputs zero thrust for that step and predicts from the first real state on."""
    path = predictive_fmu
    states = np.vstack([np.zeros(6), slow_states(5, 4)])
    outputs, previous = jacobi_run(path, states)
    assert not outputs[0].any() and not previous[0].any()
    policy = as_policy(actor)
    applied = np.vstack([np.zeros(2), outputs[:-1]])
    np.testing.assert_allclose(outputs[1:], policy_numpy(policy, TASK, integrate(states[1:], applied[1:]), applied[1:]), rtol=0, atol=1e-12)
    later = np.vstack([slow_states(1, 5), np.zeros((3, 6))])  # zeros after the first step are a state like any other
    outputs, _ = jacobi_run(path, later)
    assert np.abs(outputs[1:]).min(axis=1).max() > 0


def test_predictor_uses_its_hull_parameters(predictive_fmu: Path, actor: torch.nn.Module) -> None:
    path = predictive_fmu
    hull = VesselParams(**{k: 1.1 * v for k, v in PAPER_VESSEL.as_dict().items()})
    states = slow_states(20, 3)
    outputs, _ = jacobi_run(path, states, parameters=hull.as_dict())
    policy = as_policy(actor)
    applied = np.vstack([np.zeros(2), outputs[:-1]])
    expected = policy_numpy(policy, TASK, integrate(states, applied, params=hull), applied)
    np.testing.assert_allclose(outputs, expected, rtol=0, atol=1e-12)
    nominal, _ = jacobi_run(path, states)
    assert np.abs(nominal - outputs).max() > 1e-6
