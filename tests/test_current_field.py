"""A current that varies in space (docs/cosimulation.md, "A current field"): a grid of earth-frame
velocities, bilinear, sampled at the hull's centre, the same in numpy and in the environment FMU it
is compiled into; bad field files are one-line errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fmu.environment.environment import CurrentField, Environment, current_force, disturbance, hull_centre, read_current_field
from fmu.errors import UserError
from fmu.environment.model import build_environment_fmu
from fmu.fmi.runtime import FMUInstance
from fmu.vessel import DISTURBANCE_NAMES, PAPER_VESSEL
from rlfd.cli import main


def linear_field(a: float = 0.004, b: float = -0.003, c: float = 0.01) -> CurrentField:
    """vx = a x + c, vy = b y on an 11 x 7 grid over the paper harbor: bilinear reproduces it exactly."""
    xs, ys = np.arange(11.0), np.arange(7.0)
    return CurrentField(0.0, 0.0, 1.0, 1.0, tuple(tuple(a * x + c for x in xs) for _ in ys),
                        tuple(tuple(b * y for _ in xs) for y in ys))


def tidal_field() -> CurrentField:
    rng = np.random.default_rng(3)
    return CurrentField(-1.0, -0.5, 1.5, 1.25, tuple(map(tuple, rng.uniform(-0.05, 0.05, (6, 9)))),
                        tuple(map(tuple, rng.uniform(-0.05, 0.05, (6, 9)))))


@pytest.fixture(scope="module")
def field_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_environment_fmu(tmp_path_factory.mktemp("field"), use_cache=False, current_field=tidal_field())


def test_bilinear_is_exact_on_a_linear_field_and_clamped_beyond_the_grid() -> None:
    field = linear_field()
    for x, y in ((0.3, 0.2), (4.5, 3.25), (9.99, 5.5), (7.0, 2.0)):
        assert field.at(x, y) == pytest.approx((0.004 * x + 0.01, -0.003 * y), abs=1e-15)
    assert field.at(-5.0, 20.0) == pytest.approx(field.at(0.0, 6.0), abs=0)
    assert field.at(30.0, -1.0) == pytest.approx(field.at(10.0, 0.0), abs=0)


def test_a_non_finite_position_has_no_current() -> None:
    """Found by the FMI fuzzer (scripts/fuzz_fmi.py, a deserialised state with a NaN position): the C
    cast the NaN grid coordinate to an int index. fmi2SetReal refuses non-finite inputs; the fuzzer's
    random sequences cover the FMU's side (tests/test_fuzz_fmi.py)."""
    assert all(math.isnan(v) for v in tidal_field().at(math.nan, 1.0))
    assert tidal_field().at(math.inf, -math.inf) == tidal_field().at(1e9, -1e9)  # infinities clamp to the edges


def test_the_field_is_sampled_at_the_hull_centre_not_the_bow() -> None:
    state = np.array([0.0, 0.0, 0.0, 5.0, 3.0, math.pi / 2])  # bow at (5, 3) heading +Y: centre at (5, 2.7)
    assert hull_centre(state, 0.6) == pytest.approx((5.0, 2.7))
    env = Environment(current_field=linear_field())
    assert env.current_velocity(state) == pytest.approx(linear_field().at(5.0, 2.7))


def test_a_field_adds_to_the_uniform_current_and_none_changes_nothing() -> None:
    state = np.array([0.1, 0.02, 0.01, 4.0, 2.0, 0.7])
    zero = CurrentField(0.0, 0.0, 1.0, 1.0, ((0.0, 0.0), (0.0, 0.0)), ((0.0, 0.0), (0.0, 0.0)))
    uniform = Environment(current_speed=0.03, current_direction=1.0)
    np.testing.assert_array_equal(current_force(state, Environment(current_speed=0.03, current_direction=1.0,
                                                                   current_field=zero)), current_force(state, uniform))
    constant = CurrentField(0.0, 0.0, 1.0, 1.0, ((0.03 * math.cos(1.0),) * 2,) * 2, ((0.03 * math.sin(1.0),) * 2,) * 2)
    np.testing.assert_allclose(current_force(state, Environment(current_field=constant)), current_force(state, uniform),
                               rtol=0, atol=1e-15)


