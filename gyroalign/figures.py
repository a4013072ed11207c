"""The chapter-4 figures, the summary and the estimator comparison (SPEC §7, §8).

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

from . import chain, experiments, master, scoring, system  # noqa: E402
from .files import temp_beside  # noqa: E402
from .progress import bar  # noqa: E402
from .scoring import DEG, TRUTH, start_index, vec  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"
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

# run -> (experiment, extra co-simulation parameters): the experiments, and the variants the
# comparison adds on the same seeds
VARIANTS = {
    "pitch_sin_fixed": ("pitch_sin", {"fuzzy_ekf.weighting": "fixed"}),
    "pitch_sin_ratio": ("pitch_sin", {"fuzzy_ekf.weighting": "ratio"}),
    "pitch_sin_full": ("pitch_sin", {"fuzzy_ekf.mode": "full"}),
    "pitch_sin_means": ("pitch_sin", {"compensator.dyn2_method": "window_means"}),
    "multisine_static": ("multisine", {"compensator.dyn1": False, "compensator.dyn2": False}),
}
RUNS = {**{n: (n, {}) for n in experiments.EXPERIMENTS}, **VARIANTS}

# the estimators compared on the pitch sine: label -> (run, attitude signal)
ESTIMATORS = {
    "gyro, no compensation (4-6)": ("pitch_nostatic", GYRO),
    "gyro, static (4-8)": ("pitch_static", GYRO),
    "gyro, static + dyn 1 (4-10)": ("pitch_dyn1", GYRO),
    "gyro, + dyn 2 endpoints, thesis (4-12)": ("pitch_dyn2", GYRO),
    "gyro, + dyn 2 window means": ("pitch_dyn2_means", GYRO),
    "FK only": ("pitch_sin", FK),
    "EKF, fixed Q/R (α = β = 0)": ("pitch_sin_fixed", EKF),
    "fuzzy EKF, thesis (α = β) (4-13)": ("pitch_sin", EKF),
    "fuzzy EKF, ratio (α = f, β = −f)": ("pitch_sin_ratio", EKF),
    "EKF, linearised F (full), thesis weighting": ("pitch_sin_full", EKF),
    "fuzzy EKF, thesis, on dyn-2 window-means rates": ("pitch_sin_means", EKF),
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
    e = (vec(r, field) - vec(r, "platform.rate_true"))[start_index(r):] * DEG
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
    """One row per experiment, estimate and axis (the experiments among ``results``)."""
    rows = []
    for name, r in results.items():
        if name not in experiments.EXPERIMENTS:
            continue
        for est_name, field in estimates(name).items():
            for axis, s in zip(EULER, score(r, field)):
                rows.append({"experiment": name, "figures": "/".join(experiments.get(name).figures),
                             "estimate": est_name, "axis": axis, **s})
    return rows


def comparison(results: dict) -> dict:
    """label -> score (per axis) of every estimator on its run in ``results``."""
    return {label: score(results[run], field) for label, (run, field) in ESTIMATORS.items()}


# ---- the estimators over seeds, on the chain -------------------------------------------------

def chain_params(run: str, seeds: tuple[int, int]) -> dict:
    """The chain's parameters of ``run`` (experiment + variant) with (gyro, platform) seeds."""
    exp, extra = RUNS[run]
    overrides = {}
    for name, value in extra.items():
        comp, _, var = name.partition(".")
        overrides.setdefault(comp, {})[var] = value
    return experiments.with_seeds(exp, seeds, overrides)


def seed_table(seeds=SEEDS, stop_time: float | None = None) -> dict:
    """label -> (RMS per axis, max |e| over the axes) per seed, arrays (n_seeds, 3) and (n_seeds,):
    one chain run of pitch_sin per seed, the compensator and EKF re-stepped for each estimator."""
    stop = experiments.get("pitch_sin").stop_time if stop_time is None else stop_time
    runs = sorted({run for run, _ in ESTIMATORS.values()})
    out = {label: ([], []) for label in ESTIMATORS}
    for s in seeds:
        base_p = chain_params("pitch_sin", s)
        base = chain.run_chain(base_p, stop)
        recs = {}
        for run in runs:
            p = chain_params(run, s)
            if any(p.get(c) != base_p.get(c) for c in ("motion_profile", "platform", "gyro")):
                raise ValueError(f"run {run}: upstream parameters differ from pitch_sin's; cannot re-step")
            recs[run] = chain.rerun(base, p)
        for label, (run, field) in ESTIMATORS.items():
            sc = score(recs[run], field)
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


