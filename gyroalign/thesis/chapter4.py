"""The chapter-4 runs as data and their numbers: the thesis's figures (experiment, signal, caption),
the improved choices and the variants run on the same seeds, the estimators compared, and the
scoring of each run (RMS, max, drift from the rise of ``running``), on the co-simulation and, over
seeds, on the chain.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402

from gyroalign import calibration, experiments, scoring, ssv  # noqa: E402
from gyroalign.cosim import chain, master
from gyroalign.progress import bar  # noqa: E402
from gyroalign.scoring import RAD_TO_DEG, start_index, vec  # noqa: E402
from gyroalign_components.common.ports import EULER  # noqa: E402

GYRO, FK, EKF = "compensator.att_gyro", "platform.att_fk", "fuzzy_ekf.att_est"
# figure -> (experiment, kind, title after the thesis's caption); kind: a compensator rate signal
# (rate_raw, rate_filt, rate_comp), att_gyro (the compensator's attitude) or ekf (estimators vs truth)
FIGURES = {
    "4-1": ("rest_raw", "rate_raw", "Platform at rest: unfiltered rates"),
    "4-2": ("rest_raw", "att_gyro", "Platform at rest: angles from the unfiltered rates"),
    "4-3": ("rest_filtered", "rate_filt", "Platform at rest: filtered rates"),
    "4-4": ("rest_filtered", "att_gyro", "Platform at rest: angles from filtering + quaternion integration"),
    "4-5": ("pitch_nostatic", "rate_comp", "Continuous pitch sine, no static compensation: rates"),
    "4-6": ("pitch_nostatic", "att_gyro", "Continuous pitch sine, no static compensation: angles"),
    "4-7": ("pitch_static", "rate_comp", "Continuous pitch sine, after static compensation: rates"),
    "4-8": ("pitch_static", "att_gyro", "Continuous pitch sine, after static compensation: angles"),
    "4-9": ("pitch_dyn1", "rate_comp", "Continuous pitch sine, after dynamic compensation 1: rates"),
    "4-10": ("pitch_dyn1", "att_gyro", "Continuous pitch sine, after dynamic compensation 1: angles"),
    "4-11": ("pitch_dyn2", "rate_comp", "Continuous pitch sine, after dynamic compensation 2: rates"),
    "4-12": ("pitch_dyn2", "att_gyro", "Continuous pitch sine, after dynamic compensation 2: angles"),
    "4-13": ("pitch_sin", "ekf", "Best attitude estimated by the fuzzy EKF, against FK and truth"),
    "multisine": ("multisine", "ekf", "Multisine (beyond the thesis): gyro only, FK and fuzzy EKF vs truth"),
}

# The chapter-4 experiments run the thesis's choices (gyroalign/experiments.py); each choice we make
# differently is named here: choice -> {component: {parameter: value}}
IMPROVED = {
    "online": {"compensator": {"static_mode": "online"}},  # static bias from this run's own rest window
    "full_alignment": {"compensator": calibration.read(calibration.FULL)["compensator"]},  # K̂⁻¹: scale too
    "skip2": {"compensator": {"dyn_skip": 2}},  # the smooth start and the ringing after it left out
    "window_means": {"compensator": {"dyn2_method": "window_means"}},  # the dyn-2 slope from window means
    "encoders": {"platform": {"fk_source": "encoders"}},  # FK of the measured joints
}
UNALIGNED = {"compensator": {"align_matrix": np.eye(3)}}


def merged(*overrides: dict) -> dict:
    """{component: {parameter: value}} of several override sets, later ones winning."""
    out: dict = {}
    for o in overrides:
        for comp, values in o.items():
            out[comp] = {**out.get(comp, {}), **values}
    return out


def improved(experiment: str) -> dict:
    """Every improved choice for a chapter-4 experiment; static compensation goes online only where the
    experiment compensates (offline), the runs without static compensation keep it off."""
    static = experiments.get(experiment).params["compensator"]["static_mode"]
    return merged(*(o for k, o in IMPROVED.items() if k != "online" or static == "offline"))


CHAPTER4 = ("rest_raw", "rest_filtered", "pitch_nostatic", "pitch_static", "pitch_dyn1", "pitch_dyn2", "pitch_sin",
            "multisine")
# run -> (experiment, overrides): the experiments, and the variants on the same seeds: every chapter-4
# run with all the improved choices (<experiment>_improved), single choices, the estimator variants
VARIANTS = {
    **{f"{e}_improved": (e, improved(e)) for e in CHAPTER4},
    "pitch_static_online": ("pitch_static", IMPROVED["online"]),
    "pitch_static_unaligned": ("pitch_static", UNALIGNED),
    "pitch_static_full_alignment": ("pitch_static", IMPROVED["full_alignment"]),
    "pitch_dyn1_skip2": ("pitch_dyn1", IMPROVED["skip2"]),
    "pitch_dyn2_skip2": ("pitch_dyn2", IMPROVED["skip2"]),
    "pitch_sin_encoders": ("pitch_sin", IMPROVED["encoders"]),
    "pitch_sin_fixed": ("pitch_sin", {"fuzzy_ekf": {"weighting": "fixed"}}),
    "pitch_sin_ratio": ("pitch_sin", {"fuzzy_ekf": {"weighting": "ratio"}}),
    "pitch_sin_full": ("pitch_sin", {"fuzzy_ekf": {"mode": "full"}}),
    "pitch_sin_means": ("pitch_sin", IMPROVED["window_means"]),
    "multisine_static": ("multisine", {"compensator": {"dyn1": False, "dyn2": False}}),
    "multisine_static_improved": ("multisine", merged(improved("multisine"), {"compensator": {"dyn1": False,
                                                                                           "dyn2": False}})),
}
RUNS = {**{n: (n, {}) for n in CHAPTER4}, **VARIANTS}


def flat(overrides: dict) -> dict:
    """{component: {parameter: value}} as the co-simulation's {"<component>.<FMI scalar name>": value}."""
    return {f"{comp}.{name}": v for comp, values in overrides.items()
            for _, name, v in ssv.scalar_parameters(comp, values)}

