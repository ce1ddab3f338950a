"""The stepper: runs a :class:`fmu.cosim.plan.Plan` on one signal vector, one communication step at a time.

Per communication point t_k (docs/cosimulation.md, "Step order"):

0. (once, at t0) set up every component in the plan's setup order; one whose outputs after setup
   depend on inputs set before it (``initial_feedthrough``) gets the outputs driving them as the
   inputs' start values;
1. evaluate in the plan's order: set each component's inputs from the signals they are connected
   to, read its outputs;
2. hand the point to the recorder (one row at t_k), if any;
3. ``do_step`` every component from t_k to t_k + h.

All signal values live in one float64 vector. The plan's index arrays become views of it where
contiguous, so a step does no name lookups and allocates no arrays. A model error
(``fmu.errors.FMUError``) stops the run: :class:`SimulationError` carries component, time,
message and the recording up to the last complete communication point.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fmu.arrays import finite_array
from fmu.component import Component
from fmu.errors import FMUError, UserError
from fmu.cosim.plan import IN, OUT, Connection, ExternalHandle, Plan, Ref, Settings, SignalHandle, index_of, merge
from fmu.cosim.recorder import Recorder, Recording

StepHook = Callable[["Stepper"], object]  # after each step; a truthy result stops the run (a str: the reason)
MAX_STEPS = 1_000_000  # of one run: about 20 recorded columns of float64, 160 MB at the limit (docs/reliability.md)


def check_steps(steps: object) -> None:
    """``steps`` of one run: a whole number in [0, MAX_STEPS], else a UserError naming it (10**12 steps
    asked for a 7 TiB recording, or ran for ever unrecorded)."""
    if not isinstance(steps, (int, np.integer)) or isinstance(steps, (bool, np.bool_)) or steps < 0:
        raise UserError(f"steps must be a whole number >= 0, got {steps!r}", field="steps")
    if steps > MAX_STEPS:
        raise UserError(f"steps {steps} is more than {MAX_STEPS:,} (the whole trajectory is recorded in memory)", field="steps")


class SimulationError(UserError):
    """A component failed during the run; ``recording`` holds what was simulated before.

    A UserError (like ``FMUError``): its cause is the model or its settings, so the CLI prints one line.
    """

    def __init__(self, component: str, time: float, message: str, recording: Recording) -> None:
        super().__init__(f"{component} at t={time:g} s: {message}")
        self.component = component
        self.time = time
        self.message = message
        self.recording = recording


@dataclass
class _Op:
    """One evaluation operation: set a component's inputs (gather) or read its outputs (copy)."""

    kind: int
    component: Component
    gather: np.ndarray | None = None  # IN: indices into the signal vector (None when a view suffices)
    buffer: np.ndarray | None = None  # IN: input values; OUT: view of the signal vector


