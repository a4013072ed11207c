"""Analogue output filter of the gyro (its bandwidth), discretised exactly.

Per axis a unit-DC-gain low-pass of order 0 (none), 1 or 2, with f_c the
``bandwidth`` (Hz) and ω_c = 2π f_c:

    order 1:  ẏ = ω_c (u − y)                       H(s) = ω_c / (s + ω_c)            (−3 dB at f_c)
    order 2:  ÿ + 2ζω_c ẏ + ω_c² y = ω_c² u          H(s) = ω_c² / (s² + 2ζω_c s + ω_c²) (f_c natural)

State x = [y] or [y, ẏ], ẋ = A x + B u, y = x[0]. With u held over the step
(zero-order hold) the exact discrete form is x_k+1 = Φ x_k + Γ u_k with
[[Φ, Γ], [0, 1]] = exp([[A, B], [0, 0]]·dt) (common/linear.py).
A tone u = a·sin(2π f t) passes with the steady-state gain H(j2πf).
"""
from __future__ import annotations

import math

import numpy as np

from ..common.linear import zoh


def lowpass_ab(order: int, bandwidth: float, damping: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of one axis's low-pass (module docstring)."""
    wc = 2.0 * math.pi * bandwidth
    if order == 1:
        return np.array([[-wc]]), np.array([[wc]])
    return np.array([[0.0, 1.0], [-wc * wc, -2.0 * damping * wc]]), np.array([[0.0], [wc * wc]])


def discretise(order: int, bandwidth, damping, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold Φ (3·order, 3·order) and Γ (3·order, 3) of the three axes' filters.

    Stacked state: x[3j + i] is state j of axis i, so x[0:3] holds the three outputs y."""
    n = 3 * order
    Phi, Gam = np.zeros((n, n)), np.zeros((n, 3))
    for i in range(3 if order else 0):
        A, B = lowpass_ab(order, float(bandwidth[i]), float(damping[i]))
        Phi_i, Gam_i = zoh(A, B, dt)
        idx = [3 * j + i for j in range(order)]
        Phi[np.ix_(idx, idx)], Gam[idx, i] = Phi_i, Gam_i[:, 0]
    return Phi, Gam


def frequency_response(order: int, bandwidth, damping, f) -> np.ndarray:
    """H(j2πf) of the three axes' filters (complex, per axis)."""
    s = 2j * math.pi * np.asarray(f, dtype=float)
    wc = 2.0 * math.pi * np.asarray(bandwidth, dtype=float)
    if order == 0:
        return np.ones_like(s)
    if order == 1:
        return wc / (s + wc)
    return wc * wc / (s * s + 2.0 * np.asarray(damping) * wc * s + wc * wc)
