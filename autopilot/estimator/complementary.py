"""Complementary-filter estimator: attitude from gyro + accelerometer + magnetometer, position and velocity from the
accelerometer corrected by the barometer (vertical) and GPS (horizontal).

- Attitude: Mahony's explicit complementary filter with gyro bias estimation. The accelerometer is compared with the
  specific force expected from the GPS-derived acceleration (as ArduPilot's DCM does), so manoeuvres do not pull the
  horizon; the magnetometer corrects heading only, against the declination at the first GPS fix (World Magnetic Model
  for the autopilot's own UTC date, quadsitl.magfield).
- Position/velocity: per axis, the third-order complementary filter of ArduPilot's AP_InertialNav (gains 3/τ, 3/τ²,
  1/τ³), with delayed GPS compared against the position history at the time of the fix.
The 250 Hz prediction (`predict`, the estimator's one compiled kernel, quadsitl.compiled) is one implementation in
small stage functions on one state array, with the shared core's rotations (quadsitl.rotations); under
NUMBA_DISABLE_JIT=1 the same source runs as plain Python. The barometer, GPS and alignment, at lower rates, are plain
Python methods reading and writing that array.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from autopilot.estimator.base import Estimator
from quadsitl.atmosphere import STANDARD_GRAVITY, altitude_from_pressure_m
from quadsitl.geodesy import GeoPoint, LocalFrame
from quadsitl.magfield import declination_rad, today_utc, within_span
from quadsitl.compiled import borrow, kernel, stage
from quadsitl.rotations import quat_from_euler, quat_multiply, rotation_matrix, wrap_pi

G = STANDARD_GRAVITY
BARO_ZERO_SAMPLES = 25
ALIGN_TIME_US = 2_000_000
ORIGIN_SETTLE_US = 2_000_000
GPS_TIMEOUT_US = 1_000_000
SENSOR_TIMEOUT_US = 500_000


# the state array: attitude, gyro bias, ∫R·f dt (NED), then one row per NED axis of the position filter
S_Q, S_BIAS, S_FORCE, S_AXES = 0, 4, 7, 10
# a position-filter row (AP_InertialNav's third-order complementary filter): position = base + correction
BASE, CORRECTION, VELOCITY, ACCEL_CORRECTION, ERROR, K1, K2, K3, AXIS_SIZE = range(9)
N_STATE = S_AXES + 3 * AXIS_SIZE
# the prediction's inputs: dt, the IMU sample, the corrections available (GPS tilt, magnetometer) and the gains
(I_DT, I_ACC, I_GYRO, I_HAS_TILT, I_TILT, I_HAS_MAG, I_MAG, I_KP_ACC, I_KI_ACC, I_KP_MAG, I_DECLINATION,
 N_INPUTS) = (0, 1, 4, 7, 8, 11, 12, 15, 16, 17, 18, 19)
# and outputs: bias-corrected rates, kinematic acceleration, position, velocity (NED)
O_RATES, O_ACC, O_POS, O_VEL, N_OUT = 0, 3, 6, 9, 12


@stage
def tilt_error_body(st, inp):
    """The attitude error to correct, body axes: with GPS, the error its velocity changes showed (NED, see
    ComplementaryEstimator._gps_tilt_error) rotated into the body; without, the accelerometer against −g, weighted
    down when it reads anything but 1 g."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation_matrix(st[S_Q], st[S_Q + 1], st[S_Q + 2], st[S_Q + 3])
    if inp[I_HAS_TILT] != 0.0:
        ex, ey, ez = inp[I_TILT], inp[I_TILT + 1], inp[I_TILT + 2]
        return r00 * ex + r10 * ey + r20 * ez, r01 * ex + r11 * ey + r21 * ez, r02 * ex + r12 * ey + r22 * ez
    ax, ay, az = inp[I_ACC], inp[I_ACC + 1], inp[I_ACC + 2]
    norm_a = math.sqrt(ax * ax + ay * ay + az * az)
    if norm_a <= 1e-3:
        return 0.0, 0.0, 0.0
    weight = max(0.0, 1.0 - abs(norm_a - G) / (0.1 * G))
    ex, ey, ez = -r20, -r21, -r22  # Rᵀ·(0, 0, −1)
    mx, my, mz = ax / norm_a, ay / norm_a, az / norm_a
    return weight * (my * ez - mz * ey), weight * (mz * ex - mx * ez), weight * (mx * ey - my * ex)


