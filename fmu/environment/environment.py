"""Current and wind as the vessel's disturbance tau_d, in numpy: the same model as the
``HarborEnvironment`` FMU (``fmu/c/environment/model.c``; docs/cosimulation.md, "Disturbances").

Directions are those the current flows and the wind blows *towards*, in the earth frame,
counter-clockwise from +X like psi. Forces are in the vessel's body frame (N, N, N m).

A current may also vary in space: a :class:`CurrentField` (a grid of earth-frame velocities,
interpolated bilinearly, sampled at the hull's centre) adds to the uniform current. It is compiled
into the environment FMU (``berth fmu build --model environment --current-field FILE.json``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fmu.vessel import PAPER_VESSEL, VesselParams


FIELD_MAX_NODES = 256  # per axis: a harbour's current field, not a hydrodynamic model


@dataclass(frozen=True)
class CurrentField:
    """A current that varies in space: earth-frame velocities (m/s) on a regular grid of ``nx`` x
    ``ny`` nodes from (x0, y0) with spacing (dx, dy); ``vx[j][i]`` is the node (x0 + i dx, y0 + j dy).
    Between nodes bilinear, beyond the grid the nearest edge (docs/cosimulation.md, "A current field").
    """

    x0: float
    y0: float
    dx: float
    dy: float
    vx: tuple[tuple[float, ...], ...]
    vy: tuple[tuple[float, ...], ...]

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.vx), len(self.vx[0])  # (ny, nx)

    def at(self, x: float, y: float) -> tuple[float, float]:
        """The field's velocity at (x, y), bilinear between the nodes, clamped to the grid."""
        ny, nx = self.shape
        fx = min(max((x - self.x0) / self.dx, 0.0), nx - 1.0)
        fy = min(max((y - self.y0) / self.dy, 0.0), ny - 1.0)
        if math.isnan(fx) or math.isnan(fy):  # a non-finite position: no current is known there
            return math.nan, math.nan
        i, j = min(int(fx), nx - 2), min(int(fy), ny - 2)
        tx, ty = fx - i, fy - j

        def blend(grid: tuple[tuple[float, ...], ...]) -> float:
            return ((1 - tx) * (1 - ty) * grid[j][i] + tx * (1 - ty) * grid[j][i + 1]
                    + (1 - tx) * ty * grid[j + 1][i] + tx * ty * grid[j + 1][i + 1])

        return blend(self.vx), blend(self.vy)

    def to_dict(self) -> dict[str, Any]:
        return {"x0": self.x0, "y0": self.y0, "dx": self.dx, "dy": self.dy,
                "vx": [list(row) for row in self.vx], "vy": [list(row) for row in self.vy]}

    @classmethod
    def from_dict(cls, data: object, source: str = "current field") -> CurrentField:
        """Validate a field as read from JSON; one-line UserError ``source: key: reason``."""
        from fmu.errors import UserError

        def fail(key: str, reason: str) -> UserError:
            return UserError(f"{source}: {key}: {reason}")

        if not isinstance(data, dict):
            raise UserError(f"{source}: must be an object with x0, y0, dx, dy, vx, vy")
        keys = ("x0", "y0", "dx", "dy", "vx", "vy")
        for key in sorted(set(data) - set(keys) - {"description"}):
            raise fail(key, f"unknown key (use {', '.join(keys)})")
        numbers = {}
        for key in keys[:4]:
            value = data.get(key)
            if not _finite(value):
                raise fail(key, f"must be a finite number, got {value!r}")
            if key in ("dx", "dy") and value <= 0:
                raise fail(key, f"must be > 0, got {value!r}")
            if abs(value) > 1e5:
                raise fail(key, f"{value!r} is beyond 100 km")
            numbers[key] = float(value)
        grids = {}
        for key in ("vx", "vy"):
            grid = data.get(key)
            if not isinstance(grid, list) or not all(isinstance(row, list) for row in grid):
                raise fail(key, "must be a list of rows (ny rows of nx numbers)")
            ny = len(grid)
            nx = len(grid[0]) if ny else 0
            if not (2 <= ny <= FIELD_MAX_NODES and 2 <= nx <= FIELD_MAX_NODES):
                raise fail(key, f"must have 2 to {FIELD_MAX_NODES} rows of 2 to {FIELD_MAX_NODES} numbers, got {ny} x {nx}")
            for j, row in enumerate(grid):
                if len(row) != nx:
                    raise fail(f"{key}[{j}]", f"has {len(row)} numbers, row 0 has {nx}")
                for i, value in enumerate(row):
                    if not _finite(value) or abs(value) > 2.0:
                        raise fail(f"{key}[{j}][{i}]", f"must be a finite speed within 2 m/s, got {value!r}")
            grids[key] = tuple(tuple(float(v) for v in row) for row in grid)
        if len(grids["vx"]) != len(grids["vy"]) or len(grids["vx"][0]) != len(grids["vy"][0]):
            raise fail("vy", "must have the shape of vx")
        return cls(**numbers, **grids)

    def c_header(self) -> str:
        """``current_field.h`` for the environment FMU (:func:`empty_field_header` without a field)."""
        ny, nx = self.shape

        def array(name: str, grid: tuple[tuple[float, ...], ...]) -> list[str]:
            values = [repr(float(v)) for row in grid for v in row]
            return [f"static const double {name}[{ny * nx}] = {{",
                    *(f"    {', '.join(values[k:k + 8])}," for k in range(0, len(values), 8)), "};"]

        return "\n".join(["/* Generated by usv-berthing fmu.environment: the current field, do not edit. */",
                          "#ifndef CURRENT_FIELD_H", "#define CURRENT_FIELD_H",
                          f"#define FIELD_NX {nx}", f"#define FIELD_NY {ny}",
                          f"#define FIELD_X0 {float(self.x0)!r}", f"#define FIELD_Y0 {float(self.y0)!r}",
                          f"#define FIELD_DX {float(self.dx)!r}", f"#define FIELD_DY {float(self.dy)!r}",
                          *array("FIELD_VX", self.vx), *array("FIELD_VY", self.vy), "#endif", ""])


