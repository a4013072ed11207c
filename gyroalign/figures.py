"""The chapter-4 figures, the summary and the estimator comparison.

``make_all()`` co-simulates every experiment (and the EKF / dyn-2 variants of
pitch_sin, same seeds), reruns the estimators on the chain over several seeds,
and writes into results/: one PNG per thesis figure (4-1 … 4-13, degrees and
°/s, truth drawn, error against truth beside the signal when the motion hides
it), ``multisine.png``, ``summary.csv`` / ``summary.md`` and ``README.md``.
Nothing is written unless every run and every figure succeeded.

Scoring window: from the rise of ``running`` (the Ethernet trigger, when the
compensator restarts its attitude) to the end. Error e = wrap(estimate − truth);
drift = least-squares slope of e (°/min); RMS and max |e| in degrees. Rates:
error = rate − true body rate, its mean (the bias left) and SD (the noise), °/s.
"""
from __future__ import annotations

import io
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gyroalign_components.common.ports import AXES, EULER  # noqa: E402
from gyroalign_components.common.rotation import wrap_angle  # noqa: E402

from . import alignment, calibration, chain, experiments, master, paths, scoring, ssp_build, system  # noqa: E402
from .files import temp_beside  # noqa: E402
from .progress import bar  # noqa: E402
from .scoring import RAD_TO_DEG, TRUTH, start_index, vec  # noqa: E402

RESULTS = paths.results_dir()  # ./results
GYRO, FK, EKF = "compensator.att_gyro", "platform.att_fk", "fuzzy_ekf.att_est"
WINDOW = 300  # samples: one 3 s period, the moving mean drawn on rate errors (what dyn 1 removes)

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
            for _, name, v in ssp_build.scalar_parameters(comp, values)}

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


# ---- tables ----------------------------------------------------------------------------------

def _g(x: float) -> str:
    return f"{x:.3g}"


def table_md(rows: list[dict]) -> str:
    """The per-experiment summary, one line per experiment and estimate, axes side by side."""
    lines = ["| experiment | figures | estimate | drift roll / pitch / yaw (°/min) | RMS roll / pitch / yaw (°) "
             "| max roll / pitch / yaw (°) |", "|---|---|---|---|---|---|"]
    for k in range(0, len(rows), 3):
        w = rows[k:k + 3]
        cols = [" / ".join(_g(a[key]) for a in w) for key in ("drift_deg_min", "rms_deg", "max_deg")]
        lines.append(f"| {w[0]['experiment']} | {w[0]['figures']} | {w[0]['estimate']} | " + " | ".join(cols) + " |")
    return "\n".join(lines) + "\n"


def table_csv(rows: list[dict]) -> str:
    keys = ["experiment", "figures", "estimate", "axis", "drift_deg_min", "rms_deg", "max_deg"]
    return "\n".join([",".join(keys)] + [",".join(repr(w[k]) if isinstance(w[k], float) else str(w[k])
                                                  for k in keys) for w in rows]) + "\n"


def comparison_md(comp: dict) -> str:
    lines = ["| estimator | run | RMS roll / pitch / yaw (°) | max roll / pitch / yaw (°) | drift roll / pitch / yaw "
             "(°/min) |", "|---|---|---|---|---|"]
    for label, sc in comp.items():
        cols = [" / ".join(_g(a[key]) for a in sc) for key in ("rms_deg", "max_deg", "drift_deg_min")]
        lines.append(f"| {label} | {ESTIMATORS[label][0]} | " + " | ".join(cols) + " |")
    return "\n".join(lines) + "\n"


def seed_md(table: dict) -> str:
    """Mean ± sample SD over the seeds."""
    def pm(x):
        sd = np.std(x, ddof=1) if len(x) > 1 else 0.0
        return f"{np.mean(x):.3g} ± {sd:.2g}"
    lines = ["| estimator | RMS roll (°) | RMS pitch (°) | RMS yaw (°) | max over axes (°) |", "|---|---|---|---|---|"]
    for label, (rms, mx) in table.items():
        lines.append(f"| {label} | " + " | ".join(pm(rms[:, j]) for j in range(3)) + f" | {pm(mx)} |")
    return "\n".join(lines) + "\n"


# ---- what each figure claims, and what the numbers say -----------------------------------------

def _norm(v) -> float:
    return float(np.sqrt(np.sum(np.square(v))))


def _v(x, unit: str) -> str:
    return "(" + ", ".join(_g(a) for a in x) + f") {unit}"


