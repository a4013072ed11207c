"""Gyro random errors: the Allan deviation of a one-hour static record (allantools, an
independent implementation) recovers the configured angle random walk and bias instability."""
import math

import allantools
import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from test_gyro_model import FINE, QUIET, earth_body_ref, rate_resolution, run, to_rate

from gyroalign_components.gyro.core import Gyro
from gyroalign_components.gyro.noise import C_GM, N_DRAWS

DT = 0.01
N_HOUR = 360_000  # one hour at 100 Hz


def gm_avar(T, tau_b):
    """Allan variance of a unit-variance first-order Gauss–Markov process of correlation time tau_b."""
    x = T / tau_b
    return (2 / x) * (1 - (3 - 4 * np.exp(-x) + np.exp(-2 * x)) / (2 * x))


def test_gauss_markov_allan_peak_constant():
    """σ_B = B / C_GM: C_GM is the maximum of the Gauss–Markov Allan deviation (in units of σ_B)."""
    r = minimize_scalar(lambda x: -gm_avar(x, 1.0), bounds=(0.1, 10), method="bounded", options={"xatol": 1e-10})
    assert math.sqrt(-r.fun) == pytest.approx(C_GM, rel=1e-12)
    assert r.x == pytest.approx(1.8926, abs=1e-4)


def test_vectorised_record_is_bit_identical_to_stepping():
    g = Gyro(seed=3)
    s = g.get_state()
    stepped = np.array([g.noise.step(g.rng.standard_normal(N_DRAWS)) for _ in range(3000)])
    end = g.get_state()
    g.set_state(s)
    recorded = g.noise.record(g.rng.standard_normal((3000, N_DRAWS)))
    np.testing.assert_array_equal(recorded, stepped)
    h = Gyro()
    h.set_state(end)
    np.testing.assert_array_equal(g.noise.b, h.noise.b)
    np.testing.assert_array_equal(g.noise.r, h.noise.r)
    assert g.rng.bit_generator.state == h.rng.bit_generator.state


def test_step_outputs_exactly_that_noise():
    """A noise-only gyro's volts convert back to the Earth rate plus the recorded noise (A/D resolution)."""
    noise_only = {k: v for k, v in QUIET.items() if k not in ("arw", "bias_instability", "rrw")}
    g, ref = Gyro(**noise_only, **FINE, seed=11), Gyro(**noise_only, **FINE, seed=11)
    rate = to_rate(g, run(g, np.zeros((2000, 6)))[:, :3])
    n = ref.noise.record(ref.rng.standard_normal((2000, N_DRAWS)))
    e = earth_body_ref(g.p["latitude"], g.p["heading"], np.zeros(3))
    assert np.all(np.abs(rate - e - n) <= rate_resolution(g) * 1.01 + 1e-15)


def test_allan_deviation_recovers_arw_and_bias_instability():
    g = Gyro()  # the default ADXRS150-class noise
    p = g.p
    rec = g.noise.record(g.rng.standard_normal((N_HOUR, N_DRAWS)))
    taus = np.unique(np.r_[1.0, DT * 2.0 ** np.arange(0, 15)])  # octaves up to 164 s, and 1 s
    for i in range(3):
        T, adev, _, _ = allantools.oadev(rec[:, i], rate=1 / DT, data_type="freq", taus=taus)
        # ARW: the Allan deviation at τ = 1 s on the −½ slope
        N_est = adev[T == 1.0][0]
        assert N_est == pytest.approx(p["arw"][i], rel=0.10)
        # bias instability: weighted least squares of σ²(T) = N²/T + B²·g(T)/C² + K²T/3 over all T
        A = np.column_stack([1 / T, gm_avar(T, p["bias_corr_time"][i]) / C_GM**2, T / 3]) / adev[:, None] ** 2
        (N2, B2, K2), *_ = np.linalg.lstsq(A, np.ones_like(T), rcond=None)
        assert math.sqrt(N2) == pytest.approx(p["arw"][i], rel=0.10)
        assert math.sqrt(B2) == pytest.approx(p["bias_instability"][i], rel=0.25)
