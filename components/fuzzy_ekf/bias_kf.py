"""Bias-augmented attitude Kalman filter (ours, beyond the thesis): Euler angles, gyro biases and an
optional resonant shaping state for the forward kinematics' coloured error (the ringing of the
transmissions and the plate that the encoders do not see), with a model of the FK's motion-correlated
error (its lead on the truth and its growth with the motion).

State x = [a | b | c | l]: a = [φ θ ψ] (Z-Y-X), b = gyro biases [b_x b_y b_z], c = coloured FK error, on
each axis i whose f_c,i = ω_c,i/2π > 0 the state of n = colour_order resonators in series (each axis at its
own frequency and width): [r₁, ṙ₁] of r̈₁ + 2ζ_c ω_c ṙ₁ + ω_c² r₁ = w, then [r₂, ṙ₂] of r̈₂ + 2ζ_c ω_c ṙ₂ +
ω_c² r₂ = 2ζ_c ω_c ṙ₁; l = ringing lines, for each (i, j) whose f_ij > 0 one resonator [r, ṙ] of width
ζ_ij at f_ij on axis i driven by the motion about body axis j; input u = statically compensated rate;
measurement z = FK attitude. One step, T = dt:
    ω  = u − b,  a⁻ = a + T·E(a)ω,  b⁻ = b,  c⁻ = Φ_c·c               x⁻ = f(x, u) (c and l: Φ_c block-diagonal)
    F  = ∂f/∂x = [[I + T·∂(E(a)ω)/∂a, −T·E(a), 0], [0, I, 0], [0, 0, Φ_c]]
    Q  = diag(N²T + (σ_sf∘ω·T)², (K² + 2B²/τ_B)T, w_m·σ_c²·Q_c,      N ARW, B bias instability, K RRW (the
              g_ij²·m_j²·Q_ij)                                        gyro's), σ_sf rate-proportional noise
    P⁻ = F P Fᵀ + Q
    h  = a⁻ + g·τ_l∘ȧ + ṙ_n/ω_c + Σ_j ṙ_ij/ω_ij,  ȧ = E(a)ω         the FK leads the truth by τ_l (the
                                                                      encoders sit before the transmissions' play)
    H  = ∂h/∂x = [I 0 C] + g·diag(τ_l/T)·(F_a − [I 0 0]),  F_a the attitude rows of F, C picks ṙ_n/ω_c,i
                                                                      and each line's ṙ_ij/ω_ij on axis i
    g  = m²/(m² + m_l²)  (1 when m_l = 0)                            the lead fades out at rest, where it
                                                                      adds only τ_l × the gyro's noise
    z_d,i = z_i(t − d_i)  (d = fk_delay; linear interpolation        the same lead taken out of the FK's
            between the FK samples either side)                       own samples instead: it carries
                                                                      neither the gyro's noise nor the
                                                                      load's ringing the FK does not see
    y  = wrap(z_d − h),  S = H P⁻ Hᵀ + R,  K = P⁻ Hᵀ S⁻¹
    x  = x⁻ + K y,  P = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ, symmetrised   (Joseph form)
The shaping state is a band-pass error, ṙ_n/ω_c, of SD σ_c (fk_colour) in steady motion: Φ_c = e^{A_c T},
and Q_c = P_c − Φ_c P_c Φ_cᵀ with P_c the stationary covariance of unit SD (resonator()), so the sampled
process keeps it. It has no power at zero frequency (the FK's slow error is the white R's), it peaks at
f_c with the width ζ_c, its skirts fall as fⁿ below f_c, and w_m = m²/(m² + m_0²) (the motion weight of R
below) switches it off at rest, where the FK does not ring; it starts at 0 at the rise.
A ringing line is a lightly damped transmission mode the motion about one axis excites (a slider's, under
yaw): the same band-pass error ṙ/ω of unit SD (Φ_ij, Q_ij of resonator(f_ij, ζ_ij)), in H on axis i, its
SD g_ij·m_j in proportion to the motion about axis j (m_j² below), so it costs nothing on the motions
that do not excite it.
R = diag(σ_r² + (σ_fk² − σ_r²)·m²/(m² + m_0²) + (σ_ω∘m_i)²): the FK's white error, σ_r at rest (there FK
is off by its geometry offset only, and any gyro weight adds angle random walk) and σ_fk in motion (the
transmissions' and the plate's ringing the encoders do not see), growing on axis i by σ_ω,i per unit of
the rate about that axis (what the lead model leaves of the transmissions' deflection, larger the faster
the axis moves); m² = |ω|² low-passed over τ_m (μ = T/τ_m) less its ARW part ΣN²/T and 4σ_m, σ_m² =
μ/(2 − μ)·Σ 2(N_i²/T)² the variance of that low pass on white noise (so the gyro's noise alone reads
as rest), m_i² = ω_i² low-passed less N_i²/T (the motion the gyro sees, noise removed), m_0 the
threshold.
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

from ..common.linear import zoh
from .ekf import inv3_sym, process_jacobian, rate_matrix


def resonator(frequency: float, damping: float, dt: float, order: int = 1) -> tuple[np.ndarray, np.ndarray,
                                                                                       np.ndarray]:
    """(Φ_c, Q_c, C) of ``order`` resonators in series over dt, the first driven by white noise w, each next
    by 2ζω times the last one's ṙ (unit gain at ω), scaled so that the band-pass output C·x = ṙ_n/ω has
    unit SD: Φ_c = e^{A T}, Q_c = P_c − Φ_c P_c Φ_cᵀ with P_c the stationary covariance (A P_c + P_c Aᵀ +
    B Bᵀ = 0, then scaled; one resonator: P_c = diag(1, ω²), var ṙ = ω²·var r and cov(r, ṙ) = 0 for any
    ζ > 0). n resonators: the amplitude falls as (f/f_c)ⁿ below f_c and (f_c/f)ⁿ above. Two at the lowest
    frequencies (0.5–0.75 Hz) give Q_c eigenvalues of −1e-13 relative, rounding: those are set to 0."""
    w, size = 2.0 * math.pi * frequency, 2 * order
    A = np.zeros((size, size))
    for k in range(0, size, 2):
        A[k:k + 2, k:k + 2] = [[0.0, 1.0], [-w * w, -2.0 * damping * w]]
        if k:
            A[k + 1, k - 1] = 2.0 * damping * w
    BB = np.zeros((size, size))
    BB[1, 1] = 1.0
    P = np.linalg.solve(np.kron(np.eye(size), A) + np.kron(A, np.eye(size)), -BB.ravel()).reshape(size, size)
    C = np.zeros(size)
    C[-1] = 1.0 / w
    P = 0.5 * (P + P.T) / (C @ P @ C)
    Phi, _ = zoh(A, np.zeros((size, 1)), dt)
    Q = P - Phi @ P @ Phi.T
    lam, V = np.linalg.eigh(Q)
    if lam[0] < 0.0:
        Q = (V * np.maximum(lam, 0.0)) @ V.T
    return Phi, Q, C


class BiasKF:
    """x, P of the attitude + bias (+ shaping) filter; ``predict`` and ``update`` are one cycle."""

    def __init__(self, x0, P0, bias_P0, q_att, q_bias, fk_var, colour_var, colour_frequency,
                 colour_damping, scale_error, adapt_time, dt: float, cos_min: float, fk_lead, fk_var_rest,
                 motion_threshold: float, motion_time: float, rate_var, lead_threshold: float = 0.0,
                 fk_delay=(0.0, 0.0, 0.0), colour_order: int = 1, ring_frequency=((0.0,) * 3,) * 3,
                 ring_damping=((0.02,) * 3,) * 3, ring_gain=((0.0,) * 3,) * 3):
        """Per-axis noises as arrays; colour_var σ_c², colour_frequency f_c (0: no shaping state on that axis)
        and colour_damping ζ_c per axis; adapt_time τ_a per axis (None: R fixed); fk_lead τ_l per axis;
        fk_var_rest σ_r², motion_threshold m_0, motion_time τ_m, rate_var σ_ω² per axis; lead_threshold m_l;
        fk_delay d per axis; colour_order resonators in series per shaped axis; ring_frequency f_ij,
        ring_damping ζ_ij, ring_gain g_ij (3×3: axis i, driving axis j; f_ij = 0: no line)."""
        shaped = [(i, f, z, v) for i, (f, z, v) in enumerate(zip(colour_frequency, colour_damping, colour_var))
                  if f > 0.0]  # (axis, f_c, ζ_c, σ_c²) of the axes with a shaping state
        m = 2 * colour_order  # states per shaped axis
        rings = [(i, j, f, ring_damping[i][j], ring_gain[i][j] ** 2) for i, row in enumerate(ring_frequency)
                 for j, f in enumerate(row) if f > 0.0]  # (axis, driving axis, f_ij, ζ_ij, g_ij²)
        self.n_c = m * len(shaped) + 2 * len(rings)  # the states after a and b: shaping, then lines
        n = 6 + self.n_c
        self.x = np.zeros(n)
        self.x[:3] = x0
        self.P = np.diag(np.r_[P0, bias_P0, np.zeros(self.n_c)]).astype(float)
        self.Q = np.diag(np.r_[q_att, q_bias, np.zeros(self.n_c)])
        self.H0 = np.zeros((3, n))
        self.H0[:, :3] = np.eye(3)
        self.H0a = self.H0.copy()  # [I 0 0]
        self.F = np.eye(n)
        self.Phi_c = np.eye(self.n_c)  # block-diagonal Φ_c (shaped axes and lines) and σ_c²·Q_c (shaped axes)
        self.Q_c = np.zeros((self.n_c, self.n_c))
        for j, (i, f, z, v) in enumerate(shaped):
            Phi, Qc, C = resonator(f, z, dt, colour_order)
            self.Phi_c[m * j:m * j + m, m * j:m * j + m] = Phi
            self.Q_c[m * j:m * j + m, m * j:m * j + m] = v * Qc
            self.H0[i, 6 + m * j:6 + m * j + m] = C
        self.lines = []  # (first state, driving axis, g²·Q_ij) per line
        for k, (i, j, f, zeta, g2) in enumerate(rings):
            Phi, Qc, C = resonator(f, zeta, dt)
            a = m * len(shaped) + 2 * k
            self.Phi_c[a:a + 2, a:a + 2] = Phi
            self.H0[i, 6 + a:8 + a] = C
            self.lines.append((6 + a, j, g2 * Qc))
        self.F[6:, 6:] = self.Phi_c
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
        self.noise_sd = math.sqrt(self.mu / (2.0 - self.mu) * 2.0 * float(np.sum(self.noise_ms_i**2)))  # σ_m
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
        self.P = F @ self.P @ F.T + self.Q
        self.P[:3, :3] += np.diag((self.scale_T * w) ** 2)
        if self.n_c:
            x[6:] = self.Phi_c @ x[6:]
            m2 = self.motion()
            self.P[6:, 6:] += m2 / (m2 + self.m0_2) * self.Q_c
            for a, j, gQ in self.lines:
                self.P[a:a + 2, a:a + 2] += max(self.ms_i[j] - self.noise_ms_i[j], 0.0) * gQ
        return singular

    def motion(self) -> float:
        """m² = max(Σ ms_i − ΣN²/T − 4σ_m, 0): the motion the gyro sees, its noise removed."""
        return max(float(np.sum(self.ms_i)) - self.noise_ms - 4.0 * self.noise_sd, 0.0)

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
        m2 = self.motion()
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
