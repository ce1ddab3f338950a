"""The harbor environment FMU (current and wind as the vessel's tau_d): valid, its forces hand-checked,
the drift equilibrium of a uniform current, seeded gusts, and a differently written disturbance FMU
connected by the same convention giving the same trajectory (docs/cosimulation.md, "Disturbances")."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fmu.fmi.build import build_fmu
from fmu.fmi.description import ModelSpec, VariableSpec
from fmu.environment.environment import Environment, current_force, disturbance, to_body, wind_force
from fmu.cosim.master import Connection, Master
from fmu.fmi.models import VESSEL_UNITS
from fmu.environment.model import build_environment_fmu
from fmu.fmi.runtime import FMUInstance
from fmu.fmi.fmu_component import FMUComponent
from fmu.vessel import DISTURBANCE_NAMES, PAPER_VESSEL, STATE_NAMES

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def environment_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_environment_fmu(tmp_path_factory.mktemp("environment"), use_cache=False)


def test_the_environment_fmu_passes_fmpy_validate(environment_fmu: Path) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(environment_fmu)) == []


def _forces(fmu: Path, state: list[float], **parameters: float) -> np.ndarray:
    instance = FMUInstance(fmu, outputs=DISTURBANCE_NAMES)
    try:
        instance.setup(0.0, parameters=parameters)
        instance.set_inputs(np.asarray(state, dtype=float))
        return instance.get_outputs().copy()
    finally:
        instance.free()


RNG = np.random.default_rng(7)
STATES = [[*RNG.normal(0, 0.2, 3), *RNG.uniform(0, 10, 2), RNG.uniform(-7, 7)] for _ in range(5)]


@pytest.mark.parametrize("relative", [0, 1])
@pytest.mark.parametrize("state", STATES)
def test_wind_force_by_hand(environment_fmu: Path, state: list[float], relative: int) -> None:
    """tau = 1/2 rho V_rw^2 [-c_x cos g A_F, c_y sin g A_L, c_n sin 2g A_L L], written out here from the formula."""
    speed, direction = 1.7, math.radians(200)
    u, v, _, _, _, psi = state
    wx, wy = speed * math.cos(direction), speed * math.sin(direction)
    u_rw = relative * u - (math.cos(psi) * wx + math.sin(psi) * wy)
    v_rw = relative * v - (-math.sin(psi) * wx + math.cos(psi) * wy)
    q, g = 0.5 * 1.225 * (u_rw ** 2 + v_rw ** 2), -math.atan2(v_rw, u_rw)
    expected = [q * -0.7 * math.cos(g) * 0.02, q * 0.9 * math.sin(g) * 0.06, q * 0.1 * math.sin(2 * g) * 0.06 * 0.6]
    got = _forces(environment_fmu, state, wind_speed=speed, wind_direction=direction, relative_wind=relative)
    assert np.allclose(got, expected, rtol=0, atol=1e-9)
    env = Environment(wind_speed=speed, wind_direction=direction, relative_wind=bool(relative))
    assert np.allclose(wind_force(np.array(state), env), expected, rtol=0, atol=1e-12)


def test_wind_from_astern_pushes_ahead_and_from_port_pushes_to_starboard(environment_fmu: Path) -> None:
    ahead = _forces(environment_fmu, [0, 0, 0, 5, 5, 0.0], wind_speed=2.0, wind_direction=0.0)
    assert ahead[0] > 0 and abs(ahead[1]) < 1e-12
    side = _forces(environment_fmu, [0, 0, 0, 5, 5, 0.0], wind_speed=2.0, wind_direction=math.pi / 2)
    assert side[1] > 0 and abs(side[0]) < 1e-12
    assert side[1] == pytest.approx(0.5 * 1.225 * 4 * 0.9 * 0.06, abs=1e-12)


@pytest.mark.parametrize("state", STATES)
def test_current_force_by_hand(environment_fmu: Path, state: list[float]) -> None:
    speed, direction = 0.05, math.radians(120)
    u, v, r, _, _, psi = state
    u_c, v_c = to_body(speed, direction, psi)
    m11, m22, d11, d22 = 19.0, 35.2, 4.0, 10.0
    expected = [d11 * u_c + (m11 - m22) * r * v_c, d22 * v_c + (m11 - m22) * r * u_c,
                (m11 - m22) * ((u - u_c) * (v - v_c) - u * v)]
    got = _forces(environment_fmu, state, current_speed=speed, current_direction=direction)
    assert np.allclose(got, expected, rtol=0, atol=1e-9)
    assert np.allclose(current_force(np.array(state), Environment(current_speed=speed, current_direction=direction)),
                       expected, rtol=0, atol=1e-12)


def _drift_master(vessel_fmu: Path, disturbance_fmu: Path, outputs: tuple[str, ...] = DISTURBANCE_NAMES) -> Master:
    vessel = FMUComponent(vessel_fmu, name="vessel")
    env = FMUComponent(disturbance_fmu, name="environment")
    connections = [Connection("vessel", n, "environment", n) for n in STATE_NAMES]
    connections += [Connection("environment", o, "vessel", n) for o, n in zip(outputs, DISTURBANCE_NAMES)]
    return Master([vessel, env], connections, external_inputs=[("vessel", "tau_u"), ("vessel", "tau_r")])


@pytest.mark.parametrize("direction_deg, psi_deg", [(45.0, 0.0), (120.0, 30.0), (300.0, 200.0)])
def test_zero_thrust_drift_with_the_current_is_an_equilibrium(vessel_fmu_path: Path, environment_fmu: Path,
                                                              direction_deg: float, psi_deg: float) -> None:
    """With zero thrust and zero yaw rate the ship moving with the water (nu = nu_c) stays so at any
    heading, oblique included, and drifts with the current over ground (1e-9)."""
    speed, direction, psi = 0.05, math.radians(direction_deg), math.radians(psi_deg)
    u_c, v_c = to_body(speed, direction, psi)
    master = _drift_master(vessel_fmu_path, environment_fmu)
    start = {"u": u_c, "v": v_c, "r": 0.0, "X": 5.0, "Y": 3.0, "psi": psi}
    master.initialize(parameters={"environment": {"current_speed": speed, "current_direction": direction}},
                      start_values={"vessel": start})
    steps = 100
    master.run(steps=steps)
    rec = master.recording
    assert np.allclose(rec["vessel.u"], u_c, atol=1e-9) and np.allclose(rec["vessel.v"], v_c, atol=1e-9)
    assert np.allclose(rec["vessel.r"], 0.0, atol=1e-9) and np.allclose(rec["vessel.psi"], psi, atol=1e-9)
    assert rec["vessel.X"][-1] == pytest.approx(5.0 + steps * speed * math.cos(direction), abs=1e-9)
    assert rec["vessel.Y"][-1] == pytest.approx(3.0 + steps * speed * math.sin(direction), abs=1e-9)
    master.close()


def _wind_series(fmu: Path, seed: int, steps: int = 50) -> np.ndarray:
    instance = FMUInstance(fmu, outputs=("wind",))
    instance.setup(0.0, parameters={"wind_speed": 1.0, "gust_std": 0.3, "gust_time": 5.0, "seed": seed})
    values = [instance.get_outputs()[0]]
    for k in range(steps):
        instance.do_step(float(k), 1.0)
        values.append(instance.get_outputs()[0])
    instance.free()
    return np.array(values)


def test_gusts_are_seeded_and_have_the_set_spread(environment_fmu: Path) -> None:
    a, b, c = _wind_series(environment_fmu, 1), _wind_series(environment_fmu, 1), _wind_series(environment_fmu, 2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    long = _wind_series(environment_fmu, 3, steps=4000)
    assert long.mean() == pytest.approx(1.0, abs=0.05) and long.std() == pytest.approx(0.3, abs=0.05)


def test_a_saved_state_replays_the_gusts(environment_fmu: Path) -> None:
    instance = FMUInstance(environment_fmu, outputs=("wind",))
    instance.setup(0.0, parameters={"wind_speed": 1.0, "gust_std": 0.3, "seed": 5})
    for k in range(3):
        instance.do_step(float(k), 1.0)
    data = instance.serialize(instance.get_state())
    first = []
    for k in range(3, 8):
        instance.do_step(float(k), 1.0)
        first.append(instance.get_outputs()[0])
    instance.set_state(instance.deserialize(data))
    again = []
    for k in range(3, 8):
        instance.do_step(float(k), 1.0)
        again.append(instance.get_outputs()[0])
    instance.free()
    assert first == again


THIRD_PARTY_C = r"""
/* A disturbance model written differently from fmu/c/environment: a constant current only, its
 * outputs named Fx, Fy, Mz and computed from the current's earth components. */
