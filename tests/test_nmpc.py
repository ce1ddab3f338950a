"""The NMPC baseline (docs/nmpc.md): ``berth nmpc`` berths from case 1 with the constraints held at
every step, and says in one line what is missing when casadi is not installed."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from fmu.harbor.harbor import paper_harbor
from fmu.task import redundancy_bounds
from fmu.trajectory import read_trajectory
from rlfd.cli import main
from rlfd.mpbe.nmpc import YAW_MARGIN, off_model_hull


@pytest.fixture(scope="module")
def case1(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    out = tmp_path_factory.mktemp("nmpc") / "case1.csv"
    return out, main(["nmpc", "--case", "1", "--out", str(out)])


def test_nmpc_berths_from_case_1_within_the_limits(case1: tuple[Path, int], capsys: pytest.CaptureFixture) -> None:
    out, status = case1
    assert status == 0
    outcome = json.loads(out.with_suffix(".json").read_text())["outcome"]
    assert outcome["success"] and outcome["berthed"] and outcome["terminated_reason"] == "truncated"
    assert outcome["final_position_error"] < 0.01
    assert outcome["solves"] == outcome["steps"] + 1 and outcome["solve_ms_median"] > 0  # one solve per step (and t_T)


def test_the_constraints_hold_at_every_step(case1: tuple[Path, int]) -> None:
    out, _ = case1
    rows = read_trajectory(out).columns
    r = np.asarray(rows["r"])
    assert np.all(np.abs(r) <= math.radians(5.0) - YAW_MARGIN + 1e-6)  # the limit, with the plan's margin
    x_min, x_max, y_min, y_max = redundancy_bounds(paper_harbor())
    x, y = np.asarray(rows["X"]), np.asarray(rows["Y"])
    assert np.all((x >= x_min) & (x <= x_max) & (y >= y_min) & (y <= y_max))  # the redundancy region
    assert np.all(np.abs(np.asarray(rows["u"])) <= 1.0) and not np.asarray(rows["contact"]).any()
    assert np.all(np.abs(np.asarray(rows["tau_u"])) <= 1.0) and np.all(np.abs(np.asarray(rows["tau_r"])) <= 1.0)


def test_without_casadi_it_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    monkeypatch.setitem(sys.modules, "casadi", None)  # import casadi raises ImportError
    assert main(["nmpc", "--case", "1", "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install" in err[0] and "casadi" in err[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, says", [
    (["--harbor", "examples/harbors/quay_moored.json"], "axis-aligned rectangle"),
    (["--hull-error", "nan"], "--hull-error"),
    (["--hull-error", "0.9"], "--hull-error"),
    (["--horizon", "1"], "--horizon"),
    (["--max-iter", "0"], "--max-iter"),
])
def test_what_it_cannot_plan_is_refused_in_one_line(argv: list[str], says: str, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    root = Path(__file__).resolve().parent.parent
    argv = [str(root / a) if a.endswith(".json") else a for a in argv]
    try:
        status = main(["nmpc", "--case", "1", *argv, "--out", str(tmp_path / "o.csv")])
    except SystemExit as stop:  # a flag's type refuses it (fmu.parsing.float_flag): argparse's one line
        status = stop.code
    assert status == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0]
    assert list(tmp_path.iterdir()) == []


def test_the_off_model_hull_moves_masses_and_damping_apart() -> None:
    hull = off_model_hull(0.1)
    assert math.isclose(hull.m11, 19.0 * 1.1) and math.isclose(hull.d33, 1.0 * 0.9)


def test_the_nmpc_expert_labels_with_the_nmpc_baseline() -> None:
    """MPBE's nmpc optimiser: its label is the NMPC's first action from the state (with the governor's cap)."""
    from fmu.vessel import START_CASES
    from rlfd.algos import make_learner
    from rlfd.config import make_config
    from rlfd.mpbe.dynamics import KnownModel
    from rlfd.mpbe.mpbe import harbor_rule
    from rlfd.task import BerthTask

    harbor = paper_harbor()
    cfg = make_config("sgac", model="known", mpbe_optimizer="nmpc", nmpc_horizon=20)
    learner = make_learner(cfg, BerthTask(), harbor_rule(harbor), KnownModel(), harbor)
    state = np.asarray(START_CASES[3], dtype=float)
    label = learner.expert(state, np.zeros(2))
    from dataclasses import replace

    from rlfd.mpbe.nmpc import NMPC, harbour_boxes

    limits = replace(BerthTask().limits, yaw_rate=cfg.governor_margin * BerthTask().limits.yaw_rate + YAW_MARGIN)
    reference = NMPC(BerthTask(), *harbour_boxes(harbor), horizon=20, limits=limits).act(state, np.zeros(2))
    np.testing.assert_allclose(label, reference, atol=1e-9)
    assert learner.mpbe.nmpc._warm is not None
    learner.end_episode()
    assert learner.mpbe.nmpc._warm is None  # an episode's end forgets the plan
    with pytest.raises(Exception, match="model = known"):
        make_config("sgac", mpbe_optimizer="nmpc")


def test_the_iteration_cap_reaches_ipopt() -> None:
    """``nmpc_max_iter`` (berth nmpc --max-iter) caps IPOPT: one iteration from a cold start cannot converge,
    and the label is that capped solve's first action, not the converged one."""
    from fmu.vessel import START_CASES
    from rlfd.algos import make_learner
    from rlfd.config import make_config
    from rlfd.mpbe.dynamics import KnownModel
    from rlfd.mpbe.mpbe import harbor_rule
    from rlfd.task import BerthTask

    harbor = paper_harbor()
    state = np.asarray(START_CASES[1], dtype=float)
    labels = {}
    for cap in (1, 200):
        cfg = make_config("sgac", model="known", mpbe_optimizer="nmpc", nmpc_horizon=20, nmpc_max_iter=cap)
        learner = make_learner(cfg, BerthTask(), harbor_rule(harbor), KnownModel(), harbor)
        labels[cap] = learner.expert(state, np.zeros(2))
        assert (learner.mpbe.nmpc.record.failures == 1) == (cap == 1)
    assert not np.allclose(labels[1], labels[200], atol=1e-3)
    with pytest.raises(Exception, match="nmpc_max_iter"):
        make_config("sgac", model="known", mpbe_optimizer="nmpc", nmpc_max_iter=0)


@pytest.mark.parametrize("start", [
    "2.810,0.963,97.51",  # the stern's corner swung into the south wall (contact) under the soft stern constraint
    "1.506,1.642,281.71",  # the bow dipped over the redundancy line beside the berth (boundary)
])
def test_the_whole_hull_stays_in_the_water_from_near_the_walls(start: str, tmp_path: Path) -> None:
    """Poses of the held-out harbour-wide set (docs/harbour-wide.md) that failed with soft walls: every corner
    of the contact hull in the water and the bow in the redundancy box at every step, and it berths."""
    from fmu.vessel import PAPER_HULL

    out = tmp_path / "pose.csv"
    assert main(["nmpc", "--start", start, "--out", str(out)]) == 0
    sidecar = json.loads(out.with_suffix(".json").read_text())
    assert sidecar["outcome"]["success"] and sidecar["case"] is None  # a start pose, no case (berth plot files it so)
    rows = read_trajectory(out).columns
    x, y, psi = (np.asarray(rows[n]) for n in ("X", "Y", "psi"))
    x_min, x_max, y_min, y_max = redundancy_bounds(paper_harbor())
    assert np.all((x >= x_min) & (x <= x_max) & (y >= y_min) & (y <= y_max)) and not np.asarray(rows["contact"]).any()
    for px, py in PAPER_HULL.polygon():
        cx, cy = x + np.cos(psi) * px - np.sin(psi) * py, y + np.sin(psi) * px + np.cos(psi) * py
        assert np.all((cx > 0.0) & (cx < 10.0) & (cy > 0.0) & (cy < 6.0))  # the paper harbour's water


def test_held_wall_constraints_keep_the_hull_clear_of_the_water_edge() -> None:
    """rlfd.mpbe.nmpc.wall_clearances all >= 0 at a pose means the harbour layer sees the hull at least
    HULL_MARGIN from every wall and the bow inside the redundancy box (the pruned corners are implied)."""
    import casadi as ca

    from fmu.harbor.collision import HarborLayer
    from fmu.vessel import PAPER_HULL
    from rlfd.mpbe.nmpc import HULL_MARGIN, harbour_boxes, wall_clearances

    harbor = paper_harbor()
    water, box = harbour_boxes(harbor)
    layer = HarborLayer(harbor, PAPER_HULL)
    rng = np.random.default_rng(0)
    held = 0
    for x, y, psi in zip(rng.uniform(0.4, 9.6, 400), rng.uniform(0.4, 5.6, 400), rng.uniform(0, 2 * math.pi, 400)):
        state = ca.DM([0.0, 0.0, 0.0, x, y, psi])
        if float(ca.mmin(ca.vertcat(*wall_clearances(ca, state, PAPER_HULL, water, box)))) >= 0.0:
            held += 1
            check = layer.check(x, y, psi)
            assert not check.contact and not check.boundary_violation and check.clearance >= HULL_MARGIN - 1e-9
    assert held > 100


def test_ctrl_c_during_a_solve_stops_it() -> None:
    """CasADi catches a KeyboardInterrupt inside IPOPT, warns and returns the iterate, so `berth nmpc` went on
    through Ctrl-C and SIGTERM (a kill ended it): a solve that a stop interrupted raises KeyboardInterrupt."""
    import os
    import signal
    import threading
    import time

    from fmu.vessel import START_CASES
    from rlfd.mpbe.nmpc import NMPC, harbour_boxes
    from rlfd.task import task_from_harbor

    harbor = paper_harbor()
    nmpc = NMPC(task_from_harbor(harbor), *harbour_boxes(harbor), horizon=60, max_iter=500)
    state = np.asarray(START_CASES[1], dtype=float)
    threading.Timer(0.05, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
    end = time.monotonic() + 5.0
    with pytest.raises(KeyboardInterrupt):
        while time.monotonic() < end:  # the solves fill the time: the signal lands in one of them
            nmpc.reset()
            nmpc.act(state, np.zeros(2))
