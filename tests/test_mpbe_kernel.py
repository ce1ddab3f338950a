"""MPBE's C rollout (rlfd.mpbe.mpbe_kernel): where it applies, and that it plans what the numpy rollout plans."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
import torch

from fmu.harbor.harbor import Obstacle, paper_harbor
from fmu.limits import OperatingLimits
from fmu.vessel import PAPER_VESSEL
from rlfd.mpbe.governor import PlanGovernor
from rlfd.mpbe.dynamics import KnownModel, LearnedModel
from rlfd.mpbe.mpbe import MPBE, harbor_rule
from rlfd.networks.nets import EnsembleCritic, make_actor
from rlfd.task import BerthTask

TASK = BerthTask()


class Wrapped(torch.nn.Module):
    def __init__(self, inner: torch.nn.Module):
        super().__init__()
        self.inner = inner

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.inner(obs)


def nets(seed: int = 0):
    torch.manual_seed(seed)
    return make_actor(), EnsembleCritic(2)


def states_near_the_walls(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Raw states all over the paper's water, many within a step of its redundancy box."""
    rng = np.random.default_rng(seed)
    s = np.column_stack([rng.uniform(-0.3, 0.3, (n, 3)), rng.uniform(0.2, 9.8, n), rng.uniform(0.2, 5.8, n),
                         rng.uniform(-7.0, 7.0, n)])
    return s, rng.uniform(-1.0, 1.0, (n, 2))


def pair(model, governor=None, **kw) -> tuple[MPBE, MPBE]:
    actor, critic = nets()
    made = [MPBE(actor, critic, model, TASK, 0.9, 0.3, governor=governor, seed=5, kernel=k, **kw) for k in (True, False)]
    assert made[0].kernel is not None and made[1].kernel is None
    return made[0], made[1]


def fitted_model() -> LearnedModel:
    torch.manual_seed(1)
    model = LearnedModel(TASK)
    model.out_scale.copy_(torch.tensor([0.02, 0.01, 0.02, 0.2, 0.2, 0.05]))
    return model


@pytest.mark.parametrize("known", [True, False])
@pytest.mark.parametrize("governed", [False, True])
@pytest.mark.parametrize("optimizer", ["shooting", "cem", "mppi"])
def test_c_rollout_plans_what_the_numpy_rollout_plans(known, governed, optimizer):
    """Labels to 1e-12 and scores to 1e-9 of the numpy rollout's under the same noise, for every set-up
    the kernel takes, on states where sequences run into the walls, with the governor's estimate of a
    yaw moment, and after every network moved in place (a stale packed copy would be a wrong label)."""
    model = KnownModel() if known else fitted_model()
    governor = PlanGovernor(OperatingLimits(), PAPER_VESSEL, 0.9) if governed else None
    fast, slow = pair(model, governor, horizon=6, optimizer=optimizer, include_actor=True)
    states, prev = states_near_the_walls(24)
    for round_ in range(2):
        if governor is not None:
            governor.yaw_disturbance = 0.04 if round_ else None
        for i in range(len(states)):
            a, sa = fast.label(states[i:i + 1], prev[i:i + 1], return_scores=True)
            b, sb = slow.label(states[i:i + 1], prev[i:i + 1], return_scores=True)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
            np.testing.assert_allclose(sa, sb, rtol=1e-12, atol=1e-9)
        with torch.no_grad():
            for p in [*fast.nets[torch][0].parameters(), *fast.nets[torch][1].parameters(),
                      *(model.net.parameters() if not known else [])]:
                p.add_(0.05 * torch.randn_like(p))
            if not known:
                model.out_scale.mul_(1.5)
    assert fast.queries == slow.queries == 48
    assert fast.invalid_count == slow.invalid_count


def test_a_non_finite_yaw_estimate_is_not_an_ungoverned_action():
    """A NaN estimate makes the governor's bounds NaN: the C governor (the controller FMU's governor.h)
    gives NaN as numpy's does, so both paths plan the same (every sequence diverges at its first step),
    and neither passes the actor's tau_r on ungoverned."""
    governor = PlanGovernor(OperatingLimits(), PAPER_VESSEL, 0.9)
    fast, slow = pair(KnownModel(), governor, horizon=3)
    governor.yaw_disturbance = float("nan")
    states, prev = states_near_the_walls(3, seed=2)
    with np.errstate(all="ignore"):
        a, sa = fast.label(states, prev, return_scores=True)
        b, sb = slow.label(states, prev, return_scores=True)
    assert np.isnan(a[:, 1]).all() and np.isnan(b[:, 1]).all()
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sa, sb)
    assert fast.invalid_count == slow.invalid_count == 30


