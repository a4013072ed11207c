"""How much of the FK's attitude error a model of the motion could remove: per scenario and axis, the
share of the variance of e = att_fk − att_true explained by a least-squares fit on the motion.

Three sets of regressors, each with lags 0, 0.03, …, 0.27 s and a constant:
- FK: what the estimator has of the pose: the FK's translational velocity and acceleration (pos_fk)
  and its attitude rate (att_fk);
- FK + gyro: the same and the compensated gyro rate (rate_comp) and its derivative;
- command: the same from the motion profile's command (pos_cmd, att_cmd), which the estimator does not
  get: what a model of the platform's response to its command could explain.
Differences are backward (causal). First fitted and scored on the same run (an optimistic share), from
the rise of ``running`` + 5 s; then the FK + gyro fit out of sample: fitted on the other tuning pairs'
runs of every scenario at once, scored on this one, as RMS(e − ê)/RMS(e) per axis, beside bias_kf's
RMS/RMS_FK on the same run. Tuning seed pairs of gyroalign.study.estimators only (never its evaluation pairs):
BEST_KF was tuned on them too, so its column is in sample for its tuning; the sines and the profile are
the same motion on every pair (only multisine's phases change), so "out of sample" is new seeds, not new
motions.

    python benchmarks/fk_error_regression.py [--scenarios pitch_sin heave_sin multisine profile]
"""
from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from gyroalign import experiments, scoring
from gyroalign.study import runs, tuning

LAGS = range(0, 30, 3)  # steps


def backward(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(x_k − x_k−1) / (t_k − t_k−1), causal; 0 at k = 0."""
    return np.vstack([np.zeros((1, x.shape[1])), np.diff(x, axis=0) / np.diff(t)[:, None]])


def design(t: np.ndarray, pos: np.ndarray, att: np.ndarray, rate: np.ndarray | None = None) -> np.ndarray:
    """[1, lagged v, a, ȧ (and ω, ω̇)]: the motion's regressors, one row per step."""
    v = backward(pos, t)
    cols = [v, backward(v, t), backward(att, t)]
    if rate is not None:
        cols += [rate, backward(rate, t)]
    return np.column_stack([np.ones(len(t))] + [np.roll(c, lag, axis=0) for lag in LAGS for c in cols])


SETS = ("FK", "FK + gyro", "command")


def explained(args) -> tuple:
    """(scenario, pair, {set: share explained per axis}, (FK + gyro design, e), bias_kf RMS / FK RMS)."""
    scenario, pair = args
    r = tuning.chain_base(scenario, pair)
    t, k0 = r["time"], scoring.start_index(r) + int(round(runs.SKIP / runs.DT))
    e = (runs.vec(r, "platform.att_fk") - runs.vec(r, "platform.att_true"))[k0:]
    fk = (runs.vec(r, "platform.pos_fk"), runs.vec(r, "platform.att_fk"))
    designs = (design(t, *fk), design(t, *fk, runs.vec(r, "compensator.rate_comp")),
               design(t, runs.vec(r, "motion_profile.pos_cmd"), runs.vec(r, "motion_profile.att_cmd")))
    out = {}
    for name, X in zip(SETS, designs):
        X = X[k0:]
        res = e - X @ np.linalg.lstsq(X, e, rcond=None)[0]
        out[name] = 1.0 - res.var(axis=0) / e.var(axis=0)
    kf = tuning.rerun_rms(r, experiments.BEST_KF) / runs.score_of(r, runs.vec(r, "platform.att_fk"))[0]
    return scenario, pair, out, (designs[1][k0:], e), kf


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["pitch_sin", "heave_sin", "multisine", "profile"],
                    choices=list(runs.SCENARIOS))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    with ProcessPoolExecutor(args.workers) as pool:
        res = list(pool.map(explained, [(s, p) for s in args.scenarios for p in runs.TUNE_SEEDS]))
    print(f"share of var(att_fk − att_true) explained (roll, pitch, yaw), tuning pairs {runs.TUNE_SEEDS}\n")
    print("| scenario | pair | " + " | ".join(SETS) + " |\n|---|---|" + "---|" * len(SETS))
    for s, p, out, _, _ in res:
        print(f"| {s} | {p} | " + " | ".join(" / ".join(f"{x:.0%}" for x in out[k]) for k in SETS) + " |")
    print("\nout of sample (FK + gyro, fitted on the other pairs' runs of every scenario): RMS(e − ê) / RMS(e) "
          "against bias_kf's RMS / RMS_FK, roll / pitch / yaw\n")
    print("| scenario | pair | FK + gyro fit | bias_kf |\n|---|---|---|---|")
    for s, p, _, (X, e), kf in res:
        train = [d for s2, p2, _, d, _ in res if p2 != p]
        w = np.linalg.lstsq(np.vstack([d[0] for d in train]), np.vstack([d[1] for d in train]), rcond=None)[0]
        ratio = np.sqrt(np.mean((e - X @ w) ** 2, axis=0) / np.mean(e**2, axis=0))
        print(f"| {s} | {p} | " + " / ".join(f"{x:.2f}" for x in ratio) + " | "
              + " / ".join(f"{x:.2f}" for x in kf) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
