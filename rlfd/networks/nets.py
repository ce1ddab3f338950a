"""The networks of section 5: actor 1x30 ReLU + tanh, fused twin critics 2x100 ReLU, dynamics model 2x100 ReLU.

The actor is a plain ``nn.Sequential`` (state_dict keys ``0.weight`` (30, 9), ``0.bias`` (30,),
``2.weight`` (2, 30), ``2.bias`` (2,); wider or deeper with the ``actor_hidden`` setting, keys ``0.``, ``2.``,
``4.`` ... one Linear per layer) over the 9-number observation of ``fmu.task.observation`` (the task core);
the observation scaling lives there, not in the network. The critics hold all heads in stacked
weight tensors and evaluate them in one ``torch.baddbmm`` per layer.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from fmu.task import ACT_DIM, OBS_DIM
from rlfd.config import ACTOR_HIDDEN
from rlfd.networks.output_layer import output_layer

CRITIC_HIDDEN = 100
MODEL_HIDDEN = 100


def make_actor(obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM, hidden: Sequence[int] = ACTOR_HIDDEN) -> nn.Sequential:
    """mu_theta(s): (Linear -> ReLU) per width of ``hidden``, then Linear -> tanh (paper section 5: one layer of 30).
    The layers are made, and their weights drawn, first to last."""
    sizes = [obs_dim, *hidden]
    body = [m for fan_in, fan_out in zip(sizes[:-1], sizes[1:]) for m in (nn.Linear(fan_in, fan_out), nn.ReLU())]
    return nn.Sequential(*body, nn.Linear(sizes[-1], act_dim), nn.Tanh())


def actor_widths(state_dict: Any) -> tuple[int, ...] | None:
    """The hidden widths of a :func:`make_actor` state_dict (``0.weight`` (30, 9), ``2.weight`` (2, 30): (30,)),
    or None where its keys are not that stack's."""
    shapes = []
    while hasattr(weight := state_dict.get(f"{2 * len(shapes)}.weight"), "shape") and len(weight.shape) == 2:
        shapes.append(tuple(weight.shape))
    return tuple(out for out, _ in shapes[:-1]) if len(shapes) >= 2 else None


