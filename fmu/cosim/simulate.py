"""Simulation facade for ``berth simulate``: a start case or an .ssd system -> a trajectory.

The vessel's thrust comes from an actions table, from a controller FMU (the closed loop: vessel
FMU -> controller FMU -> vessel FMU, docs/cosimulation.md), or from what the system connects to it.
Both stop at the first contact or boundary violation (that row is recorded) or after ``steps``
communication steps (``steps + 1`` rows, time 0 included); with ``moor`` (the harbour makes the lines
fast, as in the mooring task of docs/robustness.md) also at the first berthed state. The stop rules are
the per-step hook of the master's loop (:meth:`fmu.cosim.stepper.Stepper.run`). The result's columns start with the trajectory
columns (``fmu.trajectory.TRAJECTORY_COLUMNS``, README "Usage"); :meth:`Simulation.sidecar` is the JSON sidecar, the
controller FMU's provenance included (``fmu.fmi.annotations``), with the outcome by the task
(:meth:`Simulation.task_outcome`, from ``fmu.task``: success, berthed, final errors, operating limits).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fmu.fmi.annotations import read_provenance
from fmu.component import Component
from fmu.arrays import real_array
from fmu.errors import UserError
from fmu.files import read_text
from fmu.parsing import parse_number
from fmu.cosim.master import Connection, Master, Recording, SimulationError
from fmu.cosim.stepper import MAX_STEPS, Stepper, check_steps
from fmu.task import DIVERGED_SPEED, DIVERGED_YAW_RATE, MAX_SEED, is_berthed, is_sane
from fmu.trajectory import TRAJECTORY_COLUMNS
from fmu.vessel import ACTION_HIGH, ACTION_LOW, ACTION_NAMES, DISTURBANCE_NAMES, STATE_NAMES, Hull

HARBOR_OUTPUTS = ("contact", "clearance", "boundary_violation", "depth", "contact_x", "contact_y", "obstacle", "reference_clearance")
STOP_SIGNALS = ("contact", "boundary_violation")

if TYPE_CHECKING:
    from fmu.fmi.fmu_component import FMUComponent


@dataclass
class Simulation:
    """A finished (or stopped, or failed) simulation: trajectory columns and what produced them."""

    columns: dict[str, np.ndarray]
    status: str  # "completed" | "stopped" (contact, boundary) | "moored" (berthed, lines fast) | "diverged" | "error"
    reason: str
    step_size: float
    harbor: Any = None  # fmu.harbor.harbor.Harbor of the harbor layer
    hull: Hull | None = None
    case: int | None = None
    source: dict[str, Any] = field(default_factory=dict)  # provenance: system file, actions, controller
    disturbance: dict[str, Any] | None = None  # the environment's current and wind (or FMU parameters), if any

    def __len__(self) -> int:
        return len(self.columns["time"])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def final_state(self) -> np.ndarray:
        return np.array([self.columns[n][-1] for n in STATE_NAMES])

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"

    @property
    def crashed(self) -> bool:
        """Contact or boundary violation; a diverged run is reported as ``diverged``, not as a contact."""
        if self.diverged:
            return False
        return bool(self.columns["contact"].any() or self.columns["boundary_violation"].any())

    def sidecar(self) -> dict[str, Any]:
        return {
            "harbor": self.harbor.to_dict() if self.harbor is not None else None,
            "hull": asdict(self.hull) if self.hull is not None else None,
            "step_size": self.step_size,
            "case": self.case,
            "controller": self.source,
            **({"disturbance": self.disturbance} if self.disturbance is not None else {}),
            "outcome": {"status": self.status, "reason": self.reason, "steps": len(self) - 1, "crashed": self.crashed,
                        "diverged": self.diverged, **self.task_outcome()},
        }

    def task_outcome(self) -> dict[str, Any]:
        """By the task of the simulated harbor (fmu.task; docs/conventions.md §2): ``success`` (berthed
        within the operating limits), ``berthed``, the final errors and the limits' record
        (``max_yaw_rate`` deg/s, ``max_speed``, ``limit_violations``, ``heading_change`` deg), for any
        controller. Empty without a harbor layer; non-finite numbers are None."""
        from fmu.task import final_errors, is_berthed, is_success, task_from_harbor
        from fmu.limits import limit_summary

        if self.harbor is None or not len(self):
            return {}
        task = task_from_harbor(self.harbor)
        states = np.column_stack([self.columns[n] for n in STATE_NAMES])
        state = states[-1]
        limits = limit_summary(states, task.limits)
        position, heading, speed = (float(x) for x in final_errors(state, task))
        valid = bool(np.isfinite(state).all()) and not self.diverged
        berthed = valid and bool(is_berthed(state, task, self.crashed))
        success = valid and bool(is_success(state, task, self.crashed, limits["limit_violations"]))
        finite = {"final_position_error": position, "final_heading_error": heading, "final_speed": speed, **limits}
        return {"success": success, "berthed": berthed,
                **{k: (v if math.isfinite(v) else None) for k, v in finite.items()}}


def simulate_case(
    case: int | None,
    harbor_path: str | os.PathLike | None = None,
    actions: np.ndarray | None = None,
    steps: int = 150,
    controller_fmu: str | os.PathLike | None = None,
    disturbance: np.ndarray | None = None,
    hull: Hull | None = None,
    controller_parameters: Mapping[str, float] | None = None,
    environment: Any = None,
    seed: int = 0,
    moor: bool = False,
    start: tuple[float, float, float] | None = None,
    vessel_parameters: Mapping[str, float] | None = None,
) -> Simulation:
    """Vessel FMU + harbor layer from start ``case`` of the harbor (the paper's when None), or from
    the pose ``start`` (X, Y, psi rad; at rest), which must be free in the harbour.
    ``vessel_parameters`` are set on the vessel FMU (its hull ``m11`` ... ``d33``: a vessel off a
    controller's model).

    The thrust is ``actions`` (K, 2), [tau_u, tau_r] per step and zero after the K-th step; or,
    with ``controller_fmu``, the outputs of that FMU (an exported controller: inputs u, v, r, X,
    Y, psi; outputs tau_u, tau_r), connected vessel -> controller -> vessel in the master.
    ``disturbance`` is a constant [tau_d_u, tau_d_v, tau_d_r]; ``controller_parameters`` are set on
    the controller FMU (e.g. the predictor's hull ``m11`` ... ``d33``, docs/export.md).
    ``environment`` (default: the harbor's own, if it names one) is a current and wind (a
    disturbance spec; ranges drawn from ``seed``) or a disturbance FMU (``fmu.environment.environment_fmu``):
    a component connected vessel -> environment -> vessel's ``tau_d_*`` in the master. With ``moor``
    the harbour makes the lines fast at the first berthed state (:class:`_StopRules`).
    """
    from fmu.fmi.models import build_vessel_fmu
    from fmu.harbor.collision import HarborLayer
    from fmu.environment.environment import DisturbanceSpec
    from fmu.environment.environment_fmu import EnvironmentFMU, disturbance_record, environment_component, parse_environment
    from fmu.environment.environment_fmu import connections as environment_connections
    from fmu.harbor.harbor import resolve_harbor
    from fmu.fmi.fmu_component import FMUComponent
    from fmu.vessel import PAPER_HULL

    if controller_fmu is not None and actions is not None:
        raise UserError("actions and a controller FMU exclude each other: the controller FMU sets the thrust", field="actions")
    hull = hull or PAPER_HULL
    harbor = resolve_harbor(harbor_path, hull=hull)
    if start is not None:
        from fmu.harbor.approach import pose_problem

        why = pose_problem(harbor, *start, hull)
        if why:
            raise UserError(f"start pose ({start[0]:g}, {start[1]:g}, {math.degrees(start[2]):g} deg) in harbour "
                            f"{harbor.name!r}: {why}", field="start")
        start = np.array([0.0, 0.0, 0.0, *start])
    else:
        start = harbor.start_state(case)
    check_steps(steps)
    _check_seed(seed)
    actions = _check_actions(actions, "actions")
    controller = None if controller_fmu is None else load_controller(controller_fmu)
    environment = harbor.environment if environment is None else environment
    if environment is not None and not isinstance(environment, (EnvironmentFMU, DisturbanceSpec)):
        environment = parse_environment(environment, "environment")
    if environment is not None and disturbance is not None:
        raise UserError("a constant disturbance and an environment both drive the vessel's tau_d: give one",
                        field="disturbance")
    tau_d = np.zeros(3) if disturbance is None else np.asarray(disturbance, dtype=float).reshape(3)
    vessel = FMUComponent(build_vessel_fmu(), name="vessel")
    layer = HarborLayer(harbor, hull=hull, name="harbor")
    components: list[Component] = [vessel, layer]
    connections = [Connection("vessel", n, "harbor", n) for n in ("X", "Y", "psi")]
    externals = [("vessel", n) for n in DISTURBANCE_NAMES]
    parameters: dict[str, dict[str, Any]] = {"vessel": dict(vessel_parameters)} if vessel_parameters else {}
    weather = None
    if environment is not None:  # its outputs drive the vessel's tau_d (docs/cosimulation.md's convention)
        component, parameters["environment"] = environment_component(environment, np.random.default_rng(seed))
        components.insert(1, component)
        connections += [Connection(*c) for c in environment_connections(component, environment)]
        externals = []
        weather = disturbance_record(environment, parameters["environment"])
    harbor_file = None if harbor_path is None else str(harbor_path)
    if controller is None:
        externals += [("vessel", n) for n in ACTION_NAMES]
        source = {"kind": "actions" if actions is not None else "zero", "harbor_file": harbor_file}
    else:
        components.insert(1, controller)
        connections += [Connection("vessel", n, controller.name, n) for n in STATE_NAMES]
        connections += [Connection(controller.name, n, "vessel", n) for n in ACTION_NAMES]
        source = _with_provenance({"kind": "fmu", "path": str(controller_fmu), "harbor_file": harbor_file})
    if controller is not None:
        parameters[controller.name] = dict(controller_parameters or {})
    where = f"case {case}" if case is not None else f"start ({start[3]:g}, {start[4]:g}, {math.degrees(start[5]):g} deg)"
    master = Master(components, connections, external_inputs=externals, source=where, parameters=parameters)
    starts = {"vessel": {**dict(zip(STATE_NAMES, map(float, start))),
                         **({} if environment is not None else dict(zip(DISTURBANCE_NAMES, map(float, tau_d))))}}
    sim = _run(master, steps, actions, vessel, layer, starts=starts, case=case, source=source, moor=moor)
    sim.disturbance = weather
    return sim


def load_controller(path: str | os.PathLike, name: str = "controller") -> FMUComponent:
    """A controller FMU as a master component, its interface checked (UserError naming the file)."""
    from fmu.fmi.fmu_component import FMUComponent

    path = Path(path)
    controller = FMUComponent(path, name=name)  # a damaged archive is a UserError there
    check_controller(controller, path)
    return controller


def _with_provenance(source: dict[str, Any]) -> dict[str, Any]:
    """A controller FMU's source plus its export provenance (algorithm, seed, weights hash, ...), if it has one."""
    return {**source, **{k: v for k, v in read_provenance(source["path"]).items() if k not in source}}


def check_controller(controller: FMUComponent, path: Path) -> None:
    """Inputs u, v, r, X, Y, psi and outputs tau_u, tau_r (Real), and a binary for this platform."""

    def missing(names: tuple[str, ...], causality: str) -> list[str]:
        return [n for n in names if (v := controller.variable(n)) is None or v.causality != causality or v.type != "Real"]

    lacks = [f"{causality}s {', '.join(names)}" for causality, names in
             (("input", missing(STATE_NAMES, "input")), ("output", missing(ACTION_NAMES, "output"))) if names]
    if lacks:
        raise UserError(f"{path}: not a berthing controller FMU: no Real {' and no Real '.join(lacks)} "
                        f"(needs inputs {', '.join(STATE_NAMES)} and outputs {', '.join(ACTION_NAMES)})")
    controller.fmu.require_binary()


def simulate_system(ssd_path: str | os.PathLike, steps: int | None = None, actions: np.ndarray | None = None,
                    moor: bool = False) -> Simulation:
    """An .ssd system (see docs/cosimulation.md) for ``steps`` steps (default: its DefaultExperiment).

    The system needs one vessel (a component with outputs u, v, r, X, Y, psi and inputs tau_u,
    tau_r) and one harbor layer (outputs contact, clearance, boundary_violation). External
    inputs driving the vessel's tau_u/tau_r take ``actions`` (zero without); others hold their start values.
    An FMU driving the vessel's tau_u/tau_r (the controller of examples/systems/closed_loop.ssd) is
    named in the source as ``{"kind": "fmu", "path": ..., "system": ...}``. Every FMU of the system
    must have a binary for this platform. ``moor``: as in :func:`simulate_case`.
    """
    from fmu.cosim.ssp import read_system

    spec = read_system(ssd_path)  # an FMU that cannot be read is a UserError naming the file and the component
    master = spec.master(record=True)
    vessel = _find(spec.components, outputs=STATE_NAMES, inputs=ACTION_NAMES, what="a vessel (outputs u, v, r, X, Y, psi; inputs tau_u, tau_r)", where=spec.path.name)
    layer = _find(spec.components, outputs=STOP_SIGNALS + ("clearance",), inputs=(), what="a harbor layer (outputs contact, clearance, boundary_violation)", where=spec.path.name)
    if steps is None:
        if spec.stop_time is None:
            raise UserError(f"{spec.path.name}: no DefaultExperiment stopTime: give the number of steps", field="steps")
        exact = (spec.stop_time - spec.start_time) / spec.step_size
        steps = int(round(exact)) if exact <= MAX_STEPS else MAX_STEPS + 1
        if steps > MAX_STEPS:
            raise UserError(f"{spec.path.name}: DefaultExperiment stopTime {spec.stop_time:g} is {exact:,.0f} steps, more than "
                            f"{MAX_STEPS:,} (the whole trajectory is recorded in memory); give fewer steps", field="steps")
    check_steps(steps)
    actions = _check_actions(actions, "actions")
    fmus = _fmu_components(spec.components)  # read_system has checked each for a binary of this platform
    drivers = {c.source_component for c in spec.connections if c.target_component == vessel.name and c.target_variable in ACTION_NAMES}
    controllers = [c for c in fmus if c.name in drivers]
    if len(controllers) == 1:  # a closed loop: name the FMU driving the thrust
        source = _with_provenance({"kind": "fmu", "path": str(controllers[0].fmu.path), "system": str(ssd_path)})
    else:
        source = {"kind": "system", "system": str(ssd_path), "actions": actions is not None}
    return _run(master, steps, actions, vessel, layer, starts=None, case=None, source=source, moor=moor)


def _fmu_components(components: list[Component]) -> list[FMUComponent]:
    from fmu.fmi.fmu_component import FMUComponent

    return [c for c in components if isinstance(c, FMUComponent)]


def _run(master: Master, steps: int, actions: np.ndarray | None, vessel: Component, layer: Component,
         starts: dict | None, case: int | None, source: dict, moor: bool = False) -> Simulation:
    """Initialise, then step through the master's loop; the stop rules and the actions are its per-step hook."""
    handle = None
    if actions is not None:
        try:
            handle = master.external_handle([(vessel.name, n) for n in ACTION_NAMES])
        except UserError:
            raise UserError(f"{master.source}: actions need {vessel.name}.tau_u and {vessel.name}.tau_r driven by system inputs",
                            field="actions") from None
    rules = _StopRules(master, vessel, layer, moor)

    def on_step(stepper: Stepper) -> bool:
        """Stop at a contact, a boundary violation or divergence; else apply the next action."""
        if rules.outcome() is not None:
            return True
        k = stepper.steps_done
        if handle is not None and k < steps:
            stepper.set_external(handle, actions[k] if k < len(actions) else 0.0)
        return False

    status, reason = "completed", ""
    try:
        master.initialize(start_values=starts)
        if not on_step(master):  # the start point: already stopped, or the first action
            master.run(steps=steps, on_step=on_step)
        recording = master.recording
        status, reason = rules.outcome() or (status, reason)
    except SimulationError as exc:
        recording, status, reason = exc.recording, "error", str(exc)
    finally:
        master.close()
    columns = _trajectory_columns(master, recording, vessel, layer)
    return Simulation(columns, status, reason, master.step_size, getattr(layer, "harbor", None), getattr(layer, "hull", None), case, source)


class _StopRules:
    """Where ``berth simulate`` stops: the divergence guard (``fmu.task.is_sane``), then a contact or
    boundary violation of the harbor layer (docs/cosimulation.md, "The closed loop with FMUs only"),
    then with ``moor`` the first berthed state of the layer's harbour task (``fmu.task.is_berthed``):
    the lines are made fast there. The mooring task holds the ship at rest at that state until T, so
    its outcome at T is the outcome at that state, and the run can end there."""

    def __init__(self, master: Master, vessel: Component, layer: Component, moor: bool = False) -> None:
        from fmu.task import task_from_harbor

        self.master, self.vessel, self.layer = master, vessel, layer
        self.state = master.output_handle([(vessel.name, n) for n in STATE_NAMES])
        self.stops = master.output_handle([(layer.name, n) for n in STOP_SIGNALS])
        harbor = getattr(layer, "harbor", None)
        if moor and harbor is None:
            raise UserError(f"mooring needs the harbour's berth: {layer.name} is not the harbour layer of fmu.collision",
                            field="moor")
        self.task = task_from_harbor(harbor) if moor else None

    def outcome(self) -> tuple[str, str] | None:
        """(status, reason) at the current point, or None to go on."""
        master = self.master
        state = master.output(self.state).tolist()
        if not is_sane(state):  # before contact: a diverged ship flies through the walls
            values = ", ".join(f"{n}={x:.3g}" for n, x in zip(STATE_NAMES, state))
            return "diverged", (f"{self.vessel.name} diverged at t={master.time:g} s ({values}; the guard is "
                                f"|u|, |v| <= {DIVERGED_SPEED:g} m/s, |r| <= {DIVERGED_YAW_RATE:g} rad/s)")
        hit = [f"{self.layer.name}.{n}" for n, x in zip(STOP_SIGNALS, master.output(self.stops)) if x]
        if hit:
            return "stopped", f"{' and '.join(hit)} at t={master.time:g} s"
        if self.task is not None and bool(is_berthed(np.array(state), self.task, False)):
            return "moored", f"berthed at t={master.time:g} s: the lines are made fast (the ship is held there until T)"
        return None


def _trajectory_columns(master: Master, recording: Recording, vessel: Component, layer: Component) -> dict[str, np.ndarray]:
    """The trajectory columns first (README "Usage": time, state, action, contact, clearance), then the rest."""
    refs = {n: (vessel.name, n) for n in STATE_NAMES + ACTION_NAMES + DISTURBANCE_NAMES if vessel.variable(n) is not None}
    refs.update({n: (layer.name, n) for n in HARBOR_OUTPUTS if layer.variable(n) is not None})
    columns: dict[str, np.ndarray] = {"time": recording["time"]}
    used = {"time"}
    for name, ref in refs.items():
        handle = master.output_handle(ref)
        slot_name = handle.names[0]
        if slot_name in recording.columns:
            columns[name] = recording[slot_name]
            used.add(slot_name)
        else:  # an unconnected input: its constant value
            columns[name] = np.full(len(recording), float(master.output(handle)[0]))
    missing = [n for n in TRAJECTORY_COLUMNS if n not in columns]
    assert not missing, f"trajectory columns {missing} not found"
    ordered = {n: columns[n] for n in TRAJECTORY_COLUMNS}
    ordered.update({n: v for n, v in columns.items() if n not in ordered})
    ordered.update({n: v for n, v in recording.columns.items() if n not in used and n not in ordered})
    return ordered


def _find(components: list[Component], outputs: tuple[str, ...], inputs: tuple[str, ...], what: str, where: str) -> Component:
    found = [c for c in components
             if all(c.variable(n) is not None and c.variable(n).causality == "output" for n in outputs)
             and all(c.variable(n) is not None and c.variable(n).causality == "input" for n in inputs)]
    if len(found) != 1:
        raise UserError(f"{where}: berth simulate needs exactly one component that is {what}; found {len(found)}")
    return found[0]


def _check_seed(seed: int) -> None:
    """The seed of the spec's draws: a whole number in [0, MAX_SEED], as a run's (numpy's generators take
    no negative one; a larger one went into the sidecar, whose JSON reader refuses integers of over 19 digits)."""
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or not 0 <= seed <= MAX_SEED:
        raise UserError(f"must be a whole number in [0, {MAX_SEED}], got {seed!r}", field="seed")


def _check_actions(actions: np.ndarray | None, where: str) -> np.ndarray | None:
    if actions is None:
        return None
    actions = real_array(actions, where)
    if actions.ndim != 2 or actions.shape[1] != 2:
        raise UserError(f"{where}: expected K rows of [tau_u, tau_r], got shape {actions.shape}")
    _check_range(actions, f"{where}: row", first=1)
    return actions


def _check_range(actions: np.ndarray, where: str, first: int) -> None:
    """Every action finite and within [ACTION_LOW, ACTION_HIGH] (README "The model and the task"); rows count from ``first``."""
    bad = np.flatnonzero(~np.isfinite(actions).all(1) | (actions < ACTION_LOW).any(1) | (actions > ACTION_HIGH).any(1))
    if bad.size:
        raise UserError(f"{where} {int(bad[0]) + first}: {actions[bad[0]].tolist()} is not within [{ACTION_LOW:g}, {ACTION_HIGH:g}]")


def read_actions(path: str | os.PathLike) -> np.ndarray:
    """An actions CSV: header ``tau_u,tau_r``, one row per step (K, 2); a bad file is a UserError."""
    import csv

    path = Path(path)
    text = read_text(path, "actions file")  # its size limit and strict UTF-8: /dev/zero was read for ever
    try:
        rows = [row for row in csv.reader(text.splitlines()) if row and any(cell.strip() for cell in row)]
    except csv.Error as exc:
        raise UserError(f"{path}: not a CSV file ({exc})") from None
    if not rows or [c.strip() for c in rows[0]] != list(ACTION_NAMES):
        got = ",".join(rows[0]) if rows else "an empty file"
        raise UserError(f"{path}: the header must be exactly {','.join(ACTION_NAMES)}, got {got!r}")
    values = []
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != 2:
            raise UserError(f"{path}: line {i}: expected 2 values (tau_u,tau_r), got {len(row)}")
        try:
            values.append([parse_number(c) for c in row])
        except ValueError:
            raise UserError(f"{path}: line {i}: {','.join(row)!r} is not two decimal numbers within "
                          f"[{ACTION_LOW:g}, {ACTION_HIGH:g}]") from None
    if not values:
        raise UserError(f"{path}: no action rows after the header")
    array = np.array(values)
    _check_range(array, f"{path}: line", first=2)
    return array
