"""Co-simulation of the 60 s pitch_sin system (6000 steps, five FMUs) against the
monolithic chain, in the same process, alternating, best of ``--repeat``.

Wall time and this process's CPU time: on a shared machine the CPU time is the
steadier of the two (it leaves out the time the other processes hold the cores).

    python benchmarks/bench_cosim.py [--stop-time 60] [--repeat 3]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from gyroalign import build, chain, experiments, master


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    exp = experiments.get("pitch_sin")
    with tempfile.TemporaryDirectory() as tmp:
        ssp = build.build_system(Path(tmp)) / "pitch_sin.ssp"
        t_co, t_ch = [], []  # (wall, cpu) per run
        for _ in range(args.repeat):
            a, b = time.perf_counter(), time.process_time()
            co = master.simulate(ssp, stop_time=args.stop_time, progress=False)
            t_co.append((time.perf_counter() - a, time.process_time() - b))
            a, b = time.perf_counter(), time.process_time()
            ch = chain.run_chain(exp.params, args.stop_time)
            t_ch.append((time.perf_counter() - a, time.process_time() - b))
    n = int(round(args.stop_time / 0.01))
    same = all(np.array_equal(ch[f], co[f]) for f in ch.dtype.names)
    print(f"pitch_sin {args.stop_time:g} s, {n} steps, best of {args.repeat}")
    for what, i in (("wall", 0), ("cpu", 1)):
        best_co, best_ch = min(x[i] for x in t_co), min(x[i] for x in t_ch)
        print(f"  {what}: co-simulation (5 FMUs, Gauss-Seidel): {best_co:7.3f} s  {1e6 * best_co / n:7.1f} us/step")
        print(f"  {what}: monolithic chain                    : {best_ch:7.3f} s  {1e6 * best_ch / n:7.1f} us/step")
        print(f"  {what}: ratio co-sim / chain                : {best_co / best_ch:7.2f}   "
              f"(master + FMI overhead {1e6 * (best_co - best_ch) / n:.1f} us/step)")
    print(f"  results equal bit for bit                 : {same}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
