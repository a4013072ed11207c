"""What the FK's compensations give the estimators: the transmissions' play and quasi-static deflection,
and the plate's quasi-static deflection.

The FK reads the motor side of each actuator; between it and the load are a play of width b_j
(Platform.backlash, 0.3 mm), so the encoders' FK leads the truth by up to b_j/2 in the direction of
motion, and a compliance (transmission_frequency, 3–5.3 Hz), so the load deflects by −q̈/ω² under
acceleration; above the mechanism the plate's structural modes (mode_frequency, 9/5/12 Hz) deflect it by
−Vᵀα/ω². Platform.fk_backlash (the play operator) and fk_compliance (q − ā/ω²) take the first two out of
the joints, fk_mode puts the third on the FK's attitude; the best chain has all three with the platform's
values (experiments.BEST_PLATFORM). Per scenario of gyroalign.study.estimators and seed pair, the best chain as the
study runs it with the FK of the raw encoders, with the play taken out, with the play and the
transmissions' deflection (last round's FK), with all three, with all three set 20 % off (play and
frequencies × 0.8 and × 1.2), and with all three and fk_compliance_cutoff 2.5 Hz instead of 5 (less of
the encoders' quantisation, more lag). Prints per estimator the RMS norm (°, mean over the pairs): FK,
bias_kf with BEST_KF (tuned on the best chain's FK), with last round's tuning.COMPLIANCE_KF (tuned on the
FK without fk_mode, with the rates low-passed), and the filterpy peer with its frozen tuning.

    python benchmarks/fk_compensation.py [--pairs 11,10 21,20 31,30] [--workers 2]
"""
from __future__ import annotations

import numpy as np

from gyroalign import experiments
from gyroalign.cosim import chain
from gyroalign.study import runs, tuning

BEST = experiments.BEST_PLATFORM
FKS = {"raw encoders": tuning.RAW_FK, "play out": tuning.PLAY_FK, "play and transmissions out": tuning.COMPLIANCE_FK,
       "all three": BEST, **{f"all three × {k}": {n: [k * x for x in v] for n, v in BEST.items()} for k in (0.8, 1.2)},
       "all three, cut-off 2.5 Hz": {**BEST, "fk_compliance_cutoff": 2.5}}
ESTIMATORS = ("FK", "bias_kf (BEST_KF)", "bias_kf (COMPLIANCE_KF)", "filterpy KF")


def norms(record) -> list[float]:
    """RMS norms (°) of FK, bias_kf with BEST_KF and with COMPLIANCE_KF, and the filterpy peer on one record."""
    def rms(att):
        return runs.score_of(record, att)[0]

    return [float(np.linalg.norm(v)) for v in (
        rms(runs.vec(record, "platform.att_fk")), rms(runs.vec(record, "fuzzy_ekf.att_est")),
        tuning.rerun_rms(record, tuning.COMPLIANCE_KF), rms(runs.peer_estimate(record, "filterpy_kf")))]


def task(args) -> tuple:
    scenario, pair = args
    p = runs.parameters(scenario, pair, "bias_kf")
    out = []
    for fk in FKS.values():
        p["platform"] = {"seed": pair[1], **fk}
        out.append(norms(chain.run_chain(p, runs.STOP)))
    return scenario, out


def main(argv=None) -> int:
    pairs, res, wall = tuning.on_tuning_pairs(task, __doc__.splitlines()[0], argv)
    print(f"seed pairs {pairs}; RMS norm (°), mean over the pairs, per FK")
    for j, est in enumerate(ESTIMATORS):
        print(f"\n{est}\n\n| scenario | " + " | ".join(FKS) + " |\n|---|" + "---:|" * len(FKS))
        for scenario in runs.SCENARIOS:
            m = np.mean([r for s, r in res if s == scenario], axis=0)[:, j]
            print(f"| {scenario} | " + " | ".join(f"{v:.4f}" for v in m) + " |")
    print(f"\n{wall:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
