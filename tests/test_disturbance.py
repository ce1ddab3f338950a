"""Current and wind in the env, berth train and berth eval: one spec (docs/cosimulation.md, "The
disturbance spec"), fixed or drawn per episode, the env equal to the environment FMU in the master."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fmu.environment.environment import parse_disturbance
from fmu.errors import UserError
from fmu.cosim.master import Connection, Master
from fmu.fmi.fmu_component import FMUComponent
from fmu.vessel import DISTURBANCE_NAMES, STATE_NAMES
from rlfd.cli import main
from rlfd.envs import BerthingEnv

ROOT = Path(__file__).resolve().parent.parent
CURRENT = {"current": {"speed": 0.03, "direction_deg": 135}, "wind": {"speed": 1.5, "direction_deg": 250}}


def test_the_env_under_a_current_and_wind_equals_the_environment_fmu_in_the_master(vessel_fmu_path: Path) -> None:
    from fmu.environment.model import build_environment_fmu

    env = BerthingEnv(case=1, backend="fmu", environment=CURRENT)
    env.reset(seed=0)
    actions = [np.array([0.3, 0.1 * math.sin(0.2 * k)]) for k in range(40)]
    ours = [env.step(a)[4]["state"] for a in actions]
    env.close()
    vessel, weather = FMUComponent(vessel_fmu_path, name="vessel"), FMUComponent(build_environment_fmu(), name="env")
    connections = [Connection("vessel", n, "env", n) for n in STATE_NAMES]
    connections += [Connection("env", n, "vessel", n) for n in DISTURBANCE_NAMES]
    master = Master([vessel, weather], connections, external_inputs=[("vessel", "tau_u"), ("vessel", "tau_r")])
    master.initialize(parameters={"env": {"current_speed": 0.03, "current_direction": math.radians(135),
                                          "wind_speed": 1.5, "wind_direction": math.radians(250)}},
                      start_values={"vessel": {"X": 9.0, "Y": 5.0, "psi": math.radians(270)}})
    handle = master.external_handle([("vessel", "tau_u"), ("vessel", "tau_r")])
    theirs = []
    for a in actions:
        master.set_external(handle, a)
        master.step()
        theirs.append([master.signal(("vessel", n)) for n in STATE_NAMES])
    master.close()
    assert np.allclose(ours, theirs, rtol=0, atol=1e-9)
    assert abs(ours[-1][4] - 5.0) > 0.1  # it moved


def test_ranges_are_drawn_per_episode_from_the_seed() -> None:
    spec = {"current": {"speed": [0.0, 0.05], "direction_deg": [0, 360]}}

    def currents(seed: int) -> list[tuple[float, float]]:
        env = BerthingEnv(case=1, backend="twin", environment=spec)
        got = []
        env.reset(seed=seed)
        for _ in range(3):
            got.append((env._weather.env.current_speed, env._weather.env.current_direction))
            env.reset()
        return got

    a, b, c = currents(1), currents(1), currents(2)
    assert a == b and a != c and len(set(a)) == 3
    assert all(0.0 <= s <= 0.05 for s, _ in a)


def test_still_water_by_default_is_unchanged() -> None:
    one, two = BerthingEnv(case=1, backend="twin"), BerthingEnv(case=1, backend="twin", environment={})
    for env in (one, two):
        env.reset(seed=0)
    for _ in range(20):
        a, b = one.step([0.5, 0.2]), two.step([0.5, 0.2])
        assert a[4]["state"] == b[4]["state"]


@pytest.mark.parametrize("spec, says", [
    ({"current": {"speed": -0.1}}, "current.speed: must be >= 0"),
    ({"current": {"speed": [0.2, 0.1]}}, "is empty"),
    ({"tide": {}}, "tide: unknown key"),
    ({"wind": {"gust": 1}}, "wind.gust: unknown key"),
    ({"wind": {"speed": "fast"}}, "wind.speed: must be a finite number"),
    ({"current": {"speed": 5}}, "beyond 2"),
])
def test_bad_specs_are_one_line_errors(spec: dict, says: str) -> None:
    with pytest.raises(UserError, match=says) as err:
        parse_disturbance(spec)
    assert "\n" not in str(err.value)


def test_train_records_the_spec_and_eval_takes_another(tmp_path: Path, capsys) -> None:
    spec = tmp_path / "weather.json"
    spec.write_text(json.dumps({"current": {"speed": [0.0, 0.02], "direction_deg": [0, 360]}}))
    run = tmp_path / "run"
    assert main(["train", "--algo", "td3", "--case", "1", "--episodes", "2", "--seed", "0", "--backend", "twin",
                 "--quiet", "--warmup-steps", "50", "--batch-size", "16", "--disturbance", str(spec),
                 "--out", str(run)]) == 0
    config = json.loads((run / "config.json").read_text())
    assert json.loads(config["disturbance"]) == {"current": {"direction_deg": [0.0, 360.0], "speed": [0.0, 0.02]}}
    capsys.readouterr()
    assert main(["eval", str(run), "--quiet"]) == 0
    calm = json.loads(capsys.readouterr().out)
    assert main(["eval", str(run), "--quiet", "--disturbance", '{"current": {"speed": 0.05, "direction_deg": 90}}']) == 0
    windy = json.loads(capsys.readouterr().out)
    assert calm["final_position_error"] != windy["final_position_error"]
    assert main(["eval", str(run), "--disturbance", '{"current": {"speed": -1}}']) == 2
    assert "--disturbance: " in capsys.readouterr().err


def test_eval_sidecars_record_the_current_and_the_viewer_draws_it(tmp_path: Path) -> None:
    from fmu.trajectory import read_trajectory
    from visualization.scene import build_scene

    run = ROOT / "examples" / "pretrained" / "sgac-case1"
    spec = '{"current": {"speed": 0.02, "direction_deg": 90}, "wind": {"speed": 1.0, "direction_deg": 180}}'
    assert main(["eval", str(run), "--quiet", "--disturbance", spec, "--traj-out", str(tmp_path)]) == 0
    traj = read_trajectory(tmp_path / "case1_episode000.csv")
    weather = traj.sidecar["disturbance"]
    assert weather["current_speed"] == 0.02 and weather["current_direction_deg"] == pytest.approx(90.0)
    rec, *_ = build_scene([traj])
    paths = {command[1] for command in rec.commands}
    assert any(p.endswith("/weather/0/current") for p in paths) and any(p.endswith("/weather/0/wind") for p in paths)
    still = tmp_path / "still"
    assert main(["eval", str(run), "--quiet", "--traj-out", str(still)]) == 0
    rec, *_ = build_scene([read_trajectory(still / "case1_episode000.csv")])
    assert not any("/weather/" in command[1] for command in rec.commands)
