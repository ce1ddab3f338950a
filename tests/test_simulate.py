"""simulate_case / simulate_system and ``berth simulate`` end to end."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fmu.errors import UserError
from fmu.cosim.simulate import read_actions, simulate_case, simulate_system
from fmu.trajectory import TRAJECTORY_COLUMNS, read_trajectory
from fmu.cosim.ssp import read_system
from rlfd.cli import main
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

EXAMPLE = "examples/systems/vessel_harbor.ssd"


def euler_until_violation(start, action, steps, delta=0.5, box=(10.0, 6.0)):
    """The paper's model (eq. 5) by hand: the step at which the bow leaves the redundancy box."""
    m11, m22, m33, d11, d22, d33 = 19.0, 35.2, 4.2, 4.0, 10.0, 1.0
    u, v, r, X, Y, psi = start
    for k in range(1, steps + 1):
        u, v, r, X, Y, psi = (
            u + (m22 * v * r - d11 * u + action[0]) / m11,
            v + (-m11 * u * r - d22 * v) / m22,
            r + ((m11 - m22) * u * v - d33 * r + action[1]) / m33,
            X + math.cos(psi) * u - math.sin(psi) * v,
            Y + math.sin(psi) * u + math.cos(psi) * v,
            psi + r,
        )
        if not (delta <= X <= box[0] - delta and delta <= Y <= box[1] - delta):
            return k, (u, v, r, X, Y, psi)
    return None, None


def test_full_ahead_from_case_1_stops_at_the_predicted_step():
    sim = simulate_case(1, actions=np.tile([1.0, 0.0], (150, 1)))
    k, state = euler_until_violation((0, 0, 0, 9.0, 5.0, math.radians(270)), (1.0, 0.0), 150)
    assert sim.status == "stopped" and "boundary_violation" in sim.reason
    assert len(sim) == k + 1 and sim["time"][-1] == k
    np.testing.assert_allclose(sim.final_state, state, atol=1e-9)
    assert list(sim.columns)[: len(TRAJECTORY_COLUMNS)] == list(TRAJECTORY_COLUMNS)
    assert sim["boundary_violation"][-1] == 1 and not sim["boundary_violation"][:-1].any()


def test_zero_actions_run_all_steps_at_rest():
    sim = simulate_case(3, steps=5)
    assert sim.status == "completed" and len(sim) == 6
    np.testing.assert_array_equal(sim["X"], 9.0)
    np.testing.assert_array_equal(sim["tau_u"], 0.0)


def test_fewer_actions_than_steps_hold_zero_after():
    sim = simulate_case(2, actions=[[1.0, 0.0], [1.0, 0.0]], steps=4)
    np.testing.assert_array_equal(sim["tau_u"], [1, 1, 0, 0, 0])


def test_shipped_system_parses_and_matches_simulate_case():
    spec = read_system(EXAMPLE)
    assert sorted(c.name for c in spec.components) == ["harbor", "vessel"]
    assert spec.externals == {"tau_u": [("vessel", "tau_u")], "tau_r": [("vessel", "tau_r")]}
    assert spec.parameters["vessel"]["m22"] == 35.2 and spec.parameters["vessel"]["integrator"] == 0
    assert spec.parameters["vessel"]["Y0"] == 5.0 and "vessel" not in spec.start_values  # the start pose as parameters
    assert (spec.stop_time, spec.step_size) == (150.0, 1.0)
    actions = np.tile([0.8, 0.1], (12, 1))
    system = simulate_system(EXAMPLE, steps=12, actions=actions)
    case = simulate_case(1, actions=actions, steps=12)
    for name in TRAJECTORY_COLUMNS:
        np.testing.assert_array_equal(system[name], case[name], err_msg=name)


def test_bad_actions_are_user_errors(tmp_path):
    bad = {"header.csv": "u,r\n1,0\n", "range.csv": "tau_u,tau_r\n0,0\n2,0\n", "text.csv": "tau_u,tau_r\nfast,0\n", "empty.csv": "tau_u,tau_r\n"}
    messages = {"header.csv": "header must be exactly tau_u,tau_r", "range.csv": r"line 3: \[2.0, 0.0\] is not within", "text.csv": "line 2", "empty.csv": "no action rows"}
    for name, text in bad.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(UserError, match=messages[name]):
            read_actions(tmp_path / name)


