"""Barometer: static pressure by the standard atmosphere at the vehicle's altitude, and air temperature.

Defaults: MS5611-class noise ≈ 1.2 Pa RMS at 50 Hz (≈ 0.1 m), a slow drift of the offset, and a temperature reading
with 0.1 °C noise.
"""

from __future__ import annotations

from dataclasses import dataclass

from quadsitl import atmosphere
from quadsitl.compiled import stage
from sitl.sensors.base import bias_walk, reading

NOISE_WIDTH = 3  # standard normals per sample: pressure walk, pressure white, temperature white

# the shared core's atmosphere, compiled where a kernel calls it (plain Python everywhere else)
for _f in (atmosphere.temperature_K, atmosphere.pressure_Pa, atmosphere.altitude_from_pressure_m):
    stage(_f)


@dataclass(frozen=True)
class BaroConfig:
    rate_Hz: float = 50.0
    pressure_noise_density: float = 0.17  # Pa/√Hz (1.2 Pa RMS at 50 Hz)
    pressure_random_walk: float = 0.05  # Pa/s/√Hz
    pressure_turn_on_bias: float = 0.0  # Pa (the autopilot zeroes its baro at boot anyway)
    temperature_noise_density: float = 0.014  # °C/√Hz


@stage
def sample(alt_msl_m, dt, bias, walk, pressure_sigma, temperature_sigma, noise, out):
    """(pressure Pa, pressure altitude m, temperature °C) at an altitude (m above MSL), dt s after the last sample,
    into out[0:3]; the pressure bias (1) walks in place; noise: this sample's NOISE_WIDTH standard normals."""
    bias[0] = bias_walk(bias[0], walk, dt, noise[0])
    pressure = reading(atmosphere.pressure_Pa(alt_msl_m), bias[0], pressure_sigma, noise[1])
    out[0] = pressure
    out[1] = atmosphere.altitude_from_pressure_m(pressure)
    out[2] = reading(atmosphere.temperature_K(alt_msl_m) - 273.15, 0.0, temperature_sigma, noise[2])
