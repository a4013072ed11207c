"""Gyro core: the deterministic error terms, against analytic values and scipy's rotations."""
import math

import numpy as np
import pytest
from scipy.optimize import curve_fit
from scipy.spatial.transform import Rotation

from gyroalign_components.common.core import InputError, ParameterError
from gyroalign_components.gyro import analog
from gyroalign_components.gyro.core import Gyro
from gyroalign_components.gyro.earth import EARTH_RATE, earth_rate_body, earth_rate_level

DEG = math.pi / 180.0
DT = 0.01
# Every error off except the Earth rate (and no filter): each test switches on what it checks.
QUIET = dict(scale_factor_error=[0.0] * 3, bias=[0.0] * 3, bias_repeatability=[0.0] * 3,
             misalignment=np.zeros((3, 3)), arw=[0.0] * 3, bias_instability=[0.0] * 3, rrw=[0.0] * 3,
             temp_coeff=[0.0] * 3, emi_amplitude=[0.0] * 3, filter_order=0)
FINE = dict(adc_bits=32)  # A/D step 1.2 nV ≈ 1.6e-9 rad/s: resolves the Earth rate


def to_rate(g, volts):
    """Inverse conversion from the parameters: ω = (V − V_ref − G(V_null − V_ref)) / (G S)."""
    p = g.p
    return (volts - p["amp_ref"] - p["gain"] * (p["v_null"] - p["amp_ref"])) / (p["gain"] * p["scale_factor"])


def rate_resolution(g):
    """Half an A/D step in rate units, per axis."""
    p = g.p
    return 0.5 * (p["adc_max"] - p["adc_min"]) / 2 ** p["adc_bits"] / (p["gain"] * p["scale_factor"])


def run(g, U, t0=0.0):
    """Step through the rows of U; return the outputs (len(U), 4)."""
    return np.array([g.step(t0 + k * DT, DT, u).copy() for k, u in enumerate(U)])


def earth_body_ref(latitude, heading, att):
    """Independent reference: ω_ie in (E, N, U), base x at azimuth H, then Rᵀ by scipy."""
    enu = EARTH_RATE * np.array([0.0, math.cos(latitude), math.sin(latitude)])
    x = np.array([math.sin(heading), math.cos(heading), 0.0])
    z = np.array([0.0, 0.0, 1.0])
    base = np.array([x, np.cross(z, x), z]) @ enu
    R = Rotation.from_euler("ZYX", att[::-1]).as_matrix()
    return R.T @ base


RNG = np.random.default_rng(7)


@pytest.mark.parametrize("kw", [{}, {"gain": [1.3, 0.8, 1.0], "v_null": [2.46, 2.5, 2.531], "amp_ref": 2.4,
                                     "adc_bits": 12}])
def test_ideal_volts_convert_back_within_adc_resolution(kw):
    g = Gyro(ideal=True, **kw)
    U = np.column_stack([RNG.uniform(-100, 100, (300, 3)) * DEG, RNG.uniform(-1, 1, (300, 3))])
    Y = run(g, U)
    err = to_rate(g, Y[:, :3]) - U[:, :3]
    assert np.all(np.abs(err) <= rate_resolution(g) * (1 + 1e-9))
    assert np.max(np.abs(err)) > 0.5 * rate_resolution(g).min()  # the quantisation is really there


@pytest.mark.parametrize("lat, heading, att", [(24.18 * DEG, 0.0, (0, 0, 0)), (24.18 * DEG, 1.0, (0, 0, 0)),
                                               (-40 * DEG, 2.5, (0.3, -0.4, 1.2)), (80 * DEG, -0.7, (-1.0, 1.2, -2))])
def test_earth_rate_magnitude_and_direction(lat, heading, att):
    w_level = earth_rate_level(lat, heading)
    w_body = earth_rate_body(w_level.tolist(), *att)
    assert np.linalg.norm(w_body) / DEG * 3600 == pytest.approx(15.041, abs=5e-4)
    np.testing.assert_allclose(w_body, earth_body_ref(lat, heading, np.array(att, float)), atol=1e-18)
    # north (horizontal) and up components by latitude
    assert math.hypot(w_level[0], w_level[1]) == pytest.approx(EARTH_RATE * math.cos(lat), rel=1e-12)
    assert w_level[2] == pytest.approx(EARTH_RATE * math.sin(lat), rel=1e-12)


