"""FuzzyEKF core and EKF math against filterpy, analytic Riccati solutions and known Euler-EKF pitfalls."""
import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from gyroalign_components.common.core import InputError, ParameterError
from gyroalign_components.common.rotation import wrap_angle
from gyroalign_components.fuzzy_ekf import ekf
from gyroalign_components.fuzzy_ekf.core import FuzzyEKF

T = 0.01
OUT = {n: i for i, n in enumerate(FuzzyEKF.output_names())}
COS_MIN = math.cos(math.radians(85.0))


def col(Y, name):
    i = OUT[f"{name}[1]"]
    return Y[:, i:i + 3]


def euler_rates(x, u):
    """E(φ,θ)·u, written independently of the core (numpy, complex-safe)."""
    phi, theta = x[0], x[1]
    p, q, r = u
    return np.array([
        p + np.tan(theta) * (np.sin(phi) * q + np.cos(phi) * r),
        np.cos(phi) * q - np.sin(phi) * r,
        (np.sin(phi) * q + np.cos(phi) * r) / np.cos(theta),
    ])


def complex_step_F(x, u, h=1e-30):
    """F = I + T·∂(E(x)u)/∂x by complex-step differentiation (exact to rounding)."""
    J = np.empty((3, 3))
    for j in range(3):
        xc = np.array(x, dtype=complex)
        xc[j] += 1j * h
        J[:, j] = euler_rates(xc, u).imag / h
    return np.eye(3) + T * J


def inputs(n=600, seed=7):
    """Smooth body rates with noise, and an FK attitude that roughly follows them."""
    rng = np.random.default_rng(seed)
    t = T * np.arange(n)
    rates = np.column_stack([0.3 * np.sin(2.1 * t), 0.4 * np.cos(1.3 * t), 0.5 + 0.2 * np.sin(0.7 * t)])
    rates += rng.normal(0, 0.01, rates.shape)
    att = np.zeros((n, 3))
    for k in range(1, n):
        att[k] = att[k - 1] + T * euler_rates(att[k - 1], rates[k - 1])
    return rates, att + rng.normal(0, 0.003, att.shape)


def run(f, rates, meas, running=None):
    running = np.ones(len(rates)) if running is None else running
    return np.array([f.step(k * T, T, np.r_[r, z, s]).copy() for k, (r, z, s) in enumerate(zip(rates, meas, running))])


def filterpy_run(mode, Q, R, x0, P0, rates, meas, weights=None):
    """filterpy's ExtendedKalmanFilter with the same model; weights: per-step (q, r) diagonals."""
    class AttitudeEKF(ExtendedKalmanFilter):
        def predict_x(self, u=0):
            self.x = self.x + T * euler_rates(self.x, u)

    f = AttitudeEKF(dim_x=3, dim_z=3, dim_u=3)
    f.x, f.P, f.Q, f.R = np.array(x0, float), np.diag(P0).astype(float), np.diag(Q), np.diag(R)
    xs, Ps = [], []
    for k, (u, z) in enumerate(zip(rates, meas)):
        if weights is not None:
            f.Q, f.R = np.diag(weights[0][k]), np.diag(weights[1][k])
        f.F = complex_step_F(f.x, u) if mode == "full" else np.eye(3)
        f.predict(u=u)
        f.update(z, HJacobian=lambda x: np.eye(3), Hx=lambda x: x, residual=lambda a, b: wrap_angle(a - b))
        xs.append(f.x.copy())
        Ps.append(f.P.copy())
    return np.array(xs), np.array(Ps)


Q3, R3 = np.array([1e-6, 2e-6, 4e-6]), np.array([1e-5, 3e-5, 2e-5])


@pytest.mark.parametrize("mode", ["thesis", "full"])
@pytest.mark.parametrize("x0, P0", [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.05, -0.02, 0.1), (1e-4, 2e-4, 3e-4))])
def test_fixed_qr_equals_filterpy(mode, x0, P0):
    rates, meas = inputs()
    Y = run(FuzzyEKF(mode=mode, weighting="fixed", Q=Q3, R=R3, x0=x0, P0=P0), rates, meas)
    xs, Ps = filterpy_run(mode, Q3, R3, x0, P0, rates, meas)
    # the core keeps its angles in (−π, π]; filterpy's yaw runs on past π
    np.testing.assert_allclose(wrap_angle(col(Y, "att_est") - xs), 0.0, atol=1e-12, rtol=0)
    np.testing.assert_allclose(col(Y, "P_diag"), np.diagonal(Ps, axis1=1, axis2=2), rtol=1e-12)
    assert xs[:, 2].max() > math.pi  # a real trajectory: yaw through the wrap


