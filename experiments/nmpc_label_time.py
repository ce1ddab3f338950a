"""Where the capped NMPC expert's label time goes (docs/nmpc.md, "An iteration cap"): IPOPT's own timers for
the model's functions (cost, constraints, their derivatives) against the whole solve, with CasADi's virtual
machine and with its JIT (the functions compiled by the C compiler at -O2); with ``--poses N``, also
``berth nmpc --starts N --max-iter 10`` with IPOPT's adaptive barrier update (the package's) and its
monotone one, whose updates cost less a solve.

    .venv/bin/python experiments/nmpc_label_time.py [--episodes 3] [--steps 40] [--poses 40]

Each episode starts from a pose drawn in the paper's approach region (seeded) and runs the capped NMPC
(10 iterations a solve, as `harbour-nmpc-cap.toml`'s expert) on the vessel's own model.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fmu.harbor.harbor import paper_harbor  # noqa: E402
from fmu.twin import euler_step  # noqa: E402
from rlfd.mpbe import nmpc  # noqa: E402
from rlfd.task import BerthTask  # noqa: E402

JIT = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"], "verbose": False}}
FUNCTIONS = ("t_wall_nlp_f", "t_wall_nlp_g", "t_wall_nlp_grad_f", "t_wall_nlp_jac_g", "t_wall_nlp_hess_l")


def measure(extra: dict[str, Any], episodes: int, steps: int) -> dict[str, float]:
    """The median label (ms), the mean time in the model's functions (ms a label) and the build (s)."""
    ca = nmpc.casadi_module()
    original = ca.nlpsol
    ca.nlpsol = lambda name, solver, problem, opts: original(name, solver, problem, {**opts, **extra})
    try:
        start = time.perf_counter()
        controller = nmpc.NMPC(BerthTask(), *nmpc.harbour_boxes(paper_harbor()), max_iter=10)
        build = time.perf_counter() - start
    finally:
        ca.nlpsol = original
    rng = np.random.default_rng(0)
    labels, functions = [], []
    for _ in range(episodes):
        controller.reset()
        state = np.array([0, 0, 0, rng.uniform(6, 9), rng.uniform(1, 5), rng.uniform(np.pi, 1.5 * np.pi)])
        action = np.zeros(2)
        for _ in range(steps):
            start = time.perf_counter()
            action = controller.act(state, action)
            labels.append(time.perf_counter() - start)
            stats = controller._nlp.stats()
            functions.append(sum(stats.get(key, 0.0) for key in FUNCTIONS))
            state = euler_step(state, action, nmpc.PAPER_VESSEL)  # eq. (5)
    return {"label_ms": 1e3 * float(np.median(labels)), "functions_ms": 1e3 * float(np.mean(functions)), "build_s": build}


def poses_with_barrier_update(strategy: str, poses: int) -> dict[str, Any]:
    """``berth nmpc --starts POSES --max-iter 10`` with IPOPT's ``mu_strategy`` set to ``strategy``."""
    import contextlib
    import io
    import json

    from rlfd.cli import main as berth

    ca = nmpc.casadi_module()
    original = ca.nlpsol
    ca.nlpsol = lambda name, solver, problem, opts: original(name, solver, problem, {**opts, "ipopt.mu_strategy": strategy})
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            berth(["nmpc", "--starts", str(poses), "--max-iter", "10", "--quiet"])
    finally:
        ca.nlpsol = original
    return json.loads(out.getvalue())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--poses", type=int, default=0, help="also test both barrier updates from this many poses")
    args = parser.parse_args()
    for name, extra in (("CasADi's virtual machine", {}), ("CasADi's JIT, -O2", JIT)):
        m = measure(extra, args.episodes, args.steps)
        print(f"{name}: label {m['label_ms']:.1f} ms median, of which the model's functions {m['functions_ms']:.2f} ms "
              f"({m['functions_ms'] / m['label_ms']:.0%}); build {m['build_s']:.1f} s")
    for strategy in ("adaptive", "monotone") if args.poses else ():
        r = poses_with_barrier_update(strategy, args.poses)
        print(f"mu_strategy {strategy}: {round(r['success_rate'] * r['poses'])}/{r['poses']} poses, solve "
              f"{r['solve_ms_median']:.1f} ms median, {r['solve_failures']} of {r['solves']} solves at the cap")


if __name__ == "__main__":
    main()
