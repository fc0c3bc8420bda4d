"""The sensor suite's 250 Hz part (IMU, magnetometer, barometer) in one numba-compiled call per frame.

`FastSensorSuite` is a `SensorSuite` whose `sample_plant` reads the plant's state and outputs directly and runs the
readable models' arithmetic, in the same order, on arrays: same biases and random walks, the same noise numbers (drawn
from each sensor's own generator 256 samples at a time, as `NormalBlocks` does), the same schedules. The GPS, at
10 Hz with its latency queue, stays the reference model. tests/test_sensors_fast.py holds the two to the same frames.

All the suite's arrays live in one (see unpack_buffer), so that a call passes one array for them; `frame_stepper`
steps a fast plant and samples it in one compiled call a frame (sitl.fast.advance_and_sense).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from quadsitl.compiled import borrow
from quadsitl import atmosphere
from sitl.sensors.suite import ACCEL_BITS, BARO_BITS, GYRO_BITS, MAG_BITS, SensorFrame, SensorSuite

BLOCK = 256  # noise samples drawn per refill, as NormalBlocks
IMU_COLS, MAG_COLS, BARO_COLS = slice(0, 12), slice(12, 18), slice(18, 21)  # of the one noise block array
N_COLS = BARO_COLS.stop  # the noise block's width
N_OUT = 13  # SensorFrame.readings: accel 3, gyro 3, mag 3, pressure, pressure altitude, temperature, fields_updated

# the state vector: biases, held readings, last sample times, next due times
(BA, BG, BM, BP, HELD_MAG, HELD_BARO, LAST_IMU, LAST_MAG, LAST_BARO, NEXT_MAG, NEXT_BARO, NEXT_GPS, N_STATE) = (
    0, 3, 6, 9, 10, 13, 16, 17, 18, 19, 20, 21, 22)
# the constants: noise on, walks, sigmas, field, home altitude, schedule periods
(NOISE, ACC_WALK, GYRO_WALK, MAG_WALK, BARO_WALK, ACC_SIGMA, GYRO_SIGMA, MAG_SIGMA, P_SIGMA, T_SIGMA, FIELD, HOME_ALT,
 MAG_PERIOD, BARO_PERIOD, GPS_PERIOD, N_CONST) = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 13, 14, 15, 16, 17)
GPS_DUE = 8  # sense's flag: the GPS (Python, sitl.sensors.gps) samples this frame
P0, T0, LAPSE, EXPONENT = (atmosphere.SEA_LEVEL_PRESSURE_PA, atmosphere.SEA_LEVEL_TEMPERATURE_K,
                           atmosphere.LAPSE_RATE_K_M, atmosphere._EXPONENT)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _due(st, k, period, t):
    """sitl.sensors.base.Schedule.due, on st[k]."""
    if t < st[k]:
        return False
    st[k] += period * max(1.0, (t - st[k]) // period + 1.0)
    return True


@numba.njit(cache=True, error_model="numpy", inline="always")
def _walk(st, k, n, walk, dt, noise, col):
    """DriftingBias.step for n axes at st[k:k+n], from noise[col:col+n]."""
    if walk > 0 and dt > 0:
        g = walk * math.sqrt(dt)
        for a in range(n):
            st[k + a] = st[k + a] + g * noise[col + a]


@numba.njit(cache=True, error_model="numpy")
def unpack_buffer(buf):
    """The suite's arrays, as views into its one buffer: (state, constants, noise rows read, out, noise blocks
    BLOCK×N_COLS flat, row after row: a reshape is a call that costs more than a frame's arithmetic on it). The rows
    read are counts kept as floats. Called from Python too."""
    at = N_STATE + N_CONST
    return (buf[0:N_STATE], buf[N_STATE:at], buf[at:at + 3], buf[at + 3:at + 3 + N_OUT],
            buf[at + 3 + N_OUT:at + 3 + N_OUT + BLOCK * N_COLS])


BUFFER_SIZE = N_STATE + N_CONST + 3 + N_OUT + BLOCK * N_COLS


@numba.njit(cache=True, error_model="numpy")
def sense_buffer(t, x, y, buf):
    """sense() on the suite's buffer; borrowed (quadsitl.compiled)."""
    x, y, buf = borrow(x), borrow(y), borrow(buf)
    st, c, rows, out, blk = unpack_buffer(buf)
    return sense(t, x, y, st, c, blk, rows, out)


