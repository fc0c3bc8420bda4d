"""The complementary estimator's 250 Hz part (`_propagate`: attitude and the position/velocity prediction), compiled.

Same equations, same order of floating-point operations as complementary.py, so the estimate is the same to the last
bit (tests/test_estimator_fast.py holds them together over a noisy flight). Read complementary.py for the filter;
this file only trades readability for speed. Everything that runs at a lower rate (barometer, GPS, alignment) stays
the readable Python code: it reads and writes the compiled part's state through the same names (`q`, `bias`,
`force_integral`, `axes[i].error`, ...), which here are views into one state array.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from autopilot.estimator.complementary import (ALIGN_TIME_US, G, SENSOR_TIMEOUT_US, AxisFilter,
                                               ComplementaryEstimator)

# state vector: attitude, gyro bias, ∫R·f dt, then per NED axis the AxisFilter fields in their slot order
S_Q, S_BIAS, S_FORCE, S_AXES = 0, 4, 7, 10
AXIS_FIELDS = AxisFilter.__slots__  # base, correction, velocity, accel_correction, error, k1, k2, k3
AXIS_SIZE = len(AXIS_FIELDS)
N_STATE = S_AXES + 3 * AXIS_SIZE
# input vector
(I_DT, I_ACC, I_GYRO, I_HAS_TILT, I_TILT, I_HAS_MAG, I_MAG, I_KP_ACC, I_KI_ACC, I_KP_MAG, I_DECLINATION,
 N_INPUTS) = (0, 1, 4, 7, 8, 11, 12, 15, 16, 17, 18, 19)
# output vector: bias-corrected rates, acceleration, position, velocity (NED)
O_RATES, O_ACC, O_POS, O_VEL, N_OUT = 0, 3, 6, 9, 12


@numba.njit(cache=True)
def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@numba.njit(cache=True)
def propagate(st, inp, out):
    dt = inp[I_DT]
    ax, ay, az = inp[I_ACC], inp[I_ACC + 1], inp[I_ACC + 2]
    gx, gy, gz = inp[I_GYRO], inp[I_GYRO + 1], inp[I_GYRO + 2]
    w, x, y, z = st[S_Q], st[S_Q + 1], st[S_Q + 2], st[S_Q + 3]
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    cx = cy = cz = 0.0
    if inp[I_HAS_TILT] > 0.5:
        ex, ey, ez = inp[I_TILT], inp[I_TILT + 1], inp[I_TILT + 2]
        cx = r00 * ex + r10 * ey + r20 * ez
        cy = r01 * ex + r11 * ey + r21 * ez
        cz = r02 * ex + r12 * ey + r22 * ez
    else:
        norm_a = math.sqrt(ax * ax + ay * ay + az * az)
        if norm_a > 1e-3:
            weight = max(0.0, 1.0 - abs(norm_a - G) / (0.1 * G))
            ex, ey, ez = -r20, -r21, -r22
            mx_, my_, mz_ = ax / norm_a, ay / norm_a, az / norm_a
            cx = weight * (my_ * ez - mz_ * ey)
            cy = weight * (mz_ * ex - mx_ * ez)
            cz = weight * (mx_ * ey - my_ * ex)
    ki = inp[I_KI_ACC]
    if cx != 0.0 or cy != 0.0 or cz != 0.0:
        if ki > 0:
            st[S_BIAS] -= ki * cx * dt
            st[S_BIAS + 1] -= ki * cy * dt
            st[S_BIAS + 2] -= ki * cz * dt
    kp = inp[I_KP_ACC]
    c0, c1, c2 = kp * cx, kp * cy, kp * cz
    if inp[I_HAS_MAG] > 0.5:
        mx, my, mz = inp[I_MAG], inp[I_MAG + 1], inp[I_MAG + 2]
        hx = r00 * mx + r01 * my + r02 * mz
        hy = r10 * mx + r11 * my + r12 * mz
        heading_error = _wrap(math.atan2(hy, hx) - inp[I_DECLINATION])
        wz = -inp[I_KP_MAG] * heading_error
        c0 += r20 * wz
        c1 += r21 * wz
        c2 += r22 * wz
    wx, wy, wz = gx - st[S_BIAS], gy - st[S_BIAS + 1], gz - st[S_BIAS + 2]
    out[O_RATES], out[O_RATES + 1], out[O_RATES + 2] = wx, wy, wz
    wx, wy, wz = wx + c0, wy + c1, wz + c2
    h = 0.5 * dt
    qw = w - h * (x * wx + y * wy + z * wz)
    qx = x + h * (w * wx + y * wz - z * wy)
    qy = y + h * (w * wy - x * wz + z * wx)
    qz = z + h * (w * wz + x * wy - y * wx)
    n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    w, x, y, z = qw * n, qx * n, qy * n, qz * n
    st[S_Q], st[S_Q + 1], st[S_Q + 2], st[S_Q + 3] = w, x, y, z

    # position/velocity prediction with the NED acceleration
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    an = r00 * ax + r01 * ay + r02 * az
    ae = r10 * ax + r11 * ay + r12 * az
    ad = r20 * ax + r21 * ay + r22 * az
    st[S_FORCE] += an * dt
    st[S_FORCE + 1] += ae * dt
    st[S_FORCE + 2] += ad * dt
    ad += G
    for k in range(3):
        a = S_AXES + k * AXIS_SIZE
        accel = an if k == 0 else ae if k == 1 else ad
        e = st[a + 4]
        st[a + 3] += e * st[a + 7] * dt
        st[a + 2] += e * st[a + 6] * dt
        st[a + 1] += e * st[a + 5] * dt
        dv = (accel + st[a + 3]) * dt
        st[a] += (st[a + 2] + 0.5 * dv) * dt
        st[a + 2] += dv
        out[O_ACC + k] = accel + st[a + 3]
        out[O_POS + k] = st[a] + st[a + 1]
        out[O_VEL + k] = st[a + 2]


def _state_slice(start: int, size: int, as_type=None):
    """A property over a slice of the compiled estimator's state, by the name the readable code uses."""
    def get(self):
        values = self._st[start:start + size].tolist()
        return values if as_type is None else as_type(values)

    def put(self, value) -> None:
        self._st[start:start + size] = value
    return property(get, put)


