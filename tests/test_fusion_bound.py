"""The LTI fusion floor (gyroalign/study/fusion_bound.py) on errors whose best fusion is known."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gyroalign.study import fusion_bound

T, N = 0.01, 6000


def analytic_white(s_z: float, n: float) -> float:
    """√∫S_z S_g/(S_z + S_g) df of a white FK error (SD s_z) and a gyro of white rate noise (SD n per sample)
    summed by rectangles: S_z = 2 s_z² T, S_g = 2 n² T |T/(1 − e^{−jωT})|² (one-sided)."""
    f = np.linspace(0.0, 0.5 / T, 200001)[1:]
    S_z, S_g = 2 * s_z**2 * T, 2 * n**2 * T * (T / np.abs(1 - np.exp(-2j * np.pi * f * T))) ** 2
    return math.sqrt(np.sum(S_z * S_g / (S_z + S_g)) * (f[1] - f[0]))


def test_errors_that_cancel_are_fused_away():
    """e_g = −e_z: (z + g)/2 is exact, so the floor is 0 (to rounding) however large each error is."""
    rng = np.random.default_rng(1)
    e_z = np.cumsum(rng.normal(0, 1e-3, (N, 3)), axis=0) + rng.normal(0, 1e-3, (N, 3))
    assert np.all(np.sqrt(fusion_bound.floor_variance(e_z, -e_z, T)) < 1e-8 * e_z.std(axis=0))


@pytest.mark.parametrize("n_samples, low", [(60000, 0.93), (6000, 0.8)])
def test_white_fk_and_gyro_noise_give_the_wiener_floor(n_samples, low):
    """Independent white FK error and white rate noise: the floor is the two-sensor Wiener fusion's
    √∫S_z S_g/(S_z + S_g) df, up to 7 % low on 10 min and up to 20 % low on a study's 55 s window (the estimate of
    |S_zg|² is biased up by S_z S_g over the number of Welch segments, and the lowest bins are lost), and
    below the error of the best complementary filter on the same signals (a causal LTI fusion)."""
    rng = np.random.default_rng(2)
    for s_z, n in ((0.01, 0.05), (0.001, 0.05)):
        truth = np.cumsum(rng.normal(0, 0.01, (n_samples, 3)), axis=0)
        e_z, e_r = rng.normal(0, s_z, (n_samples, 3)), rng.normal(0, n, (n_samples, 3))
        fl = np.sqrt(fusion_bound.floor_variance(e_z, np.cumsum(e_r, axis=0) * T, T))
        ratio = fl / analytic_white(s_z, n)
        assert np.all((ratio > low) & (ratio < 1.02)), ratio
        if n_samples > N:
            continue
        z, u = truth + e_z, np.diff(np.r_[truth[:1], truth], axis=0) / T + e_r
        best = np.inf
        for tau in (0.01, 0.03, 0.1, 0.3, 1.0):
            k, a, err = T / (tau + T), z[0].copy(), []
            for i in range(N):
                a = (1 - k) * (a + T * u[i]) + k * z[i]
                err.append(a - truth[i])
            best = min(best, float(np.linalg.norm(np.std(err[500:], axis=0))))
        assert np.linalg.norm(fl) < best


def test_a_tone_on_the_fk_is_taken_out():
    """A 0.1° tone at 4.5 Hz on the FK (the transmissions' ringing) and a gyro with 0.05 °/√s: the floor is
    far below the tone's 0.071° RMS (the gyro carries that band)."""
    rng = np.random.default_rng(3)
    t = np.arange(N) * T
    deg = math.pi / 180
    e_z = 0.1 * deg * np.sin(2 * np.pi * 4.5 * t)[:, None] * np.ones(3) + rng.normal(0, 0.002 * deg, (N, 3))
    e_g = np.cumsum(rng.normal(0, 0.05 * deg / math.sqrt(T), (N, 3)), axis=0) * T
    fl = np.sqrt(fusion_bound.floor_variance(e_z, e_g, T)) / deg
    assert np.all(fl < 0.015), fl


def test_floor_of_a_record_adds_the_fk_mean():
    """floor(): RMS² = mean(e_z)² + SD² per axis (the gyro's integral has no level), and at zero rate error
    the gyro is exact, so the floor is the FK's mean alone."""
    rng = np.random.default_rng(4)
    truth = np.cumsum(rng.normal(0, 1e-3, (N, 3)), axis=0) * 0.1
    fk = truth + np.array([1e-3, -2e-3, 5e-4]) + rng.normal(0, 1e-4, (N, 3))
    w = rng.normal(0, 0.1, (N, 3))
    rms, sd = fusion_bound.floor(truth, fk, w, w, T)
    np.testing.assert_allclose(rms, np.abs((fk - truth).mean(axis=0)), rtol=1e-9)
    assert np.all(sd < 1e-9)
    rms, sd = fusion_bound.floor(truth, fk, w, w + rng.normal(0, 0.05, (N, 3)), T)
    np.testing.assert_allclose(rms**2, (fk - truth).mean(axis=0) ** 2 + sd**2, rtol=1e-12)
    assert np.all((sd > 0) & (sd < 1e-4 * 1.01))
