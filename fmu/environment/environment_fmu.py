"""A harbour's environment as a component: the built-in environment FMU from a disturbance spec, or
any tool's disturbance FMU named by path (docs/cosimulation.md, "Any disturbance FMU").

The connection convention: the FMU's inputs are some of the vessel's outputs (u, v, r, X, Y, psi),
connected by name; its Real outputs ``tau_d_u``, ``tau_d_v`` and ``tau_d_r`` (body frame, N and
N m; other names given by ``outputs``) drive the vessel's inputs of those names. At each step the disturbance of the state at the
step's start is applied over the step, as the master does with any feedthrough output.

Two users: ``fmu.cosim.simulate.simulate_case`` puts the component into the master, and the gymnasium
env steps it beside its backend (:class:`FMUDisturbance`, the same interface as
``fmu.environment.environment.DisturbanceProcess``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from fmu.environment.environment import DisturbanceSpec, parse_disturbance, weather_record
from fmu.environment.environment import Environment as Weather
from fmu.errors import UserError
from fmu.vessel import DISTURBANCE_NAMES, STATE_NAMES

if TYPE_CHECKING:
    from fmu.fmi.fmu_component import FMUComponent

WEATHER_PARAMETERS = ("current_speed", "current_direction", "wind_speed", "wind_direction")  # the built-in FMU's, as Environment's fields
SEED_PARAMETER = "seed"  # an Integer parameter of this name is drawn per episode unless the spec fixes it


@dataclass(frozen=True)
class EnvironmentFMU:
    """A disturbance FMU by path, with parameter values (a harbour file's ``environment: {"fmu": ...}``)."""

    path: Path
    parameters: tuple[tuple[str, float], ...] = ()
    outputs: tuple[str, str, str] = DISTURBANCE_NAMES  # its outputs driving tau_d_u, tau_d_v, tau_d_r
    randomised: ClassVar[bool] = False  # what it draws per episode is its own business (its seed parameter)

    def to_dict(self) -> dict[str, Any]:
        renamed = {} if self.outputs == DISTURBANCE_NAMES else {"outputs": dict(zip(DISTURBANCE_NAMES, self.outputs))}
        return {"fmu": str(self.path), "parameters": dict(self.parameters), **renamed}


Environment = DisturbanceSpec | EnvironmentFMU  # what a harbour's environment key holds


def parse_environment(spec: object, source: str = "environment", base: Path | None = None) -> Environment:
    """A harbour's ``environment``: a disturbance spec, or ``{"fmu": PATH, "parameters": {...},
    "outputs": {"tau_d_u": NAME, ...}}`` with PATH relative to ``base`` (the harbour file's folder)
    and ``outputs`` naming the FMU's outputs when they are not called tau_d_*. One-line UserError
    ``source: key: reason``."""
    if not (isinstance(spec, dict) and "fmu" in spec):
        return parse_disturbance(spec, source)
    for key in sorted(set(spec) - {"fmu", "parameters", "outputs"}):
        raise UserError(f"{source}: {key}: unknown key next to fmu (use fmu, parameters, outputs)")
    raw = spec["fmu"]
    if not isinstance(raw, str) or not raw.strip():
        raise UserError(f"{source}: fmu: must be the path of an .fmu file, got {raw!r}")
    path = Path(raw) if Path(raw).is_absolute() or base is None else Path(base) / raw
    if not path.is_file():
        raise UserError(f"{source}: fmu: {path}: no such file")
    parameters = spec.get("parameters", {})
    if not isinstance(parameters, dict):
        raise UserError(f"{source}: parameters: must be an object of name: number, got {type(parameters).__name__}")
    for name, value in parameters.items():
        if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)):
            raise UserError(f"{source}: parameters.{name}: must be a finite number, got {value!r}")
    renamed = spec.get("outputs", {})
    if not isinstance(renamed, dict) or not all(isinstance(v, str) for v in renamed.values()):
        raise UserError(f"{source}: outputs: must be an object of vessel input: FMU output name, got {renamed!r}")
    for key in sorted(set(renamed) - set(DISTURBANCE_NAMES)):
        raise UserError(f"{source}: outputs.{key}: not a disturbance input of the vessel (use {', '.join(DISTURBANCE_NAMES)})")
    outputs = tuple(renamed.get(n, n) for n in DISTURBANCE_NAMES)
    found = EnvironmentFMU(path.resolve(), tuple(sorted((str(k), float(v)) for k, v in parameters.items())), outputs)  # type: ignore[arg-type]
    check_environment_fmu(found, source)
    return found


def read_environment(value: str, source: str = "--disturbance") -> Environment:
    """A spec on the command line: JSON text, or the path of a ``.json`` file holding it (an FMU path
    in it is then relative to that file's folder)."""
    from fmu.files import read_text
    from fmu.parsing import parse_json

    if value.endswith(".json"):
        path = Path(value)
        return parse_environment(parse_json(read_text(path, "disturbance spec", max_bytes=1024 * 1024), path.name),
                                 f"{source}: {path.name}", path.resolve().parent)
    return parse_environment(parse_json(value, source), source)


