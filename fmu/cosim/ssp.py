"""Read an SSP 1.0 System Structure Description (``.ssd``) into a :class:`fmu.cosim.plan.Plan` and its :class:`fmu.cosim.master.Master`.

Supported (see docs/cosimulation.md for the format with an example):

- ``ssd:Component`` with ``source`` an FMU path relative to the .ssd, or ``usv-berthing:vessel``
  (the package's vessel FMU, built on first use by ``fmu.fmi.models.build_vessel_fmu()``);
- ``ssd:Connectors`` (kind and type checked against the component's variables);
- ``ssd:ParameterBindings`` with inline ``ssv:ParameterSet`` values or a ``source`` .ssv file,
  on components (bare names) and on the system (``component.variable``; ``prefix`` honoured);
- ``ssd:Connections``: component to component, system input connector to component inputs (an
  external input the caller sets each step), component output to system output connector (an
  alias for the signal);
- Python components in a system ``ssc:Annotation`` of type ``org.usv-berthing.python-components``,
  each ``<usv:Component name=... kind=.../>`` built by the factory registered for its kind
  (:data:`PYTHON_COMPONENTS`; ``harbor-layer`` is built in);
- ``ssd:DefaultExperiment`` startTime/stopTime, and the communication step in its
  ``ssc:Annotation`` of type ``org.usv-berthing.master``: ``<usv:Master stepSize="1.0"/>`` (else
  libcosim's: type ``com.opensimulationplatform``, ``<osp:Algorithm><osp:FixedStepAlgorithm
  baseStepSize="1.0"/></osp:Algorithm>``; the package's files carry both).

Other tools need the Python components removed (``berth export-system``, :mod:`fmu.cosim.ssp_export`).

Refused with one line naming the file and element: nested systems, signal dictionaries,
parameter mappings, connection transformations, unknown names (stricter than SSP, which ignores
unmatched parameter names: a typo must not go silently unapplied).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from lxml import etree

from fmu.component import Component
from fmu.errors import UserError
from fmu.files import read_bytes
from fmu.names import shown_text
from fmu.parsing import finite_float
from fmu.cosim.master import Connection, Master
from fmu.cosim.plan import Plan

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "usv": "urn:usv-berthing:ssp",
}
PYTHON_COMPONENTS_ANNOTATION = "org.usv-berthing.python-components"
MASTER_ANNOTATION = "org.usv-berthing.master"
OSP_ANNOTATION = "com.opensimulationplatform"  # libcosim reads the step size from it
VESSEL_SOURCE = "usv-berthing:vessel"
ENVIRONMENT_SOURCE = "usv-berthing:environment"  # the harbor environment FMU (current and wind as tau_d)
FMU_TYPE = "application/x-fmu-sharedlibrary"
MAX_SSD_BYTES = 16 * 1024 * 1024  # .ssd and .ssv files (docs/reliability.md)
STEP_SIZE_RANGE = (1e-6, 1e6)  # s: the communication step
MAX_TIME = 1e9  # s: |startTime|, |stopTime| (about 32 years)
VALUE_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")

# kind -> factory(name, attributes, ssd folder, where) -> Component. Register your own kinds here.
PythonFactory = Callable[[str, Mapping[str, str], Path, str], Component]
PYTHON_COMPONENTS: dict[str, PythonFactory] = {}


def register_python_component(kind: str, factory: PythonFactory) -> None:
    """Make ``<usv:Component kind="KIND" .../>`` buildable in .ssd files."""
    PYTHON_COMPONENTS[kind] = factory


def _harbor_layer(name: str, attrs: Mapping[str, str], folder: Path, where: str) -> Component:
    """``kind="harbor-layer"``: ``harbor`` ("paper" or a harbor file relative to the .ssd), hull ``length``/``beam``/``bow_offset``."""
    from fmu.harbor.collision import HarborLayer
    from fmu.harbor.harbor import harbor_path, load_harbor, paper_harbor
    from fmu.vessel import PAPER_HULL, Hull

    unknown = sorted(set(attrs) - {"name", "kind", "harbor", "length", "beam", "bow_offset"})
    if unknown:
        raise UserError(f"{where}: unknown attribute(s) {', '.join(unknown)} (harbor-layer takes harbor, length, beam, bow_offset)")
    try:  # Hull enforces its size range (docs/reliability.md)
        hull = Hull(
            length=_number(attrs.get("length"), PAPER_HULL.length, f"{where} length"),
            beam=_number(attrs.get("beam"), PAPER_HULL.beam, f"{where} beam"),
            bow_offset=_number(attrs.get("bow_offset"), PAPER_HULL.bow_offset, f"{where} bow_offset"),
        )
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None
    harbor = attrs.get("harbor", "paper")
    if harbor == "paper":
        return HarborLayer(paper_harbor(), hull=hull, name=name)
    try:  # a file relative to the .ssd, else a shipped harbour's name
        path = harbor_path(harbor, folder).resolve()
    except UserError as exc:
        raise UserError(f"{where}: harbor file {harbor!r} not found ({exc})") from None
    if not path.is_file():
        raise UserError(f"{where}: harbor file {harbor!r} not found (looked for {path})")
    return HarborLayer(load_harbor(path, hull=hull), hull=hull, name=name)


register_python_component("harbor-layer", _harbor_layer)


@dataclass
class SystemSpec:
    """What an .ssd describes, with components built; :meth:`plan` checks it, :meth:`master` runs it."""

    path: Path
    name: str
    components: list[Component]
    connections: list[Connection]
    externals: dict[str, list[tuple[str, str]]]  # system input connector -> component inputs
    aliases: dict[str, tuple[str, str]]  # system output connector -> component output
    parameters: dict[str, dict[str, object]] = field(default_factory=dict)
    start_values: dict[str, dict[str, float]] = field(default_factory=dict)
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float = 1.0

    def plan(self) -> Plan:
        """The checked co-simulation plan (nothing set up or stepped)."""
        return Plan.from_system(self)

    def master(self, record: bool | str | list[str] = True) -> Master:
        """A master over :meth:`plan` (not yet initialised)."""
        return Master.from_plan(self.plan(), record=record)


def load_system(path: str | Path, record: bool | str | list[str] = True) -> Master:
    """Read ``path`` and return its master (not yet initialised)."""
    return read_system(path).master(record=record)


def read_system(path: str | Path) -> SystemSpec:
    """Parse and check an .ssd; FMU and Python components are built (not set up)."""
    path = Path(path)
    return _Reader(path).read()


def _local(element: etree._Element) -> str:
    return etree.QName(element).localname


def _number(text: str | None, default: float | None, where: str) -> float:
    if text is None:
        assert default is not None
        return default
    return finite_float(text, where)


class _Reader:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.file = path.name
        self.folder = path.parent.resolve()

    def error(self, element: etree._Element | None, message: str) -> UserError:
        line = f":{element.sourceline}" if element is not None and element.sourceline else ""
        return UserError(f"{self.file}{line}: {message}")

    # -- the document ------------------------------------------------------------------------
    def read(self) -> SystemSpec:
        root = self._parse()
        if root.tag != f"{{{NS['ssd']}}}SystemStructureDescription":
            raise self.error(root, f"not an SSP 1.0 system structure description (root element {_local(root)!r})")
        self._validate(root)
        system = root.find("ssd:System", NS)
        spec = SystemSpec(self.path, root.get("name", ""), [], [], {}, {})
        self._experiment(root, spec)
        for unsupported in ("ssd:Elements/ssd:System", "ssd:Elements/ssd:SignalDictionaryReference", "ssd:SignalDictionaries"):
            found = system.find(unsupported, NS)
            if found is not None:
                raise self.error(found, f"{_local(found)} is not supported (one flat system of components)")
        elements = system.findall("ssd:Elements/ssd:Component", NS)
        for element in elements:
            spec.components.append(self._fmu_component(element, spec))
        for element in self._python_components(system):
            comp, _ = self._python_component(element)
            spec.components.append(comp)
        by_name: dict[str, Component] = {}
        for comp in spec.components:
            if comp.name in by_name:
                raise self.error(None, f"two components are named {comp.name!r}")
            by_name[comp.name] = comp
        for element in elements:
            self._check_connectors(element, by_name[element.get("name")])
        system_connectors = self._system_connectors(system)
        self._connections(system, spec, system_connectors)
        # parameter bindings: component level first, system level takes precedence (SSP 1.0)
        for element in elements:
            self._bindings(element, by_name, spec, component=element.get("name"))
        self._bindings(system, by_name, spec, component=None)
        return spec

    def _parse(self) -> etree._Element:
        if not self.path.is_file():
            raise UserError(f"{self.path}: no such system file")
        return _parse_xml(self.path, "system file")

    def _validate(self, root: etree._Element) -> None:
        """Against the SSP 1.0 schema fmpy ships; the first error, one line."""
        import fmpy.ssp

        xsd = Path(fmpy.ssp.__file__).parent / "schema" / "SystemStructureDescription.xsd"
        if not xsd.is_file():  # pragma: no cover - fmpy without its schema: our own checks still run
            return
        schema = _schema(str(xsd))
        if not schema.validate(root):
            error = schema.error_log[0]
            message = error.message.replace("{" + NS["ssd"] + "}", "ssd:").replace("{" + NS["ssc"] + "}", "ssc:")
            raise UserError(f"{self.file}:{error.line}: not a valid SSP 1.0 .ssd: {message}")

    def _experiment(self, root: etree._Element, spec: SystemSpec) -> None:
        exp = root.find("ssd:DefaultExperiment", NS)
        if exp is None:
            return
        spec.start_time = self._time(exp, "startTime", 0.0)
        if exp.get("stopTime") is not None:
            spec.stop_time = self._time(exp, "stopTime", None)
            if spec.stop_time < spec.start_time:
                raise self.error(exp, "DefaultExperiment stopTime is before startTime")
        steps = [(child, child.get("stepSize"), "usv:Master stepSize") for child in self._annotations(exp, MASTER_ANNOTATION, "Master")]
        if not steps:  # libcosim's annotation
            steps = [(fixed, fixed.get("baseStepSize"), "osp:FixedStepAlgorithm baseStepSize")
                     for algorithm in self._annotations(exp, OSP_ANNOTATION, "Algorithm")
                     for fixed in algorithm if isinstance(fixed.tag, str) and _local(fixed) == "FixedStepAlgorithm"]
        low, high = STEP_SIZE_RANGE
        for child, text, what in steps:
            spec.step_size = _number(text, 1.0, f"{self.file}: {what}")
            if not low <= spec.step_size <= high:
                raise self.error(child, f"{what} {spec.step_size:g} is outside [{low:g}, {high:g}] s")

    def _time(self, exp: etree._Element, name: str, default: float | None) -> float:
        value = _number(exp.get(name), default, f"{self.file}: DefaultExperiment {name}")
        if abs(value) > MAX_TIME:
            raise self.error(exp, f"DefaultExperiment {name} {value:g} is beyond {MAX_TIME:g} s in magnitude")
        return value

    def _annotations(self, parent: etree._Element, type_: str, tag: str) -> list[etree._Element]:
        """The ``<usv:TAG>`` contents of ``parent``'s ``ssc:Annotation`` elements of type ``type_``."""
        found = []
        for ann in parent.findall("ssd:Annotations/ssc:Annotation", NS):
            if ann.get("type") != type_:
                continue
            for child in ann:
                if isinstance(child.tag, str) and _local(child) != tag:
                    raise self.error(child, f"annotation {type_}: expected <usv:{tag}>, got <{_local(child)}>")
                if isinstance(child.tag, str):
                    found.append(child)
        return found

    # -- components --------------------------------------------------------------------------
    def _fmu_component(self, element: etree._Element, spec: SystemSpec) -> Component:
        name, source = element.get("name"), element.get("source")
        where = f"ssd:Component {name!r}"
        if element.get("type", FMU_TYPE) != FMU_TYPE:
            raise self.error(element, f"{where}: type {element.get('type')!r} is not supported (only {FMU_TYPE})")
        if source in (VESSEL_SOURCE, ENVIRONMENT_SOURCE):
            from fmu.fmi.models import build_vessel_fmu
            from fmu.environment.model import build_environment_fmu

            fmu_path = Path(build_vessel_fmu() if source == VESSEL_SOURCE else build_environment_fmu())
        else:
            fmu_path = (self.folder / source).resolve()
            if not fmu_path.is_file():
                raise self.error(element, f"{where}: FMU {source!r} not found (looked for {fmu_path})")
        from fmu.fmi.fmu_component import FMUComponent

        try:
            component = FMUComponent(fmu_path, name=name)
            component.fmu.require_binary()  # now, not when the master instantiates it mid-setup
        except UserError as exc:  # a damaged or foreign FMU, or none for this platform: say which component
            raise self.error(element, f"{where}: {exc}") from None
        return component

    def _python_components(self, system: etree._Element) -> list[etree._Element]:
        found = []
        for wrapper in self._annotations(system, PYTHON_COMPONENTS_ANNOTATION, "PythonComponents"):
            for child in wrapper:
                if not isinstance(child.tag, str) or _local(child) == "Documentation":
                    continue  # comments, and the line telling other tools to remove these components
                if _local(child) != "Component":
                    raise self.error(child, f"usv:PythonComponents: expected <usv:Component>, got <{_local(child)}>")
                found.append(child)
        return found

    def _python_component(self, element: etree._Element) -> tuple[Component, str]:
        name, kind = element.get("name"), element.get("kind")
        if not name:
            raise self.error(element, "usv:Component needs a name attribute")
        where = f"usv:Component {name!r}"
        if kind not in PYTHON_COMPONENTS:
            raise self.error(element, f"{where}: unknown kind {kind!r} (known: {', '.join(sorted(PYTHON_COMPONENTS))})")
        line = f":{element.sourceline}" if element.sourceline else ""
        return PYTHON_COMPONENTS[kind](name, dict(element.attrib), self.folder, f"{self.file}{line}: {where}"), kind

    def _check_connectors(self, element: etree._Element, comp: Component) -> None:
        for conn in element.findall("ssd:Connectors/ssd:Connector", NS):
            cname, kind = conn.get("name"), conn.get("kind")
            where = f"ssd:Component {comp.name!r} connector {cname!r}"
            var = comp.variable(cname)
            if var is None:
                raise self.error(conn, f"{where}: the FMU has no variable {cname!r}")
            if kind != var.causality:
                raise self.error(conn, f"{where}: kind {kind!r} but the FMU's variable is {var.causality!r}")
            declared = _connector_type(conn)
            if declared and declared != var.type:
                raise self.error(conn, f"{where}: type {declared} but the FMU's variable is {var.type}")

    def _system_connectors(self, system: etree._Element) -> dict[str, tuple[str, str | None, etree._Element]]:
        connectors = {}
        for conn in system.findall("ssd:Connectors/ssd:Connector", NS):
            name, kind = conn.get("name"), conn.get("kind")
            if kind not in ("input", "output"):
                raise self.error(conn, f"system connector {name!r}: kind {kind!r} is not supported (input or output)")
            connectors[name] = (kind, _connector_type(conn), conn)
        return connectors

    # -- connections -------------------------------------------------------------------------
    def _connections(self, system: etree._Element, spec: SystemSpec, connectors: dict) -> None:
        by_name = {c.name: c for c in spec.components}
        for i, el in enumerate(system.findall("ssd:Connections/ssd:Connection", NS), start=1):
            se, sc, ee, ec = el.get("startElement"), el.get("startConnector"), el.get("endElement"), el.get("endConnector")
            text = f"{se + '.' if se else ''}{sc} -> {ee + '.' if ee else ''}{ec}"
            line = f" (line {el.sourceline})" if el.sourceline else ""
            where = f"ssd:Connection #{i} {text}{line}"
            for child in el:
                if isinstance(child.tag, str) and _local(child).endswith("Transformation"):
                    raise self.error(child, f"ssd:Connection #{i} {text}: {_local(child)} is not supported")
            if se and ee:
                spec.connections.append(Connection(se, sc, ee, ec, where))
                continue
            if not se and not ee:
                raise self.error(el, f"ssd:Connection #{i} {text}: connects two system connectors")
            name = sc if not se else ec
            if name not in connectors:
                raise self.error(el, f"ssd:Connection #{i} {text}: the system has no connector {name!r}")
            kind, declared, _ = connectors[name]
            comp_name, var_name = (ee, ec) if not se else (se, sc)
            comp = by_name.get(comp_name)
            var = comp.variable(var_name) if comp is not None else None
            if var is not None and declared and declared != var.type:
                raise self.error(el, f"ssd:Connection #{i} {text}: system connector {name!r} is {declared}, {comp_name}.{var_name} is {var.type}")
            if not se:  # system input -> component input: an external input
                if kind != "input":
                    raise self.error(el, f"ssd:Connection #{i} {text}: system connector {name!r} is an output; a connection starts at an input of the system")
                spec.externals.setdefault(name, []).append((comp_name, var_name))
            else:  # component output -> system output: an alias
                if kind != "output":
                    raise self.error(el, f"ssd:Connection #{i} {text}: system connector {name!r} is an input; a connection ends at an output of the system")
                if name in spec.aliases:
                    raise self.error(el, f"ssd:Connection #{i} {text}: system output {name!r} is driven twice")
                if comp is None:
                    raise self.error(el, f"ssd:Connection #{i} {text}: unknown component {comp_name!r}")
                if var is None or var.causality != "output":
                    raise self.error(el, f"ssd:Connection #{i} {text}: {comp_name}.{var_name} is not an output")
                spec.aliases[name] = (comp_name, var_name)

    # -- parameters --------------------------------------------------------------------------
    def _bindings(self, element: etree._Element, by_name: dict[str, Component], spec: SystemSpec, component: str | None) -> None:
        owner = f"ssd:Component {component!r}" if component else "ssd:System"
        for binding in element.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            if binding.find("ssd:ParameterMapping", NS) is not None:
                raise self.error(binding, f"{owner}: ssd:ParameterMapping is not supported")
            if binding.get("type", "application/x-ssp-parameter-set") != "application/x-ssp-parameter-set":
                raise self.error(binding, f"{owner}: parameter binding type {binding.get('type')!r} is not supported")
            prefix = binding.get("prefix", "")
            for pset, origin in self._parameter_sets(binding, owner):
                for param in pset.findall("ssv:Parameters/ssv:Parameter", NS):
                    name = prefix + (param.get("name") or "")
                    value, vtype, unit = self._value(param, origin)
                    if component:
                        comp_name, var_name = component, name
                    elif "." in name:
                        comp_name, var_name = name.split(".", 1)
                    elif name in spec.externals:  # a system input connector's start value
                        for c, v in spec.externals[name]:
                            spec.start_values.setdefault(c, {})[v] = value
                        continue
                    else:
                        raise self.error(param, f"{origin}: parameter {name!r} names no component variable or system input (use component.variable)")
                    comp = by_name.get(comp_name)
                    if comp is None:
                        raise self.error(param, f"{origin}: parameter {name!r}: unknown component {comp_name!r}")
                    var = comp.variable(var_name)
                    if var is None:
                        raise self.error(param, f"{origin}: parameter {name!r}: component {comp_name!r} has no variable {var_name!r}")
                    if vtype != var.type and not (vtype == "Enumeration" and var.type == "Integer"):
                        raise self.error(param, f"{origin}: parameter {name!r} is given as {vtype}, the variable is {var.type}")
                    if unit and var.unit and unit != var.unit:
                        raise self.error(param, f"{origin}: parameter {name!r} in {unit!r}, the variable is in {var.unit!r} (no unit conversion)")
                    target = spec.parameters if var.causality == "parameter" else spec.start_values
                    target.setdefault(comp_name, {})[var_name] = value

    def _parameter_sets(self, binding: etree._Element, owner: str) -> list[tuple[etree._Element, str]]:
        source = binding.get("source")
        inline = binding.findall("ssd:ParameterValues/ssv:ParameterSet", NS)
        if source and inline:
            raise self.error(binding, f"{owner}: a parameter binding has both a source and inline values")
        if not source:
            return [(s, f"{owner} parameter binding") for s in inline]
        if binding.get("sourceBase", "SSD") != "SSD":
            raise self.error(binding, f"{owner}: sourceBase {binding.get('sourceBase')!r} is not supported (SSD only)")
        path = (self.folder / source).resolve()
        if not path.is_file():
            raise self.error(binding, f"{owner}: parameter file {source!r} not found (looked for {path})")
        root = _parse_xml(path, "parameter file")
        if root.tag != f"{{{NS['ssv']}}}ParameterSet":
            raise UserError(f"{path.name}: not an ssv:ParameterSet (root element {_local(root)!r})")
        return [(root, path.name)]

    def _value(self, param: etree._Element, origin: str) -> tuple[object, str, str]:
        name = param.get("name")
        for child in param:
            if not isinstance(child.tag, str):
                continue
            vtype = _local(child)
            if vtype not in VALUE_TYPES:
                raise self.error(child, f"{origin}: parameter {name!r}: value type {vtype!r} is not supported")
            text = child.get("value")
            if text is None:
                raise self.error(child, f"{origin}: parameter {name!r}: no value attribute")
            where = f"{self.file}:{child.sourceline}: {origin}: parameter {name!r}"
            if vtype == "Real":
                return _number(text, None, where), vtype, child.get("unit", "")
            if vtype in ("Integer", "Enumeration"):
                from fmu.fmi.instance import integer_value  # FMI integers are 32 bits (docs/reliability.md)

                try:
                    whole = int(text)
                except ValueError:
                    raise UserError(f"{where}: {text!r} is not an integer") from None
                return integer_value(whole, where, vtype), vtype, ""
            if vtype == "Boolean":
                if text not in ("true", "false", "1", "0"):
                    raise UserError(f"{where}: {text!r} is not a Boolean (true or false)")
                return float(text in ("true", "1")), vtype, ""
            return text, vtype, ""
        raise self.error(param, f"{origin}: parameter {name!r} has no value")