@numba.njit(cache=True, error_model="numpy", inline="always")
def sense(t, x, y, st, c, blk, rows, out):
    """One frame's IMU, and the magnetometer and barometer when due, into out (N_OUT). Returns flags: which noise
    columns need new rows before the next call (1 IMU, 2 mag, 4 baro), and GPS_DUE."""
    noise = c[NOISE] > 0.5
    refill = 0
    fx, fy, fz, wx, wy, wz = y[0], y[1], y[2], x[10], x[11], x[12]
    dt = (t - st[LAST_IMU]) * 1e-6
    st[LAST_IMU] = t
    if noise:
        i = int(rows[0])
        row = blk[i * N_COLS:(i + 1) * N_COLS]
        _walk(st, BA, 3, c[ACC_WALK], dt, row, 0)
        _walk(st, BG, 3, c[GYRO_WALK], dt, row, 6)
        sa, sg = c[ACC_SIGMA], c[GYRO_SIGMA]
        out[0] = fx + st[BA] + sa * row[3]
        out[1] = fy + st[BA + 1] + sa * row[4]
        out[2] = fz + st[BA + 2] + sa * row[5]
        out[3] = wx + st[BG] + sg * row[9]
        out[4] = wy + st[BG + 1] + sg * row[10]
        out[5] = wz + st[BG + 2] + sg * row[11]
        rows[0] = i + 1
        if i + 1 == BLOCK:
            refill |= 1
    else:
        out[0], out[1], out[2], out[3], out[4], out[5] = fx, fy, fz, wx, wy, wz
    fields = ACCEL_BITS | GYRO_BITS
    if _due(st, NEXT_MAG, c[MAG_PERIOD], t):
        dt = (t - st[LAST_MAG]) * 1e-6
        st[LAST_MAG] = t
        w, qx, qy, qz = x[6], x[7], x[8], x[9]
        vn, ve, vd = c[FIELD], c[FIELD + 1], c[FIELD + 2]
        mx = (1 - 2 * (qy * qy + qz * qz)) * vn + 2 * (qx * qy + w * qz) * ve + 2 * (qx * qz - w * qy) * vd
        my = 2 * (qx * qy - w * qz) * vn + (1 - 2 * (qx * qx + qz * qz)) * ve + 2 * (qy * qz + w * qx) * vd
        mz = 2 * (qx * qz + w * qy) * vn + 2 * (qy * qz - w * qx) * ve + (1 - 2 * (qx * qx + qy * qy)) * vd
        if noise:
            i = int(rows[1])
            row = blk[i * N_COLS:(i + 1) * N_COLS]
            _walk(st, BM, 3, c[MAG_WALK], dt, row, 12)
            s = c[MAG_SIGMA]
            mx = mx + st[BM] + s * row[15]
            my = my + st[BM + 1] + s * row[16]
            mz = mz + st[BM + 2] + s * row[17]
            rows[1] = i + 1
            if i + 1 == BLOCK:
                refill |= 2
        st[HELD_MAG], st[HELD_MAG + 1], st[HELD_MAG + 2] = mx, my, mz
        fields |= MAG_BITS
    if _due(st, NEXT_BARO, c[BARO_PERIOD], t):
        dt = (t - st[LAST_BARO]) * 1e-6
        st[LAST_BARO] = t
        alt = c[HOME_ALT] - x[2]
        temperature_k = T0 - LAPSE * alt
        pressure = P0 * (temperature_k / T0) ** EXPONENT
        temperature = temperature_k - 273.15
        if noise:
            i = int(rows[2])
            row = blk[i * N_COLS:(i + 1) * N_COLS]
            _walk(st, BP, 1, c[BARO_WALK], dt, row, 18)
            pressure += st[BP] + c[P_SIGMA] * row[19]
            temperature += c[T_SIGMA] * row[20]
            rows[2] = i + 1
            if i + 1 == BLOCK:
                refill |= 4
        st[HELD_BARO] = pressure
        st[HELD_BARO + 1] = (T0 / LAPSE) * (1 - (pressure / P0) ** (1 / EXPONENT))
        st[HELD_BARO + 2] = temperature
        fields |= BARO_BITS
    out[6], out[7], out[8] = st[HELD_MAG], st[HELD_MAG + 1], st[HELD_MAG + 2]
    out[9], out[10], out[11] = st[HELD_BARO], st[HELD_BARO + 1], st[HELD_BARO + 2]
    out[12] = fields
    if _due(st, NEXT_GPS, c[GPS_PERIOD], t):
        refill |= GPS_DUE
    return refill


