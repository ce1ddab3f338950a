"""USVBerthing-v0: API, reward/termination/truncation semantics, both backends, the batched env."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rlfd  # noqa: F401  (registers USVBerthing-v0)
from fmu.errors import UserError
from rlfd.envs.berthing import BerthingEnv
from rlfd.envs.batched import BatchedBerthingEnv

BACKENDS = ["twin", "fmu"]
M11, M22, M33, D11, D22, D33 = 19.0, 35.2, 4.2, 4.0, 10.0, 1.0


def paper_step(s: list[float], a: list[float]) -> list[float]:
    """Eq. (5) written out again, independently of fmu/twin.py and the C model."""
    u, v, r, x, y, psi = s
    return [
        u + M22 / M11 * v * r - D11 / M11 * u + a[0] / M11,
        v - M11 / M22 * u * r - D22 / M22 * v,
        r + (M11 - M22) / M33 * u * v - D33 / M33 * r + a[1] / M33,
        x + math.cos(psi) * u - math.sin(psi) * v,
        y + math.sin(psi) * u + math.cos(psi) * v,
        psi + r,
    ]


def paper_reward(s: list[float], a: list[float], a_prev: list[float]) -> float:
    """Eq. (45) with the sign fixed, target (0, 0, 0, 0.65, 1.0, pi), W = I."""
    err = [s[0], s[1], s[2], s[3] - 0.65, s[4] - 1.0, (s[5] - math.pi + math.pi) % (2 * math.pi) - math.pi]
    d = math.sqrt(sum(e * e for e in err))
    return -(d + math.log(d + 0.001)) - 0.1 * math.hypot(a[0] - a_prev[0], a[1] - a_prev[1])


@pytest.fixture(params=BACKENDS)
def backend(request, vessel_fmu_path):  # the fixture builds the FMU once for the session
    return request.param


def test_make_registers_and_check_env_passes(backend):
    env = gymnasium.make("USVBerthing-v0", case=1, backend=backend)
    check_env(env.unwrapped)
    obs, info = env.reset(seed=3)
    assert obs.shape == (9,) and env.observation_space.contains(obs)
    assert info["state"] == pytest.approx([0, 0, 0, 9.0, 5.0, math.radians(270)])
    assert info["contact"] is False and info["clearance"] == pytest.approx(0.4)  # stern 0.6 m aft: 5.6 m, 0.4 m to Y = 6
    env.close()


def test_step_matches_independent_model_and_reward(backend):
    env = BerthingEnv(case=1, backend=backend)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    s, a_prev = [0, 0, 0, 9.0, 5.0, math.radians(270)], [0.0, 0.0]
    for _ in range(40):
        a = rng.uniform(-1, 1, 2).tolist()
        _, r, terminated, truncated, info = env.step(a)
        expected_r = paper_reward(s, a, a_prev)
        s, a_prev = paper_step(s, a), a
        if terminated:
            assert r == env.task.termination_penalty
            break
        assert r == pytest.approx(expected_r, rel=1e-12, abs=1e-12)
        assert info["state"] == pytest.approx(s, rel=1e-9, abs=1e-12)
        assert set(info) >= {"state", "distance", "clearance", "contact", "boundary_violation", "in_berth_zone"}
        assert not truncated


def test_truncation_at_T_and_final_info():
    env = BerthingEnv(case=1, backend="twin")
    env.reset()
    for k in range(150):
        _, _, terminated, truncated, info = env.step([0.0, 0.0])  # at rest: nothing happens
        assert not terminated
        assert truncated == (k == 149)
    assert {"success", "final_position_error", "final_heading_error", "final_speed"} <= set(info)
    assert info["success"] is False
    assert info["final_position_error"] == pytest.approx(math.hypot(9.0 - 0.65, 5.0 - 1.0))


def test_success_at_the_berth():
    env = BerthingEnv(backend="twin", start_state=[0, 0, 0, 0.65, 1.0, math.pi], max_steps=3)
    env.reset()
    for _ in range(3):
        _, r, terminated, truncated, info = env.step([0.0, 0.0])
    assert truncated and not terminated and info["success"] is True
    assert r == pytest.approx(-(0.0 + math.log(0.001)))  # about +6.9, the best reward


def test_boundary_violation_terminates_with_penalty_even_inside_the_zone():
    # 0.2 m from the redundancy line X = 0.5, inside the berth zone, moving towards the quay.
    env = BerthingEnv(backend="twin", start_state=[0.3, 0, 0, 0.7, 1.0, math.pi])
    env.reset()
    _, r, terminated, _, info = env.step([0.0, 0.0])
    assert terminated and info["boundary_violation"] and r == -150.0
    assert info["success"] is False


def test_actions_are_clipped_and_counted_nan_refused():
    env = BerthingEnv(backend="twin")
    env.reset()
    _, _, _, _, info = env.step([5.0, -3.0])
    assert info["prev_action"] == [1.0, -1.0] and info["clipped_actions"] == 1
    with pytest.raises(ValueError, match="finite"):
        env.step([math.nan, 0.0])


def test_diverged_state_terminates():
    env = BerthingEnv(backend="twin", start_state=[0, 0, 7.0, 5.0, 3.0, 0.0])  # 7 rad/s: next r = 5.3 > 5
    env.reset()
    _, r, terminated, _, info = env.step([0.0, 0.0])
    assert terminated and info["diverged"] and r == -150.0


def test_unknown_case_and_bad_start_are_user_errors():
    with pytest.raises(UserError, match="case"):
        BerthingEnv(case=7, backend="twin")
    with pytest.raises(UserError, match="start_state"):
        BerthingEnv(backend="twin", start_state=[1, 2, 3])
    env = BerthingEnv(backend="twin", start_state=[0, 0, 0, 0.1, 3.0, 0.0])  # hull through the wall
    with pytest.raises(UserError, match="not free"):
        env.reset()


def test_disturbance_pushes_the_ship():
    env = BerthingEnv(backend="twin", case=1, disturbance=[0.0, 0.5, 0.0])
    env.reset()
    _, _, _, _, info = env.step([0.0, 0.0])
    assert info["state"][1] == pytest.approx(0.5 / M22)


def test_seeding_follows_gymnasium():
    """The task is deterministic; reset(seed=...) still seeds env.np_random and the action space."""
    env = BerthingEnv(backend="twin")
    obs1, _ = env.reset(seed=5)
    draw1 = env.np_random.random()
    obs2, _ = env.reset(seed=5)
    assert np.array_equal(obs1, obs2) and env.np_random.random() == draw1
    env.reset(seed=6)
    assert env.np_random.random() != draw1
    env.action_space.seed(3)
    a = env.action_space.sample()
    env.action_space.seed(3)
    assert np.array_equal(a, env.action_space.sample())


def test_fmu_and_twin_env_agree_per_step(vessel_fmu_path):
    rng = np.random.default_rng(7)
    for case in (1, 2, 3):
        fmu_env, twin_env = BerthingEnv(case=case, backend="fmu"), BerthingEnv(case=case, backend="twin")
        fmu_env.reset(), twin_env.reset()
        actions = rng.uniform(-1, 1, (150, 2)) * [1.0, 0.3]
        for a in actions:
            o1, r1, t1, tr1, i1 = fmu_env.step(a)
            o2, r2, t2, tr2, i2 = twin_env.step(a)
            np.testing.assert_allclose(i1["state"], i2["state"], rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(o1, o2, rtol=1e-6, atol=1e-6)
            assert r1 == pytest.approx(r2, rel=1e-9, abs=1e-9)
            assert (t1, tr1, i1["contact"]) == (t2, tr2, i2["contact"])
            if t1 or tr1:
                break
        fmu_env.close()


@pytest.mark.parametrize("limit_handling", ["none", "governor"])
def test_batched_twin_agrees_with_env_per_step(limit_handling: str):
    """docs/conventions.md §7: the batched env and the FMU env's twin backend, same fixed action
    sequences, with and without the rate governor."""
    rng = np.random.default_rng(11)
    n = 6
    batched = BatchedBerthingEnv(n, limit_handling=limit_handling)
    starts = np.array([BerthingEnv(case=c, backend="twin")._start for c in (1, 2, 3)] * 2)
    batched.reset(starts)
    envs = [BerthingEnv(backend="twin", start_state=s, limit_handling=limit_handling) for s in starts]
    for env in envs:
        env.reset()
    done = np.zeros(n, dtype=bool)
    for _ in range(150):
        actions = rng.uniform(-1, 1, (n, 2))
        finished = batched.done.copy()
        obs_b, r_b, term_b, trunc_b, info_b = batched.step(actions)
        assert np.all(r_b[finished] == 0.0)
        for i, env in enumerate(envs):
            if done[i]:
                continue
            obs, r, term, trunc, info = env.step(actions[i])
            if info["contact"]:  # polygon contact is the FMU env's alone
                done[i] = True
                continue
            assert r_b[i] == pytest.approx(r, rel=1e-12, abs=1e-12)
            assert (term_b[i], trunc_b[i]) == (term, trunc)
            np.testing.assert_allclose(info_b["state"][i], info["state"], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(obs_b[i], obs, rtol=1e-6)
            done[i] = term or trunc
        if done.all():
            break
    if limit_handling == "governor":  # random full-rudder actions: only the governor keeps the turn
        assert np.abs(np.degrees(batched.state[:, 2])).max() <= 5.0 and not batched.limit_violations.any()
    with pytest.raises(UserError, match="none or governor"):
        BatchedBerthingEnv(2, limit_handling="terminate")


# --- a scripted run into a wall, predicted with geometry written here (not fmu/harbor/geometry.py) -------
HULL = [(0.0, 0.0), (-0.15, 0.1), (-0.6, 0.1), (-0.6, -0.1), (-0.15, -0.1)]  # docs/conventions.md §1: bow first, aft
HARBOR_FILES = sorted((Path(__file__).resolve().parents[1] / "examples" / "harbors").glob("*.json"))


def _inside(p, poly) -> bool:
    x, y, inside = p[0], p[1], False
    for (x1, y1), (x2, y2) in zip(poly, poly[1:] + poly[:1]):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _segments_meet(p1, p2, q1, q2) -> bool:
    d1, d2, d3, d4 = _cross(q1, q2, p1), _cross(q1, q2, p2), _cross(p1, p2, q1), _cross(p1, p2, q2)
    return (d1 * d2 <= 0) and (d3 * d4 <= 0)


def _point_segment(p, a, b) -> float:
    ax, ay, bx, by = a[0], a[1], b[0], b[1]
    t = max(0.0, min(1.0, ((p[0] - ax) * (bx - ax) + (p[1] - ay) * (by - ay)) / ((bx - ax) ** 2 + (by - ay) ** 2)))
    return math.hypot(p[0] - ax - t * (bx - ax), p[1] - ay - t * (by - ay))


def _predict(harbor: dict, start: list[float], action: list[float]) -> tuple[int, str]:
    """First step whose pose touches a wall ("contact") or breaks the redundancy rule ("boundary")."""
    water = [tuple(p) for p in harbor["water"]]
    obstacles = [[tuple(p) for p in o["polygon"]] for o in harbor.get("obstacles", [])]
    rings = [water] + obstacles
    edges = [(a, b) for ring in rings for a, b in zip(ring, ring[1:] + ring[:1])]
    s = list(start)
    for k in range(1, 151):
        s = paper_step(s, action)
        x, y, psi = s[3], s[4], s[5]
        c, sn = math.cos(psi), math.sin(psi)
        hull = [(x + c * hx - sn * hy, y + sn * hx + c * hy) for hx, hy in HULL]
        hull_edges = list(zip(hull, hull[1:] + hull[:1]))
        touching = (
            any(_segments_meet(a, b, p, q) for a, b in hull_edges for p, q in edges)
            or any(not _inside(v, water) or any(_inside(v, o) for o in obstacles) for v in hull)
            or any(_inside(v, hull) for o in obstacles for v in o)
        )
        if touching:
            return k, "contact"
        if min(_point_segment((x, y), a, b) for a, b in edges) < harbor["redundancy_distance"] or not _inside((x, y), water):
            return k, "boundary"
    return 150, "none"


@pytest.mark.parametrize("harbor_file", HARBOR_FILES, ids=lambda p: p.stem)
def test_full_astern_into_a_wall_ends_in_contact_at_the_predicted_step(harbor_file, vessel_fmu_path):
    harbor = json.loads(harbor_file.read_text())
    outcomes = []
    for case, pose in harbor["starts"].items():
        start = [0.0, 0.0, 0.0, pose["X"], pose["Y"], math.radians(pose["psi_deg"])]
        step, reason = _predict(harbor, start, [-1.0, 0.0])
        env = BerthingEnv(case=int(case), harbor=harbor_file, backend="fmu")
        env.reset()
        for k in range(1, 151):
            _, r, terminated, truncated, info = env.step([-1.0, 0.0])
            if terminated or truncated:
                break
        env.close()
        assert k == step, (case, reason)
        assert info["contact"] == (reason == "contact")
        if reason == "boundary":
            assert info["boundary_violation"]
        assert terminated == (reason != "none") and (r == -150.0) == terminated
        outcomes.append(reason)
    assert "contact" in outcomes  # the stern leads: the hull hits before the bow nears a wall


# ---------------------------------------------------------------- the mooring task (docs/robustness.md, "Mooring")
CROSS_CURRENT = {"current": {"speed": 0.025, "direction_deg": 90.0}}  # 10 % of the top speed, across the berth


def _berthed_start(speed: float = 0.02) -> list[float]:
    """Inside the berth zone, slow and aligned: berthed at once."""
    return [speed, 0.0, 0.0, 0.8, 1.0, math.pi]


def _hold(env: BerthingEnv, steps: int) -> tuple[list[list[float]], dict]:
    env.reset(seed=0)
    states, info = [], {}
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step([0.0, 0.0])
        states.append(info["state"])
        assert not terminated
    return states, info


@pytest.mark.parametrize("backend_name", BACKENDS)
def test_mooring_holds_the_ship_at_its_first_berthed_state(backend_name, vessel_fmu_path):
    """With moor_at_berth the first berthed state moors the ship: held there at rest under a cross
    current until T, and a success at T; without it the same ship drifts out of the zone."""
    from dataclasses import replace

    from fmu.task import BerthTask

    task = replace(BerthTask(), max_steps=60)
    free = BerthingEnv(backend=backend_name, start_state=_berthed_start(), environment=CROSS_CURRENT, task=task)
    states, info = _hold(free, 60)
    assert info["moored_at"] is None and not info["success"] and states[-1][4] > 1.25  # drifted across the zone
    free.close()
    moor = BerthingEnv(backend=backend_name, start_state=_berthed_start(), environment=CROSS_CURRENT,
                       task=replace(task, moor_at_berth=True))
    states, info = _hold(moor, 60)
    first = states[0]
    assert first[:3] == [0.0, 0.0, 0.0]  # at rest once the lines are fast
    assert all(s == first for s in states)  # and held there, current or not
    assert info["moored_at"] == 1 and info["moored"] and info["success"] and info["final_speed"] == 0.0
    moor.close()


def test_batched_twin_moors_like_the_env():
    """The batched env's mooring is BerthingEnv's (twin backend, a constant sideways force): a ship that
    starts berthed moors at the first step, one that is too fast moors once it has slowed, one that
    never berths is stepped on (into the boundary); states, rewards, moored flags and steps, and
    successes agree, and so do the observations with the drift observed (held while moored)."""
    from dataclasses import replace

    from fmu.task import BerthTask

    task = replace(BerthTask(), moor_at_berth=True, observe_drift=True, max_steps=40)
    push = [0.0, 0.02, 0.0]  # N: across the berth
    starts = np.array([_berthed_start(), _berthed_start(speed=0.08), BerthingEnv(case=1, backend="twin")._start])
    batched = BatchedBerthingEnv(len(starts), task=task, disturbance=push)
    batched.reset(starts)
    envs = [BerthingEnv(backend="twin", start_state=s, task=task, disturbance=push) for s in starts]
    for env in envs:
        env.reset(seed=0)
    done = [False] * len(envs)
    for _ in range(task.max_steps):
        actions = np.array([[0.0, 0.0], [0.0, 0.0], [0.3, 0.1]])
        obs_b, r_b, term_b, trunc_b, info_b = batched.step(actions)
        for i, env in enumerate(envs):
            if done[i]:
                assert r_b[i] == 0.0
                continue
            obs, r, term, trunc, info = env.step(actions[i])
            np.testing.assert_allclose(obs_b[i], obs, rtol=1e-6, atol=1e-6)
            done[i] = term or trunc
            assert r_b[i] == pytest.approx(r, rel=1e-12, abs=1e-12) and (term_b[i], trunc_b[i]) == (term, trunc)
            np.testing.assert_allclose(info_b["state"][i], info["state"], rtol=1e-12, atol=1e-12)
            assert info_b["moored"][i] == info["moored"]
            if term or trunc:
                assert info_b["success"][i] == info["success"]
                assert (info["moored_at"] is None) == np.isnan(info_b["moored_at"][i])
                assert info["moored_at"] is None or info_b["moored_at"][i] == info["moored_at"]
    assert info_b["success"].tolist() == [True, True, False]  # held in the zone against the push until T
    np.testing.assert_allclose(batched.drift[2], push, atol=1e-9)  # the push, estimated from the free ship's steps
    assert list(batched.moored_at[:2]) == [1.0, envs[1].moored_at] and envs[1].moored_at > 1
    assert np.isnan(batched.moored_at[2]) and batched.crashed.tolist() == [False, False, True] and batched.done.all()
    assert batched.step(np.zeros((3, 2)))[1].tolist() == [0.0, 0.0, 0.0]  # finished ships stay frozen


def test_mooring_needs_a_berthed_state():
    """Too fast to be berthed: no mooring; once the ship has slowed below the success speed it moors."""
    from dataclasses import replace

    from fmu.task import BerthTask

    env = BerthingEnv(backend="twin", start_state=_berthed_start(speed=0.08),
                      task=replace(BerthTask(), moor_at_berth=True, max_steps=10))
    env.reset(seed=0)
    _, _, _, _, info = env.step([0.0, 0.0])
    assert not info["moored"] and info["state"][0] > 0.05
    while not info["moored"]:
        before = env.state.copy()
        _, _, _, _, info = env.step([0.0, 0.0])
    # eq. (5) from the last free state, then held at rest: u decays by (1 - d11/m11) per step
    assert before[0] * (1 - D11 / M11) < 0.05 <= before[0] and info["state"][:3] == [0.0, 0.0, 0.0]
    assert info["state"][3] == pytest.approx(before[3] - before[0])  # the pose the step reached (psi = pi)


def test_mooring_is_off_by_default_and_the_settings_must_match_the_env():
    from dataclasses import replace

    from fmu.task import BerthTask
    from rlfd.api import SGAC
    from rlfd.config import make_config

    assert BerthTask().moor_at_berth is False and make_config("sgac").moor_at_berth is False
    env = BerthingEnv(backend="twin", limit_handling="governor", task=replace(BerthTask(), moor_at_berth=True))
    assert SGAC(env, horizon=2, sequences=4).config.moor_at_berth is True  # the env's task is the default
    with pytest.raises(UserError, match="moor_at_berth"):
        SGAC(env, horizon=2, sequences=4, moor_at_berth=False)


# ---------------------------------------------------------------- the drift in the observation (docs/robustness.md, "The drift")
@pytest.mark.parametrize("backend_name", BACKENDS)
def test_the_observed_drift_is_the_disturbance_of_the_last_step(backend_name, vessel_fmu_path):
    """With observe_drift the observation's last 3 numbers are the disturbance estimate of the last step
    divided by DRIFT_SCALE: under an oblique current and a gusty wind it equals, to 1e-9, the tau_d the
    environment applied over that step (the vessel's Euler step is exact); zero at the reset, zero in
    still water; held while moored. Without it the observation is the 9 numbers of still water."""
    from dataclasses import replace

    from fmu.task import DRIFT_SCALE, OBS_DIM, BerthTask

    weather = {"current": {"speed": 0.025, "direction_deg": 120.0}, "wind": {"speed": 1.0, "direction_deg": 45.0, "gust_std": 0.2}}
    task = replace(BerthTask(), observe_drift=True, max_steps=30)
    env = BerthingEnv(backend=backend_name, environment=weather, task=task)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.shape == (12,) and obs.shape == (12,) and not obs[OBS_DIM:].any()
    for k in range(20):
        applied = env._weather.forces(env.state) + env.disturbance
        obs, *_ = env.step([0.6, 0.3 * math.sin(k)])
        np.testing.assert_allclose(env.drift, applied, rtol=0, atol=1e-9)
        np.testing.assert_allclose(obs[OBS_DIM:], (applied / np.array(DRIFT_SCALE)).astype(np.float32), rtol=1e-6)
    assert np.abs(env.drift).max() > 0.05
    env.close()
    still = BerthingEnv(backend=backend_name, task=task)
    still.reset(seed=0)
    for _ in range(5):
        obs, *_ = still.step([1.0, -0.5])
        assert np.abs(still.drift).max() < 1e-12
    still.close()
    moor = BerthingEnv(backend=backend_name, start_state=_berthed_start(), environment=CROSS_CURRENT,
                       task=replace(task, moor_at_berth=True))
    moor.reset(seed=0)
    _, _, _, _, info = moor.step([0.0, 0.0])
    held = moor.drift.copy()
    assert info["moored"] and abs(held[1]) > 0.1  # the cross current's push over the step that berthed it
    for _ in range(3):
        obs, *_ = moor.step([0.5, 0.5])
        np.testing.assert_array_equal(moor.drift, held)
    moor.close()
    plain = BerthingEnv(backend=backend_name, environment=weather)
    assert plain.reset(seed=3)[0].shape == (OBS_DIM,) and plain.step([0.6, 0.0])[0].shape == (OBS_DIM,)
    plain.close()
