"""EKF math of the attitude filter (thesis §3.3.1, eq. 3.1, 3.12-3.30).

State x = [φ θ ψ]ᵀ, input u = [p q r]ᵀ (compensated gyro rates), measurement z = x + v (H = I).
    predict  x⁻ = x + T·E(φ,θ)·u                           (eq. 3.12-3.15, 3.23)
             P⁻ = F P Fᵀ + Q(I + β)                          (eq. 3.24)
             F = I (thesis, eq. 3.14) or F = I + T·∂(E(x)u)/∂x (linearised)
    update   S = P⁻ + R(I + α),  K = P⁻ S⁻¹                  (eq. 3.30)
             x = x⁻ + K y,  y = wrap(z − x⁻)                 (eq. 3.27)
             P = (I − K) P⁻ (I − K)ᵀ + K R(I + α) Kᵀ          (Joseph form of eq. 3.28)
E has 1/cos θ: |cos θ| is kept ≥ cos_min (the caller flags the state as singular there).
"""
from __future__ import annotations

import math

import numpy as np

I3 = np.eye(3)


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


def process_jacobian(x, u, T: float, cos_min: float) -> np.ndarray:
    """F = I + T·∂(E(φ,θ)u)/∂x, analytic (the ψ column is zero)."""
    sf, cf, st, ct, _ = _trig(x[0], x[1], cos_min)
    _, q, r = u
    a, b = q * sf + r * cf, q * cf - r * sf  # b = ∂a/∂φ, −a = ∂b/∂φ
    ic = 1.0 / ct
    return np.array([
        [1.0 + T * b * st * ic, T * a * ic * ic, 0.0],
        [-T * a, 1.0, 0.0],
        [T * b * ic, T * a * st * ic * ic, 1.0],
    ])


def inv3_sym(S: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric 3×3 matrix by its adjugate (exact closed form)."""
    (a, b, c), (_, d, e), (_, _, f) = S.tolist()
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
    k = 1.0 / (a * A + b * B + c * C)
    return np.array([[A * k, B * k, C * k], [B * k, D * k, E * k], [C * k, E * k, F * k]])


def covariance_predict(P: np.ndarray, F, q) -> np.ndarray:
    """P⁻ = F P Fᵀ + diag(q); F None means F = I."""
    Pp = P.copy() if F is None else F @ P @ F.T
    Pp.flat[::4] += q
    return Pp


def update(x_pred, P_pred: np.ndarray, y, r):
    """Kalman update with H = I and R = diag(r): returns (x, P, K), P in Joseph form, symmetrised."""
    S = P_pred.copy()
    S.flat[::4] += r
    K = P_pred @ inv3_sym(S)
    x = (K @ y + x_pred).tolist()
    A = I3 - K
    P = A @ P_pred @ A.T + (K * r) @ K.T
    return x, 0.5 * (P + P.T), K
