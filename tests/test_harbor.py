"""Harbor files: loading, round trip, the paper harbor, the redundancy rule and every validation error."""

from __future__ import annotations

import copy
import re
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fmu.errors import UserError
from fmu.harbor.harbor import Harbor, load_harbor, paper_harbor, resolve_harbor, resolve_start
from fmu.vessel import START_CASES, TARGET_STATE

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples" / "harbors"  # the repository's, not in the wheel
EXAMPLES = sorted(EXAMPLES_DIR.glob("*.json"))
SLIP = json.loads((EXAMPLES_DIR / "slip.json").read_text())


def test_at_least_three_layouts_ship() -> None:
    names = {p.stem for p in EXAMPLES}
    assert {"paper", "slip", "quay_moored"} <= names


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_example_loads_and_round_trips(path: Path) -> None:
    harbor = load_harbor(path)
    assert harbor.to_dict() == json.loads(path.read_text())
    again = Harbor.from_dict(json.loads(json.dumps(harbor.to_dict())), source="again")
    assert again == harbor
    assert 1 <= len(harbor.starts) <= 3
    for case in harbor.starts:
        state = harbor.start_state(case)
        assert state.shape == (6,) and not state[:3].any()


def test_paper_json_is_the_paper_harbor() -> None:
    paper = paper_harbor()
    assert load_harbor(EXAMPLES_DIR / "paper.json") == paper
    assert paper.obstacles == ()
    assert paper.redundancy_distance == 0.5
    assert paper.target_state() == TARGET_STATE
    assert np.allclose(paper.zone.polygon().min(0), [0.15, 0.75]) and np.allclose(paper.zone.polygon().max(0), [1.15, 1.25])
    for case, state in START_CASES.items():
        assert tuple(paper.start_state(case)) == state


