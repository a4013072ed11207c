"""The platform README's truth-vs-FK table: what FK sees of the machine, and whether the fuzzy EKF beats it.

Per machine (the Platform's defaults, and the variants in MACHINES), one 60 s chain run of the
``pitch_sin`` experiment (gyro seed 1, platform seed 0) with FK of the encoders; from 5 s after the
rise of ``running`` (10–60 s) to the end, per axis roll / pitch / yaw, in degrees:
- true − FK attitude: RMS, peak to peak, mean (the static part) and SD (the dynamic part);
- the fuzzy EKF's RMS error against the truth (gyroalign/scoring.py) and its ratio to FK's RMS;
and, for the default machine, the RMS of true − FK attitude per frequency band (the mean removed;
Parseval on the FFT of the window) and the mean and peak to peak of true − FK position (mm).

The EKF columns twice: on the thesis's chain (the experiment's compensator and EKF: offline static
compensation, the (I + M̂)⁻¹ alignment, dyn_skip 0, endpoint dyn 2, the thesis's fuzzy weighting) and
on the improved one (every improved choice of gyroalign/thesis/chapter4.py, ``chapter4.improved``: online
static compensation, K̂⁻¹, dyn_skip 2, window-mean dyn 2). The FK columns are the same on both (the
platform runs upstream of them; checked).

    python benchmarks/platform_fk.py
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from gyroalign import experiments, scoring
from gyroalign.cosim import chain
from gyroalign.thesis import chapter4
from gyroalign_components.common.rotation import wrap_angle

EXPERIMENT = "pitch_sin"
SEEDS = (1, 0)  # (gyro, platform)
SKIP = 5.0  # s after the rise of running: past the start-up transient
ENCODERS = {"platform": {"fk_source": "encoders"}}
# machine -> Platform parameters on top of its defaults
MACHINES = {
    "default (the thesis's lab platform)": {},
    "no backlash": {"backlash": [0.0] * 6},
    "plate-mode axes not turned": {"mode_axes": [0.0] * 3},
    "stiffer: play 0.02 mm, transmissions 30–40 Hz, modes 20–30 Hz": {
        "backlash": [2e-5] * 6, "transmission_frequency": [30.0, 32.0, 34.0, 36.0, 38.0, 40.0],
        "mode_frequency": [25.0, 20.0, 30.0]},
}


def measure(machine: dict, improved: bool) -> dict:
    """The table's numbers (per axis, °) of one machine."""
    over = chapter4.merged(chapter4.improved(EXPERIMENT) if improved else {}, ENCODERS, {"platform": machine})
    r = chain.run_chain(experiments.with_seeds(EXPERIMENT, SEEDS, over), experiments.get(EXPERIMENT).stop_time)
    t = r["time"]
    keep = t >= t[scoring.start_index(r)] + SKIP
    e = wrap_angle(scoring.vec(r, scoring.TRUTH) - scoring.vec(r, "platform.att_fk"))[keep] * scoring.RAD_TO_DEG
    rms_fk = np.sqrt(np.mean(e**2, axis=0))
    ekf = scoring.score(r, "fuzzy_ekf.att_est", SKIP).rms
    dp = (scoring.vec(r, "platform.pos_true") - scoring.vec(r, "platform.pos_fk"))[keep] * 1e3
    return {"RMS": rms_fk, "peak to peak": np.ptp(e, axis=0), "mean (static)": e.mean(axis=0),
            "SD (dynamic)": e.std(axis=0), "fuzzy EKF RMS": ekf, "EKF/FK": ekf / rms_fk,
            "bands": band_rms(e, float(t[1] - t[0])), "position": (dp.mean(axis=0), np.ptp(dp, axis=0)),
            "window": (t[keep][0], t[-1])}


BANDS = ((0.0, 0.5), (0.5, 3.0), (3.0, 10.0))  # Hz: below, around and above the motion's 1/3 Hz


def band_rms(e: np.ndarray, dt: float) -> dict:
    """(lo, hi) -> RMS per column of ``e`` − its mean over the frequencies lo < f ≤ hi (one-sided FFT)."""
    n = len(e)
    spec = np.abs(np.fft.rfft(e - e.mean(axis=0), axis=0)) ** 2 / n**2
    spec[1:(n + 1) // 2] *= 2.0  # the negative frequencies (not the Nyquist bin of an even n)
    f = np.fft.rfftfreq(n, dt)
    return {b: np.sqrt(spec[(f > b[0]) & (f <= b[1])].sum(axis=0)) for b in BANDS}


def cell(v, digits: int) -> str:
    return " / ".join(f"{x:.{digits}f}".replace("-", "−") for x in v)


def main(argv=None) -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    t0 = time.perf_counter()
    fk = ["RMS", "peak to peak", "mean (static)", "SD (dynamic)"]
    print(f"{EXPERIMENT}, seeds (gyro, platform) {SEEDS}, FK of the encoders")
    print("| machine | " + " | ".join(fk) + " | fuzzy EKF RMS, thesis chain | EKF/FK | fuzzy EKF RMS, improved chain "
          "| EKF/FK |")
    print("|---|" + "---|" * (len(fk) + 4))
    for name, machine in MACHINES.items():
        thesis, improved = measure(machine, False), measure(machine, True)
        assert all(np.array_equal(thesis[c], improved[c]) for c in fk), name
        cells = [cell(thesis[c], 3) for c in fk] + [cell(m[c], d) for m in (thesis, improved)
                                                    for c, d in (("fuzzy EKF RMS", 3), ("EKF/FK", 2))]
        print(f"| {name} | " + " | ".join(cells) + " |")
        if not machine:
            default = thesis
    print("\ndefault machine, true − FK attitude RMS per band (mean removed), roll / pitch / yaw: "
          + "; ".join(f"{lo:g}–{hi:g} Hz {cell(v, 3)}°" for (lo, hi), v in default["bands"].items()))
    mean, ptp = default["position"]
    print(f"default machine, true − FK position: mean {cell(mean, 2)} mm, peak to peak {cell(ptp, 2)} mm")
    print(f"\nwindow {thesis['window'][0]:.2f}–{thesis['window'][1]:.2f} s; {time.perf_counter() - t0:.1f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