def _drift(res, run, field=GYRO):
    return np.array([a["drift_deg_min"] for a in score(res[run], field)])


def _rms(res, run, field=GYRO):
    return np.array([a["rms_deg"] for a in score(res[run], field)])


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.3g}×" if b > 0 else "∞×"


def _halves(*parts: tuple[str, bool]) -> bool | str:
    """A claim of several parts: True if every part holds, False if none, else which part holds."""
    held = [name for name, ok in parts if ok]
    if len(held) == len(parts):
        return True
    return f"partly: {', '.join(held)} only" if held else False


def _increment_sd(r: np.ndarray) -> np.ndarray:
    """SD per axis of the gyro attitude's sample-to-sample increments from the rise (°): its noise."""
    return np.std(np.diff(vec(r, GYRO)[start_index(r):], axis=0), axis=0) * RAD_TO_DEG


# figure -> (the thesis's words, translated; section; where it is silent and what we chose)
CLAIMS = {
    "4-1": ("when the upper platform is level and still, because of external high-frequency noise and the "
            "general gyro errors the measured angular rates are not zero as the theoretical value is", "§4.1",
            "silent on the gyro's error magnitudes: ADXRS150-class defaults (components/gyro)"),
    "4-2": ("so the three angles computed from the three rates directly by the quaternion method will not stay "
            "still either", "§4.1", "as 4-1"),
    "4-3": ("before every quaternion computation the rates first pass a second-order filter designed with "
            "fourth-order Runge-Kutta numerical integration, which removes the high-frequency noise", "§4.1",
            "silent on the filter's cut-off and damping: 20 Hz, ζ = 1/√2 (components/compensator)"),
    "4-4": ("to lower the effect of the external high-frequency noise and of the gyro's own errors … the figures "
            "prove that our analysis and solution are quite correct", "§4.1",
            "as 4-3; two parts are tested: (a) the noise on the angles falls (SD of the angle's sample-to-sample "
            "increments), (b) the effect of the gyro's own errors, the drift, falls by at least 10 %"),
    "4-5": ("because of the gyros' own dynamic/static errors the measured angular rates are not the same as the "
            "theoretical values", "§4.2", "—"),
    "4-6": ("so the three angles computed from the three rates directly by the quaternion method will certainly "
            "not have a large error from the real platform attitude, as fig. 4-6 shows", "§4.2",
            "the sentence's 'not' contradicts its 'so' and the figure; we test the evident meaning, a large "
            "error (max |error| > 1°)"),
    "4-7": ("first many experiments give the data, MATLAB estimates the mean angular-rate error of each gyro, and "
            "in the real measurement of the platform's attitude the mean angular-rate error is subtracted … the "
            "effect is very significant, this method effectively improves the error of the measured angular rate",
            "§4.2",
            "silent on how many runs, how long, over which window, and on how the gyro's bias repeats from one "
            "switch-on to the next: 20 rest runs of 60 s, the mean from the rise of running (gyroalign "
            "calibrate); turn-on repeatability 0.1 °/s (1σ, assumed). Tested: the mean rate error falls on "
            "every axis"),
    "4-8": ("this method effectively improves the error of the measured angular rate and so corrects the platform "
            "attitude computed by the quaternions … although static compensation has an obvious effect, it cannot "
            "remove the drift error completely", "§4.2, §4.3",
            "as 4-7; two parts: (a) the drift falls at least twofold, (b) drift is left (> 0.1 °/min)"),
    "4-9": ("the angular velocity after dynamic compensation (1) of the platform's continuous single-axis Pitch "
            "Sin motion", "caption of fig. 4-9", "silent on where the first window starts: every "
            "window from the rise (dyn_skip 0)"),
    "4-10": ("its compensation effectively improves the drift of its Y axis, but the drift of the other two axes "
             "shows no obvious change", "§4.3", "as 4-9; two parts: (a) the pitch drift falls at least twofold, "
             "(b) the roll and yaw drifts change by less than twofold either way"),
    "4-11": ("the angular velocity after dynamic compensation (2) of the platform's continuous single-axis Pitch "
             "Sin motion", "caption of fig. 4-11",
             "silent on the line's anchor: dyn 1's window mean (components/compensator)"),
    "4-12": ("it effectively improves the drift of the other, non-primary axes", "§4.3",
             "as 4-11; tested: the roll and yaw drifts fall at least twofold against dyn 1 alone"),
    "4-13": ("the intelligent EKF can completely eliminate the gyro's error and correct the non-real platform "
             "attitude from the forward kinematics, and so obtain the value closest to the real attitude", "§4.4",
             "FK as the thesis ran it: of the commanded joints ('its estimated attitude equals the theoretical "
             "value', §4.4); two parts: (a) the EKF beats the gyro-only attitude on every axis, (b) it beats FK on "
             "every axis (RMS)"),
    "multisine": ("dynamic compensation assumes periodic zero-mean motion; on other motion it removes real signal",
                  "not in the thesis", "—"),
}
IMPROVED_TEXT = ("static compensation online (this run's rest mean) where the run compensates, the alignment "
                 "K̂⁻¹ (scale factors too), dyn_skip 2, the dyn-2 slope from window means, FK of the encoders")