def test_one_harbour_by_two_names_is_the_same_setting(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """What a resume or a fork compares (TrainConfig.differing): the file a setting resolves to, None being the
    shipped paper.json (which holds the paper's harbour, as the default does); another file is another harbour."""
    from fmu.harbor.harbor import SHIPPED, same_harbor

    paper = SHIPPED / "paper.json"
    assert load_harbor(paper) == paper_harbor()
    (tmp_path / "copy.json").write_bytes(paper.read_bytes())
    (tmp_path / "link.json").symlink_to(paper)
    monkeypatch.chdir(SHIPPED)
    same = [(None, "paper"), (None, str(paper)), ("paper", "paper.json"), (None, str(tmp_path / "link.json")),
            ("slip", str(SHIPPED / "slip.json")), ("nowhere.json", "nowhere.json")]
    other = [(None, "slip"), (None, str(tmp_path / "copy.json")), (None, "nowhere.json"), ("nowhere.json", "elsewhere.json")]
    for a, b in same + other:
        assert same_harbor(a, b) == same_harbor(b, a) == ((a, b) in same), (a, b)


def test_berth_task_fields_build_a_task() -> None:
    from rlfd.task import BerthTask

    task = BerthTask(**load_harbor(EXAMPLES_DIR / "slip.json").berth_task_fields())
    assert task.target[3:5] == (0.7, 2.5) and task.target[5] == math.pi
    assert task.zone_center == (0.7, 2.5) and task.zone_length == 1.0 and task.zone_width == 0.5


def test_paper_redundancy_rule_is_the_rectangle() -> None:
    rng = np.random.default_rng(0)
    edges = np.array([0.0, 0.5, 9.5, 10.0, 5.5, 6.0, 0.5 - 1e-12, 9.5 + 1e-12, 5.5 + 1e-12])
    pts = np.concatenate([
        rng.uniform(-1.0, 11.0, (4000, 2)),
        np.stack(np.meshgrid(edges, rng.uniform(-1, 7, 9)), -1).reshape(-1, 2),
        np.stack(np.meshgrid(rng.uniform(-1, 11, 9), edges), -1).reshape(-1, 2),
    ])
    X, Y = pts[:, 0], pts[:, 1]
    expected = (X < 0.5) | (X > 9.5) | (Y < 0.5) | (Y > 5.5)
    assert np.array_equal(paper_harbor().boundary_violation(pts), expected)
    clearance = paper_harbor().reference_clearance(pts)
    inside = (X > 0) & (X < 10) & (Y > 0) & (Y < 6)
    assert np.allclose(clearance[inside], np.minimum.reduce([X, 10 - X, Y, 6 - Y])[inside], atol=1e-12)
    assert np.all(clearance[~inside] <= 1e-12)  # on the boundary: 0 up to rounding


def test_reference_clearance_is_negative_inside_an_obstacle() -> None:
    slip = load_harbor(EXAMPLES_DIR / "slip.json")
    c = slip.reference_clearance(np.array([[1.0, 1.6], [1.0, 2.5], [4.0, 1.6]]))
    assert c[0] == pytest.approx(-0.2) and c[1] == pytest.approx(0.7) and c[2] == pytest.approx(0.5)


def test_resolve_harbor_and_start() -> None:
    assert resolve_harbor(None) == paper_harbor()
    harbor, state = resolve_start(EXAMPLES_DIR / "slip.json", 3)
    assert harbor.name == "slip" and state.tolist() == [0, 0, 0, 9.0, 3.5, math.pi / 2]


def test_unknown_case_lists_the_available_ones() -> None:
    with pytest.raises(UserError, match=r"^case 4: .*'slip'.* no start case 4; available: 1, 2, 3$") as caught:
        resolve_start(EXAMPLES_DIR / "slip.json", 4)
    assert caught.value.field == "case"  # the CLI prints it as --case: case 4: ...


def test_missing_file() -> None:
    with pytest.raises(UserError, match="no such harbor file"):
        load_harbor("/nonexistent/harbor.json")


def test_not_json(tmp_path: Path) -> None:
    path = tmp_path / "slip.json"
    path.write_text("{ not json")
    with pytest.raises(UserError, match=r"^slip\.json: not JSON \(line 1"):
        load_harbor(path)


def test_accepts_closed_ring_and_clockwise_order(tmp_path: Path) -> None:
    d = copy.deepcopy(SLIP)
    d["water"] = d["water"][::-1] + [d["water"][-1]]
    harbor = _load(tmp_path, d)
    assert len(harbor.water) == 4


def test_touching_obstacles_are_allowed() -> None:
    # slip.json's moored ship lies against pier_north, and both piers touch the shore
    assert len(load_harbor(EXAMPLES_DIR / "slip.json").obstacles) == 3


def _set(path: tuple, value: object):
    def mutate(d: dict) -> None:
        target = d
        for key in path[:-1]:
            target = target[key]
        if value is _DELETE:
            del target[path[-1]]
        else:
            target[path[-1]] = value

    return mutate


_DELETE = object()
_BOWTIE = [[0, 3.2], [3.5, 3.6], [3.5, 3.2], [0, 3.7]]

BAD = {
    "wrong_format": (_set(("format",), "geojson"), r"format: must be 'usv-berthing-harbor'"),
    "wrong_version": (_set(("version",), 4), r"version: must be one of 1, 2, 3, got 4"),
    "limits_in_version_1": (_set(("version",), 1), r"limits: needs version 2"),
    "limit_not_positive": (_set(("limits", "yaw_rate_deg_s"), 0), r"limits.yaw_rate_deg_s: must be > 0"),
    "limit_beyond_the_guard": (_set(("limits", "surge_speed"), 50), r"limits.surge_speed: 50 is beyond the limit of 10"),
    "limit_unknown_key": (_set(("limits", "heave"), 1), r"limits: unknown key .heave."),
    "wrong_units": (_set(("units",), "ft, deg"), r"units: must be 'm, deg'"),
    "missing_key": (_set(("water",), _DELETE), r"harbor: missing key 'water'"),
    "unknown_key": (_set(("obstacle",), []), r"harbor: unknown key 'obstacle'"),
    "wrong_type": (_set(("redundancy_distance",), "0.5"), r"redundancy_distance: must be a finite number"),
    "negative_delta": (_set(("redundancy_distance",), -1), r"redundancy_distance: must be >= 0"),
    "name_not_string": (_set(("name",), 3), r"name: must be a string"),
    "polygon_not_pairs": (_set(("water",), [[0, 0], [1, 0, 2], [1, 1]]), r"water: polygon must be a list of \[x, y\] number pairs"),
    "too_few_vertices": (_set(("obstacles", 0, "polygon"), [[0, 1.4], [3.5, 1.4]]), r"obstacles\[0\] 'pier_south': polygon needs at least 3 vertices, got 2"),
    "non_finite": (_set(("water",), [[0, 0], [12, 0], [12, float("nan")], [0, 7]]), r"NaN is not allowed"),
    "zero_area": (_set(("obstacles", 0, "polygon"), [[0, 1.4], [1, 1.4], [2, 1.4]]), r"obstacles\[0\] 'pier_south': polygon has zero area"),
    "repeated_vertex": (_set(("obstacles", 0, "polygon"), [[0, 1.4], [3.5, 1.4], [3.5, 1.4], [0, 1.8]]), r"polygon repeats vertex"),
    "obstacle_self_intersects": (_set(("obstacles", 1, "polygon"), _BOWTIE), r"obstacles\[1\] 'pier_north': polygon intersects itself"),
    "water_self_intersects": (_set(("water",), [[0, 0], [12, 7], [12, 0], [0, 6]]), r"water: polygon intersects itself"),
    "unknown_kind": (_set(("obstacles", 0, "kind"), "jetty"), r"obstacles\[0\] 'pier_south': kind must be one of"),
    "duplicate_name": (_set(("obstacles", 1, "name"), "pier_south"), r"obstacles\[1\] 'pier_south': name is used twice"),
    "reserved_name": (_set(("obstacles", 1, "name"), "water boundary"), r"name 'water boundary' is reserved"),
    "obstacle_crosses_water_boundary": (_set(("obstacles", 0, "polygon"), [[-1, 1.4], [3.5, 1.4], [3.5, 1.8], [-1, 1.8]]), r"obstacles\[0\] 'pier_south': is not inside the water area"),
    "obstacle_outside_water": (_set(("obstacles", 0, "polygon"), [[20, 1], [21, 1], [21, 2]]), r"obstacles\[0\] 'pier_south': is not inside the water area"),
    "obstacles_overlap": (_set(("obstacles", 2, "polygon"), [[0.6, 3.5], [1.5, 3.5], [1.5, 3.9], [0.6, 3.9]]), r"obstacles\[2\] 'moored_north': overlaps obstacles\[1\] 'pier_north'"),
    "target_outside_water": (_set(("berth", "target"), {"X": -1.0, "Y": 2.5, "psi_deg": 180}), r"berth\.target: reference point \(-1\.0, 2\.5\) is outside the water"),
    "target_in_obstacle": (_set(("berth", "target"), {"X": 1.0, "Y": 1.6, "psi_deg": 180}), r"berth\.target: .* inside an obstacle"),
    "target_too_close": (_set(("berth", "target"), {"X": 0.7, "Y": 2.2, "psi_deg": 180}), r"berth\.target: .* 0\.4 m from the nearest wall, closer than redundancy_distance 0\.5"),
    "target_hull_blocked": (_set(("berth", "target"), {"X": 1.0, "Y": 4.45, "psi_deg": 90}), r"berth\.target: the hull overlaps obstacles\[2\] 'moored_north' at this pose"),
    "zone_outside_water": (_set(("berth", "zone", "center"), [0.2, 2.5]), r"berth\.zone: is not inside the water area"),
    "zone_overlaps_obstacle": (_set(("berth", "zone", "width"), 1.6), r"berth\.zone: overlaps obstacles\[0\] 'pier_south'"),
    "zone_non_positive": (_set(("berth", "zone", "length"), 0), r"berth\.zone\.length: must be > 0"),
    "start_hull_overlaps_obstacle": (_set(("starts", "1"), {"X": 4.05, "Y": 1.6, "psi_deg": 0}), r"starts\['1'\]: the hull overlaps obstacles\[0\] 'pier_south' at this pose"),
    "start_hull_leaves_water": (_set(("starts", "1"), {"X": 0.55, "Y": 5.0, "psi_deg": 0}), r"starts\['1'\]: the hull leaves the water area at this pose"),
    "start_violates_redundancy": (_set(("starts", "2"), {"X": 10.0, "Y": 0.3, "psi_deg": 180}), r"starts\['2'\]: reference point .* closer than redundancy_distance"),
    "start_bad_key": (_set(("starts", "first"), {"X": 10.0, "Y": 5.5, "psi_deg": 180}), r"starts\['first'\]: keys must be case numbers"),
    "start_missing_psi": (_set(("starts", "1"), {"X": 10.0, "Y": 5.5}), r"starts\['1'\]: missing key 'psi_deg'"),
    "no_starts": (_set(("starts",), {}), r"starts: needs at least one start pose"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_harbor_file(tmp_path: Path, case: str) -> None:
    mutate, message = BAD[case]
    d = copy.deepcopy(SLIP)
    mutate(d)
    with pytest.raises(UserError) as info:
        _load(tmp_path, d)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith("slip.json: ")
    assert re.search(message, text), text


def _load(tmp_path: Path, d: dict) -> Harbor:
    path = tmp_path / "slip.json"
    path.write_text(json.dumps(d))
    return load_harbor(path)


def test_version_1_files_still_read_with_the_default_limits(tmp_path: Path) -> None:
    data = json.loads((EXAMPLES_DIR / "slip.json").read_text())
    data["version"] = 1
    del data["limits"], data["approach"]
    path = tmp_path / "old.json"
    path.write_text(json.dumps(data))
    harbor = load_harbor(path)
    assert harbor.limits == load_harbor(EXAMPLES_DIR / "slip.json").limits
    assert harbor.to_dict()["version"] == 2  # written back in the lowest version that holds it (3 with an approach)


def test_a_harbor_may_set_its_own_limits(tmp_path: Path) -> None:
    data = json.loads((EXAMPLES_DIR / "paper.json").read_text())
    data["limits"] = {"yaw_rate_deg_s": 8.0}
    path = tmp_path / "h.json"
    path.write_text(json.dumps(data))
    harbor = load_harbor(path)
    assert harbor.limits.yaw_rate == pytest.approx(math.radians(8.0)) and harbor.limits.surge == 1.0
    from fmu.task import task_from_harbor

    assert task_from_harbor(harbor).limits == harbor.limits


def test_a_harbor_may_name_its_current_and_wind(tmp_path: Path) -> None:
    from rlfd.envs import BerthingEnv

    data = json.loads((EXAMPLES_DIR / "paper.json").read_text())
    data["environment"] = {"current": {"speed": 0.02, "direction_deg": 90}}
    path = tmp_path / "h.json"
    path.write_text(json.dumps(data))
    harbor = load_harbor(path)
    assert harbor.environment.to_dict() == {"current": {"speed": 0.02, "direction_deg": 90.0}}
    assert load_harbor(path) == harbor and "environment" in harbor.to_dict()
    env = BerthingEnv(case=1, harbor=harbor, backend="twin")  # the env takes the harbor's
    env.reset(seed=0)
    assert env._weather.env.current_speed == 0.02
    data["environment"] = {"current": {"knots": 1}}
    path.write_text(json.dumps(data))
    with pytest.raises(UserError, match=r"^h.json: environment: current.knots: unknown key"):
        load_harbor(path)