def check_environment_fmu(spec: EnvironmentFMU, source: str = "environment") -> None:
    """The connection convention holds: Real outputs tau_d_*, inputs among the vessel's outputs, the
    named parameters exist (a UserError naming ``source`` and the FMU otherwise)."""
    from fmu.fmi.instance import FMU, INTEGER_TYPES, integer_value

    fmu = FMU(spec.path)  # a damaged archive is a UserError naming the file
    where = f"{source}: {spec.path.name}"
    variables = fmu.variables
    lacks = [n for n in spec.outputs if n not in variables or not _real_output(variables[n])]
    if lacks:
        real = "Float64" if fmu.fmi_version == 3 else "Real"
        raise UserError(f"{where}: not a disturbance FMU: no {real} outputs {', '.join(lacks)} "
                        "(name its outputs for tau_d_u, tau_d_v, tau_d_r under outputs; docs/cosimulation.md)")
    strangers = [n for n in fmu.names("input") if n not in STATE_NAMES]
    if strangers:
        raise UserError(f"{where}: input {strangers[0]!r} is none of the vessel's outputs {', '.join(STATE_NAMES)}: "
                        "it could not be connected")
    for name, value in spec.parameters:
        if name not in variables or variables[name].causality != "parameter":
            known = ", ".join(fmu.names("parameter")) or "none"
            raise UserError(f"{where}: parameters.{name}: no such parameter (it has: {known})")
        if variables[name].type in INTEGER_TYPES:  # e.g. seed: refused here, before anything is written
            integer_value(value, f"{where}: parameters.{name}", variables[name].type)
    fmu.require_binary()
    fmu.close()


def _real_output(variable: Any) -> bool:
    """A scalar output of FMI 2.0 type Real or FMI 3.0 type Float64 (what the instances step as Real)."""
    from fmu.fmi.runtime3 import TYPE_OF

    scalar = not getattr(variable, "dimensions", None)
    return variable.causality == "output" and scalar and TYPE_OF.get(variable.type, variable.type) == "Real"


def environment_component(spec: Environment, rng: np.random.Generator, name: str = "environment") -> tuple[FMUComponent, dict[str, float]]:
    """(component, parameter values) of one episode of ``spec``: a disturbance spec drawn from ``rng``
    into the built-in environment FMU's parameters, or the named FMU with its parameters (its
    ``seed``, if it has one and the spec leaves it free, drawn from ``rng``)."""
    from fmu.fmi.fmu_component import FMUComponent

    if isinstance(spec, EnvironmentFMU):
        component = FMUComponent(spec.path, name=name)
        parameters = dict(spec.parameters)
    else:
        from fmu.environment.model import build_environment_fmu

        component = FMUComponent(build_environment_fmu(), name=name)
        weather, gust_std, gust_time = spec.sample(rng)
        parameters = {**{k: getattr(weather, k) for k in WEATHER_PARAMETERS}, "gust_std": gust_std, "gust_time": gust_time}
    return component, with_seed(component, parameters, rng)


def with_seed(component: FMUComponent, parameters: dict[str, float], rng: np.random.Generator) -> dict[str, float]:
    """``parameters`` plus a ``seed`` drawn from ``rng`` if the FMU has an Integer one they leave free."""
    seed = component.variable(SEED_PARAMETER)
    if seed is not None and seed.causality == "parameter" and seed.type == "Integer" and SEED_PARAMETER not in parameters:
        return {**parameters, SEED_PARAMETER: int(rng.integers(0, 2**31 - 1))}
    return parameters


def connections(component: FMUComponent, spec: Environment, vessel: str = "vessel") -> list[tuple[str, str, str, str]]:
    """(source, output, target, input) of the convention: vessel -> environment -> vessel."""
    outputs = spec.outputs if isinstance(spec, EnvironmentFMU) else DISTURBANCE_NAMES
    wired = [(vessel, n, component.name, n) for n in STATE_NAMES if component.variable(n) is not None]
    return wired + [(component.name, o, vessel, n) for o, n in zip(outputs, DISTURBANCE_NAMES)]


def disturbance_record(spec: Environment, parameters: dict[str, float]) -> dict[str, Any]:
    """What a trajectory sidecar keeps of one episode's environment (the viewer draws a current and a
    wind): the spec and, for the built-in FMU, the drawn current and wind in degrees."""
    if isinstance(spec, EnvironmentFMU):
        return {"spec": spec.to_dict(), "parameters": dict(parameters)}
    weather = Weather(**{k: parameters[k] for k in WEATHER_PARAMETERS})
    return weather_record(spec, weather, parameters["gust_std"])


class FMUDisturbance:
    """A disturbance FMU stepped beside the env's backend: per episode set up again (``reset``), per
    step the outputs for the state at the step's start (``forces``), then ``advance``. Its state
    inputs are set by name, so any FMU following the convention works."""

    def __init__(self, spec: EnvironmentFMU) -> None:
        from fmu.fmi.fmu_component import FMUComponent

        self.spec = spec
        self.component, self.parameters = FMUComponent(spec.path, name="environment"), dict(spec.parameters)
        self._inputs = np.array([STATE_NAMES.index(v.name) for v in self.component.inputs], dtype=int)
        self._outputs = np.array([self.component.output_index(n) for n in spec.outputs], dtype=int)
        self.time = 0.0

    def reset(self, rng: np.random.Generator) -> None:
        self.parameters = with_seed(self.component, dict(self.spec.parameters), rng)
        self.component.setup(0.0, self.parameters, {})
        self.time = 0.0

    def forces(self, state: np.ndarray) -> np.ndarray:
        """tau_d for the state at the start of a step."""
        if len(self._inputs):
            self.component.set_inputs(np.asarray(state, dtype=float)[self._inputs])
        return np.array(self.component.get_outputs()[self._outputs], dtype=float)

    def advance(self, dt: float) -> None:
        self.component.do_step(self.time, dt)
        self.time += dt

    def record(self) -> dict[str, Any]:
        """What a trajectory sidecar keeps of this episode's disturbance."""
        return disturbance_record(self.spec, self.parameters)

    def close(self) -> None:
        self.component.terminate()
