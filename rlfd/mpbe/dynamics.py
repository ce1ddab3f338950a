"""MPBE's predictive models: the learned f_hat of eq. (22) and the known twin.

Both map raw SI states (..., 6) and actions (..., 2) to next states: s_hat_{l+1} = s_hat_l + f_hat(s_hat_l, a_l).
The learned model sees normalised inputs (the observation's layout and fixed scales from the task
core, ``fmu.task.state_features`` and ``observation_constants``, with the action in place of the
previous action) and predicts the state delta divided by per-component scales fixed from the data
of its first fit. With the drift observed (``BerthTask.observe_drift``) both also take the
disturbance estimate (..., 3; ``fmu.limits.disturbance_estimate``), held over MPBE's plan: f_hat as
three more inputs (the observation's drift entries), the known model as tau_d of eq. (5).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import nn

from fmu import twin
from fmu.twin import array_module
from fmu.task import ACT_DIM, DRIFT_DIM, OBS_AFFINE, OBS_DIM, BerthTask, drift_features, observation_constants, state_features
from fmu.vessel import EULER, PAPER_VESSEL, VesselParams
from rlfd.networks.buffers import STATE_DIM, ReplayBuffer
from rlfd.networks.nets import ParameterMirror, make_model, mlp_mse_grads, numpy_mlp
from rlfd.networks.optim import FusedAdam

MODEL_IN = OBS_AFFINE + 2 + ACT_DIM  # u, v, r, X, Y scaled; sin psi, cos psi; tau_u, tau_r (the observation's layout)

# f_hat's input: (u, v, r, X - X_F, Y - Y_F) / fixed scales, sin psi, cos psi, action (numpy or torch).
model_input = state_features


def _with_drift(action, feats, state):
    """f_hat's extra inputs with the drift observed: the action, then the drift features (zeros where there is
    no estimate yet), numpy or torch."""
    xp = array_module(state)
    if feats is None:
        feats = xp.zeros(state.shape[:-1] + (DRIFT_DIM,), dtype=state.dtype)
    return xp.concatenate([action, feats], -1)


class LearnedModel(nn.Module):
    """f_hat (eq. 22): a 2x100 ReLU MLP of normalised (s, a) predicting s_{k+1} - s_k, trained by MSE."""

    def __init__(self, task: BerthTask, lr: float = 1e-3):
        super().__init__()
        offset, scale = observation_constants(task)
        self.observe_drift = task.observe_drift
        self.net = make_model(MODEL_IN + (DRIFT_DIM if task.observe_drift else 0), STATE_DIM)
        self.register_buffer("in_scale", torch.tensor(scale))
        self.register_buffer("in_offset", torch.tensor(offset))
        self.register_buffer("out_scale", torch.ones(STATE_DIM))
        self.register_buffer("fitted", torch.zeros(()))
        self.optimizer = FusedAdam(self.net.parameters(), lr=lr)

    def features(self, state: torch.Tensor, action: torch.Tensor, drift_feats: torch.Tensor | None = None) -> torch.Tensor:
        """f_hat's input; ``drift_feats`` are the observation's drift entries (with ``observe_drift`` only)."""
        extra = _with_drift(action, drift_feats, state) if self.observe_drift else action
        return model_input(state, extra, self.in_offset, self.in_scale)

    def forward(self, state: torch.Tensor, action: torch.Tensor, drift: torch.Tensor | None = None) -> torch.Tensor:
        feats = None if drift is None else drift_features(drift)
        return state + self.net(self.features(state, action, feats)) * self.out_scale  # eq. (22)

    def numpy_forward(self, mirror: ParameterMirror | None = None) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """``forward`` in numpy on live views of the parameters and scales, or on their float64 copies in
        ``mirror`` (for MPBE)."""
        net = numpy_mlp(self.net, mirror)
        in_scale, in_offset, out_scale = (t.numpy() if mirror is None else mirror.copy(t.numpy())
                                          for t in (self.in_scale, self.in_offset, self.out_scale))

        observe_drift = self.observe_drift

        def forward(state: np.ndarray, action: np.ndarray, drift: np.ndarray | None = None) -> np.ndarray:
            if observe_drift:
                action = _with_drift(action, None if drift is None else drift_features(drift), state)
            return state + net(model_input(state, action, in_offset, in_scale)) * out_scale  # eq. (22)

        return forward

    def fit(self, buffers: Sequence[ReplayBuffer], steps: int, batch_size: int) -> float:
        """``steps`` MSE gradient steps on minibatches split evenly over ``buffers``; returns the last loss."""
        filled = [b for b in buffers if len(b) > 0]
        if steps == 0 or sum(len(b) for b in filled) < batch_size:
            return float("nan")
        if not bool(self.fitted):
            deltas = torch.cat([(b.all().next_state - b.all().state) for b in filled])
            self.out_scale.copy_(deltas.std(0).clamp_min(1e-4))
            self.fitted.fill_(1.0)
        per = max(1, batch_size // len(filled))
        err = torch.zeros(())
        for _ in range(steps):
            batches = [b.sample(per) for b in filled]
            s, a, s_next, obs = ((torch.cat(cols) if len(cols) > 1 else cols[0])  # one buffer: its batch views, no copy
                                 for cols in zip(*((b.state, b.act, b.next_state, b.obs) for b in batches)))
            target = (s_next - s) / self.out_scale
            feats = obs[:, OBS_DIM:] if self.observe_drift else None  # the drift each transition started with
            # f_hat of eq. (22) by MSE on replay data (section 3.2), gradients by hand (rlfd.networks.nets, bit-identical to autograd's)
            with torch.no_grad():
                grads, err = mlp_mse_grads(self.net, self.features(s, a, feats), target)
                self.optimizer.step_grads(grads)
        return float(torch.mean(err ** 2))

    def full_state(self) -> dict:
        return {"module": self.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_full_state(self, state: dict) -> None:
        self.load_state_dict(state["module"])
        self.optimizer.load_state_dict(state["optimizer"])


class KnownModel:
    """The exact discrete model (eq. 5) through ``fmu.twin``, evaluated on tensors."""

    def __init__(self, params: VesselParams = PAPER_VESSEL, step_size: float = 1.0, integrator_step: float = 1.0,
                 integrator: int = EULER):
        self.params, self.step_size, self.h, self.integrator = params, step_size, integrator_step, integrator

    def __call__(self, state: torch.Tensor, action: torch.Tensor, drift: torch.Tensor | None = None) -> torch.Tensor:
        """s_{k+1} of eq. (5); ``drift`` (a disturbance estimate, or None for still water) as its tau_d."""
        if self.integrator == EULER and self.step_size == 1.0 and self.h == 1.0:
            return twin.euler_step(state, action, self.params, drift)  # eq. (5)
        return twin.integrate(state, action, self.step_size, self.h, self.integrator, self.params, drift)

    def numpy_forward(self, mirror: ParameterMirror | None = None) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        return self  # fmu.twin is numpy/torch generic; no parameters

    def fit(self, buffers: Sequence[ReplayBuffer], steps: int, batch_size: int) -> float:
        return float("nan")  # nothing to learn

    def full_state(self) -> dict:
        return {}

    def load_full_state(self, state: dict) -> None:
        pass


GREYBOX_PRIOR = VesselParams(m11=1.0, m22=1.0, m33=1.0, d11=1.0, d22=1.0, d33=1.0)  # before the first fit: no hull known
GREYBOX_OUTLIER = 5.0  # a second fit drops rows whose residual is beyond this many robust standard deviations


def hull_regression(state: np.ndarray, action: np.ndarray, next_state: np.ndarray,
                    yaw_ok: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """eq. (3)-(5) with one 1 s Euler step, written linear in theta = (m11, m22, m33, d11, d22, d33):
    rows A theta = b, three per transition (surge, sway, yaw); ``yaw_ok`` (bool per transition) keeps
    the yaw rows of transitions whose tau_r is the one applied (not cut by the rate governor)."""
    u, v, r = state[:, 0], state[:, 1], state[:, 2]
    du, dv, dr = (next_state[:, i] - state[:, i] for i in range(3))
    zero = np.zeros_like(u)
    surge = np.stack([du, -v * r, zero, u, zero, zero], 1)  # m11 du = m22 v r - d11 u + tau_u
    sway = np.stack([u * r, dv, zero, zero, v, zero], 1)  # m22 dv = -m11 u r - d22 v
    yaw = np.stack([-u * v, u * v, dr, zero, zero, r], 1)  # m33 dr = (m11 - m22) u v - d33 r + tau_r
    rows = [surge, sway, yaw if yaw_ok is None else yaw[yaw_ok]]
    rhs = [action[:, 0], zero, action[:, 1] if yaw_ok is None else action[yaw_ok, 1]]
    return np.concatenate(rows), np.concatenate(rhs)


def fit_hull(a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """Least squares theta of ``a theta = b``, refitted once without outliers (contact, mooring lines);
    None when the data do not determine all six parameters."""
    if a.shape[0] < 12 or np.linalg.matrix_rank(a) < 6:
        return None
    theta = np.linalg.lstsq(a, b, rcond=None)[0]
    residual = np.abs(a @ theta - b)
    scale = 1.4826 * np.median(residual) + 1e-12
    keep = residual <= GREYBOX_OUTLIER * scale
    if keep.sum() >= 12 and not keep.all() and np.linalg.matrix_rank(a[keep]) == 6:
        theta = np.linalg.lstsq(a[keep], b[keep], rcond=None)[0]
    return theta if np.isfinite(theta).all() and (theta > 0).all() else None


class GreyBoxModel(KnownModel):
    """eq. (5) with eq. (3)'s structure (diagonal inertia M, linear damping D, the Coriolis terms) and
    its six parameters unknown: fitted by least squares to every replay transition after each episode
    (``fit``), starting from :data:`GREYBOX_PRIOR`. Transitions that ended an episode (contact, a
    boundary) are left out, and so are the yaw rows of transitions that end at the rate governor's cap,
    whose applied tau_r is not the stored one."""

    def __init__(self, yaw_rate_cap: float | None = None) -> None:
        super().__init__(GREYBOX_PRIOR)
        self.yaw_rate_cap = yaw_rate_cap  # the governor's |r| cap (rad/s), or None without a governor
        self.fits = 0

    def fit(self, buffers: Sequence[ReplayBuffer], steps: int, batch_size: int) -> float:
        """Refit the hull to all transitions in ``buffers``; returns the RMS equation residual (NaN if not fitted)."""
        parts = [b.all() for b in buffers if len(b) > 0]
        if not parts:
            return float("nan")
        state, action, next_state, terminated = (np.concatenate([getattr(p, name).numpy() for p in parts]).astype(np.float64)
                                                 for name in ("state", "act", "next_state", "terminated"))
        alive = terminated.reshape(-1) < 0.5
        state, action, next_state = state[alive], action[alive], next_state[alive]
        yaw_ok = None
        if self.yaw_rate_cap is not None:
            yaw_ok = np.abs(next_state[:, 2]) < (1.0 - 1e-6) * self.yaw_rate_cap
        a, b = hull_regression(state, action, next_state, yaw_ok)
        theta = fit_hull(a, b)
        if theta is None:
            return float("nan")
        self.params = VesselParams(*map(float, theta))
        self.fits += 1
        return float(np.sqrt(np.mean((a @ theta - b) ** 2)))

    def full_state(self) -> dict:
        return {"params": self.params.as_dict(), "fits": self.fits}

    def load_full_state(self, state: dict) -> None:
        if state:
            self.params, self.fits = VesselParams(**state["params"]), int(state["fits"])


def make_dynamics(name: str, task: BerthTask, known: KnownModel, lr: float, yaw_rate_cap: float | None,
                  ensemble_size: int = 5):
    """MPBE's model by its setting: ``learned`` f_hat (eq. 22), ``known`` eq. (5) with the vessel's own hull,
    ``greybox`` eq. (5) with a hull fitted to the replay data, ``ensemble`` the mean of f_hat networks."""
    if name == "ensemble":
        return EnsembleModel(task, lr, ensemble_size)
    if name == "known":
        return known
    if name == "greybox":
        return GreyBoxModel(yaw_rate_cap)
    if name == "learned":
        return LearnedModel(task, lr)
    raise ValueError(f"no dynamics model {name!r}")


class EnsembleModel(nn.Module):
    """An ensemble of f_hat networks (PETS-style): ``size`` members of :class:`LearnedModel`, each with
    its own initial weights, optimiser and minibatches; the prediction is the members' mean."""

    def __init__(self, task: BerthTask, lr: float = 1e-3, size: int = 5):
        super().__init__()
        self.members = nn.ModuleList(LearnedModel(task, lr) for _ in range(size))

    def forward(self, state: torch.Tensor, action: torch.Tensor, drift: torch.Tensor | None = None) -> torch.Tensor:
        return torch.stack([m(state, action, drift) for m in self.members]).mean(0)

    def numpy_forward(self, mirror: ParameterMirror | None = None) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        members = [m.numpy_forward(mirror) for m in self.members]

        def forward(state: np.ndarray, action: np.ndarray, drift: np.ndarray | None = None) -> np.ndarray:
            return sum(f(state, action, drift) for f in members) / len(members)

        return forward

    def fit(self, buffers: Sequence[ReplayBuffer], steps: int, batch_size: int) -> float:
        """Each member's ``steps`` MSE steps on its own minibatches; returns the members' mean last loss."""
        losses = [m.fit(buffers, steps, batch_size) for m in self.members]
        return float(np.mean(losses))

    def full_state(self) -> dict:
        return {"members": [m.full_state() for m in self.members]}

    def load_full_state(self, state: dict) -> None:
        for member, saved in zip(self.members, state["members"], strict=True):
            member.load_full_state(saved)
