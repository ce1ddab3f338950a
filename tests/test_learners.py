"""Update rules of the learners on small hand-checkable cases (twin backend, tiny networks' inputs)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch
from torch import nn

from fmu.harbor.harbor import paper_harbor
from fmu.task import BerthTask, observation, reward
from rlfd.algos import make_learner
from rlfd.networks.buffers import ReplayBuffer
from rlfd.config import make_config
from rlfd.mpbe.dynamics import KnownModel, LearnedModel
from rlfd.mpbe.mpbe import MPBE, harbor_rule
from rlfd.networks.nets import EnsembleCritic, make_actor, numpy_critic, numpy_mlp

TASK = BerthTask()
START = np.array([0.0, 0.0, 0.0, 9.0, 5.0, 1.5 * math.pi])


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread, as in training: two threads on a busy 2-core machine made f_hat's fit 100x slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def learner(algo: str, **kw):
    cfg = make_config(algo, drop_foreign=True, backend="twin", batch_size=8, buffer_size=64, model="known", **kw)
    return make_learner(cfg, TASK, harbor_rule(paper_harbor()), KnownModel())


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


def remember_batches(lrn, buffer: str) -> dict:
    """Keep a copy of the last minibatch ``buffer`` hands out (its views die at the next sample)."""
    seen: dict = {}
    sample = lrn.buffers[buffer].sample

    def remember(*a, **k):
        b = sample(*a, **k)
        seen["obs"], seen["act"] = b.obs.clone(), b.act.clone()
        seen["act_expert"] = None if b.act_expert is None else b.act_expert.clone()
        return b

    lrn.buffers[buffer].sample = remember
    return seen


def capture_actor_grad(lrn, buffer: str) -> tuple[dict, dict]:
    """Replace the actor step by a gradient capture and remember the sampled batch of ``buffer``."""
    grads = {}

    def capture(loss):
        lrn.actor_opt.zero_grad()
        loss.backward()
        grads["b2"] = lrn.actor[2].bias.grad.clone()

    lrn.actor_step = capture
    return grads, remember_batches(lrn, buffer)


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
    history = [lrn.imitation_weight]
    for _ in range(5):
        lrn.update()
        history.append(lrn.imitation_weight)
    assert all(b > a for a, b in zip(history, history[1:]))  # D > 0 = epsilon: eq. (36) raises lambda
    lrn.cfg.epsilon = 1e6  # D far below the tolerance: lambda falls, clipped at 0
    for _ in range(5):
        lrn.update()
        assert lrn.imitation_weight >= 0.0
    assert lrn.imitation_weight == 0.0


def test_dual_step_uses_d_under_the_updated_actor():
    """Eq. (36)-(37): lambda <- max(0, lambda + zeta (mean D(theta') - epsilon)), D evaluated on the batch after
    the actor step (theta'), not before it. A large lr makes the two D differ clearly."""
    sigma, zeta, eps = 0.5, 1.0, 0.3
    lrn = learner("sgac", lambda_init=0.5, zeta=zeta, epsilon=eps, sigma=sigma, lr=0.05)
    fill(lrn)
    seen = remember_batches(lrn, "main")
    theta = copy.deepcopy(lrn.actor)
    lrn.update()

    def mean_d(actor):  # eq. (24): ||mu(s) - a_E||^2 / (2 sigma^2)
        with torch.no_grad():
            return float(((actor(seen["obs"]) - seen["act_expert"]) ** 2).sum(-1).mean() / (2 * sigma ** 2))

    d_new, d_old = mean_d(lrn.actor), mean_d(theta)
    assert abs(d_new - d_old) > 1e-2  # the step moved D: theta and theta' are distinguishable
    assert lrn.imitation_weight == pytest.approx(max(0.0, 0.5 + zeta * (d_new - eps)), rel=1e-6)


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


class PrevActionActor(nn.Module):
    """mu(s) from the previous-action part of the observation: mu(s_H) depends on the candidate's last action."""

    def forward(self, obs):
        weight, bias = torch.tensor([-1.5, 2.0], dtype=obs.dtype), torch.tensor([0.2, -0.1], dtype=obs.dtype)
        return torch.tanh(obs[..., 7:9] * weight + bias)


class TwoHeadCritic(nn.Module):
    """Two different heads: Q_1 grows with the surge speed, Q_2 falls with it, and each reads its own action part."""

    def forward(self, obs, act):
        return torch.stack([40.0 * obs[:, 0] + 3.0 * act[:, 0], 2.0 - 40.0 * obs[:, 0] + 3.0 * act[:, 1]])


def one_step(candidates: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """obs(s_1) and mu(s_1) after each candidate first action from START (the exact model, eq. 5)."""
    from fmu.twin import euler_step

    s1 = euler_step(np.repeat(START[None], len(candidates), 0), candidates)
    obs1 = torch.from_numpy(observation(s1, candidates, TASK))
    return obs1, PrevActionActor()(obs1)


def hand_scores_h1(candidates: np.ndarray, prev: np.ndarray, tail: str = "min_mu") -> np.ndarray:
    """Eq. (23) for H = 1 from START, computed here: R(s_0, a_0) + gamma min_j Q_j(s_1, mu(s_1)), or a wrong variant."""
    obs1, mu1 = one_step(candidates)
    mu0 = PrevActionActor()(torch.from_numpy(observation(START, prev, TASK)))
    act = {"min_a0": torch.from_numpy(candidates), "min_mu0": mu0.expand(len(candidates), -1)}.get(tail, mu1)
    q = TwoHeadCritic()(obs1, act).numpy()
    value = {"q1_mu": q[0], "q2_mu": q[1]}.get(tail, q.min(0))
    return reward(START, candidates, prev, TASK) + 0.9 * value


def test_mpbe_prefers_what_the_critic_values():
    """H = 1, two different critic heads and an actor that reads the previous action: the scores are
    R(s_0, a_0) + gamma min_j Q_j(s_1, mu(s_1)) (eq. 23) in the torch and the numpy path, and the expert is
    the best of them. Taking one head, the candidate's own action or mu(s_0) in the tail gives other scores."""
    z = np.random.default_rng(3).standard_normal((1, 10, 2)) * 0.5
    prev = np.array([0.1, -0.3])
    mu0 = PrevActionActor()(torch.from_numpy(observation(START, prev, TASK))).numpy()
    candidates = np.clip(mu0 + z[0], -1.0, 1.0)
    hand = hand_scores_h1(candidates, prev)
    for wrong in ("q1_mu", "q2_mu", "min_a0", "min_mu0"):  # the test can tell these apart
        assert np.abs(hand_scores_h1(candidates, prev, wrong) - hand).max() > 1e-2, wrong
    q = TwoHeadCritic()(*one_step(candidates))
    assert bool((q[0] < q[1]).any() and (q[1] < q[0]).any())  # min_j switches heads between candidates
    expert = MPBE(PrevActionActor(), TwoHeadCritic(), KnownModel(), TASK, 0.9, 0.5, sequences=10, horizon=1)
    for xp in (torch, np):
        expert.noise = lambda _xp, shape: torch.from_numpy(z).float() if xp is torch else z.copy()
        if xp is torch:
            label, scores = expert.label(torch.tensor(START[None], dtype=torch.float32),
                                         torch.tensor(prev[None], dtype=torch.float32), return_scores=True)
            label, scores = label.numpy(), scores.numpy()
        else:
            label, scores = expert.label(START[None], prev[None], return_scores=True)
        np.testing.assert_allclose(scores[0], hand, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(label[0], candidates[np.argmax(hand)], rtol=1e-5, atol=1e-6)


def test_mpbe_masks_after_a_predicted_termination_and_counts_divergence():
    """X = 9.4 heading east at u = 0.2: every first step ends beyond X = 9.5, so every score is the penalty."""
    s = np.array([[0.2, 0.0, 0.0, 9.4, 3.0, 0.0]])
    expert = MPBE(zero_actor(), ZeroCritic(), KnownModel(), TASK, 0.9, 0.3, sequences=10, horizon=3, seed=0)
    _, scores = expert.label(s, np.zeros((1, 2)), return_scores=True)
    np.testing.assert_array_equal(scores, np.full((1, 10), TASK.termination_penalty))
    blow_up = MPBE(zero_actor(), ZeroCritic(), lambda st, a: st * np.nan, TASK, 0.9, 0.3, horizon=2)
    _, scores = blow_up.label(START[None], np.zeros((1, 2)), return_scores=True)
    assert blow_up.invalid_count == 10 and np.all(scores == TASK.termination_penalty)


@pytest.mark.parametrize("xp", [torch, np], ids=["torch", "numpy"])
def test_mpbe_batched_label_matches_per_state_labels_under_the_same_noise(xp):
    """One query of N states gives, state by state, the labels and scores of N single-state queries that see
    the same noise (a stub hands each query its slice), here with the harbor rule, the actor candidate and
    one state whose every sequence crosses the redundancy line."""
    from fmu.harbor.harbor import paper_harbor

    torch.manual_seed(0)
    expert = MPBE(make_actor(), EnsembleCritic(2), KnownModel(), TASK, 0.9, 0.3, include_actor=True,
                  terminates=harbor_rule(paper_harbor()))
    rng = np.random.default_rng(1)
    crossing, elsewhere = [0.2, 0.0, 0.0, 9.4, 3.0, 0.0], [0.1, 0.0, 0.05, 4.0, 2.0, 3.0]
    states = np.stack([START, START + rng.normal(0, 0.3, 6), crossing, elsewhere])
    prev = rng.uniform(-1, 1, (len(states), 2))
    n, m, h = len(states), expert.M, expert.H
    z = rng.standard_normal((h, n, m, 2)) * 0.3

    def query(noise, s, p):
        fixed = noise.copy() if xp is np else torch.from_numpy(noise).float()
        expert.noise = lambda _xp, shape: fixed.reshape(shape)
        if xp is np:
            return expert.label(s, p, return_scores=True)
        label, scores = expert.label(torch.from_numpy(s).float(), torch.from_numpy(p).float(), return_scores=True)
        return label.numpy(), scores.numpy()

    labels, scores = query(z, states, prev)
    assert labels.shape == (n, 2) and scores.shape == (n, m)
    for i in range(n):
        label_i, scores_i = query(z[:, i], states[i:i + 1], prev[i:i + 1])
        np.testing.assert_allclose(scores[i], scores_i[0], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(labels[i], label_i[0], rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(scores[2], np.full(m, TASK.termination_penalty))  # all cross X = 9.5
    assert len({tuple(np.round(label, 6)) for label in labels}) == n  # the states got different labels


# ---- MP-DDPG ------------------------------------------------------------------------------------

def test_mpddpg_plain_executes_the_expert():
    lrn = learner("mpddpg")
    obs = observation(START, np.zeros(2), TASK).astype(np.float32)
    d = lrn.behaviour(0, obs, START, np.zeros(2), np.random.default_rng(0), warmup=False)
    np.testing.assert_array_equal(d.action, d.label)
    assert lrn.critic.n == 1  # DDPG's single critic, eq. (19) / (25)


def test_sm_alternates_expert_and_agent_into_two_buffers():
    from rlfd.envs.factory import make_env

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


def test_smbc_critic_loss_is_the_sum_of_the_two_buffer_means():
    """Eq. (30): L = mean_RB_E (Q - y)^2 + mean_RB_theta (Q - y)^2, y = r + gamma (1 - terminated) Q_bar(s', mu_bar(s')).
    Q = 0.5 and Q_bar = 3 everywhere (zero weights, last bias set). RB_E holds r = -1, not terminated:
    y = -1 + 0.9 * 3 = 1.7, (0.5 - 1.7)^2 = 1.44. RB_theta holds r = 2, terminated: y = 2, (0.5 - 2)^2 = 2.25.
    L = 3.69 (one mean over both halves would give 1.845, sums over the batch 8 times more)."""
    lrn = learner("mpddpg-smbc")
    with torch.no_grad():
        for net, value in ((lrn.critic, 0.5), (lrn.critic_target, 3.0)):
            for w, b in zip(net.weights, net.biases):
                w.zero_()
                b.zero_()
            net.biases[-1].fill_(value)
    obs, s = observation(START, np.zeros(2), TASK), START
    lrn.buffers["expert"].add(obs, [0.5, 0.0], -1.0, obs, False, s, np.zeros(2), s)
    lrn.buffers["agent"].add(obs, [-0.5, 0.2], 2.0, obs, True, s, np.zeros(2), s)
    losses = []
    lrn.critic_step = lambda loss: losses.append(float(loss.detach()))
    lrn.actor_step = lambda loss: None
    lrn.update()
    assert losses == [pytest.approx(1.44 + 2.25, rel=1e-6)]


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


def test_mpbe_float64_plans_run_on_refreshed_copies_of_the_weights_bit_for_bit() -> None:
    """The per-step query (float64 states) runs on float64 copies of the float32 weights (rlfd.networks.nets.ParameterMirror).
    Its labels and scores equal, bit for bit, those computed on the live float32 views, also after every
    network changed in place (an optimiser step): stale copies would be a silent wrong label."""
    torch.manual_seed(0)
    actor, critic, model = make_actor(), EnsembleCritic(2), LearnedModel(TASK)
    # the numpy path (the C rollout, rlfd.mpbe.mpbe_kernel, plans set-ups like this one: tests/test_mpbe_kernel.py)
    expert = MPBE(actor, critic, model, TASK, 0.9, 0.3, horizon=4, seed=3, kernel=False)
    rng = np.random.default_rng(0)
    states = np.stack([START + rng.normal(0, 0.3, 6) for _ in range(3)])
    prev = rng.uniform(-1, 1, (3, 2))

    def both():
        rng_state = expert.rng.bit_generator.state
        mirrored = expert.label(states, prev, return_scores=True)
        expert.rng.bit_generator.state = rng_state
        expert.nets[np.float64], kept = expert.nets[np.float32], expert.nets[np.float64]
        try:
            on_views = expert.label(states, prev, return_scores=True)
        finally:
            expert.nets[np.float64] = kept
        return mirrored, on_views

    for _ in range(2):
        (label, scores), (label_views, scores_views) = both()
        assert label.dtype == np.float64 and scores.dtype == np.float64
        np.testing.assert_array_equal(label, label_views)
        np.testing.assert_array_equal(scores, scores_views)
        with torch.no_grad():  # every weight moves, in place, as optimiser steps and soft updates move them
            for p in [*actor.parameters(), *critic.parameters(), *model.net.parameters()]:
                p.add_(0.05 * torch.randn_like(p))
            model.out_scale.mul_(1.5)
    assert not np.array_equal(label, both()[0][0])  # the changed weights changed the label


@pytest.mark.parametrize("expert_better", [False, True])
def test_q_filter_imitates_only_where_the_expert_looks_better(expert_better):
    """Q_1(s, a) = tau_u (a stub). a_E with tau_u = -1 looks worse than mu(s) everywhere: the mask is 0, the actor's
    gradient is that of mean(-Q_1) alone and the masked D(theta') = 0 leaves lambda unchanged (epsilon = 0).
    a_E with tau_u = +1 looks better everywhere: the lambda term is back in the gradient and lambda rises."""
    lam, sigma = 2.0, 0.5
    lrn = learner("sgac", q_filter=True, lambda_init=lam, sigma=sigma, zeta=0.1, epsilon=0.0)
    fill(lrn)
    buf = lrn.buffers["main"]
    buf.data[: len(buf), buf.slices["act_expert"].start] = 1.0 if expert_better else -1.0
    lrn.critic.q1 = lambda obs, act: act[:, 0]
    lrn.critic_step = lambda loss: None
    grads, seen = capture_actor_grad(lrn, "main")
    lrn.update()
    obs, a_e = seen["obs"], seen["act_expert"]
    with torch.no_grad():
        mu = lrn.actor(obs)
    n = len(obs)
    expected = torch.stack([-(1 - mu[:, 0] ** 2).sum() / n, torch.zeros(())])  # d/d b2 of mean(-tanh(.)_u)
    if expert_better:
        expected = expected + lam / (n * sigma ** 2) * ((mu - a_e) * (1 - mu ** 2)).sum(0)  # eq. (35)
        assert lrn.imitation_weight > lam
    else:
        assert lrn.imitation_weight == lam
    torch.testing.assert_close(grads["b2"], expected, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("options", [{"q_filter": True}, {"lambda_mode": "fixed"}])
def test_sgac_ablations_update(options):
    """Both ablations update the actor; fixed mode shows its equivalent weight mean|Q| / alpha as lambda."""
    lrn = learner("sgac", lambda_init=1.0, zeta=0.1, **options)
    fill(lrn)
    actor0 = params(lrn.actor)
    lrn.update()
    assert not same(params(lrn.actor), actor0) and lrn.imitation_weight >= 0.0
    if options.get("lambda_mode") == "fixed":
        assert lrn.imitation_weight > 0.0 and lrn.imitation_weight != 1.0  # mean|Q| / alpha of the batch, not the dual variable


@pytest.mark.parametrize("algo", ["td3", "sgac", "mpddpg", "mpddpg-smbc"])
def test_hand_derived_gradients_are_autograds_bit_for_bit(algo):
    """The default update (rlfd.networks.nets' hand-derived gradients, docs/benchmarks.md) and autograd's loss.backward()
    give the same weights, targets and lambda, bit for bit, here at a batch of 24 (1/24 is inexact in float32)."""
    def build(fused: bool):
        cfg = make_config(algo, drop_foreign=True, backend="twin", batch_size=24, buffer_size=64, model="known", zeta=0.1)
        lrn = make_learner(cfg, TASK, harbor_rule(paper_harbor()), KnownModel())
        lrn.fused = fused
        fill(lrn, 40)
        return lrn

    fused, reference = build(True), build(False)
    start = params(fused.actor) + params(fused.critic)
    for _ in range(6):
        fused.update()
        reference.update()
    for net in ("actor", "critic", "actor_target", "critic_target"):
        assert same(params(getattr(fused, net)), params(getattr(reference, net))), net
    assert not same(params(fused.actor) + params(fused.critic), start)
    assert fused.imitation_weight == reference.imitation_weight


def bits(t: torch.Tensor) -> torch.Tensor:
    """The float32 bit patterns (torch.equal holds -0.0 and +0.0 equal)."""
    return t.contiguous().view(-1).view(torch.int32)


@pytest.mark.parametrize("heads", [1, 2, 3])
@pytest.mark.parametrize("batch", [24, 256])
@pytest.mark.parametrize("flush", [False, True])
def test_output_layer_products_are_bmms_bit_for_bit(heads, batch, flush):
    """The critics' output-layer gradients (rlfd.networks.nets._bmm: head by head, or an outer product as a * b + 0)
    equal torch.bmm's bit for bit, the signs of exact zeros included, with and without subnormals flushed."""
    from rlfd.networks.nets import _bmm

    gen = torch.Generator().manual_seed(heads * batch)
    before = torch.set_flush_denormal(flush)
    try:
        for scale in (1.0, 1e-3, 1e-30, 1e-42):
            acts = torch.relu(torch.randn(heads, batch, 100, generator=gen))
            g = torch.randn(heads, batch, 1, generator=gen) * scale
            w = torch.randn(heads, 100, 1, generator=gen)
            g[0, 0, 0], g[-1, -1, 0], w[0, 3, 0], w[-1, 4, 0] = 0.0, -0.0, -0.0, 0.0  # exact zeros of both signs
            for a, b in ((acts.transpose(1, 2), g), (g, w.transpose(1, 2))):  # the weights' gradient, the input's
                assert torch.equal(bits(_bmm(a, b)), bits(torch.bmm(a, b)))
    finally:
        torch.set_flush_denormal(before)


@pytest.mark.parametrize("shape", [(2, 256, 100), (2, 512, 100), (3, 24, 100), (1, 256, 100), (2, 1, 100)])
def test_output_layer_is_baddbmms_bit_for_bit(shape):
    """The critics' output layer (rlfd.networks.output_layer: the C kernel where it checked out for the shape,
    else torch.baddbmm) equals torch.baddbmm in every bit, exact zeros and subnormals flushed or not."""
    from rlfd.networks import output_layer as ol

    gen = torch.Generator().manual_seed(sum(shape))
    for flush in (False, True):
        before = torch.set_flush_denormal(flush)
        try:
            for scale in (1.0, 1e-20, 1e-40):
                h = torch.relu(torch.randn(*shape, generator=gen))
                h[0, 0, :10] = 0.0
                w = torch.randn(shape[0], shape[2], 1, generator=gen) * scale
                b = torch.randn(shape[0], 1, 1, generator=gen)
                with torch.no_grad():
                    assert torch.equal(bits(ol.output_layer(b, h, w)), bits(torch.baddbmm(b, h, w)))
        finally:
            torch.set_flush_denormal(before)


def test_learned_model_fit_is_autograds_bit_for_bit():
    """f_hat's fit with hand-derived gradients equals the autograd loop it replaces (eq. 22, MSE), bit for bit."""
    from fmu.twin import euler_step

    def build():
        torch.manual_seed(0)
        model, buf = LearnedModel(TASK), ReplayBuffer(500, 100, generator=torch.Generator().manual_seed(3))
        rng = np.random.default_rng(0)
        for _ in range(500):
            s = START + rng.normal(0, 0.2, 6)
            a = rng.uniform(-1, 1, 2)
            buf.add(np.zeros(9), a, 0.0, np.zeros(9), False, s, np.zeros(2), euler_step(s, a))
        return model, buf

    model, buf = build()
    loss = model.fit([buf], 5, 100)
    ref, ref_buf = build()
    ref.fit([ref_buf], 0, 100)  # nothing
    ref.out_scale.copy_((ref_buf.all().next_state - ref_buf.all().state).std(0).clamp_min(1e-4))
    for _ in range(5):
        b = ref_buf.sample(100)
        ref_loss = torch.mean((ref.net(ref.features(b.state, b.act)) - (b.next_state - b.state) / ref.out_scale) ** 2)
        ref.optimizer.zero_grad()
        ref_loss.backward()
        ref.optimizer.step()
    assert same(params(model.net), params(ref.net)) and loss == float(ref_loss.detach())


def test_fused_adam_matches_torch_adam():
    from rlfd.networks.optim import FusedAdam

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
