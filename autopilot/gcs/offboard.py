"""Offboard setpoints (SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT, SET_ATTITUDE_TARGET) and MANUAL_CONTROL sticks.

Setpoints are converted to the controller's setpoint types when they arrive and stored on the commander with their
wall-clock arrival time: the stream's liveness is judged in wall time (failsafe.py), as PX4 does.
"""

from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import common as mavlink

from autopilot import envelope as env
from autopilot.control.cascade import NAN, AttitudeSetpoint, TrajectorySetpoint, yaw_of
from autopilot.envelope import FieldError

M = mavlink
IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
ATTITUDE_IGNORE = 128  # SET_ATTITUDE_TARGET type_mask: fly the body rates, not the quaternion
LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)


class OffboardService:
    def __init__(self, gcs):
        self.gcs = gcs

    @property
    def commander(self):
        return self.gcs.ap.commander

    def _refuse(self, message: str, exc: FieldError | str) -> None:
        """No ACK exists for these messages: the reason goes out as a STATUSTEXT, rate-limited per message."""
        self.gcs.refusal(message, f"{message} ignored: {exc}")

    def _store(self, setpoint) -> None:
        self.commander.offboard_setpoint = setpoint
        self.commander.offboard_wall = time.monotonic()

    def on_position_target_local(self, msg, source) -> None:
        if msg.coordinate_frame not in LOCAL_FRAMES:
            self._refuse("SET_POSITION_TARGET_LOCAL_NED", f"coordinate_frame {msg.coordinate_frame} not supported "
                                                          "(use LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED or "
                                                          "BODY_OFFSET_NED)")
            return
        est = self.gcs.ap.estimator.estimate
        mask = msg.type_mask
        try:
            pos = _used(msg, mask, ("x", "y", "z"), (IGNORE_X, IGNORE_Y, IGNORE_Z), env.MAX_DISTANCE_M, "m")
            vel = _used(msg, mask, ("vx", "vy", "vz"), (IGNORE_VX, IGNORE_VY, IGNORE_VZ), env.MAX_SPEED_M_S, "m/s")
            acc = _used(msg, mask, ("afx", "afy", "afz"), (IGNORE_AX, IGNORE_AY, IGNORE_AZ),
                        env.MAX_ACCELERATION_M_S2, "m/s²")
            yaw, yaw_rate = _yaw(msg, mask)
            if msg.coordinate_frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
                heading = yaw_of(est.q)  # body axes, level: rotate by heading
                c, s = math.cos(heading), math.sin(heading)
                vel[0], vel[1] = c * vel[0] - s * vel[1], s * vel[0] + c * vel[1]
                acc[0], acc[1] = c * acc[0] - s * acc[1], s * acc[0] + c * acc[1]
                pos[0], pos[1] = c * pos[0] - s * pos[1], s * pos[0] + c * pos[1]
            if msg.coordinate_frame in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_OFFSET_NED,
                                        M.MAV_FRAME_BODY_NED):
                pos = [p + here if math.isfinite(p) else p for p, here in zip(pos, est.position)]
            env.position_problem(pos, self.commander.home)
        except FieldError as exc:
            self._refuse("SET_POSITION_TARGET_LOCAL_NED", exc)
            return
        self._store(TrajectorySetpoint(position=tuple(pos), velocity=tuple(vel), acceleration=tuple(acc), yaw=yaw,
                                       yaw_rate=yaw_rate))

    def on_position_target_global(self, msg, source) -> None:
        est, c = self.gcs.ap.estimator.estimate, self.commander
        if est.frame is None:
            self._refuse("SET_POSITION_TARGET_GLOBAL_INT", "no position estimate yet")
            return
        mask = msg.type_mask
        north = east = down = NAN
        try:
            if not mask & IGNORE_X and not mask & IGNORE_Y:
                lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
                if not -90 <= lat <= 90:
                    raise FieldError("lat_int", f"{lat:g}° outside -90..90°")
                if not -180 <= lon <= 180:
                    raise FieldError("lon_int", f"{lon:g}° outside -180..180°")
                north, east, _ = est.frame.to_ned(lat, lon, est.origin.alt_m)
            if not mask & IGNORE_Z and not math.isnan(msg.alt):
                alt = env.within("alt", msg.alt, env.MAX_ALTITUDE_M, "m")
                if msg.coordinate_frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT):
                    down = (c.home[2] if c.home else 0.0) - alt
                else:
                    down = est.origin.alt_m - alt
            pos = (float(north), float(east), float(down))
            env.position_problem(pos, c.home, ("lat_int", "lon_int", "alt"))
            vel = _used(msg, mask, ("vx", "vy", "vz"), (IGNORE_VX, IGNORE_VY, IGNORE_VZ), env.MAX_SPEED_M_S, "m/s")
            acc = _used(msg, mask, ("afx", "afy", "afz"), (IGNORE_AX, IGNORE_AY, IGNORE_AZ),
                        env.MAX_ACCELERATION_M_S2, "m/s²")
            yaw, yaw_rate = _yaw(msg, mask)
        except FieldError as exc:
            self._refuse("SET_POSITION_TARGET_GLOBAL_INT", exc)
            return
        self._store(TrajectorySetpoint(position=pos, velocity=tuple(vel), acceleration=tuple(acc), yaw=yaw,
                                       yaw_rate=yaw_rate))

    def on_attitude_target(self, msg, source) -> None:
        mask = msg.type_mask
        rates = None
        try:
            thrust = env.finite("thrust", msg.thrust)
            if not 0.0 <= thrust <= 1.0:
                raise FieldError("thrust", f"{thrust:g} outside 0..1")
            if mask & ATTITUDE_IGNORE:  # body rates
                rates = tuple(0.0 if mask & bit else env.finite(name, r) for bit, name, r in
                              zip((1, 2, 4), ("body_roll_rate", "body_pitch_rate", "body_yaw_rate"),
                                  (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)))
                for name, r in zip(("body_roll_rate", "body_pitch_rate", "body_yaw_rate"), rates):
                    env.within(name, r, env.MAX_RATE_RAD_S, "rad/s")
                q = (1.0, 0.0, 0.0, 0.0)
            else:
                q = tuple(msg.q)
                if not all(math.isfinite(v) for v in q) or abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 0.05:
                    raise FieldError("q", f"{q} is not a unit quaternion")
            yaw_rate = 0.0 if mask & 4 else env.within("body_yaw_rate", env.finite("body_yaw_rate",
                                                                                  msg.body_yaw_rate),
                                                       env.MAX_RATE_RAD_S, "rad/s")
        except FieldError as exc:
            self._refuse("SET_ATTITUDE_TARGET", exc)
            return
        self._store(AttitudeSetpoint(q=q, thrust=thrust, yaw_rate=yaw_rate, body_rates=rates))

    def on_manual_control(self, msg, source) -> None:
        s = self.commander.sticks
        values = (msg.x, msg.y, msg.z, msg.r)
        for name, v in zip("xyzr", values):
            if not -1000 <= v <= 1000:  # 0x7FFF is MAVLink's "axis not there"; the sticks need all four
                self._refuse("MANUAL_CONTROL", f"{name} {v} outside -1000..1000")
                return
        s.x, s.y, s.z, s.r = msg.x / 1000.0, msg.y / 1000.0, max(0.0, msg.z / 1000.0), msg.r / 1000.0
        s.time_wall = time.monotonic()

    def update(self, t_us: int) -> None:
        pass


def _used(msg, mask: int, names: tuple[str, str, str], bits: tuple[int, int, int], limit: float,
          unit: str) -> list[float]:
    """The three fields the type mask does not ignore (NaN for those it does), each within ±limit."""
    return [NAN if mask & bit else env.within(name, getattr(msg, name), limit, unit) for name, bit in zip(names, bits)]


def _yaw(msg, mask: int) -> tuple[float, float]:
    """(yaw, yaw rate) as the mask uses them: yaw NaN = not commanded, yaw rate 0 when ignored."""
    yaw = NAN if mask & IGNORE_YAW else env.within("yaw", msg.yaw, env.MAX_ANGLE_RAD, "rad")
    yaw_rate = 0.0 if mask & IGNORE_YAW_RATE or math.isnan(msg.yaw_rate) else env.within(
        "yaw_rate", msg.yaw_rate, env.MAX_RATE_RAD_S, "rad/s")
    return yaw, yaw_rate
