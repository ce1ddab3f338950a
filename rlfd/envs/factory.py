"""The env factory (docs/training.md): :func:`make_env`, the berthing environment a run trains and is
tested on, from its config (harbour, backend, task, disturbance, limit handling, the governor's
estimate)."""

from __future__ import annotations

import json

from fmu.errors import UserError
from rlfd.config import TrainConfig


def make_env(cfg: TrainConfig, case: int | None = None, disturbance: str | None = None, training: bool = False,
             governor_estimate: bool | None = None, moor: bool | None = None):
    """The berthing environment a run trains on (its harbor, backend, termination penalty,
    disturbance and limit handling; ``disturbance``, a spec as JSON text, replaces the run's). The
    rate governor is part of the controller, so every env of a governed run has it; ``terminate``
    ends only ``training`` episodes at a limit (tests run to the end and count the violations).
    ``governor_estimate`` replaces the run's own setting (the governor's one-step yaw-moment estimate;
    only for a governed run); ``moor`` replaces its ``moor_at_berth`` (test a run under the mooring task).
    ``case``, when given, is where every episode starts, also for a run trained from its harbour's approach
    region; without it the run's own starts (its case, or poses drawn from the region)."""
    from dataclasses import replace

    from fmu.harbor.harbor import resolve_harbor
    from rlfd.envs.berthing import BerthingEnv
    from rlfd.task import task_from_harbor

    harbor = resolve_harbor(cfg.harbor)  # the env reads the file again: it keeps its path (rlfd.api records it)
    task = replace(task_from_harbor(harbor), termination_penalty=cfg.termination_penalty,
                   moor_at_berth=cfg.moor_at_berth if moor is None else bool(moor), observe_drift=cfg.observe_drift)
    spec = disturbance if disturbance is not None else cfg.disturbance
    environment = json.loads(spec) if spec is not None else None
    handling = cfg.limit_handling if training or cfg.limit_handling == "governor" else "none"
    estimate = governor_estimate_of(cfg, governor_estimate)
    return BerthingEnv(case=cfg.case if case is None else case, harbor=cfg.harbor or harbor, backend=cfg.backend, task=task,
                       environment=environment, limit_handling=handling, governor_margin=cfg.governor_margin,
                       governor_estimate=estimate, starts=cfg.starts if case is None else "case")


def trained_from(cfg: TrainConfig) -> dict[str, object]:
    """Where a run's training episodes started, for its provenance records: its ``case``, or, for a run trained
    from the approach region, no case (its config's case is only where its tests start) and ``starts``."""
    if cfg.starts == "case":
        return {"case": cfg.case}
    return {"case": None, "starts": cfg.starts}


def governor_estimate_of(cfg: TrainConfig, governor_estimate: bool | None, run: str = "") -> bool:
    """The run's own governor estimate setting, or ``governor_estimate`` when given: a one-line error
    (naming ``run``, if given) when it asks for the estimate of a run trained without the governor."""
    estimate = cfg.governor_estimate if governor_estimate is None else governor_estimate
    if estimate and cfg.limit_handling != "governor":
        raise UserError(f"{run + ': ' if run else ''}the governor's estimate needs a run trained with the rate "
                        f"governor; this run keeps the limits by {cfg.limit_handling!r}", field="governor_estimate")
    return estimate
