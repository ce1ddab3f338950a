"""Write a system for tools other than ``berth``: a plain SSP ``.ssd`` and an OSP ``OspSystemStructure.xml``.

``berth export-system SYSTEM.ssd --format osp|ssp --out DIR`` (docs/cosimulation.md, "Other tools").
From our ``.ssd`` (see :mod:`fmu.cosim.ssp`) it keeps what any FMI master can run: the FMU components, the
connections between them, their parameter values and the step size. It drops the Python
components (the harbor layer) with their connections, and system connectors. The start pose given
as start values of outputs (``X``) goes to the parameters of the same name plus ``0`` (``X0``),
because libcosim sets parameters and inputs only. Into ``DIR`` go:

- one ``COMPONENT.fmu`` per FMU component (``usv-berthing:vessel`` built);
- ``SystemStructure.ssd``: the connectors declared (every output, and the inputs that are
  connected: fmpy 0.3's ``simulate_ssp`` wires an unconnected input connector to the source of the
  input declared before it), one inline parameter set per component (libcosim reads the first), the
  step size in ``ssd:DefaultExperiment`` for libcosim (``com.opensimulationplatform`` annotation,
  ``osp:FixedStepAlgorithm baseStepSize``) and for us (``org.usv-berthing.master``);
- ``--format osp``: ``OspSystemStructure.xml`` (``fixedStep``, step size, initial values, connections),
  what libcosim's ``from_osp_config_file`` and the OSP tools load;
- ``--format ssp``: ``NAME.ssp``, the zipped archive (``SystemStructure.ssd`` and the FMUs) that
  fmpy's ``simulate_ssp`` and OMSimulator open; the package's own FMUs in it (and beside it) are
  built with the system's parameter values as their own start values (:func:`with_own_starts`),
  because ``simulate_ssp`` applies none of the ``.ssd``'s.
"""

from __future__ import annotations

import contextlib
import shutil
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from pathlib import Path

from fmu.errors import UserError
from fmu.archives import write_zip
from fmu.files import atomic_outputs, check_not_an_input, new_folder, scratch_folder
from fmu.names import child_path
from fmu.cosim.ssp import MASTER_ANNOTATION, NS, OSP_ANNOTATION, SystemSpec, read_system

FORMATS = ("osp", "ssp")
OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
OSP_SSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
SSD_NAME = "SystemStructure.ssd"
OSP_NAME = "OspSystemStructure.xml"


@dataclass(frozen=True)
class PlainComponent:
    """An FMU component of the plain system: its file, connectors and parameter values (name -> (type, value))."""

    name: str
    fmu: Path
    connectors: tuple[tuple[str, str, str], ...]  # (name, kind, type)
    parameters: dict[str, tuple[str, object]]


@dataclass(frozen=True)
class PlainSystem:
    """What any FMI master runs of an .ssd: FMU components, their connections, start, stop and step."""

    name: str
    components: tuple[PlainComponent, ...]
    connections: tuple[tuple[str, str, str, str], ...]
    start_time: float
    stop_time: float | None
    step_size: float


def plain_system(spec: SystemSpec) -> PlainSystem:
    """Drop Python components and system connectors; start values of outputs become ``NAME0`` parameters."""
    from fmu.fmi.fmu_component import FMUComponent

    fmus = {c.name: c for c in spec.components if isinstance(c, FMUComponent)}
    components = []
    for name, comp in fmus.items():
        values: dict[str, tuple[str, object]] = {}
        for var_name, value in {**spec.start_values.get(name, {}), **spec.parameters.get(name, {})}.items():
            var = comp.variable(var_name)
            if var.causality == "output":  # libcosim refuses start values of outputs: the parameter NAME0
                target = comp.variable(f"{var_name}0")
                if target is None or target.causality != "parameter":
                    raise UserError(f"{spec.path.name}: component {name!r}: the start value of output {var_name!r} cannot be "
                                    f"set in other tools (they set parameters and inputs only) and the FMU has no parameter {var_name}0")
                var_name, var = target.name, target
            values[var_name] = (var.type, value)
        wired = {c.target_variable for c in spec.connections if c.target_component == name and c.source_component in fmus}
        connectors = tuple((v.name, v.causality, v.type) for v in (*comp.inputs, *comp.outputs)
                           if v.causality == "output" or v.name in wired)
        components.append(PlainComponent(name, Path(comp.fmu.path), connectors, values))
    connections = tuple((c.source_component, c.source_variable, c.target_component, c.target_variable)
                        for c in spec.connections if c.source_component in fmus and c.target_component in fmus)
    return PlainSystem(spec.name or spec.path.stem, tuple(components), connections, spec.start_time, spec.stop_time, spec.step_size)


