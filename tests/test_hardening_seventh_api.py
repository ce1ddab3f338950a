"""The seventh hostile pass, its Python surfaces (issue 31, docs/reliability.md; the harness is
experiments/hostile_pass_7.py, group ``api`` and a few others): each test is a case that broke a promise on
the code after the sixth pass, fixed at its root. A bad argument is refused with one error naming it (a
UserError), never accepted silently, never run for ever; ``berth`` says it in one line with exit status 2."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fmu.errors import UserError
from test_hardening_second import traj_file  # noqa: F401 (a fixture)

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(warmup_steps=100, batch_size=32)
COMPLEX = np.array([0.5 + 1j, -0.25])  # numpy's float conversion dropped the imaginary part


@pytest.fixture
def deadline() -> Iterator[None]:
    """The test fails (instead of hanging the suite) when it outlives 20 s."""
    def expired(signum: int, frame: object) -> None:
        raise TimeoutError("ran for 20 s: accepted and running for ever")
    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


def _env(**kwargs: Any) -> Any:
    from rlfd.envs.berthing import BerthingEnv

    return BerthingEnv(**{"case": 1, "backend": "twin", **kwargs})


# ---- 1. reset's options are checked as the constructor checks its settings -------------------------------

@pytest.mark.parametrize("case", [True, 1.0, "1"])
def test_a_reset_case_is_checked_as_the_constructor_checks_it(case: Any) -> None:
    with pytest.raises(UserError, match="case: must be an integer"):
        _env(case=case)
    with pytest.raises(UserError, match="reset option case: must be an integer"):
        _env().reset(options={"case": case})  # True and 1.0 ran case 1


@pytest.mark.parametrize("options", ["case", [1], 5])
def test_reset_options_that_are_not_a_dict_are_refused(options: Any) -> None:
    with pytest.raises(UserError, match="reset options: must be a dict"):
        _env().reset(options=options)  # "case": an AttributeError; [1] was taken as no options


def test_good_reset_options_start_where_they_did() -> None:
    env = _env()
    case2, _ = env.reset(seed=0, options={"case": 2})
    assert np.array_equal(case2, _env(case=2).reset(seed=0)[0])
    assert np.array_equal(env.reset(seed=0, options=None)[0], _env().reset(seed=0)[0])


# ---- 2. the batched env's disturbance is BerthingEnv's check --------------------------------------------

@pytest.mark.parametrize("disturbance", [[float("nan")] * 3, [0.0, float("inf"), 0.0], np.full((2, 3), np.nan), [0, 1],
                                         "x", [0.5 + 1j, 0.0, 0.0]])
def test_a_batched_disturbance_that_is_not_finite_numbers_is_refused(disturbance: Any) -> None:
    from rlfd.envs.batched import BatchedBerthingEnv

    with pytest.raises(UserError, match="^disturbance must be"):
        BatchedBerthingEnv(2, disturbance=disturbance)  # NaN made every episode diverge
    if np.size(disturbance) == 3:
        with pytest.raises(UserError, match="^disturbance must be"):  # the gym env's check
            _env(disturbance=disturbance)


def test_a_batched_disturbance_is_still_one_row_for_all_or_one_per_ship() -> None:
    from rlfd.envs.batched import BatchedBerthingEnv

    one, each = BatchedBerthingEnv(2, disturbance=[0.1, 0.0, 0.01]), BatchedBerthingEnv(2, disturbance=[[0.1, 0.0, 0.01]] * 2)
    for env in (one, each):
        env.reset()
    assert np.array_equal(one.step(np.zeros((2, 2)))[0], each.step(np.zeros((2, 2)))[0])


# ---- 3. Model.learn has berth train --episodes' bound ------------------------------------------------------

@pytest.mark.parametrize("call", [lambda m: m.learn(2 ** 64), lambda m: m.learn(total_timesteps=10 ** 30)])
def test_learn_beyond_the_integers_of_config_json_is_refused(call: Any, deadline: None) -> None:
    from rlfd.api import TD3

    model = TD3(_env(), **TINY)
    with pytest.raises(UserError, match=r"must be within \+-9223372036854775807"):
        call(model)  # trained for ever
    assert model.episodes_done == 0


# ---- 4. Model.predict names the observation's size ---------------------------------------------------------

@pytest.mark.parametrize("observation, says", [(np.zeros(5, dtype=np.float32), "9 numbers"), (np.float32(0), "9 numbers"),
                                               (np.zeros((3, 5)), "9 numbers"), (None, "real numbers"),
                                               (np.zeros(9, dtype=complex), "real numbers"), (["a"] * 9, "real numbers")])
def test_predict_refuses_what_is_not_an_observation(observation: Any, says: str) -> None:
    from rlfd.api import TD3

    with pytest.raises(UserError, match=f"^observation must be {says}"):
        TD3(_env(), **TINY).predict(observation)  # torch's "mat1 and mat2 shapes cannot be multiplied"


def test_predict_still_takes_one_observation_or_a_batch() -> None:
    from rlfd.api import TD3

    model = TD3(_env(), **TINY)
    obs = _env().reset(seed=0)[0]
    one = model.predict(obs)[0]
    assert one.shape == (2,) and one.dtype == np.float32
    assert np.allclose(model.predict(np.stack([obs, obs]))[0], np.stack([one, one]), atol=1e-6)  # (torch's batched matmul)
    assert np.array_equal(model.predict(obs.tolist())[0], one)


# ---- 5. a system's run has simulate_case's bound on its steps ----------------------------------------------

@pytest.fixture(scope="module")
def system() -> Iterator[Any]:
    from fmu.cosim.ssp import load_system

    master = load_system(ROOT / "examples" / "systems" / "vessel_harbor.ssd")
    yield master
    master.close()


@pytest.mark.parametrize("run, says", [({"steps": 10 ** 12}, "steps 1000000000000 is more than 1,000,000"),
                                       ({"steps": -1}, "steps must be a whole number >= 0"),
                                       ({"steps": 2.5}, "steps must be a whole number >= 0"),
                                       ({"stop_time": 1e13}, "more than 1,000,000"),
                                       ({"stop_time": float("inf")}, "stop_time must be a finite number"),
                                       ({"stop_time": float("nan")}, "stop_time must be a finite number")])
def test_a_master_run_beyond_the_steps_cap_is_refused(system: Any, run: dict, says: str, deadline: None) -> None:
    from fmu.cosim.stepper import MAX_STEPS
    from fmu.cosim.simulate import MAX_STEPS as SIMULATE_MAX_STEPS

    assert MAX_STEPS is SIMULATE_MAX_STEPS  # one constant
    with pytest.raises(UserError, match=says):
        system.run(**run)  # 10**12 steps asked for a 7.28 TiB recording


def test_a_master_run_within_the_cap_still_runs(system: Any) -> None:
    system.reset()
    assert len(system.run(steps=3)) == 4


# ---- 6. complex (and other non-real) actions are refused where actions are checked -----------------------

@pytest.mark.parametrize("backend", ["twin", "fmu"])
def test_a_complex_action_is_refused(backend: str) -> None:
    env = _env(backend=backend)
    env.reset(seed=0)
    for action in (COMPLEX, np.array(["0.5", "-0.25"]), np.array([0.5, None], dtype=object)):
        with pytest.raises(UserError, match="^action must be real numbers"):
            env.step(action)  # 0.5 + 1j was stepped as 0.5
    env.close()


def test_complex_actions_are_refused_by_the_batched_env_and_simulate() -> None:
    from fmu.cosim.simulate import simulate_case
    from rlfd.envs.batched import BatchedBerthingEnv

    batched = BatchedBerthingEnv(2)
    batched.reset()
    with pytest.raises(UserError, match="actions must be real numbers"):
        batched.step(np.stack([COMPLEX, COMPLEX]))
    with pytest.raises(UserError, match="actions must be real numbers"):
        simulate_case(1, steps=2, actions=np.stack([COMPLEX, COMPLEX]))  # (refused before the FMU is stepped)


@pytest.mark.parametrize("action", [np.array([0.5, -0.25], dtype=np.float16), [0.5, -0.25], (0.5, -0.25),
                                    np.array([0.5, -0.25], dtype=object), np.array([0.5, -0.25], dtype=np.longdouble)])
def test_real_actions_of_every_kind_step_as_before(action: Any) -> None:
    def first(a: Any) -> tuple[np.ndarray, float]:
        env = _env()
        env.reset(seed=0)
        obs, reward, *_ = env.step(a)
        return obs, reward
    obs, reward = first(action)
    want_obs, want_reward = first(np.array([0.5, -0.25], dtype=np.float32))
    assert np.array_equal(obs, want_obs) and reward == want_reward


# ---- 7. a bad MPLBACKEND is one line naming it --------------------------------------------------------------

def _berth_process(argv: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rlfd.cli", *argv], cwd=cwd, capture_output=True, text=True, timeout=120,
                          env={**os.environ, **env})


@pytest.mark.parametrize("command", ["plot", "sweep --report"])
def test_a_bad_mplbackend_is_one_line(command: str, traj_file: Path, tmp_path: Path) -> None:  # noqa: F811 (the fixture)
    (tmp_path / "runs").mkdir()
    argv = (["plot", str(traj_file), "--out", "o"] if command == "plot" else
            ["sweep", str(ROOT / "examples" / "sweeps" / "results.toml"), "--report", "runs", "--out", "page.md"])
    done = _berth_process(argv, tmp_path, MPLBACKEND="nope", HOME=str(tmp_path / "home"))
    assert done.returncode == 2, done.stderr  # plot: matplotlib's ValueError, a traceback
    assert done.stderr.splitlines() == [f"berth {command.split()[0]}: error: MPLBACKEND='nope': not a matplotlib backend "
                                        "(unset it, or give one such as Agg)"]
    assert [p.name for p in tmp_path.iterdir()] == ["runs"]  # no output, and not even matplotlib's folder in HOME


def test_a_good_mplbackend_still_plots(traj_file: Path, tmp_path: Path) -> None:  # noqa: F811 (the fixture)
    done = _berth_process(["plot", str(traj_file), "--out", "o"], tmp_path, MPLBACKEND="svg", HOME=str(tmp_path / "home"))
    assert done.returncode == 0 and any((tmp_path / "o").iterdir()), done.stderr


# ---- 8. berth view --serve says nothing on stderr per refused request ----------------------------------------

def _get(port: int, path: str) -> bytes:
    """The status line of a raw GET of ``path`` (no client normalises its ``..``)."""
    with socket.create_connection(("127.0.0.1", port), timeout=5) as conn:
        conn.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode())
        return conn.recv(200).split(b"\r\n", 1)[0]


def test_refused_requests_say_nothing_on_stderr(traj_file: Path, tmp_path: Path) -> None:  # noqa: F811 (the fixture)
    from refusals import fetch_when_served, serve_on_a_free_port

    proc, port, url = serve_on_a_free_port(["view", str(traj_file), "--serve"], stderr=subprocess.PIPE, cwd=tmp_path)
    try:
        fetch_when_served(url)
        for path in ("/static/../../../../etc/passwd", "/static/..%2f..%2f..%2f..%2fetc%2fpasswd",
                     "/static/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd", "/static/no-such-file.js"):
            assert _get(port, path).split()[1] in (b"403", b"404"), path
        time.sleep(0.3)
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    lines = err.strip().splitlines()  # tornado logged each 403's reason: "... is not in root static directory"
    assert len(lines) == 2 and lines[-1].startswith("playing 1 trajectories"), lines  # the legend and the playing line