def _axes_better(est, *others) -> bool | str:
    """True if est's RMS is below every other's on every axis, False on none, else which axes."""
    better = [EULER[j] for j in range(3) if all(est[j] < o[j] for o in others)]
    return True if len(better) == 3 else (f"partly: {', '.join(better)} only" if better else False)


def _notes(res: dict) -> dict:
    """figure -> (thesis's claim, what the runs show, verdict: True, False, None or a qualified string)."""
    raw_m, raw_sd = rate_stats(res["rest_raw"], "compensator.rate_raw")
    filt_m, filt_sd = rate_stats(res["rest_filtered"], "compensator.rate_filt")
    nos_m, _ = rate_stats(res["pitch_nostatic"], "compensator.rate_comp")
    sta_m, _ = rate_stats(res["pitch_static"], "compensator.rate_comp")
    d1_m, d1_sd = rate_stats(res["pitch_dyn1"], "compensator.rate_comp")
    d2_m, d2_sd = rate_stats(res["pitch_dyn2"], "compensator.rate_comp")
    dr = {n: _drift(res, n) for n in ("rest_raw", "rest_filtered", "pitch_nostatic", "pitch_static", "pitch_dyn1")}
    off = [0, 2]
    r1, r2, rm = _rms(res, "pitch_dyn1"), _rms(res, "pitch_dyn2"), _rms(res, "pitch_dyn2_means")
    rg, rf, re = (_rms(res, "pitch_sin", x) for x in (GYRO, FK, EKF))
    ms, md = _norm(_rms(res, "multisine_static")), _norm(_rms(res, "multisine"))
    nos_rms, nos_max = _rms(res, "pitch_nostatic"), [a["max_deg"] for a in score(res["pitch_nostatic"], GYRO)]
    return {
        "4-1": ("at rest the measured rates are not zero (high-frequency noise, the gyro's own errors)",
                f"rate error mean {_v(raw_m, '°/s')}, SD {_v(raw_sd, '°/s')}", bool(np.all(raw_sd > 0))),
        "4-2": ("so the angles integrated from them do not stay still",
                f"drift {_v(dr['rest_raw'], '°/min')}", _norm(dr["rest_raw"]) > 1.0),
        "4-3": ("the 2nd-order low pass (RK4) removes the high-frequency noise",
                f"rate SD {_v(raw_sd, '°/s')} → {_v(filt_sd, '°/s')}", bool(np.all(filt_sd < raw_sd))),
        "4-4": ("filtering before the quaternion integration lowers the effect of the noise and the gyro's errors "
                "on the angles ('proves our analysis and solution correct')",
                f"drift {_v(dr['rest_raw'], '°/min')} → {_v(dr['rest_filtered'], '°/min')}: the low pass removes "
                f"noise, not the bias that drives the drift", _norm(dr["rest_filtered"]) < 0.5 * _norm(dr["rest_raw"])),
        "4-5": ("moving, without static compensation the measured rates differ from the true ones",
                f"rate error mean {_v(nos_m, '°/s')}", bool(np.any(np.abs(nos_m) > 0.01))),
        "4-6": ("so the angles depart far from the platform's attitude",
                f"RMS {_v(nos_rms, '°')}, max {_v(nos_max, '°')}", max(nos_max) > 1.0),
        "4-7": ("static compensation (the rest mean subtracted) cuts the rate error markedly",
                f"rate error mean {_v(nos_m, '°/s')} → {_v(sta_m, '°/s')}", _norm(sta_m) < 0.5 * _norm(nos_m)),
        "4-8": ("and the angle error: 'very significant', but some drift is left",
                f"drift {_v(dr['pitch_nostatic'], '°/min')} → {_v(dr['pitch_static'], '°/min')} "
                f"({_ratio(_norm(dr['pitch_nostatic']), _norm(dr['pitch_static']))} less)",
                _norm(dr["pitch_static"]) < 0.5 * _norm(dr["pitch_nostatic"])),
        "4-9": ("dynamic compensation 1 (moving 3 s window mean) on the rates",
                f"rate error mean {_v(d1_m, '°/s')}, SD {_v(d1_sd, '°/s')}", None),
        "4-10": ("dyn 1 cures the Y (pitch) axis drift; the other two axes barely change",
                 f"pitch drift {_g(dr['pitch_static'][1])} → {_g(dr['pitch_dyn1'][1])} °/min; roll, yaw "
                 f"{_g(dr['pitch_static'][0])}, {_g(dr['pitch_static'][2])} → {_g(dr['pitch_dyn1'][0])}, "
                 f"{_g(dr['pitch_dyn1'][2])} °/min", abs(dr["pitch_dyn1"][1]) < 0.5 * abs(dr["pitch_static"][1])),
        "4-11": ("dynamic compensation 2 (start/end slope per period, X and Z axes) on the rates",
                 f"rate error mean {_v(d2_m, '°/s')}, SD {_v(d2_sd, '°/s')}", None),
        "4-12": ("dyn 2 cures the drift of the non-primary axes (X, Z)",
                 f"roll, yaw RMS {_g(r1[0])}, {_g(r1[2])}° (dyn 1) → {_g(r2[0])}, {_g(r2[2])}° (thesis endpoints); "
                 f"{_g(rm[0])}, {_g(rm[2])}° with the slope from window means", bool(np.all(r2[off] < r1[off]))),
        "4-13": ("the fuzzy EKF removes the gyro's error entirely and corrects the FK: closest to the truth",
                 f"RMS roll, pitch, yaw: gyro only {_v(rg, '°')}, FK only {_v(rf, '°')}, fuzzy EKF {_v(re, '°')}; "
                 f"3-axis {_g(_norm(rg))}°, {_g(_norm(rf))}°, {_g(_norm(re))}°", _axes_better(re, rf, rg)),
        "multisine": ("(SPEC §4, not in the thesis) dynamic compensation assumes periodic zero-mean motion; "
                      "on other motion it removes real signal",
                      f"gyro-only 3-axis RMS {_g(ms)}° with static compensation → {_g(md)}° with dyn 1 + 2",
                      md > ms),
    }


