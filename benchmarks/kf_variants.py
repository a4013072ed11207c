"""BEST_KF against parameter variants of the bias filter, on seed pairs the study never evaluates on.

Per scenario of gyroalign.study.estimators and seed pair: one run of the best chain (the monolithic chain, as the
study's tuning uses it), the estimator's core re-stepped with experiments.BEST_KF and with each variant
(BEST_KF with some parameters changed). Prints per scenario the RMS norm (°, mean over the pairs) and
the worst axis's RMS / FK's RMS over the pairs, and the tuning's cost, Σ over the cases and axes of
RMS/‖RMS of BEST_KF‖ (``tuning.tune`` weighs each case so, from its start).
A variant that wins here is a candidate for the next ``gyroalign study --tune``, not a tuning.

    python benchmarks/kf_variants.py [--pairs 11,10 21,20 31,30] [--workers 2]
"""
from __future__ import annotations

import math

import numpy as np

from gyroalign import experiments
from gyroalign.study import runs, tuning

DEG = math.pi / 180.0
VARIANTS = {
    "BEST_KF": {},
    "last round's, tuned on the FK without fk_mode and the low-passed rates (tuning.COMPLIANCE_KF, no shaping state)":
        {**tuning.COMPLIANCE_KF, "fk_colour_frequency": [0.0] * 3, **tuning.NO_LINES},
    "no shaping state (fk_colour_frequency 0)": {"fk_colour_frequency": [0.0] * 3},
    "one resonator (the BEST_KF of two rounds ago, tuning.SHAPED_KF)": tuning.SHAPED_KF,
    "no ringing lines (the last round's BEST_KF, tuning.SERIES_KF)": tuning.SERIES_KF,
    "ringing lines' gains × 2": experiments.ring_lines([2 * g for g in experiments.ring_gains(experiments.BEST_KF)]),
    "ringing lines on every axis (each at the largest tuned gain)":
        experiments.ring_lines([max(experiments.ring_gains(experiments.BEST_KF))] * 3),
    "ringing lines twice as wide (damping 0.04)": {"fk_ring_damping": [[0.04] * 3] * 3},
    "one resonator, BEST_KF's widths (fk_colour_order 1)": {"fk_colour_order": 1},
    "shaping state at 4.5 Hz": {"fk_colour_frequency": [4.5] * 3},
    "shaping state twice as wide (fk_colour_damping × 2)":
        {"fk_colour_damping": [2 * v for v in experiments.BEST_KF["fk_colour_damping"]]},
    "fk_colour × 2": {"fk_colour": [2 * v for v in experiments.BEST_KF["fk_colour"]]},
    "fk_error × 2": {"fk_error": [2 * v for v in experiments.BEST_KF["fk_error"]]},
    "fk_error × 0.5 (below the tuning's grid)": {"fk_error": [0.5 * v for v in experiments.BEST_KF["fk_error"]]},
    "shaping state at 8 Hz": {"fk_colour_frequency": [8.0] * 3},
    "scale_error 0.01": {"scale_error": [0.01] * 3},
    "bias_instability 10/10/50 °/h": {"bias_instability": [x * DEG / 3600 for x in (10, 10, 50)]},
    "bias_sigma0 50 °/h (the default)": {"bias_sigma0": [50 * DEG / 3600] * 3},
}


def task(args) -> tuple:
    scenario, pair = args
    base = tuning.chain_base(scenario, pair)
    fk = runs.score_of(base, runs.vec(base, "platform.att_fk"))[0]
    return scenario, fk, {k: tuning.rerun_rms(base, {**experiments.BEST_KF, **v}) for k, v in VARIANTS.items()}


def main(argv=None) -> int:
    pairs, res, wall = tuning.on_tuning_pairs(task, __doc__.splitlines()[0], argv)
    print(f"seed pairs {pairs}; RMS norm (°), mean over the pairs (worst axis RMS / FK's over the pairs)\n")
    print("| variant | " + " | ".join(runs.SCENARIOS) + " | cost |")
    print("|---|" + "---:|" * (len(runs.SCENARIOS) + 1))
    for k in VARIANTS:
        cells, cost = [], 0.0
        for scenario in runs.SCENARIOS:
            rows = [(fk, rms[k], rms["BEST_KF"]) for s, fk, rms in res if s == scenario]
            cells.append(f"{np.mean([np.linalg.norm(r) for _, r, _ in rows]):.4f} "
                         f"({max(float(np.max(r / fk)) for fk, r, _ in rows):.4f})")
            cost += sum(float(np.sum(r) / np.linalg.norm(r0)) for _, r, r0 in rows)
        print(f"| {k} | " + " | ".join(cells) + f" | {cost:.3f} |")
    print(f"\n{wall:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