def test_earth_rate_at_taichung_level_and_heading_yaw_equivalence():
    L = 24.18 * DEG
    np.testing.assert_allclose(earth_rate_level(L, 0.0), EARTH_RATE * np.array([math.cos(L), 0, math.sin(L)]))
    # base x at azimuth H, plate yawed by ψ: the body x axis points at H − ψ
    w = earth_rate_body(earth_rate_level(L, 0.9).tolist(), 0.0, 0.0, 0.4)
    np.testing.assert_allclose(w, earth_rate_level(L, 0.5), atol=1e-19)


def test_turn_on_bias_repeats_with_the_seed_and_spreads_by_its_repeatability():
    """b_run = b_0 + σ_rep∘z per switch-on: the same seed gives the same bias (reset too), 400 seeds give
    mean b_0 and SD σ_rep (within their sampling errors, 4σ), and σ_rep leaves the noise stream alone."""
    b0, sig = np.array([0.5, -0.3, 0.2]) * DEG, np.array([0.1, 0.05, 0.2]) * DEG
    runs = np.array([Gyro(bias=b0, bias_repeatability=sig, seed=s).bias_run for s in range(400)])
    assert np.all(np.abs(runs.mean(axis=0) - b0) <= 4 * sig / math.sqrt(400))
    assert np.all(np.abs(runs.std(axis=0, ddof=1) / sig - 1) <= 4 / math.sqrt(2 * 399))
    g = Gyro(bias_repeatability=sig, seed=7)
    first = g.bias_run
    g.reset()
    assert g.bias_run == first
    u = np.zeros((200, 6))
    a, b = run(Gyro(seed=3, bias=[0.0] * 3), u), run(Gyro(seed=3, bias=[0.0] * 3, bias_repeatability=[0.0] * 3), u)
    offset = (Gyro(seed=3).bias_run - Gyro(seed=3).p["bias"]) * Gyro().sv
    assert np.max(np.abs((a - b)[:, :3] - offset)) <= 2 * Gyro().lsb


def test_gyro_senses_the_projected_earth_rate():
    att = np.array([0.2, -0.3, 0.7])
    g = Gyro(**QUIET, **FINE, latitude=24.18 * DEG, heading=0.3)
    Y = run(g, np.tile(np.r_[0, 0, 0, att], (5, 1)))
    ref = earth_body_ref(24.18 * DEG, 0.3, att)
    assert np.all(np.abs(to_rate(g, Y[:, :3]) - ref) <= rate_resolution(g) * 1.01)


def test_scale_factor_error_and_misalignment_are_analytic():
    eps = np.array([0.03, -0.02, 0.015])
    M = np.array([[0, 0.01, -0.02], [0.015, 0, 0.005], [-0.01, 0.02, 0]])
    g = Gyro(**{**QUIET, "scale_factor_error": eps, "misalignment": M}, **FINE)
    U = np.column_stack([RNG.uniform(-100, 100, (50, 3)) * DEG, RNG.uniform(-1, 1, (50, 3))])
    Y = run(g, U)
    for u, y in zip(U, Y):
        w_ib = u[:3] + earth_body_ref(g.p["latitude"], g.p["heading"], u[3:])
        expected = (1 + eps) * ((np.eye(3) + M) @ w_ib)
        assert np.all(np.abs(to_rate(g, y[:3]) - expected) <= rate_resolution(g) * 1.01 + 1e-15)


def test_saturation_at_sensor_range_and_adc_range():
    g = Gyro(ideal=True)
    rng_ = g.p["rate_range"]
    Y = run(g, [[200 * DEG, -400 * DEG, 149 * DEG, 0, 0, 0]])
    np.testing.assert_allclose(to_rate(g, Y[0, :3]), [rng_[0], -rng_[1], 149 * DEG], atol=rate_resolution(g)[0])
    # the A/D: gain 2 around 2.5 V pushes ±150 °/s past 0 and 5 V
    g = Gyro(ideal=True, gain=[2.0, 2.0, 1.0])
    Y = run(g, [[150 * DEG, -150 * DEG, 0, 0, 0, 0]])
    lsb = 5.0 / 2**16
    assert Y[0, 0] == 5.0 - lsb and Y[0, 1] == 0.0 and Y[0, 2] == 2.5


