"""The SSP system as the master reads it: an .ssp (or an experiment's built one) → its components
(FMUs with their model descriptions and connectors) and connections, every check made before any
FMU is instantiated.

``read_system``: the .ssd by fmpy's ``read_ssd`` (XSD-validated) and each FMU's modelDescription;
every connector against its FMU variable (name, causality, type, unit). ``check_wiring``: every
connection output → input of one type and unit, each input fed at most once, every FMU input fed
or with a start value. ``parameter_values``: the SSD's parameter bindings, then the chosen .ssv
sets, then single ``component.variable`` values; an unknown name is an error that suggests the
close ones (``suggest``).
"""
from __future__ import annotations

import difflib
import io
import math
import os
import re
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import fmpy
import numpy as np
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.ssp.ssd import read_ssd, read_ssv

from gyroalign import experiments, paths, system
from gyroalign.packaging.model_description import TOOL

TYPES = ("Real", "Integer", "Boolean")  # connector types the master exchanges


class SimulationError(RuntimeError):
    """A system or a request the master cannot run; the message says what and where."""


def _unit(u):
    return u or None


@dataclass
class Connector:
    name: str
    kind: str  # input / output
    type: str
    unit: str | None
    vr: int
    start: str | None


@dataclass
class Component:
    name: str
    source: str  # the FMU's path in the .ssp
    fmu_dir: Path  # where it is unpacked
    md: object
    ports: dict  # connector name -> Connector
    bindings: list  # (name, type, value string)
    set_names: set  # names of the bound parameter sets (ours: the experiment's name)
    choices: dict = field(default_factory=dict)  # choice parameter -> item names (``choices``)
    fmu: FMU2Slave | None = None
    log: list = field(default_factory=list)  # messages the FMU logged (status > warning)
    callbacks: object = None  # the ctypes callbacks, kept alive


class StaleBuildWarning(UserWarning):
    """An .ssp given by path was built from other sources, experiments or calibrations than the
    current ones (it runs as given)."""


def resolve_scenario(scenario: str | os.PathLike) -> Path:
    """An experiment name → ./build/ssp/<name>.ssp, built or rebuilt first if it is missing or stale
    (gyroalign.packaging.build.ensure_built); a path → itself (must exist): one in ./build/ssp is rebuilt when
    stale like a name, one elsewhere runs as given, with a StaleBuildWarning if it is one of ours and
    stale."""
    from gyroalign.packaging import build

    s = str(scenario)
    if s.endswith(".ssp") or os.sep in s:
        p = Path(s)
        if not p.is_file():
            raise SimulationError(f"scenario file {s!r} does not exist")
        managed = paths.build_dir() / "ssp"
        if p.resolve().parent == managed.resolve() and p.stem in experiments.EXPERIMENTS:
            _ensure_built(build, p.stem)
        elif (reason := _stale_of_ours(build, p)) is not None:
            warnings.warn(f"{p}: {reason}; it runs as given (`gyroalign build` makes a current one)",
                          StaleBuildWarning, stacklevel=3)
        return p
    if s not in experiments.EXPERIMENTS:
        raise SimulationError(f"unknown scenario {s!r}; known: {', '.join(experiments.EXPERIMENTS)} (or an .ssp path)")
    return _ensure_built(build, s) / f"{s}.ssp"


def _ensure_built(build, experiment: str) -> Path:
    try:
        return build.ensure_built(paths.build_dir(), experiment)
    except (OSError, RuntimeError, ValueError) as e:
        raise SimulationError(f"building {paths.build_dir()} failed: {e}") from None


def _stale_of_ours(build, ssp: Path) -> str | None:
    """Why ``ssp`` is stale, for an archive that gyroalign built (None for a current one or another tool's)."""
    from gyroalign.packaging.ssp_build import read_record

    return build.stale(ssp) if read_record(ssp) is not None else None


