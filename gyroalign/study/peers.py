"""Peer attitude estimators for the estimator study, on recorded signals (never inside an FMU).

Each takes the statically compensated rates u (n, 3), the FK attitude z (n, 3), the step T and
the row k0 where ``running`` rises; it starts there from z[k0] (zero bias) and returns the
attitude (n, 3), z before k0. Row k uses u[k] and z[k], as the estimator FMU does.
- ``complementary``: a = α(a + T·E(a)u) + (1 − α)z, α = τ/(τ + T) per axis (first-order crossover).
- ``mahony``, ``madgwick``: ahrs's MARG filters, fed synthetic vectors from the FK attitude in each
  filter's convention: gravity g_b = Rᵀ[0 0 1] (z up) and a magnetic field m_b = Rᵀm_n of
  inclination 35°, north along y (Mahony's reference [0 |h_xy| h_z]) or along x (Madgwick's
  [|h_xy| 0 h_z]); R = R_z(ψ)R_y(θ)R_x(φ) of z, the estimate the Z-Y-X angles of the DCM of q.
- ``filterpy_kf``: filterpy's KalmanFilter on x = [a | b], F = [[I, −T·E(a)], [0, I]], B = [T·E(a); 0]
  re-linearised at the estimate each step, H = [I 0], Q = diag(q_a, q_b), R = diag(r).
"""
from __future__ import annotations

import math

import numpy as np

from gyroalign_components.common.rotation import euler_rate_matrix, euler_zyx, rot_zyx, wrap_angle

INCLINATION = math.radians(35.0)
NORTH = {"mahony": np.array([0.0, math.cos(INCLINATION), -math.sin(INCLINATION)]),
         "madgwick": np.array([math.cos(INCLINATION), 0.0, -math.sin(INCLINATION)])}


def complementary(u, z, T, k0, tau=(0.5, 0.5, 0.5)):
    alpha = np.asarray(tau) / (np.asarray(tau) + T)
    out = z.copy()
    a = z[k0].copy()
    for k in range(k0 + 1, len(z)):
        a_pred = a + T * (euler_rate_matrix(a[0], a[1]) @ u[k])
        a = a_pred + (1.0 - alpha) * wrap_angle(z[k] - a_pred)
        out[k] = a
    return out


def _marg(name, u, z, T, k0, **gains):
    from ahrs import Quaternion
    from ahrs.filters import Madgwick, Mahony

    f = (Mahony if name == "mahony" else Madgwick)(frequency=1.0 / T, **gains)
    out = z.copy()
    q = Quaternion(dcm=rot_zyx(*z[k0])).to_array()
    for k in range(k0 + 1, len(z)):
        Rt = rot_zyx(*z[k]).T
        q = f.updateMARG(q, gyr=u[k], acc=Rt[:, 2], mag=Rt @ NORTH[name])
        out[k] = euler_zyx(Quaternion(q).to_DCM())
    return out


def mahony(u, z, T, k0, k_P=1.0, k_I=0.3):
    return _marg("mahony", u, z, T, k0, k_P=k_P, k_I=k_I)


def madgwick(u, z, T, k0, gain=0.1):
    return _marg("madgwick", u, z, T, k0, gain=gain)


def filterpy_kf(u, z, T, k0, q_a=(7.6e-9,) * 3, q_b=(1e-10,) * 3, r=(3e-6,) * 3):
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=6, dim_z=3, dim_u=3)
    kf.x = np.r_[z[k0], 0.0, 0.0, 0.0]
    kf.P = np.diag(np.r_[r, 1e-8, 1e-8, 1e-8])
    kf.Q = np.diag(np.r_[q_a, q_b])
    kf.R = np.diag(r)
    kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
    out = z.copy()
    for k in range(k0 + 1, len(z)):
        E = euler_rate_matrix(kf.x[0], kf.x[1])
        kf.F = np.block([[np.eye(3), -T * E], [np.zeros((3, 3)), np.eye(3)]])
        kf.B = np.vstack([T * E, np.zeros((3, 3))])
        kf.predict(u=u[k])
        kf.update(kf.x[:3] + wrap_angle(z[k] - kf.x[:3]))
        out[k] = kf.x[:3]
    return out


# frozen tunings from `gyroalign study --tune` (its tuning seed pairs only)
DEG = math.pi / 180.0
TUNED = {"complementary": {"tau": [0.2, 0.2, 0.2]}, "mahony": {"k_P": 3.0, "k_I": 0.3}, "madgwick": {"gain": 0.01},
         "filterpy_kf": {"r": [(x * DEG) ** 2 for x in (0.1, 0.1, 0.1)],
                         "q_b": [(x * DEG / 3600) ** 2 * 2 * 0.01 / 20 for x in (300, 50, 300)]}}

PEERS = {"complementary": complementary, "mahony": mahony, "madgwick": madgwick, "filterpy_kf": filterpy_kf}
