"""SSP parameter values: a component's {parameter: value} as FMI scalars, and one scalar as an SSV element
(shared by the generated parameter sets, gyroalign.packaging.ssp_build, and the calibrations)."""
from __future__ import annotations

import xml.etree.ElementTree as ET

from gyroalign import system
from gyroalign_components.common import ports as _ports


def value_element(p: _ports.Port, v) -> tuple[str, dict]:
    """The SSV element (tag, attributes) of one scalar value ``v`` of port ``p`` (an Enumeration's
    choice as ssv:Integer, its item number: the binding every SSP tool takes)."""
    if p.type == "Real":
        return "Real", {"value": repr(float(v)), **({"unit": p.unit} if p.unit not in ("", "1") else {})}
    if p.type == "Enumeration":
        return "Integer", {"value": str(fmi_value(p, v))}
    if p.type == "Integer":
        return "Integer", {"value": str(int(v))}
    if p.type == "Boolean":
        return "Boolean", {"value": "true" if v else "false"}
    return "String", {"value": str(v)}


def add_parameter(parent: ET.Element, ns: str, name: str, p: _ports.Port, v) -> None:
    """Append ``<ssv:Parameter name=name>`` holding ``value_element(p, v)`` to ``parent`` (an
    Enumeration's choice named in a comment beside its item number)."""
    par = ET.SubElement(parent, f"{{{ns}}}Parameter", {"name": name})
    tag, attrs = value_element(p, v)
    ET.SubElement(par, f"{{{ns}}}{tag}", attrs)
    if p.type == "Enumeration":
        par.append(ET.Comment(f" {p.choices[fmi_value(p, v) - 1]} "))


def read_value(p: _ports.Port, tag: str, text: str):
    """The value of port ``p`` an SSV element ``tag`` with value ``text`` holds (an Enumeration's
    choice by name, from ssv:Integer, ssv:Enumeration or ssv:String); ValueError naming it."""
    if p.type == "Enumeration":
        value = int(text) if tag == "Integer" else text
        if value in p.choices or type(value) is int and 1 <= value <= len(p.choices):
            return value if type(value) is str else p.choices[value - 1]
        raise ValueError(f"{p.name}={text!r}: must be {p.range_text()}")
    return {"Real": float, "Integer": int, "Boolean": lambda s: s == "true", "String": str}[tag](text)


def fmi_value(p: _ports.Port, v):
    """One scalar value of port ``p`` as an FMI host sets it: an Enumeration's choice (a name or
    an item number) as its item number; any other value as it is."""
    if p.type != "Enumeration":
        return v
    return p.item(v) if isinstance(v, str) and v in p.choices else int(v)


def scalar_parameters(component: str, values: dict) -> list[tuple[_ports.Port, str, object]]:
    """Expand {parameter: value} of one component to (port, FMI scalar name, FMI value: an
    Enumeration's item number, ``fmi_value``); KeyError naming an unknown parameter."""
    decl = {p.name: p for p in _ports.of(system.core_class(component).PORTS, "parameter")}
    out = []
    for name, v in values.items():
        if name not in decl:
            raise KeyError(f"{component}: unknown parameter {name!r}; known: {', '.join(decl)}")
        p = decl[name]
        flat = [v] if not p.shape else list(_ports._flatten(v))
        if len(flat) != p.size:
            raise ValueError(f"{component}.{name}={v!r}: {len(flat)} values for shape {p.shape}")
        out += [(p, n, fmi_value(p, x)) for n, x in zip(p.scalar_names(), flat)]
    return out
