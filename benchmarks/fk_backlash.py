"""How much of the FK's error is the transmissions' backlash, and what taking it out gives.

The FK reads the motor side of each actuator; between it and the load is a play of width b_j
(Platform.backlash, 0.3 mm), so the load lags the encoders by up to b_j/2 in the direction of motion:
the motor-side FK leads the truth, by more the slower the motion. Platform.fk_backlash makes the FK
read the play operator of that width on the encoder values instead (backlash compensation). Per
scenario of gyroalign.study and seed pair: the best chain as the study runs it, and the same chain
with fk_backlash = backlash (the transmissions' compliance and the structural mode are left in).
Prints the RMS norm (°, mean over the pairs) of FK, of bias_kf with BEST_KF and with BEST_KF but
fk_delay = 0 (the FK's lead the delay models is the play's), and of the filterpy peer with its frozen
tuning, without and with the compensation. Nothing is retuned for it.

    python benchmarks/fk_backlash.py [--pairs 11,10 21,20 31,30] [--workers 2]
"""
from __future__ import annotations

import numpy as np

from gyroalign import chain, experiments, peers, scoring, study, system


def norms(record) -> list[float]:
    """RMS norms (°) of FK, bias_kf (the chain's estimator, BEST_KF), bias_kf without fk_delay and the
    filterpy peer on one record."""
    u, z, k0 = study.vec(record, "compensator.rate_comp"), study.vec(record, "platform.att_fk"), \
        scoring.start_index(record)
    peer = peers.PEERS["filterpy_kf"](u, z, study.DT, k0, **peers.TUNED["filterpy_kf"])
    rms = (study.score_of(record, z)[0], study.score_of(record, study.vec(record, "fuzzy_ekf.att_est"))[0],
           study.rerun_rms(record, {**experiments.BEST_KF, "fk_delay": [0.0] * 3}), study.score_of(record, peer)[0])
    return [float(np.linalg.norm(v)) for v in rms]


def task(args) -> tuple:
    scenario, pair = args
    p = study.parameters(scenario, pair, "bias_kf")
    plain = chain.run_chain(p, study.STOP)
    p["platform"]["fk_backlash"] = list(system.port("platform", "backlash").start)
    return scenario, norms(plain), norms(chain.run_chain(p, study.STOP))


def main(argv=None) -> int:
    pairs, res, wall = study.on_tuning_pairs(task, __doc__.splitlines()[0], argv)
    print(f"seed pairs {pairs}; RMS norm (°), mean over the pairs: encoders' FK -> backlash-compensated FK\n")
    print("| scenario | FK | bias_kf (BEST_KF) | bias_kf, fk_delay 0 | filterpy KF |")
    print("|---|---:|---:|---:|---:|")
    for scenario in study.SCENARIOS:
        plain = np.mean([a for s, a, _ in res if s == scenario], axis=0)
        comp = np.mean([b for s, _, b in res if s == scenario], axis=0)
        print(f"| {scenario} | " + " | ".join(f"{a:.4f} -> {b:.4f}" for a, b in zip(plain, comp)) + " |")
    print(f"\n{wall:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