def test_quantisation_to_the_adc_step():
    g = Gyro(ideal=True, adc_bits=8)
    lsb = 5.0 / 256
    U = np.zeros((400, 6))
    U[:, 0] = np.linspace(-20, 20, 400) * DEG
    V = run(g, U)[:, 0]
    codes = V / lsb
    np.testing.assert_array_equal(codes, np.round(codes))  # every output is a code of the A/D
    steps = np.diff(np.unique(V))
    np.testing.assert_allclose(steps, lsb, rtol=1e-12)  # a staircase of exactly one step
    analog_v = 2.5 + g.p["scale_factor"][0] * U[:, 0]
    assert np.max(np.abs(V - analog_v)) <= lsb / 2 * (1 + 1e-12)


@pytest.mark.parametrize("f, f_seen", [(13.0, 13.0), (60.0, 40.0)])  # 60 Hz mains aliases to 40 Hz at 100 Hz
def test_emi_tone_at_its_frequency_and_filtered_amplitude(f, f_seen):
    a = 0.5 * DEG
    g = Gyro(**{**QUIET, "emi_amplitude": [a, 0, 0], "emi_frequency": [f] * 3, "filter_order": 1}, **FINE)
    n = 1000
    r = to_rate(g, run(g, np.zeros((n, 6)))[:, :3])[:, 0]
    r = r - r.mean()
    spec = np.abs(np.fft.rfft(r)) * 2 / n
    freqs = np.fft.rfftfreq(n, DT)
    k = int(np.argmax(spec))
    assert freqs[k] == pytest.approx(f_seen)
    gain = 1 / math.sqrt(1 + (f / g.p["bandwidth"][0]) ** 2)  # first-order |H|
    assert spec[k] == pytest.approx(a * gain, rel=1e-6)


@pytest.mark.parametrize("order", [1, 2])
def test_analogue_filter_step_response_is_exact(order):
    """ZOH-discretised low-pass against its analytic step response at the samples."""
    fc, zeta = 8.0, 0.4
    w = 2 * math.pi * fc
    g = Gyro(**{**QUIET, "filter_order": order, "bandwidth": [fc] * 3, "damping": [zeta] * 3}, **FINE)
    e0 = to_rate(g, g.y[:3])  # at rest on the Earth rate
    step = 10 * DEG
    Y = to_rate(g, run(g, np.tile([step, 0, 0, 0, 0, 0], (60, 1)))[:, :3])
    t = DT * np.arange(1, 61)
    if order == 1:
        s = 1 - np.exp(-w * t)
    else:
        wd = w * math.sqrt(1 - zeta**2)
        s = 1 - np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta * w / wd * np.sin(wd * t))
    np.testing.assert_allclose(Y[:, 0] - e0[0], step * s, atol=2 * rate_resolution(g)[0] + 1e-12)
    assert abs(analog.frequency_response(order, [fc] * 3, [zeta] * 3, [0.0] * 3)[0] - 1) < 1e-15


def test_warm_up_drift_follows_the_configured_exponential():
    kT = np.array([0.01, -0.02, 0.005]) * DEG
    Tamb, dT, tau, Tref = 293.15, 7.0, 120.0, 298.15
    g = Gyro(**{**QUIET, "temp_coeff": kT}, **FINE, temp_ambient=Tamb, self_heating=dT, warmup_time=tau,
             temp_ref=Tref)
    e = earth_body_ref(g.p["latitude"], g.p["heading"], np.zeros(3))
    n = 60000  # 600 s = 5 τ
    Y = run(g, np.zeros((n, 6)))
    t_hold = DT * np.arange(n)  # the drift is held over [t, t + dt]
    T_model = Tamb + dT * (1 - np.exp(-t_hold / tau))
    drift = to_rate(g, Y[:, :3]) - e
    np.testing.assert_allclose(drift, kT * (T_model - Tref)[:, None], atol=2 * rate_resolution(g).max())
    np.testing.assert_allclose(Y[:, 3], Tamb + dT * (1 - np.exp(-(t_hold + DT) / tau)), rtol=1e-14)
    # offset, rise and time constant read back by a free exponential fit (scipy)
    (c0, c1, tau_fit), _ = curve_fit(lambda t, c0, c1, tau_: c0 + c1 * (1 - np.exp(-t / tau_)), t_hold,
                                     drift[:, 1] / DEG, p0=(0.0, -0.1, 60.0))
    assert tau_fit == pytest.approx(tau, rel=1e-4)
    assert c1 * DEG == pytest.approx(kT[1] * dT, rel=1e-4)
    assert c0 * DEG == pytest.approx(kT[1] * (Tamb - Tref), rel=1e-4)


