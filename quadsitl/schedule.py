"""A rate in simulation time: the sensors' sample times and the recorders' record rates."""

from __future__ import annotations


class Schedule:
    """Fires at a fixed rate in simulation time, never drifting with the caller's frame rate."""

    def __init__(self, rate_hz: float):
        self.period_us = int(round(1e6 / rate_hz))
        self.next_us = 0

    def due(self, time_us: int) -> bool:
        if time_us < self.next_us:
            return False
        # skip whole periods if the caller is slower than the sensor, keep the phase
        self.next_us += self.period_us * max(1, (time_us - self.next_us) // self.period_us + 1)
        return True