def _checks(res: dict, sfx: str) -> dict:
    """figure -> (what the runs show, verdict) on the literal runs (sfx "") or the improved ones ("_improved")."""
    def r(n):
        return res[n + sfx]

    def drift(n):
        return _drift(res, n + sfx)

    raw_m, raw_sd = rate_stats(r("rest_raw"), "compensator.rate_raw")
    _, filt_sd = rate_stats(r("rest_filtered"), "compensator.rate_filt")
    nos_m, _ = rate_stats(r("pitch_nostatic"), "compensator.rate_comp")
    sta_m, _ = rate_stats(r("pitch_static"), "compensator.rate_comp")
    d1_m, d1_sd = rate_stats(r("pitch_dyn1"), "compensator.rate_comp")
    d2_m, d2_sd = rate_stats(r("pitch_dyn2"), "compensator.rate_comp")
    dr = {n: drift(n) for n in ("rest_raw", "rest_filtered", "pitch_nostatic", "pitch_static", "pitch_dyn1",
                                "pitch_dyn2")}
    inc_raw, inc_filt = _increment_sd(r("rest_raw")), _increment_sd(r("rest_filtered"))
    rg, rf, re = (_rms(res, "pitch_sin" + sfx, x) for x in (GYRO, FK, EKF))
    nos_max = [a["max_deg"] for a in score(r("pitch_nostatic"), GYRO)]
    ms, md = _norm(_rms(res, "multisine_static" + sfx)), _norm(_rms(res, "multisine" + sfx))
    side = [abs(dr["pitch_dyn1"][j]) / abs(dr["pitch_static"][j]) for j in (0, 2)]
    d2 = [abs(dr["pitch_dyn2"][j]) / abs(dr["pitch_dyn1"][j]) for j in (0, 2)]
    return {
        "4-1": (f"rate error mean {_v(raw_m, '°/s')}, SD {_v(raw_sd, '°/s')}",
                bool(np.all(raw_sd > 0) and np.any(np.abs(raw_m) > 0.01))),
        "4-2": (f"drift {_v(dr['rest_raw'], '°/min')}", _norm(dr["rest_raw"]) > 1.0),
        "4-3": (f"rate SD {_v(raw_sd, '°/s')} → {_v(filt_sd, '°/s')}", bool(np.all(filt_sd < raw_sd))),
        "4-4": (f"(a) angle-increment SD {_v(inc_raw, '°')} → {_v(inc_filt, '°')}; (b) drift "
                f"{_v(dr['rest_raw'], '°/min')} → {_v(dr['rest_filtered'], '°/min')} (the low pass removes noise, "
                "not the bias that drives the drift)",
                _halves(("(a)", bool(np.all(inc_filt < inc_raw))),
                        ("(b)", _norm(dr["rest_filtered"]) < 0.9 * _norm(dr["rest_raw"])))),
        "4-5": (f"rate error mean {_v(nos_m, '°/s')}", bool(np.any(np.abs(nos_m) > 0.01))),
        "4-6": (f"max |error| {_v(nos_max, '°')}", max(nos_max) > 1.0),
        "4-7": (f"rate error mean {_v(nos_m, '°/s')} → {_v(sta_m, '°/s')}",
                bool(np.all(np.abs(sta_m) < np.abs(nos_m)))),
        "4-8": (f"drift {_v(dr['pitch_nostatic'], '°/min')} → {_v(dr['pitch_static'], '°/min')} "
                f"({_ratio(_norm(dr['pitch_nostatic']), _norm(dr['pitch_static']))} less)",
                _halves(("(a)", _norm(dr["pitch_static"]) < 0.5 * _norm(dr["pitch_nostatic"])),
                        ("(b)", _norm(dr["pitch_static"]) > 0.1))),
        "4-9": (f"rate error mean {_v(d1_m, '°/s')}, SD {_v(d1_sd, '°/s')}", None),
        "4-10": (f"(a) pitch drift {_g(dr['pitch_static'][1])} → {_g(dr['pitch_dyn1'][1])} °/min; (b) roll, yaw "
                 f"{_g(dr['pitch_static'][0])}, {_g(dr['pitch_static'][2])} → {_g(dr['pitch_dyn1'][0])}, "
                 f"{_g(dr['pitch_dyn1'][2])} °/min (|ratio| {_g(side[0])}, {_g(side[1])})",
                 _halves(("(a)", abs(dr["pitch_dyn1"][1]) < 0.5 * abs(dr["pitch_static"][1])),
                         ("(b)", all(0.5 < x < 2.0 for x in side)))),
        "4-11": (f"rate error mean {_v(d2_m, '°/s')}, SD {_v(d2_sd, '°/s')}", None),
        "4-12": (f"roll, yaw drift {_g(dr['pitch_dyn1'][0])}, {_g(dr['pitch_dyn1'][2])} °/min (dyn 1) → "
                 f"{_g(dr['pitch_dyn2'][0])}, {_g(dr['pitch_dyn2'][2])} °/min (+ dyn 2; |ratio| {_g(d2[0])}, "
                 f"{_g(d2[1])})", all(x < 0.5 for x in d2)),
        "4-13": (f"RMS roll, pitch, yaw: gyro only {_v(rg, '°')}, FK {_v(rf, '°')}, fuzzy EKF {_v(re, '°')}",
                 _halves(("(a)", bool(np.all(re < rg))), ("(b)", bool(np.all(re < rf))))),
        "multisine": (f"gyro-only 3-axis RMS {_g(ms)}° with static compensation → {_g(md)}° with dyn 1 + 2",
                      md > ms),
    }


