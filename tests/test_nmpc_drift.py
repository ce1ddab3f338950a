"""NMPC with a drift estimate (docs/nmpc.md, "A drift estimate"): the disturbance that explains the last
step is read as a uniform current, the plan carries it, and so NMPC keeps the yaw-rate limit and berths
under a current that the plain NMPC breaks the limit in."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fmu.environment.environment import Environment, current_force
from fmu.harbor.harbor import paper_harbor
from fmu.limits import disturbance_estimate
from fmu.twin import euler_step
from fmu.vessel import PAPER_VESSEL, START_CASES
from rlfd.cli import main
from rlfd.mpbe.nmpc import current_from_drift

pytest.importorskip("casadi")

CURRENT = '{"current": {"speed": 0.025, "direction_deg": 90}}'  # 10 % of the top speed, across case 1's approach


def test_the_current_read_from_a_drift_is_the_current_that_made_it() -> None:
    """current_from_drift inverts the current's force law: from tau_d of a known current on a moving, turning
    hull it gives back that current's earth-frame velocity, and no yaw moment besides it."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        state = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1), rng.uniform(-0.08, 0.08),
                          rng.uniform(1, 9), rng.uniform(1, 5), rng.uniform(-np.pi, np.pi)])
        speed, direction = rng.uniform(0, 0.1), rng.uniform(-np.pi, np.pi)
        env = Environment(current_speed=speed, current_direction=direction)
        tau = current_force(state, env, PAPER_VESSEL)
        vx, vy, yaw = current_from_drift(tau, state, PAPER_VESSEL)
        np.testing.assert_allclose([vx, vy], [speed * np.cos(direction), speed * np.sin(direction)], atol=1e-12)
        assert abs(yaw) < 1e-12


def test_the_plan_predicts_a_current_step_exactly() -> None:
    """With the drift of the step just made, NMPC's model (eq. 5 plus the current it read) predicts the next
    step under that uniform current as the vessel's own Euler step does: the planned second state equals it."""
    from rlfd.mpbe.nmpc import NMPC, harbour_boxes
    from rlfd.task import BerthTask

    env = Environment(current_speed=0.05, current_direction=np.radians(120))
    s0 = np.array([0.2, 0.02, 0.03, 7.0, 4.0, np.radians(240)])
    a0 = np.array([0.3, -0.2])
    s1 = euler_step(s0, a0, PAPER_VESSEL, current_force(s0, env, PAPER_VESSEL))
    drift = disturbance_estimate(s0, a0, s1, PAPER_VESSEL)
    nmpc = NMPC(BerthTask(), *harbour_boxes(paper_harbor()), horizon=5, estimate_drift=True)
    nmpc.act(s0, np.zeros(2))
    action = nmpc.act(s1, a0)  # estimates the drift from its own last state: s0 -> s1 under a0
    np.testing.assert_allclose(nmpc.drift, drift, atol=1e-12)
    ns = 6 * (5 + 1)
    planned = nmpc._warm["x"][:ns].reshape(6, 6)  # S[:, k], k = 0..5
    s2 = euler_step(s1, action, PAPER_VESSEL, current_force(s1, env, PAPER_VESSEL))
    np.testing.assert_allclose(planned[1], s2, atol=1e-7)

    # an env's observed drift (float32 in the observation) for the same step: read where it acted, at s0
    given = NMPC(BerthTask(), *harbour_boxes(paper_harbor()), horizon=5, estimate_drift=True)
    given.act(s0, np.zeros(2))
    given.act(s1, a0, drift.astype(np.float32))
    np.testing.assert_allclose(given._warm["x"][:ns].reshape(6, 6)[1], s2, atol=1e-7)


def _nmpc(tmp_path: Path, *flags: str) -> dict:
    out = tmp_path / f"run{len(flags)}.csv"
    assert main(["nmpc", "--case", "1", "--max-iter", "10", "--moor", "--disturbance", CURRENT, "--out", str(out), *flags]) == 0
    return json.loads(out.with_suffix(".json").read_text())


