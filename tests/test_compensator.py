"""Compensator core: filter, quaternion integration, static and dynamic compensation."""
import math

import numpy as np
import pytest
from scipy.signal import cont2discrete
from scipy.spatial.transform import Rotation

from gyroalign_components.common import rotation as rot
from gyroalign_components.common.core import InputError, ParameterError
from gyroalign_components.compensator.core import SF_ADXRS150, Compensator
from gyroalign_components.compensator.filter import lowpass_rk4

DT = 0.01
WN, ZETA = 2 * math.pi * 10.0, math.sqrt(0.5)
OUT = {n: i for i, n in enumerate(Compensator.output_names())}


def col(Y, name):
    """Columns of the 3-vector output ``name`` from an (n, 21) output record."""
    i = OUT[f"{name}[1]"]
    return Y[:, i:i + 3]


def run(comp, rates, running):
    """Feed synthetic ADXRS150 volts V = 2.5 + SF·rate; return the (n, 21) output record."""
    volts = 2.5 + SF_ADXRS150 * np.asarray(rates)
    return np.array([comp.step(k * DT, DT, np.r_[v, float(r)]).copy() for k, (v, r) in enumerate(zip(volts, running))])


def filter_response(u, wn=WN, zeta=ZETA):
    y = v = 0.0
    out = []
    for uk in u:
        y, v = lowpass_rk4(y, v, uk, wn, zeta, DT)
        out.append(y)
    return np.array(out)


# -- second-order low pass ------------------------------------------------------

@pytest.mark.parametrize("zeta", [0.3, ZETA, 1.0])
def test_filter_step_matches_analytic(zeta):
    """Unit step from rest: y(t) = 1 − e^{−ζω_n t}(cos ω_d t + ζω_n/ω_d sin ω_d t) (critically damped: limit)."""
    t = DT * np.arange(1, 301)
    y = filter_response(np.ones(300), zeta=zeta)
    if zeta < 1:
        wd = WN * math.sqrt(1 - zeta**2)
        ref = 1 - np.exp(-zeta * WN * t) * (np.cos(wd * t) + zeta * WN / wd * np.sin(wd * t))
    else:
        ref = 1 - np.exp(-WN * t) * (1 + WN * t)
    err = np.max(np.abs(y - ref))
    assert err < 0.01  # the bar: 1 % of the step
    assert err < 3e-3  # what one RK4 step per sample actually achieves at ω_n·T = 0.63


@pytest.mark.parametrize("f_hz", [1 / 3, 5.0, 10.0])
def test_filter_gain_phase_match_analytic(f_hz):
    """Sampled sine in (held over each step): gain and phase equal the exact solution of
    ÿ + 2ζω_n ẏ + ω_n² y = ω_n² u for held input (the ZOH-discretised system) within 1 %."""
    w = 2 * math.pi * f_hz
    k = np.arange(int(round(60 / DT)))
    y = filter_response(np.sin(w * k * DT))  # y[k] is the output at t = (k + 1)·T
    keep = k >= k.size // 2
    t = (k + 1) * DT
    basis = np.column_stack([np.sin(w * t), np.cos(w * t)])[keep]
    (a, b), *_ = np.linalg.lstsq(basis, y[keep], rcond=None)
    measured = complex(a, b)  # y = G sin(ωt + φ): a = G cos φ, b = G sin φ
    A = np.array([[0, 1], [-WN**2, -2 * ZETA * WN]])
    Ad, Bd, Cd, _, _ = cont2discrete((A, np.array([[0], [WN**2]]), np.array([[1, 0]]), np.zeros((1, 1))), DT, "zoh")
    zz = np.exp(1j * w * DT)
    Hd = (Cd @ np.linalg.solve(zz * np.eye(2) - Ad, Bd))[0, 0]
    assert abs(abs(measured) / abs(Hd) - 1) < 0.01
    assert abs(np.angle(measured) / np.angle(Hd) - 1) < 0.01
    # against the continuous H(jω): the held input adds a half-sample delay ωT/2, no more
    Hc = WN**2 / (WN**2 - w**2 + 2j * ZETA * WN * w) * np.exp(-0.5j * w * DT)
    assert abs(np.angle(measured) / np.angle(Hc) - 1) < 0.01
    assert abs(abs(measured) / abs(Hc) - 1) < 0.02


