"""The robustness study: the best chain on platforms other than the one it was tuned on, with the
nominal tuning, after ``identify`` on that platform's own runs, and tuned on the platform's truth.

Per platform variant (VARIANTS: the plant's Platform parameters), ``identify`` runs on the alignment sines
with its own seeds (identify.SEED, platform seed IDENT_PLATFORM_SEED: none of the evaluation's); then per
motion and evaluation seed pair (the study's EVAL_SEEDS, the first ``pairs``) through the chain (the FMUs'
cores, bit for bit): the raw encoders' FK; the thesis's chain (its FK of the raw encoders, dynamic
compensation, the fuzzy EKF); the best chain with the nominal FK compensation and BEST_KF (``nominal``);
the best chain with what identify gave (``identified``: its FK and bias_kf) and the FK alone of each; the
best peer on the identified chain's signals; the oracle (``oracle_kf``). RMS norm over the axes (°) from 5 s
after the rise, as runs.score_of; the bias error at 30 s on the moving axes against study.runs.bias_bound.

    python -m gyroalign.study.robustness [--pairs N] [--variants NAME ...] [-o results/robustness.md]

Every identification, oracle search and evaluation is kept in build/robustness/ (a rerun takes them; ``--fresh``
recomputes); the pairs run round by round over the variants and the report is rewritten after each round, so a
run stopped part way leaves every variant with the pairs it finished, labelled.
"""
from __future__ import annotations

import argparse
import itertools
import math
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from gyroalign import experiments, identify, paths
from gyroalign.cosim import chain
from gyroalign.files import atomic_write
from gyroalign.scoring import RAD_TO_DEG
from gyroalign.study import runs

DEG = math.pi / 180.0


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
              "best_peer", "oracle_kf")
LABELS = {"fk_raw": "FK of the raw encoders", "thesis": "the thesis's chain (fuzzy EKF)",
          "fk_nominal": "FK, nominal compensation", "bias_kf_nominal": "bias_kf, nominal (BEST_KF)",
          "fk_identified": "FK, identified compensation", "bias_kf_identified": "bias_kf after identify",
          "best_peer": "best peer (on the identified chain)", "oracle_kf": "oracle (bias_kf on the truth)"}
COLOUR_SCALES = (0.0, 0.5, 1.0, 2.0)  # the oracle's search: BEST_KF's shaping-state SD × each
FK_ERRORS = (0.001 * DEG, 0.003 * DEG, 0.01 * DEG, 0.03 * DEG)  # and its white FK error (rad)
CACHE = paths.build_dir() / "robustness"


def with_plant(params: dict, plant: dict, platform: dict | None = None, kf: dict | None = None) -> dict:
    """params with the plant's parameters (and an FK compensation and bias filter, if given)."""
    p = {k: dict(v) for k, v in params.items()}
    p["platform"] = {**p["platform"], **plant, **(platform or {})}
    if kf is not None:
        p["fuzzy_ekf"] = dict(kf)
    return p


def norm(score) -> float:
    return float(np.linalg.norm(score[0]))


def true_compensation(plant: dict) -> dict:
    """The FK compensations at the plant's own play, transmission and mode frequencies."""
    m = identify.design_mechanism(plant)
    return {"fk_backlash": m.play.tolist(), "fk_compliance": m.frequency.tolist(),
            "fk_mode": m.mode_frequency.tolist()}


def oracle_base(plant: dict) -> dict:
    """BEST_KF moved to the plant's truth: the gyro's own noise terms, the ringing lines at slider s1's true
    frequency and damping, the shaping state's frequency × the plant's mean transmission-frequency ratio to
    the tuned platform's (within identify's F_MIN–F_MAX)."""
    from gyroalign_components.gyro.core import Gyro

    m, g = identify.design_mechanism(plant), Gyro().p
    ratio = float(np.mean(m.frequency / np.asarray(identify.TUNED["transmission_frequency"])))
    kf = experiments.BEST_KF
    lines = experiments.ring_lines(experiments.ring_gains(kf))
    j = experiments.SLIDER
    lines["fk_ring_frequency"] = [[float(m.frequency[j]) if f > 0 else 0.0 for f in row]
                                  for row in lines["fk_ring_frequency"]]
    lines["fk_ring_damping"] = [[float(m.damping[j])] * 3] * 3
    freq = np.clip(np.asarray(kf["fk_colour_frequency"]) * ratio, identify.F_MIN, identify.F_MAX)
    return {**kf, **lines, "arw": list(g["arw"]), "bias_instability": list(g["bias_instability"]),
            "bias_corr_time": list(g["bias_corr_time"]), "rrw": list(g["rrw"]), "fk_colour_frequency": freq.tolist()}


