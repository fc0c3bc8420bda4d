"""A one-line progress report for long commands (replay, log export, benchmarks), on a terminal only."""

from __future__ import annotations

import sys
import time

PERIOD_S = 0.5


class Progress:
    """progress.at(t_us, count) as the work goes; done() at the end. Writes `\\r<what>: t = 12.3 s, 4,567 <unit>` to
    stderr at most every PERIOD_S when stderr is a terminal, and nothing in a pipe or a file."""

    def __init__(self, what: str, unit: str = "records", stream=None):
        self.what, self.unit = what, unit
        self.stream = stream or sys.stderr
        self.shown = self.stream.isatty()
        self._next = time.monotonic() + PERIOD_S
        self._written = False

    def at(self, t_us: int, count: int) -> None:
        if self.shown and time.monotonic() >= self._next:
            self._next = time.monotonic() + PERIOD_S
            self.stream.write(f"\r{self.what}: t = {t_us / 1e6:.1f} s, {count:,} {self.unit}")
            self.stream.flush()
            self._written = True

    def done(self) -> None:
        if self._written:
            self.stream.write("\n")
            self.stream.flush()
