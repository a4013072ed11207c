"""The stepping engine: a fixed-step co-simulation loop on the FMUs' C functions.

Steps k = 0 … n−1 from t_k to t_k + h_k (``communication_points``). Gauss–Seidel: component by
component in data-flow order, each reading its inputs from the latest outputs. Jacobi: every input
from the outputs at t_k, then every component steps. First the initial exchange: every output at
t = 0 to the inputs it feeds.

The per-step path calls fmi2SetXXX / fmi2DoStep / fmi2GetXXX of the FMU's library directly
(``Stepper``): every value buffer is a row of a preallocated history array (``Buffer``), so
fmi2GetXXX writes the outputs straight into the recorded row, a connection is one memmove per
contiguous run of connectors, and a discrete (Integer/Boolean) input buffer is set only when its
values changed (an FMU holds its inputs until they are set again).
"""
from __future__ import annotations

import ctypes

import numpy as np
from fmpy.fmi2 import FMU2Slave

from gyroalign import progress
from gyroalign.cosim import native_loop
from gyroalign.cosim.ssp_system import TYPES, Component, Connector, SimulationError, convert

TIME_GRIDS = ("uniform", "ns")
CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}
# fmi2Status fmi2{Set,Get}XXX(c, vr[], nvr, value[]) and fmi2DoStep(c, t, h, noSetPrior), called with
# plain integers for the addresses. PYFUNCTYPE keeps the GIL during the call: the pythonfmu FMUs run in
# this interpreter and would take it straight back (any other FMU just runs with it held).
ACCESS = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
DO_STEP = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
MEMMOVE = ctypes.PYFUNCTYPE(ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t)(
    ctypes.cast(ctypes.memmove, ctypes.c_void_p).value)  # ctypes.memmove without releasing the GIL


class Buffer:
    """The values of one FMU's connectors of one kind (input/output) and type, as
    rows of a history: row r holds them at communication point r (the inputs
    applied over the step to it). ``rows`` = n_steps + 1 when recorded, else 2
    (a ring: the current and the previous row). Unconnected inputs keep their start values."""

    def __init__(self, ports: list[Connector], typ: str, rows: int):
        self.type, self.names, self.rows = typ, [p.name for p in ports], rows
        self.vr = (ctypes.c_uint * len(ports))(*[p.vr for p in ports])
        self.vr_address = ctypes.addressof(self.vr)
        self.values = np.empty((rows, len(ports)), dtype=np.dtype(CTYPE[typ]))
        self.values[:] = [convert(typ, p.start or 0, p.name) for p in ports]
        self.base, self.stride = self.values.ctypes.data, self.values.strides[0]
        self.itemsize = self.values.itemsize


def buffers(inst: Component, kind: str, recorded: set, rows: int) -> dict:
    """type -> Buffer of ``inst``'s connectors of ``kind``; a full history only if one is recorded."""
    out = {}
    for typ in TYPES:
        ps = [p for p in inst.ports.values() if p.kind == kind and p.type == typ]
        if ps:
            full = any((inst.name, p.name) in recorded for p in ps)
            out[typ] = Buffer(ps, typ, rows if full else 2)
    return out


def function(fmu: FMU2Slave, name: str, prototype):
    """The FMU library's function ``name`` as a ``prototype`` (no fmpy wrapper, no argument checks)."""
    return prototype(ctypes.cast(getattr(fmu.dll, name), ctypes.c_void_p).value)


def status_error(inst: Component, what: str, t: float) -> SimulationError:
    return SimulationError(f"{inst.name}: {what} failed at t={t:.6g} s: {' '.join(inst.log)}")


def communication_points(n_steps: int, dt: float, time_grid: str) -> tuple[np.ndarray, np.ndarray]:
    """Times t_k and step sizes h_k (float64 arrays), k = 0 … n. ``uniform``: t_k = k·dt, h_k = dt
    (the monolithic chain's). ``ns``: OSP libcosim's integer-nanosecond clock,
    t_k = k·Δ/10⁹ with Δ = dt in ns, h_k = t_(k+1) − t_k (may differ from dt in the last bit)."""
    if time_grid == "uniform":
        return np.arange(n_steps + 1) * dt, np.full(n_steps, dt)
    if time_grid == "ns":
        t = np.array([(k * round(dt * 1e9)) / 1e9 for k in range(n_steps + 1)])
        return t, t[1:] - t[:-1]
    raise SimulationError(f"time_grid={time_grid!r}: expected one of {', '.join(TIME_GRIDS)}")


