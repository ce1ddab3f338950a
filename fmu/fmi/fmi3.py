"""FMI 3.0 text of a :class:`fmu.fmi.description.ModelSpec`: ``modelDescription.xml`` and ``buildDescription.xml``.

The FMI 3.0 variant of an FMU built by :mod:`fmu.fmi.build` has the same variable names, units, value
references, start values, bounds and provenance annotations as the FMI 2.0 one; what the standard
spells differently is spelled here (docs/export.md, "FMI 2.0 and FMI 3.0"):

- FMI 3.0 requires an independent variable: ``time``, value reference 0 (fmi3GetFloat64 returns
  the FMU's time; the model's own variables keep their value references, from 1);
- ``Real`` is ``Float64``, ``Integer`` is ``Int32`` (typed elements instead of ``ScalarVariable``);
  the GUID is the ``instantiationToken``;
- ``<CoSimulation>`` declares no Event Mode, no intermediate update, no early return; the source
  files are not listed there but in ``sources/buildDescription.xml`` (FMI 3.0 section 2.5.1),
  which also names the preprocessor definition ``FMI_VERSION=3`` the sources need;
- ``<ModelStructure>``: every output is an ``<Output>`` with ``dependencies`` (empty: none, as for
  the predictive controller and the vessel; the inputs for the feedthrough controller), and the
  outputs computed at initialization are ``<InitialUnknown>`` (FMI 3.0 section 2.4.8);
- the annotations are ``<Annotations><Annotation type="usv-berthing">`` instead of
  ``<VendorAnnotations><Tool>`` (:func:`fmu.fmi.annotations.add_annotations3`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from typing import TYPE_CHECKING

from fmu.fmi.annotations import add_annotations3

if TYPE_CHECKING:
    from fmu.fmi.description import ModelSpec

FMI3_TYPES = {"Real": "Float64", "Integer": "Int32"}
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")  # shipped by fmpy
FMI3_DEFINE = ("FMI_VERSION", "3")
TIME_NAME, TIME_VR = "time", 0  # the independent variable FMI 3.0 requires; the model's own start at 1  # the sources' face (fmu/c/common/model.h)


def model_description_xml3(spec: ModelSpec, token: str, generation_tool: str, log_categories: Sequence[str]) -> str:
    """The FMI 3.0 ``modelDescription.xml`` of ``spec`` with instantiation token ``token``."""
    attributes = {
        "fmiVersion": "3.0",
        "modelName": spec.model_identifier,
        "instantiationToken": token,
        "description": spec.description,
        "generationTool": generation_tool,
        "variableNamingConvention": "flat",
        **spec.attributes,
    }
    root = ET.Element("fmiModelDescription", attributes)
    ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": spec.model_identifier,
            "needsExecutionTool": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canGetAndSetFMUState": "true",
            "canSerializeFMUState": "true",
            "providesDirectionalDerivatives": "false",
            "providesAdjointDerivatives": "false",
            "providesPerElementDependencies": "false",
            "canHandleVariableCommunicationStepSize": "true",
            "maxOutputDerivativeOrder": "0",
            "providesIntermediateUpdate": "false",
            "mightReturnEarlyFromDoStep": "false",
            "canReturnEarlyAfterIntermediateUpdate": "false",
            "hasEventMode": "false",
            "providesEvaluateDiscreteStates": "false",
        },
    )
    from fmu.fmi.description import add_common_elements, value_attributes

    add_common_elements(root, spec, log_categories)
    variables = ET.SubElement(root, "ModelVariables")
    ET.SubElement(variables, "Float64", {  # FMI 3.0 section 2.4.7.4: exactly one independent variable
        "name": TIME_NAME, "valueReference": str(TIME_VR), "description": "simulation time", "causality": "independent",
        "variability": "continuous", **({"unit": "s"} if "s" in spec.units else {})})
    for index, v in enumerate(spec.variables, start=1):
        attrs = {"name": v.name, "valueReference": str(index)}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = v.causality
        attrs["variability"] = v.resolved_variability
        if v.initial:
            attrs["initial"] = v.initial
        if v.unit and v.type == "Real":
            attrs["unit"] = v.unit
        attrs.update(value_attributes(v))
        ET.SubElement(variables, FMI3_TYPES[v.type], attrs)
    structure = ET.SubElement(root, "ModelStructure")
    for v in spec.variables:
        if v.causality == "output":
            dependencies = " ".join(str(spec.value_reference(n)) for n in v.depends_on)
            element = {"valueReference": str(spec.value_reference(v.name)), "dependencies": dependencies}
            if v.depends_on:
                element["dependenciesKind"] = " ".join("dependent" for _ in v.depends_on)
            ET.SubElement(structure, "Output", element)
    for v in spec.variables:  # dependencies omitted: may depend on all knowns
        if v.causality == "output" and v.initial in ("", "approx", "calculated"):
            ET.SubElement(structure, "InitialUnknown", {"valueReference": str(spec.value_reference(v.name))})
    if spec.annotations:  # FMI 3.0: the last element, after ModelStructure
        add_annotations3(root, spec.annotations)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def build_description_xml(model_identifier: str, c_files: Sequence[str], include_directory: str = ".") -> str:
    """``sources/buildDescription.xml`` (FMI 3.0 section 2.5.1): one build configuration that
    compiles ``c_files`` (relative to ``sources/``) as C99 with ``FMI_VERSION=3``."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    configuration = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": model_identifier})
    source_set = ET.SubElement(
        configuration, "SourceFileSet", {"language": "C99", "compilerOptions": "-ffp-contract=off"}
    )
    for name in c_files:
        ET.SubElement(source_set, "SourceFile", {"name": name})
    ET.SubElement(source_set, "PreprocessorDefinition", {"name": FMI3_DEFINE[0], "value": FMI3_DEFINE[1]})
    ET.SubElement(source_set, "IncludeDirectory", {"name": include_directory})
    ET.SubElement(configuration, "Library", {"name": "m"})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