#include <math.h>
#include "model.h"
void model_reset(ModelInstance *comp) { (void)comp; }
void model_variables_set(ModelInstance *comp, const fmi2ValueReference vr[], size_t nvr) { (void)comp; (void)vr; (void)nvr; }
fmi2Status model_exit_initialization(ModelInstance *comp) { (void)comp; return fmi2OK; }
fmi2Status model_calculate_outputs(ModelInstance *comp) {
    ModelVariables *m = &comp->d.v;
    double uc = m->Vx * cos(m->psi) + m->Vy * sin(m->psi), vc = m->Vy * cos(m->psi) - m->Vx * sin(m->psi);
    double k = m->Mxx - m->Myy;
    m->Fx = m->Dxx * uc + k * m->r * vc;
    m->Fy = m->Dyy * vc + k * m->r * uc;
    m->Mz = k * (m->u * (-vc) + (-uc) * m->v + uc * vc);
    return fmi2OK;
}
fmi2Status model_do_step(ModelInstance *comp, double t, double dt) { (void)t; (void)dt; return model_calculate_outputs(comp); }
"""

THIRD_PARTY_CONFIG = """#ifndef CONSTANT_CURRENT_CONFIG_H
#define CONSTANT_CURRENT_CONFIG_H
#include "variables.h"
typedef struct { int unused; } ModelInternal;
#endif
"""


def _third_party_fmu(folder: Path) -> Path:
    (folder / "model.c").write_text(THIRD_PARTY_C)
    (folder / "config.h").write_text(THIRD_PARTY_CONFIG)
    moving = ("u", "v", "r", "psi")
    spec = ModelSpec(
        model_identifier="ConstantCurrent", description="a third-party-style disturbance: a constant current",
        variables=(*(VariableSpec(n, "input", start=0.0) for n in STATE_NAMES),
                   *(VariableSpec(n, "output", depends_on=moving) for n in ("Fx", "Fy", "Mz")),
                   *(VariableSpec(n, "parameter", start=x) for n, x in (("Vx", 0.0), ("Vy", 0.0), ("Mxx", 19.0),
                                                                      ("Myy", 35.2), ("Dxx", 4.0), ("Dyy", 10.0)))),
        units=VESSEL_UNITS)
    return build_fmu(spec, (folder / "model.c", folder / "config.h"), folder / "constant_current.fmu", use_cache=False)


def test_a_differently_written_disturbance_fmu_gives_the_same_trajectory(vessel_fmu_path: Path, environment_fmu: Path,
                                                                        tmp_path: Path) -> None:
    speed, direction = 0.04, math.radians(135)
    other = _third_party_fmu(tmp_path)
    start = {"vessel": {"X": 6.0, "Y": 3.0, "psi": 1.0}}
    ours = _drift_master(vessel_fmu_path, environment_fmu)
    ours.initialize(parameters={"environment": {"current_speed": speed, "current_direction": direction}}, start_values=start)
    theirs = _drift_master(vessel_fmu_path, other, outputs=("Fx", "Fy", "Mz"))
    theirs.initialize(parameters={"environment": {"Vx": speed * math.cos(direction), "Vy": speed * math.sin(direction)}},
                      start_values=start)
    for master in (ours, theirs):
        master.reserve(60)
        for k in range(60):
            master.set_external(master.external_handle([("vessel", "tau_u"), ("vessel", "tau_r")]),
                                [0.5, 0.2 * math.sin(0.1 * k)])
            master.step()
    for name in STATE_NAMES:
        assert np.allclose(ours.recording[f"vessel.{name}"], theirs.recording[f"vessel.{name}"], rtol=0, atol=1e-9), name
    assert not np.allclose(ours.recording["vessel.X"], ours.recording["vessel.X"][0])  # it did move
    ours.close()
    theirs.close()


def test_the_numpy_model_equals_the_fmu_on_random_states(environment_fmu: Path) -> None:
    env = Environment(current_speed=0.03, current_direction=2.0, wind_speed=1.2, wind_direction=-1.0)
    instance = FMUInstance(environment_fmu, outputs=DISTURBANCE_NAMES)
    instance.setup(0.0, parameters={k: getattr(env, k) for k in ("current_speed", "current_direction", "wind_speed",
                                                                "wind_direction")})
    rng = np.random.default_rng(0)
    for _ in range(200):
        state = np.array([*rng.normal(0, 0.3, 3), *rng.uniform(0, 10, 2), rng.uniform(-10, 10)])
        instance.set_inputs(state)
        assert np.allclose(instance.get_outputs(), disturbance(state, env, PAPER_VESSEL), rtol=0, atol=1e-12)
    instance.free()


# ---- a harbour's environment: the built-in FMU from a spec, or any disturbance FMU by path ----------

def _harbor_with(folder: Path, environment: dict) -> Path:
    import json

    from fmu.harbor.harbor import paper_harbor

    data = {**paper_harbor().to_dict(), "environment": environment}  # the current version (3: the approach region)
    path = folder / "harbor.json"
    path.write_text(json.dumps(data))
    return path


CURRENT = {"current": {"speed": 0.04, "direction_deg": 135}}


def _third_party_environment(folder: Path) -> dict:
    """The constant-current FMU above in a harbour file: relative path, its own output names."""
    _third_party_fmu(folder)
    direction = math.radians(135)
    return {"fmu": "constant_current.fmu", "parameters": {"Vx": 0.04 * math.cos(direction), "Vy": 0.04 * math.sin(direction)},
            "outputs": {"tau_d_u": "Fx", "tau_d_v": "Fy", "tau_d_r": "Mz"}}


def test_berth_simulate_co_simulates_the_harbour_environment(vessel_fmu_path: Path, tmp_path: Path) -> None:
    """A harbour's current (spec) and the same current from a third-party FMU named in a harbour
    file give the trajectory of ``--disturbance`` on the paper harbour, to 1e-9; the sidecar keeps it."""
    import json

    from rlfd.cli import main

    actions = tmp_path / "actions.csv"
    actions.write_text("tau_u,tau_r\n" + "".join(f"0.5,{0.3 * math.sin(0.1 * k):.6f}\n" for k in range(60)))
    (tmp_path / "third").mkdir()
    runs = {"flag": ["--disturbance", json.dumps(CURRENT)],
            "spec": ["--harbor", str(_harbor_with(tmp_path, CURRENT))],
            "fmu": ["--harbor", str(_harbor_with(tmp_path / "third", _third_party_environment(tmp_path / "third")))],
            "still": []}
    got = {}
    for name, extra in runs.items():
        out = tmp_path / f"{name}.csv"
        assert main(["simulate", "--case", "1", "--actions", str(actions), "--steps", "60", "--out", str(out), *extra]) == 0
        got[name] = (np.genfromtxt(out, delimiter=",", names=True), json.loads(out.with_suffix(".json").read_text()))
    for name in ("spec", "fmu"):
        for column in STATE_NAMES:
            assert np.allclose(got[name][0][column], got["flag"][0][column], rtol=0, atol=1e-9), (name, column)
    assert abs(got["flag"][0]["Y"][-1] - got["still"][0]["Y"][-1]) > 0.5  # the current moved it
    assert got["flag"][1]["disturbance"]["current_speed"] == 0.04
    assert got["fmu"][1]["disturbance"]["parameters"]["Vx"] == pytest.approx(0.04 * math.cos(math.radians(135)))
    assert "disturbance" not in got["still"][1]


def test_the_env_steps_a_disturbance_fmu_named_by_the_harbour(tmp_path: Path) -> None:
    from rlfd.envs.berthing import BerthingEnv

    (tmp_path / "third").mkdir()
    harbors = {"spec": _harbor_with(tmp_path, CURRENT),
               "fmu": _harbor_with(tmp_path / "third", _third_party_environment(tmp_path / "third"))}
    observations = {}
    for name, harbor in harbors.items():
        env = BerthingEnv(case=1, harbor=harbor, backend="twin")
        obs, _ = env.reset(seed=3)
        trace = [obs]
        for k in range(40):
            obs, *_ = env.step(np.array([0.5, 0.3 * math.sin(0.1 * k)]))
            trace.append(obs)
        observations[name] = np.array(trace)
        env.close()
    assert np.allclose(observations["spec"], observations["fmu"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("environment, says", [
    ({"fmu": "missing.fmu"}, "missing.fmu: no such file"),
    ({"fmu": "constant_current.fmu", "colour": 1}, "colour: unknown key next to fmu"),
    ({"fmu": "constant_current.fmu"}, "no Real outputs tau_d_u, tau_d_v, tau_d_r"),
    ({"fmu": "constant_current.fmu", "outputs": {"tau_d_x": "Fx"}}, "outputs.tau_d_x: not a disturbance input"),
    ({"fmu": "constant_current.fmu", "outputs": {"tau_d_u": "Fx", "tau_d_v": "Fy", "tau_d_r": "Mz"},
      "parameters": {"Vz": 1.0}}, "parameters.Vz: no such parameter (it has: Vx, Vy"),
    ({"fmu": "constant_current.fmu", "parameters": {"Vx": "fast"}}, "parameters.Vx: must be a finite number"),
])
def test_a_bad_environment_fmu_is_one_line_naming_the_key(tmp_path: Path, environment: dict, says: str) -> None:
    from fmu.errors import UserError
    from fmu.harbor.harbor import load_harbor

    _third_party_fmu(tmp_path)
    with pytest.raises(UserError) as err:
        load_harbor(_harbor_with(tmp_path, environment))
    assert says in str(err.value) and "harbor.json: environment" in str(err.value) and "\n" not in str(err.value)
