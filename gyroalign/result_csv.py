"""A co-simulation result as CSV: a ``name [unit]`` header (no unit for Boolean/Integer), one row
per communication point, every value as ``repr`` (round-trips exactly). Rows are streamed into a
temporary file beside the target and renamed into place: no half-written file, no copy of the
whole text in memory."""
from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from .files import replacing

CHUNK = 4096  # rows converted to Python floats at a time


def write_csv(result: np.ndarray, units: dict, path: str | os.PathLike) -> None:
    with replacing(Path(path)) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow([f"{n} [{units[n]}]" if units.get(n) else n for n in result.dtype.names])
        for a in range(0, len(result), CHUNK):
            w.writerows([repr(x) for x in row] for row in result[a:a + CHUNK].tolist())
