"""What a run is scored by: each attitude estimate against the truth (gyroalign/scoring.py), one table
column per estimate, statistic and axis, with its unit."""
from __future__ import annotations

import numpy as np

from gyroalign import scoring
from gyroalign_components.common.ports import EULER

ESTIMATES = ("compensator.att_gyro", "platform.att_fk", "fuzzy_ekf.att_est")  # scored, named as in the system
STATS = {"rms": "deg", "max": "deg", "drift": "deg/min"}  # each statistic and its unit
SCORED = ["motion_profile.running"] + [f"{f}[{i}]" for f in (scoring.TRUTH, *ESTIMATES) for i in (1, 2, 3)]


def score_column(estimate: str, stat: str, axis: str) -> str:
    """The table column of one score: ``<estimate>.<stat>.<axis> [<unit>]``."""
    return f"{estimate}.{stat}.{axis} [{STATS[stat]}]"


SCORE_COLUMNS = [score_column(e, s, a) for e in ESTIMATES for s in STATS for a in EULER]


def score_row(r: np.ndarray) -> dict:
    """Every SCORE_COLUMNS value: each estimate in ESTIMATES against the truth (scoring.score)."""
    out = {}
    for est in ESTIMATES:
        sc = scoring.score(r, est)
        for stat in STATS:
            out.update({score_column(est, stat, axis): float(x) for axis, x in zip(EULER, getattr(sc, stat))})
    return out
