"""Median cost of one 10 ms step of each model core and of the whole monolithic chain.

Each core is driven by the inputs it sees in the default scenario (recorded
from one chain run), so branches and Newton iterations are realistic.
Run: python benchmarks/bench_cores.py [--seconds 20]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from gyroalign import system
from gyroalign.cosim import chain

AIMS_US = {"motion_profile": None, "platform": 100, "gyro": 20, "compensator": 30, "fuzzy_ekf": 40}
CHAIN_AIM_US = 250


def step_us(name: str, inputs: np.ndarray, dt: float) -> tuple[float, float]:
    """(median wall µs, mean CPU µs of this process) of one ``step`` of a fresh core ``name`` over ``inputs``."""
    core = system.core_class(name)()
    times = np.empty(len(inputs))
    clock = time.perf_counter
    cpu = time.process_time()
    for k, u in enumerate(inputs):
        t0 = clock()
        core.step(k * dt, dt, u)
        times[k] = clock() - t0
    return float(np.median(times) * 1e6), (time.process_time() - cpu) / len(inputs) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated time per measurement")
    args = ap.parse_args()
    dt = system.DT
    t0 = time.perf_counter()
    rec = chain.run_chain(stop_time=args.seconds, dt=dt)
    chain_us = (time.perf_counter() - t0) / (len(rec) - 1) * 1e6
    print(f"{'core':<16}{'median µs/step':>16}{'aim':>8}")
    total = 0.0
    for name in system.COMPONENTS:
        us = step_us(name, chain.chain_inputs(rec, name)[:-1], dt)[0]
        total += us
        aim = AIMS_US[name]
        print(f"{name:<16}{us:>16.1f}{('≤' + str(aim)) if aim else '':>8}")
    print(f"{'sum of cores':<16}{total:>16.1f}")
    print(f"{'whole chain':<16}{chain_us:>16.1f}{'≤' + str(CHAIN_AIM_US):>8}  (mean incl. wiring and recording)")


if __name__ == "__main__":
    main()
