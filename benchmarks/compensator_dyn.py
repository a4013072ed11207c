"""The compensator README's dynamic-compensation numbers, measured on the chain.

Per (gyro seed, platform seed), 60 s chain runs of the pitch experiments with dyn_skip = 0, 1, 2
(the experiments' compensator parameters otherwise: the thesis's, offline static compensation and
the (I + M̂)⁻¹ alignment; with ``--improved``, the improved choices of gyroalign/thesis/chapter4.py
``IMPROVED`` that act on the compensator besides the two this script varies itself, dyn_skip and
the dyn-2 method: ``online`` static compensation and the ``full_alignment`` K̂⁻¹, all or those
named); scoring as tests/test_findings.py (from the rise of ``running``, error = wrap(att_gyro − truth)):
1. the start windows: mean true pitch rate and mean static-compensated rate x over each of the
   first three windows after the rise (°/s), on pitch_dyn1;
2. dyn 1 by dyn_skip: pitch RMS and mean pitch error (the offset, °); the first slope dyn 2
   `endpoints` applies (roll/yaw, °/s², from two single samples one window apart);
3. off-axis RMS (roll/yaw, °) and |drift| (°/min) of dyn 1, dyn 2 endpoints, dyn 2 window means.

    python benchmarks/compensator_dyn.py [--seeds 3] [--skips 0 1 2] [--improved [online] [full_alignment]]
"""
from __future__ import annotations

import argparse
import functools
import time

import numpy as np

from gyroalign import experiments, scoring
from gyroalign.cosim import chain
from gyroalign.thesis import chapter4
from gyroalign_components.common.rotation import wrap_angle

RAD_TO_DEG = scoring.RAD_TO_DEG
RUNS = (("dyn 1", "pitch_dyn1"), ("dyn 2 endpoints", "pitch_dyn2"), ("dyn 2 window_means", "pitch_dyn2_means"))
# the improved choices that change the compensator only (so the re-stepped runs share one upstream run),
# less dyn_skip and the dyn-2 method, which the tables vary
CHOICES = [k for k, o in chapter4.IMPROVED.items() if set(o) == {"compensator"} and k not in ("skip2", "window_means")]


@functools.cache
def base(seeds) -> np.ndarray:
    """One chain run per seed pair (the pitch experiments differ only downstream of the gyro)."""
    return chain.run_chain(experiments.with_seeds("pitch_dyn1", seeds), experiments.get("pitch_dyn1").stop_time)


def run(name: str, seeds, skip: int, choices=()) -> np.ndarray:
    """Experiment ``name`` with the improved ``choices`` and ``dyn_skip``: the compensator and EKF
    re-stepped on base(seeds)."""
    overrides = chapter4.merged(*(chapter4.IMPROVED[c] for c in choices), {"compensator": {"dyn_skip": skip}})
    return chain.rerun(base(seeds), experiments.with_seeds(name, seeds, overrides))


N = 300  # the default window (one 3 s period)


def window_means(r: np.ndarray, n_windows: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Mean true pitch rate and mean x = rate_filt − bias_static (pitch) over each window after the rise, °/s."""
    n, k0 = N, scoring.start_index(r)
    x = r["compensator.rate_filt[2]"] - r["compensator.bias_static[2]"]
    w = [slice(k0 + 1 + j * n, k0 + 1 + (j + 1) * n) for j in range(n_windows)]  # outputs at t + T
    return (np.array([r["platform.rate_true[2]"][s].mean() * RAD_TO_DEG for s in w]),
            np.array([x[s].mean() * RAD_TO_DEG for s in w]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="seed pairs (g, g - 1), g = 1, 2, …")
    ap.add_argument("--skips", type=int, nargs="+", default=[0, 1, 2], help="dyn_skip values")
    ap.add_argument("--improved", nargs="*", choices=CHOICES, metavar="CHOICE",
                    help=f"improved choices on top of the experiments: {', '.join(CHOICES)} (none named: all)")
    args = ap.parse_args(argv)
    choices = [] if args.improved is None else args.improved or CHOICES
    seeds = [(g, g - 1) for g in range(1, args.seeds + 1)]
    print(f"compensator: the experiments' (thesis) settings{''.join(f' + {c}' for c in choices)}")
    t0 = time.perf_counter()
    f3 = lambda a: "/".join(f"{v:.3f}" for v in a)  # noqa: E731
    print("| dyn_skip | seeds | windows 1/2/3: true q mean °/s | x mean °/s | dyn 1 pitch RMS ° "
          "| dyn 1 pitch mean e ° | first endpoint slope °/s² |")
    print("|---:|---|---|---|---:|---:|---|")
    off = {}
    for skip in args.skips:
        for s in seeds:
            r = {label: run(name, s, skip, choices) for label, name in RUNS}
            q, x = window_means(r["dyn 1"])
            d1 = r["dyn 1"]
            rms = scoring.score(d1, "compensator.att_gyro").rms
            k0 = scoring.start_index(d1)
            e = wrap_angle(d1["compensator.att_gyro[2]"][k0:] - d1["platform.att_true[2]"][k0:]) * RAD_TO_DEG
            k = k0 + 1 + (skip + 1) * N + 1  # inside the window after the first used one
            slope = [r["dyn 2 endpoints"][f"compensator.slope_dyn2[{i}]"][k] * RAD_TO_DEG for i in (1, 3)]
            print(f"| {skip} | {s} | {f3(q)} | {f3(x)} | {rms[1]:.3f} | {e.mean():+.3f} | {f3(slope)} |")
            off[skip, s] = {label: scoring.score(rr, "compensator.att_gyro")[:2] for label, rr in r.items()}
    for skip in args.skips:
        print(f"\ndyn_skip = {skip}: off axes roll/yaw")
        print("| seeds | " + " | ".join(f"{label} RMS ° | {label} drift °/min" for label, _ in RUNS) + " |")
        print("|---|" + "---:|---:|" * len(RUNS))
        for s in seeds:
            cells = [f"{f3(rms[[0, 2]])} | {f3(np.abs(d[[0, 2]]))}" for d, rms in off[skip, s].values()]
            print(f"| {s} | " + " | ".join(cells) + " |")
        means = [np.mean([np.abs(off[skip, s][label][0][[0, 2]]) for s in seeds]) for label, _ in RUNS]
        print("mean |off drift| over seeds and axes (°/min): "
              + ", ".join(f"{label} {m:.3f}" for (label, _), m in zip(RUNS, means)))
    print(f"\n{len(seeds)} seed pairs {seeds}, dyn_skip {args.skips}: {time.perf_counter() - t0:.1f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