def read_system(ssp: Path, workdir: Path) -> tuple[list[Component], list[tuple]]:
    """Components (in SSD order) and connections (src, src_conn, dst, dst_conn); each component's FMU
    read from the .ssp and unpacked into workdir/fmus/<component> (``unpack``)."""
    try:
        ssd = read_ssd(str(ssp))
    except zipfile.BadZipFile as e:
        raise SimulationError(f"{ssp}: not an SSP archive ({e})") from None
    except KeyError as e:
        raise SimulationError(f"{ssp}: {e}") from None
    except Exception as e:  # fmpy raises a bare Exception for XSD violations
        raise SimulationError(f"{ssp}: invalid system structure: {e}") from None
    instances = []
    with zipfile.ZipFile(ssp) as z:
        ssd_xml = z.read("SystemStructure.ssd")
        fmus = {comp.name: _member(z, comp.source) for comp in ssd.system.elements}
    for comp in ssd.system.elements:
        data = fmus[comp.name]
        if data is None:
            raise SimulationError(f"{ssp}: component {comp.name!r}: FMU {comp.source!r} missing")
        try:
            md = read_model_description(io.BytesIO(data))
            fmu_dir = unpack(data, workdir / "fmus" / comp.name)
        except Exception as e:  # fmpy's ValidationError, or a broken archive
            raise SimulationError(f"component {comp.name!r} ({comp.source}): {e}") from None
        mv = {v.name: v for v in md.modelVariables}
        ports = {}
        for c in comp.connectors:
            if c.name not in mv:
                raise SimulationError(f"{comp.name}.{c.name}: connector has no variable in {comp.source}")
            v = mv[c.name]
            ports[c.name] = Connector(c.name, c.kind, v.type, _unit(v.unit), v.valueReference, v.start)
        bindings = [(p.name, p.type, p.value) for b in comp.parameterBindings
                    for ps in b.parameterValues for p in ps.parameters]
        set_names = {ps.name for b in comp.parameterBindings for ps in b.parameterValues}
        instances.append(Component(comp.name, comp.source, fmu_dir, md, ports, bindings, set_names, choices(md)))
    conns = [(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections]
    _check_connector_types(ssd_xml, {i.source: i.md for i in instances})
    return instances, conns


def choices(md) -> dict[str, tuple]:
    """{variable: item names} of a gyroalign FMU's choice parameters (its core's Enumeration ports:
    FMI Integers 1..n, which may then be given by item name); {} for another tool's FMU."""
    by_model = {model: c for c, model in system.COMPONENTS.items()}
    if not (md.generationTool or "").startswith(TOOL) or md.modelName not in by_model:
        return {}
    return {p.name: p.choices for p in system.core_class(by_model[md.modelName]).PORTS if p.type == "Enumeration"}


def _member(z: zipfile.ZipFile, name: str) -> bytes | None:
    try:
        return z.read(name)
    except KeyError:
        return None


def unpack(fmu: bytes, folder: Path) -> Path:
    """The FMU (its bytes) unpacked into ``folder``: everything but the binaries of other platforms."""
    mine = (f"binaries/{fmpy.platform}/", f"binaries/{fmpy.platform_tuple}/")
    with zipfile.ZipFile(io.BytesIO(fmu)) as z:
        z.extractall(folder, [n for n in z.namelist() if not n.startswith("binaries/") or n.startswith(mine)])
    return folder


def _check_connector_types(ssd_xml: bytes, mds: dict) -> None:
    """fmpy's reader drops connector types and units: check them from the XML
    (``mds``: FMU source in the .ssp -> its model description, as read by ``read_system``)."""
    import xml.etree.ElementTree as ET

    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}
    root = ET.fromstring(ssd_xml)
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", ns):
        md = mds[comp.get("source")]
        mv = {v.name: v for v in md.modelVariables}
        for c in comp.iterfind("ssd:Connectors/ssd:Connector", ns):
            v = mv[c.get("name")]
            where = f"{comp.get('name')}.{c.get('name')}"
            if c.get("kind") != v.causality:
                raise SimulationError(f"{where}: connector kind {c.get('kind')!r}, FMU causality {v.causality!r}")
            typed = [t for t in c if t.tag.startswith("{" + ns["ssc"])]
            if typed:
                ctype = typed[0].tag.split("}")[1]
                if ctype != v.type:
                    raise SimulationError(f"{where}: connector type {ctype}, FMU variable type {v.type}")
                if _unit(typed[0].get("unit")) != _unit(v.unit):
                    raise SimulationError(f"{where}: connector unit {typed[0].get('unit')!r}, FMU unit {v.unit!r}")


