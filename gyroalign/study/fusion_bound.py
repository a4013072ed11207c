"""The least error of any linear time-invariant fusion of the FK attitude and the integrated gyro rate: a
floor for the study's filters (bias_kf, the oracle, the peers), which all combine these two signals.

Every LTI estimator that is exact when both signals are (unbiased for any truth a) is â = H·z + (1 − H)·g,
with z = a + e_z the FK attitude and g = a + e_g the gyro's integral; e_g = Σ T·E(a)·e_r integrates the
Euler rates of the body-rate error e_r (the rectangle sum). Per frequency
its error spectrum |H|²S_z + |1 − H|²S_g + 2 Re(H(1 − H)*S_zg) is least at
    S_min = (S_z S_g − |S_zg|²) / (S_z + S_g − 2 Re S_zg)        (S_zg = 0: S_z S_g / (S_z + S_g)),
so no such filter, causal or not, with or without bias or shaping states, gets the SD of its error below
√∫S_min df, or its RMS below √(mean(e_z)² + ∫S_min df): at f = 0 the gyro's integral has no level, so the
mean error is the FK's (its static geometry offset). That is for the true spectra; here they are Welch
estimates of one record (Hann window of NPERSEG samples, half overlap, each segment's linear trend out),
so the floor is an estimate: low by the bias of |S_zg|²'s estimate (S_z S_g over the number of segments:
up to 20 % on 55 s of white errors, tests/test_fusion_bound.py) and the lowest bins the detrending takes,
high where the two errors' relation changes within the window's main lobe (±0.2 Hz; the 5 s sine's
harmonics are 0.2 Hz apart), and it is never above FK alone (H = 1), var(e_z). A filter whose gain moves
with the motion (bias_kf's motion weight) is not an LTI filter, so the floor does not strictly bind it.
"""
from __future__ import annotations

import numpy as np
from scipy.signal import csd, welch

NPERSEG = 1024  # 10.24 s at 10 ms: 0.1 Hz resolution, the transmissions' resonances (ζ 0.02) at 0.2 Hz wide


def euler_rate_error(att: np.ndarray, e_r: np.ndarray) -> np.ndarray:
    """E(a)·e_r per sample (n, 3): the Euler-angle rates (Z-Y-X) of the body-rate error e_r at attitude a."""
    phi, theta = att[:, 0], att[:, 1]
    s, c, t = np.sin(phi), np.cos(phi), np.tan(theta)
    p, q, r = e_r.T
    return np.column_stack([p + (q * s + r * c) * t, q * c - r * s, (q * s + r * c) / np.cos(theta)])


def floor_variance(e_z: np.ndarray, e_g: np.ndarray, dt: float, nperseg: int = NPERSEG) -> np.ndarray:
    """min(∫S_min df, var e_z) per axis (f > 0): the least variance about its mean of an LTI fusion whose FK
    error is e_z (n, 3) and whose gyro integral's error is e_g (n, 3) (each Welch segment's linear trend out)."""
    kw = dict(fs=1.0 / dt, nperseg=nperseg, detrend="linear", axis=0)
    f, S_z = welch(e_z, **kw)
    _, S_g = welch(e_g, **kw)
    _, S_zg = csd(e_z, e_g, **kw)  # E[Z* G]: its real part and modulus are E[Z G*]'s
    S_z, S_g, S_zg = S_z[1:], S_g[1:], S_zg[1:]  # f = 0: the mean, the FK's
    S_min = (S_z * S_g - np.abs(S_zg) ** 2) / (S_z + S_g - 2.0 * S_zg.real)
    return np.minimum(np.sum(np.maximum(S_min, 0.0), axis=0) * (f[1] - f[0]), e_z.var(axis=0))


def floor(truth: np.ndarray, fk: np.ndarray, rate_true: np.ndarray, rate: np.ndarray, dt: float,
          wrap=lambda a: a) -> tuple[np.ndarray, np.ndarray]:
    """(RMS floor, SD floor) per axis of the LTI fusion of the FK attitude ``fk`` and the rate ``rate``
    against ``truth`` and ``rate_true`` (n, 3 each, one scoring window)."""
    e_z = wrap(fk - truth)
    e_g = np.cumsum(euler_rate_error(truth, rate - rate_true), axis=0) * dt
    var = floor_variance(e_z, e_g, dt)
    return np.sqrt(e_z.mean(axis=0) ** 2 + var), np.sqrt(var)
