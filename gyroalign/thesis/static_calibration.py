"""Offline static compensation as the thesis does it (§3.2.1, §4.2): many rest runs, the mean rate
error of each gyro, subtracted in every later run (``compensator.static_mode = offline``).

Each rest run is one switch-on of the gyro (its own seed, so its own turn-on bias): the platform
rests at the work point for ``stop_time``; the run's rate error is the mean of the filtered rate
``compensator.rate_filt`` (no static compensation) from the rise of ``running`` to the end — the
window in which a chapter-4 run applies the static bias. The calibration is the mean over the runs:
    b_offline = (1/n) Σ_i mean_k ω_filt,i,k,
its standard error SD/√n. The runs are chains of the same cores the FMUs ship (bit for bit).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gyroalign import calibration
from gyroalign.cosim import chain
from gyroalign.scoring import start_index, vec

SEEDS = tuple(range(1001, 1021))  # 20 switch-ons; none is an evaluation seed (1-5)
STOP_TIME = 60.0  # s: as long as a chapter-4 run


@dataclass(frozen=True)
class StaticCalibration:
    """per_run (n, 3): each run's mean rate at rest (rad/s); bias = their mean; sd, se = SD, SD/√n."""

    seeds: tuple
    stop_time: float
    per_run: np.ndarray

    @property
    def bias(self) -> np.ndarray:
        return self.per_run.mean(axis=0)

    @property
    def sd(self) -> np.ndarray:
        return self.per_run.std(axis=0, ddof=1)

    @property
    def se(self) -> np.ndarray:
        return self.sd / np.sqrt(len(self.per_run))


def rest_params(seed: int) -> dict:
    """One rest run: the platform at the work point, no static compensation, gyro switched on with ``seed``."""
    return {"motion_profile": {"scenario": "static"}, "compensator": {"static_mode": "off"}, "gyro": {"seed": seed}}


def rest_mean(seed: int, stop_time: float = STOP_TIME) -> np.ndarray:
    """The mean filtered rate (rad/s) of one rest run, from the rise of ``running``."""
    r = chain.run_chain(rest_params(seed), stop_time)
    return vec(r, "compensator.rate_filt")[start_index(r) + 1:].mean(axis=0)


def calibrate(seeds=SEEDS, stop_time: float = STOP_TIME) -> StaticCalibration:
    """The offline static calibration over the rest runs ``seeds``."""
    return StaticCalibration(tuple(seeds), stop_time, np.array([rest_mean(s, stop_time) for s in seeds]))


def write(cal: StaticCalibration, path=calibration.STATIC):
    """compensator.bias_offline = the calibration's mean, as a parameter set."""
    return calibration.write(path, {"compensator": {"bias_offline": cal.bias}},
                             f"offline static calibration: mean rest rate of {len(cal.seeds)} rest runs, gyro seeds "
                             f"{cal.seeds[0]}..{cal.seeds[-1]}, {cal.stop_time:g} s each (gyroalign calibrate)")