# ---- figures ---------------------------------------------------------------------------------

def _error_column(r: np.ndarray) -> bool:
    """Draw the error beside the signal when there is motion (it hides the error)."""
    return float(np.ptp(vec(r, TRUTH)[:, 1])) * DEG > 1.0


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
    truth = vec(r, "platform.rate_true" if rates else TRUTH) * DEG
    curves = _curves(name, kind)
    err = _error_column(r)
    fig, axs = plt.subplots(3, 2 if err else 1, sharex=True, figsize=(12 if err else 8, 7.5), squeeze=False)
    unit = "°/s" if rates else "°"
    for j in range(3):
        ax = axs[j, 0]
        for c, (label, field) in enumerate(curves.items()):
            y = vec(r, field) * DEG
            if rates:
                m, sd = rate_stats(r, field)
                stats = f"error mean {m[j]:.3g}, SD {sd[j]:.3g} °/s"
            else:
                s = score(r, field)[j]
                stats = f"drift {s['drift_deg_min']:.3g} °/min, RMS {s['rms_deg']:.3g}°, max {s['max_deg']:.3g}°"
            ax.plot(t, y[:, j], lw=0.7, color=f"C{c}", label=label if err else f"{label}: {stats}")
            if err:
                e = (y[:, j] - truth[:, j]) if rates else wrap_angle((y[:, j] - truth[:, j]) / DEG) * DEG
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
    from .fmu_build import display_conversion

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
    return {name: master.simulate(exp, stop_time=stop_time, master=master_name, parameters=extra, progress=progress)
            for name, (exp, extra) in bar(RUNS.items(), total=len(RUNS), desc="figures")}


