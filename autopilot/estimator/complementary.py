"""Complementary-filter estimator: attitude from gyro + accelerometer + magnetometer, position and velocity from the
accelerometer corrected by the barometer (vertical) and GPS (horizontal).

- Attitude: Mahony's explicit complementary filter with gyro bias estimation. The accelerometer is compared with the
  specific force expected from the GPS-derived acceleration (as ArduPilot's DCM does), so manoeuvres do not pull the
  horizon; the magnetometer corrects heading only, against the declination at the first GPS fix (World Magnetic Model
  for the autopilot's own UTC date, quadsitl.magfield).
- Position/velocity: per axis, the third-order complementary filter of ArduPilot's AP_InertialNav (gains 3/τ, 3/τ²,
  1/τ³), with delayed GPS compared against the position history at the time of the fix.
Plain Python floats: the whole update is a few dozen microseconds at 250 Hz.
"""

from __future__ import annotations

import math
from collections import deque

from autopilot.estimator.base import Estimator
from quadsitl.geodesy import GeoPoint, LocalFrame
from quadsitl.magfield import declination_rad, today_utc, within_span
from quadsitl.atmosphere import altitude_from_pressure_m

G = 9.80665
BARO_ZERO_SAMPLES = 25
ALIGN_TIME_US = 2_000_000
ORIGIN_SETTLE_US = 2_000_000
GPS_TIMEOUT_US = 1_000_000
SENSOR_TIMEOUT_US = 500_000


class AxisFilter:
    """Third-order complementary filter of one NED axis (AP_InertialNav)."""

    __slots__ = ("base", "correction", "velocity", "accel_correction", "error", "k1", "k2", "k3")

    def __init__(self, tau: float):
        self.base = self.correction = self.velocity = self.accel_correction = self.error = 0.0
        self.set_time_constant(tau)

    def set_time_constant(self, tau: float) -> None:
        self.k1, self.k2, self.k3 = 3.0 / tau, 3.0 / tau**2, 1.0 / tau**3

    @property
    def position(self) -> float:
        return self.base + self.correction

    def step(self, accel: float, dt: float) -> None:
        e = self.error
        self.accel_correction += e * self.k3 * dt
        self.velocity += e * self.k2 * dt
        self.correction += e * self.k1 * dt
        dv = (accel + self.accel_correction) * dt
        self.base += (self.velocity + 0.5 * dv) * dt
        self.velocity += dv

    def reset(self, position: float, velocity: float = 0.0) -> None:
        self.base, self.correction, self.velocity, self.accel_correction, self.error = position, 0.0, velocity, 0.0, 0.0