def test_the_last_row_holds_the_last_applied_action_when_actions_outlast_the_steps():
    sim = simulate_case(2, actions=[[1.0, 0.0], [0.5, 0.0], [0.25, 0.0]], steps=2)
    np.testing.assert_array_equal(sim["tau_u"], [1, 0.5, 0.5])  # the step hook sets no action after the last step


@pytest.mark.parametrize("steps, needle", [(-1, "^steps must be a whole number >= 0"), (2.5, "whole number >= 0"), (10**9, "^steps 1000000000 is more than 1,000,000")])
def test_bad_step_counts_are_user_errors(steps, needle):
    with pytest.raises(UserError, match=needle) as info:
        simulate_case(1, steps=steps)
    assert info.value.field == "steps" and "--" not in str(info.value)  # the CLI adds the flag


def test_library_errors_name_fields_not_flags(tmp_path):
    with pytest.raises(UserError, match="^actions and a controller FMU exclude each other") as info:
        simulate_case(1, actions=np.zeros((1, 2)), controller_fmu="c.fmu")
    assert info.value.field == "actions"
    ssd = tmp_path / "open.ssd"
    ssd.write_text((EXAMPLES / "systems" / "vessel_harbor.ssd").read_text().replace(' stopTime="150"', ""))
    with pytest.raises(UserError, match=r"^open.ssd: no DefaultExperiment stopTime: give the number of steps$") as info:
        simulate_system(ssd)
    assert info.value.field == "steps"


def test_a_stop_time_beyond_the_step_limit_names_the_system(tmp_path):
    ssd = tmp_path / "long.ssd"
    text = (EXAMPLES / "systems" / "vessel_harbor.ssd").read_text()
    ssd.write_text(text.replace('stopTime="150"', 'stopTime="1e9"'))
    with pytest.raises(UserError, match=r"^long.ssd: DefaultExperiment stopTime 1e\+09 is 1,000,000,000 steps"):
        simulate_system(ssd)
    assert len(simulate_system(ssd, steps=2)["time"]) == 3  # an explicit --steps overrides it


def test_berth_simulate_writes_trajectory_and_sidecar(tmp_path, capsys):
    actions = tmp_path / "a.csv"
    actions.write_text("tau_u,tau_r\n" + "1,0\n" * 150)
    out = tmp_path / "run" / "case1.csv"
    out.parent.mkdir()  # the folder of --out is the user's to make (tests/test_user_cli.py)
    assert main(["simulate", "--case", "1", "--actions", str(actions), "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    traj = read_trajectory(out)
    assert traj.sidecar["case"] == 1 and traj.sidecar["step_size"] == 1.0
    assert traj.sidecar["harbor"]["name"] == "paper"
    outcome = traj.sidecar["outcome"]
    assert outcome["status"] == "stopped" and outcome["success"] is False and outcome["crashed"] is True
    assert traj["boundary_violation"][-1] == 1


def test_berth_simulate_system_and_user_errors(tmp_path, capsys):
    out = tmp_path / "sys.csv"
    assert main(["simulate", "--system", EXAMPLE, "--steps", "3", "--out", str(out)]) == 0
    assert len(read_trajectory(out)) == 4
    assert json.loads(out.with_suffix(".json").read_text())["outcome"]["status"] == "completed"
    capsys.readouterr()
    (tmp_path / "bad.csv").write_text("tau_u,tau_r\n5,0\n")
    assert main(["simulate", "--case", "1", "--actions", str(tmp_path / "bad.csv"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.csv: line 2" in err
    assert main(["simulate", "--system", str(tmp_path / "none.ssd"), "--out", str(out)]) == 2
    assert "no such system file" in capsys.readouterr().err


def test_a_parameter_refused_at_initialisation_is_one_line_and_writes_nothing(tmp_path, capsys, vessel_fmu_path):
    ssd = (EXAMPLES / "systems" / "vessel_harbor.ssd").read_text()
    bad = tmp_path / "neg.ssd"
    bad.write_text(ssd.replace('name="m11"><ssv:Real value="19.0"', 'name="m11"><ssv:Real value="-5"'))
    assert main(["simulate", "--system", str(bad), "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "m11" in err and "Traceback" not in err
    assert not (tmp_path / "x.csv").exists()
