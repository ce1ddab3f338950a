"""MPBE's per-step rollout in C (``rlfd/c/mpbe_rollout.c``), called through ctypes.

The per-step query plans 10 candidate sequences of one state: numpy spends its time on the
overhead of some 200 small-array calls per planned step, not on arithmetic. The C rollout runs the
same operations of ``MPBE.rollout`` row by row (docs/benchmarks.md, "MPBE's label"). It is the
one path of float64 queries whenever it applies (the stock networks, the learned f_hat or the
known eq. (5), a box redundancy rule, with or without the rate governor); other set-ups keep
numpy, and so does a machine where the library cannot be built (no C compiler: a warning says so).
The library is compiled once per machine with the FMUs' compiler and flags (no ``-march``, no
contraction into FMAs) and cached.
"""

from __future__ import annotations

import ctypes
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from fmu.fmi.build import C_DIR as FMU_C_DIR, cached_library
from fmu.errors import UserError
from fmu.task import (ACT_DIM, DISTANCE_LOG_OFFSET, DIVERGED_SPEED, DIVERGED_YAW_RATE, DRIFT_DIM, OBS_BOUND, OBS_DIM,
                      STATE_DIM, BerthTask, box_rule, drift_features, observation_constants)
from fmu.vessel import ACTION_HIGH, EULER
from rlfd.mpbe.governor import PlanGovernor
from rlfd.networks.nets import EnsembleCritic, dense_layers

SOURCE = Path(__file__).parent.parent / "c" / "mpbe_rollout.c"
INCLUDE = FMU_C_DIR / "controller"  # governor.h, the controller FMU's governor
KERNEL_FLAGS = ("-O3",)  # vectorise the dense layers (baseline ISA: a cached library runs on any CPU of its platform)
ACTIVATION = {nn.ReLU: 1, nn.Tanh: 2}
BOX_RULE = box_rule((0.0, 0.0, 0.0, 0.0)).__code__  # what a box rule runs (a wrapper of one does not)

_D = ctypes.c_double


class TaskStruct(ctypes.Structure):
    """mpbe_rollout.c's Task, field for field."""

    _fields_ = [("obs_offset", _D * 5), ("obs_scale", _D * 5), ("obs_bound", _D),
                ("target", _D * 6), ("weights", _D * 6), ("change_weight", _D), ("log_offset", _D), ("penalty", _D),
                ("gamma", _D), ("box", _D * 4), ("diverged_speed", _D), ("diverged_yaw_rate", _D),
                ("governed", _D), ("m11", _D), ("m22", _D), ("m33", _D), ("d11", _D), ("d22", _D), ("d33", _D),
                ("cap", _D), ("governor_step", _D), ("tau_r_max", _D), ("has_disturbance", _D), ("disturbance", _D),
                ("model_known", _D), ("model_in_offset", _D * 5), ("model_in_scale", _D * 5),
                ("model_out_scale", _D * 6), ("g_m11", _D), ("g_m22", _D), ("g_m33", _D), ("g_d33", _D)]


_LIBRARY: Any = None


def library() -> Any:
    """The compiled rollout (built on first use, cached under the FMU cache by a hash of source and flags)."""
    global _LIBRARY
    if _LIBRARY is not None:
        return _LIBRARY
    lib = cached_library("mpbe_rollout", SOURCE, "MPBE's rollout", (*KERNEL_FLAGS, "-I", str(INCLUDE)), [INCLUDE / "governor.h"])
    # arrays go in as addresses (ctypes' ndpointer checks cost more than the call): RolloutKernel owns
    # them, C-contiguous float64 and int32
    p, i = ctypes.c_void_p, ctypes.c_int
    lib.mpbe_rollout.restype = ctypes.c_long
    lib.mpbe_rollout.argtypes = [i, i, p, p, p, p, i, p, p, p, i, p, p, p, i, i, p, p, p, p, p]
    _LIBRARY = lib
    return lib


