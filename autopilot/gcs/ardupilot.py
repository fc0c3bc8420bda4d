"""The ArduPilot flavour of the ground interface (`--flavour ardupilot`): the vehicle is ArduCopter 4.x on the wire.

The flight code is the same; what changes is what a ground station sees and may say: HEARTBEAT from an
ARDUPILOTMEGA autopilot with ArduCopter's mode numbers (each mapped onto one of our flight behaviours), SET_MODE and
DO_SET_MODE with those numbers, AUTOPILOT_VERSION of ArduCopter, "PreArm: ..." refusals, EKF_STATUS_REPORT,
REQUEST_DATA_STREAM and SRn_* stream groups, ArduCopter parameter names and units (ardupilot_params.py), and
ArduPilot's mission semantics: item 0 is home, uploads are requested with MISSION_REQUEST, a MISSION_ITEM with
current = 2 is a GUIDED target, FENCE_ENABLE and DO_FENCE_ENABLE switch the fence.

`ArduPilotFlavour.attach(gcs)` replaces the handlers and telemetry builders it changes, as gcs.signing does.
"""

from __future__ import annotations

import math
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.dialects.v20 import common as mavlink

from autopilot.commander import DENIED, FORCE_ARM_MAGIC, OK, TEMPORARILY_REJECTED, Result
from autopilot.envelope import FieldError
from autopilot.gcs import telemetry
from autopilot.gcs.ardupilot_params import STREAM_GROUPS, ArduPilotParams
from autopilot.gcs.commands import _int_param
from autopilot.gcs.params import _name
from autopilot.modes import LandedState, Mode
from autopilot.params import ParamError
from quadsitl.mission_items import FENCE, MISSION

M = mavlink
NAME = "ardupilot"
TCP_PORT = 5760  # + 10 × instance, as ArduPilot SITL's SERIAL0
CMAC_HOME = "-35.363261,149.165230,584"  # ArduPilot SITL's default home (Canberra Model Aircraft Club)
# ArduCopter 4.5.7, official release: what DroneKit, MAVProxy and MAVSDK read the version from
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255
CAPABILITIES = (telemetry.CAPABILITIES & ~M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE) \
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION

# ArduCopter's mode numbers (ArduCopter/mode.h, enum class Mode::Number)
MODE_NAMES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
              7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD",
              17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD",
              23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE"}
STABILIZE, ACRO, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, LAND, POSHOLD, BRAKE, SMART_RTL = 0, 1, 2, 3, 4, 5, 6, 9, 16, \
    17, 21
# the ones flown: ArduCopter number → our flight behaviour, and the behaviours shown as that number
FLOWN = {STABILIZE: Mode.STABILIZED, ACRO: Mode.ACRO, ALT_HOLD: Mode.ALTCTL, AUTO: Mode.MISSION, GUIDED: Mode.LOITER,
         LOITER: Mode.LOITER, RTL: Mode.RTL, LAND: Mode.LAND, POSHOLD: Mode.POSCTL, BRAKE: Mode.LOITER,
         SMART_RTL: Mode.RTL}
SHOWN_AS = {STABILIZE: (Mode.STABILIZED, Mode.MANUAL), ACRO: (Mode.ACRO,), ALT_HOLD: (Mode.ALTCTL,),
            AUTO: (Mode.MISSION, Mode.TAKEOFF),  # a failsafe's RTL, LAND or hold shows as that mode, as Copter's
            GUIDED: (Mode.LOITER, Mode.TAKEOFF, Mode.OFFBOARD), LOITER: (Mode.LOITER,), RTL: (Mode.RTL, Mode.LAND),
            LAND: (Mode.LAND,), POSHOLD: (Mode.POSCTL,), BRAKE: (Mode.LOITER,), SMART_RTL: (Mode.RTL, Mode.LAND)}
NUMBER_OF = {Mode.STABILIZED: STABILIZE, Mode.MANUAL: STABILIZE, Mode.ACRO: ACRO, Mode.ALTCTL: ALT_HOLD,
             Mode.POSCTL: POSHOLD, Mode.MISSION: AUTO, Mode.TAKEOFF: GUIDED, Mode.OFFBOARD: GUIDED,
             Mode.LOITER: LOITER, Mode.RTL: RTL, Mode.LAND: LAND}