# ---- figures ---------------------------------------------------------------------------------

def _error_column(r: np.ndarray) -> bool:
    """Draw the error beside the signal when there is motion (it hides the error)."""
    return float(np.ptp(vec(r, TRUTH)[:, 1])) * RAD_TO_DEG > 1.0


def _curves(name: str, kind: str) -> dict:
    """label -> record field of the curves drawn."""
    if kind != "ekf":
        return {f"compensator {kind}": f"compensator.{kind}"}
    curves = {"forward kinematics": FK, "fuzzy EKF": EKF}
    return {"gyro only": GYRO, **curves} if name == "multisine" else curves


def plot(fig_id: str, r: np.ndarray) -> bytes:
    """One figure as PNG bytes: the signals and the truth per axis, the numbers in the legends."""
    name, kind, title = FIGURES[fig_id]
    t, k0 = r["time"], start_index(r)
    rates = kind.startswith("rate")
    truth = vec(r, "platform.rate_true" if rates else TRUTH) * RAD_TO_DEG
    curves = _curves(name, kind)
    err = _error_column(r)
    fig, axs = plt.subplots(3, 2 if err else 1, sharex=True, figsize=(12 if err else 8, 7.5), squeeze=False)
    unit = "°/s" if rates else "°"
    for j in range(3):
        ax = axs[j, 0]
        for c, (label, field) in enumerate(curves.items()):
            y = vec(r, field) * RAD_TO_DEG
            if rates:
                m, sd = rate_stats(r, field)
                stats = f"error mean {m[j]:.3g}, SD {sd[j]:.3g} °/s"
            else:
                s = score(r, field)[j]
                stats = f"drift {s['drift_deg_min']:.3g} °/min, RMS {s['rms_deg']:.3g}°, max {s['max_deg']:.3g}°"
            ax.plot(t, y[:, j], lw=0.7, color=f"C{c}", label=label if err else f"{label}: {stats}")
            if err:
                e = (y[:, j] - truth[:, j]) if rates else wrap_angle((y[:, j] - truth[:, j]) / RAD_TO_DEG) * RAD_TO_DEG
                axs[j, 1].plot(t, e, lw=0.5 if rates else 0.8, color=f"C{c}", alpha=0.5 if rates else 1.0,
                               label=f"{label}: {stats}")
                if rates:
                    axs[j, 1].plot(t, moving_mean(e[:, None], WINDOW)[:, 0], lw=1.4, color=f"C{c}",
                                   label="its 3 s moving mean")
        ax.plot(t, truth[:, j], lw=0.8, ls="--", color="k", label="true body rate" if rates else "true attitude")
        ax.set_ylabel(f"{AXES[j]} rate ({unit})" if rates else f"{EULER[j]} ({unit})")
        if err:
            axs[j, 1].axhline(0.0, color="k", lw=0.5)
            axs[j, 1].set_ylabel(f"{AXES[j] if rates else EULER[j]} error ({unit})")
            axs[j, 1].legend(loc="best", fontsize=7, framealpha=0.8)
        for a in axs[j]:
            a.axvline(t[k0], color="grey", ls=":", lw=0.8)
        ax.legend(loc="best", fontsize=7, framealpha=0.8)
    for a in axs[-1]:
        a.set_xlabel("time (s)")
    if err:
        axs[0, 1].set_title("error against truth (scored from the rise of running, dotted)", fontsize=9)
    label = f"Fig. {fig_id}" if fig_id[0].isdigit() else fig_id
    return png(fig, f"{label}: {title}", dpi=100)


