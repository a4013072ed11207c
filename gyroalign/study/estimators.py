"""The estimator study (issue 12): every shipped estimator, FK, the gyro-only stages and the peers
on nine motions, over seed pairs, through the FMU co-simulation; writes results/estimators.md and
results/estimators.png.

    python -m gyroalign.study                 # the study: 20 evaluation seed pairs per scenario
    python -m gyroalign.study --tune          # re-derive the frozen tunings on the tuning seed pairs
    python -m gyroalign.study --ablation      # the steps from earlier rounds' best chains, tuning seed pairs

Procedure:
- Tuning (``--tune``, chain, TUNE_SEEDS only): each frozen estimator's noise parameters per axis by
  coordinate search on a log grid, cost per axis Σ over the cases of RMS/‖RMS_0‖, RMS_0 bias_kf's with the
  values frozen before (so a repeated ``--tune`` also moves its own weights), bias_kf's R at rest and its
  bias prior measured instead (fk_rest_error, bias_prior); the printed values are frozen in experiments.BEST_KF,
  ADAPTIVE_KF and peers.TUNED. The evaluation seeds never enter.
- Oracle: the fixed-Q/R bias filter (bias_kf, no shaping state) searched the same way per scenario
  against the truth, on the first ORACLE_SEEDS evaluation pairs through the chain (a bound, so it
  may see the evaluation truth), then co-simulated on every evaluation pair like the others.
- Evaluation: per scenario and EVAL_SEEDS pair, two co-simulations (``COSIM``): the static-
  compensation chain with bias_kf and the thesis's dynamically compensated chain with its fuzzy EKF.
  The other estimator settings (``RESTEP``: adaptive_bias_kf, the oracle, the fixed and ratio
  weightings) re-step the estimator's core, which equals its FMU bit for bit (``gyroalign validate``),
  on the co-simulated signals of the same run (chain.rerun); FK, the gyro-only stages and the peers
  are computed on those signals too. Score: gyroalign/scoring.py from the rise
  of ``running`` + SKIP s; per axis the mean RMS and max over seeds with a 95 % t interval.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import pickle
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

import gyroalign_components
from gyroalign import experiments, paths, scoring, ssv, system
from gyroalign.cosim import chain
from gyroalign.files import atomic_write
from gyroalign.packaging import build
from gyroalign.study import fusion_bound, peers
from gyroalign_components.common.rotation import wrap_angle

RESULTS = paths.results_dir()  # ./results
WORK = paths.build_dir() / "study"
STOP, SKIP, DT = 60.0, 5.0, system.DT
DEG = math.pi / 180.0
TUNE_SEEDS = ((11, 10), (21, 20), (31, 30))  # (gyro, platform): tuning only
EVAL_SEEDS = tuple((100 + i, 200 + i) for i in range(20))  # evaluation only
ORACLE_SEEDS = 1  # the oracle's search uses the first evaluation pair
BIAS_TIME = 30.0  # s after the rise: the bias check
BIAS_WINDOW = 1.0  # s either side of it: the true bias's fit
EQUAL = 1e-6  # RMS ratios within this of 1 are equal (an estimate that follows FK to rounding)
RAW_BIAS = (("pitch_sin", "multisine"), 3)  # the bias check on uncompensated rates: scenarios, pairs

# scenario -> MotionProfile parameters; "multisine" takes its phases from the gyro seed
SCENARIOS = {
    "rest": {"scenario": "static"},
    "pitch_sin": {"scenario": "pitch_sin"},
    "roll_sin": {"scenario": "roll_sin"},
    "yaw_sin": {"scenario": "yaw_sin"},
    "heave_sin": {"scenario": "heave_sin"},
    "pitch_sin_2.2s": {"scenario": "pitch_sin", "period": 2.2},
    "pitch_sin_5s": {"scenario": "pitch_sin", "period": 5.0},
    "multisine": {"scenario": "multisine"},
    "profile": {"scenario": "csv", "csv_path": experiments.PROFILE},
}
PRIMARY = {"roll_sin": 1, "yaw_sin": 3}  # dynamic compensation's primary axis (2 = pitch otherwise)

THESIS = {"filter": "fuzzy_ekf", "mode": "thesis", "weighting": "thesis"}
# co-simulated run -> (static compensation only?, Platform parameters, FuzzyEKF parameters); the thesis's chain
# has the FK of the raw encoders
COSIM = {"bias_kf": (True, experiments.BEST_PLATFORM, experiments.BEST_KF), "fuzzy_ekf": (False, {}, THESIS)}
# re-stepped estimator -> (the co-simulated run whose signals it takes, parameters; None = the oracle's)
RESTEP = {"adaptive_bias_kf": ("bias_kf", experiments.ADAPTIVE_KF), "oracle": ("bias_kf", None),
          "ekf_fixed": ("fuzzy_ekf", {**THESIS, "weighting": "fixed"}),
          "ekf_ratio": ("fuzzy_ekf", {**THESIS, "weighting": "ratio"})}
LABELS = {
    "bias_kf": "bias KF (ours, frozen)", "adaptive_bias_kf": "adaptive bias KF (ours, frozen)",
    "oracle": "oracle: bias KF tuned per scenario on truth",
    "fuzzy_ekf": "fuzzy EKF, the thesis's (dyn. comp. 1+2)", "ekf_fixed": "EKF fixed Q/R (dyn. comp. 1+2)",
    "ekf_ratio": "fuzzy EKF ratio weighting (dyn. comp. 1+2)",
    "fk": "forward kinematics only (the play and the deflections out: the best chain's)",
    "fk_encoders": "forward kinematics of the raw encoders (the thesis's chain)",
    "gyro_static": "gyro only, static compensation + alignment", "gyro_dyn": "gyro only, + dynamic compensation 1+2",
    "complementary": "peer: complementary filter", "mahony": "peer: ahrs Mahony (vectors from FK)",
    "madgwick": "peer: ahrs Madgwick (vectors from FK)", "filterpy_kf": "peer: filterpy attitude+bias KF",
}
PEERS = tuple(peers.PEERS)
FIELDS = ["platform.att_true", "platform.att_fk", "platform.rate_true", "compensator.rate_comp",
          "compensator.att_gyro", "fuzzy_ekf.att_est", "fuzzy_ekf.bias_est"]


def parameters(scenario: str, seeds, run: str) -> dict:
    """{component: {parameter: value}} of one run."""
    motion = dict(SCENARIOS[scenario])
    if motion["scenario"] == "multisine":
        motion["seed"] = seeds[0]
    static, platform, ekf = COSIM[run]
    if static:
        comp = experiments.BEST_COMPENSATOR
    else:  # the thesis's chain: dynamic compensation over one motion period on the motion's axis
        period = motion.get("period", 3.0)
        comp = {**experiments.get("pitch_sin").params["compensator"], "window": round(period / DT),
                "primary_axis": PRIMARY.get(scenario, 2)}
    return {"motion_profile": motion, "compensator": dict(comp), "fuzzy_ekf": dict(ekf),
            "gyro": {"seed": seeds[0]}, "platform": {**platform, "seed": seeds[1]}}


def flat(params: dict) -> dict:
    """{component: {parameter: value}} -> {"component.scalar": value} for master.simulate: every
    parameter of every component, the cores' defaults where ``params`` has none (so the .ssp's own
    parameter set changes nothing: the co-simulation runs what the chain runs)."""
    out = {}
    for c in system.COMPONENTS:
        values = {p.name: p.start for p in system.core_class(c).PORTS if p.causality == "parameter"}
        values.update(params.get(c, {}))
        out.update({f"{c}.{n}": v for _, n, v in ssv.scalar_parameters(c, values)})
    return out


def vec(r, name: str) -> np.ndarray:
    return scoring.vec(r, name)


def window(r) -> np.ndarray:
    """The scored samples of record r: from the rise of ``running`` + SKIP."""
    t = r["time"]
    return t >= t[scoring.start_index(r)] + SKIP


def floor_of(r):
    """(RMS, NaN, SD) per axis (°) of the LTI fusion floor (fusion_bound.floor) of record r's FK attitude and
    compensated rates over the scored window: an estimate of the least error of a linear time-invariant
    filter of those two signals."""
    keep = window(r)
    rms, sd = fusion_bound.floor(*(vec(r, n)[keep] for n in (scoring.TRUTH, "platform.att_fk", "platform.rate_true",
                                                              "compensator.rate_comp")), DT, wrap=wrap_angle)
    return rms * scoring.RAD_TO_DEG, np.full(3, np.nan), sd * scoring.RAD_TO_DEG


def score_of(r, est: np.ndarray):
    """(RMS, max, SD) per axis of the attitude error of ``est`` (n, 3) of record r (scoring.py's window);
    SD is about the error's mean over the window (RMS² = mean² + SD²: the mean of a filter referenced to
    the FK is the FK's static geometry offset, which none can see)."""
    keep = window(r)
    e = wrap_angle(est[keep] - vec(r, scoring.TRUTH)[keep]) * scoring.RAD_TO_DEG
    return np.sqrt(np.mean(e**2, axis=0)), np.max(np.abs(e), axis=0), e.std(axis=0)


def peer_estimate(r, name: str, kw: dict | None = None) -> np.ndarray:
    """The attitude (n, 3) of peer ``name`` (its frozen tuning, or ``kw``) on record r's compensated rates and
    FK, from the rise of ``running``."""
    u, z, k0 = vec(r, "compensator.rate_comp"), vec(r, "platform.att_fk"), scoring.start_index(r)
    return peers.PEERS[name](u, z, DT, k0, **(peers.TUNED[name] if kw is None else kw))


def bias_check(r, params: dict, after: float = BIAS_TIME) -> tuple[np.ndarray, np.ndarray]:
    """(estimated, true) gyro bias per axis ``after`` s after the rise of run r with ``params``. True:
    the rate-independent part of the error of the rate the filter sees, e = rate_comp − rate_true ≈
    b + A·ω + C·ω̇ (scale factor, misalignment, lag), least squares over ±BIAS_WINDOW about that time, with
    the gyro and the compensator re-stepped on the run's truth without the gyro's white noise, EMI
    and A/D steps (CLEAN_GYRO) and with the static bias the run's rest window measured: the same
    draws, so the same bias instability and random walk the run had, without the white noise a
    window average keeps (N/√(2 s) = 127 °/h for N = 0.05 °/√s)."""
    t, k0 = r["time"], scoring.start_index(r)
    tb = t[k0] + after
    win = np.abs(t - tb) <= BIAS_WINDOW + 1e-9
    comp = dict(params["compensator"])
    if comp.get("static_mode", "online") == "online":  # the bias the run's rest window measured, noise and all
        comp.update(static_mode="offline", bias_offline=vec(r, "compensator.bias_static")[np.searchsorted(t, tb)])
    clean = chain.rerun(r, {**params, "gyro": {**params["gyro"], **CLEAN_GYRO}, "compensator": comp},
                        ("gyro", "compensator", "fuzzy_ekf"))
    w = vec(r, "platform.rate_true")
    X = np.column_stack([np.ones(len(t)), w, np.gradient(w, t, axis=0)])[win]
    e = (vec(clean, "compensator.rate_comp") - w)[win]
    true = np.linalg.lstsq(X, e, rcond=None)[0][0]
    return vec(r, "fuzzy_ekf.bias_est")[np.searchsorted(t, tb)], true


CLEAN_GYRO = {"arw": [0.0] * 3, "emi_amplitude": [0.0] * 3, "adc_bits": 32}
"""The gyro's settings for the true bias: no white rate noise, no EMI tone, A/D steps of 1 nV."""


def bias_bound(arw, bias_instability, corr_time, rrw, dt: float = DT) -> np.ndarray:
    """Per axis, the steady-state SD of the best causal estimate of the gyro's bias when the attitude
    is known exactly (the floor, in steady state, for a filter referenced to FK): the Kalman filter of
    s_k = [g_k, r_k], g Gauss-Markov (σ_B = B/C_GM, φ = exp(−T/τ_B)), r rate random walk K,
        s_k+1 = diag(φ, 1)·s_k + w_k,  Q = diag(σ_B²(1 − φ²), K²T),
        m_k = [1 1]·s_k + v_k,          R = N²/T                (the rate error, white noise N),
    P⁻ from the discrete Riccati equation, P = P⁻ − P⁻Hᵀ(HP⁻Hᵀ + R)⁻¹HP⁻, SD = √(H P Hᵀ)."""
    from scipy.linalg import solve_discrete_are

    from gyroalign_components.gyro.noise import C_GM
    out = []
    for n, b, tau, k in zip(arw, bias_instability, corr_time, rrw):
        phi = math.exp(-dt / tau)
        F, H = np.diag([phi, 1.0]), np.ones((1, 2))
        Q, R = np.diag([(b / C_GM) ** 2 * (1 - phi**2), k * k * dt]), np.array([[n * n / dt]])
        P = solve_discrete_are(F.T, H.T, Q, R)
        P = P - P @ H.T @ np.linalg.inv(H @ P @ H.T + R) @ H @ P
        out.append(math.sqrt((H @ P @ H.T)[0, 0]))
    return np.array(out)


def scores(r, run: str, oracle_ekf: dict | None) -> dict:
    """estimator -> (RMS, max, SD) of one record of the co-simulated ``run`` and the estimators re-stepped
    on it; the bias_kf run also scores FK, the static gyro and the peers on its signals, the
    fuzzy_ekf run the FK of the raw encoders and the dynamically compensated gyro."""
    out = {run: score_of(r, vec(r, "fuzzy_ekf.att_est"))}
    for est, (src, ekf) in RESTEP.items():
        if src == run:
            q = chain.rerun(r, {"fuzzy_ekf": oracle_ekf if ekf is None else ekf}, ("fuzzy_ekf",))
            out[est] = score_of(q, vec(q, "fuzzy_ekf.att_est"))
    if run == "bias_kf":
        out["fk"] = score_of(r, vec(r, "platform.att_fk"))
        out["floor"] = floor_of(r)
        out["gyro_static"] = score_of(r, vec(r, "compensator.att_gyro"))
        for name in PEERS:
            out[name] = score_of(r, peer_estimate(r, name))
    else:
        out["fk_encoders"] = score_of(r, vec(r, "platform.att_fk"))
        out["gyro_dyn"] = score_of(r, vec(r, "compensator.att_gyro"))
    return out


def raw_bias(args) -> tuple:
    """The bias check of bias_kf on rates without static compensation (the whole turn-on bias left,
    ``bias_sigma0`` = 1 °/s), through the chain: (estimated, true) bias per axis."""
    scenario, seeds = args
    p = parameters(scenario, seeds, "bias_kf")
    p["compensator"] = {"static_mode": "off"}
    p["fuzzy_ekf"] = {**p["fuzzy_ekf"], "bias_sigma0": [1.0 * DEG] * 3}
    return bias_check(chain.run_chain(p, STOP), p)


# -- tuning and the oracle (chain) ---------------------------------------------------------------------
def chain_base(scenario: str, seeds) -> np.ndarray:
    """The best chain's record (static compensation and alignment) of one scenario and seed pair (the bias
    filters re-step on it)."""
    return chain.run_chain(parameters(scenario, seeds, "bias_kf"), STOP)


def rerun_rms(base: np.ndarray, ekf: dict) -> np.ndarray:
    """Per-axis RMS of the estimator FMU's core with ``ekf`` re-stepped on a chain record."""
    r = chain.rerun(base, {"fuzzy_ekf": ekf}, ("fuzzy_ekf",))
    return score_of(r, vec(r, "fuzzy_ekf.att_est"))[0]


def chain_scores(scenario: str, seeds, stop_time: float = STOP, oracle_ekf: dict | None = None) -> dict:
    """Every estimator's (RMS, max, SD) on one scenario and seed pair through the chain (the
    co-simulation's cores, bit for bit): the reduced study of the tests."""
    out = {}
    for run in COSIM:
        out.update(scores(chain.run_chain(parameters(scenario, seeds, run), stop_time), run,
                          oracle_ekf or experiments.BEST_KF))
    return out


def coordinate_search(cost, start: dict, grids: dict, passes: int = 1, bound: float | None = None,
                      weight=None) -> dict:
    """Per-axis coordinate search: for each parameter in turn, every grid value on all three axes;
    cost(params) is (3,) or per case (n, 3); each axis keeps its value of least total cost (Σ over the
    cases of cost·``weight``, weight 1 if None), a parameter whose start is a scalar the one value of least
    total cost over the axes; with ``bound``, only among the values whose every case's cost is ≤ bound on
    that axis (all axes for a scalar), where there are any, and an axis that the axes' picks together put
    over the bound, while it was within, keeps its value; ``passes`` rounds."""
    best = {k: np.array(v, dtype=float) for k, v in start.items()}
    here = None  # cost(best) (case, axis), when known: the bound's check
    for _ in range(passes):
        for name, grid in grids.items():
            scalar = best[name].ndim == 0
            trial = np.array([np.atleast_2d(cost({**best, name: np.array(g) if scalar else np.full(3, g)}))
                              for g in grid])  # (grid, case, axis)
            total = (trial if weight is None else trial * weight).sum(axis=1)
            ok = np.ones(total.shape, bool) if bound is None else (trial <= bound).all(axis=1)
            if scalar:
                ok, total = ok.all(axis=1), total.sum(axis=1)
            i = np.argmin(np.where(ok | ~ok.any(axis=0), total, np.inf), axis=0)
            pick = np.array(grid)[i]
            if bound is not None and scalar:
                here = trial[i]
            elif bound is not None:  # the axes' picks together: an axis they put over the bound keeps its value
                together = np.atleast_2d(cost({**best, name: pick}))
                here = np.atleast_2d(cost(best)) if here is None else here
                keep = ~(together <= bound).all(axis=0) & (here <= bound).all(axis=0)
                pick = np.where(keep, best[name], pick)
                here = None if keep.any() else together
            best[name] = pick
    return {k: v.tolist() for k, v in best.items()}


ORACLE_GRIDS = {"fk_error": [x * DEG for x in (0.02, 0.04, 0.07, 0.1, 0.15, 0.25)],
                "bias_instability": [x * DEG / 3600 for x in (10, 50, 300, 2000)],
                "arw": [x * DEG for x in (0.02, 0.05, 0.15)]}  # fixed Q and R: no rate-dependent term
# the frozen filters: arw, bias instability and RRW stay the gyro's; the FK's coloured error (the resonant
# shaping state), its white error in motion and the scale-factor uncertainty (none on a data sheet) are tuned,
# its error at rest measured (fk_rest_error). The FK's lead (fk_delay) is not searched any more: on the FK with
# the play out every search since picked 0. The lead through the gyro rate (fk_lead) is compared as a whole model
# instead (GYRO_LEAD_KF in the ablation): it passes the bound at rest only with its threshold, and a search that
# moves one parameter at a time cannot move both
KF_ORDERS = (1, 2)  # fk_colour_order, an outer loop: each order has its own best width and SD
KF_GRIDS = {"fk_colour_damping": [0.1, 0.15, 0.25, 0.4, 0.6], "fk_colour_frequency": [3.0, 3.5, 4.5, 6.0, 8.0],
            "fk_colour": [x * DEG for x in (0.02, 0.035, 0.05, 0.07, 0.1, 0.15, 0.2)],
            "fk_error": [x * DEG for x in (0.01, 0.015, 0.02, 0.03, 0.04, 0.05)],
            "scale_error": [0.0, 0.005, 0.01, 0.02], "fk_error_rate": [0.0, 0.002, 0.004, 0.008, 0.016]}
RING_GRID = [0.0, 2e-4, 4e-4, 6e-4, 1e-3, 1.5e-3]  # s: the ringing lines' gain per attitude axis (0: none)
ADAPT_GRIDS = {"fk_error": [x * DEG for x in (0.02, 0.05, 0.1)], "adapt_time": [2.0, 10.0, 30.0]}
PEER_GRIDS = {
    "complementary": {"tau": [0.05, 0.1, 0.2, 0.5, 1.0]},
    "filterpy_kf": {"r": [(x * DEG) ** 2 for x in (0.01, 0.02, 0.04, 0.07, 0.1, 0.15, 0.25)],
                    "q_b": [(x * DEG / 3600) ** 2 * 2 * DT / 20 for x in (10, 50, 300)]},
}
SCALAR_PEER_GRIDS = {"mahony": {"k_P": [0.3, 1.0, 3.0], "k_I": [0.03, 0.3]},
                     "madgwick": {"gain": [0.003, 0.01, 0.03, 0.1]}}


_BASES: list = []  # the tuning's chain records, inherited by the forked workers


def _rerun_task(args) -> np.ndarray:
    i, ekf = args
    return rerun_rms(_BASES[i], ekf)


def _peer_task(args) -> np.ndarray:
    i, name, kw = args
    return score_of(_BASES[i], peer_estimate(_BASES[i], name, kw))[0]


def oracle(scenario: str) -> dict:
    """The oracle's FuzzyEKF parameters for ``scenario`` (search on ORACLE_SEEDS evaluation pairs)."""
    bases = [chain_base(scenario, s) for s in EVAL_SEEDS[:ORACLE_SEEDS]]
    start = {k: list(system.port("fuzzy_ekf", k).start) for k in ORACLE_GRIDS}
    start["fk_error"] = experiments.BEST_KF["fk_error"]
    found = coordinate_search(lambda v: sum(rerun_rms(b, {"filter": "bias_kf", **v}) for b in bases),
                              start, ORACLE_GRIDS)
    return {"filter": "bias_kf", **found}


# the steps from the first best chain to this one (``--ablation``, TUNE_SEEDS only)
PREVIOUS_KF = {"filter": "bias_kf", "fk_error": [0.04 * DEG, 0.07 * DEG, 0.04 * DEG], "scale_error": [0.03, 0.0, 0.0],
               "fk_error_rest": [0.04 * DEG, 0.07 * DEG, 0.04 * DEG]}  # R constant, as then
LEAD_KF = {"filter": "bias_kf", "fk_lead": [0.0025, 0.0035, 0.0025], "fk_error": [0.07 * DEG, 0.1 * DEG, 0.07 * DEG],
           "fk_error_rest": [0.002 * DEG, 0.005 * DEG, 0.002 * DEG], "scale_error": [0.0] * 3}
LAST_KF = {**LEAD_KF, "fk_error": [0.05 * DEG, 0.07 * DEG, 0.05 * DEG], "fk_error_rate": [0.006, 0.008, 0.012]}
GYRO_LEAD_KF = {**LAST_KF, "fk_error_rest": [1e-9] * 3, "bias_sigma0": [6.281e-4] * 3,  # the lead through the gyro
                "scale_error": [0.03, 0.01, 0.01], "fk_error_rate": [0.008, 0.008, 0.012],
                "fk_lead_threshold": 0.03 * DEG}
DELAY_KF = {**GYRO_LEAD_KF, "fk_lead": [0.0] * 3, "fk_lead_threshold": 0.0, "fk_delay": [0.0025, 0.0035, 0.0025],
            "scale_error": [0.03, 0.01, 0.03]}  # last round's BEST_KF: the lead from the FK's own samples
COMPLIANCE_KF = {**DELAY_KF, "fk_delay": [0.0] * 3, "fk_error": [0.05 * DEG, 0.07 * DEG, 0.05 * DEG],
                 "scale_error": [0.0, 0.03, 0.01], "fk_error_rate": [0.0, 0.002, 0.0]}  # last round's, on COMPLIANCE_FK
NO_LINES = experiments.ring_lines([0.0] * 3)  # no ringing lines: a variant merged on BEST_KF (kf_variants) drops them
LINE_AXES = " and ".join(n for n, g in zip(("roll", "pitch", "yaw"), experiments.ring_gains(experiments.BEST_KF)) if g)
SHAPED_KF = {"filter": "bias_kf", "fk_delay": [0.0] * 3, "fk_lead": [0.0] * 3, "fk_error": [0.01 * DEG] * 3,
             "fk_error_rest": [1e-9] * 3, "bias_sigma0": [6.250e-4] * 3, "scale_error": [0.01, 0.0, 0.0],
             "fk_error_rate": [0.0] * 3, "fk_colour": [0.07 * DEG, 0.1 * DEG, 0.07 * DEG],
             "fk_colour_order": 1, "fk_colour_frequency": [6.0] * 3,
             "fk_colour_damping": [0.15] * 3, **NO_LINES}  # the BEST_KF of two rounds ago: one resonator per axis
SERIES_KF = {**SHAPED_KF, "scale_error": [0.0] * 3, "fk_colour_order": 2,
             "fk_colour_damping": [0.25, 0.4, 0.4]}  # last round's BEST_KF: two resonators in series, no lines
RAW_FK, PLAY_FK = {}, {"fk_backlash": experiments.BEST_PLATFORM["fk_backlash"]}  # Platform parameters
COMPLIANCE_FK = {**PLAY_FK, "fk_compliance": experiments.BEST_PLATFORM["fk_compliance"]}
ONLINE = {"static_mode": "online"}  # Compensator parameters: static compensation online, the low pass on
ALIGNED = {**experiments.BEST_COMPENSATOR, "lowpass": True}  # + the gyro alignment K̂⁻¹
# (label, Compensator parameters, Platform parameters, FuzzyEKF parameters)
ABLATION = (
    ("PREVIOUS_KF: static compensation, bias_kf (fk_error 0.04/0.07/0.04°, scale_error 0.03/0/0)", ONLINE,
     RAW_FK, PREVIOUS_KF),
    ("+ the gyro alignment K̂⁻¹ (same filter)", ALIGNED, RAW_FK, PREVIOUS_KF),
    ("+ fk_error 0.07/0.1/0.07°, R constant (no lead)", ALIGNED, RAW_FK,
     {**LEAD_KF, "fk_lead": [0.0] * 3, "fk_error_rest": LEAD_KF["fk_error"]}),
    ("+ fk_lead 2.5/3.5/2.5 ms, R constant", ALIGNED, RAW_FK, {**LEAD_KF, "fk_error_rest": LEAD_KF["fk_error"]}),
    ("+ fk_error_rest 0.002/0.005/0.002° (LEAD_KF)", ALIGNED, RAW_FK, LEAD_KF),
    ("+ fk_error_rate 6/8/12 ms, fk_error 0.05/0.07/0.05° (LAST_KF)", ALIGNED, RAW_FK, LAST_KF),
    ("+ scale_error 0.03/0.01/0.01, fk_error_rate 8 ms on roll", ALIGNED, RAW_FK,
     {**LAST_KF, "scale_error": GYRO_LEAD_KF["scale_error"], "fk_error_rate": GYRO_LEAD_KF["fk_error_rate"]}),
    ("+ fk_lead_threshold 0.03°/s, fk_error_rest the FK's at rest (fk_rest_error)", ALIGNED, RAW_FK,
     {k: v for k, v in GYRO_LEAD_KF.items() if k != "bias_sigma0"}),
    ("+ bias_sigma0 129.6 °/h (bias_prior) (GYRO_LEAD_KF)", ALIGNED, RAW_FK, GYRO_LEAD_KF),
    ("+ the lead from the FK's own samples (fk_delay 2.5/3.5/2.5 ms) in place of through the gyro rate "
     "(fk_lead), scale_error 0.03 on yaw (DELAY_KF)", ALIGNED, RAW_FK, DELAY_KF),
    ("+ the play out of the FK (platform fk_backlash = backlash), same filter", ALIGNED, PLAY_FK, DELAY_KF),
    ("+ the transmissions' quasi-static deflection out too (fk_compliance = transmission_frequency), same filter",
     ALIGNED, COMPLIANCE_FK, DELAY_KF),
    ("+ retuned on it (COMPLIANCE_KF, the last round's BEST_KF)", ALIGNED, COMPLIANCE_FK, COMPLIANCE_KF),
    ("+ the plate's quasi-static deflection put on the FK (fk_mode = mode_frequency: BEST_PLATFORM), same filter",
     ALIGNED, experiments.BEST_PLATFORM, COMPLIANCE_KF),
    ("+ no low pass on the rates (BEST_COMPENSATOR), same filter", experiments.BEST_COMPENSATOR,
     experiments.BEST_PLATFORM, COMPLIANCE_KF),
    ("+ the resonant shaping state, retuned (SHAPED_KF, the BEST_KF of two rounds ago)",
     experiments.BEST_COMPENSATOR, experiments.BEST_PLATFORM, SHAPED_KF),
    ("+ two resonators in series (fk_colour_order 2), same values", experiments.BEST_COMPENSATOR,
     experiments.BEST_PLATFORM, {**SHAPED_KF, "fk_colour_order": 2}),
    ("+ retuned, the width per axis (SERIES_KF, the last round's BEST_KF)", experiments.BEST_COMPENSATOR,
     experiments.BEST_PLATFORM, SERIES_KF),
    (f"+ the ringing lines: slider s1's 3 Hz mode on {LINE_AXES}, driven by yaw (BEST_KF)",
     experiments.BEST_COMPENSATOR, experiments.BEST_PLATFORM, experiments.BEST_KF),
    ("BEST_KF without the shaping state", experiments.BEST_COMPENSATOR, experiments.BEST_PLATFORM,
     {**experiments.BEST_KF, "fk_colour_frequency": [0.0] * 3}),
    ("BEST_KF with the low pass on the rates", ALIGNED, experiments.BEST_PLATFORM, experiments.BEST_KF),
    ("BEST_KF without the alignment", {**ONLINE, "lowpass": False}, experiments.BEST_PLATFORM, experiments.BEST_KF),
    ("BEST_KF on the raw encoders' FK", experiments.BEST_COMPENSATOR, RAW_FK, experiments.BEST_KF),
)


def _ablation_keys() -> list[str]:
    """Each ABLATION step's Platform setting as a key (JSON, sorted): steps with one key share a chain run."""
    return [json.dumps(plat, sort_keys=True) for _, _, plat, _ in ABLATION]


def _ablation_task(args) -> list[np.ndarray]:
    """Per-axis RMS of every ABLATION step of one Platform setting (its key) on one scenario and seed pair:
    one chain run, the compensator and the estimator re-stepped for each step (chain.rerun: run_chain's bits)."""
    scenario, seeds, key = args
    p = parameters(scenario, seeds, "bias_kf")
    p["platform"] = {**json.loads(key), "seed": seeds[1]}
    base = chain.run_chain(p, STOP)
    out = []
    for (_, compensator, _, ekf), k in zip(ABLATION, _ablation_keys()):
        if k == key:
            r = chain.rerun(base, {"compensator": compensator, "fuzzy_ekf": ekf}, ("compensator", "fuzzy_ekf"))
            out.append(score_of(r, vec(r, "fuzzy_ekf.att_est"))[0])
    return out


def ablation(workers: int = 2) -> str:
    """A markdown table: RMS norm (°) per scenario of each ABLATION step on the tuning pair(s)."""
    keys = _ablation_keys()
    jobs = [(s, sd, k) for k in dict.fromkeys(keys) for s in SCENARIOS for sd in TUNE_SEEDS]
    with ProcessPoolExecutor(workers) as pool:
        done = dict(zip(jobs, pool.map(_ablation_task, jobs)))
    rows = ["| step | " + " | ".join(SCENARIOS) + " |", "|---|" + "---:|" * len(SCENARIOS)]
    for n, ((label, *_), key) in enumerate(zip(ABLATION, keys)):
        i = keys[:n].count(key)  # this step's place among those of its Platform setting
        norms = [np.mean([np.linalg.norm(done[(s, sd, key)][i]) for sd in TUNE_SEEDS]) for s in SCENARIOS]
        rows.append(f"| {label} | " + " | ".join(f"{v:.4f}" for v in norms) + " |")
    return "\n".join(rows)


def on_tuning_pairs(task, description: str, argv=None) -> tuple[list, list, float]:
    """A benchmark's command line (--pairs, --workers; the evaluation pairs refused) and ``task`` mapped
    over every (scenario, pair): (pairs, results in that order, wall seconds)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--pairs", nargs="+", default=[f"{g},{p}" for g, p in TUNE_SEEDS], help="gyro,platform seed pairs")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    pairs = [tuple(int(x) for x in p.split(",")) for p in args.pairs]
    if set(pairs) & set(EVAL_SEEDS):
        ap.error(f"{sorted(set(pairs) & set(EVAL_SEEDS))}: the study's evaluation pairs")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        res = list(pool.map(task, [(s, p) for s in SCENARIOS for p in pairs]))
    return pairs, res, time.perf_counter() - t0


def fk_rest_error(bases) -> list[float]:
    """The FK's white attitude error at rest, per axis: the largest SD about its mean of att_fk − att_true
    from the rise of ``running`` over the rest records ``bases``, at least fk_error_rest's minimum (at rest
    the FK is off by a constant, its geometry offset: the SD is 2e-16 rad, rounding)."""
    low = system.port("fuzzy_ekf", "fk_error_rest").min
    sd = np.max([(vec(b, "platform.att_fk") - vec(b, "platform.att_true"))[scoring.start_index(b):].std(axis=0)
                 for b in bases], axis=0)
    return np.maximum(sd, low).tolist()


def bias_prior(keys, bases) -> list[float]:
    """The bias left at the rise of ``running`` by the static compensation, per axis: the RMS over the
    records ``bases`` of the (scenario, seeds) ``keys`` and over the axes of bias_check's true bias
    BIAS_WINDOW after the rise (its fit window starts at the rise): bias_kf's bias_sigma0."""
    true = [bias_check(b, parameters(s, seeds, "bias_kf"), after=BIAS_WINDOW)[1] for (s, seeds), b in zip(keys, bases)]
    return [float(np.sqrt(np.mean(np.square(true))))] * 3


