"""Bias-augmented attitude Kalman filter (ours, beyond the thesis): Euler angles, gyro biases and an
optional shaping state for the forward kinematics' coloured error, with a model of the FK's
motion-correlated error (its lead on the truth and its growth with the motion).

State x = [a | b | c]: a = [φ θ ψ] (Z-Y-X), b = gyro biases [b_x b_y b_z], c = coloured FK error (three
first-order Gauss-Markov states, only when τ_c > 0); input u = statically compensated rate; measurement
z = FK attitude. One step, T = dt, ρ = exp(−T/τ_c):
    ω  = u − b,  a⁻ = a + T·E(a)ω,  b⁻ = b,  c⁻ = ρ·c                 x⁻ = f(x, u)
    F  = ∂f/∂x = [[I + T·∂(E(a)ω)/∂a, −T·E(a), 0], [0, I, 0], [0, 0, ρI]]
    Q  = diag(N²T + (σ_sf∘ω·T)², (K² + 2B²/τ_B)T, σ_c²(1 − ρ²))     N ARW, B bias instability, K RRW (the
                                                                      gyro's), σ_sf rate-proportional noise
    P⁻ = F P Fᵀ + Q
    h  = a⁻ + g·τ_l∘ȧ + c,  ȧ = E(a)ω                                the FK leads the truth by τ_l (the
                                                                      encoders sit before the transmissions' play)
    H  = ∂h/∂x = [I 0 I] + g·diag(τ_l/T)·(F_a − [I 0 0]),  F_a the attitude rows of F
    g  = m²/(m² + m_l²)  (1 when m_l = 0)                            the lead fades out at rest, where it
                                                                      adds only τ_l × the gyro's noise
    z_d,i = z_i(t − d_i)  (d = fk_delay; linear interpolation        the same lead taken out of the FK's
            between the FK samples either side)                       own samples instead: it carries
                                                                      neither the gyro's noise nor the
                                                                      load's ringing the FK does not see
    y  = wrap(z_d − h),  S = H P⁻ Hᵀ + R,  K = P⁻ Hᵀ S⁻¹
    x  = x⁻ + K y,  P = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ, symmetrised   (Joseph form)
R = diag(σ_r² + (σ_fk² − σ_r²)·m²/(m² + m_0²) + (σ_ω∘m_i)²): the FK's white error, σ_r at rest (there FK
is off by its geometry offset only, and any gyro weight adds angle random walk) and σ_fk in motion (the
transmissions' and the plate's ringing the encoders do not see), growing on axis i by σ_ω,i per unit of
the rate about that axis (what the lead model leaves of the transmissions' deflection, larger the faster
the axis moves); m² = |ω|² and m_i² = ω_i² low-passed over τ_m less their ARW parts ΣN²/T and N_i²/T
(the motion the gyro sees, noise removed), m_0 the threshold.
Adaptive (covariance matching, Mehra 1972 / Mohamed and Schwarz 1999), per axis i, λ = T/τ_a:
    C_i ← C_i + λ(y_i² − C_i),   R_ii = max(C_i − (H P⁻ Hᵀ)_ii, R_ii of the line above)
so R grows while the innovations are larger than the filter expects, never below the prior. A bias B
is modelled as a random walk of the same strength as the Gauss-Markov process of variance B², correlation
time τ_B, over one correlation time.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from .ekf import inv3_sym, process_jacobian, rate_matrix


class BiasKF:
    """x, P of the attitude + bias (+ shaping) filter; ``predict`` and ``update`` are one cycle."""

    def __init__(self, x0, P0, bias_P0, q_att, q_bias, fk_var, colour_var, corr_time: float, scale_error,
                 adapt_time, dt: float, cos_min: float, fk_lead, fk_var_rest, motion_threshold: float,
                 motion_time: float, rate_var, lead_threshold: float = 0.0, fk_delay=(0.0, 0.0, 0.0)):
        """Per-axis noises as arrays; τ_c = corr_time (0: no shaping state); adapt_time τ_a per axis
        (None: R fixed); fk_lead τ_l per axis; fk_var_rest σ_r², motion_threshold m_0, motion_time τ_m,
        rate_var σ_ω² per axis; lead_threshold m_l; fk_delay d per axis."""
        self.n_c = 3 if corr_time > 0 else 0
        n = 6 + self.n_c
        self.x = np.zeros(n)
        self.x[:3] = x0
        self.P = np.diag(np.r_[P0, bias_P0, colour_var if self.n_c else []]).astype(float)
        self.rho = math.exp(-dt / corr_time) if self.n_c else 0.0
        self.Q = np.diag(np.r_[q_att, q_bias, np.asarray(colour_var) * (1.0 - self.rho**2) if self.n_c else []])
        self.H0 = np.zeros((3, n))
        self.H0[:, :3] = np.eye(3)
        self.H0a = self.H0.copy()  # [I 0 0]
        if self.n_c:
            self.H0[:, 6:] = np.eye(3)
        self.F = np.eye(n)
        if self.n_c:
            self.F[6:, 6:] *= self.rho
        self.lead_T = np.asarray(fk_lead, dtype=float) / dt
        self.R0 = np.asarray(fk_var, dtype=float)
        self.R_rest = np.asarray(fk_var_rest, dtype=float)
        self.m0_2 = motion_threshold**2
        self.ml_2 = lead_threshold**2
        self.R_rate = np.asarray(rate_var, dtype=float)
        self.mu = dt / motion_time  # the motion's low pass, per step
        self.ms_i = np.zeros(3)  # low-passed ω_i² (their sum: the low-passed |ω|²)
        self.noise_ms_i = np.asarray(q_att, dtype=float) / dt**2  # their parts from the ARW: N_i²/T
        self.noise_ms = float(np.sum(self.noise_ms_i))  # Σ N²/T
        self.R = np.diag(self.R0)
        self.lam = None if adapt_time is None else dt / np.asarray(adapt_time, dtype=float)
        self.C = self.R0.copy()
        self.cos_min = cos_min
        self.scale_T = np.asarray(scale_error, dtype=float) * dt
        steps = np.asarray(fk_delay, dtype=float) / dt  # d/T = j + f: j whole steps back, then f of the next
        self.delay_j = np.floor(steps).astype(int)
        self.delay_f = steps - self.delay_j
        self.z_hist = deque(maxlen=int(self.delay_j.max()) + 2) if steps.any() else None  # newest last

    def predict(self, u, T: float) -> bool:
        """x⁻ = f(x, u), P⁻ = F P Fᵀ + Q; returns whether E(a) was limited (|θ| near 90°)."""
        x, F = self.x, self.F
        w = np.asarray(u) - x[3:6]
        E, singular = rate_matrix(x[0], x[1], self.cos_min)
        F[:3, :3] = process_jacobian(x[:3], w, T, self.cos_min)
        F[:3, 3:6] = -T * E
        self.a_dot_T = T * (E @ w)  # T·ȧ = a⁻ − a, and T·∂ȧ/∂x:
        self.da_dot_T = F[:3] - self.H0a
        x[:3] += self.a_dot_T
        self.ms_i += self.mu * (w * w - self.ms_i)
        x[6:] *= self.rho
        self.P = F @ self.P @ F.T + self.Q
        self.P[:3, :3] += np.diag((self.scale_T * w) ** 2)
        return singular

    def lead(self, m2: float) -> np.ndarray:
        """g·τ_l/T per axis at the motion m² (g = m²/(m² + m_l²), 1 when m_l = 0)."""
        return self.lead_T if self.ml_2 == 0.0 else self.lead_T * (m2 / (m2 + self.ml_2))

    def delayed(self, z, wrap) -> np.ndarray:
        """z_d = z(t − d) per axis from the FK samples so far (before the first, the first)."""
        z = np.asarray(z, dtype=float)
        if self.z_hist is None:
            return z
        if not self.z_hist:
            self.z_hist.extend([z] * self.z_hist.maxlen)
        self.z_hist.append(z)
        out = np.empty(3)
        for i, (j, f) in enumerate(zip(self.delay_j, self.delay_f)):
            a, b = self.z_hist[-1 - j][i], self.z_hist[-2 - j][i]
            out[i] = a - f * wrap(a - b)
        return out

    def update(self, z, wrap) -> np.ndarray:
        """Kalman update with the FK attitude z (delayed by d: z_d); returns the innovation
        y = wrap(z_d − h(x⁻))."""
        x, P = self.x, self.P
        z = self.delayed(z, wrap)
        m2 = max(float(np.sum(self.ms_i)) - self.noise_ms, 0.0)
        lead = self.lead(m2)
        H = self.H0 + lead[:, None] * self.da_dot_T
        y = np.array([wrap(v) for v in z - self.H0 @ x - lead * self.a_dot_T])
        HPH = H @ P @ H.T
        R = self.R_rest + (self.R0 - self.R_rest) * (m2 / (m2 + self.m0_2))
        R = R + self.R_rate * np.maximum(self.ms_i - self.noise_ms_i, 0.0)
        if self.lam is not None:
            self.C += self.lam * (y * y - self.C)
            R = np.maximum(self.C - HPH.diagonal(), R)
        self.R = np.diag(R)
        S = HPH + self.R
        K = P @ H.T @ inv3_sym(S)
        self.x = x + K @ y
        self.x[:3] = [wrap(v) for v in self.x[:3]]
        A = np.eye(len(x)) - K @ H
        P = A @ P @ A.T + K @ self.R @ K.T
        self.P = 0.5 * (P + P.T)
        return y