class PackedNet:
    """float64 copies of dense layers, packed W (in, out) then b per layer in ``params`` (a slice of
    ``into`` when given); ``refresh`` copies the live tensors' current values in.

    With ``folded`` (the drift's input rows of the first layer, ``observe_drift``) those rows are not
    packed: an input that is the same for every row of a plan enters the first layer's bias instead,
    b + drift W[folded] (:meth:`fold`), so the C rollout keeps its still-water input layouts."""

    def __init__(self, layers: list[tuple[torch.Tensor, torch.Tensor, int]], into: np.ndarray | None = None,
                 folded: slice | None = None):
        w0 = layers[0][0]
        kept = w0.shape[0] - (0 if folded is None else folded.stop - folded.start)
        self.sizes = np.array([kept] + [w.shape[1] for w, _, _ in layers], dtype=np.int32)
        self.activations = np.array([act for _, _, act in layers], dtype=np.int32)
        self.params = np.zeros(self.size(layers, folded)) if into is None else into
        self.views: list[tuple[np.ndarray, np.ndarray]] = []
        self.folded = folded
        at = 0
        for i, (w, b, _) in enumerate(layers):
            w_np, b_np = w.detach().numpy(), b.detach().numpy().reshape(-1)
            rows = [w_np] if i or folded is None else [w_np[:folded.start], w_np[folded.stop:]]  # the rows kept
            for source in (*rows, b_np):
                packed = self.params[at:at + source.size].reshape(source.shape)
                self.views.append((source, packed))
                at += source.size
            if i == 0 and folded is not None:  # fold() writes the packed bias from copies of the bias and folded rows
                self.bias, self.fold_w, self.fold_b = packed, np.zeros(w_np[folded].shape), np.zeros(b_np.shape)
                self.views += [(w_np[folded], self.fold_w), (b_np, self.fold_b)]

    @staticmethod
    def size(layers: list[tuple[torch.Tensor, torch.Tensor, int]], folded: slice | None = None) -> int:
        removed = 0 if folded is None else (folded.stop - folded.start) * layers[0][0].shape[1]
        return sum(w.numel() + b.numel() for w, b, _ in layers) - removed

    def fold(self, inputs: np.ndarray) -> None:
        """The first layer's bias for a plan whose folded inputs are ``inputs`` (zeros: the bias itself)."""
        np.add(self.fold_b, inputs @ self.fold_w, out=self.bias)

    @property
    def n(self) -> int:
        return len(self.activations)

    def refresh(self) -> None:
        for source, packed in self.views:
            np.copyto(packed, source)


def _sequential_layers(seq: nn.Module) -> list[tuple[torch.Tensor, torch.Tensor, int]] | None:
    """(W (in, out) view, b, activation code) per layer of ``rlfd.networks.nets.dense_layers``, else None."""
    layers = dense_layers(seq)
    return None if layers is None else [(linear.weight.T, linear.bias, ACTIVATION.get(act, 0)) for linear, act in layers]


def _shaped(layers: list | None, n_in: int, n_out: int) -> bool:
    """Dense layers from ``n_in`` inputs to ``n_out`` outputs (the C rollout's fixed layouts)."""
    return layers is not None and layers[0][0].shape[0] == n_in and layers[-1][0].shape[1] == n_out


def _critic_heads(critic: EnsembleCritic, folded: slice | None) -> tuple[np.ndarray, list[PackedNet]]:
    """The heads of an EnsembleCritic packed one after the other in one buffer."""
    last = len(critic.weights) - 1
    per_head = [[(w[j], b[j], 0 if i == last else 1) for i, (w, b) in enumerate(zip(critic.weights, critic.biases))]
                for j in range(critic.n)]
    sizes = [PackedNet.size(layers, folded) for layers in per_head]
    buffer = np.zeros(sum(sizes))
    starts = np.cumsum([0] + sizes)
    return buffer, [PackedNet(layers, buffer[a:b], folded) for layers, a, b in zip(per_head, starts[:-1], starts[1:])]


