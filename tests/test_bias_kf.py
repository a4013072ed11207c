"""The bias-augmented filters of the estimator FMU (components/fuzzy_ekf/bias_kf.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gyroalign_components.common.rotation import euler_rate_matrix, wrap_angle
from gyroalign_components.fuzzy_ekf.core import FuzzyEKF

OUT = {n: i for i, n in enumerate(FuzzyEKF.output_names())}
EST, BIAS = slice(OUT["att_est[1]"], OUT["att_est[1]"] + 3), slice(OUT["bias_est[1]"], OUT["bias_est[1]"] + 3)
DEG = math.pi / 180.0


def motion(n: int, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Body rates of a three-axis sine motion and the attitude the filter's own Euler step integrates
    them to (a ← a + T·E(a)ω), so that a noise-free measurement is exact for the model."""
    t = np.arange(n) * T
    w = np.column_stack([0.2 * np.sin(1.3 * t), 0.15 * np.sin(0.7 * t + 1.0), 0.1 * np.cos(0.4 * t)])
    att = np.zeros((n, 3))
    a = np.zeros(3)
    for k in range(n):
        a = a + T * euler_rate_matrix(a[0], a[1]) @ w[k]
        att[k] = a
    return w, att


@pytest.mark.parametrize("filt", ["bias_kf", "adaptive_bias_kf"])
def test_constant_bias_is_recovered_on_a_noise_free_run(filt):
    T, n = 0.01, 12000
    b = np.array([0.01, -0.02, 0.005])  # rad/s
    w, att = motion(n, T)
    f = FuzzyEKF(filter=filt, fk_error=[0.01 * DEG] * 3, bias_sigma0=[0.05] * 3)
    for k in range(n):
        y = f.step(k * T, T, np.r_[w[k] + b, att[k], 1.0])
    assert np.max(np.abs(y[BIAS] - b)) < 1e-6
    assert np.max(np.abs(y[EST] - att[-1])) < 1e-8


@pytest.mark.parametrize("kw", [{"filter": "bias_kf", "fk_colour": [0.05 * DEG] * 3, "fk_colour_frequency": [4.5] * 3,
                                 "scale_error": [0.02] * 3},
                                {"filter": "bias_kf", "fk_colour": [0.1 * DEG] * 3, "fk_colour_order": 2,
                                 "fk_colour_frequency": [6.0, 4.5, 0.0], "fk_colour_damping": [0.4] * 3},
                                {"filter": "adaptive_bias_kf", "adapt_time": [1.0, 5.0, 30.0]},
                                {"filter": "bias_kf", "fk_lead": [0.003, 0.002, 0.001],
                                 "fk_error_rest": [0.002 * DEG] * 3, "fk_error_rate": [0.006, 0.008, 0.012],
                                 "fk_lead_threshold": 0.1 * DEG},
                                {"filter": "bias_kf", "fk_delay": [0.0025, 0.013, 0.0], "fk_error_rate": [0.008] * 3}])
def test_covariance_stays_symmetric_positive_definite_over_an_hour(kw):
    """1 h at 0.1 s (36 000 steps), noisy rates and FK, biases drifting: P symmetric to 1e-12 relative,
    every eigenvalue > 0, at every 100th step."""
    T, n = 0.1, 36000
    rng = np.random.default_rng(3)
    w, att = motion(n, T)
    drift = np.cumsum(rng.normal(0.0, 1e-5, (n, 3)), axis=0)
    f = FuzzyEKF(**kw)
    for k in range(n):
        u = np.r_[w[k] + drift[k] + rng.normal(0.0, 0.003, 3), att[k] + rng.normal(0.0, 0.002, 3), 1.0]
        f.step(k * T, T, u)
        if k % 100 == 99:
            P = f.kf.P
            assert np.max(np.abs(P - P.T)) <= 1e-12 * np.max(np.abs(P))
            assert np.min(np.linalg.eigvalsh(P)) > 0.0
    assert np.all(np.abs(f.kf.x[3:6] - drift[-1]) < 0.01)  # and it still tracks the biases


