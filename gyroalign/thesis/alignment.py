"""Gyro alignment (thesis §3.1.3): identify the gyro triad's misalignment, scale factors and biases
from pitch, roll and yaw sines of the platform, whose body rates are known.

Model of the sensed rate (components/gyro): ω_m = K ω + b_r + e, K = diag(1 + ε)(I + M), M with zero
diagonal, b_r the turn-on bias of run r (each run is one switch-on). The alignment experiment is three
runs, a sine about x (roll), y (pitch) and z (yaw); ω is the platform's true body rate
``platform.rate_true`` (the step mean, which integrates to the true attitude) and ω_m the gyro's rate
``compensator.rate_raw`` (volts → rate with the nominal null and scale factor, no filter: the
compensator's low pass would add its lag to K). The gyro's own analogue low pass (first order at the
datasheet bandwidth, 40 Hz) lags the rate by about 1 ms, which on the 3–12 Hz ringing of the platform
biases K by up to 4e-4; the known body rates are passed through the same low pass (its exact
zero-order-hold form, components/gyro/analog.py) before the fit. Every sample from the first step to
the end enters.
Per gyro axis i, ordinary least squares over the stacked runs,
    ω_m,i,k = Σ_j K_ij ω_j,k + Σ_r b_r,i [k in run r] + e_i,k,
gives K_i· and b_·,i with standard errors σ̂_i √diag((XᵀX)⁻¹), σ̂_i² = RSS_i/(n − p). Then
    ε̂ = diag(K̂) − 1,   M̂ = diag(K̂)⁻¹ K̂ − I,
and the compensator's correction ``align_matrix`` is (I + M̂)⁻¹ (the mounting corrected, what the
thesis does by re-mounting until the P/Q/R coupling is least) or K̂⁻¹ (scale factors too).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gyroalign import calibration, system
from gyroalign.cosim import chain
from gyroalign.scoring import RAD_TO_DEG, start_index, vec
from gyroalign_components.gyro import analog

RUNS = (("align_roll", "roll_sin"), ("align_pitch", "pitch_sin"), ("align_yaw", "yaw_sin"))
AMPLITUDE_DEG = 10.0  # the chapter-4 sine
AMPLITUDE = AMPLITUDE_DEG / RAD_TO_DEG  # rad
SEED = 2001  # gyro seed of the committed alignment (none of the evaluation seeds 1-5)
STOP_TIME = 60.0  # s per run (5 s rest, 3 s smooth start, 52 s of sine)
SEED_STRIDE = 10000  # run r of seed s switches the gyro on with seed s + r·SEED_STRIDE
MEASURED, TRUE = "compensator.rate_raw", "platform.rate_true"
BANDWIDTH = 40.0  # Hz: the gyro's analogue bandwidth (first order), the Gyro core's default


def run_params(scenario: str, amplitude: float = AMPLITUDE) -> dict:
    """One alignment run: a single-axis sine, no static compensation, no alignment correction."""
    return {"motion_profile": {"scenario": scenario, "amplitude": amplitude},
            "compensator": {"static_mode": "off"}}


def records(seed: int = SEED, amplitude: float = AMPLITUDE, stop_time: float = STOP_TIME,
            platform_seed: int = 0) -> list[np.ndarray]:
    """The three runs of the alignment experiment on the chain (the FMUs' cores, bit for bit)."""
    out = []
    for r, (_, scenario) in enumerate(RUNS):
        p = run_params(scenario, amplitude)
        p["gyro"], p["platform"] = {"seed": seed + r * SEED_STRIDE}, {"seed": platform_seed}
        out.append(chain.run_chain(p, stop_time))
    return out


@dataclass(frozen=True)
class Fit:
    """K (3, 3) and its standard errors; biases (runs, 3) and theirs (rad/s); residual SD per axis; samples."""

    K: np.ndarray
    K_se: np.ndarray
    bias: np.ndarray
    bias_se: np.ndarray
    residual_sd: np.ndarray
    n: int

    @property
    def scale_error(self) -> np.ndarray:
        """ε̂ = diag(K̂) − 1."""
        return np.diag(self.K) - 1.0

    @property
    def misalignment(self) -> np.ndarray:
        """M̂ = diag(K̂)⁻¹ K̂ − I (zero diagonal)."""
        return self.K / np.diag(self.K)[:, None] - np.eye(3)

    @property
    def misalignment_se(self) -> np.ndarray:
        """SE of M̂ to first order: SE(K_ij)/K_ii off the diagonal."""
        return self.K_se / np.diag(self.K)[:, None] * (1.0 - np.eye(3))

    def correction(self, part: str) -> np.ndarray:
        """The compensator's align_matrix: (I + M̂)⁻¹ for part = mounting, K̂⁻¹ for full."""
        return np.linalg.inv({"mounting": np.eye(3) + self.misalignment, "full": self.K}[part])


def lowpassed(w: np.ndarray, bandwidth: float, dt: float = system.DT) -> np.ndarray:
    """The rates w (n, 3) through the gyro's first-order low pass as the Gyro steps it: y_0 = w_0,
    y_k = Φ y_k−1 + Γ w_k (the input of step k is the platform's rate at its end)."""
    Phi, Gam = analog.discretise(1, [bandwidth] * 3, [1.0] * 3, dt)
    phi, gam = np.diag(Phi), np.diag(Gam)
    y = np.empty_like(w)
    y[0] = w[0]
    for k in range(1, len(w)):
        y[k] = phi * y[k - 1] + gam * w[k]
    return y


def fit(recs: list[np.ndarray], bandwidth: float = BANDWIDTH) -> Fit:
    """Least squares of the measured on the true body rates over the runs ``recs`` (module docstring)."""
    W = np.vstack([lowpassed(vec(r, TRUE), bandwidth)[1:] for r in recs])
    Y = np.vstack([vec(r, MEASURED)[1:] for r in recs])
    runs = np.repeat(np.eye(len(recs)), [len(r) - 1 for r in recs], axis=0)
    X = np.hstack([W, runs])
    coef, rss, *_ = np.linalg.lstsq(X, Y, rcond=None)
    n, p = X.shape
    sd = np.sqrt(rss / (n - p))
    se = np.sqrt(np.diag(np.linalg.inv(X.T @ X)))[:, None] * sd[None, :]
    return Fit(coef[:3].T, se[:3].T, coef[3:], se[3:], sd, n)


def true_K(gyro_params: dict | None = None) -> np.ndarray:
    """The Gyro core's K = diag(1 + ε)(I + M) for its parameters (defaults if None)."""
    from gyroalign_components.gyro.core import Gyro

    return np.array(Gyro(**(gyro_params or {})).SM)


def as_compensated(w: np.ndarray, bandwidth: float = BANDWIDTH) -> np.ndarray:
    """The true rates w (n, 3) through the gyro's low pass and then the compensator's (its default
    second-order RK4 low pass, stepped as the Compensator steps it): what ``rate_comp`` would be for a
    gyro without errors, so that their difference is the gyro's error alone, not the filters' lag."""
    from gyroalign_components.compensator.core import Compensator
    from gyroalign_components.compensator.filter import lowpass_rk4

    p = Compensator().p
    g = lowpassed(w, bandwidth)
    out = np.empty_like(g)
    out[0] = g[0]
    for i in range(3):
        y, v, wn, z = g[0, i], 0.0, float(p["omega_n"][i]), float(p["zeta"][i])
        for k in range(1, len(g)):
            y, v = lowpass_rk4(y, v, g[k, i], wn, z, system.DT)
            out[k, i] = y
    return out


def coupling(r: np.ndarray, field: str = "compensator.rate_comp", axis: int = 1) -> np.ndarray:
    """Cross-coupling of a run on a single-axis motion about ``axis``: the least-squares slope of each
    axis's rate error (``field`` − as_compensated(true body rate)) on the true rate about ``axis``, from the
    rise of ``running`` (an intercept absorbs any bias): [P, Q, R] error per unit of the moving rate."""
    k0 = start_index(r)
    w = vec(r, TRUE)
    e = (vec(r, field) - as_compensated(w))[k0:]
    wc = w[k0:, axis] - w[k0:, axis].mean()
    return (wc @ (e - e.mean(axis=0))) / (wc @ wc)


def report(f: Fit) -> str:
    """K̂, M̂, ε̂ and the per-run biases with their standard errors, as text."""
    lines = []
    for label, m, se in (("K", f.K, f.K_se), ("misalignment M", f.misalignment, f.misalignment_se)):
        lines.append(f"{label} (± SE):")
        lines += ["  " + "  ".join(f"{v:+.5f} ± {s:.5f}" for v, s in zip(row, row_se)) for row, row_se in zip(m, se)]
    lines.append("scale-factor error ε: " + ", ".join(f"{e:+.5f} ± {s:.5f}"
                                                      for e, s in zip(f.scale_error, np.diag(f.K_se))))
    lines += [f"turn-on bias in {name} (°/s): "
              + ", ".join(f"{v * RAD_TO_DEG:+.4f} ± {e * RAD_TO_DEG:.4f}" for v, e in zip(b, s))
              for (name, _), b, s in zip(RUNS, f.bias, f.bias_se)]
    lines.append(f"residual SD (°/s): {', '.join(f'{v * RAD_TO_DEG:.3f}' for v in f.residual_sd)}; {f.n} samples")
    return "\n".join(lines)


def write(f: Fit, part: str, path) -> object:
    """compensator.align_matrix = f.correction(part), as a parameter set."""
    what = {"mounting": "(I + M̂)⁻¹, the mounting corrected", "full": "K̂⁻¹, mounting and scale factors"}[part]
    return calibration.write(path, {"compensator": {"align_matrix": f.correction(part)}},
                             f"gyro alignment {what}: least squares on the roll, pitch and yaw sines "
                             f"(gyroalign align, {f.n} samples)")


def errors(f: Fit, K: np.ndarray) -> tuple[float, float]:
    """RMS error of M̂ (its six off-diagonal elements) and of ε̂ against the true K."""
    off = ~np.eye(3, dtype=bool)
    M = K / np.diag(K)[:, None] - np.eye(3)
    return (float(np.sqrt(np.mean((f.misalignment - M)[off] ** 2))),
            float(np.sqrt(np.mean((f.scale_error - (np.diag(K) - 1.0)) ** 2))))


def accuracy(seeds=(1, 2, 3), amplitudes=(2.5, 5.0, 10.0), stop_times=(20.0, 40.0, 60.0)) -> list[dict]:
    """How the fit's accuracy grows with the sine amplitude (at the longest runs) and the run length (at the
    largest amplitude): per (amplitude °, stop time s) the RMS errors of M̂ and ε̂ and the mean standard
    error of their elements, averaged over ``seeds``."""
    K = true_K()
    configs = [(a, stop_times[-1]) for a in amplitudes] + [(amplitudes[-1], t) for t in stop_times[:-1]]
    rows = []
    for a, t in configs:
        fits = [fit(records(s, a / RAD_TO_DEG, t)) for s in seeds]
        err = np.array([errors(f, K) for f in fits])
        rows.append({"amplitude_deg": a, "stop_time": t, "misalignment_rms": float(err[:, 0].mean()),
                     "scale_rms": float(err[:, 1].mean()),
                     "misalignment_se": float(np.mean([f.misalignment_se[~np.eye(3, dtype=bool)].mean()
                                                       for f in fits])),
                     "scale_se": float(np.mean([np.diag(f.K_se).mean() for f in fits]))})
    return rows