@pytest.mark.parametrize("kw, name", [
    ({"scale_factor": [0.7, -0.7, 0.7]}, "scale_factor"),
    ({"scale_factor": [0.7, 0.0, 0.7]}, "scale_factor"),
    ({"scale_factor": [0.7, float("nan"), 0.7]}, "scale_factor"),
    ({"scale_factor_error": [-1.0, 0, 0]}, "scale_factor_error"),
    ({"adc_bits": 0}, "adc_bits"),
    ({"adc_bits": -3}, "adc_bits"),
    ({"adc_max": -1.0}, "adc_max"),
    ({"filter_order": 3}, "filter_order"),
    ({"bandwidth": [40, 0, 40]}, "bandwidth"),
    ({"arw": [-1e-4, 0, 0]}, "arw"),
    ({"bias_corr_time": [0, 20, 20]}, "bias_corr_time"),
    ({"warmup_time": 0.0}, "warmup_time"),
    ({"gain": [1, 1, 0]}, "gain"),
    ({"latitude": 2.0}, "latitude"),
    ({"latitude": float("inf")}, "latitude"),
    ({"misalignment": np.eye(3) * 0.01}, "misalignment"),
    ({"misalignment": np.zeros(3)}, "misalignment"),
    ({"temp_ambient": -5.0}, "temp_ambient"),
])
def test_bad_parameters_name_parameter_and_value(kw, name):
    with pytest.raises(ParameterError, match=rf"parameter {name}(\[[0-9,]+\])?=") as e:
        Gyro(**kw)
    assert e.value.name.split("[")[0] == name


def test_nan_input_raises_input_error_naming_the_element():
    g = Gyro()
    with pytest.raises(InputError, match=r"input att_true\[2\]=nan"):
        g.step(0.0, DT, np.array([0, 0, 0, 0, float("nan"), 0]))
    with pytest.raises(InputError, match=r"input rate_true\[1\]=inf"):
        g.step(0.0, DT, np.array([float("inf"), 0, 0, 0, 0, 0]))


U_MOVE = np.column_stack([np.sin(np.arange(500)[:, None] * 0.02 * np.array([1, 2, 3])) * 0.5,
                          np.zeros((500, 3)) + 0.1])


def test_same_seed_bit_identical_different_seed_differs_reset_reseeds():
    a, b, c = Gyro(seed=5), Gyro(seed=5), Gyro(seed=6)
    Ya, Yb, Yc = run(a, U_MOVE), run(b, U_MOVE), run(c, U_MOVE)
    np.testing.assert_array_equal(Ya, Yb)
    assert np.mean(Ya[:, :3] != Yc[:, :3]) > 0.9
    a.reset()
    np.testing.assert_array_equal(run(a, U_MOVE), Ya)


def test_state_round_trip_continues_bit_identically():
    g = Gyro(filter_order=2)
    run(g, U_MOVE[:100])
    s = g.get_state()
    Y1 = run(g, U_MOVE[100:], t0=1.0)
    h = Gyro(seed=99, ideal=True)  # a different instance, even configured otherwise
    h.set_state(s)
    np.testing.assert_array_equal(run(h, U_MOVE[100:], t0=1.0), Y1)
    g.set_state(s)
    np.testing.assert_array_equal(run(g, U_MOVE[100:], t0=1.0), Y1)
