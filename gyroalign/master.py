"""The co-simulation master: an SSP system of FMI 2.0 co-simulation FMUs on
``fmpy.fmi2.FMU2Slave``, at a fixed communication step.

Per run (all checks before the first step):
1. read the .ssd (fmpy's ``read_ssd``, XSD-validated) and each FMU's
   modelDescription; check every connector against its FMU variable (name,
   causality, type, unit), every connection (output → input, same type and
   unit) and that every FMU input is connected or has a start value;
2. instantiate, apply the SSD's parameter bindings, then the chosen ``.ssv``
   and ``parameters`` (hierarchical names ``component.variable``), then enter
   and exit initialisation;
3. initial exchange: every output at t = 0 to the inputs it feeds;
4. steps k = 0 … n−1 from t_k = k·dt to t_k + dt. Gauss–Seidel (default):
   component by component in data-flow order, each reading its inputs from
   the latest outputs. Jacobi: every input from the outputs at t_k, then
   every component steps.

The per-step path calls fmi2SetXXX / fmi2DoStep / fmi2GetXXX of the FMU's
library directly (``_Stepper``): every value buffer is a row of a
preallocated history array (``_Buffer``), so fmi2GetXXX writes the outputs
straight into the recorded row, a connection is one memmove per contiguous
run of connectors, and a discrete (Integer/Boolean) input buffer is set only
when its values changed (an FMU holds its inputs until they are set again).
"""
from __future__ import annotations

import csv
import ctypes
import difflib
import io
import math
import os
import sys
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2StepFinishedTYPE,
)
from fmpy.ssp.ssd import read_ssd, read_ssv

from . import experiments, paths, system
from .files import atomic_write

MASTERS = ("gauss-seidel", "jacobi")
TIME_GRIDS = ("uniform", "ns")
_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}
_TYPES = tuple(_CTYPE)
# fmi2Status fmi2{Set,Get}XXX(c, vr[], nvr, value[]) and fmi2DoStep(c, t, h, noSetPrior), called with
# plain integers for the addresses. PYFUNCTYPE keeps the GIL during the call: the pythonfmu FMUs run in
# this interpreter and would take it straight back (any other FMU just runs with it held).
_ACCESS = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
_DO_STEP = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
_MEMMOVE = ctypes.PYFUNCTYPE(ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t)(
    ctypes.cast(ctypes.memmove, ctypes.c_void_p).value)  # ctypes.memmove without releasing the GIL


class SimulationError(RuntimeError):
    """The system cannot be simulated as asked (raised before any step when it
    is a problem of the system, the scenario or the files)."""


def _unit(u):
    return u or None


@dataclass
class _Port:
    name: str
    kind: str  # input / output
    type: str
    unit: str | None
    vr: int
    start: str | None


@dataclass
class _Instance:
    name: str
    fmu_path: Path
    md: object
    ports: dict  # connector name -> _Port
    bindings: list  # (name, type, value string)
    set_names: set  # names of the bound parameter sets (ours: the experiment's name)
    fmu: FMU2Slave | None = None
    log: list = field(default_factory=list)  # messages the FMU logged (status > warning)
    callbacks: object = None  # the ctypes callbacks, kept alive


def resolve_scenario(scenario: str | os.PathLike) -> Path:
    """An experiment name → ./build/ssp/<name>.ssp (``gyroalign build`` makes it); a path → itself
    (must exist)."""
    s = str(scenario)
    if s.endswith(".ssp") or os.sep in s:
        p = Path(s)
        if not p.is_file():
            raise SimulationError(f"scenario file {s!r} does not exist")
        return p
    if s not in experiments.EXPERIMENTS:
        raise SimulationError(f"unknown scenario {s!r}; known: {', '.join(experiments.EXPERIMENTS)} (or an .ssp path)")
    p = paths.build_dir() / "ssp" / f"{s}.ssp"
    if not p.is_file():
        raise SimulationError(f"{p} does not exist: build it with `gyroalign build` (here, or give an .ssp path)")
    return p


