"""What an export reads (docs/export.md): the trained policy as numbers (:class:`PolicyWeights`, from
a checkpoint's state dict or an actor; its numpy forward), and the run it comes from (:func:`load_run`:
the final actor, the task, the provenance and the final test). torch is imported only where a
checkpoint is loaded."""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fmu.errors import UserError
from fmu.archives import source_date_epoch
from fmu.limits import OperatingLimits, govern
from fmu.task import ACT_DIM, OBS_DIM, BerthTask, observe


TOOL = "usv-berthing rlfd.export"
VARIANTS = ("predictive", "feedthrough")


# ---------------------------------------------------------------- the policy as numbers


@dataclass(frozen=True)
class PolicyWeights:
    """A dense network: per layer W (out, in) and b (out,), float32, and the activation after it."""

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activations: tuple[str, ...]

    @property
    def sizes(self) -> tuple[int, ...]:
        return (self.weights[0].shape[1], *(w.shape[0] for w in self.weights))

    def sha256(self) -> str:
        """sha256 of the float32 little-endian bytes of 0.weight, 0.bias, 2.weight, 2.bias, ... in order."""
        digest = hashlib.sha256()
        for w, b in zip(self.weights, self.biases):
            digest.update(w.astype("<f4").tobytes(order="C"))
            digest.update(b.astype("<f4").tobytes(order="C"))
        return digest.hexdigest()


def policy_from_state_dict(state_dict: Mapping[str, Any], source: str, inputs: int = OBS_DIM) -> PolicyWeights:
    """The actor of ``rlfd.networks.nets.make_actor`` (any hidden sizes): keys ``0.weight``, ``0.bias``, ``2.weight``, ...
    of Linear layers with ReLU between and tanh after the last; ``inputs`` observations (the task's
    ``obs_dim``: 9, or 12 with the drift), 2 outputs, float32."""
    if not isinstance(state_dict, Mapping) or not state_dict:
        raise UserError(f"{source}: the actor weights are not a state_dict")
    keys = set(state_dict)
    n_layers = len(keys) // 2
    expected = {f"{2 * i}.{kind}" for i in range(n_layers) for kind in ("weight", "bias")}
    if keys != expected:
        raise UserError(f"{source}: the actor is not a Linear/ReLU/.../Linear/tanh stack (keys {', '.join(sorted(keys))})")
    weights, biases = [], []
    for i in range(n_layers):
        w, b = (_float32(state_dict[f"{2 * i}.{kind}"], f"{source}: {2 * i}.{kind}") for kind in ("weight", "bias"))
        if w.ndim != 2 or b.shape != (w.shape[0],) or (weights and w.shape[1] != weights[-1].shape[0]):
            raise UserError(f"{source}: layer {2 * i} has shapes {tuple(w.shape)} and {tuple(b.shape)}, which do not chain")
        weights.append(w)
        biases.append(b)
    if weights[0].shape[1] != inputs or weights[-1].shape[0] != ACT_DIM:
        raise UserError(f"{source}: the actor maps {weights[0].shape[1]} inputs to {weights[-1].shape[0]} outputs, "
                        f"expected {inputs} observations to {ACT_DIM} actions")
    return PolicyWeights(tuple(weights), tuple(biases), ("relu",) * (n_layers - 1) + ("tanh",))


def _float32(tensor: Any, name: str) -> np.ndarray:
    if hasattr(tensor, "detach"):
        tensor = tensor.detach().cpu()
    array = np.asarray(tensor)
    if array.dtype != np.float32:
        raise UserError(f"{name}: dtype {array.dtype}, expected float32 weights")
    if not np.all(np.isfinite(array)):
        raise UserError(f"{name}: holds non-finite weights")
    return np.array(array, dtype=np.float32, order="C")


def as_policy(actor: Any, task: BerthTask | None = None) -> PolicyWeights:
    """A PolicyWeights from itself, an ``nn.Module`` (its state_dict) or a state_dict, for ``task``'s
    observation (default the paper's 9 numbers)."""
    inputs = OBS_DIM if task is None else task.obs_dim
    if isinstance(actor, PolicyWeights):
        if actor.sizes[0] != inputs:
            raise UserError(f"actor: it maps {actor.sizes[0]} inputs, expected the task's {inputs} observations")
        return actor
    state_dict = actor.state_dict() if hasattr(actor, "state_dict") else actor
    return policy_from_state_dict(state_dict, "actor", inputs)