def empty_field_header() -> str:
    """``current_field.h`` of an environment FMU with a uniform current only."""
    return "/* Generated by usv-berthing fmu.environment: no current field. */\n#define FIELD_NX 0\n#define FIELD_NY 0\n"


def read_current_field(path: str | Path) -> CurrentField:
    """A current field from a JSON file (the format of :class:`CurrentField`)."""
    from fmu.files import read_json

    return CurrentField.from_dict(read_json(path, "current field", max_bytes=8 * 1024 * 1024), str(path))


def _finite(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def hull_centre(state: np.ndarray, length: float) -> tuple[float, float]:
    """The hull's centre: half a length aft of the bow reference point (X, Y) along the heading."""
    x, y, psi = float(state[3]), float(state[4]), float(state[5])
    return x - 0.5 * length * math.cos(psi), y - 0.5 * length * math.sin(psi)


@dataclass(frozen=True)
class Environment:
    """The parameters of the environment FMU, with its defaults (a 0.6 m hull's wind areas)."""

    current_speed: float = 0.0  # m/s
    current_direction: float = 0.0  # rad
    wind_speed: float = 0.0  # m/s, mean
    wind_direction: float = 0.0  # rad
    rho_air: float = 1.225  # kg/m3
    area_frontal: float = 0.02  # m2, A_F
    area_lateral: float = 0.06  # m2, A_L
    length: float = 0.6  # m, L
    c_x: float = 0.7
    c_y: float = 0.9
    c_n: float = 0.1
    relative_wind: bool = False  # True: Fossen's wind relative to the moving vessel
    current_field: CurrentField | None = None  # added to the uniform current, sampled at the hull's centre

    def current_velocity(self, state: np.ndarray) -> tuple[float, float]:
        """The current's earth-frame velocity at the hull (uniform plus the field at the hull's centre)."""
        vx, vy = self.current_speed * math.cos(self.current_direction), self.current_speed * math.sin(self.current_direction)
        if self.current_field is not None:
            fx, fy = self.current_field.at(*hull_centre(state, self.length))
            vx, vy = vx + fx, vy + fy
        return vx, vy


def to_body(speed: float, direction: float, psi: float) -> tuple[float, float]:
    """An earth-frame velocity of ``speed`` towards ``direction`` in the body frame at heading psi: R(psi)^T V."""
    return earth_to_body(speed * math.cos(direction), speed * math.sin(direction), psi)


def earth_to_body(vx: float, vy: float, psi: float) -> tuple[float, float]:
    """An earth-frame velocity (vx, vy) in the body frame at heading psi: R(psi)^T V."""
    c, s = math.cos(psi), math.sin(psi)
    return c * vx + s * vy, -s * vx + c * vy


def current_force(state: np.ndarray, env: Environment, vessel: VesselParams = PAPER_VESSEL) -> np.ndarray:
    """tau_d of the current: the vessel's kinetics in the velocity relative to the water, written as
    a disturbance on eq. (1)-(4) (docs/cosimulation.md). A field's current is taken as uniform at
    its value at the hull's centre (the approximation: docs/cosimulation.md, "A current field")."""
    u, v, r, _, _, psi = (float(x) for x in state)
    u_c, v_c = earth_to_body(*env.current_velocity(state), psi)
    dm = vessel.m11 - vessel.m22
    return np.array([vessel.d11 * u_c + dm * r * v_c,
                     vessel.d22 * v_c + dm * r * u_c,
                     dm * ((u - u_c) * (v - v_c) - u * v)])


def wind_force(state: np.ndarray, env: Environment, wind_speed: float | None = None) -> np.ndarray:
    """tau_w = 1/2 rho V_rw^2 [-c_x cos(g) A_F, c_y sin(g) A_L, c_n sin(2 g) A_L L], g = -atan2(v_rw, u_rw)
    (Fossen's quadratic wind model); ``wind_speed`` overrides the mean (a gusting speed)."""
    u, v, _, _, _, psi = (float(x) for x in state)
    w = env.wind_speed if wind_speed is None else wind_speed
    u_w, v_w = to_body(w, env.wind_direction, psi)
    own = 1.0 if env.relative_wind else 0.0  # default: the vessel's damping already holds its resistance
    u_rw, v_rw = own * u - u_w, own * v - v_w
    q = 0.5 * env.rho_air * (u_rw * u_rw + v_rw * v_rw)
    g = -math.atan2(v_rw, u_rw)
    return np.array([q * (-env.c_x * math.cos(g)) * env.area_frontal,
                     q * (env.c_y * math.sin(g)) * env.area_lateral,
                     q * (env.c_n * math.sin(2.0 * g)) * env.area_lateral * env.length])


def disturbance(state: np.ndarray, env: Environment, vessel: VesselParams = PAPER_VESSEL,
                wind_speed: float | None = None) -> np.ndarray:
    """tau_d = current + wind, as the environment FMU outputs it for the vessel's state."""
    return current_force(state, env, vessel) + wind_force(state, env, wind_speed)


# ---------------------------------------------------------------- the disturbance spec
# One format for the env, berth train, berth eval and the harbour file (docs/cosimulation.md,
# "The disturbance spec"): {"current": {"speed": m/s, "direction_deg": deg},
#  "wind": {"speed": m/s, "direction_deg": deg, "gust_std": m/s, "gust_time": s}}; every number may be
# a range [low, high], drawn uniformly at each episode's reset from the env's seeded generator.

SPEC_KEYS = {"current": ("speed", "direction_deg"), "wind": ("speed", "direction_deg", "gust_std", "gust_time")}
MAX_DIRECTION_DEG = 1e5  # a direction, deg: as a start pose's angle (fmu.harbor.approach.parse_start); 1e308 deg is no direction
SPEC_DEFAULTS = {"speed": 0.0, "direction_deg": 0.0, "gust_std": 0.0, "gust_time": 10.0}
SPEC_MAXIMA = {("current", "speed"): 2.0, ("wind", "speed"): 30.0, ("wind", "gust_std"): 10.0,
               ("wind", "gust_time"): 1e6}  # beyond, the paper's hull is not a model of anything


@dataclass(frozen=True)
class DisturbanceSpec:
    """A parsed disturbance spec: per (group, key) a fixed value or a (low, high) range."""

    values: tuple[tuple[str, str, float, float], ...]  # (group, key, low, high); low == high: fixed

    @property
    def randomised(self) -> bool:
        return any(low != high for _, _, low, high in self.values)

    def sample(self, rng: np.random.Generator) -> tuple[Environment, float, float]:
        """(environment, gust_std, gust_time) of one episode: ranges drawn uniformly from ``rng``
        (in the spec's order, one draw per range, so a seed gives the same episodes)."""
        got = {(g, k): (low if low == high else float(rng.uniform(low, high))) for g, k, low, high in self.values}
        value = lambda g, k: got.get((g, k), SPEC_DEFAULTS[k])  # noqa: E731
        env = Environment(current_speed=value("current", "speed"),
                          current_direction=math.radians(value("current", "direction_deg")),
                          wind_speed=value("wind", "speed"), wind_direction=math.radians(value("wind", "direction_deg")))
        return env, value("wind", "gust_std"), value("wind", "gust_time")

    def to_dict(self) -> dict:
        out: dict[str, dict[str, float | list[float]]] = {}
        for g, k, low, high in self.values:
            out.setdefault(g, {})[k] = low if low == high else [low, high]
        return out


def parse_disturbance(spec: object, source: str = "disturbance") -> DisturbanceSpec:
    """Validate a spec (a dict as read from JSON); one-line UserError ``source: key: reason``."""
    from fmu.errors import UserError

    def fail(key: str, reason: str) -> None:
        raise UserError(f"{source}: {key}: {reason}")

    if not isinstance(spec, dict):
        raise UserError(f"{source}: must be an object with current and/or wind, got {type(spec).__name__}")
    unknown = sorted(set(spec) - set(SPEC_KEYS))
    if unknown:
        fail(unknown[0], f"unknown key (use {', '.join(SPEC_KEYS)})")
    values = []
    for group, keys in SPEC_KEYS.items():
        part = spec.get(group, {})
        if not isinstance(part, dict):
            fail(group, f"must be an object, got {type(part).__name__}")
        for key in sorted(set(part) - set(keys)):
            fail(f"{group}.{key}", f"unknown key (use {', '.join(keys)})")
        for key in keys:
            if key not in part:
                continue
            raw = part[key]
            pair = raw if isinstance(raw, list) else [raw, raw]
            if len(pair) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                                         for x in pair):
                fail(f"{group}.{key}", f"must be a finite number or a range [low, high], got {raw!r}")
            low, high = float(pair[0]), float(pair[1])
            if low > high:
                fail(f"{group}.{key}", f"range [{low:g}, {high:g}] is empty")
            if key != "direction_deg" and low < 0:
                fail(f"{group}.{key}", f"must be >= 0, got {low:g}")
            if key == "direction_deg" and max(-low, high) > MAX_DIRECTION_DEG:
                fail(f"{group}.{key}", f"must be within +-{MAX_DIRECTION_DEG:g} deg, got {raw!r}")
            if key == "gust_time" and low <= 0:
                fail(f"{group}.{key}", f"must be > 0, got {low:g}")
            top = SPEC_MAXIMA.get((group, key))
            if top is not None and high > top:
                fail(f"{group}.{key}", f"{high:g} is beyond {top:g}")
            values.append((group, key, low, high))
        if part and "direction_deg" not in part:  # no silent 0 deg (docs/cosimulation.md, "The disturbance spec")
            towards = "flows" if group == "current" else "blows"
            fail(f"{group}.direction_deg", f"is required: the direction the {group} {towards} towards, "
                                           "deg counter-clockwise from +X")
    return DisturbanceSpec(tuple(values))


