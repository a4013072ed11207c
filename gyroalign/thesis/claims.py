"""What each chapter-4 figure claims, and what the numbers say: the thesis's words (translated, "…"
for omissions), every part of the claim tested, where the thesis is silent and what we chose.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402

from gyroalign.scoring import RAD_TO_DEG, start_index, vec  # noqa: E402
from gyroalign.thesis.chapter4 import EKF, FK, GYRO, rate_stats, score  # noqa: E402


def num(x: float) -> str:
    return f"{x:.3g}"


def _norm(v) -> float:
    return float(np.sqrt(np.sum(np.square(v))))


def vals(x, unit: str) -> str:
    return "(" + ", ".join(num(a) for a in x) + f") {unit}"


def _drift(res, run, field=GYRO):
    return np.array([a["drift_deg_min"] for a in score(res[run], field)])


def _rms(res, run, field=GYRO):
    return np.array([a["rms_deg"] for a in score(res[run], field)])


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.3g}×" if b > 0 else "∞×"


def halves(*parts: tuple[str, bool]) -> bool | str:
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


def checks(res: dict, sfx: str) -> dict:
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
        "4-1": (f"rate error mean {vals(raw_m, '°/s')}, SD {vals(raw_sd, '°/s')}",
                bool(np.all(raw_sd > 0) and np.any(np.abs(raw_m) > 0.01))),
        "4-2": (f"drift {vals(dr['rest_raw'], '°/min')}", _norm(dr["rest_raw"]) > 1.0),
        "4-3": (f"rate SD {vals(raw_sd, '°/s')} → {vals(filt_sd, '°/s')}", bool(np.all(filt_sd < raw_sd))),
        "4-4": (f"(a) angle-increment SD {vals(inc_raw, '°')} → {vals(inc_filt, '°')}; (b) drift "
                f"{vals(dr['rest_raw'], '°/min')} → {vals(dr['rest_filtered'], '°/min')} (the low pass removes noise, "
                "not the bias that drives the drift)",
                halves(("(a)", bool(np.all(inc_filt < inc_raw))),
                        ("(b)", _norm(dr["rest_filtered"]) < 0.9 * _norm(dr["rest_raw"])))),
        "4-5": (f"rate error mean {vals(nos_m, '°/s')}", bool(np.any(np.abs(nos_m) > 0.01))),
        "4-6": (f"max |error| {vals(nos_max, '°')}", max(nos_max) > 1.0),
        "4-7": (f"rate error mean {vals(nos_m, '°/s')} → {vals(sta_m, '°/s')}",
                bool(np.all(np.abs(sta_m) < np.abs(nos_m)))),
        "4-8": (f"drift {vals(dr['pitch_nostatic'], '°/min')} → {vals(dr['pitch_static'], '°/min')} "
                f"({_ratio(_norm(dr['pitch_nostatic']), _norm(dr['pitch_static']))} less)",
                halves(("(a)", _norm(dr["pitch_static"]) < 0.5 * _norm(dr["pitch_nostatic"])),
                        ("(b)", _norm(dr["pitch_static"]) > 0.1))),
        "4-9": (f"rate error mean {vals(d1_m, '°/s')}, SD {vals(d1_sd, '°/s')}", None),
        "4-10": (f"(a) pitch drift {num(dr['pitch_static'][1])} → {num(dr['pitch_dyn1'][1])} °/min; (b) roll, yaw "
                 f"{num(dr['pitch_static'][0])}, {num(dr['pitch_static'][2])} → {num(dr['pitch_dyn1'][0])}, "
                 f"{num(dr['pitch_dyn1'][2])} °/min (|ratio| {num(side[0])}, {num(side[1])})",
                 halves(("(a)", abs(dr["pitch_dyn1"][1]) < 0.5 * abs(dr["pitch_static"][1])),
                         ("(b)", all(0.5 < x < 2.0 for x in side)))),
        "4-11": (f"rate error mean {vals(d2_m, '°/s')}, SD {vals(d2_sd, '°/s')}", None),
        "4-12": (f"roll, yaw drift {num(dr['pitch_dyn1'][0])}, {num(dr['pitch_dyn1'][2])} °/min (dyn 1) → "
                 f"{num(dr['pitch_dyn2'][0])}, {num(dr['pitch_dyn2'][2])} °/min (+ dyn 2; |ratio| {num(d2[0])}, "
                 f"{num(d2[1])})", all(x < 0.5 for x in d2)),
        "4-13": (f"RMS roll, pitch, yaw: gyro only {vals(rg, '°')}, FK {vals(rf, '°')}, fuzzy EKF {vals(re, '°')}",
                 halves(("(a)", bool(np.all(re < rg))), ("(b)", bool(np.all(re < rf))))),
        "multisine": (f"gyro-only 3-axis RMS {num(ms)}° with static compensation → {num(md)}° with dyn 1 + 2",
                      md > ms),
    }


def verdict(v) -> str:
    return f"**holds {v}**" if isinstance(v, str) else {True: "holds", False: "**does not hold**", None: "shown"}[v]
