"""The NMPC baseline beside the learned controllers (docs/nmpc.md): the rows of docs/results.md.

For each paper case and each condition (still water; the hull 10 % off the model in either
direction; a 10 % current from 8 directions) it runs

- NMPC (``rlfd.mpbe.nmpc``, CasADi/IPOPT, the paper's hull as its model) on the FMU backend, plain and
  with its drift estimate (``--estimate-drift``: the last step's disturbance read as a current), and
- the exported controller FMUs of the shipped grid runs (SGAC and TD3, seeds 0-9, 700 episodes;
  feedthrough, so they act as ``berth eval`` does) in ``berth simulate``'s master, FMUs only,

and records per run: success, berthed, final position and heading errors, time to berth (the first
step from which the berthed criteria hold to the end), control effort (sum of ||a_k - a_(k-1)||,
eq. (45)'s change term), and the compute per control step (NMPC: the solve time; the exported
policy: its FMU doStep, measured once on this machine). Cells go to docs/results/nmpc/cells.json;
the table is printed and, with --notes, written between the markers of docs/results/notes.md.

    python scripts/nmpc_results.py --out docs/results/nmpc --notes docs/results/notes.md
    python scripts/nmpc_results.py --nmpc-only --notes docs/results/notes.md  # NMPC changed: its cells only
    berth sweep examples/sweeps/results.toml --report docs/results/grid --out docs/results.md --notes docs/results/notes.md
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from fmu.files import atomic_write, scratch_folder  # noqa: E402
from fmu.task import BerthTask, in_berth_zone, task_from_harbor  # noqa: E402
from rlfd.export.timing import fmu_step_us  # noqa: E402

GRID = ROOT / "docs" / "results" / "grid" / "paper"
CURRENT = 0.025  # m/s: 10 % of the hull's top speed through the water (docs/robustness.md)
DIRECTIONS = 8
HULL_ERROR = 0.10
NMPC_LABEL = "NMPC (CasADi/IPOPT, known model)"
NMPC_DRIFT_LABEL = "NMPC with a drift estimate (CasADi/IPOPT, known model)"
BEGIN, END = "<!-- nmpc-table -->", "<!-- /nmpc-table -->"


def conditions() -> list[tuple[str, dict]]:
    """(name, settings): still water, the hull off either way, the current from each direction."""
    out = [("still water", {}), ("hull +10 %", {"hull_error": HULL_ERROR}), ("hull -10 %", {"hull_error": -HULL_ERROR})]
    out += [(f"current 10 % towards {k * 360 // DIRECTIONS} deg",
             {"current": {"speed": CURRENT, "direction_deg": k * 360.0 / DIRECTIONS}}) for k in range(DIRECTIONS)]
    return out


def metrics(columns: dict, task: BerthTask) -> dict:
    """Time to berth and control effort of a trajectory (columns of u ... psi, tau_u, tau_r)."""
    states = np.column_stack([np.asarray(columns[n], dtype=float) for n in ("u", "v", "r", "X", "Y", "psi")])
    actions = np.column_stack([np.asarray(columns["tau_u"], dtype=float), np.asarray(columns["tau_r"], dtype=float)])
    speed = np.hypot(states[:, 0], states[:, 1])
    heading = np.abs((states[:, 5] - task.target[5] + math.pi) % (2 * math.pi) - math.pi)
    ok = np.asarray(in_berth_zone(states, task)) & (speed < task.success_speed) & (heading < task.success_heading)
    berth_time = math.nan
    if ok[-1]:
        last_bad = np.flatnonzero(~ok)
        berth_time = float(columns["time"][last_bad[-1] + 1] if len(last_bad) else columns["time"][0])
    change = np.diff(np.vstack([np.zeros(2), actions[:-1]]), axis=0)  # a_k - a_(k-1), a_(-1) = 0; the last row is t_T
    return {"time_to_berth": berth_time, "effort": float(np.linalg.norm(change, axis=1).sum())}


def nmpc_cell(case: int, settings: dict, estimate_drift: bool = False) -> dict:
    from rlfd.envs.berthing import BerthingEnv
    from rlfd.mpbe.nmpc import off_model_hull, run_nmpc

    environment = {"current": settings["current"]} if "current" in settings else None
    env = BerthingEnv(case=case, backend="fmu", environment=environment, vessel=off_model_hull(settings.get("hull_error", 0.0)))
    episode, controller = run_nmpc(env, seed=0, estimate_drift=estimate_drift)
    record = controller.record.summary()
    env.close()
    return {"success": episode.success, "berthed": episode.berthed, "final_position_error": episode.final_position_error,
            "final_heading_error_deg": math.degrees(episode.final_heading_error),
            "max_yaw_rate_deg_s": episode.limits.get("max_yaw_rate", math.nan),
            **metrics(episode.rows, env.task), "compute_us": record["solve_ms_median"] * 1e3,
            "compute_us_max": record["solve_ms_max"] * 1e3, "solve_failures": record["solve_failures"]}


def nmpc_row(case: int, name: str, settings: dict, estimate_drift: bool = False) -> dict:
    """The NMPC cell of ``case`` under the condition ``name`` (its ``settings``), labelled as in cells.json."""
    cell = nmpc_cell(case, settings, estimate_drift)
    label = NMPC_DRIFT_LABEL if estimate_drift else NMPC_LABEL
    print(f"{label} case {case} {name}: {cell['success']}", file=sys.stderr, flush=True)
    return {"controller": label, "case": case, "seed": None, "condition": name, **cell}


def nmpc_rows(case: int, name: str, settings: dict) -> list[dict]:
    """Both NMPC cells of ``case`` under ``name``: plain, then with the drift estimate."""
    return [nmpc_row(case, name, settings), nmpc_row(case, name, settings, estimate_drift=True)]


def fmu_cell(controller: Path, case: int, settings: dict, task: BerthTask) -> dict:
    from fmu.environment.environment import DisturbanceSpec  # noqa: F401  (the spec's parser)
    from fmu.environment.environment_fmu import parse_environment
    from fmu.cosim.simulate import simulate_case
    from rlfd.mpbe.nmpc import off_model_hull

    environment = parse_environment({"current": settings["current"]}, "spec") if "current" in settings else None
    hull = off_model_hull(settings.get("hull_error", 0.0))
    sim = simulate_case(case, controller_fmu=controller, environment=environment, vessel_parameters=hull.as_dict())
    outcome = sim.sidecar()["outcome"]
    return {"success": bool(outcome["success"]), "berthed": bool(outcome["berthed"]),
            "final_position_error": outcome["final_position_error"],
            "final_heading_error_deg": math.degrees(outcome["final_heading_error"]),
            "max_yaw_rate_deg_s": outcome["max_yaw_rate"], **metrics(sim.columns, task)}


def table(cells: list[dict], policy_us: float) -> list[str]:
    lines = ["| controller | condition | runs | success | final position error (m) | final heading error (deg) "
             "| time to berth (s) | control effort | compute per step (us) |", "|---|---|---|---|---|---|---|---|---|"]
    groups: dict[tuple[str, str], list[dict]] = {}
    for c in cells:
        cond = "current 10 %, 8 directions" if c["condition"].startswith("current") else c["condition"]
        groups.setdefault((c["controller"], cond), []).append(c)
    for (controller, cond), group in groups.items():
        wins = sum(c["success"] for c in group)
        times = [c["time_to_berth"] for c in group if c["success"]]
        compute = statistics.median(c["compute_us"] for c in group) if controller.startswith("NMPC") else policy_us
        berth = f"{statistics.median(times):.0f}" if times else "-"
        lines.append(f"| {controller} | {cond} | {len(group)} | {wins}/{len(group)} "
                     f"| {statistics.median(c['final_position_error'] for c in group):.3f} "
                     f"| {statistics.median(c['final_heading_error_deg'] for c in group):.2f} "
                     f"| {berth} | {statistics.median(c['effort'] for c in group):.2f} | {compute:,.1f} |")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "nmpc")
    parser.add_argument("--notes", type=Path, help="write the table between the nmpc-table markers of this file")
    parser.add_argument("--seeds", type=int, nargs="*", default=list(range(10)))
    parser.add_argument("--table-only", action="store_true", help="rebuild the table from OUT/cells.json")
    parser.add_argument("--nmpc-only", action="store_true",
                        help="run NMPC's cells again and keep the exported controllers' cells of OUT/cells.json")
    args = parser.parse_args()
    from fmu.harbor.harbor import paper_harbor
    from rlfd.export.export import export_fmu

    task = task_from_harbor(paper_harbor())
    cells_path = args.out / "cells.json"
    if args.table_only:
        data = json.loads(cells_path.read_text())
    elif args.nmpc_only:
        data = json.loads(cells_path.read_text())
        settings = dict(conditions())
        cells = []
        for c in data["cells"]:
            if c["controller"] == NMPC_LABEL:
                cells += nmpc_rows(c["case"], c["condition"], settings[c["condition"]])
            elif c["controller"] != NMPC_DRIFT_LABEL:
                cells.append(c)
        data["cells"] = cells
        atomic_write(cells_path, json.dumps(data, indent=1) + "\n")
    else:
        cells = []
        with scratch_folder() as tmp:
            exported = {}
            for algo in ("sgac", "td3"):
                for case in (1, 2, 3):
                    for seed in args.seeds:
                        run = GRID / f"{algo}_case{case}_seed{seed}_ep700"
                        exported[algo, case, seed] = export_fmu(run, Path(tmp) / f"{algo}{case}{seed}.fmu", feedthrough=True)
            policy_us = fmu_step_us(exported["sgac", 1, args.seeds[0]])
            for case in (1, 2, 3):
                for name, settings in conditions():
                    cells += nmpc_rows(case, name, settings)
                    for algo, label in (("sgac", "SGAC (exported FMU)"), ("td3", "TD3 (exported FMU)")):
                        for seed in args.seeds:
                            cells.append({"controller": label, "case": case, "seed": seed, "condition": name,
                                          **fmu_cell(exported[algo, case, seed], case, settings, task)})
        data = {"policy_step_us": policy_us, "cells": cells,
                "command": "python scripts/nmpc_results.py --out docs/results/nmpc --notes docs/results/notes.md"}
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write(cells_path, json.dumps(data, indent=1) + "\n")
    lines = []
    for case in (1, 2, 3):
        lines += [f"**Case {case}**", ""] + table([c for c in data["cells"] if c["case"] == case], data["policy_step_us"]) + [""]
    text = "\n".join(lines)
    print(text)
    if args.notes is not None:
        notes = args.notes.read_text()
        if BEGIN not in notes or END not in notes:
            raise SystemExit(f"{args.notes}: no {BEGIN} ... {END} markers to write the table between")
        head, rest = notes.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        atomic_write(args.notes, f"{head}{BEGIN}\n{text}\n{END}{tail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
