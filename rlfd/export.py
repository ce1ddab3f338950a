"""Export a trained actor as a standalone FMI 2.0 Co-Simulation FMU (``BerthingController``) or as ONNX.

The FMU is native C (``fmu/c/controller`` behind the generic wrapper of ``fmu/c/common``) with the
weights generated into ``policy_weights.h`` as ``static const double`` arrays: no Python or torch at
run time. Inputs u, v, r, X, Y, psi; outputs tau_u, tau_r; the previous action of the observation
is FMU state (locals prev_tau_u, prev_tau_r), always the action the FMU output; parameters
tau_u_max, tau_r_max saturate the outputs. Two variants (docs/export.md, "Any master"):

- ``predictive`` (default): no direct feedthrough; doStep predicts s_k from its inputs s_{k-1} and
  the action it output, with the vessel's eq. (5) (hull parameters m11 ... d33, h, integrator,
  default the paper's hull), and outputs mu(s_hat_k): the same closed loop in Gauss-Seidel and
  Jacobi masters (ours, libcosim, fmpy's simulate_ssp);
- ``feedthrough`` (``berth export --feedthrough``): outputs mu(s) of the current inputs, which
  only a Gauss-Seidel master orders without delay.

A run trained with the rate governor (``limit_handling = "governor"``, ``fmu.task.govern``) exports
with it in the action path of both the FMU (``fmu/c/controller/governor.h``; parameters
``yaw_rate_cap`` and ``governor_step`` beside the hull's) and the ONNX graph: the controller keeps the
yaw-rate limit without Python. With the governor's estimate (``governor_estimate``: trained with it, or
``berth export --governor-estimate``) the governor adds the yaw moment that explained the last step
(``fmu.task.yaw_disturbance_estimate``, a current's or wind's tau_d_r): the FMU keeps that step in its
state; the ONNX graph takes the estimate as a third input, ``yaw_disturbance``. A run trained with
``observe_drift`` observes the disturbance that explains that step (``fmu.task.disturbance_estimate``,
C: ``fmu/c/controller/estimate.h``; 12 inputs): the FMU computes it from the same remembered step, the
ONNX graph takes it as its third input, ``drift`` (docs/export.md).

The observation has one home, the task core ``fmu/task.py``: the C code (``fmu/c/controller/observation.h``)
computes its layout with the offsets, scales, clip and float32 rounding that :func:`weights_header`
writes from ``fmu.task.observation_c_defines``, exactly as ``fmu.task.observe`` does (the env's
observation), and the network in double on the float32 weights (torch differs by its float32
rounding only).

The ONNX graph contains the same observation (``fmu.task.state_features`` with the task's
constants, then the clip): inputs ``state`` (N, 6) and ``prev_action`` (N, 2), output ``action``
(N, 2), all float32. Both carry provenance (algorithm, case, seed, episodes, test
return, weights hash). See docs/export.md.

torch is imported only where a checkpoint is loaded or ONNX is written, so code generation and
:func:`read_provenance` (from ``fmu.annotations``) work without it.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from collections.abc import Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from fmu.build import C_DIR, build_fmu, created_folder
from fmu.annotations import PROVENANCE
from fmu.errors import UserError
from fmu.files import atomic_output
from fmu.platforms import note_skipped, resolve_platforms
from fmu.task import (
    ACT_DIM,
    DRIFT_DIM,
    OBS_BOUND,
    OBS_DIM,
    BerthTask,
    OperatingLimits,
    govern,
    observation_c_defines,
    observation_constants,
    observe,
)
from fmu.vessel import ACTION_NAMES, STATE_NAMES

MODEL_IDENTIFIER = "BerthingController"
TOOL = "usv-berthing rlfd.export"
FORMATS = {".fmu": "fmu", ".onnx": "onnx"}
CONTROLLER_DIR = C_DIR / "controller"  # fmu's C sources, where the installed fmu package keeps them
CONTROLLER_SOURCES = tuple(CONTROLLER_DIR / name for name in ("model.c", "config.h", "observation.h", "governor.h",
                                                              "estimate.h"))
WEIGHTS_HEADER = "policy_weights.h"
_ACTIVATIONS = {"identity": "ACTIVATION_IDENTITY", "relu": "ACTIVATION_RELU", "tanh": "ACTIVATION_TANH"}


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
    """The actor of ``rlfd.nets.make_actor`` (any hidden sizes): keys ``0.weight``, ``0.bias``, ``2.weight``, ...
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
    (``rlfd.nets.mlp_forward``), then with ``governor`` (a yaw-rate cap, rad/s) the rate governor at
    the paper's hull, with the yaw moment ``yaw_disturbance`` (N m) added to its prediction if given."""
    from rlfd.nets import ACTIVATIONS, mlp_forward

    network = mlp_forward([(w.T, b, ACTIVATIONS[activation])
                           for w, b, activation in zip(policy.weights, policy.biases, policy.activations)])
    action = network(observe(state, prev_action, task, drift).astype(np.float64))
    if governor is None:
        return action
    return governed(np.asarray(state, dtype=float), np.clip(action, -1.0, 1.0), governor, yaw_disturbance)