def test_under_a_current_the_estimate_keeps_the_yaw_rate_limit(tmp_path: Path) -> None:
    """Moored at the berth (docs/robustness.md), under a 10 % current across the approach: plain NMPC berths but
    breaks the yaw-rate limit (its plan does not know the current's moment); with the estimate it succeeds."""
    plain, estimated = _nmpc(tmp_path), _nmpc(tmp_path, "--estimate-drift")
    assert plain["outcome"]["berthed"] and not plain["outcome"]["success"]
    assert estimated["outcome"]["success"], estimated["outcome"]
    assert estimated["controller"]["estimate_drift"] and estimated["controller"]["moor_at_berth"]
    assert "estimate_drift" not in plain["controller"]


def test_the_expert_plans_with_the_observed_drift() -> None:
    """MPBE's nmpc optimiser with ``nmpc_drift`` hands each state's observed drift to the NMPC: the label is
    the NMPC's first action with that drift, not the still-water one's; the setting is refused without
    the nmpc optimiser or without the drift observed."""
    from dataclasses import replace

    from rlfd.algos import make_learner
    from rlfd.algos.base import drift_of
    from rlfd.config import make_config
    from rlfd.mpbe.dynamics import KnownModel
    from rlfd.mpbe.mpbe import harbor_rule
    from rlfd.mpbe.nmpc import NMPC, YAW_MARGIN, harbour_boxes
    from fmu.task import observe
    from rlfd.task import BerthTask

    harbor = paper_harbor()
    task = BerthTask(observe_drift=True)
    cfg = make_config("sgac", model="known", mpbe_optimizer="nmpc", nmpc_horizon=20, nmpc_drift=True, observe_drift=True)
    learner = make_learner(cfg, task, harbor_rule(harbor), KnownModel(), harbor)
    state, drift = np.asarray(START_CASES[3], dtype=float), np.array([0.05, -0.08, 0.02])
    obs = observe(state, np.zeros(2), task, drift)
    label = learner.expert(state, np.zeros(2), obs)
    drift = drift_of(obs, task)[0]  # the drift as the observation carries it (float32)
    limits = replace(task.limits, yaw_rate=cfg.governor_margin * task.limits.yaw_rate + YAW_MARGIN)
    boxes = harbour_boxes(harbor)
    with_drift = NMPC(task, *boxes, horizon=20, limits=limits, estimate_drift=True).act(state, np.zeros(2), drift)
    still = NMPC(task, *boxes, horizon=20, limits=limits).act(state, np.zeros(2))
    np.testing.assert_allclose(label, with_drift, atol=1e-6)
    assert not np.allclose(label, still, atol=1e-3)
    with pytest.raises(Exception, match="mpbe_optimizer = nmpc"):
        make_config("sgac", nmpc_drift=True, observe_drift=True)
    with pytest.raises(Exception, match="observe_drift"):
        make_config("sgac", model="known", mpbe_optimizer="nmpc", nmpc_drift=True)


def test_the_current_grid_script_counts_every_cell(tmp_path: Path) -> None:
    """scripts/nmpc_current_grid.py: poses x directions cells, each direction's pose test, the pooled count."""
    import subprocess
    import sys

    out = tmp_path / "grid.json"
    root = Path(__file__).resolve().parent.parent
    subprocess.run([sys.executable, "scripts/nmpc_current_grid.py", "--starts", "1", "--directions", "2", "--quiet",
                    "--estimate-drift", "--out", str(out)], cwd=root, check=True, capture_output=True)
    data = json.loads(out.read_text())
    assert data["cells"] == 2 and [c["direction_deg"] for c in data["per_direction"]] == [0.0, 180.0]
    assert data["success"] == round(sum(c["success_rate"] for c in data["per_direction"]))
    assert data["controller"]["estimate_drift"] and data["controller"]["moor_at_berth"]
