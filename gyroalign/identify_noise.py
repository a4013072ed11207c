"""The noise terms ``gyroalign identify`` measures: the gyro's angle random walk from the rests at the logs'
starts, its bias instability and rate random walk from a long rest (Allan deviation), and the FK's white
attitude error from what the fit leaves in motion beyond the gyro's noise.

The gyro's first-order low pass y_k = φ y_k−1 + γ w_k (the 40 Hz analogue stage at 10 ms) shapes the short
times: behind it white rate noise of density N has the per-sample variance N²/T·(1 − φ)/(1 + φ), and a white
attitude error of SD s, differenced into a rate, the variance s²·γ²·2/((1 + φ)T²).
"""
from __future__ import annotations

import math

import numpy as np
from scipy import optimize

from gyroalign import system
from gyroalign.identify_log import IdentifyError, Log, rest_samples
from gyroalign.thesis import alignment
from gyroalign_components.gyro import analog
from gyroalign_components.gyro.noise import C_GM

DT = system.DT
PHI, GAMMA = (float(a[0, 0]) for a in analog.discretise(1, [alignment.BANDWIDTH] * 3, [1.0] * 3, DT))
MIN_ALLAN = 600.0  # s: the shortest rest the bias instability is measured on (30 bias correlation times)
TAU_MIN = 0.5  # s: the shortest Allan time fitted (the low pass and A/D shape below)
CORR_TIMES = np.geomspace(1.0, 1000.0, 61)  # s: the bias instability's correlation times scanned
STEP = CORR_TIMES[1] / CORR_TIMES[0]
OCTAVES = 12  # of τ up to a tenth of an hour's rest from TAU_MIN
MAX_SEGMENTS = 6  # the rest's segments the SE's scatter is taken over


def rests(logs: list[Log], align_matrix) -> list[np.ndarray]:
    """The aligned gyro rate (n, 3) at each log's start while every encoder is still."""
    return [(np.asarray(g.rate) @ np.asarray(align_matrix).T)[:rest_samples(g)] for g in logs]


def noise_density(logs: list[Log], align_matrix) -> tuple[np.ndarray, np.ndarray]:
    """The gyro's angle random walk N per axis (rad/√s) and its standard error, from the sample variance of
    the rate about each rest's mean (the module docstring's low-pass factor)."""
    rest = rests(logs, align_matrix)
    dev = np.vstack([r - r.mean(axis=0) for r in rest])
    dof = len(dev) - len(rest)
    N = np.sqrt((dev**2).sum(axis=0) / dof * DT * (1.0 + PHI) / (1.0 - PHI))
    return N, N / math.sqrt(2.0 * dof)