def ring_search(kf_cost, weight, kf: dict) -> dict:
    """``kf`` with its ringing lines made anew by experiments.ring_lines (slider s1's mode driven by yaw, the
    platform's damping; any other fk_ring_* of ``kf`` is dropped), their gain per attitude axis searched over
    RING_GRID on the tuning cases, the rest of ``kf`` fixed; the cost and the bound as bias_kf's in tune."""
    fixed = {k: v for k, v in kf.items() if not k.startswith("fk_ring")}
    gain = coordinate_search(lambda v: kf_cost(fixed)(experiments.ring_lines(v["gain"])),
                             {"gain": experiments.ring_gains(kf)},
                             {"gain": RING_GRID}, bound=1.0 + EQUAL, weight=weight)["gain"]
    return {**fixed, **experiments.ring_lines(gain)}


def tune(workers: int = 2, lines_only: bool = False) -> dict:
    """The frozen tunings from TUNE_SEEDS over every scenario (printed; frozen in experiments.py and
    peers.TUNED): cost per axis Σ RMS/‖RMS_0‖ over the scenarios and tuning pairs, RMS_0 the bias filter's
    with the search's start (experiments.BEST_KF as frozen before), so that every case weighs by its
    relative change (not by 1/RMS_FK, which weighs the motions whose FK is worst least); bias_kf's values
    only among those with RMS ≤ RMS_FK on every tuning case of the axis (the target: never worse than FK),
    one search per fk_colour_order of KF_ORDERS (the order of least total cost kept), then its ringing lines'
    gains (ring_search), its fk_error_rest (fk_rest_error) and bias_sigma0 (bias_prior) measured, not
    searched; the ringing lines as frozen (experiments.BEST_KF) in the cost's RMS_0 and the searches before
    theirs. ``lines_only``: the ringing lines' search alone, from experiments.BEST_KF (to tuned_lines.json)."""
    import multiprocessing

    keys = [(s, seeds) for s in SCENARIOS for seeds in TUNE_SEEDS]
    with ProcessPoolExecutor(workers) as pool:
        _BASES[:] = list(pool.map(chain_base, *zip(*keys)))
    fk = [score_of(b, vec(b, "platform.att_fk"))[0] for b in _BASES]
    n = len(_BASES)
    with multiprocessing.get_context("fork").Pool(workers) as pool:
        def kf_cost(fixed):  # (case, axis): RMS / RMS_FK
            return lambda v: np.array(pool.map(_rerun_task, [(i, {**fixed, **v}) for i in range(n)])) / fk

        def peer_cost(name, fixed):
            return lambda v: np.array(pool.map(_peer_task, [(i, name, {**fixed, **v}) for i in range(n)])) / fk

        rest = {"filter": "bias_kf", "fk_error_rest": fk_rest_error([b for (s, _), b in zip(keys, _BASES)
                                                                      if s == "rest"]),
                "bias_sigma0": bias_prior(keys, _BASES)}
        start = {k: experiments.BEST_KF[k] for k in KF_GRIDS}
        lines = {k: v for k, v in experiments.BEST_KF.items() if k.startswith("fk_ring")}  # as frozen, searched last
        frozen = {**rest, "fk_colour_order": experiments.BEST_KF.get("fk_colour_order", 1), **lines}
        weight = fk / np.linalg.norm(kf_cost(frozen)(start) * fk, axis=1)[:, None]  # cost·weight = RMS/‖RMS_0‖
        if lines_only:
            out = {"bias_kf": ring_search(kf_cost, weight, {**experiments.BEST_KF, **rest})}
        else:
            found = []
            for order in KF_ORDERS:
                fixed = {**rest, "fk_colour_order": order, **lines}
                v = coordinate_search(kf_cost(fixed), start, KF_GRIDS, passes=2, bound=1.0 + EQUAL,
                                      weight=weight)  # the target: never worse than FK
                found.append((float(np.sum(kf_cost(fixed)(v) * weight)), {**fixed, **v}))
                print(f"bias_kf, fk_colour_order {order}: cost {found[-1][0]:.3f}", flush=True)
            out = {"bias_kf": ring_search(kf_cost, weight, min(found, key=lambda c: c[0])[1])}
        worst = kf_cost({})(out["bias_kf"]).max(axis=0)  # the bound is judged a parameter at a time: check
        print(f"bias_kf: {out['bias_kf']!r}\n  worst tuning case RMS / RMS_FK per axis: {[f'{v:.6f}' for v in worst]}",
              flush=True)
        if lines_only:
            return out
        fixed = {**out["bias_kf"], "filter": "adaptive_bias_kf"}
        out["adaptive_bias_kf"] = {**fixed, **coordinate_search(
            kf_cost(fixed), {k: experiments.ADAPTIVE_KF[k] for k in ADAPT_GRIDS}, ADAPT_GRIDS, weight=weight)}
        print(f"adaptive_bias_kf: {out['adaptive_bias_kf']!r}", flush=True)
        for name, grids in PEER_GRIDS.items():
            start = {k: peers.TUNED[name][k] for k in grids}
            out[name] = coordinate_search(peer_cost(name, {}), start, grids, passes=2, weight=weight)
            print(f"{name}: {out[name]!r}", flush=True)
        for name, grids in SCALAR_PEER_GRIDS.items():  # one gain for all axes: least total cost
            combos = [dict(zip(grids, c)) for c in np.array(np.meshgrid(*grids.values())).reshape(len(grids), -1)
                      .T.tolist()]
            costs = [float(np.sum(peer_cost(name, c)({}) * weight)) for c in combos]
            out[name] = combos[int(np.argmin(costs))]
            print(f"{name}: {out[name]!r}", flush=True)
    return out


