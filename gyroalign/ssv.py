"""SSP parameter values: a component's {parameter: value} as FMI scalars, and one scalar as an SSV element
(shared by the generated parameter sets, gyroalign.packaging.ssp_build, and the calibrations)."""
from __future__ import annotations

from gyroalign import system
from gyroalign_components.common import ports as _ports


def value_element(p: _ports.Port, v) -> tuple[str, dict]:
    """The SSV element (tag, attributes) of one scalar value ``v`` of port ``p``."""
    if p.type == "Real":
        return "Real", {"value": repr(float(v)), **({"unit": p.unit} if p.unit not in ("", "1") else {})}
    if p.type == "Integer":
        return "Integer", {"value": str(int(v))}
    if p.type == "Boolean":
        return "Boolean", {"value": "true" if v else "false"}
    return "String", {"value": str(v)}


def scalar_parameters(component: str, values: dict) -> list[tuple[_ports.Port, str, object]]:
    """Expand {parameter: value} of one component to (port, FMI scalar name, value);
    KeyError naming an unknown parameter."""
    decl = {p.name: p for p in _ports.of(system.core_class(component).PORTS, "parameter")}
    out = []
    for name, v in values.items():
        if name not in decl:
            raise KeyError(f"{component}: unknown parameter {name!r}; known: {', '.join(decl)}")
        p = decl[name]
        flat = [v] if not p.shape else list(_ports._flatten(v))
        if len(flat) != p.size:
            raise ValueError(f"{component}.{name}={v!r}: {len(flat)} values for shape {p.shape}")
        out += [(p, n, x) for n, x in zip(p.scalar_names(), flat)]
    return out
