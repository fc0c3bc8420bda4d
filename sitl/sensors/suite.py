"""All of a vehicle's sensors, sampled together once per HIL frame, each at its own rate.

The IMU, magnetometer and barometer (250 Hz and below) are stage functions (imu.py, mag.py, baro.py) that `sense`
composes; the plant process runs it inside its one compiled call (sitl.step.frame), right after the physics steps.
The GPS (10 Hz, with its latency queue) is Python (gps.py), sampled when `sense` says it is due.

The suite's state is one float array (see `sensor_views`): biases, held readings, schedules, constants, the readings
out, and blocks of standard normal numbers that each sensor's own generator fills BLOCK samples at a time (one numpy
call per block, not several per sample); `sense` returns which columns it used up.
"""

from __future__ import annotations

import datetime
from dataclasses import dataclass, fields, replace

import numpy as np

from quadsitl.compiled import stage
from quadsitl.errors import UserError
from quadsitl.geodesy import GeoPoint, LocalFrame
from quadsitl.magfield import field_ned_gauss
from quadsitl.schedule import next_due
from sitl.sensors import baro, imu, mag
from sitl.sensors.base import config_from_table, turn_on_bias, white_sigma
from sitl.sensors.baro import BaroConfig
from sitl.sensors.gps import Gps, GpsConfig, GpsSample
from sitl.sensors.imu import ImuConfig
from sitl.sensors.mag import MagConfig

# HIL_SENSOR.fields_updated bits (PX4 SimulatorMavlink.hpp): each group must be set whole
ACCEL_BITS, GYRO_BITS, MAG_BITS, BARO_BITS = 0x7, 0x38, 0x1C0, 0x1A00

BLOCK = 256  # noise samples drawn per refill
IMU_COL, MAG_COL, BARO_COL = 0, imu.NOISE_WIDTH, imu.NOISE_WIDTH + mag.NOISE_WIDTH  # each sensor's first column
N_COLS = BARO_COL + baro.NOISE_WIDTH
N_OUT = 13  # SensorFrame.readings: accel 3, gyro 3, mag 3, pressure, pressure altitude, temperature, fields_updated
GPS_DUE = 8  # sense's flag: the GPS (Python) samples this frame; 1, 2, 4: the IMU's, mag's, baro's noise used up

# the state: biases, held readings, last sample times (µs), next due times (µs)
(ACCEL_BIAS, GYRO_BIAS, MAG_BIAS, BARO_BIAS, HELD_MAG, HELD_BARO, LAST_IMU, LAST_MAG, LAST_BARO, NEXT_MAG, NEXT_BARO,
 NEXT_GPS, N_STATE) = (0, 3, 6, 9, 10, 13, 16, 17, 18, 19, 20, 21, 22)
# the constants: walks, sigmas, the field at home (gauss, NED), home altitude (m MSL), periods (µs)
(ACCEL_WALK, GYRO_WALK, MAG_WALK, BARO_WALK, ACCEL_SIGMA, GYRO_SIGMA, MAG_SIGMA, P_SIGMA, T_SIGMA, FIELD, HOME_ALT,
 MAG_PERIOD, BARO_PERIOD, GPS_PERIOD, N_CONST) = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 13, 14, 15, 16)
BUFFER_SIZE = N_STATE + N_CONST + 3 + N_OUT + BLOCK * N_COLS


@stage
def sensor_views(buf):
    """The suite's buffer as views: (state, constants, noise rows used per sensor (counts as floats), readings out,
    noise blocks BLOCK×N_COLS flat, row after row)."""
    at = N_STATE + N_CONST
    return (buf[0:N_STATE], buf[N_STATE:at], buf[at:at + 3], buf[at + 3:at + 3 + N_OUT],
            buf[at + 3 + N_OUT:at + 3 + N_OUT + BLOCK * N_COLS])


@stage
def take_noise(rows, which, blocks, first_col, width):
    """The next sample's `width` standard normals of a sensor's columns (a view), and whether its block is used up."""
    i = int(rows[which])
    rows[which] = i + 1
    at = i * N_COLS + first_col
    return blocks[at:at + width], i + 1 == BLOCK


@stage
def time_since_if_due(st, next_at, last_at, period_us, t):
    """The schedule whose next time is st[next_at] (µs): if due at t µs, move it on, note t in st[last_at] and return
    the time since the sample before (s); else −1."""
    due = next_due(st[next_at], period_us, t)
    if due == st[next_at]:
        return -1.0
    st[next_at] = due
    dt = (t - st[last_at]) * 1e-6
    st[last_at] = t
    return dt