# -- evaluation (co-simulation) ------------------------------------------------------------------------
_SYSTEM = None


def _cosim(task):
    """One evaluation run through the FMUs; returns (key, scores, bias check or None, series or None)."""
    global _SYSTEM
    from gyroalign.cosim import master

    scenario, seeds, run, oracle_ekf, ssp, cache = task
    done = _cached(cache, scenario, seeds, run)
    if done.exists():  # another study process has run it
        return pickle.loads(done.read_bytes())
    if _SYSTEM is None:
        _SYSTEM = master.System(ssp)
    rec = (["motion_profile.running"] + [f"{f}[{i}]" for f in FIELDS for i in (1, 2, 3)]
           + [f"{c}.{n}" for c in ("gyro", "compensator", "fuzzy_ekf") for n in system.core_class(c).output_names()])
    params = parameters(scenario, seeds, run)
    r = _SYSTEM.simulate(STOP, record=sorted(set(rec)), parameters=flat(params), progress=False)
    series = None
    if run == "bias_kf" and tuple(seeds) == EVAL_SEEDS[0] and scenario == "profile":
        series = {f: vec(r, f) for f in ("platform.att_true", "platform.att_fk", "fuzzy_ekf.att_est")}
        series["time"] = r["time"]
    bias = bias_check(r, params) if run == "bias_kf" else None
    result = (scenario, tuple(seeds), run), scores(r, run, oracle_ekf), bias, series
    atomic_write(done, pickle.dumps(result))
    return result