def readme(res: dict, rows: list[dict], table: dict, seeds) -> str:
    notes = _notes(res)
    def verdict(v):
        return f"**holds {v}**" if isinstance(v, str) else {True: "holds", False: "**does not hold**", None: "shown"}[v]
    figs = "\n".join(f"- **{'Fig. ' + f if f[0].isdigit() else f}** — {FIGURES[f][2]}. Thesis: {notes[f][0]}. "
                     f"Here: {notes[f][1]} → {verdict(notes[f][2])}.\n\n  ![{f}]({figure_file(f)})"
                     for f in FIGURES)
    seed_list, n_seeds = ", ".join(f"({g}, {p})" for g, p in seeds), len(seeds)
    return (
        "# Results: the thesis's chapter-4 experiments through the co-simulation\n\n"
        "Regenerate with `python -m gyroalign figures`. Every figure, the first and the last table come from "
        "co-simulation runs of the SSP system of the five FMUs (Gauss-Seidel master, 10 ms), default seeds "
        "(gyro 1, platform 0); the seed table from the monolithic chain (the same cores). Scoring window: from "
        "the rise of `running` (5 s) to the end; error = wrap(estimate − true attitude); drift = least-squares "
        "slope of the error; RMS and max |error|.\n\n"
        "## Estimators on the pitch sine (same seeds, co-simulation)\n\n"
        "Each row is a co-simulation run of the named experiment; the `pitch_sin_*` runs are pitch_sin with one "
        "parameter changed through `master.simulate(parameters=...)`: `fuzzy_ekf.weighting = fixed | ratio`, "
        "`fuzzy_ekf.mode = full`, `compensator.dyn2_method = window_means`.\n\n"
        + comparison_md(comparison(res))
        + f"\n## The same estimators over {n_seeds} seeds (monolithic chain)\n\n"
        f"(gyro seed, platform seed) = {seed_list}; mean ± sample SD over the seeds. One `run_chain` of pitch_sin "
        "per seed, the compensator and the EKF re-stepped with each estimator's parameters on its recorded inputs "
        "(the chain's result bit for bit, tests/test_figures.py).\n\n"
        + seed_md(table)
        + "\n## Every experiment, per axis (co-simulation)\n\n" + table_md(rows)
        + "\n## Figures\n\nEach figure: the signal and the truth per axis (left), and where the 10° motion hides it "
        "the error against truth (right; on rates with its 3 s moving mean, what dynamic compensation 1 removes). "
        "The thesis plots against sample number and in rad/s; these are in s, °/s and °.\n\n" + figs + "\n")


def render(res: dict, table: dict, seeds) -> dict:
    """file name -> bytes of everything results/ holds."""
    rows = summary_rows(res)
    files = {figure_file(f): plot(f, res[name]) for f, (name, _, _) in FIGURES.items()}
    files["summary.md"] = ("## Estimators on the pitch sine (co-simulation, default seeds)\n\n" + comparison_md(
        comparison(res)) + f"\n## Over {len(seeds)} seeds (chain), mean ± SD\n\n" + seed_md(table)
        + "\n## Every experiment (co-simulation)\n\n" + table_md(rows)).encode()
    files["summary.csv"] = table_csv(rows).encode()
    files["README.md"] = readme(res, rows, table, seeds).encode()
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


def make_all(out_dir: Path = RESULTS, stop_time: float | None = None, master_name: str = "gauss-seidel",
             results: dict | None = None, seeds=SEEDS) -> list[Path]:
    """Rerun every experiment through the co-simulation and the estimators over ``seeds`` on the
    chain, then write results/ (nothing is written if any step fails)."""
    res = results or run_all(stop_time, master_name)
    table = seed_table(seeds, stop_time)
    return write_all(out_dir, render(res, table, seeds))
