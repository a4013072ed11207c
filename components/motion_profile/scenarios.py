"""Motion scenarios: the motion m(τ) about the work point, τ = time since motion began.

Each returns the offsets [x y z φ θ ψ] (m, rad) at one τ ≥ 0, before the smooth start.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

AXIS = {"roll_sin": 3, "pitch_sin": 4, "yaw_sin": 5, "heave_sin": 2}
N_SINES = 6
F_LOW, F_HIGH = 0.05, 1.0  # Hz, the multisine band
PROFILES = Path(__file__).with_name("profiles")  # shipped recorded-style motions (make_cueing.py)


def sine(tau: float, axis: int, amplitude: float, period: float) -> list[float]:
    """Single-axis sine amplitude·sin(2πτ/period) on one pose element."""
    m = [0.0] * 6
    m[axis] = amplitude * math.sin(2.0 * math.pi * tau / period)
    return m


def multisine_table(rng: np.random.Generator, peak: np.ndarray):
    """Frequencies, amplitudes and phases (6 axes × N_SINES) of the non-periodic multisine.

    f_{a,k} = F_LOW·(F_HIGH/F_LOW)^((k + a/6)/N_SINES): 20 is no perfect power, so every ratio is
    irrational (incommensurate sines, no common period). Amplitudes ∝ 1/f, summing to the axis's
    peak (so |m_a| ≤ peak_a everywhere); phases uniform from the seed."""
    k = np.arange(N_SINES)
    a = np.arange(6)[:, None]
    f = F_LOW * (F_HIGH / F_LOW) ** ((k + a / 6.0) / N_SINES)
    amp = (1.0 / f) / np.sum(1.0 / f, axis=1, keepdims=True) * peak[:, None]
    phase = rng.uniform(0.0, 2.0 * math.pi, f.shape)
    return f, amp, phase


def multisine(tau: float, table) -> list[float]:
    f, amp, phase = table
    return np.sum(amp * np.sin(2.0 * math.pi * f * tau + phase), axis=-1).tolist()


def profile_path(path: str) -> Path:
    """``path`` if it names a file, else the shipped profile of that name in profiles/ (e.g. cueing.csv)."""
    p = Path(path)
    return p if p.is_file() or not path or p.name != path else PROFILES / path


def read_pose_csv(path: str) -> np.ndarray:
    """A recorded motion: header line, then rows t, x, y, z, roll, pitch, yaw (s, m, rad), t strictly
    increasing, offsets from the work point. Raises ValueError/OSError with the row at fault."""
    with open(profile_path(path), newline="") as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 3:
        raise ValueError("needs a header line and at least two rows")
    data = []
    for n, row in enumerate(rows[1:], start=2):
        try:
            values = [float(v) for v in row]
        except ValueError:
            raise ValueError(f"line {n}: {row!r} is not numbers") from None
        if len(values) != 7 or not all(math.isfinite(v) for v in values):
            raise ValueError(f"line {n}: {row!r} must be 7 finite numbers t,x,y,z,roll,pitch,yaw")
        data.append(values)
    table = np.array(data)
    if np.any(np.diff(table[:, 0]) <= 0):
        raise ValueError("column t must be strictly increasing")
    return table


def recorded(tau: float, table: np.ndarray) -> list[float]:
    """Linear interpolation of the recorded offsets; before t0 the first row, after the end the last."""
    return [float(np.interp(tau, table[:, 0], table[:, j])) for j in range(1, 7)]