@pytest.mark.parametrize("surge_scale", [400.0, float("inf")])
def test_c_rollout_counts_divergence_and_batches_many_rows(surge_scale):
    """A model that predicts absurd (or infinite) speeds diverges in some sequences: the same count as
    numpy's, diverged states held at their last finite value (the scores stay finite), and the same
    labels for 7 states x 10 sequences at once (70 rows, more than one C batch of 32)."""
    model = fitted_model()
    model.out_scale.copy_(torch.tensor([surge_scale, 400.0, 100.0, 0.2, 0.2, 0.05]))
    fast, slow = pair(model, horizon=3)
    states, prev = states_near_the_walls(7, seed=3)
    a, sa = fast.label(states, prev, return_scores=True)
    with np.errstate(all="ignore"):
        b, sb = slow.label(states, prev, return_scores=True)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sa, sb, rtol=1e-12, atol=1e-9)
    assert np.isfinite(sa).all()
    assert fast.invalid_count == slow.invalid_count > 0


def test_c_rollout_applies_to_the_stock_setups_only():
    actor, critic = nets()
    governor = PlanGovernor(OperatingLimits(), PAPER_VESSEL, 0.9)
    for model in (KnownModel(), LearnedModel(TASK)):
        for gov in (None, governor):
            assert MPBE(actor, critic, model, TASK, 0.9, 0.3, governor=gov).kernel is not None
    paper = paper_harbor()
    pier = Obstacle("pier", "pier", np.array([[4.0, 2.0], [5.0, 2.0], [5.0, 3.0]]))
    with_obstacle = dataclasses.replace(paper, obstacles=(pier,))
    not_taken = [
        dict(terminates=harbor_rule(with_obstacle)),  # not a box: the exact redundancy rule, numpy
        dict(model=lambda s, a: s),  # a model of the user's own
        dict(model=KnownModel(step_size=2.0)),  # eq. (5) over 2 s
        dict(actor=Wrapped(actor)),  # an actor of the user's own (numpy calls it through torch)
        dict(governor=lambda s, a: a),
        dict(terminates=functools.wraps(harbor_rule(paper))(lambda s: harbor_rule(paper)(s) | (s[..., 2] > 0.05))),
        dict(actor=torch.nn.Sequential(torch.nn.Linear(9, 30), torch.nn.ReLU(), torch.nn.Linear(30, 3))),  # not 2 actions
        dict(model=LearnedModel(TASK), critic=EnsembleCritic(2, obs_dim=10)),  # not the 9 + 2 inputs the C reads
    ]
    for change in not_taken:
        kw = {"actor": actor, "model": KnownModel(), "critic": critic, **change}
        a, m, c = kw.pop("actor"), kw.pop("model"), kw.pop("critic")
        assert MPBE(a, c, m, TASK, 0.9, 0.3, **kw).kernel is None, change


def test_without_a_compiler_mpbe_plans_in_numpy_and_says_so(monkeypatch):
    import rlfd.mpbe.mpbe_kernel as kernel_module

    monkeypatch.setattr(kernel_module, "_LIBRARY", None)
    monkeypatch.setenv("CC", "/nonexistent/cc")
    actor, critic = nets()
    with pytest.warns(RuntimeWarning, match="MPBE plans in numpy"):
        expert = MPBE(actor, critic, KnownModel(), TASK, 0.9, 0.3)
    assert expert.kernel is None
    states, prev = states_near_the_walls(2)
    assert np.isfinite(expert.label(states, prev)).all()


def test_c_rollout_is_reentrant_across_threads():
    """ctypes releases the GIL during the call: two threads planning at once (each its own MPBE) get the
    labels each gets alone."""
    from concurrent.futures import ThreadPoolExecutor

    states, prev = states_near_the_walls(40, seed=4)
    experts = [pair(model, horizon=8)[0] for model in (fitted_model(), KnownModel()) * 4]  # built here: seeds torch
    starts = [e.rng.bit_generator.state for e in experts]

    def labels(i: int) -> np.ndarray:
        experts[i].rng.bit_generator.state = starts[i]
        return np.concatenate([experts[i].label(states[k:k + 1], prev[k:k + 1]) for k in range(len(states))])

    alone = [labels(i) for i in range(2)]
    with ThreadPoolExecutor(2) as pool:
        together = list(pool.map(labels, range(len(experts))))
    assert not np.array_equal(alone[0], alone[1])
    for i, got in enumerate(together):
        np.testing.assert_array_equal(got, alone[i % 2])


DRIFT_TASK = dataclasses.replace(TASK, observe_drift=True)