def test_rk4_instability_is_a_parameter_error():
    comp = Compensator(omega_n=[400.0, WN, WN])
    with pytest.raises(ParameterError, match="parameter omega_n="):
        comp.step(0.0, DT, np.r_[2.5, 2.5, 2.5, 0.0])


# -- quaternion integration -------------------------------------------------------

def test_quat_step_constant_rate_matches_closed_form_and_scipy():
    w = np.array([0.7, -1.3, 0.4])
    a0 = (0.3, -0.2, 1.1)
    e = tuple(rot.quat_from_euler(*a0))
    n = 1000
    for _ in range(n):
        e = rot.quat_step(e, *w, DT)
    t = n * DT
    wn = np.linalg.norm(w)
    d = np.r_[math.cos(wn * t / 2), w / wn * math.sin(wn * t / 2)]
    e0 = rot.quat_from_euler(*a0)
    closed = np.r_[e0[0] * d[0] - e0[1:] @ d[1:], e0[0] * d[1:] + d[0] * e0[1:] + np.cross(e0[1:], d[1:])]
    np.testing.assert_allclose(e, closed, atol=1e-12)
    ref = (Rotation.from_euler("ZYX", a0[::-1]) * Rotation.from_rotvec(w * t)).as_quat(scalar_first=True)
    np.testing.assert_allclose(np.array(e) * np.sign(e[0]), ref * np.sign(ref[0]), atol=1e-12)
    np.testing.assert_allclose(rot.euler_from_quat(e), Rotation.from_quat(ref, scalar_first=True).as_euler("ZYX")[::-1],
                               atol=1e-12)


