"""A trained actor as an ONNX graph (docs/export.md): the observation of the task core
(``fmu.task.state_features`` with the task's constants, then the clip), the network and, for a
governed run, the rate governor, as one torch module exported to ONNX with its provenance."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from fmu.errors import UserError
from fmu.files import scratch_folder
from fmu.task import DRIFT_DIM, OBS_BOUND, BerthTask, observation_constants
from fmu.vessel import ACTION_NAMES, STATE_NAMES
from rlfd.export.output import _atomic_output
from rlfd.export.policy import PolicyWeights, as_policy, full_provenance, governed

TORCH_CACHE_ENV = "TORCHINDUCTOR_CACHE_DIR"  # where torch._dynamo, on import, makes its compile cache


def make_torch_actor(policy: PolicyWeights) -> Any:
    """The torch ``nn.Sequential`` of a PolicyWeights (float32, eval mode)."""
    import torch
    from torch import nn

    layers: list[nn.Module] = []
    for w, b, activation in zip(policy.weights, policy.biases, policy.activations):
        linear = nn.Linear(w.shape[1], w.shape[0])
        with torch.no_grad():
            linear.weight.copy_(torch.from_numpy(w))
            linear.bias.copy_(torch.from_numpy(b))
        layers += [linear, {"relu": nn.ReLU, "tanh": nn.Tanh, "identity": nn.Identity}[activation]()]
    return nn.Sequential(*layers).eval()


def onnx_graph_module(policy: PolicyWeights, task: BerthTask, governor: float | None = None,
                      governor_estimate: bool = False) -> Any:
    """(state (N, 6), prev_action (N, 2)[, disturbance]) -> action (N, 2), float32: the observation inside the graph.

    The observation is the task core's (``fmu.task.state_features`` with the task's
    ``observation_constants`` as buffers, then the clip to +-OBS_BOUND), computed in float32; with
    ``governor`` (a yaw-rate cap, rad/s) the action then passes ``fmu.limits.govern``. The inputs after
    the first two (:func:`onnx_input_names`): with the task's ``observe_drift``, ``drift`` (N, 3), the
    disturbance that explains the last step in N, N, N m (``fmu.limits.disturbance_estimate``, 0 at the
    first), which the observation ends in (``fmu.task.drift_features``) and whose yaw entry the governor
    adds with ``governor_estimate``; else with ``governor_estimate``, ``yaw_disturbance`` (N,) in N m
    (``fmu.limits.yaw_disturbance_estimate``).
    """
    import torch
    from torch import nn

    from fmu.task import drift_features, state_features

    offset, scale = observation_constants(task)
    drift = task.observe_drift
    if governor_estimate and governor is None:
        raise UserError("the governor's estimate needs the governor (a yaw-rate cap)", field="governor_estimate")

    class ObservingActor(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.actor = make_torch_actor(policy)
            self.register_buffer("offset", torch.tensor(offset))
            self.register_buffer("scale", torch.tensor(scale))

        def act(self, state: torch.Tensor, prev_action: torch.Tensor, disturbance: Any = None) -> torch.Tensor:
            extra = torch.cat([prev_action, drift_features(disturbance)], -1) if drift else prev_action
            obs = state_features(state, extra, self.offset, self.scale)
            action = self.actor(obs.clamp(-OBS_BOUND, OBS_BOUND))  # the env's clip (fmu.task.OBS_BOUND)
            if governor is None:
                return action
            yaw_disturbance = None
            if governor_estimate:
                yaw_disturbance = disturbance[..., 2] if drift else disturbance
            return governed(state, action.clamp(-1.0, 1.0), governor, yaw_disturbance)

        def forward(self, state: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
            return self.act(state, prev_action)

    class EstimatingActor(ObservingActor):
        def forward(self, state: torch.Tensor, prev_action: torch.Tensor,  # type: ignore[override]
                    disturbance: torch.Tensor) -> torch.Tensor:
            return self.act(state, prev_action, disturbance)

    return (EstimatingActor() if drift or governor_estimate else ObservingActor()).eval()


def onnx_input_names(task: BerthTask, governor_estimate: bool = False) -> list[str]:
    """The ONNX graph's inputs: state, prev_action, then ``drift`` (N, 3) for a task that observes the drift,
    else ``yaw_disturbance`` (N,) with the governor's estimate."""
    names = ["state", "prev_action"]
    if task.observe_drift:
        return [*names, "drift"]
    return [*names, "yaw_disturbance"] if governor_estimate else names


