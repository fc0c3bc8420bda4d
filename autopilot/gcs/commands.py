"""COMMAND_LONG / COMMAND_INT (always answered with COMMAND_ACK) and the SET_MODE message."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from autopilot import envelope as env
from autopilot.commander import ACCEPTED, DENIED, FAILED, FORCE_ARM_MAGIC, TEMPORARILY_REJECTED, UNSUPPORTED, Result
from autopilot.envelope import FieldError
from autopilot.modes import Mode

M = mavlink
INT_PARAM_LIMIT = 2 ** 31  # a parameter read as an integer (a message id, a mission index) beyond this is no id


def _int_param(p, index: int) -> int:
    """params[index] (0-based) as an integer, or FieldError naming it as MAVLink does (param1..param7)."""
    value = p[index]
    if not math.isfinite(value) or abs(value) >= INT_PARAM_LIMIT:
        raise FieldError(f"param{index + 1}", f"{value:g}: expected an integer")
    return int(value)


class CommandService:
    def __init__(self, gcs):
        self.gcs = gcs
        self.handlers = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            M.MAV_CMD_NAV_LAND: self.land,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.rtl,
            M.MAV_CMD_DO_SET_MODE: self.do_set_mode,
            M.MAV_CMD_MISSION_START: self.mission_start,
            M.MAV_CMD_DO_REPOSITION: self.reposition,
            M.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            M.MAV_CMD_DO_SET_HOME: self.set_home,
            M.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.request_capabilities,
            M.MAV_CMD_GET_HOME_POSITION: self.get_home,
            M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self.reboot,
            M.MAV_CMD_DO_PAUSE_CONTINUE: self.pause_continue,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self.set_mission_current,
        }

    @property
    def ap(self):
        return self.gcs.ap

    @property
    def commander(self):
        return self.gcs.ap.commander

    # --- entry points -------------------------------------------------------------------------------------------
    def on_command_long(self, msg, source) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._run(msg, msg.command, p, None, source)

    def on_command_int(self, msg, source) -> None:
        # x, y are degE7 for global frames; keep them as numbers and the frame for the handlers
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
        self._run(msg, msg.command, p, msg.frame, source)

    def _run(self, msg, command: int, p, frame, source) -> None:
        handler = self.handlers.get(command)
        if handler is None:
            result = Result(UNSUPPORTED, f"command {command} not supported")
        else:
            infinite = next((k for k, v in enumerate(p) if math.isinf(v)), None)
            if infinite is not None:  # NaN is MAVLink's "unchanged" or "default"; an infinity is never a value
                result = Result(DENIED, f"param{infinite + 1} is {p[infinite]}: expected a number or NaN")
            else:
                try:
                    result = handler(p, frame, source)
                except FieldError as exc:
                    result = Result(DENIED, str(exc))
        if not result.ok and result.reason and not result.said:
            name = M.enums["MAV_CMD"][command].name if command in M.enums["MAV_CMD"] else str(command)
            self.gcs.refusal(f"cmd{command}", f"{name.replace('MAV_CMD_', '')} refused: {result.reason}")
        self.gcs.reply(M.MAVLink_command_ack_message(command, result.result, 0, 0, msg.get_srcSystem(),
                                                     msg.get_srcComponent()), source)

    def on_set_mode(self, msg, source) -> None:
        """The SET_MODE message (QGC's PX4 plugin): custom_mode holds PX4 main/sub; no ACK, QGC watches HEARTBEAT."""
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.gcs.refusal("SET_MODE", "SET_MODE refused: base_mode: only custom (PX4) modes are supported")
            return
        mode = Mode.from_custom_mode(msg.custom_mode)
        if mode is None:
            self.gcs.refusal("SET_MODE", f"SET_MODE refused: custom_mode {msg.custom_mode:#x} is no PX4 mode")
            return
        self._switch(mode)

    # --- handlers (p = params 1..7, frame = COMMAND_INT frame or None) --------------------------------------------
    def _switch(self, mode: Mode) -> Result:
        c = self.commander
        if mode == Mode.TAKEOFF:
            return c.takeoff()
        if mode == Mode.RTL:
            return c.return_to_launch()
        if mode == Mode.LAND:
            return c.land() if c.armed else c.set_mode(Mode.LAND)
        return c.set_mode(mode)

    def arm_disarm(self, p, frame, source) -> Result:
        force = math.isfinite(p[1]) and int(round(p[1])) == FORCE_ARM_MAGIC
        if p[0] == 1:
            return self.commander.arm(force)
        if p[0] == 0:
            return self.commander.disarm(force)
        return Result(DENIED, f"param1 {p[0]:g}: expected 1 (arm) or 0 (disarm)")

    def _height_from_amsl(self, alt_amsl: float) -> float | None:
        """A target altitude given AMSL (as QGC and PX4 do) → height above home; None when not given."""
        if not math.isfinite(alt_amsl) or alt_amsl == 0.0:
            return None
        est, c = self.ap.estimator.estimate, self.commander
        if est.frame is None or c.home is None:
            return None
        _, _, home_alt = est.frame.to_geodetic(c.home)
        return alt_amsl - home_alt

    def takeoff(self, p, frame, source) -> Result:
        height = self._height_from_amsl(p[6])
        if frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT and math.isfinite(p[6]) and p[6] > 0:
            height = p[6]
        return self.commander.takeoff(height)

    def land(self, p, frame, source) -> Result:
        return self.commander.land()

    def rtl(self, p, frame, source) -> Result:
        return self.commander.return_to_launch()

    def do_set_mode(self, p, frame, source) -> Result:
        base, main, sub = _int_param(p, 0), _int_param(p, 1), _int_param(p, 2)
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Result(DENIED, "only custom (PX4) modes are supported: set param1 bit 1")
        mode = Mode.from_px4(main, sub)
        if mode is None:
            return Result(DENIED, f"unknown PX4 mode {main}/{sub}")
        return self._switch(mode)

    def mission_start(self, p, frame, source) -> Result:
        c = self.commander
        if c.mission is None or not c.mission.items:
            return Result(DENIED, "no mission uploaded")
        first = _int_param(p, 0) if math.isfinite(p[0]) else 0
        if 0 < first < len(c.mission.items):
            c.mission.set_current(first)
        return c.set_mode(Mode.MISSION)

    def _global_target(self, lat: float, lon: float, alt: float, frame) -> tuple[float, float, float] | None:
        """A global target (params 5-7) → local NED within the envelope; NaN components keep the current value."""
        est, c = self.ap.estimator.estimate, self.commander
        if est.frame is None:
            return None
        north, east, down = est.position
        if math.isfinite(lat) and math.isfinite(lon) and (lat != 0.0 or lon != 0.0):
            if not -90 <= lat <= 90:
                raise FieldError("param5", f"latitude {lat:g}° outside -90..90°")
            if not -180 <= lon <= 180:
                raise FieldError("param6", f"longitude {lon:g}° outside -180..180°")
            north, east, _ = est.frame.to_ned(lat, lon, est.origin.alt_m)
        if math.isfinite(alt):
            env.within("param7", alt, env.MAX_ALTITUDE_M, "m")
            if frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT or frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT:
                down = (c.home[2] if c.home else 0.0) - alt
            else:
                down = est.origin.alt_m - alt
        target = (float(north), float(east), float(down))
        env.position_problem(target, c.home, ("param5", "param6", "param7"))
        return target

    def reposition(self, p, frame, source) -> Result:
        target = self._global_target(p[4], p[5], p[6], frame)
        if target is None:
            return Result(TEMPORARILY_REJECTED, "no position estimate")
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else None  # -1 (or NaN, 0): the default speed
        if speed is not None:
            env.speed_problem("param1", speed)
        yaw = math.radians(env.within("param4", p[3], env.MAX_ANGLE_DEG, "°"))
        return self.commander.reposition(target, speed, yaw)

    def change_speed(self, p, frame, source) -> Result:
        if p[1] < 0 or math.isnan(p[1]):
            return Result(ACCEPTED)  # −1: no change
        env.speed_problem("param2", p[1])
        return self.commander.change_speed(p[1])

    def set_home(self, p, frame, source) -> Result:
        est = self.ap.estimator.estimate
        if est.frame is None:
            return Result(TEMPORARILY_REJECTED, "no position estimate")
        if p[0] == 1:
            return self.commander.set_home(tuple(est.position))
        if p[0] != 0:
            raise FieldError("param1", f"{p[0]:g}: expected 1 (here) or 0 (the position given)")
        lat, lon, alt = (env.finite(name, v) for name, v in zip(("param5", "param6", "param7"), p[4:7]))
        if not -90 <= lat <= 90:
            raise FieldError("param5", f"latitude {lat:g}° outside -90..90°")
        if not -180 <= lon <= 180:
            raise FieldError("param6", f"longitude {lon:g}° outside -180..180°")
        env.within("param7", alt, env.MAX_ALTITUDE_M, "m")
        home = tuple(float(v) for v in est.frame.to_ned(lat, lon, alt))
        env.position_problem(home, est.position, ("param5", "param6", "param7"))  # near where we are
        return self.commander.set_home(home)

    def request_message(self, p, frame, source) -> Result:
        msg_id = _int_param(p, 0)
        if self.gcs.request_message(msg_id, source):
            return Result(ACCEPTED)
        if msg_id in (M.MAVLINK_MSG_ID_PARAM_VALUE,):
            return Result(DENIED, "use PARAM_REQUEST_READ")
        return Result(UNSUPPORTED, f"message {msg_id} not available")

    def set_message_interval(self, p, frame, source) -> Result:
        msg_id = _int_param(p, 0)
        interval_us = env.finite("param2", p[1])
        if not self.gcs.set_interval(source, msg_id, interval_us):
            return Result(UNSUPPORTED, f"message {msg_id} not streamed")
        return Result(ACCEPTED)

    def request_capabilities(self, p, frame, source) -> Result:
        self.gcs.request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, source)
        return Result(ACCEPTED)

    def get_home(self, p, frame, source) -> Result:
        if not self.gcs.request_message(M.MAVLINK_MSG_ID_HOME_POSITION, source):
            return Result(TEMPORARILY_REJECTED, "no home position yet")
        return Result(ACCEPTED)

    def reboot(self, p, frame, source) -> Result:
        if _int_param(p, 0) != 1:
            return Result(UNSUPPORTED, "only param1 = 1 (reboot the autopilot) is supported")
        if self.commander.armed:
            return Result(DENIED, "disarm first")
        self.ap.request_restart()
        return Result(ACCEPTED)

    def pause_continue(self, p, frame, source) -> Result:
        c = self.commander
        if p[0] not in (0, 1):
            raise FieldError("param1", f"{p[0]:g}: expected 0 (pause) or 1 (continue)")
        if p[0] == 0:
            return c.hold()
        if c.mission is None or not c.mission.items:
            return Result(DENIED, "nothing to continue")
        return c.set_mode(Mode.MISSION)

    def set_mission_current(self, p, frame, source) -> Result:
        c = self.commander
        seq = _int_param(p, 0)
        if c.mission is None or not 0 <= seq < len(c.mission.items):
            return Result(DENIED, f"no mission item {seq}")
        c.mission.set_current(seq)
        self.gcs.missions.announce_current()
        return Result(ACCEPTED)


__all__ = ["CommandService", "FAILED"]
