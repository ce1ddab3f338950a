"""The package's own FMU models, each a ModelSpec, its C sources and a builder: the vessel (eq. 1-5)
here, the harbor environment (current and wind as the vessel's tau_d) in :mod:`fmu.environment.model`. :mod:`fmu.fmi.build` is the
machinery (model descriptions, generated C tables, compiling, the cache) every model shares.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

from fmu.fmi.build import C_DIR, build_fmu, cache_root, check_fmi_version
from fmu.fmi.description import ModelSpec, VariableSpec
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
    (:func:`fmu.fmi.platforms.resolve_platforms`; default this machine's)."""
    fmi_version = check_fmi_version(fmi_version)
    assert not starts or out_dir is not None, "a vessel with other start values is not the cache's vessel.fmu"
    cache_dir = cache_root() / ("fmu3" if fmi_version == 3 else "fmu")
    target = (cache_dir if out_dir is None else Path(out_dir)) / "vessel.fmu"
    return build_fmu(with_starts(VESSEL_SPEC, starts), VESSEL_SOURCES, target, use_cache=use_cache, fmi_version=fmi_version,
                     platforms=platforms)