def oracle(plant: dict, motion: str, seeds) -> tuple[dict, list]:
    """The oracle's bias filter for one motion: oracle_base with the shaping SD × COLOUR_SCALES and fk_error
    in FK_ERRORS, the least RMS norm on the seed pair ``seeds`` (the true FK compensation's chain run, the
    fuzzy EKF re-stepped per candidate). (its parameters, [(colour scale, fk_error °, norm °)])."""
    base = oracle_base(plant)
    p = with_plant(runs.parameters(motion, seeds, "bias_kf"), plant, true_compensation(plant), base)
    rec = chain.run_chain(p, runs.STOP)
    tried = []
    for c, e in itertools.product(COLOUR_SCALES, FK_ERRORS):
        kf = {**base, "fk_colour": [c * v for v in base["fk_colour"]], "fk_error": [e] * 3}
        r = chain.rerun(rec, {**p, "fuzzy_ekf": kf}, ("fuzzy_ekf",))
        tried.append((kf, c, e / DEG, norm(runs.score_of(r, runs.vec(r, "fuzzy_ekf.att_est")))))
    best = min(tried, key=lambda t: t[3])
    return best[0], [t[1:] for t in tried]


def evaluate(plant: dict, ident: identify.Identification, oracle_kf: dict, motion: str, seeds) -> dict:
    """estimator -> (RMS, max, SD per axis, °) on one motion and seed pair; ``bias`` the identified bias_kf's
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
    orc = chain.run_chain(with_plant(best, plant, true_compensation(plant), oracle_kf), runs.STOP)
    out["oracle_kf"] = runs.score_of(orc, runs.vec(orc, "fuzzy_ekf.att_est"))
    est, true = runs.bias_check(idr, p_id)
    out["bias"] = (np.abs(est - true) * RAD_TO_DEG * 3600.0)[MOVING[motion]]
    return out


def _cached(path: Path, fresh: bool, compute, *args):
    """(value, seconds) kept at path, else compute(*args) timed and kept there."""
    if path.exists() and not fresh:
        return pickle.loads(path.read_bytes())
    t0 = time.time()
    value = compute(*args)
    out = (value, time.time() - t0)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, pickle.dumps(out))
    return out


def _identify(plant: dict):
    try:
        return identify.identify(identify.rig_logs(plant, platform_seed=IDENT_PLATFORM_SEED))
    except identify.IdentifyError as e:
        return str(e)


def run(pairs: int, variants, fresh: bool = False, output: Path | None = None, log=print) -> dict:
    """Every variant's identification, then round by round over the pairs every variant and motion (the
    oracle's search before its first pair), each result kept in CACHE (a rerun takes them; ``fresh``
    recomputes) and the report rewritten to ``output`` after each round: a run stopped part way leaves the
    pairs it finished. {variant: {"ident", "oracle": {motion: search}, motion: [evaluate(...)], "time": s}}."""
    results, where = {}, {n: CACHE / n.replace(" ", "_").replace(",", "") for n in variants}
    for name in variants:
        ident, t = _cached(where[name] / "ident.pickle", fresh, _identify, VARIANTS[name])
        results[name] = ({"error": ident} if isinstance(ident, str) else
                         {"ident": ident, "oracle": {}, **{m: [] for m in MOTIONS}}) | {"time": t}
        log(f"{name}: identify {t:.0f} s", flush=True)
    kfs = {}
    for i in range(pairs):
        for name in variants:
            res, plant = results[name], VARIANTS[name]
            if "error" in res:
                continue
            for motion in MOTIONS:
                if motion not in kfs.get(name, {}):
                    (kf, tried), t = _cached(where[name] / f"oracle_{motion}.pickle", fresh, oracle, plant,
                                             motion, runs.EVAL_SEEDS[0])
                    kfs.setdefault(name, {})[motion] = kf
                    res["oracle"][motion], res["time"] = tried, res["time"] + t
                out, t = _cached(where[name] / f"{motion}_{i}.pickle", fresh, evaluate, plant, res["ident"],
                                 kfs[name][motion], motion, runs.EVAL_SEEDS[i])
                res[motion].append(out)
                res["time"] += t
        log(f"pair {i + 1} of {pairs} done", flush=True)
        if output is not None:
            atomic_write(output, report(results, pairs))
    return results


def _ms(values, digits: int = 3) -> str:
    """mean ± SD over the pairs."""
    return f"{np.mean(values):.{digits}f} ± {np.std(values, ddof=1) if len(values) > 1 else 0.0:.{digits}f}"


def report(results: dict, pairs: int) -> str:
    """The robustness section as Markdown: the table, the targets met or not, what identify found."""
    bound = float(np.mean(runs.bias_bound(*bias_parameters()))) * RAD_TO_DEG * 3600.0
    results = {n: r if "error" in r else {**r, **{m: r[m][:min(len(r[k]) for k in MOTIONS)] for m in MOTIONS}}
               for n, r in results.items()}  # the pairs every motion has
    done = [n for n in VARIANTS if n in results]
    wall = sum(r["time"] for r in results.values())
    short = {n: len(results[n][MOTIONS[-1]]) for n in done if len(results[n].get(MOTIONS[-1], ())) < pairs
             and "error" not in results[n]}
    missing = [n for n in VARIANTS if n not in results]
    lines = ["# Robustness: the best chain on other platforms, nominal, after `gyroalign identify`, and its oracle",
             "",
             f"`python -m gyroalign.study.robustness --pairs {pairs}` (gyroalign/study/robustness.py), "
             f"{wall / 60:.0f} min of wall time for what is reported here (1 process): {pairs} evaluation seed pairs "
             f"(study.runs.EVAL_SEEDS[:{pairs}]) × {', '.join(MOTIONS)}, 60 s each, through the chain; identify "
             f"on the alignment sines (3 × {identify.STOP_TIME:g} s, gyro seed {identify.SEED}, platform seed "
             f"{IDENT_PLATFORM_SEED}: none of the evaluation's).", ""]
    if missing or short:
        lines += ["**Partial result:** " + "; ".join([f"not run: {', '.join(missing)}"] * bool(missing) + [
            f"{n}: {k} of the {pairs} pairs" for n, k in short.items()]) + ". The run was stopped for time; the same "
            "command goes on from what it kept in build/robustness/.", ""]
    lines += ["The oracle: the FK compensations at the plant's own play, transmission and mode frequencies, and "
              "bias_kf = BEST_KF with the gyro's own noise terms, the ringing lines at slider s1's true frequency "
              "and damping, the shaping state's frequency × the plant's mean transmission-frequency ratio, then "
              f"a grid of the shaping SD × {COLOUR_SCALES} and fk_error ∈ "
              f"{tuple(round(e / DEG, 4) for e in FK_ERRORS)}° (16 points) per motion, least RMS norm on the first "
              "evaluation pair (which it is then also scored on, as the main study's oracle); not a full `--tune`.",
              "", "RMS norm over the axes (°), mean ± SD over the pairs:", "",
              "| platform | motion | " + " | ".join(LABELS[e] for e in ESTIMATORS) + " |",
              "|---|---|" + "---:|" * len(ESTIMATORS)]
    for name in done:
        res = results[name]
        if "error" in res:
            lines.append(f"| {name} | — | identify failed: {res['error']} |" + " |" * (len(ESTIMATORS) - 1))
            continue
        for motion in MOTIONS if res[MOTIONS[-1]] else ():
            lines.append(f"| {name} | {motion} | " + " | ".join(
                _ms([norm(r[e]) for r in res[motion]], 4) for e in ESTIMATORS) + " |")
    lines += ["", "bias_kf after identify against the others (ratios of RMS norms per pair, mean ± SD; worst (pair, "
              "axis) against the FK it filters; bias error at 30 s on the moving axes, RMS and largest over the "
              "pairs):", "",
              "| platform | motion | worse than FK (pair, axis) | worst axis / FK | / best peer | / oracle | "
              "/ thesis | / nominal bias_kf | bias error (°/h) RMS; max |", "|---|---|" + "---:|" * 7]
    targets = {"fk": [], "peer": [], "oracle": [], "bias": [], "thesis": []}
    for name in done:
        res = results[name]
        if "error" in res:
            continue
        for motion in MOTIONS if res[MOTIONS[-1]] else ():
            rows = res[motion]
            ax = np.array([r["bias_kf_identified"][0] / r["fk_identified"][0] for r in rows])
            worse = int(np.sum(ax > 1.0 + runs.EQUAL))

            def ratio(other, rows=rows):
                return [norm(r["bias_kf_identified"]) / norm(r[other]) for r in rows]
            bias = np.concatenate([r["bias"] for r in rows])
            brms = float(np.sqrt(np.mean(bias**2)))
            lines.append(f"| {name} | {motion} | {worse}/{ax.size} | {ax.max():.3f} | {_ms(ratio('best_peer'))} | "
                         f"{_ms(ratio('oracle_kf'))} | {_ms(ratio('thesis'))} | {_ms(ratio('bias_kf_nominal'))} | "
                         f"{brms:.0f}; {bias.max():.0f} |")
            targets["fk"].append((f"{name} / {motion}", float(ax.max())))
            targets["peer"].append((f"{name} / {motion}", float(np.mean(ratio("best_peer")))))
            targets["oracle"].append((f"{name} / {motion}", float(np.mean(ratio("oracle_kf")))))
            targets["thesis"].append((f"{name} / {motion}", float(np.mean(ratio("thesis")))))
            targets["bias"].append((f"{name} / {motion}", brms))
    lines += ["", f"σ* (study.runs.bias_bound, the gyro's noise terms): {bound:.1f} °/h; "
              f"1.1 σ* = {1.1 * bound:.1f} °/h.",
              "", "## Targets (on the variants run)", ""]
    lines += _targets(targets, bound)
    lines += ["", "## What identify found per platform", ""]
    for name in done:
        res = results[name]
        if "ident" in res:
            lines += [f"**{name}** ({res['time']:.0f} s with its evaluation)", "", "```", res["ident"].report(), "```",
                      "", "Oracle search (shaping scale, fk_error °, RMS norm ° on the first pair), best per motion: "
                      + "; ".join(f"{m}: {min(t, key=lambda x: x[2])[0]:g}, {min(t, key=lambda x: x[2])[1]:g}°"
                                  for m, t in res["oracle"].items()), ""]
    return "\n".join(lines) + "\n"


def _targets(t: dict, bound: float) -> list[str]:
    """The issue's targets, met or not, with the numbers: t[key] = [(case, value)]."""
    out = []
    for key, what, limit, fmt in (("fk", "Never worse than FK on any axis of any seed (worst axis / FK)",
                                   1.0 + runs.EQUAL, ".5f"),
                                  ("peer", "≤ 0.9× the best peer on every motion's mean", 0.9, ".3f"),
                                  ("oracle", "Within 10 % of the variant's oracle", 1.1, ".3f"),
                                  ("bias", f"Bias error RMS ≤ 1.1 σ* ({1.1 * bound:.1f} °/h) at 30 s", 1.1 * bound,
                                   ".0f"),
                                  ("thesis", "At least as good as the thesis's chain", 1.0, ".3f")):
        over = [(c, v) for c, v in t[key] if v > limit]
        out.append(f"- {what}: " + (f"**not met**: {'; '.join(f'{c} {v:{fmt}}' for c, v in over)}" if over else
                                    f"**met** (largest {max(v for _, v in t[key]):{fmt}})"))
    return out


def bias_parameters():
    """(arw, bias_instability, corr_time, rrw) of the Gyro's defaults: runs.bias_bound's arguments."""
    from gyroalign_components.gyro.core import Gyro

    p = Gyro().p
    return p["arw"], p["bias_instability"], p["bias_corr_time"], p["rrw"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gyroalign.study.robustness", description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=10, help="evaluation seed pairs (default: %(default)s)")
    ap.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS), metavar="NAME",
                    help="platform variants (default: all: %(choices)s)")
    ap.add_argument("--fresh", action="store_true", help="recompute what build/robustness/ keeps")
    ap.add_argument("-o", "--output", type=Path, default=paths.results_dir() / "robustness.md")
    args = ap.parse_args(argv)
    if not 1 <= args.pairs <= len(runs.EVAL_SEEDS):
        ap.error(f"--pairs {args.pairs}: must be 1–{len(runs.EVAL_SEEDS)}")
    results = run(args.pairs, args.variants, args.fresh, args.output)
    print(report(results, args.pairs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
