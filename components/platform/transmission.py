"""The actuator transmissions after the encoders: backlash, then compliance.

Per actuator j the encoder (leg) or linear scale (slider) sits on the motor side, position q_M.
Between it and the load side q_L (what the real mechanism moves with) are:
  - backlash, a dead band of width b_j (the play operator): the driven end q_B stays put while
    |q_M − q_B| < b_j/2 and is dragged along at the edge, q_B = clip(q_B, q_M − b_j/2, q_M + b_j/2),
    with velocity v_B = q̇_M while dragged and 0 in the gap;
  - compliance, a lightly damped mode e = q_L − q_B driven by the driven end's acceleration:
        ë + 2ζ_j ω_j ė + ω_j² e = −q̈_B,
    ω_j = 2π·transmission_frequency_j. Its input is the mean acceleration over the step,
    q̈_B = (v_B,k − v_B,k−1)/dt, held (zero-order hold), and it is advanced with the exact discrete
    matrices of servo.second_order. An engagement (v_B jumping from 0 to q̇_M) is an impulse that
    rings the mode; a smooth motion gives the quasi-static deflection −q̈_B/ω_j².
The compliance has a limited travel: |e| is held at `travel` (ė = 0 there), as a coupling or bearing
bottoms out; a command step or a stroke stop reaches it, the scenarios do not (|e| ≤ 0.95 mm of the
default 2 mm). q_L = q_B + e, q̇_L = v_B + ė. Plain Python floats.
"""
from __future__ import annotations

import math

import numpy as np

from .servo import second_order


class Transmission:
    """n actuator transmissions: backlash widths (m), compliance frequencies (Hz), damping ratios and the
    compliance travel (m)."""

    def __init__(self, backlash, frequency, damping, travel: float = math.inf):
        self.half = [0.5 * float(b) for b in backlash]
        self.travel = float(travel)
        self.wn = 2.0 * math.pi * np.asarray(frequency, float)
        self.zeta = np.asarray(damping, float)
        self.dt = None

    def discretise(self, dt: float) -> None:
        """The modes' exact discrete matrices for the step dt (the state is kept)."""
        Ad, Bd = second_order(self.wn, self.zeta, -np.ones(len(self.half)), dt)
        self.mode = [tuple(a.ravel().tolist()) + tuple(b.tolist()) for a, b in zip(Ad, Bd)]
        self.dt = dt

    def reset(self, q_M) -> None:
        """At rest, the driven ends centred in their gaps, the modes at rest."""
        n = len(self.half)
        self.q_B, self.v_B = [float(v) for v in q_M], [0.0] * n
        self.e, self.e_dot = [0.0] * n, [0.0] * n

    def advance(self, q_M, v_M) -> tuple[list[float], list[float]]:
        """Load-side positions and velocities at the end of the step from the motor side's."""
        inv_dt = 1.0 / self.dt
        q_L, v_L = [], []
        for j, (qm, vm, h, (a00, a01, a10, a11, b0, b1)) in enumerate(zip(q_M, v_M, self.half, self.mode)):
            qb = self.q_B[j]
            if qb < qm - h:
                qb, vb = qm - h, vm
            elif qb > qm + h:
                qb, vb = qm + h, vm
            else:
                vb = vm if h == 0.0 else 0.0
            acc = (vb - self.v_B[j]) * inv_dt
            e, ed = self.e[j], self.e_dot[j]
            e, ed = a00 * e + a01 * ed + b0 * acc, a10 * e + a11 * ed + b1 * acc
            if not -self.travel <= e <= self.travel:
                e, ed = math.copysign(self.travel, e), 0.0
            self.q_B[j], self.v_B[j], self.e[j], self.e_dot[j] = qb, vb, e, ed
            q_L.append(qb + e)
            v_L.append(vb + ed)
        return q_L, v_L
