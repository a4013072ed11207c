"""The SSP system structure, generated from the one system declaration.

``gyroalign/system.py`` (components, wiring) and each core's ``PORTS`` (names,
types, units) → ``ssp/SystemStructure.ssd`` (SSP 1.0: typed connectors with
units, the Units section, connections, one parameter binding per component);
``gyroalign/experiments.py`` → ``ssp/<experiment>/<component>.ssv`` (one
parameter set per experiment and component, bare FMU variable names, so that
every SSP tool — OSP libcosim included — binds it at the component).

``pack`` zips ``build/ssp/<experiment>.ssp`` = that SSD + the five FMUs + the
experiment's parameter sets under ``resources/``, and a build record (``BUILD_RECORD``: the
experiment, the sha256 of the SSD and of each parameter set, each FMU's source hash) by which
``gyroalign.packaging.build.stale`` tells an archive that a build now would not make.
"""
from __future__ import annotations

import hashlib
import json
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from gyroalign import experiments, paths, ssv, system, units
from gyroalign.files import atomic_write, replacing
from gyroalign_components.common import ports as _ports

SSP_DIR = paths.components_dir().parent / "ssp"  # the generated, committed sources (a source checkout)
SSD_NAME = "SystemStructure.ssd"
SYSTEM_NAME = "gyroalign"

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
FMU_TYPE = "application/x-fmu-sharedlibrary"  # SSP 1.0's default for a component, written out: OMSimulator needs it
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)



def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def base_unit(unit: str) -> tuple[dict, float]:
    """Integer base-unit exponents and factor of a unit (the FMU build's parser)."""
    factor, dims = units.parse_unit(unit)
    if any(e.denominator != 1 for e in dims.values()):
        raise ValueError(f"unit {unit!r}: non-integer exponent, not expressible in an SSD BaseUnit")
    return {k: int(dims.get(k, 0)) for k in units.BASE}, factor


def fmu_filename(component: str) -> str:
    """File name of a component's FMU in build/fmus (model name = core class)."""
    return f"{system.COMPONENTS[component]}.fmu"


def connector_ports(component: str) -> list[_ports.Port]:
    """The ports that become SSD connectors: every input and output."""
    return [p for p in system.core_class(component).PORTS if p.causality in ("input", "output")]


def units_used() -> list[str]:
    return sorted({p.unit for c in system.COMPONENTS for p in connector_ports(c) if p.type == "Real"})


def _connector_type(parent, port: _ports.Port):
    attrs = {"unit": port.unit} if port.type == "Real" else {}
    ET.SubElement(parent, _q("ssc", port.type), attrs)