@pytest.mark.parametrize("weighting", ["thesis", "ratio"])
def test_fuzzy_weighted_equals_filterpy_given_the_weights(weighting):
    rates, meas = inputs()
    f = FuzzyEKF(mode="full", weighting=weighting, Q=Q3, R=R3, e_scale=[0.003] * 3)
    Y = run(f, rates, meas)
    alpha, beta = col(Y, "alpha"), col(Y, "beta")
    assert np.ptp(alpha) > 1.0  # the controller is actually moving the weights
    floor = f.p["weight_floor"]
    weights = (Q3 * np.maximum(1 + beta, floor), R3 * np.maximum(1 + alpha, floor))
    xs, Ps = filterpy_run("full", Q3, R3, (0, 0, 0), (0, 0, 0), rates, meas, weights)
    np.testing.assert_allclose(wrap_angle(col(Y, "att_est") - xs), 0.0, atol=1e-12, rtol=0)
    np.testing.assert_allclose(col(Y, "P_diag"), np.diagonal(Ps, axis1=1, axis2=2), rtol=1e-12)
    if weighting == "thesis":
        np.testing.assert_array_equal(alpha, beta)
    else:
        np.testing.assert_array_equal(alpha, -beta)


def test_jacobian_matches_complex_step():
    rng = np.random.default_rng(2)
    for _ in range(200):
        x = rng.uniform([-3, -1.4, -3], [3, 1.4, 3])
        u = rng.normal(0, 1, 3)
        np.testing.assert_allclose(ekf.process_jacobian(x, u, T, COS_MIN), complex_step_F(x, u), atol=1e-15, rtol=1e-13)
        np.testing.assert_allclose(ekf.predict_state(x, u, T, COS_MIN)[0], x + T * euler_rates(x, u), atol=1e-15)