def _read_system(ssp: Path, workdir: Path) -> tuple[list[_Instance], list[tuple]]:
    """Components (in SSD order) and connections (src, src_conn, dst, dst_conn)."""
    try:
        ssd = read_ssd(str(ssp))
    except zipfile.BadZipFile as e:
        raise SimulationError(f"{ssp}: not an SSP archive ({e})") from None
    except KeyError as e:
        raise SimulationError(f"{ssp}: {e}") from None
    except Exception as e:  # fmpy raises a bare Exception for XSD violations
        raise SimulationError(f"{ssp}: invalid system structure: {e}") from None
    with zipfile.ZipFile(ssp) as z:
        z.extractall(workdir)
    instances = []
    for comp in ssd.system.elements:
        src = workdir / comp.source
        if not src.is_file():
            raise SimulationError(f"{ssp}: component {comp.name!r}: FMU {comp.source!r} missing")
        try:
            md = read_model_description(str(src))
        except Exception as e:  # fmpy's ValidationError, or a broken archive
            raise SimulationError(f"component {comp.name!r} ({comp.source}): {e}") from None
        mv = {v.name: v for v in md.modelVariables}
        ports = {}
        for c in comp.connectors:
            if c.name not in mv:
                raise SimulationError(f"{comp.name}.{c.name}: connector has no variable in {comp.source}")
            v = mv[c.name]
            ports[c.name] = _Port(c.name, c.kind, v.type, _unit(v.unit), v.valueReference, v.start)
        bindings = [(p.name, p.type, p.value) for b in comp.parameterBindings
                    for ps in b.parameterValues for p in ps.parameters]
        set_names = {ps.name for b in comp.parameterBindings for ps in b.parameterValues}
        instances.append(_Instance(comp.name, src, md, ports, bindings, set_names))
    conns = [(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections]
    _check_connector_types(workdir, {i.fmu_path: i.md for i in instances})
    return instances, conns


def _check_connector_types(workdir: Path, mds: dict) -> None:
    """fmpy's reader drops connector types and units: check them from the XML
    (``mds``: FMU path -> its model description, as read by ``_read_system``)."""
    import xml.etree.ElementTree as ET

    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}
    root = ET.parse(workdir / "SystemStructure.ssd").getroot()
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", ns):
        md = mds[workdir / comp.get("source")]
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


def _check_wiring(instances: list[_Instance], conns: list[tuple]) -> dict:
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
            if v.causality == "input" and v.type not in _TYPES:
                raise SimulationError(f"input {inst.name}.{v.name}: type {v.type} not supported by this master")
    return feeds


def _parameter_values(instances, ssv, parameters) -> dict:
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
        except Exception as e:
            raise SimulationError(f"{path}: invalid parameter set: {e}") from None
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
        for var, typ, _value in values:
            if var not in mv or mv[var].causality not in ("parameter", "input"):
                settable = [f"{comp}.{n}" for n, v in mv.items() if v.causality in ("parameter", "input")]
                raise SimulationError(f"parameter {comp}.{var}: no such parameter in {by_name[comp].fmu_path.name}"
                                      + suggest(f"{comp}.{var}", settable))
            if typ is not None and typ != mv[var].type:
                raise SimulationError(f"parameter {comp}.{var}: given as {typ}, FMU variable is {mv[var].type}")
    return out


def suggest(name: str, known: list[str]) -> str:
    """'; did you mean …?' with the names in ``known`` close to ``name`` (its elements ``name[i]``
    if it has any, else the closest spellings), or '' when none is close."""
    close = [k for k in known if k.startswith(name + "[")] or difflib.get_close_matches(name, known, n=5)
    return f"; did you mean {', '.join(close)}?" if close else ""


def _convert(typ: str, value, where: str):
    try:
        if typ == "Real":
            return float(value)
        if typ == "Integer":
            return int(value)
        if typ == "Boolean":
            return value.lower() in ("true", "1") if isinstance(value, str) else bool(value)
        return str(value)
    except (TypeError, ValueError):
        raise SimulationError(f"parameter {where}={value!r}: not a valid {typ}") from None


class _Buffer:
    """The values of one FMU's connectors of one kind (input/output) and type, as
    rows of a history: row r holds them at communication point r (the inputs
    applied over the step to it). ``rows`` = n_steps + 1 when recorded, else 2
    (a ring: the current and the previous row). Unconnected inputs keep their start values."""

    def __init__(self, ports: list[_Port], typ: str, rows: int):
        self.type, self.names, self.rows = typ, [p.name for p in ports], rows
        self.vr = (ctypes.c_uint * len(ports))(*[p.vr for p in ports])
        self.vr_address = ctypes.addressof(self.vr)
        self.values = np.empty((rows, len(ports)), dtype=np.dtype(_CTYPE[typ]))
        self.values[:] = [_convert(typ, p.start or 0, p.name) for p in ports]
        self.base, self.stride = self.values.ctypes.data, self.values.strides[0]
        self.itemsize = self.values.itemsize


