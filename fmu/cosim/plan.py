"""The co-simulation plan: what a system connects and in which order it is evaluated, checked before any run.

A :class:`Plan` resolves components, connections, external inputs, aliases, parameters, start
values and the step size into slots of one signal vector and index arrays, and orders the
evaluation Gauss-Seidel by the declared feedthrough (docs/cosimulation.md, "Step order"). It
refuses bad systems (unknown names, causality and type errors, inputs driven twice, required
inputs left open, algebraic loops) when it is built. It only reads the components' declared
variables: it never instantiates, sets up or steps one (that is :mod:`fmu.cosim.stepper`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Union

import numpy as np

from fmu.component import Component, Variable
from fmu.errors import UserError

Ref = Union[str, tuple[str, str]]  # "component.variable" or ("component", "variable")
Settings = Mapping[str, Mapping[str, object]]  # {component: {variable: value}}

IN, OUT = 0, 1  # the two evaluation operations of a component: set inputs, read outputs
Operation = tuple[int, int]  # (component index, IN | OUT)


@dataclass(frozen=True)
class Connection:
    """``source_component.source_variable -> target_component.target_variable``.

    ``where`` names the element in its file for error messages (e.g. ``ssd:Connection #3``).
    """

    source_component: str
    source_variable: str
    target_component: str
    target_variable: str
    where: str = ""

    @classmethod
    def parse(cls, text: str, where: str = "") -> Connection:
        """``"vessel.X -> harbor.X"``."""
        parts = [p.strip() for p in text.split("->")]
        if len(parts) != 2 or "." not in parts[0] or "." not in parts[1]:
            raise UserError(f"{where or 'connection'} {text!r}: expected 'component.output -> component.input'")
        (sc, sv), (tc, tv) = (p.split(".", 1) for p in parts)
        return cls(sc, sv, tc, tv, where)

    def __str__(self) -> str:
        return f"{self.source_component}.{self.source_variable} -> {self.target_component}.{self.target_variable}"


@dataclass(frozen=True)
class ExternalHandle:
    """Pre-resolved external inputs: ``stepper.set_external(handle, values)``."""

    index: slice | np.ndarray
    names: tuple[str, ...]


@dataclass(frozen=True)
class SignalHandle:
    """Pre-resolved signals: ``stepper.output(handle)`` (a view when the signals are contiguous)."""

    index: slice | np.ndarray
    names: tuple[str, ...]


def as_ref(ref: Ref) -> tuple[str, str]:
    """``"a.x"`` or ``("a", "x")`` -> ``("a", "x")``; a bare name (an external, an alias) -> ``("", name)``."""
    if isinstance(ref, tuple):
        return ref
    if "." not in ref:
        return ("", ref)
    comp, var = ref.split(".", 1)
    return comp, var


def ref_list(refs: Iterable[Ref] | Ref) -> list[Ref]:
    """One ref or many: ``"a.x"``, ``("a", "x")``, or an iterable of those."""
    if isinstance(refs, str) or (isinstance(refs, tuple) and len(refs) == 2 and all(isinstance(r, str) for r in refs)):
        return [refs]
    return list(refs)


def index_of(slots: Sequence[int]) -> slice | np.ndarray:
    """A slice when the slots are contiguous and increasing (views, fast), else an index array."""
    if slots and all(b == a + 1 for a, b in zip(slots, slots[1:])):
        return slice(slots[0], slots[-1] + 1)
    return np.asarray(slots, dtype=np.intp)


def merge(base: Settings, over: Settings) -> dict[str, dict]:
    """``over`` on top of ``base``, per component."""
    merged = {k: dict(v) for k, v in base.items()}
    for k, v in over.items():
        merged.setdefault(k, {}).update(v)
    return merged


class System(Protocol):
    """What :meth:`Plan.from_system` reads of a described system (:class:`fmu.cosim.ssp.SystemSpec`, one
    layer up, docs/architecture.md)."""

    path: Path
    components: list[Component]
    connections: list[Connection]
    externals: dict[str, list[tuple[str, str]]]
    aliases: dict[str, tuple[str, str]]
    parameters: dict[str, dict[str, object]]
    start_values: dict[str, dict[str, float]]
    start_time: float
    stop_time: float | None
    step_size: float


class Plan:
    """A checked system: slots of the signal vector, index arrays and the evaluation and setup orders.

    ``external_inputs`` are component inputs the caller sets each step (a list of refs, each its
    own external named ``"component.input"``, or a mapping name -> refs for one external value
    driving several inputs); ``aliases`` name signals (an .ssd's system outputs); ``parameters``
    and ``start_values`` ({component: {name: value}}) are the system's own, overridable when the
    stepper initialises. ``source`` names the file the system came from, for error messages.

    Resolved (read-only after construction): ``n_slots``, ``slot_names``, ``names`` (signal name or
    alias -> slot), ``externals`` (external name -> slot), ``constants`` ((component, input) ->
    slot of an unconnected optional input), ``gather`` (per component: the slot of each input),
    ``out_offset`` (per component: its first output slot), ``order`` (every operation, topological),
    ``init_order``/``after_order``/``before_order`` (after setup, after ``do_step``, before
    ``do_step`` when externals changed), ``setup_order``, ``initial_inputs`` (per component: (input,
    slot) passed as start values at setup) and ``setup_sources`` (outputs read right after setup).
    """

    def __init__(
        self,
        components: Sequence[Component],
        connections: Iterable[Connection | str],
        step_size: float = 1.0,
        external_inputs: Iterable[Ref] | Mapping[str, Iterable[Ref]] = (),
        source: str = "system",
        aliases: Mapping[str, Ref] | None = None,
        parameters: Settings | None = None,
        start_values: Settings | None = None,
        start_time: float = 0.0,
        stop_time: float | None = None,
    ) -> None:
        self.source = source
        if not (step_size > 0 and math.isfinite(step_size)):
            raise UserError(f"{source}: step size must be a positive number, got {step_size!r}")
        self.step_size = float(step_size)
        self.components = list(components)
        self._by_name: dict[str, int] = {}
        for i, comp in enumerate(self.components):
            if not comp.name or "." in comp.name:
                raise UserError(f"{source}: component name {comp.name!r} must be non-empty and contain no '.'")
            if comp.name in self._by_name:
                raise UserError(f"{source}: two components are named {comp.name!r}")
            self._by_name[comp.name] = i
        self.connections = [c if isinstance(c, Connection) else Connection.parse(c) for c in connections]
        self.parameters = {k: dict(v) for k, v in (parameters or {}).items()}
        self.start_values = {k: dict(v) for k, v in (start_values or {}).items()}
        self.start_time = float(start_time)
        self.stop_time = stop_time
        self.check_settings(self.parameters, "parameter")
        self.check_settings(self.start_values, "start value")
        self._resolve(external_inputs, aliases or {})

    @classmethod
    def from_system(cls, spec: System) -> Plan:
        """The plan of an .ssd system read by :func:`fmu.cosim.ssp.read_system`."""
        return cls(
            spec.components, spec.connections, step_size=spec.step_size, external_inputs=spec.externals,
            source=spec.path.name, aliases=spec.aliases, parameters=spec.parameters,
            start_values=spec.start_values, start_time=spec.start_time, stop_time=spec.stop_time,
        )

    # -- names -------------------------------------------------------------------------------
    def error(self, where: str, message: str) -> UserError:
        """A UserError naming the source and the element."""
        return UserError(f"{self.source}: {where}: {message}" if where else f"{self.source}: {message}")

    def _component(self, name: str, where: str) -> int:
        if name not in self._by_name:
            known = ", ".join(self._by_name) or "none"
            raise self.error(where, f"unknown component {name!r} (components: {known})")
        return self._by_name[name]

    def _variable(self, comp: int, name: str, where: str) -> Variable:
        var = self.components[comp].variable(name)
        if var is None:
            raise self.error(where, f"component {self.components[comp].name!r} has no variable {name!r}")
        return var

    def _input(self, ref: Ref, where: str) -> tuple[int, int, Variable]:
        cname, vname = as_ref(ref)
        ci = self._component(cname, where)
        var = self._variable(ci, vname, where)
        if var.causality != "input":
            raise self.error(where, f"{cname}.{vname} is {_article(var.causality)}, not an input")
        return ci, self.components[ci].input_index(vname), var

    def check_settings(self, settings: Settings, what: str) -> None:
        """Every ``{component: {name: value}}`` names a variable (for ``what="parameter"``: a parameter)."""
        for cname, values in settings.items():
            ci = self._component(cname, f"{what}s")
            for vname in values:
                var = self._variable(ci, vname, f"{what} {cname}.{vname}")
                if what == "parameter" and var.causality != "parameter":
                    raise self.error(f"parameter {cname}.{vname}", f"is {_article(var.causality)}, not a parameter")

    def slot(self, ref: Ref, where: str) -> int:
        """The slot of a signal: an output, an external, an input (by the signal driving it) or an alias."""
        cname, vname = as_ref(ref)
        name = f"{cname}.{vname}" if cname else vname
        if name not in self.names:
            if cname:
                ci = self._component(cname, where)
                self._variable(ci, vname, where)
                raise self.error(where, f"{name} is a parameter, not a signal")
            raise self.error(where, f"no signal {name!r}")
        return self.names[name]

    def external_handle(self, refs: Iterable[Ref] | Ref) -> ExternalHandle:
        """Handle on external inputs (by external name, ``"component.input"`` or tuple)."""
        names, slots = [], []
        external_slots = set(self.externals.values())
        for ref in ref_list(refs):
            cname, vname = as_ref(ref)
            name = f"{cname}.{vname}" if cname else vname
            slot = self.names.get(name)
            if slot is None or slot not in external_slots:
                raise self.error("external_handle", f"{name!r} is not an external input (externals: {', '.join(self.externals) or 'none'})")
            names.append(name)
            slots.append(slot)
        return ExternalHandle(index_of(slots), tuple(names))

    def output_handle(self, refs: Iterable[Ref] | Ref) -> SignalHandle:
        """Handle on signals (outputs, externals, inputs by the signal that drives them, aliases)."""
        slots = [self.slot(ref, "output_handle") for ref in ref_list(refs)]
        return SignalHandle(index_of(slots), tuple(self.slot_names[s] for s in slots))

    @property
    def external_names(self) -> tuple[str, ...]:
        return tuple(self.externals)

    def record_slots(self, record: bool | str | Sequence[str]) -> list[int]:
        """Slots to record: True/``"all"`` (every output and external), ``"connected"``, extra names, or False."""
        if record is False or record is None:
            return []
        slots: list[int] = list(self.externals.values())
        for conn in self.connections:
            sc = self._by_name[conn.source_component]
            slots.append(self.out_offset[sc] + self.components[sc].output_index(conn.source_variable))
        if record is True or record == "all":
            slots += list(range(self.out_offset[0] if self.out_offset else self.n_slots, self.n_slots))
        elif isinstance(record, str):
            if record != "connected":
                raise self.error("record", f"expected True, False, 'all', 'connected' or a list of signal names, got {record!r}")
        else:
            slots += [self.slot(name, "record") for name in record]
        seen: set[int] = set()
        return [s for s in slots if not (s in seen or seen.add(s))]

    # -- resolution (once) -------------------------------------------------------------------
    def _resolve(self, external_inputs: Iterable[Ref] | Mapping[str, Iterable[Ref]], aliases: Mapping[str, Ref]) -> None:
        comps = self.components
        driver: dict[tuple[int, int], str] = {}  # (component, input) -> what drives it
        source_of: dict[tuple[int, int], tuple[int, int]] = {}  # (component, input) -> (component, output)

        if isinstance(external_inputs, Mapping):
            groups = {name: [as_ref(r) for r in ([refs] if isinstance(refs, (str, tuple)) else refs)] for name, refs in external_inputs.items()}
        else:
            groups = {}
            for ref in external_inputs:
                cname, vname = as_ref(ref)
                groups[f"{cname}.{vname}"] = [(cname, vname)]
        external_of: dict[tuple[int, int], str] = {}
        for name, refs in groups.items():
            types = set()
            for ref in refs:
                ci, ii, var = self._input(ref, f"external input {name!r}")
                key = (ci, ii)
                if key in driver:
                    raise self.error(f"external input {name!r}", f"input {comps[ci].name}.{var.name} is driven twice: by {driver[key]} and by external input {name!r}")
                driver[key] = f"external input {name!r}"
                external_of[key] = name
                types.add(var.type)
            if len(types) > 1:
                raise self.error(f"external input {name!r}", f"drives inputs of different types {sorted(types)}")

        for conn in self.connections:
            where = conn.where or f"connection {conn}"
            sc = self._component(conn.source_component, where)
            svar = self._variable(sc, conn.source_variable, where)
            tc = self._component(conn.target_component, where)
            tvar = self._variable(tc, conn.target_variable, where)
            if svar.causality != "output":
                raise self.error(where, f"{conn.source_component}.{svar.name} is {_article(svar.causality)}; a connection starts at an output")
            if tvar.causality != "input":
                raise self.error(where, f"{conn.target_component}.{tvar.name} is {_article(tvar.causality)}; a connection ends at an input")
            if svar.type != tvar.type:
                raise self.error(where, f"type mismatch: {conn.source_component}.{svar.name} is {svar.type}, {conn.target_component}.{tvar.name} is {tvar.type}")
            key = (tc, comps[tc].input_index(tvar.name))
            if key in driver:
                raise self.error(where, f"input {conn.target_component}.{tvar.name} is driven twice: by {driver[key]} and by {conn.source_component}.{svar.name}")
            driver[key] = f"{conn.source_component}.{svar.name}"
            source_of[key] = (sc, comps[sc].output_index(svar.name))

        self._allocate(driver, source_of, external_of)
        self._name_signals(aliases)
        self._check_feedthrough()
        self.order = self._evaluation_order(source_of)
        self._setup_order(source_of)
        self.init_order, self.after_order, self.before_order = self._operation_lists()

    def _allocate(self, driver: dict, source_of: dict[tuple[int, int], tuple[int, int]], external_of: dict[tuple[int, int], str]) -> None:
        """Slots: per component its externals and constants in input order (contiguous views), then outputs."""
        comps = self.components
        self.slot_names: list[str] = []
        self.externals: dict[str, int] = {}
        self.constants: dict[tuple[int, int], int] = {}

        def new_slot(name: str) -> int:
            self.slot_names.append(name)
            return len(self.slot_names) - 1

        for ci, comp in enumerate(comps):
            for ii, var in enumerate(comp.inputs):
                key = (ci, ii)
                if key in external_of and external_of[key] not in self.externals:
                    self.externals[external_of[key]] = new_slot(external_of[key])
                elif key not in driver:
                    if var.required:
                        raise self.error(f"input {comp.name}.{var.name}", "required input is neither connected nor external")
                    self.constants[key] = new_slot(f"{comp.name}.{var.name}")
        self.out_offset: list[int] = []
        for comp in comps:
            self.out_offset.append(len(self.slot_names))
            for var in comp.outputs:
                new_slot(f"{comp.name}.{var.name}")
        self.n_slots = len(self.slot_names)
        self.gather: list[np.ndarray] = []
        self.driven_by_output: list[bool] = []  # per component: an input comes from an output
        for ci, comp in enumerate(comps):
            slots = []
            for ii in range(len(comp.inputs)):
                key = (ci, ii)
                if key in source_of:
                    sc, oi = source_of[key]
                    slots.append(self.out_offset[sc] + oi)
                elif key in external_of:
                    slots.append(self.externals[external_of[key]])
                else:
                    slots.append(self.constants[key])
            self.gather.append(np.asarray(slots, dtype=np.intp))
            self.driven_by_output.append(any((ci, ii) in source_of for ii in range(len(comp.inputs))))

    def _name_signals(self, aliases: Mapping[str, Ref]) -> None:
        self.names: dict[str, int] = {name: slot for slot, name in enumerate(self.slot_names)}
        self.names.update(self.externals)
        for ci, comp in enumerate(self.components):  # an input's name reads the signal that drives it
            for ii, var in enumerate(comp.inputs):
                self.names.setdefault(f"{comp.name}.{var.name}", int(self.gather[ci][ii]))
        for alias, ref in aliases.items():
            cname, vname = as_ref(ref)
            target = f"{cname}.{vname}" if cname else vname
            if target not in self.names:
                raise self.error(f"alias {alias!r}", f"no signal {target!r}")
            self.names[alias] = self.names[target]

    def _setup_order(self, source_of: dict[tuple[int, int], tuple[int, int]]) -> None:
        """Setup order from ``initial_feedthrough``: a component whose outputs after setup depend on
        connected inputs comes after the components driving them (declared order otherwise; in a
        loop of such components the rest keep the declared order)."""
        comps = self.components
        self.initial_inputs: list[list[tuple[str, int]]] = []
        self.setup_sources: set[int] = set()
        after: list[set[int]] = [set() for _ in comps]
        for ci, comp in enumerate(comps):
            needed = sorted({comp.input_index(d) for deps in comp.initial_feedthrough.values() for d in deps})
            wired = [ii for ii in needed if (ci, ii) in source_of]
            self.initial_inputs.append([(comp.inputs[ii].name, int(self.gather[ci][ii])) for ii in wired])
            after[ci] = {source_of[(ci, ii)][0] for ii in wired} - {ci}
            self.setup_sources |= after[ci]
        done: list[int] = []
        while len(done) < len(comps):
            ready = [ci for ci in range(len(comps)) if ci not in done and after[ci] <= set(done)]
            done.append(ready[0] if ready else next(ci for ci in range(len(comps)) if ci not in done))
        self.setup_order = done

    def _check_feedthrough(self) -> None:
        for comp in self.components:
            outs = {v.name for v in comp.outputs}
            ins = {v.name for v in comp.inputs}
            for out, deps in comp.feedthrough.items():
                if out not in outs or not set(deps) <= ins:
                    raise self.error(f"component {comp.name!r}", f"feedthrough {out!r} <- {tuple(deps)} names unknown variables")

    def _evaluation_order(self, source_of: dict[tuple[int, int], tuple[int, int]]) -> list[Operation]:
        """Topological order of (component, set inputs | read outputs); refuse algebraic loops."""
        comps = self.components
        # Variable level: output -> input (connections), input -> output (feedthrough).
        succ: dict[tuple, list[tuple]] = {}
        for (tc, ii), (sc, oi) in source_of.items():
            succ.setdefault(("out", sc, comps[sc].outputs[oi].name), []).append(("in", tc, comps[tc].inputs[ii].name))
        for ci, comp in enumerate(comps):
            for out, deps in comp.feedthrough.items():
                for dep in deps:
                    succ.setdefault(("in", ci, dep), []).append(("out", ci, out))
        cycle = _find_cycle(succ)
        if cycle:
            path = " -> ".join(f"{comps[c].name}.{v}" for _, c, v in cycle)
            raise self.error("", f"algebraic loop (direct feedthrough cycle): {path}")
        # Component level: read outputs after setting inputs only for components with feedthrough.
        nodes = [(ci, k) for ci in range(len(comps)) for k in (IN, OUT)]
        preds: dict[Operation, set[Operation]] = {n: set() for n in nodes}
        for (tc, _), (sc, _) in source_of.items():
            preds[(tc, IN)].add((sc, OUT))
        for ci, comp in enumerate(comps):
            if any(comp.feedthrough.values()):
                preds[(ci, OUT)].add((ci, IN))
        order: list[Operation] = []
        done: set[Operation] = set()
        while len(order) < len(nodes):
            ready = [n for n in nodes if n not in done and preds[n] <= done]
            if not ready:
                stuck = sorted({comps[c].name for c, _ in nodes if (c, IN) not in done or (c, OUT) not in done})
                raise self.error("", f"components {', '.join(stuck)} form a loop through feedthrough the master cannot order "
                                    "(it reads a component's outputs all at once); break it with a component without feedthrough")
            order.append(ready[0])
            done.add(ready[0])
        return order

    def _operation_lists(self) -> tuple[list[Operation], list[Operation], list[Operation]]:
        """Evaluation after setup (everything), after do_step, and before do_step when externals changed."""
        comps = self.components
        external_slots = set(self.externals.values())
        dirty_in = [False] * len(comps)
        dirty_out = [False] * len(comps)
        for ci, kind in self.order:  # which operations an external change reaches
            if kind == IN:
                dirty_out_slots = {self.out_offset[c] + i for c in range(len(comps)) if dirty_out[c] for i in range(len(comps[c].outputs))}
                dirty_in[ci] = any(int(s) in external_slots or int(s) in dirty_out_slots for s in self.gather[ci])
            else:
                dirty_out[ci] = dirty_in[ci] and any(comps[ci].feedthrough.values())
        init = [(ci, kind) for ci, kind in self.order if kind == OUT or len(comps[ci].inputs)]
        after = [(ci, kind) for ci, kind in self.order if kind == OUT or self.driven_by_output[ci]]
        before = [(ci, kind) for ci, kind in self.order if (dirty_in if kind == IN else dirty_out)[ci]]
        return init, after, before


def _article(causality: str) -> str:
    return f"an {causality}" if causality[0] in "aeiou" else f"a {causality}"


def _find_cycle(succ: dict[tuple, list[tuple]]) -> list[tuple] | None:
    """One cycle of the directed graph (as a closed path) or None; iterative DFS."""
    WHITE, GREY, BLACK = 0, 1, 2
    color: dict[tuple, int] = {}
    for root in list(succ):
        if color.get(root, WHITE) != WHITE:
            continue
        stack = [(root, iter(succ.get(root, ())))]
        path = [root]
        color[root] = GREY
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                color[node] = BLACK
                stack.pop()
                path.pop()
            elif color.get(child, WHITE) == GREY:
                return path[path.index(child) :] + [child]
            elif color.get(child, WHITE) == WHITE:
                color[child] = GREY
                stack.append((child, iter(succ.get(child, ()))))
                path.append(child)
    return None
