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

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402

from gyroalign import calibration, paths  # noqa: E402
from gyroalign.files import temp_beside  # noqa: E402
from gyroalign.scoring import RAD_TO_DEG  # noqa: E402
from gyroalign.thesis import alignment
from gyroalign.thesis.chapter4 import ESTIMATORS, FIGURES, SEEDS, comparison, run_all, seed_table, summary_rows  # noqa: E402
from gyroalign.thesis.claims import CLAIMS, IMPROVED_TEXT, checks, num, vals, verdict  # noqa: E402
from gyroalign.thesis.plots import figure_file, plot, plot_alignment  # noqa: E402
from gyroalign_components.common.ports import AXES  # noqa: E402

RESULTS = paths.results_dir()  # ./results
# ---- tables ----------------------------------------------------------------------------------

def table_md(rows: list[dict]) -> str:
    """The per-experiment summary, one line per experiment and estimate, axes side by side."""
    lines = ["| experiment | figures | estimate | drift roll / pitch / yaw (°/min) | RMS roll / pitch / yaw (°) "
             "| max roll / pitch / yaw (°) |", "|---|---|---|---|---|---|"]
    for k in range(0, len(rows), 3):
        w = rows[k:k + 3]
        cols = [" / ".join(num(a[key]) for a in w) for key in ("drift_deg_min", "rms_deg", "max_deg")]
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
        cols = [" / ".join(num(a[key]) for a in sc) for key in ("rms_deg", "max_deg", "drift_deg_min")]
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


# ---- the whole results/ --------------------------------------------------------------------

def figures_md(res: dict) -> str:
    """Per figure: the thesis's words, where it is silent and what we chose, the literal and the improved run."""
    lit, imp = checks(res, ""), checks(res, "_improved")
    out = []
    for f, (name, _, title) in FIGURES.items():
        quote, where, silent = CLAIMS[f]
        claim = f"Not in the thesis: {quote}." if where == "not in the thesis" else f"Thesis ({where}): “{quote}”."
        head = f"- **{'Fig. ' + f if f[0].isdigit() else f}** — {title}. {claim}"
        if silent != "—":
            head += f" Silent / chosen: {silent}."
        out.append(f"{head}\n  - literal (`{name}`): {lit[f][0]} → {verdict(lit[f][1])}\n"
                   f"  - improved (`{name}_improved`): {imp[f][0]} → {verdict(imp[f][1])}\n\n"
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
    bias = " · ".join(f"{n}: {vals(b * RAD_TO_DEG, '°/s')}" for (n, _), b in zip(alignment.RUNS, fit.bias))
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
            "(gyroalign/thesis/alignment.py) and writes `gyroalign/calibrations/alignment_mounting.ssv` "
            "(the compensator's "
            "`align_matrix` = (I + M̂)⁻¹, the mounting corrected: the literal runs) and `alignment_full.ssv` "
            "(K̂⁻¹, scale factors too: the improved runs).\n\n"
            f"The fit of the committed alignment (gyro seed {alignment.SEED}, chain; residual SD "
            f"{vals(fit.residual_sd * RAD_TO_DEG, '°/s')}, {fit.n} samples) against the Gyro's true errors:\n\n"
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
        f"{IMPROVED_TEXT} (gyroalign/thesis/figures.py `IMPROVED`; single changes are the other `pitch_*` "
        "variants).\n\n"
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
        f"{vals(static * RAD_TO_DEG, '°/s')}. Online: the mean over this run's 5 s rest. The offline mean carries the "
        "turn-on spread of the run it is applied to (0.1 °/s per axis); the online mean carries the rate noise "
        "over 5 s (0.05 °/s/√Hz / √5 s ≈ 0.02 °/s) and the warm-up drift after it. The rows `gyro, static offline` "
        "and `gyro, static online` above compare them over the seeds.\n\n"
        "## Alignment (thesis §3.1)\n\n" + alignment_md(*align, res)
        + "\n## Every experiment, per axis (co-simulation)\n\n" + table_md(rows)
        + "\n## Figures\n\nEach figure: the literal run's signal and the truth per axis (left), and where the 10° "
        "motion hides it the error against truth (right; on rates with its 3 s moving mean, what dynamic "
        "compensation 1 removes). The thesis plots against sample number and in rad/s; these are in s, °/s and °. "
        "Quotes are translated from the thesis's Chinese; “…” marks words left out.\n\n" + figures_md(res))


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