def _buffers(inst: _Instance, kind: str, recorded: set, rows: int) -> dict:
    """type -> _Buffer of ``inst``'s connectors of ``kind``; a full history only if one is recorded."""
    out = {}
    for typ in _TYPES:
        ps = [p for p in inst.ports.values() if p.kind == kind and p.type == typ]
        if ps:
            full = any((inst.name, p.name) in recorded for p in ps)
            out[typ] = _Buffer(ps, typ, rows if full else 2)
    return out


def _function(fmu: FMU2Slave, name: str, prototype):
    """The FMU library's function ``name`` as a ``prototype`` (no fmpy wrapper, no argument checks)."""
    return prototype(ctypes.cast(getattr(fmu.dll, name), ctypes.c_void_p).value)


def _load(inst: _Instance, workdir: Path) -> None:
    """Unpack ``inst``'s FMU into ``workdir`` and load its library (``inst.fmu``, not yet instantiated)."""
    md = inst.md
    unzip = workdir / "fmus" / inst.name
    extract(str(inst.fmu_path), str(unzip))
    inst.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip),
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName=inst.name)


def _instantiate(inst: _Instance, values: list, stop_time: float) -> None:
    md, fmu = inst.md, inst.fmu
    inst.log.clear()

    def logger(env, instance, status, category, message):
        if status > 1:
            inst.log.append(message.decode(errors="replace").replace("%%", "%"))  # text, escaped as a format

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.stepFinished = fmi2StepFinishedTYPE()
    inst.callbacks = cb  # keep the ctypes callbacks alive
    fmu.instantiate(callbacks=cb, loggingOn=True)
    mv = {v.name: v for v in md.modelVariables}
    for v in md.modelVariables:  # start values of the inputs
        if v.causality == "input" and v.start is not None:
            values = [(v.name, v.type, v.start)] + values
    for var, _typ, value in values:
        v = mv[var]
        x = _convert(v.type, value, f"{inst.name}.{var}")
        {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
         "String": fmu.setString}[v.type]([v.valueReference], [x])
    fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()


def _status_error(inst: _Instance, what: str, t: float) -> SimulationError:
    return SimulationError(f"{inst.name}: {what} failed at t={t:.6g} s: {' '.join(inst.log)}")


def _check_options(master: str, dt, time_grid: str) -> None:
    if time_grid not in TIME_GRIDS:
        raise SimulationError(f"time_grid={time_grid!r}: expected one of {', '.join(TIME_GRIDS)}")
    if master not in MASTERS:
        raise SimulationError(f"master={master!r}: expected one of {', '.join(MASTERS)}")
    if not (isinstance(dt, (int, float)) and dt > 0):
        raise SimulationError(f"dt={dt!r}: must be > 0")


def simulate(scenario: str | os.PathLike = experiments.DEFAULT, stop_time: float | None = None,
             master: str = "gauss-seidel", output: str | os.PathLike | None = None,
             record: list[str] | None = None, ssv=None, parameters: dict | None = None,
             dt: float = system.DT, progress: bool | None = None, time_grid: str = "uniform") -> np.ndarray:
    """Co-simulate ``scenario`` (an experiment name or an .ssp path) from 0 to
    ``stop_time`` (default: the experiment's) with a fixed step ``dt``.

    Returns a structured array: ``time`` and ``<component>.<connector>`` for
    every connector (or the names in ``record``), one row per communication
    point, the first at t = 0 after the initial exchange. ``output``: also
    write it as CSV (``name [unit]`` header), atomically. ``time_grid``: see
    ``communication_points`` (``ns`` reproduces OSP libcosim's step times).
    One run of a ``System``; for many runs of one scenario keep a ``System``.
    """
    _check_options(master, dt, time_grid)
    with System(scenario) as s:
        return s.simulate(stop_time, master, output, record, ssv, parameters, dt, progress, time_grid)