def evaluate(seeds=EVAL_SEEDS, scenarios=tuple(SCENARIOS), workers: int = 2, log=print, order=None,
             rebuild: bool = True) -> dict:
    """Build the system, find the oracles, co-simulate every run, seed pair by seed pair; each result
    is kept in cache_dir() (a rerun resumes; ``collect`` reads what is there). Returns ``collect``."""
    t0 = time.perf_counter()
    cache = cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    ssp = (build.build_system(WORK / "system") if rebuild else WORK / "system" / "ssp") / f"{experiments.DEFAULT}.ssp"
    log(f"system built in {time.perf_counter() - t0:.0f} s")
    with ProcessPoolExecutor(workers) as pool:
        todo = [s for s in scenarios if not (cache / f"oracle_{s}.pickle").exists()]
        for s, o in zip(todo, pool.map(oracle, todo)):
            (cache / f"oracle_{s}.pickle").write_bytes(pickle.dumps(o))
        oracles = {s: pickle.loads((cache / f"oracle_{s}.pickle").read_bytes()) for s in scenarios}
        log(f"oracles ({ORACLE_SEEDS} seed pair, chain) at {time.perf_counter() - t0:.0f} s")
        tasks = [(s, seed, run, oracles[s], ssp, cache) for seed in (order or seeds) for s in scenarios for run in COSIM
                 if not _cached(cache, s, seed, run).exists()]
        for n, _ in enumerate(pool.map(_cosim, tasks), 1):
            if n % 10 == 0 or n == len(tasks):
                log(f"{n}/{len(tasks)} co-simulations, {time.perf_counter() - t0:.0f} s")
        jobs = [(s, sd) for s in RAW_BIAS[0] for sd in seeds[:RAW_BIAS[1]] if not _raw_bias_file(cache, s, sd).exists()]
        for job, result in zip(jobs, pool.map(raw_bias, jobs)):
            _raw_bias_file(cache, *job).write_bytes(pickle.dumps(result))
    return collect(seeds, scenarios, cache)


