"""A co-simulation result as CSV: a ``name [unit]`` header (no unit for Boolean/Integer), one row
per communication point, every value as ``repr`` (round-trips exactly). Rows are streamed into a
temporary file beside the target and renamed into place: no half-written file, no copy of the
whole text in memory; ``csv_writer`` takes the rows block by block, as a streamed run makes them."""
from __future__ import annotations

import contextlib
import csv
import os
from pathlib import Path

import numpy as np

from gyroalign.files import replacing

CHUNK = 4096  # rows converted to Python floats at a time


@contextlib.contextmanager
def csv_writer(path: str | os.PathLike, names, units: dict):
    """``with csv_writer(path, names, units) as write:`` then ``write(rows)`` for each block of rows (a
    structured array with fields ``names``), in order; the file appears, complete, when the block ends."""
    with replacing(Path(path)) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow([f"{n} [{units[n]}]" if units.get(n) else n for n in names])

        def write(rows: np.ndarray) -> None:
            for a in range(0, len(rows), CHUNK):
                w.writerows([repr(x) for x in row] for row in rows[a:a + CHUNK].tolist())

        yield write


def write_csv(result: np.ndarray, units: dict, path: str | os.PathLike) -> None:
    with csv_writer(path, result.dtype.names, units) as write:
        write(result)