class System:
    """An SSP system read, checked and unpacked once, its FMU libraries loaded; ``simulate``
    co-simulates it any number of times, each run on freshly instantiated FMUs (what the module's
    ``simulate`` does per call). ``close()`` (or ``with``) frees the libraries and the files."""

    def __init__(self, scenario: str | os.PathLike = experiments.DEFAULT):
        self.ssp = resolve_scenario(scenario)
        self._tmp = tempfile.TemporaryDirectory(prefix="gyroalign-")
        self.instances = []
        try:
            work = Path(self._tmp.name)
            instances, conns = _read_system(self.ssp, work)
            self.feeds = _check_wiring(instances, conns)
            for inst in instances:
                _load(inst, work)
                self.instances.append(inst)
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> System:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for inst in self.instances:
            inst.fmu.freeLibrary()
        self.instances = []
        self._tmp.cleanup()

    @property
    def guids(self) -> dict:
        """component -> its FMU's GUID."""
        return {i.name: i.md.guid for i in self.instances}

    def parameter_names(self) -> list[str]:
        """Every name ``simulate(parameters=…)`` accepts: ``component.variable`` (parameters and inputs)."""
        return [f"{i.name}.{v.name}" for i in self.instances for v in i.md.modelVariables
                if v.causality in ("parameter", "input")]

    def simulate(self, stop_time: float | None = None, master: str = "gauss-seidel",
                 output: str | os.PathLike | None = None, record: list[str] | None = None, ssv=None,
                 parameters: dict | None = None, dt: float = system.DT, progress: bool | None = None,
                 time_grid: str = "uniform") -> np.ndarray:
        """One co-simulation run: the arguments and the result of the module's ``simulate``."""
        _check_options(master, dt, time_grid)
        if output is not None and not Path(output).parent.is_dir():
            raise SimulationError(f"output folder {str(Path(output).parent)!r} does not exist")
        instances = self.instances
        values = _parameter_values(instances, ssv, parameters)
        if stop_time is None:
            known = sorted({n for i in instances for n in i.set_names if n in experiments.EXPERIMENTS})
            if not known:
                raise SimulationError(f"{self.ssp}: not a known experiment; give stop_time")
            stop_time = experiments.get(known[0]).stop_time
        if not (math.isfinite(stop_time) and stop_time >= 0):
            raise SimulationError(f"stop_time={stop_time!r}: must be finite and >= 0")
        plan = _plan(instances, self.feeds, record)
        _check_memory(int(round(stop_time / dt)) + 1, len(plan["fields"]), stop_time)
        try:
            for inst in instances:
                try:
                    _instantiate(inst, values[inst.name], stop_time)
                except Exception as e:  # fmpy's FMICallException: the FMU logged why
                    raise SimulationError(f"{inst.name}: initialisation failed: {e} {' '.join(inst.log)}") from None
            result = _run(instances, plan, int(round(stop_time / dt)), dt, master,
                          sys.stdout.isatty() if progress is None else progress, time_grid)
        finally:
            for inst in instances:
                if inst.fmu.component is not None:
                    try:
                        inst.fmu.terminate()
                    except Exception:
                        pass
                    inst.fmu.fmi2FreeInstance(inst.fmu.component)
                    inst.fmu.component = None
        if output is not None:
            write_csv(result, plan["units"], output)
        return result


MEMORY_SHARE = 0.5  # a run may hold at most this share of the machine's memory in its result


def _check_memory(rows: int, fields: int, stop_time: float) -> None:
    """Refuse a run whose result (rows × fields float64, and as much again for the buffers it is
    recorded in) would not fit in MEMORY_SHARE of the physical memory, with the numbers."""
    need = 2 * rows * fields * 8
    try:
        have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return
    if need > MEMORY_SHARE * have:
        raise SimulationError(f"stop_time={stop_time!r}: {rows} rows × {fields} signals need "
                              f"{need / 2**30:.3g} GiB, more than {MEMORY_SHARE:.0%} of this machine's "
                              f"{have / 2**30:.3g} GiB; record fewer signals (record=…) or run shorter pieces")


