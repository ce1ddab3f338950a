"""The environment FMU's model (docs/cosimulation.md): its :class:`fmu.fmi.description.ModelSpec`
(current and wind -> tau_d, the vessel's outputs as inputs, optionally a current field) and its build
(:func:`build_environment_fmu`), over the FMI layer's :func:`fmu.fmi.build.build_fmu`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from fmu.environment.environment import CurrentField, empty_field_header
from fmu.files import scratch_folder
from fmu.fmi.build import C_DIR, build_fmu, cache_root, check_fmi_version
from fmu.fmi.description import ModelSpec, VariableSpec
from fmu.fmi.models import STATE_UNITS, VESSEL_UNITS, with_starts
from fmu.vessel import PAPER_VESSEL, STATE_NAMES, VesselParams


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


def environment_fmu_name(current_field: CurrentField | None) -> str:
    """The file name of the environment FMU, with or without a compiled current field."""
    return "environment.fmu" if current_field is None else "environment-field.fmu"


def build_environment_fmu(out_dir: Path | None = None, *, use_cache: bool = True, fmi_version: int = 2,
                          current_field: CurrentField | None = None, starts: Mapping[str, object] | None = None,
                          platforms: str | Sequence[str] | None = None) -> Path:
    """Build (or take from the cache) ``out_dir/environment.fmu``, the harbor environment (current
    and wind as tau_d), and return its path; without ``out_dir`` it stays in the cache directory.
    ``fmi_version``: 2 (default) or 3; ``current_field`` compiles a spatial current into it; ``starts``:
    its own start values (:func:`with_starts`; give an ``out_dir``); ``platforms`` as for
    :func:`build_vessel_fmu`."""
    fmi_version = check_fmi_version(fmi_version)
    assert not starts or out_dir is not None, "an environment with other start values is not the cache's"
    cache_dir = cache_root() / ("fmu3" if fmi_version == 3 else "fmu")
    name = environment_fmu_name(current_field)
    target = (cache_dir if out_dir is None else Path(out_dir)) / name
    spec = with_starts(ENVIRONMENT_SPEC if current_field is None else _environment_spec(field=True), starts)
    header = empty_field_header() if current_field is None else current_field.c_header()
    with scratch_folder("berthing-environment-") as scratch:
        generated = scratch / "current_field.h"
        generated.write_text(header)
        return build_fmu(spec, (*ENVIRONMENT_SOURCES, generated), target, use_cache=use_cache, fmi_version=fmi_version,
                         platforms=platforms)