def png(fig, title: str, dpi: int) -> bytes:
    """The figure with its title, laid out, as PNG bytes (and closed)."""
    fig.suptitle(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def plot_reference(name: str, ref) -> bytes:
    """PNG of a component's reference result (components/<name>/reference.csv): one panel per
    signal port, inputs then outputs, in display units; Integer/Boolean signals share a panel."""
    from .units import display_conversion

    cls = system.core_class(name)
    cols = {n: ref.u[:, i] for i, n in enumerate(ref.input_names)}
    cols.update({n: ref.y[:, i] for i, n in enumerate(ref.output_names)})
    signals = [p for c in ("input", "output") for p in cls.PORTS if p.causality == c]
    real = [p for p in signals if p.type == "Real"]
    discrete = [p for p in signals if p.type != "Real"]
    n = len(real) + bool(discrete)
    fig, axs = plt.subplots((n + 1) // 2, 2, figsize=(11, 2.3 * ((n + 1) // 2)), sharex=True, squeeze=False)
    for ax, p in zip(axs.flat, real):
        disp = p.display_unit or p.unit
        k, off = display_conversion(p.unit, disp) if disp != p.unit else (1.0, 0.0)
        for label, col in zip(p.labels or p.scalar_names(), p.scalar_names()):
            ax.plot(ref.time, k * cols[col] + off, lw=0.8, label=label)
        ax.set_ylabel(f"{p.name} ({disp})", fontsize=8)
        ax.set_title(f"{p.causality}: {p.description}", fontsize=8)
        if p.size > 1:
            ax.legend(fontsize=6, loc="upper right")
    if discrete:
        ax = axs.flat[len(real)]
        for p in discrete:
            ax.step(ref.time, cols[p.name], where="post", lw=0.8, label=f"{p.causality} {p.name}")
        ax.set_title("Integer / Boolean signals", fontsize=8)
        ax.legend(fontsize=6, loc="upper right")
    for ax in axs.flat[n:]:
        ax.set_visible(False)
    for ax in axs[-1]:
        ax.set_xlabel("time (s)")
    return png(fig, f"{cls.__name__}: reference result ({len(ref.time) - 1} steps of pitch_sin at 10 ms)", dpi=90)


def figure_file(fig_id: str) -> str:
    return f"fig{fig_id}.png" if fig_id[0].isdigit() else f"{fig_id}.png"


# ---- the whole results/ --------------------------------------------------------------------

def run_all(stop_time: float | None = None, master_name: str = "gauss-seidel", progress: bool = False) -> dict:
    """Co-simulate every run (experiments and variants); name -> structured record."""
    return {name: master.simulate(exp, stop_time=stop_time, master=master_name, parameters=flat(extra),
                                  progress=progress) for name, (exp, extra) in bar(RUNS.items(), total=len(RUNS),
                                                                                   desc="figures")}


def _verdict(v) -> str:
    return f"**holds {v}**" if isinstance(v, str) else {True: "holds", False: "**does not hold**", None: "shown"}[v]


def figures_md(res: dict) -> str:
    """Per figure: the thesis's words, where it is silent and what we chose, the literal and the improved run."""
    lit, imp = _checks(res, ""), _checks(res, "_improved")
    out = []
    for f, (name, _, title) in FIGURES.items():
        quote, where, silent = CLAIMS[f]
        claim = f"Not in the thesis: {quote}." if where == "not in the thesis" else f"Thesis ({where}): “{quote}”."
        head = f"- **{'Fig. ' + f if f[0].isdigit() else f}** — {title}. {claim}"
        if silent != "—":
            head += f" Silent / chosen: {silent}."
        out.append(f"{head}\n  - literal (`{name}`): {lit[f][0]} → {_verdict(lit[f][1])}\n"
                   f"  - improved (`{name}_improved`): {imp[f][0]} → {_verdict(imp[f][1])}\n\n"
                   f"  ![{f}]({figure_file(f)})")
    return "\n".join(out) + "\n"


def alignment_md(fit: alignment.Fit, acc: list[dict], res: dict) -> str:
    """The alignment's estimates against the Gyro's true errors, its accuracy, the P/Q/R coupling before/after."""
    K = alignment.true_K()
    M, eps = K / np.diag(K)[:, None] - np.eye(3), np.diag(K) - 1.0
    lines = ["| element | true | estimated ± SE | error / SE |", "|---|---|---|---|"]
    for j in range(3):
        lines.append(f"| ε_{AXES[j]} | {eps[j]:+.5f} | {fit.scale_error[j]:+.5f} ± {fit.K_se[j, j]:.5f} | "
                     f"{(fit.scale_error[j] - eps[j]) / fit.K_se[j, j]:+.2f} |")
    for i in range(3):
        for j in range(3):
            if i != j:
                se = fit.misalignment_se[i, j]
                lines.append(f"| M_{AXES[i]}{AXES[j]} | {M[i, j]:+.5f} | {fit.misalignment[i, j]:+.5f} ± {se:.5f} | "
                             f"{(fit.misalignment[i, j] - M[i, j]) / se:+.2f} |")
    bias = " · ".join(f"{n}: {_v(b * RAD_TO_DEG, '°/s')}" for (n, _), b in zip(alignment.RUNS, fit.bias))
    acc_lines = ["| amplitude (°) | run (s) | RMS error of M̂ | its mean SE | RMS error of ε̂ | its mean SE |",
                 "|---|---|---|---|---|---|"]
    acc_lines += [f"| {a['amplitude_deg']:g} | {a['stop_time']:g} | {a['misalignment_rms']:.2e} | "
                  f"{a['misalignment_se']:.2e} | {a['scale_rms']:.2e} | {a['scale_se']:.2e} |" for a in acc]
    cpl = ["| pitch_static run | alignment | P error / q | Q error / q | R error / q |", "|---|---|---|---|---|"]
    for run, what in (("pitch_static_unaligned", "none (I)"), ("pitch_static", "mounting (I + M̂)⁻¹, literal"),
                      ("pitch_static_full_alignment", "full K̂⁻¹")):
        c = alignment.coupling(res[run])
        cpl.append(f"| `{run}` | {what} | " + " | ".join(f"{x * 100:+.3f} %" for x in c) + " |")
    return ("Thesis §3.1.3: the gyro is mounted on the platform's CG, the platform makes single-axis pitch sines, "
            "the three rates are recorded and plotted “to observe the P, Q, R coupling, and so correct the "
            "mounting position until the P, Q, R coupling is lowest”. The thesis gives no numbers and does it by "
            "re-mounting; here `python -m gyroalign align` runs a roll, a pitch and a yaw sine (10°, 3 s, 60 s "
            "each, three switch-ons), fits the gyro's rates to the platform's known body rates by least squares "
            "(gyroalign/alignment.py) and writes `gyroalign/calibrations/alignment_mounting.ssv` (the compensator's "
            "`align_matrix` = (I + M̂)⁻¹, the mounting corrected: the literal runs) and `alignment_full.ssv` "
            "(K̂⁻¹, scale factors too: the improved runs).\n\n"
            f"The fit of the committed alignment (gyro seed {alignment.SEED}, chain; residual SD "
            f"{_v(fit.residual_sd * RAD_TO_DEG, '°/s')}, {fit.n} samples) against the Gyro's true errors:\n\n"
            + "\n".join(lines) + f"\n\nTurn-on biases of the three runs (one per switch-on): {bias}.\n\n"
            "Accuracy over gyro seeds 1, 2, 3 (chain): it grows with the amplitude and the run length as the "
            "standard error 1/(amplitude·√samples) says; the errors run "
            f"{np.mean([a['misalignment_rms'] / a['misalignment_se'] for a in acc]):.2g}× the least-squares standard "
            "error on average (the bias instability and the gyro's low-passed noise are not white).\n\n"
            + "\n".join(acc_lines)
            + "\n\nP/Q/R cross-coupling on the chapter-4 pitch sine (co-simulation, seeds (1, 0)): the least-squares "
            "slope of each axis's rate error (`rate_comp` − true body rate) on the true pitch rate q, from the rise "
            "of running.\n\n" + "\n".join(cpl) + "\n\n![alignment](alignment.png)\n")


def readme(res: dict, rows: list[dict], table: dict, seeds, align: tuple) -> str:
    seed_list, n_seeds = ", ".join(f"({g}, {p})" for g, p in seeds), len(seeds)
    static = calibration.read(calibration.STATIC)["compensator"]["bias_offline"]
    return (
        "# Results: the thesis's chapter-4 experiments through the co-simulation\n\n"
        "Regenerate with `python -m gyroalign figures`. Every figure, the first and the last table come from "
        "co-simulation runs of the SSP system of the five FMUs (Gauss-Seidel master, 10 ms), default seeds "
        "(gyro 1, platform 0); the seed table and the alignment's accuracy from the monolithic chain (the same "
        "cores, bit for bit). Scoring window: from the rise of `running` (5 s) to the end; error = wrap(estimate "
        "− true attitude); drift = least-squares slope of the error; RMS and max |error|.\n\n"
        "**Literal and improved.** Each chapter-4 experiment runs the thesis's choices: the gyro aligned as §3.1 "
        "does it (the mounting corrected), static compensation offline from many rest runs (§3.2.1, §4.2), every "
        "dynamic window used from the start (`dyn_skip` 0), FK of the commanded joints (§4.4: FK “equals the "
        "theoretical value”). Its `<experiment>_improved` variant changes every choice we make differently: "
        f"{IMPROVED_TEXT} (gyroalign/figures.py `IMPROVED`; single changes are the other `pitch_*` variants).\n\n"
        "**What changed in this regeneration.** The Platform's `rate_true` is now the step-mean body rate from "
        "the true attitude's increment, which integrates to the true attitude (before, the end-of-step rate fell "
        "short of it by a few per cent); the Gyro's turn-on bias repeats only to 0.1 °/s (1σ) from one switch-on "
        "to the next; the chapter-4 runs are the literal ones above. Numbers are not comparable with earlier "
        "versions of this file.\n\n"
        "## Estimators on the pitch sine (same seeds, co-simulation)\n\n"
        + comparison_md(comparison(res))
        + f"\n## The same estimators over {n_seeds} seeds (monolithic chain)\n\n"
        f"(gyro seed, platform seed) = {seed_list}; mean ± sample SD over the seeds. Per seed one `run_chain` per "
        "distinct platform setting, the compensator and the EKF re-stepped with each estimator's parameters on "
        "its recorded inputs (the chain's result bit for bit, tests/test_figures.py).\n\n"
        + seed_md(table)
        + "\n## Static compensation: offline (thesis) and online\n\n"
        f"Offline: `python -m gyroalign calibrate` (20 rest runs, gyro seeds 1001–1020, 60 s; it prints the "
        f"run-to-run SD and the standard error) wrote `gyroalign/calibrations/static_offline.ssv`, bias_offline = "
        f"{_v(static * RAD_TO_DEG, '°/s')}. Online: the mean over this run's 5 s rest. The offline mean carries the "
        "turn-on spread of the run it is applied to (0.1 °/s per axis); the online mean carries the rate noise "
        "over 5 s (0.05 °/s/√Hz / √5 s ≈ 0.02 °/s) and the warm-up drift after it. The rows `gyro, static offline` "
        "and `gyro, static online` above compare them over the seeds.\n\n"
        "## Alignment (thesis §3.1)\n\n" + alignment_md(*align, res)
        + "\n## Every experiment, per axis (co-simulation)\n\n" + table_md(rows)
        + "\n## Figures\n\nEach figure: the literal run's signal and the truth per axis (left), and where the 10° "
        "motion hides it the error against truth (right; on rates with its 3 s moving mean, what dynamic "
        "compensation 1 removes). The thesis plots against sample number and in rad/s; these are in s, °/s and °. "
        "Quotes are translated from the thesis's Chinese; “…” marks words left out.\n\n" + figures_md(res))


def plot_alignment(fit: alignment.Fit, acc: list[dict]) -> bytes:
    """The alignment figure: estimated against true M and ε (± 2 SE), and the accuracy against amplitude and
    run length with the 1/(A·√T) line through the longest, largest run."""
    K = alignment.true_K()
    M, eps = K / np.diag(K)[:, None] - np.eye(3), np.diag(K) - 1.0
    off = [(i, j) for i in range(3) for j in range(3) if i != j]
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.2))
    names = [f"ε_{AXES[j]}" for j in range(3)] + [f"M_{AXES[i]}{AXES[j]}" for i, j in off]
    true = list(eps) + [M[i, j] for i, j in off]
    est = list(fit.scale_error) + [fit.misalignment[i, j] for i, j in off]
    se = list(np.diag(fit.K_se)) + [fit.misalignment_se[i, j] for i, j in off]
    x = np.arange(len(names))
    axs[0].bar(x - 0.2, true, 0.4, label="Gyro's true value")
    axs[0].errorbar(x + 0.2, est, yerr=2 * np.array(se), fmt="o", color="C1", label="estimated ± 2 SE")
    axs[0].set_xticks(x, names, rotation=45, fontsize=8)
    axs[0].set_title(f"alignment fit, gyro seed {alignment.SEED}", fontsize=9)
    axs[0].legend(fontsize=8)
    ref = next(a for a in acc if a["amplitude_deg"] == max(b["amplitude_deg"] for b in acc)
               and a["stop_time"] == max(b["stop_time"] for b in acc))
    for ax, key, other in ((axs[1], "amplitude_deg", "stop_time"), (axs[2], "stop_time", "amplitude_deg")):
        rows = sorted((a for a in acc if a[other] == ref[other]), key=lambda a: a[key])
        v = np.array([a[key] for a in rows])
        for c, (err, sek, label) in enumerate((("misalignment_rms", "misalignment_se", "M̂"),
                                               ("scale_rms", "scale_se", "ε̂"))):
            ax.loglog(v, [a[err] for a in rows], "o-", color=f"C{c}", label=f"RMS error of {label}")
            ax.loglog(v, [a[sek] for a in rows], "x:", color=f"C{c}", label=f"mean SE of {label}")
        expo = 1.0 if key == "amplitude_deg" else 0.5
        ax.loglog(v, ref["misalignment_se"] * (v / ref[key]) ** -expo, "k--", lw=0.8,
                  label=f"∝ {'1/amplitude' if expo == 1.0 else '1/√run length'}")
        ax.set_xlabel("sine amplitude (°)" if key == "amplitude_deg" else "run length (s)")
        ax.set_title(f"at {ref[other]:g} {'s' if other == 'stop_time' else '°'}, gyro seeds 1–3", fontsize=9)
        ax.legend(fontsize=7)
    return png(fig, "Gyro alignment (§3.1): least squares on roll, pitch and yaw sines", dpi=100)