# the estimators compared on the pitch sine: label -> (run, attitude signal)
ESTIMATORS = {
    "gyro, no compensation (4-6)": ("pitch_nostatic", GYRO),
    "gyro, static offline, thesis (4-8)": ("pitch_static", GYRO),
    "gyro, static online": ("pitch_static_online", GYRO),
    "gyro, static + dyn 1, thesis (4-10)": ("pitch_dyn1", GYRO),
    "gyro, static + dyn 1, improved": ("pitch_dyn1_improved", GYRO),
    "gyro, + dyn 2 endpoints, thesis (4-12)": ("pitch_dyn2", GYRO),
    "gyro, + dyn 2, improved (window means)": ("pitch_dyn2_improved", GYRO),
    "FK of the commanded joints, thesis": ("pitch_sin", FK),
    "FK of the encoders": ("pitch_sin_encoders", FK),
    "EKF, fixed Q/R (α = β = 0)": ("pitch_sin_fixed", EKF),
    "fuzzy EKF, thesis (α = β) (4-13)": ("pitch_sin", EKF),
    "fuzzy EKF, ratio (α = f, β = −f)": ("pitch_sin_ratio", EKF),
    "EKF, linearised F (full), thesis weighting": ("pitch_sin_full", EKF),
    "fuzzy EKF, thesis, on encoder FK": ("pitch_sin_encoders", EKF),
    "fuzzy EKF, thesis, improved chain": ("pitch_sin_improved", EKF),
}
SEEDS = ((1, 0), (2, 1), (3, 2), (4, 3), (5, 4))  # (gyro seed, platform seed); the first are the defaults


# ---- scoring ---------------------------------------------------------------------------------

