"""A nonlinear MPC baseline (docs/nmpc.md): CasADi with IPOPT, the known model, receding horizon.

At every step it solves, from the current state and the previous action,

    min  sum_k [ d_k + log(d_k + 0.001) ] + 0.1 sum_k ||a_k - a_(k-1)||  + rho sum_k e_k      eq. (45)'s cost
    s.t. s_(k+1) = s_k + f(s_k, a_k)                                       eq. (5), the model's own hull
         -1 <= a_k <= 1,  |r_k| <= r_max - margin,  |u_k|, |v_k| <= 1      the operating limits (hard)
         bow inside the redundancy box, every hull corner inside the water, up to e_k >= 0  (the harbour)

over ``horizon`` steps by multiple shooting, warm-started from the previous solution shifted by one,
and applies the first action. rho = 1e5 per metre is an exact L1 penalty (far above the walls'
multipliers): the walls hold whenever some plan keeps them, and a state no plan can save still gets a
plan (IPOPT is never infeasible). The heading error enters d_k as its chord 2 sin(e/2) (smooth and
periodic; equal to the wrapped error to third order) and the norms are smoothed by 1e-8 so that
IPOPT sees a twice-differentiable problem. It needs the harbour's water to be an axis-aligned rectangle;
its obstacles, convex, are constraints too (``harbor``: the bow the redundancy distance beyond each, the
hull's corners outside each and their vertices outside the hull; ``rlfd.mpbe.nmpc_harbour``). casadi is
the ``nmpc`` extra.

With ``estimate_drift`` it is offset-free against a current: the disturbance that explains the last step
(``fmu.limits.disturbance_estimate``) is read as the uniform current that would exert it (the current's
own force law, ``fmu.environment.environment.current_force``) plus a yaw moment, and the plan carries
that current, held in the earth frame, and that moment, held, over its horizon (docs/nmpc.md, "A drift
estimate"). Exact for a uniform current; a wind is planned as the current that pushes alike.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fmu.errors import UserError
from fmu.task import DISTANCE_LOG_OFFSET, BerthTask
from fmu.limits import OperatingLimits, disturbance_estimate
from fmu.vessel import PAPER_HULL, PAPER_VESSEL, Hull, VesselParams
from rlfd.mpbe.nmpc_harbour import (BOX_MARGIN, HULL_MARGIN, Route, harbour_boxes, harbour_obstacles,  # noqa: F401
                                    wall_clearances)

DEFAULT_HORIZON = 30  # steps of 1 s: long enough to see the berth from every paper case (docs/nmpc.md)
YAW_MARGIN = math.radians(0.2)  # kept below the 5 deg/s limit: the plan is exact, the vessel may not be
WALL_PENALTY = 1e5  # per metre of slack: an exact L1 penalty, so the walls are hard whenever a plan can keep them
SMOOTH = 1e-8
MAX_ITER = 200  # IPOPT's iteration cap per solve; converged plans take far fewer (docs/nmpc.md)


def casadi_module() -> Any:
    """casadi, or a one-line UserError saying how to install it."""
    try:
        import casadi
    except ImportError:
        raise UserError("the NMPC baseline needs casadi: pip install 'usv-berthing[nmpc]' (or pip install casadi)") from None
    return casadi


@dataclass
class SolveRecord:
    """Per-step solve times (s) and how many solves IPOPT did not call successful."""

    times: list[float] = field(default_factory=list)
    failures: int = 0

    def summary(self) -> dict[str, float | int]:
        t = np.asarray(self.times) * 1e3
        return {"solve_ms_median": float(np.median(t)) if len(t) else math.nan,
                "solve_ms_max": float(t.max()) if len(t) else math.nan,
                "solves": len(t), "solve_failures": self.failures}


class NMPC:
    """The receding-horizon controller: ``act(state, prev_action) -> action``; ``reset()`` between episodes."""

    def __init__(self, task: BerthTask, water: tuple[float, float, float, float], box: tuple[float, float, float, float],
                 vessel: VesselParams = PAPER_VESSEL, hull: Hull = PAPER_HULL, horizon: int = DEFAULT_HORIZON,
                 limits: OperatingLimits | None = None, max_iter: int = MAX_ITER, estimate_drift: bool = False,
                 harbor: Any = None) -> None:
        if not 2 <= horizon <= 500:
            raise UserError(f"must be in [2, 500], got {horizon}", field="horizon")
        ca = casadi_module()
        self.task, self.horizon, self.vessel, self.estimate_drift = task, horizon, vessel, bool(estimate_drift)
        limits = limits or task.limits
        n = horizon
        s_sym, a_sym = ca.SX.sym("s", 6), ca.SX.sym("a", 2)
        p = vessel
        u, v, r, psi = s_sym[0], s_sym[1], s_sym[2], s_sym[5]
        routed = harbor is not None and bool(harbor.obstacles)  # the cost aims at the route's next waypoint
        # the state, the previous action[, the drift][, the waypoint]
        P = ca.SX.sym("P", 8 + (DRIFT_PARAMS if estimate_drift else 0) + (2 if routed else 0))
        surge, sway, yaw = (p.m22 * v * r - p.d11 * u + a_sym[0], -p.m11 * u * r - p.d22 * v,  # eq. (3), (4)
                            (p.m11 - p.m22) * u * v - p.d33 * r + a_sym[1])
        if estimate_drift:  # the estimated current's force and the yaw moment it leaves, held over the plan
            tau = current_tau(ca, s_sym, P[8], P[9], P[10], p)
            surge, sway, yaw = surge + tau[0], sway + tau[1], yaw + tau[2]
        f = ca.vertcat(surge / p.m11, sway / p.m22, yaw / p.m33,
                       ca.cos(psi) * u - ca.sin(psi) * v,  # eq. (1), (2)
                       ca.sin(psi) * u + ca.cos(psi) * v,
                       r)
        step = ca.Function("step", [s_sym, a_sym, P], [s_sym + f])  # eq. (5): Euler, 1 s
        target, weights = np.asarray(task.target, dtype=float), np.asarray(task.weights, dtype=float)
        self.route = None
        if routed:  # the position part of the distance cost measured to the waypoint, a parameter of each solve
            self.route = Route(harbor, target[3:5], box)
            target = ca.vertcat(*target[:3], P[-2], P[-1], target[5])

        S, A, E = ca.SX.sym("S", 6, n + 1), ca.SX.sym("A", 2, n), ca.SX.sym("E", n)
        cost, g, walls = 0, [], []  # g: the model's equalities; walls: >= 0
        obstacles: tuple = ()  # a harbour's obstacles (rlfd.mpbe.nmpc_harbour): its half-planes, redundancy, vertices
        if harbor is not None and harbor.obstacles:
            planes, vertices = harbour_obstacles(harbor)
            obstacles = (planes, harbor.redundancy_distance, vertices)
        g.append(S[:, 0] - P[:6])
        prev = P[6:8]
        for k in range(n):
            g.append(S[:, k + 1] - step(S[:, k], A[:, k], P))
            s_next = S[:, k + 1]
            err = s_next - target
            heading = 2 * ca.sin(0.5 * err[5])  # the chord of the heading error
            d = ca.sqrt(ca.sumsqr(ca.vertcat(err[:5], heading) * weights) + SMOOTH)
            change = A[:, k] - prev
            cost += d + ca.log(d + DISTANCE_LOG_OFFSET) + task.action_change_weight * ca.sqrt(ca.sumsqr(change) + SMOOTH)
            cost += WALL_PENALTY * E[k]
            prev = A[:, k]
            walls += [c + E[k] for c in wall_clearances(ca, s_next, hull, water, box, *obstacles)]  # >= 0
        w = ca.vertcat(ca.vec(S), ca.vec(A), E)
        # IPOPT's optimality error often stalls near 1e-4 on these plans (docs/nmpc.md): a plan within 1e-3 for
        # 5 iterates in a row is taken, rather than iterating to the cap
        self._nlp = ca.nlpsol("nmpc", "ipopt", {"x": w, "f": cost, "g": ca.vertcat(*g, *walls), "p": P}, {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-3, "ipopt.acceptable_iter": 5,
            "ipopt.warm_start_init_point": "yes", "ipopt.mu_strategy": "adaptive"})
        ns, na = 6 * (n + 1), 2 * n
        lbw, ubw = np.full(ns + na + n, -np.inf), np.full(ns + na + n, np.inf)
        states = np.arange(ns).reshape(n + 1, 6)  # ca.vec is column-major: S[:, k] is rows 6k .. 6k + 5
        yaw_cap = limits.yaw_rate - YAW_MARGIN
        for i, cap in ((0, limits.surge), (1, limits.sway), (2, yaw_cap)):
            lbw[states[1:, i]], ubw[states[1:, i]] = -cap, cap  # the limits from the first predicted state on
        lbw[ns:ns + na], ubw[ns:ns + na] = -1.0, 1.0
        lbw[ns + na:] = 0.0
        self._lbw, self._ubw = lbw, ubw
        n_eq, n_wall = 6 * (n + 1), len(walls)
        g_walls = np.arange(n_eq, n_eq + n_wall)
        self._lbg, self._ubg = np.zeros(n_eq + n_wall), np.zeros(n_eq + n_wall)
        self._ubg[g_walls] = np.inf
        self._sizes = (ns, na, n)
        self.record = SolveRecord()
        self.reset()

    def reset(self) -> None:
        self._warm: dict[str, np.ndarray] | None = None
        self._last: np.ndarray | None = None  # the state of the last solve, for the drift estimate
        self.drift = np.zeros(3)  # the disturbance estimate the last plan carried (N, N, N m, body frame)

    def _coast(self, state: np.ndarray) -> np.ndarray:
        """States (6 (N + 1),) of the plan with zero thrust from ``state``: a feasible first guess."""
        from fmu.twin import euler_step

        states = [state]
        for _ in range(self.horizon):
            states.append(euler_step(states[-1], np.zeros(2), self.vessel))
        return np.concatenate(states)

    def act(self, state: np.ndarray, prev_action: np.ndarray, drift: np.ndarray | None = None) -> np.ndarray:
        """Solve from ``state`` (6,) with ``prev_action`` (2,) and return the first action of the plan. With
        ``estimate_drift``, ``drift`` (3,) is the disturbance that explains the step into ``state`` (an env's
        observed drift); without it the controller estimates it from its own last state and ``prev_action``."""
        ns, na, n = self._sizes
        state = np.asarray(state, dtype=float)
        params = np.concatenate([state, prev_action])
        if self.estimate_drift:
            self.drift, reference = self._drift(state, np.asarray(prev_action, dtype=float), drift)
            self._last = state.copy()
            params = np.concatenate([params, current_from_drift(self.drift, reference, self.vessel)])
        if self._warm is None:  # cold: the state rolled out with zero thrust (eq. 5), no slack
            x0 = np.concatenate([self._coast(state), np.zeros(na), np.zeros(n)])
            extra: dict[str, np.ndarray] = {}
        else:  # the previous solution shifted by one step, its last step repeated
            w = self._warm["x"]
            S, A, E = w[:ns].reshape(n + 1, 6), w[ns:ns + na].reshape(n, 2), w[ns + na:]
            S = np.vstack([S[1:], S[-1:]])
            S[0] = state
            x0 = np.concatenate([S.ravel(), np.vstack([A[1:], A[-1:]]).ravel(), np.append(E[1:], E[-1])])
            extra = {"lam_x0": self._warm["lam_x"], "lam_g0": self._warm["lam_g"]}
        if self.route is not None:
            params = np.concatenate([params, self.route.waypoint(state[3:5])])
        start = time.perf_counter()
        sol = self._nlp(x0=x0, p=params, lbx=self._lbw, ubx=self._ubw,
                        lbg=self._lbg, ubg=self._ubg, **extra)
        self.record.times.append(time.perf_counter() - start)
        if self._nlp.stats()["return_status"] == "NonIpopt_Exception_Thrown":
            # CasADi turns a Ctrl-C (or berth's SIGTERM) during a solve into a warning and returns the iterate: the
            # stop is the user's, so it goes on (our SX functions raise nothing else inside IPOPT)
            raise KeyboardInterrupt
        if not self._nlp.stats()["success"]:
            self.record.failures += 1
        x = np.asarray(sol["x"]).ravel()
        self._warm = {"x": x, "lam_x": np.asarray(sol["lam_x"]).ravel(), "lam_g": np.asarray(sol["lam_g"]).ravel()}
        return np.clip(x[ns:ns + 2], -1.0, 1.0)

    def _drift(self, state: np.ndarray, prev_action: np.ndarray, given: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(the drift, the state it acted at). The drift that explains the step into ``state`` acted at the state
        before it: the last solve's, when this solve follows it (its own estimate from there; a ``given`` drift,
        an env's observed one, agrees with it then, up to the observation's float32). A given drift that does
        not (a solve out of sequence) is read at ``state``, the nearest state known. The first solve: none."""
        own = None if self._last is None else disturbance_estimate(self._last, prev_action, state, self.vessel)
        if own is not None and (given is None or np.allclose(own, given, rtol=1e-4, atol=1e-6)):
            return own, self._last
        if given is not None:
            return np.asarray(given, dtype=float), state
        return np.zeros(3), state


