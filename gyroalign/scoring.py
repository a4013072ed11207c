"""How an attitude estimate is scored against the true attitude (results/, findings, tuning).

Window: from the rise of ``running`` (the Ethernet trigger, when the compensator
restarts its attitude) plus ``skip`` seconds, to the end. Error e = wrap(estimate
− truth) in degrees; drift = least-squares slope of e (°/min); RMS and max |e| (°).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from gyroalign_components.common.rotation import wrap_angle

RAD_TO_DEG = 180.0 / math.pi
TRUTH = "platform.att_true"


class Score(NamedTuple):
    """Per axis (roll, pitch, yaw): drift °/min, RMS °, max |e| °."""

    drift: np.ndarray
    rms: np.ndarray
    max: np.ndarray


def vec(r: np.ndarray, name: str) -> np.ndarray:
    """The three elements ``name[1..3]`` of a record as an (n, 3) array."""
    return np.column_stack([r[f"{name}[{i}]"] for i in (1, 2, 3)])


def start_index(r: np.ndarray) -> int:
    """Row where ``running`` first rises (0 if it never does)."""
    on = np.flatnonzero(r["motion_profile.running"] > 0.5)
    return int(on[0]) if on.size else 0


def ls_slope(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares slope of each column of y on t: Σ(t − t̄)(y − ȳ) / Σ(t − t̄)²."""
    tc = t - t.mean()
    den = float(tc @ tc)
    return (tc @ (y - y.mean(axis=0))) / den if den > 0 else np.zeros(y.shape[1:])


def error_stats(t: np.ndarray, est: np.ndarray, truth: np.ndarray) -> Score:
    """Score of the estimate ``est`` (n, 3) against ``truth`` (n, 3), rad, at times t."""
    e = wrap_angle(est - truth) * RAD_TO_DEG
    return Score(60.0 * ls_slope(t, e), np.sqrt(np.mean(e**2, axis=0)), np.max(np.abs(e), axis=0))


def score(r: np.ndarray, field: str, skip: float = 0.0) -> Score:
    """Score of the attitude ``field`` of a record against the truth, from the rise of
    ``running`` + ``skip`` s."""
    t = r["time"]
    keep = t >= t[start_index(r)] + skip
    return error_stats(t[keep], vec(r, field)[keep], vec(r, TRUTH)[keep])
