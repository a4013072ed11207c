"""Rotations, Z-Y-X Euler angles and quaternions (thesis eq. 2.21-2.26, 3.1).

Conventions: R(φ,θ,ψ) = R_z(ψ)·R_y(θ)·R_x(φ) maps plate (body) coordinates to
base coordinates; quaternions are scalar-first, e = [e0 e1 e2 e3], unit norm,
rotating body to base (the same rotation as R).
"""
from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def rot_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = R_z(ψ) R_y(θ) R_x(φ), body → base."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
            [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
            [-st, ct * sf, ct * cf],
        ]
    )


def euler_zyx(R: np.ndarray) -> tuple[float, float, float]:
    """(φ, θ, ψ) of R = R_z(ψ) R_y(θ) R_x(φ); θ in [-π/2, π/2]."""
    theta = -math.asin(max(-1.0, min(1.0, float(R[2, 0]))))
    phi = math.atan2(float(R[2, 1]), float(R[2, 2]))
    psi = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return phi, theta, psi


def euler_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """E(φ,θ) of eq. 3.1: [φ̇ θ̇ ψ̇]ᵀ = E·[p q r]ᵀ (singular at θ = ±90°)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    return np.array(
        [
            [1.0, sf * tt, cf * tt],
            [0.0, cf, -sf],
            [0.0, sf / ct, cf / ct],
        ]
    )


def body_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """E(φ,θ)⁻¹: [p q r]ᵀ = E⁻¹·[φ̇ θ̇ ψ̇]ᵀ (regular everywhere)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    return np.array(
        [
            [1.0, 0.0, -st],
            [0.0, cf, sf * ct],
            [0.0, -sf, cf * ct],
        ]
    )


def quat_from_euler(phi: float, theta: float, psi: float) -> np.ndarray:
    """Unit quaternion [e0 e1 e2 e3] of R_z(ψ) R_y(θ) R_x(φ) (eq. 2.26 inverse)."""
    cf, sf = math.cos(phi / 2), math.sin(phi / 2)
    ct, st = math.cos(theta / 2), math.sin(theta / 2)
    cp, sp = math.cos(psi / 2), math.sin(psi / 2)
    return np.array(
        [
            cp * ct * cf + sp * st * sf,
            cp * ct * sf - sp * st * cf,
            cp * st * cf + sp * ct * sf,
            sp * ct * cf - cp * st * sf,
        ]
    )


def euler_from_quat(e: np.ndarray) -> tuple[float, float, float]:
    """(φ, θ, ψ) of the unit quaternion e = [e0 e1 e2 e3] (eq. 2.26)."""
    e0, e1, e2, e3 = (float(v) for v in e)
    phi = math.atan2(2.0 * (e0 * e1 + e2 * e3), 1.0 - 2.0 * (e1 * e1 + e2 * e2))
    theta = math.asin(max(-1.0, min(1.0, 2.0 * (e0 * e2 - e3 * e1))))
    psi = math.atan2(2.0 * (e0 * e3 + e1 * e2), 1.0 - 2.0 * (e2 * e2 + e3 * e3))
    return phi, theta, psi


def quat_rate_matrix(p: float, q: float, r: float) -> np.ndarray:
    """Ω(ω) with ė = ½ Ω(ω) e for body rates ω = [p q r] (eq. 2.22-2.24)."""
    return np.array(
        [
            [0.0, -p, -q, -r],
            [p, 0.0, r, -q],
            [q, -r, 0.0, p],
            [r, q, -p, 0.0],
        ]
    )


def wrap_angle(a):
    """Wrap an angle (or array of angles) to (-π, π]."""
    w = np.mod(np.asarray(a) + math.pi, TWO_PI) - math.pi
    w = np.where(w == -math.pi, math.pi, w)
    return float(w) if np.ndim(w) == 0 else w


def quat_step(e, p: float, q: float, r: float, h: float) -> tuple[float, float, float, float]:
    """One step of ė = ½ Ω(ω) e with the body rate ω = [p q r] held over h (eq. 2.21-2.26).

    Exact for a constant rate: e(t+h) = [cos(a) I + sin(a)/|ω| Ω(ω)] e(t), a = |ω|h/2
    (the quaternion product e ⊗ [cos a, ω̂ sin a]); the result is renormalised to |e| = 1.
    """
    e0, e1, e2, e3 = e
    w = math.sqrt(p * p + q * q + r * r)
    a = 0.5 * w * h
    c = math.cos(a)
    s = math.sin(a) / w if a > 1e-6 else 0.5 * h * (1.0 - a * a / 6.0)  # sin(a)/|ω|, series near 0
    sp, sq, sr = s * p, s * q, s * r
    n0 = c * e0 - sp * e1 - sq * e2 - sr * e3
    n1 = sp * e0 + c * e1 + sr * e2 - sq * e3
    n2 = sq * e0 - sr * e1 + c * e2 + sp * e3
    n3 = sr * e0 + sq * e1 - sp * e2 + c * e3
    k = 1.0 / math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
    return n0 * k, n1 * k, n2 * k, n3 * k