DRIFT_PARAMS = 3  # the plan's disturbance: the current's earth-frame velocity (m/s, 2) and a yaw moment (N m)


def current_tau(ca: Any, state: Any, vx: Any, vy: Any, yaw: Any, p: VesselParams) -> tuple[Any, Any, Any]:
    """tau_d of a uniform current of earth-frame velocity (vx, vy) on ``state`` (fmu.environment.environment's
    current_force, in CasADi), with ``yaw`` N m added to its moment."""
    u, v, r, psi = state[0], state[1], state[2], state[5]
    u_c, v_c = ca.cos(psi) * vx + ca.sin(psi) * vy, -ca.sin(psi) * vx + ca.cos(psi) * vy  # R(psi)^T V
    dm = p.m11 - p.m22
    return (p.d11 * u_c + dm * r * v_c, p.d22 * v_c + dm * r * u_c, dm * ((u - u_c) * (v - v_c) - u * v) + yaw)


def current_from_drift(drift: np.ndarray, state: np.ndarray, p: VesselParams) -> np.ndarray:
    """(vx, vy, yaw): the uniform current that exerts the surge and sway of ``drift`` (tau_d, body frame) on
    ``state`` under the current's force law (:func:`current_tau`), and the yaw moment it leaves unexplained."""
    u, v, r, psi = (float(state[i]) for i in (0, 1, 2, 5))
    dm = p.m11 - p.m22
    det = p.d11 * p.d22 - (dm * r) ** 2
    if abs(det) < 1e-9 * p.d11 * p.d22:  # a yaw rate no hull of ours reaches: no current is read from it
        return np.array([0.0, 0.0, float(drift[2])])
    u_c = (p.d22 * drift[0] - dm * r * drift[1]) / det
    v_c = (p.d11 * drift[1] - dm * r * drift[0]) / det
    c, s = math.cos(psi), math.sin(psi)
    yaw = float(drift[2]) - dm * ((u - u_c) * (v - v_c) - u * v)
    return np.array([c * u_c - s * v_c, s * u_c + c * v_c, yaw])  # R(psi) (u_c, v_c)