def _plan(instances: list[_Instance], feeds: dict, record) -> dict:
    """The recorded connectors (all, or the names in ``record``), their fields and units."""
    all_names = [(i.name, n) for i in instances for n in i.ports]
    if record is None:
        chosen = all_names
    else:
        known = set(all_names)
        chosen = []
        for r in record:
            comp, _, conn = r.partition(".")
            if (comp, conn) not in known:
                raise SimulationError(f"record: no connector {r!r}")
            chosen.append((comp, conn))
    units = {"time": "s"}
    by_name = {i.name: i for i in instances}
    for comp, conn in chosen:
        units[f"{comp}.{conn}"] = by_name[comp].ports[conn].unit
    return {"feeds": feeds, "chosen": chosen, "fields": ["time"] + [f"{c}.{n}" for c, n in chosen],
            "units": units}


def communication_points(n_steps: int, dt: float, time_grid: str) -> tuple[list, list]:
    """Times t_k and step sizes h_k, k = 0 … n. ``uniform``: t_k = k·dt, h_k = dt
    (the monolithic chain's). ``ns``: OSP libcosim's integer-nanosecond clock,
    t_k = k·Δ/10⁹ with Δ = dt in ns, h_k = t_(k+1) − t_k (may differ from dt in the last bit)."""
    if time_grid == "uniform":
        return (np.arange(n_steps + 1) * dt).tolist(), [dt] * n_steps
    if time_grid == "ns":
        t = [(k * round(dt * 1e9)) / 1e9 for k in range(n_steps + 1)]
        return t, [b - a for a, b in zip(t[:-1], t[1:])]
    raise SimulationError(f"time_grid={time_grid!r}: expected one of {', '.join(TIME_GRIDS)}")


class _Stepper:
    """One FMU instance in the loop: its buffers, its connections and direct calls into its library.
    The per-step lists hold plain numbers (addresses, strides, row counts) for the loop."""

    def __init__(self, inst: _Instance, rows: int, recorded: set):
        self.inst, fmu = inst, inst.fmu
        self.c = fmu.component
        self.inputs = _buffers(inst, "input", recorded, rows)
        self.outputs = _buffers(inst, "output", recorded, rows)
        # (function, vr address, nvr, base, stride, rows[, discrete])
        self.sets = [(_function(fmu, f"fmi2Set{t}", _ACCESS), b.vr_address, len(b.names), b.base, b.stride, b.rows,
                      t != "Real") for t, b in self.inputs.items()]
        self.gets = [(_function(fmu, f"fmi2Get{t}", _ACCESS), b.vr_address, len(b.names), b.base, b.stride, b.rows)
                     for t, b in self.outputs.items()]
        self.held = [None] * len(self.sets)  # the bytes a discrete buffer last set
        self.do_step = _function(fmu, "fmi2DoStep", _DO_STEP)
        self.copies = []  # (dst address, dst stride, dst rows, src address, src stride, src rows, bytes, lag)

    def where(self, conn: str) -> tuple[_Buffer, int]:
        """(buffer, column) of connector ``conn``."""
        for bufs in (self.inputs, self.outputs):
            for b in bufs.values():
                if conn in b.names:
                    return b, b.names.index(conn)
        raise KeyError(conn)

    def connect(self, dst: _Buffer, src: _Buffer, columns: list, lag: int) -> None:
        """Feed columns [(dst column, src column)] of input buffer ``dst`` from output buffer ``src``
        (row r from row r − lag, row 0 from row 0), one memmove per run contiguous on both sides."""
        size = dst.itemsize
        runs = []  # [dst column, src column, count]
        for di, si in sorted(columns):
            if runs and runs[-1][0] + runs[-1][2] == di and runs[-1][1] + runs[-1][2] == si:
                runs[-1][2] += 1
            else:
                runs.append([di, si, 1])
        for di, si, n in runs:
            self.copies.append((dst.base + di * size, dst.stride, dst.rows, src.base + si * size, src.stride,
                                src.rows, n * size, lag))

    def exchange(self, r: int, t: float) -> None:
        """Inputs of row r from the sources' outputs, then fmi2SetXXX (a discrete buffer only
        when its bytes differ from those it last set, and at r = 0)."""
        for dst, ds, dn, src, ss, sn, nbytes, lag in self.copies:
            _MEMMOVE(dst + r % dn * ds, src + (r - lag if r else 0) % sn * ss, nbytes)
        c, held = self.c, self.held
        for i, (f, vr, n, base, stride, rows, discrete) in enumerate(self.sets):
            a = base + r % rows * stride
            if discrete:
                now = ctypes.string_at(a, stride)
                if r and now == held[i]:
                    continue
                held[i] = now
            if f(c, vr, n, a) > 1:
                raise _status_error(self.inst, "fmi2Set", t)

    def step(self, t: float, h: float) -> None:
        if self.do_step(self.c, t, h, 1) > 1:
            raise _status_error(self.inst, "fmi2DoStep", t)

    def fetch(self, r: int, t: float) -> None:
        """fmi2GetXXX of every output buffer, into row r."""
        c = self.c
        for f, vr, n, base, stride, rows in self.gets:
            if f(c, vr, n, base + r % rows * stride) > 1:
                raise _status_error(self.inst, "fmi2Get", t)