def _number(value: object, type_: str) -> str:
    if type_ == "String":
        return str(value)
    if type_ == "Boolean":
        return "true" if value else "false"
    return str(int(value)) if type_ == "Integer" else repr(float(value))  # type: ignore[arg-type]


def ssd_xml(system: PlainSystem) -> str:
    """``SystemStructure.ssd`` of a plain system (FMUs named ``COMPONENT.fmu`` beside it)."""
    for prefix in ("ssd", "ssc", "ssv"):
        ET.register_namespace(prefix, NS[prefix])
    ET.register_namespace("usv", NS["usv"])
    ET.register_namespace("osp", OSP_SSP_NS)
    ssd, ssc, ssv = (f"{{{NS[p]}}}" for p in ("ssd", "ssc", "ssv"))
    root = ET.Element(f"{ssd}SystemStructureDescription", {"version": "1.0", "name": system.name})
    sys_el = ET.SubElement(root, f"{ssd}System", {"name": system.name, "description": "FMU components only (berth export-system)"})
    elements = ET.SubElement(sys_el, f"{ssd}Elements")
    for comp in system.components:
        el = ET.SubElement(elements, f"{ssd}Component", {"name": comp.name, "source": f"{comp.name}.fmu",
                                                         "type": "application/x-fmu-sharedlibrary"})
        connectors = ET.SubElement(el, f"{ssd}Connectors")
        for name, kind, type_ in comp.connectors:
            ET.SubElement(ET.SubElement(connectors, f"{ssd}Connector", {"name": name, "kind": kind}), f"{ssc}{type_}")
        if comp.parameters:
            binding = ET.SubElement(ET.SubElement(el, f"{ssd}ParameterBindings"), f"{ssd}ParameterBinding")
            pset = ET.SubElement(ET.SubElement(binding, f"{ssd}ParameterValues"), f"{ssv}ParameterSet",
                                 {"version": "1.0", "name": comp.name})
            params = ET.SubElement(pset, f"{ssv}Parameters")
            for name, (type_, value) in comp.parameters.items():
                ET.SubElement(ET.SubElement(params, f"{ssv}Parameter", {"name": name}), f"{ssv}{type_}", {"value": _number(value, type_)})
    connections = ET.SubElement(sys_el, f"{ssd}Connections")
    for sc, sv, tc, tv in system.connections:
        ET.SubElement(connections, f"{ssd}Connection", {"startElement": sc, "startConnector": sv, "endElement": tc, "endConnector": tv})
    experiment = {"startTime": repr(system.start_time)}
    if system.stop_time is not None:
        experiment["stopTime"] = repr(system.stop_time)
    exp = ET.SubElement(root, f"{ssd}DefaultExperiment", experiment)
    annotations = ET.SubElement(exp, f"{ssd}Annotations")
    osp = ET.SubElement(ET.SubElement(annotations, f"{ssc}Annotation", {"type": OSP_ANNOTATION}), f"{{{OSP_SSP_NS}}}Algorithm")
    ET.SubElement(osp, f"{{{OSP_SSP_NS}}}FixedStepAlgorithm", {"baseStepSize": repr(system.step_size)})
    ours = ET.SubElement(annotations, f"{ssc}Annotation", {"type": MASTER_ANNOTATION})
    ET.SubElement(ours, f"{{{NS['usv']}}}Master", {"stepSize": repr(system.step_size)})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def osp_xml(system: PlainSystem) -> str:
    """``OspSystemStructure.xml`` (OSP 0.1): fixedStep at the system's step, initial values, connections."""
    ET.register_namespace("", OSP_NS)
    q = f"{{{OSP_NS}}}"
    root = ET.Element(f"{q}OspSystemStructure", {"version": "0.1"})
    ET.SubElement(root, f"{q}StartTime").text = repr(system.start_time)
    ET.SubElement(root, f"{q}BaseStepSize").text = repr(system.step_size)
    ET.SubElement(root, f"{q}Algorithm").text = "fixedStep"
    simulators = ET.SubElement(root, f"{q}Simulators")
    for comp in system.components:
        sim = ET.SubElement(simulators, f"{q}Simulator", {"name": comp.name, "source": f"{comp.name}.fmu",
                                                          "stepSize": repr(system.step_size)})
        if comp.parameters:
            initial = ET.SubElement(sim, f"{q}InitialValues")
            for name, (type_, value) in comp.parameters.items():
                ET.SubElement(ET.SubElement(initial, f"{q}InitialValue", {"variable": name}), f"{q}{type_}",
                              {"value": _number(value, type_)})
    connections = ET.SubElement(root, f"{q}Connections")
    for sc, sv, tc, tv in system.connections:
        conn = ET.SubElement(connections, f"{q}VariableConnection")
        ET.SubElement(conn, f"{q}Variable", {"simulator": sc, "name": sv})
        ET.SubElement(conn, f"{q}Variable", {"simulator": tc, "name": tv})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _targets(system: PlainSystem, source: str, out: Path, fmt: str) -> tuple[list[tuple[Path, Path | None]], Path | None]:
    """Every file the export writes, checked before anything is written: (target, FMU to copy or None)
    for the FMUs, the .ssd and the .xml, and the .ssp; names from the .ssd are names, never paths."""
    files: list[tuple[Path, Path | None]] = [(child_path(out, c.name, f"{source}: component", ".fmu"), c.fmu)
                                             for c in system.components]
    files.append((out / SSD_NAME, None))
    if fmt == "osp":
        return files + [(out / OSP_NAME, None)], None
    return files, child_path(out, system.name, f"{source}: system name", ".ssp")