@pytest.mark.parametrize("governed", [False, True])
def test_c_rollout_with_the_drift_folded_plans_what_numpy_plans(governed):
    """With the drift observed (12 observations, f_hat's 12 inputs) the C rollout folds each state's drift
    into the first layers' biases: labels to 1e-12 and scores to 1e-9 of the numpy rollout, which
    concatenates it; several states with different drifts in one call, no drift (zeros), and after the
    networks moved. The known model with the drift as tau_d stays in numpy."""
    torch.manual_seed(0)
    actor, critic = make_actor(DRIFT_TASK.obs_dim), EnsembleCritic(2, obs_dim=DRIFT_TASK.obs_dim)
    torch.manual_seed(1)
    model = LearnedModel(DRIFT_TASK)
    model.out_scale.copy_(torch.tensor([0.02, 0.01, 0.02, 0.2, 0.2, 0.05]))
    governor = PlanGovernor(OperatingLimits(), PAPER_VESSEL, 0.9) if governed else None
    fast, slow = (MPBE(actor, critic, model, DRIFT_TASK, 0.9, 0.3, horizon=5, governor=governor, seed=5, kernel=k)
                  for k in (True, False))
    assert fast.kernel is not None and slow.kernel is None
    assert MPBE(actor, critic, KnownModel(), DRIFT_TASK, 0.9, 0.3).kernel is None
    states, prev = states_near_the_walls(6, seed=4)
    drift = np.random.default_rng(4).normal(0.0, 0.2, (6, 3))
    for round_ in range(2):
        for rows in (slice(0, 1), slice(1, 4)):  # one state, and three with their own drifts in one call
            a, sa = fast.label(states[rows], prev[rows], return_scores=True, drift=drift[rows])
            b, sb = slow.label(states[rows], prev[rows], return_scores=True, drift=drift[rows])
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
            np.testing.assert_allclose(sa, sb, rtol=1e-12, atol=1e-9)
        a, b = fast.label(states[4:], prev[4:]), slow.label(states[4:], prev[4:])  # no estimate yet: zeros
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        with torch.no_grad():
            for p in [*actor.parameters(), *critic.parameters(), *model.net.parameters()]:
                p.add_(0.05 * torch.randn_like(p))
    twins = [MPBE(actor, critic, model, DRIFT_TASK, 0.9, 0.3, horizon=5, governor=governor, seed=9) for _ in range(2)]
    _, still = twins[0].label(states[:1], prev[:1], return_scores=True, drift=drift[:1])
    _, pushed = twins[1].label(states[:1], prev[:1], return_scores=True, drift=drift[:1] + 0.5)
    assert np.abs(still - pushed).min() > 0  # the same noise: the drift alone moves every score


def test_the_rollouts_products_sum_in_the_order_of_the_inputs_from_zero():
    """Every shipped run's MPBE labels rest on this order: each output is ((0 + x0 w0) + x1 w1) + ..., one
    rounding per product and per sum. Checked as bits on every remainder of the kernel's 4 x 4 blocks, with
    no inputs, with signed zeros, and with rows further apart than their width (as the rollout lays out its
    observations), against a sequential float64 sum in numpy (which rounds as C does without FMA contraction).
    Another order of the same sums differs on most of these cases."""
    import ctypes

    from rlfd.mpbe.mpbe_kernel import library

    lib = library()
    p, i = ctypes.c_void_p, ctypes.c_int
    lib.mpbe_product.argtypes = [i, i, i, p, i, p, p, i]
    lib.mpbe_product.restype = None
    rng = np.random.default_rng(7)
    for rows in range(0, 11):
        for n_out in (1, 2, 3, 4, 5, 6, 7, 8, 9, 100):
            n_in = int(rng.integers(0, 40))
            x_pad, out_pad = (int(v) for v in rng.integers(0, 3, size=2))
            x = rng.normal(size=(rows, n_in + x_pad)) * 10.0 ** rng.integers(-3, 4, size=(rows, n_in + x_pad))
            x[rng.random(x.shape) < 0.1] = -0.0
            w = np.ascontiguousarray(rng.normal(size=(n_in, n_out)))
            out = np.full((rows, n_out + out_pad), 7.0)
            lib.mpbe_product(rows, n_in, n_out, x.ctypes.data, n_in + x_pad, w.ctypes.data, out.ctypes.data,
                             n_out + out_pad)
            expected = np.zeros((rows, n_out))
            for k in range(n_in):
                expected = expected + x[:, k:k + 1] * w[k:k + 1, :]
            assert out[:, :n_out].tobytes() == expected.tobytes(), (rows, n_in, n_out)
            assert (out[:, n_out:] == 7.0).all(), "wrote between the rows"
