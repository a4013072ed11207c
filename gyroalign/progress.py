"""Progress bars for long jobs: tqdm on stderr, shown when stderr is a terminal (or when asked)."""
from __future__ import annotations

import sys

from tqdm import tqdm


def bar(iterable=None, total: int | None = None, desc: str | None = None, enabled: bool | None = None,
        unit: str = "run") -> tqdm:
    """A tqdm bar over ``iterable`` (``total`` items); ``enabled`` None: only on a terminal."""
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True,
                disable=not (sys.stderr.isatty() if enabled is None else enabled))
