"""Inverse and forward kinematics of the 3-leg platform (thesis eq. 2.1-2.15).

Pose X = [x y z φ θ ψ] (plate origin T in the base frame, Z-Y-X Euler angles),
joints q = [l1 l2 l3 s1 s2 s3] (leg lengths, slider positions along the rails).
One pose at a time, in plain Python floats (sequences in, lists out): for 3-vectors
and 6×6 systems that is several times faster than numpy's per-call overhead.
Matrices are lists of rows.
"""
from __future__ import annotations

import math

import numpy as np

from .geometry import Geometry

CONTRACTION = 0.03  # keep the Jacobian while each Newton step is at most this fraction of the previous one
BRANCH_JUMP = 0.5  # m, rad: a FK solution farther than this from its start pose is on another branch


def rotation(phi: float, theta: float, psi: float) -> tuple[float, ...]:
    """R = R_z(ψ)·R_y(θ)·R_x(φ) (body → base, as common.rotation.rot_zyx), nine floats row-major."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf,
            sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf,
            -st, ct * sf, ct * cf)


def product(A, B) -> tuple[float, ...]:
    """A·B for 3×3 matrices given as nine floats row-major."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = A
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = B
    return (a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22,
            a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22,
            a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22)


def euler_angles(R) -> list[float]:
    """[φ, θ, ψ] of R = R_z(ψ)R_y(θ)R_x(φ) (nine floats; θ in [−π/2, π/2], as common.rotation.euler_zyx)."""
    return [math.atan2(R[7], R[8]), -math.asin(max(-1.0, min(1.0, R[6]))), math.atan2(R[3], R[0])]


def body_rates(phi: float, theta: float, euler_rates) -> list[float]:
    """[p q r] = E⁻¹(φ,θ)·[φ̇ θ̇ ψ̇] (common.rotation.body_rate_matrix)."""
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    df, dt, dp = euler_rates
    return [df - st * dp, cf * dt + sf * ct * dp, -sf * dt + cf * ct * dp]


