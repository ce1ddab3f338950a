"""The co-simulation master: a :class:`fmu.cosim.plan.Plan` run by a :class:`fmu.cosim.stepper.Stepper` into a
:class:`fmu.cosim.recorder.Recorder` (docs/cosimulation.md, "Python API").

- :mod:`fmu.cosim.plan`: components, connections, externals, aliases, parameters, start values, step
  size and the Gauss-Seidel order by declared feedthrough; checked when built, runs nothing.
- :mod:`fmu.cosim.stepper`: the signal vector; initialises, steps (a loop with a per-step hook) and closes.
- :mod:`fmu.cosim.recorder`: the rows, preallocated; returns a :class:`Recording`.

:class:`Master` builds all three from Python arguments; ``fmu.cosim.ssp.SystemSpec.master()`` from an .ssd.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from fmu.component import Component
from fmu.cosim.plan import Connection, ExternalHandle, Plan, Ref, Settings, SignalHandle
from fmu.cosim.recorder import Recorder, Recording
from fmu.cosim.stepper import SimulationError, StepHook, Stepper

Record = bool | str | Sequence[str]


class Master(Stepper):
    """Steps components connected by ``connections`` with a fixed communication step.

    The arguments are those of :class:`fmu.cosim.plan.Plan` plus ``record``: True (every output and
    external input; ``"all"`` is the same), ``"connected"`` (connected signals and externals
    only), a sequence of signal names (those on top of ``"connected"``) or False (no recording,
    fastest). The plan is checked here, before any component is set up.
    """

    def __init__(
        self,
        components: Sequence[Component],
        connections: Iterable[Connection | str],
        step_size: float = 1.0,
        external_inputs: Iterable[Ref] | Mapping[str, Iterable[Ref]] = (),
        record: Record = True,
        source: str = "system",
        aliases: Mapping[str, Ref] | None = None,
        parameters: Settings | None = None,
        start_values: Settings | None = None,
        start_time: float = 0.0,
        stop_time: float | None = None,
    ) -> None:
        plan = Plan(components, connections, step_size=step_size, external_inputs=external_inputs, source=source,
                    aliases=aliases, parameters=parameters, start_values=start_values, start_time=start_time,
                    stop_time=stop_time)
        super().__init__(plan, recorder_for(plan, record))

    @classmethod
    def from_plan(cls, plan: Plan, record: Record = True) -> Master:
        """The master of an already checked plan (e.g. ``Plan.from_system(spec)``)."""
        master = cls.__new__(cls)
        Stepper.__init__(master, plan, recorder_for(plan, record))
        return master


def recorder_for(plan: Plan, record: Record) -> Recorder:
    """The recorder of ``record`` (see :class:`Master`) for ``plan``."""
    slots = plan.record_slots(record)
    return Recorder(slots, [plan.slot_names[s] for s in slots], plan.step_size)


__all__ = [
    "Connection", "ExternalHandle", "Master", "Plan", "Recorder", "Recording", "Ref", "SignalHandle",
    "SimulationError", "StepHook", "Stepper", "recorder_for",
]
