"""Master overhead per communication step, in microseconds, over the bare component calls.

One run, same machine, same components (vessel FMU + pymunk harbor layer, paper harbor):

- bare:   vessel.set_inputs, vessel.do_step, vessel.get_outputs, harbor.set_inputs, harbor.get_outputs
- master: set_external + step(), without and with recording
- master run(on_step): the stepper's loop, the hook setting the next action (as ``berth simulate`` runs), with recording

Each figure is the best of ``--repeats`` blocks of ``--steps`` steps. Run:
    python benchmarks/bench_master.py [--steps 3000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fmu.fmi.models import build_vessel_fmu
from fmu.harbor.collision import HarborLayer
from fmu.harbor.harbor import paper_harbor
from fmu.cosim.master import Connection, ExternalHandle, Master, Stepper
from fmu.fmi.fmu_component import FMUComponent
from fmu.vessel import START_CASES, STATE_NAMES

ACTIONS = ("tau_u", "tau_r")


def actions(steps: int) -> np.ndarray:
    """Small alternating thrust: the ship moves but stays in the harbor."""
    a = np.zeros((steps, 2))
    a[:, 0] = 0.2 * np.sign(np.sin(np.arange(steps) / 7.0))
    a[:, 1] = 0.05 * np.sign(np.cos(np.arange(steps) / 5.0))
    return a


def start_values() -> dict[str, dict[str, float]]:
    return {"vessel": dict(zip(STATE_NAMES, START_CASES[2]))}


def bare(path, acts: np.ndarray) -> float:
    vessel, layer = FMUComponent(path, name="vessel"), HarborLayer(paper_harbor())
    vessel.setup(0.0, {}, start_values()["vessel"])
    layer.setup(0.0, {}, {})
    u = np.zeros(len(vessel.inputs))
    pose = np.zeros(3)
    t0 = time.perf_counter()
    for k, a in enumerate(acts):
        u[:2] = a
        vessel.set_inputs(u)
        vessel.do_step(float(k), 1.0)
        out = vessel.get_outputs()
        pose[:] = out[3:6]
        layer.set_inputs(pose)
        layer.get_outputs()
        layer.do_step(float(k), 1.0)
    elapsed = time.perf_counter() - t0
    vessel.terminate()
    return elapsed / len(acts) * 1e6


def vessel_harbor(path, record: bool) -> tuple[Master, ExternalHandle]:
    vessel, layer = FMUComponent(path, name="vessel"), HarborLayer(paper_harbor())
    connections = [Connection("vessel", n, "harbor", n) for n in ("X", "Y", "psi")]
    master = Master([vessel, layer], connections, external_inputs=[("vessel", n) for n in ACTIONS], record=record)
    handle = master.external_handle([("vessel", n) for n in ACTIONS])
    master.initialize(start_values=start_values())
    return master, handle


def master_run(path, acts: np.ndarray, record: bool) -> float:
    master, handle = vessel_harbor(path, record)
    master.reserve(len(acts))
    set_external, step = master.set_external, master.step
    t0 = time.perf_counter()
    for a in acts:
        set_external(handle, a)
        step()
    elapsed = time.perf_counter() - t0
    master.close()
    return elapsed / len(acts) * 1e6


def hooked_run(path, acts: np.ndarray) -> float:
    master, handle = vessel_harbor(path, record=True)
    set_external, steps = master.set_external, len(acts)
    set_external(handle, acts[0])

    def on_step(stepper: Stepper) -> bool:
        k = stepper.steps_done
        if k < steps:
            set_external(handle, acts[k])
        return False

    t0 = time.perf_counter()
    master.run(steps=steps, on_step=on_step)
    elapsed = time.perf_counter() - t0
    master.close()
    return elapsed / steps * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    path = build_vessel_fmu()
    acts = actions(args.steps)
    results: dict[str, list[float]] = {"bare": [], "master": [], "master+record": [], "run(on_step)+record": []}
    for _ in range(args.repeats):  # interleaved, so drifts in machine load hit all of them
        results["bare"].append(bare(path, acts))
        results["master"].append(master_run(path, acts, record=False))
        results["master+record"].append(master_run(path, acts, record=True))
        results["run(on_step)+record"].append(hooked_run(path, acts))
    best = {k: min(v) for k, v in results.items()}
    print(f"steps per block: {args.steps}, best of {args.repeats}")
    for name, us in best.items():
        print(f"{name:>19}: {us:8.2f} us/step")
    print(f"master overhead: {best['master'] - best['bare']:8.2f} us/step without recording, "
          f"{best['master+record'] - best['bare']:8.2f} us/step with recording "
          f"({best['master'] / best['bare']:.2f}x / {best['master+record'] / best['bare']:.2f}x the bare calls)")


if __name__ == "__main__":
    main()
