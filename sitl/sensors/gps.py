"""GPS: WGS-84 position around home, NED velocity, fix, satellites and accuracy, at its rate and with its latency.

The position error is a first-order Gauss–Markov process (slowly wandering, as a receiver's is) plus white noise;
defaults are those of a good single-frequency receiver with SBAS: σ 0.2 m horizontal / 0.4 m vertical wander with a
100 s correlation time, 5 cm white, 5 cm/s velocity noise, 10 Hz, 100 ms latency.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from quadsitl.geodesy import LocalFrame
from sitl.sensors.base import normal_blocks


@dataclass(frozen=True)
class GpsConfig:
    rate_Hz: float = 10.0
    latency_s: float = 0.1
    horizontal_wander_m: float = 0.2  # σ of the Gauss–Markov error
    vertical_wander_m: float = 0.4
    wander_time_s: float = 100.0  # its correlation time
    position_noise_m: float = 0.05  # white, per sample
    velocity_noise_m_s: float = 0.05
    satellites: float = 12
    eph_m: float = 0.8  # reported accuracy
    epv_m: float = 1.2


@dataclass(frozen=True)
class GpsSample:
    time_usec: int  # when the position was true (the message is sent latency later)
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned: tuple[float, float, float]
    fix_type: int  # 3 = 3D fix, 0 = none
    satellites: int
    eph_m: float
    epv_m: float


class Gps:
    def __init__(self, config: GpsConfig, rng: np.random.Generator | None, frame: LocalFrame):
        self.c, self.frame = config, frame
        sigma = [config.horizontal_wander_m, config.horizontal_wander_m, config.vertical_wander_m]
        self.sigma_wander = sigma
        self.wander = rng.normal(0.0, sigma).tolist() if rng is not None else [0.0, 0.0, 0.0]
        self.noise = normal_blocks(rng, 9)  # per sample: wander, position white, velocity white (3 each)
        self.pending: deque[tuple[int, GpsSample]] = deque()
        self.lost = False  # a fault can take the fix away

    def sample(self, time_us: int, position_ned: np.ndarray, velocity_ned: np.ndarray, dt: float) -> None:
        """Measure now; the sample becomes available after the latency. (On Python floats, per axis: numpy's
        per-call costs on three-element arrays made this 23 µs.)"""
        c = self.c
        position, velocity = position_ned.tolist(), velocity_ned.tolist()
        if self.noise is not None:
            n = self.noise.next()
            a = math.exp(-dt / c.wander_time_s)
            spread = math.sqrt(1 - a * a)
            self.wander = [a * w + sigma * spread * e for w, sigma, e in zip(self.wander, self.sigma_wander, n[0:3])]
            position = [v + (w + c.position_noise_m * e) for v, w, e in zip(position, self.wander, n[3:6])]
            velocity = [v + c.velocity_noise_m_s * e for v, e in zip(velocity, n[6:9])]
        lat, lon, alt = self.frame.to_geodetic(position)
        fix, sats = (0, 0) if self.lost else (3, int(c.satellites))
        sample = GpsSample(time_us, lat, lon, alt, tuple(velocity), fix, sats, c.eph_m, c.epv_m)
        self.pending.append((time_us + int(round(c.latency_s * 1e6)), sample))

    def ready(self, time_us: int) -> GpsSample | None:
        """The newest sample whose latency has passed, if any."""
        out = None
        while self.pending and self.pending[0][0] <= time_us:
            out = self.pending.popleft()[1]
        return out