class Stepper:
    """One FMU instance in the loop: its buffers, its connections and direct calls into its library.
    The per-step lists hold plain numbers (addresses, strides, row counts) for the loop."""

    def __init__(self, inst: Component, rows: int, recorded: set):
        self.inst, fmu = inst, inst.fmu
        self.c = fmu.component
        self.inputs = buffers(inst, "input", recorded, rows)
        self.outputs = buffers(inst, "output", recorded, rows)
        # (function, vr address, nvr, base, stride, rows[, discrete])
        self.sets = [(function(fmu, f"fmi2Set{t}", ACCESS), b.vr_address, len(b.names), b.base, b.stride, b.rows,
                      t != "Real") for t, b in self.inputs.items()]
        self.gets = [(function(fmu, f"fmi2Get{t}", ACCESS), b.vr_address, len(b.names), b.base, b.stride, b.rows)
                     for t, b in self.outputs.items()]
        self.held = [None] * len(self.sets)  # the bytes a discrete buffer last set
        self.do_step = function(fmu, "fmi2DoStep", DO_STEP)
        self.copies = []  # (dst address, dst stride, dst rows, src address, src stride, src rows, bytes, lag)

    def where(self, conn: str) -> tuple[Buffer, int]:
        """(buffer, column) of connector ``conn``."""
        for bufs in (self.inputs, self.outputs):
            for b in bufs.values():
                if conn in b.names:
                    return b, b.names.index(conn)
        raise KeyError(conn)

    def connect(self, dst: Buffer, src: Buffer, columns: list, lag: int) -> None:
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
            MEMMOVE(dst + r % dn * ds, src + (r - lag if r else 0) % sn * ss, nbytes)
        c, held = self.c, self.held
        for i, (f, vr, n, base, stride, rows, discrete) in enumerate(self.sets):
            a = base + r % rows * stride
            if discrete:
                now = ctypes.string_at(a, stride)
                if r and now == held[i]:
                    continue
                held[i] = now
            if f(c, vr, n, a) > 1:
                raise status_error(self.inst, "fmi2Set", t)

    def step(self, t: float, h: float) -> None:
        if self.do_step(self.c, t, h, 1) > 1:
            raise status_error(self.inst, "fmi2DoStep", t)

    def fetch(self, r: int, t: float) -> None:
        """fmi2GetXXX of every output buffer, into row r."""
        c = self.c
        for f, vr, n, base, stride, rows in self.gets:
            if f(c, vr, n, base + r % rows * stride) > 1:
                raise status_error(self.inst, "fmi2Get", t)


def connect(instances, plan, rows: int, master: str) -> list[Stepper]:
    """The steppers in data-flow order, connected. Row r of an input comes from row r − lag of its
    source: Gauss–Seidel takes row r from the components before this one (already stepped), row
    r − 1 from the others; Jacobi takes row r − 1 from every component."""
    recorded = set(plan["chosen"])
    steppers = [Stepper(inst, rows, recorded) for inst in instances]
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


class PythonLoop:
    """The loop in Python (native_loop.Loop does the same in C): the same calls of the steppers; a
    failure raises at once."""

    def __init__(self, steppers):
        self.steppers = steppers

    def initial(self) -> None:
        """Initial exchange: outputs at t = 0, in data-flow order, then every input of row 0."""
        for s in self.steppers:
            s.fetch(0, 0.0)
        for s in self.steppers:
            s.exchange(0, 0.0)

    def run(self, times, hs, k0: int, k1: int, jacobi: bool) -> None:
        """Steps k0 … k1 − 1: Gauss–Seidel (each component exchanges, steps, fetches) or Jacobi."""
        steppers = self.steppers
        for k in range(k0, k1):
            t, h, r = times[k], hs[k], k + 1
            if jacobi:
                for s in steppers:
                    s.exchange(r, t)
                for s in steppers:
                    s.step(t, h)
                for s in steppers:
                    s.fetch(r, t)
            else:
                for s in steppers:
                    s.exchange(r, t)
                    s.step(t, h)
                    s.fetch(r, t)


def run(instances, plan, n_steps, dt, master, show_progress, time_grid, native: bool = True, sink=None):
    """Step ``instances`` (initialised) ``n_steps`` times in chunks of 1 % of the steps; the recorded
    connectors of ``plan`` as a structured array, or, with ``sink``, each chunk's rows passed to
    ``sink`` as they are done (the history is then a ring of one chunk: memory independent of the
    run's length) and None returned. The loop runs in C (native_loop) when it can be compiled, unless
    ``native`` is False; both give the same bits."""
    t_k, h_k = communication_points(n_steps, dt, time_grid)
    every = max(n_steps // 100, 1)
    steppers = connect(instances, plan, n_steps + 1 if sink is None else every + 1, master)
    lib = native_loop.library() if native else None
    loop = PythonLoop(steppers) if lib is None else native_loop.Loop(lib, steppers)
    bar = progress.bar(total=n_steps, desc="co-simulation", unit="step", enabled=show_progress, piped=False)
    try:
        _raise(loop.initial())
        if sink is not None:
            sink(rows(steppers, plan, t_k, 0, 1))
        for k0 in range(0, n_steps, every):
            k1 = min(k0 + every, n_steps)
            _raise(loop.run(t_k, h_k, k0, k1, master == "jacobi"))
            if sink is not None:
                sink(rows(steppers, plan, t_k, k0 + 1, k1 + 1))
            bar.update(k1 - bar.n)
    finally:
        bar.close()
    return None if sink is not None else rows(steppers, plan, t_k, 0, n_steps + 1)


def _raise(failed) -> None:
    if failed:
        function, s, t = failed
        raise status_error(s.inst, function, t)


def rows(steppers, plan, times, a: int, b: int) -> np.ndarray:
    """Rows a … b − 1 of the recorded connectors of ``plan`` (and ``time``) as a structured array."""
    out = np.empty(b - a, dtype=[(f, float) for f in plan["fields"]])
    out["time"] = times[a:b]
    by_name = {s.inst.name: s for s in steppers}
    for (comp, conn), f in zip(plan["chosen"], plan["fields"][1:]):
        buf, i = by_name[comp].where(conn)
        out[f] = buf.values[np.arange(a, b) % buf.rows, i]
    return out