def _raw_bias_file(cache: Path, scenario: str, seeds) -> Path:
    return cache / f"rawbias_{scenario}_{seeds[0]}_{seeds[1]}.pickle"


# the modules of gyroalign the study's runs execute (tests/test_study.py checks them against the imports)
RUN_MODULES = ("calibration", "cosim.chain", "cosim.master", "cosim.native_loop", "cosim.result_csv",
               "cosim.ssp_system", "cosim.stepping", "experiments", "files", "packaging.bridge", "packaging.build",
               "packaging.fmu_build", "packaging.model_description", "packaging.ssp_build", "paths", "scoring",
               "ssv", "study.fusion_bound", "study.peers", "system", "thesis.alignment", "units")


def cache_dir() -> Path:
    """WORK/cache/<digest> of the study's settings and of what its runs execute or read: RUN_MODULES,
    the C sources and the calibrations of gyroalign, the sources and profiles of its components. Another
    tuning, setting or run code never reads this cache's runs; this file's report code can change (a
    change to its run functions needs ``rm -r build/study/cache``)."""
    settings = [SCENARIOS, COSIM, RESTEP, ORACLE_GRIDS, RAW_BIAS, STOP, SKIP, ORACLE_SEEDS, BIAS_TIME, BIAS_WINDOW,
                CLEAN_GYRO, PRIMARY, FIELDS, peers.TUNED]
    h = hashlib.sha256(json.dumps(settings, sort_keys=True).encode())
    pkg, comp = Path(__file__).parent.parent, Path(gyroalign_components.__file__).parent
    files = ([pkg / f"{m.replace('.', '/')}.py" for m in RUN_MODULES] + sorted(pkg.rglob("*.[ch]"))
             + sorted((pkg / "calibrations").glob("*.ssv"))
             + sorted(f for f in comp.rglob("*") if f.suffix in (".py", ".csv") and "__pycache__" not in f.parts))
    for f in files:
        h.update((f.relative_to(pkg) if f.is_relative_to(pkg) else f.relative_to(comp.parent)).as_posix().encode()
                 + f.read_bytes())
    return WORK / "cache" / h.hexdigest()[:16]


