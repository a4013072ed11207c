"""Where in frequency the attitude errors are: the FK's, bias_kf's (with and without its lines), filterpy's, per band.

Per scenario of gyroalign.study.estimators and seed pair, one run of the best chain (as the study's tuning runs it);
the error against the truth from the rise of ``running`` + 5 s (its mean taken out), its periodogram
summed over bands: the RMS per band, norm over the three axes (°), mean over the pairs. The bands add in
quadrature to the SD. This is what the resonant shaping state of bias_kf models: after the FK's
compensations its error lives in the transmissions' and the plate's ringing (3–12 Hz), which the gyro
sees and a white R cannot single out.

    python benchmarks/error_bands.py [--pairs 11,10 21,20 31,30] [--workers 2]
"""
from __future__ import annotations

import numpy as np

from gyroalign import scoring
from gyroalign.cosim import chain
from gyroalign.study import runs, tuning
from gyroalign_components.common.rotation import wrap_angle

BANDS = (0.0, 0.2, 0.5, 1.0, 2.0, 3.0, 6.0, 12.0, 50.0)  # Hz
ESTIMATORS = ("FK", "bias_kf (BEST_KF)", "bias_kf without the ringing lines (tuning.SERIES_KF, last round's BEST_KF)",
              "filterpy KF")


def band_rms(r, est: np.ndarray) -> np.ndarray:
    """(band, axis) RMS (°) of est − truth of record r over BANDS (periodogram of the mean-free error)."""
    keep = runs.window(r)
    e = wrap_angle(est[keep] - runs.vec(r, scoring.TRUTH)[keep]) / runs.DEG
    e = e - e.mean(axis=0)
    f = np.fft.rfftfreq(len(e), runs.DT)
    p = 2.0 * np.abs(np.fft.rfft(e, axis=0)) ** 2 / len(e) ** 2  # one-sided: Σ p = SD² (the Nyquist bin once)
    if len(e) % 2 == 0:
        p[-1] /= 2.0
    return np.array([np.sqrt(p[(f > lo) & (f <= hi)].sum(axis=0)) for lo, hi in zip(BANDS[:-1], BANDS[1:])])


def task(args) -> tuple:
    scenario, pair = args
    r = tuning.chain_base(scenario, pair)
    series = chain.rerun(r, {"fuzzy_ekf": tuning.SERIES_KF}, ("fuzzy_ekf",))
    ests = (runs.vec(r, "platform.att_fk"), runs.vec(r, "fuzzy_ekf.att_est"), runs.vec(series, "fuzzy_ekf.att_est"),
            runs.peer_estimate(r, "filterpy_kf"))
    return scenario, [np.linalg.norm(band_rms(r, e), axis=1) for e in ests]


def main(argv=None) -> int:
    pairs, res, wall = tuning.on_tuning_pairs(task, __doc__.splitlines()[0], argv)
    heads = [f"{lo:g}–{hi:g} Hz" for lo, hi in zip(BANDS[:-1], BANDS[1:])]
    print(f"seed pairs {pairs}; RMS per band (°), norm over the axes, mean over the pairs")
    for j, est in enumerate(ESTIMATORS):
        print(f"\n{est}\n\n| scenario | " + " | ".join(heads) + " |\n|---|" + "---:|" * len(heads))
        for scenario in runs.SCENARIOS:
            m = np.mean([b[j] for s, b in res if s == scenario], axis=0)
            print(f"| {scenario} | " + " | ".join(f"{v:.4f}" for v in m) + " |")
    print(f"\n{wall:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