@pytest.mark.parametrize("f, zeta, T", [(4.5, 0.15, 0.01), (3.0, 0.4, 0.1), (12.0, 0.05, 0.005)])
def test_resonator_is_the_exact_sampled_oscillator_of_unit_band_pass_sd(f, zeta, T):
    """Φ_c is scipy's e^{A T} of r̈ + 2ζω ṙ + ω² r = w, and Q_c keeps the sampled process at P_c =
    diag(1, ω²) (scipy's discrete Lyapunov solution): the band-pass output ṙ/ω has unit SD."""
    from scipy.linalg import expm, solve_discrete_lyapunov

    from gyroalign_components.fuzzy_ekf.bias_kf import resonator
    w = 2 * math.pi * f
    Phi, Qc, C = resonator(f, zeta, T)
    np.testing.assert_allclose(Phi, expm(np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]]) * T), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(solve_discrete_lyapunov(Phi, Qc), np.diag([1.0, w * w]), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(C, [0.0, 1.0 / w])
    assert np.min(np.linalg.eigvalsh(Qc)) > 0.0


@pytest.mark.parametrize("f, zeta", [(6.0, 0.4), (4.5, 0.15)])
def test_two_resonators_in_series_are_a_steeper_band_pass_of_unit_sd(f, zeta):
    """Order 2: Φ_c is scipy's e^{A T} of the two resonators in series (the second driven by 2ζω ṙ_1), Q_c
    keeps the sampled process stationary with C P_c Cᵀ = 1 (scipy's discrete Lyapunov solution), Q_c is
    positive definite, and the output's spectrum, |C (jω' − A)⁻¹ B|², is the single resonator's squared
    (unit gain at f_c): below f_c it falls twice as steeply."""
    from scipy.linalg import expm, solve_discrete_lyapunov

    from gyroalign_components.fuzzy_ekf.bias_kf import resonator
    T, w = 0.01, 2 * math.pi * f
    Phi, Qc, C = resonator(f, zeta, T, order=2)
    R = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
    A = np.block([[R, np.zeros((2, 2))], [np.array([[0.0, 0.0], [0.0, 2 * zeta * w]]), R]])
    np.testing.assert_allclose(Phi, expm(A * T), rtol=1e-10, atol=1e-12)
    P = solve_discrete_lyapunov(Phi, Qc)
    assert abs(C @ P @ C - 1.0) < 1e-9
    assert np.min(np.linalg.eigvalsh(Qc)) > 0.0
    B = np.array([0.0, 1.0, 0.0, 0.0])
    for fr in (0.5, 2.0, f, 12.0):
        s = 2j * math.pi * fr
        one = s / (s * s + 2 * zeta * w * s + w * w)  # ṙ_1 per unit w
        two = C @ np.linalg.solve(s * np.eye(4) - A, B)
        np.testing.assert_allclose(abs(two), abs(one) ** 2 * 2 * zeta * w / w, rtol=1e-9)


def test_two_resonators_at_the_lowest_frequencies_have_a_positive_semidefinite_q():
    """0.5–0.75 Hz, every width: the rounding of P_c − Φ_c P_c Φ_cᵀ gave eigenvalues of −1e-13 relative there;
    Q_c is positive semi-definite to 1e-18 relative."""
    from gyroalign_components.fuzzy_ekf.bias_kf import resonator
    for f in (0.5, 0.6, 0.73):
        for zeta in (0.01, 0.1, 1.0, 10.0):
            lam = np.linalg.eigvalsh(resonator(f, zeta, 0.01, order=2)[1])
            assert lam[0] >= -1e-18 * lam[-1], (f, zeta, lam)


def test_shaping_state_takes_a_band_pass_fk_error_out():
    """FK = truth + a 0.1° tone at 4.5 Hz (the transmissions' ringing) + 0.01° white, the gyro with 0.05 °/√s
    angle random walk: the plain filter (fk_error 0.01°) follows the tone; with the resonant shaping state at
    4.5 Hz (σ_c 0.1°) the gyro carries that band and the error is under a half on every axis."""
    T, n = 0.01, 6000
    rng = np.random.default_rng(5)
    w, att = motion(n, T)
    ring = 0.1 * DEG * np.sin(2 * math.pi * 4.5 * np.arange(n) * T)[:, None] * np.array([1.0, -1.0, 0.8])
    u = np.column_stack([w + rng.normal(0.0, 0.05 * DEG / math.sqrt(T), (n, 3)),
                         att + ring + rng.normal(0.0, 0.01 * DEG, (n, 3)), np.ones(n)])
    rms = {}
    for label, kw in (("plain", {}), ("shaped", {"fk_colour": [0.1 * DEG] * 3, "fk_colour_frequency": [4.5] * 3})):
        f = FuzzyEKF(filter="bias_kf", fk_error=[0.01 * DEG] * 3, **kw)
        est = np.array([f.step(k * T, T, u[k])[EST] for k in range(n)])
        rms[label] = np.sqrt(np.mean((est - att)[1000:] ** 2, axis=0)) / DEG
    print(f"\nFK with a 4.5 Hz tone: RMS plain {np.round(rms['plain'], 4)} deg, shaped {np.round(rms['shaped'], 4)}")
    assert np.all(rms["shaped"] < rms["plain"] / 2)


def test_shaping_state_rings_at_each_axis_own_frequency():
    """FK = truth + a 0.1° tone at 4.5, 6 and 3 Hz on the three axes (yaw rings on the sliders' slower
    transmissions): the shaping state at each axis's own frequency takes more out than one frequency for
    all (4.5 Hz), on the axes whose tone it misses; an axis with frequency 0 has no state (n_c = 4) and is
    within 10 % of the plain filter there."""
    T, n = 0.01, 6000
    rng = np.random.default_rng(5)
    w, att = motion(n, T)
    tones = np.array([4.5, 6.0, 3.0])
    ring = 0.1 * DEG * np.sin(2 * math.pi * tones * np.arange(n)[:, None] * T)
    u = np.column_stack([w + rng.normal(0.0, 0.05 * DEG / math.sqrt(T), (n, 3)),
                         att + ring + rng.normal(0.0, 0.01 * DEG, (n, 3)), np.ones(n)])
    rms = {}
    for label, f_c in (("plain", [0.0] * 3), ("one", [4.5] * 3), ("own", tones.tolist()),
                       ("no y", [4.5, 0.0, 3.0])):
        f = FuzzyEKF(filter="bias_kf", fk_error=[0.01 * DEG] * 3, fk_colour=[0.1 * DEG] * 3, fk_colour_frequency=f_c)
        est = np.array([f.step(k * T, T, u[k])[EST] for k in range(n)])
        rms[label] = np.sqrt(np.mean((est - att)[1000:] ** 2, axis=0)) / DEG
        assert f.kf.n_c == 2 * int(np.count_nonzero(f_c))
    print({k: np.round(v, 4) for k, v in rms.items()})
    assert np.all(rms["own"] < rms["plain"] / 2)
    assert np.all(rms["own"][1:] < rms["one"][1:])
    assert abs(rms["no y"][1] / rms["plain"][1] - 1) < 0.1


def test_ringing_line_takes_out_the_tone_its_axis_drives():
    """A lightly damped transmission mode that yaw motion rings (FK error on roll and yaw at 3 Hz, its
    amplitude in proportion to the yaw rate, as a slider's under yaw): the ringing lines (driven by the z
    rate) take out a third of it and more (the line's SD follows the low-passed rate, the tone's amplitude
    the rate itself), and leave pitch, which does not ring, within 0.1 %; on a motion without yaw the same
    lines get no noise (their driving rate's mean square less its ARW part is 0 on a noise-free gyro), and
    the filter is the plain one."""
    T, n = 0.01, 6000
    rng = np.random.default_rng(7)
    t = np.arange(n) * T
    lines = {"fk_ring_frequency": [[0.0, 0.0, 3.0], [0.0] * 3, [0.0, 0.0, 3.0]],
             "fk_ring_damping": [[0.02] * 3] * 3, "fk_ring_gain": [[0.0, 0.0, 1.5e-3], [0.0] * 3, [0.0, 0.0, 1.5e-3]]}
    w = np.column_stack([np.zeros(n), np.zeros(n), 0.3 * np.sin(2 * math.pi * t / 3.0)])
    att = np.column_stack([np.zeros(n), np.zeros(n), np.cumsum(w[:, 2]) * T])
    ring = 2e-3 * np.abs(w[:, 2:3]) * np.sin(2 * math.pi * 3.0 * t)[:, None] * [1.0, 0.0, 1.0]
    u = np.column_stack([w + rng.normal(0.0, 0.05 * DEG / math.sqrt(T), (n, 3)),
                         att + ring + rng.normal(0.0, 0.01 * DEG, (n, 3)), np.ones(n)])
    rms = {}
    for label, kw in (("plain", {}), ("lines", lines)):
        f = FuzzyEKF(filter="bias_kf", fk_error=[0.01 * DEG] * 3, **kw)
        est = np.array([f.step(k * T, T, u[k])[EST] for k in range(n)])
        rms[label] = np.sqrt(np.mean((est - att)[1000:] ** 2, axis=0)) / DEG
    print({k: np.round(v, 4) for k, v in rms.items()})
    assert f.kf.n_c == 4
    assert np.all(rms["lines"][[0, 2]] < 0.65 * rms["plain"][[0, 2]])
    assert abs(rms["lines"][1] / rms["plain"][1] - 1) < 1e-3
    pitch = np.column_stack([np.zeros(n), 0.3 * np.sin(2 * math.pi * t / 3.0), np.zeros(n)])
    plain, lined = FuzzyEKF(filter="bias_kf", arw=[0.0] * 3), FuzzyEKF(filter="bias_kf", arw=[0.0] * 3, **lines)
    for k in range(n):
        v = np.r_[pitch[k], 0.0, np.sum(pitch[:k + 1, 1]) * T, 0.0, 1.0]
        np.testing.assert_allclose(lined.step(k * T, T, v), plain.step(k * T, T, v), rtol=0, atol=1e-15)
    assert not lined.kf.P[6:].any()


def test_ringing_lines_follow_the_shaping_states_in_the_state():
    """With shaping states (two resonators on roll and yaw) and three lines, each line's two states come
    after the shaping ones, in row order of fk_ring_frequency: its Φ block is resonator(f_ij, ζ_ij)'s, H
    picks its ṙ/ω on its own attitude axis, and its noise is g_ij²·Q_ij."""
    from gyroalign_components.fuzzy_ekf.bias_kf import resonator
    freq = [[0.0, 0.0, 3.0], [4.0, 0.0, 0.0], [0.0, 0.0, 3.5]]
    damp, gain = [[0.02, 0.03, 0.04], [0.05, 0.06, 0.07], [0.08, 0.09, 0.1]], [[0.0, 0.0, 1e-3], [2e-3, 0.0, 0.0],
                                                                             [0.0, 0.0, 3e-3]]
    f = FuzzyEKF(filter="bias_kf", fk_colour=[0.1 * DEG] * 3, fk_colour_frequency=[6.0, 0.0, 6.0], fk_colour_order=2,
                 fk_ring_frequency=freq, fk_ring_damping=damp, fk_ring_gain=gain)
    f.step(0.0, 0.01, np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    kf = f.kf
    assert kf.n_c == 8 + 6 and kf.x.shape == (6 + 14,)
    for k, (i, j) in enumerate(((0, 2), (1, 0), (2, 2))):
        a = 14 + 2 * k  # after a, b (6) and the two shaped axes' 4 states each
        Phi, Q, C = resonator(freq[i][j], damp[i][j], 0.01)
        np.testing.assert_array_equal(kf.F[a:a + 2, a:a + 2], Phi)
        assert np.array_equal(np.nonzero(kf.H0[:, a:a + 2])[0], [i]) and kf.H0[i, a + 1] == C[1]
        assert kf.lines[k][0] == a and kf.lines[k][1] == j
        np.testing.assert_allclose(kf.lines[k][2], gain[i][j] ** 2 * Q, rtol=1e-15)
    assert not kf.Q_c[8:].any() and not kf.Q_c[:, 8:].any()


def test_shaping_state_is_off_at_rest():
    """At rest (zero rates: motion weight 0) the shaping state gets no noise, so the filter is the plain one:
    attitude and bias equal to rounding on a noisy FK."""
    rng = np.random.default_rng(2)
    z = rng.normal(0.0, 0.01 * DEG, (500, 3))
    plain = FuzzyEKF(filter="bias_kf")
    shaped = FuzzyEKF(filter="bias_kf", fk_colour=[0.1 * DEG] * 3, fk_colour_frequency=[4.5] * 3)
    for k in range(500):
        u = np.r_[0.0, 0.0, 0.0, z[k], 1.0]
        np.testing.assert_allclose(shaped.step(k * 0.01, 0.01, u), plain.step(k * 0.01, 0.01, u), rtol=0, atol=1e-15)
    assert not shaped.kf.P[6:].any()


def test_fk_lead_is_removed_exactly_on_a_noise_free_run():
    """An FK that leads the truth by τ (z = a + τ·ȧ, ȧ the filter's own Euler step) and a constant bias:
    with fk_lead = τ the attitude is recovered to 1e-8 rad and the bias to 1e-6 rad/s; without, the
    attitude is off by about τ·|ȧ|."""
    T, n, tau = 0.01, 12000, np.array([0.003, 0.002, 0.0025])
    b = np.array([0.01, -0.02, 0.005])
    w, att = motion(n, T)
    z = att + tau * np.diff(np.r_[np.zeros((1, 3)), att], axis=0) / T
    errs = {}
    for lead in (tau, np.zeros(3)):
        f = FuzzyEKF(filter="bias_kf", fk_error=[0.01 * DEG] * 3, bias_sigma0=[0.05] * 3, fk_lead=lead)
        err = []
        for k in range(n):
            y = f.step(k * T, T, np.r_[w[k] + b, z[k], 1.0])
            err.append(y[EST] - att[k])
        errs[lead[0]] = np.max(np.abs(err[-2000:]), axis=0)
        if lead[0]:
            assert np.max(np.abs(y[BIAS] - b)) < 1e-6
    assert np.all(errs[tau[0]] < 1e-8)
    assert np.all(errs[0.0] > 0.3 * tau * np.max(np.abs(w), axis=0))


def test_fk_delay_is_removed_exactly_on_a_noise_free_run():
    """An FK that leads the truth by two steps (z_k = a_{k+2}) and a constant bias: with fk_delay = 2T the
    update sees z(t − 2T) = a(t), so the attitude is recovered to 1e-8 rad and the bias to 1e-6 rad/s;
    without, the attitude is off by about 2T·|ȧ|."""
    T, n = 0.01, 12000
    b = np.array([0.01, -0.02, 0.005])
    w, att = motion(n + 2, T)
    z = att[2:]
    errs = {}
    for delay in (2 * T, 0.0):
        f = FuzzyEKF(filter="bias_kf", fk_error=[0.01 * DEG] * 3, bias_sigma0=[0.05] * 3, fk_delay=[delay] * 3)
        err = []
        for k in range(n):
            y = f.step(k * T, T, np.r_[w[k] + b, z[k], 1.0])
            err.append(y[EST] - att[k])
        errs[delay] = np.max(np.abs(err[-2000:]), axis=0)
        if delay:
            assert np.max(np.abs(y[BIAS] - b)) < 1e-6
    assert np.all(errs[2 * T] < 1e-8)
    assert np.all(errs[0.0] > 0.3 * 2 * T * np.max(np.abs(w), axis=0))


def test_fk_delay_interpolates_the_fk_linearly_per_axis_across_the_wrap():
    """z_d = z(t − d): on ramps (yaw through ±π) exact to 1e-12 rad for fractional and whole-step delays
    per axis, once d of samples exist; before that the first sample stands for the earlier ones."""
    T, d = 0.01, np.array([0.0025, 0.02, 0.015])
    rate = np.array([0.1, -0.2, 3.0])  # rad/s: yaw crosses π within the run
    kf = FuzzyEKF(filter="bias_kf", fk_delay=d.tolist())._bias_kf(T)
    start = np.array([0.0, 0.0, 2.9])
    for k in range(200):
        out = kf.delayed([wrap_angle(v) for v in start + rate * k * T], wrap_angle)
        expected = np.array([wrap_angle(v) for v in start + rate * np.maximum(k * T - d, 0.0)])
        assert np.max(np.abs(np.array([wrap_angle(v) for v in out - expected]))) < 1e-12, k


def test_R_is_the_rest_value_at_rest_and_the_motion_value_in_motion():
    """R = σ_r² + (σ_fk² − σ_r²)·m²/(m² + m_0²): at rest (gyro noise of the filter's own ARW only) R stays
    within 10 % of fk_error_rest²; in a motion of ≥ 5 m_0 within 5 % of fk_error²."""
    T, n = 0.01, 6000
    rng = np.random.default_rng(4)
    arw = 0.05 * DEG
    rest, moving = 0.005 * DEG, 0.1 * DEG
    kw = dict(filter="bias_kf", arw=[arw] * 3, fk_error=[moving] * 3, fk_error_rest=[rest] * 3,
              motion_threshold=1.0 * DEG, motion_time=1.0)
    f = FuzzyEKF(**kw)
    for k in range(n):
        f.step(k * T, T, np.r_[rng.normal(0.0, arw / math.sqrt(T), 3), 0.0, 0.0, 0.0, 1.0])
    assert np.all(np.abs(np.diag(f.kf.R) / rest**2 - 1.0) < 0.1)
    f = FuzzyEKF(**kw)
    w, att = motion(n, T)  # up to 15 °/s
    checked = 0
    for k in range(n):
        f.step(k * T, T, np.r_[w[k] + rng.normal(0.0, arw / math.sqrt(T), 3), att[k], 1.0])
        if k > 500 and np.linalg.norm(w[k - 500:k], axis=1).min() > 5.0 * DEG:
            checked += 1
            assert np.all(np.abs(np.diag(f.kf.R) / moving**2 - 1.0) < 0.05)
    assert checked > 1000


def test_R_grows_with_the_square_of_the_rate_by_fk_error_rate():
    """With fk_error_rate σ_ω, R_ii in motion is fk_error² + (σ_ω·m_i)², m_i² the rate's ω_i² low-passed
    over motion_time (computed here on the true rates, apart from the filter): within 5 % at ≥ 5 m_0."""
    T, n, c, tau = 0.01, 6000, 0.02, 1.0
    rng = np.random.default_rng(5)
    arw, moving = 0.05 * DEG, 0.1 * DEG
    f = FuzzyEKF(filter="bias_kf", arw=[arw] * 3, fk_error=[moving] * 3, fk_error_rest=[0.005 * DEG] * 3,
                 fk_error_rate=[c] * 3, motion_threshold=1.0 * DEG, motion_time=tau)
    w, att = motion(n, T)
    m2, checked = np.zeros(3), 0
    for k in range(n):
        f.step(k * T, T, np.r_[w[k] + rng.normal(0.0, arw / math.sqrt(T), 3), att[k], 1.0])
        m2 += T / tau * (w[k] * w[k] - m2)
        if k > 500 and np.linalg.norm(w[k - 500:k], axis=1).min() > 5.0 * DEG:
            checked += 1
            assert np.all(np.abs(np.diag(f.kf.R) / (moving**2 + c**2 * m2) - 1.0) < 0.05)
    assert checked > 1000 and c**2 * m2.max() > 0.2 * moving**2  # the rate term is a fifth of R or more


def test_the_fk_lead_fades_out_at_rest_by_fk_lead_threshold():
    """g·τ_l with g = m²/(m² + m_l²): none at rest (m² = 0), half at m = m_l, all of it in motion; and
    with m_l = 0 the lead is τ_l whatever the motion (the filter without the gate)."""
    T, lead, m_l = 0.01, np.array([0.0035, 0.002, 0.001]), 0.1 * DEG

    def kf(threshold):
        f = FuzzyEKF(filter="bias_kf", fk_lead=lead.tolist(), fk_lead_threshold=threshold)
        f.step(0.0, T, np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        return f.kf

    gated, plain = kf(m_l), kf(0.0)
    assert np.array_equal(gated.lead(0.0), [0.0] * 3)
    assert np.allclose(gated.lead(m_l**2) * T, lead / 2, rtol=1e-12, atol=0)
    assert np.allclose(gated.lead((100 * m_l) ** 2) * T, lead, rtol=1e-4, atol=0)
    assert all(np.array_equal(plain.lead(m2), plain.lead_T) for m2 in (0.0, m_l**2, 1.0))
    assert np.allclose(plain.lead_T * T, lead, rtol=1e-15, atol=0)


def test_bias_filter_waits_for_running_and_reports_zero_bias_before():
    f = FuzzyEKF(filter="bias_kf", x0=[0.01, 0.02, 0.03])
    y = f.step(0.0, 0.01, np.r_[0.1, 0.1, 0.1, 0.5, 0.5, 0.5, 0.0])
    assert np.array_equal(y[EST], [0.01, 0.02, 0.03]) and np.array_equal(y[BIAS], [0.0, 0.0, 0.0])
    assert f.kf is None


@pytest.mark.parametrize("bad", [{"filter": "kalman"}, {"fk_error": [0.0, 1e-3, 1e-3]}, {"arw": [-1.0, 0, 0]},
                                 {"adapt_time": [0.0] * 3}, {"fk_colour_frequency": [-1.0, 4.5, 4.5]},
                                 {"fk_colour_frequency": [4.5, 0.2, 4.5]}, {"fk_colour_frequency": [4.5, 4.5, 50.0]},
                                 {"fk_colour_frequency": 4.5}, {"fk_ring_frequency": [[0.2] * 3] * 3},
                                 {"fk_ring_frequency": [3.0] * 3}, {"fk_ring_frequency": [[50.0] * 3] * 3},
                                 {"fk_ring_gain": [[-1e-3] * 3] * 3}, {"fk_ring_gain": [[2.0] * 3] * 3},
                                 {"fk_ring_damping": [[0.0] * 3] * 3},
                                 {"fk_colour_damping": [0.15, 0.0, 0.15]}, {"fk_colour": [-1e-3] * 3},
                                 {"scale_error": [2.0] * 3}, {"fk_colour_order": 0}, {"fk_colour_order": 3},
                                 {"fk_lead": [0.5] * 3}, {"fk_error_rest": [0.0] * 3}, {"motion_threshold": 0.0},
                                 {"motion_time": 0.0}, {"fk_error_rate": [-0.001] * 3},
                                 {"fk_lead_threshold": -0.001}, {"fk_delay": [-0.001] * 3}, {"fk_delay": [0.2] * 3}])
def test_bias_filter_parameters_out_of_range_are_refused(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        FuzzyEKF(**bad)