def test_plain_float_math_equals_numpy():
    """ekf.py's nested-list covariance predict and Joseph update equal the same equations written in numpy
    (F P Fᵀ + Q; S = P⁻ + R, K = P⁻ S⁻¹, (I − K) P⁻ (I − K)ᵀ + K R Kᵀ) to 1e-12 relative, on random SPD
    P, linearised F and noises."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        L = rng.normal(0, 1e-3, (3, 3))
        P = L @ L.T + np.diag(rng.uniform(1e-9, 1e-6, 3))
        x, u = rng.uniform([-3, -1.4, -3], [3, 1.4, 3]), rng.normal(0, 1, 3)
        F = np.array(ekf.process_jacobian(x, u, T, COS_MIN))
        q, r, y = rng.uniform(1e-9, 1e-6, 3), rng.uniform(1e-8, 1e-4, 3), rng.normal(0, 1e-3, 3)
        Pp = F @ P @ F.T + np.diag(q)
        K = Pp @ np.linalg.inv(Pp + np.diag(r))
        A = np.eye(3) - K
        P_new = A @ Pp @ A.T + K @ np.diag(r) @ K.T
        Pp_f = ekf.covariance_predict(P.tolist(), F.tolist(), q.tolist())
        x_f, P_f, K_f = ekf.update(x.tolist(), Pp_f, y.tolist(), r.tolist())
        scale = np.abs(P_new).max()
        np.testing.assert_allclose(Pp_f, Pp, rtol=0, atol=1e-12 * np.abs(Pp).max())
        np.testing.assert_allclose(K_f, K, rtol=0, atol=1e-12)
        np.testing.assert_allclose(x_f, x + K @ y, rtol=1e-12, atol=0)
        np.testing.assert_allclose(P_f, P_new, rtol=0, atol=1e-12 * scale)
        assert np.array_equal(np.array(P_f), np.array(P_f).T)


def steady_gain(q, r, F=None, n=4000):
    P = [[0.0] * 3 for _ in range(3)]
    for _ in range(n):
        _, P, K = ekf.update([0.0] * 3, ekf.covariance_predict(P, F, q), [0.0] * 3, r)
    return np.array(K)


def test_default_q_r_give_the_documented_steady_gains():
    """F = I, H = I: the scalar Riccati fixed point per axis, K = (−q + √(q² + 4q))/2 with q = Q/R; the tuned
    defaults (benchmarks/tune_ekf.py) give 0.20, 0.13, 0.20 (time constants T/K = 50, 75, 50 ms)."""
    f = FuzzyEKF()
    q = np.array(f.p["Q"]) / np.array(f.p["R"])
    K = steady_gain(f.p["Q"], f.p["R"])
    np.testing.assert_allclose(np.diag(K), (-q + np.sqrt(q * q + 4 * q)) / 2, rtol=1e-12)
    np.testing.assert_allclose(np.diag(K), [0.2, 0.132, 0.2], atol=1e-3)
    assert f.p["mode"] == "thesis" and f.p["weighting"] == "thesis"


def test_literal_alpha_equals_beta_cannot_change_the_steady_gain():
    """With α = β = c, Q(1+c) and R(1+c) scale together: P scales by (1+c), K = P⁻(P⁻+R')⁻¹ does not."""
    Fc = complex_step_F([0.2, 0.3, 0.0], [0.5, -0.4, 0.3])  # a non-trivial linearised F
    for F in (None, Fc):
        K0 = steady_gain(Q3, R3, F)
        for c in (-0.95, -0.5, 0.5, 1.0):
            np.testing.assert_allclose(steady_gain(Q3 * (1 + c), R3 * (1 + c), F), K0, rtol=1e-12, atol=1e-15)
    # the closed form of the scalar random walk: P⁻ = (Q + √(Q² + 4QR))/2, K = P⁻/(P⁻ + R)
    Pm = (Q3 + np.sqrt(Q3**2 + 4 * Q3 * R3)) / 2
    np.testing.assert_allclose(np.diag(steady_gain(Q3, R3)), Pm / (Pm + R3), rtol=1e-12)


def test_ratio_variant_moves_the_steady_gain():
    """α = f, β = −f: Q(1−f)/R(1+f) falls as f grows, and with it the gain (away from the FK attitude)."""
    floor = 0.05
    gains = [np.diag(steady_gain(Q3 * max(1 - f, floor), R3 * max(1 + f, floor)))
             for f in (-1.0, -0.5, 0.0, 0.5, 1.0)]
    assert np.all(np.diff(gains, axis=0) < 0)
    assert np.all(gains[0] / gains[-1] > 5)


# -- pitfalls ----------------------------------------------------------------------

def test_innovation_is_wrapped():
    f = FuzzyEKF(weighting="fixed", x0=[0, 0, math.pi - 0.01])
    y = f.step(0.0, T, np.r_[0, 0, 0, 0, 0, -math.pi + 0.01, 1.0])
    assert col(y[None], "innovation")[0, 2] == pytest.approx(0.02, abs=1e-12)
    assert -math.pi < col(y[None], "att_est")[0, 2] <= math.pi


@pytest.mark.parametrize("weighting", ["thesis", "ratio"])
def test_weight_floor_keeps_S_regular_with_P0_zero(weighting):
    """Zero errors give NB (−1): 1 + α or 1 + β would be 0; the floor keeps R(1+α) > 0."""
    f = FuzzyEKF(weighting=weighting, Q=[0.0] * 3, P0=[0.0] * 3)
    Y = run(f, np.zeros((50, 3)), np.zeros((50, 3)))
    assert np.all(np.isfinite(Y))
    np.testing.assert_array_equal(col(Y, "alpha"), -1.0)
    np.testing.assert_array_equal(col(Y, "beta"), -1.0 if weighting == "thesis" else 1.0)


def test_pitch_near_90_degrees_is_flagged_never_nan():
    f = FuzzyEKF(mode="full", weighting="fixed", x0=[0.1, math.radians(80), 0.2], P0=[1e-4] * 3)
    n = 300
    rates = np.tile([0.2, 0.5, 0.3], (n, 1))  # pitches up through 90°
    meas = np.column_stack([np.full(n, 0.1), np.radians(80) + 0.5 * T * np.arange(n), np.full(n, 0.2)])
    Y = run(f, rates, meas)
    assert np.all(np.isfinite(Y))
    assert Y[:, OUT["singular"]].max() == 1.0 and Y[0, OUT["singular"]] == 0.0


def test_covariance_stays_symmetric_psd():
    rates, meas = inputs(2000, seed=11)
    f = FuzzyEKF(mode="full", weighting="ratio", e_scale=[0.003] * 3, P0=[1e-2, 1e-8, 0.0])
    for k, (r, z) in enumerate(zip(rates, meas)):
        f.step(k * T, T, np.r_[r, z, 1.0])
        P = np.array(f.P)
        assert np.array_equal(P, P.T)
        assert np.linalg.eigvalsh(P).min() >= -1e-20


def test_meas_delay_delays_att_meas():
    rates, meas = inputs(300)
    d = 4
    delayed = np.r_[np.tile(meas[0], (d, 1)), meas[:-d]]  # the first sample is held until the link delivers
    a = run(FuzzyEKF(meas_delay=d), rates, meas)
    b = run(FuzzyEKF(), rates, delayed)
    np.testing.assert_array_equal(a, b)


def test_waits_for_running_then_starts_from_x0_P0():
    rates, meas = inputs(400)
    rest = 100
    running = np.r_[np.zeros(rest), np.ones(300)]
    Y = run(FuzzyEKF(x0=[0.01, 0.02, 0.03], P0=[1e-6] * 3), rates, meas, running)
    np.testing.assert_array_equal(col(Y, "att_est")[:rest], np.tile([0.01, 0.02, 0.03], (rest, 1)))
    np.testing.assert_array_equal(col(Y, "P_diag")[:rest], 1e-6)
    np.testing.assert_allclose(col(Y, "innovation")[:rest], meas[:rest] - [0.01, 0.02, 0.03], atol=1e-15)
    fresh = run(FuzzyEKF(x0=[0.01, 0.02, 0.03], P0=[1e-6] * 3), rates[rest:], meas[rest:])
    np.testing.assert_array_equal(Y[rest:], fresh)
    # latched: a later fall of running does not stop it
    Y2 = run(FuzzyEKF(x0=[0.01, 0.02, 0.03], P0=[1e-6] * 3), rates, meas, np.r_[running[:200], np.zeros(200)])
    np.testing.assert_array_equal(Y2, Y)


# -- contract -----------------------------------------------------------------------

@pytest.mark.parametrize("kw, name", [
    ({"Q": [-1e-6, 1e-6, 1e-6]}, "Q"), ({"R": [1e-5, 0.0, 1e-5]}, "R"), ({"P0": [0, -1, 0]}, "P0"),
    ({"e_scale": [0.0, 1, 1]}, "e_scale"), ({"weight_floor": 0.0}, "weight_floor"),
    ({"weight_floor": 1.5}, "weight_floor"), ({"theta_max": 1.6}, "theta_max"), ({"meas_delay": -1}, "meas_delay"),
    ({"mode": "ukf"}, "mode"), ({"weighting": "alpha"}, "weighting"),
])
def test_bad_parameters_are_named(kw, name):
    with pytest.raises(ParameterError, match=rf"parameter {name}(\[[0-9,]+\])?="):
        FuzzyEKF(**kw)


def test_nan_input_is_named():
    with pytest.raises(InputError, match=r"input att_meas\[3\]=nan"):
        FuzzyEKF().step(0.0, T, np.array([0, 0, 0, 0, 0, np.nan, 1.0]))


def test_state_round_trip_and_reset_are_bit_identical():
    rates, meas = inputs(700)
    f = FuzzyEKF(mode="full", weighting="ratio", meas_delay=3, e_scale=[0.003] * 3)
    first = run(f, rates[:400], meas[:400])
    state = f.get_state()
    a = run(f, rates[400:], meas[400:])
    f.set_state(state)
    b = run(f, rates[400:], meas[400:])
    assert np.array_equal(a, b)
    f.reset()
    assert np.array_equal(run(f, rates[:400], meas[:400]), first)
