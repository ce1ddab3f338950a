"""Microseconds per vessel step: our stepping API vs raw fmi2 calls vs FMU2Slave with lists vs the numpy twin.

Run: python benchmarks/bench_fmu.py [--steps N] [--repeat R]. Prints the command, one line per
method (best of R runs of N steps: set inputs, doStep, get outputs) and the ratios; the target is
our API at most 1.3x the raw fmi2 calls on preallocated ctypes arrays.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from ctypes import c_double, c_uint

import numpy as np
from fmpy.fmi2 import FMU2Slave

from fmu.fmi.models import build_vessel_fmu
from fmu.fmi.runtime import FMUInstance
from fmu.fmi.instance import FMU
from fmu.twin import euler_step
from fmu.vessel import DISTURBANCE_NAMES, STATE_NAMES

INPUTS = ("tau_u", "tau_r") + DISTURBANCE_NAMES
ACTION = [0.5, 0.0, 0.0, 0.0, 0.0]  # straight ahead: the state stays bounded for any number of steps


def best_us_per_step(run: Callable[[int], None], steps: int, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run(steps)
        times.append(time.perf_counter() - start)
    return min(times) / steps * 1e6


def our_api(fmu: FMU) -> Callable[[int], None]:
    inst = FMUInstance(fmu, "api", inputs=INPUTS, outputs=STATE_NAMES)
    inst.setup(0.0)
    action = np.array(ACTION)
    clock = [0.0]

    def run(steps: int) -> None:
        set_inputs, do_step, get_outputs = inst.set_inputs, inst.do_step, inst.get_outputs
        t = clock[0]
        for _ in range(steps):
            set_inputs(action)
            do_step(t, 1.0)
            get_outputs()
            t += 1.0
        clock[0] = t

    return run


def slave_for(fmu: FMU, name: str) -> FMU2Slave:
    md = fmu.model_description
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(fmu.unzip_dir), modelIdentifier="Vessel", instanceName=name)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    return slave


def raw_fmi2(fmu: FMU) -> Callable[[int], None]:
    slave = slave_for(fmu, "raw")
    vr_in = (c_uint * 5)(*[fmu.variables[n].valueReference for n in INPUTS])
    vr_out = (c_uint * 6)(*[fmu.variables[n].valueReference for n in STATE_NAMES])
    values_in, values_out = (c_double * 5)(*ACTION), (c_double * 6)()
    clock = [0.0]

    def run(steps: int) -> None:
        c, t = slave.component, clock[0]
        for _ in range(steps):
            slave.fmi2SetReal(c, vr_in, 5, values_in)
            slave.fmi2DoStep(c, t, 1.0, 1)
            slave.fmi2GetReal(c, vr_out, 6, values_out)
            t += 1.0
        clock[0] = t

    return run


def slave_lists(fmu: FMU) -> Callable[[int], None]:
    slave = slave_for(fmu, "lists")
    vr_in = [fmu.variables[n].valueReference for n in INPUTS]
    vr_out = [fmu.variables[n].valueReference for n in STATE_NAMES]
    clock = [0.0]

    def run(steps: int) -> None:
        t = clock[0]
        for _ in range(steps):
            slave.setReal(vr_in, ACTION)
            slave.doStep(t, 1.0)
            slave.getReal(vr_out)
            t += 1.0
        clock[0] = t

    return run


def numpy_twin() -> Callable[[int], None]:
    state, action = np.zeros(6), np.array(ACTION[:2])

    def run(steps: int) -> None:
        s = state
        for _ in range(steps):
            s = euler_step(s, action)

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    fmu = FMU(build_vessel_fmu())
    methods = {
        "our API (FMUInstance set_inputs/do_step/get_outputs)": our_api(fmu),
        "raw fmi2 calls on preallocated ctypes arrays": raw_fmi2(fmu),
        "FMU2Slave setReal/doStep/getReal with lists": slave_lists(fmu),
        "numpy twin euler_step, one state": numpy_twin(),
    }
    print("command:", " ".join([sys.executable, *sys.argv]))
    print(f"{args.steps} steps, best of {args.repeat}")
    results = {name: best_us_per_step(run, args.steps, args.repeat) for name, run in methods.items()}
    raw = results["raw fmi2 calls on preallocated ctypes arrays"]
    for name, us in results.items():
        print(f"{name:55s} {us:7.2f} us/step   {us / raw:5.2f}x raw")
    ours = results["our API (FMUInstance set_inputs/do_step/get_outputs)"]
    print(f"target our API <= 1.3x raw: {'met' if ours <= 1.3 * raw else 'NOT met'} ({ours / raw:.2f}x)")


if __name__ == "__main__":
    main()
