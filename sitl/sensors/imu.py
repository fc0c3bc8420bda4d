"""IMU: accelerometer (specific force, m/s²) and gyroscope (body rate, rad/s), FRD.

Default noise figures are those of the ADIS16448 as modelled by PX4's Gazebo IMU plugin (gazebo_imu_plugin: gyro
3.39e-4 rad/s/√Hz white, 4.07e-5 rad/s²/√Hz bias walk; accel 4e-3 m/s²/√Hz white, 6e-3 m/s³/√Hz bias walk), with
turn-on biases of a calibrated unit (0.002 rad/s, 0.05 m/s²).
"""

from __future__ import annotations

from dataclasses import dataclass

from quadsitl.compiled import stage
from sitl.sensors.base import bias_walk, reading

NOISE_WIDTH = 12  # standard normals per sample: accel walk, accel white, gyro walk, gyro white (3 each)


@dataclass(frozen=True)
class ImuConfig:
    rate_Hz: float = 250.0
    gyro_noise_density: float = 3.39e-4  # rad/s/√Hz
    gyro_random_walk: float = 4.07e-5  # rad/s²/√Hz
    gyro_turn_on_bias: float = 0.002  # rad/s
    accel_noise_density: float = 4.0e-3  # m/s²/√Hz
    accel_random_walk: float = 6.0e-3  # m/s³/√Hz
    accel_turn_on_bias: float = 0.05  # m/s²


@stage
def sample(specific_force, body_rates, dt, accel_bias, gyro_bias, accel_walk, gyro_walk, accel_sigma, gyro_sigma,
           noise, out):
    """Accelerometer (m/s²) and gyroscope (rad/s) for the true specific force and body rates (FRD 3-tuples), dt s
    after the last sample, into out[0:6]. The biases (3 each) walk in place; noise: this sample's NOISE_WIDTH
    standard normals."""
    for a in range(3):
        accel_bias[a] = bias_walk(accel_bias[a], accel_walk, dt, noise[a])
        gyro_bias[a] = bias_walk(gyro_bias[a], gyro_walk, dt, noise[6 + a])
        out[a] = reading(specific_force[a], accel_bias[a], accel_sigma, noise[3 + a])
        out[3 + a] = reading(body_rates[a], gyro_bias[a], gyro_sigma, noise[9 + a])
