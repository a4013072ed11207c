"""Progress of long jobs on stderr: a tqdm bar on a terminal; piped, a line at the start, one every
EVERY seconds and one at the end with the time taken."""
from __future__ import annotations

import sys
import time

from tqdm import tqdm

EVERY = 10.0  # s between the piped progress lines


class Lines:
    """The piped form of a bar, with the part of tqdm's interface the jobs use (iteration, ``n``,
    ``update``, ``close``)."""

    def __init__(self, iterable=None, total: int | None = None, desc: str | None = None, unit: str = "run"):
        self.iterable, self.total, self.desc, self.unit, self.n = iterable, total, desc or "progress", unit, 0
        self.t0 = self.last = time.perf_counter()
        self.closed = False
        self._say(f"{self.desc}: {self._count()}")

    def _count(self) -> str:
        return f"{self.n}/{self.total} {self.unit}s" if self.total is not None else f"{self.n} {self.unit}s"

    def _say(self, text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def __iter__(self):
        for item in self.iterable:
            yield item
            self.update(1)
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.perf_counter()
        if now - self.last >= EVERY:
            self.last = now
            self._say(f"{self.desc}: {self._count()}, {now - self.t0:.0f} s")

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._say(f"{self.desc}: {self._count()} in {time.perf_counter() - self.t0:.1f} s")


def bar(iterable=None, total: int | None = None, desc: str | None = None, enabled: bool | None = None,
        unit: str = "run", piped: bool = True):
    """Progress over ``iterable`` (``total`` items). ``enabled`` None: a tqdm bar on a terminal, Lines when
    stderr is piped (nothing with ``piped`` False); True: a tqdm bar; False: nothing."""
    if enabled is None and piped and not sys.stderr.isatty():
        return Lines(iterable, total, desc, unit)
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True,
                disable=not (sys.stderr.isatty() if enabled is None else enabled))