def weather_record(spec: DisturbanceSpec, env: Environment, gust_std: float) -> dict:
    """A trajectory sidecar's ``disturbance``: the spec and one episode's draw of it, in degrees."""
    return {"spec": spec.to_dict(), "current_speed": env.current_speed,
            "current_direction_deg": math.degrees(env.current_direction), "wind_speed": env.wind_speed,
            "wind_direction_deg": math.degrees(env.wind_direction), "gust_std": gust_std}


class DisturbanceProcess:
    """One episode's disturbance in numpy: the spec drawn at reset, then per step the environment
    FMU's forces (:func:`disturbance`) with an Ornstein-Uhlenbeck gust advanced exactly over each
    step. The same model as the FMU; the gusts are the same process, not the same draws (each has
    its own seeded generator)."""

    def __init__(self, spec: DisturbanceSpec, vessel: VesselParams = PAPER_VESSEL) -> None:
        self.spec, self.vessel = spec, vessel
        self.env, self.gust_std, self.gust_time, self.gust = Environment(), 0.0, 10.0, 0.0
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> Environment:
        self.env, self.gust_std, self.gust_time = self.spec.sample(rng)
        self._rng = np.random.default_rng(int(rng.integers(0, 2**63 - 1)))
        self.gust = self.gust_std * float(self._rng.standard_normal()) if self.gust_std > 0 else 0.0
        return self.env

    def forces(self, state: np.ndarray) -> np.ndarray:
        """tau_d for the state at the start of a step."""
        return disturbance(state, self.env, self.vessel, self.env.wind_speed + self.gust)

    def record(self) -> dict:
        """What a trajectory sidecar keeps of this episode's current and wind (the viewer draws them)."""
        return weather_record(self.spec, self.env, self.gust_std)

    def advance(self, dt: float) -> None:
        if self.gust_std > 0:
            a = math.exp(-dt / self.gust_time)
            self.gust = self.gust * a + self.gust_std * math.sqrt(1.0 - a * a) * float(self._rng.standard_normal())
