"""The package's own FMU models, each a ModelSpec, its C sources and a builder: the vessel (eq. 1-5)
and the harbor environment (current and wind as the vessel's tau_d). :mod:`fmu.build` is the
machinery (model descriptions, generated C tables, compiling, the cache) every model shares.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

from fmu.build import C_DIR, ModelSpec, VariableSpec, build_fmu, cache_root, check_fmi_version
from fmu.environment import CurrentField, empty_field_header
from fmu.vessel import EULER, PAPER_VESSEL, RK4, STATE_NAMES, VesselParams


VESSEL_UNITS: dict[str, dict[str, int]] = {
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg/s": {"kg": 1, "s": -1},
    "kg.m2/s": {"kg": 1, "m": 2, "s": -1},
    "s": {"s": 1},
    "m2": {"m": 2},
    "kg/m3": {"kg": 1, "m": -3},
}


STATE_UNITS = ("m/s", "m/s", "rad/s", "m", "m", "rad")  # of STATE_NAMES


def hull_parameters(params: VesselParams = PAPER_VESSEL) -> tuple[VariableSpec, ...]:
    """The model parameters of eq. (3)-(5): hull, internal step and integrator (vessel and predictor)."""
    p = params
    return (
        VariableSpec("m11", "parameter", start=p.m11, unit="kg", description="surge inertia of the hull, eq. (3), in kg"),
        VariableSpec("m22", "parameter", start=p.m22, unit="kg", description="sway inertia of the hull, in kg"),
        VariableSpec("m33", "parameter", start=p.m33, unit="kg.m2", description="yaw inertia of the hull, in kg m2"),
        VariableSpec("d11", "parameter", start=p.d11, unit="kg/s", description="surge damping of the hull, in kg/s"),
        VariableSpec("d22", "parameter", start=p.d22, unit="kg/s", description="sway damping of the hull, in kg/s"),
        VariableSpec("d33", "parameter", start=p.d33, unit="kg.m2/s", description="yaw damping of the hull, in kg m2/s"),
        VariableSpec("h", "parameter", start=1.0, unit="s", description="largest internal integration step, in s"),
        VariableSpec(
            "integrator", "parameter", type="Integer", start=EULER, min=EULER, max=RK4,
            description="integration method: 0 forward Euler (eq. (5) with h = 1 s), 1 classical Runge-Kutta of order 4",
        ),
    )


def _vessel_spec() -> ModelSpec:
    def state(name: str, unit: str, description: str) -> VariableSpec:
        return VariableSpec(name, "output", start=0.0, unit=unit, initial="exact", description=description)

    def force(name: str, unit: str, description: str) -> VariableSpec:
        return VariableSpec(name, "input", start=0.0, unit=unit, description=description)

    return ModelSpec(
        model_identifier="Vessel",
        description="Underactuated surface vessel of the paper, eq. (1)-(5): surge, sway, yaw; outputs are the state",
        variables=(
            state("u", "m/s", "surge speed"),
            state("v", "m/s", "sway speed"),
            state("r", "rad/s", "yaw rate"),
            state("X", "m", "x of the reference point (bow), earth frame"),
            state("Y", "m", "y of the reference point (bow), earth frame"),
            state("psi", "rad", "heading, not wrapped"),
            force("tau_u", "N", "surge force (action)"),
            force("tau_r", "N.m", "yaw moment (action)"),
            force("tau_d_u", "N", "surge disturbance"),
            force("tau_d_v", "N", "sway disturbance"),
            force("tau_d_r", "N.m", "yaw disturbance"),
            *hull_parameters(),
            *(VariableSpec(f"{n}0", "parameter", start=0.0, unit=u, description=f"start value of {n} (sets it when set)")
              for n, u in zip(STATE_NAMES, STATE_UNITS)),
        ),
        units=VESSEL_UNITS,
        attributes={"author": "usv-berthing", "version": "1.0", "license": "MIT"},
    )


VESSEL_SPEC = _vessel_spec()


def with_starts(spec: ModelSpec, values: Mapping[str, object] | None) -> ModelSpec:
    """``spec`` whose variables named in ``values`` start at those values (the FMU's own start values,
    in its model description and its compiled table); a start-pose parameter ``X0`` moves its
    output ``X``'s start too, as setting it does. For masters that apply no parameters (fmpy's
    ``simulate_ssp``; docs/cosimulation.md). None or empty: ``spec`` itself."""
    if not values:
        return spec
    starts = dict(values)
    names = {v.name for v in spec.variables}
    starts.update({n: values[f"{n}0"] for n in STATE_NAMES if f"{n}0" in values and n in names})
    assert set(starts) <= names, f"{spec.model_identifier} has no variable {sorted(set(starts) - names)}"
    return replace(spec, variables=tuple(
        replace(v, start=int(starts[v.name]) if v.type == "Integer" else float(starts[v.name]))  # type: ignore[arg-type]
        if v.name in starts else v for v in spec.variables))
VESSEL_SOURCES = (C_DIR / "vessel" / "model.c", C_DIR / "vessel" / "config.h")


def build_vessel_fmu(out_dir: Path | None = None, *, use_cache: bool = True, fmi_version: int = 2,
                     starts: Mapping[str, object] | None = None, platforms: str | Sequence[str] | None = None) -> Path:
    """Build (or take from the cache) ``out_dir/vessel.fmu`` and return its path; without
    ``out_dir`` the FMU stays in the cache directory (``cache_root()/fmu/vessel.fmu``, the FMI 3.0
    one in ``cache_root()/fmu3/vessel.fmu``). ``fmi_version``: 2 (default) or 3. ``starts``: its own
    start values (:func:`with_starts`; give an ``out_dir``); ``platforms``: the binaries it carries
    (:func:`fmu.platforms.resolve_platforms`; default this machine's)."""
    fmi_version = check_fmi_version(fmi_version)
    assert not starts or out_dir is not None, "a vessel with other start values is not the cache's vessel.fmu"
    cache_dir = cache_root() / ("fmu3" if fmi_version == 3 else "fmu")
    target = (cache_dir if out_dir is None else Path(out_dir)) / "vessel.fmu"
    return build_fmu(with_starts(VESSEL_SPEC, starts), VESSEL_SOURCES, target, use_cache=use_cache, fmi_version=fmi_version,
                     platforms=platforms)


def _environment_spec(params: VesselParams = PAPER_VESSEL, field: bool = False) -> ModelSpec:
    """The harbor environment (current and wind -> tau_d): inputs are the vessel's outputs; with a
    current ``field`` the forces depend on the position too."""

    def parameter(name: str, start: float, unit: str, description: str) -> VariableSpec:
        return VariableSpec(name, "parameter", start=start, unit=unit, description=description)

    moving = ("u", "v", "r", "X", "Y", "psi") if field else ("u", "v", "r", "psi")  # what the forces depend on without delay
    return ModelSpec(
        model_identifier="HarborEnvironment",
        description="Current and wind on the paper's vessel: the disturbance tau_d in the body frame (docs/cosimulation.md)"
                    + ("; with a current field compiled in (sources/current_field.h)" if field else ""),
        variables=(
            *(VariableSpec(n, "input", start=0.0, unit=u, description=f"vessel {n}") for n, u in zip(STATE_NAMES, STATE_UNITS)),
            VariableSpec("tau_d_u", "output", unit="N", depends_on=moving, description="surge disturbance, body frame"),
            VariableSpec("tau_d_v", "output", unit="N", depends_on=moving, description="sway disturbance, body frame"),
            VariableSpec("tau_d_r", "output", unit="N.m", depends_on=moving, description="yaw disturbance"),
            VariableSpec("wind", "output", unit="m/s", description="wind speed now: the mean plus the gust"),
            parameter("m11", params.m11, "kg", "surge inertia of the vessel, eq. (3)"),
            parameter("m22", params.m22, "kg", "sway inertia of the vessel"),
            parameter("d11", params.d11, "kg/s", "surge damping of the vessel"),
            parameter("d22", params.d22, "kg/s", "sway damping of the vessel"),
            parameter("current_speed", 0.0, "m/s", "current speed over ground, uniform"),
            parameter("current_direction", 0.0, "rad", "direction the current flows towards, from +X counter-clockwise"),
            parameter("wind_speed", 0.0, "m/s", "mean wind speed"),
            parameter("wind_direction", 0.0, "rad", "direction the wind blows towards, from +X counter-clockwise"),
            parameter("gust_std", 0.0, "m/s", "standard deviation of the gust (Ornstein-Uhlenbeck) process"),
            parameter("gust_time", 10.0, "s", "time constant of the gust process"),
            VariableSpec("seed", "parameter", type="Integer", start=0, description="seed of the gust process"),
            parameter("rho_air", 1.225, "kg/m3", "air density"),
            parameter("area_frontal", 0.02, "m2", "frontal projected area above water A_F"),
            parameter("area_lateral", 0.06, "m2", "lateral projected area above water A_L"),
            parameter("length", 0.6, "m", "length overall L (yaw moment arm)"),
            parameter("c_x", 0.7, "", "wind coefficient: surge, C_X = -c_x cos(gamma_rw)"),
            parameter("c_y", 0.9, "", "wind coefficient: sway, C_Y = c_y sin(gamma_rw)"),
            parameter("c_n", 0.1, "", "wind coefficient: yaw, C_N = c_n sin(2 gamma_rw)"),
            VariableSpec("relative_wind", "parameter", type="Integer", start=0, min=0, max=1,
                         description="1: the wind relative to the moving vessel (Fossen); 0: the wind's own velocity"),
        ),
        units=VESSEL_UNITS,
        attributes={"author": "usv-berthing", "version": "1.0", "license": "MIT"},
    )


ENVIRONMENT_SPEC = _environment_spec()
ENVIRONMENT_SOURCES = (C_DIR / "environment" / "model.c", C_DIR / "environment" / "config.h")


def build_environment_fmu(out_dir: Path | None = None, *, use_cache: bool = True, fmi_version: int = 2,
                          current_field: CurrentField | None = None, starts: Mapping[str, object] | None = None,
                          platforms: str | Sequence[str] | None = None) -> Path:
    """Build (or take from the cache) ``out_dir/environment.fmu``, the harbor environment (current
    and wind as tau_d), and return its path; without ``out_dir`` it stays in the cache directory.
    ``fmi_version``: 2 (default) or 3; ``current_field`` compiles a spatial current into it; ``starts``:
    its own start values (:func:`with_starts`; give an ``out_dir``); ``platforms`` as for
    :func:`build_vessel_fmu`."""
    import tempfile

    fmi_version = check_fmi_version(fmi_version)
    assert not starts or out_dir is not None, "an environment with other start values is not the cache's"
    cache_dir = cache_root() / ("fmu3" if fmi_version == 3 else "fmu")
    name = "environment.fmu" if current_field is None else "environment-field.fmu"
    target = (cache_dir if out_dir is None else Path(out_dir)) / name
    spec = with_starts(ENVIRONMENT_SPEC if current_field is None else _environment_spec(field=True), starts)
    header = empty_field_header() if current_field is None else current_field.c_header()
    with tempfile.TemporaryDirectory(prefix="berthing-environment-") as scratch:
        generated = Path(scratch) / "current_field.h"
        generated.write_text(header)
        return build_fmu(spec, (*ENVIRONMENT_SOURCES, generated), target, use_cache=use_cache, fmi_version=fmi_version,
                         platforms=platforms)