def ssd_tree() -> ET.Element:
    """The SystemStructureDescription element of the whole system."""
    root = ET.Element(
        _q("ssd", "SystemStructureDescription"),
        {"version": "1.0", "name": SYSTEM_NAME, "generationTool": "gyroalign.packaging.ssp_build",
         "description": "Gyroscope auto-alignment on a 3-leg 6-DOF motion platform (thesis fig. 2-1)"},
    )
    sysel = ET.SubElement(root, _q("ssd", "System"), {"name": SYSTEM_NAME})
    elements = ET.SubElement(sysel, _q("ssd", "Elements"))
    for comp in system.COMPONENTS:
        el = ET.SubElement(elements, _q("ssd", "Component"),
                           {"name": comp, "type": FMU_TYPE, "source": f"resources/{fmu_filename(comp)}"})
        conns = ET.SubElement(el, _q("ssd", "Connectors"))
        for p in connector_ports(comp):
            for name, desc in zip(p.scalar_names(), p.scalar_descriptions()):
                c = ET.SubElement(conns, _q("ssd", "Connector"), {"name": name, "kind": p.causality,
                                                                  "description": desc})
                _connector_type(c, p)
        binds = ET.SubElement(el, _q("ssd", "ParameterBindings"))
        ET.SubElement(binds, _q("ssd", "ParameterBinding"), {"source": f"resources/{comp}.ssv"})
    connections = ET.SubElement(sysel, _q("ssd", "Connections"))
    for c in system.scalar_connections():
        ET.SubElement(connections, _q("ssd", "Connection"),
                      {"startElement": c.src, "startConnector": c.src_name,
                       "endElement": c.dst, "endConnector": c.dst_name})
    # OpenModelica's OMSimulator runs a system only with its own master annotation (other tools ignore it)
    oms = ET.SubElement(ET.SubElement(ET.SubElement(sysel, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                                      {"type": "org.openmodelica"}), _q("oms", "Annotations"))
    ET.SubElement(ET.SubElement(oms, _q("oms", "SimulationInformation")), _q("oms", "FixedStepMaster"),
                  {"description": "oms-ma", "stepSize": repr(system.DT)})
    units = ET.SubElement(root, _q("ssd", "Units"))
    for u in units_used():
        exps, factor = base_unit(u)
        ue = ET.SubElement(units, _q("ssc", "Unit"), {"name": u})
        attrs = {k: str(v) for k, v in exps.items() if v}
        if factor != 1.0:
            attrs["factor"] = repr(factor)
        ET.SubElement(ue, _q("ssc", "BaseUnit"), attrs)
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0.0"})
    ann = ET.SubElement(ET.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                        {"type": "com.opensimulationplatform"})
    alg = ET.SubElement(ann, _q("osp", "Algorithm"))
    ET.SubElement(alg, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": repr(system.DT)})
    return root


def ssv_tree(experiment: str, component: str) -> ET.Element:
    """The parameter set of one component in one experiment (bare FMU names)."""
    exp = experiments.get(experiment)
    root = ET.Element(_q("ssv", "ParameterSet"),
                      {"version": "1.0", "name": experiment, "generationTool": "gyroalign.packaging.ssp_build",
                       "description": f"{exp.description} — {component}"})
    params = ET.SubElement(root, _q("ssv", "Parameters"))
    for p, name, v in ssv.scalar_parameters(component, exp.params.get(component, {})):
        ssv.add_parameter(params, NS["ssv"], name, p, v)
    return root


def _text(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def generated_files() -> dict[str, str]:
    """Relative path under ssp/ -> file text, for every generated file."""
    files = {SSD_NAME: _text(ssd_tree())}
    for name in experiments.EXPERIMENTS:
        for comp in system.COMPONENTS:
            files[f"{name}/{comp}.ssv"] = _text(ssv_tree(name, comp))
    return files


def write_ssp_sources(ssp_dir: Path = SSP_DIR) -> list[Path]:
    """(Re)write ssp/: the .ssd and every .ssv; returns the paths written."""
    out = []
    for rel, text in generated_files().items():
        atomic_write(Path(ssp_dir) / rel, text)
        out.append(Path(ssp_dir) / rel)
    return out


def stale_files(ssp_dir: Path = SSP_DIR) -> list[str]:
    """Files under ssp/ that differ from what the generator writes (or are missing)."""
    stale = []
    for rel, text in generated_files().items():
        p = Path(ssp_dir) / rel
        if not p.is_file() or p.read_text() != text:
            stale.append(rel)
    return stale


BUILD_RECORD = "resources/gyroalign_build.json"  # what an archive was packed from (``record``)


def record(experiment: str, members: dict[str, bytes], sources: dict[str, str | None]) -> dict:
    """The build record of an archive of ``experiment``: the sha256 of its SSD and parameter-set
    ``members`` (archive name -> bytes) and the source hash of each component's FMU (``sources``)."""
    return {"experiment": experiment, "files": {n: hashlib.sha256(b).hexdigest() for n, b in sorted(members.items())},
            "sources": dict(sorted(sources.items()))}


def system_members(experiment: str, ssp_dir: Path | None = None) -> dict[str, bytes]:
    """Archive name -> bytes of the SSD and ``experiment``'s parameter sets: read from ``ssp_dir``, or
    (None) as the generator writes them now."""
    names = {SSD_NAME: SSD_NAME, **{f"resources/{c}.ssv": f"{experiment}/{c}.ssv" for c in system.COMPONENTS}}
    if ssp_dir is not None:
        out = {n: (Path(ssp_dir) / rel).read_bytes() for n, rel in names.items()}
    else:
        files = {SSD_NAME: _text(ssd_tree()), **{f"{experiment}/{c}.ssv": _text(ssv_tree(experiment, c))
                                                  for c in system.COMPONENTS}}
        out = {n: files[rel].encode() for n, rel in names.items()}
    out[SSD_NAME] = with_stop_time(out[SSD_NAME], experiments.get(experiment).stop_time)
    return out


def with_stop_time(ssd: bytes, stop_time: float) -> bytes:
    """The SSD of one experiment's archive: its DefaultExperiment with the experiment's stop time (hosts
    such as OMSimulator's Python API need one)."""
    start = b'<ssd:DefaultExperiment startTime="0.0">'
    if ssd.count(start) != 1:
        raise ValueError(f"{SSD_NAME}: no single DefaultExperiment of the generated form to give a stop time")
    return ssd.replace(start, start[:-1] + f' stopTime="{float(stop_time)!r}">'.encode())


def read_record(ssp: Path) -> dict | None:
    """The build record of an .ssp (None for an archive without one, or not an archive)."""
    try:
        with zipfile.ZipFile(ssp) as z:
            return json.loads(z.read(BUILD_RECORD)) if BUILD_RECORD in z.namelist() else None
    except (zipfile.BadZipFile, OSError, ValueError):
        return None


def pack(fmu_dir: Path, out_dir: Path, ssp_dir: Path = SSP_DIR) -> list[Path]:
    """Zip build/ssp/<experiment>.ssp for every experiment: SystemStructure.ssd,
    resources/<Model>.fmu, resources/<component>.ssv and the build record."""
    from gyroalign.packaging.fmu_build import recorded_hash

    fmu_dir, out_dir, ssp_dir = Path(fmu_dir), Path(out_dir), Path(ssp_dir)
    for comp in system.COMPONENTS:
        if not (fmu_dir / fmu_filename(comp)).is_file():
            raise FileNotFoundError(f"{fmu_dir / fmu_filename(comp)}: FMU missing; run gyroalign build")
    sources = {comp: recorded_hash(fmu_dir / fmu_filename(comp)) for comp in system.COMPONENTS}
    written = []
    for name in experiments.EXPERIMENTS:
        target = out_dir / f"{name}.ssp"
        members = system_members(name, ssp_dir)
        with replacing(target) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr(SSD_NAME, members[SSD_NAME])
            for comp in system.COMPONENTS:
                z.write(fmu_dir / fmu_filename(comp), f"resources/{fmu_filename(comp)}")
                z.writestr(f"resources/{comp}.ssv", members[f"resources/{comp}.ssv"])
            z.writestr(BUILD_RECORD, json.dumps(record(name, members, sources), indent=1))
        written.append(target)
    return written