def fk_white(moving: np.ndarray, arw: np.ndarray, arw_se: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The FK's white attitude error s per axis (rad) and its SE, from the fit's residual in motion (n, 3):
    its variance beyond the gyro's noise at rest is s²·γ²·2/((1 + φ)T²); 0 where there is no excess."""
    gain = GAMMA**2 * 2.0 / ((1.0 + PHI) * DT**2)
    at_rest = arw**2 / DT * (1.0 - PHI) / (1.0 + PHI)
    var = moving.var(axis=0)
    excess = var - at_rest
    se = np.sqrt((var * math.sqrt(2.0 / len(moving)))**2 + (2.0 * at_rest * arw_se / arw)**2)
    s = np.sqrt(np.maximum(excess, 0.0) / gain)
    return s, np.sqrt(se / gain + s**2) - s  # the SE of s from the excess's SE (its value at s = 0)


def allan_variance(x: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The overlapping Allan variance (n_m,) of the rate x (n,) at the cluster sizes m, and each one's
    equivalent degrees of freedom (Lesage and Audoin, white noise: about 1.5 × n/m for overlapping)."""
    theta = np.concatenate([[0.0], np.cumsum(x)]) * DT
    n = len(x)
    out = np.empty(len(m))
    for i, k in enumerate(m):
        d = theta[2 * k:] - 2.0 * theta[k:n + 1 - k] + theta[:n + 1 - 2 * k]
        out[i] = np.mean(d**2) / (2.0 * (k * DT)**2)
    return out, np.maximum(1.5 * n / m - 2.0, 1.0)


def gm_shape(tau: np.ndarray, corr_time: float) -> np.ndarray:
    """Allan variance of a unit-variance first-order Gauss–Markov process (gyro/noise.py's formula)."""
    x = tau / corr_time
    return (2.0 / x) * (1.0 - (3.0 - 4.0 * np.exp(-x) + np.exp(-2.0 * x)) / (2.0 * x))


def allan_fit(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, τ_B, K) and their formal SEs of one axis's rest rate x (bias_terms' fit)."""
    m = np.unique(np.round(np.geomspace(TAU_MIN / DT, len(x) / 10, 2 * OCTAVES)).astype(int))
    tau = m * DT
    avar, dof = allan_variance(x - x.mean(), m)
    w = np.sqrt(dof / 2.0) / avar  # 1/SE of each σ²: σ²·√(2/dof)
    fits = []
    for tc in CORR_TIMES:
        A = np.column_stack([1.0 / tau, gm_shape(tau, tc) / C_GM**2, tau / 3.0]) * w[:, None]
        coef = optimize.nnls(A, avar * w)[0]
        fits.append((float(np.sum((A @ coef - avar * w)**2)), tc, coef, A))
    chi2, tc, coef, A = min(fits, key=lambda f: f[0])
    scale = max(chi2 / (len(tau) - 4), 1.0)  # the residual's excess over the weights' χ²
    near = [f for f in fits if f[0] <= chi2 + scale]  # Δχ² ≤ 1 (scaled): τ_B's interval
    cov = np.linalg.pinv(A.T @ A) * scale
    value, se = [], []
    for i in (1, 2):
        v, spread = math.sqrt(coef[i]), np.ptp([math.sqrt(f[2][i]) for f in near]) / 2.0
        value.append(v)
        se.append(math.hypot(math.sqrt(cov[i, i]) / (2.0 * v) if v > 0 else cov[i, i]**0.25, spread))
    tc_se = max(np.ptp([f[1] for f in near]) / 2.0, (STEP - 1.0) * tc)  # a scan step at least
    return np.array([value[0], tc, value[1]]), np.array([se[0], tc_se, se[1]])


def bias_terms(logs: list[Log], align_matrix) -> dict:
    """The gyro's bias instability B (rad/s, the peak of its Allan deviation), its correlation time τ_B (s)
    and rate random walk K (rad/s/√s) per axis, each with its SE, from the longest rest of ``logs`` (>=
    MIN_ALLAN s): weighted least squares of σ²(τ) = N²/τ + (B/C_GM)²·g(τ/τ_B) + K²τ/3 over τ from TAU_MIN to a
    tenth of the rest (two per octave), τ_B by a scan over CORR_TIMES, the weights from each σ²'s degrees of
    freedom. The SE: the fit's covariance with the spread over the τ_B within Δχ² ≤ 1, or, where larger, the
    scatter of the same fit on the rest's MIN_ALLAN-long segments / √segments (at least 3 of them; the
    overlapping Allan variances are correlated, so the formal SE alone is about half the true one).
    {"bias_instability", "bias_corr_time", "rrw"}, the same names + "_se" (lists of 3), "rest" (s)."""
    rest = max(rests(logs, align_matrix), key=len)
    if len(rest) * DT < MIN_ALLAN:
        raise IdentifyError("rest log", len(rest) * DT, f"s of rest: the bias instability and rate random walk "
                            f"need a rest of >= {MIN_ALLAN:g} s with the encoders still (an hour resolves the RRW)")
    n_seg = min(int(len(rest) * DT // MIN_ALLAN), MAX_SEGMENTS)
    names = ("bias_instability", "bias_corr_time", "rrw")
    out = {k: [] for k in names + tuple(n + "_se" for n in names)}
    for axis in range(3):
        value, se = allan_fit(rest[:, axis])
        if n_seg >= 3:
            parts = np.array([allan_fit(seg)[0] for seg in np.array_split(rest[:, axis], n_seg)])
            se = np.maximum(se, parts.std(axis=0, ddof=1) / math.sqrt(n_seg))
        for n, v, e in zip(names, value, se):
            out[n].append(float(v))
            out[n + "_se"].append(float(e))
    out["rest"] = len(rest) * DT
    return out
