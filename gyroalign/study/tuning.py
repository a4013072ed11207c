"""The estimator study's tunings on the chain: coordinate search on the tuning seed pairs (``--tune``), the
per-scenario oracle, the earlier rounds' estimators and the ablation of their steps."""
from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from gyroalign import experiments, scoring, system
from gyroalign.cosim import chain
from gyroalign.study import peers
from gyroalign.study.runs import (
    BIAS_WINDOW,
    COSIM,
    DEG,
    DT,
    EQUAL,
    EVAL_SEEDS,
    ORACLE_SEEDS,
    SCENARIOS,
    STOP,
    TUNE_SEEDS,
    bias_check,
    parameters,
    peer_estimate,
    score_of,
    scores,
    vec,
)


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
