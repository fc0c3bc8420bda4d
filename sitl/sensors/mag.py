"""Magnetometer: the earth's field at home (World Magnetic Model, quadsitl.magfield) rotated into the body frame, in
gauss.

Defaults: HMC5883-class noise ≈ 2 mG RMS at 100 Hz, the bias walk of PX4's Gazebo magnetometer plugin (6.4e-6 G/s/√Hz).
"""

from __future__ import annotations

from dataclasses import dataclass

from quadsitl.compiled import stage
from quadsitl.rotations import rotation_matrix
from sitl.body import rotate_back
from sitl.sensors.base import bias_walk, reading

NOISE_WIDTH = 6  # standard normals per sample: walk, white (3 each)


@dataclass(frozen=True)
class MagConfig:
    rate_Hz: float = 100.0
    noise_density: float = 2.0e-4  # gauss/√Hz
    random_walk: float = 6.4e-6  # gauss/s/√Hz
    turn_on_bias: float = 0.002  # gauss (residual after calibration)


@stage
def body_field(attitude, field_ned):
    """R(q)ᵀ·B: the field (NED 3-tuple) in the body axes of attitude q = (w, x, y, z)."""
    return rotate_back(rotation_matrix(attitude[0], attitude[1], attitude[2], attitude[3]), field_ned)


@stage
def sample(attitude, field_ned, dt, bias, walk, sigma, noise, out):
    """The field (gauss, FRD) at attitude (w, x, y, z), dt s after the last sample, into out[0:3]; the bias (3)
    walks in place; noise: this sample's NOISE_WIDTH standard normals."""
    field = body_field(attitude, field_ned)
    for a in range(3):
        bias[a] = bias_walk(bias[a], walk, dt, noise[a])
        out[a] = reading(field[a], bias[a], sigma, noise[3 + a])