def governed(state: Any, action: Any, cap: float, yaw_disturbance: Any = None) -> Any:
    """``fmu.task.govern`` at a yaw-rate cap (rad/s) instead of a margin times the task's limit."""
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
    """The run's final actor (``rlfd.checkpoint.final_actor_state``: ``checkpoints/last.pt`` loaded with
    ``torch.load(weights_only=True)``), its task (the harbor's target, the fixed observation
    scales and whether it observes the drift) and its provenance."""
    from fmu.harbor import resolve_harbor
    from rlfd.checkpoint import final_actor_state
    from fmu.task import task_from_harbor
    from rlfd.config import TrainConfig

    run_dir = Path(run_dir)
    cfg = TrainConfig.load(run_dir / "config.json")
    path, actor_state, episodes = final_actor_state(run_dir, cfg)
    harbor = resolve_harbor(cfg.harbor)
    task = task_from_harbor(harbor, observe_drift=cfg.observe_drift)
    policy = policy_from_state_dict(actor_state, str(path), task.obs_dim)
    governor = cfg.governor_margin * task.limits.yaw_rate if cfg.limit_handling == "governor" else None
    provenance = {
        "algorithm": cfg.algo,
        "case": cfg.case,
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
    its complete rows (``rlfd.callbacks.read_rows``; a damaged file is a UserError)."""
    from rlfd.callbacks import METRICS_HEADER, read_rows

    rows = [dict(zip(METRICS_HEADER, r)) for r in read_rows(path) if int(r[0]) <= episodes]
    if not rows:
        return {"test_episode": None, "test_return": None, "test_success": None, "test_final_distance": None}
    row = max(rows, key=lambda r: int(r["episode"]))
    return {"test_episode": int(row["episode"]), "test_return": float(row["return"]),
            "test_success": float(row["success"]), "test_final_distance": float(row["final_distance"])}


VARIANTS = ("predictive", "feedthrough")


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
    """UTC now, or ``$SOURCE_DATE_EPOCH`` for reproducible builds, as xs:dateTime."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    seconds = int(epoch) if epoch and epoch.isdigit() else time.time()
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(seconds))


# ---------------------------------------------------------------- the FMU