def _axis_field(k: int):
    """Field k of an ArrayAxis (in AXIS_FIELDS order), in the state array."""
    def get(self) -> float:
        return float(self._st[self._at + k])

    def put(self, value: float) -> None:
        self._st[self._at + k] = value
    return property(get, put)


class ArrayAxis(AxisFilter):
    """An AxisFilter whose fields live in the compiled estimator's state (the Python code at low rates uses it)."""

    __slots__ = ("_st", "_at")

    def __init__(self, state: np.ndarray, axis: int):
        self._st, self._at = state, S_AXES + axis * AXIS_SIZE


for _k, _name in enumerate(AXIS_FIELDS):  # over the slots of the same names
    setattr(ArrayAxis, _name, _axis_field(_k))


class FastComplementaryEstimator(ComplementaryEstimator):
    """ComplementaryEstimator with _propagate compiled; the same estimate, bit for bit."""

    def __init__(self, params) -> None:
        self._st = np.zeros(N_STATE)  # before the base class sets q, bias and the axes through the properties below
        self._inp, self._out = np.zeros(N_INPUTS), np.zeros(N_OUT)
        super().__init__(params)
        readable = self.axes
        self.axes = [ArrayAxis(self._st, k) for k in range(3)]
        for fast, axis in zip(self.axes, readable):
            for name in AXIS_FIELDS:
                setattr(fast, name, getattr(axis, name))
        propagate(self._st.copy(), self._inp.copy(), self._out.copy())  # compile (or load the cache) now

    # the compiled part's state, under the names the readable code uses
    q = _state_slice(S_Q, 4)
    bias = _state_slice(S_BIAS, 3)
    force_integral = _state_slice(S_FORCE, 3, tuple)

    def _propagate(self, t: int, dt: float, ax: float, ay: float, az: float, gx: float, gy: float, gz: float) -> None:
        est, tilt, mag = self.estimate, self.tilt_error, self.mag
        has_mag = mag is not None and t - self.mag_us < SENSOR_TIMEOUT_US
        self._inp[:] = (dt, ax, ay, az, gx, gy, gz, tilt is not None, *(tilt or (0.0, 0.0, 0.0)), has_mag,
                        *(mag if has_mag else (0.0, 0.0, 0.0)), self.kp_acc, self.ki_acc, self.kp_mag,
                        self.declination)
        propagate(self._st, self._inp, self._out)
        o = self._out.tolist()
        s = self._st[S_Q:S_AXES].tolist()
        est.rates = o[O_RATES:O_RATES + 3]
        est.q = s[S_Q:S_Q + 4]
        est.specific_force = [ax, ay, az]
        est.imu_ok = True
        est.attitude_ok = t - self.aligned_at > ALIGN_TIME_US
        est.acceleration = o[O_ACC:O_ACC + 3]
        est.position = position = o[O_POS:O_POS + 3]
        est.velocity = o[O_VEL:O_VEL + 3]
        est.time_us = t
        self.history.append((t, *position, tuple(s[S_FORCE:S_FORCE + 3])))
