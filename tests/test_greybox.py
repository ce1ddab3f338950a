"""The grey-box dynamics model (docs/training.md, "MPBE's model"): eq. (3)'s structure with the hull's
six parameters fitted by least squares to the replay data, for the paper's hull and for another one."""

from __future__ import annotations

import numpy as np
import pytest

from fmu import twin
from fmu.vessel import PAPER_VESSEL, VesselParams
from rlfd.mpbe.dynamics import GREYBOX_PRIOR, GreyBoxModel, fit_hull, hull_regression

OTHER_HULL = VesselParams(m11=31.0, m22=52.0, m33=7.5, d11=6.5, d22=17.0, d33=2.2)  # a heavier, stiffer hull


def transitions(params: VesselParams, n: int = 400, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    state = np.column_stack([rng.uniform(-0.3, 0.6, n), rng.uniform(-0.2, 0.2, n), rng.uniform(-0.08, 0.08, n),
                             rng.uniform(1, 9, n), rng.uniform(1, 5, n), rng.uniform(0, 6.3, n)])
    action = rng.uniform(-1, 1, (n, 2))
    return state, action, twin.euler_step(state, action, params)  # eq. (5)


def relative_error(fitted: VesselParams, true: VesselParams) -> float:
    return max(abs(getattr(fitted, k) / v - 1) for k, v in true.as_dict().items())


@pytest.mark.parametrize("hull", [PAPER_VESSEL, OTHER_HULL], ids=["paper", "other"])
def test_least_squares_identifies_the_hull_from_its_transitions(hull: VesselParams) -> None:
    theta = fit_hull(*hull_regression(*transitions(hull)))
    assert theta is not None
    assert relative_error(VesselParams(*theta), hull) < 1e-9


def test_the_yaw_rows_of_governed_steps_are_left_out() -> None:
    state, action, nxt = transitions(OTHER_HULL)
    cap = 0.05
    governed = np.abs(nxt[:, 2]) >= cap  # as if the governor had cut tau_r: the stored tau_r is not the applied one
    stored = action.copy()
    stored[governed, 1] = np.sign(stored[governed, 1])  # the proposal, before the cut
    naive = VesselParams(*fit_hull(*hull_regression(state, stored, nxt)))
    careful = VesselParams(*fit_hull(*hull_regression(state, stored, nxt, ~governed)))
    assert relative_error(careful, OTHER_HULL) < 1e-9 < relative_error(naive, OTHER_HULL)


def test_too_few_or_degenerate_transitions_keep_the_last_fit() -> None:
    state, action, nxt = transitions(OTHER_HULL, n=3)
    assert fit_hull(*hull_regression(state, action, nxt)) is None
    still = np.zeros((50, 6))
    assert fit_hull(*hull_regression(still, np.zeros((50, 2)), still)) is None


@pytest.mark.parametrize("hull", [PAPER_VESSEL, OTHER_HULL], ids=["paper", "other"])
def test_sgac_with_the_greybox_model_identifies_the_vessel_it_trains_on(hull: VesselParams) -> None:
    """Two episodes on the vessel (the twin with ``hull``): its fit is within 0.1 % of every parameter
    (the replay buffer stores float32 states)."""
    from rlfd.api import SGAC
    from rlfd.envs import BerthingEnv

    env = BerthingEnv(case=1, backend="twin", vessel=hull, limit_handling="governor")
    model = SGAC(env, seed=0, model="greybox", warmup_steps=100, batch_size=32, model_updates=5)
    assert model.learner.model.params == GREYBOX_PRIOR
    model.learn(2)
    fitted = model.learner.model
    assert isinstance(fitted, GreyBoxModel) and fitted.fits == 2
    assert relative_error(fitted.params, hull) < 1e-3
    assert model.learner.mpbe.kernel is not None and model.learner.mpbe.kernel.hull is fitted  # plans in C with it
    model.learner.mpbe.kernel.refresh()
    assert model.learner.mpbe.kernel.task.m33 == fitted.params.m33


def test_the_ensemble_predicts_its_members_mean_and_learns_a_second_hull() -> None:
    import torch

    from rlfd.networks.buffers import ReplayBuffer
    from rlfd.mpbe.dynamics import EnsembleModel
    from rlfd.networks.nets import ParameterMirror
    from rlfd.task import BerthTask

    torch.manual_seed(0)
    ensemble = EnsembleModel(BerthTask(), size=3)
    state, action, nxt = transitions(OTHER_HULL, n=2000)
    buffer = ReplayBuffer(4000, 64, False, torch.Generator().manual_seed(0), 9)
    for s, a, n in zip(state, action, nxt):
        buffer.add(np.zeros(9), a, 0.0, np.zeros(9), False, s, np.zeros(2), n)
    s_t, a_t = torch.from_numpy(state[:50]).float(), torch.from_numpy(action[:50]).float()

    def error() -> float:
        with torch.no_grad():
            return float((ensemble(s_t, a_t) - torch.from_numpy(nxt[:50]).float()).abs().max())

    before = error()
    ensemble.fit([buffer], 400, 64)
    assert error() < 0.25 * before  # it learns the second hull's steps (400 minibatches: about 9x better)
    with torch.no_grad():
        members = torch.stack([m(s_t, a_t) for m in ensemble.members]).mean(0)
        np.testing.assert_allclose(ensemble(s_t, a_t).numpy(), members.numpy(), rtol=1e-6, atol=1e-7)
    mirror = ParameterMirror()
    fast = ensemble.numpy_forward(mirror)
    mirror.refresh()
    np.testing.assert_allclose(fast(state[:50], action[:50]), members.numpy(), rtol=1e-5, atol=1e-5)