class ComplementaryEstimator(Estimator):
    name = "complementary"

    def __init__(self, params) -> None:
        super().__init__()
        self.params = params
        self.kp_acc, self.ki_acc, self.kp_mag = params["EST_ATT_KP"], params["EST_ATT_KI"], params["EST_MAG_KP"]
        self.axes = [AxisFilter(params["EST_XY_TAU"]), AxisFilter(params["EST_XY_TAU"]),
                     AxisFilter(params["EST_Z_TAU"])]
        params.on_change(self._param_changed)
        self.bias = [0.0, 0.0, 0.0]
        self.q = [1.0, 0.0, 0.0, 0.0]
        self.aligned_at: int | None = None
        self.last_us: int | None = None
        self.declination = 0.0
        self.mag = None
        self.mag_us = self.baro_us = self.gps_us = -10**12
        self.baro_samples: list[float] = []
        self.baro_ref: float | None = None
        self.force_integral = (0.0, 0.0, 0.0)  # ∫R·f dt, NED, for the GPS tilt reference
        self.tilt_error: tuple[float, float, float] | None = None  # NED rotation error from the last GPS fix
        self._last_gps_vel: tuple[int, tuple[float, float, float], tuple] | None = None
        self.history: deque[tuple[int, float, float, float]] = deque(maxlen=128)
        self.origin_us: int | None = None

    def _param_changed(self, name: str, value: float) -> None:
        if name == "EST_ATT_KP":
            self.kp_acc = value
        elif name == "EST_ATT_KI":
            self.ki_acc = value
        elif name == "EST_MAG_KP":
            self.kp_mag = value
        elif name == "EST_XY_TAU":
            self.axes[0].set_time_constant(value)
            self.axes[1].set_time_constant(value)
        elif name == "EST_Z_TAU":
            self.axes[2].set_time_constant(value)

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
        from quadsitl.rotations import quat_from_euler

        self.q = [float(v) for v in quat_from_euler(roll, pitch, yaw)]

    def _dcm(self):
        w, x, y, z = self.q
        return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
                (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
                (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))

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
        """One IMU sample: the attitude (gyro, corrected toward the accelerometer or GPS and the magnetometer), then
        position and velocity predicted with the acceleration (fast.py compiles this part)."""
        est = self.estimate
        r = self._dcm()
        cx = cy = cz = 0.0
        if self.tilt_error is not None:
            # with GPS: the error found by comparing velocity changes (see _gps_tilt_error), in body axes
            ex, ey, ez = self.tilt_error
            cx = r[0][0] * ex + r[1][0] * ey + r[2][0] * ez
            cy = r[0][1] * ex + r[1][1] * ey + r[2][1] * ez
            cz = r[0][2] * ex + r[1][2] * ey + r[2][2] * ez
        else:
            # without GPS: the accelerometer should read −g, weighted down when it reads anything else
            norm_a = math.sqrt(ax * ax + ay * ay + az * az)
            if norm_a > 1e-3:
                weight = max(0.0, 1.0 - abs(norm_a - G) / (0.1 * G))
                ex, ey, ez = -r[2][0], -r[2][1], -r[2][2]  # Rᵀ·(0, 0, −1)
                mx_, my_, mz_ = ax / norm_a, ay / norm_a, az / norm_a
                cx = weight * (my_ * ez - mz_ * ey)
                cy = weight * (mz_ * ex - mx_ * ez)
                cz = weight * (mx_ * ey - my_ * ex)
        if cx or cy or cz:
            if self.ki_acc > 0:
                self.bias[0] -= self.ki_acc * cx * dt
                self.bias[1] -= self.ki_acc * cy * dt
                self.bias[2] -= self.ki_acc * cz * dt
        corr = [self.kp_acc * cx, self.kp_acc * cy, self.kp_acc * cz]
        if self.mag is not None and t - self.mag_us < SENSOR_TIMEOUT_US:
            mx, my, mz = self.mag
            hx = r[0][0] * mx + r[0][1] * my + r[0][2] * mz
            hy = r[1][0] * mx + r[1][1] * my + r[1][2] * mz
            heading_error = _wrap(math.atan2(hy, hx) - self.declination)
            wz = -self.kp_mag * heading_error  # rotate the estimate about world z
            corr[0] += r[2][0] * wz
            corr[1] += r[2][1] * wz
            corr[2] += r[2][2] * wz
        wx, wy, wz = gx - self.bias[0], gy - self.bias[1], gz - self.bias[2]
        est.rates = [wx, wy, wz]
        wx, wy, wz = wx + corr[0], wy + corr[1], wz + corr[2]
        qw, qx, qy, qz = self.q
        h = 0.5 * dt
        qw, qx, qy, qz = (qw - h * (qx * wx + qy * wy + qz * wz), qx + h * (qw * wx + qy * wz - qz * wy),
                          qy + h * (qw * wy - qx * wz + qz * wx), qz + h * (qw * wz + qx * wy - qy * wx))
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.q = [qw * n, qx * n, qy * n, qz * n]
        est.q = self.q
        est.specific_force = [ax, ay, az]
        est.imu_ok = True
        est.attitude_ok = t - self.aligned_at > ALIGN_TIME_US

        # position/velocity prediction with the NED acceleration
        r0, r1, r2 = self._dcm()
        an = r0[0] * ax + r0[1] * ay + r0[2] * az
        ae = r1[0] * ax + r1[1] * ay + r1[2] * az
        ad = r2[0] * ax + r2[1] * ay + r2[2] * az
        f = self.force_integral
        self.force_integral = (f[0] + an * dt, f[1] + ae * dt, f[2] + ad * dt)
        ad += G
        north, east, down = self.axes
        north.step(an, dt)
        east.step(ae, dt)
        down.step(ad, dt)
        est.acceleration = [an + north.accel_correction, ae + east.accel_correction, ad + down.accel_correction]
        pn, pe, pd = north.base + north.correction, east.base + east.correction, down.base + down.correction
        est.position = [pn, pe, pd]
        est.velocity = [north.velocity, east.velocity, down.velocity]
        est.time_us = t
        self.history.append((t, pn, pe, pd, self.force_integral))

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
                self.axes[2].reset(0.0)
            return
        z = self.axes[2]
        z.error = -(alt - self.baro_ref) - z.position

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
            est.origin = GeoPoint(lat, lon, alt + self.axes[2].position)
            est.frame = LocalFrame(est.origin)
            # for today's UTC date, as a GPS would give it (the models' last day after they end)
            self.declination = declination_rad(lat, lon, alt, within_span(today_utc()))
            self.origin_us = now_us
            self._align_heading_after_declination()
            for i, axis in enumerate(self.axes[:2]):
                axis.reset(0.0, vel[i])
            return
        north, east, _ = est.frame.to_ned(lat, lon, alt)
        self.axes[0].error = north - past[1]
        self.axes[1].error = east - past[2]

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
        from quadsitl.rotations import quat_from_euler, quat_multiply
        import numpy as np

        turn = quat_from_euler(0.0, 0.0, self.declination)
        self.q = [float(v) for v in quat_multiply(turn, np.array(self.q))]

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


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