@stage
def heading_correction_body(st, inp):
    """The magnetometer's heading error as a rotation rate about world z, in body axes (−kp·error·Rᵀ·ẑ)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation_matrix(st[S_Q], st[S_Q + 1], st[S_Q + 2], st[S_Q + 3])
    mx, my, mz = inp[I_MAG], inp[I_MAG + 1], inp[I_MAG + 2]
    error = wrap_pi(math.atan2(r10 * mx + r11 * my + r12 * mz, r00 * mx + r01 * my + r02 * mz) - inp[I_DECLINATION])
    wz = -inp[I_KP_MAG] * error
    return r20 * wz, r21 * wz, r22 * wz


@stage
def integrate_attitude(st, wx, wy, wz, dt):
    """q ← normalize(q + ½·q⊗(0, ω)·dt)."""
    w, x, y, z = st[S_Q], st[S_Q + 1], st[S_Q + 2], st[S_Q + 3]
    h = 0.5 * dt
    qw, qx = w - h * (x * wx + y * wy + z * wz), x + h * (w * wx + y * wz - z * wy)
    qy, qz = y + h * (w * wy - x * wz + z * wx), z + h * (w * wz + x * wy - y * wx)
    n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    st[S_Q], st[S_Q + 1], st[S_Q + 2], st[S_Q + 3] = qw * n, qx * n, qy * n, qz * n


@stage
def axis_filter_step(st, k, accel, dt):
    """One step of NED axis k's filter: the error feeds position, velocity and acceleration (gains 3/τ, 3/τ², 1/τ³),
    then the corrected acceleration is integrated."""
    a = S_AXES + k * AXIS_SIZE
    e = st[a + ERROR]
    st[a + ACCEL_CORRECTION] += e * st[a + K3] * dt
    st[a + VELOCITY] += e * st[a + K2] * dt
    st[a + CORRECTION] += e * st[a + K1] * dt
    dv = (accel + st[a + ACCEL_CORRECTION]) * dt
    st[a + BASE] += (st[a + VELOCITY] + 0.5 * dv) * dt
    st[a + VELOCITY] += dv


# the last function: its cache follows the files of the stages it calls (quadsitl.compiled)
@kernel()
def predict(st, inp, out):
    """One IMU sample (250 Hz): the attitude from the gyro, corrected toward GPS or the accelerometer (learning the
    gyro bias) and the magnetometer (Mahony), then position and velocity predicted with the NED acceleration. The
    arrays are borrowed (quadsitl.compiled)."""
    st, inp, out = borrow(st), borrow(inp), borrow(out)
    dt = inp[I_DT]
    cx, cy, cz = tilt_error_body(st, inp)
    ki = inp[I_KI_ACC]
    if ki > 0.0:
        st[S_BIAS] -= ki * cx * dt
        st[S_BIAS + 1] -= ki * cy * dt
        st[S_BIAS + 2] -= ki * cz * dt
    kp = inp[I_KP_ACC]
    c0, c1, c2 = kp * cx, kp * cy, kp * cz
    if inp[I_HAS_MAG] != 0.0:
        h0, h1, h2 = heading_correction_body(st, inp)
        c0, c1, c2 = c0 + h0, c1 + h1, c2 + h2
    wx, wy, wz = inp[I_GYRO] - st[S_BIAS], inp[I_GYRO + 1] - st[S_BIAS + 1], inp[I_GYRO + 2] - st[S_BIAS + 2]
    out[O_RATES], out[O_RATES + 1], out[O_RATES + 2] = wx, wy, wz
    integrate_attitude(st, wx + c0, wy + c1, wz + c2, dt)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation_matrix(st[S_Q], st[S_Q + 1], st[S_Q + 2], st[S_Q + 3])
    ax, ay, az = inp[I_ACC], inp[I_ACC + 1], inp[I_ACC + 2]
    f0, f1, f2 = r00 * ax + r01 * ay + r02 * az, r10 * ax + r11 * ay + r12 * az, r20 * ax + r21 * ay + r22 * az
    st[S_FORCE] += f0 * dt
    st[S_FORCE + 1] += f1 * dt
    st[S_FORCE + 2] += f2 * dt
    for k in range(3):
        accel = f0 if k == 0 else f1 if k == 1 else f2 + G  # kinematic: specific force + gravity
        axis_filter_step(st, k, accel, dt)
        a = S_AXES + k * AXIS_SIZE
        out[O_ACC + k] = accel + st[a + ACCEL_CORRECTION]
        out[O_POS + k] = st[a + BASE] + st[a + CORRECTION]
        out[O_VEL + k] = st[a + VELOCITY]


class ComplementaryEstimator(Estimator):
    name = "complementary"

    def __init__(self, params) -> None:
        super().__init__()
        self.params = params
        self.state = np.zeros(N_STATE)
        self.state[S_Q] = 1.0
        self._inp, self._out = np.zeros(N_INPUTS), np.zeros(N_OUT)
        self.kp_acc, self.ki_acc, self.kp_mag = params["EST_ATT_KP"], params["EST_ATT_KI"], params["EST_MAG_KP"]
        for k, tau in enumerate((params["EST_XY_TAU"], params["EST_XY_TAU"], params["EST_Z_TAU"])):
            self._set_time_constant(k, tau)
        params.on_change(self._param_changed)
        self.aligned_at: int | None = None
        self.last_us: int | None = None
        self.declination = 0.0
        self.mag = None
        self.mag_us = self.baro_us = self.gps_us = -10**12
        self.baro_samples: list[float] = []
        self.baro_ref: float | None = None
        self.tilt_error: tuple[float, float, float] | None = None  # NED rotation error from the last GPS fix
        self._last_gps_vel: tuple[int, tuple[float, float, float], tuple] | None = None
        self.history: deque[tuple[int, float, float, float, tuple]] = deque(maxlen=128)
        self.origin_us: int | None = None
        predict(self.state.copy(), self._inp, self._out.copy())  # compile (or load numba's cache) now

    # --- the position filter's rows -----------------------------------------------------------------------------
    def _axis(self, k: int) -> int:
        return S_AXES + k * AXIS_SIZE

    def _set_time_constant(self, k: int, tau: float) -> None:
        a = self._axis(k)
        self.state[a + K1:a + K3 + 1] = (3.0 / tau, 3.0 / tau**2, 1.0 / tau**3)

    def _axis_position(self, k: int) -> float:
        a = self._axis(k)
        return float(self.state[a + BASE] + self.state[a + CORRECTION])

    def _axis_reset(self, k: int, position: float, velocity: float = 0.0) -> None:
        a = self._axis(k)
        self.state[a + BASE:a + ERROR + 1] = (position, 0.0, velocity, 0.0, 0.0)

    def _set_axis_error(self, k: int, error: float) -> None:
        self.state[self._axis(k) + ERROR] = error

    @property
    def q(self) -> list[float]:
        return self.state[S_Q:S_Q + 4].tolist()

    @q.setter
    def q(self, value) -> None:
        self.state[S_Q:S_Q + 4] = value

    @property
    def force_integral(self) -> tuple[float, float, float]:
        """∫R·f dt, NED, for the GPS tilt reference."""
        return tuple(self.state[S_FORCE:S_FORCE + 3].tolist())

    def _param_changed(self, name: str, value: float) -> None:
        if name == "EST_ATT_KP":
            self.kp_acc = value
        elif name == "EST_ATT_KI":
            self.ki_acc = value
        elif name == "EST_MAG_KP":
            self.kp_mag = value
        elif name == "EST_XY_TAU":
            self._set_time_constant(0, value)
            self._set_time_constant(1, value)
        elif name == "EST_Z_TAU":
            self._set_time_constant(2, value)

    # --- attitude -----------------------------------------------------------------------------------------------
    def _align(self, ax: float, ay: float, az: float) -> None:
        roll = math.atan2(-ay, -az)
        pitch = math.atan2(ax, math.hypot(ay, az))
        yaw = 0.0
        if self.mag is not None:
            mx, my, mz = self.mag
            cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
            # de-tilt the body field into the horizontal plane
            hx = mx * cp + my * sr * sp + mz * cr * sp
            hy = my * cr - mz * sr
            yaw = math.atan2(-hy, hx) + self.declination
        self.q = quat_from_euler(roll, pitch, yaw)

    def on_sensor(self, msg) -> None:
        t = msg.time_usec
        est = self.estimate
        ax, ay, az = msg.xacc, msg.yacc, msg.zacc
        gx, gy, gz = msg.xgyro, msg.ygyro, msg.zgyro
        fields = msg.fields_updated
        if fields & 0x1C0 == 0x1C0:
            self.mag = (msg.xmag, msg.ymag, msg.zmag)
            self.mag_us = t
        if fields & 0x1A00 == 0x1A00:
            self._on_baro(t, msg.abs_pressure * 100.0, msg.temperature)
        if self.last_us is None:
            self.last_us = t
            self._align(ax, ay, az)
            self.aligned_at = t
            return
        dt = (t - self.last_us) * 1e-6
        self.last_us = t
        if dt <= 0 or dt > 0.1:
            return
        if self.mag is not None and t - self.aligned_at < 200_000:
            self._align(ax, ay, az)  # keep re-aligning during the first 0.2 s, until the mag has reported
        self._propagate(t, dt, ax, ay, az, gx, gy, gz)
        est.baro_ok = t - self.baro_us < SENSOR_TIMEOUT_US
        est.mag_ok = t - self.mag_us < SENSOR_TIMEOUT_US
        est.gps_ok = est.gps_ok and t - self.gps_us < GPS_TIMEOUT_US
        est.position_ok = (est.gps_ok and est.attitude_ok and self.origin_us is not None
                           and t - self.origin_us > ORIGIN_SETTLE_US and self.baro_ref is not None)

    def _propagate(self, t: int, dt: float, ax: float, ay: float, az: float, gx: float, gy: float, gz: float) -> None:
        """One IMU sample through `predict`, and the estimate it gives."""
        est, tilt, mag = self.estimate, self.tilt_error, self.mag
        has_mag = mag is not None and t - self.mag_us < SENSOR_TIMEOUT_US
        self._inp[:] = (dt, ax, ay, az, gx, gy, gz, tilt is not None, *(tilt or (0.0, 0.0, 0.0)), has_mag,
                        *(mag if has_mag else (0.0, 0.0, 0.0)), self.kp_acc, self.ki_acc, self.kp_mag,
                        self.declination)
        predict(self.state, self._inp, self._out)
        o = self._out.tolist()
        s = self.state[S_Q:S_AXES].tolist()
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

    # --- barometer ----------------------------------------------------------------------------------------------
    def _on_baro(self, t: int, pressure_Pa: float, temperature: float) -> None:
        est = self.estimate
        alt = altitude_from_pressure_m(pressure_Pa)
        est.pressure_Pa, est.temperature_C, est.baro_alt_m = pressure_Pa, temperature, alt
        self.baro_us = t
        if self.baro_ref is None:
            self.baro_samples.append(alt)
            if len(self.baro_samples) >= BARO_ZERO_SAMPLES:
                self.baro_ref = sum(self.baro_samples) / len(self.baro_samples)
                self._axis_reset(2, 0.0)
            return
        self._set_axis_error(2, -(alt - self.baro_ref) - self._axis_position(2))

    # --- GPS ----------------------------------------------------------------------------------------------------
    def on_gps(self, msg, now_us: int) -> None:
        est = self.estimate
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        est.gps_fix, est.gps_satellites = msg.fix_type, msg.satellites_visible
        est.gps_eph_m, est.gps_epv_m = msg.eph * 0.01, msg.epv * 0.01
        est.gps_lat_lon_alt = (lat, lon, alt)
        vel = (msg.vn * 0.01, msg.ve * 0.01, msg.vd * 0.01)
        est.gps_vel = vel
        good = msg.fix_type >= 3 and est.gps_eph_m <= 2.5 and msg.satellites_visible >= 6
        est.gps_ok = good
        if not good:
            return
        self.gps_us = now_us
        measured_us = msg.time_usec if 0 < msg.time_usec <= now_us else now_us
        past = self._state_at(measured_us)
        self._gps_tilt_error(measured_us, vel, past[4])
        if est.origin is None:
            if self.baro_ref is None:
                return
            # the local frame's origin: the first good fix, at the altitude the barometer was zeroed at
            est.origin = GeoPoint(lat, lon, alt + self._axis_position(2))
            est.frame = LocalFrame(est.origin)
            # for today's UTC date, as a GPS would give it (the models' last day after they end)
            self.declination = declination_rad(lat, lon, alt, within_span(today_utc()))
            self.origin_us = now_us
            self._align_heading_after_declination()
            for k in range(2):
                self._axis_reset(k, 0.0, vel[k])
            return
        north, east, _ = est.frame.to_ned(lat, lon, alt)
        self._set_axis_error(0, north - past[1])
        self._set_axis_error(1, east - past[2])

    def _gps_tilt_error(self, measured_us: int, vel, force_integral) -> None:
        """Attitude error from GPS: over one fix interval, the velocity change GPS saw must equal ∫R·f dt + g·Δt.

        Both sides are taken at the fix's own (delayed) time, so manoeuvres do not bias the horizon (the way
        ArduPilot's DCM uses GPS). The error is the rotation taking the measured vector onto the expected one.
        """
        previous = self._last_gps_vel
        self._last_gps_vel = (measured_us, vel, force_integral)
        if previous is None:
            return
        t_prev, v_prev, f_prev = previous
        dt = (measured_us - t_prev) * 1e-6
        if not 0.02 < dt < 1.0:
            self.tilt_error = None
            return
        expected = (vel[0] - v_prev[0], vel[1] - v_prev[1], vel[2] - v_prev[2] - G * dt)  # ∫f dt it should be
        measured = tuple(a - b for a, b in zip(force_integral, f_prev))
        ne, nm = math.sqrt(sum(c * c for c in expected)), math.sqrt(sum(c * c for c in measured))
        if ne < 1e-6 or nm < 1e-6:
            return
        e = [c / ne for c in expected]
        m = [c / nm for c in measured]
        self.tilt_error = (m[1] * e[2] - m[2] * e[1], m[2] * e[0] - m[0] * e[2], m[0] * e[1] - m[1] * e[0])

    def _align_heading_after_declination(self) -> None:
        """Before the declination was known, north meant magnetic north: turn the estimate to true north."""
        turn = quat_from_euler(0.0, 0.0, self.declination)
        self.q = quat_multiply(turn, self.state[S_Q:S_Q + 4])

    def _state_at(self, t_us: int) -> tuple:
        """(t, north, east, down, ∫R·f dt) of the frame at or just before t_us."""
        best = None
        for entry in reversed(self.history):
            best = entry
            if entry[0] <= t_us:
                break
        if best is None:
            p = self.estimate.position
            return (t_us, p[0], p[1], p[2], self.force_integral)
        return best