def policy_numpy(policy: PolicyWeights, task: BerthTask, state: np.ndarray, prev_action: np.ndarray,
                 governor: float | None = None, yaw_disturbance: Any = None, drift: Any = None) -> np.ndarray:
    """What the FMU computes, in numpy (float64): the env's observation (``fmu.task.observe``: clip,
    float32 cast; with the task's ``observe_drift`` of the disturbance estimate ``drift``, (..., 3) in
    N, N, N m, zero when None), then the network in double on the float32 weights
    (``rlfd.networks.nets.mlp_forward``), then with ``governor`` (a yaw-rate cap, rad/s) the rate governor at
    the paper's hull, with the yaw moment ``yaw_disturbance`` (N m) added to its prediction if given."""
    from rlfd.networks.nets import ACTIVATIONS, mlp_forward

    network = mlp_forward([(w.T, b, ACTIVATIONS[activation])
                           for w, b, activation in zip(policy.weights, policy.biases, policy.activations)])
    action = network(observe(state, prev_action, task, drift).astype(np.float64))
    if governor is None:
        return action
    return governed(np.asarray(state, dtype=float), np.clip(action, -1.0, 1.0), governor, yaw_disturbance)


def governed(state: Any, action: Any, cap: float, yaw_disturbance: Any = None) -> Any:
    """``fmu.limits.govern`` at a yaw-rate cap (rad/s) instead of a margin times the task's limit."""
    return govern(state, action, OperatingLimits(yaw_rate=cap), margin=1.0, yaw_disturbance=yaw_disturbance)


# ---------------------------------------------------------------- the run: checkpoint, task, provenance


@dataclass(frozen=True)
class RunPolicy:
    """What an export needs from a run directory."""

    policy: PolicyWeights
    task: BerthTask
    provenance: dict[str, Any]
    governor: float | None = None  # the yaw-rate cap (rad/s) of a run trained with the rate governor
    governor_estimate: bool = False  # the governor adds its one-step yaw-moment estimate


def load_run(run_dir: str | os.PathLike) -> RunPolicy:
    """The run's final actor (``rlfd.runs.checkpoint.final_actor_state``: ``checkpoints/last.pt`` loaded with
    ``torch.load(weights_only=True)``), its task (the harbor's target, the fixed observation
    scales and whether it observes the drift) and its provenance."""
    from fmu.harbor.harbor import resolve_harbor
    from rlfd.runs.checkpoint import final_actor_state
    from fmu.task import task_from_harbor
    from rlfd.config import load_run_config
    from rlfd.envs.factory import trained_from

    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    path, actor_state, episodes = final_actor_state(run_dir, cfg)
    harbor = resolve_harbor(cfg.harbor)
    task = task_from_harbor(harbor, observe_drift=cfg.observe_drift)
    policy = policy_from_state_dict(actor_state, str(path), task.obs_dim)
    governor = cfg.governor_margin * task.limits.yaw_rate if cfg.limit_handling == "governor" else None
    provenance = {
        "algorithm": cfg.algo,
        **trained_from(cfg),  # a run from the approach region has no case of its own
        "seed": cfg.seed,
        "episodes": episodes,
        "backend": cfg.backend,
        "harbor": harbor.name,
        "run": run_dir.resolve().name,
        "limit_handling": cfg.limit_handling,
        **_test_result(run_dir / "evaluations.csv", episodes),
    }
    return RunPolicy(policy, task, provenance, governor, cfg.governor_estimate)


def _test_result(path: Path, episodes: int) -> dict[str, Any]:
    """The evaluation row of ``evaluations.csv`` at ``episodes`` (else the latest before it), if any:
    its complete rows (``rlfd.training.callbacks.read_rows``; a damaged file is a UserError)."""
    from rlfd.training.callbacks import METRICS_HEADER, read_rows

    rows = [dict(zip(METRICS_HEADER, r)) for r in read_rows(path) if int(r[0]) <= episodes]
    if not rows:
        return {"test_episode": None, "test_return": None, "test_success": None, "test_final_distance": None}
    row = max(rows, key=lambda r: int(r["episode"]))
    return {"test_episode": int(row["episode"]), "test_return": float(row["return"]),
            "test_success": float(row["success"]), "test_final_distance": float(row["final_distance"])}


def full_provenance(policy: PolicyWeights, provenance: Mapping[str, Any] | None, feedthrough: bool = False,
                    governor: float | None = None, governor_estimate: bool = False,
                    observe_drift: bool = False) -> dict[str, Any]:
    """Run provenance plus the variant, the governor's cap and estimate, whether it observes the drift,
    the weights hash, the network, the tool and the generation date."""
    return {
        "algorithm": "unknown", "case": None, "seed": None, "episodes": None, "test_return": None,
        **(provenance or {}),
        "variant": VARIANTS[int(feedthrough)],
        "yaw_rate_cap": governor,
        "governor_estimate": bool(governor_estimate),
        "observe_drift": bool(observe_drift),
        "weights_sha256": policy.sha256(),
        "network": "-".join(map(str, policy.sizes)) + " " + ",".join(policy.activations),
        "generation_tool": TOOL,
        "generation_date": generation_date(),
    }


def generation_date() -> str:
    """UTC now, or ``$SOURCE_DATE_EPOCH`` for reproducible builds (:func:`fmu.archives.source_date_epoch`, which
    refuses a malformed value in one line), as xs:dateTime (docs/export.md)."""
    epoch = source_date_epoch()
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime() if epoch is None else time.gmtime(epoch))
