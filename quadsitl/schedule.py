"""A rate in simulation time: the sensors' sample times and the recorders' record rates."""

from __future__ import annotations

from quadsitl.compiled import stage


@stage
def next_due(next_us, period_us, time_us):
    """A schedule at a fixed rate in simulation time: when it fires next, after a call at time_us µs (next_us itself
    if it is not due yet). Whole periods are skipped if the caller is slower than the schedule: the phase is kept."""
    if time_us < next_us:
        return next_us
    return next_us + period_us * max(1, (time_us - next_us) // period_us + 1)


class Schedule:
    """Fires at a fixed rate in simulation time, never drifting with the caller's frame rate (next_due)."""

    def __init__(self, rate_hz: float):
        self.period_us = int(round(1e6 / rate_hz))
        self.next_us = 0

    def due(self, time_us: int) -> bool:
        if time_us < self.next_us:
            return False
        self.next_us = next_due(self.next_us, self.period_us, time_us)
        return True