class FastSensorSuite(SensorSuite):
    """SensorSuite with IMU, magnetometer and barometer compiled (see the module doc); use sample_plant only."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        imu, mag, baro = self.imu, self.mag, self.baro
        self._buffer = np.zeros(BUFFER_SIZE)
        st, c, self._rows, self._out, blocks = unpack_buffer(self._buffer)
        self._blocks = blocks.reshape((BLOCK, N_COLS))  # a view, for the refills
        c[NOISE] = 1.0 if imu.noise is not None else 0.0
        c[ACC_WALK], c[GYRO_WALK] = imu.accel_bias.walk, imu.gyro_bias.walk
        c[MAG_WALK], c[BARO_WALK] = mag.bias.walk, baro.bias.walk
        c[ACC_SIGMA], c[GYRO_SIGMA], c[MAG_SIGMA] = imu.accel_sigma, imu.gyro_sigma, mag.sigma
        c[P_SIGMA], c[T_SIGMA] = baro.pressure_sigma, baro.temperature_sigma
        c[FIELD:FIELD + 3] = mag.field_ned
        c[HOME_ALT] = self.home.alt_m
        c[MAG_PERIOD], c[BARO_PERIOD] = self._mag_due.period_us, self._baro_due.period_us
        c[GPS_PERIOD] = self._gps_due.period_us
        st[BA:BA + 3], st[BG:BG + 3] = imu.accel_bias.value, imu.gyro_bias.value
        st[BM:BM + 3], st[BP] = mag.bias.value, baro.bias.value[0]
        # the reference models' generators, read from here on by this suite alone
        self._generators = [(IMU_COLS, imu.noise), (MAG_COLS, mag.noise), (BARO_COLS, baro.noise)]
        if c[NOISE]:
            self._refill(7)

    def _refill(self, which: int) -> None:
        for k, (cols, source) in enumerate(self._generators):  # bits 1, 2, 4
            if which & (1 << k):
                self._blocks[:, cols] = source.rng.standard_normal((BLOCK, source.width))
                self._rows[k] = 0

    def sample(self, truth):
        raise TypeError("FastSensorSuite samples the plant itself: call sample_plant(time_us, plant)")

    def sample_plant(self, time_us: int, plant) -> SensorFrame:
        flags = sense_buffer(time_us, plant.x, plant.y, self._buffer)
        if flags:
            self._after_sample(time_us, plant.x, flags)
        return SensorFrame(time_us, self._out.tolist(), self.gps.ready(time_us))

    def frame_stepper(self, plant, n_steps: int):
        if plant.backend != "fast":
            return super().frame_stepper(plant, n_steps)
        step_and_sense = plant.sensing_stepper(n_steps, self._buffer)
        x, out, gps, after = plant.x, self._out, self.gps, self._after_sample

        def step_frame(wind_ned, time_us: int) -> SensorFrame:  # sample_plant's end, names bound: 250 times a second
            flags = step_and_sense(wind_ned, time_us)
            if flags:
                after(time_us, x, flags)
            return SensorFrame(time_us, out.tolist(), gps.ready(time_us))

        return step_frame

    def _after_sample(self, time_us: int, x, flags: int) -> None:
        """What a sample's flags ask for: the GPS's sample, new noise for the columns used up."""
        if flags & GPS_DUE:
            self.gps.sample(time_us, x[0:3], x[3:6], self._dt("gps", time_us))
        self._refill(flags)