def test_quat_step_tiny_rate_uses_the_series():
    e = rot.quat_step((1.0, 0.0, 0.0, 0.0), 1e-9, 0.0, 0.0, DT)
    np.testing.assert_allclose(e, [math.cos(5e-12), math.sin(5e-12), 0, 0], atol=1e-22, rtol=1e-15)
    assert rot.quat_step((1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, DT) == (1.0, 0.0, 0.0, 0.0)


def test_quat_norm_over_a_million_steps():
    rng = np.random.default_rng(3)
    rates = rng.normal(0.0, 2.0, size=(1000, 3)).tolist()
    e = (1.0, 0.0, 0.0, 0.0)
    worst = 0.0
    for k in range(1_000_000):
        e = rot.quat_step(e, *rates[k % 1000], DT)
        if k % 1000 == 0:
            worst = max(worst, abs(math.sqrt(sum(c * c for c in e)) - 1))
    assert worst < 1e-12 and abs(math.sqrt(sum(c * c for c in e)) - 1) < 1e-12


# -- conversion, static compensation --------------------------------------------------

def test_volts_to_rate_per_axis():
    comp = Compensator(v_null=[2.4, 2.5, 2.6], scale_factor=[0.5, 1.0, 2.0], C_comp=[0.1, 0.0, -0.2], static_mode="off")
    y = comp.step(0.0, DT, np.array([2.5, 3.0, 2.0, 0.0]))
    np.testing.assert_allclose(col(y[None], "rate_raw")[0], [(2.5 - 2.4 + 0.1) / 0.5, 0.5, (2.0 - 2.6 - 0.2) / 2.0])


BIAS = np.array([0.012, -0.007, 0.003])  # rad/s


def test_static_online_removes_a_constant_bias_exactly():
    rest, move = 150, 450
    running = np.r_[np.zeros(rest), np.ones(move)]
    Y = run(Compensator(static_mode="online"), np.tile(BIAS, (rest + move, 1)), running)
    np.testing.assert_allclose(col(Y, "bias_static")[rest:], np.tile(BIAS, (move, 1)), rtol=1e-13, atol=0)
    # exact up to the rounding of the running mean (1e-17 rad/s here)
    assert np.max(np.abs(col(Y, "rate_comp")[rest:])) < 1e-15
    assert np.max(np.abs(col(Y, "att_gyro")[rest:])) < 1e-15  # restarted at att0 = 0 at the rise
    # without compensation the same record drifts by bias·t
    Y_off = run(Compensator(static_mode="off"), np.tile(BIAS, (rest + move, 1)), running)
    ref = Rotation.from_rotvec(BIAS * move * DT).as_euler("ZYX")[::-1]
    np.testing.assert_allclose(col(Y_off, "att_gyro")[-1], ref, rtol=1e-12)


def test_static_offline_and_off():
    rates = np.tile(BIAS, (50, 1))
    Y = run(Compensator(static_mode="offline", bias_offline=BIAS), rates, np.ones(50))
    assert np.max(np.abs(col(Y, "rate_comp"))) < 1e-15  # the rounding of the rate → volts → rate trip
    Y = run(Compensator(static_mode="off"), rates, np.ones(50))
    np.testing.assert_allclose(col(Y, "rate_comp"), rates, rtol=1e-13)


def test_alignment_matrix_undoes_scale_and_misalignment_after_the_static_bias():
    """Rates K·ω + b (K = diag(1 + ε)(I + M)): offline static b, then A = K⁻¹ gives ω back (1e-12 rad/s)."""
    K = np.diag([1.02, 0.985, 1.01]) @ (np.eye(3) + np.array([[0, 5e-3, -3e-3], [-4e-3, 0, 6e-3], [2e-3, -5e-3, 0]]))
    w = np.random.default_rng(3).normal(0.0, 0.3, (200, 3))
    comp = Compensator(static_mode="offline", bias_offline=BIAS, align_matrix=np.linalg.inv(K), lowpass=False)
    Y = run(comp, w @ K.T + BIAS, np.ones(200))
    assert np.max(np.abs(col(Y, "rate_comp") - w)) < 1e-12
    assert np.max(np.abs(col(run(Compensator(static_mode="offline", bias_offline=BIAS, lowpass=False),
                                 w @ K.T + BIAS, np.ones(200)), "rate_comp") - w)) > 1e-3  # without A: K·ω


# -- dynamic compensation ------------------------------------------------------------

N = 300
T3 = DT * np.arange(10 * N)
SINE = 0.5 * np.sin(2 * np.pi * T3 / 3.0)  # pitch sine rate, period 3 s = 300 samples


def window_means(x):
    return x[: x.size // N * N].reshape(-1, N).mean(axis=1)


def test_dyn1_removes_the_mean_of_a_periodic_signal_plus_bias():
    rates = BIAS + np.column_stack([0.2 * SINE, SINE, -0.3 * SINE])
    Y = run(Compensator(static_mode="off", dyn1=True, dyn_skip=0), rates, np.ones(T3.size))
    comp = col(Y, "rate_comp")
    for k in range(3):
        means = window_means(comp[:, k])
        # first window: no correction yet (the filter's start-up lag shifts its mean by ~1e-5)
        assert abs(means[0] - BIAS[k]) < 1e-4
        assert abs(means[1]) < 1e-4  # corrected by window 0's mean
        assert np.max(np.abs(means[2:])) < 1e-8
    np.testing.assert_allclose(col(Y, "bias_dyn1")[2 * N:], np.tile(BIAS, (T3.size - 2 * N, 1)), atol=1e-8)
    att = col(Y, "att_gyro")[2 * N - 1::N]  # attitude at the end of each period from the 2nd on
    assert np.max(np.abs(att - att[0])) < 1e-7  # no drift left
    Y0 = run(Compensator(static_mode="off"), rates, np.ones(T3.size))
    assert np.all(np.abs(col(Y0, "att_gyro")[-1]) > 0.5 * np.abs(BIAS) * T3[-1])


def test_dyn2_removes_a_linear_drift_on_the_off_axes():
    c = np.array([2e-4, 0.0, -3e-4])  # rad/s² drift on the off axes x, z; primary axis y
    rates = BIAS + np.outer(T3, c) + np.column_stack([0 * SINE, SINE, 0 * SINE])
    Y = run(Compensator(static_mode="off", dyn1=True, dyn2=True, dyn_skip=0), rates, np.ones(T3.size))
    comp = col(Y, "rate_comp")
    assert np.max(np.abs(comp[2 * N:, [0, 2]])) < 1e-9  # exact from the third window on
    np.testing.assert_allclose(col(Y, "slope_dyn2")[2 * N:], np.tile(c, (T3.size - 2 * N, 1)), atol=1e-10)
    # dyn 1 alone lags a ramp by one window: it leaves c·(window duration) on the off axes
    Y1 = run(Compensator(static_mode="off", dyn1=True, dyn_skip=0), rates, np.ones(T3.size))
    np.testing.assert_allclose(window_means(col(Y1, "rate_comp")[:, 0])[2:], c[0] * N * DT, rtol=1e-6)
    # attitude once per period (the motion itself is periodic): dyn 1 alone still drifts, dyn 2 stops it
    drift = [np.ptp(col(Yi, "att_gyro")[2 * N - 1::N, [0, 2]], axis=0) for Yi in (Y1, Y)]
    assert np.all(drift[0] > 0.5 * np.abs(c[[0, 2]]) * N * DT * 7 * N * DT)
    assert np.all(drift[1] < 1e-6 * drift[0])


def test_dynamic_stages_start_at_the_rise_of_running():
    rest = 120
    rates = np.r_[np.tile(BIAS, (rest, 1)), BIAS + np.column_stack([0 * SINE, SINE, 0 * SINE])]
    running = np.r_[np.zeros(rest), np.ones(T3.size)]
    Y = run(Compensator(static_mode="off", dyn1=True, dyn_skip=0), rates, running)
    assert np.all(col(Y, "bias_dyn1")[: rest + N] == 0)
    np.testing.assert_allclose(col(Y, "bias_dyn1")[rest + N], BIAS, atol=1e-4)  # window 0: filter start-up
    np.testing.assert_allclose(col(Y, "bias_dyn1")[rest + 2 * N], BIAS, atol=1e-8)


def test_dyn2_window_means_removes_a_linear_drift_and_ignores_the_periodic_part():
    """s_n = (m_n − m_{n−1})/(N·T): exact on b + c·t + periodic from the fourth window (two
    windows after the skipped start window are needed for the first slope)."""
    c = np.array([2e-4, 0.0, -3e-4])
    rates = BIAS + np.outer(T3, c) + np.column_stack([0.3 * SINE, SINE, -0.2 * SINE])
    Y = run(Compensator(static_mode="off", dyn1=True, dyn2=True, dyn2_method="window_means", dyn_skip=1), rates,
            np.ones(T3.size))
    assert np.all(col(Y, "slope_dyn2")[: 3 * N] == 0)  # window 0 skipped, window 1 has no predecessor
    np.testing.assert_allclose(col(Y, "slope_dyn2")[3 * N:], np.tile(c, (T3.size - 3 * N, 1)), atol=1e-9)
    comp = col(Y, "rate_comp")
    periodic = np.column_stack([0.3 * SINE, SINE, -0.2 * SINE])[3 * N:, [0, 2]]
    resid = window_means(comp[:, 0])[3:], window_means(comp[:, 2])[3:]
    assert np.max(np.abs(resid)) < 1e-8  # the drift is gone; the periodic part is untouched (zero mean)
    assert np.max(np.abs(comp[3 * N:, [0, 2]] - periodic)) < 0.02 * np.max(np.abs(periodic))  # only the filter lag


def test_dyn2_slope_noise_endpoints_vs_window_means():
    """On white rate noise σ (per filtered sample σ_f) the endpoint slope has std √2·σ_f/(N·T); the
    window-mean slope averages N samples: about √N·σ_f/σ_mean times smaller (measured ≥ 5×)."""
    rng = np.random.default_rng(3)
    n = 40 * N
    rates = np.column_stack([rng.normal(0, 0.005, n), np.zeros(n), rng.normal(0, 0.005, n)])
    s = {}
    for m in ("endpoints", "window_means"):
        Y = run(Compensator(static_mode="off", dyn1=True, dyn2=True, dyn2_method=m), rates, np.ones(n))
        s[m] = col(Y, "slope_dyn2")[3 * N::N, [0, 2]].std()
    filt = filter_response(rates[:, 0], wn=Compensator().p["omega_n"][0])
    assert s["endpoints"] == pytest.approx(np.sqrt(2) * filt[N:].std() / (N * DT), rel=0.3)
    assert s["window_means"] < s["endpoints"] / 5


def test_dyn_skip_leaves_the_start_window_out():
    """The first windows after the rise hold the start transient (a non-zero net rotation);
    with dyn_skip = 1 the first window's mean is not subtracted, with 2 (default) the first two
    windows' are not, with 0 (literal) it is."""
    ramp = np.r_[np.full(N, 0.01), np.zeros(3 * N)]  # a net 0.03 rad turn in the first window only
    rates = np.column_stack([np.zeros(4 * N), ramp, np.zeros(4 * N)])
    Y0 = run(Compensator(static_mode="off", dyn1=True, dyn_skip=0), rates, np.ones(4 * N))
    Y1 = run(Compensator(static_mode="off", dyn1=True, dyn_skip=1), rates, np.ones(4 * N))
    Y2 = run(Compensator(static_mode="off", dyn1=True), rates, np.ones(4 * N))
    assert col(Y0, "bias_dyn1")[N + 1, 1] == pytest.approx(0.01, rel=1e-3)
    assert np.all(col(Y1, "bias_dyn1")[:, 1][: 2 * N] == 0)
    assert np.all(col(Y2, "bias_dyn1")[:, 1][: 3 * N] == 0)
    # literal: the real 0.03 rad turn is undone in the next window; skipped: kept
    assert col(Y0, "att_gyro")[-1, 1] == pytest.approx(0.0, abs=1e-3)
    assert col(Y1, "att_gyro")[-1, 1] == pytest.approx(0.03, rel=1e-3)
    # default: nothing subtracted; the turn's low-pass tail (≈ 0.01 rad/s over the 11 ms group delay) is kept
    assert col(Y2, "att_gyro")[-1, 1] == pytest.approx(0.03, abs=1e-4)


def test_lowpass_off_passes_the_raw_rate_and_integrates_it():
    rng = np.random.default_rng(1)
    rates = 0.05 * rng.normal(size=(200, 3))
    Y = run(Compensator(static_mode="off", lowpass=False), rates, np.ones(200))
    np.testing.assert_array_equal(col(Y, "rate_filt"), col(Y, "rate_raw"))
    np.testing.assert_allclose(col(Y, "rate_comp"), rates, atol=1e-12)
    ref = Rotation.identity()
    for w in rates:
        ref = ref * Rotation.from_rotvec(w * DT)  # body-frame increments
    np.testing.assert_allclose(col(Y, "att_gyro")[-1], ref.as_euler("ZYX")[::-1], atol=1e-10)


# -- contract -----------------------------------------------------------------------

@pytest.mark.parametrize("kw, name", [
    ({"window": 0}, "window"), ({"window": -3}, "window"), ({"zeta": [0.7, 0.0, 0.7]}, "zeta"),
    ({"omega_n": [-1.0, 1.0, 1.0]}, "omega_n"), ({"scale_factor": [0.7, 0.0, 0.7]}, "scale_factor"),
    ({"static_mode": "mean"}, "static_mode"), ({"primary_axis": 0}, "primary_axis"),
    ({"primary_axis": 4}, "primary_axis"), ({"dyn2_method": "lsq"}, "dyn2_method"), ({"dyn_skip": -1}, "dyn_skip"),
])
def test_bad_parameters_are_named(kw, name):
    with pytest.raises(ParameterError, match=rf"parameter {name}(\[[0-9,]+\])?="):
        Compensator(**kw)


def test_nan_input_is_named():
    with pytest.raises(InputError, match=r"input volts\[2\]=nan"):
        Compensator().step(0.0, DT, np.array([2.5, np.nan, 2.5, 1.0]))


def _record(comp, k0, n, rng_seed=5):
    rng = np.random.default_rng(rng_seed)
    rates = 0.1 * rng.normal(size=(n, 3)) + BIAS
    return np.array([comp.step((k0 + k) * DT, DT, np.r_[2.5 + SF_ADXRS150 * r, float(k0 + k > 40)])
                     for k, r in enumerate(rates)])


def test_state_round_trip_and_reset_are_bit_identical():
    comp = Compensator(dyn1=True, dyn2=True, window=50)
    first = _record(comp, 0, 400)
    state = comp.get_state()
    a = _record(comp, 400, 300)
    comp.set_state(state)
    b = _record(comp, 400, 300)
    assert np.array_equal(a, b)
    comp.reset()
    assert np.array_equal(_record(comp, 0, 400), first)


def test_reset_outputs_are_the_start_values():
    comp = Compensator(att0=[0.1, -0.2, 0.3])
    np.testing.assert_array_equal(col(comp.y[None], "att_gyro")[0], [0.1, -0.2, 0.3])
    np.testing.assert_array_equal(col(comp.y[None], "rate_comp")[0], 0.0)