def off_model_hull(error: float, vessel: VesselParams = PAPER_VESSEL) -> VesselParams:
    """The vessel ``error`` off its model (docs/nmpc.md): masses times (1 + error), damping times (1 - error)."""
    if not -0.5 <= error <= 0.5:
        raise UserError(f"must be in [-0.5, 0.5] (a fraction), got {error}", field="hull_error")
    m, d = 1.0 + error, 1.0 - error
    return VesselParams(vessel.m11 * m, vessel.m22 * m, vessel.m33 * m, vessel.d11 * d, vessel.d22 * d, vessel.d33 * d)


def nmpc_policy(env: Any, horizon: int = DEFAULT_HORIZON, model: VesselParams = PAPER_VESSEL, max_iter: int = MAX_ITER,
                estimate_drift: bool = False):
    """(policy: observation -> action for ``rlfd.envs.episode.run_episode`` on ``env``, the controller): NMPC
    planning with ``model`` from the env's state, starting afresh at every episode's first step."""
    water, box = harbour_boxes(env.harbor)
    controller = NMPC(env.task, water, box, vessel=model, hull=env.hull, horizon=horizon, max_iter=max_iter,
                      estimate_drift=estimate_drift, harbor=env.harbor)

    def act(observation: np.ndarray) -> np.ndarray:
        if env.steps == 0:
            controller.reset()  # no warm start from another episode's plan
        return controller.act(env.state, env.prev_action)

    return act, controller


def run_nmpc(env: Any, horizon: int = DEFAULT_HORIZON, model: VesselParams = PAPER_VESSEL, seed: int | None = None,
             record: bool = True, start_state: np.ndarray | None = None, max_iter: int = MAX_ITER,
             estimate_drift: bool = False) -> tuple[Any, NMPC]:
    """One episode of NMPC (planning with ``model``) on ``env``: (``rlfd.envs.episode.Episode``, the controller
    with its solve record)."""
    from rlfd.envs.episode import run_episode

    act, controller = nmpc_policy(env, horizon, model, max_iter, estimate_drift)
    episode = run_episode(env, act, seed=seed, record=record, start_state=start_state)
    return episode, controller