@stage
def sense(t, x, y, buf):
    """One frame at t µs of the plant's state x and outputs y (sitl/state.py): the IMU, and the magnetometer and
    barometer when due, into the readings out; returns flags: the noise columns to refill before the next call (1 IMU,
    2 mag, 4 baro) and GPS_DUE."""
    st, c, rows, out, blocks = sensor_views(buf)
    refill = 0
    dt = (t - st[LAST_IMU]) * 1e-6
    st[LAST_IMU] = t
    noise, used_up = take_noise(rows, 0, blocks, IMU_COL, imu.NOISE_WIDTH)
    imu.sample((y[0], y[1], y[2]), (x[10], x[11], x[12]), dt, st[ACCEL_BIAS:ACCEL_BIAS + 3],
               st[GYRO_BIAS:GYRO_BIAS + 3], c[ACCEL_WALK], c[GYRO_WALK], c[ACCEL_SIGMA], c[GYRO_SIGMA], noise, out[0:6])
    refill |= 1 if used_up else 0
    fields = ACCEL_BITS | GYRO_BITS
    dt = time_since_if_due(st, NEXT_MAG, LAST_MAG, c[MAG_PERIOD], t)
    if dt >= 0.0:
        noise, used_up = take_noise(rows, 1, blocks, MAG_COL, mag.NOISE_WIDTH)
        mag.sample((x[6], x[7], x[8], x[9]), (c[FIELD], c[FIELD + 1], c[FIELD + 2]), dt, st[MAG_BIAS:MAG_BIAS + 3],
                   c[MAG_WALK], c[MAG_SIGMA], noise, st[HELD_MAG:HELD_MAG + 3])
        refill |= 2 if used_up else 0
        fields |= MAG_BITS
    dt = time_since_if_due(st, NEXT_BARO, LAST_BARO, c[BARO_PERIOD], t)
    if dt >= 0.0:
        noise, used_up = take_noise(rows, 2, blocks, BARO_COL, baro.NOISE_WIDTH)
        baro.sample(c[HOME_ALT] - x[2], dt, st[BARO_BIAS:BARO_BIAS + 1], c[BARO_WALK], c[P_SIGMA], c[T_SIGMA], noise,
                    st[HELD_BARO:HELD_BARO + 3])
        refill |= 4 if used_up else 0
        fields |= BARO_BITS
    for i in range(3):
        out[6 + i] = st[HELD_MAG + i]
        out[9 + i] = st[HELD_BARO + i]
    out[12] = fields
    due = next_due(st[NEXT_GPS], c[GPS_PERIOD], t)
    if due != st[NEXT_GPS]:
        st[NEXT_GPS] = due
        refill |= GPS_DUE
    return refill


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
    each, then static pressure (Pa), pressure altitude (m), temperature (°C) and fields_updated: the list `sense`
    writes. A frame is made 250 times a second on the plant's critical path and mostly read later (the log encodes it
    in idle time), so the named fields are views made on reading.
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


def _period_us(rate_hz: float) -> int:
    return int(round(1e6 / rate_hz))