def _connector_type(conn: etree._Element) -> str | None:
    for child in conn:
        if isinstance(child.tag, str) and etree.QName(child).namespace == NS["ssc"] and _local(child) in VALUE_TYPES:
            return "Integer" if _local(child) == "Enumeration" else _local(child)
    return None


_SCHEMAS: dict[str, etree.XMLSchema] = {}


def _parse_xml(path: Path, what: str) -> etree._Element:
    """An XML file's root, size-limited, no entities or network; UserError naming the file."""
    data = read_bytes(path, what, max_bytes=MAX_SSD_BYTES)
    parser = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False)
    try:
        return etree.fromstring(data, parser, base_url=shown_text(str(path)))  # lxml takes UTF-8 only; a label here
    except (etree.XMLSyntaxError, ValueError) as exc:  # malformed, or bytes invalid in its encoding
        lines = str(exc).splitlines() or [type(exc).__name__]
        raise UserError(f"{path.name}: not well-formed XML ({lines[0]})") from None


def _schema(path: str) -> etree.XMLSchema:
    if path not in _SCHEMAS:
        _SCHEMAS[path] = etree.XMLSchema(file=path)
    return _SCHEMAS[path]


__all__ = [
    "PYTHON_COMPONENTS", "PYTHON_COMPONENTS_ANNOTATION", "MASTER_ANNOTATION", "OSP_ANNOTATION", "VESSEL_SOURCE", "ENVIRONMENT_SOURCE",
    "SystemSpec", "load_system", "read_system", "register_python_component",
]
