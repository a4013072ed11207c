"""Bias-augmented attitude Kalman filter (ours, beyond the thesis): Euler angles, gyro biases and an
optional shaping state for the forward kinematics' coloured error.

State x = [a | b | c]: a = [φ θ ψ] (Z-Y-X), b = gyro biases [b_x b_y b_z], c = coloured FK error
(three first-order Gauss-Markov states, only when τ_c > 0); input u = statically compensated rate;
measurement z = FK attitude. One step, T = dt, ρ = exp(−T/τ_c):
    a⁻ = a + T·E(a)(u − b),  b⁻ = b,  c⁻ = ρ·c                      x⁻ = f(x, u)
    F  = [[I + T·∂(E(a)(u − b))/∂a, −T·E(a), 0], [0, I, 0], [0, 0, ρI]]
    Q  = diag(N²·T + (s∘(u − b)·T)², (K² + 2B²/τ_B)·T, σ_c²(1 − ρ²))   N ARW, B bias instability,
                                                                       K RRW (the gyro's parameters),
                                                                       s scale-factor uncertainty
    P⁻ = F P Fᵀ + Q
    H  = [I 0 I],  y = wrap(z − H x⁻),  S = H P⁻ Hᵀ + R,  K = P⁻ Hᵀ S⁻¹
    x  = x⁻ + K y,  P = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ, symmetrised   (Joseph form)
R = diag(σ_fk²), the FK's white error. Adaptive (covariance matching, Mehra 1972 / Mohamed and
Schwarz 1999), per axis i, λ = T/τ_a:
    C_i ← C_i + λ(y_i² − C_i),   R_ii = max(C_i − (H P⁻ Hᵀ)_ii, σ_fk,i²)
so R grows while the innovations are larger than the filter expects (the FK's motion-correlated
error), never below the prior. A bias B is modelled as a random walk of the same strength as the
Gauss-Markov process of variance B², correlation time τ_B, over one correlation time.
"""
from __future__ import annotations

import math

import numpy as np

from .ekf import inv3_sym, process_jacobian, rate_matrix


class BiasKF:
    """x, P of the attitude + bias (+ shaping) filter; ``step`` is one predict/update cycle."""

    def __init__(self, x0, P0, bias_P0, q_att, q_bias, fk_var, colour_var, corr_time: float, scale_error,
                 adapt_time, dt: float, cos_min: float):
        """Per-axis noises as arrays; τ_c = corr_time (0: no shaping state); adapt_time τ_a per axis
        (None: R fixed)."""
        self.n_c = 3 if corr_time > 0 else 0
        n = 6 + self.n_c
        self.x = np.zeros(n)
        self.x[:3] = x0
        self.P = np.diag(np.r_[P0, bias_P0, colour_var if self.n_c else []]).astype(float)
        self.rho = math.exp(-dt / corr_time) if self.n_c else 0.0
        self.Q = np.diag(np.r_[q_att, q_bias, np.asarray(colour_var) * (1.0 - self.rho**2) if self.n_c else []])
        self.H = np.zeros((3, n))
        self.H[:, :3] = np.eye(3)
        if self.n_c:
            self.H[:, 6:] = np.eye(3)
        self.R0 = np.asarray(fk_var, dtype=float)
        self.R = np.diag(self.R0)
        self.lam = None if adapt_time is None else dt / np.asarray(adapt_time, dtype=float)
        self.C = self.R0.copy()
        self.cos_min = cos_min
        self.scale_T = np.asarray(scale_error, dtype=float) * dt

    def predict(self, u, T: float) -> bool:
        """x⁻ = f(x, u), P⁻ = F P Fᵀ + Q; returns whether E(a) was limited (|θ| near 90°)."""
        x = self.x
        w = np.asarray(u) - x[3:6]
        E, singular = rate_matrix(x[0], x[1], self.cos_min)
        F = np.eye(len(x))
        F[:3, :3] = process_jacobian(x[:3], w, T, self.cos_min)
        F[:3, 3:6] = -T * E
        x[:3] += T * (E @ w)
        if self.n_c:
            F[6:, 6:] *= self.rho
            x[6:] *= self.rho
        self.P = F @ self.P @ F.T + self.Q
        self.P[:3, :3] += np.diag((self.scale_T * w) ** 2)
        return singular

    def update(self, z, wrap) -> np.ndarray:
        """Kalman update with the FK attitude z; returns the innovation y = wrap(z − H x⁻)."""
        x, P, H = self.x, self.P, self.H
        y = np.array([wrap(v) for v in z - H @ x])
        HPH = H @ P @ H.T
        if self.lam is not None:
            self.C += self.lam * (y * y - self.C)
            self.R = np.diag(np.maximum(self.C - HPH.diagonal(), self.R0))
        S = HPH + self.R
        K = P @ H.T @ inv3_sym(S)
        self.x = x + K @ y
        self.x[:3] = [wrap(v) for v in self.x[:3]]
        A = np.eye(len(x)) - K @ H
        P = A @ P @ A.T + K @ self.R @ K.T
        self.P = 0.5 * (P + P.T)
        return y