def _cached(cache: Path, scenario: str, seeds, run: str) -> Path:
    return cache / f"{scenario}_{seeds[0]}_{seeds[1]}_{run}.pickle"


def collect(seeds=EVAL_SEEDS, scenarios=tuple(SCENARIOS), cache: Path | None = None) -> dict:
    """The cached results (in ``cache``, default cache_dir()) of the seed pairs complete for every
    scenario and run."""
    cache = cache or cache_dir()
    if not (cache / f"oracle_{scenarios[0]}.pickle").exists():
        raise FileNotFoundError(f"no study runs for this code, these settings and tunings in {cache}: run "
                                "`gyroalign study` (without --report-only)")
    done = [sd for sd in seeds if all(_cached(cache, s, sd, r).exists() for s in scenarios for r in COSIM)]
    raw = {"oracles": {s: pickle.loads((cache / f"oracle_{s}.pickle").read_bytes()) for s in scenarios},
           "scores": {}, "bias": {}, "series": None, "seeds": [tuple(x) for x in done],
           "scenarios": list(scenarios)}
    for sd in done:
        for s in scenarios:
            for run in COSIM:
                key, sc, bias, series = pickle.loads(_cached(cache, s, sd, run).read_bytes())
                raw["scores"][key] = sc
                if bias is not None:
                    raw["bias"][key] = bias
                if series is not None:
                    raw["series"] = series
    raw["raw_bias"] = [pickle.loads(f.read_bytes()) for f in sorted(cache.glob("rawbias_*.pickle"))]
    return raw


# -- statistics and the report -----------------------------------------------------------------------
T975 = {n: v for n, v in zip(range(1, 31), (12.71, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262,
                                              2.228, 2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101,
                                              2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052,
                                              2.048, 2.045, 2.042))}


def summary(raw: dict) -> dict:
    """(scenario, estimator) -> dict(rms, rms_ci, max, max_ci, norm, sd_norm) over the seeds: mean and 95 % t
    half-width per axis; norm = ‖mean RMS‖, sd_norm = ‖mean SD‖ (the error about its mean)."""
    out = {}
    for scenario in raw["scenarios"]:
        per = {}
        for seeds in raw["seeds"]:
            for run in COSIM:
                for est, sc in raw["scores"][(scenario, tuple(seeds), run)].items():
                    per.setdefault(est, []).append(sc)
        for est, values in per.items():
            a = np.array(values)  # (n, 3 (RMS, max, SD), 3 axes)
            n = len(a)
            half = T975.get(n - 1, 1.96) * a.std(axis=0, ddof=1) / math.sqrt(n) if n > 1 else np.zeros((3, 3))
            m = a.mean(axis=0)
            out[(scenario, est)] = {"rms": m[0], "rms_ci": half[0], "max": m[1], "max_ci": half[1],
                                    "norm": float(np.linalg.norm(m[0])), "sd_norm": float(np.linalg.norm(m[2]))}
    return out


def estimators(stats) -> list[str]:
    order = list(LABELS)
    return [e for e in order if any(k[1] == e for k in stats)]


def best_peer(stats, sc, key: str = "norm") -> dict:
    """scenario -> the best peer's RMS norm (``key`` "sd_norm": its SD norm)."""
    return {s: min(stats[(s, p)][key] for p in PEERS) for s in sc}


def ratios(stats, sc, best: str) -> tuple[dict, dict]:
    """(scenario -> best's RMS norm / the oracle's, scenario -> best's / the best peer's)."""
    peer = best_peer(stats, sc)
    return ({s: stats[(s, best)]["norm"] / stats[(s, "oracle")]["norm"] for s in sc},
            {s: stats[(s, best)]["norm"] / peer[s] for s in sc})


def targets(raw, stats, best: str) -> list[tuple[str, bool, str]]:
    """The issue's targets: (target, met, numbers)."""
    sc = raw["scenarios"]
    rows = []
    r_or, r_pe = ratios(stats, sc, best)
    rows.append((f"{best} RMS norm ≤ oracle on every scenario", all(v <= 1.0 for v in r_or.values()),
                 ", ".join(f"{s} {v:.2f}" for s, v in r_or.items())))
    peer_sd = best_peer(stats, sc, "sd_norm")
    r_sd = {s: stats[(s, best)]["sd_norm"] / peer_sd[s] for s in sc}
    rows.append((f"{best} ≤ 0.9 × best peer on every scenario", all(v <= 0.9 for v in r_pe.values()),
                 ", ".join(f"{s} {v:.2f}" for s, v in r_pe.items()) + "; the error about its mean against the "
                 "best peer's: " + ", ".join(f"{s} {v:.2f}" for s, v in r_sd.items())))
    worse = [(s, ax, stats[(s, best)]["rms"][i] / stats[(s, "fk")]["rms"][i])
             for s in sc for i, ax in enumerate(("roll", "pitch", "yaw"))]
    bad = [w for w in worse if w[2] > 1.0 + EQUAL]
    rows.append((f"{best} never worse than FK on any axis (RMS / RMS_FK ≤ 1 + {EQUAL:.0e})", not bad,
                 "worst " + ", ".join(f"{s} {ax} {v:.6f}" for s, ax, v in sorted(worse, key=lambda w: -w[2])[:4])))
    half = [s for s in ("multisine", "profile") if s in sc]
    r_th = {s: stats[(s, best)]["norm"] / stats[(s, "fuzzy_ekf")]["norm"] for s in half}
    rows.append((f"{best} ≤ 0.5 × thesis fuzzy EKF on multisine and the profile", all(v <= 0.5 for v in r_th.values()),
                 ", ".join(f"{s} {v:.2f}" for s, v in r_th.items())))
    bi = system.port("gyro", "bias_instability").start[0]  # the gyro's B
    checks = [(est, true) for (s, seeds, run), (est, true) in raw["bias"].items() if run == best]
    big = [(e, t) for e, t in checks for i in range(3) if abs(t[i]) > 3 * bi]
    errs = np.array([abs(e[i] - t[i]) / abs(t[i]) for e, t in checks for i in range(3) if abs(t[i]) > 3 * bi])
    all_err = np.array([abs(e - t) for e, t in checks]) / DEG * 3600.0  # °/h
    sd = bias_bound(*(system.port("gyro", n).start for n in ("arw", "bias_instability", "bias_corr_time", "rrw")))
    sd = float(np.max(sd)) / DEG * 3600.0
    rows.append((f"{best} bias within 10 % {BIAS_TIME:.0f} s after the rise (axes with |bias| > 3B)",
                 bool(errs.size) and bool(np.all(errs <= 0.1)),
                 f"{len(big)} of {3 * len(checks)} axes have |bias| > 3B = {3 * bi / DEG * 3600:.0f} °/h"
                 + (f"; their error median {np.median(errs):.0%}, max {errs.max():.0%}" if errs.size else "")
                 + f"; |estimate − true| over all axes: median {np.median(all_err):.0f} °/h, "
                   f"95th percentile {np.percentile(all_err, 95):.0f} °/h, RMS {np.sqrt(np.mean(all_err**2)):.0f} °/h "
                   f"= {np.sqrt(np.mean(all_err**2)) / sd:.2f} × the bound σ* = {sd:.0f} °/h of an estimator that "
                   f"knows the attitude exactly (bias_bound); 10 % of |bias| reaches 2σ* only above "
                   f"{20 * sd:.0f} °/h"))
    if raw.get("raw_bias"):
        axes = [(abs(e[i] - t[i]) / abs(t[i]), abs(t[i])) for e, t in raw["raw_bias"] for i in range(3)
                if abs(t[i]) > 3 * bi]
        rel = np.array([a for a, _ in axes])
        above = [a for a, b in axes if b > 20 * sd * DEG / 3600.0]
        rows.append((f"the same without static compensation ({', '.join(RAW_BIAS[0])}, {RAW_BIAS[1]} pairs, chain; "
                     "bias_sigma0 = 1 °/s)", bool(rel.size) and bool(np.all(rel <= 0.1)),
                     f"{rel.size} of {3 * len(raw['raw_bias'])} axes have |bias| > 3B; error median "
                     f"{np.median(rel):.1%}, max {rel.max():.1%}; of the {len(above)} axes with |bias| > 20σ*, "
                     f"{sum(a <= 0.1 for a in above)} within 10 %" if rel.size else "no axis above 3B"))
    return rows


