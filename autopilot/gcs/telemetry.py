"""Telemetry messages built from the autopilot's state, and their default rates (Hz of simulation time, like PX4's).

Each builder takes the Autopilot and returns one pymavlink message; the interface sends them on a schedule per link,
and once on request (REQUEST_MESSAGE). Rates follow PX4's "normal" GCS stream closely enough for QGC and MAVSDK.
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import common as mavlink

from autopilot.control.cascade import yaw_of
from quadsitl import __version__
from quadsitl.rotations import quat_to_euler, quat_to_euler_deg

S = mavlink  # for the sensor bit names below

SENSOR_BITS = {
    "gyro": S.MAV_SYS_STATUS_SENSOR_3D_GYRO, "accel": S.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
    "mag": S.MAV_SYS_STATUS_SENSOR_3D_MAG, "baro": S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
    "gps": S.MAV_SYS_STATUS_SENSOR_GPS, "rate": S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL,
    "attitude": S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION, "yaw": S.MAV_SYS_STATUS_SENSOR_YAW_POSITION,
    "z": S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL, "xy": S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL,
    "motors": S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS, "ahrs": S.MAV_SYS_STATUS_AHRS,
    "battery": S.MAV_SYS_STATUS_SENSOR_BATTERY, "prearm": S.MAV_SYS_STATUS_PREARM_CHECK,
    "geofence": S.MAV_SYS_STATUS_GEOFENCE,
}
CAPABILITIES = (S.MAV_PROTOCOL_CAPABILITY_MISSION_INT | S.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | S.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | S.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | S.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | S.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | S.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | S.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | S.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
# Report PX4 v1.14.0 (release): QGC and MAVSDK drive that flavour fully; our own version goes in the custom field.
FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255


def _ms(ap) -> int:
    return (ap.last_us or 0) // 1000


def heartbeat(ap):
    c = ap.commander
    base = S.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (S.MAV_MODE_FLAG_SAFETY_ARMED if c.armed else 0)
    if c.mode.is_auto or c.mode.name == "OFFBOARD":
        base |= S.MAV_MODE_FLAG_AUTO_ENABLED | S.MAV_MODE_FLAG_GUIDED_ENABLED | S.MAV_MODE_FLAG_STABILIZE_ENABLED
    elif c.mode.name != "MANUAL":
        base |= S.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | S.MAV_MODE_FLAG_STABILIZE_ENABLED
    else:
        base |= S.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    status = S.MAV_STATE_CRITICAL if c.failsafe or ap.link_lost else (S.MAV_STATE_ACTIVE if c.armed else S.MAV_STATE_STANDBY)
    return S.MAVLink_heartbeat_message(S.MAV_TYPE_QUADROTOR, S.MAV_AUTOPILOT_PX4, base, c.mode.custom_mode, status, 3)


def autopilot_version(ap):
    custom = (__version__.encode() + b"\0" * 8)[:8]
    uid = 0x51AD5171 << 8 | ap.sysid
    return S.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, FLIGHT_SW_VERSION, 0, 0, list(custom),
                                               [0] * 8, [0] * 8, 0, 0, uid, [0] * 18)


def sys_status(ap):
    est, c = ap.estimator.estimate, ap.commander
    b = SENSOR_BITS
    present = (b["gyro"] | b["accel"] | b["mag"] | b["baro"] | b["gps"] | b["rate"] | b["attitude"] | b["yaw"]
               | b["z"] | b["xy"] | b["motors"] | b["ahrs"] | b["battery"] | b["prearm"])
    if ap.failsafes.fence_active():
        present |= b["geofence"]
    enabled = present
    health = 0
    if est.imu_ok:
        health |= b["gyro"] | b["accel"] | b["rate"] | b["attitude"]
    if est.mag_ok:
        health |= b["mag"] | b["yaw"]
    if est.baro_ok:
        health |= b["baro"] | b["z"]
    if est.gps_ok:
        health |= b["gps"]
    if est.position_ok:
        health |= b["xy"]
    if est.attitude_ok:
        health |= b["ahrs"]
    health |= b["motors"]
    if not c.battery.known or c.battery.remaining >= ap.params["BAT_CRIT_THR"]:
        health |= b["battery"]
    if not c.preflight_problems():
        health |= b["prearm"]
    if present & b["geofence"] and not ap.failsafes.fence_breached:
        health |= b["geofence"]
    battery = c.battery
    return S.MAVLink_sys_status_message(present, enabled, health, min(1000, int(ap.load * 1000)),
                                        int(battery.voltage_V * 1000) if battery.known else 65535,
                                        int(battery.current_A * 100) if battery.known else -1,
                                        int(round(battery.remaining * 100)) if battery.known else -1,
                                        0, 0, 0, 0, 0, 0)


def extended_sys_state(ap):
    return S.MAVLink_extended_sys_state_message(S.MAV_VTOL_STATE_UNDEFINED, ap.commander.landed.value)


def attitude(ap):
    est = ap.estimator.estimate
    roll, pitch, yaw = quat_to_euler(est.q)
    p, q, r = est.rates
    return S.MAVLink_attitude_message(_ms(ap), roll, pitch, yaw, p, q, r)


def attitude_quaternion(ap):
    est = ap.estimator.estimate
    p, q, r = est.rates
    return S.MAVLink_attitude_quaternion_message(_ms(ap), *est.q, p, q, r, [0.0] * 4)


def local_position_ned(ap):
    est = ap.estimator.estimate
    return S.MAVLink_local_position_ned_message(_ms(ap), *est.position, *est.velocity)


def global_position_int(ap):
    """None (not sent) until the global position is valid, as PX4 publishes it only then: a 0°, 0° position before
    the first GPS fix would put the vehicle off Africa on every map."""
    est, c = ap.estimator.estimate, ap.commander
    if est.frame is None or not est.position_ok:
        return None
    lat, lon, alt = est.geodetic()
    relative = c.height_above_home()
    heading = int(round(math.degrees(yaw_of(est.q)) % 360 * 100))
    v = est.velocity
    return S.MAVLink_global_position_int_message(_ms(ap), int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                 int(round(alt * 1000)), int(round(relative * 1000)),
                                                 _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100), heading)


def gps_raw_int(ap):
    est = ap.estimator.estimate
    lat, lon, alt = est.gps_lat_lon_alt
    vn, ve, vd = est.gps_vel
    ground = math.hypot(vn, ve)
    cog = int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) if ground > 0.2 else 65535
    return S.MAVLink_gps_raw_int_message((ap.last_us or 0), est.gps_fix, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                         int(round(alt * 1000)), min(65535, int(est.gps_eph_m * 100)),
                                         min(65535, int(est.gps_epv_m * 100)), min(65534, int(ground * 100)), cog,
                                         est.gps_satellites)


def vfr_hud(ap):
    est, ctl = ap.estimator.estimate, ap.controller
    v = est.velocity
    ground = math.hypot(v[0], v[1])
    heading = int(round(math.degrees(yaw_of(est.q)) % 360))
    _, _, alt = est.geodetic()
    throttle = int(round(100 * ctl.status.collective)) if ap.commander.armed else 0
    return S.MAVLink_vfr_hud_message(ground, ground, heading, throttle, alt, -v[2])


def altitude(ap):
    est, c = ap.estimator.estimate, ap.commander
    _, _, amsl = est.geodetic()
    return S.MAVLink_altitude_message(ap.last_us or 0, est.baro_alt_m, amsl, -est.position[2], c.height_above_home(),
                                      float("nan"), float("nan"))


def battery_status(ap):
    b = ap.commander.battery
    cells = max(1, int(ap.params["BAT1_N_CELLS"]))
    cell_mv = int(b.voltage_V / cells * 1000) if b.known else 65535
    voltages = [cell_mv] * min(cells, 10) + [65535] * (10 - min(cells, 10))
    return S.MAVLink_battery_status_message(0, S.MAV_BATTERY_FUNCTION_ALL, S.MAV_BATTERY_TYPE_LIPO, 32767, voltages,
                                            int(b.current_A * 100) if b.known else -1, int(b.consumed_mAh),
                                            -1, int(round(b.remaining * 100)) if b.known else -1)


def home_position(ap):
    c, est = ap.commander, ap.estimator.estimate
    if c.home is None or est.frame is None:
        return None
    lat, lon, alt = est.frame.to_geodetic(c.home)
    return S.MAVLink_home_position_message(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                           *c.home, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, ap.last_us or 0)


def servo_output_raw(ap):
    motors = list(ap.controller.status.motors or [0.0] * ap.n)
    pwm = [int(1000 + 1000 * m) if ap.commander.armed else 900 for m in motors][:16]
    pwm += [0] * (16 - len(pwm))
    return S.MAVLink_servo_output_raw_message((ap.last_us or 0) & 0xFFFFFFFF, 0, *pwm)


def nav_controller_output(ap):
    est, c, st = ap.estimator.estimate, ap.commander, ap.controller.status
    target = getattr(c.task, "target", None)
    bearing = distance = 0
    xtrack = 0.0
    alt_error = 0.0
    if target is not None:
        dn, de = target[0] - est.position[0], target[1] - est.position[1]
        distance = min(65535, int(math.hypot(dn, de)))
        bearing = int(round(math.degrees(math.atan2(de, dn))))
        alt_error = -(target[2] - est.position[2])
        if hasattr(c.task, "cross_track"):
            xtrack = c.task.cross_track(est)
    nav_roll, nav_pitch, nav_yaw = quat_to_euler_deg(st.q_sp)
    return S.MAVLink_nav_controller_output_message(nav_roll, nav_pitch, int(round(nav_yaw)), bearing,
                                                   distance, alt_error, 0.0, xtrack)


def mission_current(ap):
    m = ap.commander.mission
    if m is None:
        return S.MAVLink_mission_current_message(0, 0, S.MISSION_STATE_NO_MISSION, 0)
    return S.MAVLink_mission_current_message(m.current, len(m.items), m.state(ap.commander),
                                             1 if ap.commander.mode.name == "MISSION" else 0)


def system_time(ap):
    import time

    return S.MAVLink_system_time_message(int(time.time() * 1e6), _ms(ap) & 0xFFFFFFFF)


# name → (builder, default rate Hz on the GCS and API links; 0 = only on request)
STREAMS = {
    "HEARTBEAT": (heartbeat, 1.0),
    "SYS_STATUS": (sys_status, 2.0),
    "EXTENDED_SYS_STATE": (extended_sys_state, 2.0),
    "ATTITUDE": (attitude, 20.0),
    "ATTITUDE_QUATERNION": (attitude_quaternion, 20.0),
    "LOCAL_POSITION_NED": (local_position_ned, 10.0),
    "GLOBAL_POSITION_INT": (global_position_int, 10.0),
    "GPS_RAW_INT": (gps_raw_int, 5.0),
    "VFR_HUD": (vfr_hud, 4.0),
    "ALTITUDE": (altitude, 5.0),
    "BATTERY_STATUS": (battery_status, 1.0),
    "HOME_POSITION": (home_position, 0.5),
    "SERVO_OUTPUT_RAW": (servo_output_raw, 5.0),
    "NAV_CONTROLLER_OUTPUT": (nav_controller_output, 5.0),
    "MISSION_CURRENT": (mission_current, 1.0),
    "SYSTEM_TIME": (system_time, 1.0),
    "AUTOPILOT_VERSION": (autopilot_version, 0.0),
}
BY_ID = {getattr(S, f"MAVLINK_MSG_ID_{name}"): name for name in STREAMS}


def message_classes() -> list[type]:
    """The pymavlink classes of what the ground links send all the time: the streams, and STATUSTEXT."""
    return [S.mavlink_map[msg_id] for msg_id in BY_ID] + [S.MAVLink_statustext_message]


def _i16(value: float) -> int:
    return int(max(-32768, min(32767, round(value))))


def param_value_float(value: float, is_int: bool) -> float:
    """PARAM_VALUE.param_value, encoded bytewise for integers (QGC, MAVSDK and MAVProxy's PX4 mode decode it so)."""
    if is_int:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def param_set_value(raw: float, param_type: int, is_int: bool) -> float:
    """Decode PARAM_SET.param_value: bytewise when the sender says it is an integer type."""
    if param_type in (S.MAV_PARAM_TYPE_INT32, S.MAV_PARAM_TYPE_UINT32, S.MAV_PARAM_TYPE_INT16,
                      S.MAV_PARAM_TYPE_UINT16, S.MAV_PARAM_TYPE_INT8, S.MAV_PARAM_TYPE_UINT8):
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)
