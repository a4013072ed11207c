"""Per FMU: median cost of one set-inputs / doStep / get-outputs cycle through
fmpy's FMU2Slave, and through the FMU library's functions called as the
co-simulation master calls them (gyroalign.cosim.master: preallocated arrays, plain
addresses), against the bare core's ``step``; the overheads in µs.

    python benchmarks/bench_fmus.py [--fmu-dir build/fmus] [--steps 2000]

Inputs are what the component sees in the reference experiment (one monolithic chain run), with that
experiment's parameters.
"""
from __future__ import annotations

import argparse
import ctypes
import time
from pathlib import Path

import numpy as np

from gyroalign import experiments, system
from gyroalign.cosim import chain, stepping
from gyroalign.validation import validate

ROOT = Path(__file__).resolve().parent.parent


def _median_us(f, n: int) -> float:
    """Median wall time of ``f(k)`` for k = 0..n-1, in µs."""
    t = np.empty(n)
    clock = time.perf_counter
    for k in range(n):
        t0 = clock()
        f(k)
        t[k] = clock() - t0
    return float(np.median(t) * 1e6)


def _runner(fmu: Path, name: str, kw: dict) -> validate.FmuRunner:
    """An initialised instance with the reference parameters."""
    r = validate.FmuRunner(fmu)
    r.initialise(validate.scalar_params(name, kw))
    return r


def _fmpy_cycle(r: validate.FmuRunner, cls, u: np.ndarray, dt: float):
    ins, outs = r.groups(cls.input_names()), r.groups(cls.output_names())
    y = np.empty(len(cls.output_names()))

    def cycle(k):
        r.set(ins, u[k])
        r.fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        r.get(outs, y)

    return cycle


def _direct_cycle(r: validate.FmuRunner, cls, u: np.ndarray, dt: float):
    """The master's calls: fmi2SetXXX from a row of preallocated inputs, fmi2DoStep, fmi2GetXXX into a buffer."""
    fmu, c = r.fmu, r.fmu.component
    sets, gets, keep = [], [], []
    for t, vrs, pos in r.groups(cls.input_names()):
        vals = u[:, pos] > 0.5 if t == "Boolean" else u[:, pos]
        rows = np.ascontiguousarray(vals, dtype=np.dtype(stepping.CTYPE[t]))
        vr = (ctypes.c_uint * len(vrs))(*vrs)
        keep += [rows, vr]
        sets.append((stepping.function(fmu, f"fmi2Set{t}", stepping.ACCESS), ctypes.addressof(vr), len(vrs),
                     rows.ctypes.data, rows.strides[0]))
    for t, vrs, _ in r.groups(cls.output_names()):
        vr, out = (ctypes.c_uint * len(vrs))(*vrs), (stepping.CTYPE[t] * len(vrs))()
        keep += [vr, out]
        gets.append((stepping.function(fmu, f"fmi2Get{t}", stepping.ACCESS), ctypes.addressof(vr), len(vrs),
                     ctypes.addressof(out)))
    do_step = stepping.function(fmu, "fmi2DoStep", stepping.DO_STEP)

    def cycle(k):
        for f, vr, n, base, stride in sets:
            f(c, vr, n, base + k * stride)
        do_step(c, k * dt, dt, 1)
        for f, vr, n, a in gets:
            f(c, vr, n, a)

    cycle.keep = keep  # the arrays behind the addresses live as long as the cycle
    return cycle


def inputs(steps: int) -> dict:
    """component -> its input rows (steps, n_in) in the reference experiment (one chain run)."""
    rec = chain.run_chain(experiments.get(validate.REFERENCE_EXPERIMENT).params, steps * system.DT)
    return {name: chain.chain_inputs(rec, name)[:-1] for name in system.COMPONENTS}


def bench(name: str, fmu: Path, u: np.ndarray) -> tuple[float, float, float]:
    """Median µs of the core's step, the fmpy cycle and the direct cycle over the input rows ``u``."""
    cls = system.core_class(name)
    kw = validate.reference_params(name)
    dt, steps = system.DT, len(u)
    core = cls(**kw)
    out = [_median_us(lambda k: core.step(k * dt, dt, u[k]), steps)]
    for make in (_fmpy_cycle, _direct_cycle):
        r = _runner(fmu, name, kw)
        try:
            out.append(_median_us(make(r, cls, u, dt), steps))
        finally:
            r.free()
    return tuple(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmus")
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args(argv)
    print(f"{'FMU':<16}{'core step':>10}{'fmpy cycle':>12}{'overhead':>10}{'direct cycle':>14}{'overhead':>10}   (µs)")
    u = inputs(args.steps)
    for name, cls_name in system.COMPONENTS.items():
        core_us, fmpy_us, direct_us = bench(name, args.fmu_dir / f"{cls_name}.fmu", u[name])
        print(f"{cls_name:<16}{core_us:>10.1f}{fmpy_us:>12.1f}{fmpy_us - core_us:>10.1f}{direct_us:>14.1f}"
              f"{direct_us - core_us:>10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