class Stepper:
    """Initialises, steps and closes the components of ``plan``; rows go to ``recorder`` (None: none).

    ``signals`` is the signal vector (never rebound: the operations hold views of it), ``time``
    the current communication point.
    """

    def __init__(self, plan: Plan, recorder: Recorder | None = None) -> None:
        self.plan = plan
        self.source = plan.source
        self.step_size = plan.step_size
        self.components = plan.components
        self.recorder = recorder
        self._write = recorder.write if recorder is not None and recorder.active else None  # None: record nothing
        self.signals = np.zeros(plan.n_slots)
        ops = {op: self._op(*op) for op in plan.order}
        self._ops_init = [ops[op] for op in plan.init_order]
        self._ops_after = [ops[op] for op in plan.after_order]
        self._ops_before = [ops[op] for op in plan.before_order]
        self._pending = False  # the current point is evaluated but not yet written as a row
        self._k = 0
        self._t0 = 0.0
        self.time = 0.0
        self._state = "new"  # new | ready | failed | closed
        self._status = "running"
        self._reason = ""
        self._used_starts: dict[str, dict] = {}

    def _op(self, ci: int, kind: int) -> _Op:
        plan, comp = self.plan, self.components[ci]
        if kind == OUT:
            off = plan.out_offset[ci]
            return _Op(OUT, comp, buffer=self.signals[off : off + len(comp.outputs)])
        index = index_of(plan.gather[ci].tolist())
        if isinstance(index, slice):
            return _Op(IN, comp, buffer=self.signals[index])  # a view: no copy needed
        return _Op(IN, comp, gather=plan.gather[ci], buffer=np.zeros(len(comp.inputs)))

    # -- names and handles (resolved by the plan, once) ----------------------------------------
    @property
    def connections(self) -> list[Connection]:
        return self.plan.connections

    @property
    def external_names(self) -> tuple[str, ...]:
        return self.plan.external_names

    @property
    def record_names(self) -> tuple[str, ...]:
        return self.recorder.names if self.recorder is not None else ()

    @property
    def steps_done(self) -> int:
        """Communication steps since the start time."""
        return self._k

    def external_handle(self, refs: Iterable[Ref] | Ref) -> ExternalHandle:
        """Handle on external inputs (by external name, ``"component.input"`` or tuple)."""
        return self.plan.external_handle(refs)

    def output_handle(self, refs: Iterable[Ref] | Ref) -> SignalHandle:
        """Handle on signals (outputs, externals, inputs by the signal that drives them, aliases)."""
        return self.plan.output_handle(refs)

    def set_external(self, handle: ExternalHandle, values: np.ndarray | Sequence[float] | float) -> None:
        """Set external inputs; they apply from the current communication point on. ``values``: one finite real
        number per input, or one for all; anything else (complex, strings, None, NaN, another count) is a
        UserError naming the inputs (:func:`fmu.arrays.finite_array`, as the gym env checks its actions)."""
        self.signals[handle.index] = finite_array(values, f"external input {', '.join(handle.names)}",
                                                  (len(handle.names),), broadcast=True)

    def output(self, handle: SignalHandle) -> np.ndarray:
        """Current values (a view of the signal vector for contiguous handles: copy to keep)."""
        return self.signals[handle.index]

    def signal(self, name: Ref) -> float:
        """Current value of one signal by name (slow path: resolves the name each call)."""
        return float(self.signals[self.plan.slot(name, "signal")])

    # -- setting up ----------------------------------------------------------------------------
    def initialize(self, start_time: float | None = None, parameters: Settings | None = None, start_values: Settings | None = None) -> None:
        """Set up every component (or, when already set up, reset it with these values) and evaluate t0.

        ``parameters``/``start_values`` ({component: {name: value}}) override the plan's own
        (e.g. an .ssd's parameter bindings). External inputs start at their start values (or 0).
        """
        if self._state == "closed":
            raise RuntimeError("master is closed")
        plan = self.plan
        parameters = parameters or {}
        start_values = start_values or {}
        plan.check_settings(parameters, "parameter")
        plan.check_settings(start_values, "start value")
        self._t0 = plan.start_time if start_time is None else float(start_time)
        merged_p = merge(plan.parameters, parameters)
        merged_s = merge(plan.start_values, start_values)
        first = self._state == "new"
        self._begin()

        def setup(comp: Component, starts: dict) -> None:
            if first:
                comp.setup(self._t0, merged_p.get(comp.name, {}), starts)
            else:
                _reset(comp, merged_p.get(comp.name, {}), starts)

        self._setup_all(setup, merged_s)
        self._used_starts = merged_s
        self._fill_start_slots(merged_s)
        self._ready()

    def reset(self, parameters: Settings | None = None, start_values: Settings | None = None) -> None:
        """Back to the start time: every component ``reset()`` (with overrides for this reset, if given)."""
        if self._state == "new":
            self.initialize(parameters=parameters, start_values=start_values)
            return
        self.plan.check_settings(parameters or {}, "parameter")
        self.plan.check_settings(start_values or {}, "start value")
        self._begin()
        self._setup_all(lambda comp, starts: _reset(comp, (parameters or {}).get(comp.name), starts), start_values or {})
        self._fill_start_slots(merge(self._used_starts, start_values or {}))
        self._ready()

    def _setup_all(self, setup: Callable[[Component, dict], None], starts: Mapping[str, Mapping[str, float]]) -> None:
        """``setup(component, start_values)`` in the setup order; inputs a component needs before its
        setup (``initial_feedthrough``) get the current values of the outputs driving them."""
        plan = self.plan
        for ci in plan.setup_order:
            comp = self.components[ci]
            values = {**starts.get(comp.name, {}), **{name: float(self.signals[slot]) for name, slot in plan.initial_inputs[ci]}}
            try:
                setup(comp, values)
                if ci in plan.setup_sources:
                    off = plan.out_offset[ci]
                    np.copyto(self.signals[off : off + len(comp.outputs)], comp.get_outputs())
            except FMUError as exc:
                self._raise_failure(exc, comp)

    def _begin(self) -> None:
        self._k, self.time = 0, self._t0
        if self.recorder is not None:
            self.recorder.clear()
        self._pending = False
        self._status, self._reason = "running", ""

    def _fill_start_slots(self, starts: Mapping[str, Mapping[str, float]]) -> None:
        plan = self.plan
        fixed = set(plan.constants.values()) | set(plan.externals.values())
        for ci, comp in enumerate(self.components):
            for ii, var in enumerate(comp.inputs):
                slot = int(plan.gather[ci][ii])
                if slot in fixed:
                    value = starts.get(comp.name, {}).get(var.name, var.start)
                    self.signals[slot] = 0.0 if value is None else float(value)

    def _ready(self) -> None:
        self._state = "ready"
        self._evaluate(self._ops_init)
        self._pending = True

    # -- stepping ------------------------------------------------------------------------------
    def _evaluate(self, ops: list[_Op]) -> None:
        signals = self.signals
        comp = None
        try:
            for op in ops:
                comp = op.component
                if op.kind:
                    np.copyto(op.buffer, comp.get_outputs())
                else:
                    if op.gather is not None:
                        np.take(signals, op.gather, out=op.buffer)
                    comp.set_inputs(op.buffer)
        except FMUError as exc:
            self._raise_failure(exc, comp)

    def reserve(self, steps: int) -> None:
        """Preallocate the recording for ``steps`` more communication steps."""
        if self.recorder is not None:
            self.recorder.reserve(self._k + steps + 1)

    def step(self) -> None:
        """One communication step: record t_k, do_step every component to t_k + h, evaluate t_{k+1}."""
        if self._state != "ready":
            raise RuntimeError(f"master is {self._state}: initialize() first" if self._state == "new" else f"master is {self._state}")
        if self._ops_before:  # externals may have changed since t_k was evaluated
            self._evaluate(self._ops_before)
        write = self._write
        if write is not None:
            write(self._k, self.time, self.signals)
        self._pending = False
        t, h = self.time, self.step_size
        comp = None
        try:
            for comp in self.components:
                comp.do_step(t, h)
        except FMUError as exc:
            self._raise_failure(exc, comp)
        self._k += 1
        self.time = self._t0 + self._k * h
        self._evaluate(self._ops_after)
        self._pending = True  # t_{k+1} is evaluated; recorded at the next step (or by `recording`)

    def run(self, *, steps: int | None = None, on_step: StepHook | None = None, stop_time: float | None = None,
            stop_on: Iterable[Ref] = ()) -> Recording:
        """Step ``steps`` steps (or to ``stop_time``, or to the plan's stop time); initializes if needed.

        After each step the run stops at the first communication point where a ``stop_on`` signal
        is non-zero, or where ``on_step(self)`` returns a truthy value (a str is the reason); that
        row is recorded and the recording's status is ``"stopped"``. Raises
        :class:`SimulationError` (with the partial recording) on a model error.
        """
        if steps is not None:
            check_steps(steps)
        if self._state == "new":
            self.initialize()
        if steps is None:  # (from the start time: after initialize)
            steps = self._steps_to(self.plan.stop_time if stop_time is None else stop_time)
        stops = [self.plan.slot(ref, "stop_on") for ref in stop_on]
        names = [self.plan.slot_names[s] for s in stops]
        self.reserve(steps)
        signals = self.signals
        for _ in range(steps):
            self.step()
            for slot, name in zip(stops, names):
                if signals[slot] != 0.0:
                    self._status, self._reason = "stopped", f"{name} at t={self.time:g} s"
                    return self.recording
            if on_step is not None and (verdict := on_step(self)):
                self._status, self._reason = "stopped", verdict if isinstance(verdict, str) else ""
                return self.recording
        self._status = "completed"
        return self.recording

    def _steps_to(self, stop: float | None) -> int:
        """The steps from the current point to ``stop`` (at least 0); a UserError for no stop time, or one that
        is not a finite number or lies more than MAX_STEPS steps ahead."""
        if stop is None:
            raise self.plan.error("run", "no stop time: pass stop_time or steps (or set DefaultExperiment stopTime)")
        if not (isinstance(stop, (int, float, np.integer, np.floating)) and math.isfinite(stop)):
            raise UserError(f"stop_time must be a finite number, got {stop!r}", field="stop_time")
        exact = (stop - self.time) / self.step_size
        if exact > MAX_STEPS:
            raise UserError(f"stop_time {stop:g} is {exact:,.0f} steps ahead, more than {MAX_STEPS:,} (the whole trajectory "
                            "is recorded in memory)", field="stop_time")
        return max(0, int(round(exact)))

    def _raise_failure(self, exc: FMUError, comp: Component | None) -> None:
        self._state = "failed"
        self._status = "error"
        name = getattr(exc, "component", None) or (comp.name if comp is not None else "?")
        time = getattr(exc, "time", None)
        time = self.time if time is None else time
        message = getattr(exc, "message", None) or str(exc)
        self._reason = f"{name} at t={time:g} s: {message}"
        raise SimulationError(name, time, message, self.recording) from exc

    @property
    def recording(self) -> Recording:
        """A copy of the rows so far, the current point last (``status``/``reason``: how the run ended)."""
        if self.recorder is None:
            return Recording({"time": np.zeros(0)}, self.step_size, self._status, self._reason)
        current = (self.time, self.signals) if self._pending else None
        return self.recorder.recording(self._status, self._reason, current)

    def close(self) -> None:
        """Terminate every component (idempotent)."""
        if self._state == "closed":
            return
        if self._state != "new":
            for comp in self.components:
                comp.terminate()
        self._state = "closed"

    def __enter__(self) -> Stepper:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _reset(comp: Component, parameters: Mapping | None, start_values: Mapping | None) -> None:
    """``comp.reset()``, with overrides only when there are any (so ``reset(self)`` suffices for most)."""
    if parameters or start_values:
        comp.reset(parameters=dict(parameters or {}), start_values=dict(start_values or {}))
    else:
        comp.reset()