def check_wiring(instances: list[Component], conns: list[tuple]) -> dict:
    """Connections output → input of equal type and unit, each input fed at
    most once, every FMU input fed or with a start value. Returns
    {(dst, dst_conn): (src, src_conn)}."""
    by_name = {i.name: i for i in instances}
    feeds = {}
    for s, sc, d, dc in conns:
        for e, c in ((s, sc), (d, dc)):
            if e not in by_name or c not in by_name[e].ports:
                raise SimulationError(f"connection {s}.{sc} -> {d}.{dc}: no connector {e}.{c}")
        ps, pd = by_name[s].ports[sc], by_name[d].ports[dc]
        if (ps.kind, pd.kind) != ("output", "input"):
            raise SimulationError(f"connection {s}.{sc} -> {d}.{dc}: {ps.kind} -> {pd.kind}, must be output -> input")
        if ps.type != pd.type:
            raise SimulationError(f"connection {s}.{sc} -> {d}.{dc}: type mismatch {ps.type} -> {pd.type}")
        if ps.unit != pd.unit:
            raise SimulationError(f"connection {s}.{sc} -> {d}.{dc}: unit mismatch {ps.unit!r} -> {pd.unit!r}")
        if (d, dc) in feeds:
            raise SimulationError(f"input {d}.{dc} is connected twice")
        feeds[(d, dc)] = (s, sc)
    for inst in instances:
        for v in inst.md.modelVariables:
            if v.causality == "input" and (inst.name, v.name) not in feeds and v.start is None:
                raise SimulationError(f"input {inst.name}.{v.name} is not connected and has no start value")
            if v.causality == "input" and v.type not in TYPES:
                raise SimulationError(f"input {inst.name}.{v.name}: type {v.type} not supported by this master")
    return feeds


def parameter_values(instances, ssv, parameters) -> dict:
    """{component: [(variable, type, value string)]}: SSD bindings, then the
    .ssv (hierarchical names), then ``parameters``; unknown names are errors."""
    by_name = {i.name: i for i in instances}
    out = {i.name: list(i.bindings) for i in instances}
    extra = []
    for path in [ssv] if isinstance(ssv, (str, os.PathLike)) else (ssv or []):
        if not Path(path).is_file():
            raise SimulationError(f"parameter file {str(path)!r} does not exist")
        try:
            ps = read_ssv(str(path))
        except Exception as e:  # fmpy names every file it validates "SystemStructure.ssd"
            why = str(e).replace("Failed to validate SystemStructure.ssd:", "").strip()
            raise SimulationError(f"{path}: not a valid SSP 1.0 parameter set (.ssv): {why}") from None
        extra += [(p.name, p.type, p.value) for p in ps.parameters]
    for name, value in (parameters or {}).items():
        extra.append((name, None, value))
    for name, typ, value in extra:
        comp, _, var = name.partition(".")
        if comp not in by_name or not var:
            raise SimulationError(f"parameter {name!r}: expected '<component>.<variable>' with component in "
                                  f"{', '.join(by_name)}")
        out[comp].append((var, typ, value))
    for comp, values in out.items():
        mv = {v.name: v for v in by_name[comp].md.modelVariables}
        for var, typ, value in values:
            if var not in mv or mv[var].causality not in ("parameter", "input"):
                settable = [f"{comp}.{n}" for n, v in mv.items() if v.causality in ("parameter", "input")]
                raise SimulationError(f"parameter {comp}.{var}: no such parameter in {Path(by_name[comp].source).name}"
                                      + suggest(f"{comp}.{var}", settable))
            items = by_name[comp].choices.get(var, ())
            if typ is not None and typ != mv[var].type and not (items and typ in BY_ITEM):
                raise SimulationError(f"parameter {comp}.{var}: given as {typ}, FMU variable is {mv[var].type}")
            convert(mv[var].type, value, f"{comp}.{var}", mv[var], items)  # every value checked before any run
    return out