def plate_vectors(geom: Geometry, R) -> list[tuple[float, float, float]]:
    """m_i = R·ᴾp_i, the plate joints relative to T in base axes (eq. 2.1: P_i = T + m_i)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    return [(r00 * p0 + r01 * p1 + r02 * p2, r10 * p0 + r11 * p1 + r12 * p2, r20 * p0 + r21 * p1 + r22 * p2)
            for _, _, (p0, p1, p2) in geom.legs]


def leg_vectors(geom: Geometry, T, m, q) -> list[tuple[float, float, float]]:
    """S_i = P_i − B_i = T + m_i − (B_i1 + s_i d_i), leg i from its slider to its plate joint."""
    x, y, z = T[0], T[1], T[2]
    return [(x + mi[0] - b[0] - s * d[0], y + mi[1] - b[1] - s * d[1], z + mi[2] - b[2] - s * d[2])
            for (b, d, _), mi, s in zip(geom.legs, m, q[3:])]


def constraints(geom: Geometry, T, R, q) -> list[float]:
    """Φ in the row order [Φ_11 Φ_21 Φ_31 Φ_12 Φ_22 Φ_32] for the plate origin T and rotation R (nine floats):
    Φ_i1 = S_iᵀS_i − l_i² (eq. 2.6), Φ_i2 = S_iᵀd_i (eq. 2.7), S_i = T + R·ᴾp_i − B_i1 − s_i d_i."""
    x, y, z = T[0], T[1], T[2]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    F1, F2 = [], []
    for (b, d, (p0, p1, p2)), li, si in zip(geom.legs, q[:3], q[3:]):
        Sx = x + r00 * p0 + r01 * p1 + r02 * p2 - b[0] - si * d[0]
        Sy = y + r10 * p0 + r11 * p1 + r12 * p2 - b[1] - si * d[1]
        Sz = z + r20 * p0 + r21 * p1 + r22 * p2 - b[2] - si * d[2]
        F1.append(Sx * Sx + Sy * Sy + Sz * Sz - li * li)
        F2.append(Sx * d[0] + Sy * d[1] + Sz * d[2])
    return F1 + F2


def residual(geom: Geometry, X, q) -> list[float]:
    """Φ(X, q) (eq. 2.6-2.7)."""
    return constraints(geom, X, rotation(X[3], X[4], X[5]), q)


def inverse_kinematics(geom: Geometry, X) -> list[float]:
    """Closed form (eq. 2.1-2.5): s_i = (P_i − B_i1)·d_i, the foot of the perpendicular from P_i to
    rail i; B_i = B_i1 + s_i d_i; l_i = |P_i − B_i|."""
    x, y, z = X[0], X[1], X[2]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation(X[3], X[4], X[5])
    legs, sliders = [], []
    for b, d, (p0, p1, p2) in geom.legs:
        ax = x + r00 * p0 + r01 * p1 + r02 * p2 - b[0]  # P_i − B_i1
        ay = y + r10 * p0 + r11 * p1 + r12 * p2 - b[1]
        az = z + r20 * p0 + r21 * p1 + r22 * p2 - b[2]
        si = ax * d[0] + ay * d[1] + az * d[2]
        ax, ay, az = ax - si * d[0], ay - si * d[1], az - si * d[2]  # P_i − B_i
        legs.append(math.sqrt(ax * ax + ay * ay + az * az))
        sliders.append(si)
    return legs + sliders


def jacobian_numeric(geom: Geometry, X, q, h: float) -> list[list[float]]:
    """The forward-difference Jacobian Φ_X[:, j] = (Φ(X + h e_j) − Φ(X))/h, the thesis's "numerical
    linearisation Newton-difference" method (seven evaluations of Φ; the three translated poses share
    the rotation of X)."""
    T, att = list(X[:3]), list(X[3:6])
    R = rotation(*att)
    F = constraints(geom, T, R, q)
    cols = []
    for j in range(3):
        Tj = T.copy()
        Tj[j] += h
        cols.append(constraints(geom, Tj, R, q))
    for j in range(3):
        aj = att.copy()
        aj[j] += h
        cols.append(constraints(geom, T, rotation(*aj), q))
    return [[(c[i] - F[i]) / h for c in cols] for i in range(6)]


def jacobian_analytic(geom: Geometry, X, q) -> list[list[float]]:
    """Φ_X of eq. 2.13: rows [2S_iᵀ, 2(m_i × S_i)ᵀW] and [d_iᵀ, (m_i × d_i)ᵀW], m_i = R·ᴾp_i, where the columns
    of W = R·E⁻¹(φ,θ) = [R_z R_y x̂, R_z ŷ, ẑ] turn Euler-angle rates into the base-frame angular velocity
    ω = W·[φ̇ θ̇ ψ̇]."""
    ct, st, cp, sp = math.cos(X[4]), math.sin(X[4]), math.cos(X[5]), math.sin(X[5])
    w0, w1, w2 = cp * ct, sp * ct, -st  # first column of W; the others are (−sin ψ, cos ψ, 0) and ẑ
    m = plate_vectors(geom, rotation(X[3], X[4], X[5]))
    top, bottom = [], []
    for (m0, m1, m2), (s0, s1, s2), (_, (d0, d1, d2), _) in zip(m, leg_vectors(geom, X, m, q), geom.legs):
        c0, c1, c2 = m1 * s2 - m2 * s1, m2 * s0 - m0 * s2, m0 * s1 - m1 * s0  # m_i × S_i
        top.append([2.0 * s0, 2.0 * s1, 2.0 * s2,
                    2.0 * (c0 * w0 + c1 * w1 + c2 * w2), 2.0 * (cp * c1 - sp * c0), 2.0 * c2])
        c0, c1, c2 = m1 * d2 - m2 * d1, m2 * d0 - m0 * d2, m0 * d1 - m1 * d0  # m_i × d_i
        bottom.append([d0, d1, d2, c0 * w0 + c1 * w1 + c2 * w2, cp * c1 - sp * c0, c2])
    return top + bottom


def inverse(J) -> list[list[float]]:
    """J⁻¹ (numpy, once per Jacobian; each Newton step is then a 6×6 product). Raises LinAlgError if singular."""
    return np.linalg.inv(np.array(J)).tolist()


def times(M, v) -> list[float]:
    """M·v for a 6×6 M (rows) and a 6-vector v."""
    v0, v1, v2, v3, v4, v5 = v
    return [r[0] * v0 + r[1] * v1 + r[2] * v2 + r[3] * v3 + r[4] * v4 + r[5] * v5 for r in M]


def size(v) -> float:
    """max |v_i|, or inf if any element is not finite."""
    n = max(map(abs, v))
    return n if math.isfinite(sum(v)) else math.inf


def condition_number(geom: Geometry, X, q, length: float) -> float:
    """Condition number of the joint-rate Jacobian ∂q/∂[T, L·angles] = −Φ_q⁻¹ Φ_X diag(1, 1, 1, 1/L, 1/L, 1/L),
    dimensionless with the characteristic length L (the plate joint radius)."""
    J = np.array(jacobian_analytic(geom, X, q)) / -np.array(joint_jacobian_diagonal(q))[:, None]
    J[:, 3:] /= length
    return float(np.linalg.cond(J))


def joint_jacobian_diagonal(q) -> list[float]:
    """Φ_q at a solution (eq. 2.8): ∂Φ_i1/∂l_i = −2 l_i, ∂Φ_i2/∂s_i = −1 (∂Φ_i1/∂s_i = −2Φ_i2 = 0); diagonal."""
    return [-2.0 * q[0], -2.0 * q[1], -2.0 * q[2], -1.0, -1.0, -1.0]


def pose_rate(geom: Geometry, X, q, qdot) -> list[float]:
    """Ẋ from Φ_X Ẋ + Φ_q q̇ = 0 (eq. 2.8) at a solution X of Φ(X, q) = 0 (analytic Φ_X at X)."""
    return rate(inverse(jacobian_analytic(geom, X, q)), q, qdot)


def rate(J_inv, q, qdot) -> list[float]:
    """Ẋ = −Φ_X⁻¹ Φ_q q̇ (eq. 2.8) with Φ_X⁻¹ given."""
    return times(J_inv, [-f * v for f, v in zip(joint_jacobian_diagonal(q), qdot)])


class ForwardKinematics:
    """Newton iteration ΔX = −Φ_X⁻¹Φ (eq. 2.14-2.15) for one geometry, keeping Φ_X⁻¹ between solves.

    Φ_X is the forward-difference Jacobian with step h (the thesis's method) if h > 0, the analytic one
    (eq. 2.13) if h == 0. Without a Jacobian at hand it is evaluated at the start pose. A Jacobian at
    hand is kept while each step is at most CONTRACTION times the previous one (near the solution a step
    then costs one evaluation of Φ); a step that shrinks less is recomputed with the Jacobian at the
    current iterate, which is then kept, also for the next solve (warm-started solves of a smooth motion
    then need a new Jacobian only now and then). Converged when the remaining error, estimated from
    the contraction θ = |ΔX_k|/|ΔX_k−1| of the last two chord steps as θ/(1 − θ)·|ΔX_k| (without two:
    |ΔX_k|; a step with a new Jacobian is no chord step), is at most tol in every element (m, rad). A
    solution on another assembly branch is a failure: the plate must stay above the base (z > 0) and
    within BRANCH_JUMP of the start pose in every element. A failed solve drops the Jacobian.

    ``track`` follows a motion: each solve starts from ``predict``, the last solution moved by the
    linear map of the joints' change plus what that map missed on the last step.
    """

    def __init__(self, geom: Geometry, tol: float, max_iter: int, h: float = 0.0):
        self.geom, self.tol, self.max_iter, self.h = geom, tol, max_iter, h
        self.J_inv = None
        self.X = self.q = None  # the last solution tracked and its joints
        self.drift = [0.0] * 6  # c: the part of the last tracked step the linear map missed

    def start(self, X, q) -> None:
        """Track from the solution X at the joints q."""
        self.X, self.q, self.drift = list(X), list(q), [0.0] * 6

    def predict(self, q) -> list[float]:
        """X₀ = X_k + L·(q − q_k) + c_k, L = −Φ_X⁻¹Φ_q (eq. 2.8, the Jacobian at hand) and c_k what the same
        kind of prediction missed on the last step (c_k = c_k−1 + X_k − X₀,k: the map's error of a
        smooth motion varies slowly). Without a Jacobian at hand: X_k."""
        if self.J_inv is None:
            return list(self.X)
        d = rate(self.J_inv, self.q, [a - b for a, b in zip(q, self.q)])
        return [x + v + c for x, v, c in zip(self.X, d, self.drift)]

    def track(self, q):
        """``solve`` at the joints q from ``predict(q)``; a converged solution becomes the last one (a failed
        one leaves the last solution and forgets c). (X list, iterations, converged)."""
        X0 = self.predict(q)
        X, it, ok = self.solve(q, X0)
        if ok:
            self.drift = [c + x - x0 for c, x, x0 in zip(self.drift, X, X0)]
            self.X, self.q = X, list(q)
        else:
            self.drift = [0.0] * 6
        return X, it, ok

    def linearise(self, X, q) -> None:
        """Evaluate Φ_X at X and keep its inverse. Raises LinAlgError if singular."""
        J = jacobian_numeric(self.geom, X, q, self.h) if self.h > 0.0 else jacobian_analytic(self.geom, X, q)
        self.J_inv = inverse(J)

    def solve(self, q, X0):
        """(X list, iterations, converged) from the start pose X0; X is only meaningful if converged."""
        X, last = [float(v) for v in X0], math.inf
        for it in range(1, self.max_iter + 1):
            try:
                F, fresh = residual(self.geom, X, q), self.J_inv is None
                if fresh:
                    self.linearise(X, q)
                dX = times(self.J_inv, F)
                step = size(dX)
                if not fresh and not step <= CONTRACTION * last:
                    self.linearise(X, q)
                    fresh = True
                    dX = times(self.J_inv, F)
                    step = size(dX)
            except np.linalg.LinAlgError:
                break
            X = [x - d for x, d in zip(X, dX)]
            if not step <= 1e3:  # not finite or a jump far out of any workspace: diverging
                break
            theta = step / last  # contraction of two chord steps with one Jacobian (last = inf if not)
            error = step if theta == 0.0 else theta / (1.0 - theta) * step if theta < 1.0 else math.inf
            if error <= self.tol:
                if X[2] > 0.0 and max(abs(a - b) for a, b in zip(X, X0)) <= BRANCH_JUMP:
                    return X, it, True
                break  # converged on another assembly branch (plate below the base, or far from the start)
            last = math.inf if fresh else step
        self.J_inv = None
        return X, it, False


def forward_kinematics(geom: Geometry, q, X0, tol: float, max_iter: int, h: float = 0.0):
    """One FK solve from X0 with no Jacobian at hand (see ForwardKinematics): (X list, iterations, converged)."""
    return ForwardKinematics(geom, tol, max_iter, h).solve(q, X0)
