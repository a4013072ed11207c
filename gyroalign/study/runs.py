"""The estimator study's runs: its settings (scenarios, seeds, the runs co-simulated and re-stepped), the
parameters and scores of one run, the bias check and its bound."""
from __future__ import annotations

import math

import numpy as np

from gyroalign import experiments, paths, scoring, ssv, system
from gyroalign.cosim import chain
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
    "profile": experiments.PROFILE,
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