def report(raw: dict, best: str = "bias_kf") -> str:
    stats = summary(raw)
    sc, ests = raw["scenarios"], estimators(stats)
    n = len(raw["seeds"])
    peer_best, peer_sd = best_peer(stats, sc), best_peer(stats, sc, "sd_norm")
    L = ["# Attitude estimators over nine motions (issue 12)", "",
         f"`gyroalign study`: {n} evaluation seed pairs (gyro, platform) = {tuple(raw['seeds'][0])} … "
         f"{tuple(raw['seeds'][-1])} per scenario ({STOP:.0f} s, 10 ms). Per scenario and pair two co-simulations "
         "through the five FMUs of the SSP system (Gauss-Seidel): the best chain (static compensation online "
         "and the gyro alignment K̂⁻¹ of `gyroalign align`, no low pass on the rates: experiments.BEST_COMPENSATOR; "
         "the FK with the transmissions' play and quasi-static deflection taken out and the plate's quasi-static "
         "deflection put on: experiments.BEST_PLATFORM) with the estimator FMU as `bias_kf`, and the thesis's "
         "chain (dynamic compensation 1+2 over one motion period on the motion's axis, the FK of the raw "
         "encoders) with its fuzzy EKF. "
         "The other settings of the estimator (adaptive_bias_kf, the oracle, "
         "the fixed and ratio weightings) re-step its core, which equals the FMU bit for bit (`gyroalign validate`), "
         "on the co-simulated signals of the same run; FK, the gyro-only stages and the peers (benchmark code, "
         "gyroalign/study/peers.py, never in an FMU) are computed on those signals too. Scored as gyroalign/scoring.py "
         f"from the rise of `running` + {SKIP:.0f} s: RMS and max |error| per axis (°), mean over the seed pairs ± "
         "the 95 % t interval; norm = ‖mean RMS‖.", "",
         f"Frozen tunings (experiments.BEST_KF, ADAPTIVE_KF, peers.TUNED) from `gyroalign study --tune` "
         f"on the tuning pair(s) {TUNE_SEEDS} only, one per estimator for every scenario (coordinate search, two "
         "passes, cost per axis: Σ over the scenarios and pairs of RMS/‖RMS_0‖, RMS_0 bias_kf's with the search's "
         "start, so that every case weighs by its relative change; bias_kf's values only among those never worse "
         "than FK on a tuning case). The oracle (bias_kf with fixed Q and R, fk_error, bias_instability and arw "
         "searched, the rest at the estimator's defaults: fk_error_rest 0.1° at rest, no shaping state, no FK "
         "lead, no rate-dependent R) is "
         f"searched per scenario against the truth on the first {ORACLE_SEEDS} evaluation pair(s) through the chain, "
         "then evaluated like the rest.", "",
         "## RMS norm (°) and ratios", "",
         "| estimator | " + " | ".join(sc) + " |", "|---|" + "---:|" * len(sc)]
    floor = [("floor", FLOOR_LABEL)] if any(k[1] == "floor" for k in stats) else []  # none in an older cache
    for e, label in [(e, LABELS[e]) for e in ests] + floor:
        L.append(f"| {label} | " + " | ".join(f"{stats[(s, e)]['norm']:.4f}" for s in sc) + " |")
    for ref, name in [("oracle", "oracle"), (None, "best peer")] + ([("floor", "floor")] if floor else []):
        L.append(f"| **{best} / {name}** | " + " | ".join(
            f"{stats[(s, best)]['norm'] / (stats[(s, ref)]['norm'] if ref else peer_best[s]):.2f}" for s in sc) + " |")
    L += ["", "## The error about its mean: SD norm (°)", "",
          "RMS² = mean² + SD² per axis. The mean of every estimator referenced to the FK is the FK's static "
          "geometry offset (the real mechanism's against the nominal one the FK solves; FK at rest is that "
          "offset and nothing else), which neither the FK nor the gyro can see; the SD is what a filter acts on.", "",
          "| estimator | " + " | ".join(sc) + " |", "|---|" + "---:|" * len(sc)]
    for e, label in [(e, LABELS[e]) for e in ests] + floor:
        L.append(f"| {label} | " + " | ".join(f"{stats[(s, e)]['sd_norm']:.4f}" for s in sc) + " |")
    L.append(f"| **{best} / best peer** | " + " | ".join(
        f"{stats[(s, best)]['sd_norm'] / peer_sd[s]:.2f}" for s in sc) + " |")
    if floor:  # at rest the floor's SD is FK's, rounding: no ratio
        L.append(f"| **{best} / floor** | " + " | ".join(
            f"{stats[(s, best)]['sd_norm'] / stats[(s, 'floor')]['sd_norm']:.2f}"
            if stats[(s, "floor")]["sd_norm"] > 1e-9 else "–" for s in sc) + " |")
    L += ["", "## Targets", "", "| target | met | measured |", "|---|---|---|"]
    L += [f"| {t} | {'yes' if ok else '**no**'} | {msg} |" for t, ok, msg in targets(raw, stats, best)]
    r_or, r_pe = ratios(stats, sc, best)
    over, peer_over = [s for s in sc if r_or[s] > 1.0], [s for s in sc if r_pe[s] > 0.9]
    L += ["", "How the targets come out (measured in this study or in components/fuzzy_ekf/README.md):",
          "- the oracle is the plain fixed-Q/R bias filter (no shaping state; fk_error, bias_instability and arw "
          "searched, the rest at the defaults) "
          "tuned per scenario against that scenario's truth: the bar of a plain KF. bias_kf is another model: "
          "R from rest to motion and the resonant shaping state for the FK's error in the band of the "
          "transmissions' and the plate's ringing (3–12 Hz), which the encoders do not see and the gyro does "
          "(benchmarks/error_bands.py), and narrow ringing lines for the one transmission mode the yaw motion "
          "rings (slider s1's, 3 Hz), their noise in proportion to the yaw rate; a white R must weight the FK "
          "by one gain at every frequency. "
          + (f"Above the oracle: {', '.join(over)}." if over else "It is below the oracle on every scenario."),
          "- the best peer: at rest the bound is FK itself (the FK's error there is its static geometry offset, "
          "which no filter with H = I can remove) and bias_kf equals FK; that offset is in every estimator's "
          "error on every motion (the SD table above takes it out). The peers get the same signals as bias_kf "
          "(the rates without the low pass, the compensated FK) and are tuned like it on the same pairs; "
          "their plain models (one gain, or one time constant, per axis) cannot single out the ringing's band. "
          + (f"Above 0.9 × the best peer: {', '.join(peer_over)}." if peer_over else
             "bias_kf is within 0.9 × the best peer on every scenario."),
          *([floor_note(stats, sc, best, peer_over)] if floor and set(sc) - {"rest"} else []),
          "- FK at rest (met): the FK is constant there (its error's SD about its mean is 2e-16 rad on the tuning "
          "pairs), so bias_kf's R at rest is measured as fk_error_rest's minimum (fk_rest_error): the estimate is "
          "FK to rounding, RMS / RMS_FK within 1e-9 of 1.",
          "- biases: no causal estimator can meet 10 % on the statically compensated rates. What is left of the "
          "bias after the rest window's mean is the bias instability (a Gauss-Markov process of SD B/0.617 = 81 °/h, "
          "τ_B = 20 s) and the rate random walk, seen through the gyro's white noise N = 0.05 °/√s. Even with "
          "the attitude known exactly (so the rate error itself is measured), the best causal estimate of such a "
          "bias is off by σ* (the steady-state Kalman filter of that model, bias_bound; 30 s after the rise, with "
          "the residual turn-on bias still being learned, the floor is higher), while 10 % of a "
          "150–300 °/h bias is 15–30 °/h. The RMS error over all axes, divided by σ*, says how close "
          "bias_kf comes to that bound while it is referenced to the FK instead. On uncompensated rates, "
          "where the bias is the whole turn-on bias (tenths of a degree per second), it is recovered to the numbers of "
          "the last row, which also counts the axes whose bias exceeds 20σ*, where 10 % is 2σ*."]
    L += ["", "![RMS norm per scenario](estimators.png)", "", "## Per axis: RMS and max (°), mean ± 95 % interval", ""]
    for s in sc:
        L += [f"### {s}", "", "| estimator | RMS roll | RMS pitch | RMS yaw | max roll | max pitch | max yaw | "
              "norm / oracle | norm / best peer |", "|---|" + "---:|" * 8]
        for e in ests:
            st = stats[(s, e)]
            cells = [f"{m:.4f} ± {h:.4f}" for m, h in zip(st["rms"], st["rms_ci"])]
            cells += [f"{m:.3f} ± {h:.3f}" for m, h in zip(st["max"], st["max_ci"])]
            cells += [f"{st['norm'] / stats[(s, 'oracle')]['norm']:.2f}", f"{st['norm'] / peer_best[s]:.2f}"]
            L.append(f"| {LABELS[e]} | " + " | ".join(cells) + " |")
        L.append("")
    L += ["## Oracle parameters per scenario", "", "| scenario | fk_error (°) | bias_instability (°/h) | arw (°/√s) |",
          "|---|---|---|---|"]
    for s, o in raw["oracles"].items():
        L.append(f"| {s} | {_fmt(o['fk_error'], 1 / DEG)} | {_fmt(o['bias_instability'], 3600 / DEG)} | "
                 f"{_fmt(o['arw'], 1 / DEG)} |")
    return "\n".join(L) + "\n"


