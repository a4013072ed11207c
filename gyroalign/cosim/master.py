"""The co-simulation master: an SSP system of FMI 2.0 co-simulation FMUs on
``fmpy.fmi2.FMU2Slave``, at a fixed communication step.

Per run (all checks before the first step):
1. read and check the system (gyroalign.cosim.ssp_system);
2. instantiate, apply the SSD's parameter bindings, then the chosen ``.ssv``
   and ``parameters`` (hierarchical names ``component.variable``), then enter
   and exit initialisation;
3. step it (gyroalign.cosim.stepping: initial exchange, then Gauss–Seidel or Jacobi);
4. return the recorded connectors as a NumPy structured array, and write them as CSV
   if asked (gyroalign.cosim.result_csv).

``System`` keeps a system read and its FMU libraries loaded for many runs; ``simulate`` is one,
on an idle ``System`` of the same .ssp (path and bytes) when this process has one (the set-up of a
loop of ``simulate`` calls is then instantiate + initialise only).
"""
from __future__ import annotations

import atexit
import contextlib
import hashlib
import math
import multiprocessing.util
import os
import shutil
import tempfile
import threading
import weakref
from pathlib import Path

import numpy as np
from fmpy import calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2StepFinishedTYPE,
)

from gyroalign import experiments, system
from gyroalign.cosim import stepping
from gyroalign.cosim.result_csv import csv_writer, write_csv
from gyroalign.cosim.ssp_system import (
    Component,
    SimulationError,
    check_wiring,
    convert,
    parameter_values,
    read_system,
    resolve_scenario,
)
from gyroalign.cosim.stepping import TIME_GRIDS

MASTERS = ("gauss-seidel", "jacobi")

_load_lock = threading.Lock()  # fmpy changes the process's working directory while it loads a library


def _load(inst: Component) -> None:
    """Load the library of ``inst``'s unpacked FMU (``inst.fmu``, not yet instantiated)."""
    md = inst.md
    with _load_lock:
        inst.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(inst.fmu_dir),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=inst.name)


def _instantiate(inst: Component, values: list, stop_time: float) -> None:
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
        x = convert(v.type, value, f"{inst.name}.{var}", v, inst.choices.get(var, ()))
        {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
         "String": fmu.setString}[v.type]([v.valueReference], [x])
    fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()


def step_count(stop_time, dt: float) -> int:
    """The steps of ``dt`` from 0 to ``stop_time``: 0, or a whole number of at least one (to 1e-9
    of the longer of the step and the run); else SimulationError naming the stop time."""
    if not (isinstance(stop_time, (int, float)) and math.isfinite(stop_time) and stop_time >= 0):
        raise SimulationError(f"stop_time={stop_time!r}: must be finite and >= 0")
    n = round(stop_time / dt)
    if stop_time > 0 and n < 1:
        raise SimulationError(f"stop_time={stop_time!r}: shorter than one step (dt={dt!r} s)")
    if abs(n * dt - stop_time) > 1e-9 * max(dt, stop_time):
        raise SimulationError(f"stop_time={stop_time!r}: not a whole number of steps of dt={dt!r} s "
                              f"(the nearest is {n * dt!r})")
    return n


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
             dt: float = system.DT, progress: bool | None = None, time_grid: str = "uniform",
             keep: bool = True) -> np.ndarray | None:
    """Co-simulate ``scenario`` (an experiment name or an .ssp path) from 0 to
    ``stop_time`` (default: the experiment's) with a fixed step ``dt``.

    Returns a structured array: ``time`` and ``<component>.<connector>`` for
    every connector (or the names in ``record``), one row per communication
    point, the first at t = 0 after the initial exchange. ``output``: also
    write it as CSV (``name [unit]`` header), atomically; with ``keep=False`` the rows are streamed
    into it as they are computed, a chunk of 1 % of the run held at a time (memory independent of
    the run's length), and None is returned. ``time_grid``: see
    ``stepping.communication_points`` (``ns`` reproduces OSP libcosim's step times).
    One run of a ``System``: an idle one of the same .ssp (path and bytes) that an earlier call left
    loaded (up to IDLE_MAX, closed at exit or by ``close_idle``), else a new one. A run that failed
    after its FMUs were instantiated closes its System (an FMU may be left in error), one refused
    before puts it back.
    """
    _check_options(master, dt, time_grid)
    s = _checkout(scenario)
    try:
        result = s.simulate(stop_time, master, output, record, ssv, parameters, dt, progress, time_grid, keep)
    except SimulationError:  # refused before instantiation: s is intact
        _checkin(s) if not s.ran else s.close()
        raise
    except BaseException:
        s.close()
        raise
    _checkin(s)
    return result


IDLE_MAX = 4  # systems kept loaded for module-level simulate() calls (the most recently used)
_idle: list = []
_idle_lock = threading.Lock()


def _checkout(scenario) -> System:
    """An idle System of ``scenario``'s .ssp (same path and bytes), taken out of the pool, else a new one."""
    ssp = resolve_scenario(scenario)
    key = _key(ssp)
    with _idle_lock:
        for s in reversed(_idle):
            if s.key == key:
                _idle.remove(s)
                return s
    return System(ssp, key=key)


def _checkin(s: System) -> None:
    """Put ``s`` back as the most recently used; close the least recently used beyond IDLE_MAX."""
    _close_idle_at_exit()
    with _idle_lock:
        _idle.append(s)
    _trim(IDLE_MAX)


def _trim(keep: int) -> None:
    """Close the least recently used idle systems beyond the newest ``keep`` (outside the lock)."""
    with _idle_lock:
        extra = _idle[:max(len(_idle) - keep, 0)]
        del _idle[:len(extra)]
    for e in extra:
        e.close()


