"""Barometer: static pressure by the standard atmosphere at the vehicle's altitude, and air temperature.

Defaults: MS5611-class noise ≈ 1.2 Pa RMS at 50 Hz (≈ 0.1 m), a slow drift of the offset, and a temperature reading
with 0.1 °C noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadsitl import atmosphere
from sitl.sensors.base import DriftingBias, normal_blocks, white_sigma


@dataclass(frozen=True)
class BaroConfig:
    rate_Hz: float = 50.0
    pressure_noise_density: float = 0.17  # Pa/√Hz (1.2 Pa RMS at 50 Hz)
    pressure_random_walk: float = 0.05  # Pa/s/√Hz
    pressure_turn_on_bias: float = 0.0  # Pa (the autopilot zeroes its baro at boot anyway)
    temperature_noise_density: float = 0.014  # °C/√Hz


class Baro:
    def __init__(self, config: BaroConfig, rng: np.random.Generator | None):
        self.c = config
        self.bias = DriftingBias.draw(rng, 1, config.pressure_turn_on_bias, config.pressure_random_walk)
        self.pressure_sigma = white_sigma(config.pressure_noise_density, config.rate_Hz)
        self.temperature_sigma = white_sigma(config.temperature_noise_density, config.rate_Hz)
        self.noise = normal_blocks(rng, 3)  # per sample: pressure walk, pressure white, temperature white

    def sample(self, alt_msl_m: float, dt: float) -> tuple[float, float, float]:
        """(pressure Pa, pressure altitude m, temperature °C)."""
        pressure = atmosphere.pressure_Pa(alt_msl_m)
        temperature = atmosphere.temperature_K(alt_msl_m) - 273.15
        if self.noise is not None:
            n = self.noise.next()
            pressure += self.bias.step(n[0:1], dt)[0] + self.pressure_sigma * n[1]
            temperature += self.temperature_sigma * n[2]
        return pressure, atmosphere.altitude_from_pressure_m(pressure), temperature
