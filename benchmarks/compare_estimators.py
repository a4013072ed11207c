"""The estimators of results/ compared over seeds on the monolithic chain: mean ± SD.

One chain run of pitch_sin per (gyro seed, platform seed), the compensator and the EKF re-stepped
with each estimator's parameters (chapter4.seed_table, what `python -m gyroalign figures` puts in
results/). Prints the markdown table and the wall time.

    python benchmarks/compare_estimators.py [--seeds 5] [--stop-time 60]
"""
from __future__ import annotations

import argparse
import time

from gyroalign.thesis import chapter4, figures


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=len(chapter4.SEEDS), help="seed pairs (g, g - 1), g = 1, 2, …")
    ap.add_argument("--stop-time", type=float, help="s (default: pitch_sin's)")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error(f"--seeds={args.seeds}: must be >= 1")
    seeds = tuple((g, g - 1) for g in range(1, args.seeds + 1))
    t0 = time.perf_counter()
    table = chapter4.seed_table(seeds, args.stop_time)
    print(figures.seed_md(table))
    print(f"{len(seeds)} seed pairs {seeds}: {time.perf_counter() - t0:.1f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
