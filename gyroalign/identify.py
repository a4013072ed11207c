"""Identify the platform's mechanism from what a real rig records: the encoders and the gyro.

A rig has its commands, its encoders' ``q_meas`` (the motor side of each transmission) and its gyro's rate;
it has neither the true attitude nor the plant's parameters. After the encoders come, per actuator j, a
play b_j and a compliance (f_j, ζ_j), and above them the plate's modes (f_s, ζ_s) along the known axes V
(platform README, points 3 and 5). What they add to the plate's rotation the gyro senses and the encoders'
FK does not. The model, from the encoders alone, for given parameters:

    q_B = play_b(q_meas),  v_B = q̇_meas while dragged else 0        (the play operator, centred at home)
    ë + 2ζ_jω_j ė + ω_j² e = −(Δv_B/T), exact at T                    (transmission.py's discretisation)
    θ_T,k = L_k (q_B + e − q_meas)_k                                  L_k: body rotation per joint, nominal FK
    η̈ + 2ζ_sω_s η̇ + ω_s² η = −Vᵀα,  α = Δω_mech/T                     ω_mech = ω_FK + δω(θ_T), at the step ends
    θ = θ_T + Vη,  ω = ω_FK + Δθ/T + ω_FK × θ_{k−1}                   (the step-mean body rate, to first order)
    y = K̂⁻¹ rate = LP_40Hz(ω) + b_r + c_r t + n                       (the gyro, aligned; per run a bias and drift)

and the fit: nonlinear least squares of the gyro's rate on the model over every run, the bias and drift of
each run projected out. Frequencies start from a scan of each term over a log grid (a lightly damped mode
fits only near its own frequency), then scipy's least_squares refines all of them together; standard errors
from its Jacobian and the residual's variance (white-residual errors). A term the data do not support is
switched off (``Fit.on``): the cost rises by less than ``SUPPORT`` residual variances without it, or its
deflection on the runs is below ``NEGLIGIBLE``; the bias filter then drops the FK error states it implied
(``Identification.fuzzy_ekf``). The runs and logs are in identify_log (re-exported here), the noise terms (the
gyro's ARW, bias instability and rate random walk, the FK's white error) in identify_noise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import optimize, signal

from gyroalign import calibration, experiments, system
from gyroalign.identify_log import (  # noqa: F401
    COLUMNS,
    COSIM,
    MIN_REST,
    MIN_TIME,
    RUNS,
    SEED,
    STOP_TIME,
    UNITS,
    IdentifyError,
    Log,
    check_log,
    log_of,
    read_log,
    rest_log,
    rest_samples,
    rig_logs,
    write_log,
)
from gyroalign.identify_noise import PHI, bias_terms, fk_white, noise_density
from gyroalign.scoring import RAD_TO_DEG
from gyroalign.thesis import alignment
from gyroalign_components.gyro import analog
from gyroalign_components.platform import kinematics as kin
from gyroalign_components.platform.core import Platform
from gyroalign_components.platform.servo import second_order

DT = system.DT
JOINTS = ("l1", "l2", "l3", "s1", "s2", "s3")
MODES = ("roll", "pitch", "yaw")
T_SCALES = np.geomspace(0.4, 12.0, 116)  # the transmissions' frequencies' common factor: 3 % steps
M_SCALES = np.geomspace(0.4, 6.0, 92)  # the plate modes'
LOCAL = np.geomspace(0.9, 1.1, 15)  # one frequency alone about its start: 1.4 % steps
FINE = np.geomspace(0.97, 1.03, 13)  # then at the design's damping: 0.5 % steps
B_SCALES = np.array([0.0, 0.1, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0])  # the plays' common factor
F_REF, B_REF = 5.0, 0.3e-3  # Hz, m: where a design value is 0 (none), the scan's reference
ZETA_SCAN = 0.05  # every damping ratio while scanning: a wider resonance, a wider basin (the fit refines it)
F_MIN, F_MAX = 0.5, 45.0  # Hz: the frequencies' range (the Platform's lowest; below the 10 ms step's Nyquist)
SUPPORT = 100.0  # a term stays if dropping it raises the cost by more than this many residual variances (the
# residual is not white, the model not exact: the formal errors are several times too small, so not 25, 5 SE)
NEGLIGIBLE = 2e-6  # rad: a term whose RMS rotation of the plate on the runs is below this is switched off
MIN_MOTION = 5e-3  # m/s: the RMS joint speed over the logs below which its transmission is not excited
BAND = 2.0  # Hz: the FK's ringing lies above (the shaping state's band), its quasi-static error below
GOOD = 1.1  # a refined start that leaves at most this times the gyro's noise at rest is taken
CONVERGED = 1.3  # a fit whose residual SD exceeds the gyro's noise at rest by more than this found no model
SETTLE = 300  # samples after a log's rest before its residual counts for the FK's white error (the start)
TUNED = Platform().p  # the platform experiments.BEST_KF was tuned on (the design values BEST_PLATFORM takes)


@dataclass
class Run:
    """A Log prepared for the fit: the nominal FK of the encoders and its linearisation."""

    q: np.ndarray  # (n, 6) encoder values
    v: np.ndarray  # (n, 6) their velocity at the step ends (central differences)
    omega: np.ndarray  # (n, 3) the FK attitude's step-mean body rate (0 at k = 0)
    L: np.ndarray  # (n, 3, 6) body rotation per joint displacement at the FK pose
    y: np.ndarray  # (n, 3) the gyro's rate, aligned
    basis: np.ndarray  # (n, 2) bias and drift regressors
    cache: dict  # (j, b) -> play(...), (j, b, f, ζ) -> joint_deflection(...)


def prepare(log: Log, align_matrix: np.ndarray, design: dict | None = None) -> Run:
    """The FK of the encoders on the nominal geometry of ``design`` (Platform parameters), its body rate and
    joint-to-body-rotation map L_k = E⁻¹(φ,θ)·∂[φ θ ψ]/∂q, and the aligned gyro rate."""
    plat = Platform(**(design or {}))
    geom, q = plat.nominal, np.asarray(log.q_meas, float)
    fk = kin.ForwardKinematics(geom, 1e-12, 50)
    X, _, ok = fk.solve(q[0].tolist(), plat.home)
    if not ok:
        raise IdentifyError("q_meas", q[0], "the first encoder sample has no pose on the nominal geometry")
    fk.start(X, q[0].tolist())
    poses, jac = [], []
    for k, qk in enumerate(q.tolist()):
        X, _, ok = fk.track(qk)
        if not ok:
            raise IdentifyError("q_meas", q[k], f"row {k}: no pose on the nominal geometry")
        poses.append(X)
        jac.append(kin.jacobian_analytic(geom, X, qk))
    P = np.array(poses)
    dX = -np.linalg.inv(np.array(jac)) * np.array([kin.joint_jacobian_diagonal(r) for r in q.tolist()])[:, None, :]
    cf, sf, st = np.cos(P[:, 3]), np.sin(P[:, 3]), np.sin(P[:, 4])
    ct = np.cos(P[:, 4])
    Einv = np.zeros((len(q), 3, 3))  # [p q r] = E⁻¹ [φ̇ θ̇ ψ̇] (kinematics.body_rates)
    Einv[:, 0, 0], Einv[:, 0, 2] = 1.0, -st
    Einv[:, 1, 1], Einv[:, 1, 2] = cf, sf * ct
    Einv[:, 2, 1], Einv[:, 2, 2] = -sf, cf * ct
    L = Einv @ dX[:, 3:6, :]
    R = [kin.rotation(*X[3:6]) for X in poses]
    omega = np.array([[0.0] * 3] + [_rotation_rate(a, b) for a, b in zip(R[:-1], R[1:])])
    v = np.gradient(q, DT, axis=0)
    t = np.asarray(log.time, float) - log.time[0]
    y = np.asarray(log.rate, float) @ np.asarray(align_matrix, float).T
    return Run(q, v, omega, L, y, np.column_stack([np.ones_like(t), t - t.mean()]), {})


def _rotation_rate(A, B) -> list[float]:
    from gyroalign_components.platform.core import rotation_rate

    return rotation_rate(A, B, DT)


def play(q: np.ndarray, v: np.ndarray, b: float) -> tuple[np.ndarray, np.ndarray]:
    """The play operator of width b on one encoder's values q (centred at q_0): q_B = clip(q_B, q − b/2, q + b/2),
    v_B = v while dragged, 0 in the gap (transmission.py). Returns (q_B − q, v_B)."""
    h, qb = 0.5 * b, float(q[0])
    d, vb = np.zeros(len(q)), np.zeros(len(q))
    for k, (qk, vk) in enumerate(zip(q.tolist(), v.tolist())):
        if qb < qk - h:
            qb, vb[k] = qk - h, vk
        elif qb > qk + h:
            qb, vb[k] = qk + h, vk
        elif h == 0.0:
            vb[k] = vk
        d[k] = qb - qk
    return d, vb


def mode_filter(f: float, zeta: float):
    """(b, a) of x_k = Φ x_k−1 + Γ u_k, output x's first element, for ẍ + 2ζωẋ + ω²x = −u at T (second_order)."""
    (Phi,), (Gam,) = second_order(np.array([2.0 * math.pi * f]), np.array([zeta]), -np.ones(1), DT)
    (a00, a01), (a10, a11) = Phi
    b0, b1 = Gam
    return np.array([b0, a01 * b1 - a11 * b0]), np.array([1.0, -(a00 + a11), a00 * a11 - a01 * a10])


