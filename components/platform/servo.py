"""Linear second-order loops, discretised exactly (zero-order-hold input).

Each actuator is a position servo ẍ = ω_n²(u − x) − 2ζω_n ẋ; the structural
mode is the base-excited oscillator δ̈ + 2ζω δ̇ + ω²δ = −α. Both are
ẋ = A x + B u with state [x, ẋ] and are advanced with the exact discrete
matrices Ad = e^{Ah}, Bd = ∫₀ʰ e^{Aτ}dτ·B (the exponential of the augmented
matrix [[A, B], [0, 0]]).
"""
from __future__ import annotations

import numpy as np

from ..common.linear import zoh


def second_order(wn: np.ndarray, zeta: np.ndarray, gain: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation over h of ẍ + 2ζω_n ẋ + ω_n² x = gain·u for a bank of n loops:
    returns Ad (n, 2, 2) and Bd (n, 2)."""
    Ad, Bd = [], []
    for w, z, g in zip(wn, zeta, gain):
        Phi, Gam = zoh(np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]]), np.array([[0.0], [g]]), h)
        Ad.append(Phi)
        Bd.append(Gam[:, 0])
    return np.array(Ad), np.array(Bd)


class ServoBank:
    """n position servos sub-stepped n_sub times per step dt, with hard stops at lo/hi.

    The sub-step trajectories for a held command are precomputed, x_k = Φ_k [x_0, v_0] + Γ_k u
    (k = 1..n_sub). Since Φ_k,00 + Γ_k,0 = 1 (unit static gain), |x_k − u| ≤ a|x_0 − u| + b|v_0| + c|u| with
    a, b, c the largest |Φ_k,00|, |Φ_k,01|, |Φ_k,00 + Γ_k,0 − 1| over k; a joint whose bound stays inside the
    strokes cannot touch a stop, and only the others get the sub-step check. A step that touches a stop is
    re-run sub-step by sub-step, clipping the position and zeroing the velocity. Plain Python floats."""

    MARGIN = 1e-9  # m: covers the rounding of the bound

    def __init__(self, wn, zeta, dt: float, n_sub: int, lo, hi):
        self.dt, self.lo, self.hi = dt, [float(v) for v in lo], [float(v) for v in hi]
        Ad, Bd = second_order(wn, zeta, np.asarray(wn) ** 2, dt / n_sub)
        n = len(wn)
        Phi, Gam = np.empty((n_sub, n, 2, 2)), np.empty((n_sub, n, 2))
        P, G = np.broadcast_to(np.eye(2), (n, 2, 2)), np.zeros((n, 2))
        for k in range(n_sub):
            P, G = Ad @ P, np.einsum("nij,nj->ni", Ad, G) + Bd
            Phi[k], Gam[k] = P, G
        self.sub = [tuple(a.ravel().tolist()) + tuple(b.tolist()) for a, b in zip(Ad, Bd)]
        self.trajectory = [list(zip(Phi[:, j, 0, 0].tolist(), Phi[:, j, 0, 1].tolist(), Gam[:, j, 0].tolist()))
                           for j in range(n)]
        self.final = [tuple(Phi[-1, j].ravel().tolist()) + tuple(Gam[-1, j].tolist()) for j in range(n)]
        self.bound = [(float(np.max(np.abs(Phi[:, j, 0, 0]))), float(np.max(np.abs(Phi[:, j, 0, 1]))),
                       float(np.max(np.abs(Phi[:, j, 0, 0] + Gam[:, j, 0] - 1.0)))) for j in range(n)]

    def advance(self, x, v, u) -> tuple[list[float], list[float], bool]:
        """Positions and velocities after dt with the command u held; True if a stop was hit."""
        for j, (xj, vj, uj) in enumerate(zip(x, v, u)):
            a, b, c = self.bound[j]
            r = a * abs(xj - uj) + b * abs(vj) + c * abs(uj) + self.MARGIN
            if not (self.lo[j] <= uj - r and uj + r <= self.hi[j]):
                if any(not self.lo[j] <= p0 * xj + p1 * vj + g * uj <= self.hi[j] for p0, p1, g in self.trajectory[j]):
                    return self._substeps(x, v, u)
        out = [(p00 * xj + p01 * vj + g0 * uj, p10 * xj + p11 * vj + g1 * uj)
               for (p00, p01, p10, p11, g0, g1), xj, vj, uj in zip(self.final, x, v, u)]
        return [o[0] for o in out], [o[1] for o in out], False

    def _substeps(self, x, v, u):
        """The step sub-step by sub-step, each position clipped at its stops (velocity zeroed there)."""
        x, v = list(x), list(v)
        for _ in range(len(self.trajectory[0])):
            for j, (a00, a01, a10, a11, b0, b1) in enumerate(self.sub):
                x[j], v[j] = a00 * x[j] + a01 * v[j] + b0 * u[j], a10 * x[j] + a11 * v[j] + b1 * u[j]
                if not self.lo[j] <= x[j] <= self.hi[j]:
                    x[j], v[j] = min(max(x[j], self.lo[j]), self.hi[j]), 0.0
        return x, v, True
