"""MotionProfile: the commanded pose generator.

pose(t) = work point + w((t − t_rest)/t_ramp)·m(t − t_rest) for t ≥ t_rest, the work point before;
w is the C² smooth step 10s³ − 15s⁴ + 6s⁵ (clipped to [0, 1]), so velocity and acceleration start from
zero and stay bounded; `running` is 1 from t_rest on (in every scenario, `static` included).
"""
from __future__ import annotations

import math

import numpy as np

from ..common.core import Core, ParameterError
from ..common.ports import EULER, PLATE_POSITION_MAX, PLATE_POSITION_MIN, Port
from . import scenarios as sc

SCENARIOS = ("static", "pitch_sin", "roll_sin", "yaw_sin", "heave_sin", "multisine", "csv", "cueing")
SHIPPED = {"cueing": "cueing.csv"}  # scenarios that replay a profile shipped in profiles/ (no csv_path needed)
DEG = math.pi / 180.0
EDGE = 1e-9  # s: t within this of t_rest counts as t_rest (sample times accumulate rounding)


def smooth_step(s: float) -> float:
    """w(s) = 10s³ − 15s⁴ + 6s⁵ on [0, 1] (0 below, 1 above); w = w' = w'' = 0 at 0, w = 1, w' = w'' = 0 at 1.

    s³ is numpy's power of a one-element array (its SIMD pow may differ from libm's in the last bit,
    and the reference results were recorded with it)."""
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return 1.0
    return (np.array([s]) ** 3).item() * (10.0 + s * (-15.0 + 6.0 * s))


class MotionProfile(Core):
    """Rest at the work point for t_rest, smooth start, then the scenario's motion."""

    PORTS = (
        Port("scenario", "parameter", "the motion (csv: the file csv_path; cueing: the shipped cueing profile)",
             "", "pitch_sin", type="Enumeration",
             choices=SCENARIOS),
        Port("amplitude", "parameter", "amplitude of roll_sin, pitch_sin, yaw_sin", "rad", 10.0 * DEG,
             display_unit="deg", min=0.0, max=45.0 * DEG),
        Port("heave_amplitude", "parameter", "amplitude of heave_sin", "m", 0.03, display_unit="mm", min=0.0, max=0.5),
        Port("period", "parameter", "period of the single-axis sines", "s", 3.0, min=0.02, max=3600.0),
        Port("t_rest", "parameter", "rest at the work point before motion (static-calibration window)", "s", 5.0,
             min=0.0, max=3600.0),
        Port("t_ramp", "parameter", "duration of the smooth start", "s", 3.0, min=0.01, max=600.0),
        Port("multisine_position_peak", "parameter", "multisine peak position offset (envelope)", "m",
             (0.02, 0.02, 0.02), shape=(3,), display_unit="mm", labels=("x", "y", "z"), min=0.0, max=0.5),
        Port("multisine_attitude_peak", "parameter", "multisine peak attitude offset (envelope)", "rad",
             (5.0 * DEG,) * 3, shape=(3,), display_unit="deg", labels=EULER, min=0.0, max=45.0 * DEG),
        Port("csv_path", "parameter", "recorded motion file for scenario csv (t,x,y,z,roll,pitch,yaw)", "", "",
             type="String"),
        Port("work_position", "parameter", "work point position (= platform home; above the base)", "m",
             (0.0, 0.0, 0.50), shape=(3,), display_unit="mm", labels=("x", "y", "z"),
             min=PLATE_POSITION_MIN, max=PLATE_POSITION_MAX),
        Port("work_attitude", "parameter", "work point attitude", "rad", (0.0, 0.0, 0.0), shape=(3,),
             display_unit="deg", labels=EULER, min=(-math.pi / 4, -math.pi / 4, -math.pi),
             max=(math.pi / 4, math.pi / 4, math.pi)),
        Port("seed", "parameter", "seed of the multisine phases", "", 0, type="Integer", min=0,
             max=2**31 - 1),
        Port("pos_cmd", "output", "commanded plate position", "m", (0.0, 0.0, 0.50), shape=(3,),
             display_unit="mm", labels=("x", "y", "z")),
        Port("att_cmd", "output", "commanded plate attitude", "rad", (0.0, 0.0, 0.0), shape=(3,),
             display_unit="deg", labels=EULER),
        Port("running", "output", "motion has begun (t >= t_rest)", "", False, type="Boolean"),
    )

    def _configure(self) -> None:
        p = self.p
        # ranges of single values: the ports' min/max (checked by Core)
        self.work = np.concatenate([p["work_position"], p["work_attitude"]])
        name = p["scenario"]
        if name == "csv" or name in SHIPPED:
            try:
                self.table = sc.read_pose_csv(SHIPPED.get(name, p["csv_path"]))
            except (OSError, ValueError) as e:
                raise ParameterError("csv_path", p["csv_path"], f"{e} (the file scenario csv reads)") from None
        elif name == "multisine":
            peak = np.concatenate([p["multisine_position_peak"], p["multisine_attitude_peak"]])
            self.table = sc.multisine_table(np.random.default_rng(p["seed"]), peak)

    def motion(self, tau: float) -> list[float]:
        """The scenario's offsets m(τ) [x y z φ θ ψ] for τ ≥ 0 (before the smooth start)."""
        p, name = self.p, self.p["scenario"]
        if name in sc.AXIS:
            amp = p["heave_amplitude"] if name == "heave_sin" else p["amplitude"]
            return sc.sine(tau, sc.AXIS[name], amp, p["period"])
        if name == "multisine":
            return sc.multisine(tau, self.table)
        if name == "csv" or name in SHIPPED:
            return sc.recorded(tau, self.table)
        return [0.0] * 6

    def pose_at(self, t: float) -> list[float]:
        """Commanded pose [x y z φ θ ψ] at time t."""
        tau = max(t - self.p["t_rest"], 0.0)
        w = smooth_step(tau / self.p["t_ramp"])
        return [x0 + w * m for x0, m in zip(self.work.tolist(), self.motion(tau))]

    def pose(self, t) -> np.ndarray:
        """Commanded poses at times t (array) → (k, 6)."""
        ts = np.atleast_1d(np.asarray(t, dtype=float)).tolist()
        return np.array([self.pose_at(x) for x in ts]).reshape(len(ts), 6)

    def outputs(self, t: float) -> np.ndarray:
        running = t >= self.p["t_rest"] - EDGE
        return np.array(self.pose_at(t) + [1.0 if running else 0.0])

    def reset(self) -> None:
        self.y = self.outputs(0.0)

    def step(self, t: float, dt: float, u: np.ndarray) -> np.ndarray:
        self.y = self.outputs(t + dt)
        return self.y
