"""A model described once (docs/architecture.md): :class:`ModelSpec` and its variables, and what comes
from it without a compiler: the FMI 2.0 ``modelDescription.xml`` and the C table of the variables
(``variables.h``: the struct ``ModelVariables``; ``variables.c``: value references, types,
settability, bounds and start values for the generic wrapper in ``fmu/c/common``). The FMI 3.0
description is :mod:`fmu.fmi.fmi3`'s; :mod:`fmu.fmi.build` compiles and packs both."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from fmu.fmi.annotations import add_annotations


LOG_CATEGORIES = ("logStatusError", "logModel")  # must match LOG_CATEGORIES in cosim_core.c


GENERATION_TOOL = "usv-berthing"


# ModelState bits of fmu/c/common/fmu_types.h that matter for settability
_INSTANTIATED, _INITIALIZATION_MODE, _STEP_COMPLETE = 1 << 0, 1 << 1, 1 << 2


_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
    .split()
)


@dataclass(frozen=True)
class VariableSpec:
    """One FMI scalar variable. ``depends_on`` (outputs only): the inputs it depends on without delay."""

    name: str
    causality: str  # "parameter" | "input" | "output" | "local"
    type: str = "Real"  # "Real" | "Integer"
    start: float | int | None = None
    unit: str = ""
    description: str = ""
    variability: str = ""  # default: parameters fixed, Reals continuous, Integers discrete
    initial: str = ""  # "exact" | "approx" | "calculated" | "" (FMI default)
    min: float | None = None
    max: float | None = None
    depends_on: tuple[str, ...] = ()

    @property
    def resolved_variability(self) -> str:
        if self.variability:
            return self.variability
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"

    @property
    def c_type(self) -> str:
        return "double" if self.type == "Real" else "int"

    def settable_mask(self) -> int:
        """States in which fmi2Set* may write this variable (FMI 2.0 section 2.2.7 and 4.2.4)."""
        if self.causality == "parameter":
            tunable = self.resolved_variability == "tunable"
            return _INSTANTIATED | _INITIALIZATION_MODE | (_STEP_COMPLETE if tunable else 0)
        if self.causality == "input":
            return _INSTANTIATED | _INITIALIZATION_MODE | _STEP_COMPLETE
        if self.initial == "exact":
            return _INSTANTIATED | _INITIALIZATION_MODE
        if self.initial == "approx":
            return _INSTANTIATED
        return 0


@dataclass(frozen=True)
class ModelSpec:
    """Everything the model description and the generated C table need, written once."""

    model_identifier: str
    description: str
    variables: tuple[VariableSpec, ...]
    units: Mapping[str, Mapping[str, int]] = field(default_factory=dict)  # unit -> SI base exponents
    step_size: float = 1.0  # DefaultExperiment
    stop_time: float = 150.0
    attributes: Mapping[str, str] = field(default_factory=dict)  # extra fmiModelDescription attributes
    annotations: Mapping[str, str] = field(default_factory=dict)  # VendorAnnotations (fmu.fmi.annotations)

    def __post_init__(self) -> None:
        names = [v.name for v in self.variables]
        assert re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", self.model_identifier), self.model_identifier
        assert len(set(names)) == len(names), f"duplicate variable names in {self.model_identifier}"
        inputs = {v.name for v in self.variables if v.causality == "input"}
        for v in self.variables:
            assert re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", v.name) and v.name not in _C_KEYWORDS, v.name
            assert v.causality in ("parameter", "input", "output", "local"), v.name
            assert v.type in ("Real", "Integer"), v.name
            assert v.unit == "" or v.unit in self.units, f"{v.name}: unit {v.unit!r} not defined"
            assert set(v.depends_on) <= inputs and (not v.depends_on or v.causality == "output"), v.name
            needs_start = v.causality in ("parameter", "input") or v.initial in ("exact", "approx")
            assert (v.start is not None) == needs_start, f"{v.name}: start value and initial disagree"
            assert v.start is None or float(v.start) == float(v.start) and abs(float(v.start)) != float("inf"), v.name

    def variable(self, name: str) -> VariableSpec:
        return next(v for v in self.variables if v.name == name)

    def value_reference(self, name: str) -> int:
        """Value references are positions in ``variables``, from 1."""
        return [v.name for v in self.variables].index(name) + 1


def _number(value: float | int, type_: str) -> str:
    return str(int(value)) if type_ == "Integer" else repr(float(value))


def value_attributes(v: VariableSpec) -> dict[str, str]:
    """A variable's ``min``, ``max`` and ``start`` as model-description attributes (those it has), the
    same in FMI 2.0 and 3.0."""
    values = {key: getattr(v, key) for key in ("min", "max", "start")}
    return {key: _number(value, v.type) for key, value in values.items() if value is not None}


def add_common_elements(root: ET.Element, spec: ModelSpec, log_categories: Sequence[str]) -> None:
    """UnitDefinitions, LogCategories and DefaultExperiment: the same in FMI 2.0 and 3.0 model descriptions."""
    if spec.units:
        units = ET.SubElement(root, "UnitDefinitions")
        for name, exponents in spec.units.items():
            unit = ET.SubElement(units, "Unit", {"name": name})
            ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in exponents.items()})
    categories = ET.SubElement(root, "LogCategories")
    for name in log_categories:
        ET.SubElement(categories, "Category", {"name": name})
    ET.SubElement(
        root, "DefaultExperiment", {"startTime": "0.0", "stopTime": repr(spec.stop_time), "stepSize": repr(spec.step_size)}
    )


def model_description_xml(spec: ModelSpec, guid: str, source_files: Sequence[str]) -> str:
    """The FMI 2.0 ``modelDescription.xml`` of ``spec``; ``source_files``: the .c files for <SourceFiles>."""
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": spec.model_identifier,
            "guid": guid,
            "description": spec.description,
            "generationTool": GENERATION_TOOL,
            "variableNamingConvention": "flat",
            "numberOfEventIndicators": "0",
            **spec.attributes,
        },
    )
    cs = ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": spec.model_identifier,
            "needsExecutionTool": "false",
            "canHandleVariableCommunicationStepSize": "true",
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canRunAsynchronuously": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "true",
            "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "false",
        },
    )
    files = ET.SubElement(cs, "SourceFiles")
    for name in source_files:
        ET.SubElement(files, "File", {"name": name})
    add_common_elements(root, spec, LOG_CATEGORIES)
    if spec.annotations:
        add_annotations(root, spec.annotations)
    variables = ET.SubElement(root, "ModelVariables")
    for index, v in enumerate(spec.variables, start=1):
        attributes = {"name": v.name, "valueReference": str(index), "causality": v.causality, "variability": v.resolved_variability}
        if v.initial:
            attributes["initial"] = v.initial
        if v.description:
            attributes["description"] = v.description
        scalar = ET.SubElement(variables, "ScalarVariable", attributes)
        typed: dict[str, str] = {}
        if v.unit:
            typed["unit"] = v.unit
        typed.update(value_attributes(v))
        ET.SubElement(scalar, v.type, typed)
    structure = ET.SubElement(root, "ModelStructure")
    outputs = ET.SubElement(structure, "Outputs")
    for v in spec.variables:
        if v.causality == "output":
            dependencies = " ".join(str(spec.value_reference(n)) for n in v.depends_on)
            ET.SubElement(outputs, "Unknown", {"index": str(spec.value_reference(v.name)), "dependencies": dependencies})
    initial_unknowns = [v for v in spec.variables if v.causality == "output" and v.initial in ("", "approx", "calculated")]
    if initial_unknowns:
        unknowns = ET.SubElement(structure, "InitialUnknowns")
        for v in initial_unknowns:  # dependencies omitted: may depend on all knowns
            ET.SubElement(unknowns, "Unknown", {"index": str(spec.value_reference(v.name))})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def variables_header(spec: ModelSpec, guid: str) -> str:
    """``variables.h``: identifier, token, the struct of all variables and their value references."""
    assert len(guid) < 64
    lines = [
        f"/* Generated by fmu/build.py from the ModelSpec of {spec.model_identifier}: do not edit. */",
        "#ifndef GENERATED_VARIABLES_H",
        "#define GENERATED_VARIABLES_H",
        '#include "fmu_types.h"',
        "",
        f'#define MODEL_IDENTIFIER_STRING "{spec.model_identifier}"',
        f'#define INSTANTIATION_TOKEN "{guid}"',
        f"#define N_VARIABLES {len(spec.variables)}",
        "",
        "typedef struct {",
    ]
    for v in spec.variables:
        unit = f" [{v.unit}]" if v.unit else ""
        lines.append(f"    {v.c_type} {v.name}; /* {v.causality}{unit} {v.description} */")
    lines += ["} ModelVariables;", ""]
    lines += [f"#define VR_{v.name} {spec.value_reference(v.name)}u" for v in spec.variables]
    lines += [
        "",
        "extern const VariableInfo VARIABLES[N_VARIABLES];",
        "void set_start_values(ModelVariables *v);",
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def variables_source(spec: ModelSpec) -> str:
    """``variables.c``: the variable table (sorted by value reference) and the start values."""

    def bound(value: float | None, default: str) -> str:
        return default if value is None else repr(float(value))

    lines = [
        f"/* Generated by fmu/build.py from the ModelSpec of {spec.model_identifier}: do not edit. */",
        "#include <math.h>",
        "#include <stddef.h>",
        '#include "variables.h"',
        "",
        "const VariableInfo VARIABLES[N_VARIABLES] = {",
    ]
    for v in spec.variables:
        kind = "VAR_REAL" if v.type == "Real" else "VAR_INTEGER"
        lines.append(
            f"    {{VR_{v.name}, {kind}, offsetof(ModelVariables, {v.name}), {v.settable_mask()}, "
            f'{bound(v.min, "-INFINITY")}, {bound(v.max, "INFINITY")}, "{v.name}"}},'
        )
    lines += ["};", "", "void set_start_values(ModelVariables *v) {"]
    for v in spec.variables:
        if v.start is not None:
            lines.append(f"    v->{v.name} = {_number(v.start, v.type)};")
    lines += ["}", ""]
    return "\n".join(lines)
