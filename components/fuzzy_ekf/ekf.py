"""EKF math of the attitude filter (thesis §3.3.1, eq. 3.1, 3.12-3.30).

State x = [φ θ ψ]ᵀ, input u = [p q r]ᵀ (compensated gyro rates), measurement z = x + v (H = I).
    predict  x⁻ = x + T·E(φ,θ)·u                           (eq. 3.12-3.15, 3.23)
             P⁻ = F P Fᵀ + Q(I + β)                          (eq. 3.24)
             F = I (thesis, eq. 3.14) or F = I + T·∂(E(x)u)/∂x (linearised)
    update   S = P⁻ + R(I + α),  K = P⁻ S⁻¹                  (eq. 3.30)
             x = x⁻ + K y,  y = wrap(z − x⁻)                 (eq. 3.27)
             P = (I − K) P⁻ (I − K)ᵀ + K R(I + α) Kᵀ          (Joseph form of eq. 3.28)
E has 1/cos θ: |cos θ| is kept ≥ cos_min (the caller flags the state as singular there).
Matrices are 3×3 nested lists of floats: at this size numpy's call overhead costs more than the
arithmetic (tests/test_ekf.py checks them against the same equations in numpy).
"""
from __future__ import annotations

import math

import numpy as np


def _trig(phi: float, theta: float, cos_min: float):
    """sin φ, cos φ, sin θ, cos θ with |cos θ| ≥ cos_min, and whether it was limited."""
    ct = math.cos(theta)
    singular = abs(ct) < cos_min
    if singular:
        ct = math.copysign(cos_min, ct)
    return math.sin(phi), math.cos(phi), math.sin(theta), ct, singular


def predict_state(x, u, T: float, cos_min: float):
    """x⁻ = x + T·E(φ,θ)·u (eq. 3.1); returns (x⁻ as a list, singular)."""
    sf, cf, st, ct, singular = _trig(x[0], x[1], cos_min)
    p, q, r = u
    a = q * sf + r * cf
    return [x[0] + T * (p + a * st / ct), x[1] + T * (q * cf - r * sf), x[2] + T * a / ct], singular


def rate_matrix(phi: float, theta: float, cos_min: float):
    """E(φ,θ) with [φ̇ θ̇ ψ̇]ᵀ = E·[p q r]ᵀ (eq. 3.1); returns (E, singular)."""
    sf, cf, st, ct, singular = _trig(phi, theta, cos_min)
    return np.array([[1.0, sf * st / ct, cf * st / ct], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]]), singular


def process_jacobian(x, u, T: float, cos_min: float) -> list:
    """F = I + T·∂(E(φ,θ)u)/∂x, analytic (the ψ column is zero), nested lists."""
    sf, cf, st, ct, _ = _trig(x[0], x[1], cos_min)
    _, q, r = u
    a, b = q * sf + r * cf, q * cf - r * sf  # b = ∂a/∂φ, −a = ∂b/∂φ
    ic = 1.0 / ct
    return [
        [1.0 + T * b * st * ic, T * a * ic * ic, 0.0],
        [-T * a, 1.0, 0.0],
        [T * b * ic, T * a * st * ic * ic, 1.0],
    ]


def inv3_sym(S):
    """Inverse of a symmetric 3×3 matrix (nested lists or array) by its adjugate (exact closed form);
    returns nested lists."""
    (a, b, c), (_, d, e), (_, _, f) = S
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
    k = 1.0 / (a * A + b * B + c * C)
    return [[A * k, B * k, C * k], [B * k, D * k, E * k], [C * k, E * k, F * k]]


def _mul(A, B):
    """A·B of 3×3 nested lists."""
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B
    return [[a0 * b00 + a1 * b10 + a2 * b20, a0 * b01 + a1 * b11 + a2 * b21, a0 * b02 + a1 * b12 + a2 * b22]
            for a0, a1, a2 in A]


def _mul_t(A, B):
    """A·Bᵀ of 3×3 nested lists."""
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B
    return [[a0 * b00 + a1 * b01 + a2 * b02, a0 * b10 + a1 * b11 + a2 * b12, a0 * b20 + a1 * b21 + a2 * b22]
            for a0, a1, a2 in A]


def covariance_predict(P, F, q):
    """P⁻ = F P Fᵀ + diag(q) (nested lists); F None means F = I."""
    Pp = [row[:] for row in P] if F is None else _mul_t(_mul(F, P), F)
    for i in range(3):
        Pp[i][i] += q[i]
    return Pp


def update(x_pred, P_pred, y, r):
    """Kalman update with H = I and R = diag(r), nested lists: S = P⁻ + R, K = P⁻ S⁻¹, x = x⁻ + K y,
    P = (I − K) P⁻ (I − K)ᵀ + K R Kᵀ (Joseph form), symmetrised. Returns (x, P, K)."""
    r0, r1, r2 = r
    (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = P_pred
    K = _mul(P_pred, inv3_sym(((p00 + r0, p01, p02), (p10, p11 + r1, p12), (p20, p21, p22 + r2))))
    y0, y1, y2 = y
    x = [xi + k0 * y0 + k1 * y1 + k2 * y2 for xi, (k0, k1, k2) in zip(x_pred, K)]
    (k00, k01, k02), (k10, k11, k12), (k20, k21, k22) = K
    A = ((1.0 - k00, -k01, -k02), (-k10, 1.0 - k11, -k12), (-k20, -k21, 1.0 - k22))
    KR = ((k00 * r0, k01 * r1, k02 * r2), (k10 * r0, k11 * r1, k12 * r2), (k20 * r0, k21 * r1, k22 * r2))
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = (
        [j + l for j, l in zip(jr, lr)] for jr, lr in zip(_mul_t(_mul(A, P_pred), A), _mul_t(KR, K)))
    s01, s02, s12 = 0.5 * (a01 + a10), 0.5 * (a02 + a20), 0.5 * (a12 + a21)  # ½(P + Pᵀ)
    return x, [[a00, s01, s02], [s01, a11, s12], [s02, s12, a22]], K