def _steppers(instances, plan, rows: int, master: str) -> list[_Stepper]:
    """The steppers in data-flow order, connected. Row r of an input comes from row r − lag of its
    source: Gauss–Seidel takes row r from the components before this one (already stepped), row
    r − 1 from the others; Jacobi takes row r − 1 from every component."""
    recorded = set(plan["chosen"])
    steppers = [_Stepper(inst, rows, recorded) for inst in instances]
    by_name = {s.inst.name: s for s in steppers}
    position = {s.inst.name: i for i, s in enumerate(steppers)}
    columns = {}  # (dst, src) -> (dst buffer, src buffer, [(dst column, src column)], lag)
    for (d, dc), (s, sc) in plan["feeds"].items():
        dst, di = by_name[d].where(dc)
        src, si = by_name[s].where(sc)
        lag = 1 if master == "jacobi" or position[s] >= position[d] else 0
        columns.setdefault((d, id(dst), id(src)), (dst, src, [], lag))[2].append((di, si))
    for (d, _, _), (dst, src, cols, lag) in columns.items():
        by_name[d].connect(dst, src, cols, lag)
    return steppers


def _run(instances, plan, n_steps, dt, master, progress, time_grid) -> np.ndarray:
    times, hs = communication_points(n_steps, dt, time_grid)
    steppers = _steppers(instances, plan, n_steps + 1, master)
    for s in steppers:  # initial exchange: outputs at t = 0, in data-flow order
        s.fetch(0, 0.0)
    for s in steppers:
        s.exchange(0, 0.0)
    bar = _Progress(n_steps) if progress else None
    for k in range(n_steps):
        t, h, r = times[k], hs[k], k + 1
        if master == "gauss-seidel":
            for s in steppers:
                s.exchange(r, t)
                s.step(t, h)
                s.fetch(r, t)
        else:
            for s in steppers:
                s.exchange(r, t)
            for s in steppers:
                s.step(t, h)
            for s in steppers:
                s.fetch(r, t)
        if bar is not None:
            bar.update(k + 1)
    if bar is not None:
        bar.close()
    out = np.empty(n_steps + 1, dtype=[(f, float) for f in plan["fields"]])
    out["time"] = times
    by_name = {s.inst.name: s for s in steppers}
    for (comp, conn), f in zip(plan["chosen"], plan["fields"][1:]):
        b, i = by_name[comp].where(conn)
        out[f] = b.values[:, i]
    return out


class _Progress:
    """A one-line progress bar on stdout (only used when it is a terminal)."""

    def __init__(self, total: int, width: int = 40):
        self.total, self.width = max(total, 1), width
        self.every = max(total // 100, 1)

    def update(self, k: int) -> None:
        if k % self.every == 0 or k == self.total:
            done = self.width * k // self.total
            sys.stdout.write(f"\r[{'#' * done}{'.' * (self.width - done)}] {100 * k // self.total:3d} %")
            sys.stdout.flush()

    def close(self) -> None:
        sys.stdout.write("\n")
        sys.stdout.flush()


def write_csv(result: np.ndarray, units: dict, path: str | os.PathLike) -> None:
    """CSV with a ``name [unit]`` header (no unit for Boolean/Integer),
    written to a temporary file in the same folder and renamed into place."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([f"{n} [{units[n]}]" if units.get(n) else n for n in result.dtype.names])
    for row in result.tolist():
        w.writerow([repr(x) for x in row])
    atomic_write(Path(path), buf.getvalue())