class EnsembleCritic(nn.Module):
    """n critics Q_j(s, a), 2 hidden layers each, computed together: forward returns (n, B)."""

    def __init__(self, n: int = 2, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM, hidden: int = CRITIC_HIDDEN):
        super().__init__()
        sizes = [obs_dim + act_dim, hidden, hidden, 1]
        self.n = n
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(fan_in)  # nn.Linear's default initialisation
            self.weights.append(nn.Parameter(torch.empty(n, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, act], -1).expand(self.n, -1, -1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = torch.relu(x)
        return x.squeeze(-1)

    def values(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """``forward`` under torch.no_grad() (:func:`ensemble_layers`, the same numbers): the targets' evaluation."""
        return ensemble_layers(self, obs, act)[-1].squeeze(-1)

    def q1(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """The first head alone, (B,): what the actor ascends (eq. 18, 35). Its weights are detached, so a
        loss built on it moves only the actor (and backward skips the critic's weight gradients)."""
        x = torch.cat([obs, act], -1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.addmm(b[0].detach(), x, w[0].detach())
            if i < last:
                x = torch.relu(x)
        return x.squeeze(-1)


NumpyLayer = tuple[np.ndarray, np.ndarray, Callable[[np.ndarray], np.ndarray] | None]  # W (in, out), b, activation


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray] | None] = {"relu": _relu, "tanh": np.tanh, "identity": None}


def mlp_forward(layers: Sequence[NumpyLayer]) -> Callable[[np.ndarray], np.ndarray]:
    """The one numpy forward pass of a dense network: per layer x = act(x @ W + b).

    ``W`` is (in, out), typically the transposed view of a torch weight; float32 weights with
    float64 inputs compute in float64. Used by MPBE and acting (:func:`numpy_mlp`), the learned
    model's numpy forward and ``rlfd.export.export.policy_numpy``.
    """
    ops = tuple(layers)

    def forward(x: np.ndarray) -> np.ndarray:
        for w, b, activation in ops:
            x = x @ w + b
            if activation is not None:
                x = activation(x)
        return x

    return forward


class ParameterMirror:
    """float64 copies of float32 parameter views, for numpy passes on float64 inputs (MPBE's plans).

    ``copy(view)`` registers a view and returns its float64 copy in the same memory layout;
    ``refresh()`` copies the live values in (after optimiser steps, soft updates, a fit). A product
    of float64 inputs with the copy equals the mixed-dtype product with the float32 view bit for bit
    (numpy casts float32 to float64 exactly, then makes the same BLAS call), but the cast is made
    once per refresh instead of on every call (docs/benchmarks.md, "MPBE's label")."""

    def __init__(self) -> None:
        self.pairs: list[tuple[np.ndarray, np.ndarray]] = []

    def copy(self, view: np.ndarray) -> np.ndarray:
        mirrored = view.astype(np.float64)  # order "K": a transposed view stays transposed
        self.pairs.append((view, mirrored))
        return mirrored

    def refresh(self) -> None:
        for view, mirrored in self.pairs:
            np.copyto(mirrored, view)


def _mirrored(array: np.ndarray, mirror: ParameterMirror | None) -> np.ndarray:
    return array if mirror is None else mirror.copy(array)


def dense_layers(seq: nn.Module) -> list[tuple[nn.Linear, type[nn.Module] | None]] | None:
    """(Linear, the ReLU or Tanh class after it or None) per layer of an ``nn.Sequential`` made only of
    biased ``nn.Linear`` layers, each followed by at most one ReLU or Tanh; None for anything else
    (a subclass included: its forward may differ). What :func:`numpy_mlp` and MPBE's C rollout evaluate."""
    if type(seq) is not nn.Sequential:
        return None
    layers: list[list] = []
    for mod in seq:
        if type(mod) is nn.Linear and mod.bias is not None:
            layers.append([mod, None])
        elif type(mod) in (nn.ReLU, nn.Tanh) and layers and layers[-1][1] is None:
            layers[-1][1] = type(mod)
        else:
            return None
    return [(linear, act) for linear, act in layers] or None


def numpy_mlp(seq: nn.Sequential, mirror: ParameterMirror | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """The same network evaluated in numpy (:func:`mlp_forward`) on zero-copy views of its live parameters,
    or on their float64 copies in ``mirror`` (then refresh the mirror before use).

    Optimiser steps, soft updates and ``load_state_dict`` all write the parameters in place, so the
    views always show the current weights. For MPBE's small per-step batches numpy's per-call
    overhead is a fraction of torch's.
    """
    layers = dense_layers(seq)
    if layers is None:
        raise AssertionError(f"numpy_mlp: not a Sequential of biased Linear layers with ReLU/Tanh: {seq}")
    return mlp_forward([(_mirrored(linear.weight.detach().numpy().T, mirror), _mirrored(linear.bias.detach().numpy(), mirror),
                         None if act is None else (_relu if act is nn.ReLU else np.tanh)) for linear, act in layers])


def numpy_critic(critic: EnsembleCritic) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``critic.forward`` in numpy on views of its live parameters: (n, B)."""
    layers = [(w.detach().numpy(), b.detach().numpy()) for w, b in zip(critic.weights, critic.biases)]

    def forward(obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        x = np.concatenate([obs, act], -1)[None]
        for i, (w, b) in enumerate(layers):
            x = np.matmul(x, w) + b
            if i < len(layers) - 1:
                x = np.maximum(x, 0.0)
        return x[..., 0]

    return forward


def make_model(in_dim: int, out_dim: int, hidden: int = MODEL_HIDDEN) -> nn.Sequential:
    """f_hat's network: 2 x 100 ReLU (paper section 5)."""
    return nn.Sequential(
        nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, out_dim)
    )


# ---- hand-derived gradients (docs/benchmarks.md, "Learner update") ------------------------------
# Autograd records a graph of ~30 nodes per loss and walks it back; at our sizes that bookkeeping costs
# more than the matrix products. The functions below run, under no_grad, the very kernels autograd's
# backward formulas run (baddbmm/addmm backward = bmm/mm of the same operands and layouts, relu's
# threshold_backward, tanh_backward, sum_to as sum(dim, keepdim)), in the same order of accumulation,
# so the gradients are bit-identical to loss.backward()'s; tests/test_learners.py checks it. Call them under
# torch.no_grad() (one context per step: entering one costs as much as a small kernel).
_threshold_backward = torch.ops.aten.threshold_backward.grad_input
_tanh_backward = torch.ops.aten.tanh_backward


def _relu_backward_(g: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
    """ReLU's ``threshold_backward(g, act, 0)`` written into ``g`` itself (a product made for it): the same
    kernel and numbers without a new tensor."""
    return _threshold_backward(g, act, 0, grad_input=g)


def layers(net: nn.Module) -> list[torch.Tensor]:
    """``list(net.parameters())``, kept on the module (ParameterList and Sequential indexing cost microseconds a
    call; the parameter objects themselves never change: optimiser steps, soft updates and
    ``load_state_dict`` write them in place). Actor: W0, b0, W2, b2 (more with ``actor_hidden``); critic: W1, W2, W3,
    b1, b2, b3."""
    cached = net.__dict__.get("_layers")
    if cached is None:
        cached = net.__dict__["_layers"] = list(net.parameters())
    return cached


def mean_grad(n: int) -> float:
    """d mean(x) / dx_i as autograd forms it: float32 1 / n (the float64 scalar holds it exactly)."""
    return float(np.float32(1.0) / np.float32(n))


def td_grads(critic: EnsembleCritic, obs: torch.Tensor, act: torch.Tensor, y: torch.Tensor,
             count: int | None = None) -> list[torch.Tensor]:
    """Gradients of ``sum_j mean_i (Q_j(s_i, a_i) - y_i)^2`` (eq. 19 / 25 / 38) w.r.t. ``critic.parameters()``.

    ``count`` is the number of samples each mean runs over (default: the batch; MP-DDPG SM & BC's two
    halves, eq. 30, each their own half)."""
    params = layers(critic)
    ws = params[:len(params) // 2]
    *acts, x = ensemble_layers(critic, obs, act)
    last = len(ws) - 1
    # d/dq of mean((q - y)^2) = (1/count) * (2 (q - y)), pow and mean backward; times 2 is exact
    g = torch.sub(x.squeeze(-1), y).mul_(2.0 * mean_grad(count or y.shape[0])).unsqueeze(-1)
    gw: list[torch.Tensor] = [None] * len(ws)  # type: ignore[list-item]
    gb: list[torch.Tensor] = [None] * len(ws)  # type: ignore[list-item]
    for i in range(last, -1, -1):
        gw[i] = _bmm(acts[i].transpose(1, 2), g)  # baddbmm backward, batch2
        gb[i] = g.sum(1, keepdim=True)  # the bias's broadcast, summed back (autograd's sum_to)
        if i > 0:
            g = _relu_backward_(_bmm(g, ws[i].transpose(1, 2)), acts[i])  # batch1, then relu
    return gw + gb


def ensemble_layers(critic: EnsembleCritic, obs: torch.Tensor, act: torch.Tensor) -> list[torch.Tensor]:
    """``critic.forward`` under no_grad, layer by layer: [the input (n, B, in), the hidden activations, the
    output (n, B, 1)], ReLU in place (the same kernels and numbers as ``forward``)."""
    params = layers(critic)
    ws, bs = params[:len(params) // 2], params[len(params) // 2:]
    x = torch.cat([obs, act], -1).expand(critic.n, -1, -1)
    outs = [x]
    last = len(ws) - 1
    for i, (w, b) in enumerate(zip(ws, bs)):
        if i < last:
            x = torch.relu_(torch.baddbmm(b, x, w))  # in place: baddbmm's backward needs its operands, not its result
        else:
            x = output_layer(b, x, w)  # baddbmm's bits, faster (rlfd.networks.output_layer)
        outs.append(x)
    return outs


def _bmm(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``torch.bmm(a, b)`` bit for bit, faster on the output layer's shapes (eq. 38): MKL's batched gemm takes
    3-7x the plain products' time when the inner or the output dimension is 1 (docs/benchmarks.md). Two or
    more heads with a single output column run head by head through ``torch.mm`` (the same bits); with a
    single inner term (an outer product per head) as ``a * b + 0``: each entry is one rounded product, and
    the batched gemm forms it as 0 + a_i b_j, so that a zero product is +0 (tests/test_learners.py)."""
    if a.shape[0] == 1 or (a.shape[2] != 1 and b.shape[2] != 1):
        return torch.bmm(a, b)
    if a.shape[2] == 1:
        return torch.mul(a, b).add_(0.0)
    out = torch.empty(a.shape[0], a.shape[1], b.shape[2])
    for j in range(a.shape[0]):
        torch.mm(a[j], b[j], out=out[j])
    return out


def actor_forward(actor: nn.Sequential, obs: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
    """mu(s) as ``actor(obs)`` computes it (F.linear = addmm(b, x, W^T)); returns (the hidden layers' outputs, mu)
    for :func:`actor_grads`."""
    params = layers(actor)
    hidden = []
    x = obs
    for w, b in zip(params[:-2:2], params[1:-2:2]):
        x = torch.relu_(torch.addmm(b, x, w.t()))
        hidden.append(x)
    return hidden, torch.tanh(torch.addmm(params[-1], x, params[-2].t()))


def q1_action_grad(critic: EnsembleCritic, obs: torch.Tensor, mu: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """dL/dmu for L with dL/dQ_1(s, mu) = ``g`` (B,), the critic's weights held fixed (``EnsembleCritic.q1``)."""
    params = layers(critic)
    ws, bs = [w[0] for w in params[:len(params) // 2]], [b[0] for b in params[len(params) // 2:]]
    x = torch.cat([obs, mu], -1)
    acts = [x]
    last = len(ws) - 1
    for i, (w, b) in enumerate(zip(ws[:last], bs[:last])):  # the hidden layers (Q_1 itself is not needed)
        x = torch.relu_(torch.addmm(b, x, w))
        acts.append(x)
    g = g.unsqueeze(-1)
    for i in range(last, -1, -1):
        g = torch.mm(g, ws[i].t())  # addmm backward, mat1 (mm_mat1_backward, row-major input)
        if i > 0:
            g = _relu_backward_(g, acts[i])
    return g.narrow(-1, obs.shape[-1], mu.shape[-1])  # cat backward


def actor_grads(actor: nn.Sequential, obs: torch.Tensor, hidden: list[torch.Tensor], mu: torch.Tensor,
                g_mu: torch.Tensor) -> list[torch.Tensor]:
    """Gradients w.r.t. ``actor.parameters()`` (W0, b0, W2, b2, ...) of a loss with dL/dmu = ``g_mu`` (B, 2),
    ``hidden`` the outputs :func:`actor_forward` returned, from the output layer back."""
    ws = layers(actor)[::2]
    inputs = [obs, *hidden]
    g = _tanh_backward(g_mu, mu)
    grads: list[torch.Tensor] = []
    for i in range(len(ws) - 1, -1, -1):
        # W: mm_mat2_backward of the column-major W^T, transposed back; b: sum_to
        grads[:0] = [torch.mm(g.t(), inputs[i]), g.sum(0, keepdim=True).view(-1)]
        if i > 0:
            g = _relu_backward_(torch.mm(g, ws[i]), inputs[i])
    return grads


def mlp_mse_grads(seq: nn.Sequential, x: torch.Tensor, target: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
    """Gradients w.r.t. ``seq.parameters()`` of ``mean((seq(x) - target)^2)`` for a Linear/ReLU stack whose
    input needs no gradient (f_hat, eq. 22), and the error ``seq(x) - target``."""
    linears = [m for m in seq if isinstance(m, nn.Linear)]
    assert len(linears) + len([m for m in seq if isinstance(m, nn.ReLU)]) == len(seq), "Linear/ReLU stacks only"
    acts = [x]
    for i, lin in enumerate(linears):
        x = torch.addmm(lin.bias, x, lin.weight.t())
        if i < len(linears) - 1:
            x = torch.relu_(x)
            acts.append(x)
    err = torch.sub(x, target)
    g = torch.mul(err, 2.0 * mean_grad(err.numel()))
    grads: list[torch.Tensor] = []
    for i in range(len(linears) - 1, -1, -1):
        grads[:0] = [torch.mm(g.t(), acts[i]), g.sum(0, keepdim=True).view(-1)]  # W, b (as in actor_grads)
        if i > 0:
            g = _relu_backward_(torch.mm(g, linears[i].weight), acts[i])
    return grads, err
