"""Tune the fuzzy EKF's Q, R (per axis) and e_scale on the pitch_sin experiment, reproducibly.

Procedure (printed as tables):
1. Seed pair A = (gyro 11, platform 10), not one the tests use: R = 1e-5 rad² fixed, Q = ratio·R for
   every axis, ratio over a grid; the RMS error against the truth (from the rise of ``running`` + 5 s)
   per axis. With F = I and H = I the axes are independent (up to E(x)), and the steady gain depends
   on Q/R only, so each axis takes the ratio with its smallest RMS.
2. e_scale over a grid at the chosen Q (seed pair A).
3. The chosen values on check seed pairs (the tests' three and one more): EKF, FK-only and
   gyro-only RMS per axis.

    python benchmarks/tune_ekf.py
"""
from __future__ import annotations

import functools
import math

import numpy as np

from gyroalign import experiments, scoring
from gyroalign.cosim import chain

EXPERIMENT = "pitch_sin"
TUNE = (11, 10)
CHECK = ((1, 0), (2, 1), (3, 2), (4, 3))
R = 1e-5
RATIOS = (0.003, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2, 0.5)
E_SCALES_DEG = (0.1, 0.3, 1.0, 3.0)
SKIP = 5.0  # s after the rise: the start-up transient


@functools.cache
def base(seeds) -> np.ndarray:
    """One chain run of the experiment per seed pair; the EKF settings are re-stepped on it."""
    return chain.run_chain(experiments.with_seeds(EXPERIMENT, seeds), experiments.get(EXPERIMENT).stop_time)


def rms(seeds, ekf: dict, fields=("fuzzy_ekf.att_est",)) -> list[np.ndarray]:
    r = chain.rerun(base(seeds), experiments.with_seeds(EXPERIMENT, seeds, {"fuzzy_ekf": ekf}), ("fuzzy_ekf",))
    return [scoring.score(r, f, SKIP).rms for f in fields]


def fmt(v) -> str:
    return " ".join(f"{x:7.4f}" for x in v)


def main() -> None:
    print(f"1. Q/R grid on seed pair {TUNE} (R = {R:g} rad²); RMS error roll pitch yaw (°)")
    table = np.array([rms(TUNE, {"Q": [ratio * R] * 3, "R": [R] * 3})[0] for ratio in RATIOS])
    for ratio, row in zip(RATIOS, table):
        print(f"   Q/R {ratio:6.3f}: {fmt(row)}")
    best = [RATIOS[i] for i in np.argmin(table, axis=0)]
    Q = [b * R for b in best]
    print(f"   chosen per axis: Q/R = {best} -> Q = {[float(f'{q:.3g}') for q in Q]} rad²")

    print(f"2. e_scale on seed pair {TUNE} at that Q; RMS roll pitch yaw (°)")
    for es in E_SCALES_DEG:
        row = rms(TUNE, {"Q": Q, "R": [R] * 3, "e_scale": [math.radians(es)] * 3})[0]
        print(f"   e_scale {es:4.1f}°: {fmt(row)}")

    print("3. check seed pairs with the chosen Q, R and the default e_scale: RMS roll pitch yaw (°)")
    fields = ("fuzzy_ekf.att_est", "platform.att_fk", "compensator.att_gyro")
    for seeds in CHECK:
        ekf, fk, gyro = rms(seeds, {"Q": Q, "R": [R] * 3}, fields)
        print(f"   {seeds}: EKF {fmt(ekf)} | FK {fmt(fk)} | gyro {fmt(gyro)} | EKF/FK {fmt(ekf / fk)}")


if __name__ == "__main__":
    main()