def suggest(name: str, known: list[str]) -> str:
    """'; did you mean …?' with the names in ``known`` close to ``name`` (its elements ``name[i]``
    if it has any, else the closest spellings), or '' when none is close."""
    close = [k for k in known if k.startswith(name + "[")] or difflib.get_close_matches(name, known, n=5)
    return f"; did you mean {', '.join(close)}?" if close else ""


INT32 = (-2**31, 2**31 - 1)  # the range of an fmi2Integer
SHOW_LIMIT = 200  # characters of a value shown in a message
BOOLEAN_TEXT = {"true": True, "false": False, "1": True, "0": False}
BY_ITEM = ("Integer", "Enumeration", "String")  # .ssv bindings of a choice: its item number or item name


def convert(typ: str, value, where: str, var=None, items: tuple = ()):
    """``value`` as an FMU variable of type ``typ`` takes it, or SimulationError naming ``where``:
    a Real is a finite number, an Integer a whole number within int32 (never wrapped or cut), a
    Boolean true/false/1/0 (text in any case, or a bool, or 0/1); ``var`` (an fmpy ModelVariable):
    its min and max are checked too; ``items``: the item names of a choice (an Integer 1..n), which
    may then be given by number or name (its number returned)."""
    def bad(reason: str):
        text = repr(value)
        shown = text if len(text) <= SHOW_LIMIT else f"{text[:SHOW_LIMIT]}… ({len(text)} characters)"
        return SimulationError(f"parameter {where}={shown}: {reason}")

    if items:
        if isinstance(value, str) and value.strip() in items:
            return items.index(value.strip()) + 1
        try:
            return convert(typ, value, where, var)
        except SimulationError:
            raise bad("not one of " + ", ".join(f"{i} = {n}" for i, n in enumerate(items, 1))) from None
    if typ == "String":
        if not isinstance(value, str):
            raise bad("not a valid String")
        return value
    if typ == "Boolean":
        if isinstance(value, str) and value.strip().lower() in BOOLEAN_TEXT:
            return BOOLEAN_TEXT[value.strip().lower()]
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, str) and _number(value) in (0.0, 1.0):
            return bool(value)
        raise bad("not a valid Boolean (true, false, 1 or 0)")
    x = _number(value)
    if x is None or not math.isfinite(x):
        raise bad(f"not a valid {typ}" + ("" if x is None else " (not finite)"))
    lo, hi = (float(var.min) if var is not None and var.min is not None else None,
              float(var.max) if var is not None and var.max is not None else None)
    if typ == "Integer":
        if x != int(x) or isinstance(value, str) and not re.fullmatch(r"\s*[-+]?\d+\s*", value):
            raise bad("not a whole number (an Integer)")
        x = int(value) if isinstance(value, (str, int, np.integer)) else int(x)
        lo, hi = max(INT32[0], lo if lo is not None else INT32[0]), min(INT32[1], hi if hi is not None else INT32[1])
    if lo is not None and x < lo or hi is not None and x > hi:
        allowed = f"[{_show(lo, typ)}, {_show(hi, typ)}]" if lo is not None and hi is not None else \
            (f">= {_show(lo, typ)}" if lo is not None else f"<= {_show(hi, typ)}")
        raise bad(f"out of range: must be in {allowed}")
    return x


def _number(value) -> float | None:
    """``value`` (a number or its text; not a bool) as a float, or None."""
    if isinstance(value, (bool, np.bool_)):
        return None
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        return None


def _show(bound: float, typ: str) -> str:
    return str(int(bound)) if typ == "Integer" else repr(bound)
