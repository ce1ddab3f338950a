"""One closed loop (vessel FMU + exported controller FMU) in three FMI masters, and a judge of the
result by the package's own harbor layer: ours (``berth simulate --controller``, Gauss-Seidel),
libcosim fixedStep (Jacobi, :mod:`libcosim_run`) and fmpy's ``simulate_ssp`` (Jacobi, connections
start at zero). Used by tests/test_masters.py and benchmarks/bench_masters.py."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fmu.harbor.collision import HarborLayer
from fmu.harbor.harbor import Harbor, paper_harbor
from fmu.vessel import ACTION_NAMES, DISTURBANCE_NAMES, PAPER_HULL, STATE_NAMES

CONNECTIONS = ([("vessel", n, "controller", n) for n in STATE_NAMES]
               + [("controller", n, "vessel", n) for n in ACTION_NAMES])
STEPS = 150


@dataclass
class Loop:
    """A closed-loop run: time, states (n, 6) and the controller's actions (n, 2), one row per communication point."""

    time: np.ndarray
    states: np.ndarray
    actions: np.ndarray


@dataclass(frozen=True)
class Outcome:
    """How a run ended, judged like ``berth simulate`` (harbor layer per row, success at the last one)."""

    final_distance: float
    final_heading_deg: float
    success: bool
    stop: str  # "" or e.g. "boundary_violation at t = 80 s"

    @property
    def text(self) -> str:
        return "berthed" if self.success else (self.stop or "misses the berth")


def start_pose(case: int, harbor: Harbor | None = None) -> dict[str, float]:
    """The vessel's start-pose parameters X0 ... psi0 of a start case."""
    return {f"{n}0": float(x) for n, x in zip(STATE_NAMES, (harbor or paper_harbor()).start_state(case))}


def disturbance_values(disturbance: Sequence[float] | None) -> dict[str, float]:
    """The vessel's constant disturbance inputs tau_d_u, tau_d_v, tau_d_r (none: {})."""
    return {} if disturbance is None else dict(zip(DISTURBANCE_NAMES, map(float, disturbance)))


def ours(controller: Path, case: int, steps: int = STEPS, controller_parameters: Mapping[str, float] | None = None,
         disturbance: Sequence[float] | None = None) -> Loop:
    """``berth simulate --controller`` (fmu.cosim.simulate.simulate_case: it stops at a wall)."""
    from fmu.cosim.simulate import simulate_case

    sim = simulate_case(case, controller_fmu=controller, steps=steps, controller_parameters=controller_parameters,
                        disturbance=None if disturbance is None else np.asarray(disturbance, float))
    return Loop(sim["time"], np.column_stack([sim[n] for n in STATE_NAMES]), np.column_stack([sim[n] for n in ACTION_NAMES]))


def libcosim(vessel: Path, controller: Path, case: int, steps: int = STEPS,
             controller_parameters: Mapping[str, float] | None = None, disturbance: Sequence[float] | None = None) -> Loop:
    """libcosim fixedStep, the FMUs wired by hand, the start pose as the vessel's parameters."""
    from libcosim_run import LibcosimRun

    run = LibcosimRun.wired({"vessel": vessel, "controller": controller}, CONNECTIONS, 1.0,
                            {"vessel": {**start_pose(case), **disturbance_values(disturbance)},
                             "controller": dict(controller_parameters or {})})
    return from_columns(run.run(steps, {"vessel": STATE_NAMES, "controller": ACTION_NAMES}))


def from_columns(columns: Mapping[str, np.ndarray]) -> Loop:
    return Loop(np.asarray(columns["time"]), np.column_stack([columns[f"vessel.{n}"] for n in STATE_NAMES]),
                np.column_stack([columns[f"controller.{n}"] for n in ACTION_NAMES]))


def fmpy_ssp(ssp: Path, case: int, steps: int = STEPS, controller_parameters: Mapping[str, float] | None = None,
             disturbance: Sequence[float] | None = None) -> Loop:
    """fmpy's ``simulate_ssp`` on a zipped .ssp; parameters only from its argument: the .ssd's own
    bindings, the start pose of ``case`` and ``controller_parameters``. Its row t holds the values after
    the step to t + h, so the start state s_0 (the vessel's start pose) is put in front."""
    import zipfile

    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet
    from lxml import etree

    from fmu.cosim.ssp import NS

    # the .ssd's bindings, read here: fmpy's read_ssd shares one list of bindings between components
    root = etree.fromstring(zipfile.ZipFile(ssp).read("SystemStructure.ssd"))
    values: dict[str, object] = {}
    for component in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        for param in component.iterfind(".//ssv:Parameter", NS):
            values[f"{component.get('name')}.{param.get('name')}"] = param[0].get("value")
    values.update({f"vessel.{k}": v for k, v in {**start_pose(case), **disturbance_values(disturbance)}.items()})
    values.update({f"controller.{k}": v for k, v in (controller_parameters or {}).items()})
    parameter_set = ParameterSet(name="run", parameters=[Parameter(name=k, value=v) for k, v in values.items()])
    result = simulate_ssp(str(ssp), stop_time=float(steps), step_size=1.0, parameter_set=parameter_set)
    start = np.array([float(values[f"vessel.{n}0"]) for n in STATE_NAMES])
    states = np.vstack([start, np.column_stack([result[f"vessel.{n}"] for n in STATE_NAMES])])
    actions = np.vstack([np.full(2, np.nan), np.column_stack([result[f"controller.{n}"] for n in ACTION_NAMES])])
    return Loop(np.arange(steps + 1, dtype=float), states, actions)


def pose_difference(a: Loop, b: Loop) -> tuple[float, float]:
    """Final position (m) and heading (deg, wrapped) difference of two runs."""
    da = a.states[-1] - b.states[-1]
    return float(np.hypot(da[3], da[4])), float(abs(np.degrees(np.angle(np.exp(1j * da[5])))))


def judge(loop: Loop, harbor: Harbor | None = None) -> Outcome:
    """Pose the hull of every row in the harbor layer: the first contact or boundary violation (where
    ``berth simulate`` stops) fails the run; success by ``rlfd.task`` at the last row, whose errors
    are the final distance and heading (the other masters run on to the stop time)."""
    from rlfd.task import final_errors, is_success, task_from_harbor

    harbor = harbor or paper_harbor()
    layer = HarborLayer(harbor, hull=PAPER_HULL, name="harbor")
    stop = ""
    for k, (X, Y, psi) in enumerate(loop.states[:, 3:6]):
        result = layer.check(float(X), float(Y), float(psi))
        if result.contact or result.boundary_violation:
            stop = f"{'contact' if result.contact else 'boundary violation'} at t = {loop.time[k]:g} s"
            break
    task = task_from_harbor(harbor)
    final = loop.states[-1]
    distance, heading, _ = final_errors(final, task)
    return Outcome(float(distance), float(np.degrees(heading)), bool(is_success(final, task, bool(stop))), stop)