AUTOPILOT_MODES = (AUTO, GUIDED, LOITER, RTL, POSHOLD, BRAKE, SMART_RTL)  # GUIDED_ENABLED in base_mode (Copter's)


def mode_of(custom_mode: int) -> Mode | None:
    """Our flight behaviour for an ArduCopter mode number (the Python API reads HEARTBEAT with it)."""
    return FLOWN.get(custom_mode)


def default_tcp_port(instance: int) -> int:
    return TCP_PORT + 10 * instance


# --- telemetry ------------------------------------------------------------------------------------------------
def ekf_status_report(ap):
    """EKF_STATUS_REPORT flags from the estimator's health, as DroneKit's ekf_ok and is_armable read them."""
    est = ap.estimator.estimate
    flags = 0
    if est.attitude_ok:
        flags |= apm.EKF_ATTITUDE
    if est.position_ok:
        flags |= (apm.EKF_VELOCITY_HORIZ | apm.EKF_VELOCITY_VERT | apm.EKF_POS_HORIZ_REL | apm.EKF_POS_HORIZ_ABS
                  | apm.EKF_POS_VERT_ABS | apm.EKF_PRED_POS_HORIZ_REL | apm.EKF_PRED_POS_HORIZ_ABS)
    else:
        flags |= apm.EKF_CONST_POS_MODE
    if est.baro_ok:
        flags |= apm.EKF_POS_VERT_ABS
    good = 0.1 if est.position_ok else 1.0
    return apm.MAVLink_ekf_status_report_message(flags, good, good, 0.1 if est.baro_ok else 1.0,
                                                 0.1 if est.mag_ok else 1.0, 0.0, 0.0)


