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

A run trained with the rate governor (``limit_handling = "governor"``, ``fmu.limits.govern``) exports
with it in the action path of both the FMU (``fmu/c/controller/governor.h``; parameters
``yaw_rate_cap`` and ``governor_step`` beside the hull's) and the ONNX graph: the controller keeps the
yaw-rate limit without Python. With the governor's estimate (``governor_estimate``: trained with it, or
``berth export --governor-estimate``) the governor adds the yaw moment that explained the last step
(``fmu.limits.yaw_disturbance_estimate``, a current's or wind's tau_d_r): the FMU keeps that step in its
state; the ONNX graph takes the estimate as a third input, ``yaw_disturbance``. A run trained with
``observe_drift`` observes the disturbance that explains that step (``fmu.limits.disturbance_estimate``,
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
:func:`read_provenance` (from ``fmu.fmi.annotations``) work without it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from fmu.errors import UserError
from fmu.files import check_no_link_inside, scratch_folder
from fmu.fmi.annotations import PROVENANCE
from fmu.fmi.build import C_DIR, build_fmu
from fmu.fmi.platforms import note_skipped, resolve_platforms
from fmu.task import BerthTask, observation_c_defines
from fmu.vessel import STATE_NAMES
from rlfd.export.onnx_graph import actor_to_onnx
from rlfd.export.output import _atomic_output, _check_output, output_format
from rlfd.export.policy import TOOL, PolicyWeights, RunPolicy, as_policy, full_provenance, load_run

MODEL_IDENTIFIER = "BerthingController"
CONTROLLER_DIR = C_DIR / "controller"  # fmu's C sources, where the installed fmu package keeps them
CONTROLLER_SOURCES = tuple(CONTROLLER_DIR / name for name in ("model.c", "config.h", "observation.h", "governor.h",
                                                              "estimate.h"))
WEIGHTS_HEADER = "policy_weights.h"
_ACTIVATIONS = {"identity": "ACTIVATION_IDENTITY", "relu": "ACTIVATION_RELU", "tanh": "ACTIVATION_TANH"}


# ---------------------------------------------------------------- the policy as numbers


# ---------------------------------------------------------------- the run: checkpoint, task, provenance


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
    from fmu.fmi.description import ModelSpec, VariableSpec
    from fmu.fmi.models import STATE_UNITS as state_units
    from fmu.fmi.models import VESSEL_UNITS, hull_parameters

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
    if p.get("starts") == "approach":
        facts.insert(0, "trained from the approach region")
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
    (:func:`fmu.fmi.platforms.resolve_platforms`: default this machine's, ``"auto"`` also win64 if possible).

    Compiled afresh by default: every export has its own generation date, so a cached build would
    only fill the cache."""
    selection = resolve_platforms(platforms)
    policy = as_policy(actor, task)
    if governor_estimate and governor is None:
        raise UserError("the governor's estimate needs the governor (a yaw-rate cap)", field="governor_estimate")
    info = full_provenance(policy, provenance, feedthrough, governor, governor_estimate, task.observe_drift)
    spec = controller_spec(info)
    # the scratch goes before the rename: Ctrl-C in its removal leaves the output as it was
    with _atomic_output(out_path, ".fmu") as partial, scratch_folder("berthing-controller-") as scratch:
        header = scratch / WEIGHTS_HEADER
        header.write_text(weights_header(policy, task, info["weights_sha256"], feedthrough, governor is not None,
                                         governor_estimate))
        build_fmu(spec, (*CONTROLLER_SOURCES, header), partial, use_cache=use_cache, fmi_version=fmi_version,
                  platforms=selection.names)
    note_skipped(selection, spec.model_identifier)  # once the FMU is written (an error is the only line)
    return Path(out_path)


# ---------------------------------------------------------------- ONNX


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
    check_no_link_inside(Path(out_path).parent, [run_dir], field="out")  # RUN/x -> /elsewhere: not written through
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


