"""Calibration parameter sets: the .ssv files ``gyroalign calibrate`` and ``gyroalign align`` write,
the experiments read and ``master.simulate(ssv=...)`` binds (hierarchical names
``<component>.<variable>[i]``, SSP 1.0 ParameterSet)."""
from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from gyroalign import paths, ssv, system
from gyroalign.files import atomic_write
from gyroalign_components.common import ports as _ports

DIR = paths.calibrations_dir()  # shipped with the package, or $GYROALIGN_CALIBRATIONS
STATIC = DIR / "static_offline.ssv"  # compensator.bias_offline: the offline static calibration
MOUNTING = DIR / "alignment_mounting.ssv"  # compensator.align_matrix = (I + M̂)⁻¹: the mounting corrected
FULL = DIR / "alignment_full.ssv"  # compensator.align_matrix = K̂⁻¹: mounting and scale factors
NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
READ: dict = {}  # path -> sha256 of the calibration files this process has read (its experiments hold them)


def _digest(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def changed_since_read() -> list[Path]:
    """The calibration files that changed (or went) since this process read them: its experiments hold
    the old values."""
    return [p for p, h in READ.items() if _digest(p) != h]


def write(path: Path, params: dict, description: str) -> Path:
    """Write {component: {parameter: value}} as one ParameterSet with hierarchical names."""
    ET.register_namespace("ssv", NS)
    root = ET.Element(f"{{{NS}}}ParameterSet", {"version": "1.0", "name": Path(path).stem,
                                                 "generationTool": "gyroalign.calibration",
                                                 "description": description})
    group = ET.SubElement(root, f"{{{NS}}}Parameters")
    for comp, values in params.items():
        for p, name, v in ssv.scalar_parameters(comp, values):
            ssv.add_parameter(group, NS, f"{comp}.{name}", p, v)
    ET.indent(root, space="  ")
    atomic_write(Path(path), '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode")
                 + "\n")
    return Path(path)


def read(path: Path) -> dict:
    """{component: {parameter: value}} of a ParameterSet ``write`` wrote (vectors and matrices in the
    port's shape). FileNotFoundError names the command that writes it."""
    path = Path(path)
    if path.is_file():
        READ[path.resolve()] = _digest(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing; `python -m gyroalign calibrate` writes {STATIC.name}, "
                                f"`python -m gyroalign align` writes {MOUNTING.name} and {FULL.name}")
    flat: dict = {}
    for par in ET.parse(path).getroot().iter(f"{{{NS}}}Parameter"):
        comp, _, scalar = par.get("name").partition(".")
        (elem,) = list(par)
        flat.setdefault(comp, {})[scalar] = (elem.tag.split("}")[1], elem.get("value"))
    out = {}
    for comp, scalars in flat.items():
        for p in _ports.of(system.core_class(comp).PORTS, "parameter"):
            names = p.scalar_names()
            if names[0] in scalars:
                values = [ssv.read_value(p, *scalars.pop(n)) for n in names]
                out.setdefault(comp, {})[p.name] = np.array(values).reshape(p.shape) if p.shape else values[0]
        if scalars:
            raise ValueError(f"{path}: unknown parameter {comp}.{next(iter(scalars))}")
    return out