def close_idle() -> None:
    """Close the systems kept for module-level ``simulate`` (done at process exit)."""
    _trim(0)


_exit_registered = [None]  # the process that registered close_idle for its exit


def _close_idle_at_exit() -> None:
    """Once per process: close_idle at its exit, before the systems' own finalizers (atexit runs the
    last registered first), and in a multiprocessing worker, which leaves by os._exit."""
    if _exit_registered[0] != os.getpid():
        _exit_registered[0] = os.getpid()
        atexit.register(close_idle)
        multiprocessing.util.Finalize(None, close_idle, exitpriority=10)


def _forget_idle_in_child() -> None:
    """A forked child neither uses nor closes its parent's systems (their files are the parent's)."""
    global _idle_lock
    _idle_lock = threading.Lock()
    _idle.clear()


os.register_at_fork(after_in_child=_forget_idle_in_child)


def _key(ssp: Path) -> tuple:
    """What identifies a system: its .ssp's absolute path and the sha256 of its bytes."""
    return str(ssp.resolve()), hashlib.sha256(ssp.read_bytes()).hexdigest()


def _remove(folder: str, owner: int) -> None:
    """Delete ``folder``, only in the process that made it (not in a forked child)."""
    if os.getpid() == owner:
        shutil.rmtree(folder, ignore_errors=True)


class System:
    """An SSP system read, checked and unpacked once, its FMU libraries loaded; ``simulate``
    co-simulates it any number of times, each run on freshly instantiated FMUs (what the module's
    ``simulate`` does per call). ``close()`` (or ``with``) frees the libraries and the files."""

    def __init__(self, scenario: str | os.PathLike = experiments.DEFAULT, key: tuple | None = None):
        """``key``: the .ssp's ``_key``, if the caller has just computed it."""
        self.ssp = resolve_scenario(scenario)
        self.key = key or _key(self.ssp)
        work = tempfile.mkdtemp(prefix="gyroalign-")
        self._remove = weakref.finalize(self, _remove, work, os.getpid())  # at close, collection or exit
        self.instances = []
        self.ran = False  # whether the last run instantiated the FMUs
        try:
            instances, conns = read_system(self.ssp, Path(work))
            self.feeds = check_wiring(instances, conns)
            for inst in instances:
                _load(inst)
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
        self._remove()

    @property
    def guids(self) -> dict:
        """component -> its FMU's GUID."""
        return {i.name: i.md.guid for i in self.instances}

    def connector_names(self) -> list[str]:
        """Every name ``simulate(record=…)`` accepts: ``component.connector``."""
        return [f"{i.name}.{n}" for i in self.instances for n in i.ports]

    def parameter_names(self) -> list[str]:
        """Every name ``simulate(parameters=…)`` accepts: ``component.variable`` (parameters and inputs)."""
        return [f"{i.name}.{v.name}" for i in self.instances for v in i.md.modelVariables
                if v.causality in ("parameter", "input")]

    def simulate(self, stop_time: float | None = None, master: str = "gauss-seidel",
                 output: str | os.PathLike | None = None, record: list[str] | None = None, ssv=None,
                 parameters: dict | None = None, dt: float = system.DT, progress: bool | None = None,
                 time_grid: str = "uniform", keep: bool = True) -> np.ndarray | None:
        """One co-simulation run: the arguments and the result of the module's ``simulate``."""
        _check_options(master, dt, time_grid)
        self.ran = False  # set when the FMUs are instantiated
        if not keep and output is None:
            raise SimulationError("keep=False streams the run into output: give output")
        if output is not None and not Path(output).parent.is_dir():
            raise SimulationError(f"output folder {str(Path(output).parent)!r} does not exist")
        instances = self.instances
        values = parameter_values(instances, ssv, parameters)
        if stop_time is None:
            known = sorted({n for i in instances for n in i.set_names if n in experiments.EXPERIMENTS})
            if not known:
                raise SimulationError(f"{self.ssp}: not a known experiment; give stop_time")
            stop_time = experiments.get(known[0]).stop_time
        step_count(stop_time, dt)
        plan = record_plan(instances, self.feeds, record)
        if keep:
            _check_memory(step_count(stop_time, dt) + 1, len(plan["fields"]), stop_time)
        with contextlib.ExitStack() as files:
            sink = None if keep else files.enter_context(csv_writer(output, plan["fields"], plan["units"]))
            result = self._run(instances, values, stop_time, plan, dt, master, progress, time_grid, sink)
        if keep and output is not None:
            write_csv(result, plan["units"], output)
        return result

    def _run(self, instances, values, stop_time, plan, dt, master, progress, time_grid, sink):
        """Instantiate, initialise and step every instance; free them whatever happens."""
        self.ran = True
        try:
            for inst in instances:
                try:
                    _instantiate(inst, values[inst.name], stop_time)
                except Exception as e:  # fmpy's FMICallException: the FMU logged why
                    raise SimulationError(" ".join([f"{inst.name}: initialisation failed: {e}", *inst.log])) from None
            return stepping.run(instances, plan, step_count(stop_time, dt), dt, master,
                                progress, time_grid, sink=sink)
        finally:
            for inst in instances:
                if inst.fmu.component is not None:
                    try:
                        inst.fmu.terminate()
                    except Exception:
                        pass
                    inst.fmu.fmi2FreeInstance(inst.fmu.component)
                    inst.fmu.component = None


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
                              f"{have / 2**30:.3g} GiB; record fewer signals (record=…), stream them to a "
                              "file (output=…, keep=False) or run shorter pieces")


def record_plan(instances: list[Component], feeds: dict, record) -> dict:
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
