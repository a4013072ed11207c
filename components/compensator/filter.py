"""Second-order low-pass filter integrated by fourth-order Runge-Kutta (thesis §3.2.2 step 3, §4.1).

Per axis: ÿ + 2ζω_n ẏ + ω_n² y = ω_n² u, as the state (y, ẏ), advanced by one classical RK4 step
of length h per sample with the input u held over the step.
"""
from __future__ import annotations

import cmath


def lowpass_rk4(y: float, v: float, u: float, wn: float, zeta: float, h: float) -> tuple[float, float]:
    """One RK4 step of ẏ = v, v̇ = ω_n²(u − y) − 2ζω_n v with u held; returns (y, v) at t + h."""
    a, b = wn * wn, 2.0 * zeta * wn
    hh = 0.5 * h
    k1y, k1v = v, a * (u - y) - b * v
    y2, v2 = y + hh * k1y, v + hh * k1v
    k2y, k2v = v2, a * (u - y2) - b * v2
    y3, v3 = y + hh * k2y, v + hh * k2v
    k3y, k3v = v3, a * (u - y3) - b * v3
    y4, v4 = y + h * k3y, v + h * k3v
    k4y, k4v = v4, a * (u - y4) - b * v4
    h6 = h / 6.0
    return y + h6 * (k1y + 2.0 * (k2y + k3y) + k4y), v + h6 * (k1v + 2.0 * (k2v + k3v) + k4v)


def rk4_stable(wn: float, zeta: float, h: float) -> bool:
    """True if one RK4 step is stable for both poles λ = ω_n(−ζ ± √(ζ²−1)): |1+z+z²/2+z³/6+z⁴/24| < 1, z = λh."""
    root = cmath.sqrt(zeta * zeta - 1.0)
    for lam in (wn * (-zeta + root), wn * (-zeta - root)):
        z = lam * h
        if abs(1.0 + z + z * z / 2.0 + z**3 / 6.0 + z**4 / 24.0) >= 1.0:
            return False
    return True
