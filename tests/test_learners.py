"""Update rules of the learners on small hand-checkable cases (twin backend, tiny networks' inputs)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from rlfd.algos import make_learner
from rlfd.buffers import ReplayBuffer
from rlfd.config import TrainConfig
from rlfd.dynamics import KnownModel, LearnedModel
from rlfd.mpbe import MPBE, box_rule, harbor_rule
from rlfd.nets import EnsembleCritic, make_actor, numpy_critic, numpy_mlp
from rlfd.task import BerthTask, observation, reward

TASK = BerthTask()
START = np.array([0.0, 0.0, 0.0, 9.0, 5.0, 1.5 * math.pi])


def learner(algo: str, **kw):
    cfg = TrainConfig(algo=algo, backend="twin", batch_size=8, buffer_size=64, model="known", **kw)
    return make_learner(cfg, TASK, box_rule(), KnownModel())


def fill(lrn, n: int = 16, seed: int = 0, terminated: bool = False) -> None:
    rng = np.random.default_rng(seed)
    for name, buf in lrn.buffers.items():
        for _ in range(n):
            s = START + rng.normal(0, 0.1, 6)
            prev = rng.uniform(-1, 1, 2)
            a = rng.uniform(-1, 1, 2)
            s2 = START + rng.normal(0, 0.1, 6)
            buf.add(observation(s, prev, TASK), a, -1.0, observation(s2, a, TASK), terminated, s, prev, s2,
                    rng.uniform(-1, 1, 2) if buf.with_expert else None)


def params(module: nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b))


# ---- networks and buffers -----------------------------------------------------------------------

def test_fused_critic_heads_are_independent_mlps_and_numpy_views_follow_training():
    torch.manual_seed(0)
    critic = EnsembleCritic(2)
    obs, act = torch.randn(5, 9), torch.randn(5, 2)
    q = critic(obs, act)
    for j in range(2):
        x = torch.cat([obs, act], -1)
        for i, (w, b) in enumerate(zip(critic.weights, critic.biases)):
            x = x @ w[j] + b[j]
            x = torch.relu(x) if i < 2 else x
        torch.testing.assert_close(q[j], x.squeeze(-1))
    torch.testing.assert_close(critic.q1(obs, act), q[0])
    as_numpy = numpy_critic(critic)
    opt = torch.optim.Adam(critic.parameters(), lr=0.1, fused=True)
    critic(obs, act).sum().backward()
    opt.step()  # in place: the numpy views must see the new weights
    np.testing.assert_allclose(as_numpy(obs.numpy(), act.numpy()), critic(obs, act).detach().numpy(), rtol=1e-5, atol=1e-5)


def test_actor_structure_and_numpy_view():
    actor = make_actor()
    assert [k for k in actor.state_dict()] == ["0.weight", "0.bias", "2.weight", "2.bias"]
    assert actor.state_dict()["0.weight"].shape == (30, 9)
    obs = torch.randn(4, 9)
    np.testing.assert_allclose(numpy_mlp(actor)(obs.numpy()), actor(obs).detach().numpy(), rtol=1e-5, atol=1e-6)


def test_ring_buffer_wraps_and_round_trips():
    buf = ReplayBuffer(4, 2, with_expert=True)
    for i in range(6):
        buf.add(np.full(9, i), [i, i], float(i), np.full(9, i + 1), i == 5, np.full(6, i), [0, 0], np.full(6, i + 1), [-i, -i])
    assert len(buf) == 4 and buf.ptr == 2
    rows = buf.all()
    assert sorted(rows.rew.tolist()) == [2.0, 3.0, 4.0, 5.0]
    assert rows.terminated.tolist() == [0.0, 1.0, 0.0, 0.0]  # rows 4, 5 overwrote 0, 1
    copy = ReplayBuffer(4, 2, with_expert=True)
    copy.load_state_dict(buf.state_dict())
    torch.testing.assert_close(copy.sample().act_expert, buf.sample().act_expert)


# ---- targets: truncation bootstraps, termination does not --------------------------------------

@pytest.mark.parametrize("algo", ["td3", "mpddpg"])
def test_terminated_transitions_do_not_bootstrap(algo):
    lrn = learner(algo)
    rew, next_obs = torch.tensor([1.0, 1.0]), torch.randn(2, 9)
    target = lrn.smoothed_target if algo == "td3" else lrn.ddpg_target
    y = target(rew, next_obs, torch.tensor([1.0, 0.0]))
    assert y[0] == 1.0  # terminated: r alone
    with torch.no_grad():
        q_next = lrn.critic_target(next_obs[1:], lrn.actor_target(next_obs[1:])).min(0).values
    if algo == "mpddpg":
        torch.testing.assert_close(y[1:], 1.0 + 0.9 * q_next)  # eq. (25)
    assert y[1] != 1.0


# ---- TD3 ----------------------------------------------------------------------------------------

def test_td3_delays_actor_and_targets():
    lrn = learner("td3")
    fill(lrn)
    actor0, target0, critic0 = params(lrn.actor), params(lrn.actor_target), params(lrn.critic)
    lrn.update()
    assert same(params(lrn.actor), actor0) and same(params(lrn.actor_target), target0)
    assert not same(params(lrn.critic), critic0)
    lrn.update()
    assert not same(params(lrn.actor), actor0) and not same(params(lrn.actor_target), target0)


def test_soft_update_is_lerp_by_tau():
    lrn = learner("td3", tau=0.25)
    before = params(lrn.critic_target)
    with torch.no_grad():
        for p in lrn.critic.parameters():
            p.add_(1.0)
    lrn.update_targets()
    for b, t in zip(before, lrn.critic_target.parameters()):
        torch.testing.assert_close(t, b + 0.25)  # eq. (40): 0.25 (b + 1) + 0.75 b


@pytest.mark.parametrize("algo", ["td3", "sgac", "mpddpg", "mpddpg-smbc"])
def test_target_networks_keep_no_autograd_history(algo):
    """Soft updates run outside autograd: after several updates no target parameter requires grad or
    carries a grad_fn (a recorded LerpBackward chain grows memory and slows every update)."""
    lrn = learner(algo)
    fill(lrn)
    for _ in range(4):  # TD3's policy delay 2: two target updates
        lrn.update()
    targets = list(lrn.actor_target.parameters()) + list(lrn.critic_target.parameters())
    assert targets and lrn.updates == 4
    assert not any(p.requires_grad for p in targets)
    assert all(p.grad_fn is None for p in targets)


# ---- SGAC ---------------------------------------------------------------------------------------

def test_sgac_actor_gradient_includes_lambda_term():
    """With a critic blind to the action, the actor's gradient is the lambda term alone:
    d/d b2 mean(lambda ||mu - a_E||^2 / (2 sigma^2)) = lambda / (B sigma^2) sum (mu - a_E)(1 - mu^2)."""
    lrn = learner("sgac", lambda_init=2.0, sigma=0.5, zeta=0.0)
    fill(lrn)
    with torch.no_grad():
        lrn.critic.weights[0][:, 9:, :] = 0.0  # Q independent of the action
    lrn.critic_step = lambda loss: None  # ... and it stays so
    grads, seen = capture_actor_grad(lrn, "main")
    lrn.update()
    obs, a_e = seen["obs"], seen["act_expert"]
    with torch.no_grad():
        mu = lrn.actor(obs)
    expected = 2.0 / (obs.shape[0] * 0.5 ** 2) * ((mu - a_e) * (1 - mu ** 2)).sum(0)  # eq. (35)
    torch.testing.assert_close(grads["b2"], expected, rtol=1e-4, atol=1e-6)


def test_dual_lambda_rises_while_d_exceeds_epsilon_and_never_goes_negative():
    lrn = learner("sgac", lambda_init=0.5, zeta=0.1, epsilon=0.0)
    fill(lrn)
    history = [lrn.lam]
    for _ in range(5):
        lrn.update()
        history.append(lrn.lam)
    assert all(b > a for a, b in zip(history, history[1:]))  # D > 0 = epsilon: eq. (36) raises lambda
    lrn.cfg.epsilon = 1e6  # D far below the tolerance: lambda falls, clipped at 0
    for _ in range(5):
        lrn.update()
        assert lrn.lam >= 0.0
    assert lrn.lam == 0.0


def test_sgac_agent_acts_and_mpbe_labels():
    lrn = learner("sgac")
    rng = np.random.default_rng(0)
    obs = observation(START, np.zeros(2), TASK).astype(np.float32)
    d = lrn.behaviour(0, obs, START, np.zeros(2), rng, warmup=False)
    assert d.label is not None and d.buffer == "main"
    assert not np.allclose(d.action, d.label)  # executed: mu(s) + Z, not the expert's action


# ---- MPBE ---------------------------------------------------------------------------------------

class ZeroCritic(nn.Module):
    def forward(self, obs, act):
        return torch.zeros(2, obs.shape[0])


def zero_actor() -> nn.Sequential:
    actor = make_actor()
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
    return actor  # mu(s) = tanh(0) = 0


def test_mpbe_returns_the_best_scored_candidate():
    """H = 1, mu = 0, Q = 0: G_m = R(s_0) - 0.1 ||a_m - a_prev||, so the expert is the candidate closest to a_prev."""
    expert = MPBE(zero_actor(), ZeroCritic(), KnownModel(), TASK, gamma=0.9, sigma=0.3, sequences=10, horizon=1, seed=7)
    prev = np.array([[0.4, -0.2]])
    label, scores = expert.label(START[None], prev, return_scores=True)
    candidates = np.clip(np.random.default_rng(7).standard_normal((1, 10, 2)) * 0.3, -1, 1)[0]
    hand = reward(START, np.zeros(2), np.zeros(2), TASK) - 0.1 * np.linalg.norm(candidates - prev, axis=1)
    np.testing.assert_allclose(scores[0], hand, rtol=1e-6)
    np.testing.assert_allclose(label[0], candidates[np.argmax(hand)])


def test_mpbe_prefers_what_the_critic_values():
    """H = 1 with a terminal critic that rewards surge speed: the expert picks the largest tau_u."""

    class SpeedCritic(nn.Module):
        def forward(self, obs, act):
            return (1000.0 * obs[:, 0]).expand(2, -1)  # obs[0] = u / 0.5

    expert = MPBE(zero_actor(), SpeedCritic(), KnownModel(), TASK, 0.9, 0.3, sequences=10, horizon=1, seed=3)
    for states in (torch.tensor(START[None], dtype=torch.float32), START[None]):  # torch and numpy paths
        prev = states[:, :2] * 0
        label, scores = expert.label(states, prev, return_scores=True)
        assert scores.shape == (1, 10)
    candidates = np.clip(np.random.default_rng(3).standard_normal((1, 10, 2)) * 0.3, -1, 1)[0]
    assert label[0][0] == candidates[:, 0].max()


def test_mpbe_masks_after_a_predicted_termination_and_counts_divergence():
    """X = 9.4 heading east at u = 0.2: every first step ends beyond X = 9.5, so every score is the penalty."""
    s = np.array([[0.2, 0.0, 0.0, 9.4, 3.0, 0.0]])
    expert = MPBE(zero_actor(), ZeroCritic(), KnownModel(), TASK, 0.9, 0.3, sequences=10, horizon=3, seed=0)
    _, scores = expert.label(s, np.zeros((1, 2)), return_scores=True)
    np.testing.assert_array_equal(scores, np.full((1, 10), TASK.termination_penalty))
    blow_up = MPBE(zero_actor(), ZeroCritic(), lambda st, a: st * np.nan, TASK, 0.9, 0.3, horizon=2)
    _, scores = blow_up.label(START[None], np.zeros((1, 2)), return_scores=True)
    assert blow_up.invalid_count == 10 and np.all(scores == TASK.termination_penalty)


def test_mpbe_batched_label_matches_per_state_shape_and_harbor_rule():
    expert = MPBE(make_actor(), EnsembleCritic(2), KnownModel(), TASK, 0.9, 0.3, include_actor=True,
                  terminates=harbor_rule(__import__("fmu.harbor", fromlist=["paper_harbor"]).paper_harbor()))
    states = torch.tensor(np.stack([START, START + 0.1, START - 0.1]), dtype=torch.float32)
    labels = expert.label(states, torch.zeros(3, 2))
    assert labels.shape == (3, 2) and bool((labels.abs() <= 1).all())


# ---- MP-DDPG ------------------------------------------------------------------------------------

def test_mpddpg_plain_executes_the_expert():
    lrn = learner("mpddpg")
    obs = observation(START, np.zeros(2), TASK).astype(np.float32)
    d = lrn.behaviour(0, obs, START, np.zeros(2), np.random.default_rng(0), warmup=False)
    np.testing.assert_array_equal(d.action, d.label)
    assert lrn.critic.n == 1  # DDPG's single critic, eq. (19) / (25)


def test_sm_alternates_expert_and_agent_into_two_buffers():
    from rlfd.evaluate import make_env

    lrn = learner("mpddpg-smbc")
    env = make_env(lrn.cfg)
    obs, info = env.reset(seed=0)
    state, prev, rng = np.asarray(info["state"]), np.zeros(2), np.random.default_rng(0)
    kinds = []
    for k in range(6):
        d = lrn.behaviour(k, obs, state, prev, rng, warmup=False)
        kinds.append(d.buffer)
        next_obs, r, term, trunc, info = env.step(d.action)
        lrn.store(d, obs, next_obs, r, term, state, prev, np.asarray(info["state"]))
        obs, state, prev = next_obs, np.asarray(info["state"]), np.asarray(info["prev_action"])
    assert kinds == ["agent", "expert"] * 3  # k = 0 even: the agent; k odd: the expert (Algorithm 2)
    expert, agent = lrn.buffers["expert"].all(), lrn.buffers["agent"].all()
    assert len(lrn.buffers["expert"]) == 3 and len(lrn.buffers["agent"]) == 3
    torch.testing.assert_close(expert.state, agent.next_state)  # RB_E holds steps 1, 3, 5; RB_theta 0, 2, 4
    actor0 = params(lrn.actor)
    lrn.update()
    assert not same(params(lrn.actor), actor0)


def capture_actor_grad(lrn, buffer: str) -> tuple[dict, dict]:
    """Replace the actor step by a gradient capture and remember the sampled batch of ``buffer``."""
    grads, seen = {}, {}

    def capture(loss):
        lrn.actor_opt.zero_grad()
        loss.backward()
        grads["b2"] = lrn.actor[2].bias.grad.clone()

    lrn.actor_step = capture
    sample = lrn.buffers[buffer].sample

    def remember(*a, **k):
        b = sample(*a, **k)
        seen["obs"], seen["act"] = b.obs.clone(), b.act.clone()
        seen["act_expert"] = None if b.act_expert is None else b.act_expert.clone()
        return b

    lrn.buffers[buffer].sample = remember
    return grads, seen


def test_smbc_actor_gradient_is_lambda_bc_times_the_bc_norm_gradient():
    """Critic blind to the action: d/d b2 of lambda_BC mean ||mu(s_E) - a_E|| = lambda_BC / B sum (mu - a)/||mu - a|| (1 - mu^2)."""
    lrn = learner("mpddpg-smbc", lambda_bc=0.5)
    fill(lrn)
    with torch.no_grad():
        lrn.critic.weights[0][:, 9:, :] = 0.0
    lrn.critic_step = lambda loss: None
    grads, seen = capture_actor_grad(lrn, "expert")
    lrn.update()
    with torch.no_grad():
        mu = lrn.actor(seen["obs"])
    diff = mu - seen["act"]
    expected = 0.5 / len(mu) * (diff / diff.norm(dim=-1, keepdim=True) * (1 - mu ** 2)).sum(0)  # eq. (31)
    torch.testing.assert_close(grads["b2"], expected, rtol=1e-4, atol=1e-6)


# ---- dynamics model -----------------------------------------------------------------------------

def test_learned_model_fits_twin_transitions():
    from fmu.twin import euler_step

    torch.manual_seed(0)
    model = LearnedModel(TASK, lr=3e-3)
    buf = ReplayBuffer(2000, 256)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        s = np.array([rng.uniform(0, 0.5), rng.uniform(-0.1, 0.1), rng.uniform(-0.2, 0.2), rng.uniform(1, 9),
                      rng.uniform(1, 5), rng.uniform(0, 2 * math.pi)])
        a = rng.uniform(-1, 1, 2)
        buf.add(np.zeros(9), a, 0.0, np.zeros(9), False, s, np.zeros(2), euler_step(s, a))
    first = model.fit([buf], 1, 256)
    last = model.fit([buf], 300, 256)
    assert last < 0.2 * first
    batch = buf.all()
    with torch.no_grad():
        pred = model(batch.state[:100], batch.act[:100])
    np.testing.assert_allclose(model.numpy_forward()(batch.state[:100].numpy(), batch.act[:100].numpy()), pred.numpy(),
                               rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("options", [{"q_filter": True}, {"lambda_mode": "fixed"}])
def test_sgac_ablations_update(options):
    """Both ablations update the actor; fixed mode shows its equivalent weight mean|Q| / alpha as lambda."""
    lrn = learner("sgac", lambda_init=1.0, zeta=0.1, **options)
    fill(lrn)
    actor0 = params(lrn.actor)
    lrn.update()
    assert not same(params(lrn.actor), actor0) and lrn.lam >= 0.0
    if options.get("lambda_mode") == "fixed":
        assert lrn.lam > 0.0 and lrn.lam != 1.0  # mean|Q| / alpha of the batch, not the dual variable


def test_fused_adam_matches_torch_adam():
    from rlfd.optim import FusedAdam

    torch.manual_seed(0)
    ours_net, ref_net = make_actor(), make_actor()
    ref_net.load_state_dict(ours_net.state_dict())
    ours, ref = FusedAdam(ours_net.parameters(), lr=1e-2), torch.optim.Adam(ref_net.parameters(), lr=1e-2, fused=True)
    for _ in range(5):
        x = torch.randn(16, 9)
        for net, opt in ((ours_net, ours), (ref_net, ref)):
            opt.zero_grad()
            (net(x) ** 2).sum().backward()
            opt.step()
    for a, b in zip(ours_net.parameters(), ref_net.parameters()):
        assert torch.equal(a, b)
    copy = FusedAdam(ours_net.parameters())
    copy.load_state_dict(ours.state_dict())
    assert all(torch.equal(a, b) for a, b in zip(copy.exp_avg_sq, ours.exp_avg_sq))