FLOOR_LABEL = "floor: any LTI fusion of the FK and the gyro, causal or not (gyroalign/study/fusion_bound.py)"


def floor_note(stats, sc, best: str, peer_over: list) -> str:
    """The report's line on the LTI fusion floor: where bias_kf, the best peer and 0.9 × the best peer stand."""
    peers_of = {k: best_peer(stats, sc, k) for k in ("norm", "sd_norm")}

    def peer(s, k):
        return peers_of[k][s]

    def ratio(f, k):  # (min–max over the scenarios in motion) of f(s, k) / the floor's
        v = [f(s, k) / stats[(s, "floor")][k] for s in sc if s != "rest"]
        return f"{min(v):.2f}–{max(v):.2f}"

    def ours(s, k):
        return stats[(s, best)][k]

    line = ("- the floor: per run, an estimate of the least error of any linear time-invariant fusion of the FK "
            "attitude and the integrated rates, causal or not, from the two errors' spectra and cross-spectrum "
            "(Welch, 10 s segments; low by the cross-spectrum's estimation bias, up to 20 % on white errors, high "
            "where the errors' relation changes within 0.2 Hz: gyroalign/study/fusion_bound.py), mean over the pairs; "
            "at rest it is FK. In motion bias_kf is at "
            f"{ratio(ours, 'norm')} × the floor's RMS ({ratio(ours, 'sd_norm')} × its SD), the best peer at "
            f"{ratio(peer, 'norm')} ({ratio(peer, 'sd_norm')}). No causal filter reaches a non-causal floor (in "
            "continuous time the smoother of a random walk in white noise has half the filter's variance), and "
            "the floor's per-frequency weights use every line of the sines' periodic errors, which a filter of a "
            "few states cannot single out.")
    for s in peer_over:
        line += (f" On {s}, 0.9 × the best peer is {0.9 * peer(s, 'norm') / stats[(s, 'floor')]['norm']:.2f} × the "
                 f"floor's RMS ({0.9 * peer(s, 'sd_norm') / stats[(s, 'floor')]['sd_norm']:.2f} × its SD).")
    return line


def _fmt(v, k) -> str:
    return ", ".join(f"{x * k:.3g}" for x in v)


def figure(raw: dict, best: str = "bias_kf") -> bytes:
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stats = summary(raw)
    sc = raw["scenarios"]
    shown = ["fk", "fuzzy_ekf", "filterpy_kf", "mahony", "complementary", "adaptive_bias_kf", best, "oracle"]
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(12, 8), gridspec_kw={"height_ratios": [3, 2]})
    w = 0.8 / len(shown)
    for j, e in enumerate(shown):
        x = np.arange(len(sc)) + (j - len(shown) / 2 + 0.5) * w
        ax.bar(x, [stats[(s, e)]["norm"] for s in sc], w, label=LABELS[e])
    ax.set_xticks(np.arange(len(sc)), sc)
    ax.set_yscale("log")
    ax.set_ylabel("RMS error norm (°)")
    ax.set_title(f"Attitude error over {len(raw['seeds'])} seed pairs (co-simulation)")
    ax.legend(fontsize=7, ncol=2)
    ser = raw["series"]
    if ser is not None:
        t = ser["time"]
        truth = ser["platform.att_true"]
        for f, lab in (("platform.att_fk", "FK"), ("fuzzy_ekf.att_est", best)):
            bx.plot(t, np.degrees(wrap_angle(ser[f][:, 1] - truth[:, 1])), lw=0.7, label=lab)
        bx.set_xlabel("time (s)")
        bx.set_ylabel("pitch error (°)")
        bx.set_title(f"Recorded-style profile, seed pair {tuple(raw['seeds'][0])}")
        bx.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gyroalign study", description=__doc__.splitlines()[0])
    ap.add_argument("--tune", action="store_true", help="print the frozen tunings from the tuning seed pairs")
    ap.add_argument("--tune-lines", action="store_true", help="print bias_kf's ringing lines' gains searched "
                    "on the tuning seed pairs, the rest as frozen")
    ap.add_argument("--ablation", action="store_true", help="print the steps from earlier rounds' best chains to "
                    "this one on the tuning seed pairs")
    ap.add_argument("--seeds", type=int, default=len(EVAL_SEEDS), help="evaluation seed pairs (default 20)")
    ap.add_argument("--scenarios", nargs="+", choices=list(SCENARIOS), default=list(SCENARIOS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--report-only", action="store_true", help="write the report from the cached runs")
    ap.add_argument("--reuse-build", action="store_true", help="use the FMUs already built in build/study")
    ap.add_argument("--reverse", action="store_true", help="run the seed pairs last first (a second process "
                    "sharing the cache)")
    ap.add_argument("--output", "-o", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    if args.ablation:
        print(ablation(args.workers))
        return 0
    if args.tune or args.tune_lines:
        tuned = tune(args.workers, lines_only=args.tune_lines)
        WORK.mkdir(parents=True, exist_ok=True)
        atomic_write(WORK / ("tuned_lines.json" if args.tune_lines else "tuned.json"), json.dumps(tuned, indent=1))
        return 0
    t0 = time.perf_counter()
    seeds, scenarios = EVAL_SEEDS[:args.seeds], tuple(args.scenarios)
    if args.report_only:
        try:
            raw = collect(seeds, scenarios)
        except FileNotFoundError as e:
            print(e, file=sys.stderr)
            return 2
    else:
        raw = evaluate(seeds, scenarios, args.workers, log=lambda m: print(m, file=sys.stderr, flush=True),
                       order=seeds[::-1] if args.reverse else None, rebuild=not args.reuse_build)
    raw["wall"] = time.perf_counter() - t0
    args.output.mkdir(parents=True, exist_ok=True)
    atomic_write(args.output / "estimators.md", report(raw))
    atomic_write(args.output / "estimators.png", figure(raw))
    print(f"wrote {args.output / 'estimators.md'} and estimators.png: {len(raw['seeds'])} seed pairs")
    return 0