@contextlib.contextmanager
def _torch_cache_of_its_own() -> Iterator[None]:
    """torch's ONNX exporter imports torch._dynamo, which makes its compile cache ``$TMPDIR/torchinductor_USER``
    and leaves it there; an export compiles nothing into it, so unless ``$TORCHINDUCTOR_CACHE_DIR`` is set the
    export gets a temporary one, removed after it (docs/reliability.md: a command leaves nothing in $TMPDIR)."""
    if TORCH_CACHE_ENV in os.environ:
        yield
        return
    with scratch_folder("usv-berthing-torch-") as folder:
        os.environ[TORCH_CACHE_ENV] = str(folder)
        try:
            yield
        finally:
            os.environ.pop(TORCH_CACHE_ENV, None)


def actor_to_onnx(actor: Any, task: BerthTask, out_path: str | os.PathLike,
                  provenance: Mapping[str, Any] | None = None, governor: float | None = None,
                  governor_estimate: bool = False) -> Path:
    """Write the actor with its observation (and ``governor``, a yaw-rate cap in rad/s, if given, with
    ``governor_estimate`` its third input) as ONNX (torch.onnx, dynamo exporter), provenance as metadata."""
    import logging
    import warnings

    import torch

    policy = as_policy(actor, task)
    info = full_provenance(policy, provenance, governor=governor, governor_estimate=governor_estimate,
                           observe_drift=task.observe_drift)
    module = onnx_graph_module(policy, task, governor, governor_estimate)
    names = onnx_input_names(task, governor_estimate)
    shapes = {"state": (2, len(STATE_NAMES)), "prev_action": (2, len(ACTION_NAMES)), "drift": (2, DRIFT_DIM),
              "yaw_disturbance": (2,)}
    example = tuple(torch.zeros(shapes[name]) for name in names)
    batch = torch.export.Dim("batch")
    onnx_logger = logging.getLogger("torch.onnx")
    level = onnx_logger.level
    with _atomic_output(out_path, ".onnx") as partial, warnings.catch_warnings(), _torch_cache_of_its_own():
        warnings.simplefilter("ignore")
        onnx_logger.setLevel(logging.ERROR)
        try:
            program = torch.onnx.export(module, example, input_names=names,
                                        output_names=["action"], dynamic_shapes=tuple({0: batch} for _ in names),
                                        dynamo=True, verbose=False)
        except ImportError as exc:
            raise UserError(f"ONNX export needs the 'onnx' extra (pip install 'usv-berthing[onnx]'): {exc}") from None
        finally:
            onnx_logger.setLevel(level)
        model = program.model_proto
        governed_text = (f"then the rate governor (tau_r keeps the next |r| within {governor:.6g} rad/s, fmu.task.govern); "
                         if governor is not None else "")
        if governor_estimate:
            governed_text += ("its prediction adds " + ("drift[:, 2]" if task.observe_drift else "yaw_disturbance (N,)")
                              + ", the yaw moment in N m that explained the last step "
                                "(fmu.task.yaw_disturbance_estimate; 0 at the first); ")
        observed = "state, prev_action, drift" if task.observe_drift else "state, prev_action"
        drift_text = ("drift = [tau_d_u, tau_d_v, tau_d_r] (N, N, N m), the disturbance that explains the last step "
                      "(fmu.task.disturbance_estimate; 0 at the first), " if task.observe_drift else "")
        model.doc_string = (f"usv-berthing berthing controller: action = mu(observation({observed})); "
                            + governed_text + "state = [u, v, r, X, Y, psi] (SI, rad), prev_action = [tau_u, tau_r] applied at the "
                            "previous step (0 at the first), " + drift_text + "float32; see docs/export.md")
        for key, value in {**info, "provenance": json.dumps(info, sort_keys=True)}.items():
            entry = model.metadata_props.add()
            entry.key, entry.value = key, "" if value is None else str(value)
        import onnx

        onnx.save_model(model, str(partial))
    return Path(out_path)
