"""The FMU's modelDescription.xml, rewritten from the core's PORTS (pythonfmu writes no units,
ranges or ModelStructure).

``fix_model_description``: UnitDefinitions (SI base-unit exponents, display units),
unit/displayUnit, exact (repr) start, min/max/nominal on every Real and Integer (a choice, our
Enumeration port, is an FMI Integer 1..n with its items in the description: ``choice_variable``),
variability, ModelStructure Outputs + InitialUnknowns (FMI 2.0 §2.2.8), a fresh GUID, generation tool,
description, DefaultExperiment; the adapter's own variables (the hidden local ``_init_error``, the
Boolean parameter ``discard_bad_input``) are kept as pythonfmu wrote them.
"""
from __future__ import annotations

import uuid
import xml.etree.ElementTree as ET

from pythonfmu import __version__ as PYTHONFMU_VERSION

from gyroalign.units import BASE, display_conversion, parse_unit
from gyroalign_components.common.fmu_adapter import DISCARD_BAD_INPUT, INIT_ERROR, variability

TOOL = "gyroalign build"  # the generationTool of every FMU we build starts so
GENERATION_TOOL = f"{TOOL} (PythonFMU {PYTHONFMU_VERSION})"
# (causality, variability) of the adapter's own variables
ADAPTER_VARIABLES = {INIT_ERROR: ("local", "discrete"), DISCARD_BAD_INPUT: ("parameter", "fixed")}
DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "10.0", "stepSize": "0.01"}


def unit_definitions(ports) -> ET.Element:
    """<UnitDefinitions>: every Real unit with BaseUnit exponents (when integral)
    and its display units (the unit itself plus the ports' display units)."""
    units: dict[str, set] = {}
    for p in ports:
        if p.type == "Real":
            units.setdefault(p.unit, set())
            if p.display_unit and p.display_unit != p.unit:
                units[p.unit].add(p.display_unit)
    root = ET.Element("UnitDefinitions")
    for u in sorted(units):
        el = ET.SubElement(root, "Unit", name=u)
        f, dims = parse_unit(u)
        if all(e.denominator == 1 for e in dims.values()):
            attrs = {k: str(int(dims[k])) for k in BASE if k in dims}
            if f != 1.0:
                attrs["factor"] = repr(f)
            ET.SubElement(el, "BaseUnit", attrs)
        for d in [u] + sorted(units[u]):
            factor, offset = display_conversion(u, d) if d != u else (1.0, 0.0)
            a = {"name": d}
            if factor != 1.0:
                a["factor"] = repr(factor)
            if offset != 0.0:
                a["offset"] = repr(offset)
            ET.SubElement(el, "DisplayUnit", a)
    return root


def choice_variable(sv: ET.Element, port) -> None:
    """Declare the choice parameter ``port`` as the FMI Integer 1..n that every SSP tool binds (libcosim
    ignores FMI 2 Enumeration variables, OMSimulator binds no String from an .ssv): its items named in
    the description, e.g. ``…; 1 = static, 2 = pitch_sin``."""
    sv.set("description", f"{sv.get('description')}; " + ", ".join(f"{port.item(c)} = {c}" for c in port.choices))
    sv.find("Integer").attrib.update({"min": "1", "max": str(len(port.choices))})


# -- modelDescription -------------------------------------------------------------
def fix_model_description(xml: bytes, core_class, description: str) -> bytes:
    """Rewrite pythonfmu's modelDescription.xml for ``core_class`` (see module doc)."""
    root = ET.fromstring(xml)
    root.set("guid", "{" + str(uuid.uuid4()) + "}")
    root.set("generationTool", GENERATION_TOOL)
    root.set("description", description)
    root.set("variableNamingConvention", "structured")
    cs = root.find("CoSimulation")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    for tag in ("UnitDefinitions", "DefaultExperiment", "ModelStructure"):
        for el in root.findall(tag):
            root.remove(el)
    root.insert(list(root).index(cs) + 1, unit_definitions(core_class.PORTS))
    mv = root.find("ModelVariables")
    root.insert(list(root).index(mv), ET.Element("DefaultExperiment", DEFAULT_EXPERIMENT))

    scalars = {}
    for p in core_class.PORTS:
        for i, (n, s) in enumerate(zip(p.scalar_names(), p.scalar_starts())):
            scalars[n] = (p, s, i)
    outputs = []
    for index, sv in enumerate(mv.findall("ScalarVariable"), start=1):
        if sv.get("name") in ADAPTER_VARIABLES:
            if (sv.get("causality"), sv.get("variability")) != ADAPTER_VARIABLES[sv.get("name")]:
                raise ValueError(f"{sv.get('name')}: must be {ADAPTER_VARIABLES[sv.get('name')]}, is {dict(sv.attrib)}")
            continue
        p, start, i = scalars[sv.get("name")]
        if sv.get("causality") != p.causality:
            raise ValueError(f"{sv.get('name')}: causality {sv.get('causality')} != port {p.causality}")
        sv.set("variability", variability(p))
        if p.type == "Enumeration":
            choice_variable(sv, p)
            continue
        typ = sv.find(p.type)
        if p.type == "Real":
            typ.set("unit", p.unit)
            typ.set("displayUnit", p.display_unit or p.unit)
            if typ.get("start") is not None:
                typ.set("start", repr(float(start)))
            if p.nominal is not None:
                typ.set("nominal", repr(float(p.nominal)))
        if p.type in ("Real", "Integer"):  # FMI 2.0 §2.2.7: min/max of Real and Integer variables
            for attr, bound in zip(("min", "max"), p.bounds(i)):
                if bound is not None:
                    typ.set(attr, repr(float(bound)) if p.type == "Real" else str(int(bound)))
        if p.causality == "output":
            outputs.append(index)
    ms = ET.SubElement(root, "ModelStructure")
    if outputs:
        out_el = ET.SubElement(ms, "Outputs")
        init_el = ET.SubElement(ms, "InitialUnknowns")
        for i in outputs:
            # outputs change only in doStep / exitInitializationMode: no direct feedthrough
            ET.SubElement(out_el, "Unknown", index=str(i), dependencies="")
            ET.SubElement(init_el, "Unknown", index=str(i))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