def score(r: np.ndarray, field: str) -> list[dict]:
    """scoring.score of the attitude ``field`` as one dict per axis (the tables' rows)."""
    sc = scoring.score(r, field)
    return [{"drift_deg_min": float(sc.drift[j]), "rms_deg": float(sc.rms[j]), "max_deg": float(sc.max[j])}
            for j in range(3)]


def rate_stats(r: np.ndarray, field: str) -> tuple[np.ndarray, np.ndarray]:
    """(mean, SD) per axis of ``field`` − true body rate (°/s), from the rise of ``running``."""
    e = (vec(r, field) - vec(r, "platform.rate_true"))[start_index(r):] * RAD_TO_DEG
    return e.mean(axis=0), e.std(axis=0)


def moving_mean(y: np.ndarray, n: int) -> np.ndarray:
    """Trailing mean over the last n samples (fewer at the start), per column."""
    c = np.cumsum(np.vstack([np.zeros((1,) + y.shape[1:]), y]), axis=0)
    k = np.arange(1, len(y) + 1)
    lo = np.maximum(k - n, 0)
    return (c[k] - c[lo]) / (k - lo)[:, None]


def estimates(name: str) -> dict:
    """The attitude estimates scored for an experiment: estimate name -> record field."""
    est = {"gyro": GYRO}
    if "fuzzy_ekf" in experiments.get(name).params:
        est.update(fk=FK, fuzzy_ekf=EKF)
    return est


def summary_rows(results: dict) -> list[dict]:
    """One row per chapter-4 run (literal and improved, those among ``results``), estimate and axis."""
    rows = []
    for name in CHAPTER4:
        for run in (name, f"{name}_improved"):
            if run not in results:
                continue
            for est_name, field in estimates(name).items():
                for axis, s in zip(EULER, score(results[run], field)):
                    rows.append({"experiment": run, "figures": "/".join(experiments.get(name).figures),
                                 "estimate": est_name, "axis": axis, **s})
    return rows


def comparison(results: dict) -> dict:
    """label -> score (per axis) of every estimator on its run in ``results``."""
    return {label: score(results[run], field) for label, (run, field) in ESTIMATORS.items()}


# ---- the estimators over seeds, on the chain -------------------------------------------------

def chain_params(run: str, seeds: tuple[int, int]) -> dict:
    """The chain's parameters of ``run`` (experiment + variant) with (gyro, platform) seeds."""
    exp, overrides = RUNS[run]
    return experiments.with_seeds(exp, seeds, overrides)


UPSTREAM = ("motion_profile", "platform", "gyro")  # what chain.rerun keeps from the recorded run


def seed_table(seeds=SEEDS, stop_time: float | None = None) -> dict:
    """label -> (RMS per axis, max |e| over the axes) per seed, arrays (n_seeds, 3) and (n_seeds,): per
    seed one chain run per distinct upstream parameter set of the estimators' runs, the compensator and
    EKF re-stepped on it for each estimator."""
    stop = experiments.get("pitch_sin").stop_time if stop_time is None else stop_time
    out = {label: ([], []) for label in ESTIMATORS}
    for s in seeds:
        bases = {}
        for label, (run, field) in ESTIMATORS.items():
            p = chain_params(run, s)
            key = repr([p.get(c) for c in UPSTREAM])
            if key not in bases:
                bases[key] = chain.run_chain(p, stop)
            sc = score(chain.rerun(bases[key], p), field)
            out[label][0].append([a["rms_deg"] for a in sc])
            out[label][1].append(max(a["max_deg"] for a in sc))
    return {label: (np.array(rms), np.array(mx)) for label, (rms, mx) in out.items()}


def run_all(stop_time: float | None = None, master_name: str = "gauss-seidel", progress: bool = False) -> dict:
    """Co-simulate every run (experiments and variants); name -> structured record."""
    return {name: master.simulate(exp, stop_time=stop_time, master=master_name, parameters=flat(extra),
                                  progress=progress) for name, (exp, extra) in bar(RUNS.items(), total=len(RUNS),
                                                                                   desc="figures")}