def weights_header(policy: PolicyWeights, task: BerthTask, weights_sha256: str, feedthrough: bool = False,
                   governor: bool = False, governor_estimate: bool = False) -> str:
    """``policy_weights.h``: the variant, network sizes, activations, weights and the observation
    constants of the task core (``fmu.task.observation_c_defines``, used by observation.h)."""
    sizes = policy.sizes

    def array(name: str, values: np.ndarray) -> list[str]:
        numbers = [repr(float(x)) for x in values.reshape(-1)]  # float32 -> double is exact; repr round-trips
        rows = [", ".join(numbers[i:i + 6]) for i in range(0, len(numbers), 6)]
        return [f"static const double {name}[{len(numbers)}] = {{", *(f"    {row}," for row in rows), "};"]

    lines = [
        f"/* Generated by {TOOL} from a trained actor: do not edit. Weights sha256 {weights_sha256}. */",
        "#ifndef POLICY_WEIGHTS_H",
        "#define POLICY_WEIGHTS_H",
        "",
        "/* 1: no feedthrough, predicts s_k with eq. (5) in doStep; 0: direct feedthrough (docs/export.md) */",
        f"#define CONTROLLER_PREDICTIVE {0 if feedthrough else 1}",
        "/* 1: the rate governor in the action path (governor.h, fmu.task.govern) */",
        f"#define CONTROLLER_GOVERNOR {int(governor)}",
        "/* 1: the governor adds its one-step estimate of the yaw moment (estimate.h, fmu.task.yaw_disturbance_estimate) */",
        f"#define CONTROLLER_GOVERNOR_ESTIMATE {int(governor_estimate)}",
        "/* 1: the observation ends in the drift, the last step's disturbance estimate (estimate.h, fmu.task.drift_features) */",
        f"#define CONTROLLER_OBSERVE_DRIFT {int(task.observe_drift)}",
        "",
        f"#define POLICY_N_LAYERS {len(policy.weights)}",
        f"#define POLICY_N_INPUTS {sizes[0]}",
        f"#define POLICY_N_OUTPUTS {sizes[-1]}",
        f"#define POLICY_MAX_WIDTH {max(sizes[1:])}",
        f'#define POLICY_WEIGHTS_SHA256 "{weights_sha256}"',
        "",
        "/* the observation of the task core, fmu.task.observe: layout, offsets, scales, clip, float32 cast",
        "   (docs/export.md); observation.h computes it */",
        *observation_c_defines(task),
        "",
        f"static const int POLICY_LAYER_SIZES[POLICY_N_LAYERS + 1] = {{{', '.join(map(str, sizes))}}};",
        "static const int POLICY_ACTIVATIONS[POLICY_N_LAYERS] = {"
        + ", ".join(_ACTIVATIONS[a] for a in policy.activations) + "};",
        "",
    ]
    for i, (w, b) in enumerate(zip(policy.weights, policy.biases)):
        lines += [f"/* layer {i}: torch key {2 * i}.weight {tuple(w.shape)} row-major, {2 * i}.bias */"]
        lines += array(f"POLICY_W{i}", w) + array(f"POLICY_B{i}", b) + [""]
    n = len(policy.weights)
    lines += [
        "static const double *const POLICY_WEIGHTS[POLICY_N_LAYERS] = {"
        + ", ".join(f"POLICY_W{i}" for i in range(n)) + "};",
        "static const double *const POLICY_BIASES[POLICY_N_LAYERS] = {"
        + ", ".join(f"POLICY_B{i}" for i in range(n)) + "};",
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def controller_spec(provenance: Mapping[str, Any]) -> Any:
    """The ModelSpec of ``BerthingController`` (variables, units, provenance in the model description);
    ``provenance["variant"]`` chooses predictive (no feedthrough, hull parameters) or feedthrough."""
    from fmu.build import ModelSpec, VariableSpec
    from fmu.models import STATE_UNITS as state_units
    from fmu.models import VESSEL_UNITS, hull_parameters

    feedthrough = provenance.get("variant") == "feedthrough"
    cap = provenance.get("yaw_rate_cap")
    drift = bool(provenance.get("observe_drift"))
    state_text = ("the vessel's surge speed, in m/s", "the vessel's sway speed, in m/s", "the vessel's yaw rate, in rad/s",
                  "x of the vessel's reference point (the bow), earth frame, in m",
                  "y of the vessel's reference point (the bow), earth frame, in m",
                  "the vessel's heading, not wrapped, in rad")
    inputs = tuple(VariableSpec(n, "input", start=0.0, unit=u, description=d)
                   for n, u, d in zip(STATE_NAMES, state_units, state_text))
    p = provenance
    facts = [f"{label} {p[key]:.6g}" if isinstance(p[key], float) else f"{label} {p[key]}"
             for key, label in (("case", "case"), ("seed", "seed"), ("episodes", "episodes"), ("test_return", "test return"))
             if p.get(key) is not None]
    summary = f"{p.get('algorithm')} actor of usv-berthing ({', '.join([*facts, 'weights sha256 ' + p['weights_sha256'][:16]])})"
    if feedthrough:
        variant = "direct feedthrough: it outputs the actor's action for its current inputs"
        basis, depends = "its current inputs (direct feedthrough)", STATE_NAMES
        model: tuple = ()
    else:
        variant = ("no feedthrough: in each doStep it predicts the vessel's state at the next communication point "
                   "from the last one and its own output with eq. (5), and outputs the actor's action for it")
        basis, depends = "the vessel state it predicts in doStep (no direct feedthrough)", ()
        model = tuple(replace(v, description=f"{v.description}, for the predictor") for v in hull_parameters())
    if drift:
        basis += " and the drift it estimates from the last step"
    if feedthrough and (cap is not None or drift):  # the governor's prediction and the drift's estimate use the hull
        users = " and the ".join(name for name, used in (("rate governor", cap is not None), ("drift estimate", drift)) if used)
        model = tuple(replace(v, description=f"{v.description}, for the {users}") for v in hull_parameters())
    governed = ""
    if cap is not None:
        governed = ", after the rate governor" + (" with its estimate of the yaw moment" if provenance.get("governor_estimate") else "")
        model += (
            VariableSpec("yaw_rate_cap", "parameter", start=float(cap), unit="rad/s", min=0.0,
                         description="rate governor: the yaw rate the next step may reach at most (eq. (5)), in rad/s"),
            VariableSpec("governor_step", "parameter", start=1.0, unit="s", min=0.0,
                         description="rate governor: how far ahead it predicts (the communication step), in s"),
        )
    variables = inputs + (
        VariableSpec("tau_u", "output", unit="N", depends_on=depends,
                     description=f"surge force command: the actor's action for {basis}{governed}, "
                     "at most tau_u_max in magnitude, in N"),
        VariableSpec("tau_r", "output", unit="N.m", depends_on=depends,
                     description=f"yaw moment command: the actor's action for {basis}{governed}, "
                     "at most tau_r_max in magnitude, in N m"),
        VariableSpec("tau_u_max", "parameter", start=1.0, unit="N", min=0.0, max=1.0,
                     description="largest magnitude of the surge force command, in N"),
        VariableSpec("tau_r_max", "parameter", start=1.0, unit="N.m", min=0.0, max=1.0,
                     description="largest magnitude of the yaw moment command, in N m"),
        VariableSpec("prev_tau_u", "local", start=0.0, unit="N", variability="discrete", initial="exact", min=-1.0, max=1.0,
                     description="the surge force command of the previous step, which the observation holds "
                     "(updated in each doStep), in N"),
        VariableSpec("prev_tau_r", "local", start=0.0, unit="N.m", variability="discrete", initial="exact", min=-1.0, max=1.0,
                     description="the yaw moment command of the previous step, which the observation holds "
                     "(updated in each doStep), in N m"),
    ) + model
    units = {u: VESSEL_UNITS[u] for v in variables if (u := v.unit)}
    return ModelSpec(
        model_identifier=MODEL_IDENTIFIER,
        description=f"Berthing controller, {variant}. The {summary}",
        variables=variables,
        units=units,
        attributes={
            "author": "usv-berthing",
            "version": p["weights_sha256"][:12],
            "license": "MIT",
            "generationTool": TOOL,
            "generationDateAndTime": p["generation_date"],
        },
        annotations={PROVENANCE: json.dumps(dict(provenance), sort_keys=True)},
    )


def actor_to_fmu(actor: Any, task: BerthTask, out_path: str | os.PathLike,
                 provenance: Mapping[str, Any] | None = None, *, feedthrough: bool = False,
                 use_cache: bool = False, fmi_version: int = 2, governor: float | None = None,
                 governor_estimate: bool = False, platforms: str | Sequence[str] | None = None) -> Path:
    """Build ``BerthingController`` from an actor (``nn.Module``, state_dict or PolicyWeights) and its task:
    the predictive variant, or with ``feedthrough`` the direct-feedthrough one; with ``governor``
    (a yaw-rate cap, rad/s) the rate governor in its action path, with ``governor_estimate`` adding
    its one-step estimate of the yaw moment; ``platforms``: the binaries it carries
    (:func:`fmu.platforms.resolve_platforms`: default this machine's, ``"auto"`` also win64 if possible).

    Compiled afresh by default: every export has its own generation date, so a cached build would
    only fill the cache."""
    selection = resolve_platforms(platforms)
    policy = as_policy(actor, task)
    if governor_estimate and governor is None:
        raise UserError("the governor's estimate needs the governor (a yaw-rate cap)", field="governor_estimate")
    info = full_provenance(policy, provenance, feedthrough, governor, governor_estimate, task.observe_drift)
    spec = controller_spec(info)
    with tempfile.TemporaryDirectory(prefix="berthing-controller-") as scratch:
        header = Path(scratch) / WEIGHTS_HEADER
        header.write_text(weights_header(policy, task, info["weights_sha256"], feedthrough, governor is not None,
                                         governor_estimate))
        with _atomic_output(out_path, ".fmu") as partial:
            build_fmu(spec, (*CONTROLLER_SOURCES, header), partial, use_cache=use_cache, fmi_version=fmi_version,
                      platforms=selection.names)
    note_skipped(selection, spec.model_identifier)  # once the FMU is written (an error is the only line)
    return Path(out_path)


# ---------------------------------------------------------------- ONNX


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
    ``governor`` (a yaw-rate cap, rad/s) the action then passes ``fmu.task.govern``. The inputs after
    the first two (:func:`onnx_input_names`): with the task's ``observe_drift``, ``drift`` (N, 3), the
    disturbance that explains the last step in N, N, N m (``fmu.task.disturbance_estimate``, 0 at the
    first), which the observation ends in (``fmu.task.drift_features``) and whose yaw entry the governor
    adds with ``governor_estimate``; else with ``governor_estimate``, ``yaw_disturbance`` (N,) in N m
    (``fmu.task.yaw_disturbance_estimate``).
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
    with _atomic_output(out_path, ".onnx") as partial, warnings.catch_warnings():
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


# ---------------------------------------------------------------- from a run directory


def export_fmu(run_dir: str | os.PathLike, out_path: str | os.PathLike, *, feedthrough: bool = False,
               use_cache: bool = False, fmi_version: int = 2, governor_estimate: bool | None = None,
               platforms: str | Sequence[str] | None = None) -> Path:
    """``berth export RUN_DIR --out FILE.fmu [--feedthrough]``: the run's actor as ``BerthingController``
    (``governor_estimate``: see :func:`run_estimate`; ``platforms``: see :func:`actor_to_fmu`)."""
    _check_output(out_path, "fmu")
    run = load_run(run_dir)
    return actor_to_fmu(run.policy, run.task, out_path, run.provenance, feedthrough=feedthrough, use_cache=use_cache,
                        fmi_version=fmi_version, governor=run.governor,
                        governor_estimate=run_estimate(run, governor_estimate), platforms=platforms)


def export_onnx(run_dir: str | os.PathLike, out_path: str | os.PathLike, governor_estimate: bool | None = None) -> Path:
    """``berth export RUN_DIR --format onnx --out FILE.onnx``."""
    _check_output(out_path, "onnx")
    run = load_run(run_dir)
    return actor_to_onnx(run.policy, run.task, out_path, run.provenance, run.governor, run_estimate(run, governor_estimate))


def run_estimate(run: RunPolicy, governor_estimate: bool | None) -> bool:
    """The run's own governor estimate setting, or ``governor_estimate`` when given (a governed run only)."""
    if governor_estimate is None:
        return run.governor_estimate
    if governor_estimate and run.governor is None:
        raise UserError("the governor's estimate needs a run trained with the rate governor", field="governor_estimate")
    return governor_estimate


def export(run_dir: str | os.PathLike, out_path: str | os.PathLike, fmt: str | None = None,
           feedthrough: bool = False, fmi_version: int = 2, governor_estimate: bool | None = None,
           platforms: str | Sequence[str] | None = None) -> Path:
    """Export in ``fmt``, or in the format of the extension of ``out_path`` when ``fmt`` is None;
    ``feedthrough`` (FMU only) chooses the direct-feedthrough controller; ``governor_estimate``
    replaces the run's own setting of the governor's estimate; ``platforms`` (FMU only) as for
    :func:`actor_to_fmu`, except that ``"auto"``, the CLI's default, is left alone for an ONNX export."""
    fmt = output_format(out_path, fmt)
    if fmt == "fmu":
        return export_fmu(run_dir, out_path, feedthrough=feedthrough, fmi_version=fmi_version,
                          governor_estimate=governor_estimate, platforms=platforms)
    if int(fmi_version) != 2:  # --fmi-version 3 (FMI 3.0, docs/export.md)
        raise UserError("--fmi-version goes with an FMU export")
    if feedthrough:
        raise UserError("goes with an FMU export (the ONNX graph is the bare policy)", field="feedthrough")
    if platforms not in (None, "auto"):
        raise UserError("goes with an FMU export (the ONNX graph has no binaries)", field="platforms")
    return export_onnx(run_dir, out_path, governor_estimate=governor_estimate)


def output_format(out_path: str | os.PathLike, fmt: str | None) -> str:
    suffix = Path(out_path).suffix.lower()
    if fmt is None:
        if suffix not in FORMATS:
            raise UserError(f"{out_path}: extension must be .fmu or .onnx (or give the format)", field="out")
        return FORMATS[suffix]
    if fmt not in FORMATS.values():
        raise UserError(f"{fmt}: must be fmu or onnx", field="format")
    if FORMATS.get(suffix) != fmt:
        raise UserError(f"{out_path}: extension does not match the format {fmt} (expected .{fmt})", field="out")
    return fmt


def _check_output(out_path: str | os.PathLike, fmt: str) -> None:
    output_format(out_path, fmt)
    if Path(out_path).is_dir():
        raise UserError(f"{out_path}: is a directory", field="out")


@contextmanager
def _atomic_output(out_path: str | os.PathLike, suffix: str) -> Iterator[Path]:
    """fmu.files.atomic_output with the export's errors: a temporary beside ``out_path`` (ending in
    ``suffix``, which the ONNX writer needs), renamed over it when the block succeeds, removed if not."""
    out_path = Path(out_path)
    if out_path.is_dir():
        raise UserError(f"{out_path}: is a directory", field="out")
    try:
        with created_folder(out_path.parent), atomic_output(out_path) as partial:  # no folder left by a failed export
            named = partial.with_name(partial.name + suffix)
            try:
                yield named
                os.replace(named, partial)
            finally:
                named.unlink(missing_ok=True)
    except OSError as exc:
        raise UserError(f"{out_path}: cannot write ({exc.strerror or exc})", field="out") from None