class RolloutKernel:
    """``MPBE.rollout`` for float64 numpy queries in C. ``RolloutKernel.of(...)`` is None where it does
    not apply; ``refresh()`` after the weights change (MPBE.plan does, once per plan)."""

    def __init__(self, task_struct: TaskStruct, actor: nn.Sequential, critic: EnsembleCritic, learned: Any,
                 governor: Any, drift: bool = False, hull: Any = None):
        self.task, self.governor, self.learned = task_struct, governor, learned
        self.hull = hull  # the eq. (5) model whose parameters the rollout plans with (its fit may move them), or None
        # with the drift observed its inputs (rows 9-11 of each first layer: the observation's drift entries, f_hat's
        # last inputs) are the same along a plan, so they are folded into the first biases (PackedNet.fold)
        self.folded = slice(OBS_DIM, OBS_DIM + DRIFT_DIM) if drift else None
        self.actor = PackedNet(_sequential_layers(actor), folded=self.folded)  # type: ignore[arg-type]
        self.model = (PackedNet(_sequential_layers(learned.net), folded=self.folded)  # type: ignore[arg-type]
                      if learned is not None else None)
        self.critic_params, self.critic = _critic_heads(critic, self.folded)
        model = self.model if self.model is not None else self.actor  # not read by the known model
        head = self.critic[0]
        self.nets = (ctypes.addressof(self.task),
                     *self._net(self.actor), *self._net(model),
                     len(self.critic), head.n, head.sizes.ctypes.data, head.activations.ctypes.data,
                     self.critic_params.ctypes.data)
        self.lib = library()
        self.refresh()

    @staticmethod
    def _net(net: PackedNet) -> tuple[int, int, int, int]:
        return net.n, net.sizes.ctypes.data, net.activations.ctypes.data, net.params.ctypes.data

    @classmethod
    def of(cls, actor: nn.Module, critic: nn.Module, model: Any, task: BerthTask, gamma: float,
           terminates: Callable, governor: Any) -> RolloutKernel | None:
        """The kernel of this MPBE's set-up, or None: a box redundancy rule (``fmu.task.box_rule``), an
        nn.Sequential actor, an EnsembleCritic, f_hat an nn.Sequential or eq. (5) (Euler, 1 s) with the
        known or a fitted hull (``rlfd.mpbe.dynamics.GreyBoxModel``), and no governor or MPBE's PlanGovernor."""
        from rlfd.mpbe.dynamics import MODEL_IN, GreyBoxModel, KnownModel, LearnedModel  # noqa: PLC0415

        bounds = getattr(terminates, "bounds", None) if getattr(terminates, "__code__", None) is BOX_RULE else None
        extra = task.obs_dim - OBS_DIM  # the drift's inputs, folded into the first biases
        if bounds is None or not _shaped(_sequential_layers(actor), task.obs_dim, ACT_DIM):
            return None
        if (type(critic) is not EnsembleCritic or critic.weights[0].shape[1] != task.obs_dim + ACT_DIM
                or critic.weights[-1].shape[2] != 1):
            return None
        if governor is not None and type(governor) is not PlanGovernor:
            return None
        known = type(model) in (KnownModel, GreyBoxModel)
        if known and (extra or not (model.integrator == EULER and model.step_size == 1.0 and model.h == 1.0)):
            return None  # the known model with the drift as its tau_d plans in numpy
        if not known and not (type(model) is LearnedModel
                              and _shaped(_sequential_layers(model.net), MODEL_IN + extra, STATE_DIM)):
            return None
        t = TaskStruct()
        offset, scale = observation_constants(task)
        t.obs_offset[:], t.obs_scale[:], t.obs_bound = offset, scale, OBS_BOUND
        t.target[:], t.weights[:] = task.target, task.weights
        t.change_weight, t.log_offset = task.action_change_weight, DISTANCE_LOG_OFFSET
        t.penalty, t.gamma, t.box[:] = task.termination_penalty, gamma, bounds
        t.diverged_speed, t.diverged_yaw_rate, t.tau_r_max = DIVERGED_SPEED, DIVERGED_YAW_RATE, ACTION_HIGH
        t.model_known = float(known)
        if governor is not None:
            g = governor.params
            t.g_m11, t.g_m22, t.g_m33, t.g_d33 = g.m11, g.m22, g.m33, g.d33
            t.governed, t.cap, t.governor_step = 1.0, governor.margin * governor.limits.yaw_rate, 1.0
        try:
            return cls(t, actor, critic, None if known else model, governor, drift=bool(extra),
                       hull=model if known else None)
        except UserError as exc:  # no compiler, or it failed: the same plans in numpy, slower
            warnings.warn(f"MPBE plans in numpy: its C rollout is not available ({exc})", RuntimeWarning, stacklevel=3)
            return None

    def refresh(self) -> None:
        if self.hull is not None:  # a fitted hull moves after every episode
            p, t = self.hull.params, self.task
            t.m11, t.m22, t.m33, t.d11, t.d22, t.d33 = p.m11, p.m22, p.m33, p.d11, p.d22, p.d33
        self.actor.refresh()
        for head in self.critic:
            head.refresh()
        if self.model is not None:
            self.model.refresh()
            m = self.learned
            self.task.model_in_offset[:] = m.in_offset.tolist()
            self.task.model_in_scale[:] = m.in_scale.tolist()
            self.task.model_out_scale[:] = m.out_scale.tolist()

    def __call__(self, states: np.ndarray, prev_actions: np.ndarray, z: np.ndarray,
                 drift: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
        """(first actions (rows, 2), scores (rows,), diverged count) of the rows of ``states`` repeated per
        sequence; ``drift`` (states, 3), each state's disturbance estimate, with the drift observed."""
        rows = z.shape[1]
        m = rows // states.shape[0]
        if rows != m * states.shape[0] or z.shape[2:] != (2,) or states.shape[1:] != (6,) or prev_actions.shape != (states.shape[0], 2):
            raise ValueError(f"rollout shapes: states {states.shape}, prev_actions {prev_actions.shape}, z {z.shape}")
        if self.folded is not None:  # one plan per state, its drift folded into the first biases
            feats = np.zeros((states.shape[0], DRIFT_DIM)) if drift is None else drift_features(drift)
            parts = []
            for i in range(states.shape[0]):
                for net in (self.actor, self.model, *self.critic):
                    if net is not None:
                        net.fold(feats[i])
                parts.append(self._plan(states[i:i + 1], prev_actions[i:i + 1], z[:, i * m:(i + 1) * m]))
            return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]), sum(p[2] for p in parts)
        return self._plan(states, prev_actions, z)

    def _plan(self, states: np.ndarray, prev_actions: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        rows = z.shape[1]
        m = rows // states.shape[0]
        s = np.ascontiguousarray(np.repeat(states, m, 0), dtype=np.float64)
        prev = np.ascontiguousarray(np.repeat(prev_actions, m, 0), dtype=np.float64)
        zc = np.ascontiguousarray(z, dtype=np.float64)
        d = None if self.governor is None else self.governor.yaw_disturbance
        self.task.has_disturbance, self.task.disturbance = (0.0, 0.0) if d is None else (1.0, float(d))
        first, score = np.empty((rows, 2)), np.empty(rows)
        invalid = self.lib.mpbe_rollout(rows, z.shape[0], s.ctypes.data, prev.ctypes.data, zc.ctypes.data, *self.nets,
                                        first.ctypes.data, score.ctypes.data)
        if invalid < 0:
            raise MemoryError("MPBE's C rollout could not allocate its scratch memory")
        return first, score, int(invalid)
