"""The estimator study: every shipped estimator, FK, the gyro-only stages and the peers
on nine motions, over seed pairs, through the FMU co-simulation; writes results/estimators.md and
results/estimators.png.

    python -m gyroalign.study                 # the study: 20 evaluation seed pairs per scenario
    python -m gyroalign.study --tune          # re-derive the frozen tunings on the tuning seed pairs
    python -m gyroalign.study --ablation      # the steps from earlier rounds' best chains, tuning seed pairs

Procedure:
- Tuning (``--tune``, chain, TUNE_SEEDS only): each frozen estimator's noise parameters per axis by
  coordinate search on a log grid, cost per axis Σ over the cases of RMS/‖RMS_0‖, RMS_0 bias_kf's with the
  values frozen before (so a repeated ``--tune`` also moves its own weights), bias_kf's R at rest and its
  bias prior measured instead (fk_rest_error, bias_prior); the printed values are frozen in experiments.BEST_KF,
  ADAPTIVE_KF and peers.TUNED. The evaluation seeds never enter.
- Oracle: the fixed-Q/R bias filter (bias_kf, no shaping state) searched the same way per scenario
  against the truth, on the first ORACLE_SEEDS evaluation pairs through the chain (a bound, so it
  may see the evaluation truth), then co-simulated on every evaluation pair like the others.
- Evaluation: per scenario and EVAL_SEEDS pair, two co-simulations (``COSIM``): the static-
  compensation chain with bias_kf and the thesis's dynamically compensated chain with its fuzzy EKF.
  The other estimator settings (``RESTEP``: adaptive_bias_kf, the oracle, the fixed and ratio
  weightings) re-step the estimator's core, which equals its FMU bit for bit (``gyroalign validate``),
  on the co-simulated signals of the same run (chain.rerun); FK, the gyro-only stages and the peers
  are computed on those signals too. Score: gyroalign/scoring.py from the rise
  of ``running`` + SKIP s; per axis the mean RMS and max over seeds with a 95 % t interval.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from gyroalign.files import atomic_write
from gyroalign.study.evaluation import collect, evaluate
from gyroalign.study.report import figure, report
from gyroalign.study.runs import EVAL_SEEDS, RESULTS, SCENARIOS, WORK
from gyroalign.study.tuning import ablation, tune


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gyroalign study", description=__doc__.splitlines()[0])
    ap.add_argument("--tune", action="store_true", help="print the frozen tunings from the tuning seed pairs")
    ap.add_argument("--tune-lines", action="store_true", help="print bias_kf's ringing lines' gains searched "
                    "on the tuning seed pairs, the rest as frozen")
    ap.add_argument("--ablation", action="store_true", help="print the steps from earlier rounds' best chains to "
                    "this one on the tuning seed pairs")
    ap.add_argument("--pairs", type=int, default=len(EVAL_SEEDS), help="how many of the evaluation seed pairs "
                    "(default: all %(default)s)")
    ap.add_argument("--scenarios", nargs="+", choices=list(SCENARIOS), default=list(SCENARIOS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--report-only", action="store_true", help="write the report from the cached runs")
    ap.add_argument("--reuse-build", action="store_true", help="use the FMUs already built in build/study")
    ap.add_argument("--reverse", action="store_true", help="run the seed pairs last first (a second process "
                    "sharing the cache)")
    ap.add_argument("--output", "-o", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    if args.ablation:
        print(ablation(args.workers))
        return 0
    if args.tune or args.tune_lines:
        tuned = tune(args.workers, lines_only=args.tune_lines)
        WORK.mkdir(parents=True, exist_ok=True)
        atomic_write(WORK / ("tuned_lines.json" if args.tune_lines else "tuned.json"), json.dumps(tuned, indent=1))
        return 0
    t0 = time.perf_counter()
    seeds, scenarios = EVAL_SEEDS[:args.pairs], tuple(args.scenarios)
    if args.report_only:
        try:
            raw = collect(seeds, scenarios)
        except FileNotFoundError as e:
            print(e, file=sys.stderr)
            return 2
    else:
        try:
            raw = evaluate(seeds, scenarios, args.workers, log=lambda m: print(m, file=sys.stderr, flush=True),
                           order=seeds[::-1] if args.reverse else None, rebuild=not args.reuse_build)
        except RuntimeError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    raw["wall"] = time.perf_counter() - t0
    args.output.mkdir(parents=True, exist_ok=True)
    atomic_write(args.output / "estimators.md", report(raw))
    atomic_write(args.output / "estimators.png", figure(raw))
    print(f"wrote {args.output / 'estimators.md'} and estimators.png: {len(raw['seeds'])} seed pairs")
    return 0