def render(res: dict, table: dict, seeds, align: tuple) -> dict:
    """file name -> bytes of everything results/ holds."""
    rows = summary_rows(res)
    files = {figure_file(f): plot(f, res[name]) for f, (name, _, _) in FIGURES.items()}
    files["alignment.png"] = plot_alignment(*align)
    files["summary.md"] = ("## Estimators on the pitch sine (co-simulation, default seeds)\n\n" + comparison_md(
        comparison(res)) + f"\n## Over {len(seeds)} seeds (chain), mean ± SD\n\n" + seed_md(table)
        + "\n## Every experiment (co-simulation)\n\n" + table_md(rows)).encode()
    files["summary.csv"] = table_csv(rows).encode()
    files["README.md"] = readme(res, rows, table, seeds, align).encode()
    return files


def write_all(out_dir: Path, files: dict) -> list[Path]:
    """Write every file to a temporary beside its target first, then rename them all over the
    targets: a failure while writing leaves out_dir as it was."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tmps = []
    try:
        for name, data in files.items():
            fd, tmp = temp_beside(out_dir / name)
            tmps.append((tmp, out_dir / name))
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
    except BaseException:
        for tmp, _ in tmps:
            os.unlink(tmp)
        raise
    for tmp, path in tmps:
        os.replace(tmp, path)
    return [path for _, path in tmps]


def alignment_study() -> tuple:
    """(the committed alignment's fit, its accuracy against amplitude and run length), on the chain."""
    return alignment.fit(alignment.records()), alignment.accuracy()


def make_all(out_dir: Path = RESULTS, stop_time: float | None = None, master_name: str = "gauss-seidel",
             results: dict | None = None, seeds=SEEDS) -> list[Path]:
    """Rerun every experiment through the co-simulation and the estimators over ``seeds`` on the
    chain, then write results/ (nothing is written if any step fails)."""
    res = results or run_all(stop_time, master_name)
    table = seed_table(seeds, stop_time)
    return write_all(out_dir, render(res, table, seeds, alignment_study()))
