"""The estimator study in a reduced mode (gyroalign/study/estimators.py): one seed pair no tuning used, two
non-periodic motions, 30 s through the chain (the co-simulation's cores, bit for bit)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from gyroalign import experiments, scoring, system
from gyroalign.cosim import chain
from gyroalign.study import evaluation, peers, report, runs, tuning

SEEDS = (1, 0)  # neither a tuning nor an evaluation pair
assert SEEDS not in runs.TUNE_SEEDS + runs.EVAL_SEEDS


@pytest.fixture(scope="module", params=["multisine", "profile"])
def norms(request):
    sc = tuning.chain_scores(request.param, SEEDS, stop_time=30.0)
    return {est: float(np.linalg.norm(rms)) for est, (rms, *_) in sc.items()}, sc


def test_headline_ordering(norms):
    """On non-periodic motion the bias filter beats FK, the thesis's fuzzy EKF (by 2×), the gyro alone
    and the ahrs peers; the thesis's chain is worse than its own FK (the raw encoders') there (dynamic
    compensation removes real motion). (Against filterpy's KF on the same FK it is within ±10 %, either
    way: results/estimators.md.)"""
    n, _ = norms
    best = n["bias_kf"]
    assert best < n["fk"] and best <= 0.5 * n["fuzzy_ekf"] and best < 0.3 * n["gyro_static"]
    assert best < min(n["mahony"], n["madgwick"])
    assert n["fuzzy_ekf"] > n["fk_encoders"]


def test_bias_filter_is_never_worse_than_fk_on_an_axis(norms):
    _, sc = norms
    assert np.all(sc["bias_kf"][0] < sc["fk"][0])


def test_the_lti_fusion_floor_is_below_every_filter_of_the_two_signals(norms):
    """The floor of any linear time-invariant fusion of the FK and the rates (fusion_bound.py, non-causal) is
    below bias_kf, the adaptive one, the oracle, FK and every peer, in RMS and in SD about the mean (a sanity
    check: on these 25 s windows, few Welch segments, the estimate comes out low; its accuracy is
    tests/test_fusion_bound.py's)."""
    n, sc = norms
    for e in ("bias_kf", "adaptive_bias_kf", "oracle", "fk", *runs.PEERS):
        assert n["floor"] < n[e], e
        assert np.linalg.norm(sc["floor"][2]) < np.linalg.norm(sc[e][2]), e


def test_report_has_every_estimator_and_the_targets(norms):
    _, sc = norms
    thesis_run = {"fuzzy_ekf", "ekf_fixed", "ekf_ratio", "fk_encoders", "gyro_dyn"}
    per_run = {"fuzzy_ekf": {e: v for e, v in sc.items() if e in thesis_run},
               "bias_kf": {e: v for e, v in sc.items() if e not in thesis_run}}
    pairs = (SEEDS, (2, 1))
    oracle = {k: [1e-3] * 3 for k in tuning.ORACLE_GRIDS}
    raw = {"scenarios": ["multisine"], "seeds": list(pairs), "oracles": {"multisine": oracle},
           "bias": {("multisine", SEEDS, "bias_kf"): (np.zeros(3), np.full(3, 1e-3))}, "series": None, "wall": 1.0,
           "scores": {("multisine", s, run): v for s in pairs for run, v in per_run.items()}}
    text = report.report(raw)
    for label in (*runs.LABELS.values(), report.FLOOR_LABEL, "- the floor: per run"):
        assert label in text
    assert "| bias_kf RMS norm ≤ oracle on every scenario |" in text


def test_coordinate_search_finds_each_axis_minimum_and_one_scalar_of_least_total_cost():
    """Per-axis parameters take each axis's own best grid value; a scalar one the value of least
    summed cost over the axes (cost: separable quadratics with known minima)."""
    a_best, s_best = np.array([0.1, 0.3, 0.2]), np.array([1.0, 2.0, 2.5])

    def cost(v):
        return (np.asarray(v["a"]) - a_best) ** 2 + (v["s"] - s_best) ** 2

    found = tuning.coordinate_search(cost, {"a": [0.0] * 3, "s": 0.0},
                                    {"a": [0.0, 0.1, 0.2, 0.3], "s": [0.0, 1.0, 2.0, 3.0]})
    assert found == {"a": [0.1, 0.3, 0.2], "s": 2.0}


def test_coordinate_search_weighs_the_cases_and_bounds_the_unweighted_cost():
    """Two cases with minima at 0 and 0.3: equal weights pick the middle; a weight of 10 on case 2 moves
    every axis to its minimum; the bound still applies to the cost itself, not to the weighted one."""
    def cost(v):
        g = np.asarray(v["a"])
        return np.array([(g - 0.0) ** 2, (g - 0.3) ** 2])

    grid = {"a": [0.0, 0.1, 0.15, 0.2, 0.3]}
    assert tuning.coordinate_search(cost, {"a": [0.0] * 3}, grid)["a"] == [0.15] * 3
    w = np.array([[1.0], [10.0]])
    assert tuning.coordinate_search(cost, {"a": [0.0] * 3}, grid, weight=w)["a"] == [0.3] * 3
    assert tuning.coordinate_search(cost, {"a": [0.0] * 3}, grid, weight=w, bound=0.05)["a"] == [0.2] * 3


def test_coordinate_search_with_a_bound_keeps_to_the_values_whose_every_case_is_within_it():
    """Two cases per axis: the least total cost breaks the bound in case 2 on axes 1 and 3; axis 2
    has no value within it and takes its least total cost."""
    def cost(v):
        g = np.asarray(v["a"])
        return np.array([40 * (g - 0.3) ** 2, 0.5 + 2 * g * np.array([1.0, 15.0, 1.0])])  # case 2 grows with g

    grid = {"a": [0.0, 0.1, 0.2, 0.3]}
    assert tuning.coordinate_search(cost, {"a": [0.0] * 3}, grid)["a"] == [0.3, 0.0, 0.3]
    assert tuning.coordinate_search(cost, {"a": [0.0] * 3}, grid, bound=1.0)["a"] == [0.2, 0.0, 0.2]


def test_the_run_cache_is_keyed_by_the_tunings_and_covers_every_module_the_runs_import(monkeypatch):
    """Another tuning gets another cache folder; RUN_MODULES holds every gyroalign module that the
    study and the master import (but the study itself and the progress bars)."""
    first = evaluation.cache_dir()
    assert evaluation.cache_dir() == first
    monkeypatch.setitem(peers.TUNED["madgwick"], "gain", 0.02)
    assert evaluation.cache_dir() != first
    code = ("import sys, gyroalign.study.estimators, gyroalign.cosim.master; "
            "print(' '.join(m for m in sys.modules if m.startswith('gyroalign.')))")
    imported = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    modules = {m.removeprefix("gyroalign.") for m in imported.split()}
    packages = {"cosim", "packaging", "study", "thesis", "packaging.shim"}
    assert modules - set(evaluation.RUN_MODULES) - packages == {"study.estimators", "study.report", "progress"}


def test_coordinate_search_with_a_bound_keeps_an_axis_that_the_picks_together_put_over_it():
    """Axis 1's cost couples to axis 2's value: trying a value on all axes at once, axis 1 is best at
    1 and within the bound, but with axis 2 at its own pick 0 it goes over: it keeps its start."""
    def cost(v):
        a = np.asarray(v["a"])
        return np.array([[1 - 0.5 * a[0] + 0.6 * a[0] * (1 - a[1]), 1 + 0.1 * a[1], 1.0]])

    grid = {"a": [0.0, 1.0]}
    assert tuning.coordinate_search(cost, {"a": [0.0] * 3}, grid)["a"] == [1.0, 0.0, 0.0]
    assert tuning.coordinate_search(cost, {"a": [0.0] * 3}, grid, bound=1.0)["a"] == [0.0, 0.0, 0.0]


def test_bias_bound_is_the_steady_state_of_the_kalman_recursion_and_the_continuous_wiener_bound():
    """bias_bound equals the filter's covariance recursion iterated to its steady state; without the
    random walk it equals the continuous-time bound √(N²(√(1/τ² + 2σ_B²/(τN²)) − 1/τ)), σ_B = B/C_GM,
    to 0.1 % at T = 10 ms."""
    from gyroalign_components.gyro.noise import C_GM
    deg = np.pi / 180
    N, B, tau, K, T = 0.05 * deg, 50 * deg / 3600, 20.0, 3e-4 * deg, runs.DT
    got = runs.bias_bound([N, N], [B, B], [tau, tau], [K, 0.0])
    phi = float(np.exp(-T / tau))
    qg, qr, R = (B / C_GM) ** 2 * (1 - phi**2), K * K * T, N * N / T
    a, b, c = (1 * deg) ** 2, 0.0, (1 * deg) ** 2  # P = [[a, b], [b, c]], H = [1 1]
    for _ in range(400_000):  # the random walk's mode settles over ~1e5 steps
        a, b, c = phi * phi * a + qg, phi * b, c + qr  # P⁻ = F P Fᵀ + Q
        ha, hc = a + b, b + c  # P⁻Hᵀ
        s = ha + hc + R
        a, b, c = a - ha * ha / s, b - ha * hc / s, c - hc * hc / s
    assert np.sqrt(a + 2 * b + c) == pytest.approx(got[0], rel=1e-6)
    s2 = (B / C_GM) ** 2
    assert got[1] == pytest.approx(np.sqrt(N * N * (np.sqrt(1 / tau**2 + 2 * s2 / (tau * N * N)) - 1 / tau)), rel=1e-3)
    assert got[0] > got[1]  # the random walk only adds


def test_the_true_bias_does_not_see_the_white_noise_only_the_static_bias_it_left():
    """bias_check's truth re-steps the gyro without its white noise (CLEAN_GYRO, the same draws) and with
    the run's own static bias b_s: two runs of the same seeds, one with twice the ARW, differ in their
    truths by exactly what their static biases differ by, aligned, A·(b_s2 − b_s1) (1e-12 rad/s). It
    fails if the rerun kept the white noise, drew other numbers, or used another static bias."""
    truths, static = [], []
    for k in (1.0, 2.0):
        p = runs.parameters("pitch_sin", SEEDS, "bias_kf")
        p["gyro"]["arw"] = [k * a for a in system.port("gyro", "arw").start]
        r = chain.run_chain(p, runs.BIAS_TIME + 12.0)
        truths.append(runs.bias_check(r, p)[1])
        static.append(runs.vec(r, "compensator.bias_static")[-1])
    A = np.asarray(experiments.BEST_COMPENSATOR["align_matrix"])
    assert np.max(np.abs(static[1] - static[0])) > 1e-5  # the white noise moved the static bias
    assert np.max(np.abs((truths[0] - truths[1]) - A @ (static[1] - static[0]))) < 1e-12


def test_the_fk_is_constant_at_rest_so_its_measured_error_there_is_the_parameter_minimum():
    """fk_rest_error on a rest run: the FK's error about its mean is rounding (< 1e-15 rad), so bias_kf's R
    at rest is fk_error_rest's minimum on every axis."""
    r = chain.run_chain(runs.parameters("rest", SEEDS, "bias_kf"), 20.0)
    e = runs.vec(r, "platform.att_fk") - runs.vec(r, "platform.att_true")
    assert np.max(e[scoring.start_index(r):].std(axis=0)) < 1e-15
    assert tuning.fk_rest_error([r]) == [system.port("fuzzy_ekf", "fk_error_rest").min] * 3
