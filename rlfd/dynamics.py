"""MPBE's predictive models: the learned f_hat of eq. (22) and the known twin.

Both map raw SI states (..., 6) and actions (..., 2) to next states: s_hat_{l+1} = s_hat_l + f_hat(s_hat_l, a_l).
The learned model sees normalised inputs (the observation's layout and fixed scales from the task
core, ``fmu.task.state_features`` and ``observation_constants``, with the action in place of the
previous action) and predicts the state delta divided by per-component scales fixed from the data
of its first fit. With the drift observed (``BerthTask.observe_drift``) both also take the
disturbance estimate (..., 3; ``fmu.task.disturbance_estimate``), held over MPBE's plan: f_hat as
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
from rlfd.buffers import STATE_DIM, ReplayBuffer
from rlfd.nets import ParameterMirror, make_model, mlp_mse_grads, numpy_mlp
from rlfd.optim import FusedAdam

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
            # f_hat of eq. (22) by MSE on replay data (section 3.2), gradients by hand (rlfd.nets, bit-identical to autograd's)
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
