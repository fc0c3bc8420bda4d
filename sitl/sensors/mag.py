"""Magnetometer: the earth's field at home (World Magnetic Model, quadsitl.magfield) rotated into the body frame, in
gauss.

Defaults: HMC5883-class noise ≈ 2 mG RMS at 100 Hz, the bias walk of PX4's Gazebo magnetometer plugin (6.4e-6 G/s/√Hz).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl.sensors.base import DriftingBias, normal_blocks, white_sigma

Vector = tuple[float, float, float]


@dataclass(frozen=True)
class MagConfig:
    rate_Hz: float = 100.0
    noise_density: float = 2.0e-4  # gauss/√Hz
    random_walk: float = 6.4e-6  # gauss/s/√Hz
    turn_on_bias: float = 0.002  # gauss (residual after calibration)


def ned_to_body(q: tuple[float, float, float, float], v: Vector) -> Vector:
    """R(q)ᵀ·v: a NED vector in the body axes of attitude q = (w, x, y, z) (quadsitl.rotations' convention)."""
    w, x, y, z = q
    vn, ve, vd = v
    # the columns of R(q) (quadsitl.rotations.quat_to_dcm) are the body axes in NED
    return ((1 - 2 * (y * y + z * z)) * vn + 2 * (x * y + w * z) * ve + 2 * (x * z - w * y) * vd,
            2 * (x * y - w * z) * vn + (1 - 2 * (x * x + z * z)) * ve + 2 * (y * z + w * x) * vd,
            2 * (x * z + w * y) * vn + 2 * (y * z - w * x) * ve + (1 - 2 * (x * x + y * y)) * vd)


class Mag:
    def __init__(self, config: MagConfig, rng: np.random.Generator | None, field_ned: np.ndarray):
        self.c = config
        self.field_ned = tuple(float(v) for v in field_ned)
        self.bias = DriftingBias.draw(rng, 3, config.turn_on_bias, config.random_walk)
        self.sigma = white_sigma(config.noise_density, config.rate_Hz)
        self.noise = normal_blocks(rng, 6)  # per sample: walk, white (3 each)

    def sample(self, attitude: tuple[float, float, float, float], dt: float) -> Vector:
        """The field (gauss, FRD) at attitude (w, x, y, z), dt s after the last sample."""
        mx, my, mz = ned_to_body(attitude, self.field_ned)
        if self.noise is None:
            return mx, my, mz
        n = self.noise.next()
        b, s = self.bias.step(n[0:3], dt), self.sigma
        return mx + b[0] + s * n[3], my + b[1] + s * n[4], mz + b[2] + s * n[5]
