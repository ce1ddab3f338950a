"""NMPC among obstacles (docs/nmpc.md, "Obstacles"): the slip's piers and moored ship are constraints, and
the distance cost aims at the next waypoint of the shortest route round them, so NMPC berths in the slip
from every start case, where the plain local plan stops behind the north pier; the paper harbour's plans
are unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fmu.harbor.harbor import resolve_harbor
from fmu.trajectory import read_trajectory
from rlfd.cli import main
from fmu.harbor.geometry import is_convex
from rlfd.mpbe.nmpc_harbour import BOX_MARGIN, Route, harbour_boxes, harbour_obstacles, wall_clearances
from rlfd.task import task_from_harbor

pytest.importorskip("casadi")


def _route() -> Route:
    harbor = resolve_harbor("slip")
    return Route(harbor, np.asarray(task_from_harbor(harbor).target)[3:5], harbour_boxes(harbor)[1])


def test_the_route_goes_round_the_pier_and_then_straight_to_the_berth() -> None:
    route = _route()
    target = route.nodes[0]
    behind = route.waypoint(np.array([0.8, 4.4]))  # north of the north pier, where a local plan stops
    assert not np.allclose(behind, target) and behind[0] > 1.0  # round the moored ship, east first
    at_mouth = route.waypoint(np.array([10.0, 5.5]))  # case 1: to the slip's mouth, beyond the pier heads (x = 3.5)
    assert at_mouth[0] > 3.5 + 0.5 and 1.8 + 0.5 < at_mouth[1] < 3.2 - 0.5
    np.testing.assert_array_equal(route.waypoint(np.array([5.0, 2.5])), target)  # in sight: the berth itself
    assert not route.visible(np.array([0.8, 4.4]), target)
    assert np.all(np.isfinite(route.cost))


@pytest.fixture(scope="module")
def slip_case1(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("slip") / "case1.csv"
    assert main(["nmpc", "--harbor", "slip", "--case", "1", "--max-iter", "10", "--out", str(out)]) == 0
    return {"outcome": json.loads(out.with_suffix(".json").read_text())["outcome"], "rows": read_trajectory(out).columns}


def test_nmpc_berths_in_the_slip_from_case_1(slip_case1: dict) -> None:
    outcome = slip_case1["outcome"]
    assert outcome["success"] and outcome["final_position_error"] < 0.05, outcome


def test_in_the_slip_the_hull_never_touches_and_the_bow_keeps_its_distance(slip_case1: dict) -> None:
    harbor = resolve_harbor("slip")
    rows = slip_case1["rows"]
    assert not np.asarray(rows["contact"]).any()
    bow = np.column_stack([np.asarray(rows["X"]), np.asarray(rows["Y"])])
    assert not harbor.boundary_violation(bow).any()
    assert harbor.reference_clearance(bow).min() >= harbor.redundancy_distance


def test_a_harbour_nmpc_cannot_plan_in_is_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    data = json.loads((Path(__file__).resolve().parent.parent / "examples" / "harbors" / "slip.json").read_text())
    data["obstacles"][2]["polygon"] = [[0.6, 3.6], [1.5, 3.6], [1.5, 4.4], [1.2, 4.4], [1.2, 3.9], [0.6, 3.9]]  # an L
    harbour = tmp_path / "l_shaped.json"
    harbour.write_text(json.dumps(data))
    assert not is_convex(np.asarray(data["obstacles"][2]["polygon"]))
    assert main(["nmpc", "--harbor", str(harbour), "--case", "1", "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not convex" in err[0] and "moored_north" in err[0]


def _bow_clearances(harbor, points: np.ndarray) -> np.ndarray:
    """NMPC's bow constraints beyond the obstacles (>= 0 held) at bow positions ``points`` (N, 2)."""
    import casadi as ca

    planes, vertices = harbour_obstacles(harbor)
    s = ca.SX.sym("s", 6)
    from rlfd.mpbe.nmpc_harbour import _outside

    f = ca.Function("f", [s], [ca.vertcat(*[_outside(ca, s[3], s[4], p) - harbor.redundancy_distance - BOX_MARGIN
                                            for p in planes])])
    return np.array([np.asarray(f([0, 0, 0, x, y, 0])).ravel() for x, y in points])


def test_the_bow_constraint_never_allows_less_than_the_rule() -> None:
    """Wherever NMPC's bow constraints hold, the redundancy rule holds (the smoothing's excess is taken off):
    on a grid round the slip's obstacles, and at the corner where it once did not (1.6122, 4.3753: the
    constraint held at a clearance of 0.488 m)."""
    harbor = resolve_harbor("slip")
    xs, ys = np.meshgrid(np.linspace(0.52, 5.0, 97), np.linspace(0.52, 6.48, 127))  # inside the box (the water's rule)
    points = np.column_stack([xs.ravel(), ys.ravel()])
    held = (_bow_clearances(harbor, points) >= 0).all(1)
    assert held.sum() > 1000
    clearance = harbor.reference_clearance(points[held])
    assert clearance.min() >= harbor.redundancy_distance
    assert not (_bow_clearances(harbor, np.array([[1.6122, 4.3753]])) >= 0).all()


def test_the_constraint_stays_finite_far_from_an_obstacle() -> None:
    harbor = resolve_harbor("slip")
    far = _bow_clearances(harbor, np.array([[100.0, 100.0], [-60.0, 3.0]]))
    assert np.isfinite(far).all() and (far > 50).all()


def test_from_beside_a_pier_head_the_route_still_leads_round_it() -> None:
    """A bow the plan holds legally beside the north pier's head (3.98, 4.08) once got the berth behind the pier
    as its waypoint: the sight lines are blocked by obstacles grown by less than the rule now."""
    route = _route()
    assert not np.allclose(route.waypoint(np.array([3.98, 4.08])), route.nodes[0])


def test_the_hull_corners_keep_out_of_the_obstacles_too() -> None:
    """The hull's constraints (every corner outside every obstacle, every obstacle corner outside the hull)
    are in the plan: a pose with the stern on the pier breaks one."""
    import casadi as ca

    from fmu.vessel import PAPER_HULL

    harbor = resolve_harbor("slip")
    water, box = harbour_boxes(harbor)
    planes, vertices = harbour_obstacles(harbor)
    s = ca.SX.sym("s", 6)
    f = ca.Function("f", [s], [ca.vertcat(*wall_clearances(ca, s, PAPER_HULL, water, box, planes,
                                                            harbor.redundancy_distance, vertices))])
    clear = np.asarray(f([0, 0, 0, 6.0, 2.5, np.pi])).ravel()
    on_pier = np.asarray(f([0, 0, 0, 3.2, 2.68, -np.pi / 2])).ravel()  # bow south in the slip, stern 0.08 m into pier_north
    assert (clear >= 0).all() and (on_pier < 0).sum() >= 2  # the stern's two corners (and the bow's margin)
