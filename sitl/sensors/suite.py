"""All of a vehicle's sensors, sampled together once per HIL frame, each at its own rate."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from quadsitl.geodesy import GeoPoint, LocalFrame
from quadsitl.magfield import field_ned_gauss
from quadsitl.schedule import Schedule
from sitl.sensors.base import config_from_table
from sitl.sensors.baro import Baro, BaroConfig
from sitl.sensors.gps import Gps, GpsConfig, GpsSample
from sitl.sensors.imu import Imu, ImuConfig
from sitl.sensors.mag import Mag, MagConfig

# HIL_SENSOR.fields_updated bits (PX4 SimulatorMavlink.hpp): each group must be set whole
ACCEL_BITS, GYRO_BITS, MAG_BITS, BARO_BITS = 0x7, 0x38, 0x1C0, 0x1A00


@dataclass(frozen=True)
class Truth:
    """What the sensors measure, at one instant."""

    time_us: int
    position_ned: np.ndarray
    velocity_ned: np.ndarray
    attitude: np.ndarray
    body_rates: np.ndarray
    specific_force: np.ndarray


class SensorFrame:
    """One HIL_SENSOR's worth of readings (SI except where MAVLink's units are named), plus a GPS sample if one is due.

    The readings are one list, in HIL_SENSOR's order: accel (m/s², FRD), gyro (rad/s, FRD), mag (gauss, FRD), three
    each, then static pressure (Pa), pressure altitude (m), temperature (°C) and fields_updated: the list the
    compiled suite's kernel writes. A frame is made 250 times a second on the plant's critical path and mostly read
    later (the log encodes it in idle time), so the named fields are views made on reading.
    """

    __slots__ = ("time_us", "readings", "gps")

    def __init__(self, time_us: int, readings: list[float], gps: GpsSample | None):
        self.time_us, self.readings, self.gps = time_us, readings, gps

    @property
    def accel(self) -> tuple[float, float, float]:
        return tuple(self.readings[0:3])

    @property
    def gyro(self) -> tuple[float, float, float]:
        return tuple(self.readings[3:6])

    @property
    def mag(self) -> tuple[float, float, float]:
        return tuple(self.readings[6:9])

    @property
    def pressure_Pa(self) -> float:
        return self.readings[9]

    @property
    def pressure_alt_m(self) -> float:
        return self.readings[10]

    @property
    def temperature_C(self) -> float:
        return self.readings[11]

    @property
    def fields_updated(self) -> int:
        return int(self.readings[12])

    def __repr__(self) -> str:
        return f"SensorFrame(time_us={self.time_us}, readings={self.readings}, gps={self.gps})"


NOT_NOISE = {"rate_Hz", "latency_s", "wander_time_s", "satellites", "eph_m", "epv_m"}


def scaled(config, factor: float):
    """The config with every noise, bias and drift figure multiplied by factor."""
    if factor == 1.0:
        return config
    changes = {f.name: getattr(config, f.name) * factor for f in fields(config) if f.name not in NOT_NOISE}
    return replace(config, **changes)


class SensorSuite:
    def __init__(self, sensor_tables: dict, home: GeoPoint, rng: np.random.Generator, noise: bool = True,
                 where: str = "sensors", noise_scale: float = 1.0):
        def cfg(cls, key):
            return scaled(config_from_table(cls, sensor_tables.get(key, {}), f"{where}.{key}"), noise_scale)

        self.imu_config, self.baro_config = cfg(ImuConfig, "imu"), cfg(BaroConfig, "baro")
        self.mag_config, self.gps_config = cfg(MagConfig, "mag"), cfg(GpsConfig, "gps")
        unknown = sorted(set(sensor_tables) - {"imu", "baro", "mag", "gps"})
        if unknown:
            from quadsitl.errors import UserError

            raise UserError(f"{where}.{unknown[0]}: unknown sensor (known: baro, gps, imu, mag)")
        children = rng.spawn(4)
        pick = (lambda i: children[i]) if noise else (lambda i: None)
        self.home = home
        self.frame = LocalFrame(home)
        self.imu = Imu(self.imu_config, pick(0))
        self.baro = Baro(self.baro_config, pick(1))
        self.mag = Mag(self.mag_config, pick(2), field_ned_gauss(home.lat_deg, home.lon_deg, home.alt_m))
        self.gps = Gps(self.gps_config, pick(3), self.frame)
        self._mag_due, self._baro_due = Schedule(self.mag_config.rate_Hz), Schedule(self.baro_config.rate_Hz)
        self._gps_due = Schedule(self.gps_config.rate_Hz)
        self._last = {"baro": 0, "mag": 0, "gps": 0, "imu": 0}
        self._mag = (0.0, 0.0, 0.0)
        self._baro = (0.0, 0.0, 0.0)

    def _dt(self, name: str, time_us: int) -> float:
        dt = (time_us - self._last[name]) * 1e-6
        self._last[name] = time_us
        return dt

    def sample_plant(self, time_us: int, plant) -> SensorFrame:
        """sample() of the plant's state at time_us (sitl.vehicle.Plant): what the HIL server calls each frame."""
        return self.sample(Truth(time_us, plant.position_ned, plant.velocity_ned, plant.attitude, plant.body_rates,
                                 plant.specific_force_body))

    def frame_stepper(self, plant, n_steps: int):
        """A function (wind_ned, time_us) → SensorFrame: n_steps of the plant's physics with wind_ned held, then the
        sensor frame of the new state at time_us. The HIL server calls it once a frame; FastSensorSuite's does both
        in one compiled call."""

        def step_frame(wind_ned, time_us: int) -> SensorFrame:
            plant.step(n_steps, wind_ned)
            return self.sample_plant(time_us, plant)

        return step_frame

    def sample(self, truth: Truth) -> SensorFrame:
        t = truth.time_us
        # the readings are Python floats: numpy's per-element costs are what a 250 Hz loop cannot afford
        accel, gyro = self.imu.sample(truth.specific_force.tolist(), truth.body_rates.tolist(), self._dt("imu", t))
        fields = ACCEL_BITS | GYRO_BITS
        if self._mag_due.due(t):
            self._mag = self.mag.sample(truth.attitude.tolist(), self._dt("mag", t))
            fields |= MAG_BITS
        if self._baro_due.due(t):
            self._baro = self.baro.sample(self.home.alt_m - float(truth.position_ned[2]), self._dt("baro", t))
            fields |= BARO_BITS
        if self._gps_due.due(t):
            self.gps.sample(t, truth.position_ned, truth.velocity_ned, self._dt("gps", t))
        return SensorFrame(t, [*accel, *gyro, *self._mag, *self._baro, fields], self.gps.ready(t))