def with_own_starts(system: PlainSystem, scratch: Path) -> PlainSystem:
    """The system with the package's own FMUs (the vessel, the environment) rebuilt into ``scratch``
    with their parameter values as the FMUs' own start values. fmpy's ``simulate_ssp`` applies none
    of an .ssd's parameter values, only its ``parameter_set`` argument (fmpy 0.3.32,
    ``fmpy/ssp/simulation.py``: ``instantiate_fmu``), so without this the archive's vessel started at
    the origin; other FMUs keep theirs (docs/cosimulation.md, "Other tools")."""
    from fmu.fmi.models import build_vessel_fmu
    from fmu.environment.model import build_environment_fmu

    components = []
    for comp in system.components:
        build = None
        if comp.parameters:
            build = next((b for b in (build_vessel_fmu, build_environment_fmu) if Path(b()).resolve() == comp.fmu.resolve()), None)
        if build is None:
            components.append(comp)
            continue
        starts = {name: value for name, (_, value) in comp.parameters.items()}
        components.append(replace(comp, fmu=build(scratch / comp.name, starts=starts)))
    return replace(system, components=tuple(components))


def export_system(ssd_path: str | Path, out_dir: str | Path, fmt: str = "osp") -> list[Path]:
    """Write the plain system of ``ssd_path`` into ``out_dir`` (see the module docstring); returns the files written.

    All or nothing (docs/reliability.md, "Files are written whole"): every file goes to a temporary
    beside its target and the renames come after all of them are complete; on a failure the
    temporaries and the folders this call made are removed, and the files that were there stay."""
    if fmt not in FORMATS:
        raise UserError(f"{fmt}: must be one of {', '.join(FORMATS)}", field="format")
    system = plain_system(read_system(ssd_path))
    if not system.components:
        raise UserError(f"{Path(ssd_path).name}: no FMU components: nothing for other tools to run")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a directory", field="out")
    inputs = [Path(ssd_path), *(c.fmu for c in system.components)]  # the files it reads: none may be replaced
    with contextlib.ExitStack() as scratch:
        if fmt == "ssp":  # the archive runs as the system says in fmpy's simulate_ssp, with no parameter_set
            system = with_own_starts(system, Path(scratch.enter_context(scratch_folder("berth-ssp-"))))
        files, archive = _targets(system, Path(ssd_path).name, out, fmt)
        for target, fmu in [*files, *([(archive, None)] if archive is not None else [])]:
            if fmu is None or fmu.resolve() != target.resolve():  # a component's own FMU stays as it is
                check_not_an_input(target, inputs, field="out")
        texts = {SSD_NAME: ssd_xml, OSP_NAME: osp_xml}
        try:
            with new_folder(out), atomic_outputs() as stage:
                staged: list[tuple[Path, Path]] = []  # (target, its complete temporary or the target itself)
                for target, fmu in files:
                    if fmu is not None and fmu.resolve() == target.resolve():  # the .ssd's FMU is already there
                        staged.append((target, target))
                        continue
                    partial = stage(target)
                    if fmu is not None:
                        shutil.copyfile(fmu, partial)
                    else:
                        partial.write_text(texts[target.name](system))
                    staged.append((target, partial))
                if archive is not None:
                    write_zip(stage(archive), [(target.name, partial) for target, partial in staged])
                scratch.close()  # the scratch goes before the renames: Ctrl-C in its removal leaves DIR as it was
        except OSError as exc:
            raise UserError(f"{out}: cannot write ({exc.strerror or exc})", field="out") from None
    return [target for target, _ in files] + ([archive] if archive is not None else [])