class SensorSuite:
    """The sensors of one vehicle, their noise from child generators of one injected generator (noise=False: every
    reading is the truth, the GPS still at its rate and latency)."""

    def __init__(self, sensor_tables: dict, home: GeoPoint, rng: np.random.Generator, noise: bool = True,
                 where: str = "sensors", noise_scale: float = 1.0, date: datetime.date | None = None):
        """date: the simulation date, for the earth's field at home (default today UTC)."""
        def cfg(cls, key):
            return scaled(config_from_table(cls, sensor_tables.get(key, {}), f"{where}.{key}"), noise_scale)

        self.imu_config, self.baro_config = cfg(ImuConfig, "imu"), cfg(BaroConfig, "baro")
        self.mag_config, self.gps_config = cfg(MagConfig, "mag"), cfg(GpsConfig, "gps")
        unknown = sorted(set(sensor_tables) - {"imu", "baro", "mag", "gps"})
        if unknown:
            raise UserError(f"{where}.{unknown[0]}: unknown sensor (known: baro, gps, imu, mag)")
        children = rng.spawn(4)
        imu_rng, baro_rng, mag_rng, gps_rng = children if noise else (None,) * 4
        self.home = home
        self.frame = LocalFrame(home)
        self.gps = Gps(self.gps_config, gps_rng, self.frame)
        self._gps_last_us = 0

        self.buffer = np.zeros(BUFFER_SIZE)
        self._bind_views()
        st, c, _, _, _ = sensor_views(self.buffer)
        i, b, m = self.imu_config, self.baro_config, self.mag_config
        st[GYRO_BIAS:GYRO_BIAS + 3] = turn_on_bias(imu_rng, 3, i.gyro_turn_on_bias)
        st[ACCEL_BIAS:ACCEL_BIAS + 3] = turn_on_bias(imu_rng, 3, i.accel_turn_on_bias)
        st[BARO_BIAS] = turn_on_bias(baro_rng, 1, b.pressure_turn_on_bias)[0]
        st[MAG_BIAS:MAG_BIAS + 3] = turn_on_bias(mag_rng, 3, m.turn_on_bias)
        if noise:  # else every walk and σ stays 0: the readings are the truth
            c[ACCEL_WALK], c[GYRO_WALK] = i.accel_random_walk, i.gyro_random_walk
            c[ACCEL_SIGMA] = white_sigma(i.accel_noise_density, i.rate_Hz)
            c[GYRO_SIGMA] = white_sigma(i.gyro_noise_density, i.rate_Hz)
            c[MAG_WALK], c[MAG_SIGMA] = m.random_walk, white_sigma(m.noise_density, m.rate_Hz)
            c[BARO_WALK] = b.pressure_random_walk
            c[P_SIGMA] = white_sigma(b.pressure_noise_density, b.rate_Hz)
            c[T_SIGMA] = white_sigma(b.temperature_noise_density, b.rate_Hz)
        c[FIELD:FIELD + 3] = field_ned_gauss(home.lat_deg, home.lon_deg, home.alt_m, date)
        c[HOME_ALT] = home.alt_m
        c[MAG_PERIOD], c[BARO_PERIOD] = _period_us(m.rate_Hz), _period_us(b.rate_Hz)
        c[GPS_PERIOD] = _period_us(self.gps_config.rate_Hz)
        # each sensor's generator fills its own columns of the noise blocks
        self._sources = [(IMU_COL, imu.NOISE_WIDTH, imu_rng), (MAG_COL, mag.NOISE_WIDTH, mag_rng),
                         (BARO_COL, baro.NOISE_WIDTH, baro_rng)]
        self._refill(7)

    def _bind_views(self) -> None:
        _, _, self._rows, self._out, blocks = sensor_views(self.buffer)
        self._blocks = blocks.reshape((BLOCK, N_COLS))  # a view, for the refills

    def __getstate__(self) -> dict:  # a copy (copy.deepcopy, pickle) has views into its own buffer
        return {k: v for k, v in self.__dict__.items() if k not in ("_rows", "_out", "_blocks")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_views()

    # --- the suite's state, for reading ---------------------------------------------------------------------------
    @property
    def field_ned(self) -> tuple[float, float, float]:
        """The earth's field at home (gauss, NED) that the magnetometer measures."""
        return tuple(self.buffer[N_STATE + FIELD:N_STATE + FIELD + 3].tolist())

    @property
    def accel_bias(self) -> np.ndarray:
        return self.buffer[ACCEL_BIAS:ACCEL_BIAS + 3]

    @property
    def gyro_bias(self) -> np.ndarray:
        return self.buffer[GYRO_BIAS:GYRO_BIAS + 3]

    def _refill(self, which: int) -> None:
        for k, (col, width, rng) in enumerate(self._sources):  # bits 1, 2, 4
            if which & (1 << k):
                if rng is not None:
                    self._blocks[:, col:col + width] = rng.standard_normal((BLOCK, width))
                self._rows[k] = 0

    def _after_sense(self, time_us: int, x, flags: int) -> None:
        """What a sample's flags ask for: the GPS's sample, new noise for the columns used up."""
        if flags & GPS_DUE:
            dt = (time_us - self._gps_last_us) * 1e-6
            self._gps_last_us = time_us
            self.gps.sample(time_us, x[0:3], x[3:6], dt)
        self._refill(flags)

    def sample(self, truth: Truth) -> SensorFrame:
        """The sensor frame of a true state (`sense` as plain Python: for tests and tools, not the frame loop)."""
        t = truth.time_us
        x = np.zeros(13)
        x[0:3], x[3:6], x[6:10], x[10:13] = truth.position_ned, truth.velocity_ned, truth.attitude, truth.body_rates
        flags = sense(t, x, np.asarray(truth.specific_force, dtype=float), self.buffer)
        if flags:
            self._after_sense(t, x, flags)
        return SensorFrame(t, self._out.tolist(), self.gps.ready(t))

    def sample_plant(self, time_us: int, plant) -> SensorFrame:
        """The sensor frame of the plant's state as it is (its outputs evaluated in still air) at time_us µs."""
        return self.frame_stepper(plant, 0)(np.zeros(3), time_us)

    def frame_stepper(self, plant, n_steps: int):
        """A function (wind_ned, time_us) → SensorFrame: n_steps of the plant's physics with wind_ned held, then the
        sensor frame of the new state at time_us, in one compiled call (sitl.step.frame). The HIL server calls it once
        a frame: what it needs is bound here, not looked up per call."""
        from sitl.step import frame

        plant_buf, x, out, gps, after, buf = plant.buffer, plant.x, self._out, self.gps, self._after_sense, self.buffer

        def step_frame(wind_ned, time_us: int) -> SensorFrame:
            flags = frame(plant_buf, wind_ned, n_steps, plant.steps * plant.dt, buf, time_us)
            plant.steps += n_steps
            if flags:
                after(time_us, x, flags)
            return SensorFrame(time_us, out.tolist(), gps.ready(time_us))

        return step_frame
