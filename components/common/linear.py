"""Exact discretisation of linear time-invariant systems (zero-order-hold input).

ẋ = A x + B u with u held over h gives x_{k+1} = Φ x_k + Γ u_k, where
[[Φ, Γ], [0, I]] = exp([[A, B], [0, 0]]·h) (Van Loan). Used by every filter,
servo and structural mode of the cores.
"""
from __future__ import annotations

import math

import numpy as np


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a degree-19 Taylor series (small matrices)."""
    norm = float(np.max(np.sum(np.abs(M), axis=1))) if M.size else 0.0
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    A = M / 2.0**s
    E = np.eye(len(M))
    term = np.eye(len(M))
    for k in range(1, 20):
        term = term @ A / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Γ) of ẋ = A x + B u over h with u held (zero-order hold)."""
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * h)
    return E[:n, :n], E[:n, n:]
