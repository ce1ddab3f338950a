"""What a Python user meets (issue 32): the model records the env it trained on, loads every run
directory (slim ones too) and a .zip, follows stable-baselines3's conventions where they fit; the
gymnasium env renders, is registered with its time limit and reports ``is_success``; the shipped
eval files are in the current format and agree with a fresh ``berth eval``."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch

import rlfd  # noqa: F401  (registers USVBerthing-v0)
from fmu.errors import UserError
from rlfd.api import SGAC, TD3, Model
from rlfd.envs import BerthingEnv

ROOT = Path(__file__).resolve().parents[1]
SLIP = ROOT / "examples" / "harbors" / "slip.json"
PRETRAINED = ROOT / "examples" / "pretrained"
TINY = dict(warmup_steps=50, batch_size=16)
TINY_MPBE = dict(TINY, model_updates=2, horizon=2, sequences=3)


def _weights(model: Model) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.learner.actor.state_dict().items()}


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text and text, text
    return text


# ---------------------------------------------------------------- defect 1: the env reaches config.json
def test_the_env_s_harbour_case_backend_and_weather_reach_config_json(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)  # the relative harbour path
    env = BerthingEnv(case=1, harbor="examples/harbors/slip.json", backend="twin")
    SGAC(env, **TINY_MPBE).learn(1).save(tmp_path / "sgac-slip")
    config = json.loads((tmp_path / "sgac-slip" / "config.json").read_text())
    assert config["harbor"] == str(SLIP) and (config["case"], config["backend"], config["limit_handling"]) == (1, "twin", "none")
    assert Model.load(tmp_path / "sgac-slip").env.harbor.name == "slip"  # berth eval's env: make_env of the config
    weather = {"current": {"speed": 0.05, "direction_deg": 90.0}}
    env = BerthingEnv(case=2, backend="twin", environment=weather, limit_handling="governor")
    run = TD3(env, **TINY).learn(1).save(tmp_path / "td3-current")
    config = json.loads((run / "config.json").read_text())
    assert config["case"] == 2 and config["limit_handling"] == "governor"
    assert json.loads(config["disturbance"]) == env.environment.to_dict()


def test_what_a_run_config_cannot_record_is_refused_at_save_in_one_line(tmp_path):
    model = TD3(BerthingEnv(case=1, backend="twin", disturbance=[0.0, 0.0, 0.2]), **TINY)
    with pytest.raises(UserError, match="constant disturbance") as err:
        model.save(tmp_path / "run")
    _one_line(err)
    assert not (tmp_path / "run").exists()
    with pytest.raises(UserError, match="max_steps"):
        TD3(BerthingEnv(case=1, backend="twin", max_steps=20), **TINY).save(tmp_path / "run.zip")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(UserError, match=r"the env has case 1, not 3 \(the settings\)") as err:
        TD3(BerthingEnv(case=1, backend="twin"), case=3)
    _one_line(err)


# ---------------------------------------------------------------- defect 2: load any run directory
def test_the_shipped_slim_controllers_load_predict_and_evaluate():
    env = BerthingEnv(case=1, backend="twin", limit_handling="governor")
    model = SGAC.load(PRETRAINED / "sgac-governor-case1", env=env)
    assert model.episodes_done == 700 and model.slim
    shipped = json.loads((PRETRAINED / "sgac-governor-case1" / "final_test.json").read_text())["actor"]
    result = model.evaluate()
    assert result["success_rate"] == shipped["success_rate"] == 1.0
    assert result["final_position_error"] == pytest.approx(shipped["final_position_error"], abs=1e-9)
    with pytest.raises(UserError, match="slim run .* cannot continue training") as err:
        model.learn(1)
    _one_line(err)


def test_a_slim_model_saves_slim_and_a_full_one_continues_from_a_zip(tmp_path):
    slim = SGAC.load(PRETRAINED / "sgac-governor-case1", env=BerthingEnv(case=1, backend="twin", limit_handling="governor"))
    out = slim.save(tmp_path / "slim.zip")
    assert sorted(zipfile.ZipFile(out).namelist()) == ["checkpoints/actor_ep00700.pt", "config.json"]
    again = Model.load(out, env=BerthingEnv(case=1, backend="twin", limit_handling="governor"))
    assert all(torch.equal(a, b) for a, b in zip(_weights(slim).values(), _weights(again).values()))

    whole = TD3(BerthingEnv(case=1, backend="twin"), seed=1, **TINY).learn(3)
    part = TD3(BerthingEnv(case=1, backend="twin"), seed=1, **TINY).learn(2)
    assert part.save(tmp_path / "m.zip") == tmp_path / "m.zip" and (tmp_path / "m.zip").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.zip", "slim.zip"]  # nothing else beside them
    resumed = TD3.load(tmp_path / "m.zip").learn(1)
    a, b = _weights(whole), _weights(resumed)
    assert resumed.episodes_done == 3 and all(torch.equal(a[k], b[k]) for k in a)


def test_a_zip_that_is_not_a_saved_model_is_one_line(tmp_path):
    (tmp_path / "junk.zip").write_bytes(b"not a zip")
    with pytest.raises(UserError, match="not a zip file of a saved model") as err:
        Model.load(tmp_path / "junk.zip")
    _one_line(err)
    with zipfile.ZipFile(tmp_path / "evil.zip", "w") as archive:
        archive.writestr("config.json", "{}")
        archive.writestr("../outside.txt", "x")
    with pytest.raises(UserError, match="'../outside.txt': not a file of a saved model"):
        Model.load(tmp_path / "evil.zip")
    assert not (tmp_path.parent / "outside.txt").exists()
    with pytest.raises(UserError, match="no such file"):
        Model.load(tmp_path / "missing.zip")


# ---------------------------------------------------------------- stable-baselines3's conventions
def test_learn_by_total_timesteps_stops_at_the_end_of_the_episode_that_reaches_them(capsys):
    model = TD3(BerthingEnv(case=1, backend="twin"), learning_rate=5e-4, verbose=1, **TINY)
    assert model.config.lr == 5e-4
    model.learn(total_timesteps=160)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == model.episodes_done >= 2 and lines[0].startswith("episode 1: return")
    steps = [int(line.split(" steps (")[1].split(" ")[0]) for line in lines]  # total steps after each episode
    assert steps[-1] == model.num_timesteps >= 160 > steps[-2]
    model.learn(1)  # the positional argument counts episodes (the existing form)
    assert model.episodes_done == len(lines) + 1
    with pytest.raises(UserError, match="one of them"):
        model.learn()
    with pytest.raises(UserError, match="learning_rate"):
        TD3(BerthingEnv(case=1, backend="twin"), learning_rate=1e-3, lr=1e-4)


def test_predict_returns_the_action_space_dtype():
    env = BerthingEnv(case=1, backend="twin")
    model = TD3(env, **TINY)
    obs, _ = env.reset(seed=0)
    for deterministic in (True, False):
        action, state = model.predict(obs, deterministic=deterministic)
        assert action.dtype == env.action_space.dtype == np.float32 and state is None and env.action_space.contains(action)
    assert model.predict(np.stack([obs, obs]))[0].dtype == np.float32


# ---------------------------------------------------------------- the gymnasium env
def test_make_registers_t_and_the_env_and_timelimit_end_the_episode_together():
    env = gymnasium.make("USVBerthing-v0", backend="twin")
    assert env.spec.max_episode_steps == 150 == env.unwrapped.task.max_steps
    env.reset(seed=0)
    for k in range(1, 151):
        _, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        assert not terminated and truncated == (k == 150), k
    assert info["is_success"] is info["success"] is False and "berthed" in info
    env.close()


def test_render_rgb_array_draws_the_harbour_plane_with_the_hull_and_its_track():
    env = gymnasium.make("USVBerthing-v0", backend="twin", harbor=str(SLIP), render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(20):
        env.step(np.array([1.0, 0.3], dtype=np.float32))
    later = env.render()
    assert first.shape == later.shape == (480, 640, 3) and first.dtype == np.uint8
    assert len(env.unwrapped.track) == 21 and (first != later).any(axis=2).sum() > 200  # the hull moved, a track
    with pytest.raises(UserError, match="render_mode must be one of rgb_array, human or None, got 'rgb'") as err:
        gymnasium.make("USVBerthing-v0", backend="twin", render_mode="rgb")
    _one_line(err)
    assert BerthingEnv(backend="twin").render() is None  # no render_mode: nothing drawn


def test_render_human_without_a_display_warns_once_and_shows_nothing():
    import matplotlib

    if matplotlib.get_backend().lower() != "agg":
        pytest.skip("a display is there")
    with pytest.warns(UserWarning, match="render_mode 'human' shows the frames in a matplotlib window") as caught:
        env = gymnasium.make("USVBerthing-v0", backend="twin", render_mode="human")
    assert len(caught) == 1 and "\n" not in str(caught[0].message)
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))  # human mode renders in step: nothing to show, no error
    assert env.render() is None and len(env.unwrapped.track) == 2
    env.close()


def test_record_video_writes_a_video(tmp_path):
    pytest.importorskip("moviepy")
    env = gymnasium.make("USVBerthing-v0", backend="twin", max_steps=12, max_episode_steps=12, render_mode="rgb_array")
    env = gymnasium.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda episode: True, disable_logger=True)
    for seed in (0, 1):
        env.reset(seed=seed)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            done = terminated or truncated
    env.close()
    videos = sorted((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 2 and all(v.stat().st_size > 1000 for v in videos)


def test_sb3_eval_callback_reports_a_success_rate(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.callbacks import EvalCallback

    env = gymnasium.make("USVBerthing-v0", backend="twin", max_steps=10, max_episode_steps=10)
    callback = EvalCallback(gymnasium.make("USVBerthing-v0", backend="twin", max_steps=10, max_episode_steps=10),
                            n_eval_episodes=2, eval_freq=20, log_path=str(tmp_path), verbose=0)
    model = sb3.TD3("MlpPolicy", env, learning_starts=1000, seed=0, verbose=0,
                    policy_kwargs={"net_arch": [16]})
    model.learn(total_timesteps=20, callback=callback)
    assert [len(s) for s in callback.evaluations_successes] == [2]  # is_success of each evaluation episode
    assert np.load(tmp_path / "evaluations.npz")["successes"].shape == (1, 2)


# ---------------------------------------------------------------- defect 3: the shipped eval files
def _shipped_sidecars() -> list[Path]:
    return sorted(p for p in (ROOT / "examples").rglob("eval/*.json"))


def test_every_shipped_trajectory_sidecar_has_the_current_format():
    from fmu.limits import LimitMonitor

    sidecars = _shipped_sidecars()
    assert len(sidecars) >= 3
    limit_keys = set(LimitMonitor(BerthingEnv(backend="twin").task.limits).summary())
    for path in sidecars:
        sidecar = json.loads(path.read_text())
        outcome = sidecar["outcome"]
        assert {"success", "berthed", "terminated_reason", "steps", "return"} | limit_keys <= set(outcome), path
        assert (path.parent / sidecar["csv"]).is_file() and sidecar["case"] == int(path.name[4]), path


@pytest.mark.parametrize("case", [2, 3])
def test_the_shipped_flags_are_those_of_a_fresh_berth_eval(tmp_path, case):
    from rlfd.evaluation.evaluate import evaluate_run

    run = PRETRAINED / "sgac-case1"
    stored = json.loads((run / "eval" / f"case{case}_episode000.json").read_text())["outcome"]
    fresh = evaluate_run(run, case=case, traj_out=tmp_path, progress=False)
    assert (stored["success"], stored["berthed"]) == (fresh["success_rate"] == 1.0, fresh["berthed_rate"] == 1.0)
    assert stored["max_yaw_rate"] == pytest.approx(fresh["max_yaw_rate"], rel=1e-6)
    assert set(json.loads((tmp_path / f"case{case}_episode000.json").read_text())["outcome"]) == set(stored)