def _deflection(x: np.ndarray, f: float, zeta: float) -> np.ndarray:
    """The deflection of a mode (f, ζ) driven by the accelerations x (n, ...) along axis 0; 0 if f is 0 (off)."""
    if f == 0.0:
        return np.zeros_like(x)
    b, a = mode_filter(f, zeta)
    return signal.lfilter(b, a, x, axis=0)


def _rate(theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """The step-mean body rate a small rotation θ (n, 3) of the plate adds: Δθ/T + ω × θ_k−1 (0 at k = 0)."""
    d = np.zeros_like(theta)
    d[1:] = (theta[1:] - theta[:-1]) / DT + np.cross(omega[1:], theta[:-1])
    return d


@dataclass
class Mechanism:
    """What the FK compensations and the filter need, per actuator (play b m, frequency f Hz, damping ζ) and
    per plate mode (frequency, damping); a frequency or play of 0: that term off."""

    play: np.ndarray  # (6,)
    frequency: np.ndarray  # (6,)
    damping: np.ndarray  # (6,)
    mode_frequency: np.ndarray  # (3,)
    mode_damping: np.ndarray  # (3,)

    def vector(self) -> np.ndarray:
        return np.concatenate([self.play, self.frequency, self.damping, self.mode_frequency, self.mode_damping])

    @classmethod
    def of(cls, x) -> Mechanism:
        x = np.asarray(x, float)
        return cls(x[0:6].copy(), x[6:12].copy(), x[12:18].copy(), x[18:21].copy(), x[21:24].copy())


def joint_deflection(run: Run, j: int, b: float, f: float, zeta: float) -> np.ndarray:
    """q_L − q_meas of actuator j (n,): the play's offset q_B − q plus the compliance e (cached per run)."""
    key = (j, b, f, zeta)
    if key not in run.cache:
        if (j, b) not in run.cache:
            run.cache[j, b] = play(run.q[:, j], run.v[:, j], b)
        d, vb = run.cache[j, b]
        acc = np.zeros(len(vb))
        acc[1:] = np.diff(vb) / DT
        run.cache[key] = d + _deflection(acc, f, zeta)
    return run.cache[key]


def rotation(run: Run, m: Mechanism, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(θ_T, Vη): the plate's rotation (n, 3) by the transmissions and by the plate's modes (module docstring)."""
    dq = np.column_stack([joint_deflection(run, j, float(m.play[j]), float(m.frequency[j]), float(m.damping[j]))
                          for j in range(6)])
    theta_T = np.einsum("kij,kj->ki", run.L, dq)
    w = run.omega + _rate(theta_T, run.omega)
    a = _acceleration(w) @ V  # Vᵀα per row
    eta = np.column_stack([_deflection(a[:, s], m.mode_frequency[s], m.mode_damping[s]) for s in range(3)])
    return theta_T, eta @ V.T


def _acceleration(w: np.ndarray) -> np.ndarray:
    """α_k = (ω_k − ω_k−1)/T of the rates at the step ends, each the mean of the step means either side (n, 3)."""
    w_end = w.copy()
    w_end[:-1] = 0.5 * (w[:-1] + w[1:])
    alpha = np.zeros_like(w_end)
    alpha[1:] = np.diff(w_end, axis=0) / DT
    return alpha


def predicted(run: Run, m: Mechanism, V: np.ndarray) -> np.ndarray:
    """The gyro's rate the model predicts (n, 3): the FK's body rate plus the mechanism's, through the gyro's
    40 Hz analogue low pass (alignment.lowpassed), before bias and noise."""
    theta_T, delta = rotation(run, m, V)
    return lowpassed(run.omega + _rate(theta_T + delta, run.omega))


def lowpassed(w: np.ndarray, bandwidth: float = alignment.BANDWIDTH) -> np.ndarray:
    """alignment.lowpassed as a filter: y_k = φ y_k−1 + γ w_k, y_0 = w_0 (the gyro's first-order low pass)."""
    Phi, Gam = analog.discretise(1, [bandwidth] * 3, [1.0] * 3, DT)
    phi, gam = float(Phi[0, 0]), float(Gam[0, 0])
    return signal.lfilter([gam], [1.0, -phi], w, axis=0, zi=phi * w[:1])[0]


def residual(runs: list[Run], m: Mechanism, V: np.ndarray) -> np.ndarray:
    """The gyro's rate less the model's, each run's bias and drift per axis projected out; flat (Σn·3,)."""
    out = []
    for run in runs:
        r = run.y - predicted(run, m, V)
        coef, *_ = np.linalg.lstsq(run.basis, r, rcond=None)
        out.append((r - run.basis @ coef)[1:].ravel())
    return np.concatenate(out)


LOWER = Mechanism(np.zeros(6), np.full(6, F_MIN), np.full(6, 0.002), np.full(3, F_MIN), np.full(3, 0.002)).vector()
UPPER = Mechanism(np.full(6, 5e-3), np.full(6, F_MAX), np.ones(6), np.full(3, F_MAX), np.ones(3)).vector()
SCALE = Mechanism(np.full(6, 1e-5), np.full(6, 0.01), np.full(6, 1e-3), np.full(3, 0.01), np.full(3, 1e-3)).vector()
TERMS = tuple([("play", j, [j]) for j in range(6)] + [("transmission", j, [6 + j, 12 + j]) for j in range(6)]
              + [("mode", s, [18 + s, 21 + s]) for s in range(3)])  # (kind, index, positions in the vector)


def cost(runs: list[Run], m: Mechanism, V: np.ndarray) -> float:
    """Σ residual² (rad²/s²)."""
    r = residual(runs, m, V)
    return float(r @ r)


def _best(runs: list[Run], V: np.ndarray, candidates) -> np.ndarray:
    """The candidate mechanism vector of least cost."""
    candidates = list(candidates)
    return candidates[int(np.argmin([cost(runs, Mechanism.of(x), V) for x in candidates]))]


def _scaled(x: np.ndarray, idx, ref: np.ndarray, scales):
    """x with the elements idx set to ref × each of the scales in turn (within the bounds)."""
    for s in scales:
        y = x.copy()
        y[idx] = np.clip(ref * s, LOWER[idx], UPPER[idx])
        yield y


PLAYS, TRANSMISSIONS, PLATE = slice(0, 6), slice(6, 12), slice(18, 21)
ORDERS = (("plays", "transmissions", "modes", "plays"),  # the scans' orders, each tried (scan)
          ("transmissions", "modes", "plays", "transmissions"),
          ("plays+", "both", "transmissions", "modes", "transmissions", "modes", "plays"))


def scan(runs: list[Run], design: Mechanism, V: np.ndarray) -> list[np.ndarray]:
    """The fit's starts, from the design values, by scans of common factors: the plays' over B_SCALES (of the
    design's, or B_REF where it has none; ``plays+`` from 0.5 on, since without play nothing rings, which fits
    wrong frequencies best), the transmissions' frequencies' over T_SCALES, the plate modes' over M_SCALES,
    ``both`` together over T_SCALES, in each of the ORDERS; then each frequency alone over LOCAL; every damping
    ZETA_SCAN; then each frequency alone over FINE at the design's damping. The design itself and one start per
    order, least cost first. A lightly damped mode fits only near its own frequency: a local fit needs a start
    within a few per cent, and which scan comes first decides where the others land."""
    given = design.vector()
    x0 = given.copy()
    x0[12:18] = x0[21:24] = ZETA_SCAN
    f_T = np.where(x0[TRANSMISSIONS] > 0, x0[TRANSMISSIONS], F_REF)
    f_M = np.where(x0[PLATE] > 0, x0[PLATE], F_REF)
    b = np.where(x0[PLAYS] > 0, x0[PLAYS], B_REF)
    steps = {"plays": (PLAYS, b, B_SCALES), "plays+": (PLAYS, b, B_SCALES[B_SCALES >= 0.5]),
             "transmissions": (TRANSMISSIONS, f_T, T_SCALES), "modes": (PLATE, f_M, M_SCALES),
             "both": (np.r_[6:12, 18:21], np.concatenate([f_T, f_M]), T_SCALES)}
    starts = [given]  # the machine as designed
    for order in ORDERS:
        x = x0.copy()
        for step in order:
            x = _best(runs, V, _scaled(x, *steps[step]))
        for i in list(range(6, 12)) + list(range(18, 21)):
            x = _best(runs, V, _scaled(x, slice(i, i + 1), x[i:i + 1], LOCAL))
        x[12:18], x[21:24] = given[12:18], given[21:24]  # the design's damping: sharper, so finer steps
        for i in list(range(6, 12)) + list(range(18, 21)):
            x = _best(runs, V, _scaled(x, slice(i, i + 1), x[i:i + 1], FINE))
        starts.append(x)
    return sorted(starts, key=lambda x: cost(runs, Mechanism.of(x), V))


@dataclass
class Fit:
    """The identified mechanism, the standard error of each element (0 where switched off), the residual SD
    (rad/s), the samples, and per term (kind, index) its support: the rise of the cost without it in residual
    variances, and the RMS rotation of the plate it makes on the runs (rad)."""

    mechanism: Mechanism
    se: Mechanism
    sigma: float
    n: int
    support: dict
    size: dict

    def on(self, kind: str, index: int) -> bool:
        """Whether the term is kept (identified and supported by the data)."""
        return self.support[kind, index] >= SUPPORT and self.size[kind, index] >= NEGLIGIBLE


def refine(runs: list[Run], m: Mechanism, V: np.ndarray, active: np.ndarray) -> tuple[Mechanism, np.ndarray, float]:
    """least_squares on the active elements of the mechanism from m: (mechanism, standard errors, σ)."""
    x0 = m.vector()
    idx = np.flatnonzero(active)

    def res(z):
        x = x0.copy()
        x[idx] = z
        return residual(runs, Mechanism.of(x), V)

    sol = optimize.least_squares(res, np.clip(x0[idx], LOWER[idx], UPPER[idx]), bounds=(LOWER[idx], UPPER[idx]),
                                 x_scale=SCALE[idx], diff_step=1e-4, xtol=1e-6, ftol=1e-8)
    x = x0.copy()
    x[idx] = sol.x
    n = sol.fun.size
    sigma2 = float(sol.fun @ sol.fun) / (n - idx.size)
    se = np.zeros_like(x)
    J = sol.jac
    var = np.diag(np.linalg.pinv(J.T @ J)) * sigma2
    se[idx] = np.sqrt(np.where(var >= 0.0, var, np.nan))  # NaN: not determined by these data
    return Mechanism.of(x), se, math.sqrt(sigma2)


def _without(m: Mechanism, positions) -> Mechanism:
    """m with one term off (its play or frequency 0)."""
    x = m.vector()
    x[positions[0]] = 0.0
    return Mechanism.of(x)


def term_support(runs: list[Run], m: Mechanism, V: np.ndarray, sigma: float) -> tuple[dict, dict]:
    """Per term: (cost without it − cost with it)/σ², and the RMS of the plate rotation it makes (rad)."""
    c0 = cost(runs, m, V)
    rot = [sum(rotation(run, m, V)) for run in runs]
    support, size = {}, {}
    for kind, i, pos in TERMS:
        off = _without(m, pos)
        support[kind, i] = (cost(runs, off, V) - c0) / sigma**2
        diff = np.concatenate([r - sum(rotation(run, off, V)) for r, run in zip(rot, runs)])
        size[kind, i] = float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))
    return support, size


def fit(runs: list[Run], V: np.ndarray, start: Mechanism, noise: float) -> Fit:
    """Scan, refine every term from the scan's starts in turn until one leaves at most GOOD × ``noise`` (the
    gyro's per-sample SD at rest; the least of them else), drop the terms the data do not support (Fit.on),
    refine the rest."""
    active = np.ones(24, bool)
    best = None
    for x in scan(runs, start, V):
        m, se, sigma = refine(runs, Mechanism.of(x), V, active)
        if best is None or sigma < best[2]:
            best = m, se, sigma
        if sigma <= GOOD * noise:
            break
    m, se, sigma = best
    support, size = term_support(runs, m, V, sigma)
    f = Fit(m, Mechanism.of(se), sigma, sum(len(r.q) for r in runs), support, size)
    off = [pos for kind, i, pos in TERMS if not f.on(kind, i)]
    if off:
        x = m.vector()
        for pos in off:
            x[pos[0]] = 0.0
            active[pos] = False
        m, se, sigma = refine(runs, Mechanism.of(x), V, active)
        f = Fit(m, Mechanism.of(se), sigma, f.n, support, size)
    for run in runs:
        run.cache.clear()
    return f


def ringing(runs: list[Run], m: Mechanism, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The FK's ringing the mechanism m makes on the runs, per axis: the SD (rad) of the plate's rotation above
    BAND, and its mean frequency (Hz, power-weighted), from its periodogram."""
    power, weighted = np.zeros(3), np.zeros(3)
    for run in runs:
        theta = sum(rotation(run, m, V))
        spec = np.abs(np.fft.rfft(theta - theta.mean(axis=0), axis=0))**2
        f = np.fft.rfftfreq(len(theta), DT)
        band = f > BAND
        power += spec[band].sum(axis=0) * 2.0 / len(theta)**2
        weighted += (f[band, None] * spec[band]).sum(axis=0) * 2.0 / len(theta)**2
    return np.sqrt(power / len(runs)), np.divide(weighted, power, out=np.zeros(3), where=power > 0)


@dataclass
class Identification:
    """What ``identify`` found: the fit, the gyro's angle random walk (rad/√s) and its SE, the FK's ringing
    (SD rad, mean frequency Hz per axis) of the identified mechanism and of the one experiments.BEST_KF was
    tuned on, on the same runs, the FK's white error (rad per axis) and its SE (identify_noise.fk_white), and
    the gyro's bias terms from a long rest (identify_noise.bias_terms; empty without one)."""

    fit: Fit
    arw: np.ndarray
    arw_se: np.ndarray
    ringing: tuple
    tuned_ringing: tuple
    white: np.ndarray = field(default_factory=lambda: np.zeros(3))
    white_se: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bias: dict = field(default_factory=dict)

    def platform(self) -> dict:
        """The FK compensations: fk_backlash (m), fk_compliance (Hz), fk_mode (Hz) of the terms kept, 0 (off)
        for the others."""
        m, f = self.fit.mechanism, self.fit
        return {"fk_backlash": [float(m.play[j]) if f.on("play", j) else 0.0 for j in range(6)],
                "fk_compliance": [float(m.frequency[j]) if f.on("transmission", j) else 0.0 for j in range(6)],
                "fk_mode": [float(m.mode_frequency[s]) if f.on("mode", s) else 0.0 for s in range(3)]}

    def fuzzy_ekf(self) -> dict:
        """experiments.BEST_KF fitted to the identified mechanism: the gyro's ARW measured (and its bias
        instability, correlation time and rate random walk, if a rest log gave them); on an axis without FK
        ringing (no shaping state) the FK's white error: the measured level (at most the tuned one) where it
        exceeds the gyro's attitude noise per step N√T, else fk_error_rest, so the filter follows the FK and
        only tracks the bias (the tuned fk_error covers a ringing FK: on a stiff machine it made the filter
        follow the gyro's noise, 1.2–1.9× the FK's RMS on the still axes; the measured 0.0012° still left up
        to +0.2 % on some axes, where N√T = 0.005°); the shaping state's
        SD scaled by the ringing's SD against the tuned platform's on the same runs and its frequency by the
        ringing's mean frequency against the tuned one's (per axis; no ringing: no state); the ringing lines
        at slider s1's identified frequency and damping (none if that transmission is off)."""
        kf = experiments.BEST_KF
        (sd, fm), (sd0, fm0) = self.ringing, self.tuned_ringing
        level = np.divide(sd, sd0, out=np.zeros(3), where=sd0 > 0)
        freq = np.clip(np.divide(fm, fm0, out=np.zeros(3), where=fm0 > 0) * kf["fk_colour_frequency"],
                       F_MIN, F_MAX)
        shaped = sd > NEGLIGIBLE
        j, m = experiments.SLIDER, self.fit.mechanism
        line = self.fit.on("transmission", j)
        gains = experiments.ring_gains(kf) if line else [0.0] * 3
        lines = experiments.ring_lines(gains)
        if line:
            lines["fk_ring_frequency"] = [[float(m.frequency[j]) if g > 0 else 0.0 for g in row]
                                          for row in lines["fk_ring_frequency"]]
            lines["fk_ring_damping"] = [[float(m.damping[j])] * 3] * 3
        fused = self.white > self.arw * math.sqrt(DT)  # the gyro's attitude noise per step: below it, no gain
        fk_error = np.where(shaped, kf["fk_error"], np.where(fused, np.minimum(self.white, kf["fk_error"]),
                                                             kf["fk_error_rest"])).tolist()
        bias = {k: self.bias[k] for k in ("bias_instability", "bias_corr_time", "rrw") if k in self.bias}
        return {**kf, "arw": self.arw.tolist(), "fk_error": fk_error, **bias,
                "fk_colour": np.where(shaped, np.asarray(kf["fk_colour"]) * level, 0.0).tolist(),
                "fk_colour_frequency": np.where(shaped, freq, 0.0).tolist(), **lines}

    def parameters(self) -> dict:
        """{platform: the FK compensations, fuzzy_ekf: the bias filter}: what the best chain takes."""
        return {"platform": self.platform(), "fuzzy_ekf": self.fuzzy_ekf()}

    def report(self) -> str:
        """Each term's value ± SE, its support and size, kept or off; the ARW; the ringing."""
        m, se, f = self.fit.mechanism, self.fit.se, self.fit
        lines = [f"residual SD {f.sigma * RAD_TO_DEG:.4f} °/s over {f.n} samples"]
        for j, name in enumerate(JOINTS):
            lines.append(f"{name}: play {m.play[j] * 1e3:.4f} ± {se.play[j] * 1e3:.4f} mm "
                         f"({_state(f, 'play', j)}); transmission {m.frequency[j]:.3f} ± {se.frequency[j]:.3f} Hz, "
                         f"ζ {m.damping[j]:.4f} ± {se.damping[j]:.4f} ({_state(f, 'transmission', j)})")
        for s, name in enumerate(MODES):
            lines.append(f"plate mode {name}: {m.mode_frequency[s]:.3f} ± {se.mode_frequency[s]:.3f} Hz, "
                         f"ζ {m.mode_damping[s]:.4f} ± {se.mode_damping[s]:.4f} ({_state(f, 'mode', s)})")
        lines.append("gyro ARW: " + ", ".join(f"{a * RAD_TO_DEG:.4f} ± {e * RAD_TO_DEG:.4f}"
                                              for a, e in zip(self.arw, self.arw_se)) + " °/√s")
        if self.bias:
            b, h = self.bias, RAD_TO_DEG * 3600.0
            pm = ", ".join
            lines.append(f"gyro bias from {b['rest']:.0f} s of rest (Allan): instability "
                         + pm(f"{v * h:.1f} ± {e * h:.1f}" for v, e in zip(b["bias_instability"],
                                                                          b["bias_instability_se"]))
                         + " °/h, correlation time "
                         + pm(f"{v:.1f} ± {e:.1f}" for v, e in zip(b["bias_corr_time"], b["bias_corr_time_se"]))
                         + " s, RRW " + pm(f"{v * RAD_TO_DEG:.2e} ± {e * RAD_TO_DEG:.1e}"
                                           for v, e in zip(b["rrw"], b["rrw_se"])) + " °/s/√s")
        lines.append("FK white error beyond the gyro's noise (roll, pitch, yaw): " + ", ".join(
            f"{v * RAD_TO_DEG:.4f} ± {e * RAD_TO_DEG:.4f}°" for v, e in zip(self.white, self.white_se)))
        (sd, fm), (sd0, fm0) = self.ringing, self.tuned_ringing
        lines.append("FK ringing above 2 Hz (roll, pitch, yaw): " + ", ".join(
            f"{a * RAD_TO_DEG:.4f}° at {b:.2f} Hz" for a, b in zip(sd, fm)) + "; the tuned platform's: " + ", ".join(
            f"{a * RAD_TO_DEG:.4f}° at {b:.2f} Hz" for a, b in zip(sd0, fm0)))
        return "\n".join(lines)


def _state(f: Fit, kind: str, i: int) -> str:
    return (f"{'kept' if f.on(kind, i) else 'off'}: support {f.support[kind, i]:.3g} residual variances, "
            f"rotation {f.size[kind, i] * RAD_TO_DEG:.2g}° RMS")


def design_mechanism(design: dict | None = None) -> Mechanism:
    """The Platform's mechanism parameters (its defaults, with ``design`` on top)."""
    p = Platform(**(design or {})).p
    return Mechanism(p["backlash"], p["transmission_frequency"], p["transmission_damping"], p["mode_frequency"],
                     p["mode_damping"])


def check_excitation(runs: list[Run]) -> None:
    """IdentifyError naming the first joint whose RMS speed over the runs is below MIN_MOTION: its play and
    transmission cannot be identified (the yaw sine moves the sliders, the roll and pitch sines the legs)."""
    speed = np.sqrt(np.mean(np.vstack([r.v for r in runs])**2, axis=0))
    for j in np.flatnonzero(speed < MIN_MOTION):
        raise IdentifyError(f"excitation of {JOINTS[j]}", float(speed[j]),
                            f"m/s RMS: too little motion for its play and transmission (>= {MIN_MOTION} m/s); "
                            "add a run that moves it (the yaw sine moves the sliders)")


def moving_residual(runs: list[Run], logs: list[Log], m: Mechanism, V: np.ndarray) -> np.ndarray:
    """The gyro's rate less the model's (n, 3), each run's bias and drift projected out, from SETTLE samples
    after each log's rest on."""
    out = []
    for run, log in zip(runs, logs):
        r = run.y - predicted(run, m, V)
        coef, *_ = np.linalg.lstsq(run.basis, r, rcond=None)
        out.append((r - run.basis @ coef)[rest_samples(log) + SETTLE:])
    return np.vstack(out)


def identify(logs: list[Log], design: dict | None = None, align_matrix=None,
             rest: list[Log] = ()) -> Identification:
    """Identify the mechanism from the logs (module docstring): ``design`` the Platform parameters of the
    machine's nominal geometry, mode axes and design values (the fit's start; defaults: the Platform's),
    ``align_matrix`` the gyro's K̂⁻¹ (default: calibration.FULL, ``gyroalign align``), ``rest`` logs of the
    platform standing still (the longest, >= identify_noise.MIN_ALLAN s, gives the gyro's bias instability and
    rate random walk; none: the filter keeps BEST_KF's)."""
    A = calibration.read(calibration.FULL)["compensator"]["align_matrix"] if align_matrix is None else align_matrix
    for i, log in enumerate(logs):
        check_log(log, f"log {i + 1}")
    for i, log in enumerate(rest):
        check_log(log, f"rest log {i + 1}")
    bias = bias_terms(list(rest), A) if rest else {}
    runs = [prepare(log, A, design) for log in logs]
    check_excitation(runs)
    V = np.array(Platform(**(design or {})).mode_axes).reshape(3, 3)
    arw, arw_se = noise_density(logs, A)
    noise = float(np.sqrt(np.mean(arw**2) / DT * (1.0 - PHI) / (1.0 + PHI)))  # the gyro's per-sample SD
    f = fit(runs, V, design_mechanism(design), noise)
    if f.sigma > CONVERGED * noise:
        raise IdentifyError("fit", f.sigma, f"rad/s residual SD, {f.sigma / noise:.2f} times the gyro's noise at rest "
                            f"(> {CONVERGED}): the fit found no model of these logs; give design values closer to "
                            "the machine's (identify(design=...))")
    white = fk_white(moving_residual(runs, logs, f.mechanism, V), arw, arw_se)
    out = Identification(f, arw, arw_se, ringing(runs, f.mechanism, V), ringing(runs, design_mechanism(), V),
                         *white, bias)
    for run in runs:
        run.cache.clear()
    return out


def write(ident: Identification, path) -> Path:
    """The identified parameters as one .ssv (calibration.write) that the best chain takes
    (``gyroalign simulate best_pitch_sin --ssv PATH``)."""
    return calibration.write(Path(path), ident.parameters(),
                             f"identified from encoders and gyro (gyroalign identify, {ident.fit.n} samples)")
