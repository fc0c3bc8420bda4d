"""The sensor suite's 250 Hz part (IMU, magnetometer, barometer) in one numba-compiled call per frame.

`FastSensorSuite` is a `SensorSuite` whose `sample_plant` reads the plant's state and outputs directly and runs the
readable models' arithmetic, in the same order, on arrays: same biases and random walks, the same noise numbers (drawn
from each sensor's own generator 256 samples at a time, as `NormalBlocks` does), the same schedules. The GPS, at
10 Hz with its latency queue, stays the reference model. tests/test_sensors_fast.py holds the two to the same frames.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sitl import atmosphere
from sitl.sensors.suite import ACCEL_BITS, BARO_BITS, GYRO_BITS, MAG_BITS, SensorFrame, SensorSuite

BLOCK = 256  # noise samples drawn per refill, as NormalBlocks
IMU_COLS, MAG_COLS, BARO_COLS = slice(0, 12), slice(12, 18), slice(18, 21)  # of the one noise block array

# the state vector: biases, held readings, last sample times, next due times
(BA, BG, BM, BP, HELD_MAG, HELD_BARO, LAST_IMU, LAST_MAG, LAST_BARO, NEXT_MAG, NEXT_BARO, N_STATE) = (
    0, 3, 6, 9, 10, 13, 16, 17, 18, 19, 20, 21)
# the constants: noise on, walks, sigmas, field, home altitude, schedule periods
(NOISE, ACC_WALK, GYRO_WALK, MAG_WALK, BARO_WALK, ACC_SIGMA, GYRO_SIGMA, MAG_SIGMA, P_SIGMA, T_SIGMA, FIELD, HOME_ALT,
 MAG_PERIOD, BARO_PERIOD, N_CONST) = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 13, 14, 15, 16)
P0, T0, LAPSE, EXPONENT = (atmosphere.SEA_LEVEL_PRESSURE_PA, atmosphere.SEA_LEVEL_TEMPERATURE_K,
                           atmosphere.LAPSE_RATE_K_M, atmosphere._EXPONENT)


@numba.njit(cache=True)
def _due(st, k, period, t):
    """sitl.sensors.base.Schedule.due, on st[k]."""
    if t < st[k]:
        return False
    st[k] += period * max(1.0, (t - st[k]) // period + 1.0)
    return True


@numba.njit(cache=True)
def _walk(st, k, n, walk, dt, blk, row, col):
    """DriftingBias.step for n axes at st[k:k+n], from blk[row, col:col+n]."""
    if walk > 0 and dt > 0:
        g = walk * math.sqrt(dt)
        for a in range(n):
            st[k + a] = st[k + a] + g * blk[row, col + a]


@numba.njit(cache=True)
def sense(t, x, y, st, c, blk, rows, out):
    """One frame's IMU, and the magnetometer and barometer when due, into out (accel 3, gyro 3, mag 3, pressure,
    pressure altitude, temperature, fields_updated). Returns which noise columns need new rows (1 IMU, 2 mag,
    4 baro) before the next call."""
    noise = c[NOISE] > 0.5
    refill = 0
    fx, fy, fz, wx, wy, wz = y[0], y[1], y[2], x[10], x[11], x[12]
    dt = (t - st[LAST_IMU]) * 1e-6
    st[LAST_IMU] = t
    if noise:
        i = rows[0]
        _walk(st, BA, 3, c[ACC_WALK], dt, blk, i, 0)
        _walk(st, BG, 3, c[GYRO_WALK], dt, blk, i, 6)
        sa, sg = c[ACC_SIGMA], c[GYRO_SIGMA]
        out[0] = fx + st[BA] + sa * blk[i, 3]
        out[1] = fy + st[BA + 1] + sa * blk[i, 4]
        out[2] = fz + st[BA + 2] + sa * blk[i, 5]
        out[3] = wx + st[BG] + sg * blk[i, 9]
        out[4] = wy + st[BG + 1] + sg * blk[i, 10]
        out[5] = wz + st[BG + 2] + sg * blk[i, 11]
        rows[0] = i + 1
        if rows[0] == blk.shape[0]:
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
            i = rows[1]
            _walk(st, BM, 3, c[MAG_WALK], dt, blk, i, 12)
            s = c[MAG_SIGMA]
            mx = mx + st[BM] + s * blk[i, 15]
            my = my + st[BM + 1] + s * blk[i, 16]
            mz = mz + st[BM + 2] + s * blk[i, 17]
            rows[1] = i + 1
            if rows[1] == blk.shape[0]:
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
            i = rows[2]
            _walk(st, BP, 1, c[BARO_WALK], dt, blk, i, 18)
            pressure += st[BP] + c[P_SIGMA] * blk[i, 19]
            temperature += c[T_SIGMA] * blk[i, 20]
            rows[2] = i + 1
            if rows[2] == blk.shape[0]:
                refill |= 4
        st[HELD_BARO] = pressure
        st[HELD_BARO + 1] = (T0 / LAPSE) * (1 - (pressure / P0) ** (1 / EXPONENT))
        st[HELD_BARO + 2] = temperature
        fields |= BARO_BITS
    out[6], out[7], out[8] = st[HELD_MAG], st[HELD_MAG + 1], st[HELD_MAG + 2]
    out[9], out[10], out[11] = st[HELD_BARO], st[HELD_BARO + 1], st[HELD_BARO + 2]
    out[12] = fields
    return refill


class FastSensorSuite(SensorSuite):
    """SensorSuite with IMU, magnetometer and barometer compiled (see the module doc); use sample_plant only."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        imu, mag, baro = self.imu, self.mag, self.baro
        c = np.zeros(N_CONST)
        c[NOISE] = 1.0 if imu.noise is not None else 0.0
        c[ACC_WALK], c[GYRO_WALK] = imu.accel_bias.walk, imu.gyro_bias.walk
        c[MAG_WALK], c[BARO_WALK] = mag.bias.walk, baro.bias.walk
        c[ACC_SIGMA], c[GYRO_SIGMA], c[MAG_SIGMA] = imu.accel_sigma, imu.gyro_sigma, mag.sigma
        c[P_SIGMA], c[T_SIGMA] = baro.pressure_sigma, baro.temperature_sigma
        c[FIELD:FIELD + 3] = mag.field_ned
        c[HOME_ALT] = self.home.alt_m
        c[MAG_PERIOD], c[BARO_PERIOD] = self._mag_due.period_us, self._baro_due.period_us
        self._const = c
        st = np.zeros(N_STATE)
        st[BA:BA + 3], st[BG:BG + 3] = imu.accel_bias.value, imu.gyro_bias.value
        st[BM:BM + 3], st[BP] = mag.bias.value, baro.bias.value[0]
        self._state = st
        # the reference models' generators, read from here on by this suite alone
        self._generators = [(IMU_COLS, imu.noise), (MAG_COLS, mag.noise), (BARO_COLS, baro.noise)]
        self._blocks = np.zeros((BLOCK, 21))
        self._rows = np.zeros(3, dtype=np.int64)
        self._out = np.zeros(13)
        if c[NOISE]:
            self._refill(7)

    def _refill(self, which: int) -> None:
        for k, (cols, source) in enumerate(self._generators):
            if which & (1 << k):
                self._blocks[:, cols] = source.rng.standard_normal((BLOCK, source.width))
                self._rows[k] = 0

    def sample(self, truth):
        raise TypeError("FastSensorSuite samples the plant itself: call sample_plant(time_us, plant)")

    def sample_plant(self, time_us: int, plant) -> SensorFrame:
        x = plant.x
        refill = sense(time_us, x, plant.y, self._state, self._const, self._blocks, self._rows, self._out)
        if refill:
            self._refill(refill)
        o = self._out.tolist()
        if self._gps_due.due(time_us):
            self.gps.sample(time_us, x[0:3], x[3:6], self._dt("gps", time_us))
        return SensorFrame(time_us, (o[0], o[1], o[2]), (o[3], o[4], o[5]), (o[6], o[7], o[8]), o[9], o[10], o[11],
                           int(o[12]), self.gps.ready(time_us))
