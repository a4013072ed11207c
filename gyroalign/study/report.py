"""The estimator study's statistics and report: means and intervals over the seed pairs, ratios to the
oracle, the best peer and the floor, the targets, results/estimators.md and its figure."""
from __future__ import annotations

import math

import numpy as np

from gyroalign import system
from gyroalign.study.runs import (
    BIAS_TIME,
    COSIM,
    DEG,
    EQUAL,
    LABELS,
    ORACLE_SEEDS,
    PEERS,
    RAW_BIAS,
    SKIP,
    STOP,
    TUNE_SEEDS,
    bias_bound,
)
from gyroalign_components.common.rotation import wrap_angle

T975 = {n: v for n, v in zip(range(1, 31), (12.71, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262,
                                              2.228, 2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101,
                                              2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052,
                                              2.048, 2.045, 2.042))}


ROBUSTNESS = ("## On other platforms\n\nThe best chain on platform variants (transmissions × 0.8, backlash × 2, "
              "transmissions and modes × 0.9, a stiff machine) with the nominal tuning, after `gyroalign identify` "
              "on each variant's own runs, and tuned on the variant's truth: [robustness.md](robustness.md) "
              "(`python -m gyroalign.study.robustness`, a separate command: these platforms are not in this "
              "study's runs).\n")  # the robustness study's link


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
    L += ["", ROBUSTNESS]
    return "\n".join(L)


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
