"""Our vendor annotations in ``modelDescription.xml``: writing them, and reading them back without fmpy.

FMI 2.0 allows one element inside ``VendorAnnotations/Tool`` (``xs:any``, maxOccurs 1), so every
key-value pair goes into one wrapper::

    <VendorAnnotations><Tool name="usv-berthing"><Annotations>
        <Property name="provenance" value="{...}"/> ...
    </Annotations></Tool></VendorAnnotations>

FMI 3.0 has ``<Annotations><Annotation type="usv-berthing">`` instead, holding the same
``Property`` elements directly (:func:`add_annotations3`); :func:`read_annotations` reads both.

The exported controller stores its provenance (algorithm, case, seed, weights hash, ...) as one
JSON object under ``provenance``; :func:`read_provenance` returns it for any FMU (``{}`` if none).
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping
from typing import Any

from fmu.errors import UserError

TOOL_NAME = "usv-berthing"
PROVENANCE = "provenance"


def add_annotations(root: ET.Element, annotations: Mapping[str, str]) -> None:
    """Append ``VendorAnnotations`` with one ``Property`` per key to a model description root."""
    tool = ET.SubElement(ET.SubElement(root, "VendorAnnotations"), "Tool", {"name": TOOL_NAME})
    wrapper = ET.SubElement(tool, "Annotations")
    for key, value in annotations.items():
        ET.SubElement(wrapper, "Property", {"name": key, "value": value})


def add_annotations3(root: ET.Element, annotations: Mapping[str, str]) -> None:
    """Append the FMI 3.0 ``Annotations`` with one ``Property`` per key to a model description root."""
    tool = ET.SubElement(ET.SubElement(root, "Annotations"), "Annotation", {"type": TOOL_NAME})
    for key, value in annotations.items():
        ET.SubElement(tool, "Property", {"name": key, "value": value})


def read_annotations(fmu_path: str | os.PathLike) -> dict[str, str]:
    """Our annotations of an ``.fmu`` (``{}`` when it has none); a UserError if the archive is unreadable."""
    try:
        with zipfile.ZipFile(fmu_path) as archive:
            root = ET.fromstring(archive.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError) as exc:
        raise UserError(f"{fmu_path}: not a readable FMU ({exc})") from None
    found: dict[str, str] = {}
    for tool in root.iterfind("./VendorAnnotations/Tool"):
        if tool.get("name") == TOOL_NAME:  # ./Property: the layout of FMUs exported before the wrapper
            for prop in [*tool.iterfind("./Property"), *tool.iterfind("./Annotations/Property")]:
                found[prop.get("name", "")] = prop.get("value", "")
    for tool in root.iterfind("./Annotations/Annotation"):  # FMI 3.0
        if tool.get("type") == TOOL_NAME:
            for prop in tool.iterfind("./Property"):
                found[prop.get("name", "")] = prop.get("value", "")
    return found


def read_provenance(fmu_path: str | os.PathLike) -> dict[str, Any]:
    """The provenance JSON object of an exported controller FMU; ``{}`` when it has none."""
    text = read_annotations(fmu_path).get(PROVENANCE)
    if text is None:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        raise UserError(f"{fmu_path}: provenance annotation is not JSON") from None
    if not isinstance(value, dict):
        raise UserError(f"{fmu_path}: provenance annotation is not a JSON object")
    return value
