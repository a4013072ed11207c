"""The robustness study: the best chain on platforms other than the one it was tuned on, with the
nominal tuning and after ``identify`` on that platform's own runs.

Per platform variant (VARIANTS: the plant's Platform parameters), ``identify`` runs on the alignment sines
with its own seeds (identify.SEED, platform seed IDENT_PLATFORM_SEED: none of the evaluation's); then per
motion and evaluation seed pair (the study's EVAL_SEEDS, the first ``pairs``) through the chain (the FMUs'
cores, bit for bit): the raw encoders' FK; the thesis's chain (its FK of the raw encoders, dynamic
compensation, the fuzzy EKF); the best chain with the nominal FK compensation and BEST_KF (``nominal``);
the best chain with what identify gave (``identified``: its FK and bias_kf) and the FK alone of each; the
best peer on the identified chain's signals. RMS norm over the axes (°) from 5 s after the rise, as
runs.score_of; the bias error at 30 s on the moving axes (RMS and largest over the pairs and axes) against
study.runs.bias_bound. Not here: the oracle
(bias_kf tuned on each variant's truth).

    python -m gyroalign.study.robustness [--pairs N] [-o results/robustness.md]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from gyroalign import identify, paths
from gyroalign.cosim import chain
from gyroalign.files import atomic_write
from gyroalign.scoring import RAD_TO_DEG
from gyroalign.study import runs


def scaled(name: str, factor: float) -> dict:
    """{name: the tuned platform's values × factor}."""
    return {name: [factor * v for v in identify.TUNED[name]]}


VARIANTS = {
    "nominal": {},
    "transmission frequency x0.8": scaled("transmission_frequency", 0.8),
    "backlash x2": scaled("backlash", 2.0),
    "transmission x0.9, mode x0.9": {**scaled("transmission_frequency", 0.9), **scaled("mode_frequency", 0.9)},
    "stiff": {"backlash": [2e-5] * 6, "transmission_frequency": [30.0, 32.0, 34.0, 36.0, 38.0, 40.0],
              "mode_frequency": [25.0, 20.0, 30.0]},
}
MOTIONS = ("pitch_sin", "multisine", "profile")
MOVING = {"pitch_sin": [1], "multisine": [0, 1, 2], "profile": [0, 1, 2]}  # the axes the bias check scores
IDENT_PLATFORM_SEED = 7  # the identification runs' platform seed (the evaluation's are 200 + i)
ESTIMATORS = ("fk_raw", "thesis", "fk_nominal", "bias_kf_nominal", "fk_identified", "bias_kf_identified",
              "best_peer")
LABELS = {"fk_raw": "FK of the raw encoders", "thesis": "the thesis's chain (fuzzy EKF)",
          "fk_nominal": "FK, nominal compensation", "bias_kf_nominal": "bias_kf, nominal (BEST_KF)",
          "fk_identified": "FK, identified compensation", "bias_kf_identified": "bias_kf after identify",
          "best_peer": "best peer (on the identified chain)"}


def with_plant(params: dict, plant: dict, platform: dict | None = None, kf: dict | None = None) -> dict:
    """params with the plant's parameters (and an FK compensation and bias filter, if given)."""
    p = {k: dict(v) for k, v in params.items()}
    p["platform"] = {**p["platform"], **plant, **(platform or {})}
    if kf is not None:
        p["fuzzy_ekf"] = dict(kf)
    return p


def norm(score) -> float:
    return float(np.linalg.norm(score[0]))


def evaluate(plant: dict, ident: identify.Identification, motion: str, seeds) -> dict:
    """estimator -> (RMS norm °, per-axis RMS °) on one motion and seed pair; ``bias`` the identified bias_kf's
    bias error (°/h) on the moving axes at study.runs.BIAS_TIME."""
    out = {}
    th = chain.run_chain(with_plant(runs.parameters(motion, seeds, "fuzzy_ekf"), plant), runs.STOP)
    out["fk_raw"] = runs.score_of(th, runs.vec(th, "platform.att_fk"))
    out["thesis"] = runs.score_of(th, runs.vec(th, "fuzzy_ekf.att_est"))
    best = runs.parameters(motion, seeds, "bias_kf")
    nom = chain.run_chain(with_plant(best, plant), runs.STOP)
    out["fk_nominal"] = runs.score_of(nom, runs.vec(nom, "platform.att_fk"))
    out["bias_kf_nominal"] = runs.score_of(nom, runs.vec(nom, "fuzzy_ekf.att_est"))
    p_id = with_plant(best, plant, ident.platform(), ident.fuzzy_ekf())
    idr = chain.run_chain(p_id, runs.STOP)
    out["fk_identified"] = runs.score_of(idr, runs.vec(idr, "platform.att_fk"))
    out["bias_kf_identified"] = runs.score_of(idr, runs.vec(idr, "fuzzy_ekf.att_est"))
    peers = {name: runs.score_of(idr, runs.peer_estimate(idr, name)) for name in runs.PEERS}
    out["best_peer"] = min(peers.values(), key=norm)
    est, true = runs.bias_check(idr, p_id)
    out["bias"] = (np.abs(est - true) * RAD_TO_DEG * 3600.0)[MOVING[motion]]
    return out


def run(pairs: int, log=print) -> dict:
    """{variant: {"ident": Identification, motion: [evaluate(...) per pair]}}."""
    results = {}
    for name, plant in VARIANTS.items():
        t0 = time.time()
        try:
            ident = identify.identify(identify.rig_logs(plant, platform_seed=IDENT_PLATFORM_SEED))
        except identify.IdentifyError as e:
            results[name] = {"error": str(e)}
            log(f"{name}: identify failed: {e}")
            continue
        results[name] = {"ident": ident}
        for motion in MOTIONS:
            results[name][motion] = [evaluate(plant, ident, motion, s) for s in runs.EVAL_SEEDS[:pairs]]
        log(f"{name}: {time.time() - t0:.0f} s")
    return results


def report(results: dict, pairs: int) -> str:
    """The robustness section as Markdown."""
    bound = float(np.mean(runs.bias_bound(*bias_parameters()))) * RAD_TO_DEG * 3600.0
    lines = ["# Robustness: the best chain on other platforms, nominal and after `gyroalign identify`", "",
             f"`python -m gyroalign.study.robustness --pairs {pairs}` (gyroalign/study/robustness.py): {pairs} "
             f"evaluation seed pairs (study.runs.EVAL_SEEDS[:{pairs}]) × {', '.join(MOTIONS)}, 60 s, through the "
             "chain; identify on the "
             f"alignment sines (3 × {identify.STOP_TIME:g} s, gyro seed {identify.SEED}, platform seed "
             f"{IDENT_PLATFORM_SEED}). RMS norm over the axes (°), mean over the pairs; the oracle (bias_kf tuned on "
             "each variant's truth) is not run.", ""]
    head = "| platform | motion | " + " | ".join(LABELS[e] for e in ESTIMATORS) + \
        " | identified / FK-identified, worst axis | identified / best peer | bias error at 30 s (°/h), RMS; max |"
    lines += [head, "|" + "---|" * (len(ESTIMATORS) + 5)]
    for name, res in results.items():
        if "error" in res:
            lines.append(f"| {name} | — | identify failed: {res['error']} |")
            continue
        for motion in MOTIONS:
            rows = res[motion]
            mean = {e: np.mean([norm(r[e]) for r in rows]) for e in ESTIMATORS}
            worst = max(float(np.max(r["bias_kf_identified"][0] / r["fk_identified"][0])) for r in rows)
            bias = np.concatenate([r["bias"] for r in rows])
            lines.append(f"| {name} | {motion} | " + " | ".join(f"{mean[e]:.4f}" for e in ESTIMATORS)
                         + f" | {worst:.3f} | {mean['bias_kf_identified'] / mean['best_peer']:.3f} | "
                         f"{np.sqrt(np.mean(bias**2)):.0f}; {bias.max():.0f} |")
    lines += ["", f"σ* (study.runs.bias_bound, the gyro's noise terms): {bound:.1f} °/h; "
              f"1.1 σ* = {1.1 * bound:.1f} °/h.",
              "", "What identify found per platform:", ""]
    for name, res in results.items():
        if "ident" in res:
            lines += [f"**{name}**", "", "```", res["ident"].report(), "```", ""]
    return "\n".join(lines) + "\n"


def bias_parameters():
    """(arw, bias_instability, corr_time, rrw) of the Gyro's defaults: runs.bias_bound's arguments."""
    from gyroalign_components.gyro.core import Gyro

    p = Gyro().p
    return p["arw"], p["bias_instability"], p["bias_corr_time"], p["rrw"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gyroalign.study.robustness", description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=10, help="evaluation seed pairs (default: %(default)s)")
    ap.add_argument("-o", "--output", default=str(paths.results_dir() / "robustness.md"))
    args = ap.parse_args(argv)
    results = run(args.pairs)
    text = report(results, args.pairs)
    atomic_write(Path(args.output), text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