class ArduPilotFlavour:
    name = NAME

    def __init__(self, param_file: Path | None = None):
        self.selected = STABILIZE  # ArduCopter boots in STABILIZE
        self.param_file = param_file
        self.gcs = None

    # --- attaching ----------------------------------------------------------------------------------------------
    def attach(self, gcs) -> None:
        self.gcs = gcs
        streams = dict(telemetry.STREAMS)
        streams["HEARTBEAT"] = (self.heartbeat, 1.0)
        streams["AUTOPILOT_VERSION"] = (self.autopilot_version, 0.0)
        streams["MISSION_CURRENT"] = (self.mission_current, 1.0)
        streams["EKF_STATUS_REPORT"] = (ekf_status_report, 2.0)
        gcs.streams = streams
        gcs.by_id = {**telemetry.BY_ID, apm.MAVLINK_MSG_ID_EKF_STATUS_REPORT: "EKF_STATUS_REPORT"}
        for gl in gcs.links:
            gl.schedule.table = streams
        own_file = None if self.param_file is None else self.param_file.with_name(
            self.param_file.stem + "-ardupilot.json")
        self.params = ArduPilotParams(gcs.ap.params, len(gcs.links), own_file)
        self.params.listeners.append(self._own_param_changed)
        missions = gcs.missions
        missions.home_offset = 1
        missions.request_float = True
        missions.guided = self.on_guided_item
        missions.fence_enabled = self._polygons_enabled
        missions.home_item = self.home_item
        gcs.handlers.update({
            "SET_MODE": self.on_set_mode,
            "REQUEST_DATA_STREAM": self.on_request_data_stream,
            "PARAM_SET": self.on_param_set,
            "SET_POSITION_TARGET_LOCAL_NED": self._guided_target(gcs.offboard.on_position_target_local),
            "SET_POSITION_TARGET_GLOBAL_INT": self._guided_target(gcs.offboard.on_position_target_global),
        })
        gcs.params.names, gcs.params.known = self.params.names, self.params.index
        gcs.params.value_message = self.value_message
        commands = gcs.commands
        commands.handlers.update({
            M.MAV_CMD_DO_SET_MODE: self.do_set_mode,
            M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda p, frame, source: self.set_mode(RTL),
            M.MAV_CMD_NAV_LAND: lambda p, frame, source: self.set_mode(LAND),
            M.MAV_CMD_MISSION_START: self.mission_start,
            M.MAV_CMD_DO_FENCE_ENABLE: self.fence_enable,
        })
        self.rebind(gcs.ap)
        for n in range(len(gcs.links)):
            self._apply_stream_rates(n)

    def rebind(self, ap) -> None:
        """A fresh autopilot (at start, after a reboot): it boots in STABILIZE."""
        self.selected = STABILIZE
        ap.commander.mode = Mode.STABILIZED
        self._apply_fence(boot=True)

    @property
    def commander(self):
        return self.gcs.ap.commander

    # --- modes --------------------------------------------------------------------------------------------------
    def shown(self) -> int:
        """The ArduCopter mode number of what the vehicle flies: the one chosen, while it flies that; else the
        number of the behaviour it changed to by itself (takeoff done, a failsafe, a landing)."""
        mode = self.commander.mode
        if mode not in SHOWN_AS.get(self.selected, ()):
            self.selected = NUMBER_OF.get(mode, LOITER)
        return self.selected

    def set_mode(self, number: int) -> Result:
        name = MODE_NAMES.get(number, str(number))
        target = FLOWN.get(number)
        if target is None:
            known = ", ".join(MODE_NAMES[n] for n in FLOWN)
            text = f"Mode {name} ({number}) not available here: use {known}"
            self.gcs.refusal("mode", text)
            return Result(DENIED, text, said=True)
        c = self.commander
        if number == self.selected and c.mode in SHOWN_AS[number]:
            return OK
        if target == Mode.RTL:
            result = c.return_to_launch() if c.armed else c.set_mode(Mode.RTL)
        elif target == Mode.LAND:
            result = c.land() if c.armed else c.set_mode(Mode.LAND)
        else:
            result = c.set_mode(target)
        if result.ok:
            self.selected = number
            self.gcs.send(self.heartbeat(self.gcs.ap))  # at once, as on every mode change
        elif result.reason and not result.said:
            self.gcs.refusal("mode", f"Flight mode change failed: {name}: {result.reason}")
            result = Result(result.result, result.reason, said=True)
        return result

    def on_set_mode(self, msg, source) -> None:
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.gcs.refusal("SET_MODE", "SET_MODE refused: base_mode: set MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and "
                                         "an ArduCopter mode number in custom_mode")
            return
        self.set_mode(msg.custom_mode)

    def do_set_mode(self, p, frame, source) -> Result:
        base, number = _int_param(p, 0), _int_param(p, 1)
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Result(DENIED, "param1: set MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (1), param2 the ArduCopter mode")
        return self.set_mode(number)

    # --- commands -----------------------------------------------------------------------------------------------
    def arm_disarm(self, p, frame, source) -> Result:
        c = self.commander
        force = math.isfinite(p[1]) and int(round(p[1])) == FORCE_ARM_MAGIC
        if p[0] == 1:
            if c.armed:
                return OK
            checks = not force and self.params.own["ARMING_CHECK"] != 0
            problems = c.preflight_problems() if checks else []
            if problems:
                c.say(f"PreArm: {problems[0][0].upper()}{problems[0][1:]}", M.MAV_SEVERITY_CRITICAL)
                return Result(DENIED, problems[0], said=True)
            return c.arm(force=True) if not checks else c.arm()
        if p[0] == 0:
            return c.disarm(force)
        return Result(DENIED, f"param1 {p[0]:g}: expected 1 (arm) or 0 (disarm)")

    def takeoff(self, p, frame, source) -> Result:
        """NAV_TAKEOFF as ArduCopter takes it: armed, in GUIDED, param7 the height above home."""
        c = self.commander
        if not c.armed:
            return Result(DENIED, "arm first (Arm: takeoff needs the motors running)")
        if self.shown() != GUIDED:
            return Result(DENIED, f"takeoff only in GUIDED (now {MODE_NAMES.get(self.shown())})")
        height = p[6] if math.isfinite(p[6]) and p[6] > 0 else None
        result = c.takeoff(height)
        if result.ok:
            self.selected = GUIDED
        return result

    def mission_start(self, p, frame, source) -> Result:
        c = self.commander
        if c.mission is None or not c.mission.items:
            return Result(DENIED, "no mission uploaded")
        first = _int_param(p, 0) if math.isfinite(p[0]) else 0
        if 1 <= first <= len(c.mission.items):
            c.mission.set_current(first - 1)
        return self.set_mode(AUTO)

    def fence_enable(self, p, frame, source) -> Result:
        value = _int_param(p, 0)
        if value not in (0, 1, 2):
            raise FieldError("param1", f"{value}: expected 0 (disable), 1 (enable) or 2 (disable the floor)")
        if value == 2:
            return OK  # no floor fence here
        self.params.set("FENCE_ENABLE", value)
        self.gcs.send(self.value_message("FENCE_ENABLE"))
        return OK

    # --- GUIDED targets -----------------------------------------------------------------------------------------
    def on_guided_item(self, msg, source) -> None:
        """A MISSION_ITEM(_INT) with current = 2: fly there and hold (DroneKit's simple_goto), in GUIDED only."""
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", MISSION)

        def ack(kind: int) -> None:
            self.gcs.reply(M.MAVLink_mission_ack_message(target[0], target[1], kind, mission_type), source)

        if self.shown() != GUIDED:
            self.gcs.refusal("guided", f"Guided target refused: mode {MODE_NAMES.get(self.shown())}, not GUIDED")
            ack(M.MAV_MISSION_ERROR)
            return
        degrees = msg.get_type() == "MISSION_ITEM"
        lat, lon = (msg.x, msg.y) if degrees else (msg.x * 1e-7, msg.y * 1e-7)
        frame = {M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(msg.frame, msg.frame)
        if frame not in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            self.gcs.refusal("guided", f"Guided target refused: frame {msg.frame}: expected a global frame")
            ack(M.MAV_MISSION_UNSUPPORTED_FRAME)
            return
        try:
            ned = self.gcs.commands._global_target(lat, lon, msg.z, frame)
        except FieldError as exc:
            self.gcs.refusal("guided", f"Guided target refused: {exc}")
            ack(M.MAV_MISSION_INVALID)
            return
        result = self.commander.reposition(ned) if ned is not None else Result(TEMPORARILY_REJECTED, "no position")
        if not result.ok:
            self.gcs.refusal("guided", f"Guided target refused: {result.reason}")
            ack(M.MAV_MISSION_ERROR)
            return
        self.selected = GUIDED
        ack(M.MAV_MISSION_ACCEPTED)

    def _guided_target(self, handler):
        """SET_POSITION_TARGET_* in GUIDED: a position alone is flown to and held (as ArduCopter holds it, without a
        stream); velocities and accelerations are flown as a stream (offboard: stopped when it stops)."""

        def on_target(msg, source) -> None:
            c = self.commander
            if self.shown() != GUIDED:
                self.gcs.refusal(msg.get_type(), f"{msg.get_type()} ignored: mode "
                                                 f"{MODE_NAMES.get(self.shown())}, not GUIDED")
                return
            before = c.offboard_wall
            handler(msg, source)
            if c.offboard_wall == before:
                return  # refused (and said why)
            sp = c.offboard_setpoint
            position_only = all(math.isfinite(v) for v in sp.position) and not any(
                math.isfinite(v) for v in (*sp.velocity, *sp.acceleration))
            if position_only and c.mode != Mode.OFFBOARD:
                c.reposition(tuple(sp.position), yaw=sp.yaw)
            elif c.mode != Mode.OFFBOARD:
                c.set_mode(Mode.OFFBOARD)
            self.selected = GUIDED

        return on_target

    # --- telemetry ----------------------------------------------------------------------------------------------
    def heartbeat(self, ap):
        c = ap.commander
        number = self.shown()
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED \
            | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if number in AUTOPILOT_MODES:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if c.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_CRITICAL if c.failsafe or ap.link_lost else (  # landed: STANDBY, armed or not
            M.MAV_STATE_STANDBY if c.landed == LandedState.ON_GROUND else M.MAV_STATE_ACTIVE)
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, number, status, 3)

    def autopilot_version(self, ap):
        uid = 0x51AD5171 << 8 | ap.sysid
        return M.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                   [0] * 8, 0, 0, uid, [0] * 18)

    def mission_current(self, ap):
        """seq counted with home at 0, total without it, as ArduPilot's (GCS_Common.cpp)."""
        m = ap.commander.mission
        if m is None:
            return M.MAVLink_mission_current_message(0, 0, M.MISSION_STATE_NO_MISSION, 0)
        return M.MAVLink_mission_current_message(m.current + 1, len(m.items), m.state(ap.commander),
                                                 1 if self.shown() == AUTO else 0)

    def home_item(self):
        """Mission item 0: home (ArduPilot's, on download), as a MissionItem in the absolute frame."""
        from quadsitl.mission_items import MissionItem

        c, est = self.commander, self.gcs.ap.estimator.estimate
        if c.home is None or est.frame is None:
            return MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_INT)
        lat, lon, alt = est.frame.to_geodetic(c.home)
        return MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_INT, int(round(lat * 1e7)),
                           int(round(lon * 1e7)), float(alt))

    # --- streams: REQUEST_DATA_STREAM and SRn_* -----------------------------------------------------------------
    def on_request_data_stream(self, msg, source) -> None:
        """One stream group (0: all) at req_message_rate Hz, for the peer that asked; start_stop 0 or rate 0: off."""
        gl, addr = source
        schedule = gl.schedule_of(addr)
        groups = [g for g, (ident, _) in STREAM_GROUPS.items() if msg.req_stream_id in (0, ident)]
        rate = msg.req_message_rate if msg.start_stop else 0
        for group in groups:
            for name in STREAM_GROUPS[group][1]:
                schedule.set_interval(name, -1 if rate <= 0 else max(4_000, int(1e6 / rate)))

    def _apply_stream_rates(self, n: int) -> None:
        """SRn_* of link n: its default rates per group (−1: each message at its own default)."""
        gl = self.gcs.links[n]
        for group, (_, names) in STREAM_GROUPS.items():
            rate = self.params.own[f"SR{n}_{group}"]
            for name in names:
                if rate < 0:
                    gl.schedule.set_interval(name, None)
                else:
                    gl.schedule.set_interval(name, -1 if rate == 0 else max(4_000, int(1e6 / rate)))

    def _own_param_changed(self, name: str, value: float) -> None:
        if name.startswith("SR") and name[2:name.index("_")].isdigit():
            self._apply_stream_rates(int(name[2:name.index("_")]))
        elif name.startswith("FENCE_"):
            self._apply_fence()

    def _polygons_enabled(self) -> bool:
        """Whether the uploaded fence counts: FENCE_ENABLE on, with FENCE_TYPE's polygon bit (4)."""
        return self.params.own["FENCE_ENABLE"] >= 1 and bool(int(self.params.own["FENCE_TYPE"]) & 4)

    def _apply_fence(self, boot: bool = False) -> None:
        """FENCE_ENABLE and FENCE_TYPE: the uploaded fence (polygon and circle items) and the altitude and circle
        limits around home (FENCE_ALT_MAX, FENCE_RADIUS) given to the failsafe, or none of them. At boot with the
        fence off, the limits are left as the registry has them (GF_MAX_* given with --param stay in force)."""
        own, p = self.params.own, self.gcs.ap.params
        enabled, kind = own["FENCE_ENABLE"] >= 1, int(own["FENCE_TYPE"])
        self.gcs.missions.apply_fence()
        if boot and not enabled:
            return
        p.set("GF_MAX_VER_DIST", own["FENCE_ALT_MAX"] if enabled and kind & 1 else 0.0)
        p.set("GF_MAX_HOR_DIST", own["FENCE_RADIUS"] if enabled and kind & 2 else 0.0)

    # --- parameters ---------------------------------------------------------------------------------------------
    def value_message(self, name: str):
        is_int = self.params.is_int(name)
        kind = M.MAV_PARAM_TYPE_INT32 if is_int else M.MAV_PARAM_TYPE_REAL32
        return M.MAVLink_param_value_message(name.encode(), float(self.params.get(name)), kind,
                                             len(self.params.names), self.params.index[name])

    def on_param_set(self, msg, source) -> None:
        name = _name(msg.param_id)
        if name not in self.params.index:
            self.gcs.refusal("PARAM_SET", f"PARAM_SET refused: unknown parameter {name!r} (param_id)")
            return
        value = float(msg.param_value)  # ArduPilot's encoding: a C cast, whatever the type
        try:
            ours = self.params.set(name, value)
            if ours is not None:
                service = self.gcs.params
                service.changed.add(ours)
                self.gcs.ap.save_params(service.changed)
        except ParamError as exc:
            self.gcs.refusal("PARAM_SET", f"PARAM_SET refused: param_value: {exc}")
        self.gcs.send(self.value_message(name))


__all__ = ["ArduPilotFlavour", "CMAC_HOME", "default_tcp_port", "mode_of"]