def test_the_field_fmu_equals_numpy_and_declares_the_position_dependence(field_fmu: Path) -> None:
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(field_fmu)) == []
    md = read_model_description(str(field_fmu))
    assert {d.name for d in md.outputs[0].dependencies} == {"u", "v", "r", "X", "Y", "psi"}
    env = Environment(current_speed=0.02, current_direction=0.4, wind_speed=0.8, wind_direction=2.0,
                      current_field=tidal_field())
    instance = FMUInstance(field_fmu, outputs=DISTURBANCE_NAMES)
    instance.setup(0.0, parameters={k: getattr(env, k) for k in ("current_speed", "current_direction", "wind_speed",
                                                                "wind_direction")})
    rng = np.random.default_rng(0)
    spread = []
    for _ in range(300):  # inside, on the edge of and beyond the grid
        state = np.array([*rng.normal(0, 0.2, 3), *rng.uniform(-3, 14, 1), *rng.uniform(-3, 9, 1), rng.uniform(-7, 7)])
        instance.set_inputs(state)
        expected = disturbance(state, env, PAPER_VESSEL)
        np.testing.assert_array_equal(instance.get_outputs(), expected)
        spread.append(expected)
    instance.free()
    assert np.ptp(np.array(spread), axis=0).min() > 1e-3  # the forces do vary over the harbour


def test_zero_thrust_drifts_with_a_constant_field_like_with_a_uniform_current(tmp_path: Path, vessel_fmu_path: Path) -> None:
    from tests.test_environment_fmu import _drift_master

    speed, direction, psi = 0.025, math.radians(120), math.radians(45)
    vx, vy = speed * math.cos(direction), speed * math.sin(direction)
    constant = CurrentField(-50.0, -50.0, 100.0, 100.0, ((vx, vx), (vx, vx)), ((vy, vy), (vy, vy)))
    master = _drift_master(vessel_fmu_path, build_environment_fmu(tmp_path, use_cache=False, current_field=constant))
    u_c, v_c = math.cos(psi) * vx + math.sin(psi) * vy, -math.sin(psi) * vx + math.cos(psi) * vy
    master.initialize(start_values={"vessel": {"u": u_c, "v": v_c, "r": 0.0, "X": 5.0, "Y": 3.0, "psi": psi}})
    master.run(steps=60)
    rec = master.recording
    assert np.allclose(rec["vessel.u"], u_c, atol=1e-9) and np.allclose(rec["vessel.v"], v_c, atol=1e-9)
    assert np.allclose(rec["vessel.r"], 0.0, atol=1e-9)
    assert rec["vessel.X"][-1] == pytest.approx(5.0 + 60 * vx, abs=1e-9)
    assert rec["vessel.Y"][-1] == pytest.approx(3.0 + 60 * vy, abs=1e-9)
    master.close()


@pytest.mark.parametrize("change, words", [
    ({"dx": 0}, "dx: must be > 0"),
    ({"vx": [[0.0, 0.1]]}, "vx: must have 2 to 256 rows"),
    ({"vy": [[0.0, 0.1], [0.2]]}, "vy[1]: has 1 numbers, row 0 has 2"),
    ({"vx": [[0.0, 5.0], [0.0, 0.0]]}, "vx[0][1]: must be a finite speed within 2 m/s"),
    ({"speed": 1}, "speed: unknown key"),
    ({"vy": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]}, "vy: must have the shape of vx"),
])
def test_bad_field_files_are_one_line(tmp_path: Path, capsys, change: dict, words: str) -> None:
    data = {"x0": 0.0, "y0": 0.0, "dx": 1.0, "dy": 1.0, "vx": [[0.0, 0.1], [0.0, 0.1]], "vy": [[0.0, 0.0], [0.1, 0.1]]}
    path = tmp_path / "field.json"
    path.write_text(json.dumps({**data, **change}))
    with pytest.raises(UserError, match=None) as exc:
        read_current_field(path)
    assert words in str(exc.value)
    assert main(["fmu", "build", "--model", "environment", "--current-field", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_berth_fmu_build_compiles_a_field(tmp_path: Path, capsys) -> None:
    path = tmp_path / "field.json"
    path.write_text(json.dumps(tidal_field().to_dict()))
    assert read_current_field(path) == tidal_field()
    assert main(["fmu", "build", "--model", "environment", "--current-field", str(path), "--out", str(tmp_path)]) == 0
    assert Path(capsys.readouterr().out.strip()) == tmp_path / "environment-field.fmu"
    assert main(["fmu", "build", "--current-field", str(path), "--out", str(tmp_path)]) == 2
    assert "--current-field: goes with --model environment" in capsys.readouterr().err
